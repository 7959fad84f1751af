//! Subcommands: each module reads its inputs, calls the library and writes
//! JSON. Errors become the contract's exit status here and nowhere else.

mod cloud_obb;
mod detect;
mod fuse;
mod grasp;
mod height_layers;
mod hough_angle;
mod merge;
mod occupancy_grid;
mod plan_wheels;
mod rig;
mod send;
mod synth;
mod tag_pose;
mod topics;
mod vo_odometry;

use clap::{Parser, Subcommand};
use freightsense::{Error, ErrorKind};
use serde::Serialize;
use serde_json::Value;
use std::io::{IsTerminal, Write};
use std::process::ExitCode;

/// Logistics vision on recorded RGB-D, point-cloud and MCAP files.
///
/// Every subcommand writes JSON to stdout (pretty on a terminal, one line per
/// object in a pipe), diagnostics to stderr. Exit status: 0 success, 1 nothing
/// found (with an {"error": …} object on stdout), 2 bad usage or unreadable input.
/// Units: metres, degrees, seconds; frames and formats as in docs/CONVENTIONS.md.
#[derive(Debug, Parser)]
#[command(name = "freightsense", version, about, long_about)]
pub struct Cli {
    /// Worker threads for the parallel steps (0 = one per core).
    #[arg(long, global = true, default_value_t = 0, value_name = "N")]
    threads: usize,

    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    HoughAngle(hough_angle::Args),
    CloudObb(cloud_obb::Args),
    Detect(detect::Args),
    Fuse(fuse::Args),
    Grasp(grasp::Args),
    HeightLayers(height_layers::Args),
    OccupancyGrid(occupancy_grid::Args),
    PlanWheels(plan_wheels::Args),
    Send(send::Args),
    TagPose(tag_pose::Args),
    Rig(rig::Args),
    Topics(topics::Args),
    VoOdometry(vo_odometry::Args),
    Merge(merge::Args),
    Synth(synth::Args),
}

/// A failure on its way to the user: the exit status, the one-line message,
/// and for processing failures the JSON error object for stdout.
#[derive(Debug)]
pub struct CliError {
    subcommand: &'static str,
    code: u8,
    message: String,
    kind: ErrorKind,
}

impl CliError {
    fn new(subcommand: &'static str, err: Error) -> Self {
        let code = if err.is_input() { 2 } else { 1 };
        CliError { subcommand, code, message: err.to_string(), kind: err.kind() }
    }

    /// Prints the error as the contract says and returns the exit status.
    pub fn report(self) -> ExitCode {
        if self.code == 1 {
            let obj = ErrorOutput {
                schema: freightsense::io::json::schema(self.subcommand),
                error: ErrorBody { kind: self.kind, message: self.message.clone() },
            };
            // stdout may be closed; the stderr line still tells the user.
            let _ = emit(&freightsense::io::json::value_of(&obj));
        }
        eprintln!("freightsense {}: {}", self.subcommand, self.message.replace('\n', " "));
        ExitCode::from(self.code)
    }
}

/// The contract's `error` object: its kind and the sentence for people.
#[derive(Serialize)]
pub struct ErrorBody {
    kind: ErrorKind,
    message: String,
}

impl ErrorBody {
    /// An error object of `kind` saying `message`.
    pub fn new(kind: ErrorKind, message: String) -> Self {
        ErrorBody { kind, message }
    }

    /// The error object of `e`.
    pub fn of(e: &Error) -> Self {
        ErrorBody { kind: e.kind(), message: e.to_string() }
    }
}

/// A processing failure on stdout (exit 1): `{"schema", "error"}`.
#[derive(Serialize)]
pub struct ErrorOutput {
    /// `freightsense.<sub>.v1`.
    pub schema: String,
    /// What went wrong.
    pub error: ErrorBody,
}

/// A batch's line for a frame that failed: which frame, from where, and why
/// (with fields a subcommand adds, such as a recording's topic).
#[derive(Serialize)]
struct ErrorRecord<'a> {
    schema: String,
    frame: &'a str,
    timestamp_ns: Option<u64>,
    error: ErrorBody,
    #[serde(flatten)]
    source: std::collections::BTreeMap<&'a str, &'a std::path::Path>,
    #[serde(flatten)]
    extra: Option<&'a serde_json::Map<String, Value>>,
}

