//! `fuse`: the box pose from the cloud and the image together.

use super::emit_or_fail;
use super::hough_angle::{ImageArgs, Upstream, load_rgb_for, read_cloud_obb};
use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud_obb::box_pose;
use freightsense::cloud_obb::boxfit::BoxParams;
use freightsense::depth::DepthImage;
use freightsense::fuse::{FuseParams, FusedBox, fuse, fuse_frame};
use freightsense::hough_angle::{CloudBox, ROI_MARGIN_PX, SideEdge, View};
use freightsense::io::frames::{FrameFile, SYNC_TOLERANCE_MS, list_frames, nearest_frame};
use freightsense::io::json::{expect_schema, read_first, schema, shown};
use freightsense::io::rig::{Rig, isometry_to_rows};
use freightsense::{Error, ErrorKind, Result};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Fused box pose: the cloud finds the box and says which side is long, the
/// image's Canny + Hough edges refine its yaw where the cloud confirms them.
///
/// From raw frames (`--rgb --depth --rig`: runs `cloud-obb` and `hough-angle`
/// inside) or from their JSON (`--obb F --hough F`, either may be `-`). An
/// image side counts only if it is parallel to the cloud's side (within
/// `--agree-deg`, modulo 90°) and lies within `--max-offset-m` of it on the top
/// plane; the confirmed sides' yaw is averaged with the cloud's, otherwise the
/// cloud's yaw stands (`source: "cloud"`, with the reason in `decision`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Colour image (with --depth and --rig).
    #[arg(long, value_name = "F", requires_all = ["depth", "rig"], conflicts_with_all = ["obb", "hough", "frames", "mcap"], required_unless_present_any = ["obb", "frames", "mcap"])]
    rgb: Option<PathBuf>,
    /// A frame folder: colour frames named by their timestamps in ns (or in frames.txt), registered
    /// 16-bit depth in DIR/depth/ (depth.txt or names in ns); the rig defaults to DIR/rig.json. One JSON
    /// line per colour frame, with `frame` and `timestamp_ns`, frames in parallel.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["mcap", "obb", "hough"])]
    frames: Option<PathBuf>,
    /// An MCAP recording: every colour message paired with the depth message nearest in time (needs --rig).
    #[arg(long, value_name = "F.mcap", requires = "rig", conflicts_with_all = ["obb", "hough"])]
    mcap: Option<PathBuf>,
    /// With --mcap: the colour topic (Image or CompressedImage; default /camera/camera/color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    rgb_topic: Option<String>,
    /// With --mcap: the registered depth topic (default /camera/camera/aligned_depth_to_color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    depth_topic: Option<String>,
    /// With --frames or --mcap: a colour frame takes the depth frame nearest in time within this, milliseconds;
    /// a colour frame without one is an error record (`unpaired`).
    #[arg(long, default_value_t = SYNC_TOLERANCE_MS, value_name = "MS")]
    sync_tolerance_ms: f64,
    /// Depth image, 16-bit PNG registered to the colour image.
    #[arg(long, value_name = "F", requires = "rgb")]
    depth: Option<PathBuf>,
    /// Camera rig (rig.json).
    #[arg(long, value_name = "F")]
    rig: Option<PathBuf>,
    /// Upstream `cloud-obb` JSON (file or `-`).
    #[arg(long, value_name = "F", requires = "hough")]
    obb: Option<PathBuf>,
    /// Upstream `hough-angle` JSON (file or `-`), run with `--roi-from` on the same `cloud-obb` result.
    #[arg(long, value_name = "F", requires = "obb")]
    hough: Option<PathBuf>,
    /// Image and cloud yaw agree within this, degrees (measured: the cloud's yaw error stays under 0.4°, a
    /// platform seam or wheel slot is off by whole degrees or lies elsewhere).
    #[arg(long, default_value_t = FuseParams::default().agree_deg, value_name = "DEG")]
    agree_deg: f64,
    /// An image side counts only within this distance of the cloud's side on the top plane, metres.
    #[arg(long, default_value_t = FuseParams::default().max_offset_m, value_name = "M")]
    max_offset_m: f64,
    /// Weight of the image's yaw against the cloud's in the mean (1 = equal).
    #[arg(long, default_value_t = FuseParams::default().image_weight, value_name = "W")]
    image_weight: f64,
    /// Pixels added around each box's projected bounds.
    #[arg(long, default_value_t = ROI_MARGIN_PX, value_name = "PX")]
    margin_px: f64,
    #[command(flatten)]
    image: ImageArgs,
    /// Write the frame with each fused outline and the cloud (orange), image (cyan) and fused (white) yaw
    /// (with --frames or --mcap: a folder, one NAME.png per frame).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

