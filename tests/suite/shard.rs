//! `--shard K/N` on the batch subcommands and `merge`: N shards concatenated
//! are the unsharded run (stateless ones byte for byte), `merge` checks their
//! coverage and carries the stateful ones' state over the borders.

use crate::common::{assert_fails, run};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn synth(dir: &Path, args: &[&str], sub: &str) -> PathBuf {
    let mut all = vec!["synth"];
    all.extend(args);
    all.extend(["--out", dir.to_str().unwrap()]);
    let r = run(&all, None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    dir.join(sub)
}

/// A small generated conveyor run (424×240, its folder with `recording.mcap`).
fn conveyor(dir: &Path, seed: u32, frames: u32) -> PathBuf {
    let (seed, frames) = (seed.to_string(), frames.to_string());
    let args = ["conveyor-run", "--seed", &seed, "--width", "424", "--height", "240", "--max-frames", &frames];
    synth(dir, &args, &format!("conveyor_run_{seed:0>4}"))
}

/// Runs `args` unsharded and as `n` shards (outputs and reports in `dir`):
/// the unsharded stdout and the shards' output paths. A frame may fail (exit
/// 1, its error record in the output); the shards then fail with it.
fn sharded(dir: &Path, args: &[&str], n: u32) -> (String, Vec<PathBuf>) {
    let whole = run(args, None);
    assert!(whole.code == 0 || whole.code == 1 && !whole.stdout.is_empty(), "{}", whole.stderr);
    let outputs = (1..=n)
        .map(|k| {
            let out = dir.join(format!("part{k}.jsonl"));
            let report = format!("{}.shard.json", out.display());
            let shard = format!("{k}/{n}");
            let mut a = args.to_vec();
            a.extend(["--shard", &shard, "--shard-report", &report]);
            let r = run(&a, None);
            assert!(r.code == 0 || r.code == 1 && whole.code == 1, "shard {shard}: {}", r.stderr);
            std::fs::write(&out, &r.stdout).unwrap();
            out
        })
        .collect();
    (whole.stdout, outputs)
}

fn merge(outputs: &[PathBuf]) -> crate::common::Run {
    let mut a = vec!["merge"];
    a.extend(outputs.iter().map(|p| p.to_str().unwrap()));
    run(&a, None)
}

fn concatenated(outputs: &[PathBuf]) -> String {
    outputs.iter().map(|p| std::fs::read_to_string(p).unwrap()).collect()
}

fn report(output: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(format!("{}.shard.json", output.display())).unwrap()).unwrap()
}

fn lines(s: &str) -> Vec<Value> {
    s.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn stateless_shards_concatenate_to_the_unsharded_run_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 5, 17);
    let (folder, rig) = (run_dir.to_str().unwrap(), run_dir.join("rig.json"));
    let mcap = run_dir.join("recording.mcap");
    let (mcap, rig) = (mcap.to_str().unwrap(), rig.to_str().unwrap());
    let cases: [&[&str]; 7] = [
        &["hough-angle", "--frames", folder],
        &["tag-pose", "--mcap", mcap, "--rig", rig, "--tag-size", "0.1"],
        &["grasp", "--frames", folder],
        &["hough-angle", "--mcap", mcap, "--every", "2"],
        &["fuse", "--mcap", mcap, "--rig", rig, "--start", "0.25", "--every", "3"],
        &["fuse", "--frames", folder, "--end", "1.4"],
        &["cloud-obb", "--mcap", mcap, "--rig", rig],
    ];
    for (k, args) in cases.iter().enumerate() {
        let case = dir.path().join(format!("case{k}"));
        std::fs::create_dir(&case).unwrap();
        let (whole, outputs) = sharded(&case, args, 3);
        assert!(lines(&whole).len() >= 5, "{args:?}: {whole}");
        assert_eq!(concatenated(&outputs), whole, "{args:?}: the shards in order are the unsharded run");
        let m = merge(&outputs);
        let failed = whole.contains("\"error\"");
        assert_eq!(m.code, failed as i32, "exit 1 when a frame failed, as unsharded: {}", m.stderr);
        assert_eq!(m.stdout, whole, "{args:?}: merged");
        assert_eq!(m.stderr.lines().count(), 3 + failed as usize, "one summary line a shard: {}", m.stderr);
        // The reports tile the window, and each counts its own lines.
        let reports: Vec<Value> = outputs.iter().map(|p| report(p)).collect();
        let mut errors = 0;
        for (r, p) in reports.iter().zip(&outputs) {
            assert_eq!(r["schema"], "freightsense.shard.v1");
            assert_eq!(r["subcommand"], args[0]);
            let text = std::fs::read_to_string(p).unwrap();
            assert_eq!(r["lines"].as_u64().unwrap() as usize, text.lines().count());
            assert_eq!(r["errors"].as_u64().unwrap() as usize, text.matches("\"error\"").count());
            errors += r["errors"].as_u64().unwrap() as usize;
        }
        assert_eq!(errors, whole.matches("\"error\"").count());
        for w in reports.windows(2) {
            assert_eq!(w[0]["range"]["to"], w[1]["range"]["from"]);
            assert_eq!(w[0]["range"]["window"], w[1]["range"]["window"]);
        }
    }
}

