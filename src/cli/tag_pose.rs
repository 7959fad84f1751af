//! `tag-pose`: AprilTags in a colour frame, each one's 6-DoF pose, the
//! robot's pose from a tag map, and the docking point of tagged carts.

use super::emit_or_fail;
use freightsense::io::frames::list_frames;
use freightsense::io::json::{read_text, schema};
use freightsense::io::rig::Rig;
use freightsense::tag_pose::map::{Combine, TagFix, carts_from_json, combine, dock, robot_from_tag, sizes_from_json};
use freightsense::tag_pose::{
    Ambiguity, Detector, DetectorParams, Family, MinContrast, Observation, PoseParams, TagKey, TagMap, TagSizes,
};
use freightsense::{Error, Result};
use nalgebra::{Isometry3, UnitQuaternion};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// AprilTags in a colour frame and their 6-DoF poses in the camera frame.
///
/// Detection is the AprilRobotics reference C library (3.2, compiled in);
/// each pose comes from the four corners by IPPE, refined by
/// Levenberg–Marquardt on the reprojection error through the rig's lens
/// model (distortion included). Both planar solutions are weighed: a pose is
/// flagged `ambiguous` when the mirror solution explains the corners nearly as
/// well. The tag frame: origin at the tag centre, x right and y down as the
/// tag is read, z into the tag. With --tag-map and the rig's camera_to_robot,
/// the robot's pose in the world; with --carts, each cart's docking point in
/// the robot frame.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Colour image (PNG or JPEG; grey from RGB by BT.601).
    #[arg(long, value_name = "F", required_unless_present_any = ["frames", "mcap"], conflicts_with_all = ["frames", "mcap"])]
    rgb: Option<PathBuf>,
    /// A frame folder (colour images named by their timestamps in ns, or listed in frames.txt): one JSON
    /// line per frame with `frame` and `timestamp_ns`, frames in parallel; a bad frame is an error record.
    #[arg(long, value_name = "DIR", conflicts_with = "mcap")]
    frames: Option<PathBuf>,
    /// An MCAP recording: every colour frame (Image rgb8/bgr8/rgba8/bgra8/mono8 or CompressedImage, ROS 2
    /// CDR or Foxglove JSON/protobuf), one JSON line per frame with `frame` and `timestamp_ns` (log time).
    #[arg(long, value_name = "F.mcap")]
    mcap: Option<PathBuf>,
    /// With --mcap: the colour topic (default: the RealSense wrapper's /camera/camera/color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    rgb_topic: Option<String>,
    /// With --mcap and no --rig: the CameraInfo topic for the intrinsics (default: /camera/camera/color/camera_info).
    #[arg(long, value_name = "TOPIC", requires = "mcap", conflicts_with = "rig")]
    camera_info_topic: Option<String>,
    /// Camera rig: intrinsics and distortion (camera_to_robot for --tag-map and --carts); with --frames,
    /// by default the folder's rig.json; with --mcap, by default the recording's CameraInfo.
    #[arg(long, value_name = "F", required_unless_present_any = ["frames", "mcap"])]
    rig: Option<PathBuf>,
    /// Side of every tag between its detection corners, metres: the black
    /// border's outer edge for the classic families (tag36h11, tag25h9,
    /// tag16h5), the white border's outer edge for the standard ones, as the
    /// reference library defines it.
    #[arg(long, value_name = "M", value_parser = super::parse_tag_size, required_unless_present_any = ["tag_sizes", "tag_map"])]
    tag_size: Option<f64>,
    /// Per-tag sides: JSON `{"tags": [{"id", "family", "size_m"}]}`; tags not listed take --tag-size.
    #[arg(long, value_name = "F")]
    tag_sizes: Option<PathBuf>,
    /// Tag families to detect (repeat or comma-separate): tag36h11,
    /// tagStandard41h12, tagStandard52h13, tag25h9, tag16h5, tagCircle21h7,
    /// tagCircle49h12, tagCustom48h12.
    #[arg(long, value_name = "NAME", value_delimiter = ',', default_value = "tag36h11")]
    family: Vec<Family>,
    /// Bit errors corrected when decoding (0–2).
    #[arg(long, default_value_t = DetectorParams::default().max_hamming, value_name = "BITS")]
    max_hamming: u8,
    /// Detect quads on the image decimated by this factor (faster, loses small tags; corners are still refined at full resolution).
    #[arg(long, default_value_t = DetectorParams::default().decimate, value_name = "FACTOR")]
    decimate: f32,
    /// Gaussian blur before quad detection, pixels (0 = none; helps on noisy images).
    #[arg(long, default_value_t = DetectorParams::default().sigma, value_name = "PX")]
    sigma_px: f32,
    /// Skip the snapping of quad edges to the full-resolution gradient.
    #[arg(long)]
    no_refine_edges: bool,
    /// Keep the detector's corners instead of refining them from the whole
    /// undistorted edges (the refinement lowers the pose error; see docs/BENCHMARKS.md).
    #[arg(long)]
    no_refine_corners: bool,
    /// Sharpening of the decoded bit image.
    #[arg(long, default_value_t = DetectorParams::default().decode_sharpening, value_name = "K")]
    decode_sharpening: f64,
    /// Least grey-level range (0–255) of a 12×12-pixel window for the quad search to binarise it:
    /// `auto` is 1.7× the first quartile of the image's own window ranges (about 8σ of white noise),
    /// at least 5 (the reference library's fixed value);
    /// lower it for tags of very low contrast, at a cost in time on noisy images.
    #[arg(long, default_value_t = DetectorParams::default().min_contrast, value_name = "auto|GREY")]
    min_contrast: MinContrast,
    /// Skip the second pass, which decodes the quads the reference library gave up on (a glare
    /// spot, a cable across the border, blur) with their unreadable cells left out; its tags
    /// say `"pass": "second"` and how many cells they could not read (`erased_cell_count`).
    #[arg(long)]
    no_second_pass: bool,
    /// Flag a pose ambiguous above this ratio of its error to the mirror solution's.
    #[arg(long, default_value_t = Ambiguity::default().max_ratio, value_name = "RATIO")]
    max_ambiguity_ratio: f64,
    /// Flag a pose ambiguous when the mirror solution's reprojection error is below this, pixels.
    #[arg(long, default_value_t = Ambiguity::default().min_alternative_px, value_name = "PX")]
    min_alternative_error_px: f64,
    /// Tag map: JSON `{"tags": [{"id", "family", "size_m"?, "position_m": [x, y, z], "rotation_quat_xyzw": [x, y, z, w]}]}`,
    /// each tag frame's pose in the world frame; gives `robot_pose` (needs camera_to_robot in the rig).
    #[arg(long, value_name = "F")]
    tag_map: Option<PathBuf>,
    /// How mapped tags make the robot pose: the best-determined tag, or all weighted by (f·size/distance²)².
    #[arg(long, value_name = "best|weighted", default_value = "weighted")]
    combine: Combine,
    /// Carts: JSON `{"carts": [{"id", "family", "name"?, "dx_m", "dy_m", "dz_m"}]}`, the hooking point's offset
    /// from the cart's tag in the tag frame; gives each cart tag's docking point (needs camera_to_robot).
    #[arg(long, value_name = "F")]
    carts: Option<PathBuf>,
    /// Write the frame with each tag's outline (doubled for the second pass's tags), id and axes
    /// (x red, y green, z blue) to this PNG
    /// (with --frames or --mcap: a folder, one NAME.png per frame).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

