"""Writes the small ONNX graphs `detect`'s tests load, one per output layout,
and onnxruntime's outputs on a fixed input as the reference the tests
compare rten's against. Run by hand (needs `onnx`, `onnxruntime`, `numpy`):

    /tmp/yolo/bin/python tools/train_detector/make_test_models.py testdata/detect

The graphs are a 4×4 stride-4 convolution of a 32×32 input (64 candidate
cells) read as each layout: `tiny_v8.onnx` `[1, 7, 64]` (opset 12),
`tiny_v5.onnx` `[1, 64, 8]` (opset 18), `tiny_e2e.onnx` `[1, 64, 6]`
(opset 17), `tiny_v8_dynamic.onnx` (input `[1, 3, H, W]` symbolic, opset 13),
`unsupported.onnx` (a `Hardmax`, which rten lacks). Ultralytics metadata
(`names`, `imgsz`, `stride`, `end2end`) is written as its exporter writes it.
With `--trained M.onnx` it also stores onnxruntime's output of that model on
the fixed input (`M.reference.bin`, float32 little-endian) and Ultralytics'
own decoding of it for a 640×360 image (`M.ultralytics.json`).
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

NAMES = "{0: 'basket', 1: 'orange', 2: 'fullbasket'}"


def fixed_input(h: int, w: int) -> np.ndarray:
    """The input the Rust tests build too: ((7c + 3y + 5x) mod 17) / 16."""
    c, y, x = np.meshgrid(np.arange(3), np.arange(h), np.arange(w), indexing="ij")
    return (((7 * c + 3 * y + 5 * x) % 17) / 16.0).astype(np.float32)[None]


def conv_head(channels: int, rng: np.random.Generator, dynamic: bool = False):
    w = rng.normal(0, 0.3, size=(channels, 3, 4, 4)).astype(np.float32)
    b = rng.normal(0, 0.5, size=(channels,)).astype(np.float32)
    dims = [1, 3, "height", "width"] if dynamic else [1, 3, 32, 32]
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, dims)
    inits = [numpy_helper.from_array(w, "w"), numpy_helper.from_array(b, "b")]
    nodes = [helper.make_node("Conv", ["images", "w", "b"], ["conv"], kernel_shape=[4, 4], strides=[4, 4])]
    return inp, inits, nodes


def scaled(name_in: str, name_out: str, scale: list, axis_len: int, channels_first: bool, inits, nodes):
    """Sigmoid, then each channel times its scale (box channels × 32 px)."""
    shape = [1, axis_len, 1] if channels_first else [1, 1, axis_len]
    inits.append(numpy_helper.from_array(np.array(scale, np.float32).reshape(shape), name_out + "_scale"))
    nodes.append(helper.make_node("Sigmoid", [name_in], [name_out + "_sig"]))
    nodes.append(helper.make_node("Mul", [name_out + "_sig", name_out + "_scale"], [name_out]))


def model(nodes, inp, out, inits, opset: int, meta: dict) -> onnx.ModelProto:
    g = helper.make_graph(nodes, "tiny", [inp], [out], inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)], producer_name="freightsense-tests")
    m.ir_version = 8
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(m)
    return m


def meta(end2end: bool = False) -> dict:
    return {"names": NAMES, "imgsz": "[32, 32]", "stride": "32", "task": "detect", "end2end": str(end2end)}


def build(out: Path) -> dict:
    rng = np.random.default_rng(7)
    models = {}
    box = [32.0] * 4

    inp, inits, nodes = conv_head(7, rng)
    inits.append(numpy_helper.from_array(np.array([1, 7, 64], np.int64), "shape"))
    nodes.append(helper.make_node("Reshape", ["conv", "shape"], ["flat"]))
    scaled("flat", "output0", box + [1.0] * 3, 7, True, inits, nodes)
    models["tiny_v8"] = model(nodes, inp, helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 7, 64]), inits, 12, meta())

    inp, inits, nodes = conv_head(8, rng)
    inits.append(numpy_helper.from_array(np.array([1, 8, 64], np.int64), "shape"))
    nodes.append(helper.make_node("Reshape", ["conv", "shape"], ["flat"]))
    nodes.append(helper.make_node("Transpose", ["flat"], ["rows"], perm=[0, 2, 1]))
    scaled("rows", "output0", box + [1.0] * 4, 8, False, inits, nodes)
    models["tiny_v5"] = model(nodes, inp, helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 64, 8]), inits, 18, meta())

    inp, inits, nodes = conv_head(5, rng)
    inits.append(numpy_helper.from_array(np.array([1, 5, 64], np.int64), "shape"))
    nodes.append(helper.make_node("Reshape", ["conv", "shape"], ["flat"]))
    nodes.append(helper.make_node("Transpose", ["flat"], ["rows"], perm=[0, 2, 1]))
    scaled("rows", "boxes", box + [1.0], 5, False, inits, nodes)
    classes = (np.arange(64) % 3).astype(np.float32).reshape(1, 64, 1)
    inits.append(numpy_helper.from_array(classes, "classes"))
    nodes.append(helper.make_node("Concat", ["boxes", "classes"], ["output0"], axis=2))
    models["tiny_e2e"] = model(nodes, inp, helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 64, 6]), inits, 17, meta(True))

    inp, inits, nodes = conv_head(7, rng, dynamic=True)
    inits.append(numpy_helper.from_array(np.array([1, 7, -1], np.int64), "shape"))
    nodes.append(helper.make_node("Reshape", ["conv", "shape"], ["flat"]))
    scaled("flat", "output0", box + [1.0] * 3, 7, True, inits, nodes)
    dyn_meta = dict(meta(), imgsz="[64, 64]")
    models["tiny_v8_dynamic"] = model(nodes, inp, helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 7, "n"]), inits, 13, dyn_meta)

    inp, inits, nodes = conv_head(7, rng)
    nodes.append(helper.make_node("Hardmax", ["conv"], ["output0"], axis=1))
    models["unsupported"] = model(nodes, inp, helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 7, 8, 8]), inits, 13, meta())

    reference = {}
    for name, m in models.items():
        path = out / f"{name}.onnx"
        onnx.save(m, path)
        if name == "unsupported":
            continue
        size = 64 if name.endswith("dynamic") else 32
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        y = sess.run(None, {"images": fixed_input(size, size)})[0]
        reference[name] = {"input": [size, size], "shape": list(y.shape), "output": [float(v) for v in y.ravel()]}
        if name.startswith("tiny_v8"):
            # Ultralytics' decoding of the same output for a 640×360 image.
            reference[name]["ultralytics_640x360"] = ultralytics_boxes(y, (size, size), (360, 640))
    return reference


def ultralytics_boxes(y: np.ndarray, input_hw: tuple, image_hw: tuple) -> list:
    """Ultralytics' own decoding of a YOLOv8-layout output: its NMS at the
    predict defaults, its scale_boxes back to an image of `image_hw`."""
    import torch
    from ultralytics.utils import nms, ops

    det = nms.non_max_suppression(torch.from_numpy(y), conf_thres=0.25, iou_thres=0.7, max_det=300)[0]
    boxes = ops.scale_boxes(input_hw, det[:, :4].clone(), image_hw).numpy()
    return [
        {"bbox": [float(v) for v in b], "score": float(d[4]), "class": int(d[5])}
        for b, d in zip(boxes, det.numpy())
    ]


def trained(path: Path, out: Path) -> None:
    """onnxruntime's output of the trained model on the fixed input, and
    Ultralytics' decoding of that output for a 640×360 image."""
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    shape = sess.get_inputs()[0].shape
    h, w = int(shape[2]), int(shape[3])
    y = sess.run(None, {sess.get_inputs()[0].name: fixed_input(h, w)})[0]
    y.astype("<f4").tofile(out / (path.stem + ".reference.bin"))
    (out / (path.stem + ".ultralytics.json")).write_text(
        json.dumps({"input": [h, w], "shape": list(y.shape), "image": [360, 640],
                    "boxes": ultralytics_boxes(y, (h, w), (360, 640))}, indent=1)
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("--trained", type=Path, nargs="*", default=[])
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    ref = build(a.out)
    (a.out / "tiny_reference.json").write_text(json.dumps(ref))
    for t in a.trained:
        trained(t, a.out)
    print(f"wrote {len(ref)} reference outputs into {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
