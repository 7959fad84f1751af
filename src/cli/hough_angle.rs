//! `hough-angle`: the box's edges and yaw from the colour image (Canny + Hough).

use super::emit_or_fail;
use freightsense::hough_angle::edges::{CannyParams, Roi};
use freightsense::hough_angle::hough::HoughParams;
use freightsense::hough_angle::{CloudBox, ImageParams, ImageResult, ROI_MARGIN_PX, View, box_in_image, image_path};
use freightsense::io::frames::list_frames;
use freightsense::io::json::{expect_schema, read_values, schema};
use freightsense::io::rig::{Rig, isometry_from_rows};
use freightsense::{Error, ErrorKind, Result};
use image::RgbImage;
use nalgebra::Isometry3;
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Edges and yaw of boxes in a colour frame: Canny on the colour gradient, the
/// standard Hough transform, and a total-least-squares fit of each line.
///
/// The region comes from `--roi` or from an upstream `cloud-obb` result
/// (`--roi-from`, through `--rig`): then only edge pixels near each box's
/// projected top outline vote, lines are matched to its sides, and each side
/// is mapped onto the box's top plane, so `yaw_deg` is in the platform frame
/// and free of a tilted camera's perspective. With `--roi` and `--rig`, the top
/// plane's height comes from `--depth` or `--top-height-m`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Colour image (PNG or JPEG, 8-bit RGB).
    #[arg(long, value_name = "F", required_unless_present_any = ["frames", "mcap"], conflicts_with_all = ["frames", "mcap"])]
    rgb: Option<PathBuf>,
    /// A frame folder: colour frames named by their timestamps in ns or listed in frames.txt (rig.json
    /// there is the default rig); one JSON line per frame with `frame` and `timestamp_ns`, frames in
    /// parallel. With --roi-from, a cloud-obb batch's JSON Lines, matched by `frame`.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["mcap", "depth"])]
    frames: Option<PathBuf>,
    /// An MCAP recording: every colour message (ROS 2 Image or CompressedImage, or Foxglove RawImage
    /// or CompressedImage) on --rgb-topic, its frame name its log time in ns.
    #[arg(long, value_name = "F.mcap", conflicts_with = "depth")]
    mcap: Option<PathBuf>,
    /// With --mcap: the colour topic (default /camera/camera/color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    rgb_topic: Option<String>,
    /// Region to search, `u,v,w,h` in pixels (left, top, width, height).
    #[arg(long, value_name = "U,V,W,H", value_parser = parse_roi, conflicts_with = "roi_from")]
    roi: Option<Roi>,
    /// Upstream `cloud-obb` JSON (a file or `-` for stdin): one region per box, its top outline projected through
    /// the rig (--rig, or with --frames the folder's rig.json).
    #[arg(long, value_name = "F")]
    roi_from: Option<PathBuf>,
    /// Camera rig (intrinsics; and camera_to_platform for a yaw with --roi).
    #[arg(long, value_name = "F")]
    rig: Option<PathBuf>,
    /// Depth image registered to the colour image: the top plane's height for `yaw_deg` with --roi.
    #[arg(long, value_name = "F", requires = "rig", conflicts_with = "roi_from")]
    depth: Option<PathBuf>,
    /// Height of the box's top above the platform, metres: the plane `yaw_deg` is measured in (with --roi).
    #[arg(long, value_name = "M", requires = "rig", conflicts_with_all = ["roi_from", "depth"])]
    top_height_m: Option<f64>,
    /// Pixels added around each box's projected bounds (with --roi-from).
    #[arg(long, default_value_t = ROI_MARGIN_PX, value_name = "PX")]
    margin_px: f64,
    #[command(flatten)]
    image: ImageArgs,
    /// Write the frame with the region, edges, Hough lines and chosen edges to this PNG (with --frames
    /// or --mcap: a folder, one NAME.png per frame).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

/// Canny and Hough settings, shared with `fuse`.
#[derive(Debug, Clone, clap::Args)]
pub struct ImageArgs {
    /// Canny weak threshold, gradient magnitude in grey levels per pixel (default: 40 % of the strong one).
    #[arg(long, value_name = "G")]
    canny_low: Option<f32>,
    /// Canny strong threshold, grey levels per pixel (default: from the region's gradient statistics).
    #[arg(long, value_name = "G")]
    canny_high: Option<f32>,
    /// Hough ρ resolution, pixels (0.1 to 100).
    #[arg(long, default_value_t = HoughParams::default().rho_res_px, value_name = "PX")]
    rho_res_px: f64,
    /// Hough θ resolution, degrees, 0.05 to 45 (the reported angles are refined below it).
    #[arg(long, default_value_t = HoughParams::default().theta_res_deg, value_name = "DEG")]
    theta_res_deg: f64,
    /// Most Hough lines per region (up to 1000).
    #[arg(long, default_value_t = HoughParams::default().max_lines, value_name = "N")]
    max_lines: usize,
    /// Fewest votes of a Hough peak.
    #[arg(long, default_value_t = HoughParams::default().min_votes, value_name = "N")]
    min_votes: u32,
    /// Edge pixels farther than this from a box's projected outline are ignored, pixels.
    #[arg(long, default_value_t = ImageParams::default().outline_band_px, value_name = "PX")]
    outline_band_px: f64,
}

