"""`detect`'s runtime beside onnxruntime and tract-onnx, on the same models
and the same input in the same run: median inference time at one and two
threads, the ratio to onnxruntime, and each output's largest difference
from onnxruntime's. With --frames DIR also `freightsense detect --frames`
end to end (decode, letterbox, inference, NMS, JSON) in frames per second.

    cargo build --release
    cargo build --release --manifest-path benches/peers/onnx_runtimes/Cargo.toml
    /tmp/yolo/bin/python benches/peers/detect_runtimes.py MODEL.onnx [MODEL.onnx …] [--runs 20] [--frames DIR]

Models for the figures (random weights: the time does not depend on them),
exported with Ultralytics from its bundled yamls, e.g.
`YOLO("yolov8n.yaml").export(format="onnx", imgsz=640, opset=17, simplify=True)`.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

ROOT = Path(__file__).resolve().parents[2]
SCRATCH = ROOT / "benches/peers/onnx_runtimes/target/release/onnx-runtimes"


def fixed_input(h: int, w: int) -> np.ndarray:
    c, y, x = np.meshgrid(np.arange(3), np.arange(h), np.arange(w), indexing="ij")
    return (((7 * c + 3 * y + 5 * x) % 17) / 16.0).astype(np.float32)[None]


def ort_time(model: Path, x: np.ndarray, threads: int, runs: int):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    y = sess.run(None, {name: x})[0]
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {name: x})
        times.append((time.perf_counter() - t) * 1e3)
    return float(np.median(times)), y


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("models", type=Path, nargs="+")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--frames", type=Path, help="a folder of colour frames for the end-to-end rate")
    a = ap.parse_args()
    print(f"onnxruntime {ort.__version__}; median of {a.runs} runs after one warm-up\n")
    print("| model | input | threads | onnxruntime ms | rten ms | rten / ort | tract ms | tract / ort | rten max diff | tract max diff |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for m in a.models:
        sess = ort.InferenceSession(str(m), providers=["CPUExecutionProvider"])
        shape = sess.get_inputs()[0].shape
        h, w = (int(shape[2]), int(shape[3])) if isinstance(shape[2], int) else (640, 640)
        x = fixed_input(h, w)
        for threads in (1, 2):
            t_ort, y = ort_time(m, x, threads, a.runs)
            with tempfile.NamedTemporaryFile(suffix=".bin", delete=False) as f:
                y.astype("<f4").tofile(f.name)
                ref = f.name
            out = subprocess.run([str(SCRATCH), str(m), str(h), str(w), str(threads), str(a.runs), ref],
                                 capture_output=True, text=True)
            rows = {}
            for line in out.stdout.splitlines():
                r = json.loads(line)
                rows[r["runtime"]] = r
            if out.returncode != 0:
                print(f"<!-- {m.name}: {out.stderr.strip().splitlines()[-1] if out.stderr.strip() else out.returncode} -->")
            def cell(rt, key):
                r = rows.get(rt)
                if r is None:
                    return "fails"
                v = r[key]
                return "—" if v is None else (f"{v:.1f}" if key == "median_ms" else f"{v:.1e}")
            ratio = lambda rt: f"{rows[rt]['median_ms'] / t_ort:.2f}×" if rt in rows else "—"
            print(f"| {m.name} | {w}×{h} | {threads} | {t_ort:.1f} | {cell('rten', 'median_ms')} | {ratio('rten')} | "
                  f"{cell('tract', 'median_ms')} | {ratio('tract')} | {cell('rten', 'max_abs_diff_vs_onnxruntime')} | "
                  f"{cell('tract', 'max_abs_diff_vs_onnxruntime')} |")
    if a.frames:
        n = len([p for p in a.frames.iterdir() if p.suffix == ".png"])
        print(f"\n`freightsense detect --frames` on {n} frames of {a.frames}:\n")
        for m in a.models:
            for threads in (1, 2):
                t = time.perf_counter()
                r = subprocess.run([str(ROOT / "target/release/freightsense"), "--threads", str(threads), "detect",
                                    "--model", str(m), "--frames", str(a.frames)], capture_output=True, text=True)
                dt = time.perf_counter() - t
                ok = r.returncode == 0 and len(r.stdout.splitlines()) == n
                print(f"- {m.name}, {threads} thread(s): {n / dt:.1f} frames/s ({dt:.2f} s, model load included)"
                      + ("" if ok else f" — failed: {r.stderr.strip()[:200]}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
