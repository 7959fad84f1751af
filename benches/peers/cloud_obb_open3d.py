#!/usr/bin/env python3
"""cloud-obb against Open3D's nearest equivalent, side by side in one run.

For each generated scene (full-resolution PLY in the camera frame, with its
rig and truth) this alternates:
  * freightsense: the whole process `freightsense --threads 1 cloud-obb --ply F --rig R`
    (PLY parsing, platform transform, crop, radius outlier removal, clustering,
    top face, edges, rectangle), timed as a subprocess from the outside;
  * Open3D, library calls only, one thread: read_point_cloud, transform, crop above
    the surface, remove_radius_outlier (same radius and neighbour count as
    freightsense used), get_oriented_bounding_box,
and reports the median times, their ratio, and both yaw errors against the truth.

Setup (once): python3 -m venv /tmp/peers && /tmp/peers/bin/pip install open3d numpy
(Open3D needs the system's libusb-1.0: apt-get install libusb-1.0-0)
Run:   cargo build --release && /tmp/peers/bin/python benches/peers/cloud_obb_open3d.py [--scenes N] [--width 1280 --height 720]
"""
import argparse, json, os, statistics, subprocess, sys, tempfile, time

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
BIN = os.path.join(ROOT, "target", "release", "freightsense")


def yaw_err(a, b, period=180.0):
    d = (a - b) % period
    return min(d, period - d)


def open3d_obb(ply, rig, radius, nb):
    t0 = time.perf_counter()
    pcd = o3d.io.read_point_cloud(ply)
    pcd.transform(np.array(rig["camera_to_platform"]))
    box = o3d.geometry.AxisAlignedBoundingBox(np.array([-10, -10, 0.02]), np.array([10, 10, 1.5]))
    pcd = pcd.crop(box)
    pcd, _ = pcd.remove_radius_outlier(nb_points=nb, radius=radius)
    obb = pcd.get_oriented_bounding_box()
    dt = time.perf_counter() - t0
    # Yaw of the OBB axis that is most horizontal and longest, as a user would read it.
    R = np.asarray(obb.R)
    ext = np.asarray(obb.extent)
    horiz = [k for k in range(3) if abs(R[2, k]) < 0.7] or [int(np.argmax(ext))]
    k = max(horiz, key=lambda k: ext[k])
    yaw = np.degrees(np.arctan2(R[1, k], R[0, k]))
    return dt, yaw, len(pcd.points)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=2000)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        # One box per scene, so both tools measure the same object.
        subprocess.run([BIN, "synth", "boxes", "--out", d, "--seed", str(a.seed), "--count", str(a.scenes),
                        "--width", str(a.width), "--height", str(a.height), "--max-boxes", "1"],
                       check=True, stdout=subprocess.DEVNULL)
        for k in range(a.scenes):
            name = os.path.join(d, f"boxes_{a.seed + k:04d}")
            ply, rigf = name + ".ply", name + ".rig.json"
            rig = json.load(open(rigf))
            truth = json.load(open(name + ".truth.json"))["boxes"][0]
            fs_t, o3_t = [], []
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                out = subprocess.run([BIN, "--threads", "1", "cloud-obb", "--ply", ply, "--rig", rigf],
                                     check=True, capture_output=True).stdout
                fs_t.append(time.perf_counter() - t0)
                res = json.loads(out)
                dt, o3_yaw, n = open3d_obb(ply, rig, res["filter"]["radius_m"], res["filter"]["min_neighbor_count"])
                o3_t.append(dt)
            rows.append(dict(points=sum(1 for _ in [0]) and res["filter"]["input_count"],
                             fs=statistics.median(fs_t), o3=statistics.median(o3_t),
                             fs_err=yaw_err(res["yaw_deg"], truth["yaw_deg"]), o3_err=yaw_err(o3_yaw, truth["yaw_deg"])))
            r = rows[-1]
            print(f"scene {a.seed + k}: {r['points']} points  freightsense {r['fs']*1e3:7.1f} ms  "
                  f"Open3D {r['o3']*1e3:7.1f} ms  ratio {r['o3']/r['fs']:5.1f}x  "
                  f"yaw error {r['fs_err']:.3f}° vs {r['o3_err']:.2f}°", flush=True)
    ratios = [r["o3"] / r["fs"] for r in rows]
    print(f"\n{a.width}x{a.height}, {len(rows)} scenes, one thread each: "
          f"freightsense median {statistics.median(r['fs'] for r in rows)*1e3:.1f} ms (whole process), "
          f"Open3D median {statistics.median(r['o3'] for r in rows)*1e3:.1f} ms (library calls); "
          f"speed-up median {statistics.median(ratios):.1f}x, min {min(ratios):.1f}x; "
          f"yaw error p95 freightsense {np.percentile([r['fs_err'] for r in rows], 95):.3f}°, "
          f"Open3D OBB {np.percentile([r['o3_err'] for r in rows], 95):.2f}°")


if __name__ == "__main__":
    sys.exit(main())
