#!/usr/bin/env python3
"""Forward RGB-D odometry: freightsense against Open3D's dense RGB-D odometry, side by side.

On a TUM-style frame folder (colour PNGs listed in frames.txt, depth/ with
depth.txt, rig.json with the intrinsics and depth_scale, groundtruth.txt):
freightsense runs `vo-odometry --mode forward --threads 1`; the peer is
Open3D's `compute_rgbd_odometry` (hybrid photometric + depth Jacobian, the
default pyramid) between consecutive frames, each colour frame paired with
the depth frame nearest in time within 20 ms as freightsense pairs them,
composed into a trajectory. A pair Open3D fails on keeps the identity (its
frame counted as lost). Both are scored with evo: ATE (APE after SE(3)
Umeyama alignment, translation RMSE) and RPE over 30 frames (about 1 s,
rotation in degrees and translation in metres, RMSE). Timing: single thread
each, end to end from the files.

Usage: python3 benches/peers/vo_open3d.py [--bin target/release/freightsense] [DIR ...]
(default DIR: ../shared/data/vo/tum_fr1_rpy_400)
Needs: pip install open3d evo numpy
"""
import argparse, json, os, subprocess, sys, tempfile, time

import numpy as np
import open3d as o3d
from evo.core import metrics, sync
from evo.tools import file_interface


def read_list(path):
    out = []
    for line in open(path):
        if line.strip() and not line.startswith("#"):
            t, name = line.split()[:2]
            out.append((float(t), name))
    return out


def write_tum(path, times, poses):
    from scipy.spatial.transform import Rotation
    with open(path, "w") as f:
        for t, p in zip(times, poses):
            q = Rotation.from_matrix(p[:3, :3]).as_quat()
            f.write(f"{t:.9f} {p[0,3]:.9f} {p[1,3]:.9f} {p[2,3]:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}\n")


def peer(folder):
    rig = json.load(open(os.path.join(folder, "rig.json")))
    c = rig["camera"]
    intr = o3d.camera.PinholeCameraIntrinsic(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"])
    colour = read_list(os.path.join(folder, "frames.txt"))
    depth = read_list(os.path.join(folder, "depth", "depth.txt"))
    dt = np.array([t for t, _ in depth])
    frames = []
    for t, name in colour:
        k = int(np.argmin(np.abs(dt - t)))
        if abs(dt[k] - t) <= 0.02:
            frames.append((t, os.path.join(folder, name), os.path.join(folder, "depth", depth[k][1])))
    t0 = time.perf_counter()
    option = o3d.pipelines.odometry.OdometryOption()
    jac = o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm()
    prev, pose, poses, lost = None, np.eye(4), [], 0
    for t, cp, dp in frames:
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.io.read_image(cp), o3d.io.read_image(dp), depth_scale=1.0 / rig["depth_scale"],
            depth_trunc=6.0, convert_rgb_to_intensity=True)
        if prev is not None:
            ok, T, _ = o3d.pipelines.odometry.compute_rgbd_odometry(rgbd, prev, intr, np.eye(4), jac, option)
            if ok:
                # T maps points of this frame into the previous one's camera frame.
                pose = pose @ T
            else:
                lost += 1
        poses.append(pose.copy())
        prev = rgbd
    return [f[0] for f in frames], poses, lost, (time.perf_counter() - t0) / len(frames)


def scores(gt_path, est_path):
    gt = file_interface.read_tum_trajectory_file(gt_path)
    est = file_interface.read_tum_trajectory_file(est_path)
    gt, est = sync.associate_trajectories(gt, est, max_diff=0.02)
    est.align(gt, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((gt, est))
    out = {"ate_m": ape.get_statistic(metrics.StatisticsType.rmse)}
    for key, rel in (("rpe_deg", metrics.PoseRelation.rotation_angle_deg), ("rpe_m", metrics.PoseRelation.translation_part)):
        rpe = metrics.RPE(rel, delta=30, delta_unit=metrics.Unit.frames, all_pairs=False)
        rpe.process_data((gt, est))
        out[key] = rpe.get_statistic(metrics.StatisticsType.rmse)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/freightsense")
    ap.add_argument("dirs", nargs="*", default=["../shared/data/vo/tum_fr1_rpy_400"])
    a = ap.parse_args()
    print("| frames | method | lost | degraded | RPE 1 s rotation ° | RPE 1 s translation m | ATE m | ms/frame | speed ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for folder in a.dirs:
            gt = os.path.join(folder, "groundtruth.txt")
            ours_tum = os.path.join(tmp, "ours.tum")
            t0 = time.perf_counter()
            p = subprocess.run([a.bin, "--threads", "1", "vo-odometry", "--mode", "forward", "--frames", folder,
                                "--tum", ours_tum], capture_output=True, text=True)
            states = [json.loads(l).get("tracking") for l in p.stdout.splitlines()]
            ours_s = (time.perf_counter() - t0) / max(len(states), 1)
            o = scores(gt, ours_tum)
            times, poses, lost, peer_s = peer(folder)
            peer_tum = os.path.join(tmp, "peer.tum")
            write_tum(peer_tum, times, poses)
            q = scores(gt, peer_tum)
            name = os.path.basename(os.path.normpath(folder))
            print(f"| {name} ({len(states)}) | freightsense | {states.count('lost')} | {states.count('degraded')} "
                  f"| {o['rpe_deg']:.2f} | {o['rpe_m']:.3f} | {o['ate_m']:.3f} | {1000*ours_s:.1f} | {peer_s/ours_s:.2f}× |")
            print(f"| {name} ({len(times)}) | Open3D RGB-D odometry | {lost} | – "
                  f"| {q['rpe_deg']:.2f} | {q['rpe_m']:.3f} | {q['ate_m']:.3f} | {1000*peer_s:.1f} | 1× |")


if __name__ == "__main__":
    sys.exit(main())
