//! `grasp` on grasping scenes (cuboids, standing and lying cylinders on a
//! belt, some touching) rendered through a split's camera effects: the
//! table of docs/BENCHMARKS.md.
//!
//! `cargo run --release --example grasp_accuracy -- [dev|looked|held-out] [SCENES] [WIDTH HEIGHT] [--write DIR]`
//! (`--write` writes each scene's files, as `synth grasp` does, into DIR, and measures nothing).

use freightsense::grasp::GraspParams;
use freightsense_synth::eval::SplitArgs;
use freightsense_synth::grasp::{GRASP_SEED_OFFSET, evaluate_grasp, split_scene};

fn main() {
    let a = SplitArgs::parse(std::env::args().skip(1).collect(), (1280, 720)).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2);
    });
    let (split, count, opts) = (a.split, a.count, a.opts);
    let first = split.first_seed() + GRASP_SEED_OFFSET;
    if let Some(dir) = &a.write {
        for seed in first..first + count {
            let (scene, model) = split_scene(split, seed, &opts);
            if let Err(e) = scene.write(dir, &format!("grasp_{seed}"), &model) {
                eprintln!("{e}");
                std::process::exit(1);
            }
            eprintln!("seed {seed}: {} objects", scene.objects.len());
        }
        return;
    }
    let t = std::time::Instant::now();
    let e = evaluate_grasp(split, count, &opts, &GraspParams::default());
    println!(
        "split {}, grasp seeds {first}..{}, {}×{}\n\n{}",
        a.name,
        first + count,
        opts.width,
        opts.height,
        e.markdown()
    );
    for o in e.objects.iter().filter(|o| !o.shape_right) {
        eprintln!("seed {}: {:?} matched {}", o.seed, o.truth, o.matched);
    }
    eprintln!("({:.1} s)", t.elapsed().as_secs_f64());
}