#[test]
fn shards_with_no_frame_write_nothing_and_merge_all_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 6, 3);
    let mcap = run_dir.join("recording.mcap");
    let (whole, outputs) = sharded(dir.path(), &["hough-angle", "--mcap", mcap.to_str().unwrap()], 8);
    let empty = outputs.iter().filter(|p| std::fs::read_to_string(p).unwrap().is_empty()).count();
    assert_eq!(empty, 5, "3 frames in 8 shards");
    assert_eq!(concatenated(&outputs), whole);
    let m = merge(&outputs);
    assert_eq!(m.stdout, whole, "{}", m.stderr);
}

#[test]
fn a_sharded_loading_run_keeps_its_counts_across_the_borders() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = synth(dir.path(), &["trailer-run", "--seed", "4"], "trailer_run_0004");
    let dets = run_dir.join("detections.jsonl");
    let args = ["height-layers", "--frames", run_dir.to_str().unwrap(), "--detections", dets.to_str().unwrap()];
    let (whole, outputs) = sharded(dir.path(), &args, 4);
    let m = merge(&outputs);
    assert_eq!(m.code, 0, "{}", m.stderr);
    assert_eq!(m.stdout, whole);
    let carry = &report(&outputs[3])["carry"];
    assert!(carry["baskets"].is_array() && carry["load"]["per_layer"].is_u64(), "{carry}");
}

#[test]
fn odometry_shards_join_within_their_stated_error() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = synth(dir.path(), &["floor-straight", "--seed", "2", "--max-frames", "120"], "floor_straight_0002");
    let args = ["vo-odometry", "--mode", "downward", "--frames", run_dir.to_str().unwrap()];
    let (whole, outputs) = sharded(dir.path(), &args, 4);
    let whole = lines(&whole);
    // Each shard after the first ran a second (30 frames) early, unwritten, and anchors on the last of them.
    for p in &outputs[1..] {
        let c = &report(p)["carry"];
        assert_eq!(c["warmup_frames"], 30, "{c}");
        assert!(c["anchor"]["pose"]["x_m"].is_f64(), "{c}");
    }
    let m = merge(&outputs);
    assert_eq!(m.code, 0, "{}", m.stderr);
    let merged = lines(&m.stdout);
    assert_eq!(merged.len(), whole.len());
    for (a, b) in whole.iter().zip(&merged) {
        assert_eq!(a["index"], b["index"]);
        assert_eq!(a["timestamp_ns"], b["timestamp_ns"]);
        let (pa, pb) = (&a["pose"], &b["pose"]);
        let f = |p: &Value, k: &str| p[k].as_f64().unwrap();
        let d = (f(pa, "x_m") - f(pb, "x_m")).hypot(f(pa, "y_m") - f(pb, "y_m"));
        let dyaw = (f(pa, "yaw_deg") - f(pb, "yaw_deg")).abs();
        let (sp, sy) = (f(&b["sigma"], "position_m"), f(&b["sigma"], "yaw_deg"));
        assert!(d <= 3.0 * sp, "frame {}: {d} m apart, merged σ {sp}", a["index"]);
        assert!(dyaw <= 3.0 * sy, "frame {}: {dyaw}° apart, merged σ {sy}", a["index"]);
    }
    // The last pose is the run's, not the last shard's own: the robot drove on.
    let last = |v: &[Value]| v.last().unwrap()["pose"]["x_m"].as_f64().unwrap();
    let own = lines(&std::fs::read_to_string(&outputs[3]).unwrap());
    assert!((last(&merged) - last(&whole)).abs() < 0.002, "{} vs {}", last(&merged), last(&whole));
    assert!(last(&own) < last(&whole) - 0.2, "a shard's own poses start at its warm-up");
    // Frames further apart than the warm-up at a border: the poses cannot be joined, and merge says so.
    let sparse = dir.path().join("sparse");
    std::fs::create_dir(&sparse).unwrap();
    let mut every = args.to_vec();
    every.extend(["--every", "60"]);
    let (_, outputs) = sharded(&sparse, &every, 4);
    assert_fails(&merge(&outputs), 2, &["has no frame in the 1 s before its range", "use fewer shards"]);
}

