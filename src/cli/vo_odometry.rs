//! `vo-odometry`: the robot's trajectory from its downward-looking floor
//! camera or its forward RGB-D camera, one JSON line per frame, optionally a
//! TUM file and a plot.

use super::Batch;
use clap::ValueEnum;
use freightsense::depth::DepthImage;
use freightsense::io::frames::{FrameFile, SYNC_TOLERANCE_MS, list_frames, nearest_frame};
use freightsense::io::image::{load_depth, load_gray};
use freightsense::io::json::{read_values, schema, shown};
use freightsense::io::mcap::Window;
use freightsense::io::rig::Rig;
use freightsense::io::shard::ShardRange;
use freightsense::merge::{Anchor, ODOMETRY_WARMUP_NS, OdometryCarry};
use freightsense::vo_odometry::flatfield::FlatField;
use freightsense::vo_odometry::forward::{ForwardEstimate, ForwardOdometer, ForwardParams};
use freightsense::vo_odometry::matches::Filter;
use freightsense::vo_odometry::trajectory::{Gap, Gaps, Resets, Stamped, planar, write_tum};
use freightsense::vo_odometry::{DownwardOdometer, DownwardParams, FrameEstimate, Method, Tracking};
use freightsense::{Error, Result};
use image::GrayImage;
use nalgebra::{Isometry2, Vector2};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Visual odometry of an omnidirectional AGV from its downward-looking floor
/// camera (--mode downward) or its forward RGB-D camera (--mode forward).
///
/// Each frame is flat-field corrected, C = (I − D)·m / (F − D) with the dark
/// frame D and flat frame F, binned 2×2 (frames under 640×480, which the
/// camera binned already, are not), and rectified onto the floor in the
/// robot frame through the rig's intrinsics, distortion and camera_to_robot
/// (whose z is the camera's height: the odometer's scale). Light that is
/// smooth over a few millimetres (the lamp's reflection on glossy epoxy, a
/// shadow) is taken off before the alignment. The motion from the current
/// keyframe is estimated about the robot's centre (x forward, y left, as the
/// contract's robot frame), from a constant-velocity prediction, so an
/// off-centre camera and fast on-spot turns are handled; a new keyframe is
/// taken only when the overlap runs low, so a standing robot does not drift.
/// Every frame says how sure it is: `sigma` (1σ of the step from its
/// keyframe and of the pose, from the alignment's information) and
/// `tracking`: `ok` (measured, well constrained in every direction, agreeing
/// with what the last velocity allows within 10 m/s² and 20 rad/s²),
/// `degraded` (measured but weakly or one-sidedly constrained — a line on a
/// plain floor, along which the pose is the prior's — at odds with the
/// prior, or just found again), `lost`
/// (not aligned, unreadable, or contradicting the prior outright: the pose is
/// the constant-velocity prediction for up to 0.5 s, then held, its sigma
/// growing). The first frame is the odometry frame's origin until a --resets
/// pose moves it into the tag map's world frame. One JSON line per frame:
/// `frame`, `timestamp_ns`, `pose` {x_m, y_m, yaw_deg}, `tracking`, `sigma`,
/// `prior_ratio`, `isotropy`, `inliers`, `residual`, `overlap_fraction`,
/// `correlation_ratio`, `keyframe`; in either mode the frame that ends a run
/// of lost frames adds `gap` {first_index, last_index, frames, unmeasured_s}.
///
/// Forward mode: FAST-9 corners with BRIEF descriptors on the colour frame,
/// lifted to 3D by the registered depth where its 3×3 neighbourhood agrees,
/// matched to the keyframe, RANSAC on three-point rigid 3D fits, refined by
/// Levenberg–Marquardt on the reprojection error; then a dense photometric
/// alignment to the keyframe on an image pyramid through the lens
/// distortion (plus a depth term where the depth frame was taken with the
/// colour), started from that fit or, where corners are too few or blurred,
/// from the constant-velocity prediction. `method` says which measured the
/// frame (`dense`, `features`, or `prediction` for a lost frame); `pose` adds
/// `z_m`, `position_m` and `rotation_quat_xyzw` (robot → odometry frame), and
/// `matches`, `reprojection_error_px`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Frame folder: mono (or colour, turned to grey) images named by their
    /// timestamps in ns or listed in frames.txt; may hold rig.json, dark.png, flat.png.
    #[arg(long, value_name = "DIR", required_unless_present = "mcap", conflicts_with = "mcap")]
    frames: Option<PathBuf>,
    /// An MCAP recording (needs --rig): downward, the floor camera's images;
    /// forward, colour and registered depth paired by time (ROS 2 Image or
    /// CompressedImage, or the Foxglove image schemas).
    #[arg(long, value_name = "F.mcap", requires = "rig")]
    mcap: Option<PathBuf>,
    /// With --mcap: the (colour) image topic (default: /camera/camera/color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    topic: Option<String>,
    /// With --mcap, forward mode: the registered depth topic
    /// (default: /camera/camera/aligned_depth_to_color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    depth_topic: Option<String>,
    /// Camera rig with intrinsics, distortion and camera_to_robot (default: the folder's rig.json).
    #[arg(long, value_name = "F")]
    rig: Option<PathBuf>,
    /// Which camera: `downward`, a mono camera looking down at the floor;
    /// `forward`, an RGB-D camera looking ahead (colour frames in --frames,
    /// registered depth in DIR/depth/ with depth.txt, or --depth-frames).
    #[arg(long, value_enum, default_value_t = Mode::Downward)]
    mode: Mode,
    /// Forward mode: the depth frames' folder (16-bit PNGs at the rig's depth_scale; default DIR/depth).
    #[arg(long, value_name = "DIR", requires = "frames")]
    depth_frames: Option<PathBuf>,
    /// Forward mode: the most a depth frame's time may differ from its colour frame's, milliseconds
    /// (a colour frame without one is reported and skipped).
    #[arg(long, default_value_t = SYNC_TOLERANCE_MS, value_name = "MS")]
    sync_tolerance_ms: f64,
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
    #[arg(long, default_value_t = DownwardParams::default().k, value_name = "K")]
    k: f64,
    /// Lowest correlation of an aligned frame with its keyframe (0–1); below it the frame is lost.
    #[arg(long, default_value_t = DownwardParams::default().min_zncc, value_name = "R")]
    min_correlation: f64,
    /// Write the trajectory in TUM format (`timestamp_s tx ty tz qx qy qz qw`), as evo reads it.
    #[arg(long, value_name = "F")]
    tum: Option<PathBuf>,
    /// Absolute poses to reset the drift: tag-pose output (JSON Lines with
    /// `timestamp_ns` and `robot_pose` {x_m, y_m, yaw_deg}); each applies
    /// once, at the first frame within 20 ms of its time.
    #[arg(long, value_name = "F")]
    resets: Option<PathBuf>,
    /// Write a PNG plot of the trajectory (white tracked, red lost, yellow resets) over the inlier count.
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    /// A downward-looking floor camera.
    Downward,
    /// A forward-looking RGB-D camera (colour frames with registered depth).
    Forward,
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