/// Writes one JSON object to stdout: pretty on a terminal, one line otherwise
/// (so a sequence of objects is JSON Lines).
pub fn emit(value: &Value) -> std::io::Result<()> {
    let out = std::io::stdout();
    let mut lock = out.lock();
    let text = if out.is_terminal() { serde_json::to_string_pretty(value) } else { serde_json::to_string(value) }
        .expect("a JSON value always serialises");
    writeln!(lock, "{text}")?;
    lock.flush()
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<ExitCode, CliError> {
    if cli.threads > 0 {
        // The main thread is one of the workers: with one thread the parallel
        // steps run inline, with no hand-off to a second thread and back.
        // Only fails if a pool already exists, which cannot happen this early.
        let _ = rayon::ThreadPoolBuilder::new().num_threads(cli.threads).use_current_thread().build_global();
    }
    match cli.command {
        Command::HoughAngle(a) => hough_angle::run(a).map_err(|e| CliError::new("hough-angle", e)),
        Command::CloudObb(a) => cloud_obb::run(a).map_err(|e| CliError::new("cloud-obb", e)),
        Command::Detect(a) => detect::run(a).map_err(|e| CliError::new("detect", e)),
        Command::Fuse(a) => fuse::run(a).map_err(|e| CliError::new("fuse", e)),
        Command::Grasp(a) => grasp::run(a).map_err(|e| CliError::new("grasp", e)),
        Command::HeightLayers(a) => height_layers::run(a).map_err(|e| CliError::new("height-layers", e)),
        Command::OccupancyGrid(a) => occupancy_grid::run(a).map_err(|e| CliError::new("occupancy-grid", e)),
        Command::PlanWheels(a) => plan_wheels::run(a).map_err(|e| CliError::new("plan-wheels", e)),
        Command::Send(a) => send::run(a).map_err(|e| CliError::new("send", e)),
        Command::TagPose(a) => tag_pose::run(a).map_err(|e| CliError::new("tag-pose", e)),
        Command::Rig(a) => rig::run(a).map_err(|e| CliError::new("rig", e)),
        Command::Topics(a) => topics::run(a).map_err(|e| CliError::new("topics", e)),
        Command::VoOdometry(a) => vo_odometry::run(a).map_err(|e| CliError::new("vo-odometry", e)),
        Command::Merge(a) => merge::run(a).map_err(|e| CliError::new("merge", e)),
        Command::Synth(a) => synth::run(a).map_err(|e| CliError::new("synth", e)),
    }
}

/// A usage error for a combination of options clap's rules already refuse:
/// kept as a checked error (exit 2) so that a rule changed later cannot turn
/// into a panic.
pub fn usage(what: &str) -> Error {
    Error::Invalid(format!("give {what}"))
}

/// Parses `a,b` into two numbers (clap value parser).
pub fn parse_pair(s: &str) -> Result<(f32, f32), String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!("expected two numbers as `min,max`, got `{s}`"));
    }
    let a: f32 = parts[0].parse().map_err(|_| format!("`{}` is not a number", parts[0]))?;
    let b: f32 = parts[1].parse().map_err(|_| format!("`{}` is not a number", parts[1]))?;
    if !(a.is_finite() && b.is_finite() && a < b) {
        return Err(format!("expected finite `min,max` with min < max, got `{s}`"));
    }
    Ok((a, b))
}

/// Parses a tag's side in metres, which must be positive (clap value parser).
pub fn parse_tag_size(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() && v > 0.0 { Ok(v) } else { Err(format!("a tag size must be positive metres, got {s}")) }
}

/// Parses `x,y` into two finite numbers in either order (a point or a
/// pixel; clap value parser).
pub fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let p: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|_| format!("`{}` is not a number", t.trim())))
        .collect::<Result<_, _>>()?;
    match p.as_slice() {
        [x, y] if x.is_finite() && y.is_finite() => Ok([*x, *y]),
        _ => Err(format!("expected two finite numbers `x,y`, got `{s}`")),
    }
}

