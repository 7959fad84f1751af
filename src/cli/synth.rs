//! `synth`: the deterministic scene generator, for tests, benchmarks and users
//! who want to try a pipeline on scenes with known truth.

use super::emit_or_fail;
use freightsense::Result;
use freightsense::io::json::schema;
use freightsense::synth::D455Noise;
use freightsense::synth::boxes::{BoxScene, BoxSceneOptions};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Generate scenes with ground truth (D455-like noise, deterministic from the seed).
///
/// `boxes`: express boxes on an omni-wheel conveyor platform seen from above.
/// Writes NAME.rgb.png, NAME.depth.png, NAME.ply (camera frame), NAME.rig.json
/// and NAME.truth.json per scene, and prints one JSON line per scene.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The kind of scene.
    #[arg(value_enum)]
    scene: SceneKind,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Seed of the first scene; scene k uses seed + k.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of scenes.
    #[arg(long, default_value_t = 1, value_name = "N")]
    count: u64,
    /// Image width, pixels (D455 colour: 1280 or 848).
    #[arg(long, default_value_t = 1280, value_name = "PX")]
    width: u32,
    /// Image height, pixels (720 or 480).
    #[arg(long, default_value_t = 720, value_name = "PX")]
    height: u32,
    /// Most boxes per scene (at least one).
    #[arg(long, default_value_t = 3, value_name = "N")]
    max_boxes: usize,
    /// Write every N-th depth pixel to the PLY, in u and v.
    #[arg(long, default_value_t = 1, value_name = "N")]
    ply_stride: u32,
    /// Render without sensor noise.
    #[arg(long)]
    no_noise: bool,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SceneKind {
    /// Boxes on an omni-wheel conveyor, camera 0.9–1.4 m above.
    Boxes,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let opts =
        BoxSceneOptions { width: a.width, height: a.height, box_count: (1, a.max_boxes.max(1)), ..Default::default() };
    let noise = if a.no_noise { D455Noise::none() } else { D455Noise::default() };
    for k in 0..a.count {
        let seed = a.seed + k;
        let SceneKind::Boxes = a.scene;
        let scene = BoxScene::sample(seed, &opts);
        let name = format!("boxes_{seed:04}");
        scene.write(&a.out, &name, &noise, a.ply_stride)?;
        emit_or_fail(&json!({
            "schema": schema("synth"),
            "scene": "boxes",
            "seed": seed,
            "name": name,
            "files_prefix": a.out.join(&name),
            "truth": scene.truth_json(),
        }))?;
    }
    Ok(ExitCode::SUCCESS)
}
