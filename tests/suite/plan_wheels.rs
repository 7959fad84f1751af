//! `plan-wheels`: the kinematics against rigid-body truth on generated poses,
//! the output fields, the edge rule, the paper's stop rule over a replayed
//! log, and bad platform files and poses.

use crate::common::{arg, assert_fails, data, run};
use freightsense::plan_wheels::{BoxFootprint, Goal, PlanParams, Platform, plan, rpm, surface_speed};
use serde_json::{Value, json};

#[test]
fn the_shipped_platform_is_the_papers() {
    let text = std::fs::read_to_string(data("platform/paper.json")).unwrap();
    let shipped = Platform::from_json(&text).unwrap();
    assert_eq!(shipped, Platform::from_json(&serde_json::to_string(&Platform::paper()).unwrap()).unwrap());
}

#[test]
fn every_plan_on_generated_poses_is_exact_rigid_motion_within_max_rpm() {
    let p = Platform::paper();
    let (mut plans, mut phases, mut scaled) = (0, 0, 0);
    for (pose, goal, params) in freightsense_synth::plan_cases::plan_cases(&p, 9, 2000) {
        let Ok(pl) = plan(&p, &pose, &goal, &params) else { continue };
        plans += 1;
        for ph in &pl.phases {
            phases += 1;
            scaled += (ph.scale < 1.0) as usize;
            let (m, residual) = ph.forward.expect("enough wheels to fix the motion");
            assert!(residual < 1e-9, "residual {residual}");
            assert!((m.omega_rad_s - ph.motion.omega_rad_s).abs() < 1e-9);
            assert!((m.v_mps[0] - ph.motion.v_mps[0]).abs() < 1e-9 && (m.v_mps[1] - ph.motion.v_mps[1]).abs() < 1e-9);
            for c in &ph.wheels {
                let w = p.wheels.iter().find(|w| w.id == c.id).unwrap();
                assert!(c.speed_rpm.abs() <= w.max_rpm + 1e-9, "wheel {} at {} rpm", c.id, c.speed_rpm);
            }
        }
    }
    assert!(plans > 1500 && phases > 2500, "{plans} plans, {phases} phases");
    assert!(scaled > 100, "the max-rpm scaling was exercised: {scaled}");
}

#[test]
fn the_papers_rotation_time_is_a_quarter_of_the_rigid_body_one() {
    // Four wheels on the circle of radius R all run at v0 = ωR: their
    // speeds do not add, so t = θR / v0, not θR / (4 v0).
    let p = Platform::paper();
    let pose = BoxFootprint { center_m: [0.0, 0.0], yaw_deg: 10.0, size_m: [0.25, 0.25] };
    let pl = plan(&p, &pose, &Goal { yaw_deg: Some(40.0), xy_m: None }, &PlanParams::default()).unwrap();
    let ph = &pl.phases[0];
    let on_circle: Vec<_> = ph.wheels.iter().filter(|c| p.rotation_circle.wheel_ids.contains(&c.id)).collect();
    assert_eq!(on_circle.len(), 4);
    let v0 = 0.1 * ph.motion.omega_rad_s.abs();
    for c in on_circle {
        let w = p.wheels.iter().find(|w| w.id == c.id).unwrap();
        assert!((c.speed_rpm - rpm(w, surface_speed(w, &ph.motion, &pose.center_m))).abs() < 1e-9);
        assert!((c.speed_rpm.abs() - rpm(w, v0)).abs() < 1e-9);
    }
    assert!((pl.rotate_s - 30f64.to_radians() * 0.1 / v0).abs() < 1e-9);
    assert!((pl.paper_rotate_s.unwrap() - pl.rotate_s / 4.0).abs() < 1e-12);
}