/// The sides of each `hough-angle` box, matched to the cloud boxes by where
/// they lie on the platform (empty for a box the image saw nothing of).
fn read_hough_sides(path: &Path, boxes: &[CloudBox]) -> Result<Vec<Vec<SideEdge>>> {
    let v = read_first(path)?;
    expect_schema(&v, &schema("hough-angle"), shown(path))?;
    let mut out = vec![Vec::new(); boxes.len()];
    if v.get("error").is_some() {
        return Ok(out);
    }
    let found = v["boxes"].as_array().cloned().unwrap_or_default();
    for (k, hb) in found.iter().enumerate() {
        let sides: Vec<SideEdge> = serde_json::from_value(hb["sides"].clone())
            .map_err(|e| Error::format(shown(path), format!("`boxes[{k}].sides`: {e}")))?;
        if sides.is_empty() {
            continue;
        }
        let n = sides.len() as f64;
        let mid = |i: usize| sides.iter().map(|s| 0.5 * (s.start_m[i] + s.end_m[i])).sum::<f64>() / n;
        let (x, y) = (mid(0), mid(1));
        let nearest = boxes
            .iter()
            .enumerate()
            .map(|(i, b)| (i, (b.center_m[0] - x).hypot(b.center_m[1] - y)))
            .filter(|(_, d)| *d < 0.1)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((i, _)) = nearest {
            out[i] = sides;
        }
    }
    Ok(out)
}

/// One frame fused: the cloud stage on the depth, the image stage on the colour.
fn fuse_images(
    a: &Args,
    rig: &Rig,
    rays: &[[f32; 2]],
    rgb: &image::RgbImage,
    depth: &DepthImage,
    sources: (&Path, &Path),
    viz: Option<&Path>,
) -> Result<(Vec<FusedBox>, nalgebra::Isometry3<f64>)> {
    let (image, rules) = (a.image.params()?, rules(a));
    rig.check_size(rgb.width(), rgb.height(), sources.0)?;
    rig.check_size(depth.width, depth.height, sources.1)?;
    let cloud = depth.to_cloud(rays, 1)?;
    let pose = box_pose(cloud, rig.camera_to_platform.as_ref(), &BoxParams::default(), &PlaneParams::default())?;
    let boxes: Vec<CloudBox> = pose.result.boxes.iter().map(CloudBox::from).collect();
    let view = View { camera: &rig.camera, camera_to_platform: &pose.camera_to_platform };
    let results = fuse_frame(rgb, &view, &boxes, a.margin_px, &image, &rules);
    let fused: Vec<FusedBox> = results.into_iter().map(|r| r.fused).collect();
    if let Some(path) = viz {
        freightsense::io::image::save_rgb(path, &freightsense::viz::fuse_overlay(rgb, &view, &fused))?;
    }
    Ok((fused, pose.camera_to_platform))
}

fn rules(a: &Args) -> FuseParams {
    FuseParams { agree_deg: a.agree_deg, max_offset_m: a.max_offset_m, image_weight: a.image_weight }
}

/// What a `fuse` result was measured from, as given.
#[derive(Serialize)]
#[serde(untagged)]
enum Input<'a> {
    /// A colour and a depth image (one pair, or a folder's frame).
    Images { rgb: &'a Path, depth: &'a Path, rig: &'a Path },
    /// Upstream `cloud-obb` and `hough-angle` results.
    Upstream { obb: &'a Path, hough: &'a Path },
    /// A colour message of a recording and the depth message paired with it.
    Mcap { mcap: &'a Path, rgb_topic: &'a str, depth_topic: &'a str, depth_timestamp_ns: u64, rig: &'a Path },
}

/// The `freightsense.fuse.v1` object: the first box's fields at the top
/// level as well as in `boxes`.
#[derive(Serialize)]
struct FuseOutput<'a> {
    schema: String,
    input: Input<'a>,
    camera_to_platform: [[f64; 4]; 4],
    #[serde(flatten)]
    first: Option<&'a FusedBox>,
    boxes: &'a [FusedBox],
}