/// Creates a batch's `--viz` folder, once before its frames (one NAME.png each).
pub fn viz_folder(viz: Option<&std::path::Path>) -> freightsense::Result<()> {
    if let Some(v) = viz {
        std::fs::create_dir_all(v).map_err(|e| Error::io(v, e))?;
    }
    Ok(())
}

/// Which frames of a folder or recording a batch takes, and where else its results go.
#[derive(Debug, Clone, clap::Args)]
pub struct BatchArgs {
    /// With --frames or --mcap: skip frames before this time, seconds after the first frame (a recording's first message on any topic).
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    pub start: Option<f64>,
    /// With --frames or --mcap: skip frames after this time, seconds after the first frame.
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    pub end: Option<f64>,
    /// With --frames or --mcap: take every N-th frame inside the time window.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub every: u64,
    /// With --frames or --mcap: also write every frame's result into this MCAP, as JSON messages on
    /// /freightsense/<subcommand> at the frame's time, to play beside the recording in Foxglove; from
    /// a recording also what to draw: foxglove.ImageAnnotations on .../annotations (box edges,
    /// regions, tag outlines and axes, basket boxes) and foxglove.SceneUpdate boxes on .../scene.
    #[arg(long, value_name = "F.mcap")]
    pub out_mcap: Option<std::path::PathBuf>,
    /// With --frames or --mcap: also write every line into this Parquet table, one row a frame:
    /// each scalar field a column (nested objects' fields under dotted names, e.g.
    /// `plane.camera_height_m`), lists (boxes, tags, detections) as list columns, for DuckDB,
    /// Polars or Spark. The lines are spooled beside it (F.spool) until the batch ends.
    #[arg(long, value_name = "F.parquet")]
    pub out_parquet: Option<std::path::PathBuf>,
    /// With --mcap: do not check the recording's CRCs (by default every chunk read and the summary
    /// are checked, and a chunk that fails is an error record for each frame in it).
    #[arg(long)]
    pub no_verify: bool,
    /// With --frames or --mcap: take only the K-th (from 1) of N equal time ranges of the window
    /// (after --start, --end and --every), so N processes share a recording or folder; their
    /// outputs in shard order are the unsharded run's (`freightsense merge` joins and checks them).
    #[arg(long, value_name = "K/N", value_parser = freightsense::io::shard::Shard::parse)]
    pub shard: Option<freightsense::io::shard::Shard>,
    /// With --shard: write the shard's report to this JSON file (its range, lines, errors, seconds,
    /// and the state a stateful subcommand carries over), which `freightsense merge` reads.
    #[arg(long, value_name = "F.json", requires = "shard")]
    pub shard_report: Option<std::path::PathBuf>,
}

/// The CRC policy `--no-verify` asks for.
pub fn crcs(no_verify: bool) -> freightsense::io::mcap::Crcs {
    if no_verify { freightsense::io::mcap::Crcs::Skip } else { freightsense::io::mcap::Crcs::Verify }
}

impl BatchArgs {
    /// Opens a recording with the CRC policy asked for; a summary that fails
    /// its CRC is said on stderr (the file is then read through, its chunks checked).
    pub fn open_recording(&self, path: &std::path::Path) -> freightsense::Result<freightsense::io::mcap::Recording> {
        let rec = freightsense::io::mcap::Recording::open_with(path, crcs(self.no_verify))?;
        if let Some(d) = rec.summary_damage() {
            eprintln!("freightsense: {}: {d}; reading the file through instead of its index", path.display());
        }
        Ok(rec)
    }

    /// The window, or why `--start`/`--end` make none.
    pub fn window(&self) -> freightsense::Result<freightsense::io::mcap::Window> {
        if let (Some(s), Some(e)) = (self.start, self.end)
            && e < s
        {
            return Err(Error::Invalid(format!("--end ({e} s) is before --start ({s} s)")));
        }
        Ok(freightsense::io::mcap::Window {
            start_s: self.start,
            end_s: self.end,
            every: self.every as usize,
            shard: self.shard,
            lead_ns: 0,
            counted: false,
        })
    }

