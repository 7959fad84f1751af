//! Batches over recordings and frame folders: `cloud-obb --mcap/--frames` on
//! the real RGB-D MCAP and on generated conveyor runs against their truth,
//! the time window, a bad message, a damaged file and a CameraInfo of
//! another size.

use crate::common::{arg, assert_fails, run};
use freightsense::io::mcap as topics;
use freightsense::io::mcap_write::McapWriter;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions};
use serde_json::Value;
use std::path::{Path, PathBuf};

const REAL: &str = "mcap/pcl_box_floor_rgbd.mcap";
const REAL_FRAMES: [&str; 3] =
    ["frame_20121214T142255.814212", "frame_20121214T142256.068683", "frame_20121214T142256.332395"];

fn lines(stdout: &str) -> Vec<Value> {
    stdout.lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"))).collect()
}

/// The box fields a user reads, to compare two runs exactly.
fn pose(v: &Value) -> Value {
    serde_json::json!([v["yaw_deg"], v["center_m"], v["size_m"], v["points_used"]])
}

#[test]
fn the_real_recording_gives_what_its_files_give() {
    let r = run(&["cloud-obb", "--mcap", &arg(REAL), "--rig", &arg("real/box_floor/rig.json")], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 3, "three aligned depth frames");
    let stamps = [1_355_494_975_814_212_000u64, 1_355_494_976_068_683_000, 1_355_494_976_332_395_000];
    for ((j, name), t) in out.iter().zip(REAL_FRAMES).zip(stamps) {
        assert_eq!(j["schema"], "freightsense.cloud-obb.v1");
        assert_eq!((j["frame"].as_str().unwrap(), j["timestamp_ns"].as_u64().unwrap()), (t.to_string().as_str(), t));
        let png = arg(&format!("real/box_floor/{name}_depth.png"));
        let single = run(&["cloud-obb", "--depth", &png, "--rig", &arg("real/box_floor/rig.json")], None);
        assert_eq!(pose(j), pose(&single.json()), "{name}: the recording's depth is the PNG's");
    }
    // The PointCloud2 (first frame only) is the PLY the PCL frames ship.
    let topic = topics::DEFAULT_POINTS_TOPIC;
    let r = run(&["cloud-obb", "--mcap", &arg(REAL), "--topic", topic], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 1);
    let ply = run(&["cloud-obb", "--ply", &arg(&format!("real/box_floor/{}.ply", REAL_FRAMES[0]))], None);
    assert_eq!(pose(&out[0]), pose(&ply.json()));
    assert_eq!(out[0]["input"]["topic"], topic);
}

#[test]
fn an_unknown_topic_lists_the_ones_there_are() {
    let r = run(&["cloud-obb", "--mcap", &arg(REAL), "--topic", "/camera/depth"], None);
    assert_fails(
        &r,
        2,
        &["pcl_box_floor_rgbd.mcap", "/camera/depth", "/camera/camera/aligned_depth_to_color/image_raw"],
    );
}

/// A generated conveyor run through the synth command: folder and recording.
fn conveyor(dir: &Path, frames: usize) -> PathBuf {
    conveyor_at(dir, frames, (424, 240))
}

/// [`conveyor`] at another image size.
fn conveyor_at(dir: &Path, frames: usize, size: (u32, u32)) -> PathBuf {
    conveyor_with(dir, frames, size, &[])
}

