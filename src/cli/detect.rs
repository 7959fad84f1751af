//! `detect`: a user's YOLO model (ONNX) on colour frames, the boxes as
//! `height-layers --detections` reads them.

use super::emit_or_fail;
use freightsense::detect::{Detections, Detector, Layout, ModelOverrides, NmsParams};
use freightsense::io::frames::list_frames;
use freightsense::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Objects in colour frames by a YOLO model exported to ONNX, run inside the binary.
///
/// The model's input is prepared as Ultralytics prepares it (the image scaled by one ratio to fit,
/// centred on grey 114, RGB, /255), its output read in the layout its shape and metadata say
/// (YOLOv8/v11 `[1, 4+C, N]`, YOLOv5/v7 `[1, N, 5+C]`, end-to-end `[1, K, 6]`), boxes kept above
/// --conf, class-aware NMS at --iou, mapped back to the image. Output per frame: `detections`
/// `[{"class", "score", "bbox_px": [x1, y1, x2, y2]}]` (with `schema`, `image`, `model`,
/// `layout`, `input_size_px`, `letterbox_ratio`), which `height-layers --detections -` reads
/// in one pipe (a batch's lines carry `frame`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The model: ONNX (opsets 12–18 tested), one image input [1, 3, H, W] (static or dynamic).
    #[arg(long, value_name = "M.onnx")]
    model: PathBuf,
    /// Colour image (PNG or JPEG; grey images are read as RGB).
    #[arg(long, value_name = "F", required_unless_present_any = ["frames", "mcap"], conflicts_with_all = ["frames", "mcap"])]
    rgb: Option<PathBuf>,
    /// A frame folder (colour images named by their timestamps in ns, or listed in frames.txt): one JSON
    /// line per frame with `frame` and `timestamp_ns`; a bad frame is an error record.
    #[arg(long, value_name = "DIR", conflicts_with = "mcap")]
    frames: Option<PathBuf>,
    /// An MCAP recording: every colour frame (Image or CompressedImage), one JSON line per frame with
    /// `frame` and `timestamp_ns` (log time).
    #[arg(long, value_name = "F.mcap")]
    mcap: Option<PathBuf>,
    /// With --mcap: the colour topic (default: the RealSense wrapper's /camera/camera/color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    rgb_topic: Option<String>,
    /// The output's layout, when its shape and metadata do not tell (a one-class YOLOv5 `[1, N, 6]`
    /// looks like an end-to-end export).
    #[arg(long, value_name = "yolov8|yolov5|end-to-end", value_parser = parse_layout)]
    layout: Option<Layout>,
    /// Class names by index, comma-separated (default: the model's `names` metadata); refused when
    /// the model names others.
    #[arg(long, value_name = "NAMES", value_delimiter = ',')]
    classes: Option<Vec<String>>,
    /// Input size for a model with a dynamic input, pixels: N (square) or WxH (default: the model's
    /// `imgsz` metadata, else 640); refused when it differs from a static input.
    #[arg(long, value_name = "N|WxH", value_parser = parse_imgsz)]
    imgsz: Option<(u32, u32)>,
    /// Lowest score a box is kept with, 0–1.
    #[arg(long, default_value_t = NmsParams::default().conf, value_name = "SCORE", value_parser = parse_unit)]
    conf: f32,
    /// Overlap (intersection over union, 0–1) above which NMS drops the lower-scored box of a class.
    #[arg(long, default_value_t = NmsParams::default().iou, value_name = "IOU", value_parser = parse_unit)]
    iou: f32,
    /// Most boxes kept a frame, best first.
    #[arg(long, default_value_t = NmsParams::default().max_det, value_name = "N")]
    max_det: usize,
    /// Write the frame with each box in its class's colour (the model's class order) and its score to this PNG
    /// (with --frames or --mcap: a folder, one NAME.png per frame).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

fn parse_layout(s: &str) -> std::result::Result<Layout, String> {
    match s {
        "yolov8" | "yolov11" => Ok(Layout::Yolov8),
        "yolov5" | "yolov7" => Ok(Layout::Yolov5),
        "end-to-end" => Ok(Layout::EndToEnd),
        _ => Err(format!("`{s}`: yolov8, yolov5 or end-to-end")),
    }
}

fn parse_imgsz(s: &str) -> std::result::Result<(u32, u32), String> {
    let num = |p: &str| p.trim().parse::<u32>().ok().filter(|v| (32..=4096).contains(v));
    let bad = || format!("`{s}`: N or WxH, 32–4096 pixels");
    match s.split_once(['x', '×']) {
        Some((w, h)) => Ok((num(w).ok_or_else(bad)?, num(h).ok_or_else(bad)?)),
        None => num(s).map(|v| (v, v)).ok_or_else(bad),
    }
}

