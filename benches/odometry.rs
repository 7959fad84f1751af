//! Downward odometry per frame at 808×608 (and on 404×304 frames the camera
//! binned), single thread: flat-field correction, binning, rectification,
//! pyramid with its high-pass, alignment, covariance and keyframes, over 30
//! pre-rendered frames of each generated run (decoding excluded).
//! `cargo bench --bench odometry`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use freightsense::odometry::flatfield::FlatField;
use freightsense::odometry::{DownwardOdometer, DownwardParams, Method};
use freightsense::synth::odometry::{FloorRun, FloorRunOptions, RunKind};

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

criterion_group!(benches, bench);
criterion_main!(benches);