    /// The batch's output for `subcommand` over `input`: `len` frames when
    /// known, `--out-mcap` when asked for, and the shard report of `range`
    /// written at the end when `--shard-report` is given.
    pub fn batch(
        &self,
        subcommand: &'static str,
        len: Option<u64>,
        input: &std::path::Path,
        range: Option<freightsense::io::shard::ShardRange>,
    ) -> freightsense::Result<Batch> {
        let mut batch = Batch::new(subcommand, len).recording_to(self.out_mcap.as_deref())?;
        batch.table = self.out_parquet.as_deref().map(freightsense::io::parquet::ParquetSpool::create).transpose()?;
        if let Some(path) = &self.shard_report {
            batch.report = Some(ShardReporting {
                path: path.clone(),
                input: input.to_path_buf(),
                selection: freightsense::io::shard::Selection {
                    start_s: self.start,
                    end_s: self.end,
                    every: self.every,
                },
                range,
                started: std::time::Instant::now(),
                first_ns: None,
                last_ns: None,
                carry: Value::Null,
            });
        }
        Ok(batch)
    }
}

/// A time in seconds, finite and not negative (clap value parser).
fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("expected a time in seconds (0 or more), got `{s}`")),
    }
}

/// Runs `work` on every item on the thread pool, a few items ahead of the
/// output, and hands each result to `emit` in the items' order as soon as
/// it and those before it are done: output streams, memory stays bounded
/// and no thread waits for the slowest frame of a group. An `Err` item
/// (a recording's damage) stops the intake; what came before it is emitted,
/// then the error is returned. With one thread everything runs inline.
pub fn ordered_parallel<T: Send, R: Send>(
    items: impl Iterator<Item = freightsense::Result<T>>,
    work: impl Fn(T) -> R + Sync,
    mut emit: impl FnMut(R) -> freightsense::Result<()>,
) -> freightsense::Result<()> {
    let threads = rayon::current_num_threads();
    if threads <= 1 {
        for item in items {
            emit(work(item?))?;
        }
        return Ok(());
    }
    let ahead = 4 * threads;
    let (tx, rx) = std::sync::mpsc::channel::<(usize, R)>();
    let work = &work;
    rayon::in_place_scope(|scope| {
        let mut items = items;
        let mut ready = std::collections::BTreeMap::new();
        let (mut launched, mut emitted, mut stop, mut exhausted) = (0usize, 0usize, None, false);
        loop {
            while stop.is_none() && !exhausted && launched - emitted < ahead {
                match items.next() {
                    Some(Ok(item)) => {
                        let (tx, k) = (tx.clone(), launched);
                        scope.spawn(move |_| {
                            // The receiver outlives the scope, so the send cannot fail.
                            let _ = tx.send((k, work(item)));
                        });
                        launched += 1;
                    }
                    Some(Err(e)) => stop = Some(e),
                    None => exhausted = true,
                }
            }
            if emitted == launched {
                return stop.map_or(Ok(()), Err);
            }
            // This thread is one of the pool's (`--threads` counts it): while
            // the next result is not there it works on the queued frames
            // rather than blocking a worker.
            while !ready.contains_key(&emitted) {
                match rx.try_recv() {
                    Ok((k, r)) => {
                        ready.insert(k, r);
                    }
                    Err(_) => {
                        if rayon::yield_now() != Some(rayon::Yield::Executed)
                            && let Ok((k, r)) = rx.recv_timeout(std::time::Duration::from_millis(1))
                        {
                            ready.insert(k, r);
                        }
                    }
                }
            }
            while let Some(r) = ready.remove(&emitted) {
                emitted += 1;
                emit(r)?;
            }
        }
    })
}

/// One frame's result and what of it `--out-mcap` draws next to the data.
pub struct Measured {
    /// The JSON line.
    pub json: Value,
    /// Outlines and labels on the image the result came from.
    pub image: freightsense::io::foxglove::ImageAnnotations,
    /// Boxes in 3-D.
    pub scene: Option<freightsense::io::foxglove::Scene>,
    /// The image's own stamp, which Foxglove matches annotations by (else the log time).
    pub stamp_ns: Option<u64>,
    /// A `foxglove.Grid` message (occupancy-grid).
    pub grid: Option<Value>,
}

