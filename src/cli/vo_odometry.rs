//! `vo-odometry`: the robot's trajectory from its downward-looking floor
//! camera, one JSON line per frame, optionally a TUM file and a plot.

use super::Batch;
use clap::ValueEnum;
use freightsense::io::frames::list_frames;
use freightsense::io::image::load_gray;
use freightsense::io::json::{read_values, schema, shown};
use freightsense::odometry::flatfield::FlatField;
use freightsense::odometry::matches::Filter;
use freightsense::odometry::trajectory::{Stamped, planar, write_tum};
use freightsense::odometry::{DownwardOdometer, DownwardParams, FrameEstimate, Method, Tracking};
use freightsense::rig::Rig;
use freightsense::{Error, Result};
use image::GrayImage;
use nalgebra::{Isometry2, Vector2};
use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Visual odometry of an omnidirectional AGV from its downward-looking floor camera.
///
/// Each frame is flat-field corrected, C = (I − D)·m / (F − D) with the dark
/// frame D and flat frame F, binned 2×2, and rectified onto the floor in the
/// robot frame through the rig's intrinsics, distortion and camera_to_robot
/// (whose z is the camera's height: the odometer's scale). The motion from the
/// current keyframe is estimated about the robot's centre (x forward, y left,
/// as the contract's robot frame), so an off-centre camera and on-spot turns
/// are handled; a new keyframe is taken only when the overlap runs low, so a
/// standing robot does not drift. A frame that does not align is reported
/// `tracking: "lost"` with the pose held at the last good one. The first
/// frame is the odometry frame's origin until a --resets pose moves it into
/// the tag map's world frame. One JSON line per frame: `frame`,
/// `timestamp_ns`, `pose` {x_m, y_m, yaw_deg}, `tracking`, `inliers`,
/// `residual`, `overlap_fraction`, `correlation_ratio`, `keyframe`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Frame folder: mono (or colour, turned to grey) images named by their
    /// timestamps in ns or listed in frames.txt; may hold rig.json, dark.png, flat.png.
    #[arg(long, value_name = "DIR", required_unless_present = "mcap", conflicts_with = "mcap")]
    frames: Option<PathBuf>,
    /// An MCAP recording of the floor camera (sensor_msgs Image or CompressedImage; needs --rig).
    #[arg(long, value_name = "F.mcap", requires = "rig")]
    mcap: Option<PathBuf>,
    /// With --mcap: the image topic (default: /camera/camera/color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    topic: Option<String>,
    /// Camera rig with intrinsics, distortion and camera_to_robot (default: the folder's rig.json).
    #[arg(long, value_name = "F")]
    rig: Option<PathBuf>,
    /// Which camera: `downward`, a camera looking straight down at the floor.
    #[arg(long, value_enum, default_value_t = Mode::Downward)]
    mode: Mode,
    /// Dark frame D (lens capped), same size as the frames (default: the folder's dark.png).
    #[arg(long, value_name = "F", requires = "flat")]
    dark: Option<PathBuf>,
    /// Flat frame F (an even white target), same size (default: the folder's flat.png).
    #[arg(long, value_name = "F", requires = "dark")]
    flat: Option<PathBuf>,
    /// Motion estimator: `dense` aligns every textured pixel (works on
    /// near-uniform floors); `matches` tracks corners and fits the matches
    /// that pass --filter.
    #[arg(long, value_enum, default_value_t = MethodArg::Dense)]
    method: MethodArg,
    /// With --method matches: `histogram` (the paper's: orientation and
    /// length histograms, μ ± kσ), `ransac` (2-point SE(2)) or `none`.
    #[arg(long, value_enum, default_value_t = FilterArg::Ransac)]
    filter: FilterArg,
    /// The histogram filter's k: keep matches within μ ± kσ.
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    k: f64,
    /// Lowest correlation of an aligned frame with its keyframe (0–1); below it the frame is lost.
    #[arg(long, default_value_t = 0.3, value_name = "R")]
    min_correlation: f64,
    /// Write the trajectory in TUM format (`timestamp_s tx ty tz qx qy qz qw`), as evo reads it.
    #[arg(long, value_name = "F")]
    tum: Option<PathBuf>,
    /// Absolute poses to reset the drift: tag-pose output (JSON Lines with
    /// `timestamp_ns` and `robot_pose` {x_m, y_m, yaw_deg}); each applies at
    /// the frame nearest its time, within 20 ms.
    #[arg(long, value_name = "F")]
    resets: Option<PathBuf>,
    /// Write a PNG plot of the trajectory (white tracked, red lost, yellow resets) over the inlier count.
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    /// A downward-looking floor camera.
    Downward,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum MethodArg {
    /// Dense direct alignment.
    Dense,
    /// Tracked corner matches.
    Matches,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum FilterArg {
    /// Orientation and length histograms, μ ± kσ.
    Histogram,
    /// Two-point RANSAC.
    Ransac,
    /// No filter.
    None,
}

/// One frame to process: its name, time, where it came from, and the image or why there is none.
struct Input {
    name: String,
    timestamp_ns: u64,
    source: PathBuf,
    image: Result<GrayImage>,
}

/// The trajectory so far, for --tum and --viz.
#[derive(Default)]
struct Track {
    estimates: Vec<FrameEstimate>,
    resets: Vec<bool>,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let Mode::Downward = a.mode;
    if !(a.k.is_finite() && a.k > 0.0) {
        return Err(Error::Invalid(format!("--k must be positive, got {}", a.k)));
    }
    let rig_path = match (&a.rig, &a.frames) {
        (Some(p), _) => p.clone(),
        (None, Some(dir)) => dir.join("rig.json"),
        (None, None) => unreachable!("clap requires --rig with --mcap"),
    };
    let rig = Rig::load(&rig_path)?;
    if rig.camera_to_robot.is_none() {
        return Err(Error::format(
            shown(&rig_path),
            "no camera_to_robot: the downward odometer needs the camera's mounting on the robot (its z is the height above the floor)",
        ));
    }
    let flat = flat_field(&a, &rig)?;
    let params = DownwardParams {
        method: match a.method {
            MethodArg::Dense => Method::Dense,
            MethodArg::Matches => Method::Matches,
        },
        filter: match a.filter {
            FilterArg::Histogram => Filter::Histogram,
            FilterArg::Ransac => Filter::Ransac,
            FilterArg::None => Filter::None,
        },
        k: a.k,
        min_zncc: a.min_correlation,
        ..Default::default()
    };
    let mut odo =
        DownwardOdometer::new(&rig, flat, params).map_err(|e| Error::format(shown(&rig_path), e.to_string()))?;
    let resets = match &a.resets {
        Some(p) => read_resets(p)?,
        None => Vec::new(),
    };
    let mut track = Track::default();
    let mut state = Sequence { odo: &mut odo, resets: &resets, track: &mut track, method: params.method, index: 0 };
    let code = if let Some(dir) = &a.frames {
        let frames = list_frames(dir, "frames.txt")?;
        let mut batch = Batch::new("vo-odometry", Some(frames.len() as u64));
        for f in &frames {
            if f.timestamp_ns.is_none() {
                return Err(Error::format(
                    &f.path,
                    "a frame needs a time: name it by its timestamp in ns or list it in frames.txt",
                ));
            }
        }
        // Decoding runs in parallel; the odometry is sequential by nature.
        for chunk in frames.chunks(8 * rayon::current_num_threads().max(1)) {
            let inputs: Vec<Input> = chunk
                .par_iter()
                .map(|f| Input {
                    name: f.name.clone(),
                    timestamp_ns: f.timestamp_ns.expect("checked above"),
                    source: f.path.clone(),
                    image: load_gray(&f.path),
                })
                .collect();
            for input in inputs {
                state.step(&mut batch, input, "frames")?;
            }
        }
        batch.finish()
    } else {
        let mcap = a.mcap.as_ref().expect("clap requires --frames or --mcap");
        let mut batch = Batch::new("vo-odometry", None);
        freightsense::io::mcap::stream_colour(mcap, a.topic.as_deref(), 32, |kind, msgs| {
            let inputs: Vec<Input> = msgs
                .par_iter()
                .map(|(t, bytes)| {
                    let label = PathBuf::from(format!("{}@{t}", mcap.display()));
                    let image = freightsense::io::mcap::decode_colour(kind, bytes)
                        .map(|rgb| image::DynamicImage::ImageRgb8(rgb).to_luma8())
                        .map_err(|m| Error::format(&label, m));
                    Input { name: t.to_string(), timestamp_ns: *t, source: mcap.clone(), image }
                })
                .collect();
            for input in inputs {
                state.step(&mut batch, input, "mcap")?;
            }
            Ok(())
        })?;
        batch.finish()
    };
    if let Some(p) = &a.tum {
        let text = write_tum(&stamped(&track.estimates));
        std::fs::write(p, text).map_err(|e| Error::io(p, e))?;
    }
    if let Some(p) = &a.viz {
        let xy: Vec<(f64, f64)> =
            track.estimates.iter().map(|e| (e.pose.translation.x, e.pose.translation.y)).collect();
        let lost: Vec<bool> = track.estimates.iter().map(|e| e.tracking == Tracking::Lost).collect();
        let inliers: Vec<usize> = track.estimates.iter().map(|e| e.inliers).collect();
        let img = freightsense::viz::trajectory_plot(&xy, &lost, &track.resets, &inliers, None, 1024);
        freightsense::io::image::save_rgb(p, &img)?;
    }
    Ok(code)
}

/// The odometer running over a sequence, writing each frame's line.
struct Sequence<'a> {
    odo: &'a mut DownwardOdometer,
    resets: &'a [(u64, Isometry2<f64>)],
    track: &'a mut Track,
    method: Method,
    index: usize,
}