/// What one frame holds: a mono image (downward), or grey and depth (forward).
enum Pixels {
    Mono(GrayImage),
    /// Grey, depth, and the depth frame's time, ns.
    Rgbd(GrayImage, DepthImage, u64),
}

/// One frame to process: its name, time, where it came from, and the image or why there is none.
struct Input {
    name: String,
    timestamp_ns: u64,
    source: PathBuf,
    image: Result<Pixels>,
}

/// Either odometer, as the mode picks.
enum Odometer {
    Downward(Box<DownwardOdometer>, Method),
    Forward(Box<ForwardOdometer>),
}

/// The trajectory so far, for --tum and --viz.
#[derive(Default)]
struct Track {
    poses: Vec<Stamped>,
    lost: Vec<bool>,
    inliers: Vec<usize>,
    resets: Vec<bool>,
}

pub fn run(a: Args) -> Result<ExitCode> {
    if !(a.k.is_finite() && a.k > 0.0) {
        return Err(Error::Invalid(format!("--k must be positive, got {}", a.k)));
    }
    if a.mode == Mode::Downward && a.depth_topic.is_some() {
        return Err(Error::Invalid("--depth-topic is for --mode forward; a downward camera has no depth".into()));
    }
    let rig_path = match (&a.rig, &a.frames) {
        (Some(p), _) => p.clone(),
        (None, Some(dir)) => dir.join("rig.json"),
        (None, None) => return Err(super::usage("--rig with --mcap")),
    };
    let rig = Rig::load(&rig_path)?;
    if rig.camera_to_robot.is_none() {
        return Err(Error::format(
            shown(&rig_path),
            "no camera_to_robot: odometry needs the camera's mounting on the robot (for a downward camera its z is the height above the floor)",
        ));
    }
    let odo = match a.mode {
        Mode::Downward => {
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
            let odo = DownwardOdometer::new(&rig, flat, params)
                .map_err(|e| Error::format(shown(&rig_path), e.to_string()))?;
            Odometer::Downward(Box::new(odo), params.method)
        }
        Mode::Forward => Odometer::Forward(Box::new(ForwardOdometer::new(&rig, ForwardParams::default())?)),
    };
    let resets = match &a.resets {
        Some(p) => read_resets(p)?,
        None => Vec::new(),
    };
    // A shard runs odometry from a second before its range, writing none of
    // those frames, so its poses join the shard before's (see `merge`).
    let window = Window { lead_ns: ODOMETRY_WARMUP_NS, ..a.batch_args.window()? };
    let mut track = Track::default();
    let mut state = Sequence {
        odo,
        resets: Resets::new(resets),
        track: &mut track,
        index: 0,
        gaps: Gaps::default(),
        range: None,
        warmup: OdometryCarry { warmup_frames: 0, anchor: None, reset_in_warmup: false },
    };
    let code = if let Some(dir) = &a.frames {
        let (frames, range) = window.select(list_frames(dir, "frames.txt")?);
        state.range = range;
        for f in &frames {
            if f.timestamp_ns.is_none() {
                return Err(Error::format(
                    &f.path,
                    "a frame needs a time: name it by its timestamp in ns or list it in frames.txt",
                ));
            }
        }
        let depths = match a.mode {
            Mode::Downward => Vec::new(),
            Mode::Forward => {
                let depth_dir = a.depth_frames.clone().unwrap_or_else(|| dir.join("depth"));
                list_frames(&depth_dir, "depth.txt")?
            }
        };
        let tolerance_ns = (a.sync_tolerance_ms.max(0.0) * 1e6) as u64;
        let mut batch = a.batch_args.batch("vo-odometry", Some(frames.len() as u64), dir, range)?;
        // Decoding runs in parallel; the odometry is sequential by nature.
        let load = |f: FrameFile| {
            let t = f.timestamp_ns.expect("checked above");
            let image = match a.mode {
                Mode::Downward => load_gray(&f.path).map(Pixels::Mono),
                Mode::Forward => load_gray(&f.path).and_then(|g| {
                    let d = nearest_frame(&depths, t, tolerance_ns).ok_or_else(|| {
                        Error::format(&f.path, format!("no depth frame within {} ms", a.sync_tolerance_ms))
                    })?;
                    let depth_time = d.timestamp_ns.expect("nearest_frame only pairs timed frames");
                    Ok(Pixels::Rgbd(g, load_depth(&d.path, rig.depth_scale)?, depth_time))
                }),
            };
            Input { name: f.name, timestamp_ns: t, source: f.path, image }
        };
        super::ordered_parallel(frames.into_iter().map(Ok), load, |input| state.step(&mut batch, input, "frames"))?;
        state.end(&mut batch);
        batch.finish()?
    } else {
        let mcap = a.mcap.as_ref().ok_or_else(|| super::usage("--frames or --mcap"))?;
        let rec = a.batch_args.open_recording(mcap)?;
        state.range = rec.shard_range(&window);
        let mut batch = a.batch_args.batch("vo-odometry", None, mcap, state.range)?;
        let (channel, kind) = rec.image_channel(a.topic.as_deref(), freightsense::io::mcap::DEFAULT_COLOUR_TOPIC)?;
        let label = |t: u64| PathBuf::from(format!("{}@{t}", mcap.display()));
        let grey = |m: &freightsense::io::mcap::Message| {
            let label = label(m.log_time_ns);
            freightsense::io::messages::decode_colour(kind, m.payload(&label)?)
                .map(|rgb| image::DynamicImage::ImageRgb8(rgb).to_luma8())
                .map_err(|e| Error::format(&label, e))
        };
        if a.mode == Mode::Downward {
            let decode = |m: freightsense::io::mcap::Message| {
                let t = m.log_time_ns;
                Input { name: t.to_string(), timestamp_ns: t, source: mcap.clone(), image: grey(&m).map(Pixels::Mono) }
            };
            super::ordered_parallel(rec.messages(channel, &window)?, decode, |input| {
                state.step(&mut batch, input, "mcap")
            })?;
        } else {
            use freightsense::io::mcap::{DEFAULT_DEPTH_TOPIC, Pairs};
            let (depth_channel, depth_kind) = rec.image_channel(a.depth_topic.as_deref(), DEFAULT_DEPTH_TOPIC)?;
            let tolerance_ns = (a.sync_tolerance_ms.max(0.0) * 1e6) as u64;
            let messages = rec.messages_of(
                &[channel, depth_channel],
                &window.for_pairs(tolerance_ns.saturating_add(ODOMETRY_WARMUP_NS)),
            )?;
            let decode = |p: freightsense::io::mcap::Pair| {
                let t = p.colour.log_time_ns;
                let image = p
                    .depth
                    .ok_or_else(|| {
                        Error::format(&label(t), format!("no depth frame within {} ms", a.sync_tolerance_ms))
                    })
                    .and_then(|d| {
                        let depth = freightsense::io::messages::decode_depth(
                            depth_kind,
                            d.payload(&label(d.log_time_ns))?,
                            rig.depth_scale,
                        )
                        .map_err(|e| Error::format(&label(d.log_time_ns), e))?;
                        Ok(Pixels::Rgbd(grey(&p.colour)?, depth, d.log_time_ns))
                    });
                Input { name: t.to_string(), timestamp_ns: t, source: mcap.clone(), image }
            };
            super::ordered_parallel(Pairs::new(messages, tolerance_ns, window.every), decode, |input| {
                state.step(&mut batch, input, "mcap")
            })?;
        }
        state.end(&mut batch);
        batch.finish()?
    };
    if let Some(p) = &a.tum {
        std::fs::write(p, write_tum(&track.poses)).map_err(|e| Error::io(p, e))?;
    }
    if let Some(p) = &a.viz {
        let xy: Vec<(f64, f64)> =
            track.poses.iter().map(|s| (s.pose.translation.vector.x, s.pose.translation.vector.y)).collect();
        let img = freightsense::viz::trajectory_plot(&xy, &track.lost, &track.resets, &track.inliers, None, 1024);
        freightsense::io::image::save_rgb(p, &img)?;
    }
    Ok(code)
}

