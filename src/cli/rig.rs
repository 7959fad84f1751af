//! `rig fit` and `rig check`: make a camera mounting from a frame of the
//! empty platform, and check one before a shift.

use super::{emit_output, parse_xy};
use freightsense::height_layers::Rays;
use freightsense::io::json::schema;
use freightsense::io::rig::{Rig, camera_info_from_yaml, isometry_to_rows};
use freightsense::rig::{
    Origin, Surface, SurfaceFit, SurfaceKind, SurfaceParams, check_mount, fit_surface, platform_frame,
};
use freightsense::{Error, ErrorKind, Result};
use nalgebra::{Isometry3, Point3};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Make or check a camera mounting (rig.json) from a depth frame of the empty platform.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    action: Action,
}

#[derive(Debug, clap::Subcommand)]
enum Action {
    Fit(FitArgs),
    Check(CheckArgs),
}

/// The inputs both share.
#[derive(Debug, clap::Args)]
struct FrameInput {
    /// Depth image (16-bit PNG) of the empty platform, trailer or floor.
    #[arg(long, value_name = "F", required_unless_present = "mcap", conflicts_with = "mcap")]
    depth: Option<PathBuf>,
    /// An MCAP recording of the empty platform: every depth frame is fitted and the spread reported.
    #[arg(long, value_name = "F.mcap")]
    mcap: Option<PathBuf>,
    /// With --mcap: the depth topic (ROS 2 or Foxglove image, 16-bit mm or 32-bit m; default: the RealSense wrapper's aligned depth).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    depth_topic: Option<String>,
    /// Colour image of the same frame, registered to the depth: the tag of --tag-id, the background of --viz.
    #[arg(long, value_name = "F")]
    rgb: Option<PathBuf>,
    /// Surface RANSAC inlier band, metres.
    #[arg(long, default_value_t = SurfaceParams::default().ransac.threshold_m, value_name = "M")]
    plane_threshold_m: f64,
    /// Depth farther than this is not used, metres.
    #[arg(long, default_value_t = SurfaceParams::default().max_range_m, value_name = "M")]
    max_range_m: f64,
    /// The surface objects rest on: `auto` takes the tops of wheels or rollers standing 4–60 mm out of
    /// the fitted plate when they are seen all over it, else the plate; `plate` always the plate.
    #[arg(long, value_enum, default_value_t = SurfaceArg::Auto, value_name = "WHICH", conflicts_with = "plate_offset_m")]
    surface: SurfaceArg,
    /// The surface objects rest on is this far above the fitted plate (the wheels' or rollers' datasheet
    /// figure, for a deck too noisy to measure them), metres.
    #[arg(long, value_name = "M")]
    plate_offset_m: Option<f64>,
    /// Draw the depth with the surface's inliers, the origin and the axes to this PNG.
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
}

/// Which surface `rig fit` and `rig check` measure from.
#[derive(Debug, Clone, Copy, PartialEq, clap::ValueEnum)]
enum SurfaceArg {
    /// The wheel or roller tops when a deck is seen, else the plate.
    Auto,
    /// The fitted plate.
    Plate,
}