impl From<Value> for Measured {
    fn from(json: Value) -> Measured {
        Measured { json, image: Default::default(), scene: None, stamp_ns: None, grid: None }
    }
}

/// A batch's output: one JSON line per frame in order (with `frame` and
/// `timestamp_ns`), an error record for a bad frame while the batch goes on,
/// a progress bar on a terminal, and exit 1 at the end if any frame failed.
pub struct Batch {
    subcommand: &'static str,
    bar: indicatif::ProgressBar,
    failed: usize,
    total: usize,
    recording: Option<freightsense::io::mcap_write::McapWriter>,
    table: Option<freightsense::io::parquet::ParquetSpool>,
    report: Option<ShardReporting>,
}

/// What a sharded batch gathers for its report.
struct ShardReporting {
    path: std::path::PathBuf,
    input: std::path::PathBuf,
    selection: freightsense::io::shard::Selection,
    range: Option<freightsense::io::shard::ShardRange>,
    started: std::time::Instant,
    first_ns: Option<u64>,
    last_ns: Option<u64>,
    carry: Value,
}

impl Batch {
    /// A batch of `len` frames (unknown for a recording read as it streams).
    pub fn new(subcommand: &'static str, len: Option<u64>) -> Batch {
        let bar = len.map(indicatif::ProgressBar::new).unwrap_or_else(indicatif::ProgressBar::no_length);
        Batch { subcommand, bar, failed: 0, total: 0, recording: None, table: None, report: None }
    }

    /// Also writes every result into the MCAP `path` (`--out-mcap`), when given.
    pub fn recording_to(mut self, path: Option<&std::path::Path>) -> freightsense::Result<Batch> {
        if let Some(p) = path {
            self.recording = Some(freightsense::io::mcap_write::McapWriter::create(p)?);
        }
        Ok(self)
    }

    /// Whether results go into a recording too (`--out-mcap`), so annotations are worth making.
    pub fn records(&self) -> bool {
        self.recording.is_some()
    }

    /// Writes one line to stdout and, with `--out-mcap`, the same object
    /// into the recording, with the frame's annotations when it has any.
    fn write(&mut self, obj: &Value, timestamp_ns: Option<u64>, drawn: Option<&Measured>) -> freightsense::Result<()> {
        use freightsense::io::foxglove::{GRID, IMAGE_ANNOTATIONS, SCENE_UPDATE};
        if let (Some(r), Some(t)) = (&mut self.report, timestamp_ns) {
            r.first_ns.get_or_insert(t);
            r.last_ns = Some(t);
        }
        if let Some(table) = &mut self.table {
            table.push(obj)?;
        }
        if let Some(w) = &mut self.recording {
            let sub = self.subcommand;
            let t = timestamp_ns.unwrap_or(self.total as u64);
            w.json(&format!("/freightsense/{sub}"), t, &freightsense::io::json::schema(sub), obj)?;
            if let Some(m) = drawn {
                let stamp = m.stamp_ns.filter(|&s| s > 0).unwrap_or(t);
                if !m.image.is_empty() {
                    w.json(&format!("/freightsense/{sub}/annotations"), t, IMAGE_ANNOTATIONS, &m.image.to_json(stamp))?;
                }
                if let Some(scene) = &m.scene {
                    w.json(&format!("/freightsense/{sub}/scene"), t, SCENE_UPDATE, &scene.to_json(stamp, sub))?;
                }
                if let Some(grid) = &m.grid {
                    w.json(&format!("/freightsense/{sub}/grid"), t, GRID, grid)?;
                }
            }
        }
        emit_or_fail(obj)
    }

