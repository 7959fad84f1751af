#!/usr/bin/env python3
"""What bounds a sharded batch on N machines reading from shared storage.

    python3 deploy/simulate.py CONSTANTS.json [--cores C] [--storage-gbps B] [--frames F] [--shards-per-core S]

CONSTANTS: the JSON line deploy/scaling.sh prints (measured on one
machine): CPU seconds a frame on one core, bytes read a frame, a process's
start-up, merge seconds a line. The model, for F frames on N machines of C
cores (one shard a core, S shards a core so the queue balances):

  compute   F * cpu_s_per_frame / (N * C)
  storage   F * bytes_per_frame / B           (B: the storage's aggregate read bandwidth)
  start-up  S * startup_s                     (each core starts S processes in turn)
  merge     F * merge_s_per_line              (one process, after the shards)

  T(N) = max(compute + start-up, storage) + merge

It prints, for N = 1 … 1024, the time, the frames a second, the speed-up
over one machine, and which term bounds it: compute until the storage or
the serial merge takes over, which is where adding machines stops paying.
"""

import argparse
import json


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("constants")
    ap.add_argument("--cores", type=int, default=16)
    ap.add_argument("--storage-gbps", type=float, default=10.0, help="aggregate read bandwidth, GB/s")
    ap.add_argument("--frames", type=float, default=1e7, help="frames in the batch (1e7 ≈ 93 h at 30 fps)")
    ap.add_argument("--shards-per-core", type=int, default=4)
    a = ap.parse_args()
    with open(a.constants) as f:
        c = json.loads(f.read().strip().splitlines()[-1])
    storage = a.frames * c["bytes_per_frame"] / (a.storage_gbps * 1e9)
    merge = a.frames * c["merge_s_per_line"]
    print(f"{a.frames:.0f} frames, {a.cores} cores a machine, {a.storage_gbps} GB/s storage, "
          f"{a.shards_per_core} shards a core; measured: {c['cpu_s_per_frame'] * 1e3:.1f} ms CPU a frame, "
          f"{c['bytes_per_frame'] / 1e6:.2f} MB a frame, start-up {c['startup_s'] * 1e3:.0f} ms, "
          f"merge {c['merge_s_per_line'] * 1e6:.1f} µs a line")
    print()
    print("| machines | hours | frames/s | speed-up | bound |")
    print("|---|---|---|---|---|")
    base = None
    n = 1
    while n <= 1024:
        compute = a.frames * c["cpu_s_per_frame"] / (n * a.cores)
        startup = a.shards_per_core * c["startup_s"]
        terms = {"compute": compute + startup, "storage": storage}
        bound = max(terms, key=terms.get)
        total = terms[bound] + merge
        if merge > terms[bound]:
            bound = "merge"
        base = base or total
        print(f"| {n} | {total / 3600:.2f} | {a.frames / total:.0f} | {base / total:.1f}x | {bound} |")
        n *= 2


if __name__ == "__main__":
    main()