/// The odometer running over a sequence, writing each frame's line.
struct Sequence<'a> {
    odo: Odometer,
    resets: Resets<Isometry2<f64>>,
    track: &'a mut Track,
    index: usize,
    gaps: Gaps,
    /// A shard's range: frames before it warm the odometry up unwritten, frames after it are not read.
    range: Option<ShardRange>,
    /// The warm-up so far, for the shard report.
    warmup: OdometryCarry,
}

impl Sequence<'_> {
    /// Reports a gap still open at the end of the run, and hands the warm-up to the shard report.
    fn end(&mut self, batch: &mut Batch) {
        if let Some(gap) = self.gaps.finish() {
            batch.warn(&gap_message(&gap, "lost to the end of the run"));
        }
        if self.range.is_some() {
            batch.carry(freightsense::io::json::value_of(&self.warmup));
        }
    }

    fn step(&mut self, batch: &mut Batch, input: Input, key: &str) -> Result<()> {
        let t = input.timestamp_ns;
        // Frames past the range, or before its warm-up (delivered when
        // --every counts from the window's start), are not this shard's.
        if self.range.is_some_and(|r| r.after(t) || r.before(t.saturating_add(ODOMETRY_WARMUP_NS))) {
            return Ok(());
        }
        let warming = self.range.is_some_and(|r| t < r.from);
        let index = self.index;
        self.index += 1;
        let source = input.source.clone();
        let as_input = |e: Error| match e {
            Error::Invalid(m) => Error::format(&source, m),
            other => other,
        };
        let reset = self.resets.take_at(t);
        let (estimate, pose, lost, inliers, failure) = match &mut self.odo {
            Odometer::Downward(odo, method) => {
                let processed = input.image.and_then(|f| match f {
                    Pixels::Mono(g) => odo.process(t, &g).map_err(as_input),
                    // The odometer and the frames are chosen by the same --mode.
                    Pixels::Rgbd(..) => {
                        Err(Error::Invalid("a colour and depth frame reached downward odometry".into()))
                    }
                });
                let (mut e, failure) = match processed {
                    Ok(e) => (e, None),
                    Err(err) => (odo.skip(t), Some(err)),
                };
                if let Some(p) = reset {
                    odo.reset(p);
                    e.pose = p;
                }
                let pose = planar(e.pose.translation.x, e.pose.translation.y, e.pose.rotation.angle());
                (
                    Estimate::Downward(downward_output(&e, *method)),
                    pose,
                    e.tracking == Tracking::Lost,
                    e.inliers,
                    failure,
                )
            }
            Odometer::Forward(odo) => {
                let processed = input.image.and_then(|f| match f {
                    Pixels::Rgbd(g, d, depth_time) => odo.process(t, &g, &d, depth_time).map_err(as_input),
                    Pixels::Mono(_) => Err(Error::Invalid("a frame without depth reached forward odometry".into())),
                });
                let (mut e, failure) = match processed {
                    Ok(e) => (e, None),
                    Err(err) => (odo.skip(t), Some(err)),
                };
                if let Some(p) = reset {
                    let robot = planar(p.translation.x, p.translation.y, p.rotation.angle());
                    odo.reset(robot);
                    e.pose = robot;
                }
                (Estimate::Forward(forward_output(&e)), e.pose, e.tracking == Tracking::Lost, e.inliers, failure)
            }
        };
        if !warming {
            self.track.poses.push(Stamped { timestamp_ns: t, pose });
            self.track.lost.push(lost);
            self.track.inliers.push(inliers);
            self.track.resets.push(reset.is_some());
        }
        // A reset fixes the pose as a measurement does.
        let gap = self.gaps.push(index, t, lost && reset.is_none());
        if let Some(gap) = gap.as_ref().filter(|_| !warming) {
            batch.warn(&gap_message(gap, "lost"));
        }
        let line = freightsense::io::json::value_of(&VoLine {
            estimate,
            index,
            reset: reset.is_some(),
            gap: gap.as_ref().map(|g| GapOutput {
                first_index: g.first_index,
                last_index: g.last_index,
                frames: g.frames(),
                unmeasured_s: g.unmeasured_ns as f64 * 1e-9,
            }),
        });
        if warming {
            self.warmup.warmup_frames += 1;
            self.warmup.reset_in_warmup |= reset.is_some();
            self.warmup.anchor = Some(Anchor { timestamp_ns: t, pose: line["pose"].clone() });
            return Ok(());
        }
        match failure {
            None => batch.emit(&input.name, Some(t), (key, &input.source), Ok(line)),
            Some(e) => batch.emit_failure(&input.name, Some(t), (key, &input.source), &e, line),
        }
    }
}

