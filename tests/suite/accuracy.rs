//! The figures for `cloud-obb`, over 60 generated scenes (fixed seeds,
//! D455 noise model, 1280×720, cameras straight down and tilted 5–15°, near-
//! square boxes included): the whole path from a noisy depth image.

use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::BoxSceneOptions;
use freightsense_synth::eval::{evaluate_cloud_obb, percentile};

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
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

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The figures for `hough-angle` and `fuse`: 50 generated scenes with
/// the platform's distractors (wheel rows and slots, module seams) and the
/// boxes' tape, labels and print, 35 % of the cameras tilted 5–15°.
#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn fuse_meets_the_accuracy_figures_on_generated_scenes() {
    use freightsense::fuse::{FuseParams, Source};
    use freightsense::hough_angle::ImageParams;
    use freightsense_synth::eval::evaluate_fuse;
    let s = evaluate_fuse(
        3000..3050,
        &BoxSceneOptions::default(),
        &D455Noise::default(),
        &BoxParams::default(),
        &ImageParams::default(),
        &FuseParams::default(),
    );
    println!("{}", s.markdown());
    assert_eq!(s.missed, 0, "no failure");
    assert!(s.boxes >= 80, "{} boxes", s.boxes);
    let fused = sorted(s.rows.iter().map(|r| r.3).collect());
    assert!(percentile(&fused, 95.0) <= 0.3, "fused yaw p95 {}", percentile(&fused, 95.0));
    assert!(fused[fused.len() - 1] <= 1.0, "fused yaw max {}", fused[fused.len() - 1]);
    let centre = sorted(s.center_m.clone());
    assert!(percentile(&centre, 95.0) <= 0.0025, "centre p95 {}", percentile(&centre, 95.0));
    // The image path sees (almost) every box and the cloud confirms it.
    let fused_count = s.rows.iter().filter(|r| r.4 == Source::Fused).count();
    assert!(fused_count * 10 >= s.rows.len() * 9, "{fused_count} of {} fused", s.rows.len());
}

/// `hough-angle` alone (its platform yaw from the matched sides), cameras
/// straight down: p95 ≤ 0.5°.
#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn hough_angle_alone_straight_down() {
    use freightsense::fuse::FuseParams;
    use freightsense::hough_angle::ImageParams;
    use freightsense_synth::eval::evaluate_fuse;
    let opts = BoxSceneOptions { tilted_fraction: 0.0, ..BoxSceneOptions::default() };
    let s = evaluate_fuse(
        4000..4030,
        &opts,
        &D455Noise::default(),
        &BoxParams::default(),
        &ImageParams::default(),
        &FuseParams::default(),
    );
    println!("{}", s.markdown());
    let image: Vec<f64> = s.rows.iter().filter_map(|r| r.2).collect();
    assert!(image.len() * 10 >= s.rows.len() * 9, "the image path measured {} of {} boxes", image.len(), s.rows.len());
    let image = sorted(image);
    assert!(percentile(&image, 95.0) <= 0.5, "hough-angle yaw p95 {}", percentile(&image, 95.0));
}

/// The paper's experiment: one box turned through ~90° in ten ~10° steps;
/// every step's measured change within 0.3° of the true change, the total
/// within 0.5° (the paper: up to 0.7° per step, 1.24° in total).
#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn a_box_turned_in_ten_steps() {
    use freightsense::fuse::FuseParams;
    use freightsense::geometry::wrap_deg;
    use freightsense::hough_angle::ImageParams;
    use freightsense_synth::eval::turning_box;
    for seed in [11, 12] {
        let frames = turning_box(
            seed,
            &BoxSceneOptions::default(),
            &D455Noise::default(),
            &BoxParams::default(),
            &ImageParams::default(),
            &FuseParams::default(),
        );
        assert_eq!(frames.len(), 11);
        let measured: Vec<f64> = frames.iter().map(|f| f.1.expect("the box is found in every frame")).collect();
        for k in 1..frames.len() {
            let truth = frames[k].0 - frames[k - 1].0;
            let got = wrap_deg(measured[k] - measured[k - 1], -90.0, 180.0);
            assert!((got - truth).abs() <= 0.3, "seed {seed} step {k}: turned {truth:.3}°, measured {got:.3}°");
        }
        let worst = (1..frames.len())
            .map(|k| (wrap_deg(measured[k] - measured[k - 1], -90.0, 180.0) - (frames[k].0 - frames[k - 1].0)).abs())
            .fold(0.0, f64::max);
        let truth = frames[10].0 - frames[0].0;
        let got: f64 = (1..frames.len()).map(|k| wrap_deg(measured[k] - measured[k - 1], -90.0, 180.0)).sum();
        println!("seed {seed}: turned {truth:.3}° in 10 steps, measured {got:.3}°; worst step error {worst:.3}°");
        assert!((got - truth).abs() <= 0.5, "seed {seed}: total {truth:.3}°, measured {got:.3}°");
    }
}

