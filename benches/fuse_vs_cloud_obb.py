#!/usr/bin/env python3
"""The whole `fuse` on raw 1280x720 frames against `cloud-obb` alone, as processes,
alternating in one run (the issue's bar: fuse within 1.5x the time of cloud-obb).

Run: cargo build --release && python3 benches/fuse_vs_cloud_obb.py [--scenes N] [--threads T]
(standard library only).
"""
import argparse, os, statistics, subprocess, sys, tempfile, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "freightsense")


def timed(cmd, repeat):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=5000)
    ap.add_argument("--threads", type=int, default=0)
    a = ap.parse_args()
    ratios = []
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([BIN, "synth", "boxes", "--out", d, "--seed", str(a.seed), "--count", str(a.scenes)],
                       check=True, stdout=subprocess.DEVNULL)
        for k in range(a.scenes):
            n = os.path.join(d, f"boxes_{a.seed + k:04d}")
            common = [BIN, "--threads", str(a.threads)]
            c = timed(common + ["cloud-obb", "--depth", n + ".depth.png", "--rig", n + ".rig.json"], 5)
            f = timed(common + ["fuse", "--rgb", n + ".rgb.png", "--depth", n + ".depth.png", "--rig", n + ".rig.json"], 5)
            ratios.append(f / c)
            print(f"scene {a.seed + k}: cloud-obb {c * 1e3:6.1f} ms  fuse {f * 1e3:6.1f} ms  ratio {f / c:4.2f}", flush=True)
    print(f"\n{len(ratios)} scenes, --threads {a.threads}: fuse / cloud-obb median {statistics.median(ratios):.2f}, "
          f"max {max(ratios):.2f}")


if __name__ == "__main__":
    sys.exit(main())
