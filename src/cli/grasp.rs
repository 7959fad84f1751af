//! `grasp`: each object's shape, measures, gripper and grasp from a depth
//! frame or a point cloud of a camera over the conveyor.

use super::emit_or_fail;
use freightsense::cloud_obb::boxfit::{FilterStats, Rejected};
use freightsense::cloud_obb::filter::{platform_crop, transform_crop};
use freightsense::grasp::gripper::GripperTable;
use freightsense::grasp::{Grasp, GraspObject, GraspParams, GraspResult, find_grasps};
use freightsense::io::frames::{FrameFile, list_depth_frames};
use freightsense::io::json::schema;
use freightsense::io::ply;
use freightsense::io::rig::{Rig, isometry_to_rows};
use freightsense::{Error, Result};
use nalgebra::Isometry3;
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Where and with which gripper to pick each object on a conveyor.
///
/// Every object above the conveying surface is a cuboid or a cylinder
/// (standing or lying), decided from its geometry: a lying cylinder's top
/// bends across its axis and its cross-section's circle rests on the
/// surface; a flat top fills its minimum-area rectangle (a cuboid) or π/4 of
/// it with a round rim (a standing cylinder). Each gets its centre, size and
/// yaw, the first gripper of the table that takes its shape and opens wide
/// enough, and the grasp: approach point above the top, closing point and
/// direction, opening with the clearance. Objects whose shape is uncertain
/// get no grasp (`reachable: false` with the reason). Needs the rig's
/// camera_to_platform; with a camera_to_base in the rig every grasp is also
/// given in the robot's base frame (`grasp_base`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point cloud, PLY (ASCII or binary), x y z in metres in the camera frame; `-` reads stdin (needs --rig).
    #[arg(long, value_name = "F", conflicts_with_all = ["depth", "frames"], required_unless_present_any = ["depth", "frames"])]
    ply: Option<PathBuf>,
    /// Depth image, 16-bit PNG registered to the rig's camera (needs --rig).
    #[arg(long, value_name = "F", conflicts_with = "frames")]
    depth: Option<PathBuf>,
    /// A folder of depth frames (16-bit PNGs named by their timestamps in ns or listed in frames.txt,
    /// or in a depth/ subfolder with depth.txt): one JSON line per frame with `frame` and
    /// `timestamp_ns`, frames in parallel; the rig defaults to DIR/rig.json.
    #[arg(long, value_name = "DIR")]
    frames: Option<PathBuf>,
    /// Camera rig (rig.json) with camera_to_platform, and camera_to_base for grasps in the robot's base frame.
    #[arg(long, value_name = "F", required_unless_present = "frames")]
    rig: Option<PathBuf>,
    /// Gripper table (JSON, docs/CONVENTIONS.md `grasp`); default: a three-finger gripper opening
    /// 0.02–0.155 m for cylinders, a parallel one opening 0–0.085 m for cuboids.
    #[arg(long, value_name = "F")]
    grippers: Option<PathBuf>,
    /// Free space each finger keeps from the object as it closes in, metres.
    #[arg(long, default_value_t = GraspParams::default().clearance_m, value_name = "M")]
    clearance_m: f64,
    /// Height of the approach point above the object's top, metres.
    #[arg(long, default_value_t = GraspParams::default().approach_m, value_name = "M")]
    approach_m: f64,
    /// How far below the top the fingers close, metres (at half the height on a lower object;
    /// a lying cylinder at its axis).
    #[arg(long, default_value_t = GraspParams::default().hold_m, value_name = "M")]
    hold_m: f64,
    /// Objects whose shape confidence (0–1, 0.5 on a threshold of the evidence) is below this get no grasp.
    #[arg(long, default_value_t = GraspParams::default().min_confidence, value_name = "C")]
    min_confidence: f64,
    /// Use every N-th depth pixel in u and v (1 = all).
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    stride: u32,
    /// Lowest height above the surface that is kept, metres.
    #[arg(long, default_value_t = GraspParams::default().boxes.crop.min_z_m, value_name = "M")]
    min_height_m: f32,
    /// Highest height above the surface that is kept, metres.
    #[arg(long, default_value_t = GraspParams::default().boxes.crop.max_z_m, value_name = "M")]
    max_height_m: f32,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

/// What every frame of a run shares.
struct Setup {
    params: GraspParams,
    table: GripperTable,
}

fn setup(a: &Args) -> Result<Setup> {
    for (name, v) in [("clearance-m", a.clearance_m), ("approach-m", a.approach_m), ("hold-m", a.hold_m)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::Invalid(format!("--{name} must be zero or positive, got {v}")));
        }
    }
    if !(0.0..=1.0).contains(&a.min_confidence) {
        return Err(Error::Invalid(format!("--min-confidence must be within 0 to 1, got {}", a.min_confidence)));
    }
    if a.max_height_m.is_nan() || a.min_height_m.is_nan() || a.max_height_m <= a.min_height_m {
        return Err(Error::Invalid(format!(
            "--max-height-m ({}) must be above --min-height-m ({})",
            a.max_height_m, a.min_height_m
        )));
    }
    let table = match &a.grippers {
        None => GripperTable::default(),
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            GripperTable::from_json(&text).map_err(|m| Error::format(path, format!("not a gripper table: {m}")))?
        }
    };
    let mut params = GraspParams {
        clearance_m: a.clearance_m,
        approach_m: a.approach_m,
        hold_m: a.hold_m,
        min_confidence: a.min_confidence,
        ..GraspParams::default()
    };
    params.boxes.crop.min_z_m = a.min_height_m;
    params.boxes.crop.max_z_m = a.max_height_m;
    Ok(Setup { params, table })
}