    /// Writes one frame's result, or its error record (`input` names the file it came from).
    pub fn emit(
        &mut self,
        frame: &str,
        timestamp_ns: Option<u64>,
        input: (&str, &std::path::Path),
        result: freightsense::Result<impl Into<Measured>>,
    ) -> freightsense::Result<()> {
        self.bar.inc(1);
        self.total += 1;
        match result.map(Into::into) {
            Ok(mut m) => {
                // Every subcommand's result is an object; anything else is wrapped, not indexed into.
                let mut obj = match std::mem::take(&mut m.json) {
                    v @ Value::Object(_) => v,
                    other => serde_json::json!({"result": other}),
                };
                // Every line of a batch says which frame it is.
                obj["frame"] = Value::from(frame);
                obj["timestamp_ns"] = Value::from(timestamp_ns);
                self.write(&obj, timestamp_ns, Some(&m))
            }
            Err(e) => {
                let obj = self.error_record(frame, timestamp_ns, input, &e, Value::Null);
                self.write(&obj, timestamp_ns, None)
            }
        }
    }

    /// Measures every frame of a folder on the thread pool and writes each
    /// result (or its error record, `input` naming the file's role) in the
    /// frames' order.
    pub fn frames<R: Into<Measured> + Send>(
        &mut self,
        frames: Vec<freightsense::io::frames::FrameFile>,
        input: &str,
        measure: impl Fn(&freightsense::io::frames::FrameFile) -> freightsense::Result<R> + Sync,
    ) -> freightsense::Result<()> {
        ordered_parallel(
            frames.into_iter().map(Ok),
            |f| {
                let r = measure(&f);
                (f, r)
            },
            |(f, r)| self.emit(&f.name, f.timestamp_ns, (input, &f.path), r),
        )
    }

    /// Writes a failed frame's error record with the fields of `extra` (an
    /// object) added, as a sequence subcommand reports what it did instead.
    pub fn emit_failure(
        &mut self,
        frame: &str,
        timestamp_ns: Option<u64>,
        input: (&str, &std::path::Path),
        err: &Error,
        extra: Value,
    ) -> freightsense::Result<()> {
        self.bar.inc(1);
        self.total += 1;
        let obj = self.error_record(frame, timestamp_ns, input, err, extra);
        self.write(&obj, timestamp_ns, None)
    }

    /// A warning on stderr that is not a frame's error (the progress bar kept intact).
    pub fn warn(&self, message: &str) {
        self.bar.suspend(|| eprintln!("freightsense {}: warning: {message}", self.subcommand));
    }

    fn error_record(
        &mut self,
        frame: &str,
        timestamp_ns: Option<u64>,
        input: (&str, &std::path::Path),
        e: &Error,
        extra: Value,
    ) -> Value {
        self.failed += 1;
        self.bar.suspend(|| eprintln!("freightsense {}: frame {frame}: {e}", self.subcommand));
        let record = ErrorRecord {
            schema: freightsense::io::json::schema(self.subcommand),
            frame,
            timestamp_ns,
            error: ErrorBody { kind: e.kind(), message: e.to_string() },
            source: std::collections::BTreeMap::from([input]),
            extra: extra.as_object(),
        };
        freightsense::io::json::value_of(&record)
    }

    /// Sets what this shard hands on to the next (its report's `carry`).
    pub fn carry(&mut self, carry: Value) {
        if let Some(r) = &mut self.report {
            r.carry = carry;
        }
    }

    /// Clears the bar, closes the `--out-mcap` recording and writes the
    /// shard report; exit 1 (with a count on stderr) if any frame failed.
    pub fn finish(self) -> freightsense::Result<ExitCode> {
        self.bar.finish_and_clear();
        if let Some(w) = self.recording {
            w.finish()?;
        }
        if let Some(t) = self.table {
            t.finish()?;
        }
        if let Some(r) = self.report {
            use freightsense::io::shard::{SHARD_SCHEMA, ShardReport, write_report};
            let report = ShardReport {
                schema: SHARD_SCHEMA.to_string(),
                subcommand: self.subcommand.to_string(),
                input: r.input,
                selection: r.selection,
                range: r.range,
                lines: self.total,
                errors: self.failed,
                seconds: r.started.elapsed().as_secs_f64(),
                first_timestamp_ns: r.first_ns,
                last_timestamp_ns: r.last_ns,
                carry: r.carry,
            };
            write_report(&r.path, &report)?;
        }
        if self.failed > 0 {
            eprintln!("freightsense {}: {} of {} frames failed", self.subcommand, self.failed, self.total);
            return Ok(ExitCode::from(1));
        }
        Ok(ExitCode::SUCCESS)
    }
}

