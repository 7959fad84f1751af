//! `rig fit` on empty omni-wheel decks: the fitted surface against the
//! wheel tops, per split.
//!
//! `cargo run --release --example deck_mounting -- dev|held-out [COUNT] [WIDTH HEIGHT]`

use freightsense_synth::eval::{BoxSplit, percentile};
use freightsense_synth::floor::evaluate_deck_mounting;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let split = args.first().and_then(|s| BoxSplit::parse(s)).unwrap_or(BoxSplit::Dev);
    let count = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(30);
    let width = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(848);
    let height = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(480);
    let rows = evaluate_deck_mounting(split, count, width, height);
    for r in &rows {
        println!(
            "seed {} protrusion {:5.1} mm radius {:4.1} mm  height error {:+6.2} mm (σ {:.2})  tilt {:.3}°  offset {}",
            r.seed,
            r.protrusion_m * 1e3,
            r.wheel_radius_m * 1e3,
            r.height_error_m * 1e3,
            r.sigma_height_m * 1e3,
            r.tilt_error_deg,
            r.offset_m.map_or("none".to_string(), |o| format!("{:.1} mm", o * 1e3))
        );
    }
    // The wheel tops measured (the surface then is theirs), apart from the
    // decks where they were seen too noisy and the plate was reported.
    let measured: Vec<_> = rows.iter().filter(|r| r.offset_m.is_some()).collect();
    let h: Vec<f64> = measured.iter().map(|r| r.height_error_m.abs()).collect();
    let t: Vec<f64> = rows.iter().map(|r| r.tilt_error_deg).collect();
    let within_2sigma = measured.iter().filter(|r| r.height_error_m.abs() <= 2.0 * r.sigma_height_m).count();
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    println!(
        "{} decks: wheel tops measured on {} (height error p95 {:.2} mm, max {:.2} mm, {} within 2σ), \
         the plate reported on {}; tilt p95 {:.3}°, max {:.3}° (all)",
        rows.len(),
        measured.len(),
        percentile(&h, 95.0) * 1e3,
        max(&h) * 1e3,
        within_2sigma,
        rows.len() - measured.len(),
        percentile(&t, 95.0),
        max(&t),
    );
}