/// [`conveyor_at`] with more `synth` flags.
fn conveyor_with(dir: &Path, frames: usize, (width, height): (u32, u32), extra: &[&str]) -> PathBuf {
    let (w, h, n) = (width.to_string(), height.to_string(), frames.to_string());
    let mut args = vec![
        "synth",
        "conveyor-run",
        "--out",
        dir.to_str().unwrap(),
        "--seed",
        "3",
        "--width",
        &w,
        "--height",
        &h,
        "--max-frames",
        &n,
        "--points-stride",
        "1",
    ];
    args.extend(extra);
    let r = run(&args, None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    dir.join("conveyor_run_0003")
}

fn truth(run_dir: &Path) -> Vec<Value> {
    lines(&std::fs::read_to_string(run_dir.join("truth.jsonl")).unwrap())
}

/// Yaw difference on the box's symmetry (180°, or 90° for a square one), degrees.
fn yaw_error(a: f64, b: f64, period: f64) -> f64 {
    let d = (a - b).rem_euclid(period);
    d.min(period - d)
}

#[test]
fn a_conveyor_run_is_measured_frame_by_frame_against_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 5);
    let mcap = run_dir.join("recording.mcap");
    let rig = run_dir.join("rig.json");
    let by_mcap = run(&["cloud-obb", "--mcap", mcap.to_str().unwrap(), "--rig", rig.to_str().unwrap()], None);
    let by_folder = run(&["cloud-obb", "--frames", run_dir.to_str().unwrap()], None);
    let by_points = run(
        &[
            "cloud-obb",
            "--mcap",
            mcap.to_str().unwrap(),
            "--rig",
            rig.to_str().unwrap(),
            "--topic",
            topics::DEFAULT_POINTS_TOPIC,
        ],
        None,
    );
    for r in [&by_mcap, &by_folder, &by_points] {
        assert_eq!(r.code, 0, "{}", r.stderr);
    }
    let (m, f, p) = (lines(&by_mcap.stdout), lines(&by_folder.stdout), lines(&by_points.stdout));
    let truth = truth(&run_dir);
    assert_eq!((m.len(), f.len(), p.len()), (5, 5, 5));
    for (((m, f), p), t) in m.iter().zip(&f).zip(&p).zip(&truth) {
        assert_eq!((&m["frame"], &m["timestamp_ns"]), (&t["frame"], &t["timestamp_ns"]));
        assert_eq!((&f["frame"], &f["timestamp_ns"]), (&t["frame"], &t["timestamp_ns"]));
        assert_eq!(pose(m), pose(f), "frame {}: the recording and the folder hold the same frame", t["frame"]);
        assert_eq!(m["pose_frame"], "platform");
        // Every true box is found, at the accuracy the single-frame tests hold.
        for b in t["boxes"].as_array().unwrap() {
            let c: Vec<f64> = b["center_m"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            for out in [m, p] {
                let found = out["boxes"].as_array().unwrap().iter().find(|o| {
                    let oc = o["center_m"].as_array().unwrap();
                    (oc[0].as_f64().unwrap() - c[0]).hypot(oc[1].as_f64().unwrap() - c[1]) < 0.02
                });
                let o = found.unwrap_or_else(|| panic!("frame {}: no box found at {c:?}", t["frame"]));
                let period = if o["square"] == true { 90.0 } else { 180.0 };
                let e = yaw_error(o["yaw_deg"].as_f64().unwrap(), b["yaw_deg"].as_f64().unwrap(), period);
                assert!(e < 1.0, "frame {}: yaw off by {e}°", t["frame"]);
                let (os, ts) = (o["size_m"].as_array().unwrap(), b["size_m"].as_array().unwrap());
                for k in 0..3 {
                    let d = (os[k].as_f64().unwrap() - ts[k].as_f64().unwrap()).abs();
                    assert!(d < 0.01, "frame {}: size {k} off by {d} m", t["frame"]);
                }
            }
        }
    }

    // The time window and the stride: frames at 0.1 s steps from 1.0 s.
    let window = |extra: &[&str]| {
        let mut args = vec!["cloud-obb", "--mcap", mcap.to_str().unwrap(), "--rig", rig.to_str().unwrap()];
        args.extend_from_slice(extra);
        let r = run(&args, None);
        assert_eq!(r.code, 0, "{}", r.stderr);
        lines(&r.stdout).iter().map(|j| j["timestamp_ns"].as_u64().unwrap()).collect::<Vec<_>>()
    };
    assert_eq!(window(&["--every", "2"]), [1_000_000_000, 1_200_000_000, 1_400_000_000]);
    assert_eq!(window(&["--start", "0.15", "--end", "0.35"]), [1_200_000_000, 1_300_000_000]);
    let r = run(&["cloud-obb", "--frames", run_dir.to_str().unwrap(), "--start", "0.3", "--every", "2"], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let t: Vec<u64> = lines(&r.stdout).iter().map(|j| j["timestamp_ns"].as_u64().unwrap()).collect();
    assert_eq!(t, [1_300_000_000]);
    let r = run(&["cloud-obb", "--mcap", mcap.to_str().unwrap(), "--start", "0.4", "--end", "0.1"], None);
    assert_fails(&r, 2, &["--end", "before --start"]);
    let r = run(&["cloud-obb", "--mcap", mcap.to_str().unwrap(), "--rig", rig.to_str().unwrap(), "--start", "9"], None);
    assert_fails(&r, 2, &["recording.mcap", "no message inside --start/--end"]);
}

/// A recording with a bad message in the middle, written here.
fn recording_with_a_bad_frame(path: &Path, camera_size: Option<(u32, u32)>) -> Vec<BoxScene> {
    let opts = BoxSceneOptions { width: 424, height: 240, box_count: (1, 1), ..Default::default() };
    let scenes = BoxScene::conveyor_run(5, 3, &opts);
    let mut w = McapWriter::create(path).unwrap();
    let mut cam = scenes[0].camera;
    if let Some((width, height)) = camera_size {
        (cam.width, cam.height) = (width, height);
    }
    for (k, s) in scenes.iter().enumerate() {
        let t = 1_000 + k as u64;
        let (rgb, depth) = s.render(&D455Noise::default());
        w.camera_info("/camera/camera/aligned_depth_to_color/camera_info", t, "cam", &cam).unwrap();
        if k == 1 {
            // A colour image where the depth should be.
            w.colour(topics::DEFAULT_DEPTH_TOPIC, t, "cam", &rgb).unwrap();
        } else {
            w.depth(topics::DEFAULT_DEPTH_TOPIC, t, "cam", &depth).unwrap();
        }
    }
    w.finish().unwrap();
    scenes
}

#[test]
fn a_bad_message_is_an_error_record_and_the_rest_is_measured() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.mcap");
    let scenes = recording_with_a_bad_frame(&p, None);
    // The intrinsics come from the depth topic's CameraInfo.
    let r = run(&["cloud-obb", "--mcap", p.to_str().unwrap()], None);
    assert_eq!(r.code, 1, "a failed frame makes the batch exit 1: {}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 3, "no frame is lost");
    assert_eq!(out[1]["frame"], "1001");
    assert_eq!(out[1]["error"]["kind"], "bad_input");
    let msg = out[1]["error"]["message"].as_str().unwrap();
    assert!(msg.contains("bad.mcap@1001") && msg.contains("depth encoding `rgb8`"), "{msg}");
    for k in [0, 2] {
        assert!(out[k]["error"].is_null(), "{}", out[k]);
        let yaw = out[k]["size_m"][0].as_f64().unwrap();
        assert!((yaw - scenes[k].boxes[0].size_m[0]).abs() < 0.01, "frame {k}: long side {yaw}");
    }
    assert!(r.stderr.contains("frame 1001") && r.stderr.contains("1 of 3 frames failed"), "{}", r.stderr);
}

#[test]
fn a_camera_info_of_another_size_fails_each_frame_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("info.mcap");
    recording_with_a_bad_frame(&p, Some((640, 480)));
    let r = run(&["cloud-obb", "--mcap", p.to_str().unwrap()], None);
    assert_eq!(r.code, 1, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 3);
    let msg = out[0]["error"]["message"].as_str().unwrap();
    assert!(msg.contains("info.mcap@1000") && msg.contains("424×240") && msg.contains("640×480"), "{msg}");
}