fn quat_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

fn pose_json(p: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let v = p.translation.vector;
    ([v.x, v.y, v.z], quat_xyzw(&p.rotation))
}

/// The `freightsense.tag-pose.v1` object of one image.
#[derive(Serialize)]
struct TagPoseOutput<'a> {
    schema: String,
    image: &'a Path,
    families: Vec<&'static str>,
    tags: Vec<TagOutput<'a>>,
    /// With a tag map: the robot's world pose (null when no mapped tag has a pose).
    #[serde(skip_serializing_if = "Option::is_none")]
    robot_pose: Option<Option<RobotPoseOutput>>,
}

/// One tag seen: its detection, and its pose where its size is known.
#[derive(Serialize)]
struct TagOutput<'a> {
    id: u32,
    family: &'static str,
    hamming: u32,
    decision_margin: f32,
    pass: &'static str,
    erased_cell_count: u32,
    corners_px: Vec<[f64; 2]>,
    center_px: [f64; 2],
    size_m: Option<f64>,
    position_m: Option<[f64; 3]>,
    rotation_quat_xyzw: Option<[f64; 4]>,
    reprojection_error_px: Option<f64>,
    distance_m: Option<f64>,
    ambiguity_ratio: Option<f64>,
    alternative_error_px: Option<f64>,
    ambiguous: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    alternative: Option<PoseOutput>,
    #[serde(skip_serializing_if = "Option::is_none")]
    cart: Option<CartOutput<'a>>,
}

