//! `cloud-obb`: box pose (yaw, centre, size) from a point cloud or a depth frame.

use super::{emit_or_fail, parse_pair};
use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud::{CloudFrame, PointCloud};
use freightsense::cloud_obb::BoxPose;
use freightsense::cloud_obb::boxfit::{BoxFit, BoxParams, FilterStats, Rejected};
use freightsense::cloud_obb::filter::Crop;
use freightsense::cloud_obb::filter::platform_crop;
use freightsense::cloud_obb::{Above, PlatformSource, box_pose, box_pose_above};
use freightsense::depth::DepthImage;
use freightsense::io::frames::{FrameFile, list_depth_frames};
use freightsense::io::json::schema;
use freightsense::io::ply;
use freightsense::io::rig::{Rig, isometry_to_rows};
use freightsense::{Error, Result};
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Pose of rectangular boxes on a platform from a point cloud.
///
/// Input is a PLY in the camera frame (`--ply`, with `--rig` for the platform
/// frame) or a depth frame with its rig (`--depth --rig`). Without a
/// `camera_to_platform` in the rig the dominant plane is fitted and used as the
/// platform. Steps: pass-through above the surface, radius outlier removal,
/// Euclidean clustering, top face, RANSAC edge lines, rectangle fit. Reports
/// the largest box at the top level and every box in `boxes[]`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point cloud, PLY (ASCII or binary), x y z in metres in the camera frame; `-` reads stdin.
    #[arg(long, value_name = "F", conflicts_with_all = ["depth", "frames", "mcap"], required_unless_present_any = ["depth", "frames", "mcap"])]
    ply: Option<PathBuf>,
    /// Depth image, 16-bit PNG registered to the rig's camera (needs --rig).
    #[arg(long, value_name = "F", requires = "rig", conflicts_with_all = ["frames", "mcap"])]
    depth: Option<PathBuf>,
    /// A folder of depth frames (16-bit PNGs named by their timestamps in ns or listed in frames.txt,
    /// or in a depth/ subfolder with depth.txt): one JSON line per frame with `frame` and
    /// `timestamp_ns`, frames in parallel; the rig defaults to DIR/rig.json.
    #[arg(long, value_name = "DIR", conflicts_with = "mcap")]
    frames: Option<PathBuf>,
    /// An MCAP recording: every depth image (16UC1, mono16, 32FC1, compressedDepth or 16-bit PNG) or
    /// point cloud on --topic, ROS 2 (Image, CompressedImage, PointCloud2; CDR) or Foxglove
    /// (RawImage, CompressedImage, PointCloud; JSON or protobuf), one JSON line per message with
    /// `frame` (its log time in ns) and `timestamp_ns`.
    #[arg(long, value_name = "F.mcap")]
    mcap: Option<PathBuf>,
    /// With --mcap: the depth or point cloud topic (default: the RealSense wrapper's
    /// /camera/camera/aligned_depth_to_color/image_raw, else /camera/camera/depth/color/points).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    topic: Option<String>,
    /// With --mcap, a depth topic and no --rig: the CameraInfo topic for the intrinsics (default: the
    /// depth topic's sibling camera_info, else /camera/camera/color/camera_info).
    #[arg(long, value_name = "TOPIC", requires = "mcap", conflicts_with = "rig")]
    camera_info_topic: Option<String>,
    /// Camera rig (rig.json, or a ROS CameraInfo YAML for intrinsics only).
    #[arg(long, value_name = "F")]
    rig: Option<PathBuf>,
    /// Use every N-th depth pixel in u and v (1 = all).
    #[arg(long, default_value_t = 1, value_name = "N")]
    stride: u32,
    /// Lowest height above the surface that is kept, metres (just above the wheels' noise).
    #[arg(long, default_value_t = BoxParams::default().crop.min_z_m, value_name = "M")]
    min_height_m: f32,
    /// Highest height above the surface that is kept, metres.
    #[arg(long, default_value_t = BoxParams::default().crop.max_z_m, value_name = "M")]
    max_height_m: f32,
    /// Platform extent along x kept, `min,max` in metres (default: unbounded).
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_pair, allow_hyphen_values = true)]
    x_range_m: Option<(f32, f32)>,
    /// Platform extent along y kept, `min,max` in metres (default: unbounded).
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_pair, allow_hyphen_values = true)]
    y_range_m: Option<(f32, f32)>,
    /// Neighbour radius for outlier removal and clustering, metres (default: 3 × the cloud's median point spacing).
    #[arg(long, value_name = "M")]
    radius_m: Option<f32>,
    /// Radius outlier removal: a point with fewer neighbours inside the radius is dropped.
    #[arg(long, default_value_t = BoxParams::default().min_neighbors, value_name = "N")]
    min_neighbors: usize,
    /// Clusters with fewer points are debris, not boxes.
    #[arg(long, default_value_t = BoxParams::default().min_cluster_points, value_name = "N")]
    min_cluster_points: usize,
    /// A box's top face must be at least this wide, metres; thinner upright objects (a laptop, a board) are rejected.
    #[arg(long, default_value_t = BoxParams::default().min_top_width_m, value_name = "M")]
    min_top_width_m: f64,
    /// Long and short side closer than this report `square: true` and yaw in [-45, 45), metres.
    #[arg(long, default_value_t = BoxParams::default().square_tolerance_m, value_name = "M")]
    square_tolerance_m: f64,
    /// Support-plane RANSAC inlier band when the rig has no camera_to_platform, metres.
    #[arg(long, default_value_t = PlaneParams::default().threshold_m, value_name = "M")]
    plane_threshold_m: f64,
    /// Write a top view of points, clusters, edges and fitted rectangles to this PNG (with --frames or
    /// --mcap: a folder, one NAME.png per frame).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(Error::Invalid(format!("--{name} must be positive, got {v}"))) }
}