/// Fit the surface and write a complete rig with its camera_to_platform.
///
/// The plane fixes z and the camera height; the origin and x come from two
/// pixels on the surface (--origin-px, --x-px), from the surface's
/// rectangular outline (--outline: its centre, x along its long side), or by
/// default from the point below the camera with x along the camera's x.
#[derive(Debug, clap::Args)]
struct FitArgs {
    #[command(flatten)]
    frame: FrameInput,
    /// Intrinsics: a rig.json (its camera_to_platform is replaced) or a ROS CameraInfo YAML.
    #[arg(long, value_name = "F", required_unless_present = "camera_info", conflicts_with = "camera_info")]
    rig: Option<PathBuf>,
    /// Intrinsics from a ROS CameraInfo: a YAML (calibration file or message dump) or an MCAP recording's
    /// sensor_msgs/msg/CameraInfo (CDR) or foxglove.CameraCalibration (JSON, protobuf).
    #[arg(long, value_name = "F")]
    camera_info: Option<PathBuf>,
    /// With --camera-info F.mcap: the CameraInfo topic (default: the RealSense wrapper's /camera/camera/color/camera_info).
    #[arg(long, value_name = "TOPIC", requires = "camera_info")]
    camera_info_topic: Option<String>,
    /// Metres per depth unit, with --camera-info.
    #[arg(long, default_value_t = Rig::DEFAULT_DEPTH_SCALE, value_name = "M")]
    depth_scale: f64,
    /// The platform origin's pixel `u,v` (on the surface; needs --x-px).
    #[arg(long, value_name = "U,V", value_parser = parse_xy, requires = "x_px", conflicts_with = "outline")]
    origin_px: Option<[f64; 2]>,
    /// A pixel `u,v` on the surface along the platform's +x from the origin.
    #[arg(long, value_name = "U,V", value_parser = parse_xy, requires = "origin_px")]
    x_px: Option<[f64; 2]>,
    /// Origin at the centre of the surface's rectangular outline, x along its long side.
    #[arg(long, conflicts_with = "tag_id")]
    outline: bool,
    /// Origin at the centre of this AprilTag lying on the surface, x along the tag's x axis (the
    /// conveying direction); the tag is found in --rgb, which must be registered to the depth.
    #[arg(long, value_name = "N", requires_all = ["tag_size", "rgb"], conflicts_with = "origin_px")]
    tag_id: Option<u32>,
    /// With --tag-id: the tag's side between its detection corners, metres (see `tag-pose --help`).
    #[arg(long, value_name = "M", value_parser = super::parse_tag_size, requires = "tag_id")]
    tag_size: Option<f64>,
    /// With --tag-id: the tag's family.
    #[arg(long, value_name = "NAME", default_value = "tag36h11", requires = "tag_id")]
    tag_family: freightsense::tag_pose::Family,
    /// Write the rig file here (only the rig's own keys, so it loads as any rig).
    #[arg(long, value_name = "F")]
    out: Option<PathBuf>,
}

/// Compare a frame of the empty platform with a rig; exit 1 when the mounting moved.
#[derive(Debug, clap::Args)]
struct CheckArgs {
    #[command(flatten)]
    frame: FrameInput,
    /// The rig to check (needs camera_to_platform).
    #[arg(long, value_name = "F")]
    rig: PathBuf,
    /// The surface may tilt this much against the rig's, degrees.
    #[arg(long, default_value_t = 0.5, value_name = "DEG")]
    max_tilt_deg: f64,
    /// The camera height may differ this much from the rig's, metres.
    #[arg(long, default_value_t = 0.005, value_name = "M")]
    max_height_error_m: f64,
}

/// One fitted depth frame: its time (from a recording) and the fit.
struct Fitted {
    timestamp_ns: Option<u64>,
    depth: freightsense::depth::DepthImage,
    surface: SurfaceFit,
}

