//! `height-layers`: heights of detected baskets above the loading platform,
//! their layers and the load volume, for one depth frame or a loading run.

use super::emit_or_fail;
use freightsense::height_layers::{
    Cargo, FitParams, FrameParams, FrameResult, LayerCounts, LayerParams, Load, ModelChoice, PlaneChoice, Rays,
    RunTotals, Statistic, TopParams, measure_frame, platform_plane,
};
use freightsense::io::detections::parse_detections;
use freightsense::io::frames::list_depth_frames;
use freightsense::io::json::{read_text, read_values, schema, shown};
use freightsense::io::rig::Rig;
use freightsense::{Error, Result};
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Heights of detected objects above a loading platform from a tilted depth camera.
///
/// Each detection box (JSON or YOLO) becomes a depth ROI; every valid pixel
/// becomes a height above the platform plane (z-depth × the pixel's ray, then
/// the point-to-plane distance); the object's height is the top surface of
/// the box's heights (the highest well-supported mode's upper edge), not the
/// box mean. Heights give layers; classes and layers give the load volume,
/// counting the baskets hidden under upper-layer ones. With --frames the
/// counts are carried through the loading run, so a layer the next one hides
/// still counts.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Depth image, 16-bit PNG registered to the rig's camera.
    #[arg(long, value_name = "F", required_unless_present_any = ["frames", "mcap"], conflicts_with_all = ["frames", "mcap"])]
    depth: Option<PathBuf>,
    /// A loading run: a folder of depth PNGs named by timestamp (ns) or listed in frames.txt
    /// (a depth/ subfolder with depth.txt is used when present); rig.json there is the default rig.
    #[arg(long, value_name = "DIR", conflicts_with = "mcap")]
    frames: Option<PathBuf>,
    /// A loading run recorded as MCAP (needs --rig): every depth message (16UC1, mono16, 32FC1,
    /// compressedDepth) on --depth-topic; its frame name is its log time in ns, as --detections names it.
    #[arg(long, value_name = "F.mcap", requires = "rig")]
    mcap: Option<PathBuf>,
    /// With --mcap: the depth topic (default /camera/camera/aligned_depth_to_color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    depth_topic: Option<String>,
    /// Camera rig (rig.json).
    #[arg(long, value_name = "F")]
    rig: Option<PathBuf>,
    /// Detections: JSON {"detections":[{"class","score","bbox_px":[x1,y1,x2,y2]}]} or YOLO text
    /// (class cx cy w h [score], normalised); `-` reads stdin. With --frames: a JSON Lines file with
    /// a "frame" (file name without extension) per line, or a folder of NAME.json / NAME.txt.
    #[arg(long, value_name = "F")]
    detections: PathBuf,
    /// Class names of YOLO class indices, in order.
    #[arg(long, value_name = "A,B,..", value_delimiter = ',', default_value = "basket,orange,fullbasket")]
    classes: Vec<String>,
    /// Platform plane: `auto` (the rig's camera_to_platform, replaced by the platform in view when
    /// the two differ at a detection by more than 3 σ of the fit and 2 mm and by at most 0.1 m at the
    /// camera's foot; with no platform in view, by the plane the baskets' rims imply when it differs
    /// by more than 10 mm), `rig` (camera_to_platform always) or `fit` (RANSAC on the depth outside
    /// the detections, near the rig's plane if it has one). Default: auto when the rig has
    /// camera_to_platform, else fit.
    #[arg(long, value_enum)]
    plane: Option<PlaneArg>,
    /// Height model: `plane` (point-to-plane distance) or `seed` (the paper's h0 − |OcP2|·cos θ).
    #[arg(long, value_enum, default_value = "plane")]
    model: ModelArg,
    /// For --model seed: the pixel of P1 (the platform point marked below the camera), `u,v`
    /// (default: the foot of the perpendicular from the camera to the platform).
    #[arg(long, value_name = "U,V", value_parser = super::parse_xy)]
    p1_px: Option<[f64; 2]>,
    /// For --model seed: the camera's height above the platform, metres (default: from the plane).
    #[arg(long, value_name = "M")]
    camera_height_m: Option<f64>,
    /// Box statistic: `top` (top surface), `mean` (the paper's Hc) or `p90` (the 90th percentile of
    /// the box's heights). Default: top, mean for --model seed.
    #[arg(long, value_enum)]
    statistic: Option<StatisticArg>,
    /// Use N random pixels of each box, as the paper does (default: every pixel).
    #[arg(long, value_name = "N")]
    samples: Option<usize>,
    /// Height of one layer (a basket), metres (at least 0.01).
    #[arg(long, default_value_t = LayerParams::default().layer_height_m, value_name = "M")]
    layer_height_m: f64,
    /// From this height an object is on the second layer (each further layer height one more), metres.
    #[arg(long, default_value_t = LayerParams::default().threshold_m, value_name = "M")]
    layer_threshold_m: f64,
    /// Basket outer size for the load volume, `long,short,height` in metres.
    #[arg(long, value_name = "L,W,H", value_delimiter = ',', default_value = "0.49,0.35,0.26")]
    basket_size_m: Vec<f64>,
    /// The rated load in layers of full baskets (for at_capacity).
    #[arg(long, default_value_t = 2, value_name = "N")]
    capacity_layers: u32,
    /// Full baskets that make a layer full (layers_full counts layers with at least this many).
    #[arg(long, default_value_t = 1, value_name = "N")]
    baskets_per_layer: u32,
    /// The top surface must hold this fraction of a box's valid pixels.
    #[arg(long, default_value_t = TopParams::default().min_fraction, value_name = "FRACTION")]
    min_top_fraction: f64,
    /// Write the height map with each box, its height and layer to this PNG (with --frames: a folder, NAME.png each).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    /// Heights above this are red in --viz, metres.
    #[arg(long, default_value_t = 0.8, value_name = "M")]
    viz_max_m: f64,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum PlaneArg {
    Auto,
    Rig,
    Fit,
}