/// What every frame of a run shares: the fit's parameters.
struct Setup {
    params: BoxParams,
    plane: PlaneParams,
}

fn setup(a: &Args) -> Result<Setup> {
    positive("min-top-width-m", a.min_top_width_m)?;
    positive("plane-threshold-m", a.plane_threshold_m)?;
    if let Some(r) = a.radius_m {
        positive("radius-m", r as f64)?;
    }
    if a.max_height_m <= a.min_height_m {
        return Err(Error::Invalid(format!(
            "--max-height-m ({}) must be above --min-height-m ({})",
            a.max_height_m, a.min_height_m
        )));
    }
    let params = BoxParams {
        crop: Crop { min_z_m: a.min_height_m, max_z_m: a.max_height_m, x_m: a.x_range_m, y_m: a.y_range_m },
        radius_m: a.radius_m,
        min_neighbors: a.min_neighbors,
        min_cluster_points: a.min_cluster_points,
        min_top_width_m: a.min_top_width_m,
        square_tolerance_m: a.square_tolerance_m,
        ..BoxParams::default()
    };
    let plane = PlaneParams { threshold_m: a.plane_threshold_m, ..PlaneParams::default() };
    Ok(Setup { params, plane })
}

pub fn run(a: Args) -> Result<ExitCode> {
    let s = setup(&a)?;
    if let Some(dir) = &a.frames {
        return run_frames(&a, &s, dir);
    }
    if let Some(mcap) = &a.mcap {
        return run_mcap(&a, &s, mcap);
    }
    let rig = a.rig.as_deref().map(Rig::load).transpose()?;
    let (params, plane) = (&s.params, &s.plane);
    let platform = rig.as_ref().and_then(|r| r.camera_to_platform);
    let stdin_name = std::path::Path::new("<stdin>");
    let (pose, input) = match (&a.ply, &a.depth) {
        (Some(ply), _) => {
            let input = Input::Ply { ply, rig: a.rig.as_deref() };
            let from_stdin = ply.as_os_str() == "-";
            let pose = match platform {
                // With the platform known, only the points above it are kept while reading.
                Some(t) => {
                    let keep = platform_crop(&t, params.crop);
                    let f = if from_stdin {
                        ply::parse_ply_filtered(&mut std::io::stdin().lock(), &keep)
                            .map_err(|m| Error::format(stdin_name, m))?
                    } else {
                        ply::read_ply_filtered(ply, &keep)?
                    };
                    let above = Above { points: f.points, colors: f.colors };
                    box_pose_above(above, f.input_count, f.nonfinite_count, PlatformSource::Rig, &t, params)?
                }
                None => {
                    let cloud = if from_stdin {
                        ply::parse_ply(&mut std::io::stdin().lock()).map_err(|m| Error::format(stdin_name, m))?
                    } else {
                        ply::read_ply(ply)?
                    };
                    box_pose(cloud, None, params, plane)?
                }
            };
            (pose, input)
        }
        (None, Some(depth_path)) => {
            let rig = rig.as_ref().ok_or_else(|| super::usage("--rig with --depth"))?;
            let depth = freightsense::io::image::load_depth(depth_path, rig.depth_scale)?;
            (
                depth_pose(&s, rig, &rig.camera.normalized_grid(), &depth, a.stride, depth_path)?,
                Input::Depth { depth: depth_path, rig: a.rig.as_deref() },
            )
        }
        (None, None) => return Err(super::usage("--ply, --depth, --frames or --mcap")),
    };
    emit_or_fail(&pose_json(&pose, input, a.viz.as_deref())?)?;
    Ok(ExitCode::SUCCESS)
}