#[test]
fn a_truncated_recording_reports_the_frames_before_the_damage() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 4);
    let bytes = std::fs::read(run_dir.join("recording.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    // Cut inside a chunk: the summary and the frames after the cut are gone.
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let rig = run_dir.join("rig.json");
    let r = run(&["cloud-obb", "--mcap", cut.to_str().unwrap(), "--rig", rig.to_str().unwrap()], None);
    assert_eq!(r.code, 2, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert!(!out.is_empty() && out.len() < 4, "the frames before the damage: {}", out.len());
    let truth = truth(&run_dir);
    for (o, t) in out.iter().zip(&truth) {
        assert_eq!(o["frame"], t["frame"]);
        assert!(o["error"].is_null(), "{o}");
    }
    let last = r.stderr.lines().last().unwrap();
    assert!(last.contains("cut.mcap") && last.contains("damaged after"), "{}", r.stderr);
    let wrong = dir.path().join("wrong.mcap");
    std::fs::write(&wrong, b"not an mcap file at all").unwrap();
    let r = run(&["cloud-obb", "--mcap", wrong.to_str().unwrap()], None);
    assert_fails(&r, 2, &["wrong.mcap", "no MCAP magic"]);
}

#[test]
fn fuse_pairs_colour_with_depth_in_the_real_recording_and_a_conveyor_run() {
    let rig = arg("real/box_floor/rig.json");
    let r = run(&["fuse", "--mcap", &arg(REAL), "--rig", &rig], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 3);
    for (j, name) in out.iter().zip(REAL_FRAMES) {
        let rgb = arg(&format!("real/box_floor/{name}_rgb.png"));
        let depth = arg(&format!("real/box_floor/{name}_depth.png"));
        let single = run(&["fuse", "--rgb", &rgb, "--depth", &depth, "--rig", &rig], None);
        assert_eq!(single.code, 0, "{}", single.stderr);
        let s = single.json();
        assert_eq!((&j["yaw_deg"], &j["source"]), (&s["yaw_deg"], &s["source"]), "{name}");
        assert_eq!(j["input"]["depth_timestamp_ns"], j["timestamp_ns"]);
    }

    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 4);
    let mcap = run_dir.join("recording.mcap");
    let rig = run_dir.join("rig.json");
    let drawn = dir.path().join("drawn.mcap");
    let by_mcap = run(
        &[
            "fuse",
            "--mcap",
            mcap.to_str().unwrap(),
            "--rig",
            rig.to_str().unwrap(),
            "--out-mcap",
            drawn.to_str().unwrap(),
        ],
        None,
    );
    let by_folder = run(&["fuse", "--frames", run_dir.to_str().unwrap()], None);
    assert_eq!((by_mcap.code, by_folder.code), (0, 0), "{}{}", by_mcap.stderr, by_folder.stderr);
    let (m, f) = (lines(&by_mcap.stdout), lines(&by_folder.stdout));
    assert_eq!((m.len(), f.len()), (4, 4));
    for ((m, f), t) in m.iter().zip(&f).zip(truth(&run_dir)) {
        assert_eq!((&m["frame"], &f["frame"]), (&t["frame"], &t["frame"]));
        assert_eq!(pose(m)[0], pose(f)[0], "the recording and the folder fuse alike");
        let b = &t["boxes"][0];
        let found = m["boxes"].as_array().unwrap().iter().find(|o| {
            let (oc, tc) = (o["center_m"].as_array().unwrap(), b["center_m"].as_array().unwrap());
            (oc[0].as_f64().unwrap() - tc[0].as_f64().unwrap()).hypot(oc[1].as_f64().unwrap() - tc[1].as_f64().unwrap())
                < 0.02
        });
        let o = found.unwrap_or_else(|| panic!("frame {}: the true box is not found", t["frame"]));
        let period = if o["square"] == true { 90.0 } else { 180.0 };
        let e = yaw_error(o["yaw_deg"].as_f64().unwrap(), b["yaw_deg"].as_f64().unwrap(), period);
        assert!(e < 0.5, "frame {}: fused yaw off by {e}°", t["frame"]);
    }
    // Each fused box is outlined on the colour image (twelve edges) and labelled with its yaw.
    let a = annotations(&drawn, "fuse");
    assert_eq!(a.len(), 4);
    for ((t, a), m) in a.iter().zip(&m) {
        assert_eq!(Some(*t), m["timestamp_ns"].as_u64());
        let boxes = m["boxes"].as_array().unwrap();
        let texts: Vec<&str> = a["texts"].as_array().unwrap().iter().map(|x| x["text"].as_str().unwrap()).collect();
        let want: Vec<String> = boxes.iter().map(|b| format!("{:.1}°", b["yaw_deg"].as_f64().unwrap())).collect();
        assert_eq!(texts, want);
        assert_eq!(a["points"].as_array().unwrap().len(), boxes.len());
    }
}

/// The `foxglove.ImageAnnotations` of a results recording, with their log times.
fn annotations(path: &Path, subcommand: &str) -> Vec<(u64, Value)> {
    let bytes = std::fs::read(path).unwrap();
    let topic = format!("/freightsense/{subcommand}/annotations");
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == topic)
        .map(|m| {
            assert_eq!(m.channel.schema.as_ref().unwrap().name, "foxglove.ImageAnnotations");
            (m.log_time, serde_json::from_slice(&m.data).unwrap())
        })
        .collect()
}

