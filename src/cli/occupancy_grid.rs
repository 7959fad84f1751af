//! `occupancy-grid`: obstacles around an AGV from its depth cameras, as a
//! 2-D grid in the robot frame.

use super::emit_output;
use freightsense::depth::DepthImage;
use freightsense::io::frames::{FrameFile, SYNC_TOLERANCE_MS, list_depth_frames, nearest_frame};
use freightsense::io::json::schema;
use freightsense::io::mcap::Window;
use freightsense::io::rig::Rig;
use freightsense::occupancy_grid::{
    FREE, Grid, GridParams, Mapper, OCCUPIED, Observation, OccupiedCell, Persistence, StageCounts, UNKNOWN,
};
use freightsense::{Error, Result};
use nalgebra::Isometry3;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Obstacles around an AGV from its depth cameras, as a 2-D occupancy grid.
///
/// Each camera's depth frame (or PLY, in the camera frame) goes into the
/// robot frame by its rig's `camera_to_robot`; several cameras (`--rig` given
/// once per input, in the same order) are merged into one grid. The cascade:
/// pass-through on range, grid and the robot's height band; floor reflections
/// (points below the floor) dropped; per cell, too low, too few points or too
/// flat cleared; isolated cells cleared. Free cells are where rays reached the
/// floor. Output: `nav_msgs/OccupancyGrid` values (−1 unknown, 0 free, 100
/// occupied) row-major from the cell at `origin`, and every occupied cell's
/// lowest and highest point and class (`floor_level`, `body`, `hanging`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Depth image, 16-bit PNG, of the camera of the --rig at the same place (repeat for more cameras).
    #[arg(long, value_name = "F", conflicts_with_all = ["ply", "frames", "mcap"], required_unless_present_any = ["ply", "frames", "mcap"])]
    depth: Vec<PathBuf>,
    /// Point cloud, PLY, x y z in metres in the camera frame of the --rig at the same place (repeat
    /// for more cameras).
    #[arg(long, value_name = "F", conflicts_with_all = ["frames", "mcap"])]
    ply: Vec<PathBuf>,
    /// A folder of depth frames (16-bit PNGs named by their timestamps in ns or listed in
    /// frames.txt): one JSON line per frame of the first folder; repeat for more cameras, each
    /// frame of a later folder matched to the first's by timestamp (within --sync-ms). The rig
    /// defaults to DIR/rig.json.
    #[arg(long, value_name = "DIR", conflicts_with = "mcap")]
    frames: Vec<PathBuf>,
    /// An MCAP recording: every depth image (16UC1, mono16, 32FC1, compressedDepth or 16-bit PNG)
    /// on the first --topic, one JSON line each; the other topics' latest depth within --sync-ms
    /// before it joins it (one camera a topic).
    #[arg(long, value_name = "F.mcap")]
    mcap: Option<PathBuf>,
    /// With --mcap: a depth topic, one per camera, in the order of the --rig files (default: the
    /// RealSense wrapper's /camera/camera/aligned_depth_to_color/image_raw).
    #[arg(long, value_name = "TOPIC", requires = "mcap")]
    topic: Vec<String>,
    /// Camera rig with `camera_to_robot` (rig.json), one per camera in the order of the inputs.
    #[arg(long, value_name = "F")]
    rig: Vec<PathBuf>,
    /// How far apart in time the cameras' frames of one grid may be, milliseconds.
    #[arg(long, default_value_t = SYNC_TOLERANCE_MS, value_name = "MS")]
    sync_ms: f64,
    /// Cell side, metres.
    #[arg(long, default_value_t = GridParams::default().resolution_m, value_name = "M")]
    resolution_m: f64,
    /// The grid reaches this far from the robot's origin along ±x and ±y, metres.
    #[arg(long, default_value_t = GridParams::default().extent_m, value_name = "M")]
    extent_m: f64,
    /// The band's bottom: a cell whose highest point is lower is floor, metres above the floor.
    #[arg(long, default_value_t = GridParams::default().min_height_m, value_name = "M")]
    min_height_m: f64,
    /// The band's top, the robot's height with a margin: points above (a ceiling, a beam the robot
    /// passes under) are no obstacle, metres.
    #[arg(long, default_value_t = GridParams::default().max_height_m, value_name = "M")]
    max_height_m: f64,
    /// Depth nearer than this is dropped (the camera's minimum range), metres of z-depth.
    #[arg(long, default_value_t = GridParams::default().min_range_m, value_name = "M")]
    min_range_m: f64,
    /// Depth farther than this is dropped (a threshold filter: the D455's error is 4.5 cm at 3 m), metres of z-depth.
    #[arg(long, default_value_t = GridParams::default().max_range_m, value_name = "M")]
    max_range_m: f64,
    /// Points within this of the floor are the floor seen (free space); farther below it they are
    /// reflections, metres.
    #[arg(long, default_value_t = GridParams::default().floor_band_m, value_name = "M")]
    floor_band_m: f64,
    /// Keep the points below the floor band (the floor-reflection stage off).
    #[arg(long)]
    keep_reflections: bool,
    /// A cell with fewer points above the floor band is cleared (0 = stage off).
    #[arg(long, default_value_t = GridParams::default().min_points, value_name = "N")]
    min_points: u32,
    /// A cell below --hanging-clearance-m whose points spread less than this vertically is cleared
    /// (a phantom spot, a film of floor noise), metres (0 = stage off).
    #[arg(long, default_value_t = GridParams::default().min_spread_m, value_name = "M")]
    min_spread_m: f64,
    /// Each depth pixel in the band takes the median of the depths within 3σ of its own in a window
    /// of this radius, pixels, 0 to 3 (0 = off).
    #[arg(long, default_value_t = GridParams::default().denoise_px, value_name = "PX")]
    denoise_px: u32,
    /// An occupied cell with fewer occupied cells among its 8 neighbours is cleared (0 = stage off).
    #[arg(long, default_value_t = GridParams::default().min_neighbours, value_name = "N")]
    min_neighbours: u32,
    /// An isolated cell with at least this many points is kept all the same (a thin pole).
    #[arg(long, default_value_t = GridParams::default().keep_points, value_name = "N")]
    keep_points: u32,
    /// An occupied cell whose lowest point is at least this high, with the floor seen in it by a
    /// camera lower than that point, is `hanging`, metres.
    #[arg(long, default_value_t = GridParams::default().hanging_clearance_m, value_name = "M")]
    hanging_clearance_m: f64,
    /// An occupied cell whose highest point is below this is `floor_level`, metres.
    #[arg(long, default_value_t = GridParams::default().low_obstacle_m, value_name = "M")]
    low_obstacle_m: f64,
    /// With --frames or --mcap: keep cells seen occupied in the last S seconds unless seen free
    /// since (the grid is the robot's: for a robot standing or creeping), seconds.
    #[arg(long, value_name = "S")]
    decay_s: Option<f64>,
    /// Write the grid as the ROS map_server's map: this PGM and its YAML beside it (with --frames or
    /// --mcap: a folder, NAME.pgm and NAME.yaml per frame).
    #[arg(long, value_name = "F.pgm")]
    pgm: Option<PathBuf>,
    /// Write a top view of the grid to this PNG (with --frames or --mcap: a folder, NAME.png per frame).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
    #[command(flatten)]
    batch_args: super::BatchArgs,
}

