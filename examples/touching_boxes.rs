//! `cloud-obb` on touching boxes (pallet layers in a grid or a brick pattern,
//! boxes side by side on the conveyor) rendered through a split's camera
//! effects: the table of docs/BENCHMARKS.md.
//!
//! `cargo run --release --example touching_boxes -- [dev|looked|held-out] [SCENES] [WIDTH HEIGHT] [--write DIR]`
//! (`--write` also writes each scene's files, as `synth boxes` does, into DIR).

use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense::cloud_obb::seams::SeamParams;
use freightsense_synth::eval::SplitArgs;
use freightsense_synth::touching::{TOUCHING_SEED_OFFSET, evaluate_touching, split_scene};

fn main() {
    let a = SplitArgs::parse(std::env::args().skip(1).collect(), (848, 480)).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2);
    });
    let (split, count, opts, name) = (a.split, a.count, a.opts, a.name.as_str());
    let (width, height) = (opts.width, opts.height);
    let first = split.first_seed() + TOUCHING_SEED_OFFSET;
    if let Some(dir) = &a.write {
        for seed in first..first + count {
            let (scene, layout, model) = split_scene(split, seed, &opts);
            if let Err(e) = scene.write(dir, &format!("touching_{seed}"), &model) {
                eprintln!("{e}");
                std::process::exit(1);
            }
            eprintln!("seed {seed}: {} ({} boxes)", layout.name(), scene.boxes.len());
        }
        return;
    }
    let t = std::time::Instant::now();
    // Today's default (a cluster is one box), then the seam search.
    let off = evaluate_touching(split, count, &opts, &BoxParams::default());
    let params = BoxParams { seams: Some(SeamParams::default()), ..BoxParams::default() };
    let e = evaluate_touching(split, count, &opts, &params);
    println!("split {name}, touching seeds {first}..{}, {width}×{height}\n", first + count);
    println!("default (no seam search):\n\n{}", off.markdown());
    println!("with the seam search (`BoxParams::seams`):\n\n{}", e.markdown());
    for c in e.cartons.iter().filter(|c| !c.separate) {
        eprintln!(
            "not separate: seed {} {} matched {} size {:.1} mm yaw {:.2}°",
            c.seed,
            c.layout.name(),
            c.matched,
            c.size_m * 1e3,
            c.yaw_deg
        );
    }
    eprintln!("({:.1} s)", t.elapsed().as_secs_f64());
}
