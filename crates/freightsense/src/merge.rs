//! `merge`: the outputs of a sharded batch (`--shard K/N`) joined into the
//! unsharded run's. The shards' reports are checked to cover the window
//! once (every shard of the count present once, ranges end to end, every
//! line inside its shard's range, as many lines as the report says), then
//! the lines are written in shard order. Stateless subcommands' lines pass
//! through byte for byte. Two subcommands carry state over a border:
//! `height-layers` (the loading run's counts only grow, so each shard's
//! totals are joined with the counts of the shards before it, exactly) and
//! `vo-odometry` (each shard starts its odometry one second early on frames
//! it does not write, and its poses are carried into the run's frame through
//! the last of those, the anchor, as the shard before measured it).

use crate::error::{Error, Result};
use crate::height_layers::{LayerCounts, Load, RunTotals};
use crate::io::shard::{RangeBy, SHARD_SCHEMA, ShardReport};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// Where a shard's report lies beside its output: `OUT` → `OUT.shard.json`.
pub const REPORT_SUFFIX: &str = ".shard.json";

/// How early a sharded `vo-odometry` starts before its range, ns: enough
/// frames for the constant-velocity prior and a keyframe (30 at 30 fps).
pub const ODOMETRY_WARMUP_NS: u64 = 1_000_000_000;

/// What a `height-layers` shard hands on: the counts at its end and the
/// layout its totals are measured against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadCarry {
    /// Baskets on each layer at the shard's end.
    pub baskets: Vec<u32>,
    /// Full baskets on each layer at the shard's end.
    pub full: Vec<u32>,
    /// The transporter's layout.
    pub load: Load,
}

/// What a `vo-odometry` shard hands on: how many frames it ran before its
/// range (not written), and the last of them, through which its poses join
/// the shard before it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdometryCarry {
    /// Frames odometry ran on before the range (its lines' `index` counts them).
    pub warmup_frames: usize,
    /// The last of them, `None` when there was none (the first shard).
    pub anchor: Option<Anchor>,
    /// Whether a reset fell in the warm-up, so the poses are in the world frame already.
    pub reset_in_warmup: bool,
}

/// The frame two neighbouring shards both measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Anchor {
    /// Its time, ns.
    pub timestamp_ns: u64,
    /// Its pose in this shard's odometry frame (the line's `pose` object).
    pub pose: Value,
}

/// One shard's output file and its report.
#[derive(Debug, Clone)]
pub struct Part {
    /// The JSON Lines output.
    pub output: PathBuf,
    /// Its report (`OUTPUT.shard.json`).
    pub report: ShardReport,
}

impl Part {
    /// Reads the report beside `output`.
    pub fn open(output: &Path) -> Result<Part> {
        let path = PathBuf::from(format!("{}{REPORT_SUFFIX}", output.display()));
        if !output.is_file() {
            return Err(Error::format(output, "no such output file"));
        }
        let text = std::fs::read_to_string(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => Error::format(
                output,
                format!("no shard report beside it ({} is written by --shard-report)", path.display()),
            ),
            _ => Error::io(&path, e),
        })?;
        let report: ShardReport =
            serde_json::from_str(&text).map_err(|e| Error::format(&path, format!("not a shard report: {e}")))?;
        if report.schema != SHARD_SCHEMA {
            return Err(Error::format(&path, format!("schema `{}`, expected `{SHARD_SCHEMA}`", report.schema)));
        }
        Ok(Part { output: output.to_path_buf(), report })
    }

    fn name(&self) -> String {
        self.report.range.map_or("?".into(), |r| format!("{}/{}", r.shard.index, r.shard.count))
    }
}

/// What one shard contributed, for the summary on stderr.
#[derive(Debug, Clone, PartialEq)]
pub struct PartSummary {
    /// The output file.
    pub output: PathBuf,
    /// `K/N`.
    pub shard: String,
    /// Lines (frames and error records).
    pub lines: usize,
    /// Error records among them.
    pub errors: usize,
    /// The shard's wall time, seconds.
    pub seconds: f64,
}

