//! Generated cases for `plan-wheels`: boxes anywhere on a platform clear of
//! its border, any yaw, random targets and speeds, deterministic from a seed.

use freightsense::plan_wheels::{BoxFootprint, Goal, PlanParams, Platform};
use rand::{RngExt, SeedableRng};

/// `count` cases on `platform`: boxes 0.2–0.6 m long with aspect 1–2, any
/// yaw, centres at least 0.3 m inside the platform's extent; targets a yaw
/// and a centre near the origin; speeds 0.05–0.5 m/s and 5–90°/s.
pub fn plan_cases(platform: &Platform, seed: u64, count: usize) -> Vec<(BoxFootprint, Goal, PlanParams)> {
    let (lo, hi) = platform.extent();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let long = rng.random_range(0.2..0.6);
            let pose = BoxFootprint {
                center_m: [rng.random_range(lo[0] + 0.3..hi[0] - 0.3), rng.random_range(lo[1] + 0.3..hi[1] - 0.3)],
                yaw_deg: rng.random_range(-90.0..90.0),
                size_m: [long, long / rng.random_range(1.0..2.0)],
            };
            let goal = Goal {
                yaw_deg: Some(rng.random_range(-90.0..90.0)),
                xy_m: Some([rng.random_range(-0.3..0.3), rng.random_range(-0.2..0.4)]),
            };
            let params = PlanParams {
                speed_mps: rng.random_range(0.05..0.5),
                omega_deg_s: rng.random_range(5.0..90.0),
                ..PlanParams::default()
            };
            (pose, goal, params)
        })
        .collect()
}