/// The box pose from a depth frame of the rig's camera, `rays` its
/// normalised ray per pixel (made once per batch).
fn depth_pose(
    s: &Setup,
    rig: &Rig,
    rays: &[[f32; 2]],
    depth: &DepthImage,
    stride: u32,
    source: &Path,
) -> Result<BoxPose> {
    rig.check_size(depth.width, depth.height, source)?;
    let cloud = depth.to_cloud(rays, stride)?;
    box_pose(cloud, rig.camera_to_platform.as_ref(), &s.params, &s.plane)
}

/// What a `cloud-obb` result was measured from, as given.
#[derive(Serialize)]
#[serde(untagged)]
enum Input<'a> {
    /// A PLY file (or `-`).
    Ply { ply: &'a Path, rig: Option<&'a Path> },
    /// A depth image.
    Depth { depth: &'a Path, rig: Option<&'a Path> },
    /// A message of a recording.
    Mcap { mcap: &'a Path, topic: &'a str, rig: Option<&'a Path> },
}

/// The `freightsense.cloud-obb.v1` object: the frame, and the first box's
/// fields at the top level as well as in `boxes`.
#[derive(Serialize)]
struct CloudObbOutput<'a> {
    schema: String,
    input: Input<'a>,
    pose_frame: &'static str,
    camera_to_platform: [[f64; 4]; 4],
    camera_height_m: f64,
    camera_tilt_deg: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    plane: Option<PlaneOutput>,
    #[serde(flatten)]
    first: Option<&'a BoxFit>,
    boxes: &'a [BoxFit],
    rejected: &'a [Rejected],
    filter: FilterOutput<'a>,
}

/// The fitted support plane, when the rig had no `camera_to_platform`.
#[derive(Serialize)]
struct PlaneOutput {
    residual_m: f64,
    inlier_fraction: f64,
    inlier_count: usize,
    surface: &'static str,
    plate_offset_m: Option<f64>,
    plate_offset_sigma_m: Option<f64>,
    wheel_tops: &'static str,
}

/// What the filtering did, with the non-finite points the reading dropped.
#[derive(Serialize)]
struct FilterOutput<'a> {
    #[serde(flatten)]
    stats: &'a FilterStats,
    nonfinite_count: usize,
}

/// The result object of one frame (and its top view, when asked for).
fn pose_json(pose: &BoxPose, input: Input, viz: Option<&Path>) -> Result<Value> {
    let t = &pose.camera_to_platform;
    let optical = t.rotation * Vector3::z();
    let out = CloudObbOutput {
        schema: schema("cloud-obb"),
        input,
        pose_frame: match pose.source {
            PlatformSource::Rig => "platform",
            PlatformSource::FittedPlane { .. } => "fitted_plane",
        },
        camera_to_platform: isometry_to_rows(t),
        camera_height_m: t.translation.vector.z,
        camera_tilt_deg: (-optical.z).clamp(-1.0, 1.0).acos().to_degrees(),
        plane: match pose.source {
            PlatformSource::FittedPlane { fit, conveying } => {
                let measured = conveying.filter(|c| c.measured);
                Some(PlaneOutput {
                    residual_m: fit.residual_m,
                    inlier_fraction: fit.inlier_fraction,
                    inlier_count: fit.inlier_count,
                    surface: if measured.is_some() { "wheel_tops" } else { "plate" },
                    plate_offset_m: measured.map(|c| c.offset_m),
                    plate_offset_sigma_m: measured.map(|c| c.sigma_m),
                    wheel_tops: freightsense::cloud::conveying::state_name(conveying.as_ref()),
                })
            }
            PlatformSource::Rig => None,
        },
        first: pose.result.boxes.first(),
        boxes: &pose.result.boxes,
        rejected: &pose.result.rejected,
        filter: FilterOutput { stats: &pose.result.stats, nonfinite_count: pose.nonfinite_count },
    };
    if let Some(path) = viz {
        let img = freightsense::viz::top_view(&pose.result, 900);
        freightsense::io::image::save_rgb(path, &img)?;
    }
    Ok(freightsense::io::json::value_of(&out))
}

/// Every depth frame of a folder, one JSON line each in time order, frames in parallel.
fn run_frames(a: &Args, s: &Setup, dir: &Path) -> Result<ExitCode> {
    let (frames, range) = a.batch_args.window()?.select(list_depth_frames(dir)?);
    let rig_path = a.rig.clone().unwrap_or_else(|| dir.join("rig.json"));
    let rig = Rig::load(&rig_path)?;
    let rays = rig.camera.normalized_grid();
    super::viz_folder(a.viz.as_deref())?;
    let mut batch = a.batch_args.batch("cloud-obb", Some(frames.len() as u64), dir, range)?;
    let measure = |f: &FrameFile| -> Result<Value> {
        let depth = freightsense::io::image::load_depth(&f.path, rig.depth_scale)?;
        let pose = depth_pose(s, &rig, &rays, &depth, a.stride, &f.path)?;
        let viz = a.viz.as_ref().map(|v| v.join(format!("{}.png", f.name)));
        pose_json(&pose, Input::Depth { depth: &f.path, rig: Some(&rig_path) }, viz.as_deref())
    };
    batch.frames(frames, "depth", measure)?;
    batch.finish()
}