/// The result object of one frame.
fn fused_json(fused: &[FusedBox], camera_to_platform: &nalgebra::Isometry3<f64>, input: Input) -> Value {
    let out = FuseOutput {
        schema: schema("fuse"),
        input,
        camera_to_platform: isometry_to_rows(camera_to_platform),
        first: fused.first(),
        boxes: fused,
    };
    freightsense::io::json::value_of(&out)
}

pub fn run(a: Args) -> Result<ExitCode> {
    a.image.params()?;
    for (name, v) in [("agree-deg", a.agree_deg), ("max-offset-m", a.max_offset_m), ("image-weight", a.image_weight)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::Invalid(format!("--{name} must be a non-negative number, got {v}")));
        }
    }
    if !(a.sync_tolerance_ms.is_finite() && a.sync_tolerance_ms >= 0.0) {
        return Err(Error::Invalid(format!("--sync-tolerance-ms must be 0 or more, got {}", a.sync_tolerance_ms)));
    }
    if let Some(dir) = &a.frames {
        return run_frames(&a, dir);
    }
    if let Some(mcap) = &a.mcap {
        return run_mcap(&a, mcap);
    }
    if a.viz.is_some() && a.rgb.is_none() {
        return Err(Error::Invalid("--viz draws on the colour frame: it needs --rgb, --frames or --mcap".into()));
    }
    let rules = rules(&a);
    let (fused, camera_to_platform, input) = match (&a.rgb, &a.depth, &a.obb, &a.hough) {
        (Some(rgb_path), Some(depth_path), _, _) => {
            let rig_path = a.rig.as_ref().ok_or_else(|| super::usage("--rig with --rgb"))?;
            let rig = Rig::load(rig_path)?;
            // The colour image decodes while the depth does.
            let (rgb, depth) = rayon::join(
                || load_rgb_for(rgb_path, Some(&rig)),
                || freightsense::io::image::load_depth(depth_path, rig.depth_scale),
            );
            let rays = rig.camera.normalized_grid();
            let (fused, t) = fuse_images(&a, &rig, &rays, &rgb?, &depth?, (rgb_path, depth_path), a.viz.as_deref())?;
            (fused, t, Input::Images { rgb: rgb_path, depth: depth_path, rig: rig_path })
        }
        (_, _, Some(obb), Some(hough)) => {
            if obb == Path::new("-") && hough == Path::new("-") {
                return Err(Error::Invalid("--obb and --hough cannot both read stdin".into()));
            }
            let Upstream { boxes, camera_to_platform } = read_cloud_obb(obb)?;
            let sides = read_hough_sides(hough, &boxes)?;
            let fused: Vec<FusedBox> = boxes.iter().zip(&sides).map(|(b, s)| fuse(b, s, &rules)).collect();
            (fused, camera_to_platform, Input::Upstream { obb, hough })
        }
        _ => return Err(super::usage("--rgb, --depth and --rig, or --obb and --hough")),
    };
    emit_or_fail(&fused_json(&fused, &camera_to_platform, input))?;
    Ok(ExitCode::SUCCESS)
}

fn viz_path(a: &Args, name: &str) -> Option<PathBuf> {
    a.viz.as_ref().map(|v| v.join(format!("{name}.png")))
}

fn unpaired(source: &Path, tolerance_ms: f64) -> Error {
    Error::not_found(ErrorKind::Unpaired, format!("{}: no depth frame within {tolerance_ms} ms", source.display()))
}