#[derive(Debug, Clone, Copy, PartialEq, clap::ValueEnum)]
enum ModelArg {
    Plane,
    Seed,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum StatisticArg {
    Top,
    Mean,
    P90,
}

/// Everything fixed for a run: the rig, its rays and plane, the parameters.
struct Setup {
    rig: Rig,
    rays: Rays,
    plane: PlaneChoice,
    params: FrameParams,
    load: Load,
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(Error::Invalid(format!("--{name} must be positive, got {v}"))) }
}

fn setup(a: &Args, rig_path: &Path) -> Result<Setup> {
    positive("layer-height-m", a.layer_height_m)?;
    if a.layer_height_m < 0.01 {
        return Err(Error::Invalid(format!("--layer-height-m must be at least 0.01 m, got {}", a.layer_height_m)));
    }
    positive("layer-threshold-m", a.layer_threshold_m)?;
    positive("viz-max-m", a.viz_max_m)?;
    if a.basket_size_m.len() != 3 || a.basket_size_m.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(Error::Invalid(format!(
            "--basket-size-m wants three positive lengths `long,short,height`, got {:?}",
            a.basket_size_m
        )));
    }
    if !(0.0..1.0).contains(&a.min_top_fraction) {
        return Err(Error::Invalid(format!("--min-top-fraction must be in [0, 1), got {}", a.min_top_fraction)));
    }
    if a.samples == Some(0) {
        return Err(Error::Invalid("--samples must be at least 1".into()));
    }
    let rig = Rig::load(rig_path)?;
    let rig_plane = rig.camera_to_platform.as_ref().map(platform_plane);
    let plane = match (a.plane, rig_plane) {
        (Some(arg @ (PlaneArg::Rig | PlaneArg::Auto)), None) => {
            return Err(Error::Invalid(format!(
                "{}: --plane {} needs camera_to_platform in the rig (or use --plane fit)",
                rig_path.display(),
                if matches!(arg, PlaneArg::Rig) { "rig" } else { "auto" }
            )));
        }
        (Some(PlaneArg::Rig), Some(p)) => PlaneChoice::Rig(p),
        (Some(PlaneArg::Auto), Some(p)) | (None, Some(p)) => PlaneChoice::Auto(p),
        (Some(PlaneArg::Fit), prior) | (None, prior @ None) => PlaneChoice::Fit { prior },
    };
    let p1_ray = a.p1_px.map(|[u, v]| {
        let (x, y) = rig.camera.pixel_to_normalized(u, v);
        Vector3::new(x, y, 1.0)
    });
    if a.model != ModelArg::Seed && (a.p1_px.is_some() || a.camera_height_m.is_some()) {
        return Err(Error::Invalid("--p1-px and --camera-height-m belong to --model seed".into()));
    }
    let model = match a.model {
        ModelArg::Plane => ModelChoice::Plane,
        ModelArg::Seed => ModelChoice::Seed { h0_m: a.camera_height_m, p1_ray },
    };
    let statistic = match (a.statistic, a.model) {
        (Some(StatisticArg::Top), _) | (None, ModelArg::Plane) => Statistic::Top,
        (Some(StatisticArg::Mean), _) | (None, ModelArg::Seed) => Statistic::Mean,
        (Some(StatisticArg::P90), _) => Statistic::P90,
    };
    let params = FrameParams {
        model,
        statistic,
        samples: a.samples,
        top: TopParams { min_fraction: a.min_top_fraction, ..TopParams::default() },
        layers: LayerParams { layer_height_m: a.layer_height_m, threshold_m: a.layer_threshold_m },
        fit: FitParams::default(),
        ..FrameParams::default()
    };
    Ok(Setup {
        rays: Rays::of(&rig.camera),
        rig,
        plane,
        params,
        load: Load {
            basket_volume_m3: a.basket_size_m.iter().product(),
            capacity_layers: a.capacity_layers,
            per_layer: a.baskets_per_layer,
        },
    })
}