fn parse_unit(s: &str) -> std::result::Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..=1.0).contains(&v) { Ok(v) } else { Err(format!("{s} is not within 0–1")) }
}

/// The `freightsense.detect.v1` object of one image.
#[derive(Serialize)]
struct DetectOutput<'a> {
    schema: String,
    image: &'a Path,
    model: &'a Path,
    layout: Layout,
    input_size_px: [u32; 2],
    letterbox_ratio: f64,
    detections: &'a [freightsense::height_layers::Detection],
}

fn load(a: &Args) -> Result<Detector> {
    let bytes = std::fs::read(&a.model).map_err(|e| Error::io(&a.model, e))?;
    let overrides = ModelOverrides {
        layout: a.layout,
        classes: a.classes.as_ref().map(|c| c.iter().map(|n| n.trim().to_string()).collect()),
        imgsz: a.imgsz,
        threads: rayon::current_num_threads(),
    };
    Detector::load(bytes, &a.model, &overrides)
}

fn params(a: &Args) -> NmsParams {
    NmsParams { conf: a.conf, iou: a.iou, max_det: a.max_det }
}

/// One decoded image's detections as the output object, its boxes as
/// annotations, and the overlay when asked.
fn process_image(
    a: &Args,
    det: &Detector,
    rgb: &image::RgbImage,
    path: &Path,
    viz: Option<&Path>,
) -> Result<super::Measured> {
    let Detections { detections, letterbox } = det.detect(rgb, &params(a))?;
    let out = DetectOutput {
        schema: freightsense::io::json::schema("detect"),
        image: path,
        model: &a.model,
        layout: det.layout,
        input_size_px: [letterbox.input.0, letterbox.input.1],
        letterbox_ratio: letterbox.ratio,
        detections: &detections,
    };
    if let Some(p) = viz {
        freightsense::io::image::save_rgb(p, &freightsense::viz::detection_overlay(rgb, &detections, &det.classes))?;
    }
    let mut image = freightsense::io::foxglove::ImageAnnotations::default();
    for d in &detections {
        use freightsense::io::foxglove::Rgba;
        use nalgebra::Point2;
        // Box edges have their origin at the top-left pixel's corner, as
        // Foxglove's; annotations take the contract's pixel centres and add 0.5.
        let [x1, y1, x2, y2] = d.bbox_px.map(|v| v - 0.5);
        image.rectangle(Point2::new(x1, y1), Point2::new(x2, y2), Rgba::EDGE);
        image.label(Point2::new(x1, y1), format!("{} {:.2}", d.class, d.score.unwrap_or(0.0)), Rgba::EDGE);
    }
    Ok(super::Measured { image, ..freightsense::io::json::value_of(&out).into() })
}

/// Runs `detect`.
pub fn run(a: Args) -> Result<ExitCode> {
    let det = load(&a)?;
    if let Some(dir) = a.frames.clone() {
        return run_frames(&a, &det, &dir);
    }
    if let Some(mcap) = a.mcap.clone() {
        return run_mcap(&a, &det, &mcap);
    }
    let Some(rgb_path) = &a.rgb else {
        return Err(super::usage("--rgb, --frames or --mcap"));
    };
    let rgb = freightsense::io::image::load_rgb(rgb_path)?;
    let out = process_image(&a, &det, &rgb, rgb_path, a.viz.as_deref())?;
    emit_or_fail(&out.json)?;
    Ok(ExitCode::SUCCESS)
}

/// Every frame of a folder, one JSON line each in time order; a bad frame is an error record.
fn run_frames(a: &Args, det: &Detector, dir: &Path) -> Result<ExitCode> {
    let selected = a.batch_args.window()?.select(list_frames(dir, "frames.txt")?);
    super::colour_frames("detect", &a.batch_args, dir, selected, a.viz.as_deref(), |rgb, path, viz| {
        process_image(a, det, rgb, path, viz)
    })
}

/// Every colour frame of a recording, one JSON line each in time order, with `frame` (its log time
/// in ns) and `timestamp_ns`; `--out-mcap` draws the boxes as `foxglove.ImageAnnotations`.
fn run_mcap(a: &Args, det: &Detector, mcap: &Path) -> Result<ExitCode> {
    let rec = a.batch_args.open_recording(mcap)?;
    super::colour_recording(
        "detect",
        &a.batch_args,
        &rec,
        mcap,
        a.rgb_topic.as_deref(),
        a.viz.as_deref(),
        |rgb, label, viz| process_image(a, det, rgb, label, viz),
    )
}
