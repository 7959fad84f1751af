//! `cloud-obb` end to end: the README's command, the real Kinect frames, the
//! shipped generated scenes against their truth, and every kind of bad input.

use crate::common::{arg, assert_fails, data, run};
use serde_json::Value;

const RIG: &str = "real/box_floor/rig.json";
const FRAMES: [&str; 3] =
    ["frame_20121214T142255.814212", "frame_20121214T142256.068683", "frame_20121214T142256.332395"];

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("`{k}` missing in {v}"))
}

fn arr(v: &Value, k: &str) -> Vec<f64> {
    v[k].as_array().unwrap_or_else(|| panic!("`{k}` missing")).iter().map(|x| x.as_f64().unwrap()).collect()
}

#[test]
fn the_readme_command_reports_the_contract_fields() {
    let r =
        run(&["cloud-obb", "--ply", &arg("real/box_floor/frame_20121214T142255.814212.ply"), "--rig", &arg(RIG)], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let j = r.json();
    assert_eq!(j["schema"], "freightsense.cloud-obb.v1");
    assert_eq!(j["pose_frame"], "fitted_plane", "the rig has no camera_to_platform, so the floor is fitted");
    assert!(f(&j["plane"], "residual_m") < 0.01 && f(&j["plane"], "inlier_fraction") > 0.5);
    // A carpeted floor is no wheel deck: the box stands on the plane fitted.
    assert_eq!(j["plane"]["surface"], "plate");
    assert_eq!(j["plane"]["wheel_tops"], "none");
    assert!(j["plane"]["plate_offset_m"].is_null());
    for k in ["center_m", "size_m", "aabb_min_m", "aabb_max_m"] {
        assert_eq!(arr(&j, k).len(), 3, "{k}");
    }
    let yaw = f(&j, "yaw_deg");
    assert!((-90.0..90.0).contains(&yaw));
    assert!(j["square"].is_boolean() && j["pca_yaw_deg"].is_number() && j["method"].is_string());
    assert!(j["points_used"].as_u64().unwrap() > 1000);
    let edges = j["edges"].as_array().unwrap();
    assert_eq!(edges.len(), 4, "the paper's four RANSAC edges");
    for e in edges {
        assert!(f(e, "length_m") > 0.05 && e["inliers"].as_u64().unwrap() > 10);
    }
    assert_eq!(j["boxes"].as_array().unwrap()[0]["yaw_deg"], j["yaw_deg"], "the largest box is repeated at the top");
    assert_eq!(j["filter"]["nonfinite_count"], 0);
}

/// The three real frames: one cardboard box, the standing laptop beside it
/// rejected as not box-shaped, and the three measurements agreeing.
#[test]
fn real_kinect_frames_find_the_box_and_agree() {
    let mut sizes = Vec::new();
    let mut relative_yaws = Vec::new();
    let mut raw_yaws = Vec::new();
    for frame in FRAMES {
        let r = run(
            &["cloud-obb", "--depth", &arg(&format!("real/box_floor/{frame}_depth.png")), "--rig", &arg(RIG)],
            None,
        );
        assert_eq!(r.code, 0, "{frame}: {}", r.stderr);
        let j = r.json();
        let boxes = j["boxes"].as_array().unwrap();
        assert_eq!(boxes.len(), 1, "{frame}: only the cardboard box is a box");
        let size = arr(&j, "size_m");
        // The box is about 25 × 16 × 8.5 cm; a merge with the 30 cm laptop would break this.
        assert!(size[0] > 0.22 && size[0] < 0.27 && size[1] > 0.14 && size[1] < 0.18, "{frame}: {size:?}");
        assert!(size[2] > 0.07 && size[2] < 0.10, "{frame}: height {}", size[2]);
        // The laptop: the largest rejected cluster, upright, right beside the box.
        let laptop = &j["rejected"][0];
        assert!(laptop["points_count"].as_u64().unwrap() > 20_000, "{frame}: {laptop}");
        assert!(laptop["reason"].as_str().unwrap().contains("tilted"), "{frame}: {laptop}");
        let c = arr(laptop, "centroid_m");
        let b = arr(&j, "center_m");
        assert!(((c[0] - b[0]).powi(2) + (c[1] - b[1]).powi(2)).sqrt() < 0.45, "{frame}: laptop is next to the box");
        sizes.push(size);
        raw_yaws.push(f(&j, "yaw_deg"));
        // The camera is hand-held and turns between frames (the static laptop's
        // axis turns by about 1°), so the yaw is compared against the laptop.
        let rel = freightsense::geometry::wrap_deg(f(&j, "yaw_deg") - f(laptop, "axis_deg"), -45.0, 90.0);
        relative_yaws.push(rel);
    }
    for k in 0..3 {
        let (lo, hi) =
            sizes.iter().map(|s| s[k]).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        assert!(hi - lo < 0.01, "size[{k}] spread {} m over the frames", hi - lo);
    }
    let spread = relative_yaws.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - relative_yaws.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(spread < 1.0, "yaw relative to the laptop spreads {spread}° ({relative_yaws:?}; raw {raw_yaws:?})");
}

#[test]
fn shipped_generated_scenes_match_their_truth() {
    for name in ["boxes_0007", "boxes_0008"] {
        let r = run(
            &[
                "cloud-obb",
                "--ply",
                &arg(&format!("synth/{name}.ply")),
                "--rig",
                &arg(&format!("synth/{name}.rig.json")),
            ],
            None,
        );
        assert_eq!(r.code, 0, "{}", r.stderr);
        let j = r.json();
        assert_eq!(j["pose_frame"], "platform");
        let truth: Value =
            serde_json::from_str(&std::fs::read_to_string(data(&format!("synth/{name}.truth.json"))).unwrap()).unwrap();
        let tb = truth["boxes"].as_array().unwrap();
        let found = j["boxes"].as_array().unwrap();
        assert_eq!(found.len(), tb.len(), "{name}");
        for t in tb {
            let tc = arr(t, "center_m");
            let b = found
                .iter()
                .min_by(|a, b| {
                    let d = |x: &Value| {
                        let c = arr(x, "center_m");
                        (c[0] - tc[0]).hypot(c[1] - tc[1])
                    };
                    d(a).total_cmp(&d(b))
                })
                .unwrap();
            let c = arr(b, "center_m");
            let dc = ((c[0] - tc[0]).powi(2) + (c[1] - tc[1]).powi(2) + (c[2] - tc[2]).powi(2)).sqrt();
            // A PLY of every 2nd pixel at 848×480: a coarser cloud than the accuracy test's.
            assert!(dc < 0.004, "{name}: centre off by {dc} m");
            let dy = freightsense::geometry::angle_diff_deg(f(b, "yaw_deg"), f(t, "yaw_deg"), 180.0);
            assert!(dy < 0.5, "{name}: yaw off by {dy}°");
            for (x, y) in arr(b, "size_m").iter().zip(arr(t, "size_m")) {
                assert!((x - y).abs() < 0.006, "{name}: size {x} vs {y}");
            }
        }
    }
}

#[test]
fn ply_from_stdin_and_a_viz_png() {
    let ply = std::fs::read(data("synth/boxes_0007.ply")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let viz = dir.path().join("top.png");
    let r = run(
        &["cloud-obb", "--ply", "-", "--rig", &arg("synth/boxes_0007.rig.json"), "--viz", viz.to_str().unwrap()],
        Some(&ply),
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert_eq!(r.json()["input"]["ply"], "-");
    let img = image::open(&viz).unwrap();
    assert!(img.width() == 900 && img.height() > 100);
}

#[test]
fn a_missing_file_is_named_with_exit_2() {
    let r = run(&["cloud-obb", "--ply", "/no/such/cloud.ply"], None);
    assert_fails(&r, 2, &["/no/such/cloud.ply", "No such file"]);
    assert!(r.stdout.is_empty(), "no JSON for unreadable input");
}

#[test]
fn a_truncated_ply_is_named_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(data("real/box_floor/frame_20121214T142255.814212.ply")).unwrap();
    let p = dir.path().join("cut.ply");
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    let r = run(&["cloud-obb", "--ply", p.to_str().unwrap(), "--rig", &arg(RIG)], None);
    assert_fails(&r, 2, &["cut.ply", "truncated", "271575 vertices"]);
}

#[test]
fn a_ply_without_z_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("xy.ply");
    std::fs::write(
        &p,
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
    )
    .unwrap();
    assert_fails(&run(&["cloud-obb", "--ply", p.to_str().unwrap()], None), 2, &["xy.ply", "no `z` property"]);
}

fn write_ply(path: &std::path::Path, pts: &[[f32; 3]]) {
    let cloud = freightsense::cloud::PointCloud::new(freightsense::cloud::CloudFrame::Camera, pts.to_vec());
    freightsense::io::ply::write_ply(path, &cloud, "test").unwrap();
}

/// A flat floor 1 m below a straight-down camera, with a 20 × 12 × 10 cm box.
fn floor_with_box(nan_every: usize) -> Vec<[f32; 3]> {
    let mut pts = Vec::new();
    for i in 0..300 {
        for j in 0..300 {
            let (x, y) = (i as f32 * 0.003 - 0.45, j as f32 * 0.003 - 0.45);
            let on_box = x.abs() < 0.1 && y.abs() < 0.06;
            pts.push([x, y, if on_box { 0.9 } else { 1.0 }]);
        }
    }
    for (k, p) in pts.iter_mut().enumerate() {
        if nan_every > 0 && k % nan_every == 0 {
            p[k % 3] = if k % 2 == 0 { f32::NAN } else { f32::INFINITY };
        }
    }
    pts
}

#[test]
fn nan_points_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("nan.ply");
    let pts = floor_with_box(97);
    let bad = pts.iter().filter(|p| p.iter().any(|c| !c.is_finite())).count();
    write_ply(&p, &pts);
    let r = run(&["cloud-obb", "--ply", p.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let j = r.json();
    assert_eq!(j["filter"]["nonfinite_count"].as_u64().unwrap() as usize, bad);
    let size = arr(&j, "size_m");
    assert!(
        (size[0] - 0.2).abs() < 0.006 && (size[1] - 0.12).abs() < 0.006 && (size[2] - 0.1).abs() < 0.003,
        "{size:?}"
    );
}

/// With a rig that places the platform, the PLY is filtered while it is read;
/// NaN points are still dropped and counted, and truncation still named.
#[test]
fn nan_and_truncation_on_the_streaming_path() {
    let dir = tempfile::tempdir().unwrap();
    let mut cloud = freightsense::io::ply::read_ply(&data("synth/boxes_0007.ply")).unwrap();
    for k in (0..cloud.points.len()).step_by(50) {
        cloud.points[k][1] = f32::NAN;
    }
    let bad = cloud.points.len().div_ceil(50);
    let p = dir.path().join("nan.ply");
    freightsense::io::ply::write_ply(&p, &cloud, "nan test").unwrap();
    let rig = arg("synth/boxes_0007.rig.json");
    let r = run(&["cloud-obb", "--ply", p.to_str().unwrap(), "--rig", &rig], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let j = r.json();
    assert_eq!(j["filter"]["nonfinite_count"].as_u64().unwrap() as usize, bad);
    assert_eq!(j["filter"]["input_count"].as_u64().unwrap() as usize, cloud.points.len() - bad);
    let bytes = std::fs::read(&p).unwrap();
    let cut = dir.path().join("cut.ply");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert_fails(
        &run(&["cloud-obb", "--ply", cut.to_str().unwrap(), "--rig", &rig], None),
        2,
        &["cut.ply", "truncated"],
    );
}

#[test]
fn an_empty_cloud_and_a_cloud_without_a_box_exit_1_with_json() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.ply");
    write_ply(&empty, &[]);
    let r = run(&["cloud-obb", "--ply", empty.to_str().unwrap()], None);
    assert_fails(&r, 1, &["no finite point"]);
    let j = r.json();
    assert_eq!(j["schema"], "freightsense.cloud-obb.v1");
    assert_eq!(j["error"]["kind"], "empty_cloud");

    let floor = dir.path().join("floor.ply");
    let pts: Vec<[f32; 3]> = floor_with_box(0).into_iter().map(|[x, y, _]| [x, y, 1.0]).collect();
    write_ply(&floor, &pts);
    let r = run(&["cloud-obb", "--ply", floor.to_str().unwrap()], None);
    assert_fails(&r, 1, &["no box above the surface"]);
    assert_eq!(r.json()["error"]["kind"], "no_box");
}

#[test]
fn a_rig_of_another_size_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("rig.json");
    std::fs::write(&rig, std::fs::read_to_string(data(RIG)).unwrap().replace("640", "1280")).unwrap();
    let depth = arg("real/box_floor/frame_20121214T142255.814212_depth.png");
    let r = run(&["cloud-obb", "--depth", &depth, "--rig", rig.to_str().unwrap()], None);
    assert_fails(&r, 2, &["_depth.png", "640×480", "1280×480"]);
}

#[test]
fn a_non_orthonormal_rotation_and_a_misspelt_key_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read_to_string(data("synth/boxes_0007.rig.json")).unwrap();
    let mut v: Value = serde_json::from_str(&good).unwrap();
    v["camera_to_platform"][0][0] = Value::from(v["camera_to_platform"][0][0].as_f64().unwrap() * 1.05);
    let rig = dir.path().join("skew.json");
    std::fs::write(&rig, v.to_string()).unwrap();
    let r = run(&["cloud-obb", "--ply", &arg("synth/boxes_0007.ply"), "--rig", rig.to_str().unwrap()], None);
    assert_fails(&r, 2, &["skew.json", "camera_to_platform", "not orthonormal"]);

    let typo = dir.path().join("typo.json");
    std::fs::write(&typo, good.replace("depth_scale", "depth_scael")).unwrap();
    let r = run(&["cloud-obb", "--ply", &arg("synth/boxes_0007.ply"), "--rig", typo.to_str().unwrap()], None);
    assert_fails(&r, 2, &["typo.json", "unknown field `depth_scael`"]);
}