/// The `freightsense.vo-odometry.v1` line of one frame: the estimate, its
/// place in the run, and on the frame that ends a run of lost frames, the gap.
#[derive(Serialize)]
struct VoLine {
    #[serde(flatten)]
    estimate: Estimate,
    index: usize,
    reset: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    gap: Option<GapOutput>,
}

/// One frame's estimate, downward or forward.
#[derive(Serialize)]
#[serde(untagged)]
enum Estimate {
    Downward(DownwardOutput),
    Forward(ForwardOutput),
}

/// The lost frames a measured frame ends.
#[derive(Serialize)]
struct GapOutput {
    first_index: usize,
    last_index: usize,
    frames: usize,
    unmeasured_s: f64,
}

/// A downward frame's estimate.
#[derive(Serialize)]
struct DownwardOutput {
    schema: String,
    pose: PlanarPose,
    tracking: &'static str,
    method: &'static str,
    inliers: usize,
    residual: Option<f64>,
    overlap_fraction: f64,
    correlation_ratio: f64,
    keyframe: bool,
    sigma: DownwardSigma,
    prior_ratio: Option<f64>,
    isotropy: Option<f64>,
    /// With --method matches: the matches and their RMS after the fit.
    #[serde(skip_serializing_if = "Option::is_none")]
    matches: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    match_rms_mm: Option<Option<f64>>,
}

