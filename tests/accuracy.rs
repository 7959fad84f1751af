//! The figures for `cloud-obb`, over 60 generated scenes (fixed seeds,
//! D455 noise model, 1280×720, cameras straight down and tilted 5–15°, near-
//! square boxes included): the whole path from a noisy depth image.

use freightsense::cloud::boxfit::BoxParams;
use freightsense::synth::D455Noise;
use freightsense::synth::boxes::BoxSceneOptions;
use freightsense::synth::eval::{evaluate_cloud_obb, percentile};

#[test]
fn cloud_obb_meets_the_accuracy_figures_on_generated_scenes() {
    let s = evaluate_cloud_obb(0..60, &BoxSceneOptions::default(), &D455Noise::default(), &BoxParams::default());
    println!("{}", s.markdown());
    assert_eq!(s.missed, 0, "every box is found");
    assert_eq!(s.spurious, 0, "nothing else is reported as a box");
    assert!(s.errors.len() >= 100, "{} boxes", s.errors.len());
    assert_eq!(s.false_squares(), 0, "no clearly oblong box is called square");
    let yaw = s.yaw_non_square();
    assert!(yaw.len() >= 80);
    assert!(percentile(&yaw, 95.0) <= 0.5, "yaw p95 {}", percentile(&yaw, 95.0));
    assert!(yaw.iter().cloned().fold(0.0, f64::max) <= 1.5, "yaw max");
    let near = s.yaw_near_square();
    assert!(
        !near.is_empty() && near.iter().cloned().fold(0.0, f64::max) <= 1.5,
        "near-square yaw modulo 90°: {near:?}"
    );
    assert!(percentile(&s.center(), 95.0) <= 0.0025, "centre p95 {}", percentile(&s.center(), 95.0));
    assert!(percentile(&s.size(), 95.0) <= 0.005, "size p95 {}", percentile(&s.size(), 95.0));
}
