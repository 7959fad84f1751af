//! `vo-odometry`: accuracy of the downward odometer on generated floor runs
//! against their truth (the issue's figures), and the subcommand's output,
//! TUM file, resets and bad input.

use crate::common::{RosImage, arg, assert_fails, cdr_bytes, data, header, run};
use freightsense::vo_odometry::trajectory::{evaluate, read_tum, yaw};
use freightsense::vo_odometry::{DownwardParams, Tracking};
use freightsense_synth::odometry::{FloorRun, FloorRunOptions, RunKind, run_odometer};
use serde_json::{Value, json};
use std::path::Path;

/// `freightsense vo-odometry ARGS`.
fn vo(args: &[&str]) -> crate::common::Run {
    run(&[&["vo-odometry"], args].concat(), None)
}

/// A path as an argument.
fn s(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

fn lines(stdout: &str) -> Vec<Value> {
    stdout.lines().map(|l| serde_json::from_str(l).expect("a JSON line")).collect()
}

fn check_run(kind: RunKind) {
    let run = FloorRun::new(kind, 1, FloorRunOptions::default());
    let r = run_odometer(&run, DownwardParams::default()).unwrap();
    let e = r.evaluation;
    assert_eq!(r.lost_frames, 0, "{}: lost frames", r.name);
    // Every frame is measured and says so, and none is off by more than 3σ of what it states.
    for (k, f) in r.errors.iter().enumerate() {
        assert_eq!(f.tracking, Tracking::Ok, "{}: frame {k} {f:?}", r.name);
        assert!(f.step_ratio() <= 3.0, "{}: frame {k} off by {:.1}σ: {f:?}", r.name, f.step_ratio());
    }
    assert!(e.drift_pct <= 0.5, "{}: drift {:.3}% of {:.2} m", r.name, e.drift_pct, e.path_length_m);
    assert!(e.heading_rmse_deg <= 0.5, "{}: heading RMSE {:.3}°", r.name, e.heading_rmse_deg);
    // A standing robot stays put: over every standstill the pose moves less than 0.2 mm.
    let truth = run.truth();
    for w in r.estimates.windows(2).zip(truth.windows(2)) {
        let (est, tru) = w;
        let still = (tru[1].pose.translation.vector - tru[0].pose.translation.vector).norm() < 1e-9
            && tru[0].pose.rotation.angle_to(&tru[1].pose.rotation) < 1e-9;
        if still {
            let moved = (est[1].pose.translation.vector - est[0].pose.translation.vector).norm();
            assert!(moved < 2e-4, "{}: moved {:.3} mm while standing", r.name, moved * 1e3);
        }
    }
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn straight_run_with_sideways_move_and_standstill() {
    check_run(RunKind::Straight);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn a_370_degree_spin_on_the_spot_then_an_arc() {
    check_run(RunKind::SpinArc);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn omni_drive_over_near_uniform_patches() {
    check_run(RunKind::Omni);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn forward_at_1_m_per_s_over_a_saw_cut_joint_and_a_lane_line() {
    check_run(RunKind::Joint);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn binned_frames_a_fast_spin_with_the_camera_far_off_centre_and_glossy_epoxy() {
    check_run(RunKind::SpinOffset);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn binned_frames_a_creep_and_stops_over_two_glossy_epoxy_patches() {
    check_run(RunKind::OmniCreep);
}

/// On a plain floor (no grain: the run's lanes and joint only) motion along
/// a line is unobservable: no frame may claim `ok` while off by more than 3σ
/// of what it states, and every stated σ is a number or unbounded, never NaN.
fn check_plain(kind: RunKind) {
    let run = FloorRun::new(kind, 1, FloorRunOptions { plain: true, ..Default::default() });
    let r = run_odometer(&run, DownwardParams::default()).unwrap();
    let degraded = r.errors.iter().filter(|f| f.tracking == Tracking::Degraded).count();
    assert!(degraded > 0, "{}: a line on a plain floor is measured across it, degraded", r.name);
    for (k, f) in r.errors.iter().enumerate() {
        let s = f.sigma;
        assert!(
            ![s.step_position_m, s.step_yaw_rad, s.position_m, s.yaw_rad].iter().any(|v| v.is_nan()),
            "{}: frame {k} states a NaN σ: {f:?}",
            r.name
        );
        if f.tracking == Tracking::Ok {
            assert!(f.step_ratio() <= 3.0, "{}: ok frame {k} off by {:.1}σ: {f:?}", r.name, f.step_ratio());
        }
    }
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn a_plain_floor_s_joint_and_lane_at_1_m_per_s_are_never_ok_while_wrong() {
    check_plain(RunKind::Joint);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn a_plain_floor_s_lane_under_a_spin_and_an_arc_is_never_ok_while_wrong() {
    check_plain(RunKind::SpinArc);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn a_camera_5_mm_higher_than_the_rig_says_shrinks_the_path_by_its_height_ratio() {
    for dh in [0.005, -0.005] {
        let run = FloorRun::new(RunKind::Straight, 1, FloorRunOptions { height_error_m: dh, ..Default::default() });
        let r = run_odometer(&run, DownwardParams::default()).unwrap();
        let truth = run.truth();
        let length = |p: &mut dyn Iterator<Item = nalgebra::Vector3<f64>>| {
            let v: Vec<_> = p.collect();
            v.windows(2).map(|w| (w[1] - w[0]).norm()).sum::<f64>()
        };
        let est = length(
            &mut r.estimates.iter().map(|e| nalgebra::Vector3::new(e.pose.translation.x, e.pose.translation.y, 0.0)),
        );
        let tru = length(&mut truth.iter().map(|s| s.pose.translation.vector));
        let want = 0.15 / (0.15 + dh);
        assert!((est / tru - want).abs() < 0.002, "height {dh}: scale {:.4}, want {want:.4}", est / tru);
        assert!(r.evaluation.drift_pct > 2.0, "a 5 mm height error is a >2% drift: {:?}", r.evaluation);
    }
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn the_paper_s_histogram_filter_and_ransac_run_on_tracked_matches() {
    use freightsense::vo_odometry::Method;
    use freightsense::vo_odometry::matches::Filter;
    let run = FloorRun::new(RunKind::Straight, 2, FloorRunOptions::default());
    for filter in [Filter::Ransac, Filter::Histogram] {
        let params = DownwardParams { method: Method::Matches, filter, ..Default::default() };
        let r = run_odometer(&run, params).unwrap();
        assert_eq!(r.lost_frames, 0);
        assert!(r.evaluation.drift_pct < 1.0, "{filter:?}: {:?}", r.evaluation);
        assert!(r.estimates.iter().skip(1).all(|e| e.matches.is_some_and(|m| m >= e.inliers)));
    }
}

#[test]
fn the_shipped_run_gives_json_lines_and_a_tum_file_evo_reads() {
    let dir = tempfile::tempdir().unwrap();
    let tum = dir.path().join("est.tum");
    let viz = dir.path().join("traj.png");
    let r = vo(&["--frames", &arg("synth/floor_straight_0001"), "--tum", s(&tum), "--viz", s(&viz)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 8);
    for (k, l) in out.iter().enumerate() {
        assert_eq!(l["schema"], "freightsense.vo-odometry.v1");
        assert_eq!(l["index"], k);
        assert_eq!(l["tracking"], "ok");
        assert_eq!(l["method"], "dense");
        assert_eq!(l["frame"], l["timestamp_ns"].as_u64().unwrap().to_string());
        for key in ["x_m", "y_m", "yaw_deg"] {
            assert!(l["pose"][key].is_f64(), "{l}");
        }
        // What it states of itself: sub-millimetre over eight frames, the first frame exact.
        for key in ["step_position_m", "position_m"] {
            let v = l["sigma"][key].as_f64().unwrap();
            assert!((0.0..1e-3).contains(&v) && (k > 0 || v == 0.0), "{l}");
        }
        assert!(l["sigma"]["yaw_deg"].as_f64().is_some_and(|v| (0.0..0.1).contains(&v)), "{l}");
        assert!(l["prior_ratio"].as_f64().is_some_and(|v| (0.0..=1.0).contains(&v)), "{l}");
        assert!(l["isotropy"].as_f64().is_some_and(|v| (0.0..=1.0).contains(&v)), "{l}");
    }
    let truth_path = data("synth/floor_straight_0001/truth.tum");
    let truth = read_tum(&std::fs::read_to_string(&truth_path).unwrap(), &truth_path).unwrap();
    let est = read_tum(&std::fs::read_to_string(&tum).unwrap(), &tum).unwrap();
    assert_eq!(est.len(), 8);
    let e = evaluate(&truth, &est).unwrap();
    assert!(e.path_length_m > 0.09 && e.final_error_m < 2e-4, "{e:?}");
    // The JSON and the TUM file tell the same poses.
    let last = out.last().unwrap();
    assert!((est[7].pose.translation.x - last["pose"]["x_m"].as_f64().unwrap()).abs() < 1e-8);
    assert!((yaw(&est[7].pose).to_degrees() - last["pose"]["yaw_deg"].as_f64().unwrap()).abs() < 1e-6);
    assert!(image::open(&viz).unwrap().width() == 1024);
}

/// The shipped run copied into a temporary folder to be damaged.
fn copy_run() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(data("synth/floor_straight_0001")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, dir.path().join(p.file_name().unwrap())).unwrap();
    }
    dir
}

fn frame_names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png") && n.chars().next().unwrap().is_ascii_digit())
        .collect();
    v.sort();
    v
}

#[test]
fn an_unreadable_frame_is_lost_with_its_index_and_odometry_carries_on() {
    let dir = copy_run();
    let names = frame_names(dir.path());
    std::fs::write(dir.path().join(&names[3]), b"not a png").unwrap();
    let r = vo(&["--frames", s(dir.path())]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains(&names[3]) && r.stderr.contains("1 of 8 frames failed"), "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 8);
    assert_eq!(out[3]["tracking"], "lost");
    assert_eq!(out[3]["index"], 3);
    assert!(out[3]["error"]["message"].as_str().unwrap().contains("cannot decode image"), "{}", out[3]);
    // Over the gap the pose is the last velocity's prediction: within 3 mm
    // (the robot accelerates at 1.5 m/s², ½·a·dt² = 1.7 mm) and within its
    // stated error of where the whole run puts that frame, though the robot
    // moved 10 mm since the last (holding it would be that far off); the
    // stated error grows, and the next frame aligns across the gap, found
    // again but not yet trusted.
    let clean = vo(&["--frames", &arg("synth/floor_straight_0001")]);
    let clean = lines(&clean.stdout);
    let x = |l: &Value| l["pose"]["x_m"].as_f64().unwrap();
    let off = (x(&out[3]) - x(&clean[3])).abs();
    let stated = out[3]["sigma"]["step_position_m"].as_f64().unwrap();
    assert!(off < 3e-3 && off < stated, "{} against {}", out[3], clean[3]);
    assert!((x(&out[2]) - x(&clean[3])).abs() > 5e-3, "{} against {}", out[2]["pose"], clean[3]["pose"]);
    let sigma = |k: usize| out[k]["sigma"]["position_m"].as_f64().unwrap();
    assert!(sigma(3) > sigma(2) + 1e-3, "{} then {}", sigma(2), sigma(3));
    assert_eq!(out[4]["tracking"], "degraded");
    // The frame that ends the gap says which frames went unmeasured, and so does stderr.
    let gap = &out[4]["gap"];
    assert_eq!(
        (&gap["first_index"], &gap["last_index"], &gap["frames"]),
        (&json!(3), &json!(3), &json!(1)),
        "{}",
        out[4]
    );
    assert!((gap["unmeasured_s"].as_f64().unwrap() - 2.0 / 30.0).abs() < 1e-3, "{gap}");
    assert!(r.stderr.contains("frame 3 lost (0.07 s unmeasured)"), "{}", r.stderr);
    assert!(
        out.iter().enumerate().all(|(k, l)| (k == 4) != l["gap"].is_null()),
        "only the frame after the gap has one"
    );
    for k in [4, 7] {
        let dx = out[k]["pose"]["x_m"].as_f64().unwrap() - clean[k]["pose"]["x_m"].as_f64().unwrap();
        assert!(dx.abs() < 2e-4, "frame {k}: {dx}");
    }
}

#[test]
fn a_frame_of_another_size_is_lost_and_named() {
    let dir = copy_run();
    let names = frame_names(dir.path());
    image::GrayImage::new(640, 480).save(dir.path().join(&names[5])).unwrap();
    let r = vo(&["--frames", s(dir.path())]);
    assert_eq!(r.code, 1);
    let out = lines(&r.stdout);
    assert_eq!(out[5]["tracking"], "lost");
    let msg = out[5]["error"]["message"].as_str().unwrap();
    assert!(msg.contains(&names[5]) && msg.contains("640×480") && msg.contains("808×608"), "{msg}");
    assert_eq!(out[6]["tracking"], "degraded");
}

#[test]
fn dark_and_flat_frames_of_the_wrong_size_or_equal_are_refused() {
    let dir = copy_run();
    let d = dir.path();
    image::GrayImage::new(404, 304).save(d.join("small.png")).unwrap();
    let r = vo(&["--frames", s(d), "--dark", s(&d.join("small.png")), "--flat", s(&d.join("flat.png"))]);
    assert_fails(&r, 2, &["small.png", "404×304", "808×608"]);
    let dark = d.join("dark.png");
    let r = vo(&["--frames", s(d), "--dark", s(&dark), "--flat", s(&dark)]);
    assert_fails(&r, 2, &["dark.png", "no brighter than the dark frame"]);
}

#[test]
fn an_empty_folder_and_a_rig_without_mounting_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(data("synth/floor_straight_0001/rig.json"), dir.path().join("rig.json")).unwrap();
    let r = vo(&["--frames", s(dir.path())]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("no frames"), "{}", r.stderr);
    let rig = dir.path().join("bare.json");
    std::fs::write(&rig, r#"{"camera": {"width": 808, "height": 608, "fx": 750, "fy": 750, "cx": 404, "cy": 304}}"#)
        .unwrap();
    let r = vo(&["--frames", &arg("synth/floor_straight_0001"), "--rig", s(&rig)]);
    assert_fails(&r, 2, &["bare.json", "no camera_to_robot"]);
}

#[test]
fn a_reset_moves_the_trajectory_onto_the_tag_map() {
    let dir = tempfile::tempdir().unwrap();
    let resets = dir.path().join("resets.jsonl");
    let clean = lines(&vo(&["--frames", &arg("synth/floor_straight_0001")]).stdout);
    let t4 = clean[4]["timestamp_ns"].as_u64().unwrap();
    std::fs::write(
        &resets,
        format!("{{\"timestamp_ns\": {t4}, \"robot_pose\": {{\"x_m\": 5.0, \"y_m\": 2.0, \"yaw_deg\": 90.0}}}}\n{{\"timestamp_ns\": 1, \"robot_pose\": null}}\n"),
    )
    .unwrap();
    let out = lines(&vo(&["--frames", &arg("synth/floor_straight_0001"), "--resets", s(&resets)]).stdout);
    assert_eq!(out[4]["reset"], true);
    assert_eq!(out[4]["pose"]["x_m"], 5.0);
    // A heading is directed: 90° stays 90°, not a box's undirected −90°.
    assert!((out[4]["pose"]["yaw_deg"].as_f64().unwrap() - 90.0).abs() < 1e-9, "{}", out[4]["pose"]);
    // After it, the robot's forward motion runs along the world's +y.
    let fwd = clean[7]["pose"]["x_m"].as_f64().unwrap() - clean[4]["pose"]["x_m"].as_f64().unwrap();
    let dy = out[7]["pose"]["y_m"].as_f64().unwrap() - 2.0;
    assert!((dy - fwd).abs() < 1e-4 && (out[7]["pose"]["x_m"].as_f64().unwrap() - 5.0).abs() < 1e-3, "{dy} vs {fwd}");
    // A fix half-way between two frames is within 20 ms of both: it resets
    // the first, once, and the motion to the second is kept.
    let (t5, t6) = (clean[5]["timestamp_ns"].as_u64().unwrap(), clean[6]["timestamp_ns"].as_u64().unwrap());
    assert!(t6 - t5 <= 40_000_000, "frames {} ms apart", (t6 - t5) / 1_000_000);
    let mid = t5 + (t6 - t5) / 2;
    std::fs::write(
        &resets,
        format!("{{\"timestamp_ns\": {mid}, \"robot_pose\": {{\"x_m\": 5.0, \"y_m\": 2.0, \"yaw_deg\": 90.0}}}}\n"),
    )
    .unwrap();
    let out = lines(&vo(&["--frames", &arg("synth/floor_straight_0001"), "--resets", s(&resets)]).stdout);
    assert_eq!((out[5]["reset"].as_bool(), out[6]["reset"].as_bool()), (Some(true), Some(false)));
    let fwd = clean[6]["pose"]["x_m"].as_f64().unwrap() - clean[5]["pose"]["x_m"].as_f64().unwrap();
    assert!(fwd > 1e-3, "the robot moves {fwd} m between the two frames");
    assert!((out[6]["pose"]["y_m"].as_f64().unwrap() - 2.0 - fwd).abs() < 1e-4, "{} vs {fwd}", out[6]["pose"]);
    std::fs::write(&resets, "{\"timestamp_ns\": 5, \"robot_pose\": {\"x_m\": 1.0}}\n").unwrap();
    let r = vo(&["--frames", &arg("synth/floor_straight_0001"), "--resets", s(&resets)]);
    assert_fails(&r, 2, &["resets.jsonl", "entry 1", "y_m"]);
}

#[test]
fn the_first_frame_is_the_origin_and_tracking_is_reported() {
    let run_ = FloorRun::new(RunKind::Omni, 5, FloorRunOptions::default());
    let flat = freightsense::vo_odometry::flatfield::FlatField::new(&run_.dark_frame(), &run_.flat_frame()).unwrap();
    let mut odo =
        freightsense::vo_odometry::DownwardOdometer::new(&run_.rig(), flat, DownwardParams::default()).unwrap();
    let cache = run_.cache();
    let first = odo.process(run_.timestamp_ns(0), &run_.render(0, &cache)).unwrap();
    assert_eq!(first.pose, nalgebra::Isometry2::identity());
    assert_eq!(first.tracking, Tracking::Ok);
    // A frame of pure noise does not align: lost, pose held.
    let noise = image::GrayImage::from_fn(808, 608, |x, y| image::Luma([((x * 7919 + y * 104729) % 251) as u8]));
    let lost = odo.process(run_.timestamp_ns(1), &noise).unwrap();
    assert_eq!(lost.tracking, Tracking::Lost);
    assert_eq!(lost.pose, first.pose);
}

#[test]
fn a_recording_of_mono8_frames_gives_the_same_trajectory_as_the_folder() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("floor.mcap");
    let folder = data("synth/floor_straight_0001");
    let names = frame_names(&folder);
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&p).unwrap());
        let opts = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).chunk_size(Some(1 << 20));
        let mut w = opts.create(file).unwrap();
        let schema = w.add_schema("sensor_msgs/msg/Image", "ros2msg", b"").unwrap();
        let ch = w.add_channel(schema, "/floor/image_raw", "cdr", &Default::default()).unwrap();
        for (k, n) in names.iter().enumerate() {
            let t: u64 = n.trim_end_matches(".png").parse().unwrap();
            let g = image::open(folder.join(n)).unwrap().to_luma8();
            let msg = RosImage {
                header: header(t),
                height: g.height(),
                width: g.width(),
                encoding: "mono8".into(),
                is_bigendian: 0,
                step: g.width(),
                data: g.into_raw(),
            };
            let h = mcap::records::MessageHeader { channel_id: ch, sequence: k as u32, log_time: t, publish_time: t };
            w.write_to_known_channel(&h, &cdr_bytes(&msg)).unwrap();
        }
        w.finish().unwrap();
    }
    let rig = folder.join("rig.json");
    let (dark, flat) = (folder.join("dark.png"), folder.join("flat.png"));
    let r =
        vo(&["--mcap", s(&p), "--topic", "/floor/image_raw", "--rig", s(&rig), "--dark", s(&dark), "--flat", s(&flat)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let from_mcap = lines(&r.stdout);
    let from_folder = lines(&vo(&["--frames", &arg("synth/floor_straight_0001")]).stdout);
    assert_eq!(from_mcap.len(), from_folder.len());
    for (a, b) in from_mcap.iter().zip(&from_folder) {
        assert_eq!(a["timestamp_ns"], b["timestamp_ns"]);
        assert_eq!(a["pose"], b["pose"]);
    }
    let u = vo(&["--mcap", s(&p), "--rig", s(&rig), "--dark", s(&dark), "--flat", s(&flat)]);
    assert_fails(&u, 2, &["/camera/camera/color/image_raw", "/floor/image_raw"]);
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn forward_rgbd_odometry_drifts_less_than_0_2_percent_and_stands_still() {
    use freightsense::vo_odometry::forward::ForwardParams;
    use freightsense_synth::room::{RoomRun, run_forward};
    let run = RoomRun::new(2);
    let r = run_forward(&run, ForwardParams::default()).unwrap();
    let e = r.evaluation;
    assert_eq!(r.lost_frames, 0);
    assert!(e.drift_pct <= 0.2, "drift {:.3}% of {:.2} m", e.drift_pct, e.path_length_m);
    assert!(e.heading_rmse_deg <= 0.2, "heading RMSE {:.3}°", e.heading_rmse_deg);
    // Over each standstill (the first 0.3 s, the pause after the straight
    // run) the pose does not creep: from its first frame to its last it moves
    // less than 3 mm, the odometer's frame-to-frame noise.
    let truth = run.truth();
    let still: Vec<bool> = (0..truth.len())
        .map(|k| {
            k > 0
                && (truth[k].pose.translation.vector - truth[k - 1].pose.translation.vector).norm() < 1e-9
                && truth[k].pose.rotation.angle_to(&truth[k - 1].pose.rotation) < 1e-9
        })
        .collect();
    let mut k = 0;
    let mut spans = 0;
    while k < still.len() {
        if !still[k] {
            k += 1;
            continue;
        }
        let start = k - 1;
        while k < still.len() && still[k] {
            k += 1;
        }
        let moved = (r.estimates[k - 1].pose.translation.vector - r.estimates[start].pose.translation.vector).norm();
        assert!(moved < 3e-3, "frames {start}–{}: moved {:.2} mm standing", k - 1, moved * 1e3);
        spans += 1;
    }
    assert!(spans >= 2);
}

#[test]
fn forward_mode_on_a_frame_folder_with_depth_and_its_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    freightsense_synth::room::RoomRun::new(3).write(dir.path(), 10..20).unwrap();
    let d = dir.path().to_str().unwrap();
    let tum = dir.path().join("est.tum");
    let r = vo(&["--mode", "forward", "--frames", d, "--tum", s(&tum)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 10);
    for l in &out {
        assert_eq!(l["tracking"], "ok", "{l}");
        assert_eq!(l["pose"]["position_m"].as_array().unwrap().len(), 3);
        assert_eq!(l["pose"]["rotation_quat_xyzw"].as_array().unwrap().len(), 4);
    }
    let truth = read_tum(&std::fs::read_to_string(dir.path().join("truth.tum")).unwrap(), Path::new("truth")).unwrap();
    let est = read_tum(&std::fs::read_to_string(&tum).unwrap(), &tum).unwrap();
    let e = evaluate(&truth, &est).unwrap();
    assert!(e.path_length_m > 0.05 && e.final_error_m < 0.01, "{e:?}");
    // The same run recorded (colour and depth on their own topics, one depth
    // frame left out) gives the folder's poses, and names the unpaired frame.
    let rig = freightsense::io::rig::Rig::load(&dir.path().join("rig.json")).unwrap();
    let list = |d: &Path, index| freightsense::io::frames::list_frames(d, index).unwrap();
    let (colours, depths) = (list(dir.path(), "frames.txt"), list(&dir.path().join("depth"), "depth.txt"));
    let mcap = dir.path().join("run.mcap");
    let mut w = freightsense::io::mcap_write::McapWriter::create(&mcap).unwrap();
    for (k, (c, d)) in colours.iter().zip(&depths).enumerate() {
        let rgb = freightsense::io::image::load_rgb(&c.path).unwrap();
        w.colour("/cam/color", c.timestamp_ns.unwrap(), "cam", &rgb).unwrap();
        if k != 7 {
            let depth = freightsense::io::image::load_depth(&d.path, rig.depth_scale).unwrap();
            w.depth("/cam/depth", d.timestamp_ns.unwrap(), "cam", &depth).unwrap();
        }
    }
    w.finish().unwrap();
    let rig_path = dir.path().join("rig.json");
    let args = ["--mode", "forward", "--mcap", s(&mcap), "--rig", s(&rig_path), "--topic", "/cam/color"];
    let r = vo(&[&args[..], &["--depth-topic", "/cam/depth"]].concat());
    assert_eq!(r.code, 1, "the unpaired frame fails the run at the end: {}", r.stderr);
    let recorded = lines(&r.stdout);
    assert_eq!(recorded.len(), 10);
    for (k, (m, f)) in recorded.iter().zip(&out).enumerate() {
        assert_eq!((&m["frame"], &m["timestamp_ns"]), (&f["frame"], &f["timestamp_ns"]));
        if k < 7 {
            assert_eq!(m["pose"], f["pose"], "frame {k}: the recording's frame is the folder's");
        }
    }
    assert_eq!(recorded[7]["tracking"], "lost");
    assert!(recorded[7]["error"]["message"].as_str().unwrap().contains("no depth frame within 20 ms"));
    assert_eq!(recorded[8]["tracking"], "ok");
    let r = vo(&[&args[..], &["--depth-topic", "/cam/nope"]].concat());
    assert_fails(&r, 2, &["run.mcap", "/cam/nope", "[/cam/color, /cam/depth]"]);
    // A depth frame missing: that frame is lost and named, the rest go on.
    let names = frame_names(&dir.path().join("depth"));
    std::fs::remove_file(dir.path().join("depth").join(&names[4])).unwrap();
    let index = std::fs::read_to_string(dir.path().join("depth/depth.txt")).unwrap();
    let kept: String = index.lines().filter(|l| !l.contains(&names[4])).map(|l| format!("{l}\n")).collect();
    std::fs::write(dir.path().join("depth/depth.txt"), kept).unwrap();
    let r = vo(&["--mode", "forward", "--frames", d, "--sync-tolerance-ms", "5"]);
    assert_eq!(r.code, 1);
    let out = lines(&r.stdout);
    assert_eq!(out[4]["tracking"], "lost");
    assert_eq!(out[4]["method"], "prediction");
    assert!(out[4]["error"]["message"].as_str().unwrap().contains("no depth frame within 5 ms"), "{}", out[4]);
    // Matched to the keyframe from before the unreadable frame: measured as well as any.
    assert_eq!(out[5]["tracking"], "ok");
    assert_eq!(out[5]["gap"]["first_index"], 4);
    let r = vo(&["--mode", "forward", "--frames", d, "--depth-frames", "/nonexistent"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
}

/// The pose of `truth` (100 Hz motion capture) at `t_ns`, interpolated.
fn truth_at(truth: &[freightsense::vo_odometry::trajectory::Stamped], t_ns: u64) -> nalgebra::Isometry3<f64> {
    let k = truth.partition_point(|s| s.timestamp_ns <= t_ns);
    assert!(k > 0 && k < truth.len(), "the ground truth covers {t_ns}");
    let (a, b) = (&truth[k - 1], &truth[k]);
    let f = (t_ns - a.timestamp_ns) as f64 / (b.timestamp_ns - a.timestamp_ns) as f64;
    let p = a.pose.translation.vector.lerp(&b.pose.translation.vector, f);
    nalgebra::Isometry3::from_parts(p.into(), a.pose.rotation.slerp(&b.pose.rotation, f))
}

#[test]
fn forward_mode_keeps_tracking_a_real_hand_held_turn_through_motion_blur() {
    // One second of TUM fr1/rpy (31 real frames, up to 90°/s, blurred; depth
    // taken 15 ms from each colour frame): the frames where corners fail are
    // measured by the dense alignment, none is lost, and the one-second
    // relative pose and the trajectory meet the issue's bars.
    let dir = tempfile::tempdir().unwrap();
    let tum = dir.path().join("est.tum");
    let frames = data("real/vo/tum_fr1_rpy_31");
    let r = vo(&["--mode", "forward", "--frames", s(&frames), "--tum", s(&tum)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let out = lines(&r.stdout);
    assert_eq!(out.len(), 31);
    for l in &out {
        assert_ne!(l["tracking"], "lost", "{l}");
        assert!(["dense", "features"].contains(&l["method"].as_str().unwrap()), "{l}");
        // A dense frame states its error; a blurred one more than a sharp one.
        if l["method"] == "dense" && l["index"] != 0 {
            let rot = l["sigma"]["step_rotation_deg"].as_f64().unwrap();
            let pos = l["sigma"]["step_position_m"].as_f64().unwrap();
            assert!(rot > 0.0 && rot < 10.0 && pos > 0.0 && pos < 0.5, "{l}");
        }
    }
    assert!(out.iter().filter(|l| l["method"] == "dense").count() >= 25, "the dense alignment refines the frames");
    let gt_path = frames.join("groundtruth.txt");
    let truth = read_tum(&std::fs::read_to_string(&gt_path).unwrap(), &gt_path).unwrap();
    let est = read_tum(&std::fs::read_to_string(&tum).unwrap(), &tum).unwrap();
    let gt: Vec<_> = est.iter().map(|e| truth_at(&truth, e.timestamp_ns)).collect();
    // The relative pose over the second (camera frames on both sides: the rig's camera_to_robot is the identity).
    let (first, last) = (0, est.len() - 1);
    let rel_gt = gt[first].inverse() * gt[last];
    let rel_est = est[first].pose.inverse() * est[last].pose;
    let err = rel_gt.inverse() * rel_est;
    let (rot_deg, trans_m) = (err.rotation.angle().to_degrees(), err.translation.vector.norm());
    assert!(rel_gt.rotation.angle().to_degrees() > 50.0, "the segment turns fast");
    assert!(rot_deg <= 3.0, "rotation error over 1 s {rot_deg:.2}°");
    assert!(trans_m <= 0.03, "translation error over 1 s {trans_m:.4} m");
    // ATE after the best rigid alignment of the positions.
    let from: Vec<_> = est.iter().map(|e| e.pose.translation.vector).collect();
    let to: Vec<_> = gt.iter().map(|g| g.translation.vector).collect();
    let (align, _) = freightsense::vo_odometry::trajectory::umeyama(&from, &to, false);
    let ate = (from
        .iter()
        .zip(&to)
        .map(|(f, t)| (align * nalgebra::Point3::from(*f) - t).coords.norm_squared())
        .sum::<f64>()
        / from.len() as f64)
        .sqrt();
    assert!(ate <= 0.03, "ATE {ate:.4} m");
}