#[test]
fn occupancy_memory_is_warmed_up_before_a_shard() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = synth(
        dir.path(),
        &["obstacles", "--seed", "3", "--width", "424", "--height", "240", "--max-frames", "9"],
        "obstacles_0003",
    );
    let (front, left) = (run_dir.join("front"), run_dir.join("left"));
    let args = ["occupancy-grid", "--frames", front.to_str().unwrap(), "--frames", left.to_str().unwrap()];
    let no_memory = run(&args, None);
    let mut args = args.to_vec();
    args.extend(["--decay-s", "0.15"]);
    let (whole, outputs) = sharded(dir.path(), &args, 3);
    assert_ne!(whole, no_memory.stdout, "the memory changes the grids");
    assert_eq!(concatenated(&outputs), whole, "each shard remembers the frames before it");
}

/// Shard 3/3 of hough-angle over `folder` with `extra` flags, as `dir/NAME.jsonl` with its report.
fn last_shard_with(dir: &Path, folder: &str, name: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(format!("{name}.jsonl"));
    let report = format!("{}.shard.json", out.display());
    let mut args = vec!["hough-angle", "--frames", folder];
    args.extend(extra);
    args.extend(["--shard", "3/3", "--shard-report", &report]);
    std::fs::write(&out, run(&args, None).stdout).unwrap();
    out
}

#[test]
fn merge_refuses_shards_that_do_not_cover_the_window_once() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 7, 6);
    let folder = run_dir.to_str().unwrap();
    let (_, outputs) = sharded(dir.path(), &["hough-angle", "--frames", folder], 3);
    let path = |k: usize| outputs[k].to_str().unwrap().to_string();
    assert_fails(&merge(&outputs[..2]), 2, &["shard 3/3 is missing"]);
    assert_fails(
        &merge(&[outputs[0].clone(), outputs[1].clone(), outputs[1].clone(), outputs[2].clone()]),
        2,
        &["shard 2/3 given twice"],
    );
    // Another window's shard.
    let other = last_shard_with(dir.path(), folder, "other", &["--start", "0.2"]);
    assert_fails(
        &merge(&[outputs[0].clone(), outputs[1].clone(), other.clone()]),
        2,
        &["other.jsonl", "other --start, --end or --every"],
    );
    // A shard cut short.
    let text = std::fs::read_to_string(&outputs[2]).unwrap();
    let cut = dir.path().join("cut.jsonl");
    std::fs::write(&cut, text.lines().next().unwrap().to_string() + "\n").unwrap();
    std::fs::copy(format!("{}.shard.json", path(2)), format!("{}.shard.json", cut.display())).unwrap();
    assert_fails(
        &merge(&[outputs[0].clone(), outputs[1].clone(), cut]),
        2,
        &["cut.jsonl", "has 1 lines, its shard report says 2"],
    );
    // Lines of another shard.
    let swapped = dir.path().join("swapped.jsonl");
    std::fs::write(&swapped, std::fs::read_to_string(&outputs[0]).unwrap()).unwrap();
    std::fs::copy(format!("{}.shard.json", path(1)), format!("{}.shard.json", swapped.display())).unwrap();
    assert_fails(
        &merge(&[outputs[0].clone(), swapped, outputs[2].clone()]),
        2,
        &["swapped.jsonl", "line 1", "outside its shard's range"],
    );
    // Another --every.
    let every = last_shard_with(dir.path(), folder, "every", &["--every", "2"]);
    assert_fails(
        &merge(&[outputs[0].clone(), outputs[1].clone(), every]),
        2,
        &["every.jsonl", "other --start, --end or --every"],
    );
    // A window with no frame: the shards write nothing, and their merge is refused as the unsharded run is.
    let empty: Vec<PathBuf> = (1..=2)
        .map(|k| {
            let out = dir.path().join(format!("empty{k}.jsonl"));
            let shard = format!("{k}/2");
            let report = format!("{}.shard.json", out.display());
            let r = run(
                &["hough-angle", "--frames", folder, "--start", "100", "--shard", &shard, "--shard-report", &report],
                None,
            );
            assert_eq!((r.code, r.stdout.as_str()), (0, ""), "{}", r.stderr);
            std::fs::write(&out, "").unwrap();
            out
        })
        .collect();
    assert_fails(&merge(&empty), 2, &["no shard wrote a frame"]);
    // No report.
    let bare = dir.path().join("bare.jsonl");
    std::fs::write(&bare, "").unwrap();
    assert_fails(&merge(&[bare]), 2, &["bare.jsonl", "no shard report beside it", "--shard-report"]);
    // Bad --shard values and a report without a shard.
    for bad in ["0/3", "4/3", "x"] {
        let r = run(&["hough-angle", "--frames", folder, "--shard", bad], None);
        assert_eq!(r.code, 2, "{}", r.stderr);
        assert!(
            r.stderr.lines().next().is_some_and(|l| l.contains("--shard") && l.contains("1 ≤ K ≤ N")),
            "{}",
            r.stderr
        );
    }
    let r = run(&["hough-angle", "--frames", folder, "--shard-report", "r.json"], None);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("--shard"), "{}", r.stderr);
}

