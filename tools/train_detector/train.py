"""Trains the small detector `detect` is tested with, on generated trailer
scenes, and exports it to ONNX. Run by hand; nothing here runs in CI.

    python3 -m venv /tmp/yolo && /tmp/yolo/bin/pip install ultralytics onnx onnxruntime onnxslim
    cargo run --release --example detector_dataset -- train /tmp/ds/train 600
    cargo run --release --example detector_dataset -- val /tmp/ds/val 60
    YOLO_OFFLINE=1 /tmp/yolo/bin/python tools/train_detector/train.py /tmp/ds --epochs 40 --out testdata/detect

The network is Ultralytics' YOLOv8n built from its bundled yaml (no
pretrained weights are downloaded), trained from scratch at 320 px on the
CPU with `amp=False` (the AMP check would fetch a model). The exports are
`trailer_v8n_320.onnx` (static 1×3×320×320, opset 17) and
`trailer_v8n_640.onnx` (the same weights at 640 for the speed figures).
"""

import argparse
import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("YOLO_OFFLINE", "1")

import torch  # noqa: E402
from ultralytics import YOLO  # noqa: E402

CLASSES = ["basket", "orange", "fullbasket"]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path, help="folder with train/ and val/ from examples/detector_dataset")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--imgsz", type=int, default=320)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("testdata/detect"))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    data = a.data.resolve()
    yaml = data / "trailer.yaml"
    yaml.write_text(
        f"path: {data}\ntrain: train/images\nval: val/images\nnames:\n"
        + "".join(f"  {i}: {n}\n" for i, n in enumerate(CLASSES))
    )
    model = YOLO("yolov8n.yaml")
    model.train(
        data=str(yaml), epochs=a.epochs, imgsz=a.imgsz, batch=a.batch, device="cpu", workers=a.threads,
        amp=False, plots=False, seed=a.seed, deterministic=True, project=str(data / "runs"), name="v8n",
        exist_ok=True, fliplr=0.5, mosaic=1.0, close_mosaic=5, patience=100, verbose=False,
    )
    best = data / "runs" / "v8n" / "weights" / "best.pt"
    a.out.mkdir(parents=True, exist_ok=True)
    for size in (320, 640):
        trained = YOLO(str(best))
        path = Path(trained.export(format="onnx", imgsz=size, opset=17, simplify=True, dynamic=False))
        shutil.move(str(path), a.out / f"trailer_v8n_{size}.onnx")
    print(f"wrote {a.out}/trailer_v8n_320.onnx and trailer_v8n_640.onnx from {best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