impl Args {
    fn params(&self) -> GridParams {
        GridParams {
            resolution_m: self.resolution_m,
            extent_m: self.extent_m,
            min_height_m: self.min_height_m,
            max_height_m: self.max_height_m,
            min_range_m: self.min_range_m,
            max_range_m: self.max_range_m,
            floor_band_m: self.floor_band_m,
            reflections: !self.keep_reflections,
            min_points: self.min_points,
            min_spread_m: self.min_spread_m,
            denoise_px: self.denoise_px,
            min_neighbours: self.min_neighbours,
            keep_points: self.keep_points,
            hanging_clearance_m: self.hanging_clearance_m,
            low_obstacle_m: self.low_obstacle_m,
        }
    }
}

/// The frame the grid is in, as `frame_id` and as the `foxglove.Grid`'s.
const ROBOT_FRAME: &str = "robot";

/// One camera: its rig (from the file named) and its pose on the robot.
struct Camera {
    rig: Rig,
    rig_path: PathBuf,
    pose: Isometry3<f64>,
    rays: Vec<[f32; 2]>,
}

fn camera(rig_path: &Path) -> Result<Camera> {
    let rig = Rig::load(rig_path)?;
    let pose = rig.camera_to_robot.ok_or_else(|| {
        Error::format(rig_path, "has no camera_to_robot: the grid is in the robot frame, give where the camera sits")
    })?;
    let rays = rig.camera.normalized_grid();
    Ok(Camera { rig, rig_path: rig_path.to_path_buf(), pose, rays })
}