/// The parts grouped by input (in the order the inputs first appear), each
/// group in shard order, its coverage of the window checked.
pub fn plan(parts: Vec<Part>) -> Result<Vec<Vec<Part>>> {
    let mut groups: Vec<Vec<Part>> = Vec::new();
    for p in parts {
        match groups.iter_mut().find(|g| g[0].report.input == p.report.input) {
            Some(g) => g.push(p),
            None => groups.push(vec![p]),
        }
    }
    for g in &mut groups {
        check_group(g)?;
    }
    Ok(groups)
}

/// One input's shards: the same subcommand and count, each index once, the
/// ranges end to end over the same window.
fn check_group(g: &mut [Part]) -> Result<()> {
    let first = &g[0];
    let input = first.report.input.display().to_string();
    // As the unsharded run refuses a window with no frame, so does the merge of its shards.
    if g.iter().all(|p| p.report.lines == 0) {
        return Err(Error::Invalid(format!("{input}: no shard wrote a frame (the window holds none)")));
    }
    let Some(count) = g.iter().find_map(|p| p.report.range.map(|r| r.shard.count)) else {
        return Err(Error::Invalid(format!("{input}: shards wrote frames but none has a range")));
    };
    // A shard whose window held no frame has no range; the others say how many there are.
    for p in g.iter() {
        if p.report.subcommand != first.report.subcommand {
            return Err(Error::format(
                &p.output,
                format!(
                    "is `{}` output, {} is `{}`",
                    p.report.subcommand,
                    first.output.display(),
                    first.report.subcommand
                ),
            ));
        }
        let Some(r) = p.report.range else {
            return Err(Error::format(&p.output, "its shard report has no range beside shards that have one"));
        };
        if p.report.selection != first.report.selection {
            return Err(Error::format(
                &p.output,
                format!("picked its frames with other --start, --end or --every than {}", first.output.display()),
            ));
        }
        if r.shard.count != count {
            return Err(Error::format(
                &p.output,
                format!("is shard {}/{} of {input}, others are of {count}", r.shard.index, r.shard.count),
            ));
        }
    }
    g.sort_by_key(|p| p.report.range.map(|r| r.shard.index));
    for k in 1..=count {
        let have: Vec<&Part> = g.iter().filter(|p| p.report.range.is_some_and(|r| r.shard.index == k)).collect();
        match have.len() {
            1 => {}
            0 => return Err(Error::Invalid(format!("{input}: shard {k}/{count} is missing"))),
            _ => {
                return Err(Error::Invalid(format!(
                    "{input}: shard {k}/{count} given twice ({} and {})",
                    have[0].output.display(),
                    have[1].output.display()
                )));
            }
        }
    }
    let ranges: Vec<_> = g.iter().filter_map(|p| p.report.range).collect();
    for (k, (a, b)) in ranges.iter().zip(ranges.iter().skip(1)).enumerate() {
        let (before, here) = (&g[k].output, &g[k + 1].output);
        if a.window != b.window || a.by != b.by {
            return Err(Error::format(
                here,
                format!("covers another window than {} (another recording of the same name?)", before.display()),
            ));
        }
        if a.to != b.from {
            return Err(Error::format(here, format!("starts at {}, the shard before ends at {}", b.from, a.to)));
        }
    }
    Ok(())
}

/// The state carried from shard to shard of one input.
enum Carried {
    None,
    Load(LayerCounts),
    Odometry(Odometry),
}

/// Odometry across borders: lines written so far, and the run-frame poses
/// of the frames later shards anchor on (by time; `None` until written).
struct Odometry {
    written: usize,
    anchors: std::collections::HashMap<u64, Option<InRun>>,
}

/// An anchor frame as the run has it: its pose and accumulated σ.
#[derive(Debug, Clone, Copy)]
struct InRun {
    pose: Isometry3<f64>,
    position_m: Option<f64>,
    yaw_deg: Option<f64>,
}

