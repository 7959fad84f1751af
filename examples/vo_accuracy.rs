//! Accuracy of the downward odometer on the generated floor runs, as the
//! table in docs/BENCHMARKS.md gives it:
//! `cargo run --release --example vo_accuracy [-- dense|matches [histogram|ransac|none]]`.

use freightsense::vo_odometry::matches::Filter;
use freightsense::vo_odometry::trajectory::Evaluation;
use freightsense::vo_odometry::{DownwardParams, Method};
use freightsense_synth::odometry::{FloorRun, FloorRunOptions, RunKind, run_odometer};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut params = DownwardParams::default();
    if args.first().map(String::as_str) == Some("matches") {
        params.method = Method::Matches;
    }
    params.filter = match args.get(1).map(String::as_str) {
        Some("histogram") => Filter::Histogram,
        Some("none") => Filter::None,
        _ => Filter::Ransac,
    };
    println!("{}", Evaluation::markdown_header("run"));
    let runs = [
        (RunKind::Straight, 0.0),
        (RunKind::SpinArc, 0.0),
        (RunKind::Omni, 0.0),
        (RunKind::Straight, 0.005),
        (RunKind::Straight, -0.005),
    ];
    for (kind, dh) in runs {
        let run = FloorRun::new(kind, 1, FloorRunOptions { height_error_m: dh, ..Default::default() });
        let r = run_odometer(&run, params).expect("a generated run is valid input");
        println!("{}", r.evaluation.markdown_row(&r.name, r.lost_frames, r.seconds_per_frame));
    }
}
