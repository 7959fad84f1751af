//! Speed of `height-layers` on a generated 1280×720 frame with ten
//! detections (seed 6012: a loaded trailer at 45°, two layers), single
//! thread: the whole frame as the subcommand runs it after decoding (the
//! rig's plane checked by a fit, or the plane fitted), and the paper's model;
//! and a frame with no platform in view, where the baskets' rims stand in.
//!
//! `cargo bench --bench height`; results in docs/BENCHMARKS.md.

use criterion::{Criterion, criterion_group, criterion_main};
use freightsense::height_layers::{Detection, FrameParams, PlaneChoice, Rays, measure_frame, platform_plane};
use freightsense_synth::D455Noise;
use freightsense_synth::height_eval::{Slice, Split};
use freightsense_synth::trailer::{TrailerOptions, TrailerScene};
use std::hint::black_box;

fn bench_height(c: &mut Criterion) {
    let scene = TrailerScene::sample(6012, &TrailerOptions::default());
    let (_, depth, clean) = scene.render(&D455Noise::default());
    let mut dets: Vec<Detection> = scene.detections(&clean).into_iter().map(|t| t.detection).collect();
    // Ten detections: the scene's seven and three more of its baskets' boxes, shifted a little.
    let extra: Vec<Detection> = dets
        .iter()
        .take(10 - dets.len())
        .map(|d| Detection { bbox_px: d.bbox_px.map(|c| c + 3.0), ..d.clone() })
        .collect();
    dets.extend(extra);
    assert_eq!(dets.len(), 10);
    let rays = Rays::of(&scene.camera);
    let rig_plane = platform_plane(&scene.rig_camera_to_platform);
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut g = c.benchmark_group("height_layers_1280x720_10_detections");
    g.sample_size(50);
    let ours = FrameParams::default();
    let paper = FrameParams::paper();
    for (name, plane, params) in [
        ("plane_auto", PlaneChoice::Auto(rig_plane), ours),
        ("plane_rig_checked_by_fit", PlaneChoice::Rig(rig_plane), ours),
        ("plane_fit", PlaneChoice::Fit { prior: Some(rig_plane) }, ours),
        ("plane_fit_without_prior", PlaneChoice::Fit { prior: None }, ours),
        ("paper_seed_mean_200_samples", PlaneChoice::Rig(rig_plane), paper),
    ] {
        g.bench_function(name, |b| {
            single.install(|| b.iter(|| measure_frame(black_box(&depth), &rays, &dets, &plane, &params).unwrap()))
        });
    }
    // No platform in view and the platform 2° off the rig (development
    // seed 21002, 30° camera, seven baskets): the rims' plane stands in,
    // each round of it measuring the boxes again.
    let slice = Slice::Sloped;
    let scene = TrailerScene::sample(21002, &slice.options());
    let (_, depth, clean) = scene.render(&Split::Dev.noise());
    let dets: Vec<Detection> = scene.detections(&clean).into_iter().map(|t| t.detection).collect();
    let rays = Rays::of(&scene.camera);
    let auto = PlaneChoice::Auto(platform_plane(&scene.rig_camera_to_platform));
    assert_eq!(measure_frame(&depth, &rays, &dets, &auto, &ours).unwrap().platform.source, "rims");
    g.bench_function("plane_auto_from_rims_7_detections", |b| {
        single.install(|| b.iter(|| measure_frame(black_box(&depth), &rays, &dets, &auto, &ours).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_height);
criterion_main!(benches);
