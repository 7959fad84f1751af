"""`freightsense detect` against Ultralytics' own predictor (onnxruntime
inside) on the same ONNX model and the same frames: boxes matched by class
and IoU, the largest corner difference in pixels, scores, and boxes one
found and the other not. The two differ only in the resize (OpenCV's
fixed-point INTER_LINEAR against a float bilinear rounded to bytes).

    cargo build --release
    YOLO_OFFLINE=1 /tmp/yolo/bin/python benches/peers/detect_vs_ultralytics.py MODEL.onnx FRAMES_DIR
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from ultralytics import YOLO

ROOT = Path(__file__).resolve().parents[2]


def iou(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def main() -> int:
    model, frames = Path(sys.argv[1]), Path(sys.argv[2])
    out = subprocess.run([str(ROOT / "target/release/freightsense"), "detect", "--model", str(model), "--frames", str(frames)],
                         capture_output=True, text=True, check=True)
    ours = {l["frame"]: l["detections"] for l in map(json.loads, out.stdout.splitlines())}
    yolo = YOLO(str(model), task="detect")
    corner, score, unmatched, total = [], [], 0, 0
    for png in sorted(frames.glob("*.png")):
        r = yolo.predict(str(png), conf=0.25, iou=0.7, max_det=300, verbose=False)[0]
        names = r.names
        theirs = [(names[int(c)], float(s), [float(v) for v in b]) for b, s, c in
                  zip(r.boxes.xyxy.numpy(), r.boxes.conf.numpy(), r.boxes.cls.numpy())]
        mine = [(d["class"], d["score"], d["bbox_px"]) for d in ours[png.stem]]
        total += len(theirs)
        used = set()
        for cls, s, b in theirs:
            best = max(((iou(b, m[2]), k) for k, m in enumerate(mine) if m[0] == cls and k not in used), default=(0, None))
            if best[0] < 0.5:
                unmatched += 1
                continue
            used.add(best[1])
            corner.append(max(abs(x - y) for x, y in zip(b, mine[best[1]][2])))
            score.append(abs(s - mine[best[1]][1]))
        unmatched += len(mine) - len(used)
    c = np.array(corner)
    print(f"{len(list(frames.glob('*.png')))} frames, {total} Ultralytics boxes, {len(corner)} matched, "
          f"{unmatched} found by one side only")
    print(f"corner difference: median {np.median(c):.3f} px, p95 {np.percentile(c, 95):.3f} px, max {c.max():.3f} px; "
          f"score difference max {max(score):.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
