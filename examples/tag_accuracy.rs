//! Recall, false positives and pose accuracy of `tag-pose` on generated
//! scenes (a D455 colour camera 0.24 m above the floor, mild distortion),
//! split by placement and by hard case.
//!
//! `cargo run --release --example tag_accuracy -- [FIRST] [COUNT]`
//! (`NO_REFINE=1`: the detector's own corners; `NO_SECOND_PASS=1`: the
//! reference library's detections alone; `CAMERA_PIPELINE=1`: scenes
//! rendered through a colour camera's processing, `synth tags --camera-pipeline`;
//! `MIN_CONTRAST=5`: the reference library's contrast floor)

use freightsense::tag_pose::{DetectorParams, MinContrast, PoseParams};
use freightsense_synth::D455Noise;
use freightsense_synth::tag_eval::evaluate_tags;
use freightsense_synth::tags::{Placement, TagSceneOptions};

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("a number")).collect();
    let (first, count) = (args.first().copied().unwrap_or(9000), args.get(1).copied().unwrap_or(200));
    let opts = TagSceneOptions { camera_pipeline: std::env::var_os("CAMERA_PIPELINE").is_some(), ..Default::default() };
    let second_pass = std::env::var_os("NO_SECOND_PASS").is_none();
    let min_contrast =
        std::env::var("MIN_CONTRAST").map_or(MinContrast::Auto, |v| v.parse().expect("auto or a grey level"));
    let params = DetectorParams { families: opts.families.clone(), second_pass, min_contrast, ..Default::default() };
    let refine = std::env::var_os("NO_REFINE").is_none();
    let pose = PoseParams { refine_corners: refine, ..Default::default() };
    let e = evaluate_tags(first, count, &opts, &D455Noise::default(), &params, &pose);
    println!("seeds {first}..{}: {} tags, {} false positives\n", first + count, e.rows.len(), e.false_positives);
    println!("| set | tags | recall | corner p95 | position p95 (of distance) | rotation p95 | poses > 10° off |");
    println!("|---|---|---|---|---|---|---|");
    let normal = e.only(|r| r.hard.is_none());
    println!("{}", normal.markdown_row("all, no hard case"));
    for p in [Placement::Frontal, Placement::Turned, Placement::Floor] {
        println!("{}", normal.only(|r| r.placement == p).markdown_row(p.name()));
    }
    for h in ["glare", "cable", "blur"] {
        println!("{}", e.only(|r| r.hard.map(|x| x.name()) == Some(h)).markdown_row(&format!("hard: {h}")));
    }
    let standing = normal.only(|r| r.placement != Placement::Floor);
    println!("{}", standing.markdown_row("standing (frontal + turned)"));
    println!("{}", normal.only(|r| r.found && !r.ambiguous).markdown_row("poses not flagged ambiguous"));
    println!("{}", normal.only(|r| r.ambiguous).markdown_row("poses flagged ambiguous"));
    let amb: Vec<f64> = normal.rows.iter().filter(|r| r.found).map(|r| r.ambiguity_ratio).collect();
    let flagged = normal.rows.iter().filter(|r| r.ambiguous).count();
    println!(
        "\nambiguity ratio p50 {:.3}, p95 {:.3}; flagged {flagged} of {}",
        freightsense_synth::eval::percentile(&amb, 50.0),
        freightsense_synth::eval::percentile(&amb, 95.0),
        amb.len()
    );
}
