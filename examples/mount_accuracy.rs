//! `rig fit` / `rig check` on generated empty-platform frames: the fitted
//! mounting against the truth, and the check's verdicts.
//!
//! `cargo run --release --example mount_accuracy -- [FIRST] [COUNT]`

use freightsense_synth::eval::percentile;
use freightsense_synth::floor::evaluate_mounting;

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (first, count) = (args.first().copied().unwrap_or(9000), args.get(1).copied().unwrap_or(50));
    let rows = evaluate_mounting(first, count, 1280, 720);
    let h: Vec<f64> = rows.iter().map(|r| r.height_error_m.abs() * 1000.0).collect();
    let t: Vec<f64> = rows.iter().map(|r| r.tilt_error_deg).collect();
    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
    println!(
        "{count} frames (heights {:.2}–{:.2} m): height error p95 {:.2} mm, max {:.2} mm; tilt error p95 {:.4}°, max {:.4}°",
        rows.iter().map(|r| r.height_m).fold(f64::INFINITY, f64::min),
        rows.iter().map(|r| r.height_m).fold(0.0, f64::max),
        percentile(&h, 95.0),
        max(&h),
        percentile(&t, 95.0),
        max(&t)
    );
    println!(
        "rig check: untouched passed {} of {count}; knocked 0.5° flagged {} of {count}; moved 5 mm flagged {} of {count}",
        rows.iter().filter(|r| r.untouched_ok).count(),
        rows.iter().filter(|r| r.knocked_flagged).count(),
        rows.iter().filter(|r| r.moved_flagged).count()
    );
}
