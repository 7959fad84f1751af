//! `detect`: rten's outputs against onnxruntime's on every layout's graph,
//! the decoding against Ultralytics' own, the binary's JSON, batches,
//! recordings and every bad input the issue names.

use crate::common::{RosImage, arg, assert_fails, cdr_bytes, data, header, run};
use freightsense::detect::{Detector, Letterbox, ModelOverrides, NmsParams};
use serde_json::Value;

fn reference() -> Value {
    serde_json::from_str(&std::fs::read_to_string(data("detect/tiny_reference.json")).unwrap()).unwrap()
}

/// The input `tools/train_detector/make_test_models.py` feeds onnxruntime.
fn fixed_input(h: usize, w: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(3 * h * w);
    for c in 0..3 {
        for y in 0..h {
            for x in 0..w {
                v.push(((7 * c + 3 * y + 5 * x) % 17) as f32 / 16.0);
            }
        }
    }
    v
}

fn load(name: &str) -> Detector {
    let path = data(&format!("detect/{name}.onnx"));
    Detector::load(std::fs::read(&path).unwrap(), &path, &ModelOverrides { threads: 1, ..Default::default() })
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn rten_gives_onnxruntimes_outputs_on_every_layouts_graph() {
    let r = reference();
    for (name, want) in r.as_object().unwrap() {
        let det = load(name);
        let [h, w] = [0, 1].map(|i| want["input"][i].as_u64().unwrap() as usize);
        assert_eq!(det.input, (w as u32, h as u32), "{name}: input size");
        let (shape, out) = det.run(fixed_input(h, w), (w as u32, h as u32)).unwrap();
        let want_shape: Vec<usize> =
            want["shape"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
        assert_eq!(shape, want_shape, "{name}");
        let worst = out
            .iter()
            .zip(want["output"].as_array().unwrap())
            .map(|(a, b)| (*a as f64 - b.as_f64().unwrap()).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-4, "{name}: largest difference from onnxruntime {worst}");
    }
    assert_eq!(load("tiny_v8").layout.name(), "yolov8");
    assert_eq!(load("tiny_v5").layout.name(), "yolov5");
    assert_eq!(load("tiny_e2e").layout.name(), "end-to-end");
    assert_eq!(load("tiny_v8").classes, ["basket", "orange", "fullbasket"]);
}

/// Ultralytics' NMS and `scale_boxes` on onnxruntime's output against ours
/// on the same output: the same boxes in the same order within 0.01 px.
#[test]
fn the_decoding_gives_ultralytics_boxes_within_a_hundredth_of_a_pixel() {
    let r = reference();
    for name in ["tiny_v8", "tiny_v8_dynamic"] {
        let want = &r[name];
        let det = load(name);
        let shape: Vec<usize> =
            want["shape"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
        let out: Vec<f32> = want["output"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
        let lb = det.letterbox(640, 360);
        let got = det.boxes(&shape, &out, &lb, 640, 360, &NmsParams::default()).unwrap();
        let expected = want["ultralytics_640x360"].as_array().unwrap();
        assert!(expected.len() > 5, "{name}: the reference has boxes to compare");
        assert_eq!(got.len(), expected.len(), "{name}: box count");
        for (g, e) in got.iter().zip(expected) {
            let class = &det.classes[e["class"].as_u64().unwrap() as usize];
            assert_eq!(&g.class, class, "{name}");
            assert!((g.score.unwrap() - e["score"].as_f64().unwrap()).abs() < 1e-6, "{name}: score");
            for (a, b) in g.bbox_px.iter().zip(e["bbox"].as_array().unwrap()) {
                assert!((a - b.as_f64().unwrap()).abs() < 0.01, "{name}: {:?} vs {}", g.bbox_px, e["bbox"]);
            }
        }
    }
}

#[test]
fn one_image_gives_the_detections_object_height_layers_reads() {
    let img = arg("synth/boxes_0007.rgb.png");
    let r = run(&["detect", "--model", &arg("detect/tiny_v8.onnx"), "--rgb", &img, "--conf", "0.5"], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!(o["schema"], "freightsense.detect.v1");
    assert_eq!(o["layout"], "yolov8");
    assert_eq!(o["input_size_px"], serde_json::json!([32, 32]));
    let rgb = image::open(data("synth/boxes_0007.rgb.png")).unwrap();
    assert_eq!(o["letterbox_ratio"].as_f64().unwrap(), 32.0 / rgb.width().max(rgb.height()) as f64);
    let dets = o["detections"].as_array().unwrap();
    assert!(!dets.is_empty());
    for d in dets {
        assert!(["basket", "orange", "fullbasket"].contains(&d["class"].as_str().unwrap()));
        let s = d["score"].as_f64().unwrap();
        assert!(s > 0.5 && s <= 1.0);
        let b: Vec<f64> = d["bbox_px"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!(b[0] <= b[2] && b[1] <= b[3] && b[0] >= 0.0 && b[1] >= 0.0, "{b:?}");
        assert!(b[2] <= rgb.width() as f64 && b[3] <= rgb.height() as f64, "{b:?}");
    }
    // Scores best first, and --max-det keeps the best.
    let scores: Vec<f64> = dets.iter().map(|d| d["score"].as_f64().unwrap()).collect();
    assert!(scores.windows(2).all(|w| w[0] >= w[1]));
    let one = run(
        &["detect", "--model", &arg("detect/tiny_v8.onnx"), "--rgb", &img, "--conf", "0.5", "--max-det", "1"],
        None,
    );
    assert_eq!(one.json()["detections"].as_array().unwrap()[..], dets[..1]);
    let none = run(&["detect", "--model", &arg("detect/tiny_v8.onnx"), "--rgb", &img, "--max-det", "0"], None);
    assert_eq!(none.json()["detections"], serde_json::json!([]));
    // The model's own names, spaced as people type them, are its names.
    let spaced = ["detect", "--model", &arg("detect/tiny_v8.onnx"), "--rgb", &img, "--conf", "0.5", "--classes"];
    let named = run(&[&spaced[..], &["basket, orange ,fullbasket"]].concat(), None);
    assert_eq!(named.json()["detections"], o["detections"]);
}

#[test]
fn a_folder_batch_keeps_every_good_frame_when_one_is_broken() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("f");
    std::fs::create_dir(&frames).unwrap();
    std::fs::copy(data("synth/boxes_0007.rgb.png"), frames.join("1000.png")).unwrap();
    std::fs::write(frames.join("2000.png"), b"not a png").unwrap();
    std::fs::copy(data("synth/boxes_0008.rgb.png"), frames.join("3000.png")).unwrap();
    let viz = dir.path().join("viz");
    let model = arg("detect/tiny_v8.onnx");
    let r =
        run(&["detect", "--model", &model, "--frames", frames.to_str().unwrap(), "--viz", viz.to_str().unwrap()], None);
    assert_eq!(r.code, 1, "a bad frame fails the batch at its end: {}", r.stderr);
    let lines: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let names: Vec<&str> = lines.iter().map(|l| l["frame"].as_str().unwrap()).collect();
    assert_eq!(names, ["1000", "2000", "3000"]);
    assert!(lines[1]["error"]["message"].as_str().unwrap().contains("2000.png"));
    for i in [0, 2] {
        assert!(lines[i]["detections"].is_array(), "{}", lines[i]);
        assert!(viz.join(format!("{}.png", names[i])).is_file());
    }
    // The same frame alone gives the same line.
    let alone = run(&["detect", "--model", &model, "--rgb", &arg("synth/boxes_0007.rgb.png")], None).json();
    assert_eq!(alone["detections"], lines[0]["detections"]);
}

#[test]
fn a_recording_draws_each_box_as_an_image_annotation() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("in.mcap");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&p).unwrap());
        let mut w = mcap::Writer::new(file).unwrap();
        let schema = w.add_schema("sensor_msgs/msg/Image", "ros2msg", b"").unwrap();
        let ch = w.add_channel(schema, "/camera/camera/color/image_raw", "cdr", &Default::default()).unwrap();
        for (k, scene) in ["boxes_0007", "boxes_0008"].iter().enumerate() {
            let t = (k as u64 + 1) * 1_000_000_000;
            let rgb = image::open(data(&format!("synth/{scene}.rgb.png"))).unwrap().to_rgb8();
            let (width, height) = rgb.dimensions();
            let msg = RosImage {
                header: header(t),
                height,
                width,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: width * 3,
                data: rgb.into_raw(),
            };
            let h = mcap::records::MessageHeader { channel_id: ch, sequence: k as u32, log_time: t, publish_time: t };
            w.write_to_known_channel(&h, &cdr_bytes(&msg)).unwrap();
        }
        w.finish().unwrap();
    }
    let out = dir.path().join("out.mcap");
    let model = arg("detect/tiny_v8.onnx");
    let r = run(
        &[
            "detect",
            "--model",
            &model,
            "--mcap",
            p.to_str().unwrap(),
            "--conf",
            "0.6",
            "--out-mcap",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2);
    let bytes = std::fs::read(&out).unwrap();
    let mut drawn = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/freightsense/detect/annotations" {
            drawn.push(serde_json::from_slice::<Value>(&m.data).unwrap());
        }
    }
    assert_eq!(drawn.len(), 2);
    for (a, line) in drawn.iter().zip(&lines) {
        let dets = line["detections"].as_array().unwrap();
        let boxes = a["points"].as_array().unwrap();
        assert_eq!((boxes.len(), a["texts"].as_array().unwrap().len()), (dets.len(), dets.len()));
        // Foxglove's pixel origin is the top-left pixel's corner, as the boxes'.
        for (b, d) in boxes.iter().zip(dets) {
            let p0 = &b["points"][0];
            assert!((p0["x"].as_f64().unwrap() - d["bbox_px"][0].as_f64().unwrap()).abs() < 1e-9);
            assert!((p0["y"].as_f64().unwrap() - d["bbox_px"][1].as_f64().unwrap()).abs() < 1e-9);
        }
    }
}

