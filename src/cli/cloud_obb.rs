//! `cloud-obb`: box pose (yaw, centre, size) from a point cloud or a depth frame.

use super::{emit_or_fail, parse_pair};
use freightsense::cloud::boxfit::{BoxFit, BoxParams};
use freightsense::cloud::filter::Crop;
use freightsense::cloud::filter::platform_crop;
use freightsense::cloud::plane::PlaneParams;
use freightsense::io::json::schema;
use freightsense::io::ply;
use freightsense::pose::{PlatformSource, box_pose, box_pose_above};
use freightsense::rig::{Rig, isometry_to_rows};
use freightsense::{Error, Result};
use nalgebra::Vector3;
use serde_json::{Value, json};
use std::path::PathBuf;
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
    #[arg(long, value_name = "F", conflicts_with = "depth", required_unless_present = "depth")]
    ply: Option<PathBuf>,
    /// Depth image, 16-bit PNG registered to the rig's camera (needs --rig).
    #[arg(long, value_name = "F", requires = "rig")]
    depth: Option<PathBuf>,
    /// Camera rig (rig.json, or a ROS CameraInfo YAML for intrinsics only).
    #[arg(long, value_name = "F")]
    rig: Option<PathBuf>,
    /// Use every N-th depth pixel in u and v (1 = all).
    #[arg(long, default_value_t = 1, value_name = "N")]
    stride: u32,
    /// Lowest height above the surface that is kept, metres (just above the wheels' noise).
    #[arg(long, default_value_t = 0.02, value_name = "M")]
    min_height_m: f32,
    /// Highest height above the surface that is kept, metres.
    #[arg(long, default_value_t = 1.5, value_name = "M")]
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
    #[arg(long, default_value_t = 6, value_name = "N")]
    min_neighbors: usize,
    /// Clusters with fewer points are debris, not boxes.
    #[arg(long, default_value_t = 100, value_name = "N")]
    min_cluster_points: usize,
    /// A box's top face must be at least this wide, metres; thinner upright objects (a laptop, a board) are rejected.
    #[arg(long, default_value_t = 0.04, value_name = "M")]
    min_top_width_m: f64,
    /// Long and short side closer than this report `square: true` and yaw in [-45, 45), metres.
    #[arg(long, default_value_t = 0.01, value_name = "M")]
    square_tolerance_m: f64,
    /// Support-plane RANSAC inlier band when the rig has no camera_to_platform, metres.
    #[arg(long, default_value_t = 0.02, value_name = "M")]
    plane_threshold_m: f64,
    /// Write a top view of points, clusters, edges and fitted rectangles to this PNG.
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(Error::Invalid(format!("--{name} must be positive, got {v}"))) }
}

pub fn run(a: Args) -> Result<ExitCode> {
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
    let rig = a.rig.as_deref().map(Rig::load).transpose()?;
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
    let platform = rig.as_ref().and_then(|r| r.camera_to_platform);
    let stdin_name = std::path::Path::new("<stdin>");
    let (pose, input) = match (&a.ply, &a.depth) {
        (Some(ply), _) => {
            let input = json!({"ply": ply, "rig": a.rig});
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
                    box_pose_above(f.points, f.input_count, f.nonfinite_count, PlatformSource::Rig, &t, &params)?
                }
                None => {
                    let cloud = if from_stdin {
                        ply::parse_ply(&mut std::io::stdin().lock()).map_err(|m| Error::format(stdin_name, m))?
                    } else {
                        ply::read_ply(ply)?
                    };
                    box_pose(cloud, None, &params, &plane)?
                }
            };
            (pose, input)
        }
        (None, Some(depth_path)) => {
            let rig = rig.as_ref().expect("clap requires --rig with --depth");
            let depth = freightsense::io::image::load_depth(depth_path, rig.depth_scale)?;
            rig.check_size(depth.width, depth.height, depth_path)?;
            let cloud = depth.to_cloud_with(&rig.camera, a.stride);
            (box_pose(cloud, platform.as_ref(), &params, &plane)?, json!({"depth": depth_path, "rig": a.rig}))
        }
        (None, None) => unreachable!("clap requires --ply or --depth"),
    };

    let t = &pose.camera_to_platform;
    let optical = t.rotation * Vector3::z();
    let mut out = json!({
        "schema": schema("cloud-obb"),
        "input": input,
        "frame": match pose.source { PlatformSource::Rig => "platform", PlatformSource::FittedPlane(_) => "fitted_plane" },
        "camera_to_platform": isometry_to_rows(t),
        "camera_height_m": t.translation.vector.z,
        "camera_tilt_deg": (-optical.z).clamp(-1.0, 1.0).acos().to_degrees(),
    });
    if let PlatformSource::FittedPlane(fit) = pose.source {
        out["plane"] = json!({
            "residual_m": fit.residual_m,
            "inlier_fraction": fit.inlier_fraction,
            "inlier_count": fit.inlier_count,
        });
    }
    let boxes: Vec<Value> = pose.result.boxes.iter().map(box_json).collect();
    if let (Value::Object(top), Value::Object(first)) = (&mut out, &boxes[0]) {
        for (k, v) in first {
            top.insert(k.clone(), v.clone());
        }
    }
    let mut filter = serde_json::to_value(&pose.result.stats).expect("stats serialise");
    filter["nonfinite_count"] = json!(pose.nonfinite_count);
    out["boxes"] = Value::Array(boxes);
    out["rejected"] = serde_json::to_value(&pose.result.rejected).expect("rejected serialise");
    out["filter"] = filter;
    if let Some(path) = &a.viz {
        let img = freightsense::viz::top_view(&pose.result, 900);
        freightsense::io::image::save_rgb(path, &img)?;
    }
    emit_or_fail(&out)?;
    Ok(ExitCode::SUCCESS)
}

fn box_json(b: &BoxFit) -> Value {
    serde_json::to_value(b).expect("a box serialises")
}
