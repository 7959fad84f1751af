//! The downward odometer on every floor-run kind, the hard floors included,
//! on a split of seeds, with what each frame said of itself:
//! `cargo run --release --example vo_floors -- dev|held-out|SEED [KIND]`
//! (`PLAIN=1` for a plain floor).
//! dev: seeds 1–2 (what the settings were chosen on); held-out: seeds
//! 101–103, run only to report.

use freightsense::vo_odometry::trajectory::Evaluation;
use freightsense::vo_odometry::{DownwardParams, Tracking};
use freightsense_synth::odometry::{FloorRun, FloorRunOptions, RunKind, run_odometer};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: Vec<u64> = match args.first().map(String::as_str) {
        Some("held-out") => vec![101, 102, 103],
        Some(n) if n.parse::<u64>().is_ok() => vec![n.parse().unwrap()],
        _ => vec![1, 2],
    };
    let only = args.get(1).cloned();
    // PLAIN=1: the same runs on a plain floor (no grain: lanes, joints and
    // coatings only), where motion along a line is not observable.
    let options = FloorRunOptions { plain: std::env::var_os("PLAIN").is_some(), ..FloorRunOptions::default() };
    let mut calibration = Vec::new();
    println!("{}", Evaluation::markdown_header("run"));
    for kind in RunKind::ALL {
        if only.as_deref().is_some_and(|k| k != kind.name()) {
            continue;
        }
        for &seed in &seeds {
            let run = FloorRun::new(kind, seed, options);
            let r = run_odometer(&run, DownwardParams::default()).expect("a generated run is valid input");
            let name = format!("{} {seed}", r.name);
            println!("{}", r.evaluation.markdown_row(&name, r.lost_frames, r.seconds_per_frame));
            let count = |t: Tracking| r.errors.iter().filter(|e| e.tracking == t).count();
            let ok: Vec<_> = r.errors.iter().filter(|e| e.tracking == Tracking::Ok).collect();
            let over = |f: &dyn Fn(&&&freightsense_synth::odometry::FrameError) -> bool| ok.iter().filter(f).count();
            let worst = ok.iter().map(|e| e.step_ratio()).fold(0.0, f64::max);
            let degraded_over =
                r.errors.iter().filter(|e| e.tracking == Tracking::Degraded && e.step_ratio() > 3.0).count();
            calibration.push(format!(
                "| {name} | {} | {} | {} | {} | {:.2} | {} | {:.2} | {degraded_over} |",
                count(Tracking::Ok),
                count(Tracking::Degraded),
                count(Tracking::Lost),
                over(&|e| e.step_ratio() > 3.0),
                worst,
                over(&|e| e.pose_ratio() > 3.0),
                ok.iter().map(|e| e.pose_ratio()).fold(0.0, f64::max),
            ));
        }
    }
    println!();
    println!(
        "| run | ok | degraded | lost | ok steps > 3σ | worst ok step (σ) | ok poses > 3σ | worst ok pose (σ) | degraded steps > 3σ |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for row in calibration {
        println!("{row}");
    }
}
