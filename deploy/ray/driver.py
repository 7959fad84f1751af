#!/usr/bin/env python3
"""Shards a freightsense batch over a Ray cluster and merges the shards.

    python deploy/ray/driver.py --shards N --out OUT [--address ADDR] [--parquet] \
        INPUT [INPUT ...] -- SUBCOMMAND [ARGS ...]

One Ray task per (input, shard) runs one `freightsense` process on one
thread (`--shard K/N --shard-report ...`) and returns its JSON Lines and
report; the driver writes them to OUT/<input path, / as _>.<k>.jsonl (+ .shard.json) and
runs `freightsense merge` over them into OUT/merged.jsonl. Without
--address Ray starts on this machine (`ray.init()`); with it the tasks run
on the cluster, whose nodes need the same binary (FREIGHTSENSE, default
`freightsense` on PATH) and the inputs at the same paths. Only the outputs
travel back through Ray, so OUT need not be shared.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

import ray


@ray.remote(num_cpus=1)
def shard(binary, args, input_path, k, n):
    """Runs one shard; returns (k, exit status, stdout, report text, stderr)."""
    flag = "--frames" if os.path.isdir(input_path) else "--mcap"
    with tempfile.TemporaryDirectory() as tmp:
        report = os.path.join(tmp, "report.json")
        cmd = [binary, "--threads", "1", *args, flag, input_path, "--shard", f"{k}/{n}", "--shard-report", report]
        p = subprocess.run(cmd, capture_output=True, text=True)
        text = open(report).read() if os.path.exists(report) else None
    return k, p.returncode, p.stdout, text, p.stderr


def outname(path):
    """An input's outputs are named after its path (a/b/rec.mcap → a_b_rec.mcap), as the other recipes do."""
    return path.strip("/").replace("/", "_")


def main():
    argv = sys.argv[1:]
    if "--" not in argv:
        sys.exit("usage: driver.py --shards N --out OUT [--address ADDR] [--parquet] INPUT... -- SUBCOMMAND [ARGS...]")
    cut = argv.index("--")
    ap = argparse.ArgumentParser()
    ap.add_argument("--shards", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--address", default=None)
    ap.add_argument("--parquet", action="store_true")
    ap.add_argument("inputs", nargs="+")
    opts = ap.parse_args(argv[:cut])
    args = argv[cut + 1 :]
    binary = os.environ.get("FREIGHTSENSE") or shutil.which("freightsense") or "freightsense"
    ray.init(address=opts.address, include_dashboard=False, log_to_driver=False)
    os.makedirs(opts.out, exist_ok=True)
    # Every (input, shard) task first, so the cluster is busy across inputs; then gather in order.
    tasks = [
        (input_path, shard.remote(binary, args, os.path.abspath(input_path), k, opts.shards))
        for input_path in opts.inputs
        for k in range(1, opts.shards + 1)
    ]
    outputs = []
    for input_path, task in tasks:
        k, code, stdout, report, stderr = ray.get(task)
        base = os.path.join(opts.out, f"{outname(input_path)}.{k}.jsonl")
        # Exit 1 is a frame's failure, kept as its error record; anything else ends the run.
        if code not in (0, 1) or report is None:
            sys.exit(f"shard {k}/{opts.shards} of {input_path} failed (exit {code}): {stderr.strip()}")
        with open(base, "w") as f:
            f.write(stdout)
        with open(base + ".shard.json", "w") as f:
            f.write(report)
        outputs.append(base)
    table = ["--out-parquet", os.path.join(opts.out, "merged.parquet")] if opts.parquet else []
    with open(os.path.join(opts.out, "merged.jsonl"), "w") as merged:
        code = subprocess.run([binary, "merge", *table, *outputs], stdout=merged).returncode
    ray.shutdown()
    sys.exit(code)


if __name__ == "__main__":
    main()