/// Writes one input's shards (from [`plan`]) as the unsharded run: `write`
/// gets each line's text and its parsed value. Returns what each shard contributed.
pub fn join(group: &[Part], mut write: impl FnMut(&str, &Value) -> Result<()>) -> Result<Vec<PartSummary>> {
    let subcommand = group[0].report.subcommand.as_str();
    let mut carried = match subcommand {
        "height-layers" => Carried::Load(LayerCounts::default()),
        "vo-odometry" => {
            let mut anchors = std::collections::HashMap::new();
            for p in group {
                if let Some(a) = odometry_carry(p)?.anchor {
                    anchors.insert(a.timestamp_ns, None);
                }
            }
            Carried::Odometry(Odometry { written: 0, anchors })
        }
        _ => Carried::None,
    };
    let mut summaries = Vec::new();
    for (k, part) in group.iter().enumerate() {
        let mut shard = ShardState::new(part, k == 0, &carried)?;
        let file = std::fs::File::open(&part.output).map_err(|e| Error::io(&part.output, e))?;
        let mut lines = 0usize;
        for (n, line) in std::io::BufReader::new(file).lines().enumerate() {
            let line = line.map_err(|e| Error::io(&part.output, e))?;
            if line.trim().is_empty() {
                continue;
            }
            lines += 1;
            let at = |m: String| Error::format(&part.output, format!("line {}: {m}", n + 1));
            let mut v: Value = serde_json::from_str(&line).map_err(|e| at(format!("not JSON: {e}")))?;
            if let Some(r) = part.report.range
                && r.by == RangeBy::TimestampNs
            {
                match v.get("timestamp_ns").and_then(Value::as_u64) {
                    Some(t) if r.contains(t) => {}
                    Some(t) => {
                        return Err(at(format!("frame at {t} ns is outside its shard's range [{}, {})", r.from, r.to)));
                    }
                    None => return Err(at("no timestamp_ns".into())),
                }
            }
            match shard.apply(&mut v, &mut carried).map_err(at)? {
                false => write(&line, &v)?,
                true => write(&serde_json::to_string(&v).map_err(|e| at(e.to_string()))?, &v)?,
            }
        }
        if lines != part.report.lines {
            return Err(Error::format(
                &part.output,
                format!(
                    "has {lines} lines, its shard report says {} (a shard cut short or written twice?)",
                    part.report.lines
                ),
            ));
        }
        shard.finish(&mut carried)?;
        summaries.push(PartSummary {
            output: part.output.clone(),
            shard: part.name(),
            lines,
            errors: part.report.errors,
            seconds: part.report.seconds,
        });
    }
    Ok(summaries)
}

fn odometry_carry(p: &Part) -> Result<OdometryCarry> {
    if p.report.carry.is_null() && p.report.range.is_none() {
        return Ok(OdometryCarry { warmup_frames: 0, anchor: None, reset_in_warmup: false });
    }
    serde_json::from_value(p.report.carry.clone())
        .map_err(|e| Error::format(&p.output, format!("its shard report's carry is not vo-odometry's: {e}")))
}

/// One shard being joined: how its lines are carried into the run's.
enum ShardState {
    Pass,
    Load { before: LayerCounts, end: Option<LoadCarry> },
    Odometry { offset: isize, into_run: Option<Isometry3<f64>>, sigma: (Option<f64>, Option<f64>), reset: bool },
}

impl ShardState {
    fn new(part: &Part, first: bool, carried: &Carried) -> Result<ShardState> {
        Ok(match carried {
            Carried::None => ShardState::Pass,
            Carried::Load(before) => {
                let end = match &part.report.carry {
                    Value::Null => None,
                    c => Some(serde_json::from_value::<LoadCarry>(c.clone()).map_err(|e| {
                        Error::format(&part.output, format!("its shard report's carry is not height-layers': {e}"))
                    })?),
                };
                ShardState::Load { before: before.clone(), end }
            }
            Carried::Odometry(o) => {
                let c = odometry_carry(part)?;
                let offset = o.written as isize - c.warmup_frames as isize;
                let (into_run, sigma) = match (&c.anchor, first || c.reset_in_warmup) {
                    (_, true) => (None, (None, None)),
                    // Nothing before it to join to (every earlier shard empty): its origin is the run's.
                    (None, false) if o.written == 0 => (None, (None, None)),
                    (None, false) if part.report.lines > 0 => {
                        return Err(Error::format(
                            &part.output,
                            format!(
                                "has no frame in the {} s before its range to join its poses to the shard before \
                                 (frames further apart at its border: use fewer shards)",
                                ODOMETRY_WARMUP_NS as f64 * 1e-9
                            ),
                        ));
                    }
                    (None, false) => (None, (None, None)),
                    (Some(a), false) => {
                        let Some(Some(run)) = o.anchors.get(&a.timestamp_ns) else {
                            return Err(Error::format(
                                &part.output,
                                format!("its anchor frame at {} ns is in no earlier shard's output", a.timestamp_ns),
                            ));
                        };
                        let local = pose_of(&a.pose)
                            .ok_or_else(|| Error::format(&part.output, "its anchor has no readable pose"))?;
                        (Some(run.pose * local.inverse()), (run.position_m, run.yaw_deg))
                    }
                };
                ShardState::Odometry { offset, into_run, sigma, reset: false }
            }
        })
    }