#[test]
fn an_eight_bit_depth_png_is_refused() {
    let r = run(
        &["cloud-obb", "--depth", &arg("real/box_floor/frame_20121214T142255.814212_rgb.png"), "--rig", &arg(RIG)],
        None,
    );
    assert_fails(&r, 2, &["_rgb.png", "16-bit single-channel"]);
}

#[test]
fn usage_errors_exit_2() {
    let r = run(&["cloud-obb"], None);
    assert_eq!(r.code, 2);
    let r = run(&["cloud-obb", "--depth", &arg("real/box_floor/frame_20121214T142255.814212_depth.png")], None);
    assert_eq!(r.code, 2, "--depth needs --rig");
    assert!(r.stderr.contains("--rig"));
}

#[test]
fn help_explains_every_flag_with_units() {
    let r = run(&["cloud-obb", "--help"], None);
    assert_eq!(r.code, 0);
    for flag in ["--ply", "--depth", "--rig", "--min-height-m", "--radius-m", "--viz", "--square-tolerance-m"] {
        assert!(r.stdout.contains(flag), "{flag}");
    }
    assert!(r.stdout.contains("metres"));
}

#[test]
fn a_decimated_cloud_through_every_camera_effect_keeps_each_box() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let r = run(
        &[
            "synth",
            "boxes",
            "--out",
            out,
            "--seed",
            "20003",
            "--width",
            "848",
            "--height",
            "480",
            "--effects",
            "all",
            "--ply-stride",
            "4",
        ],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let base = dir.path().join("boxes_20003");
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(base.with_extension("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["ply_stride"], 4);
    let p = |ext: &str| base.with_extension(ext).to_str().unwrap().to_string();
    let r = run(&["cloud-obb", "--ply", &p("ply"), "--rig", &p("rig.json")], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let found = r.json()["boxes"].as_array().unwrap().clone();
    let boxes = truth["boxes"].as_array().unwrap();
    assert_eq!(found.len(), boxes.len(), "one result per box");
    for t in boxes {
        let c = arr(t, "center_m");
        let f = found
            .iter()
            .min_by(|a, b| {
                let d = |v: &Value| (arr(v, "center_m")[0] - c[0]).hypot(arr(v, "center_m")[1] - c[1]);
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        let fc = arr(f, "center_m");
        assert!((fc[0] - c[0]).hypot(fc[1] - c[1]) < 0.01, "centre {fc:?} vs {c:?}");
        // A top square within 2 cm has its yaw modulo 90°, and says so.
        let size = arr(t, "size_m");
        let period = if size[0] - size[1] < 0.02 { 90.0 } else { 180.0 };
        assert_eq!(f["square"], size[0] - size[1] < 0.01, "square: {size:?}");
        let d = (f["yaw_deg"].as_f64().unwrap() - t["yaw_deg"].as_f64().unwrap()).rem_euclid(period);
        assert!(d.min(period - d) < 2.0, "yaw {} vs {}", f["yaw_deg"], t["yaw_deg"]);
        assert!(f["method"].as_str().unwrap().contains("pixel lattice"), "{}", f["method"]);
    }
    let r = run(&["synth", "boxes", "--out", out, "--effects", "glare"], None);
    assert_fails(&r, 2, &["unknown effect `glare`", "occlusion"]);
    let r = run(&["synth", "trailer", "--out", out, "--effects", "all"], None);
    assert_fails(&r, 2, &["--effects applies to boxes and grasp scenes only"]);
    let r = run(&["synth", "trailer", "--out", out, "--split", "dev"], None);
    assert_fails(&r, 2, &["--split applies to boxes, grasp and obstacles scenes only"]);
    let r = run(&["synth", "boxes", "--out", out, "--camera-pipeline"], None);
    assert_fails(&r, 2, &["--camera-pipeline applies to tags scenes only"]);
}

/// Without a mounting, on an omni-wheel deck: the fitted plane is the plate
/// under the wheels, and the box stands on the wheel tops 15 mm above it.
#[test]
fn without_a_mounting_a_box_on_a_wheel_deck_stands_on_the_wheel_tops() {
    use freightsense_synth::boxes::{BoxScene, BoxSceneOptions, Deck};
    use freightsense_synth::{D455Noise, sensor::SensorModel};
    let mut scene = BoxScene::sample(3, &BoxSceneOptions { width: 848, height: 480, ..Default::default() });
    scene.boxes.truncate(1);
    scene.deck = Deck { protrusion_m: 0.015, wheel_radius_m: Some(0.03), wheel_half_width_m: 0.012 };
    let dir = tempfile::tempdir().unwrap();
    scene.write(dir.path(), "deck", &SensorModel::contract(D455Noise::default())).unwrap();
    let rig = freightsense::io::rig::Rig { camera_to_platform: None, ..scene.rig() };
    let rig_path = dir.path().join("intrinsics.json");
    std::fs::write(&rig_path, rig.to_json().to_string()).unwrap();
    let ply = dir.path().join("deck.ply");
    let r = run(&["cloud-obb", "--ply", ply.to_str().unwrap(), "--rig", rig_path.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let j = r.json();
    assert_eq!(j["plane"]["surface"], "wheel_tops", "{}", j["plane"]);
    let offset = f(&j["plane"], "plate_offset_m");
    assert!((offset - 0.015).abs() <= 0.002, "wheel tops {offset} m above the plate, truly 0.015");
    let truth = scene.boxes[0].size_m[2];
    let height = arr(&j, "size_m")[2];
    assert!((height - truth).abs() <= 0.003, "box {height} m above the wheel tops, truly {truth}");
}