#[test]
fn bad_models_and_flags_are_refused_in_one_line() {
    let img = arg("synth/boxes_0007.rgb.png");
    let go = |model: &str, more: &[&str]| {
        let mut a = vec!["detect", "--model", model, "--rgb", &img];
        a.extend(more);
        run(&a, None)
    };
    let not_onnx = arg("synth/boxes_0007.rig.json");
    assert_fails(&go(&not_onnx, &[]), 2, &["boxes_0007.rig.json", "not an ONNX model"]);
    let unsupported = arg("detect/unsupported.onnx");
    assert_fails(&go(&unsupported, &[]), 2, &["unsupported.onnx", "Hardmax", "opset 13"]);
    let v8 = arg("detect/tiny_v8.onnx");
    assert_fails(&go(&v8, &["--classes", "box,person"]), 2, &["tiny_v8.onnx", "class names disagree", "box, person"]);
    assert_fails(&go(&v8, &["--imgsz", "640"]), 2, &["tiny_v8.onnx", "static 32×32", "640×640"]);
    assert_fails(&go(&v8, &["--layout", "end-to-end"]), 2, &["tiny_v8.onnx", "[1, 7, 64]", "end-to-end"]);
    // Read as YOLOv5, the end-to-end graph's [1, 64, 6] has room for one class, and the model names three.
    let e2e_as_v5 = go(&arg("detect/tiny_e2e.onnx"), &["--layout", "yolov5"]);
    assert_fails(&e2e_as_v5, 2, &["tiny_e2e.onnx", "1 class in the yolov5 layout", "name 3"]);
    let missing = go(&arg("detect/none.onnx"), &[]);
    assert_fails(&missing, 2, &["none.onnx"]);
    let no_image = run(&["detect", "--model", &v8, "--rgb", &arg("detect/none.png")], None);
    assert_fails(&no_image, 2, &["none.png"]);
    let conf = go(&v8, &["--conf", "1.5"]);
    assert_eq!(conf.code, 2);
    assert!(conf.stderr.contains("--conf") && conf.stderr.contains("not within 0–1"), "{}", conf.stderr);
    // The dynamic graph takes --imgsz, its metadata's size otherwise.
    let dynamic = arg("detect/tiny_v8_dynamic.onnx");
    assert_eq!(go(&dynamic, &[]).json()["input_size_px"], serde_json::json!([64, 64]));
    assert_eq!(go(&dynamic, &["--imgsz", "96x64"]).json()["input_size_px"], serde_json::json!([96, 64]));
    // As Ultralytics' predictor, a dynamic input is padded only to a multiple of the stride (32):
    // the 16:9 frame at 640 wide takes 384 rows, not 640; --imgsz rounds up to the stride.
    assert_eq!(go(&dynamic, &["--imgsz", "640"]).json()["input_size_px"], serde_json::json!([640, 384]));
    assert_eq!(go(&dynamic, &["--imgsz", "630"]).json()["input_size_px"], serde_json::json!([640, 384]));
}