impl Sequence<'_> {
    fn step(&mut self, batch: &mut Batch, input: Input, key: &str) -> Result<()> {
        let index = self.index;
        self.index += 1;
        let processed = input.image.and_then(|img| {
            self.odo.process(input.timestamp_ns, &img).map_err(|e| match e {
                Error::Invalid(m) => Error::format(&input.source, m),
                other => other,
            })
        });
        let (estimate, failure) = match processed {
            Ok(e) => (e, None),
            Err(e) => (self.odo.skip(input.timestamp_ns), Some(e)),
        };
        let reset = self.resets.iter().find(|(t, _)| t.abs_diff(input.timestamp_ns) <= 20_000_000).map(|r| r.1);
        let estimate = match reset {
            Some(pose) => {
                self.odo.reset(pose);
                FrameEstimate { pose, ..estimate }
            }
            None => estimate,
        };
        self.track.estimates.push(estimate);
        self.track.resets.push(reset.is_some());
        let mut line = frame_json(&estimate, self.method);
        line["index"] = json!(index);
        line["reset"] = json!(reset.is_some());
        match failure {
            None => batch.emit(&input.name, Some(input.timestamp_ns), (key, &input.source), Ok(line)),
            Some(e) => batch.emit_failure(&input.name, Some(input.timestamp_ns), (key, &input.source), &e, line),
        }
    }
}