impl ImageArgs {
    /// The library's settings, checked.
    pub fn params(&self) -> Result<ImageParams> {
        for (name, v) in [
            ("rho-res-px", self.rho_res_px),
            ("theta-res-deg", self.theta_res_deg),
            ("outline-band-px", self.outline_band_px),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Invalid(format!("--{name} must be positive, got {v}")));
            }
        }
        // Finer than this would make the accumulator gigabytes, not the angles better.
        if !(0.05..=45.0).contains(&self.theta_res_deg) || !(0.1..=100.0).contains(&self.rho_res_px) {
            return Err(Error::Invalid("--theta-res-deg must be 0.05 to 45 and --rho-res-px 0.1 to 100".into()));
        }
        if self.max_lines > 1000 {
            return Err(Error::Invalid(format!("--max-lines must be at most 1000, got {}", self.max_lines)));
        }
        Ok(ImageParams {
            canny: CannyParams { low: self.canny_low, high: self.canny_high },
            hough: HoughParams {
                rho_res_px: self.rho_res_px,
                theta_res_deg: self.theta_res_deg,
                max_lines: self.max_lines.max(1),
                min_votes: self.min_votes.max(1),
                ..HoughParams::default()
            },
            outline_band_px: self.outline_band_px,
            ..ImageParams::default()
        })
    }
}

fn parse_roi(s: &str) -> std::result::Result<Roi, String> {
    let v: Vec<u32> = s
        .split(',')
        .map(|p| p.trim().parse::<u32>().map_err(|_| format!("`{p}` is not a whole number of pixels")))
        .collect::<std::result::Result<_, _>>()?;
    match v[..] {
        [u, v, w, h] if w > 0 && h > 0 => Ok(Roi { u, v, w, h }),
        [_, _, _, _] => Err("width and height must be positive".into()),
        _ => Err(format!("expected `u,v,w,h`, got `{s}`")),
    }
}

/// The boxes of an upstream `cloud-obb` result and the frame they are in.
pub struct Upstream {
    /// The boxes, largest first.
    pub boxes: Vec<CloudBox>,
    /// The camera-to-platform transform the boxes are expressed in.
    pub camera_to_platform: Isometry3<f64>,
}

/// Reads a `cloud-obb` result; an upstream failure ("no box") is a failure here.
pub fn read_cloud_obb(path: &Path) -> Result<Upstream> {
    let shown = freightsense::io::json::shown(path);
    upstream_of(&freightsense::io::json::read_first(path)?, shown)
}

/// The boxes of one `cloud-obb` result object (`shown` names its file).
fn upstream_of(v: &Value, shown: &Path) -> Result<Upstream> {
    expect_schema(v, &schema("cloud-obb"), shown)?;
    if let Some(e) = v.get("error") {
        let msg = e.get("message").and_then(Value::as_str).unwrap_or("no box");
        return Err(Error::not_found(
            ErrorKind::NoBox,
            format!("upstream cloud-obb ({}) found no box: {msg}", shown.display()),
        ));
    }
    let rows: [[f64; 4]; 4] = serde_json::from_value(v["camera_to_platform"].clone())
        .map_err(|e| Error::format(shown, format!("`camera_to_platform`: {e}")))?;
    let camera_to_platform = isometry_from_rows(&rows, "camera_to_platform").map_err(|m| Error::format(shown, m))?;
    let boxes: Vec<CloudBox> =
        serde_json::from_value(v["boxes"].clone()).map_err(|e| Error::format(shown, format!("`boxes`: {e}")))?;
    if boxes.is_empty() {
        return Err(Error::format(shown, "holds no box"));
    }
    Ok(Upstream { boxes, camera_to_platform })
}

/// Loads the colour image and checks it against the rig.
pub fn load_rgb_for(path: &Path, rig: Option<&Rig>) -> Result<RgbImage> {
    let rgb = freightsense::io::image::load_rgb(path)?;
    if let Some(r) = rig {
        r.check_size(rgb.width(), rgb.height(), path)?;
    }
    Ok(rgb)
}