/// The rigs of `inputs` inputs: one `--rig` each, or for folders their own rig.json.
fn cameras(a: &Args, inputs: usize, default: impl Fn(usize) -> Option<PathBuf>) -> Result<Vec<Camera>> {
    let rigs: Vec<PathBuf> = if a.rig.is_empty() {
        (0..inputs).map(&default).collect::<Option<_>>().ok_or_else(|| super::usage("--rig, one per input"))?
    } else {
        a.rig.clone()
    };
    if rigs.len() != inputs {
        return Err(Error::Invalid(format!(
            "{inputs} inputs and {} --rig files: give one rig per camera, in the same order",
            rigs.len()
        )));
    }
    rigs.iter().map(|p| camera(p)).collect()
}

pub fn run(a: Args) -> Result<ExitCode> {
    let params = a.params();
    params.check()?;
    if !(a.sync_ms.is_finite() && a.sync_ms >= 0.0) {
        return Err(Error::Invalid(format!("--sync-ms must be 0 or more, got {}", a.sync_ms)));
    }
    if let Some(d) = a.decay_s {
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::Invalid(format!("--decay-s must be positive seconds, got {d}")));
        }
        if a.frames.is_empty() && a.mcap.is_none() {
            return Err(super::usage("--frames or --mcap with --decay-s (it keeps cells from frame to frame)"));
        }
    }
    if !a.frames.is_empty() {
        return run_frames(&a, params);
    }
    if let Some(mcap) = &a.mcap {
        return run_mcap(&a, params, mcap);
    }
    let inputs = if a.depth.is_empty() { &a.ply } else { &a.depth };
    let cams = cameras(&a, inputs.len(), |_| None)?;
    let mapper = mapper(params, &cams)?;
    let grid = if a.depth.is_empty() {
        let clouds: Vec<Vec<[f32; 3]>> =
            a.ply.iter().map(|p| freightsense::io::ply::read_ply(p).map(|c| c.points)).collect::<Result<_>>()?;
        let obs: Vec<Observation> = clouds.iter().map(|c| Observation::Points(c)).collect();
        mapper.map(&obs)?
    } else {
        let depths = a.depth.iter().zip(&cams).map(|(p, c)| load_depth(p, c)).collect::<Result<Vec<DepthImage>>>()?;
        mapper.map(&observations(&depths, &cams))?
    };
    let input = Input::Files { depth: &a.depth, ply: &a.ply, rig: cams.iter().map(|c| c.rig_path.as_path()).collect() };
    let out = output(&grid, input, &mapper);
    write_pictures(&grid, &cams, a.pgm.as_deref(), a.viz.as_deref())?;
    emit_output(&out)?;
    Ok(ExitCode::SUCCESS)
}

fn mapper(params: GridParams, cams: &[Camera]) -> Result<Mapper> {
    Mapper::new(params, &cams.iter().map(|c| c.pose).collect::<Vec<_>>())
}

fn load_depth(path: &Path, cam: &Camera) -> Result<DepthImage> {
    let depth = freightsense::io::image::load_depth(path, cam.rig.depth_scale)?;
    cam.rig.check_size(depth.width, depth.height, path)?;
    Ok(depth)
}

fn observations<'a>(depths: &'a [DepthImage], cams: &'a [Camera]) -> Vec<Observation<'a>> {
    depths.iter().zip(cams).map(|(d, c)| Observation::Depth { depth: d, rays: &c.rays }).collect()
}