pub fn run(a: Args) -> Result<ExitCode> {
    if let Some(mcap) = a.mcap.clone() {
        return run_mcap(&a, &mcap);
    }
    match a.frames.clone() {
        Some(dir) => run_frames(&a, &dir),
        None => {
            let rig_path = a.rig.clone().ok_or_else(|| Error::Invalid("--depth needs --rig".into()))?;
            let s = setup(&a, &rig_path)?;
            let depth_path = a.depth.clone().ok_or_else(|| super::usage("--depth, --frames or --mcap"))?;
            let text = read_text(&a.detections)?;
            let (frame, depth) = measure(&s, &depth_path, &text, &a.detections, &a.classes)?;
            let mut counts = LayerCounts::default();
            counts.keep_max(&frame.counts);
            let obj = frame_json(&s, &depth_path, &frame, &counts, false);
            if let Some(viz) = &a.viz {
                save_viz(viz, &depth, &s, &frame, a.viz_max_m)?;
            }
            for w in &frame.warnings {
                eprintln!("freightsense height-layers: warning: {w}");
            }
            emit_or_fail(&obj)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn measure(
    s: &Setup,
    depth_path: &Path,
    det_text: &str,
    det_path: &Path,
    classes: &[String],
) -> Result<(FrameResult, freightsense::depth::DepthImage)> {
    let depth = freightsense::io::image::load_depth(depth_path, s.rig.depth_scale)?;
    measure_depth(s, depth, depth_path, det_text, det_path, classes)
}

/// [`measure`] on a depth image already decoded (`source` names it in errors).
fn measure_depth(
    s: &Setup,
    depth: freightsense::depth::DepthImage,
    source: &Path,
    det_text: &str,
    det_path: &Path,
    classes: &[String],
) -> Result<(FrameResult, freightsense::depth::DepthImage)> {
    s.rig.check_size(depth.width, depth.height, source)?;
    let dets = parse_detections(det_text, shown(det_path), depth.width, depth.height, classes)?;
    Ok((measure_frame(&depth, &s.rays, &dets, &s.plane, &s.params)?, depth))
}

fn save_viz(
    path: &Path,
    depth: &freightsense::depth::DepthImage,
    s: &Setup,
    frame: &FrameResult,
    max_m: f64,
) -> Result<()> {
    let img = freightsense::viz::height_overlay(depth, &s.rays, frame, max_m);
    freightsense::io::image::save_rgb(path, &img)
}

/// The `freightsense.height-layers.v1` object of one frame.
#[derive(Serialize)]
struct HeightLayersOutput<'a> {
    schema: String,
    depth: &'a Path,
    model: &'static str,
    statistic: &'static str,
    plane: PlaneOutput,
    detections: Vec<DetectionOutput<'a>>,
    #[serde(flatten)]
    totals: RunTotals,
    volume_rests_on_guess: bool,
    warnings: &'a [String],
    /// In a run: the baskets this frame shows itself (`baskets_per_layer`
    /// is the run's so far). The batch adds the frame's name and time.
    #[serde(skip_serializing_if = "Option::is_none")]
    seen_baskets_per_layer: Option<Vec<u32>>,
}

/// The platform plane a frame was measured against.
#[derive(Serialize)]
struct PlaneOutput {
    source: &'static str,
    normal_camera: [f64; 3],
    camera_height_m: f64,
    fit: Option<FitOutput>,
    rig_vs_fit_deg: Option<f64>,
    rig_vs_fit_m: Option<f64>,
    rig_vs_fit_at_detections_m: Option<f64>,
    replaced_rig: bool,
    height_sigma_m: Option<f64>,
}

/// The RANSAC fit of the platform.
#[derive(Serialize)]
struct FitOutput {
    inlier_count: usize,
    inlier_fraction: f64,
    residual_m: f64,
}

/// One detection measured.
#[derive(Serialize)]
struct DetectionOutput<'a> {
    index: usize,
    class: &'a str,
    score: Option<f64>,
    bbox_px: [f64; 4],
    roi_px: Option<[u32; 4]>,
    height_m: Option<f64>,
    height_p10_m: Option<f64>,
    height_p90_m: Option<f64>,
    height_mean_m: Option<f64>,
    height_sigma_m: Option<f64>,
    evidence: Option<&'static str>,
    valid_fraction: f64,
    valid_pixels: usize,
    layer: Option<u32>,
    distance_m: Option<f64>,
    counted: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    reason: Option<&'static str>,
}

/// The result object of one frame; `in_run` for a frame of a loading run.
fn frame_json(s: &Setup, depth_path: &Path, f: &FrameResult, counts: &LayerCounts, in_run: bool) -> Value {
    let p = &f.platform;
    let seen_baskets = f.objects.iter().filter(|o| o.cargo.is_basket() && o.layer.is_some()).count() as u32;
    let detections = f
        .objects
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let stat = |g: fn(&freightsense::height_layers::RoiStats) -> f64| o.stats.as_ref().map(g);
            DetectionOutput {
                index: k,
                class: &o.detection.class,
                score: o.detection.score,
                bbox_px: o.detection.bbox_px,
                roi_px: o.roi.map(|r| [r.u0, r.v0, r.u1, r.v1]),
                height_m: stat(|s| s.height_m),
                height_p10_m: stat(|s| s.p10_m),
                height_p90_m: stat(|s| s.p90_m),
                height_mean_m: stat(|s| s.mean_m),
                height_sigma_m: stat(|s| s.sigma_m),
                evidence: o.stats.and_then(|s| s.evidence).map(|e| e.name()),
                valid_fraction: o.valid_fraction,
                valid_pixels: o.valid_pixels,
                layer: o.layer,
                distance_m: o.distance_m,
                counted: match (o.cargo, o.layer) {
                    (Cargo::Full, Some(_)) => "full",
                    (Cargo::Empty, Some(_)) => "empty",
                    _ => "no",
                },
                reason: o.reason,
            }
        })
        .collect();
    let out = HeightLayersOutput {
        schema: schema("height-layers"),
        depth: depth_path,
        model: match s.params.model {
            ModelChoice::Plane => "plane",
            ModelChoice::Seed { .. } => "seed",
        },
        statistic: match s.params.statistic {
            Statistic::Top => "top",
            Statistic::Mean => "mean",
            Statistic::P90 => "p90",
        },
        plane: PlaneOutput {
            source: p.source,
            normal_camera: [p.plane.normal.x, p.plane.normal.y, p.plane.normal.z],
            camera_height_m: p.camera_height_m(),
            fit: p.fit.map(|f| FitOutput {
                inlier_count: f.inlier_count,
                inlier_fraction: f.inlier_fraction,
                residual_m: f.residual_m,
            }),
            rig_vs_fit_deg: p.rig_vs_fit_deg,
            rig_vs_fit_m: p.rig_vs_fit_m,
            rig_vs_fit_at_detections_m: p.rig_vs_fit_at_detections_m,
            replaced_rig: p.replaced_rig,
            height_sigma_m: p.height_sigma_m,
        },
        detections,
        totals: RunTotals::of(counts, seen_baskets, &s.load),
        volume_rests_on_guess: f.volume_rests_on_guess(&s.params.layers),
        warnings: &f.warnings,
        seen_baskets_per_layer: in_run.then(|| f.counts.per_layer().0),
    };
    freightsense::io::json::value_of(&out)
}