fn frame_json(e: &FrameEstimate, method: Method) -> Value {
    let finite = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    let mut v = json!({
        "schema": schema("vo-odometry"),
        "pose": {
            "x_m": e.pose.translation.x,
            "y_m": e.pose.translation.y,
            "yaw_deg": freightsense::geometry::wrap_yaw_deg(e.pose.rotation.angle().to_degrees()),
        },
        "tracking": e.tracking.name(),
        "method": method.name(),
        "inliers": e.inliers,
        "residual": finite(e.residual),
        "overlap_fraction": e.overlap,
        "correlation_ratio": e.zncc,
        "keyframe": e.keyframe,
    });
    if let Some(m) = e.matches {
        v["matches"] = json!(m);
        v["match_rms_mm"] = finite(e.residual);
    }
    v
}

fn stamped(estimates: &[FrameEstimate]) -> Vec<Stamped> {
    estimates
        .iter()
        .map(|e| Stamped {
            timestamp_ns: e.timestamp_ns,
            pose: planar(e.pose.translation.x, e.pose.translation.y, e.pose.rotation.angle()),
        })
        .collect()
}

/// The flat-field correction: --dark/--flat, else the folder's dark.png and
/// flat.png, else none (said on stderr).
fn flat_field(a: &Args, rig: &Rig) -> Result<FlatField> {
    let pair = match (&a.dark, &a.flat, &a.frames) {
        (Some(d), Some(f), _) => Some((d.clone(), f.clone())),
        (None, None, Some(dir)) if dir.join("dark.png").is_file() && dir.join("flat.png").is_file() => {
            Some((dir.join("dark.png"), dir.join("flat.png")))
        }
        _ => None,
    };
    let Some((dark_path, flat_path)) = pair else {
        eprintln!("freightsense vo-odometry: no dark and flat frame; the frames are used uncorrected");
        return Ok(FlatField::identity(rig.camera.width, rig.camera.height));
    };
    let (dark, flat) = (load_gray(&dark_path)?, load_gray(&flat_path)?);
    for (p, img) in [(&dark_path, &dark), (&flat_path, &flat)] {
        if img.dimensions() != (rig.camera.width, rig.camera.height) {
            return Err(Error::format(
                p,
                format!(
                    "is {}×{} but the rig's camera is {}×{}",
                    img.width(),
                    img.height(),
                    rig.camera.width,
                    rig.camera.height
                ),
            ));
        }
    }
    FlatField::new(&dark, &flat).map_err(|e| Error::format(&flat_path, e.to_string()))
}

/// Tag-pose robot poses with their times: `(timestamp_ns, pose)`; a line
/// without a robot pose is skipped, a malformed one is an error naming it.
fn read_resets(path: &Path) -> Result<Vec<(u64, Isometry2<f64>)>> {
    let mut out = Vec::new();
    for (n, v) in read_values(path)?.iter().enumerate() {
        let p = &v["robot_pose"];
        if p.is_null() {
            continue;
        }
        let bad = |what: &str| Error::format(shown(path), format!("entry {}: {what}", n + 1));
        let t = v["timestamp_ns"].as_u64().ok_or_else(|| bad("no `timestamp_ns`"))?;
        let f = |k: &str| {
            p[k].as_f64().filter(|x| x.is_finite()).ok_or_else(|| bad(&format!("robot_pose has no number `{k}`")))
        };
        out.push((t, Isometry2::new(Vector2::new(f("x_m")?, f("y_m")?), f("yaw_deg")?.to_radians())));
    }
    Ok(out)
}
