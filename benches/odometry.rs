//! Downward odometry per frame at 808×608, single thread: flat-field
//! correction, binning, rectification, pyramid, alignment and keyframes,
//! over 30 pre-rendered frames of each generated run (decoding excluded).
//! `cargo bench --bench odometry`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use freightsense::odometry::flatfield::FlatField;
use freightsense::odometry::{DownwardOdometer, DownwardParams, Method};
use freightsense::synth::odometry::{FloorRun, FloorRunOptions, RunKind};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("vo_downward_808x608");
    g.sample_size(20);
    for (kind, first) in [(RunKind::Straight, 20), (RunKind::SpinArc, 30), (RunKind::Omni, 20)] {
        let run = FloorRun::new(kind, 1, FloorRunOptions::default());
        let cache = run.cache();
        let frames: Vec<_> = (first..first + 30).map(|k| (run.timestamp_ns(k), run.render(k, &cache))).collect();
        let flat = FlatField::new(&run.dark_frame(), &run.flat_frame()).unwrap();
        g.throughput(Throughput::Elements(frames.len() as u64));
        for method in [Method::Dense, Method::Matches] {
            let params = DownwardParams { method, ..Default::default() };
            g.bench_function(format!("{}/{}", kind.name(), method.name()), |b| {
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