/// Per-frame detections of a run: a folder of NAME.json / NAME.txt, or a
/// JSON Lines file keyed by `frame`.
enum RunDetections {
    Folder(PathBuf),
    Lines(HashMap<String, Value>, PathBuf),
}

impl RunDetections {
    fn open(path: &Path) -> Result<RunDetections> {
        if path.is_dir() {
            return Ok(RunDetections::Folder(path.to_path_buf()));
        }
        let mut map = HashMap::new();
        for (k, v) in read_values(path)?.into_iter().enumerate() {
            let name = match v.get("frame") {
                Some(Value::String(s)) => s.clone(),
                Some(Value::Number(n)) => n.to_string(),
                _ => {
                    return Err(Error::format(
                        shown(path),
                        format!(
                            "object {k}: a run's detections need a `frame` (the depth file's name without extension)"
                        ),
                    ));
                }
            };
            map.insert(name, v);
        }
        Ok(RunDetections::Lines(map, shown(path).to_path_buf()))
    }

    /// The detections text of frame `name` and the path to name in errors.
    fn get(&self, name: &str) -> Result<(String, PathBuf)> {
        match self {
            RunDetections::Folder(dir) => {
                for ext in ["json", "txt"] {
                    let p = dir.join(format!("{name}.{ext}"));
                    if p.is_file() {
                        return Ok((std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?, p));
                    }
                }
                Err(Error::format(dir, format!("no detections for frame {name} ({name}.json or {name}.txt)")))
            }
            RunDetections::Lines(map, path) => map
                .get(name)
                .map(|v| (v.to_string(), path.clone()))
                .ok_or_else(|| Error::format(path, format!("no detections for frame {name}"))),
        }
    }
}

