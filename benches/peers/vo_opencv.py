#!/usr/bin/env python3
"""Downward odometry: freightsense against the best OpenCV peer, side by side.

The peer is OpenCV ORB (FAST threshold lowered to 5, 1500 features) matched by
brute-force Hamming with cross-check, the matched keypoints undistorted and
projected onto the floor through the same rig (so both work in metres in the
robot frame), and cv2.estimateAffinePartial2D (RANSAC, 0.6 mm) for the motion
between consecutive frames, composed into the trajectory. Both trajectories
are evaluated with evo (APE after SE(3) Umeyama alignment, RPE between
consecutive poses) plus the odometer's drift (end-point error with the starts
aligned, over the true path length) and heading RMSE. Timing: single thread
each, end to end from the PNG files (freightsense's whole CLI run with
--threads 1; the peer's read, flat-field, ORB, match, fit).

Usage: python3 benches/peers/vo_opencv.py [--bin target/release/freightsense] [--seed 1] [--scenes A,B,...]
(the scenes default to the three original runs; the hard floors are floor-joint,
floor-spin-offset, floor-omni-creep).
Needs: pip install opencv-python-headless evo numpy
"""
import argparse, json, os, subprocess, sys, tempfile, time

import cv2
import numpy as np
from evo.core import metrics, sync
from evo.tools import file_interface

cv2.setNumThreads(1)


def load_rig(path):
    r = json.load(open(path))
    c = r["camera"]
    K = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1.0]])
    dist = np.array(c.get("distortion", {}).get("coeffs", [0, 0, 0, 0, 0]), dtype=float)
    T = np.array(r["camera_to_robot"], dtype=float)
    return K, dist, T


def to_floor(pts, K, dist, T):
    """Pixels → robot-frame floor points (z = 0), metres."""
    n = cv2.undistortPoints(pts.reshape(-1, 1, 2).astype(np.float64), K, dist).reshape(-1, 2)
    rays = np.c_[n, np.ones(len(n))] @ T[:3, :3].T
    c = T[:3, 3]
    s = -c[2] / rays[:, 2]
    return c[:2] + s[:, None] * rays[:, :2]