#[test]
fn fuse_reports_a_colour_frame_without_depth_and_keeps_the_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("sync.mcap");
    let opts = BoxSceneOptions { width: 424, height: 240, box_count: (1, 1), ..Default::default() };
    let scenes = BoxScene::conveyor_run(9, 3, &opts);
    {
        let mut w = McapWriter::create(&p).unwrap();
        for (k, s) in scenes.iter().enumerate() {
            let t = 1_000_000_000 + k as u64 * 100_000_000;
            let (rgb, depth) = s.render(&D455Noise::default());
            w.colour(topics::DEFAULT_COLOUR_TOPIC, t, "cam", &rgb).unwrap();
            match k {
                0 => w.depth(topics::DEFAULT_DEPTH_TOPIC, t, "cam", &depth).unwrap(),
                // 15 ms late: within the default 20 ms.
                1 => w.depth(topics::DEFAULT_DEPTH_TOPIC, t + 15_000_000, "cam", &depth).unwrap(),
                _ => {} // no depth at all
            }
        }
        w.finish().unwrap();
    }
    let rig = dir.path().join("rig.json");
    std::fs::write(&rig, scenes[0].rig().to_json().to_string()).unwrap();
    let fuse = |extra: &[&str]| {
        let mut args = vec!["fuse", "--mcap", p.to_str().unwrap(), "--rig", rig.to_str().unwrap()];
        args.extend_from_slice(extra);
        run(&args, None)
    };
    let r = fuse(&[]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 3, "every colour frame has its line");
    assert!(out[0]["error"].is_null() && out[1]["error"].is_null(), "{}", r.stdout);
    assert_eq!(out[1]["input"]["depth_timestamp_ns"], 1_115_000_000u64);
    assert_eq!(out[2]["error"]["kind"], "unpaired");
    assert!(out[2]["error"]["message"].as_str().unwrap().contains("no depth frame within 20 ms"));
    for k in [0, 1] {
        let e = yaw_error(out[k]["yaw_deg"].as_f64().unwrap(), scenes[k].boxes[0].yaw_deg, 180.0);
        assert!(e < 0.5 || out[k]["square"] == true, "frame {k}: yaw off by {e}°");
    }
    let r = fuse(&["--sync-tolerance-ms", "10"]);
    let out = lines(&r.stdout);
    assert_eq!(
        (out[1]["error"]["kind"].as_str(), out[2]["error"]["kind"].as_str()),
        (Some("unpaired"), Some("unpaired"))
    );
    assert!(r.stderr.contains("2 of 3 frames failed"), "{}", r.stderr);
}