fn run_frames(a: &Args, dir: &Path) -> Result<ExitCode> {
    let (frames, range) = a.batch_args.window()?.select(list_depth_frames(dir)?);
    let rig_path = a.rig.clone().unwrap_or_else(|| dir.join("rig.json"));
    let s = setup(a, &rig_path)?;
    let dets = RunDetections::open(&a.detections)?;
    super::viz_folder(a.viz.as_deref())?;
    let mut batch = a.batch_args.batch("height-layers", Some(frames.len() as u64), dir, range)?;
    let mut counts = LayerCounts::default();
    for f in &frames {
        let result = dets.get(&f.name).and_then(|(text, path)| measure(&s, &f.path, &text, &path, &a.classes));
        let result = match result {
            Ok((frame, depth)) => {
                counts.keep_max(&frame.counts);
                if let Some(v) = &a.viz {
                    save_viz(&v.join(format!("{}.png", f.name)), &depth, &s, &frame, a.viz_max_m)?;
                }
                Ok(frame_json(&s, &f.path, &frame, &counts, true))
            }
            Err(e) => Err(e),
        };
        batch.emit(&f.name, f.timestamp_ns, ("depth", &f.path), result)?;
    }
    batch.carry(carry(&counts, &s.load));
    batch.finish()
}

/// What a shard of a loading run hands on (its report's `carry`): the
/// counts at its end and the layout its totals are measured against.
fn carry(counts: &LayerCounts, load: &Load) -> Value {
    freightsense::io::json::value_of(&freightsense::merge::LoadCarry {
        baskets: counts.baskets.clone(),
        full: counts.full.clone(),
        load: *load,
    })
}