/// The rig's mounting over the platform, which every grasp is given in.
fn platform_of(rig: &Rig, path: &Path) -> Result<Isometry3<f64>> {
    rig.camera_to_platform.ok_or_else(|| {
        Error::format(
            path,
            "has no camera_to_platform: grasps are given on the platform, give the camera's mounting over it",
        )
    })
}

pub fn run(a: Args) -> Result<ExitCode> {
    let s = setup(&a)?;
    if let Some(dir) = &a.frames {
        return run_frames(&a, &s, dir);
    }
    let rig_path = a.rig.as_deref().ok_or_else(|| super::usage("--rig"))?;
    let rig = Rig::load(rig_path)?;
    let t = platform_of(&rig, rig_path)?;
    let (result, input) = match (&a.ply, &a.depth) {
        (Some(path), _) => {
            let keep = platform_crop(&t, s.params.boxes.crop);
            let f = if path.as_os_str() == "-" {
                let stdin = Path::new("<stdin>");
                ply::parse_ply_filtered(&mut std::io::stdin().lock(), &keep).map_err(|m| Error::format(stdin, m))?
            } else {
                ply::read_ply_filtered(path, &keep)?
            };
            let n = f.input_count - f.nonfinite_count;
            (find_grasps(f.points, n, &t, &s.params, &s.table)?, Input::Ply { ply: path, rig: rig_path })
        }
        (None, Some(path)) => {
            let depth = freightsense::io::image::load_depth(path, rig.depth_scale)?;
            let r = depth_grasps(&s, &rig, &t, &rig.camera.normalized_grid(), &depth, a.stride, path)?;
            (r, Input::Depth { depth: path, rig: rig_path })
        }
        (None, None) => return Err(super::usage("--ply, --depth or --frames")),
    };
    emit_or_fail(&output_json(&result, input, &t, rig.camera_to_base.as_ref()))?;
    Ok(ExitCode::SUCCESS)
}

/// The grasps of one depth frame of the rig's camera, `rays` its normalised
/// ray per pixel (made once per batch).
fn depth_grasps(
    s: &Setup,
    rig: &Rig,
    t: &Isometry3<f64>,
    rays: &[[f32; 2]],
    depth: &freightsense::depth::DepthImage,
    stride: u32,
    source: &Path,
) -> Result<GraspResult> {
    rig.check_size(depth.width, depth.height, source)?;
    let cloud = depth.to_cloud(rays, stride)?;
    let (points, _) = transform_crop(&cloud.points, None, t, &s.params.boxes.crop);
    find_grasps(points, cloud.points.len(), t, &s.params, &s.table)
}

/// Every depth frame of a folder, one JSON line each in time order, frames in parallel.
fn run_frames(a: &Args, s: &Setup, dir: &Path) -> Result<ExitCode> {
    let (frames, range) = a.batch_args.window()?.select(list_depth_frames(dir)?);
    let rig_path = a.rig.clone().unwrap_or_else(|| dir.join("rig.json"));
    let rig = Rig::load(&rig_path)?;
    let t = platform_of(&rig, &rig_path)?;
    let rays = rig.camera.normalized_grid();
    let mut batch = a.batch_args.batch("grasp", Some(frames.len() as u64), dir, range)?;
    let measure = |f: &FrameFile| -> Result<Value> {
        let depth = freightsense::io::image::load_depth(&f.path, rig.depth_scale)?;
        let r = depth_grasps(s, &rig, &t, &rays, &depth, a.stride, &f.path)?;
        Ok(output_json(&r, Input::Depth { depth: &f.path, rig: &rig_path }, &t, rig.camera_to_base.as_ref()))
    };
    batch.frames(frames, "depth", measure)?;
    batch.finish()
}

/// What a `grasp` result was measured from, as given.
#[derive(Serialize)]
#[serde(untagged)]
enum Input<'a> {
    /// A PLY file (or `-`).
    Ply { ply: &'a Path, rig: &'a Path },
    /// A depth image.
    Depth { depth: &'a Path, rig: &'a Path },
}

/// One object, with its grasp in the robot's base frame when the rig has one.
#[derive(Serialize)]
struct ObjectOutput<'a> {
    #[serde(flatten)]
    object: &'a GraspObject,
    grasp_base: Option<Grasp>,
}

/// The `freightsense.grasp.v1` object.
#[derive(Serialize)]
struct GraspOutput<'a> {
    schema: String,
    input: Input<'a>,
    pose_frame: &'static str,
    camera_to_platform: [[f64; 4]; 4],
    camera_to_base: Option<[[f64; 4]; 4]>,
    objects: Vec<ObjectOutput<'a>>,
    rejected: &'a [Rejected],
    filter: &'a FilterStats,
}

/// The result object of one frame.
fn output_json(r: &GraspResult, input: Input, t: &Isometry3<f64>, camera_to_base: Option<&Isometry3<f64>>) -> Value {
    let platform_to_base = camera_to_base.map(|b| b * t.inverse());
    let objects = r
        .objects
        .iter()
        .map(|o| ObjectOutput {
            object: o,
            grasp_base: o.grasp.as_ref().zip(platform_to_base.as_ref()).map(|(g, b)| g.transformed(b)),
        })
        .collect();
    let out = GraspOutput {
        schema: schema("grasp"),
        input,
        pose_frame: "platform",
        camera_to_platform: isometry_to_rows(t),
        camera_to_base: camera_to_base.map(isometry_to_rows),
        objects,
        rejected: &r.rejected,
        filter: &r.stats,
    };
    freightsense::io::json::value_of(&out)
}