/// Every colour frame of a folder with its nearest depth frame, one JSON line each in time order.
fn run_frames(a: &Args, dir: &Path) -> Result<ExitCode> {
    let (frames, range) = a.batch_args.window()?.select(list_frames(dir, "frames.txt")?);
    let depths = list_frames(&dir.join("depth"), "depth.txt")?;
    let rig_path = a.rig.clone().unwrap_or_else(|| dir.join("rig.json"));
    let rig = Rig::load(&rig_path)?;
    let rays = rig.camera.normalized_grid();
    let tolerance_ns = (a.sync_tolerance_ms * 1e6) as u64;
    super::viz_folder(a.viz.as_deref())?;
    let measure = |f: &FrameFile| -> Result<Value> {
        let t = f.timestamp_ns.ok_or_else(|| {
            Error::format(&f.path, "a frame needs a time: name it by its timestamp in ns or list it in frames.txt")
        })?;
        let d = nearest_frame(&depths, t, tolerance_ns).ok_or_else(|| unpaired(&f.path, a.sync_tolerance_ms))?;
        let rgb = freightsense::io::image::load_rgb(&f.path)?;
        let depth = freightsense::io::image::load_depth(&d.path, rig.depth_scale)?;
        let viz = viz_path(a, &f.name);
        let (fused, cam) = fuse_images(a, &rig, &rays, &rgb, &depth, (&f.path, &d.path), viz.as_deref())?;
        Ok(fused_json(&fused, &cam, Input::Images { rgb: &f.path, depth: &d.path, rig: &rig_path }))
    };
    let mut batch = a.batch_args.batch("fuse", Some(frames.len() as u64), dir, range)?;
    batch.frames(frames, "rgb", measure)?;
    batch.finish()
}

/// Every colour message of a recording with the depth message nearest in time, one JSON line each.
fn run_mcap(a: &Args, mcap: &Path) -> Result<ExitCode> {
    use freightsense::io::mcap::{DEFAULT_COLOUR_TOPIC, DEFAULT_DEPTH_TOPIC, Pair, Pairs};
    use freightsense::io::messages::{decode_colour, decode_depth};
    let rec = a.batch_args.open_recording(mcap)?;
    let rig_path = a.rig.as_ref().ok_or_else(|| super::usage("--rig with --mcap"))?;
    let rig = Rig::load(rig_path)?;
    let rays = rig.camera.normalized_grid();
    let (colour, colour_kind) = rec.image_channel(a.rgb_topic.as_deref(), DEFAULT_COLOUR_TOPIC)?;
    let (depth_channel, depth_kind) = rec.image_channel(a.depth_topic.as_deref(), DEFAULT_DEPTH_TOPIC)?;
    let window = a.batch_args.window()?;
    let tolerance_ns = (a.sync_tolerance_ms * 1e6) as u64;
    let messages = rec.messages_of(&[colour, depth_channel], &window.for_pairs(tolerance_ns))?;
    super::viz_folder(a.viz.as_deref())?;
    let mut batch = a.batch_args.batch("fuse", None, mcap, rec.shard_range(&a.batch_args.window()?))?;
    let draw = batch.records();
    let measure = |p: &Pair| -> Result<super::Measured> {
        let t = p.colour.log_time_ns;
        let label = PathBuf::from(format!("{}@{t}", mcap.display()));
        let d = p.depth.as_ref().ok_or_else(|| unpaired(&label, a.sync_tolerance_ms))?;
        let depth_label = PathBuf::from(format!("{}@{}", mcap.display(), d.log_time_ns));
        let rgb = decode_colour(colour_kind, p.colour.payload(&label)?).map_err(|e| Error::format(&label, e))?;
        let depth = decode_depth(depth_kind, d.payload(&depth_label)?, rig.depth_scale)
            .map_err(|e| Error::format(&depth_label, e))?;
        let viz = viz_path(a, &t.to_string());
        let (fused, cam) = fuse_images(a, &rig, &rays, &rgb, &depth, (&label, &depth_label), viz.as_deref())?;
        let input = Input::Mcap {
            mcap,
            rgb_topic: &colour.topic,
            depth_topic: &depth_channel.topic,
            depth_timestamp_ns: d.log_time_ns,
            rig: rig_path,
        };
        let mut out = super::Measured::from(fused_json(&fused, &cam, input));
        if draw {
            use freightsense::io::foxglove::{box_outlines, box_scene};
            let header = freightsense::io::messages::image_header(colour_kind, p.colour.payload(&label)?);
            let boxes: Vec<_> = fused.iter().map(|b| (b.center_m, b.size_m, b.yaw_deg)).collect();
            out.image = box_outlines(&rig.camera, &cam, &boxes);
            out.scene = Some(box_scene(&cam, &header.frame_id, &boxes));
            out.stamp_ns = Some(header.stamp_ns);
        }
        Ok(out)
    };
    super::ordered_parallel(
        Pairs::new(messages, tolerance_ns, window.every).in_range(rec.shard_range(&window)),
        |p| (p.colour.log_time_ns, measure(&p)),
        |(t, r)| batch.emit(&t.to_string(), Some(t), ("mcap", mcap), r),
    )?;
    batch.finish()
}
