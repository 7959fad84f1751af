//! The recording figures of `cloud-obb --mcap`: throughput over a long
//! generated recording with 1 and 2 threads, and the peak memory it needs.
//!
//! Writes a recording of generated 848×480 conveyor frames (colour, aligned
//! depth, CameraInfo; 24 distinct scenes cycled, each frame its own message)
//! of about SIZE_GB gigabytes, then runs the release binary over it under
//! GNU time (`/usr/bin/time`) with `--threads 1` and `--threads 2`.
//!
//! `cargo build --release && cargo run --release --example recording_figures -- [SIZE_GB] [DIR]`

use freightsense::io::mcap as topics;
use freightsense::io::mcap_write::McapWriter;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions, CONVEYOR_PERIOD_NS, CONVEYOR_START_NS};
use std::path::Path;
use std::process::Command;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let size_gb: f64 = args.get(1).map_or(2.0, |s| s.parse().expect("SIZE_GB is a number"));
    let dir = args.get(2).map_or_else(std::env::temp_dir, std::path::PathBuf::from);
    let path = dir.join("freightsense_recording_figures.mcap");
    let rig_path = dir.join("freightsense_recording_figures.rig.json");
    let opts = BoxSceneOptions { width: 848, height: 480, ..Default::default() };
    let scenes = BoxScene::conveyor_run(11, 24, &opts);
    let rendered: Vec<_> = scenes.iter().map(|s| s.render(&D455Noise::default())).collect();
    std::fs::write(&rig_path, scenes[0].rig().to_json().to_string()).unwrap();
    let mut w = McapWriter::create(&path).unwrap();
    let frame_id = "camera_color_optical_frame";
    let mut frames = 0u64;
    let target = (size_gb * 1e9) as u64;
    // The file grows as chunks are flushed; checking every 24 frames is enough.
    while frames == 0 || std::fs::metadata(&path).unwrap().len() < target {
        for (k, (rgb, depth)) in rendered.iter().enumerate() {
            let t = CONVEYOR_START_NS + (frames + k as u64) * CONVEYOR_PERIOD_NS;
            w.camera_info(topics::DEFAULT_CAMERA_INFO_TOPIC, t, frame_id, &scenes[k].camera).unwrap();
            w.colour(topics::DEFAULT_COLOUR_TOPIC, t, frame_id, rgb).unwrap();
            w.depth(topics::DEFAULT_DEPTH_TOPIC, t, frame_id, depth).unwrap();
        }
        frames += rendered.len() as u64;
    }
    w.finish().unwrap();
    let bytes = std::fs::metadata(&path).unwrap().len();
    println!("recording: {frames} frames, {:.2} GB ({path:?})", bytes as f64 / 1e9);
    println!("| threads | wall s | frames/s | peak RSS MB |");
    println!("|---|---|---|---|");
    let mut first = None;
    for threads in [1, 2] {
        let (wall, rss_kb) = run(threads, &path, &rig_path, frames);
        let fps = frames as f64 / wall;
        println!("| {threads} | {wall:.2} | {fps:.1} | {:.0} |", rss_kb as f64 / 1024.0);
        match first {
            None => first = Some(wall),
            Some(w1) => println!("\n2 threads against 1: {:.2}×", w1 / wall),
        }
    }
    std::fs::remove_file(&path).ok();
}

/// Wall seconds and peak RSS (kB) of one `cloud-obb --mcap` run, its output counted.
fn run(threads: usize, path: &Path, rig: &Path, frames: u64) -> (f64, u64) {
    let bin = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/release/freightsense");
    let out = Command::new("/usr/bin/time")
        .args(["-f", "TIME %e %M"])
        .arg(&bin)
        .args(["--threads", &threads.to_string(), "cloud-obb", "--mcap"])
        .arg(path)
        .arg("--rig")
        .arg(rig)
        .output()
        .expect("GNU time runs the release binary (cargo build --release first)");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = out.stdout.iter().filter(|&&b| b == b'\n').count() as u64;
    assert_eq!(lines, frames, "one JSON line per frame");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stderr.lines().rev().find(|l| l.starts_with("TIME ")).expect("GNU time's line");
    let mut f = last.split_whitespace().skip(1);
    (f.next().unwrap().parse().unwrap(), f.next().unwrap().parse().unwrap())
}