/// A pose as position and quaternion.
#[derive(Serialize)]
struct PoseOutput {
    position_m: [f64; 3],
    rotation_quat_xyzw: [f64; 4],
}

/// The docking point of the cart a tag is on.
#[derive(Serialize)]
struct CartOutput<'a> {
    name: &'a Option<String>,
    dock_point_robot_m: [f64; 3],
    dock_heading_deg: f64,
}

/// A tag by family and id.
#[derive(Serialize)]
struct KeyOutput {
    family: &'static str,
    id: u32,
}

/// The robot's world pose from the mapped tags.
#[derive(Serialize)]
struct RobotPoseOutput {
    x_m: f64,
    y_m: f64,
    yaw_deg: f64,
    position_m: [f64; 3],
    rotation_quat_xyzw: [f64; 4],
    combine: &'static str,
    tags_used: Vec<KeyOutput>,
    spread_m: f64,
    ambiguous: bool,
}

/// Everything a frame needs besides its image.
struct Setup {
    rig: Rig,
    params: DetectorParams,
    pose: PoseParams,
    sizes: TagSizes,
    map: Option<TagMap>,
    carts: BTreeMap<TagKey, freightsense::tag_pose::Cart>,
    combine: Combine,
    smallest_px: u32,
}

fn setup(a: &Args, rig: Rig, rig_path: &Path) -> Result<Setup> {
    let families = if a.family.is_empty() { vec![Family::Tag36h11] } else { a.family.clone() };
    let smallest_px = families.iter().map(|f| f.layout().total_width as u32 + 2).min().unwrap_or(10);
    for (name, v) in
        [("max-ambiguity-ratio", a.max_ambiguity_ratio), ("min-alternative-error-px", a.min_alternative_error_px)]
    {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::Invalid(format!("--{name} must be 0 or more, got {v}")));
        }
    }
    let map = match &a.tag_map {
        Some(p) => Some(TagMap::from_json(&read_text(p)?).map_err(|m| Error::format(p, m))?),
        None => None,
    };
    let carts = match &a.carts {
        Some(p) => carts_from_json(&read_text(p)?).map_err(|m| Error::format(p, m))?,
        None => BTreeMap::new(),
    };
    if (map.is_some() || a.carts.is_some()) && rig.camera_to_robot.is_none() {
        return Err(Error::format(
            rig_path,
            "has no camera_to_robot, which --tag-map and --carts need to place the robot",
        ));
    }
    let mut sizes = TagSizes { default_m: a.tag_size, by_tag: BTreeMap::new() };
    if let Some(m) = &map {
        sizes.by_tag.extend(m.sizes());
    }
    if let Some(p) = &a.tag_sizes {
        sizes.by_tag.extend(sizes_from_json(&read_text(p)?).map_err(|m| Error::format(p, m))?);
    }
    // One frame: the C library's own threads; a batch: one frame per thread.
    let threads =
        if a.frames.is_some() || a.mcap.is_some() { 1 } else { rayon::current_num_threads().clamp(1, 64) as u8 };
    let params = DetectorParams {
        families,
        max_hamming: a.max_hamming,
        decimate: a.decimate,
        sigma: a.sigma_px,
        refine_edges: !a.no_refine_edges,
        decode_sharpening: a.decode_sharpening,
        threads,
        min_contrast: a.min_contrast,
        second_pass: !a.no_second_pass,
    };
    // Fails early on bad detector settings rather than once per frame.
    params.validate()?;
    let pose = PoseParams {
        ambiguity: Ambiguity { max_ratio: a.max_ambiguity_ratio, min_alternative_px: a.min_alternative_error_px },
        refine_corners: !a.no_refine_corners,
    };
    Ok(Setup { rig, params, pose, sizes, map, carts, combine: a.combine, smallest_px })
}

/// The tags of one colour image as the output object, and the overlay when asked.
fn process(s: &Setup, detector: &mut Detector, rgb_path: &Path, viz: Option<&Path>) -> Result<super::Measured> {
    let rgb = freightsense::io::image::load_rgb(rgb_path)?;
    process_image(s, detector, &rgb, rgb_path, viz)
}

