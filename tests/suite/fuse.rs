//! `hough-angle` and `fuse` as users run them: raw frames, the JSON pipeline,
//! the contract's fields, and every bad input the issue names.

use crate::common::{arg, assert_fails, run};
use serde_json::Value;

const SCENES: [&str; 2] = ["synth/boxes_0007", "synth/boxes_0008"];

fn truth_yaw(scene: &str) -> f64 {
    let t: Value =
        serde_json::from_str(&std::fs::read_to_string(crate::common::data(&format!("{scene}.truth.json"))).unwrap())
            .unwrap();
    t["boxes"][0]["yaw_deg"].as_f64().unwrap()
}

/// `fuse` on a scene's raw frames, with another colour image if given.
fn fuse_raw(scene: &str, rgb: Option<&str>) -> crate::common::Run {
    let rgb = rgb.map(str::to_string).unwrap_or_else(|| arg(&format!("{scene}.rgb.png")));
    let (depth, rig) = (arg(&format!("{scene}.depth.png")), arg(&format!("{scene}.rig.json")));
    run(&["fuse", "--rgb", &rgb, "--depth", &depth, "--rig", &rig], None)
}

fn yaw_err(a: f64, b: f64) -> f64 {
    freightsense::geometry::angle_diff_deg(a, b, 180.0)
}

#[test]
fn fuse_on_raw_frames_reports_the_contract_fields() {
    for s in SCENES {
        let r = fuse_raw(s, None);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let v = r.json();
        assert_eq!(v["schema"], "freightsense.fuse.v1");
        for key in ["yaw_deg", "center_m", "size_m", "source", "image_yaw_deg", "cloud_yaw_deg", "decision", "boxes"] {
            assert!(v.get(key).is_some(), "{s}: no `{key}`");
        }
        assert_eq!(v["source"], "fused", "{s}: {}", v["decision"]);
        let e = yaw_err(v["yaw_deg"].as_f64().unwrap(), truth_yaw(s));
        assert!(e < 0.15, "{s}: fused yaw off by {e}°");
        assert_eq!(v["center_m"].as_array().unwrap().len(), 3);
    }
}

#[test]
fn the_three_stage_pipeline_composes_through_stdin() {
    let s = SCENES[0];
    let (rgb, depth, rig) =
        (arg(&format!("{s}.rgb.png")), arg(&format!("{s}.depth.png")), arg(&format!("{s}.rig.json")));
    let obb = run(&["cloud-obb", "--depth", &depth, "--rig", &rig], None);
    assert_eq!(obb.code, 0, "{}", obb.stderr);
    let hough = run(&["hough-angle", "--rgb", &rgb, "--rig", &rig, "--roi-from", "-"], Some(obb.stdout.as_bytes()));
    assert_eq!(hough.code, 0, "{}", hough.stderr);
    let h = hough.json();
    assert_eq!(h["schema"], "freightsense.hough-angle.v1");
    assert!(h["image_angle_deg"].is_number());
    let lines = h["lines"].as_array().unwrap();
    assert!(!lines.is_empty());
    for key in ["theta_deg", "rho_px", "votes", "angle_deg", "segments", "length_px"] {
        assert!(lines[0].get(key).is_some(), "line has no `{key}`");
    }
    let seg = &lines[0]["segments"][0];
    assert!(seg["start_px"].as_array().unwrap().len() == 2 && seg["end_px"].as_array().unwrap().len() == 2);
    assert_eq!(h["sides"].as_array().unwrap().len(), 4, "all four sides of the top are matched");
    let e = yaw_err(h["yaw_deg"].as_f64().unwrap(), truth_yaw(s));
    assert!(e < 0.3, "hough-angle yaw off by {e}°");

    let dir = tempfile::tempdir().unwrap();
    let obb_file = dir.path().join("obb.json");
    std::fs::write(&obb_file, &obb.stdout).unwrap();
    let fused = run(&["fuse", "--obb", obb_file.to_str().unwrap(), "--hough", "-"], Some(hough.stdout.as_bytes()));
    assert_eq!(fused.code, 0, "{}", fused.stderr);
    let f = fused.json();
    assert_eq!(f["source"], "fused");
    // The JSON pipeline and the raw-frame path agree.
    let raw = run(&["fuse", "--rgb", &rgb, "--depth", &depth, "--rig", &rig], None).json();
    assert!((f["yaw_deg"].as_f64().unwrap() - raw["yaw_deg"].as_f64().unwrap()).abs() < 1e-9);
}