/// The shipped model (trained on generated trailer scenes, seeds 90000–):
/// rten's output on the fixed input against onnxruntime's, and our decoding
/// of it against Ultralytics' for a 640×360 image.
#[test]
fn the_shipped_model_gives_onnxruntimes_output_and_ultralytics_boxes() {
    let det = load("trailer_v8n_320");
    assert_eq!((det.input, det.layout.name()), ((320, 320), "yolov8"));
    assert_eq!(det.classes, ["basket", "orange", "fullbasket"]);
    let (shape, out) = det.run(fixed_input(320, 320), (320, 320)).unwrap();
    assert_eq!(shape, [1, 7, 2100]);
    let want: Vec<f32> = std::fs::read(data("detect/trailer_v8n_320.reference.bin"))
        .unwrap()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(want.len(), out.len());
    // Rows 0–3 are box coordinates in input pixels (up to 320), rows 4–6 class scores.
    let worst = |rows: std::ops::Range<usize>| {
        rows.flat_map(|r| r * 2100..(r + 1) * 2100).map(|i| (out[i] - want[i]).abs()).fold(0.0, f32::max)
    };
    let (boxes, scores) = (worst(0..4), worst(4..7));
    assert!(scores < 1e-4, "scores differ from onnxruntime's by up to {scores}");
    // Float32 sums in another order: a coordinate near 300 px carries 3e-5 px of rounding a step.
    assert!(boxes < 1e-3, "box coordinates differ from onnxruntime's by up to {boxes} px");
    let reference: Value =
        serde_json::from_str(&std::fs::read_to_string(data("detect/trailer_v8n_320.ultralytics.json")).unwrap())
            .unwrap();
    let lb = Letterbox::fit(640, 360, 320, 320);
    let got = det.boxes(&shape, &want, &lb, 640, 360, &NmsParams::default()).unwrap();
    let expected = reference["boxes"].as_array().unwrap();
    assert_eq!(got.len(), expected.len());
    for (g, e) in got.iter().zip(expected) {
        assert_eq!(g.class, det.classes[e["class"].as_u64().unwrap() as usize]);
        for (a, b) in g.bbox_px.iter().zip(e["bbox"].as_array().unwrap()) {
            assert!((a - b.as_f64().unwrap()).abs() < 0.01, "{:?} vs {}", g.bbox_px, e["bbox"]);
        }
    }
}

