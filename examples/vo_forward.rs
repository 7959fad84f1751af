//! Accuracy of the forward RGB-D odometer on generated room runs:
//! `cargo run --release --example vo_forward [-- SEED COUNT]`.

use freightsense::odometry::forward::ForwardParams;
use freightsense::odometry::trajectory::Evaluation;
use freightsense::synth::room::{RoomRun, run_forward};

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (seed, count) = (args.first().copied().unwrap_or(1), args.get(1).copied().unwrap_or(3));
    println!("{}", Evaluation::markdown_header("seed"));
    for s in seed..seed + count {
        let run = RoomRun::new(s);
        let r = run_forward(&run, ForwardParams::default()).expect("a generated run is valid input");
        println!("{}", r.evaluation.markdown_row(&s.to_string(), r.lost_frames, r.seconds_per_frame));
    }
}
