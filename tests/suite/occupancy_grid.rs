//! `occupancy-grid` on generated obstacle scenes: the grid against the
//! truth the generator wrote, the file outputs, batches and bad input.

use crate::common::{assert_fails, run};
use serde_json::Value;
use std::path::{Path, PathBuf};

const CAMERAS: [&str; 4] = ["front", "rear", "left", "right"];

/// Writes obstacle scene `seed` (dev ranges, 848×480) with `cameras` cameras
/// and `frames` frames; returns its folder.
fn scene(dir: &Path, seed: u64, cameras: u8, frames: usize) -> PathBuf {
    let out = dir.to_str().unwrap();
    let (seed_s, cams_s, frames_s) = (seed.to_string(), cameras.to_string(), frames.to_string());
    let mut args = vec![
        "synth",
        "obstacles",
        "--out",
        out,
        "--seed",
        &seed_s,
        "--width",
        "848",
        "--height",
        "480",
        "--cameras",
        &cams_s,
    ];
    if frames > 1 {
        args.extend(["--max-frames", &frames_s]);
    }
    let r = run(&args, None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    dir.join(format!("obstacles_{seed:04}"))
}

/// `--depth F --rig F` for each of the scene's four cameras.
fn camera_args(folder: &Path) -> Vec<String> {
    CAMERAS
        .iter()
        .flat_map(|c| {
            [
                "--depth".to_string(),
                folder.join(format!("{c}.png")).to_string_lossy().into_owned(),
                "--rig".to_string(),
                folder.join(format!("{c}.rig.json")).to_string_lossy().into_owned(),
            ]
        })
        .collect()
}

/// F1 of the occupied cells, hanging recall and phantoms over free, against truth.json.
fn score(grid: &Value, truth: &Value) -> (f64, f64, f64) {
    let labels: Vec<i64> = truth["labels"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    let data: Vec<i64> = grid["data"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    assert_eq!(labels.len(), data.len());
    let (mut tp, mut fp, mut fn_, mut free) = (0, 0, 0, 0);
    for (t, d) in labels.iter().zip(&data) {
        match (t, d == &100) {
            (100, true) => tp += 1,
            (100, false) => fn_ += 1,
            (0, occ) => {
                free += 1;
                fp += occ as usize;
            }
            _ => {}
        }
    }
    let hanging: Vec<usize> =
        truth["hanging"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
    let found = hanging.iter().filter(|&&i| data[i] == 100).count();
    let f1 = 2.0 * tp as f64 / (2 * tp + fp + fn_) as f64;
    (f1, found as f64 / hanging.len() as f64, fp as f64 / free as f64)
}

#[test]
fn four_cameras_map_a_scene_close_to_its_truth_and_the_cascade_is_what_keeps_phantoms_out() {
    let dir = tempfile::tempdir().unwrap();
    let folder = scene(dir.path(), 3, 4, 1);
    let truth: Value = serde_json::from_str(&std::fs::read_to_string(folder.join("truth.json")).unwrap()).unwrap();
    let args = camera_args(&folder);
    let mut full = vec!["occupancy-grid"];
    full.extend(args.iter().map(String::as_str));
    let r = run(&full, None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let g = r.json();
    // Dev seed 3 measures F1 0.950, hanging recall 0.948 and phantoms 0.39 % of free (docs/BENCHMARKS.md).
    let (f1, hanging, phantoms) = score(&g, &truth);
    assert!(f1 >= 0.94, "F1 {f1}");
    assert!(hanging >= 0.93, "hanging recall {hanging}");
    assert!(phantoms <= 0.005, "phantoms {phantoms}");
    // Every stage off: the points as they come, as a voxel layer takes them.
    let mut raw = full.clone();
    raw.extend([
        "--min-points",
        "0",
        "--min-spread-m",
        "0",
        "--min-neighbours",
        "0",
        "--denoise-px",
        "0",
        "--keep-reflections",
    ]);
    let r = run(&raw, None);
    let (_, _, raw_phantoms) = score(&r.json(), &truth);
    assert!(raw_phantoms > 3.0 * phantoms, "phantoms {raw_phantoms} unfiltered against {phantoms}");

    assert_eq!(g["schema"], "freightsense.occupancy-grid.v1");
    assert_eq!((g["width"].as_u64(), g["height"].as_u64()), (Some(160), Some(160)));
    assert_eq!(g["resolution_m"], 0.05);
    assert_eq!(g["origin"]["position_m"], serde_json::json!([-4.0, -4.0, 0.0]));
    assert_eq!(g["data"].as_array().unwrap().len(), 160 * 160);
    let c = &g["counts"];
    assert_eq!(c["occupied"].as_u64().unwrap() + c["free"].as_u64().unwrap() + c["unknown"].as_u64().unwrap(), 25600);
    let cells = g["cells"].as_array().unwrap();
    assert_eq!(cells.len() as u64, c["occupied"].as_u64().unwrap());
    for cell in cells {
        let i = cell["cell"][1].as_u64().unwrap() * 160 + cell["cell"][0].as_u64().unwrap();
        assert_eq!(g["data"][i as usize], 100);
        assert!(cell["z_min_m"].as_f64().unwrap() <= cell["z_max_m"].as_f64().unwrap());
        assert!(["body", "hanging", "floor_level"].contains(&cell["class"].as_str().unwrap()));
    }
    // The scene's tables and shelves are there as hanging cells, over seen floor.
    let hanging_cells = cells.iter().filter(|c| c["class"] == "hanging").count();
    assert!(hanging_cells > 300, "{hanging_cells} hanging cells");
    let st = &g["stages"];
    assert!(st["reflections"]["points"].as_u64().unwrap() > 0, "the scene's gloss mirrors: {st}");
    assert!(st["too_few"]["cells"].as_u64().unwrap() > 0, "its speckle: {st}");
}

#[test]
fn the_map_server_files_hold_the_grid_bottom_row_last() {
    let dir = tempfile::tempdir().unwrap();
    let folder = scene(dir.path(), 4, 4, 1);
    let pgm = dir.path().join("map.pgm");
    let mut args = vec!["occupancy-grid".to_string(), "--pgm".to_string(), pgm.to_string_lossy().into_owned()];
    args.extend(camera_args(&folder));
    let r = run(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let g = r.json();
    let bytes = std::fs::read(&pgm).unwrap();
    let header = b"P5\n# freightsense occupancy-grid, 0.05 m/cell\n160 160\n255\n";
    assert_eq!(&bytes[..header.len()], header);
    let pixels = &bytes[header.len()..];
    assert_eq!(pixels.len(), 160 * 160);
    for (i, v) in g["data"].as_array().unwrap().iter().enumerate() {
        let (col, row) = (i % 160, i / 160);
        let want = match v.as_i64().unwrap() {
            100 => 0,
            0 => 254,
            _ => 205,
        };
        assert_eq!(pixels[(159 - row) * 160 + col], want, "cell {col},{row}");
    }
    let yaml = std::fs::read_to_string(dir.path().join("map.yaml")).unwrap();
    assert!(
        yaml.contains("image: map.pgm\n")
            && yaml.contains("resolution: 0.05\n")
            && yaml.contains("origin: [-4, -4, 0.0]\n"),
        "{yaml}"
    );
}

#[test]
fn a_batch_of_two_cameras_gives_a_line_a_frame_remembers_cells_and_records_grids() {
    let dir = tempfile::tempdir().unwrap();
    let folder = scene(dir.path(), 5, 2, 3);
    let (front, rear) = (folder.join("front"), folder.join("rear"));
    let out = dir.path().join("grids.mcap");
    let r = run(
        &[
            "occupancy-grid",
            "--frames",
            front.to_str().unwrap(),
            "--frames",
            rear.to_str().unwrap(),
            "--decay-s",
            "1",
            "--out-mcap",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3);
    for (k, l) in lines.iter().enumerate() {
        assert_eq!(l["timestamp_ns"].as_u64(), Some(1_000_000_000 + k as u64 * 33_333_333));
        assert_eq!(l["input"]["depth"].as_array().unwrap().len(), 2);
        assert!(l["counts"]["occupied"].as_u64().unwrap() > 100);
    }
    // A parked robot with cells remembered for a second: later frames keep what earlier ones saw.
    let aged = lines[2]["cells"].as_array().unwrap().iter().filter(|c| c["age_s"].as_f64().unwrap() > 0.0).count();
    assert!(aged > 0, "no remembered cell in the third frame");
    let t = run(&["topics", out.to_str().unwrap()], None).json();
    let grid = t["channels"].as_array().unwrap().iter().find(|c| c["topic"] == "/freightsense/occupancy-grid/grid");
    let grid = grid.unwrap_or_else(|| panic!("no grid channel: {t}"));
    assert_eq!(grid["schema"], "foxglove.Grid");
    assert_eq!(grid["message_count"], 3);
}

#[test]
fn inputs_that_make_no_grid_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let folder = scene(dir.path(), 6, 1, 1);
    let (depth, rig) = (folder.join("front.png"), folder.join("front.rig.json"));
    let (depth, rig) = (depth.to_str().unwrap(), rig.to_str().unwrap());
    let mut no_mount: Value = serde_json::from_str(&std::fs::read_to_string(rig).unwrap()).unwrap();
    no_mount.as_object_mut().unwrap().remove("camera_to_robot");
    let bare = dir.path().join("bare.json");
    std::fs::write(&bare, no_mount.to_string()).unwrap();
    let r = run(&["occupancy-grid", "--depth", depth, "--rig", bare.to_str().unwrap()], None);
    assert_fails(&r, 2, &["bare.json", "has no camera_to_robot"]);
    let r = run(&["occupancy-grid", "--depth", depth, "--depth", depth, "--rig", rig], None);
    assert_fails(&r, 2, &["2 inputs and 1 --rig files"]);
    let r = run(&["occupancy-grid", "--depth", depth, "--rig", rig, "--decay-s", "1"], None);
    assert_fails(&r, 2, &["--frames or --mcap with --decay-s"]);
    let r = run(&["occupancy-grid", "--depth", depth, "--rig", rig, "--max-height-m", "0.01"], None);
    assert_fails(&r, 2, &["--max-height-m (0.01) must be above --min-height-m (0.05)"]);
    let r = run(&["occupancy-grid", "--depth", rig, "--rig", rig], None);
    assert_fails(&r, 2, &["front.rig.json"]);
}

#[test]
fn a_cloud_in_the_camera_frame_maps_through_the_rig() {
    let dir = tempfile::tempdir().unwrap();
    // A camera 0.3 m up looking along the robot's +x.
    let rig = dir.path().join("rig.json");
    let pose = "[[0,0,1,0],[-1,0,0,0],[0,-1,0,0.3],[0,0,0,1]]";
    let text = format!(
        r#"{{"camera": {{"width": 848, "height": 480, "fx": 424, "fy": 424, "cx": 423.5, "cy": 239.5}}, "camera_to_robot": {pose}}}"#
    );
    std::fs::write(&rig, text).unwrap();
    // A wall 2 m ahead from 0.05 to 0.5 m up and 1 m wide, and the floor before it.
    let mut pts = Vec::new();
    for i in 0..=100 {
        for j in 0..=45 {
            pts.push([-0.5 + i as f64 * 0.01, -0.2 + j as f64 * 0.01, 2.02]);
        }
    }
    for i in 0..=100 {
        for k in 0..=100 {
            pts.push([-0.5 + i as f64 * 0.01, 0.3, 1.0 + k as f64 * 0.01]);
        }
    }
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        pts.len()
    );
    for p in &pts {
        ply += &format!("{} {} {}\n", p[0], p[1], p[2]);
    }
    let path = dir.path().join("wall.ply");
    std::fs::write(&path, ply).unwrap();
    let r = run(&["occupancy-grid", "--ply", path.to_str().unwrap(), "--rig", rig.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let g = r.json();
    let cells = g["cells"].as_array().unwrap();
    // x = 2.02 is column (2.02 + 4) / 0.05 = 120; y from −0.5 to 0.5: the 20 rows 70…89 and the edge row 90.
    assert!((20..=21).contains(&cells.len()), "{} cells", cells.len());
    for c in cells {
        assert_eq!(c["cell"][0], 120, "{c}");
        assert_eq!(c["class"], "body");
        assert!(
            (c["z_max_m"].as_f64().unwrap() - 0.5).abs() < 1e-3 && (c["z_min_m"].as_f64().unwrap() - 0.05).abs() < 1e-3
        );
    }
    // The floor seen before it is free; behind it nothing is known.
    let at = |x: f64, y: f64| g["data"][(((y + 4.0) / 0.05) as usize) * 160 + ((x + 4.0) / 0.05) as usize].as_i64();
    assert_eq!(at(1.5, 0.0), Some(0));
    assert_eq!(at(2.5, 0.0), Some(-1));
    assert_eq!(g["input"]["ply"][0], path.to_str().unwrap());
}

#[test]
fn a_recording_gives_a_grid_a_depth_message() {
    // The conveyor camera 1 m over its platform stands in for a robot's: the platform is the floor.
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "synth",
        "conveyor-run",
        "--out",
        dir.path().to_str().unwrap(),
        "--seed",
        "3",
        "--width",
        "848",
        "--height",
        "480",
        "--max-frames",
        "3",
    ];
    let r = run(&args, None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let run_dir = dir.path().join("conveyor_run_0003");
    let mut rig: Value = serde_json::from_str(&std::fs::read_to_string(run_dir.join("rig.json")).unwrap()).unwrap();
    rig["camera_to_robot"] = rig["camera_to_platform"].clone();
    let rig_path = dir.path().join("robot.rig.json");
    std::fs::write(&rig_path, rig.to_string()).unwrap();
    let mcap = run_dir.join("recording.mcap");
    let r = run(&["occupancy-grid", "--mcap", mcap.to_str().unwrap(), "--rig", rig_path.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lines: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3);
    for l in &lines {
        assert_eq!(l["input"]["topics"][0], "/camera/camera/aligned_depth_to_color/image_raw");
        // The boxes on the platform stand in the band: occupied, body or floor level.
        let cells = l["cells"].as_array().unwrap();
        assert!(cells.len() > 20, "{} cells", cells.len());
        assert!(cells.iter().all(|c| c["class"] != "hanging"), "a box on the floor hangs");
    }
    let r = run(
        &["occupancy-grid", "--mcap", mcap.to_str().unwrap(), "--rig", rig_path.to_str().unwrap(), "--topic", "/nope"],
        None,
    );
    assert_fails(&r, 2, &["recording.mcap", "/nope"]);
}