/// One region's result as JSON.
/// The regions of one frame measured: one per upstream box, or the `--roi`
/// (whole image by default) with the top plane at `height` when given.
fn measure_image(
    a: &Args,
    params: &ImageParams,
    rig: Option<&Rig>,
    rgb: &RgbImage,
    source: &Path,
    up: Option<(&Upstream, &Path)>,
    height: Option<f64>,
) -> Result<Vec<ImageResult>> {
    let (w, h) = rgb.dimensions();
    let mut results: Vec<ImageResult> = Vec::new();
    match up {
        Some((up, path)) => {
            let rig =
                rig.ok_or_else(|| Error::Invalid("--roi-from needs the rig (--rig) to project the boxes".into()))?;
            let view = View { camera: &rig.camera, camera_to_platform: &up.camera_to_platform };
            for (k, b) in up.boxes.iter().enumerate() {
                let Some((outline, roi)) = box_in_image(&view, b, a.margin_px) else {
                    return Err(Error::Invalid(format!(
                        "box {k} of {} does not project into the {w}×{h} image {} through the rig",
                        path.display(),
                        source.display()
                    )));
                };
                results.push(image_path(rgb, roi, Some(&outline), Some((&view, b.center_m[2])), b.square, params));
            }
        }
        None => {
            let roi = clip_roi(a.roi, w, h, source)?;
            let platform = rig.and_then(|r| r.camera_to_platform);
            let plane = match (rig, platform.as_ref(), height) {
                (Some(r), Some(t), Some(h)) => Some((View { camera: &r.camera, camera_to_platform: t }, h)),
                _ => None,
            };
            results.push(image_path(rgb, roi, None, plane.as_ref().map(|(v, h)| (v, *h)), false, params));
        }
    }
    if results.iter().all(|r| r.image_angle_deg.is_none()) {
        let edges: usize = results.iter().map(|r| r.edge_count).sum();
        return Err(Error::not_found(
            ErrorKind::NoLine,
            format!("no box edge found in {}: {edges} edge pixels, no line along a box side", source.display()),
        ));
    }
    Ok(results)
}

/// `--roi` (the whole image by default) clipped to a `w`×`h` image, or why it misses it.
fn clip_roi(roi: Option<Roi>, w: u32, h: u32, source: &Path) -> Result<Roi> {
    let asked = roi.unwrap_or(Roi::full(w, h));
    asked.clip(w, h).ok_or_else(|| {
        let Roi { u, v, w: rw, h: rh } = asked;
        Error::Invalid(format!("--roi {u},{v},{rw},{rh} lies outside the {w}×{h} image {}", source.display()))
    })
}

/// What a `hough-angle` result was measured from, as given.
#[derive(Serialize)]
#[serde(untagged)]
enum Input<'a> {
    /// One colour image.
    Rgb { rgb: &'a Path, rig: Option<&'a Path>, roi_from: Option<&'a Path>, depth: Option<&'a Path> },
    /// A frame of a folder.
    Frame { rgb: &'a Path, rig: Option<&'a Path>, roi_from: Option<&'a Path> },
    /// A message of a recording.
    Mcap { mcap: &'a Path, topic: &'a str, rig: Option<&'a Path>, roi_from: Option<&'a Path> },
}

/// The `freightsense.hough-angle.v1` object: one region per upstream box,
/// the first one's fields at the top level as well as in `boxes`.
#[derive(Serialize)]
struct HoughOutput<'a> {
    schema: String,
    input: Input<'a>,
    #[serde(flatten)]
    first: Option<&'a ImageResult>,
    boxes: &'a [ImageResult],
}

/// The result object of one frame.
fn hough_json(input: Input, results: &[ImageResult]) -> Value {
    let out = HoughOutput { schema: schema("hough-angle"), input, first: results.first(), boxes: results };
    freightsense::io::json::value_of(&out)
}