/// The robot's pose in the plane.
#[derive(Serialize)]
struct PlanarPose {
    x_m: f64,
    y_m: f64,
    yaw_deg: f64,
}

/// A downward frame's σ: of its step, and accumulated.
#[derive(Serialize)]
struct DownwardSigma {
    step_position_m: Option<f64>,
    step_yaw_deg: Option<f64>,
    position_m: Option<f64>,
    yaw_deg: Option<f64>,
}

/// A forward frame's estimate.
#[derive(Serialize)]
struct ForwardOutput {
    schema: String,
    pose: SpatialPose,
    tracking: &'static str,
    method: &'static str,
    inliers: usize,
    matches: usize,
    residual: Option<f64>,
    reprojection_error_px: Option<f64>,
    keyframe: bool,
    sigma: Option<ForwardSigma>,
}

/// The robot's pose in space, and its planar part.
#[derive(Serialize)]
struct SpatialPose {
    x_m: f64,
    y_m: f64,
    z_m: f64,
    yaw_deg: f64,
    position_m: [f64; 3],
    rotation_quat_xyzw: [f64; 4],
}

/// A forward frame's step σ.
#[derive(Serialize)]
struct ForwardSigma {
    step_rotation_deg: f64,
    step_position_m: f64,
}

/// `v` where it is a number (JSON has no NaN or infinity), else null.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn gap_message(g: &Gap, what: &str) -> String {
    let frames = if g.frames() == 1 {
        format!("frame {}", g.first_index)
    } else {
        format!("frames {}–{}", g.first_index, g.last_index)
    };
    format!(
        "{frames} {what} ({:.2} s unmeasured): their poses are the motion prior's prediction",
        g.unmeasured_ns as f64 * 1e-9
    )
}