    /// Carries one line into the run; `true` when it changed.
    fn apply(&mut self, v: &mut Value, carried: &mut Carried) -> std::result::Result<bool, String> {
        match self {
            ShardState::Pass => Ok(false),
            ShardState::Load { before, .. } => {
                // Nothing before this shard: its totals are the run's already.
                if v.get("error").is_some() || before.baskets.is_empty() {
                    return Ok(false);
                }
                let counts = |key: &str| -> std::result::Result<Vec<u32>, String> {
                    serde_json::from_value(v.get(key).cloned().unwrap_or(Value::Null))
                        .map_err(|_| format!("no `{key}` list of counts"))
                };
                let mut run = before.clone();
                run.keep_max(&LayerCounts {
                    baskets: counts("baskets_per_layer")?,
                    full: counts("full_baskets_per_layer")?,
                });
                let seen = v.get("detections").and_then(Value::as_array).map_or(0, |d| {
                    d.iter().filter(|o| o.get("counted").and_then(Value::as_str).is_some_and(|c| c != "no")).count()
                });
                let load = self.load().ok_or("its shard report carries no load layout")?;
                let totals = crate::io::json::value_of(&RunTotals::of(&run, seen as u32, &load));
                if let (Value::Object(line), Value::Object(t)) = (v, totals) {
                    line.extend(t);
                }
                Ok(true)
            }
            ShardState::Odometry { offset, into_run, sigma, reset } => {
                let Carried::Odometry(o) = carried else { return Ok(false) };
                let shift = |x: &mut Value| {
                    if let Some(i) = x.as_u64() {
                        *x = Value::from((i as isize + *offset).max(0) as u64);
                    }
                };
                if let Some(i) = v.get_mut("index") {
                    shift(i);
                }
                if let Some(gap) = v.get_mut("gap").filter(|g| g.is_object()) {
                    for key in ["first_index", "last_index"] {
                        if let Some(i) = gap.get_mut(key) {
                            shift(i);
                        }
                    }
                }
                // A reset puts the poses in the world frame; from it on, nothing is carried.
                *reset |= v.get("reset").and_then(Value::as_bool).unwrap_or(false);
                if let (Some(t), false) = (*into_run, *reset)
                    && let Some(pose) = v.get_mut("pose")
                {
                    let local = pose_of(pose).ok_or("no readable pose")?;
                    write_pose(pose, &(t * local));
                    if let Some(s) = v.get_mut("sigma").filter(|s| s.is_object()) {
                        for (key, before) in [("position_m", sigma.0), ("yaw_deg", sigma.1)] {
                            if let Some(x) = s.get_mut(key) {
                                *x = match (x.as_f64(), before) {
                                    (Some(a), Some(b)) => Value::from(a.hypot(b)),
                                    _ => Value::Null,
                                };
                            }
                        }
                    }
                }
                o.written += 1;
                let changed = *offset != 0 || (into_run.is_some() && !*reset);
                if let Some(t) = v.get("timestamp_ns").and_then(Value::as_u64)
                    && let Some(slot) = o.anchors.get_mut(&t)
                    && let Some(pose) = v.get("pose").and_then(pose_of)
                {
                    let s = |k: &str| v.get("sigma").and_then(|s| s.get(k)).and_then(Value::as_f64);
                    *slot = Some(InRun { pose, position_m: s("position_m"), yaw_deg: s("yaw_deg") });
                }
                Ok(changed)
            }
        }
    }

    fn load(&self) -> Option<Load> {
        match self {
            ShardState::Load { end: Some(c), .. } => Some(c.load),
            _ => None,
        }
    }

