//! Speed of `plan-wheels` on the paper's 20-module platform: one plan (rotate
//! and translate) per measured pose, over generated poses.
//!
//! `cargo bench --bench platform`; results in docs/BENCHMARKS.md.

use criterion::{Criterion, criterion_group, criterion_main};
use freightsense::plan_wheels::{BoxFootprint, Goal, PlanParams, Platform, plan};
use rand::{RngExt, SeedableRng};
use std::hint::black_box;

fn bench_plan(c: &mut Criterion) {
    let p = Platform::paper();
    let (lo, hi) = p.extent();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let poses: Vec<BoxFootprint> = (0..256)
        .map(|_| BoxFootprint {
            center_m: [rng.random_range(lo[0] + 0.3..hi[0] - 0.3), rng.random_range(lo[1] + 0.3..hi[1] - 0.3)],
            yaw_deg: rng.random_range(-90.0..90.0),
            size_m: [0.4, 0.3],
        })
        .collect();
    let goal = Goal { yaw_deg: Some(0.0), xy_m: Some([0.0, 0.0]) };
    let params = PlanParams::default();
    let mut k = 0;
    c.bench_function("plan_wheels_20_modules_rotate_and_translate", |b| {
        b.iter(|| {
            k = (k + 1) % poses.len();
            black_box(plan(&p, black_box(&poses[k]), &goal, &params).ok())
        })
    });
}

criterion_group!(benches, bench_plan);
criterion_main!(benches);