pub fn run(a: Args) -> Result<ExitCode> {
    let params = a.image.params()?;
    if let Some(dir) = &a.frames {
        return run_frames(&a, &params, dir);
    }
    if let Some(mcap) = &a.mcap {
        return run_mcap(&a, &params, mcap);
    }
    let rgb_path = a.rgb.clone().ok_or_else(|| super::usage("--rgb, --frames or --mcap"))?;
    let rig = a.rig.as_deref().map(Rig::load).transpose()?;
    let rgb = load_rgb_for(&rgb_path, rig.as_ref())?;
    let (w, h) = rgb.dimensions();
    let input = Input::Rgb {
        rgb: &rgb_path,
        rig: a.rig.as_deref(),
        roi_from: a.roi_from.as_deref(),
        depth: a.depth.as_deref(),
    };
    let up = a.roi_from.as_deref().map(read_cloud_obb).transpose()?;
    let height = match (&a.depth, a.top_height_m) {
        (_, Some(h)) => Some(h),
        (Some(d), None) => {
            let rig = rig.as_ref().ok_or_else(|| super::usage("--rig with --depth"))?;
            let t = rig.camera_to_platform.ok_or_else(|| {
                Error::Invalid(format!(
                    "--depth needs a camera_to_platform in the rig {}",
                    a.rig.as_ref().map(|p| p.display().to_string()).unwrap_or_default()
                ))
            })?;
            let depth = freightsense::io::image::load_depth(d, rig.depth_scale)?;
            rig.check_size(depth.width, depth.height, d)?;
            if (depth.width, depth.height) != (w, h) {
                return Err(Error::Invalid(format!(
                    "the depth image {} is {}×{} but the colour image {} is {w}×{h}",
                    d.display(),
                    depth.width,
                    depth.height,
                    rgb_path.display()
                )));
            }
            let roi = clip_roi(a.roi, w, h, &rgb_path)?;
            Some(freightsense::hough_angle::top_height_in(&depth, &rig.camera, &t, roi).ok_or_else(|| {
                Error::not_found(
                    ErrorKind::NoPlane,
                    format!("no depth above the platform inside the region in {}", d.display()),
                )
            })?)
        }
        (None, None) => None,
    };
    let from = a.roi_from.as_deref();
    let results = measure_image(&a, &params, rig.as_ref(), &rgb, &rgb_path, up.as_ref().zip(from), height)?;
    if let Some(path) = &a.viz {
        freightsense::io::image::save_rgb(path, &freightsense::viz::hough_overlay(&rgb, &results))?;
    }
    emit_or_fail(&hough_json(input, &results))?;
    Ok(ExitCode::SUCCESS)
}

/// Upstream `cloud-obb` results of a batch, by frame name (JSON Lines with `frame`).
fn read_upstream_run(path: &Path) -> Result<std::collections::HashMap<String, Result<Upstream>>> {
    let shown = freightsense::io::json::shown(path);
    let mut map = std::collections::HashMap::new();
    for (k, v) in read_values(path)?.into_iter().enumerate() {
        let name = match v.get("frame") {
            Some(Value::String(s)) => s.clone(),
            _ => return Err(Error::format(shown, format!("object {k}: a batch's cloud-obb result needs its `frame`"))),
        };
        map.insert(name, upstream_of(&v, shown));
    }
    Ok(map)
}

/// What a batch's frames share: the flags, the rig and the upstream results by frame.
struct BatchSetup<'a> {
    a: &'a Args,
    params: &'a ImageParams,
    rig: Option<Rig>,
    upstream: Option<std::collections::HashMap<String, Result<Upstream>>>,
    /// Whether annotations are made (results recorded from a recording's images).
    draw: bool,
}

/// One frame's regions and output in a batch: `--roi-from` looked up by frame name.
fn batch_frame(
    b: &BatchSetup,
    name: &str,
    rgb: Result<RgbImage>,
    source: &Path,
    input: Input,
) -> Result<super::Measured> {
    let (a, params, rig, upstream) = (b.a, b.params, b.rig.as_ref(), b.upstream.as_ref());
    let rgb = rgb?;
    if let Some(r) = rig {
        r.check_size(rgb.width(), rgb.height(), source)?;
    }
    let from = a.roi_from.as_deref().unwrap_or(Path::new("-"));
    let up = match upstream {
        Some(map) => match map.get(name) {
            Some(Ok(u)) => Some(u),
            Some(Err(e)) => return Err(Error::not_found(ErrorKind::NoBox, format!("frame {name}: {e}"))),
            None => return Err(Error::format(from, format!("no cloud-obb result for frame {name}"))),
        },
        None => None,
    };
    let results = measure_image(a, params, rig, &rgb, source, up.zip(Some(from)), a.top_height_m)?;
    if let Some(v) = &a.viz {
        freightsense::io::image::save_rgb(
            &v.join(format!("{name}.png")),
            &freightsense::viz::hough_overlay(&rgb, &results),
        )?;
    }
    let mut out = super::Measured::from(hough_json(input, &results));
    if b.draw {
        out.image = annotations(&results);
    }
    Ok(out)
}