/// The rows of a Parquet file as JSON objects (columns by name).
fn parquet_rows(path: &Path) -> Vec<serde_json::Map<String, Value>> {
    use arrow_array::Array;
    use arrow_array::cast::AsArray;
    use arrow_array::types::{Float64Type, Int64Type};
    let file = std::fs::File::open(path).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap().build().unwrap();
    let mut rows = Vec::new();
    for batch in reader {
        let batch = batch.unwrap();
        for i in 0..batch.num_rows() {
            let mut row = serde_json::Map::new();
            for (f, col) in batch.schema().fields().iter().zip(batch.columns()) {
                let v = if col.is_null(i) {
                    Value::Null
                } else {
                    match f.data_type() {
                        t if t.is_floating() => Value::from(col.as_primitive::<Float64Type>().value(i)),
                        t if t.is_integer() => Value::from(col.as_primitive::<Int64Type>().value(i)),
                        _ => match col.as_string_opt::<i32>() {
                            Some(s) => Value::from(s.value(i)),
                            None => Value::from("<nested>"),
                        },
                    }
                };
                row.insert(f.name().clone(), v);
            }
            rows.push(row);
        }
    }
    rows
}

#[test]
fn a_batch_and_a_merge_write_their_lines_into_a_parquet_table() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = conveyor(dir.path(), 8, 9);
    let (mcap, rig) = (run_dir.join("recording.mcap"), run_dir.join("rig.json"));
    let table = dir.path().join("boxes.parquet");
    let args = ["cloud-obb", "--mcap", mcap.to_str().unwrap(), "--rig", rig.to_str().unwrap()];
    let mut with_table = args.to_vec();
    with_table.extend(["--out-parquet", table.to_str().unwrap()]);
    let r = run(&with_table, None);
    assert!(r.code == 0 || r.code == 1, "{}", r.stderr);
    let lines = lines(&r.stdout);
    let rows = parquet_rows(&table);
    assert_eq!(rows.len(), lines.len());
    assert!(!dir.path().join("boxes.parquet.spool").exists(), "the spool is removed");
    for (row, line) in rows.iter().zip(&lines) {
        assert_eq!(row["frame"], line["frame"]);
        assert_eq!(row["timestamp_ns"], line["timestamp_ns"]);
        // Nested objects are dotted columns; numbers are the lines' own.
        assert_eq!(row["input.mcap"], line["input"]["mcap"]);
        assert_eq!(row["camera_height_m"], line["camera_height_m"]);
        assert_eq!(row["boxes"].is_null(), line["boxes"].is_null());
    }
    // merge writes the same table from the shards.
    let (_, outputs) = sharded(dir.path(), &args, 2);
    let merged = dir.path().join("merged.parquet");
    let mut a = vec!["merge", "--out-parquet", merged.to_str().unwrap()];
    a.extend(outputs.iter().map(|p| p.to_str().unwrap()));
    let m = run(&a, None);
    assert!(m.code == 0 || m.code == 1, "{}", m.stderr);
    assert_eq!(parquet_rows(&merged), rows);
}