/// The figures for `height-layers` over 40 generated trailer scenes
/// (seeds not used while the method was tuned): 45°, 30° and 60° mountings,
/// sloped platforms, one and two layers, loose oranges, jittered and loose
/// detection boxes; the paper's model beside it.
#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn height_layers_meets_the_accuracy_figures_on_generated_scenes() {
    use freightsense::height_layers::FrameParams;
    use freightsense_synth::height_eval::{BINS_M, PlaneFrom, evaluate_height, evaluate_sequence};
    use freightsense_synth::trailer::TrailerOptions;
    let ours = FrameParams::default();
    let paper = FrameParams::paper();
    let opts = TrailerOptions::default();
    let evals = evaluate_height(
        8000,
        40,
        &opts,
        &D455Noise::default(),
        &[(PlaneFrom::Fit, ours), (PlaneFrom::Rig, paper), (PlaneFrom::Auto, ours)],
    );
    let (e, p) = (&evals[0], &evals[1]);
    // The default (--plane auto) as well as --plane fit, to docs/BENCHMARKS.md's 5.2 mm.
    for e in [&evals[0], &evals[2]] {
        let all = e.errors(0.0, 10.0, None);
        assert!(percentile(&all, 95.0) <= 0.0052, "p95 {}", percentile(&all, 95.0));
        assert_eq!((e.layer_errors(), e.volume_errors()), (0, 0));
    }
    println!("ours:\n{}\npaper:\n{}", e.markdown(), p.markdown());
    assert!(e.rows.len() >= 200, "{} detections", e.rows.len());
    for (lo, hi) in BINS_M {
        let errs = e.errors(lo, hi, None);
        assert!(errs.len() >= 10, "{lo}–{hi} m: {} detections", errs.len());
        assert!(percentile(&errs, 95.0) <= 0.010, "{lo}–{hi} m: p95 {}", percentile(&errs, 95.0));
    }
    assert_eq!(e.layer_errors(), 0, "every detection on its layer");
    assert_eq!(e.volume_errors(), 0, "load volume exact on every frame");
    let paper_all = p.errors(0.0, 10.0, None);
    assert!(percentile(&paper_all, 95.0) > 0.1, "the paper's ROI mean sits far below the tops");
    // A loading run: carried counts are right on every frame, each frame
    // alone is not (a basket hidden behind a stack).
    let carried = evaluate_sequence(6000, &opts, &ours, true);
    let alone = evaluate_sequence(6000, &opts, &ours, false);
    let wrong = |rows: &[freightsense_synth::height_eval::FrameRow]| {
        rows.iter().filter(|r| (r.volume_m3 - r.truth_m3).abs() > 1e-9 || !r.baskets_ok).count()
    };
    assert!(carried.len() >= 10);
    assert_eq!(wrong(&carried), 0);
    assert!(wrong(&alone) >= 1);
}

