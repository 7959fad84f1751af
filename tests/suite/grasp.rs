//! `grasp` end to end: generated scenes against their truth (the PLY, the
//! depth frame, a folder of frames), the robot's base frame, the gripper
//! table, and bad input.

use crate::common::{assert_fails, run};
use serde_json::Value;
use std::path::Path;

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("`{k}` missing in {v}"))
}

fn v3(v: &Value, k: &str) -> [f64; 3] {
    let a = v[k].as_array().unwrap_or_else(|| panic!("`{k}` missing in {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

/// Writes grasp scenes `seeds` (the contract's noise model, no further camera effects) into `dir`.
fn scenes(dir: &Path, first: u64, count: u64) {
    let r = run(
        &[
            "synth",
            "grasp",
            "--out",
            dir.to_str().unwrap(),
            "--seed",
            &first.to_string(),
            "--count",
            &count.to_string(),
        ],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
}

fn truth(dir: &Path, seed: u64) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join(format!("grasp_{seed:04}.truth.json"))).unwrap()).unwrap()
}

/// Each true object has a found one of its shape and axis at its top centre,
/// measured within what the contract's noise allows; a grasp never opens
/// narrower than the object across its closing direction.
fn check(found: &Value, truth: &Value, seed: u64) {
    assert_eq!(found["schema"], "freightsense.grasp.v1");
    assert_eq!(found["pose_frame"], "platform");
    let objects = found["objects"].as_array().unwrap();
    assert_eq!(objects.len(), truth["objects"].as_array().unwrap().len(), "seed {seed}: {found}");
    for t in truth["objects"].as_array().unwrap() {
        let c = v3(t, "center_m");
        let o = objects
            .iter()
            .min_by(|a, b| {
                let d = |o: &Value| (v3(o, "center_m")[0] - c[0]).hypot(v3(o, "center_m")[1] - c[1]);
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        assert_eq!((&o["shape"], &o["axis"]), (&t["shape"], &t["axis"]), "seed {seed}: {o}");
        let oc = v3(o, "center_m");
        let dc = ((oc[0] - c[0]).powi(2) + (oc[1] - c[1]).powi(2) + (oc[2] - c[2]).powi(2)).sqrt();
        assert!(dc < 0.003, "seed {seed}: centre off by {dc} m");
        assert!(f(o, "confidence") > 0.75 && o["evidence"].is_object());
        let size = v3(t, "size_m");
        match t["shape"].as_str().unwrap() {
            "cylinder" => {
                assert!((f(o, "diameter_m") - f(t, "diameter_m")).abs() < 0.003, "seed {seed}: {o}");
                if t["axis"] == "vertical" {
                    assert!(o["yaw_deg"].is_null() && o["length_m"].is_null());
                } else {
                    assert!((f(o, "length_m") - f(t, "length_m")).abs() < 0.006, "seed {seed}: {o}");
                }
            }
            _ => {
                assert!(o["diameter_m"].is_null());
                let so = v3(o, "size_m");
                for k in 0..3 {
                    assert!((so[k] - size[k]).abs() < 0.004, "seed {seed}: size {so:?} vs {size:?}");
                }
                if size[0] - size[1] > 0.01 {
                    let dy = (f(o, "yaw_deg") - f(t, "yaw_deg") + 90.0).rem_euclid(180.0) - 90.0;
                    assert!(dy.abs() < 1.0, "seed {seed}: yaw off by {dy}°");
                }
            }
        }
        if o["reachable"] == true {
            let g = &o["grasp"];
            assert!(o["reason"].is_null() && o["gripper"].is_string());
            assert!(f(g, "opening_m") >= f(g, "width_m") + 0.0199, "the default clearance on both sides");
            let width = if t["shape"] == "cuboid" { size[1] } else { f(t, "diameter_m") };
            assert!(f(g, "opening_m") > width, "seed {seed}: opens {} for {width}", f(g, "opening_m"));
            assert!((v3(g, "approach_m")[2] - oc[2] - 0.1).abs() < 1e-9);
            assert!(v3(g, "grasp_m")[2] < oc[2]);
        } else {
            assert!(o["grasp"].is_null() && o["reason"].is_string(), "seed {seed}: {o}");
        }
    }
}

#[test]
fn generated_scenes_match_their_truth_from_the_ply_and_the_depth_frame() {
    let dir = tempfile::tempdir().unwrap();
    // Seeds of cuboids, standing and lying cylinders, some touching.
    scenes(dir.path(), 8, 2);
    for seed in [8, 9] {
        let name = |ext: &str| dir.path().join(format!("grasp_{seed:04}.{ext}")).to_string_lossy().into_owned();
        let r = run(&["grasp", "--ply", &name("ply"), "--rig", &name("rig.json")], None);
        assert_eq!(r.code, 0, "{}", r.stderr);
        check(&r.json(), &truth(dir.path(), seed), seed);
        let r = run(&["grasp", "--depth", &name("depth.png"), "--rig", &name("rig.json")], None);
        assert_eq!(r.code, 0, "{}", r.stderr);
        check(&r.json(), &truth(dir.path(), seed), seed);
    }
}

#[test]
fn a_folder_of_frames_gives_one_line_each_and_the_base_frame_when_the_rig_has_it() {
    let dir = tempfile::tempdir().unwrap();
    scenes(dir.path(), 2, 1);
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for t in ["1000000000", "1100000000"] {
        std::fs::copy(dir.path().join("grasp_0002.depth.png"), frames.join(format!("{t}.png"))).unwrap();
    }
    // The arm's base 0.6 m along platform x, turned 90° about z: p_base = B · p_platform.
    let mut rig: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("grasp_0002.rig.json")).unwrap()).unwrap();
    let rows: Vec<Vec<f64>> = serde_json::from_value(rig["camera_to_platform"].clone()).unwrap();
    let cp = nalgebra::Matrix4::from_fn(|i, j| rows[i][j]);
    let b = nalgebra::Matrix4::new(0.0, -1.0, 0.0, 0.6, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let cb = b * cp;
    rig["camera_to_base"] =
        Value::from((0..4).map(|i| (0..4).map(|j| cb[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>());
    std::fs::write(frames.join("rig.json"), rig.to_string()).unwrap();
    let r = run(&["grasp", "--frames", frames.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(
        (&lines[0]["frame"], &lines[1]["timestamp_ns"]),
        (&Value::from("1000000000"), &Value::from(1_100_000_000u64))
    );
    check(&lines[0], &truth(dir.path(), 2), 2);
    let mut grasped = 0;
    for o in lines[0]["objects"].as_array().unwrap().iter().filter(|o| o["reachable"] == true) {
        let (g, gb) = (&o["grasp"], &o["grasp_base"]);
        for k in ["approach_m", "grasp_m"] {
            let p = v3(g, k);
            let q = b * nalgebra::Vector4::new(p[0], p[1], p[2], 1.0);
            let pb = v3(gb, k);
            assert!((0..3).all(|i| (pb[i] - q[i]).abs() < 1e-9), "{k}: {pb:?} vs {q:?}");
        }
        assert_eq!(f(gb, "opening_m"), f(g, "opening_m"));
        grasped += 1;
    }
    assert!(grasped >= 2, "{}", lines[0]);
}

#[test]
fn a_gripper_table_decides_and_an_object_no_gripper_takes_says_why() {
    let dir = tempfile::tempdir().unwrap();
    scenes(dir.path(), 2, 1);
    let table = dir.path().join("grippers.json");
    std::fs::write(
        &table,
        r#"{"grippers": [{"name": "tiny", "kind": "parallel", "opening_m": [0.0, 0.03], "finger_length_m": 0.05, "shapes": ["cuboid", "cylinder"]}]}"#,
    )
    .unwrap();
    let name = |ext: &str| dir.path().join(format!("grasp_0002.{ext}")).to_string_lossy().into_owned();
    let r =
        run(&["grasp", "--ply", &name("ply"), "--rig", &name("rig.json"), "--grippers", table.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    for o in r.json()["objects"].as_array().unwrap() {
        assert_eq!(o["reachable"], false, "every object is wider than 1 cm: {o}");
        assert!(o["reason"].as_str().unwrap().contains("tiny opens 0.000–0.030 m"), "{o}");
        assert!(o["gripper"].is_null() && o["grasp"].is_null());
    }
}

#[test]
fn a_bad_gripper_table_or_a_rig_without_the_platform_exits_2_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    scenes(dir.path(), 2, 1);
    let name = |ext: &str| dir.path().join(format!("grasp_0002.{ext}")).to_string_lossy().into_owned();
    let table = dir.path().join("typo.json");
    std::fs::write(
        &table,
        r#"{"grippers": [{"name": "p", "kind": "parallel", "opening": [0.0, 0.08], "finger_length_m": 0.05, "shapes": ["cuboid"]}]}"#,
    )
    .unwrap();
    let r =
        run(&["grasp", "--ply", &name("ply"), "--rig", &name("rig.json"), "--grippers", table.to_str().unwrap()], None);
    assert_fails(&r, 2, &["typo.json", "unknown field `opening`"]);
    let mut rig: Value = serde_json::from_str(&std::fs::read_to_string(name("rig.json")).unwrap()).unwrap();
    rig.as_object_mut().unwrap().remove("camera_to_platform");
    let bare = dir.path().join("bare.json");
    std::fs::write(&bare, rig.to_string()).unwrap();
    let r = run(&["grasp", "--ply", &name("ply"), "--rig", bare.to_str().unwrap()], None);
    assert_fails(&r, 2, &["bare.json", "no camera_to_platform"]);
    let r = run(&["grasp", "--ply", &name("ply")], None);
    assert_eq!(r.code, 2, "--ply needs --rig");
    let r = run(&["grasp", "--ply", &name("ply"), "--rig", &name("rig.json"), "--min-confidence", "2"], None);
    assert_fails(&r, 2, &["--min-confidence"]);
}

#[test]
fn help_explains_every_flag_with_units() {
    let r = run(&["grasp", "--help"], None);
    assert_eq!(r.code, 0);
    for flag in [
        "--ply",
        "--depth",
        "--frames",
        "--rig",
        "--grippers",
        "--clearance-m",
        "--approach-m",
        "--hold-m",
        "--min-confidence",
    ] {
        assert!(r.stdout.contains(flag), "{flag}");
    }
    assert!(r.stdout.contains("metres") && r.stdout.contains("camera_to_base"));
}

/// An ASCII PLY of `pts`, platform points (metres) seen by a camera 1 m
/// straight above the origin, in that camera's frame; and its rig.
fn platform_cloud(dir: &Path, name: &str, pts: &[[f64; 3]]) -> (String, String) {
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        pts.len()
    );
    for [x, y, z] in pts {
        ply += &format!("{x} {} {}\n", -y, 1.0 - z);
    }
    let (p, r) = (dir.join(format!("{name}.ply")), dir.join(format!("{name}.rig.json")));
    std::fs::write(&p, ply).unwrap();
    let rig = r#"{"camera": {"width": 640, "height": 480, "fx": 320, "fy": 320, "cx": 319.5, "cy": 239.5},
        "camera_to_platform": [[1,0,0,0],[0,-1,0,0],[0,0,-1,1],[0,0,0,1]]}"#;
    std::fs::write(&r, rig).unwrap();
    (p.to_string_lossy().into_owned(), r.to_string_lossy().into_owned())
}

#[test]
fn degenerate_clouds_get_an_answer_never_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let wall: Vec<[f64; 3]> =
        (0..60).flat_map(|i| (0..40).map(move |j| [0.0, i as f64 * 0.002, 0.03 + j as f64 * 0.002])).collect();
    let same = vec![[0.1, 0.1, 0.1]; 500];
    let chain: Vec<[f64; 3]> = (0..3000).map(|i| [i as f64 * 0.01, i as f64 * 0.01, 0.1]).collect();
    let tiny: Vec<[f64; 3]> = (0..12).map(|i| [i as f64 * 0.001, 0.0, 0.05]).collect();
    for (name, pts) in [("wall", wall), ("same", same), ("chain", chain), ("tiny", tiny)] {
        let (ply, rig) = platform_cloud(dir.path(), name, &pts);
        let r = run(&["grasp", "--ply", &ply, "--rig", &rig], None);
        assert!(!r.stderr.contains("panicked"), "{name}: {}", r.stderr);
        assert!(r.code == 0 || r.code == 1, "{name}: exit {} {}", r.code, r.stderr);
        let j = r.json();
        assert_eq!(j["schema"], "freightsense.grasp.v1", "{name}");
        if r.code == 1 {
            assert_eq!(j["error"]["kind"], "no_box", "{name}: {j}");
        } else {
            for o in j["objects"].as_array().unwrap() {
                assert!(o["reachable"] == false || f(o, "confidence") >= 0.75, "{name}: {o}");
            }
        }
    }
}
