//! Writes generated trailer scenes as a YOLO dataset, for training the
//! detector `detect` is tested with (`tools/train_detector/`), and the
//! held-out scenes it is scored on.
//!
//! `cargo run --release --example detector_dataset -- train|val|held-out DIR COUNT [WIDTH HEIGHT]`
//!
//! - `train`: seeds 90000…, the six loading slices in turn, the development
//!   split's sensor model; `val`: seeds 95000…, the same.
//! - `held-out`: the height split's held-out scenes (seeds 60000 + 1000 · slice,
//!   COUNT a slice, its stronger sensor model), which neither the detector's
//!   training nor any of `height-layers`' parameters saw.
//!
//! Per scene: `images/NAME.png` (the colour image), `labels/NAME.txt` (YOLO:
//! `class cx cy w h` normalised, classes `basket orange fullbasket` as
//! `height-layers --classes` defaults to), and for `held-out` also
//! `scenes/NAME.depth.png`, `NAME.rig.json`, `NAME.truth.json` (exact boxes,
//! heights, layers) and `NAME.detections.json` (the true boxes as the height
//! figures use them).

use freightsense::io::json::{pretty, value_of};
use freightsense_synth::height_eval::{Slice, Split};
use freightsense_synth::trailer::{TrailerOptions, TrailerScene};
use rayon::prelude::*;
use serde_json::json;
use std::path::Path;

const CLASSES: [&str; 3] = ["basket", "orange", "fullbasket"];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: detector_dataset train|val|held-out DIR COUNT [WIDTH HEIGHT]");
        std::process::exit(2);
    }
    let dir = Path::new(&args[1]);
    let count: u64 = args[2].parse().expect("COUNT is a number");
    let width: u32 = args.get(3).map_or(640, |a| a.parse().expect("WIDTH is a number"));
    let height: u32 = args.get(4).map_or(360, |a| a.parse().expect("HEIGHT is a number"));
    let jobs: Vec<(u64, Slice, Split)> = match args[0].as_str() {
        "train" => (0..count).map(|i| (90_000 + i, Slice::ALL[i as usize % 6], Split::Dev)).collect(),
        "val" => (0..count).map(|i| (95_000 + i, Slice::ALL[i as usize % 6], Split::Dev)).collect(),
        "held-out" => Slice::ALL
            .iter()
            .flat_map(|&s| (0..count).map(move |i| (Split::HeldOut.first_seed(s) + i, s, Split::HeldOut)))
            .collect(),
        other => panic!("split `{other}`: train, val or held-out"),
    };
    let scenes = args[0] == "held-out";
    for sub in ["images", "labels", "scenes"].iter().take(if scenes { 3 } else { 2 }) {
        std::fs::create_dir_all(dir.join(sub)).expect("output folder");
    }
    let objects: usize = jobs
        .par_iter()
        .map(|&(seed, slice, split)| {
            let opts = TrailerOptions { width, height, ..slice.options() };
            let scene = TrailerScene::sample(seed, &opts);
            let (rgb, depth, clean) = scene.render(&split.noise());
            let name = seed.to_string();
            rgb.save(dir.join("images").join(format!("{name}.png"))).expect("write image");
            let visible = scene.visible_objects(&clean);
            let (w, h) = (width as f64, height as f64);
            let labels: String = visible
                .iter()
                .map(|o| {
                    let [x1, y1, x2, y2] = o.bbox_px;
                    let class = CLASSES.iter().position(|c| *c == o.class).expect("a trailer class");
                    format!(
                        "{class} {:.6} {:.6} {:.6} {:.6}\n",
                        (x1 + x2) / 2.0 / w,
                        (y1 + y2) / 2.0 / h,
                        (x2 - x1) / w,
                        (y2 - y1) / h
                    )
                })
                .collect();
            std::fs::write(dir.join("labels").join(format!("{name}.txt")), labels).expect("write labels");
            if scenes {
                let out = dir.join("scenes");
                freightsense::io::image::save_depth(&out.join(format!("{name}.depth.png")), &depth).expect("depth");
                std::fs::write(out.join(format!("{name}.rig.json")), pretty(&scene.rig().to_json())).expect("rig");
                let dets = scene.detections(&clean);
                let truth = json!({
                    "seed": seed,
                    "objects": visible.iter().map(|o| json!({
                        "class": o.class, "bbox_px": o.bbox_px, "height_m": o.height_m,
                        "layer": o.layer, "distance_m": o.distance_m,
                    })).collect::<Vec<_>>(),
                });
                std::fs::write(out.join(format!("{name}.truth.json")), pretty(&truth)).expect("truth");
                let det = json!({"detections": dets.iter().map(|d| value_of(&d.detection)).collect::<Vec<_>>()});
                std::fs::write(out.join(format!("{name}.detections.json")), pretty(&det)).expect("detections");
            }
            visible.len()
        })
        .sum();
    println!("{} scenes, {objects} objects, {width}×{height}, into {}", jobs.len(), dir.display());
}