/// `height-layers` on every loading-scene slice of the development split
/// (a platform 2–3° off the rig, one target at 0.2–1.8 m with oranges
/// beside it, full crates, a 60° camera, open empty crates, and all mixed)
/// under a stereo camera's fattening and correlated noise, beside the
/// paper's model with a p90 statistic. The held-out split is reported in
/// docs/BENCHMARKS.md, not asserted here.
#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn height_layers_holds_on_every_loading_slice() {
    use freightsense::height_layers::{FrameParams, Statistic};
    use freightsense_synth::height_eval::{HeightEval, PlaneFrom, Slice, Split, evaluate_height};
    let ours = FrameParams::default();
    let p90 = FrameParams { statistic: Statistic::P90, ..FrameParams::paper() };
    let (mut all, mut peer) = (HeightEval::default(), HeightEval::default());
    for slice in Slice::ALL {
        let n = if slice == Slice::Near { 16 } else { 8 };
        let split = Split::Dev;
        let evals = evaluate_height(
            split.first_seed(slice),
            n,
            &slice.options(),
            &split.noise(),
            &[(PlaneFrom::Auto, ours), (PlaneFrom::Rig, p90)],
        );
        let e = &evals[0];
        let errs = e.errors(0.0, 10.0, None);
        let p95 = percentile(&errs, 95.0);
        println!("{}: {} detections, p95 {:.1} mm", slice.name(), errs.len(), p95 * 1000.0);
        assert!(errs.len() >= 30, "{}: {} detections", slice.name(), errs.len());
        assert!(p95 <= 0.008, "{}: p95 {:.1} mm", slice.name(), p95 * 1000.0);
        assert_eq!(e.layer_errors(), 0, "{}: every detection on its layer", slice.name());
        assert_eq!(e.volume_errors(), 0, "{}: load volume exact on every frame", slice.name());
        all.rows.extend(e.rows.iter().cloned());
        peer.rows.extend(evals[1].rows.iter().cloned());
    }
    // An error the height's own σ does not cover is rare, and never large.
    assert!(all.within_two_sigma() >= 0.95, "within 2σ: {}", all.within_two_sigma());
    for r in &all.rows {
        let (e, s) = (r.error_m.unwrap().abs(), r.sigma_m.unwrap());
        assert!(e <= 0.015 || e <= 3.0 * s, "seed {}: error {:.1} mm with σ {:.1} mm", r.seed, e * 1000.0, s * 1000.0);
    }
    let (ours_p95, peer_p95) =
        (percentile(&all.errors(0.0, 10.0, None), 95.0), percentile(&peer.errors(0.0, 10.0, None), 95.0));
    assert!(ours_p95 * 3.0 < peer_p95, "ours {ours_p95}, the paper's p90 {peer_p95}");
}

/// Issue 20: box poses through a real camera's effects (decimated clouds,
/// occlusion bands, fattening, flying pixels, holes, correlated noise, the
/// threshold filter, lighting, blur, tilted mounts), on the development
/// split's first 20 scenes; the held-out figures are in docs/BENCHMARKS.md.
#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn box_poses_hold_through_real_camera_effects() {
    use freightsense_synth::eval::{BoxSplit, evaluate_split};
    let e = evaluate_split(BoxSplit::Dev, 20, &BoxSceneOptions::default());
    println!("{}\n{}", e.cloud.markdown(), e.fuse.markdown());
    assert_eq!(e.cloud.false_squares(), 0, "no oblong box called square");
    assert_eq!((e.cloud.missed, e.cloud.spurious, e.fuse.missed), (0, 0, 0), "every box found once");
    assert!(e.cloud.errors.len() >= 35, "{} boxes", e.cloud.errors.len());
    let fused = sorted(e.fuse.rows.iter().map(|r| r.3).collect());
    assert!(percentile(&fused, 95.0) <= 0.3, "fused yaw p95 {}", percentile(&fused, 95.0));
    assert!(fused[fused.len() - 1] <= 1.0, "fused yaw max {}: a flip is never fused", fused[fused.len() - 1]);
    let oblong = e.cloud.yaw_non_square();
    assert!(percentile(&oblong, 95.0) <= 1.0, "cloud-obb yaw p95 {}", percentile(&oblong, 95.0));
    let worst = e.cloud.errors.iter().map(|b| b.yaw_deg).fold(0.0, f64::max);
    assert!(worst <= 2.5, "cloud-obb yaw max {worst}: no flip, no cut top");
    assert!(percentile(&e.cloud.center(), 95.0) <= 0.004, "centre p95 {}", percentile(&e.cloud.center(), 95.0));
}
