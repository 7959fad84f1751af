//! `height-layers` on the loading-scene slices (mixed, a platform off the
//! rig, one target at 0.2–1.8 m, full crates, a 60° camera, open empty
//! crates), this project's default beside the paper's model (mean and p90),
//! on the development split, the first held-out split (looked at once,
//! then fixed) or the held-out split.
//!
//! `cargo run --release --example height_slices -- [dev|looked|held-out] [SCENES]`

use freightsense::height_layers::{FrameParams, Statistic};
use freightsense_synth::eval::percentile;
use freightsense_synth::height_eval::{HeightEval, PlaneFrom, Slice, Split, evaluate_height};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let split = match args.first().map(String::as_str) {
        None | Some("dev") => Split::Dev,
        Some("looked") => Split::Looked,
        Some("held-out") => Split::HeldOut,
        Some(other) => panic!("split `{other}`: dev, looked or held-out"),
    };
    let scenes: u64 = args.get(1).map_or(20, |a| a.parse().expect("a number of scenes"));
    let paper = FrameParams::paper();
    let methods = [
        ("ours (--plane auto, top surface)", PlaneFrom::Auto, FrameParams::default()),
        ("paper, mean of 200 samples", PlaneFrom::Rig, paper),
        ("paper, p90 of 200 samples", PlaneFrom::Rig, FrameParams { statistic: Statistic::P90, ..paper }),
    ];
    println!("split {split:?}, {scenes} scenes a slice (twice that for the one-target slice)\n");
    println!(
        "| slice | method | detections | p95 mm | max mm | within 2σ | layer right | volume exact | said guess (wrong) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut all: Vec<HeightEval> = vec![HeightEval::default(); methods.len()];
    for slice in Slice::ALL {
        let n = if slice == Slice::Near { 2 * scenes } else { scenes };
        let setups: Vec<(PlaneFrom, FrameParams)> = methods.iter().map(|(_, p, f)| (*p, *f)).collect();
        let evals = evaluate_height(split.first_seed(slice), n, &slice.options(), &split.noise(), &setups);
        for ((name, _, _), (e, acc)) in methods.iter().zip(evals.into_iter().zip(all.iter_mut())) {
            row(slice.name(), name, &e);
            acc.rows.extend(e.rows);
            acc.frames.extend(e.frames);
        }
    }
    for ((name, _, _), e) in methods.iter().zip(&all) {
        row("all", name, e);
    }
}

fn row(slice: &str, method: &str, e: &HeightEval) {
    let errs = e.errors(0.0, 10.0, None);
    println!(
        "| {slice} | {method} | {} | {:.1} | {:.1} | {:.0} % | {:.1} % | {} of {} | {} ({}) |",
        errs.len(),
        percentile(&errs, 95.0) * 1000.0,
        errs.iter().cloned().fold(0.0, f64::max) * 1000.0,
        100.0 * e.within_two_sigma(),
        100.0 * (e.rows.len() - e.layer_errors()) as f64 / e.rows.len().max(1) as f64,
        e.frames.len() - e.volume_errors(),
        e.frames.len(),
        e.frames.iter().filter(|f| f.guess).count(),
        e.frames.iter().filter(|f| f.guess && (f.volume_m3 - f.truth_m3).abs() > 1e-9).count(),
    );
}
