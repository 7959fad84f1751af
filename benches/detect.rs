//! Speed of `detect` with the shipped test model (YOLOv8n, 320×320) on a
//! generated 640×360 trailer frame, one thread: the whole step (letterbox,
//! inference, decoding), and the letterbox and the decoding alone.
//!
//! `cargo bench --bench detect`; results in docs/BENCHMARKS.md (the runtime
//! against onnxruntime and tract: benches/peers/detect_runtimes.py).

use criterion::{Criterion, criterion_group, criterion_main};
use freightsense::detect::{Detector, ModelOverrides, NmsParams};
use freightsense_synth::D455Noise;
use freightsense_synth::trailer::{TrailerOptions, TrailerScene};
use std::hint::black_box;
use std::path::Path;

fn bench_detect(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/detect/trailer_v8n_320.onnx");
    let overrides = ModelOverrides { threads: 1, ..Default::default() };
    let det = Detector::load(std::fs::read(&path).unwrap(), &path, &overrides).unwrap();
    let scene = TrailerScene::sample(60_000, &TrailerOptions { width: 640, height: 360, ..Default::default() });
    let (rgb, _, _) = scene.render(&D455Noise::default());
    let lb = det.letterbox(rgb.width(), rgb.height());
    let input = lb.tensor(&rgb);
    let (shape, out) = det.run(input, lb.input).unwrap();
    let params = NmsParams::default();
    let mut g = c.benchmark_group("detect_v8n_320_on_640x360");
    g.sample_size(20);
    g.bench_function("whole_step", |b| b.iter(|| black_box(det.detect(black_box(&rgb), &params).unwrap())));
    g.bench_function("letterbox", |b| b.iter(|| black_box(lb.tensor(black_box(&rgb)))));
    g.bench_function("decode_nms", |b| {
        b.iter(|| black_box(det.boxes(&shape, black_box(&out), &lb, rgb.width(), rgb.height(), &params).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_detect);
criterion_main!(benches);