#[test]
fn hough_angle_with_a_manual_roi_and_a_depth_plane() {
    let s = SCENES[1];
    let obb =
        run(&["cloud-obb", "--depth", &arg(&format!("{s}.depth.png")), "--rig", &arg(&format!("{s}.rig.json"))], None)
            .json();
    // The box's pixel bounds from the cloud's result, by hand: a region a user would draw.
    let rig = freightsense::io::rig::Rig::load(&crate::common::data(&format!("{s}.rig.json"))).unwrap();
    let t = rig.camera_to_platform.unwrap();
    let b: freightsense::hough_angle::CloudBox = serde_json::from_value(obb["boxes"][0].clone()).unwrap();
    let view = freightsense::hough_angle::View { camera: &rig.camera, camera_to_platform: &t };
    let (_, roi) = freightsense::hough_angle::box_in_image(&view, &b, 15.0).unwrap();
    let roi_arg = format!("{},{},{},{}", roi.u, roi.v, roi.w, roi.h);
    let r = run(
        &[
            "hough-angle",
            "--rgb",
            &arg(&format!("{s}.rgb.png")),
            "--roi",
            &roi_arg,
            "--rig",
            &arg(&format!("{s}.rig.json")),
            "--depth",
            &arg(&format!("{s}.depth.png")),
        ],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    let top = v["top_height_m"].as_f64().unwrap();
    assert!((top - b.center_m[2]).abs() < 0.01, "top plane at {top} m, the cloud says {}", b.center_m[2]);
    let e = yaw_err(v["yaw_deg"].as_f64().unwrap(), truth_yaw(s));
    assert!(e < 0.5, "yaw off by {e}° (roi {roi_arg})");
}

#[test]
fn no_edges_in_the_image_falls_back_to_the_cloud() {
    let s = SCENES[0];
    let dir = tempfile::tempdir().unwrap();
    let flat = dir.path().join("flat.png");
    image::RgbImage::from_pixel(848, 480, image::Rgb([120, 120, 120])).save(&flat).unwrap();
    let r = fuse_raw(s, flat.to_str());
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    assert_eq!(v["source"], "cloud");
    assert_eq!(v["yaw_deg"], v["cloud_yaw_deg"]);
    assert!(v["image_yaw_deg"].is_null());
    assert!(v["decision"].as_str().unwrap().contains("no image edge"), "{}", v["decision"]);
    // hough-angle alone on it: nothing found is a processing failure.
    let h = run(&["hough-angle", "--rgb", flat.to_str().unwrap()], None);
    assert_fails(&h, 1, &["no box edge found", "flat.png"]);
    assert_eq!(h.json()["error"]["kind"], "no_line");
}

#[test]
fn bad_inputs_get_one_line_and_the_right_status() {
    let s = SCENES[0];
    let (rgb, depth, rig) =
        (arg(&format!("{s}.rgb.png")), arg(&format!("{s}.depth.png")), arg(&format!("{s}.rig.json")));
    let dir = tempfile::tempdir().unwrap();
    // RGB and depth of different sizes.
    let small = dir.path().join("small.png");
    image::RgbImage::from_pixel(640, 480, image::Rgb([1, 2, 3])).save(&small).unwrap();
    let r = run(&["fuse", "--rgb", small.to_str().unwrap(), "--depth", &depth, "--rig", &rig], None);
    assert_fails(&r, 2, &["small.png", "640×480"]);
    // A region outside the image.
    let r = run(&["hough-angle", "--rgb", &rgb, "--roi", "900,10,50,50"], None);
    assert_fails(&r, 2, &["--roi 900,10,50,50", "outside the 848×480 image"]);
    // Upstream JSON of the wrong schema: both names in the message.
    let truth = arg(&format!("{s}.truth.json"));
    let r = run(&["hough-angle", "--rgb", &rgb, "--rig", &rig, "--roi-from", &truth], None);
    assert_fails(&r, 2, &["expected schema `freightsense.cloud-obb.v1`", "got `freightsense.synth-boxes.truth.v1`"]);
    let obb = run(&["cloud-obb", "--depth", &depth, "--rig", &rig], None);
    let obb_file = dir.path().join("obb.json");
    std::fs::write(&obb_file, &obb.stdout).unwrap();
    let r = run(&["fuse", "--obb", obb_file.to_str().unwrap(), "--hough", obb_file.to_str().unwrap()], None);
    assert_fails(&r, 2, &["expected schema `freightsense.hough-angle.v1`", "got `freightsense.cloud-obb.v1`"]);
    // No box: an empty platform (depth of the surface only) is exit 1 with an error object.
    let empty = dir.path().join("empty.png");
    let r = freightsense::io::rig::Rig::load(&crate::common::data(&format!("{s}.rig.json"))).unwrap();
    let t = r.camera_to_platform.unwrap();
    let flat_depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(848, 480, |u, v| {
        let p = freightsense::hough_angle::pixel_on_plane(&r.camera, &t, u as f64, v as f64, 0.0).unwrap();
        image::Luma([((t.inverse() * p).z * 1000.0).round() as u16])
    });
    flat_depth.save(&empty).unwrap();
    let r = run(&["fuse", "--rgb", &rgb, "--depth", empty.to_str().unwrap(), "--rig", &rig], None);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert_eq!(r.json()["error"]["kind"], "no_box");
    // An upstream "no box" passes through as a failure.
    let r = run(&["cloud-obb", "--depth", empty.to_str().unwrap(), "--rig", &rig], None);
    let no_box = dir.path().join("nobox.json");
    std::fs::write(&no_box, &r.stdout).unwrap();
    let r = run(&["hough-angle", "--rgb", &rgb, "--rig", &rig, "--roi-from", no_box.to_str().unwrap()], None);
    assert_fails(&r, 1, &["found no box"]);
    // A missing file.
    let r = run(&["hough-angle", "--rgb", "/nonexistent/x.png"], None);
    assert_fails(&r, 2, &["/nonexistent/x.png"]);
}