/// Each region searched, its lines' segments (the long edge in the box colour) and the yaw.
fn annotations(results: &[ImageResult]) -> freightsense::io::foxglove::ImageAnnotations {
    use freightsense::io::foxglove::{ImageAnnotations, Rgba};
    use nalgebra::Point2;
    let mut out = ImageAnnotations::default();
    for r in results {
        let (u, v, w, h) = (r.roi_px.u as f64, r.roi_px.v as f64, r.roi_px.w as f64, r.roi_px.h as f64);
        out.rectangle(Point2::new(u - 0.5, v - 0.5), Point2::new(u + w - 0.5, v + h - 0.5), Rgba::REGION);
        for (k, line) in r.lines.iter().enumerate() {
            let segments: Vec<_> =
                line.segments.iter().map(|s| (Point2::from(s.start_px), Point2::from(s.end_px))).collect();
            out.segments(&segments, if r.long_edge == Some(k) { Rgba::BOX } else { Rgba::EDGE });
        }
        let text = match (r.yaw_deg, r.image_angle_deg) {
            (Some(y), _) => format!("yaw {y:.1}°"),
            (None, Some(i)) => format!("image {i:.1}°"),
            (None, None) => "no edge".into(),
        };
        out.label(Point2::new(u, v - 4.0), text, Rgba::REGION);
    }
    out
}

/// Every colour frame of a folder, one JSON line each in time order, frames in parallel.
fn run_frames(a: &Args, params: &ImageParams, dir: &Path) -> Result<ExitCode> {
    let (frames, range) = a.batch_args.window()?.select(list_frames(dir, "frames.txt")?);
    let rig_path = a.rig.clone().or_else(|| Some(dir.join("rig.json")).filter(|p| p.is_file()));
    let rig = rig_path.as_deref().map(Rig::load).transpose()?;
    let upstream = a.roi_from.as_deref().map(read_upstream_run).transpose()?;
    super::viz_folder(a.viz.as_deref())?;
    let mut batch = a.batch_args.batch("hough-angle", Some(frames.len() as u64), dir, range)?;
    // Annotations go with a recording's images; a folder's lines are results only.
    let setup = BatchSetup { a, params, rig, upstream, draw: false };
    super::ordered_parallel(
        frames.into_iter().map(Ok),
        |f| {
            let input = Input::Frame { rgb: &f.path, rig: rig_path.as_deref(), roi_from: a.roi_from.as_deref() };
            let rgb = freightsense::io::image::load_rgb(&f.path);
            let r = batch_frame(&setup, &f.name, rgb, &f.path, input);
            (f, r)
        },
        |(f, r)| batch.emit(&f.name, f.timestamp_ns, ("rgb", &f.path), r),
    )?;
    batch.finish()
}

/// Every colour message of a recording, one JSON line each in log-time order.
fn run_mcap(a: &Args, params: &ImageParams, mcap: &Path) -> Result<ExitCode> {
    use freightsense::io::{mcap::DEFAULT_COLOUR_TOPIC, messages::decode_colour};
    let rec = a.batch_args.open_recording(mcap)?;
    let rig = a.rig.as_deref().map(Rig::load).transpose()?;
    let (channel, kind) = rec.image_channel(a.rgb_topic.as_deref(), DEFAULT_COLOUR_TOPIC)?;
    let upstream = a.roi_from.as_deref().map(read_upstream_run).transpose()?;
    super::viz_folder(a.viz.as_deref())?;
    let mut batch = a.batch_args.batch("hough-angle", None, mcap, rec.shard_range(&a.batch_args.window()?))?;
    let setup = BatchSetup { a, params, rig, upstream, draw: batch.records() };
    super::ordered_parallel(
        rec.messages(channel, &a.batch_args.window()?)?,
        |m| {
            let (t, name) = (m.log_time_ns, m.log_time_ns.to_string());
            let label = PathBuf::from(format!("{}@{t}", mcap.display()));
            let rgb = m.payload(&label).and_then(|b| decode_colour(kind, b).map_err(|e| Error::format(&label, e)));
            let input =
                Input::Mcap { mcap, topic: &channel.topic, rig: a.rig.as_deref(), roi_from: a.roi_from.as_deref() };
            let r = batch_frame(&setup, &name, rgb, &label, input).map(|mut o| {
                if setup.draw {
                    o.stamp_ns = Some(
                        freightsense::io::messages::image_header(kind, m.data.as_deref().unwrap_or_default()).stamp_ns,
                    );
                }
                o
            });
            (t, r)
        },
        |(t, r)| batch.emit(&t.to_string(), Some(t), ("mcap", mcap), r),
    )?;
    batch.finish()
}
