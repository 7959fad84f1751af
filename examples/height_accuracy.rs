//! Height, layer and load-volume accuracy of `height-layers` on generated
//! trailer scenes, this project's method beside the paper's.
//!
//! `cargo run --release --example height_accuracy -- [FIRST] [COUNT]`

use freightsense::height_layers::{FrameParams, Statistic};
use freightsense_synth::D455Noise;
use freightsense_synth::height_eval::{PlaneFrom, evaluate_height, evaluate_sequence};
use freightsense_synth::trailer::TrailerOptions;

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (first, count) = (args.first().copied().unwrap_or(6000), args.get(1).copied().unwrap_or(40));
    let opts = TrailerOptions::default();
    let noise = if std::env::var_os("NO_NOISE").is_some() { D455Noise::none() } else { D455Noise::default() };
    let ours = FrameParams::default();
    let paper = FrameParams::paper();
    let methods = [
        (PlaneFrom::Auto, ours),
        (PlaneFrom::Fit, ours),
        (PlaneFrom::Rig, ours),
        (PlaneFrom::Rig, paper),
        (PlaneFrom::Rig, FrameParams { statistic: Statistic::Top, samples: None, ..paper }),
    ];
    let names = [
        "rig plane checked by the platform in view + top surface (ours, --plane auto, the default)",
        "plane fit + top surface (--plane fit)",
        "rig plane + top surface (--plane rig)",
        "paper: seed model + mean of 200 samples",
        "the paper's seed formula (P1, h0 from the rig) + top surface",
    ];
    let evals = evaluate_height(first, count, &opts, &noise, &methods);
    println!("seeds {first}..{} ({} detections)\n", first + count, evals[0].rows.len());
    for (name, e) in names.iter().zip(&evals) {
        println!("### {name}\n\n{}", e.markdown());
        let (level, sloped) = (e.only_sloped(false), e.only_sloped(true));
        println!(
            "level scenes: {} detections, p95 {:.1} mm; sloped scenes: {} detections, p95 {:.1} mm\n",
            level.rows.len(),
            freightsense_synth::eval::percentile(&level.errors(0.0, 10.0, None), 95.0) * 1000.0,
            sloped.rows.len(),
            freightsense_synth::eval::percentile(&sloped.errors(0.0, 10.0, None), 95.0) * 1000.0
        );
    }
    let carried = evaluate_sequence(first, &opts, &ours, true);
    let alone = evaluate_sequence(first, &opts, &ours, false);
    let wrong = |rows: &[freightsense_synth::height_eval::FrameRow]| {
        rows.iter().filter(|r| (r.volume_m3 - r.truth_m3).abs() > 1e-9 || !r.baskets_ok).count()
    };
    println!(
        "loading run seed {first}: {} frames; volume wrong carried {} / frame alone {}",
        carried.len(),
        wrong(&carried),
        wrong(&alone)
    );
}
