//! Every subcommand on input that once reached a panic, an overflow or an
//! unbounded allocation: each must end in exit 2 (or 1 for a batch with a bad
//! frame) with one line naming the problem. `.ci/run` runs this file under
//! the release profile too, where a panic aborts instead of unwinding.

mod common;

use common::{arg, assert_fails, data, run};
use serde_json::json;
use std::path::Path;

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn extreme_numbers_on_the_command_line_are_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let r = run(&["send", "--dry-run", "--angle-deg", "3", "--echo-timeout-s", "1e20"], None);
    assert_fails(&r, 2, &["--echo-timeout-s", "3600"]);
    let (rgb, rig) = (arg("synth/boxes_0007.rgb.png"), arg("synth/boxes_0007.rig.json"));
    for (flag, v) in [("--theta-res-deg", "1e-9"), ("--rho-res-px", "1e-9"), ("--max-lines", "18446744073709551615")] {
        let r = run(&["hough-angle", "--rgb", &rgb, "--rig", &rig, flag, v], None);
        assert_fails(&r, 2, &[flag]);
    }
    let dets = write(dir.path(), "d.json", r#"{"detections": []}"#);
    let depth = arg("synth/boxes_0007.depth.png");
    let r = run(
        &["height-layers", "--depth", &depth, "--rig", &rig, "--detections", &dets, "--layer-height-m", "1e-9"],
        None,
    );
    assert_fails(&r, 2, &["--layer-height-m", "0.01"]);
    let out = dir.path().to_string_lossy().into_owned();
    for (flag, v) in [("--width", "0"), ("--height", "100000")] {
        let r = run(&["synth", "boxes", "--out", &out, flag, v], None);
        assert_fails(&r, 2, &[flag, "16 to 8192"]);
    }
}

#[test]
fn camera_sizes_past_any_sensor_are_refused_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let mut rig: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("synth/boxes_0007.rig.json")).unwrap()).unwrap();
    rig["camera"]["width"] = json!(100_000u32);
    let big = write(dir.path(), "big.json", &rig.to_string());
    let r = run(&["cloud-obb", "--depth", &arg("synth/boxes_0007.depth.png"), "--rig", &big], None);
    assert_fails(&r, 2, &["big.json", "camera size", "16384"]);
    // A negative width in a CameraInfo YAML once wrapped to 4,294,967,295.
    let yaml = write(
        dir.path(),
        "info.yaml",
        "image_width: -1\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 319.5, 0, 500, 239.5, 0, 0, 1]\n",
    );
    let r = run(&["rig", "fit", "--depth", &arg("synth/boxes_0007.depth.png"), "--camera-info", &yaml], None);
    assert_fails(&r, 2, &["info.yaml", "CameraInfo intrinsics are not valid"]);
}

#[test]
fn a_downward_camera_that_sees_past_the_horizon_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    std::fs::create_dir(&run_dir).unwrap();
    for f in std::fs::read_dir(data("synth/floor_straight_0001")).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, run_dir.join(f.file_name().unwrap())).unwrap();
    }
    // A 100 px focal length (a fisheye's field) tilted 44° from straight down: the corner rays miss the floor.
    let (s, c) = 44f64.to_radians().sin_cos();
    let rig = json!({
        "camera": {"width": 808, "height": 608, "fx": 100.0, "fy": 100.0, "cx": 403.5, "cy": 303.5},
        "camera_to_robot": [[1.0, 0.0, 0.0, 0.25], [0.0, -c, s, -0.1], [0.0, -s, -c, 0.15], [0.0, 0.0, 0.0, 1.0]],
        "depth_scale": 0.001,
    });
    std::fs::write(run_dir.join("rig.json"), rig.to_string()).unwrap();
    let r = run(&["vo-odometry", "--frames", run_dir.to_str().unwrap()], None);
    assert_fails(&r, 2, &["bounded patch of floor"]);
}

