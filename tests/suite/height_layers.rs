//! `height-layers` through the binary: output fields against the shipped
//! scenes' truth, stdin and YOLO input, loading runs, and every bad input
//! the issue names.

use crate::common::{arg, assert_fails, data, run};
use serde_json::{Value, json};

fn truth(name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(data(&format!("synth/{name}.truth.json"))).unwrap()).unwrap()
}

fn scene_args(name: &str) -> Vec<String> {
    vec![
        "height-layers".into(),
        "--depth".into(),
        arg(&format!("synth/{name}.depth.png")),
        "--rig".into(),
        arg(&format!("synth/{name}.rig.json")),
    ]
}

fn with(mut base: Vec<String>, more: &[&str]) -> Vec<String> {
    base.extend(more.iter().map(|s| s.to_string()));
    base
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn a_two_layer_load_matches_its_truth_field_by_field() {
    let t = truth("trailer_6012");
    let det = arg("synth/trailer_6012.detections.json");
    let viz = tempfile::tempdir().unwrap();
    let viz_png = viz.path().join("h.png");
    let args = with(scene_args("trailer_6012"), &["--detections", &det, "--viz", viz_png.to_str().unwrap()]);
    let r = run(&strs(&args), None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!(o["schema"], "freightsense.height-layers.v1");
    assert_eq!((o["model"].as_str(), o["statistic"].as_str()), (Some("plane"), Some("top")));
    assert_eq!(o["plane"]["source"], "rig");
    assert_eq!((o["plane"]["replaced_rig"].as_bool(), o["plane"]["height_sigma_m"].is_null()), (Some(false), true));
    assert!(o["plane"]["rig_vs_fit_at_detections_m"].as_f64().unwrap() < 0.005, "{}", o["plane"]);
    assert_eq!(o["volume_rests_on_guess"], false);
    let dets = o["detections"].as_array().unwrap();
    let tdets = t["detections"].as_array().unwrap();
    assert_eq!(dets.len(), tdets.len());
    for (d, td) in dets.iter().zip(tdets) {
        assert_eq!(d["class"], td["class"]);
        let err = d["height_m"].as_f64().unwrap() - td["height_m"].as_f64().unwrap();
        assert!(err.abs() < 0.01, "{d} vs {td}");
        assert_eq!(d["layer"], td["layer"]);
        for key in ["height_p10_m", "height_p90_m", "height_mean_m", "valid_fraction", "distance_m", "roi_px"] {
            assert!(!d[key].is_null(), "{key} in {d}");
        }
        // The height says how sure it is, and which evidence decided it.
        let sigma = d["height_sigma_m"].as_f64().unwrap();
        assert!(sigma > 0.0 && sigma < 0.02 && err.abs() <= 3.0 * sigma, "{d}");
        assert!(["rim", "fill_surface", "wall"].contains(&d["evidence"].as_str().unwrap()), "{d}");
        let counted = match td["class"].as_str().unwrap() {
            "fullbasket" => "full",
            "basket" => "empty",
            _ => "no",
        };
        assert_eq!(d["counted"], counted);
    }
    // One basket on the second layer stands on a full one the camera cannot see.
    assert_eq!(o["baskets_per_layer"], t["baskets_per_layer"]);
    assert_eq!(o["baskets_per_layer"], json!([6, 1]));
    assert_eq!(o["hidden_baskets"], 1);
    assert_eq!(o["full_baskets_per_layer"], t["full_baskets_per_layer"]);
    let v = o["load_volume_m3"].as_f64().unwrap();
    assert!((v - t["load_volume_m3"].as_f64().unwrap()).abs() < 1e-9, "{v}");
    assert_eq!((o["layers_full"].as_u64(), o["at_capacity"].as_bool()), (Some(1), Some(false)));
    let img = image::open(&viz_png).unwrap();
    assert_eq!((img.width(), img.height()), (1280, 720));
}

#[test]
fn a_sloped_platform_replaces_the_rig_plane_by_default() {
    let t = truth("trailer_6003");
    assert!(t["slope_deg"].as_f64().unwrap() > 2.0);
    let det = arg("synth/trailer_6003.detections.json");
    let worst = |o: &Value| {
        o["detections"]
            .as_array()
            .unwrap()
            .iter()
            .zip(t["detections"].as_array().unwrap())
            .map(|(d, td)| (d["height_m"].as_f64().unwrap() - td["height_m"].as_f64().unwrap()).abs())
            .fold(0.0, f64::max)
    };
    // The default, --plane auto: the platform in view wins, reported.
    let auto = run(&strs(&with(scene_args("trailer_6003"), &["--detections", &det])), None);
    assert_eq!(auto.code, 0, "{}", auto.stderr);
    assert!(auto.stderr.contains("measured against the one in view"), "{}", auto.stderr);
    let auto = auto.json();
    assert_eq!((auto["plane"]["source"].as_str(), auto["plane"]["replaced_rig"].as_bool()), (Some("fit"), Some(true)));
    assert!(auto["plane"]["rig_vs_fit_at_detections_m"].as_f64().unwrap() > 0.03, "{}", auto["plane"]);
    assert!(auto["plane"]["height_sigma_m"].as_f64().unwrap() < 0.005, "{}", auto["plane"]);
    assert!(worst(&auto) < 0.01, "auto: {}", worst(&auto));
    // --plane rig keeps the stated mounting and warns.
    let rig = run(&strs(&with(scene_args("trailer_6003"), &["--detections", &det, "--plane", "rig"])), None);
    assert_eq!(rig.code, 0);
    assert!(rig.stderr.contains("warning") && rig.stderr.contains("--plane auto or fit"), "{}", rig.stderr);
    let rig = rig.json();
    assert_eq!((rig["plane"]["source"].as_str(), rig["plane"]["replaced_rig"].as_bool()), (Some("rig"), Some(false)));
    assert!(worst(&rig) > 0.03, "the stated mounting is off: {}", worst(&rig));
    let fit = run(&strs(&with(scene_args("trailer_6003"), &["--detections", &det, "--plane", "fit"])), None).json();
    assert_eq!(fit["plane"]["source"], "fit");
    assert!((fit["plane"]["rig_vs_fit_deg"].as_f64().unwrap() - t["slope_deg"].as_f64().unwrap()).abs() < 0.3);
    assert!(worst(&fit) < 0.01, "fit: {}", worst(&fit));
}

#[test]
fn yolo_text_on_stdin_gives_the_same_heights_as_json() {
    let text = std::fs::read_to_string(data("synth/trailer_6012.detections.json")).unwrap();
    let v: Value = serde_json::from_str(&text).unwrap();
    let names = ["basket", "orange", "fullbasket"];
    let mut yolo = String::from("# class cx cy w h score\n");
    for d in v["detections"].as_array().unwrap() {
        let b: Vec<f64> = d["bbox_px"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let k = names.iter().position(|n| *n == d["class"]).unwrap();
        yolo += &format!(
            "{k} {} {} {} {} {}\n",
            (b[0] + b[2]) / 2.0 / 1280.0,
            (b[1] + b[3]) / 2.0 / 720.0,
            (b[2] - b[0]) / 1280.0,
            (b[3] - b[1]) / 720.0,
            d["score"]
        );
    }
    let a = run(&strs(&with(scene_args("trailer_6012"), &["--detections", "-"])), Some(yolo.as_bytes()));
    let b = run(
        &strs(&with(scene_args("trailer_6012"), &["--detections", &arg("synth/trailer_6012.detections.json")])),
        None,
    );
    assert_eq!(a.code, 0, "{}", a.stderr);
    let (a, b) = (a.json(), b.json());
    for (x, y) in a["detections"].as_array().unwrap().iter().zip(b["detections"].as_array().unwrap()) {
        assert_eq!(x["class"], y["class"]);
        assert!((x["height_m"].as_f64().unwrap() - y["height_m"].as_f64().unwrap()).abs() < 1e-3);
    }
    assert_eq!(a["load_volume_m3"], b["load_volume_m3"]);
}

#[test]
fn the_papers_model_is_available_and_its_roi_mean_sits_below_the_tops() {
    let det = arg("synth/trailer_6012.detections.json");
    let r = run(
        &strs(&with(scene_args("trailer_6012"), &["--detections", &det, "--model", "seed", "--samples", "200"])),
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!((o["model"].as_str(), o["statistic"].as_str()), (Some("seed"), Some("mean")));
    let t = truth("trailer_6012");
    let below: Vec<f64> = o["detections"]
        .as_array()
        .unwrap()
        .iter()
        .zip(t["detections"].as_array().unwrap())
        .map(|(d, td)| td["height_m"].as_f64().unwrap() - d["height_m"].as_f64().unwrap())
        .collect();
    assert!(below.iter().all(|&b| b > 0.02), "{below:?}");
    // P1 marked elsewhere than below the camera (a QR code in view): the
    // paper's formula then no longer measures heights above the platform.
    let moved = run(
        &strs(&with(
            scene_args("trailer_6012"),
            &["--detections", &det, "--model", "seed", "--statistic", "top", "--p1-px", "640,700"],
        )),
        None,
    );
    assert_eq!(moved.code, 0, "{}", moved.stderr);
    let off =
        moved.json()["detections"][0]["height_m"].as_f64().unwrap() - t["detections"][0]["height_m"].as_f64().unwrap();
    assert!(off.abs() > 0.05, "{off}");
    let r = run(&strs(&with(scene_args("trailer_6012"), &["--detections", &det, "--p1-px", "640,700"])), None);
    assert_fails(&r, 2, &["--model seed"]);
    let top = run(
        &strs(&with(scene_args("trailer_6012"), &["--detections", &det, "--model", "seed", "--statistic", "top"])),
        None,
    )
    .json();
    let plane = run(&strs(&with(scene_args("trailer_6012"), &["--detections", &det])), None).json();
    // With P1 and h0 from the rig, the paper's formula is the plane distance.
    for (a, b) in top["detections"].as_array().unwrap().iter().zip(plane["detections"].as_array().unwrap()) {
        assert!((a["height_m"].as_f64().unwrap() - b["height_m"].as_f64().unwrap()).abs() < 1e-6);
    }
}

#[test]
fn bad_boxes_are_reported_and_the_frame_still_is() {
    // The nearest full basket's box, reaching 150 px past the image's bottom.
    let given: Value =
        serde_json::from_str(&std::fs::read_to_string(data("synth/trailer_6012.detections.json")).unwrap()).unwrap();
    let near = given["detections"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|d| d["class"] == "fullbasket")
        .max_by(|a, b| a["bbox_px"][3].as_f64().unwrap().total_cmp(&b["bbox_px"][3].as_f64().unwrap()))
        .unwrap();
    let mut b: Vec<f64> = near["bbox_px"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    b[3] += 150.0;
    let dets = json!({"detections": [
        {"class": "fullbasket", "score": 0.9, "bbox_px": b},
        {"class": "basket", "bbox_px": [2000.0, 10.0, 2100.0, 50.0]},
        {"class": "crate", "score": 0.5, "bbox_px": [100.0, 100.0, 200.0, 200.0]},
        {"class": "basket", "score": 0.8, "bbox_px": [10.0, 10.0, 60.0, 60.0]}
    ]});
    let dir = tempfile::tempdir().unwrap();
    // A depth frame with a hole where the last box is.
    let mut depth = freightsense::io::image::load_depth(&data("synth/trailer_6012.depth.png"), 0.001).unwrap();
    for v in 0..70 {
        for u in 0..70 {
            depth.data[v * 1280 + u] = 0;
        }
    }
    let dp = dir.path().join("holes.png");
    freightsense::io::image::save_depth(&dp, &depth).unwrap();
    let r = run(
        &[
            "height-layers",
            "--depth",
            dp.to_str().unwrap(),
            "--rig",
            &arg("synth/trailer_6012.rig.json"),
            "--detections",
            "-",
        ],
        Some(dets.to_string().as_bytes()),
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    let d = o["detections"].as_array().unwrap();
    assert_eq!(d[0]["roi_px"][3], 720, "clipped to the image");
    assert!((d[0]["height_m"].as_f64().unwrap() - 0.26).abs() < 0.01, "{}", d[0]);
    assert!(d[1]["height_m"].is_null() && d[1]["reason"] == "outside_image");
    assert_eq!((d[2]["class"].as_str(), d[2]["counted"].as_str()), (Some("crate"), Some("no")));
    assert!(d[3]["height_m"].is_null() && d[3]["reason"] == "no_valid_depth" && d[3]["layer"].is_null());
    let warnings: Vec<&str> = o["warnings"].as_array().unwrap().iter().map(|w| w.as_str().unwrap()).collect();
    assert!(warnings.iter().any(|w| w.contains("detection 0") && w.contains("clipped")), "{warnings:?}");
    assert!(warnings.iter().any(|w| w.contains("detection 1") && w.contains("nothing of it")), "{warnings:?}");
    assert!(warnings.iter().any(|w| w.contains("unknown class `crate`")), "{warnings:?}");
    assert!(r.stderr.lines().all(|l| l.contains("warning")), "{}", r.stderr);
    // Only the full basket counts.
    assert!((o["load_volume_m3"].as_f64().unwrap() - 0.49 * 0.35 * 0.26).abs() < 1e-9);
    // Two baskets without a height: the volume rests on a guess, and says so.
    assert_eq!(o["volume_rests_on_guess"], true);
}

#[test]
fn unusable_inputs_fail_with_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let det = arg("synth/trailer_6012.detections.json");
    let d8 = dir.path().join("d8.png");
    image::GrayImage::new(1280, 720).save(&d8).unwrap();
    let rig = arg("synth/trailer_6012.rig.json");
    let r = run(&["height-layers", "--depth", d8.to_str().unwrap(), "--rig", &rig, "--detections", &det], None);
    assert_fails(&r, 2, &["d8.png", "16-bit"]);
    let small = dir.path().join("small.png");
    freightsense::io::image::save_depth(
        &small,
        &freightsense::depth::DepthImage { width: 640, height: 360, data: vec![900; 640 * 360], scale: 0.001 },
    )
    .unwrap();
    let r = run(&["height-layers", "--depth", small.to_str().unwrap(), "--rig", &rig, "--detections", &det], None);
    assert_fails(&r, 2, &["small.png", "640×360", "1280×720"]);
    let bare = dir.path().join("bare.json");
    std::fs::write(&bare, r#"{"camera":{"width":1280,"height":720,"fx":640,"fy":640,"cx":639.5,"cy":359.5}}"#).unwrap();
    let depth = arg("synth/trailer_6012.depth.png");
    let r = run(
        &["height-layers", "--depth", &depth, "--rig", bare.to_str().unwrap(), "--detections", &det, "--plane", "rig"],
        None,
    );
    assert_fails(&r, 2, &["bare.json", "camera_to_platform"]);
    let r = run(&["height-layers", "--depth", &depth, "--rig", &rig, "--detections", "/nonexistent/d.json"], None);
    assert_fails(&r, 2, &["/nonexistent/d.json"]);
    let r =
        run(&["height-layers", "--depth", &depth, "--rig", &rig, "--detections", "-"], Some(b"1 0.5 0.5 nan 0.1\n"));
    assert_fails(&r, 2, &["<stdin>", "line 1"]);
    // A platform the camera cannot see: every pixel of a flat wall is inside a detection.
    let wall = dir.path().join("wall.png");
    freightsense::io::image::save_depth(
        &wall,
        &freightsense::depth::DepthImage { width: 1280, height: 720, data: vec![0; 1280 * 720], scale: 0.001 },
    )
    .unwrap();
    let r = run(
        &["height-layers", "--depth", wall.to_str().unwrap(), "--rig", bare.to_str().unwrap(), "--detections", &det],
        None,
    );
    assert_fails(&r, 1, &["no platform plane"]);
    assert_eq!(r.json()["error"]["kind"], "no_plane");
}

#[test]
fn a_loading_run_keeps_the_layers_it_no_longer_sees() {
    let dir = tempfile::tempdir().unwrap();
    let made = run(
        &[
            "synth",
            "trailer-run",
            "--out",
            dir.path().to_str().unwrap(),
            "--seed",
            "6000",
            "--width",
            "640",
            "--height",
            "360",
        ],
        None,
    );
    assert_eq!(made.code, 0, "{}", made.stderr);
    let run_dir = dir.path().join("trailer_run_6000");
    let truths: Vec<Value> = std::fs::read_to_string(run_dir.join("truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let det = run_dir.join("detections.jsonl");
    let r = run(&["height-layers", "--frames", run_dir.to_str().unwrap(), "--detections", det.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let frames: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(frames.len(), truths.len());
    let mut hidden_seen = false;
    for (f, t) in frames.iter().zip(&truths) {
        assert_eq!(f["frame"], t["frame"]);
        assert!(f["timestamp_ns"].is_u64());
        assert_eq!(f["baskets_per_layer"], t["baskets_per_layer"], "frame {}", f["frame"]);
        assert!((f["load_volume_m3"].as_f64().unwrap() - t["load_volume_m3"].as_f64().unwrap()).abs() < 1e-9);
        hidden_seen |= f["seen_baskets_per_layer"] != f["baskets_per_layer"];
    }
    assert!(hidden_seen, "the run hides a basket in some frame, and the count keeps it");
    // A frame without detections is an error record; the others still come.
    let text = std::fs::read_to_string(&det).unwrap();
    let rest: Vec<&str> = text.lines().skip(1).collect();
    let partial = dir.path().join("partial.jsonl");
    std::fs::write(&partial, rest.join("\n")).unwrap();
    let r =
        run(&["height-layers", "--frames", run_dir.to_str().unwrap(), "--detections", partial.to_str().unwrap()], None);
    assert_eq!(r.code, 1);
    let out: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(out.len(), truths.len());
    assert!(out[0]["error"]["message"].as_str().unwrap().contains("no detections for frame"));
    assert!(out[1..].iter().all(|o| o["load_volume_m3"].is_number()));
}