fn write_pictures(grid: &Grid, cams: &[Camera], pgm: Option<&Path>, viz: Option<&Path>) -> Result<()> {
    if let Some(p) = pgm {
        freightsense::io::map_server::write_map(p, grid)?;
    }
    if let Some(p) = viz {
        let feet: Vec<[f64; 2]> = cams.iter().map(|c| [c.pose.translation.x, c.pose.translation.y]).collect();
        freightsense::io::image::save_rgb(p, &freightsense::viz::grid_view(grid, &feet))?;
    }
    Ok(())
}

/// What a grid was made from, as given.
#[derive(Serialize)]
#[serde(untagged)]
enum Input<'a> {
    /// Depth images or PLYs, one per rig.
    Files {
        #[serde(skip_serializing_if = "<[_]>::is_empty")]
        depth: &'a [PathBuf],
        #[serde(skip_serializing_if = "<[_]>::is_empty")]
        ply: &'a [PathBuf],
        rig: Vec<&'a Path>,
    },
    /// One frame per camera folder.
    Frames { depth: Vec<&'a Path>, rig: Vec<&'a Path> },
    /// Messages of a recording.
    Mcap { mcap: &'a Path, topics: &'a [String], rig: Vec<&'a Path> },
}

/// The pose of cell (0, 0)'s corner in the robot frame, as `nav_msgs/MapMetaData.origin`.
#[derive(Serialize)]
struct Origin {
    position_m: [f64; 3],
    rotation_quat_xyzw: [f64; 4],
}

/// How many cells of each value.
#[derive(Serialize)]
struct Counts {
    occupied: usize,
    free: usize,
    unknown: usize,
}

/// The `freightsense.occupancy-grid.v1` object.
#[derive(Serialize)]
struct OccupancyGridOutput<'a> {
    schema: String,
    input: Input<'a>,
    frame_id: &'static str,
    resolution_m: f64,
    width: usize,
    height: usize,
    origin: Origin,
    band_m: [f64; 2],
    data: &'a [i8],
    cells: &'a [OccupiedCell],
    counts: Counts,
    stages: &'a StageCounts,
}

fn output<'a>(grid: &'a Grid, input: Input<'a>, mapper: &Mapper) -> OccupancyGridOutput<'a> {
    let l = &grid.layout;
    let p = mapper.params();
    OccupancyGridOutput {
        schema: schema("occupancy-grid"),
        input,
        frame_id: ROBOT_FRAME,
        resolution_m: l.resolution_m,
        width: l.width,
        height: l.height,
        origin: Origin { position_m: [l.origin_m[0], l.origin_m[1], 0.0], rotation_quat_xyzw: [0.0, 0.0, 0.0, 1.0] },
        band_m: [p.min_height_m, p.max_height_m],
        data: &grid.data,
        cells: &grid.cells,
        counts: Counts { occupied: grid.count(OCCUPIED), free: grid.count(FREE), unknown: grid.count(UNKNOWN) },
        stages: &grid.stages,
    }
}

/// A batch's pictures go into folders, one file per frame.
fn batch_folders(a: &Args) -> Result<()> {
    super::viz_folder(a.viz.as_deref())?;
    super::viz_folder(a.pgm.as_deref())
}

/// What every grid of a batch is finished with, in frame order: the cells
/// remembered (`--decay-s`), the pictures, and for `--out-mcap` the grid message.
struct Finish<'a> {
    args: &'a Args,
    cams: &'a [Camera],
    mapper: &'a Mapper,
    memory: Persistence,
    /// Whether the batch records (`--out-mcap`), so the grid message is worth making.
    records: bool,
}

impl Finish<'_> {
    /// A shard's warm-up frame: only remembered, for the frames of its range.
    fn warm(&mut self, mut grid: Grid, t_ns: Option<u64>) {
        if let Some(d) = self.args.decay_s {
            self.memory.apply(&mut grid, t_ns.unwrap_or(0) as f64 * 1e-9, d);
        }
    }

    /// One grid of a batch as its line, with what `--out-mcap` draws of it.
    fn measured(&mut self, mut grid: Grid, name: &str, t_ns: Option<u64>, input: Input) -> Result<super::Measured> {
        let a = self.args;
        if let Some(d) = a.decay_s {
            self.memory.apply(&mut grid, t_ns.unwrap_or(0) as f64 * 1e-9, d);
        }
        let out = freightsense::io::json::value_of(&output(&grid, input, self.mapper));
        let pgm = a.pgm.as_ref().map(|d| d.join(format!("{name}.pgm")));
        let viz = a.viz.as_ref().map(|d| d.join(format!("{name}.png")));
        write_pictures(&grid, self.cams, pgm.as_deref(), viz.as_deref())?;
        let mut measured = super::Measured::from(out);
        if self.records {
            measured.grid = Some(freightsense::io::foxglove::grid_message(&grid, ROBOT_FRAME, t_ns.unwrap_or(0)));
        }
        Ok(measured)
    }
}

