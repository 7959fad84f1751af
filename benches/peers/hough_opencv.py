#!/usr/bin/env python3
"""hough-angle's kernels against OpenCV's, side by side in one run.

For each generated 1280x720 scene (one box), the ROI is the box's projected
bounds as `hough-angle --roi-from` computes it. Alternating, one thread each:
  * freightsense: Canny (colour gradient, sub-pixel) + standard Hough (rho 1 px,
    theta 1 deg) + peak/segment refinement over the whole ROI, timed inside the
    process by `examples/hough_timing.rs`; and the image
    path as `hough-angle --roi-from` runs it (Canny, only edge pixels near the
    cloud's projected outline voting, Hough, side matching, top-plane mapping);
  * OpenCV: cv2.cvtColor to grey + cv2.Canny (freightsense's thresholds scaled
    to Sobel-3 units, L2 gradient) + cv2.HoughLines (rho 1 px, theta 1 deg);
each side in three alternating rounds of 21 runs, the best round's median
(this shared VM's noise comes in bursts), and prints both and their ratio.

Setup (once): python3 -m venv /tmp/peers && /tmp/peers/bin/pip install opencv-python-headless numpy
Run:   cargo build --release --examples && /tmp/peers/bin/python benches/peers/hough_opencv.py [--scenes N]
"""
import argparse, json, os, statistics, subprocess, sys, tempfile, time

os.environ.setdefault("OMP_NUM_THREADS", "1")
import cv2  # noqa: E402
import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
BIN = os.path.join(ROOT, "target", "release", "freightsense")
TIMING = os.path.join(ROOT, "target", "release", "examples", "hough_timing")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=5000)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    ratios, run_ratios = [], []
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([BIN, "synth", "boxes", "--out", d, "--seed", str(a.seed), "--count", str(a.scenes), "--max-boxes", "1"],
                       check=True, stdout=subprocess.DEVNULL)
        for k in range(a.scenes):
            name = os.path.join(d, f"boxes_{a.seed + k:04d}")
            obb = subprocess.run([BIN, "cloud-obb", "--depth", name + ".depth.png", "--rig", name + ".rig.json"],
                                 check=True, capture_output=True).stdout
            h = json.loads(subprocess.run([BIN, "hough-angle", "--rgb", name + ".rgb.png", "--rig", name + ".rig.json",
                                           "--roi-from", "-"], input=obb, check=True, capture_output=True).stdout)
            u, v, w, hh = h["roi_px"]
            r = {"u": u, "v": v, "w": w, "h": hh}
            low, high = h["canny_low_grey_per_px"], h["canny_high_grey_per_px"]
            obb_file = name + ".obb.json"
            with open(obb_file, "wb") as f:
                f.write(obb)
            img = cv2.imread(name + ".rgb.png")
            roi = img[r["v"]:r["v"] + r["h"], r["u"]:r["u"] + r["w"]]
            # Three alternating rounds of 21 runs each side; the best round's
            # median of each (this shared VM's noise comes in bursts).
            fs_rounds, run_rounds, cv_rounds = [], [], []
            for _ in range(3):
                out = subprocess.run([TIMING, name + ".rgb.png", f"{r['u']},{r['v']},{r['w']},{r['h']}", "21",
                                      name + ".rig.json", obb_file], check=True, capture_output=True, text=True).stdout.split()
                fs_rounds.append(float(out[0]) + float(out[1]))
                run_rounds.append(float(out[4]))
                times = []
                for _ in range(21):
                    t0 = time.perf_counter()
                    grey = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
                    # freightsense's thresholds are in grey levels per pixel; Sobel-3 gains 8.
                    edges = cv2.Canny(grey, 8 * low, 8 * high, L2gradient=True)
                    lines = cv2.HoughLines(edges, 1, np.pi / 180, 20)
                    times.append((time.perf_counter() - t0) * 1e3)
                cv_rounds.append(statistics.median(times))
            fs_ms, run_ms, cv_ms = min(fs_rounds), min(run_rounds), min(cv_rounds)
            ratios.append(cv_ms / fs_ms)
            run_ratios.append(cv_ms / run_ms)
            print(f"scene {a.seed + k}: roi {r['w']}x{r['h']}  freightsense {fs_ms:6.2f} ms ({out[2]} edge px, {out[3]} lines)  "
                  f"OpenCV {cv_ms:6.2f} ms ({int(np.count_nonzero(edges))} edge px, {0 if lines is None else len(lines)} lines)  "
                  f"OpenCV/freightsense {cv_ms / fs_ms:4.2f}; as hough-angle runs it {run_ms:6.2f} ms, {cv_ms / run_ms:4.2f}",
                  flush=True)
    print(f"\n{len(ratios)} scenes, one thread each: OpenCV/freightsense time ratio median {statistics.median(ratios):.2f}, "
          f"min {min(ratios):.2f}; as hough-angle runs it (outline band, side matching, plane mapping) median "
          f"{statistics.median(run_ratios):.2f}, min {min(run_ratios):.2f} (above 1: freightsense faster)")


if __name__ == "__main__":
    sys.exit(main())