fn pose_file(dir: &std::path::Path, name: &str, center: [f64; 2], yaw: f64, size: [f64; 2]) -> String {
    let p = dir.join(name);
    let v = json!({"schema": "freightsense.cloud-obb.v1", "frame": "platform", "center_m": [center[0], center[1], 0.2],
        "yaw_deg": yaw, "size_m": [size[0], size[1], 0.2]});
    std::fs::write(&p, v.to_string()).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn a_fuse_result_becomes_module_and_wheel_commands() {
    let fused = crate::common::fuse_boxes_0007();
    assert_eq!(fused.code, 0, "{}", fused.stderr);
    let dir = tempfile::tempdir().unwrap();
    let viz = dir.path().join("p.png");
    let r = run(
        &[
            "plan-wheels",
            "--platform",
            &arg("platform/paper.json"),
            "--pose",
            "-",
            "--target-yaw-deg",
            "0",
            "--target-xy-m",
            "0.3,0.1",
            "--viz",
            viz.to_str().unwrap(),
        ],
        Some(fused.stdout.as_bytes()),
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!(o["schema"], "freightsense.plan-wheels.v1");
    assert_eq!(o["pose_used"], true);
    let yaw = fused.json()["yaw_deg"].as_f64().unwrap();
    assert!((o["yaw_error_deg"].as_f64().unwrap() + yaw).abs() < 1e-9);
    let modules = o["modules"].as_array().unwrap();
    assert_eq!(modules.len(), 20);
    assert!(modules.iter().any(|m| m["active"] == true) && modules.iter().all(|m| m["d_m"].is_number()));
    let wheels = o["wheels"].as_array().unwrap();
    assert!(!wheels.is_empty());
    for w in wheels {
        assert!(w["speed_rpm"].as_f64().unwrap().abs() <= 120.0 && w["duration_s"].as_f64().unwrap() > 0.0);
    }
    let phases = o["phases"].as_array().unwrap();
    assert_eq!((phases[0]["kind"].as_str(), phases[1]["kind"].as_str()), (Some("rotate"), Some("translate")));
    let rotate_s = o["rotate_s"].as_f64().unwrap();
    assert!((rotate_s - yaw.abs() / 30.0 / phases[0]["scale"].as_f64().unwrap()).abs() < 1e-9);
    assert!((o["paper_rotate_s"].as_f64().unwrap() * 4.0 - rotate_s).abs() < 1e-9);
    assert!(o["translate_s"].as_f64().unwrap() > 0.0);
    assert!(phases[1]["forward_check"]["max_residual_mps"].as_f64().unwrap() < 1e-9);
    assert!(image::open(&viz).is_ok());
}

#[test]
fn a_box_on_the_edge_wheels_is_drawn_inward_first() {
    let dir = tempfile::tempdir().unwrap();
    // Over the left border (x from -0.75), touching the edge wheels at x = -0.69.
    let pose = pose_file(dir.path(), "edge.json", [-0.6, 0.1], 0.0, [0.3, 0.2]);
    let r = run(
        &["plan-wheels", "--platform", &arg("platform/paper.json"), "--pose", &pose, "--target-yaw-deg", "30"],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!(o["pose_used"], false);
    let ph = &o["phases"].as_array().unwrap()[0];
    assert_eq!(ph["kind"], "inward");
    assert!(ph["motion"]["v_mps"][0].as_f64().unwrap() > 0.0, "inward is +x here: {}", ph["motion"]);
    assert_eq!(o["rotate_s"], 0.0);
    // Until its left side (x = -0.75) is past the edge wheels at -0.69.
    assert!((o["translate_s"].as_f64().unwrap() * ph["motion"]["v_mps"][0].as_f64().unwrap() - 0.06).abs() < 1e-9);
}

#[test]
fn the_papers_stop_rule_stops_at_record_36_for_good() {
    // The paper's Table 3: 71.24° at the first record, 0.962° at record 36,
    // then the overshoot readings (1.445°) and 0.138° at the end. The
    // records in between are not in the issue's text and are interpolated
    // here (geometric decay); the named values are the paper's.
    let mut angles: Vec<f64> = (0..35).map(|k| 71.24 * (1.2f64 / 71.24).powf(k as f64 / 34.0)).collect();
    angles.extend([0.962, 1.445, 1.1, 0.7, 0.138]);
    let dir = tempfile::tempdir().unwrap();
    let lines: Vec<String> = angles
        .iter()
        .map(|a| json!({"schema": "freightsense.fuse.v1", "center_m": [0.0, 0.0, 0.2], "yaw_deg": a, "size_m": [0.3, 0.2, 0.2]}).to_string())
        .collect();
    let poses = dir.path().join("poses.jsonl");
    std::fs::write(&poses, lines.join("\n")).unwrap();
    let paper = arg("platform/paper.json");
    let plan = |extra: &[&str]| {
        let mut args =
            vec!["plan-wheels", "--platform", &paper, "--poses", poses.to_str().unwrap(), "--target-yaw-deg", "0"];
        args.extend(extra);
        let r = run(&args, None);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let out: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        (r, out)
    };
    let (r, out) = plan(&[]);
    assert_eq!(out.len(), angles.len());
    for (k, o) in out.iter().enumerate() {
        assert_eq!(o["frame"], k);
        let rotating = o["rotate_s"].as_f64().unwrap() > 0.0;
        assert_eq!(rotating, k < 35, "record {}: {}°", k + 1, angles[k]);
        assert_eq!(o["stopped"], k >= 35);
        // Stopped is stopped: no wheel speed in the plan, and `send` stops every wheel.
        let wheels = o["wheels"].as_array().unwrap();
        if k >= 35 {
            assert!(wheels.is_empty() && o["phases"].as_array().unwrap().is_empty(), "record {}: {o}", k + 1);
        } else {
            assert!(wheels.iter().all(|w| w["duration_s"].as_f64().unwrap() > 0.0), "record {}: {o}", k + 1);
        }
    }
    let sent = run(&["send", "--dry-run", "-"], Some(r.stdout.as_bytes()));
    assert_eq!(sent.code, 0, "{}", sent.stderr);
    let frames: Vec<Value> = sent.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let stops: Vec<&Value> = frames.iter().filter(|f| f["command"] == "stop_all").collect();
    assert_eq!(stops.len(), angles.len() - 35, "one stop_all per stopped record");
    assert!(stops.iter().all(|f| f["frame_hex"].as_str().unwrap().starts_with("a5 01 03 00")));
    // The frames of the stopped records are the last five, and nothing but stop_all.
    assert!(frames[frames.len() - 5..].iter().all(|f| f["command"] == "stop_all"));
    // Without hysteresis the overshoot would restart it.
    let (_, out) = plan(&["--restart-deg", "1"]);
    assert!(out[36]["rotate_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_platforms_and_poses_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let base: Value = serde_json::from_str(&std::fs::read_to_string(data("platform/paper.json")).unwrap()).unwrap();
    let pose = pose_file(dir.path(), "ok.json", [0.0, 0.0], 10.0, [0.3, 0.2]);
    let try_platform = |name: &str, edit: &dyn Fn(&mut Value)| {
        let mut v = base.clone();
        edit(&mut v);
        let p = dir.path().join(name);
        std::fs::write(&p, v.to_string()).unwrap();
        run(&["plan-wheels", "--platform", p.to_str().unwrap(), "--pose", &pose, "--target-yaw-deg", "0"], None)
    };
    let r = try_platform("dup.json", &|v| v["wheels"][1]["id"] = v["wheels"][0]["id"].clone());
    assert_fails(&r, 2, &["dup.json", "wheel id 10 appears twice"]);
    let r = try_platform("zero.json", &|v| v["wheels"][3]["drive_dir"] = json!([0.0, 0.0]));
    assert_fails(&r, 2, &["zero.json", "wheel 13", "drive_dir is zero"]);
    let r = try_platform("far.json", &|v| v["wheels"][5]["position_m"] = json!([3.0, 3.0]));
    assert_fails(&r, 2, &["far.json", "wheel 15", "outside its module"]);
    let outside = pose_file(dir.path(), "out.json", [2.0, 0.0], 0.0, [0.3, 0.2]);
    let r = run(
        &["plan-wheels", "--platform", &arg("platform/paper.json"), "--pose", &outside, "--target-yaw-deg", "0"],
        None,
    );
    assert_fails(&r, 1, &["outside the platform"]);
    assert_eq!(r.json()["error"]["kind"], "outside_platform");
    let r = run(&["plan-wheels", "--platform", &arg("platform/paper.json"), "--pose", &pose], None);
    assert_fails(&r, 2, &["--target-yaw-deg"]);
    let fitted = dir.path().join("fitted.json");
    std::fs::write(&fitted, r#"{"schema":"freightsense.cloud-obb.v1","pose_frame":"fitted_plane","center_m":[0,0,0.2],"yaw_deg":3,"size_m":[0.3,0.2,0.2]}"#).unwrap();
    let r = run(
        &[
            "plan-wheels",
            "--platform",
            &arg("platform/paper.json"),
            "--pose",
            fitted.to_str().unwrap(),
            "--target-yaw-deg",
            "0",
        ],
        None,
    );
    assert_fails(&r, 2, &["fitted.json", "fitted_plane"]);
}
