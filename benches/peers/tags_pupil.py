#!/usr/bin/env python3
"""tag-pose beside the AprilTag reference C library through pupil-apriltags, on
the same generated scenes, in one run: recall, false positives, corner, position
and rotation errors against the truth, and time per 1280x720 image on one thread.

    python3 -m venv /tmp/peers && /tmp/peers/bin/pip install pupil-apriltags numpy opencv-python-headless
    cargo build --release --examples
    /tmp/peers/bin/python benches/peers/tags_pupil.py [--scenes 100] [--seed 9000] [--camera-pipeline]

`--camera-pipeline` renders the scenes through a colour camera's processing
(mosaic noise, demosaicing, sharpening, JPEG: `synth tags --camera-pipeline`),
whose noise is correlated over a few pixels. The last lines time tag-pose as a
whole process over a frame folder of the scenes (PNG decoding, grey,
detection, second pass, refinement, pose, JSON) against pupil-apriltags'
detector alone on grey images already decoded, one family (tag36h11), on one
thread each and on two (tag-pose: two frames at once; pupil: nthreads=2).

pupil-apriltags detects one family per detector, so it runs once per family
(tagStandard41h12, then tag36h11) and its times are summed; tag-pose detects
both in one pass. tag-pose runs twice: as shipped (its contrast floor scaled to
the image's noise, `--min-contrast auto`) and at the reference library's fixed
floor of 5 grey levels, pupil's own setting, which it cannot change. Poses: pupil with the rig's fx, fy, cx, cy as users pass them
(it knows no distortion, and its corners are 0.5 px off the contract's pixel
convention, which the comparison corrects for its corners but not its poses,
as a user of it gets them); tag sizes per tag from the truth. Its stderr line
"Error, more than one new minima found." is the reference pose solver's own.
"""
import argparse, json, os, subprocess, sys, tempfile, time
import numpy as np, cv2
import pupil_apriltags

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.join(ROOT, "target", "release", "freightsense")
EXAMPLE = os.path.join(ROOT, "target", "release", "examples", "tag_timing")