#[test]
fn a_recorded_loading_run_gives_what_its_frame_folder_gives() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let r = run(&["synth", "trailer-run", "--out", out, "--seed", "6000", "--width", "424", "--height", "240"], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let run_dir = dir.path().join("trailer_run_6000");
    let frames = freightsense::io::frames::list_frames(&run_dir, "frames.txt").unwrap();
    // The run recorded as a camera would: depth messages at the frames' times.
    let mcap = dir.path().join("run.mcap");
    let mut w = McapWriter::create(&mcap).unwrap();
    for f in &frames {
        let depth = freightsense::io::image::load_depth(&f.path, 0.001).unwrap();
        w.depth(topics::DEFAULT_DEPTH_TOPIC, f.timestamp_ns.unwrap(), "cam", &depth).unwrap();
    }
    w.finish().unwrap();
    let (rig, dets) = (run_dir.join("rig.json"), run_dir.join("detections.jsonl"));
    let by_folder =
        run(&["height-layers", "--frames", run_dir.to_str().unwrap(), "--detections", dets.to_str().unwrap()], None);
    let by_mcap = run(
        &[
            "height-layers",
            "--mcap",
            mcap.to_str().unwrap(),
            "--rig",
            rig.to_str().unwrap(),
            "--detections",
            dets.to_str().unwrap(),
            "--out-mcap",
            dir.path().join("drawn.mcap").to_str().unwrap(),
        ],
        None,
    );
    assert_eq!((by_folder.code, by_mcap.code), (0, 0), "{}{}", by_folder.stderr, by_mcap.stderr);
    let (f, m) = (lines(&by_folder.stdout), lines(&by_mcap.stdout));
    assert_eq!(f.len(), frames.len());
    assert_eq!(m.len(), frames.len());
    for (f, m) in f.iter().zip(&m) {
        assert_eq!((&f["frame"], &f["timestamp_ns"]), (&m["frame"], &m["timestamp_ns"]));
        for k in ["load_volume_m3", "layers_full", "seen_baskets_per_layer"] {
            assert_eq!(f[k], m[k], "frame {}: {k}", f["frame"]);
        }
        let heights =
            |v: &Value| v["detections"].as_array().unwrap().iter().map(|d| d["height_m"].clone()).collect::<Vec<_>>();
        assert_eq!(heights(f), heights(m), "frame {}", f["frame"]);
    }
    // Each detection's box is drawn where the detector put it, labelled with its height and layer.
    let drawn = annotations(&dir.path().join("drawn.mcap"), "height-layers");
    assert_eq!(drawn.len(), frames.len());
    for ((_, a), m) in drawn.iter().zip(&m) {
        let dets = m["detections"].as_array().unwrap();
        let (rects, texts) = (a["points"].as_array().unwrap(), a["texts"].as_array().unwrap());
        assert_eq!((rects.len(), texts.len()), (dets.len(), dets.len()));
        for ((r, t), d) in rects.iter().zip(texts).zip(dets) {
            let b: Vec<f64> = d["bbox_px"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            assert_eq!(r["points"][0], serde_json::json!({"x": b[0] + 0.5, "y": b[1] + 0.5}));
            assert_eq!(r["points"][2], serde_json::json!({"x": b[2] + 0.5, "y": b[3] + 0.5}));
            if let (Some(h), Some(l)) = (d["height_m"].as_f64(), d["layer"].as_u64()) {
                assert!(t["text"].as_str().unwrap().ends_with(&format!("{h:.2} m L{l}")), "{t}");
            }
        }
    }
    // The load at the end is the run's truth.
    let truth = lines(&std::fs::read_to_string(run_dir.join("truth.jsonl")).unwrap());
    let last = truth.last().unwrap();
    let v = m.last().unwrap()["load_volume_m3"].as_f64().unwrap();
    let want = last["load_volume_m3"].as_f64().unwrap();
    assert!((v - want).abs() < 1e-9, "load {v} m³, truth {want} m³");
}

#[test]
fn hough_angle_takes_a_cloud_obb_batch_frame_by_frame() {
    let dir = tempfile::tempdir().unwrap();
    // The image path wants the D455's 848×480 at least; at 424×240 some tops show no edge.
    let run_dir = conveyor_at(dir.path(), 3, (848, 480));
    let (d, rig) = (run_dir.to_str().unwrap(), run_dir.join("rig.json"));
    let obb = run(&["cloud-obb", "--frames", d], None);
    assert_eq!(obb.code, 0, "{}", obb.stderr);
    let by_folder = run(&["hough-angle", "--frames", d, "--roi-from", "-"], Some(obb.stdout.as_bytes()));
    let mcap = run_dir.join("recording.mcap");
    let drawn = dir.path().join("drawn.mcap");
    let by_mcap = run(
        &[
            "hough-angle",
            "--mcap",
            mcap.to_str().unwrap(),
            "--rig",
            rig.to_str().unwrap(),
            "--roi-from",
            "-",
            "--out-mcap",
            drawn.to_str().unwrap(),
        ],
        Some(obb.stdout.as_bytes()),
    );
    assert_eq!((by_folder.code, by_mcap.code), (0, 0), "{}{}", by_folder.stderr, by_mcap.stderr);
    let (f, m) = (lines(&by_folder.stdout), lines(&by_mcap.stdout));
    assert_eq!((f.len(), m.len()), (3, 3));
    // Each region (the first is the top level's) is outlined, its lines' segments drawn, and the yaw written above it.
    let drawn = annotations(&drawn, "hough-angle");
    assert_eq!(drawn.len(), 3);
    for ((_, a), m) in drawn.iter().zip(&m) {
        let roi: Vec<f64> = m["roi_px"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(a["points"][0]["points"][0], serde_json::json!({"x": roi[0], "y": roi[1]}));
        assert_eq!(a["points"][0]["points"][2], serde_json::json!({"x": roi[0] + roi[2], "y": roi[1] + roi[3]}));
        assert_eq!(a["texts"][0]["text"], format!("yaw {:.1}°", m["yaw_deg"].as_f64().unwrap()));
        let regions = m["boxes"].as_array().unwrap();
        let drawn_lines: usize = regions.iter().map(|b| 1 + b["lines"].as_array().unwrap().len()).sum();
        assert_eq!(
            (a["points"].as_array().unwrap().len(), a["texts"].as_array().unwrap().len()),
            (drawn_lines, regions.len())
        );
    }
    for ((f, m), (o, t)) in f.iter().zip(&m).zip(lines(&obb.stdout).iter().zip(truth(&run_dir))) {
        assert_eq!((&f["frame"], &m["frame"]), (&t["frame"], &t["frame"]));
        assert_eq!(f["yaw_deg"], m["yaw_deg"], "the folder's and the recording's frame agree");
        // The same frame alone, with its own cloud-obb result as a file.
        let one = dir.path().join("obb.json");
        std::fs::write(&one, o.to_string()).unwrap();
        let png = run_dir.join(format!("{}.png", t["frame"].as_str().unwrap()));
        let single = run(
            &[
                "hough-angle",
                "--rgb",
                png.to_str().unwrap(),
                "--rig",
                rig.to_str().unwrap(),
                "--roi-from",
                one.to_str().unwrap(),
            ],
            None,
        );
        assert_eq!(single.code, 0, "{}", single.stderr);
        assert_eq!(f["yaw_deg"], single.json()["yaw_deg"]);
    }
    let r =
        run(&["hough-angle", "--frames", d, "--roi-from", "-"], Some(b"{\"schema\":\"freightsense.cloud-obb.v1\"}"));
    assert_fails(&r, 2, &["<stdin>", "needs its `frame`"]);
}

#[test]
fn out_mcap_holds_every_result_at_its_frame_time() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results.mcap");
    let rig = arg("real/box_floor/rig.json");
    let r = run(&["cloud-obb", "--mcap", &arg(REAL), "--rig", &rig, "--out-mcap", out.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let printed = lines(&r.stdout);
    let bytes = std::fs::read(&out).unwrap();
    let mut got = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        if m.channel.topic != "/freightsense/cloud-obb" {
            continue; // The annotations, checked against the truth in the test below.
        }
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!((schema.name.as_str(), schema.encoding.as_str()), ("freightsense.cloud-obb.v1", "jsonschema"));
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(v["timestamp_ns"].as_u64(), Some(m.log_time));
        got.push(v);
    }
    assert_eq!(got, printed, "the recording holds what stdout shows");
    let r = run(&["topics", out.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let channels: Vec<(String, u64)> = r.json()["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["topic"].as_str().unwrap().to_string(), c["message_count"].as_u64().unwrap()))
        .collect();
    let want = ["/freightsense/cloud-obb", "/freightsense/cloud-obb/annotations", "/freightsense/cloud-obb/scene"];
    assert_eq!(channels, want.map(|t| (t.to_string(), 3)));
}

#[test]
fn a_foxglove_json_recording_gives_what_the_ros_one_gives() {
    let (ros, fox) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // 848×480: the image path needs it (see the hough-angle batch test).
    let ros = conveyor_with(ros.path(), 2, (848, 480), &[]);
    let fox = conveyor_with(fox.path(), 2, (848, 480), &["--dialect", "foxglove-json"]);
    let (ros_mcap, fox_mcap) = (ros.join("recording.mcap"), fox.join("recording.mcap"));
    let topics = run(&["topics", fox_mcap.to_str().unwrap()], None).json();
    let schemas: Vec<(&str, &str)> = topics["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["schema"].as_str().unwrap(), c["message_encoding"].as_str().unwrap()))
        .collect();
    assert!(schemas.contains(&("foxglove.RawImage", "json")), "{schemas:?}");
    assert!(
        schemas.contains(&("foxglove.CameraCalibration", "json")) && schemas.contains(&("foxglove.PointCloud", "json"))
    );
    // Depth with its intrinsics from the recording, the cloud, and the colour image.
    for extra in [vec![], vec!["--topic", topics::DEFAULT_POINTS_TOPIC]] {
        let of = |mcap: &Path| {
            let mut args = vec!["cloud-obb", "--mcap", mcap.to_str().unwrap()];
            args.extend(&extra);
            let r = run(&args, None);
            assert_eq!(r.code, 0, "{}", r.stderr);
            lines(&r.stdout).iter().map(|v| (v["timestamp_ns"].clone(), pose(v))).collect::<Vec<_>>()
        };
        let want = of(&ros_mcap);
        assert_eq!(want.len(), 2);
        assert_eq!(of(&fox_mcap), want, "{extra:?}");
    }
    let obb = run(&["cloud-obb", "--mcap", ros_mcap.to_str().unwrap()], None).stdout;
    let angles = |mcap: &Path| {
        let rig = arg_of(&ros.join("rig.json"));
        let r = run(
            &["hough-angle", "--mcap", mcap.to_str().unwrap(), "--rig", &rig, "--roi-from", "-"],
            Some(obb.as_bytes()),
        );
        assert_eq!(r.code, 0, "{}", r.stderr);
        lines(&r.stdout).iter().map(|v| [v["image_angle_deg"].clone(), v["yaw_deg"].clone()]).collect::<Vec<_>>()
    };
    let want = angles(&ros_mcap);
    assert!(want.len() == 2 && want.iter().all(|a| a[0].is_f64() && a[1].is_f64()), "{want:?}");
    assert_eq!(angles(&fox_mcap), want);
    // The ROS default topic name on a Foxglove recording of another schema is named as such.
    let r =
        run(&["cloud-obb", "--mcap", fox_mcap.to_str().unwrap(), "--topic", "/camera/camera/color/camera_info"], None);
    assert_fails(
        &r,
        2,
        &[
            "recording.mcap",
            "`/camera/camera/color/camera_info` is not read as",
            "it carries `foxglove.CameraCalibration`",
        ],
    );
}

fn arg_of(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

#[test]
fn out_mcap_draws_each_box_where_its_truth_projects() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 3);
    let out = dir.path().join("out.mcap");
    let mcap = run_dir.join("recording.mcap");
    let r = run(&["cloud-obb", "--mcap", mcap.to_str().unwrap(), "--out-mcap", out.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let results = lines(&r.stdout);
    let rig = freightsense::io::rig::Rig::load(&run_dir.join("rig.json")).unwrap();
    let platform_to_camera = rig.camera_to_platform.unwrap().inverse();
    let bytes = std::fs::read(&out).unwrap();
    let (mut drawn, mut scenes) = (Vec::new(), Vec::new());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        match (m.channel.topic.as_str(), m.channel.schema.as_ref().unwrap().name.as_str()) {
            ("/freightsense/cloud-obb", "freightsense.cloud-obb.v1") => {}
            ("/freightsense/cloud-obb/annotations", "foxglove.ImageAnnotations") => drawn.push(v),
            ("/freightsense/cloud-obb/scene", "foxglove.SceneUpdate") => scenes.push(v),
            other => panic!("unexpected channel {other:?}"),
        }
    }
    assert_eq!((drawn.len(), scenes.len()), (3, 3));
    let mut checked = 0;
    for (((a, scene), result), truth) in drawn.iter().zip(&scenes).zip(&results).zip(truth(&run_dir)) {
        let stamp = &a["points"][0]["timestamp"];
        let t = result["timestamp_ns"].as_u64().unwrap();
        assert_eq!(
            (stamp["sec"].as_u64().unwrap(), stamp["nsec"].as_u64().unwrap()),
            (t / 1_000_000_000, t % 1_000_000_000)
        );
        let boxes = result["boxes"].as_array().unwrap();
        let entity = &scene["entities"][0];
        assert_eq!(entity["frame_id"], "camera_color_optical_frame");
        assert_eq!(entity["cubes"].as_array().unwrap().len(), boxes.len());
        let texts = a["texts"].as_array().unwrap();
        assert_eq!(texts.len(), boxes.len());
        // Each label sits on its box's top centre: within 3 px of where the true box's top projects.
        for text in texts {
            let (u, v) = (text["position"]["x"].as_f64().unwrap() - 0.5, text["position"]["y"].as_f64().unwrap() - 0.5);
            let nearest = truth["boxes"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(|b| {
                    let c: Vec<f64> = b["center_m"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
                    let p = platform_to_camera * nalgebra::Point3::new(c[0], c[1], c[2]);
                    rig.camera.project(&p).map(|q| ((q.x - u).powi(2) + (q.y - v).powi(2)).sqrt())
                })
                .fold(f64::INFINITY, f64::min);
            assert!(nearest < 3.0, "label {text} is {nearest:.1} px from the nearest true box top");
            checked += 1;
        }
        // Twelve edges per box, all in front of the camera.
        let segments = a["points"].as_array().unwrap();
        assert!(segments.iter().all(|s| s["points"].as_array().unwrap().len() == 24));
    }
    assert!(checked >= 3, "{checked} boxes checked");
}

/// The top-level chunks of a recording: (offset, total length, first message's log time).
fn chunks(bytes: &[u8]) -> Vec<(usize, usize, u64)> {
    crate::common::mcap_records(bytes)
        .into_iter()
        .filter(|r| r.0 == 0x06)
        .map(|(_, at, len)| (at, len, u64::from_le_bytes(bytes[at + 9..at + 17].try_into().unwrap())))
        .collect()
}

#[test]
fn a_chunk_that_fails_its_crc_is_an_error_record_for_its_frame_and_the_rest_is_measured() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 4);
    let mut bytes = std::fs::read(run_dir.join("recording.mcap")).unwrap();
    let truth = truth(&run_dir);
    let t2 = truth[2]["timestamp_ns"].as_u64().unwrap();
    // One byte in the middle of every chunk of frame 2 (its colour, depth and camera_info).
    let hit: Vec<_> = chunks(&bytes).into_iter().filter(|c| c.2 == t2).collect();
    assert!(!hit.is_empty());
    for (at, len, _) in &hit {
        bytes[at + len / 2] ^= 0x5A;
    }
    let bad = dir.path().join("crc.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let rig = run_dir.join("rig.json");
    let r = run(&["cloud-obb", "--mcap", bad.to_str().unwrap(), "--rig", rig.to_str().unwrap()], None);
    assert_eq!(r.code, 1, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 4, "no frame lost: {}", r.stdout);
    for (k, (o, t)) in out.iter().zip(&truth).enumerate() {
        assert_eq!(o["timestamp_ns"], t["timestamp_ns"]);
        if k == 2 {
            assert_eq!(o["error"]["kind"], "bad_input");
            let msg = o["error"]["message"].as_str().unwrap();
            assert!(msg.contains(&format!("crc.mcap@{t2}")) && msg.contains("damaged chunk"), "{msg}");
        } else {
            assert!(o["error"].is_null(), "frame {k}: {o}");
        }
    }
    let topics = run(&["topics", bad.to_str().unwrap()], None);
    assert_eq!(topics.code, 2);
    let damaged: Vec<u64> =
        topics.json()["damage"].as_array().unwrap().iter().filter_map(|d| d["offset_bytes"].as_u64()).collect();
    for (at, _, _) in &hit {
        assert!(damaged.contains(&(*at as u64)), "chunk at {at} named: {damaged:?}");
    }
}