/// Fits the `--depth` frame, or every frame of the `--mcap` recording.
fn load_frames(f: &FrameInput, rig: &Rig) -> Result<Vec<Fitted>> {
    for (name, v) in [("plane-threshold-m", f.plane_threshold_m), ("max-range-m", f.max_range_m)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::Invalid(format!("--{name} must be positive, got {v}")));
        }
    }
    if let Some(m) = f.plate_offset_m
        && !(m.is_finite() && (0.0..=0.2).contains(&m))
    {
        return Err(Error::Invalid(format!("--plate-offset-m must be between 0 and 0.2 m, got {m}")));
    }
    let frames: Vec<(Option<u64>, freightsense::depth::DepthImage, &Path)> = match (&f.depth, &f.mcap) {
        (Some(p), _) => vec![(None, freightsense::io::image::load_depth(p, rig.depth_scale)?, p.as_path())],
        (None, Some(m)) => {
            use freightsense::io::{
                mcap::{DEFAULT_DEPTH_TOPIC, Recording, Window},
                messages::decode_depth,
            };
            let rec = Recording::open(m)?;
            let (channel, kind) = rec.image_channel(f.depth_topic.as_deref(), DEFAULT_DEPTH_TOPIC)?;
            let mut frames = Vec::new();
            for msg in rec.messages(channel, &Window::default())? {
                let msg = msg?;
                let d = decode_depth(kind, msg.payload(m)?, rig.depth_scale)
                    .map_err(|e| Error::format(m, format!("{} at {} ns: {e}", channel.topic, msg.log_time_ns)))?;
                frames.push((Some(msg.log_time_ns), d, m.as_path()));
            }
            frames
        }
        (None, None) => return Err(super::usage("--depth or --mcap")),
    };
    let defaults = SurfaceParams::default();
    let params = SurfaceParams {
        max_range_m: f.max_range_m,
        ransac: freightsense::cloud::plane::PlaneParams { threshold_m: f.plane_threshold_m, ..defaults.ransac },
        surface: match (f.plate_offset_m, f.surface) {
            (Some(m), _) => Surface::AbovePlate(m),
            (None, SurfaceArg::Auto) => defaults.surface,
            (None, SurfaceArg::Plate) => Surface::Plate,
        },
        ..defaults
    };
    if frames.is_empty() {
        return Err(Error::Invalid("no depth frame to fit".into()));
    }
    let fitted: Vec<Fitted> = frames
        .into_iter()
        .map(|(timestamp_ns, depth, path)| {
            rig.check_size(depth.width, depth.height, path)?;
            let surface = fit_surface(&depth, &Rays::of(&rig.camera), &params)?;
            Ok(Fitted { timestamp_ns, depth, surface })
        })
        .collect::<Result<_>>()?;
    // Once, not per frame of a recording.
    if let Some(c) = fitted.iter().filter_map(|f| f.surface.conveying).find(|c| !c.measured) {
        eprintln!(
            "freightsense rig: warning: wheel tops seen about {:.0} mm above the plate, but too few clear of the depth \
             noise to measure their height: the plate is the surface (--plate-offset-m gives the wheels' height)",
            c.offset_m * 1000.0
        );
    }
    Ok(fitted)
}

/// One frame of a recording: its fit, and for `rig check` its check.
#[derive(Serialize)]
struct FrameOutput {
    timestamp_ns: Option<u64>,
    height_m: f64,
    tilt_deg: f64,
    residual_m: f64,
    inlier_fraction: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    check_tilt_deg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    height_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ok: Option<bool>,
}

/// How far a recording's frames spread.
#[derive(Serialize)]
struct SpreadOutput {
    height_m: f64,
    tilt_deg: f64,
    normal_deg: f64,
}

/// The surface fit both reports carry.
#[derive(Serialize)]
struct SurfaceOutput {
    surface: &'static str,
    plate_offset_m: Option<f64>,
    plate_offset_sigma_m: Option<f64>,
    wheel_tops: Option<&'static str>,
    wheel_groups: Option<usize>,
    wheel_cover: Option<f64>,
    wheel_snr: Option<f64>,
    residual_m: f64,
    inlier_fraction: f64,
    inlier_count: usize,
    height_m: f64,
    sigma_height_m: f64,
    sigma_tilt_deg: f64,
    fill_fraction: f64,
    median_depth_m: f64,
    depth_noise_m: f64,
    depth_noise_d455_model_m: f64,
    depth_noise_ratio: f64,
}

/// The `freightsense.rig-fit.v1` object.
#[derive(Serialize)]
struct RigFitOutput {
    schema: String,
    #[serde(flatten)]
    surface: SurfaceOutput,
    rig: Value,
    tilt_deg: f64,
    origin: &'static str,
    camera_to_platform: [[f64; 4]; 4],
    #[serde(skip_serializing_if = "Option::is_none")]
    frames: Option<Vec<FrameOutput>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    spread: Option<SpreadOutput>,
}

/// The `freightsense.rig-check.v1` object: the worst frame's check.
#[derive(Serialize)]
struct RigCheckOutput {
    schema: String,
    #[serde(flatten)]
    surface: SurfaceOutput,
    #[serde(skip_serializing_if = "Option::is_none")]
    frames: Option<Vec<FrameOutput>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    spread: Option<SpreadOutput>,
    rig: Value,
    tilt_deg: f64,
    height_error_m: f64,
    camera_tilt_deg: f64,
    max_tilt_deg: f64,
    max_height_error_m: f64,
    ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<super::ErrorBody>,
}