/// How long before a shard's range its grids are remembered (`--decay-s`), ns:
/// what the memory of its first frame holds.
fn warmup_ns(a: &Args) -> u64 {
    a.decay_s.map_or(0, |d| (d * 1e9).ceil() as u64)
}

/// Every frame of the first folder with the nearest frame of each other folder.
fn run_frames(a: &Args, params: GridParams) -> Result<ExitCode> {
    let window = Window { lead_ns: warmup_ns(a), ..a.batch_args.window()? };
    let lists: Vec<Vec<FrameFile>> = a.frames.iter().map(|d| list_depth_frames(d)).collect::<Result<_>>()?;
    let cams = cameras(a, a.frames.len(), |k| Some(a.frames[k].join("rig.json")))?;
    let mapper = mapper(params, &cams)?;
    let mut lists = lists.into_iter();
    let (mut driver, range) = window.select(lists.next().unwrap_or_default());
    driver.retain(|f| !range.is_some_and(|r| f.timestamp_ns.is_some_and(|t| r.after(t))));
    let others: Vec<Vec<FrameFile>> = lists.collect();
    batch_folders(a)?;
    let warming = |t: Option<u64>| range.is_some_and(|r| t.is_some_and(|t| r.before(t)));
    let own = driver.iter().filter(|f| !warming(f.timestamp_ns)).count();
    let mut batch = a.batch_args.batch("occupancy-grid", Some(own as u64), &a.frames[0], range)?;
    let tolerance_ns = (a.sync_ms * 1e6) as u64;
    let mut finish =
        Finish { args: a, cams: &cams, mapper: &mapper, memory: Persistence::default(), records: batch.records() };
    let measure = |f: &FrameFile| -> Result<(Vec<PathBuf>, Grid)> {
        let mut paths = vec![f.path.clone()];
        for (k, list) in others.iter().enumerate() {
            let t = f
                .timestamp_ns
                .ok_or_else(|| Error::format(&f.path, "has no timestamp to match the other cameras' frames by"))?;
            let g = nearest_frame(list, t, tolerance_ns).ok_or_else(|| {
                Error::format(&a.frames[k + 1], format!("no frame within {} ms of {t} ns", a.sync_ms))
            })?;
            paths.push(g.path.clone());
        }
        let depths = paths.iter().zip(&cams).map(|(p, c)| load_depth(p, c)).collect::<Result<Vec<_>>>()?;
        Ok((paths, mapper.map(&observations(&depths, &cams))?))
    };
    let rig_paths: Vec<&Path> = cams.iter().map(|c| c.rig_path.as_path()).collect();
    super::ordered_parallel(
        driver.into_iter().map(Ok),
        |f| {
            let r = measure(&f);
            (f, r)
        },
        |(f, r)| {
            if warming(f.timestamp_ns) {
                if let Ok((_, grid)) = r {
                    finish.warm(grid, f.timestamp_ns);
                }
                return Ok(());
            }
            let r = r.and_then(|(paths, grid)| {
                let input =
                    Input::Frames { depth: paths.iter().map(PathBuf::as_path).collect(), rig: rig_paths.clone() };
                finish.measured(grid, &f.name, f.timestamp_ns, input)
            });
            batch.emit(&f.name, f.timestamp_ns, ("depth", &f.path), r)
        },
    )?;
    batch.finish()
}

