//! Corners of the compiled-in reference library on the real photos in
//! `testdata/apriltag/` against `reference_detections.json` (the same library
//! through pupil-apriltags, OpenCV's grey conversion).
//!
//! `cargo run --release --example tag_parity`

use freightsense::tags::detector::REFERENCE_PIXEL_OFFSET;
use freightsense::tags::{Detector, DetectorParams, gray_bt601};
use serde_json::Value;

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/apriltag");
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("reference_detections.json")).unwrap()).unwrap();
    for refine in [true, false] {
        let key = if refine { "tags" } else { "tags_refine_edges_false" };
        let mut det = Detector::new(&DetectorParams { refine_edges: refine, ..Default::default() }).unwrap();
        for (name, v) in r["images"].as_object().unwrap() {
            let Some(refs) = v.get(key).and_then(Value::as_array) else { continue };
            let rgb = freightsense::io::image::load_rgb(&root.join(name)).unwrap();
            let found = det.detect(&gray_bt601(&rgb));
            let mut worst: f64 = 0.0;
            let mut missing = 0;
            let mut matched = vec![false; found.len()];
            for t in refs {
                let c: Vec<[f64; 2]> = serde_json::from_value(t["corners_px"].clone()).unwrap();
                let id = t["id"].as_u64().unwrap() as u32;
                let best = found
                    .iter()
                    .enumerate()
                    .filter(|(_, d)| d.id == id)
                    .map(|(i, d)| {
                        let e = d
                            .corners_px
                            .iter()
                            .zip(&c)
                            .map(|(a, b)| {
                                ((a.x + REFERENCE_PIXEL_OFFSET - b[0]).powi(2)
                                    + (a.y + REFERENCE_PIXEL_OFFSET - b[1]).powi(2))
                                .sqrt()
                            })
                            .fold(0.0, f64::max);
                        (i, e)
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                match best {
                    Some((i, e)) if e < 3.0 => {
                        matched[i] = true;
                        worst = worst.max(e)
                    }
                    _ => missing += 1,
                }
            }
            let extra = matched.iter().filter(|m| !**m).count();
            println!(
                "{key:24} {name:50} ref {:2} found {:2} missing {missing} extra {extra} worst corner {worst:.3} px",
                refs.len(),
                found.len()
            );
        }
    }
}