/// Every depth image or point cloud of a recording, one JSON line each in
/// log-time order, messages decoded and fitted in parallel.
fn run_mcap(a: &Args, s: &Setup, mcap: &Path) -> Result<ExitCode> {
    use freightsense::io::mcap::{DEFAULT_DEPTH_TOPIC, DEFAULT_POINTS_TOPIC, Message};
    use freightsense::io::messages::{Content, ImageHeader, decode_depth, decode_points, image_header};
    let rec = a.batch_args.open_recording(mcap)?;
    let images = [Content::Image, Content::CompressedImage];
    let topic = match a.topic.as_deref() {
        Some(t) => t,
        None if !rec.has(&images, DEFAULT_DEPTH_TOPIC) && rec.has(&[Content::PointCloud], DEFAULT_POINTS_TOPIC) => {
            DEFAULT_POINTS_TOPIC
        }
        None => DEFAULT_DEPTH_TOPIC,
    };
    let (channel, format) =
        rec.channel(&[Content::Image, Content::CompressedImage, Content::PointCloud], Some(topic), topic, false)?;
    let points = format.content == Content::PointCloud;
    let rig = match &a.rig {
        Some(p) => Some(Rig::load(p)?),
        None if points => None,
        None => {
            let sibling = topic.rsplit_once('/').map(|(base, _)| format!("{base}/camera_info"));
            let info = a.camera_info_topic.clone().or(sibling.filter(|t| rec.has(&[Content::CameraInfo], t)));
            Some(Rig::from_camera(rec.camera_info(info.as_deref())?))
        }
    };
    let rays = rig.as_ref().map(|r| r.camera.normalized_grid()).unwrap_or_default();
    super::viz_folder(a.viz.as_deref())?;
    let mut batch = a.batch_args.batch("cloud-obb", None, mcap, rec.shard_range(&a.batch_args.window()?))?;
    let draw = batch.records();
    let measure = |m: &Message| -> Result<super::Measured> {
        let t = m.log_time_ns;
        let label = PathBuf::from(format!("{}@{t}", mcap.display()));
        let input = Input::Mcap { mcap, topic, rig: a.rig.as_deref() };
        let (pose, header, camera) = match &rig {
            Some(rig) if !points => {
                let depth =
                    decode_depth(format, m.payload(&label)?, rig.depth_scale).map_err(|e| Error::format(&label, e))?;
                let header = if draw { image_header(format, m.payload(&label)?) } else { ImageHeader::default() };
                (depth_pose(s, rig, &rays, &depth, a.stride, &label)?, header, Some(&rig.camera))
            }
            _ => {
                let c = decode_points(format, m.payload(&label)?).map_err(|e| Error::format(&label, e))?;
                let cloud = PointCloud { frame: CloudFrame::Camera, points: c.points, colors: None };
                let platform = rig.as_ref().and_then(|r| r.camera_to_platform);
                let mut pose = box_pose(cloud, platform.as_ref(), &s.params, &s.plane)?;
                pose.nonfinite_count += c.nonfinite_count;
                (pose, ImageHeader { stamp_ns: 0, frame_id: c.frame_id }, None)
            }
        };
        let viz = a.viz.as_ref().map(|v| v.join(format!("{t}.png")));
        let mut out = super::Measured::from(pose_json(&pose, input, viz.as_deref())?);
        if draw {
            use freightsense::io::foxglove::{box_outlines, box_scene};
            let boxes: Vec<_> = pose.result.boxes.iter().map(|b| (b.center_m, b.size_m, b.yaw_deg)).collect();
            if let Some(camera) = camera {
                out.image = box_outlines(camera, &pose.camera_to_platform, &boxes);
            }
            out.scene = Some(box_scene(&pose.camera_to_platform, &header.frame_id, &boxes));
            out.stamp_ns = Some(header.stamp_ns);
        }
        Ok(out)
    };
    super::ordered_parallel(
        rec.messages(channel, &a.batch_args.window()?)?,
        |m| (m.log_time_ns, measure(&m)),
        |(t, r)| batch.emit(&t.to_string(), Some(t), ("mcap", mcap), r),
    )?;
    batch.finish()
}
