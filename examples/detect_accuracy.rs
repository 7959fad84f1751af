//! `detect` with a trained model on generated trailer scenes it was not
//! trained on: mAP@0.5 per class against the exact visible boxes, and
//! `height-layers` fed by the detector beside `height-layers` fed by the
//! true boxes (heights and layers against the truth).
//!
//! `cargo run --release --example detect_accuracy -- MODEL.onnx [held-out|val] [SCENES_PER_SLICE]`
//! (`CONF=0.5` for the recall, precision and heights at another threshold than 0.25)
//!
//! `held-out`: the height split's held-out scenes (seeds 60000 + 1000 · slice,
//! its stronger sensor model), 640×360, which neither the detector's
//! training (seeds 90000–) nor its validation (95000–) saw. `val`: the
//! validation seeds, for comparison with the trainer's own figure.

use freightsense::detect::{Detector, ModelOverrides, NmsParams};
use freightsense::height_layers::{Detection, FrameParams};
use freightsense_synth::eval::percentile;
use freightsense_synth::height_eval::{PlaneFrom, Slice, Split, measure_scene};
use freightsense_synth::trailer::{TrailerOptions, TrailerScene, VisibleObject};
use rayon::prelude::*;
use std::path::Path;

const CLASSES: [&str; 3] = ["basket", "orange", "fullbasket"];

fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f64; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    inter / (area(a) + area(b) - inter)
}

/// Greedy matching, best score first, same class, IoU ≥ 0.5: for each
/// detection whether it found a truth object (and which).
fn matches(dets: &[Detection], truth: &[VisibleObject]) -> Vec<Option<usize>> {
    let mut order: Vec<usize> = (0..dets.len()).collect();
    order.sort_by(|&a, &b| dets[b].score.unwrap_or(0.0).total_cmp(&dets[a].score.unwrap_or(0.0)));
    let mut taken = vec![false; truth.len()];
    let mut out = vec![None; dets.len()];
    for i in order {
        let best = (0..truth.len())
            .filter(|&t| !taken[t] && truth[t].class == dets[i].class)
            .map(|t| (t, iou(&dets[i].bbox_px, &truth[t].bbox_px)))
            .filter(|(_, v)| *v >= 0.5)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((t, _)) = best {
            taken[t] = true;
            out[i] = Some(t);
        }
    }
    out
}

/// Average precision from (score, true positive) pairs and the number of
/// truth objects: the precision envelope sampled at 101 recall points, as
/// Ultralytics and COCO compute it.
fn average_precision(mut scored: Vec<(f64, bool)>, positives: usize) -> f64 {
    if positives == 0 {
        return f64::NAN;
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut fp) = (0.0, 0.0);
    let mut curve = vec![(0.0, 1.0)];
    for (_, hit) in &scored {
        if *hit {
            tp += 1.0
        } else {
            fp += 1.0
        }
        curve.push((tp / positives as f64, tp / (tp + fp)));
    }
    // The envelope: the best precision at this recall or beyond.
    for k in (0..curve.len() - 1).rev() {
        curve[k].1 = curve[k].1.max(curve[k + 1].1);
    }
    (0..=100)
        .map(|i| {
            let r = i as f64 / 100.0;
            curve.iter().find(|(rec, _)| *rec >= r).map_or(0.0, |(_, p)| *p)
        })
        .sum::<f64>()
        / 101.0
}

