//! `fuse`: the box pose from the cloud and the image together.

use super::emit_or_fail;
use super::hough_angle::{ImageArgs, Upstream, load_rgb_for, read_cloud_obb};
use freightsense::cloud::boxfit::BoxParams;
use freightsense::cloud::plane::PlaneParams;
use freightsense::fusion::{CloudBox, FuseParams, FusedBox, SideEdge, View, fuse, fuse_frame};
use freightsense::io::json::{expect_schema, read_values, schema, shown};
use freightsense::pose::box_pose;
use freightsense::rig::{Rig, isometry_to_rows};
use freightsense::{Error, Result};
use serde_json::{Value, json};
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
    #[arg(long, value_name = "F", requires_all = ["depth", "rig"], conflicts_with_all = ["obb", "hough"], required_unless_present = "obb")]
    rgb: Option<PathBuf>,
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
    #[arg(long, default_value_t = 1.0, value_name = "DEG")]
    agree_deg: f64,
    /// An image side counts only within this distance of the cloud's side on the top plane, metres.
    #[arg(long, default_value_t = 0.012, value_name = "M")]
    max_offset_m: f64,
    /// Weight of the image's yaw against the cloud's in the mean (1 = equal).
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    image_weight: f64,
    /// Pixels added around each box's projected bounds.
    #[arg(long, default_value_t = 20.0, value_name = "PX")]
    margin_px: f64,
    #[command(flatten)]
    image: ImageArgs,
    /// Write the frame with each fused outline and the cloud (orange), image (cyan) and fused (white) yaw.
    #[arg(long, value_name = "F.png", requires = "rgb")]
    viz: Option<PathBuf>,
}

/// The sides of each `hough-angle` box, matched to the cloud boxes by where
/// they lie on the platform (empty for a box the image saw nothing of).
fn read_hough_sides(path: &Path, boxes: &[CloudBox]) -> Result<Vec<Vec<SideEdge>>> {
    let v = read_values(path)?.swap_remove(0);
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

pub fn run(a: Args) -> Result<ExitCode> {
    let image = a.image.params()?;
    for (name, v) in [("agree-deg", a.agree_deg), ("max-offset-m", a.max_offset_m), ("image-weight", a.image_weight)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::Invalid(format!("--{name} must be a non-negative number, got {v}")));
        }
    }
    let rules = FuseParams { agree_deg: a.agree_deg, max_offset_m: a.max_offset_m, image_weight: a.image_weight };
    let (fused, camera_to_platform, input) = match (&a.rgb, &a.depth, &a.obb, &a.hough) {
        (Some(rgb_path), Some(depth_path), _, _) => {
            let rig_path = a.rig.as_ref().expect("clap requires --rig with --rgb");
            let rig = Rig::load(rig_path)?;
            // The colour image decodes while the cloud stage runs.
            let (rgb, cloud) = rayon::join(
                || load_rgb_for(rgb_path, Some(&rig)),
                || -> Result<_> {
                    let depth = freightsense::io::image::load_depth(depth_path, rig.depth_scale)?;
                    rig.check_size(depth.width, depth.height, depth_path)?;
                    let cloud = depth.to_cloud_with(&rig.camera, 1);
                    box_pose(cloud, rig.camera_to_platform.as_ref(), &BoxParams::default(), &PlaneParams::default())
                },
            );
            let rgb = rgb?;
            let pose = cloud?;
            let boxes: Vec<CloudBox> = pose.result.boxes.iter().map(CloudBox::from).collect();
            let view = View { camera: &rig.camera, camera_to_platform: &pose.camera_to_platform };
            let results = fuse_frame(&rgb, &view, &boxes, a.margin_px, &image, &rules);
            if let Some(path) = &a.viz {
                let f: Vec<FusedBox> = results.iter().map(|r| r.fused.clone()).collect();
                freightsense::io::image::save_rgb(path, &freightsense::viz::fuse_overlay(&rgb, &view, &f))?;
            }
            let fused: Vec<FusedBox> = results.into_iter().map(|r| r.fused).collect();
            (fused, pose.camera_to_platform, json!({"rgb": rgb_path, "depth": depth_path, "rig": rig_path}))
        }
        (_, _, Some(obb), Some(hough)) => {
            if obb == Path::new("-") && hough == Path::new("-") {
                return Err(Error::Invalid("--obb and --hough cannot both read stdin".into()));
            }
            let Upstream { boxes, camera_to_platform } = read_cloud_obb(obb)?;
            let sides = read_hough_sides(hough, &boxes)?;
            let fused: Vec<FusedBox> = boxes.iter().zip(&sides).map(|(b, s)| fuse(b, s, &rules)).collect();
            (fused, camera_to_platform, json!({"obb": obb, "hough": hough}))
        }
        _ => unreachable!("clap requires --rgb --depth --rig or --obb --hough"),
    };
    let boxes: Vec<Value> = fused.iter().map(|f: &FusedBox| serde_json::to_value(f).expect("serialises")).collect();
    let mut out = json!({
        "schema": schema("fuse"),
        "input": input,
        "camera_to_platform": isometry_to_rows(&camera_to_platform),
    });
    if let (Value::Object(top), Some(Value::Object(first))) = (&mut out, boxes.first()) {
        for (k, v) in first {
            top.insert(k.clone(), v.clone());
        }
    }
    out["boxes"] = Value::Array(boxes);
    emit_or_fail(&out)?;
    Ok(ExitCode::SUCCESS)
}
