//! The cluster recipes in `deploy/`: a batch sharded by GNU Parallel or by
//! Ray and merged gives the single run's lines. Each test runs where its
//! engine is installed (GNU Parallel on PATH; Ray importable by
//! `$FREIGHTSENSE_RAY_PYTHON`, default `python3`) and is skipped with a
//! message where it is not.

use crate::common::run;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A conveyor run (recording and folder) and the unsharded hough-angle lines of both.
fn inputs(dir: &Path) -> (PathBuf, PathBuf, String) {
    let r = run(
        &["synth", "conveyor-run", "--seed", "9", "--width", "424", "--height", "240", "--max-frames", "8", "--out"]
            .into_iter()
            .chain([dir.to_str().unwrap()])
            .collect::<Vec<_>>(),
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let folder = dir.join("conveyor_run_0009");
    let mcap = folder.join("recording.mcap");
    let whole: String =
        [["hough-angle", "--mcap", mcap.to_str().unwrap()], ["hough-angle", "--frames", folder.to_str().unwrap()]]
            .iter()
            .map(|a| run(a, None).stdout)
            .collect();
    (mcap, folder, whole)
}

fn recipe(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy").join(path)
}

#[test]
fn the_gnu_parallel_recipe_gives_the_single_run() {
    if Command::new("parallel").arg("--version").output().is_err() {
        eprintln!("skipped: GNU Parallel is not installed (apt install parallel)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (mcap, folder, whole) = inputs(dir.path());
    let out = dir.path().join("shards");
    let status = Command::new(recipe("parallel/run.sh"))
        .env("FREIGHTSENSE", env!("CARGO_BIN_EXE_freightsense"))
        .args(["-n", "3", "-j", "2", "-p", "-o", out.to_str().unwrap(), "--", "hough-angle", "--"])
        .args([&mcap, &folder])
        .status()
        .unwrap();
    assert!(status.code() == Some(0) || status.code() == Some(1), "{status}");
    assert_eq!(std::fs::read_to_string(out.join("merged.jsonl")).unwrap(), whole);
    assert!(out.join("merged.parquet").is_file());
    assert_eq!(
        std::fs::read_dir(&out).unwrap().count(),
        2 * 3 * 2 + 2,
        "a shard's output and report each, and the merge"
    );
}

#[test]
fn the_ray_recipe_gives_the_single_run() {
    let python = std::env::var("FREIGHTSENSE_RAY_PYTHON").unwrap_or_else(|_| "python3".into());
    if !Command::new(&python).args(["-c", "import ray"]).output().is_ok_and(|o| o.status.success()) {
        eprintln!(
            "skipped: Ray is not importable by {python} (pip install ray; FREIGHTSENSE_RAY_PYTHON names the python)"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (mcap, folder, whole) = inputs(dir.path());
    let out = dir.path().join("shards");
    let output = Command::new(&python)
        .env("FREIGHTSENSE", env!("CARGO_BIN_EXE_freightsense"))
        .arg(recipe("ray/driver.py"))
        .args(["--shards", "3", "--out", out.to_str().unwrap()])
        .args([&mcap, &folder])
        .args(["--", "hough-angle"])
        .output()
        .unwrap();
    let code = output.status.code();
    assert!(code == Some(0) || code == Some(1), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(std::fs::read_to_string(out.join("merged.jsonl")).unwrap(), whole);
}
