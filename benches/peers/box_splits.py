#!/usr/bin/env python3
"""cloud-obb and fuse against the simple peers on the box evaluation splits.

For each split (dev: seeds 20000.., each real-camera effect on with
probability 0.7; looked: seeds 40000.., every effect; held-out: seeds
60000.., every effect, the PLY every 4th pixel) this writes the scenes with
`freightsense synth boxes --split NAME`, then on the same files:
  * freightsense cloud-obb --ply (the scene's decimated PLY) --rig,
  * freightsense fuse --rgb --depth --rig (full depth and colour),
  * Open3D: the PLY in the platform frame, the points above it, and for each
    true box the minimal oriented bounding box of its top points
    (`get_minimal_oriented_bounding_box`),
  * OpenCV: `cv2.minAreaRect` of the same top points in the platform plane,
and scores every yaw against the truth (modulo 180°, or 90° for a truly
square top: a long/short flip counts). The peers' top points are cut out
with the truth (the true footprint grown by 2 cm, within 2 cm of the true
top), which favours them.

Setup (once): python3 -m venv /tmp/peers && /tmp/peers/bin/pip install open3d opencv-python-headless numpy
(Open3D needs the system's libusb-1.0: apt-get install libusb-1.0-0)
Run:   cargo build --release && /tmp/peers/bin/python benches/peers/box_splits.py [--scenes N] [--splits dev,looked,held-out]
"""
import argparse, json, os, subprocess, sys, tempfile

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402
import cv2  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
BIN = os.path.join(ROOT, "target", "release", "freightsense")
FIRST = {"dev": 20000, "looked": 40000, "held-out": 60000}


def yaw_err(a, b, period):
    d = (a - b) % period
    return min(d, period - d)


def match(truth, found):
    """The found box nearest each true box's centre (within 0.1 m), or None."""
    out = []
    for t in truth:
        c = np.array(t["center_m"][:2])
        best = min(found, key=lambda f: np.linalg.norm(np.array(f["center_m"][:2]) - c), default=None)
        ok = best is not None and np.linalg.norm(np.array(best["center_m"][:2]) - c) < 0.1
        out.append(best if ok else None)
    return out


def top_points(pts, t):
    """The platform-frame points within the true box's footprint grown by 2 cm and 2 cm of its top."""
    c, y = np.array(t["center_m"]), np.radians(t["yaw_deg"])
    d = pts[:, :2] - c[:2]
    a = d[:, 0] * np.cos(y) + d[:, 1] * np.sin(y)
    q = -d[:, 0] * np.sin(y) + d[:, 1] * np.cos(y)
    keep = (np.abs(a) < t["size_m"][0] / 2 + 0.02) & (np.abs(q) < t["size_m"][1] / 2 + 0.02) & (np.abs(pts[:, 2] - t["size_m"][2]) < 0.02)
    return pts[keep]


def open3d_yaw(top):
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(top))
    obb = pcd.get_minimal_oriented_bounding_box()
    R, ext = np.asarray(obb.R), np.asarray(obb.extent)
    horiz = [k for k in range(3) if abs(R[2, k]) < 0.7] or [int(np.argmax(ext))]
    k = max(horiz, key=lambda k: ext[k])
    return np.degrees(np.arctan2(R[1, k], R[0, k]))


def opencv_yaw(top):
    (_, _), (w, h), ang = cv2.minAreaRect(top[:, :2].astype(np.float32))
    return ang if w >= h else ang + 90.0


def pct(v, p):
    return float(np.percentile(v, p)) if len(v) else float("nan")


def run_split(name, scenes, d):
    first = FIRST[name]
    subprocess.run([BIN, "synth", "boxes", "--split", name, "--seed", str(first), "--count", str(scenes), "--out", d],
                   check=True, stdout=subprocess.DEVNULL)
    err = {k: [] for k in ("cloud-obb", "fuse", "Open3D minimal OBB", "OpenCV minAreaRect")}
    missed = {k: 0 for k in err}
    for seed in range(first, first + scenes):
        base = os.path.join(d, f"boxes_{seed:04d}")
        truth = json.load(open(base + ".truth.json"))["boxes"]
        rig = json.load(open(base + ".rig.json"))
        period = [90.0 if t["size_m"][0] - t["size_m"][1] < 0.02 else 180.0 for t in truth]
        obb = subprocess.run([BIN, "cloud-obb", "--ply", base + ".ply", "--rig", base + ".rig.json"], capture_output=True)
        found = json.loads(obb.stdout)["boxes"] if obb.returncode == 0 else []
        fused = subprocess.run([BIN, "fuse", "--rgb", base + ".rgb.png", "--depth", base + ".depth.png", "--rig",
                                base + ".rig.json"], capture_output=True)
        fboxes = json.loads(fused.stdout)["boxes"] if fused.returncode == 0 else []
        for t, f, p in zip(truth, match(truth, found), period):
            if f is None:
                missed["cloud-obb"] += 1
            else:
                err["cloud-obb"].append(yaw_err(f["yaw_deg"], t["yaw_deg"], p))
        for t, f, p in zip(truth, match(truth, fboxes), period):
            if f is None:
                missed["fuse"] += 1
            else:
                err["fuse"].append(yaw_err(f["yaw_deg"], t["yaw_deg"], p))
        pcd = o3d.io.read_point_cloud(base + ".ply")
        pcd.transform(np.array(rig["camera_to_platform"]))
        pts = np.asarray(pcd.points)
        for t, p in zip(truth, period):
            top = top_points(pts, t)
            if len(top) < 10:
                missed["Open3D minimal OBB"] += 1
                missed["OpenCV minAreaRect"] += 1
                continue
            err["Open3D minimal OBB"].append(yaw_err(open3d_yaw(top), t["yaw_deg"], p))
            err["OpenCV minAreaRect"].append(yaw_err(opencv_yaw(top), t["yaw_deg"], p))
    print(f"\n### split {name}: seeds {first}..{first + scenes}\n")
    print("| method | boxes | missed | yaw median ° | p95 ° | max ° | flips (> 45°) |\n|---|---|---|---|---|---|---|")
    for k, v in err.items():
        print(f"| {k} | {len(v)} | {missed[k]} | {pct(v, 50):.3f} | {pct(v, 95):.3f} | {max(v, default=float('nan')):.3f} | "
              f"{sum(1 for x in v if x > 45)} |")
    best_peer = min(pct(err["Open3D minimal OBB"], 95), pct(err["OpenCV minAreaRect"], 95))
    print(f"\nbest peer's p95 over cloud-obb's: {best_peer / pct(err['cloud-obb'], 95):.2f}x", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--splits", default="dev,looked,held-out")
    a = ap.parse_args()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    for name in a.splits.split(","):
        with tempfile.TemporaryDirectory() as d:
            run_split(name, a.scenes, d)


if __name__ == "__main__":
    sys.exit(main())