fn iou(a: &[f64], b: &[f64]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)
}

/// `synth trailer` scenes of the height split's held-out seeds (the model
/// never saw them) through `detect | height-layers --detections -`: every
/// basket the truth lists is found with its class, measured, and on its
/// layer, its height as close to the truth as from the truth's own boxes.
#[test]
fn detect_piped_into_height_layers_measures_the_baskets_of_scenes_it_never_saw() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let model = arg("detect/trailer_v8n_320.onnx");
    let (mut baskets, mut found, mut worst_mm, mut worst_true_mm) = (0, 0, 0.0f64, 0.0f64);
    for seed in [60001u64, 60002, 60003] {
        let s = run(
            &["synth", "trailer", "--out", out, "--seed", &seed.to_string(), "--width", "640", "--height", "360"],
            None,
        );
        assert_eq!(s.code, 0, "{}", s.stderr);
        let file = |ext: &str| format!("{out}/trailer_{seed:04}.{ext}");
        let d = run(&["detect", "--model", &model, "--rgb", &file("rgb.png")], None);
        assert_eq!(d.code, 0, "{}", d.stderr);
        let h = run(
            &["height-layers", "--depth", &file("depth.png"), "--rig", &file("rig.json"), "--detections", "-"],
            Some(d.stdout.as_bytes()),
        );
        assert_eq!(h.code, 0, "{}", h.stderr);
        let with_true = run(
            &[
                "height-layers",
                "--depth",
                &file("depth.png"),
                "--rig",
                &file("rig.json"),
                "--detections",
                &file("detections.json"),
            ],
            None,
        )
        .json();
        let truth: Value = serde_json::from_str(&std::fs::read_to_string(file("truth.json")).unwrap()).unwrap();
        let measured = h.json();
        for t in truth["detections"].as_array().unwrap() {
            let class = t["class"].as_str().unwrap();
            if class == "orange" {
                continue;
            }
            baskets += 1;
            let tb: Vec<f64> = t["bbox_px"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let best = |dets: &Value| -> Option<Value> {
                dets["detections"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|m| m["class"] == class)
                    .map(|m| {
                        let b: Vec<f64> =
                            m["bbox_px"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
                        (iou(&b, &tb), m.clone())
                    })
                    .filter(|(v, _)| *v >= 0.5)
                    .max_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|(_, m)| m)
            };
            let Some(m) = best(&measured) else { continue };
            found += 1;
            assert_eq!(m["layer"], t["layer"], "seed {seed}: {m}");
            let err = (m["height_m"].as_f64().unwrap() - t["height_m"].as_f64().unwrap()).abs() * 1000.0;
            worst_mm = worst_mm.max(err);
            if let Some(m) = best(&with_true) {
                worst_true_mm = worst_true_mm
                    .max((m["height_m"].as_f64().unwrap() - t["height_m"].as_f64().unwrap()).abs() * 1000.0);
            }
        }
    }
    assert!(baskets >= 10, "the scenes hold baskets to find ({baskets})");
    assert!(found as f64 >= 0.9 * baskets as f64, "found {found} of {baskets} baskets");
    assert!(
        worst_mm <= worst_true_mm + 5.0,
        "height error up to {worst_mm:.1} mm, {worst_true_mm:.1} mm from the true boxes"
    );
}