/// Per-frame figures and their spread, for a recording.
fn frames_output(frames: &[Fitted]) -> (Vec<FrameOutput>, SpreadOutput) {
    let list = frames
        .iter()
        .map(|f| FrameOutput {
            timestamp_ns: f.timestamp_ns,
            height_m: f.surface.camera_height_m,
            tilt_deg: f.surface.tilt_deg,
            residual_m: f.surface.fit.residual_m,
            inlier_fraction: f.surface.fit.inlier_fraction,
            check_tilt_deg: None,
            height_error_m: None,
            ok: None,
        })
        .collect();
    let spread = |g: fn(&Fitted) -> f64| {
        let v: Vec<f64> = frames.iter().map(g).collect();
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    let normals: Vec<_> = frames.iter().map(|f| f.surface.fit.plane.normal).collect();
    let mut normal_spread = 0.0f64;
    for a in &normals {
        for b in &normals {
            normal_spread = normal_spread.max(a.angle(b).to_degrees());
        }
    }
    let spread = SpreadOutput {
        height_m: spread(|f| f.surface.camera_height_m),
        tilt_deg: spread(|f| f.surface.tilt_deg),
        normal_deg: normal_spread,
    };
    (list, spread)
}

/// The figures both reports carry.
fn surface_output(s: &SurfaceFit, f: &FrameInput) -> SurfaceOutput {
    let searched = f.plate_offset_m.is_none() && f.surface == SurfaceArg::Auto;
    let model = freightsense::depth::d455_depth_sigma_m(s.median_depth_m);
    SurfaceOutput {
        surface: match s.surface {
            SurfaceKind::WheelTops => "wheel_tops",
            SurfaceKind::Plate => "plate",
            SurfaceKind::GivenOffset => "given_offset",
        },
        plate_offset_m: (s.surface != SurfaceKind::Plate).then_some(s.offset_m),
        plate_offset_sigma_m: s.conveying.filter(|_| s.surface == SurfaceKind::WheelTops).map(|c| c.sigma_m),
        wheel_tops: searched.then(|| freightsense::cloud::conveying::state_name(s.conveying.as_ref())),
        wheel_groups: s.conveying.map(|c| c.groups),
        wheel_cover: s.conveying.map(|c| c.cover),
        wheel_snr: s.conveying.map(|c| c.snr),
        residual_m: s.fit.residual_m,
        inlier_fraction: s.fit.inlier_fraction,
        inlier_count: s.fit.inlier_count,
        height_m: s.camera_height_m,
        sigma_height_m: s.sigma_height_m,
        sigma_tilt_deg: s.sigma_tilt_deg,
        fill_fraction: s.fill_fraction,
        median_depth_m: s.median_depth_m,
        depth_noise_m: s.depth_noise_m,
        depth_noise_d455_model_m: model,
        depth_noise_ratio: s.depth_noise_m / model,
    }
}

fn viz(
    path: &Path,
    f: &FrameInput,
    depth: &freightsense::depth::DepthImage,
    rig: &Rig,
    s: &SurfaceFit,
    t: &Isometry3<f64>,
) -> Result<()> {
    let mut img = match &f.rgb {
        Some(p) => {
            let rgb = freightsense::io::image::load_rgb(p)?;
            rig.check_size(rgb.width(), rgb.height(), p)?;
            rgb
        }
        None => {
            let far = s.median_depth_m * 2.0;
            image::RgbImage::from_fn(depth.width, depth.height, |u, v| {
                let g = depth.metres(u, v).map_or(0, |z| (255.0 * (1.0 - z / far).clamp(0.1, 1.0)) as u8);
                image::Rgb([g, g, g])
            })
        }
    };
    for &i in &s.inlier_pixels {
        let (u, v) = (i % depth.width, i / depth.width);
        let p = img.get_pixel_mut(u, v);
        p.0 = [p.0[0] / 2, (p.0[1] / 2).saturating_add(110), p.0[2] / 2];
    }
    let to_cam = t.inverse();
    let px = |x: f64, y: f64| rig.camera.project(&(to_cam * Point3::new(x, y, 0.0))).map(|p| (p.x as f32, p.y as f32));
    if let Some(o) = px(0.0, 0.0) {
        for (axis, color) in [((0.2, 0.0), [230, 40, 40]), ((0.0, 0.2), [40, 230, 40])] {
            if let Some(e) = px(axis.0, axis.1) {
                for d in [-1.0f32, 0.0, 1.0] {
                    imageproc::drawing::draw_line_segment_mut(
                        &mut img,
                        (o.0 + d, o.1),
                        (e.0 + d, e.1),
                        image::Rgb(color),
                    );
                }
            }
        }
        imageproc::drawing::draw_filled_circle_mut(&mut img, (o.0 as i32, o.1 as i32), 5, image::Rgb([255, 255, 255]));
    }
    freightsense::io::image::save_rgb(path, &img)
}

/// The pose of tag `id` in `--rgb`, for the platform origin.
fn tag_origin(a: &FitArgs, id: u32, rig: &Rig) -> Result<Origin> {
    use freightsense::tag_pose::{Detector, DetectorParams, PoseParams, TagKey, TagSizes, gray_bt601, observe};
    let (Some(path), Some(size)) = (&a.frame.rgb, a.tag_size) else {
        return Err(super::usage("--rgb and --tag-size with --tag-id"));
    };
    let rgb = freightsense::io::image::load_rgb(path)?;
    rig.check_size(rgb.width(), rgb.height(), path)?;
    let mut det = Detector::new(&DetectorParams { families: vec![a.tag_family], ..Default::default() })?;
    let sizes = TagSizes { default_m: Some(size), ..Default::default() };
    let seen = observe(&mut det, &gray_bt601(&rgb), &rig.camera, &sizes, &PoseParams::default());
    let key = TagKey { family: a.tag_family, id };
    let name = format!("{} id {id}", a.tag_family);
    match seen.iter().find(|o| o.key() == key) {
        Some(o) => match &o.pose {
            Some(p) => Ok(Origin::Tag { tag_to_camera: p.tag_to_camera, name }),
            None => {
                Err(Error::not_found(ErrorKind::NoTag, format!("{}: {name} is seen but gives no pose", path.display())))
            }
        },
        None => {
            let ids: Vec<String> = seen.iter().map(|o| o.detection.id.to_string()).collect();
            Err(Error::not_found(
                ErrorKind::NoTag,
                format!(
                    "{}: {name} is not in the image (seen: {})",
                    path.display(),
                    if ids.is_empty() { "no tag".to_string() } else { ids.join(", ") }
                ),
            ))
        }
    }
}

fn run_fit(a: FitArgs) -> Result<ExitCode> {
    let mut rig = match (&a.rig, &a.camera_info) {
        (Some(p), _) => Rig::load(p)?,
        (None, Some(p)) => {
            let camera = if freightsense::io::mcap::is_mcap(p) {
                freightsense::io::mcap::Recording::open(p)?.camera_info(a.camera_info_topic.as_deref())?
            } else {
                if a.camera_info_topic.is_some() {
                    return Err(Error::Invalid("--camera-info-topic belongs to an MCAP --camera-info".into()));
                }
                let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
                camera_info_from_yaml(&text).map_err(|m| Error::format(p, m))?
            };
            if !(a.depth_scale.is_finite() && a.depth_scale > 0.0) {
                return Err(Error::Invalid(format!("--depth-scale must be positive, got {}", a.depth_scale)));
            }
            Rig { depth_scale: a.depth_scale, ..Rig::from_camera(camera) }
        }
        (None, None) => return Err(super::usage("--rig or --camera-info")),
    };
    let mut frames = load_frames(&a.frame, &rig)?;
    let (list, spread) = frames_output(&frames);
    // With several frames the rig is the fit of the median frame by height.
    frames.sort_by(|x, y| x.surface.camera_height_m.total_cmp(&y.surface.camera_height_m));
    let Fitted { depth, surface, .. } = frames.swap_remove(frames.len() / 2);
    let origin = match (a.origin_px, a.x_px, a.outline, a.tag_id) {
        (Some(o), Some(x), _, _) => Origin::Pixels { origin_px: (o[0], o[1]), x_px: (x[0], x[1]) },
        (_, _, true, _) => Origin::Outline,
        (_, _, _, Some(id)) => tag_origin(&a, id, &rig)?,
        _ => Origin::Foot,
    };
    let t = platform_frame(&surface, &rig.camera, &depth, &origin)?;
    rig.camera_to_platform = Some(t);
    let rig_json = rig.to_json();
    if let Some(out) = &a.out {
        std::fs::write(out, freightsense::io::json::pretty(&rig_json)).map_err(|e| Error::io(out, e))?;
    }
    if let Some(v) = &a.frame.viz {
        viz(v, &a.frame, &depth, &rig, &surface, &t)?;
    }
    let recording = a.frame.mcap.is_some();
    let o = RigFitOutput {
        schema: schema("rig-fit"),
        surface: surface_output(&surface, &a.frame),
        rig: rig_json,
        tilt_deg: surface.tilt_deg,
        origin: match origin {
            Origin::Foot => "foot",
            Origin::Pixels { .. } => "pixels",
            Origin::Outline => "outline",
            Origin::Tag { .. } => "tag",
        },
        camera_to_platform: isometry_to_rows(&t),
        frames: recording.then_some(list),
        spread: recording.then_some(spread),
    };
    emit_output(&o)?;
    Ok(ExitCode::SUCCESS)
}

fn run_check(a: CheckArgs) -> Result<ExitCode> {
    for (name, v) in [("max-tilt-deg", a.max_tilt_deg), ("max-height-error-m", a.max_height_error_m)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::Invalid(format!("--{name} must be positive, got {v}")));
        }
    }
    let rig = Rig::load(&a.rig)?;
    let Some(t) = rig.camera_to_platform else {
        return Err(Error::Invalid(format!("{}: rig check needs camera_to_platform in the rig", a.rig.display())));
    };
    let frames = load_frames(&a.frame, &rig)?;
    let (mut list, spread) = frames_output(&frames);
    let checks: Vec<_> =
        frames.iter().map(|f| check_mount(&f.surface, &t, a.max_tilt_deg, a.max_height_error_m)).collect();
    for (entry, c) in list.iter_mut().zip(&checks) {
        entry.check_tilt_deg = Some(c.tilt_deg);
        entry.height_error_m = Some(c.height_error_m);
        entry.ok = Some(c.ok);
    }
    // The report is the worst frame's; ok only when every frame is.
    // `load_frames` never gives none, so there is a worst frame.
    let worst = (0..frames.len())
        .max_by(|&i, &j| {
            (checks[i].ok as u8)
                .cmp(&(checks[j].ok as u8))
                .reverse()
                .then(checks[i].tilt_deg.total_cmp(&checks[j].tilt_deg))
        })
        .ok_or_else(|| Error::Invalid("no depth frame to check".into()))?;
    let Fitted { depth, surface, .. } = &frames[worst];
    let c = checks[worst];
    if let Some(v) = &a.frame.viz {
        viz(v, &a.frame, depth, &rig, surface, &t)?;
    }
    let recording = a.frame.mcap.is_some();
    let mut o = RigCheckOutput {
        schema: schema("rig-check"),
        surface: surface_output(surface, &a.frame),
        frames: recording.then_some(list),
        spread: recording.then_some(spread),
        rig: rig.to_json(),
        tilt_deg: c.tilt_deg,
        height_error_m: c.height_error_m,
        camera_tilt_deg: surface.tilt_deg,
        max_tilt_deg: a.max_tilt_deg,
        max_height_error_m: a.max_height_error_m,
        ok: c.ok,
        error: None,
    };
    if c.ok {
        emit_output(&o)?;
        return Ok(ExitCode::SUCCESS);
    }
    let message = format!(
        "{}: the mounting moved: the surface is {:.3}° and {:+.1} mm off the rig's (allowed {}° and {} mm, with a margin of \
         {:.3}° and {:.2} mm for the measurement)",
        a.rig.display(),
        c.tilt_deg,
        c.height_error_m * 1000.0,
        a.max_tilt_deg,
        a.max_height_error_m * 1000.0,
        (2.0 * surface.sigma_tilt_deg).max(freightsense::rig::TILT_FLOOR_DEG),
        (2.0 * surface.sigma_height_m).max(freightsense::rig::HEIGHT_FLOOR_M) * 1000.0
    );
    o.error = Some(super::ErrorBody::new(ErrorKind::RigMoved, message.clone()));
    emit_output(&o)?;
    eprintln!("freightsense rig check: {message}");
    Ok(ExitCode::from(1))
}

pub fn run(a: Args) -> Result<ExitCode> {
    match a.action {
        Action::Fit(f) => run_fit(f),
        Action::Check(c) => run_check(c),
    }
}
