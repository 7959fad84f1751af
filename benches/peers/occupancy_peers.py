#!/usr/bin/env python3
"""Occupancy grids: freightsense against the two simple peers nav2 users run,
on the same generated obstacle scenes, scored by one scorer against the truth.

- band: a height-band projection like pointcloud_to_laserscan feeding nav2's
  obstacle layer: per camera, the points between --min-height-m and
  --max-height-m, the nearest per 0.5° of azimuth (the scan), each scan
  endpoint marks its cell.
- voxel: a voxel count like nav2's voxel layer: 5 cm voxels in the band, a
  column is occupied when more than mark_threshold (0) of its voxels are hit.

Both get the same rigs, range (min/max z-depth), band and cells as
freightsense's defaults. The truth is the generator's truth.json: occupied
cells (an obstacle in the band the clean sensor saw), free cells (floor seen,
nothing standing), the rest not scored. Figures: F1 of the occupied cells,
recall on hanging-obstacle cells, phantom cells (occupied where the truth is
free) as a fraction of the truth's free cells; per-camera-frame time, single
thread each (freightsense's whole CLI run from the PNG files with
--threads 1, divided by the cameras; the peers' read and projection).

Usage: python3 benches/peers/occupancy_peers.py [--bin target/release/freightsense]
       [--split dev|held-out] [--seed 1001] [--count 20]
Needs: pip install opencv-python-headless numpy
"""
import argparse, json, os, subprocess, tempfile, time

import cv2
import numpy as np

cv2.setNumThreads(1)
CAMERAS = ["front", "rear", "left", "right"]
MIN_H, MAX_H, MIN_R, MAX_R = 0.05, 1.8, 0.3, 3.0


def load_rig(path):
    r = json.load(open(path))
    c = r["camera"]
    return c, np.array(r["camera_to_robot"], dtype=float), r.get("depth_scale", 0.001)


def robot_points(folder, cam):
    c, T, scale = load_rig(os.path.join(folder, f"{cam}.rig.json"))
    d = cv2.imread(os.path.join(folder, f"{cam}.png"), cv2.IMREAD_UNCHANGED).astype(np.float64) * scale
    v, u = np.nonzero((d >= MIN_R) & (d <= MAX_R))
    z = d[v, u]
    x = (u - c["cx"]) / c["fx"] * z
    y = (v - c["cy"]) / c["fy"] * z
    p = np.c_[x, y, z] @ T[:3, :3].T + T[:3, 3]
    return p, T[:3, 3]


def cell_index(p, truth):
    res, (ox, oy), w, h = truth["resolution_m"], truth["origin_m"], truth["width"], truth["height"]
    c = np.floor((p[:, 0] - ox) / res).astype(int)
    r = np.floor((p[:, 1] - oy) / res).astype(int)
    ok = (c >= 0) & (r >= 0) & (c < w) & (r < h)
    return r[ok] * w + c[ok]


def band_peer(folder, truth):
    grid = np.full(truth["width"] * truth["height"], -1, dtype=np.int8)
    for cam in CAMERAS:
        p, foot = robot_points(folder, cam)
        p = p[(p[:, 2] >= MIN_H) & (p[:, 2] <= MAX_H)]
        if len(p) == 0:
            continue
        dx, dy = p[:, 0] - foot[0], p[:, 1] - foot[1]
        rng = np.hypot(dx, dy)
        b = np.floor((np.arctan2(dy, dx) + np.pi) / np.radians(0.5)).astype(int)
        order = np.lexsort((rng, b))
        first = order[np.r_[True, b[order][1:] != b[order][:-1]]]
        grid[cell_index(p[first], truth)] = 100
    return grid


def voxel_peer(folder, truth):
    grid = np.full(truth["width"] * truth["height"], -1, dtype=np.int8)
    for cam in CAMERAS:
        p, _ = robot_points(folder, cam)
        p = p[(p[:, 2] >= MIN_H) & (p[:, 2] <= MAX_H)]
        # A column is occupied when any of its voxels is hit (mark_threshold 0).
        grid[cell_index(p, truth)] = 100
    return grid


def ours(binary, folder):
    args = [binary, "--threads", "1", "occupancy-grid"]
    for cam in CAMERAS:
        args += ["--depth", os.path.join(folder, f"{cam}.png"), "--rig", os.path.join(folder, f"{cam}.rig.json")]
    out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
    return np.array(json.loads(out)["data"], dtype=np.int8)


class Score:
    def __init__(self):
        self.tp = self.fp = self.fn = self.hang = self.hang_found = self.free = 0
        self.seconds = 0.0

    def add(self, truth, labels, hanging, grid):
        occ = grid == 100
        t_occ, t_free = labels == 100, labels == 0
        self.tp += int((occ & t_occ).sum())
        self.fn += int((~occ & t_occ).sum())
        self.fp += int((occ & t_free).sum())
        self.free += int(t_free.sum())
        self.hang += int(hanging.sum())
        self.hang_found += int((occ & hanging).sum())

    def row(self, name, frames):
        p = self.tp / max(self.tp + self.fp, 1)
        r = self.tp / max(self.tp + self.fn, 1)
        f1 = 2 * p * r / max(p + r, 1e-12)
        return (f"| {name} | {f1:.4f} | {p:.4f} | {r:.4f} | {self.hang_found / max(self.hang, 1):.4f} "
                f"| {100 * self.fp / max(self.free, 1):.3f} % | {1e3 * self.seconds / frames:.2f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/freightsense")
    ap.add_argument("--split", default="held-out")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--count", type=int, default=20)
    a = ap.parse_args()
    seed = a.seed if a.seed is not None else (1001 if a.split == "held-out" else 1)
    scores = {"freightsense": Score(), "band (pointcloud_to_laserscan-like)": Score(), "voxel (nav2 voxel layer-like)": Score()}
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([a.bin, "synth", "obstacles", "--out", tmp, "--seed", str(seed), "--count", str(a.count),
                        "--split", a.split, "--width", "848", "--height", "480"], check=True, capture_output=True)
        for k in range(a.count):
            folder = os.path.join(tmp, f"obstacles_{seed + k:04d}")
            truth = json.load(open(os.path.join(folder, "truth.json")))
            labels = np.array(truth["labels"], dtype=np.int8)
            hanging = np.zeros(len(labels), dtype=bool)
            hanging[truth["hanging"]] = True
            for name, fn in [("freightsense", lambda f: ours(a.bin, f)),
                             ("band (pointcloud_to_laserscan-like)", lambda f: band_peer(f, truth)),
                             ("voxel (nav2 voxel layer-like)", lambda f: voxel_peer(f, truth))]:
                t0 = time.perf_counter()
                grid = fn(folder)
                scores[name].seconds += time.perf_counter() - t0
                scores[name].add(truth, labels, hanging, grid)
    frames = a.count * len(CAMERAS)
    print(f"split {a.split}, seeds {seed}-{seed + a.count - 1}, 4 cameras 848x480 each")
    print("| method | F1 | precision | recall | hanging recall | phantoms / free | ms per camera frame |")
    print("|---|---|---|---|---|---|---|")
    for name, s in scores.items():
        print(s.row(name, frames))


if __name__ == "__main__":
    main()
