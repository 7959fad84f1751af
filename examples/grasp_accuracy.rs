//! `grasp` on grasping scenes (cuboids, standing and lying cylinders on a
//! belt, some touching) rendered through a split's camera effects: the
//! table of docs/BENCHMARKS.md.
//!
//! `cargo run --release --example grasp_accuracy -- [dev|looked|held-out] [SCENES] [WIDTH HEIGHT] [--write DIR]`
//! (`--write` writes each scene's files, as `synth grasp` does, into DIR, and measures nothing).

use freightsense::grasp::GraspParams;
use freightsense_synth::boxes::BoxSceneOptions;
use freightsense_synth::eval::BoxSplit;
use freightsense_synth::grasp::{GRASP_SEED_OFFSET, evaluate_grasp, split_scene};

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let write = args.iter().position(|a| a == "--write").map(|i| {
        let dir = args.get(i + 1).cloned().unwrap_or_else(|| ".".into());
        args.drain(i..(i + 2).min(args.len()));
        dir
    });
    let name = args.first().map_or("dev", String::as_str);
    let Some(split) = BoxSplit::parse(name) else {
        eprintln!("split `{name}`: dev, looked or held-out");
        std::process::exit(2);
    };
    let count: u64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(40);
    let width = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(1280);
    let height = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(720);
    let opts = BoxSceneOptions { width, height, ..Default::default() };
    let first = split.first_seed() + GRASP_SEED_OFFSET;
    if let Some(dir) = write {
        for seed in first..first + count {
            let (scene, model) = split_scene(split, seed, &opts);
            if let Err(e) = scene.write(std::path::Path::new(&dir), &format!("grasp_{seed}"), &model) {
                eprintln!("{e}");
                std::process::exit(1);
            }
            eprintln!("seed {seed}: {} objects", scene.objects.len());
        }
        return;
    }
    let t = std::time::Instant::now();
    let e = evaluate_grasp(split, count, &opts, &GraspParams::default());
    println!("split {name}, grasp seeds {first}..{}, {width}×{height}\n\n{}", first + count, e.markdown());
    for o in e.objects.iter().filter(|o| !o.shape_right || o.diameter_m.is_some_and(|d| d > 0.002)) {
        eprintln!(
            "seed {}: {:?} matched {} right {} diameter {:?} centre {:.1} mm",
            o.seed,
            o.truth,
            o.matched,
            o.shape_right,
            o.diameter_m.map(|d| d * 1e3),
            o.center_m * 1e3
        );
    }
    eprintln!("({:.1} s)", t.elapsed().as_secs_f64());
}
