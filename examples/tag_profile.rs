//! Where `tag-pose`'s time goes on generated 1280×720 scenes, one thread,
//! tag36h11: the contrast floor's estimate, the library's quad search (and
//! its candidate count), the whole first pass (quad search and decoding),
//! the second pass, and refinement with pose; medians per image, at the
//! automatic floor and at the reference library's 5.
//!
//! `cargo run --release --example tag_profile -- [FIRST] [COUNT]`
//! (`CAMERA_PIPELINE=1`: scenes through a colour camera's processing)

use freightsense::tag_pose::second_pass::{CLOSING_RADIUS_PX, close_square};
use freightsense::tag_pose::{
    Detector, DetectorParams, Family, MinContrast, PoseParams, TagSizes, gray_bt601, observe,
};
use freightsense_synth::D455Noise;
use freightsense_synth::tags::{TagScene, TagSceneOptions};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (first, count) = (args.first().copied().unwrap_or(9000), args.get(1).copied().unwrap_or(40));
    let opts = TagSceneOptions { camera_pipeline: std::env::var_os("CAMERA_PIPELINE").is_some(), ..Default::default() };
    let scenes: Vec<TagScene> = (first..first + count).map(|s| TagScene::sample(s, &opts)).collect();
    let grays: Vec<_> = scenes.iter().map(|s| gray_bt601(&s.render(&D455Noise::default()))).collect();
    println!("seeds {first}..{}, camera pipeline {}: medians per image\n", first + count, opts.camera_pipeline);
    println!(
        "| floor | floor, levels | floor estimate | candidates | quad search | first pass | second pass | refine + pose | all |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for floor in [MinContrast::Auto, MinContrast::Grey(MinContrast::REFERENCE)] {
        let params = DetectorParams { families: vec![Family::Tag36h11], min_contrast: floor, ..Default::default() };
        let mut det = Detector::new(&params).expect("valid parameters");
        let sizes = TagSizes { default_m: Some(0.1), ..Default::default() };
        let mut rows: Vec<[f64; 8]> = Vec::new();
        for (scene, gray) in scenes.iter().zip(&grays) {
            let t = Instant::now();
            let level = floor.for_image(gray) as f64;
            let t_floor = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            let n = det.candidates(gray).len() as f64;
            let t_quads = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            let found = det.first_pass(gray);
            let t_first = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            det.second_pass(&close_square(gray, CLOSING_RADIUS_PX), &found);
            let t_second = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            observe(&mut det, gray, &scene.camera, &sizes, &PoseParams::default());
            let t_all = t.elapsed().as_secs_f64() * 1e3;
            let t_pose = (t_all - t_first - t_second).max(0.0);
            rows.push([level, t_floor, n, t_quads, t_first, t_second, t_pose, t_all]);
        }
        let m = |k: usize| median(rows.iter().map(|r| r[k]).collect());
        println!(
            "| {floor} | {:.0} | {:.2} ms | {:.0} | {:.1} ms | {:.1} ms | {:.1} ms | {:.1} ms | {:.1} ms |",
            m(0),
            m(1),
            m(2),
            m(3),
            m(4),
            m(5),
            m(6),
            m(7)
        );
    }
}
