//! Prints the accuracy figures of `cloud-obb` over generated scenes, as the
//! Markdown table in docs/BENCHMARKS.md.
//!
//! `cargo run --release --example accuracy -- [FIRST_SEED] [COUNT] [WIDTH HEIGHT]`

use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::BoxSceneOptions;
use freightsense_synth::eval::evaluate_cloud_obb;

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let first = args.first().copied().unwrap_or(1000);
    let count = args.get(1).copied().unwrap_or(60);
    let mut opts = BoxSceneOptions::default();
    if let (Some(&w), Some(&h)) = (args.get(2), args.get(3)) {
        opts.width = w as u32;
        opts.height = h as u32;
    }
    let t = std::time::Instant::now();
    let summary = evaluate_cloud_obb(first..first + count, &opts, &D455Noise::default(), &BoxParams::default());
    println!("seeds {first}..{}, {}×{}, D455 noise model\n", first + count, opts.width, opts.height);
    print!("{}", summary.markdown());
    let mut worst = summary.errors.clone();
    worst.sort_by(|a, b| b.size_m.total_cmp(&a.size_m));
    for e in worst.iter().take(3) {
        eprintln!(
            "largest size errors: seed {} size {:.1} mm centre {:.1} mm yaw {:.3}°",
            e.seed,
            e.size_m * 1e3,
            e.center_m * 1e3,
            e.yaw_deg
        );
    }
    eprintln!("({:.1} s)", t.elapsed().as_secs_f64());
}