def quat_to_mat(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def angle_deg(ra, rb):
    c = (np.trace(ra.T @ rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def score(truth, found):
    """Per true tag: found, corner error, position error / distance, rotation error; and false positives."""
    rows, used = [], [False] * len(found)
    for t in truth["tags"]:
        tc = np.array(t["corners_px"])
        best = None
        for i, f in enumerate(found):
            if f["family"] != t["family"] or f["id"] != t["id"]:
                continue
            e = np.abs(np.linalg.norm(np.array(f["corners_px"]) - tc, axis=1)).max()
            if e < 5 and (best is None or e < best[1]):
                best = (i, e)
        row = {"placement": t["placement"], "found": best is not None}
        if best:
            used[best[0]] = True
            f = found[best[0]]
            row["corner"] = best[1]
            if f.get("position_m") is not None:
                d = np.linalg.norm(t["position_m"])
                row["pos"] = np.linalg.norm(np.array(f["position_m"]) - t["position_m"]) / d
                row["rot"] = angle_deg(quat_to_mat(f["rotation_quat_xyzw"]), quat_to_mat(t["rotation_quat_xyzw"]))
        rows.append(row)
    return rows, used.count(False)


def summary(rows, fp, ms):
    def p95(k):
        v = sorted(r[k] for r in rows if k in r)
        return v[min(len(v) - 1, int(np.ceil(0.95 * len(v))) - 1)] if v else float("nan")
    rec = sum(r["found"] for r in rows) / max(1, len(rows))
    flips = sum(1 for r in rows if r.get("rot", 0) > 10)
    return rec, fp, p95("corner"), p95("pos"), p95("rot"), flips, float(np.median(ms))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=9000)
    ap.add_argument("--camera-pipeline", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([BIN, "synth", "tags", "--out", d, "--seed", str(a.seed), "--count", str(a.scenes)]
                       + (["--camera-pipeline"] if a.camera_pipeline else []),
                       check=True, stdout=subprocess.DEVNULL)
        def run_ours(*args):
            out = subprocess.run([EXAMPLE, d, *args], check=True, capture_output=True, text=True).stdout
            return {os.path.basename(o["name"]): o for o in map(json.loads, out.splitlines())}
        both = "tagStandard41h12,tag36h11"
        # tag-pose as shipped (contrast floor from the image's noise), and with
        # the reference library's fixed floor of 5 grey levels: pupil's settings.
        ours = run_ours("3", both, "auto")
        ours5 = run_ours("3", both, "5")
        dets = {f: pupil_apriltags.Detector(families=f, nthreads=1, quad_decimate=1.0, quad_sigma=0.0,
                                            refine_edges=1, decode_sharpening=0.25) for f in ("tagStandard41h12", "tag36h11")}
        sets = {}
        for name in sorted(ours):
            truth = json.load(open(os.path.join(d, name + ".truth.json")))
            rig = json.load(open(os.path.join(d, name + ".rig.json")))["camera"]
            gray = cv2.cvtColor(cv2.imread(os.path.join(d, name + ".rgb.png")), cv2.COLOR_BGR2GRAY)
            sizes = {(t["family"], t["id"]): t["size_m"] for t in truth["tags"]}
            found, times = [], []
            for _ in range(3):
                found, t_ms = [], 0.0
                for fam, det in dets.items():
                    t0 = time.perf_counter()
                    res = det.detect(gray, estimate_tag_pose=True, camera_params=(rig["fx"], rig["fy"], rig["cx"], rig["cy"]), tag_size=1.0)
                    t_ms += (time.perf_counter() - t0) * 1e3
                    for r in res:
                        s = sizes.get((fam, r.tag_id))
                        R = r.pose_R
                        found.append({"family": fam, "id": r.tag_id, "corners_px": (r.corners - 0.5).tolist(),
                                      "position_m": (r.pose_t.ravel() * s).tolist() if s else None, "R": R})
                times.append(t_ms)
            for f in found:
                R = f.pop("R")
                if f["position_m"] is None:
                    continue
                if np.linalg.det(R) < 0:
                    # A reflection, which the reference solver can return: no pose.
                    f["position_m"] = None
                    continue
                rvec = cv2.Rodrigues(R)[0].ravel()
                th = float(np.linalg.norm(rvec))
                axis = rvec / th if th > 1e-12 else np.zeros(3)
                f["rotation_quat_xyzw"] = [*(axis * np.sin(th / 2)).tolist(), float(np.cos(th / 2))]
            hard = truth["hard"] or "none"
            for tool, fl, ms in (("tag-pose", ours[name]["tags"], ours[name]["ms"]),
                                 ("tag-pose, floor 5", ours5[name]["tags"], ours5[name]["ms"]),
                                 ("pupil-apriltags", found, float(np.median(times)))):
                rows, fp = score(truth, fl)
                g = "hard: " + hard if hard != "none" else "no hard case"
                s = sets.setdefault((g, tool), {"rows": [], "fp": 0, "ms": []})
                s["rows"] += rows
                s["fp"] += fp
                s["ms"].append(ms)
                if hard == "none":
                    s = sets.setdefault(("no hard case, standing tags", tool), {"rows": [], "fp": 0, "ms": []})
                    s["rows"] += [r for r in rows if r["placement"] != "floor"]
                    s["ms"].append(ms)
        print(f"seeds {a.seed}..{a.seed + a.scenes}, 1280x720, one thread\n")
        print("| set | tool | tags | recall | false pos. | corner p95 | position p95 | rotation p95 | > 10° off | time per image |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for (g, tool), s in sorted(sets.items()):
            rec, fp, c, p, r, flips, ms = summary(s["rows"], s["fp"], s["ms"])
            print(f"| {g} | {tool} | {len(s['rows'])} | {100 * rec:.1f} % | {fp} | {c:.2f} px | {100 * p:.2f} % | {r:.2f}° | {flips} | {ms:.1f} ms |")
        a_ms = summary(sets[("no hard case", "tag-pose")]["rows"], 0, sets[("no hard case", "tag-pose")]["ms"])[-1]
        b_ms = summary(sets[("no hard case", "pupil-apriltags")]["rows"], 0, sets[("no hard case", "pupil-apriltags")]["ms"])[-1]
        print(f"\ntime ratio pupil-apriltags / tag-pose (median per image, no hard case, both families): {b_ms / a_ms:.2f}x")
        # One family each, the like-for-like detector time.
        ours1 = [o["ms"] for o in run_ours("3", "tag36h11", "auto").values()]
        ours15 = [o["ms"] for o in run_ours("3", "tag36h11", "5").values()]
        det = dets["tag36h11"]
        theirs1 = []
        for name in sorted(ours):
            rig = json.load(open(os.path.join(d, name + ".rig.json")))["camera"]
            gray = cv2.cvtColor(cv2.imread(os.path.join(d, name + ".rgb.png")), cv2.COLOR_BGR2GRAY)
            ts = []
            for _ in range(3):
                t0 = time.perf_counter()
                det.detect(gray, estimate_tag_pose=True, camera_params=(rig["fx"], rig["fy"], rig["cx"], rig["cy"]), tag_size=1.0)
                ts.append((time.perf_counter() - t0) * 1e3)
            theirs1.append(float(np.median(ts)))
        m_ours, m_ours5, m_theirs = float(np.median(ours1)), float(np.median(ours15)), float(np.median(theirs1))
        print(f"tag36h11 only, every scene: tag-pose {m_ours:.1f} ms, pupil-apriltags {m_theirs:.1f} ms per image (median): ratio {m_theirs / m_ours:.2f}x")
        print(f"tag36h11 only, tag-pose at the reference floor of 5: {m_ours5:.1f} ms: ratio {m_theirs / m_ours5:.2f}x")
        # tag-pose as a user runs it: one process over a frame folder.
        frames = os.path.join(d, "frames")
        os.makedirs(frames)
        names = sorted(ours)
        for k, name in enumerate(names):
            os.symlink(os.path.join(d, name + ".rgb.png"), os.path.join(frames, f"{(k + 1) * 33_333_333:012d}.png"))
        os.symlink(os.path.join(d, names[0] + ".rig.json"), os.path.join(frames, "rig.json"))
        grays = [cv2.cvtColor(cv2.imread(os.path.join(d, n + ".rgb.png")), cv2.COLOR_BGR2GRAY) for n in names]
        for threads in (1, 2):
            walls = []
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run([BIN, "tag-pose", "--frames", frames, "--tag-size", "0.1", "--family", "tag36h11"],
                               check=True, stdout=subprocess.DEVNULL, env={**os.environ, "RAYON_NUM_THREADS": str(threads)})
                walls.append((time.perf_counter() - t0) * 1e3 / len(names))
            det = pupil_apriltags.Detector(families="tag36h11", nthreads=threads, quad_decimate=1.0, quad_sigma=0.0,
                                           refine_edges=1, decode_sharpening=0.25)
            theirs = []
            for _ in range(3):
                t_ms = 0.0
                for g in grays:
                    t0 = time.perf_counter()
                    det.detect(g)
                    t_ms += (time.perf_counter() - t0) * 1e3
                theirs.append(t_ms / len(grays))
            m_ours, m_theirs = min(walls), min(theirs)
            print(f"tag36h11, {threads} thread(s): tag-pose --frames {m_ours:.1f} ms per image (whole process), "
                  f"pupil-apriltags detect {m_theirs:.1f} ms: ratio {m_theirs / m_ours:.2f}x")


if __name__ == "__main__":
    sys.exit(main())
