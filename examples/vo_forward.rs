//! Accuracy of the forward RGB-D odometer on generated room runs:
//! `cargo run --release --example vo_forward [-- SEED COUNT]`.

use freightsense::odometry::forward::ForwardParams;
use freightsense::synth::room::{RoomRun, run_forward};

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (seed, count) = (args.first().copied().unwrap_or(1), args.get(1).copied().unwrap_or(3));
    println!("| seed | frames | path m | drift % | heading RMSE ° | ATE m | RPE mm | lost | ms/frame |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for s in seed..seed + count {
        let run = RoomRun::new(s);
        let r = run_forward(&run, ForwardParams::default()).expect("a generated run is valid input");
        let e = r.evaluation;
        println!(
            "| {s} | {} | {:.2} | {:.3} | {:.3} | {:.4} | {:.3} | {} | {:.2} |",
            e.poses,
            e.path_length_m,
            e.drift_pct,
            e.heading_rmse_deg,
            e.ate_rmse_m,
            e.rpe_trans_rmse_m * 1000.0,
            r.lost_frames,
            r.seconds_per_frame * 1000.0
        );
    }
}