/// [`process`] on an image already decoded; `rgb_path` names it in messages.
fn process_image(
    s: &Setup,
    detector: &mut Detector,
    rgb: &image::RgbImage,
    rgb_path: &Path,
    viz: Option<&Path>,
) -> Result<super::Measured> {
    let (w, h) = rgb.dimensions();
    if w < s.smallest_px || h < s.smallest_px {
        return Err(Error::format(
            rgb_path,
            format!(
                "image is {w}×{h}, smaller than the smallest tag of these families can be ({0}×{0} px)",
                s.smallest_px
            ),
        ));
    }
    s.rig.check_size(w, h, rgb_path)?;
    let gray = freightsense::tag_pose::gray_bt601(rgb);
    let obs = freightsense::tag_pose::observe(detector, &gray, &s.rig.camera, &s.sizes, &s.pose);
    let camera_to_robot = s.rig.camera_to_robot;
    let mut fixes = Vec::new();
    let mut tags = Vec::new();
    for o in &obs {
        let mut t = tag_output(o);
        if let (Some(pose), Some(c2r)) = (&o.pose, &camera_to_robot) {
            if let Some(cart) = s.carts.get(&o.key()) {
                let d = dock(cart, &pose.tag_to_camera, c2r);
                let p = d.point_robot_m;
                t.cart = Some(CartOutput {
                    name: &cart.name,
                    dock_point_robot_m: [p.x, p.y, p.z],
                    dock_heading_deg: d.heading_deg,
                });
            }
            if let Some(mapped) = s.map.as_ref().and_then(|m| m.tags.get(&o.key())) {
                let robot_to_world = robot_from_tag(&mapped.tag_to_world, &pose.tag_to_camera, c2r);
                let dist = pose.tag_to_camera.translation.vector.norm().max(1e-3);
                let size = o.size_m.unwrap_or(1.0);
                let weight = (s.rig.camera.fx * size / (dist * dist)).powi(2);
                fixes.push(TagFix { key: o.key(), robot_to_world, weight, ambiguous: o.ambiguous });
            }
        }
        tags.push(t);
    }
    let robot_pose = s.map.as_ref().map(|_| {
        combine(&fixes, s.combine).map(|r| {
            let (position_m, rotation_quat_xyzw) = pose_json(&r.robot_to_world);
            RobotPoseOutput {
                x_m: r.robot_to_world.translation.x,
                y_m: r.robot_to_world.translation.y,
                yaw_deg: r.yaw_deg,
                position_m,
                rotation_quat_xyzw,
                combine: s.combine.name(),
                tags_used: r.used.iter().map(|k| KeyOutput { family: k.family.name(), id: k.id }).collect(),
                spread_m: r.spread_m,
                ambiguous: r.ambiguous,
            }
        })
    });
    let out = TagPoseOutput {
        schema: schema("tag-pose"),
        image: rgb_path,
        families: s.params.families.iter().map(|f| f.name()).collect(),
        tags,
        robot_pose,
    };
    let out = freightsense::io::json::value_of(&out);
    if let Some(p) = viz {
        let img = freightsense::viz::tag_overlay(rgb, &s.rig.camera, &obs);
        freightsense::io::image::save_rgb(p, &img)?;
    }
    Ok(super::Measured { image: annotations(&s.rig.camera, &obs), ..out.into() })
}

/// Each tag's outline and id, and its axes (half its side long) where it has a pose.
fn annotations(
    camera: &freightsense::camera::CameraModel,
    obs: &[Observation],
) -> freightsense::io::foxglove::ImageAnnotations {
    use freightsense::io::foxglove::{ImageAnnotations, Rgba};
    let mut out = ImageAnnotations::default();
    for o in obs {
        let d = &o.detection;
        out.outline(&d.corners_px, Rgba::EDGE);
        out.label(d.center_px, format!("{} {}", d.family.name(), d.id), Rgba::EDGE);
        if let (Some(p), Some(size)) = (&o.pose, o.size_m) {
            out.axes(camera, &p.tag_to_camera, size / 2.0);
        }
    }
    out
}

pub fn run(a: Args) -> Result<ExitCode> {
    if let Some(dir) = a.frames.clone() {
        return run_frames(&a, &dir);
    }
    if let Some(mcap) = a.mcap.clone() {
        return run_mcap(&a, &mcap);
    }
    let (Some(rgb), Some(rig)) = (&a.rgb, &a.rig) else {
        return Err(super::usage("--rgb and --rig, --frames or --mcap"));
    };
    let s = setup(&a, Rig::load(rig)?, rig)?;
    let mut detector = Detector::new(&s.params)?;
    let out = process(&s, &mut detector, rgb, a.viz.as_deref())?.json;
    if s.map.is_some() && out["robot_pose"].is_null() {
        eprintln!("freightsense tag-pose: no tag of the map is in view with a pose; robot_pose is null");
    }
    emit_or_fail(&out)?;
    Ok(ExitCode::SUCCESS)
}

