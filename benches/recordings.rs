//! What reading a frame from an MCAP recording costs next to measuring it:
//! per 848×480 frame of a generated conveyor run (colour, aligned depth and
//! CameraInfo; chunks compressed with zstd, the MCAP writers' default, LZ4
//! or not at all), single
//! thread: pulling the depth message out of the file (chunk reads and
//! decompression included), decoding it, the PNG decode a frame folder
//! needs instead, and `cloud-obb`'s fit of the frame.
//!
//! `cargo bench --bench recordings`; results in docs/BENCHMARKS.md.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud_obb::box_pose;
use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense::io::mcap::{self as topics, Recording, Window};
use freightsense::io::mcap_write::{ChunkCompression, WriterOptions};
use freightsense::io::messages::{Content, decode_depth};
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions, CONVEYOR_PERIOD_NS, CONVEYOR_START_NS, RunRecording};
use std::hint::black_box;

const FRAMES: usize = 16;

fn bench(c: &mut Criterion) {
    let opts = BoxSceneOptions { width: 848, height: 480, ..Default::default() };
    let scenes = BoxScene::conveyor_run(7, FRAMES, &opts);
    let rig = scenes[0].rig();
    let rays = rig.camera.normalized_grid();
    let platform = rig.camera_to_platform.unwrap();
    let (params, plane) = (BoxParams::default(), PlaneParams::default());
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut g = c.benchmark_group("recording_848x480");
    g.sample_size(20);
    g.throughput(Throughput::Elements(FRAMES as u64));
    let dirs: Vec<_> = [ChunkCompression::Zstd, ChunkCompression::Lz4, ChunkCompression::None]
        .into_iter()
        .map(|compression| {
            let dir = tempfile::tempdir().unwrap();
            let writer = WriterOptions { compression, ..Default::default() };
            let options = RunRecording { writer, ..Default::default() };
            BoxScene::write_conveyor_run(dir.path(), &scenes, &D455Noise::default(), &options).unwrap();
            (compression, dir)
        })
        .collect();
    let mut depths = Vec::new();
    for (compression, dir) in &dirs {
        let rec = Recording::open(&dir.path().join("recording.mcap")).unwrap();
        let (channel, kind) = rec.image_channel(None, topics::DEFAULT_DEPTH_TOPIC).unwrap();
        assert_eq!(kind.content, Content::Image);
        let name = format!("{compression:?}").to_lowercase();
        g.bench_function(format!("mcap_read_{name}"), |b| {
            b.iter(|| {
                for m in rec.messages(channel, &Window::default()).unwrap() {
                    black_box(m.unwrap());
                }
            })
        });
        g.bench_function(format!("mcap_read_decode_{name}"), |b| {
            b.iter(|| {
                for m in rec.messages(channel, &Window::default()).unwrap() {
                    black_box(decode_depth(kind, m.unwrap().data.as_deref().unwrap(), 0.001).unwrap());
                }
            })
        });
        if depths.is_empty() {
            depths = rec
                .messages(channel, &Window::default())
                .unwrap()
                .map(|m| decode_depth(kind, m.unwrap().data.as_deref().unwrap(), 0.001).unwrap())
                .collect();
        }
    }
    let stamps: Vec<u64> = (0..FRAMES as u64).map(|k| CONVEYOR_START_NS + k * CONVEYOR_PERIOD_NS).collect();
    let pngs: Vec<_> = stamps.iter().map(|t| dirs[0].1.path().join("depth").join(format!("{t}.png"))).collect();
    g.bench_function("png_decode", |b| {
        b.iter(|| {
            for p in &pngs {
                black_box(freightsense::io::image::load_depth(p, 0.001).unwrap());
            }
        })
    });
    g.bench_function("cloud_obb_fit", |b| {
        b.iter(|| {
            single.install(|| {
                for d in &depths {
                    let cloud = d.to_cloud(&rays, 1).unwrap();
                    black_box(box_pose(cloud, Some(&platform), &params, &plane).unwrap());
                }
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