fn forward_output(e: &ForwardEstimate) -> ForwardOutput {
    let p = e.pose.translation.vector;
    let q = e.pose.rotation.coords;
    ForwardOutput {
        schema: schema("vo-odometry"),
        pose: SpatialPose {
            x_m: p.x,
            y_m: p.y,
            z_m: p.z,
            yaw_deg: freightsense::vo_odometry::trajectory::yaw(&e.pose).to_degrees(),
            position_m: [p.x, p.y, p.z],
            rotation_quat_xyzw: [q.x, q.y, q.z, q.w],
        },
        tracking: e.tracking.name(),
        method: e.method.name(),
        inliers: e.inliers,
        matches: e.matches,
        residual: finite(e.residual_px),
        reprojection_error_px: finite(e.residual_px),
        keyframe: e.keyframe,
        sigma: e
            .sigma
            .map(|s| ForwardSigma { step_rotation_deg: s.rotation_rad.to_degrees(), step_position_m: s.position_m }),
    }
}

fn downward_output(e: &FrameEstimate, method: Method) -> DownwardOutput {
    DownwardOutput {
        schema: schema("vo-odometry"),
        pose: PlanarPose {
            x_m: e.pose.translation.x,
            y_m: e.pose.translation.y,
            yaw_deg: freightsense::geometry::wrap_heading_deg(e.pose.rotation.angle().to_degrees()),
        },
        tracking: e.tracking.name(),
        method: method.name(),
        inliers: e.inliers,
        residual: finite(e.residual),
        overlap_fraction: e.overlap,
        correlation_ratio: e.zncc,
        keyframe: e.keyframe,
        sigma: DownwardSigma {
            step_position_m: finite(e.sigma.step_position_m),
            step_yaw_deg: finite(e.sigma.step_yaw_rad.to_degrees()),
            position_m: finite(e.sigma.position_m),
            yaw_deg: finite(e.sigma.yaw_rad.to_degrees()),
        },
        prior_ratio: finite(e.prior_ratio),
        isotropy: finite(e.isotropy),
        matches: e.matches,
        match_rms_mm: e.matches.map(|_| finite(e.residual)),
    }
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
