//! Speed of the image path on a generated 1280×720 frame (seed 5002, one box
//! 0.5 m across): Canny and Hough over the box's region, the image path as
//! `hough-angle --roi-from` runs it, and the whole fusion after the cloud stage.
//!
//! `cargo bench --bench hough`; results in docs/BENCHMARKS.md.

use criterion::{Criterion, criterion_group, criterion_main};
use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud_obb::box_pose;
use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense::fuse::{FuseParams, fuse_frame};
use freightsense::hough_angle::edges::{CannyParams, canny};
use freightsense::hough_angle::hough::{HoughParams, hough_lines};
use freightsense::hough_angle::{CloudBox, ImageParams, View, box_in_image, image_path};
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions};
use std::hint::black_box;

fn bench_hough(c: &mut Criterion) {
    let scene = BoxScene::sample(5002, &BoxSceneOptions { box_count: (1, 1), ..Default::default() });
    let (rgb, depth) = scene.render(&D455Noise::default());
    let pose = box_pose(
        depth.to_cloud_with(&scene.camera, 1).unwrap(),
        Some(&scene.camera_to_platform),
        &BoxParams::default(),
        &PlaneParams::default(),
    )
    .unwrap();
    let boxes: Vec<CloudBox> = pose.result.boxes.iter().map(CloudBox::from).collect();
    let view = View { camera: &scene.camera, camera_to_platform: &scene.camera_to_platform };
    let (outline, roi) = box_in_image(&view, &boxes[0], 20.0).unwrap();
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut g = c.benchmark_group("hough_1280x720");
    g.sample_size(30);
    g.bench_function("canny_roi", |b| b.iter(|| canny(black_box(&rgb), roi, &CannyParams::default())));
    let edges = canny(&rgb, roi, &CannyParams::default());
    g.bench_function("hough_roi", |b| b.iter(|| hough_lines(black_box(&edges), &HoughParams::default())));
    g.bench_function("image_path_as_run", |b| {
        b.iter(|| {
            image_path(
                black_box(&rgb),
                roi,
                Some(&outline),
                Some((&view, boxes[0].center_m[2])),
                false,
                &ImageParams::default(),
            )
        })
    });
    g.bench_function("fuse_after_cloud_1_thread", |b| {
        b.iter(|| {
            single.install(|| {
                fuse_frame(black_box(&rgb), &view, &boxes, 20.0, &ImageParams::default(), &FuseParams::default())
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench_hough);
criterion_main!(benches);
