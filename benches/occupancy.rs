//! Speed of `occupancy-grid` on generated 848×480 depth frames (the D455's
//! depth stream), 5 cm cells, single thread: one camera's frame (seed 3's
//! front camera), with and without the depth median, and the four cameras
//! of the scene merged into one grid.
//!
//! `cargo bench --bench occupancy`; results in docs/BENCHMARKS.md.

use criterion::{Criterion, criterion_group, criterion_main};
use freightsense::occupancy_grid::{GridParams, Mapper, Observation};
use freightsense_synth::obstacles::{ObstacleScene, ObstacleSplit};
use std::hint::black_box;

fn bench_occupancy(c: &mut Criterion) {
    let scene = ObstacleScene::sample(3, ObstacleSplit::Dev, 4, 848, 480);
    let depths: Vec<_> = (0..4).map(|k| scene.render_depth(k, 0)).collect();
    let rigs: Vec<_> = (0..4).map(|k| scene.rig(k)).collect();
    let rays: Vec<_> = rigs.iter().map(|r| r.camera.normalized_grid()).collect();
    let poses: Vec<_> = rigs.iter().map(|r| r.camera_to_robot.unwrap()).collect();
    let obs: Vec<_> = depths.iter().zip(&rays).map(|(d, r)| Observation::Depth { depth: d, rays: r }).collect();
    let mut g = c.benchmark_group("occupancy_grid_848x480");
    g.sample_size(40);
    let params = GridParams::default();
    let one = Mapper::new(params, &poses[..1]).unwrap();
    g.bench_function("one_camera", |b| b.iter(|| black_box(one.map(black_box(&obs[..1])).unwrap())));
    let raw = Mapper::new(GridParams { denoise_px: 0, ..params }, &poses[..1]).unwrap();
    g.bench_function("one_camera_no_median", |b| b.iter(|| black_box(raw.map(black_box(&obs[..1])).unwrap())));
    let four = Mapper::new(params, &poses).unwrap();
    g.bench_function("four_cameras", |b| b.iter(|| black_box(four.map(black_box(&obs)).unwrap())));
    g.finish();
}

criterion_group!(benches, bench_occupancy);
criterion_main!(benches);
