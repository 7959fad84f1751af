//! The decoding-overhead figure of `cloud-obb --mcap`: what reading and
//! decoding a depth frame from a recording adds to `cloud-obb`'s fit of it.
//!
//! 16 generated 848×480 conveyor frames (colour, aligned depth, CameraInfo
//! per frame, as `synth conveyor-run` writes them) in five recordings: zstd,
//! LZ4 and uncompressed chunks as freightsense writes them (each image
//! closes its chunk), and zstd and LZ4 with the `mcap` writer's default
//! 1 MiB chunks (one frame's depth shares a chunk with the next frame's
//! colour, as other writers lay recordings out). One thread; the read and
//! the fit are timed alternately, round after round, and the overhead is the
//! median over rounds of (read + decode) / fit, so a machine whose speed
//! drifts during the run moves both alike.
//!
//! `cargo run --release --example decode_overhead -- [ROUNDS]`

use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud_obb::box_pose;
use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense::io::mcap::{DEFAULT_DEPTH_TOPIC, Recording, Window};
use freightsense::io::mcap_write::{ChunkCompression, WriterOptions};
use freightsense::io::messages::decode_depth;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions, RunRecording};
use std::hint::black_box;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let rounds: usize = std::env::args().nth(1).map_or(15, |s| s.parse().expect("ROUNDS is a number"));
    let opts = BoxSceneOptions { width: 848, height: 480, ..Default::default() };
    let scenes = BoxScene::conveyor_run(7, 16, &opts);
    let rig = scenes[0].rig();
    let (rays, platform) = (rig.camera.normalized_grid(), rig.camera_to_platform.unwrap());
    let (params, plane) = (BoxParams::default(), PlaneParams::default());
    let layouts = [
        ("zstd", ChunkCompression::Zstd, freightsense::io::mcap_write::CHUNK_BYTES),
        ("lz4", ChunkCompression::Lz4, freightsense::io::mcap_write::CHUNK_BYTES),
        ("none", ChunkCompression::None, freightsense::io::mcap_write::CHUNK_BYTES),
        ("zstd, 1 MiB chunks", ChunkCompression::Zstd, 1 << 20),
        ("lz4, 1 MiB chunks", ChunkCompression::Lz4, 1 << 20),
    ];
    let dirs: Vec<_> = layouts
        .iter()
        .map(|&(_, compression, chunk_bytes)| {
            let dir = tempfile::tempdir().unwrap();
            let writer = WriterOptions { compression, chunk_bytes, ..Default::default() };
            let options = RunRecording { writer, ..Default::default() };
            BoxScene::write_conveyor_run(dir.path(), &scenes, &D455Noise::default(), &options).unwrap();
            dir
        })
        .collect();
    let recordings: Vec<Recording> =
        dirs.iter().map(|d| Recording::open(&d.path().join("recording.mcap")).unwrap()).collect();
    let read_decode = |rec: &Recording| {
        let (channel, format) = rec.image_channel(None, DEFAULT_DEPTH_TOPIC).unwrap();
        rec.messages(channel, &Window::default())
            .unwrap()
            .map(|m| decode_depth(format, m.unwrap().data.as_deref().unwrap(), rig.depth_scale).unwrap())
            .collect::<Vec<_>>()
    };
    let depths = read_decode(&recordings[0]);
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let n = depths.len() as f64;
    let (mut fit_ms, mut read_ms, mut ratio) =
        (Vec::new(), vec![Vec::new(); layouts.len()], vec![Vec::new(); layouts.len()]);
    for _ in 0..rounds {
        let t = Instant::now();
        single.install(|| {
            for d in &depths {
                black_box(box_pose(d.to_cloud(&rays, 1).unwrap(), Some(&platform), &params, &plane).unwrap());
            }
        });
        let fit = t.elapsed().as_secs_f64() * 1e3 / n;
        fit_ms.push(fit);
        for (k, rec) in recordings.iter().enumerate() {
            let t = Instant::now();
            black_box(read_decode(rec));
            let r = t.elapsed().as_secs_f64() * 1e3 / n;
            read_ms[k].push(r);
            ratio[k].push(r / fit);
        }
    }
    println!("cloud-obb fit: {:.2} ms/frame (median of {rounds} rounds)", median(fit_ms));
    println!("| chunks | read + decode ms/frame | share of the fit |");
    println!("|---|---|---|");
    for (k, (name, ..)) in layouts.iter().enumerate() {
        let (r, q) = (median(read_ms[k].clone()), median(ratio[k].clone()));
        println!("| {name} | {r:.2} | {:.1} % |", 100.0 * q);
    }
}