/// Each detection's box with its class, height and layer (or why it has no height).
fn annotations(frame: &FrameResult) -> freightsense::io::foxglove::ImageAnnotations {
    use freightsense::io::foxglove::{ImageAnnotations, Rgba};
    use nalgebra::Point2;
    let mut out = ImageAnnotations::default();
    for o in &frame.objects {
        let [x1, y1, x2, y2] = o.detection.bbox_px;
        let (text, color) = match (o.stats, o.layer) {
            (Some(st), Some(l)) => (format!("{} {:.2} m L{l}", o.detection.class, st.height_m), Rgba::BOX),
            _ => (format!("{} {}", o.detection.class, o.reason.unwrap_or("no height")), Rgba::X),
        };
        out.rectangle(Point2::new(x1, y1), Point2::new(x2, y2), color);
        out.label(Point2::new(x1, y1 - 4.0), text, color);
    }
    out
}

/// Every depth message of a recorded loading run, one JSON line each in log-time order, the load carried through.
fn run_mcap(a: &Args, mcap: &Path) -> Result<ExitCode> {
    use freightsense::io::{mcap::DEFAULT_DEPTH_TOPIC, messages::decode_depth};
    let rig_path = a.rig.clone().ok_or_else(|| super::usage("--rig with --mcap"))?;
    let s = setup(a, &rig_path)?;
    let rec = a.batch_args.open_recording(mcap)?;
    let (channel, kind) = rec.image_channel(a.depth_topic.as_deref(), DEFAULT_DEPTH_TOPIC)?;
    let dets = RunDetections::open(&a.detections)?;
    super::viz_folder(a.viz.as_deref())?;
    let measure = |m: &freightsense::io::mcap::Message| {
        let name = m.log_time_ns.to_string();
        let label = PathBuf::from(format!("{}@{name}", mcap.display()));
        let depth = decode_depth(kind, m.payload(&label)?, s.rig.depth_scale).map_err(|e| Error::format(&label, e))?;
        let (text, path) = dets.get(&name)?;
        let r = measure_depth(&s, depth, &label, &text, &path, &a.classes)?;
        Ok((r, label))
    };
    let mut batch = a.batch_args.batch("height-layers", None, mcap, rec.shard_range(&a.batch_args.window()?))?;
    let mut counts = LayerCounts::default();
    super::ordered_parallel(
        rec.messages(channel, &a.batch_args.window()?)?,
        |m| (m.log_time_ns, measure(&m)),
        |(t, r): (u64, Result<(_, PathBuf)>)| {
            let name = t.to_string();
            let result = r.and_then(|((frame, depth), label): ((FrameResult, _), PathBuf)| {
                counts.keep_max(&frame.counts);
                if let Some(v) = &a.viz {
                    save_viz(&v.join(format!("{name}.png")), &depth, &s, &frame, a.viz_max_m)?;
                }
                let obj = frame_json(&s, &label, &frame, &counts, true);
                Ok(super::Measured { image: annotations(&frame), ..obj.into() })
            });
            batch.emit(&name, Some(t), ("mcap", mcap), result)
        },
    )?;
    batch.carry(carry(&counts, &s.load));
    batch.finish()
}
