//! Accuracy of the forward RGB-D odometer on generated room runs, and the
//! calibration of its stated error (how many `ok` frames are more than 3σ
//! off in their step from the keyframe):
//! `cargo run --release --example vo_forward [-- SEED COUNT]`.

use freightsense::vo_odometry::Tracking;
use freightsense::vo_odometry::forward::ForwardParams;
use freightsense::vo_odometry::trajectory::Evaluation;
use freightsense_synth::room::{RoomRun, run_forward};

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (seed, count) = (args.first().copied().unwrap_or(1), args.get(1).copied().unwrap_or(3));
    println!("{}", Evaluation::markdown_header("seed"));
    let mut calibration = Vec::new();
    for s in seed..seed + count {
        let run = RoomRun::new(s);
        let r = run_forward(&run, ForwardParams::default()).expect("a generated run is valid input");
        println!("{}", r.evaluation.markdown_row(&s.to_string(), r.lost_frames, r.seconds_per_frame));
        let ok: Vec<f64> = r.errors.iter().filter(|e| e.tracking == Tracking::Ok).filter_map(|e| e.ratio()).collect();
        let unstated = r.errors.iter().filter(|e| e.tracking == Tracking::Ok && e.sigma.is_none()).count();
        calibration.push((
            s,
            ok.len(),
            ok.iter().filter(|&&x| x > 3.0).count(),
            ok.iter().copied().fold(0.0, f64::max),
            unstated,
        ));
    }
    println!("\n| seed | ok frames with a σ | ok frames > 3σ | worst ok error / σ | ok frames without a σ |");
    println!("|---|---|---|---|---|");
    for (s, n, over, worst, unstated) in calibration {
        println!("| {s} | {n} | {over} | {worst:.2} | {unstated} |");
    }
}