/// Detectors shared by a batch's frames: building one makes the family
/// decode tables (165 ms for tagStandard41h12 and tag36h11, more than a
/// frame's detection), so each is made once per worker and reused.
struct DetectorPool<'a> {
    params: &'a DetectorParams,
    free: std::sync::Mutex<Vec<Detector>>,
}

impl<'a> DetectorPool<'a> {
    fn new(params: &'a DetectorParams) -> Self {
        DetectorPool { params, free: std::sync::Mutex::new(Vec::new()) }
    }

    /// Runs `f` with a free detector (a new one when all are busy), then frees it.
    fn with<R>(&self, f: impl FnOnce(&mut Detector) -> Result<R>) -> Result<R> {
        let taken = self.free.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut det = match taken {
            Some(d) => d,
            None => Detector::new(self.params)?,
        };
        let r = f(&mut det);
        self.free.lock().unwrap_or_else(|e| e.into_inner()).push(det);
        r
    }
}

/// Every frame of a folder, one JSON line each in time order, frames in
/// parallel (one detector per thread); a bad frame is an error record.
fn run_frames(a: &Args, dir: &Path) -> Result<ExitCode> {
    let selected = a.batch_args.window()?.select(list_frames(dir, "frames.txt")?);
    let rig_path = a.rig.clone().unwrap_or_else(|| dir.join("rig.json"));
    let s = setup(a, Rig::load(&rig_path)?, &rig_path)?;
    let pool = DetectorPool::new(&s.params);
    super::colour_frames("tag-pose", &a.batch_args, dir, selected, a.viz.as_deref(), |rgb, path, viz| {
        pool.with(|det| process_image(&s, det, rgb, path, viz))
    })
}

/// Every colour frame of a recording, one JSON line each in time order, with
/// `frame` (its log time in ns, as a frame folder names it) and `timestamp_ns`.
fn run_mcap(a: &Args, mcap: &Path) -> Result<ExitCode> {
    let rec = a.batch_args.open_recording(mcap)?;
    let (rig, rig_path) = match &a.rig {
        Some(p) => (Rig::load(p)?, p.clone()),
        None => (Rig::from_camera(rec.camera_info(a.camera_info_topic.as_deref())?), mcap.to_path_buf()),
    };
    let s = setup(a, rig, &rig_path)?;
    let pool = DetectorPool::new(&s.params);
    super::colour_recording(
        "tag-pose",
        &a.batch_args,
        &rec,
        mcap,
        a.rgb_topic.as_deref(),
        a.viz.as_deref(),
        |rgb, label, viz| pool.with(|det| process_image(&s, det, rgb, label, viz)),
    )
}

fn tag_output(o: &Observation) -> TagOutput<'_> {
    let d = &o.detection;
    let pose = o.pose.as_ref();
    let tag_to_camera = pose.map(|p| pose_json(&p.tag_to_camera));
    TagOutput {
        id: d.id,
        family: d.family.name(),
        hamming: d.hamming,
        decision_margin: d.decision_margin,
        pass: d.pass.name(),
        erased_cell_count: d.erased_cells,
        corners_px: d.corners_px.iter().map(|c| [c.x, c.y]).collect(),
        center_px: [d.center_px.x, d.center_px.y],
        size_m: o.size_m,
        position_m: tag_to_camera.map(|(p, _)| p),
        rotation_quat_xyzw: tag_to_camera.map(|(_, q)| q),
        reprojection_error_px: pose.map(|p| p.reprojection_error_px),
        distance_m: pose.map(|p| p.tag_to_camera.translation.vector.norm()),
        ambiguity_ratio: pose.map(|p| p.ambiguity_ratio),
        alternative_error_px: pose.map(|p| p.alternative_error_px).filter(|e| e.is_finite()),
        ambiguous: o.ambiguous,
        alternative: pose.map(|p| {
            let (position_m, rotation_quat_xyzw) = pose_json(&p.alternative);
            PoseOutput { position_m, rotation_quat_xyzw }
        }),
        cart: None,
    }
}