/// Height errors (m) and layer hits of the truth objects one measured frame
/// found with a box of their class (IoU ≥ 0.5).
fn height_rows(frame: &freightsense::height_layers::FrameResult, truth: &[VisibleObject]) -> Vec<(usize, f64, bool)> {
    let dets: Vec<Detection> = frame.objects.iter().map(|o| o.detection.clone()).collect();
    matches(&dets, truth)
        .into_iter()
        .zip(&frame.objects)
        .filter_map(|(t, o)| {
            let k = t?;
            let h = o.stats?.height_m;
            Some((k, (h - truth[k].height_m).abs(), o.layer == Some(truth[k].layer)))
        })
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model = Path::new(args.first().expect("MODEL.onnx"));
    let split = args.get(1).map_or("held-out", String::as_str);
    let per_slice: u64 = args.get(2).map_or(10, |a| a.parse().expect("a number of scenes"));
    let det = Detector::load(std::fs::read(model).expect("the model"), model, &ModelOverrides::default())
        .unwrap_or_else(|e| panic!("{e}"));
    // The predictor's threshold (Ultralytics' 0.25 unless CONF says otherwise).
    let conf: f32 = std::env::var("CONF").map_or(NmsParams::default().conf, |c| c.parse().expect("CONF is a number"));
    let at_conf = NmsParams { conf, ..NmsParams::default() };
    let low = NmsParams { conf: 0.001, ..NmsParams::default() };
    let jobs: Vec<(u64, Slice, Split)> = match split {
        "held-out" => Slice::ALL
            .iter()
            .flat_map(|&s| (0..per_slice).map(move |i| (Split::HeldOut.first_seed(s) + i, s, Split::HeldOut)))
            .collect(),
        "val" => (0..6 * per_slice).map(|i| (95_000 + i, Slice::ALL[i as usize % 6], Split::Dev)).collect(),
        other => panic!("split `{other}`: held-out or val"),
    };
    struct Row {
        truth: Vec<VisibleObject>,
        found: Vec<Detection>,
        low_found: Vec<Detection>,
        with_true_boxes: Vec<(usize, f64, bool)>,
        with_detector: Vec<(usize, f64, bool)>,
    }
    let rows: Vec<Row> = jobs
        .par_iter()
        .map(|&(seed, slice, split)| {
            let opts = TrailerOptions { width: 640, height: 360, ..slice.options() };
            let scene = TrailerScene::sample(seed, &opts);
            let (rgb, depth, clean) = scene.render(&split.noise());
            let truth = scene.visible_objects(&clean);
            let true_boxes: Vec<Detection> = scene.detections(&clean).into_iter().map(|d| d.detection).collect();
            // Scored at the predictor's threshold; mAP at Ultralytics' validation one (0.001).
            let found = det.detect(&rgb, &at_conf).expect("inference").detections;
            let low_found = det.detect(&rgb, &low).expect("inference").detections;
            let measure = |d: &[Detection]| {
                measure_scene(&scene, &depth, d, PlaneFrom::Auto, &FrameParams::default())
                    .map(|f| height_rows(&f, &truth))
                    .unwrap_or_default()
            };
            Row { with_true_boxes: measure(&true_boxes), with_detector: measure(&found), truth, found, low_found }
        })
        .collect();
    println!("{} scenes of the {split} split, 640×360, model {}\n", rows.len(), model.display());
    println!("| class | truth objects | AP@0.5 (conf 0.001) | recall at conf {conf} | precision at conf {conf} |");
    println!("|---|---|---|---|---|");
    let conf_found: Vec<Vec<Detection>> = rows.iter().map(|r| r.found.clone()).collect();
    let low_found: Vec<Vec<Detection>> = rows.iter().map(|r| r.low_found.clone()).collect();
    let mut aps = Vec::new();
    for class in CLASSES {
        let positives: usize = rows.iter().map(|r| r.truth.iter().filter(|t| t.class == class).count()).sum();
        let scored = |found: &[Vec<Detection>]| -> Vec<(f64, bool)> {
            rows.iter()
                .zip(found)
                .flat_map(|(r, f)| {
                    matches(f, &r.truth)
                        .into_iter()
                        .zip(f.iter())
                        .filter(|(_, d)| d.class == class)
                        .map(|(m, d)| (d.score.unwrap_or(0.0), m.is_some()))
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        let at_low = scored(&low_found);
        let at_conf = scored(&conf_found);
        let ap = average_precision(at_low, positives);
        let tp = at_conf.iter().filter(|(_, h)| *h).count();
        println!(
            "| {class} | {positives} | {ap:.3} | {:.1} % | {:.1} % |",
            100.0 * tp as f64 / positives.max(1) as f64,
            100.0 * tp as f64 / at_conf.len().max(1) as f64
        );
        aps.push(ap);
    }
    println!("| all (mean) | | {:.3} | | |\n", aps.iter().sum::<f64>() / aps.len() as f64);
    println!(
        "`height-layers` (--plane auto) on the same frames, objects found with a box of their class (IoU ≥ 0.5):\n"
    );
    println!("| boxes from | objects measured | height error p95 mm | max mm | layer right |");
    println!("|---|---|---|---|---|");
    // The objects one set of boxes measured, and those both sets measured.
    let plain = |m: &[(usize, f64, bool)]| m.iter().map(|m| (m.1, m.2)).collect::<Vec<_>>();
    let shared = |m: &[(usize, f64, bool)], other: &[(usize, f64, bool)]| {
        m.iter().filter(|a| other.iter().any(|b| b.0 == a.0)).map(|a| (a.1, a.2)).collect::<Vec<_>>()
    };
    let sets: [(&str, Vec<(f64, bool)>); 4] = [
        (
            "the truth (jittered, as the height figures use)",
            rows.iter().flat_map(|r| plain(&r.with_true_boxes)).collect(),
        ),
        ("`detect`", rows.iter().flat_map(|r| plain(&r.with_detector)).collect()),
        (
            "the truth, objects both measured",
            rows.iter().flat_map(|r| shared(&r.with_true_boxes, &r.with_detector)).collect(),
        ),
        (
            "`detect`, objects both measured",
            rows.iter().flat_map(|r| shared(&r.with_detector, &r.with_true_boxes)).collect(),
        ),
    ];
    for (name, all) in &sets {
        let errs: Vec<f64> = all.iter().map(|(e, _)| *e).collect();
        println!(
            "| {name} | {} | {:.1} | {:.1} | {:.1} % |",
            all.len(),
            percentile(&errs, 95.0) * 1000.0,
            errs.iter().cloned().fold(0.0, f64::max) * 1000.0,
            100.0 * all.iter().filter(|(_, l)| *l).count() as f64 / all.len().max(1) as f64
        );
    }
}