def peer(folder, frames, times):
    K, dist, T = load_rig(os.path.join(folder, "rig.json"))
    t0 = time.perf_counter()
    dark = cv2.imread(os.path.join(folder, "dark.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    flat = cv2.imread(os.path.join(folder, "flat.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    gain = (flat - dark).mean() / np.maximum(flat - dark, 1.0)
    orb = cv2.ORB_create(nfeatures=1500, fastThreshold=5)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    pose = np.eye(3)
    poses, lost, prev = [pose.copy()], 0, None
    for f in frames:
        img = cv2.imread(os.path.join(folder, f), cv2.IMREAD_GRAYSCALE).astype(np.float32)
        c = np.clip((img - dark) * gain, 0, 255).astype(np.uint8)
        kp, des = orb.detectAndCompute(c, None)
        cur = (kp, des)
        if prev is not None:
            ok = False
            if prev[1] is not None and des is not None and len(kp) >= 3:
                m = bf.match(prev[1], des)
                if len(m) >= 3:
                    a = to_floor(np.array([prev[0][x.queryIdx].pt for x in m]), K, dist, T)
                    b = to_floor(np.array([kp[x.trainIdx].pt for x in m]), K, dist, T)
                    # p_prev = M · p_cur: the robot's motion from prev to cur.
                    M, inl = cv2.estimateAffinePartial2D(b, a, method=cv2.RANSAC, ransacReprojThreshold=0.0006)
                    if M is not None and inl is not None and inl.sum() >= 8:
                        th = np.arctan2(M[1, 0], M[0, 0])
                        step = np.array([[np.cos(th), -np.sin(th), M[0, 2]], [np.sin(th), np.cos(th), M[1, 2]], [0, 0, 1]])
                        pose = pose @ step
                        ok = True
            lost += 0 if ok else 1
            poses.append(pose.copy())
        prev = cur
    dt = time.perf_counter() - t0
    return poses, lost, dt / len(frames)


def write_tum(path, times, poses):
    with open(path, "w") as f:
        for t, p in zip(times, poses):
            th = np.arctan2(p[1, 0], p[0, 0])
            f.write(f"{t:.9f} {p[0,2]:.9f} {p[1,2]:.9f} 0 0 0 {np.sin(th/2):.9f} {np.cos(th/2):.9f}\n")


def yaw(q):  # evo's wxyz
    w, x, y, z = q
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def evaluate(ref_path, est_path):
    ref = file_interface.read_tum_trajectory_file(ref_path)
    est = file_interface.read_tum_trajectory_file(est_path)
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.001)
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames)
    rpe.process_data((ref, est))
    o = file_interface.read_tum_trajectory_file(est_path)
    ref2, o = sync.associate_trajectories(file_interface.read_tum_trajectory_file(ref_path), o, max_diff=0.001)
    o.align_origin(ref2)
    end = np.linalg.norm(o.positions_xyz[-1] - ref2.positions_xyz[-1])
    d = np.array([yaw(a) - yaw(b) for a, b in zip(o.orientations_quat_wxyz, ref2.orientations_quat_wxyz)])
    d = (d + np.pi) % (2 * np.pi) - np.pi
    est.align(ref)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return {
        "ate_rmse_m": ape.get_statistic(metrics.StatisticsType.rmse),
        "rpe_rmse_mm": 1000 * rpe.get_statistic(metrics.StatisticsType.rmse),
        "drift_pct": 100 * end / ref.path_length,
        "heading_rmse_deg": float(np.degrees(np.sqrt(np.mean(d * d)))),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/freightsense")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenes", default="floor-straight,floor-spin-arc,floor-omni")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scene in a.scenes.split(","):
            out = json.loads(subprocess.check_output([a.bin, "synth", scene, "--out", tmp, "--seed", str(a.seed)]))
            folder = out["files_prefix"]
            frames = sorted((f for f in os.listdir(folder) if f[0].isdigit() and f.endswith(".png")), key=lambda f: int(f[:-4]))
            times = [int(f[:-4]) / 1e9 for f in frames]
            truth = os.path.join(folder, "truth.tum")
            ours_tum = os.path.join(tmp, "ours.tum")
            t0 = time.perf_counter()
            p = subprocess.run([a.bin, "--threads", "1", "vo-odometry", "--frames", folder, "--tum", ours_tum], capture_output=True, text=True)
            ours_s = (time.perf_counter() - t0) / len(frames)
            states = [json.loads(l).get("tracking") for l in p.stdout.splitlines()]
            lost = f"{states.count('lost')}+{states.count('degraded')}d" if "degraded" in states else str(states.count("lost"))
            ours = evaluate(truth, ours_tum)
            poses, peer_lost, peer_s = peer(folder, frames, times)
            peer_tum = os.path.join(tmp, "peer.tum")
            write_tum(peer_tum, times, poses)
            theirs = evaluate(truth, peer_tum)
            rows.append((scene, len(frames), ours, lost, ours_s, theirs, peer_lost, peer_s))
    print("| run | frames | freightsense drift % | OpenCV drift % | freightsense heading RMSE ° | OpenCV heading RMSE ° "
          "| freightsense ATE mm | OpenCV ATE mm | lost (ours / peer pairs) | ms/frame ours | ms/frame OpenCV | speed ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for scene, n, o, lo, os_, t, lp, ps in rows:
        print(f"| {scene} | {n} | {o['drift_pct']:.3f} | {t['drift_pct']:.3f} | {o['heading_rmse_deg']:.3f} | {t['heading_rmse_deg']:.3f} "
              f"| {1000*o['ate_rmse_m']:.2f} | {1000*t['ate_rmse_m']:.2f} | {lo} / {lp} of {n-1} | {1000*os_:.2f} | {1000*ps:.2f} | {ps/os_:.2f}× |")


if __name__ == "__main__":
    sys.exit(main())
