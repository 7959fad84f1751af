//! Prints the yaw figures of `hough-angle` and `fuse` over generated scenes,
//! as the Markdown table in docs/BENCHMARKS.md.
//!
//! `cargo run --release --example fuse_accuracy -- [FIRST_SEED] [COUNT] [TILTED_FRACTION] [AGREE_DEG] [IMAGE_WEIGHT]`

use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense::fuse::FuseParams;
use freightsense::hough_angle::ImageParams;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::BoxSceneOptions;
use freightsense_synth::eval::evaluate_fuse;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let first: u64 = args.first().and_then(|a| a.parse().ok()).unwrap_or(3000);
    let count: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(60);
    let opts = BoxSceneOptions {
        tilted_fraction: args.get(2).and_then(|a| a.parse().ok()).unwrap_or(0.35),
        ..BoxSceneOptions::default()
    };
    let t = std::time::Instant::now();
    let s = evaluate_fuse(
        first..first + count,
        &opts,
        &D455Noise::default(),
        &BoxParams::default(),
        &ImageParams::default(),
        &FuseParams {
            agree_deg: args.get(3).and_then(|a| a.parse().ok()).unwrap_or(FuseParams::default().agree_deg),
            image_weight: args.get(4).and_then(|a| a.parse().ok()).unwrap_or(FuseParams::default().image_weight),
            ..FuseParams::default()
        },
    );
    println!(
        "seeds {first}..{}, {}×{}, tilted fraction {}\n",
        first + count,
        opts.width,
        opts.height,
        opts.tilted_fraction
    );
    print!("{}", s.markdown());
    let mut worst = s.rows.clone();
    worst.sort_by(|a, b| b.3.total_cmp(&a.3));
    for r in worst.iter().take(5) {
        eprintln!(
            "seed {}: cloud {:.3}° image {:?} fused {:.3}° ({:?})",
            r.0,
            r.1,
            r.2.map(|x| (x * 1000.0).round() / 1000.0),
            r.3,
            r.4
        );
    }
    eprintln!("({:.1} s)", t.elapsed().as_secs_f64());
}