#[test]
fn hostile_headers_and_empty_inputs_are_format_errors() {
    let dir = tempfile::tempdir().unwrap();
    // ply-rs's header grammar panicked on a count past 64 bits.
    let ply = write(
        dir.path(),
        "huge.ply",
        "ply\nformat ascii 1.0\nelement vertex 18446744073709551616\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 1\n",
    );
    assert_fails(&run(&["cloud-obb", "--ply", &ply], None), 2, &["huge.ply", "past 64 bits"]);
    // A count that fits but is not there: an error, not a 10^12-point allocation.
    let ply = write(
        dir.path(),
        "short.ply",
        "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
    );
    assert_fails(&run(&["cloud-obb", "--ply", &ply], None), 2, &["short.ply"]);
    let empty = write(dir.path(), "empty.json", "");
    let r = run(
        &["plan-wheels", "--platform", &arg("platform/paper.json"), "--pose", &empty, "--target-yaw-deg", "0"],
        None,
    );
    assert_fails(&r, 2, &["empty.json", "holds no JSON value"]);
    let r = run(&["fuse", "--obb", &empty, "--hough", &empty], None);
    assert_fails(&r, 2, &["empty.json", "holds no JSON value"]);
    let r = run(&["send", "--dry-run", &empty], None);
    assert_fails(&r, 2, &["empty.json", "holds no JSON value"]);
}

#[test]
fn every_other_subcommand_refuses_bad_files_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = write(dir.path(), "notes.txt", "not what was asked for\n");
    let rig = arg("synth/boxes_0007.rig.json");
    assert_fails(&run(&["topics", &text], None), 2, &["notes.txt", "not an MCAP file"]);
    assert_fails(
        &run(&["tag-pose", "--rgb", &text, "--rig", &arg("synth/tags_9005.rig.json"), "--tag-size", "0.1"], None),
        2,
        &["notes.txt"],
    );
    let bare = write(
        dir.path(),
        "bare.json",
        &json!({"camera": {"width": 848, "height": 480, "fx": 424.0, "fy": 424.0, "cx": 423.5, "cy": 239.5}})
            .to_string(),
    );
    let r = run(&["rig", "check", "--depth", &arg("synth/boxes_0007.depth.png"), "--rig", &bare], None);
    assert_fails(&r, 2, &["bare.json", "camera_to_platform"]);
    let r = run(&["vo-odometry", "--frames", dir.path().to_str().unwrap()], None);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(!r.stderr.contains("panicked") && r.stderr.lines().count() == 1, "{}", r.stderr);
    let r = run(&["fuse", "--rgb", &text, "--depth", &arg("synth/boxes_0007.depth.png"), "--rig", &rig], None);
    assert_fails(&r, 2, &["notes.txt"]);
    assert_fails(&run(&["cloud-obb", "--ply", &text], None), 2, &["notes.txt"]);
    assert_fails(&run(&["hough-angle", "--rgb", &text, "--rig", &rig], None), 2, &["notes.txt"]);
    let r = run(&["height-layers", "--depth", &text, "--rig", &rig, "--detections", &text], None);
    assert_fails(&r, 2, &["notes.txt"]);
    assert_fails(
        &run(&["plan-wheels", "--platform", &text, "--pose", &text, "--target-yaw-deg", "0"], None),
        2,
        &["notes.txt"],
    );
    assert_fails(&run(&["send", "--dry-run", &text], None), 2, &["notes.txt", "not JSON"]);
    let rgb = arg("synth/boxes_0007.rgb.png");
    assert_fails(&run(&["detect", "--model", &text, "--rgb", &rgb], None), 2, &["notes.txt", "not an ONNX model"]);
    // A model cut short: its protobuf ends inside a field.
    let model = std::fs::read(data("detect/tiny_v8.onnx")).unwrap();
    let cut = dir.path().join("cut.onnx");
    std::fs::write(&cut, &model[..model.len() / 2]).unwrap();
    assert_fails(&run(&["detect", "--model", cut.to_str().unwrap(), "--rgb", &rgb], None), 2, &["cut.onnx"]);
}
