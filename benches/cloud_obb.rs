//! Speed of `cloud-obb` on depth-derived clouds of generated scenes (848×480
//! and 1280×720), single thread and with rayon, and binary PLY parsing.
//!
//! `cargo bench --bench cloud_obb`; results in docs/BENCHMARKS.md.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud_obb::box_pose;
use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions, colored_cloud};
use std::hint::black_box;

fn scene(
    width: u32,
    height: u32,
) -> (BoxScene, freightsense::cloud::PointCloud, image::RgbImage, freightsense::depth::DepthImage) {
    let scene = BoxScene::sample(3, &BoxSceneOptions { width, height, ..Default::default() });
    let (rgb, depth) = scene.render(&D455Noise::default());
    let cloud = depth.to_cloud_with(&scene.camera, 1).unwrap();
    (scene, cloud, rgb, depth)
}

fn bench_cloud_obb(c: &mut Criterion) {
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let all = rayon::ThreadPoolBuilder::new().build().unwrap();
    let mut g = c.benchmark_group("cloud_obb");
    g.sample_size(30);
    for (w, h) in [(848, 480), (1280, 720)] {
        let (scene, cloud, _, _) = scene(w, h);
        let t = scene.camera_to_platform;
        g.throughput(Throughput::Elements(cloud.len() as u64));
        for (name, pool) in [("1_thread", &single), ("rayon", &all)] {
            g.bench_with_input(BenchmarkId::new(name, format!("{w}x{h}")), &cloud, |b, cloud| {
                b.iter(|| {
                    pool.install(|| {
                        box_pose(black_box(cloud.clone()), Some(&t), &BoxParams::default(), &PlaneParams::default())
                            .unwrap()
                    })
                })
            });
        }
    }
    g.finish();
}

fn bench_ply(c: &mut Criterion) {
    let (scene, _, rgb, depth) = scene(1280, 720);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.ply");
    freightsense::io::ply::write_ply(&path, &colored_cloud(&depth, &rgb, &scene.camera, 1), "bench").unwrap();
    let bytes = std::fs::metadata(&path).unwrap().len();
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut g = c.benchmark_group("ply_read");
    g.throughput(Throughput::Bytes(bytes));
    g.bench_function("binary_le_xyz_rgb_1280x720_1_thread", |b| {
        b.iter(|| single.install(|| freightsense::io::ply::read_ply(black_box(&path)).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_cloud_obb, bench_ply);
criterion_main!(benches);