    /// Hands this shard's state on.
    fn finish(self, carried: &mut Carried) -> Result<()> {
        if let (ShardState::Load { end: Some(c), .. }, Carried::Load(run)) = (&self, carried) {
            run.keep_max(&LayerCounts { baskets: c.baskets.clone(), full: c.full.clone() });
        }
        Ok(())
    }
}

/// A `pose` object as an isometry: `position_m` and `rotation_quat_xyzw`
/// (forward), else `x_m`, `y_m`, `yaw_deg` (downward).
pub fn pose_of(pose: &Value) -> Option<Isometry3<f64>> {
    let f = |k: &str| pose.get(k).and_then(Value::as_f64);
    let list = |k: &str| -> Option<Vec<f64>> { pose.get(k)?.as_array()?.iter().map(Value::as_f64).collect() };
    match (list("position_m"), list("rotation_quat_xyzw")) {
        (Some(p), Some(q)) if p.len() == 3 && q.len() == 4 => Some(Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
        )),
        _ => Some(crate::vo_odometry::trajectory::planar(f("x_m")?, f("y_m")?, f("yaw_deg")?.to_radians())),
    }
}

/// Writes `iso` into a `pose` object in the form it has (see [`pose_of`]).
fn write_pose(pose: &mut Value, iso: &Isometry3<f64>) {
    let t = iso.translation.vector;
    let yaw = crate::vo_odometry::trajectory::yaw(iso).to_degrees();
    let spatial = pose.get("rotation_quat_xyzw").is_some();
    pose["x_m"] = Value::from(t.x);
    pose["y_m"] = Value::from(t.y);
    if spatial {
        let q = iso.rotation;
        pose["z_m"] = Value::from(t.z);
        pose["yaw_deg"] = Value::from(yaw);
        pose["position_m"] = serde_json::json!([t.x, t.y, t.z]);
        pose["rotation_quat_xyzw"] = serde_json::json!([q.i, q.j, q.k, q.w]);
    } else {
        pose["yaw_deg"] = Value::from(crate::geometry::wrap_heading_deg(yaw));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::shard::{Shard, ShardRange};
    use serde_json::json;

    /// Writes one shard's output lines and its report into `dir`.
    fn part(dir: &Path, k: u32, n: u32, subcommand: &str, lines: &[Value], carry: Value) -> Part {
        let output = dir.join(format!("{k}.jsonl"));
        let text: String = lines.iter().map(|l| serde_json::to_string(l).unwrap() + "\n").collect();
        std::fs::write(&output, text).unwrap();
        let range: ShardRange = Shard { index: k, count: n }.range(0, 99, RangeBy::TimestampNs);
        let report = ShardReport {
            schema: SHARD_SCHEMA.into(),
            subcommand: subcommand.into(),
            input: "run".into(),
            selection: crate::io::shard::Selection { start_s: None, end_s: None, every: 1 },
            range: Some(range),
            lines: lines.len(),
            errors: 0,
            seconds: 0.5,
            first_timestamp_ns: None,
            last_timestamp_ns: None,
            carry,
        };
        std::fs::write(format!("{}{REPORT_SUFFIX}", output.display()), crate::io::json::pretty(&report)).unwrap();
        Part::open(&output).unwrap()
    }

    fn joined(parts: Vec<Part>) -> Vec<Value> {
        let mut out = Vec::new();
        for g in plan(parts).unwrap() {
            join(&g, |_, v| {
                out.push(v.clone());
                Ok(())
            })
            .unwrap();
        }
        out
    }

    #[test]
    fn a_loading_run_keeps_the_counts_of_the_shards_before() {
        let dir = tempfile::tempdir().unwrap();
        let load = Load { per_layer: 3, capacity_layers: 2, basket_volume_m3: 0.5 };
        let carry = |b: Vec<u32>, f: Vec<u32>| serde_json::to_value(LoadCarry { baskets: b, full: f, load }).unwrap();
        let frame = |t: u64, b: Vec<u32>, f: Vec<u32>, seen: usize| {
            let dets: Vec<Value> = (0..seen).map(|_| json!({"counted": "full"})).collect();
            json!({"timestamp_ns": t, "baskets_per_layer": b, "full_baskets_per_layer": f, "detections": dets})
        };
        // Shard 1 counted three baskets (all full); shard 2's camera sees only one, then a second layer.
        let a = part(dir.path(), 1, 2, "height-layers", &[frame(10, vec![3], vec![3], 3)], carry(vec![3], vec![3]));
        let b = part(
            dir.path(),
            2,
            2,
            "height-layers",
            &[frame(60, vec![1], vec![1], 1), frame(70, vec![1, 1], vec![1, 0], 1)],
            carry(vec![1, 1], vec![1, 0]),
        );
        let out = joined(vec![b, a]);
        assert_eq!(out.len(), 3);
        assert_eq!(out[1]["baskets_per_layer"], json!([3]));
        assert_eq!(out[1]["hidden_baskets"], 2);
        assert_eq!(out[1]["layers_full"], 1);
        assert_eq!(out[1]["load_volume_m3"], 1.5);
        assert_eq!(out[2]["baskets_per_layer"], json!([3, 1]));
        assert_eq!(out[2]["full_baskets_per_layer"], json!([3, 0]));
        assert_eq!(out[2]["hidden_baskets"], 3);
        assert_eq!(out[2]["at_capacity"], false);
    }

    #[test]
    fn odometry_poses_are_carried_through_the_anchor() {
        let dir = tempfile::tempdir().unwrap();
        let line = |i: usize, t: u64, x: f64, y: f64, yaw: f64| {
            json!({"index": i, "timestamp_ns": t, "reset": false,
                   "pose": {"x_m": x, "y_m": y, "yaw_deg": yaw},
                   "sigma": {"position_m": 0.003, "yaw_deg": 0.04}})
        };
        let first = OdometryCarry { warmup_frames: 0, anchor: None, reset_in_warmup: false };
        let a = part(
            dir.path(),
            1,
            2,
            "vo-odometry",
            &[line(0, 10, 0.0, 0.0, 0.0), line(1, 40, 1.0, 0.0, 90.0)],
            serde_json::to_value(first).unwrap(),
        );
        // Shard 2 began at frame 40 (its anchor, its own origin) and drove 1 m ahead, turning 90° more.
        let anchor = Anchor { timestamp_ns: 40, pose: json!({"x_m": 0.0, "y_m": 0.0, "yaw_deg": 0.0}) };
        let second = OdometryCarry { warmup_frames: 1, anchor: Some(anchor), reset_in_warmup: false };
        let b = part(
            dir.path(),
            2,
            2,
            "vo-odometry",
            &[line(1, 70, 1.0, 0.0, 90.0)],
            serde_json::to_value(second).unwrap(),
        );
        let out = joined(vec![a, b]);
        let p = &out[2]["pose"];
        assert_eq!(out[2]["index"], 2);
        assert!((p["x_m"].as_f64().unwrap() - 1.0).abs() < 1e-12, "{p}");
        assert!((p["y_m"].as_f64().unwrap() - 1.0).abs() < 1e-12, "{p}");
        assert!((p["yaw_deg"].as_f64().unwrap().abs() - 180.0).abs() < 1e-9, "{p}");
        let s = out[2]["sigma"]["position_m"].as_f64().unwrap();
        assert!((s - 0.003f64.hypot(0.003)).abs() < 1e-12);
    }

    #[test]
    fn a_spatial_pose_is_read_and_written_in_its_own_form() {
        let mut pose = json!({"x_m": 0.0, "y_m": 0.0, "z_m": 0.0, "yaw_deg": 0.0,
                              "position_m": [1.0, 2.0, 3.0], "rotation_quat_xyzw": [0.0, 0.0, 0.0, 1.0]});
        let iso = pose_of(&pose).unwrap();
        assert_eq!(iso.translation.vector, nalgebra::Vector3::new(1.0, 2.0, 3.0));
        let turned = crate::vo_odometry::trajectory::planar(0.0, 0.0, 30f64.to_radians()) * iso;
        write_pose(&mut pose, &turned);
        assert!((pose["yaw_deg"].as_f64().unwrap() - 30.0).abs() < 1e-9);
        assert_eq!(pose["position_m"][2], 3.0);
        assert!((pose_of(&pose).unwrap().translation.vector - turned.translation.vector).norm() < 1e-12);
    }
}
