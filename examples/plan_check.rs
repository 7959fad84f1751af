//! The forward check of `plan-wheels` over generated poses on the paper's
//! platform: how far the wheel speeds' implied motion is from the commanded
//! one, the fastest wheel against its max rpm, and how many plans were
//! scaled down or refused.
//!
//! `cargo run --release --example plan_check -- [COUNT]`

use freightsense::plan_wheels::{Platform, plan};
use freightsense_synth::plan_cases::plan_cases;

fn main() {
    let count: usize = std::env::args().nth(1).map_or(10_000, |a| a.parse().expect("a number"));
    let p = Platform::paper();
    let (mut planned, mut refused, mut phases, mut scaled) = (0, 0, 0, 0);
    let (mut worst_v, mut worst_w, mut worst_rpm) = (0.0f64, 0.0f64, 0.0f64);
    for (pose, goal, params) in plan_cases(&p, 9, count) {
        let Ok(pl) = plan(&p, &pose, &goal, &params) else {
            refused += 1;
            continue;
        };
        planned += 1;
        for ph in &pl.phases {
            phases += 1;
            scaled += (ph.scale < 1.0) as usize;
            let (m, _) = ph.forward.expect("wheels");
            worst_v = worst_v.max((m.v_mps[0] - ph.motion.v_mps[0]).abs().max((m.v_mps[1] - ph.motion.v_mps[1]).abs()));
            worst_w = worst_w.max((m.omega_rad_s - ph.motion.omega_rad_s).abs());
            for c in &ph.wheels {
                worst_rpm = worst_rpm.max(c.speed_rpm.abs() / 120.0);
            }
        }
    }
    println!(
        "{count} poses: {planned} planned ({phases} phases, {scaled} scaled to the max rpm), {refused} refused \
         (the wheels under the box cannot produce the motion)\nworst |v - v_cmd| {worst_v:.2e} m/s, \
         |ω - ω_cmd| {worst_w:.2e} rad/s, fastest wheel {:.4} of its max rpm",
        worst_rpm
    );
}
