//! `synth`: the deterministic scene generator, for tests, benchmarks and users
//! who want to try a pipeline on scenes with known truth.

use super::emit_output;
use clap::ValueEnum;
use freightsense::Result;
use freightsense::io::json::schema;
use freightsense::io::mcap_write::{ChunkCompression, Dialect, WriterOptions};
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions, RunRecording};
use freightsense_synth::eval::BoxSplit;
use freightsense_synth::sensor::{Effect, SensorModel};
use freightsense_synth::tags::{TagScene, TagSceneOptions};
use freightsense_synth::trailer::{TrailerOptions, TrailerScene};
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;

/// Generate scenes with ground truth (D455-like noise, deterministic from the seed).
///
/// `boxes`: express boxes on an omni-wheel conveyor platform seen from above;
/// writes NAME.rgb.png, NAME.depth.png, NAME.ply (camera frame), NAME.rig.json
/// and NAME.truth.json per scene. `grasp`: one to five cuboids and standing
/// or lying cylinders on a conveyor belt under a camera 0.5–0.9 m up, a
/// third against a neighbour, half printed; the same files. `trailer`: orchard baskets on a transporter's
/// trailer seen by a tilted camera; writes NAME.rgb.png, NAME.depth.png,
/// NAME.rig.json, NAME.detections.json and NAME.truth.json. `trailer-run`: a
/// loading run of trailer frames, as a frame folder (depth PNGs named by
/// timestamp, rig.json, detections.jsonl, truth.jsonl). `tags`: AprilTags
/// (tagStandard41h12 and tag36h11, 6.4–21.6 cm) standing or lying 0.5–1.5 m
/// in front of an AGV's forward colour camera, a quarter of the scenes with a
/// hard case (glare, a cable, blur); writes NAME.rgb.png, NAME.rig.json (with
/// camera_to_robot), NAME.tagmap.json (the tags' world poses) and
/// NAME.truth.json (tag poses, corners, the robot's world pose).
/// `floor-straight`, `floor-spin-arc`, `floor-omni`, and the hard floors
/// `floor-joint`, `floor-spin-offset`, `floor-omni-creep` (saw-cut joints,
/// glossy epoxy mirroring the lamp, binned 404×304 frames, a camera 0.38 m
/// off centre, creep; each floor's particulars drawn from the seed): runs of
/// an AGV's downward odometry camera (808×608 mono, 0.15 m above a
/// low-texture floor, 30 fps) as a frame folder: `<timestamp_ns>.png`, rig.json (camera_to_robot),
/// dark.png, flat.png, truth.tum (the robot's poses, TUM) and truth.json;
/// `--height-error-mm` makes the true height differ from the rig's.
/// `room-run`: an AGV's forward D455 (640×480, 0.24 m up) driving through a
/// textured room with crates, as a frame folder: colour `<timestamp_ns>.png`,
/// `depth/<timestamp_ns>.png` with `depth/depth.txt`, rig.json and truth.tum.
/// `conveyor-run`: boxes passing under one fixed conveyor camera, 10 frames
/// a second, as the RealSense ROS 2 wrapper records them (`recording.mcap`:
/// colour, aligned depth, their CameraInfo, with `--points-stride` the
/// PointCloud2) and as a frame folder (colour `<timestamp_ns>.png`,
/// `depth/<timestamp_ns>.png`, rig.json, truth.jsonl).
/// `obstacles`: boxes, pallets, people, tables, shelves over the robot's band,
/// thin poles and a beam above it around an AGV, on a floor with glossy patches
/// (mirror images below the floor, phantom spots), with speckle and dark
/// surfaces, seen by its low depth cameras (use 848×480): a folder with
/// `<camera>.png` and `<camera>.rig.json` (camera_to_robot) per camera, or with
/// `--max-frames N` a folder per camera of N frames, and truth.json (the truth
/// grid on the default cells, the parts, the effects).
/// `--first-frame` and `--max-frames` cut a run. Prints one JSON line per scene.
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
    /// Image width, pixels, 16 to 8192 (D455 colour: 1280 or 848).
    #[arg(long, default_value_t = 1280, value_name = "PX")]
    width: u32,
    /// Image height, pixels, 16 to 8192 (720 or 480).
    #[arg(long, default_value_t = 720, value_name = "PX")]
    height: u32,
    /// Most boxes per scene (at least one).
    #[arg(long, default_value_t = 3, value_name = "N")]
    max_boxes: usize,
    /// Write every N-th depth pixel to the PLY, in u and v (default 1, or as the decimation
    /// effect draws it).
    #[arg(long, value_name = "N")]
    ply_stride: Option<u32>,
    /// Render without sensor noise.
    #[arg(long, conflicts_with_all = ["effects", "split", "camera_pipeline"])]
    no_noise: bool,
    /// Boxes and grasp: a real camera's effects on top of the noise model, each drawn at random per scene:
    /// `all`, `none` or a comma-separated list of decimation (the PLY holds every 2nd–6th pixel,
    /// instead of --ply-stride), occlusion (the stereo band beside near objects, baseline 50–95 mm),
    /// fattening (depth edges dilated 1–3 px), flying (10–40 % flying pixels and holes at edges),
    /// holes (30–90 % of dark pixels, 1–5 % dropout), correlated (depth noise correlated over
    /// 6–24 px), threshold (no depth past a range between the platform and the floor), lighting
    /// (vignetting, a gradient, soft shadows), blur (0.8–1.2 px), mount (70 % of cameras tilted
    /// 5–15°). The truth file says the PLY's stride.
    #[arg(long, default_value = "none", value_name = "LIST", conflicts_with = "split")]
    effects: String,
    /// Boxes and grasp: the camera effects as an evaluation split draws them for each seed (docs/BENCHMARKS.md):
    /// `dev` (its seeds from 20000; each effect on with probability 0.7), `looked` (from 40000;
    /// every effect) or `held-out` (from 60000; every effect, the PLY every 4th pixel). Obstacles:
    /// the effect ranges of `dev` (the default) or the wider ones of `held-out`, at any seed.
    #[arg(long, value_name = "NAME", value_parser = ["dev", "looked", "held-out"])]
    split: Option<String>,
    /// Obstacles: the robot's depth cameras, 1 (front), 2 (and rear) or 4 (and left, right).
    #[arg(long, default_value_t = 4, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=4))]
    cameras: u8,
    /// Tags: render each scene through a colour camera's processing instead of white noise: noise
    /// on the Bayer mosaic (read noise 1.5–4 levels plus shot noise), bilinear demosaicing, the
    /// ISP's sharpening (0–1) and, in four scenes of five, JPEG at quality 70–95; drawn per seed.
    #[arg(long)]
    camera_pipeline: bool,
    /// Floor runs: the true camera height minus the rig's, millimetres (the
    /// downward odometer's scale error).
    #[arg(long, default_value_t = 0.0, value_name = "MM", allow_negative_numbers = true)]
    height_error_mm: f64,
    /// Floor and room runs: the first frame to write.
    #[arg(long, default_value_t = 0, value_name = "K")]
    first_frame: usize,
    /// Floor and room runs: the most frames to write (default: the whole run); conveyor runs: the
    /// number of frames (default 10).
    #[arg(long, value_name = "N")]
    max_frames: Option<usize>,
    /// Conveyor runs: also record the cloud as PointCloud2, every N-th depth pixel in u and v (0 = no cloud).
    #[arg(long, default_value_t = 0, value_name = "N")]
    points_stride: u32,
    /// Conveyor runs: how the recording's chunks are compressed.
    #[arg(long, value_enum, default_value = "zstd")]
    compression: Compression,
    /// Conveyor runs: the recording's messages: ROS 2 CDR on the RealSense wrapper's topics, or
    /// the Foxglove schemas (`foxglove.RawImage`, `foxglove.CameraCalibration`,
    /// `foxglove.PointCloud`) in JSON on the same topics.
    #[arg(long, value_enum, default_value = "ros2")]
    dialect: RecordingDialect,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum RecordingDialect {
    /// ROS 2 `sensor_msgs` in CDR.
    Ros2,
    /// Foxglove schemas in JSON.
    FoxgloveJson,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Compression {
    /// zstd, the MCAP writers' default.
    Zstd,
    /// LZ4: larger, faster to read.
    Lz4,
    /// Uncompressed chunks.
    None,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SceneKind {
    /// Boxes on an omni-wheel conveyor, camera 0.9–1.4 m above.
    Boxes,
    /// Cuboids and standing and lying cylinders on a conveyor belt, camera 0.5–0.9 m above.
    Grasp,
    /// Baskets on a trailer, camera 0.75–0.95 m above, tilted 30–60° down.
    Trailer,
    /// A loading run of a trailer: one frame per basket put on.
    TrailerRun,
    /// AprilTags seen by an AGV's forward camera 0.24 m above the floor.
    Tags,
    /// A floor-camera run: 1 m/s straight, standstill, 0.5 m/s sideways.
    FloorStraight,
    /// A floor-camera run: 370° on-spot spin at 90°/s, standstill, arc.
    FloorSpinArc,
    /// A floor-camera run: omni drives while turning over near-uniform patches.
    FloorOmni,
    /// A floor-camera run: forward up to 1 m/s over a saw-cut joint and a lane line, then sideways.
    FloorJoint,
    /// A floor-camera run, 404×304 binned, camera 0.38 m off centre: 180° spin at 90°/s, arc over epoxy.
    FloorSpinOffset,
    /// A floor-camera run, 404×304 binned: diagonal drive while turning, 3 cm/s creep, stop,
    /// sideways, 180° spin, over two glossy epoxy patches.
    FloorOmniCreep,
    /// A forward RGB-D camera's drive through a textured room.
    RoomRun,
    /// Boxes passing under one fixed conveyor camera, as an MCAP recording and a frame folder.
    ConveyorRun,
    /// Obstacles around an AGV seen by its low depth cameras (0.15–0.42 m up, tilted 0–20° down).
    Obstacles,
}

pub fn run(a: Args) -> Result<ExitCode> {
    for (name, v) in [("width", a.width), ("height", a.height)] {
        if !(16..=8192).contains(&v) {
            return Err(freightsense::Error::Invalid(format!("--{name} must be 16 to 8192 pixels, got {v}")));
        }
    }
    let noise = if a.no_noise { D455Noise::none() } else { D455Noise::default() };
    let effects = Effect::parse_list(&a.effects)?;
    if a.camera_pipeline && !matches!(a.scene, SceneKind::Tags) {
        return Err(freightsense::Error::Invalid("--camera-pipeline applies to tags scenes only".into()));
    }
    if !effects.is_empty() && !matches!(a.scene, SceneKind::Boxes | SceneKind::Grasp) {
        return Err(freightsense::Error::Invalid("--effects applies to boxes and grasp scenes only".into()));
    }
    if a.split.is_some() && !matches!(a.scene, SceneKind::Boxes | SceneKind::Grasp | SceneKind::Obstacles) {
        return Err(freightsense::Error::Invalid("--split applies to boxes, grasp and obstacles scenes only".into()));
    }
    let topts = TrailerOptions { width: a.width, height: a.height, ..Default::default() };
    for k in 0..a.count {
        let seed = a.seed.wrapping_add(k);
        let (name, truth) = match a.scene {
            SceneKind::Boxes => {
                let model = camera_model(&a, seed, &effects, noise);
                let opts = BoxSceneOptions {
                    width: a.width,
                    height: a.height,
                    box_count: (1, a.max_boxes.max(1)),
                    tilted_fraction: model.tilted_fraction,
                    ..Default::default()
                };
                let scene = BoxScene::sample(seed, &opts);
                let name = format!("boxes_{seed:04}");
                scene.write(&a.out, &name, &model)?;
                (name, scene.truth_json())
            }
            SceneKind::Grasp => {
                let model = camera_model(&a, seed, &effects, noise);
                let opts = BoxSceneOptions {
                    width: a.width,
                    height: a.height,
                    tilted_fraction: model.tilted_fraction,
                    ..Default::default()
                };
                let scene = freightsense_synth::grasp::GraspScene::sample(seed, &opts);
                let name = format!("grasp_{seed:04}");
                scene.write(&a.out, &name, &model)?;
                (name, scene.truth_json())
            }
            SceneKind::Trailer => {
                let name = format!("trailer_{seed:04}");
                let truth = TrailerScene::sample(seed, &topts).write(&a.out, &name, &noise)?;
                (name, truth)
            }
            SceneKind::Tags => {
                let name = format!("tags_{seed:04}");
                let opts = TagSceneOptions {
                    width: a.width,
                    height: a.height,
                    camera_pipeline: a.camera_pipeline,
                    ..Default::default()
                };
                let truth = TagScene::sample(seed, &opts).write(&a.out, &name, &noise)?;
                (name, truth)
            }
            SceneKind::FloorStraight
            | SceneKind::FloorSpinArc
            | SceneKind::FloorOmni
            | SceneKind::FloorJoint
            | SceneKind::FloorSpinOffset
            | SceneKind::FloorOmniCreep => {
                use freightsense_synth::odometry::{FloorRun, FloorRunOptions, RunKind};
                let kind = match a.scene {
                    SceneKind::FloorStraight => RunKind::Straight,
                    SceneKind::FloorSpinArc => RunKind::SpinArc,
                    SceneKind::FloorOmni => RunKind::Omni,
                    SceneKind::FloorJoint => RunKind::Joint,
                    SceneKind::FloorSpinOffset => RunKind::SpinOffset,
                    _ => RunKind::OmniCreep,
                };
                let opts = FloorRunOptions {
                    height_error_m: a.height_error_mm / 1000.0,
                    noiseless: a.no_noise,
                    ..Default::default()
                };
                let name = format!("floor_{}_{seed:04}", kind.name());
                let range = a.first_frame..a.max_frames.map_or(usize::MAX, |n| a.first_frame.saturating_add(n));
                let truth = FloorRun::new(kind, seed, opts).write_range(&a.out.join(&name), range)?;
                (name, truth)
            }
            SceneKind::RoomRun => {
                let mut run = freightsense_synth::room::RoomRun::new(seed);
                run.noise = noise;
                let name = format!("room_run_{seed:04}");
                let range = a.first_frame..a.max_frames.map_or(usize::MAX, |n| a.first_frame.saturating_add(n));
                let truth = run.write(&a.out.join(&name), range)?;
                (name, truth)
            }
            SceneKind::ConveyorRun => {
                let opts = BoxSceneOptions {
                    width: a.width,
                    height: a.height,
                    box_count: (1, a.max_boxes.max(1)),
                    ..Default::default()
                };
                let name = format!("conveyor_run_{seed:04}");
                let frames = BoxScene::conveyor_run(seed, a.max_frames.unwrap_or(10), &opts);
                let points = (a.points_stride > 0).then_some(a.points_stride);
                let compression = match a.compression {
                    Compression::Zstd => ChunkCompression::Zstd,
                    Compression::Lz4 => ChunkCompression::Lz4,
                    Compression::None => ChunkCompression::None,
                };
                let dialect = match a.dialect {
                    RecordingDialect::Ros2 => Dialect::Ros2,
                    RecordingDialect::FoxgloveJson => Dialect::FoxgloveJson,
                };
                let writer = WriterOptions { compression, dialect, ..Default::default() };
                let options = RunRecording { points_stride: points, writer };
                let truth = BoxScene::write_conveyor_run(&a.out.join(&name), &frames, &noise, &options)?;
                (name, truth)
            }
            SceneKind::Obstacles => {
                use freightsense_synth::obstacles::{ObstacleScene, ObstacleSplit};
                let split = match a.split.as_deref() {
                    Some("held-out") => ObstacleSplit::HeldOut,
                    Some("looked") => {
                        return Err(freightsense::Error::Invalid("obstacles have the dev and held-out splits".into()));
                    }
                    _ => ObstacleSplit::Dev,
                };
                let mut scene = ObstacleScene::sample(seed, split, a.cameras as usize, a.width, a.height);
                if a.no_noise {
                    scene.effects.noise = noise;
                }
                let name = format!("obstacles_{seed:04}");
                let params = freightsense::occupancy_grid::GridParams::default();
                let mut truth = scene.write(&a.out.join(&name), a.max_frames.unwrap_or(1), &params)?;
                if let Some(t) = truth.as_object_mut() {
                    // The grid itself is in the folder's truth.json; the line says what is in it.
                    t.remove("labels");
                    t.remove("hanging");
                }
                (name, truth)
            }
            SceneKind::TrailerRun => {
                let name = format!("trailer_run_{seed:04}");
                let truth = write_run(&a.out.join(&name), seed, &topts, &noise)?;
                (name, truth)
            }
        };
        emit_output(&SynthOutput {
            schema: schema("synth"),
            scene: a.scene.to_possible_value().map(|v| v.get_name().to_string()),
            seed,
            name: &name,
            files_prefix: a.out.join(&name),
            truth,
        })?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The camera effects of a boxes or grasp scene of `seed`: a split's, or
/// the `effects` drawn for it, with the noise and PLY stride asked for.
fn camera_model(a: &Args, seed: u64, effects: &[Effect], noise: D455Noise) -> SensorModel {
    let mut model = match a.split.as_deref().and_then(BoxSplit::parse) {
        Some(split) => split.model(seed),
        None => SensorModel::sample(seed, effects),
    };
    if a.no_noise {
        model.noise = noise;
    }
    if let Some(stride) = a.ply_stride {
        model.decimation = stride.max(1);
    }
    model
}

/// The `freightsense.synth.v1` line of one scene: where its files are, and its truth.
#[derive(Serialize)]
struct SynthOutput<'a> {
    schema: String,
    scene: Option<String>,
    seed: u64,
    name: &'a str,
    files_prefix: std::path::PathBuf,
    truth: serde_json::Value,
}

/// One line of a loading run's `detections.jsonl`.
#[derive(Serialize)]
struct FrameDetections<'a> {
    frame: &'a str,
    detections: Vec<&'a freightsense::height_layers::Detection>,
}

/// What a loading run's line says of the run: its length and its last frame's truth.
#[derive(Serialize)]
struct RunTruth {
    frames: usize,
    #[serde(rename = "final")]
    last: Option<serde_json::Value>,
}

/// A loading run as a frame folder: `NNN.png` depth frames (timestamps one
/// second apart), `rig.json`, `detections.jsonl` and `truth.jsonl` keyed by frame.
fn write_run(dir: &std::path::Path, seed: u64, opts: &TrailerOptions, noise: &D455Noise) -> Result<serde_json::Value> {
    use freightsense::Error;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let (mut dets, mut truths) = (String::new(), String::new());
    let frames = TrailerScene::loading_sequence(seed, opts);
    for (k, scene) in frames.iter().enumerate() {
        let name = format!("{}", (k as u64 + 1) * 1_000_000_000);
        let (_, depth, clean) = scene.render(noise);
        freightsense::io::image::save_depth(&dir.join(format!("{name}.png")), &depth)?;
        let d = scene.detections(&clean);
        let line = FrameDetections { frame: &name, detections: d.iter().map(|t| &t.detection).collect() };
        dets += &(freightsense::io::json::value_of(&line).to_string() + "\n");
        let mut t = scene.truth_json(&d);
        t["frame"] = serde_json::Value::from(name.as_str());
        truths += &(t.to_string() + "\n");
        if k == 0 {
            let p = dir.join("rig.json");
            std::fs::write(&p, freightsense::io::json::pretty(&scene.rig().to_json())).map_err(|e| Error::io(&p, e))?;
        }
    }
    for (file, text) in [("detections.jsonl", dets), ("truth.jsonl", truths)] {
        let p = dir.join(file);
        std::fs::write(&p, text).map_err(|e| Error::io(&p, e))?;
    }
    Ok(freightsense::io::json::value_of(&RunTruth {
        frames: frames.len(),
        last: frames.last().map(|f| f.truth_json(&[])),
    }))
}
