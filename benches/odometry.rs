//! Downward odometry per frame at 808×608 (and on 404×304 frames the camera
//! binned), single thread: flat-field correction, binning, rectification,
//! pyramid with its high-pass, alignment, covariance and keyframes, over 30
//! pre-rendered frames of each generated run (decoding excluded).
//! Forward RGB-D odometry per frame at 640×480 (group `vo_forward`).
//! `cargo bench --bench odometry`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use freightsense::vo_odometry::flatfield::FlatField;
use freightsense::vo_odometry::{DownwardOdometer, DownwardParams, Method};
use freightsense_synth::odometry::{FloorRun, FloorRunOptions, RunKind};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("vo_downward");
    g.sample_size(20);
    let runs = [
        (RunKind::Straight, 20),
        (RunKind::SpinArc, 30),
        (RunKind::Omni, 20),
        (RunKind::Joint, 20),
        (RunKind::SpinOffset, 20),
        (RunKind::OmniCreep, 40),
    ];
    for (kind, first) in runs {
        let run = FloorRun::new(kind, 1, FloorRunOptions::default());
        let cache = run.cache();
        let frames: Vec<_> = (first..first + 30).map(|k| (run.timestamp_ns(k), run.render(k, &cache))).collect();
        let flat = FlatField::new(&run.dark_frame(), &run.flat_frame()).unwrap();
        g.throughput(Throughput::Elements(frames.len() as u64));
        // The hard floors are the dense method's; the matches method is timed on the original three.
        let methods: &[Method] = if matches!(kind, RunKind::Straight | RunKind::SpinArc | RunKind::Omni) {
            &[Method::Dense, Method::Matches]
        } else {
            &[Method::Dense]
        };
        for &method in methods {
            let params = DownwardParams { method, ..Default::default() };
            let size = run.output_camera();
            g.bench_function(format!("{}_{}x{}/{}", kind.name(), size.width, size.height, method.name()), |b| {
                b.iter(|| {
                    let mut odo = DownwardOdometer::new(&run.rig(), flat.clone(), params).unwrap();
                    for (t, f) in &frames {
                        std::hint::black_box(odo.process(*t, f).unwrap());
                    }
                })
            });
        }
    }
    g.finish();
}

/// Forward RGB-D odometry per frame at 640×480, single thread: grey frame
/// and registered depth in, FAST + BRIEF, matching, RANSAC and LM, then the
/// dense photometric (and depth) alignment, over 30 pre-rendered frames of a
/// generated room run (frames 100–129; decoding excluded).
fn forward(c: &mut Criterion) {
    use freightsense::vo_odometry::forward::{ForwardOdometer, ForwardParams};
    use freightsense_synth::room::RoomRun;
    let mut g = c.benchmark_group("vo_forward");
    g.sample_size(10);
    let run = RoomRun::new(1);
    let frames: Vec<_> = (100..130)
        .map(|k| {
            let (rgb, depth) = run.render(k);
            (run.timestamp_ns(k), image::DynamicImage::ImageRgb8(rgb).to_luma8(), depth)
        })
        .collect();
    g.throughput(Throughput::Elements(frames.len() as u64));
    g.bench_function("room_640x480", |b| {
        b.iter(|| {
            let mut odo = ForwardOdometer::new(&run.rig(), ForwardParams::default()).unwrap();
            for (t, grey, depth) in &frames {
                std::hint::black_box(odo.process(*t, grey, depth, *t).unwrap());
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench, forward);
criterion_main!(benches);