/// Writes JSON output; a closed pipe (the reader is gone) is not an error,
/// any other write failure is.
pub fn emit_or_fail(value: &Value) -> freightsense::Result<()> {
    match emit(value) {
        // The reader went away (`| head`): nothing is lost that anyone reads.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other.map_err(|e| Error::io(std::path::Path::new("<stdout>"), e)),
    }
}

/// [`emit_or_fail`] for a typed output: through a JSON value, so its keys are
/// written in the same (sorted) order as every other line.
pub fn emit_output<T: Serialize>(output: &T) -> freightsense::Result<()> {
    emit_or_fail(&freightsense::io::json::value_of(output))
}

/// Every colour frame of a folder (already selected by the window) through
/// `process` (the decoded image, its path, the overlay's path under `viz`),
/// one JSON line each in time order, frames in parallel; a frame that fails
/// to read or process is an error record.
pub fn colour_frames(
    subcommand: &'static str,
    batch_args: &BatchArgs,
    dir: &std::path::Path,
    selected: (Vec<freightsense::io::frames::FrameFile>, Option<freightsense::io::shard::ShardRange>),
    viz: Option<&std::path::Path>,
    process: impl Fn(&image::RgbImage, &std::path::Path, Option<&std::path::Path>) -> freightsense::Result<Measured> + Sync,
) -> freightsense::Result<ExitCode> {
    let (frames, range) = selected;
    viz_folder(viz)?;
    let mut batch = batch_args.batch(subcommand, Some(frames.len() as u64), dir, range)?;
    ordered_parallel(
        frames.into_iter().map(Ok),
        |f| {
            let out = viz.map(|v| v.join(format!("{}.png", f.name)));
            // A folder's lines are results only; annotations go with a recording's images.
            let r = freightsense::io::image::load_rgb(&f.path)
                .and_then(|rgb| process(&rgb, &f.path, out.as_deref()))
                .map(|m| m.json);
            (f, r)
        },
        |(f, r)| batch.emit(&f.name, f.timestamp_ns, ("rgb", &f.path), r),
    )?;
    batch.finish()
}

/// Every colour frame of a recording on `rgb_topic` (default: the RealSense
/// wrapper's colour topic) through `process`, one JSON line each in log-time
/// order, with `frame` its log time in ns; `--out-mcap` gets the image's own
/// stamp for the annotations.
pub fn colour_recording(
    subcommand: &'static str,
    batch_args: &BatchArgs,
    rec: &freightsense::io::mcap::Recording,
    mcap: &std::path::Path,
    rgb_topic: Option<&str>,
    viz: Option<&std::path::Path>,
    process: impl Fn(&image::RgbImage, &std::path::Path, Option<&std::path::Path>) -> freightsense::Result<Measured> + Sync,
) -> freightsense::Result<ExitCode> {
    use freightsense::io::{mcap::DEFAULT_COLOUR_TOPIC, messages::decode_colour};
    viz_folder(viz)?;
    let mut out = batch_args.batch(subcommand, None, mcap, rec.shard_range(&batch_args.window()?))?;
    let (channel, kind) = rec.image_channel(rgb_topic, DEFAULT_COLOUR_TOPIC)?;
    let draw = out.records();
    let measure = |m: &freightsense::io::mcap::Message| {
        let t = m.log_time_ns;
        let label = std::path::PathBuf::from(format!("{}@{t}", mcap.display()));
        let rgb = decode_colour(kind, m.payload(&label)?).map_err(|m| Error::format(&label, m))?;
        let png = viz.map(|v| v.join(format!("{t}.png")));
        let mut out = process(&rgb, &label, png.as_deref())?;
        if draw {
            out.stamp_ns = Some(freightsense::io::messages::image_header(kind, m.payload(&label)?).stamp_ns);
        }
        Ok(out)
    };
    ordered_parallel(
        rec.messages(channel, &batch_args.window()?)?,
        |m| (m.log_time_ns, measure(&m)),
        |(t, r)| out.emit(&t.to_string(), Some(t), ("mcap", mcap), r),
    )?;
    out.finish()
}