/// Every depth image on the first topic, with the latest of each other topic's.
fn run_mcap(a: &Args, params: GridParams, mcap: &Path) -> Result<ExitCode> {
    use freightsense::io::mcap::{DEFAULT_DEPTH_TOPIC, Message};
    use freightsense::io::messages::{Content, Format, decode_depth};
    let rec = a.batch_args.open_recording(mcap)?;
    let topics: Vec<String> = if a.topic.is_empty() { vec![DEFAULT_DEPTH_TOPIC.to_string()] } else { a.topic.clone() };
    let channels = topics
        .iter()
        .map(|t| rec.channel(&[Content::Image, Content::CompressedImage], Some(t), t, false))
        .collect::<Result<Vec<_>>>()?;
    let cams = cameras(a, topics.len(), |_| None)?;
    let mapper = mapper(params, &cams)?;
    let formats: Vec<Format> = channels.iter().map(|c| c.1).collect();
    let window = a.batch_args.window()?;
    let tolerance_ns = (a.sync_ms * 1e6) as u64;
    let lead = warmup_ns(a);
    // `every` counts the first topic's messages, not all of them.
    // A warm-up frame's partners lie up to the tolerance before it.
    let all = window.for_pairs(tolerance_ns.saturating_add(lead));
    let messages = rec.messages_of(&channels.iter().map(|c| c.0).collect::<Vec<_>>(), &all)?;
    batch_folders(a)?;
    let range = rec.shard_range(&window);
    let mut batch = a.batch_args.batch("occupancy-grid", None, mcap, range)?;
    // A shard's frames, and those of the warm-up before it that `--decay-s` remembers.
    let wanted = move |t: u64| range.is_none_or(|r| r.reaches(t, lead) && !r.after(t));
    let warming = |t: u64| range.is_some_and(|r| r.before(t));
    let (n, every) = (topics.len(), window.every.max(1));
    // Group each first-topic message with the latest of the others.
    let mut latest: Vec<Option<Message>> = vec![None; n];
    let mut seen = 0usize;
    let sets = messages.filter_map(move |m| match m {
        Err(e) => Some(Err(e)),
        Ok(m) if m.stream != 0 => {
            let k = m.stream;
            latest[k] = Some(m);
            None
        }
        Ok(m) => {
            seen += 1;
            let t = m.log_time_ns;
            if !(seen - 1).is_multiple_of(every) || !wanted(t) {
                return None;
            }
            let partners: Vec<Option<Message>> =
                latest[1..].iter().map(|p| p.clone().filter(|p| t.abs_diff(p.log_time_ns) <= tolerance_ns)).collect();
            Some(Ok((m, partners)))
        }
    });
    let measure = |m: &Message, partners: &[Option<Message>]| -> Result<Grid> {
        let t = m.log_time_ns;
        let mut depths = Vec::with_capacity(n);
        for (k, msg) in std::iter::once(Some(m)).chain(partners.iter().map(Option::as_ref)).enumerate() {
            let msg = msg.ok_or_else(|| {
                Error::format(mcap, format!("{}: no message within {} ms of {t} ns", topics[k], a.sync_ms))
            })?;
            let label = PathBuf::from(format!("{}@{}", mcap.display(), msg.log_time_ns));
            let depth = decode_depth(formats[k], msg.payload(&label)?, cams[k].rig.depth_scale)
                .map_err(|e| Error::format(&label, e))?;
            cams[k].rig.check_size(depth.width, depth.height, &label)?;
            depths.push(depth);
        }
        mapper.map(&observations(&depths, &cams))
    };
    let mut finish =
        Finish { args: a, cams: &cams, mapper: &mapper, memory: Persistence::default(), records: batch.records() };
    let rig_paths: Vec<&Path> = cams.iter().map(|c| c.rig_path.as_path()).collect();
    super::ordered_parallel(
        sets,
        |(m, partners)| (m.log_time_ns, measure(&m, &partners)),
        |(t, r)| {
            if warming(t) {
                if let Ok(grid) = r {
                    finish.warm(grid, Some(t));
                }
                return Ok(());
            }
            let r = r.and_then(|grid| {
                let input = Input::Mcap { mcap, topics: &topics, rig: rig_paths.clone() };
                finish.measured(grid, &t.to_string(), Some(t), input)
            });
            batch.emit(&t.to_string(), Some(t), ("mcap", mcap), r)
        },
    )?;
    batch.finish()
}
