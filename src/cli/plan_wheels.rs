//! `plan-wheels`: which modules of an omni-wheel platform to run and how
//! fast each wheel turns to rotate and move a measured box into place.

use super::{ErrorBody, emit_output};
use freightsense::io::json::{read_values, schema, shown};
use freightsense::plan_wheels::{
    BoxFootprint, Goal, Motion, Phase, PhaseKind, Plan, PlanError, PlanParams, Platform, StopRule, WheelCommand, plan,
};
use freightsense::{Error, ErrorKind, Result};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Wheel commands that rotate and move a box on an omni-wheel conveyor.
///
/// Reads a measured pose (a `fuse` or `cloud-obb` result in the platform
/// frame) and a goal; switches on the modules under the box (d < r1 + r2)
/// and gives each wheel under the footprint its speed from rigid-body motion,
/// d · (v + ω ẑ × (p − c)), all scaled down together when one would pass its
/// max rpm. Rotation first (about the box centre), then translation. A box on
/// the edge wheels is only drawn inward (`pose_used: false`). With --poses,
/// one command per measured pose and the paper's stop rule with hysteresis.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Platform description (JSON, schema freightsense.platform.v1; testdata/platform/paper.json is the paper's).
    #[arg(long, value_name = "F")]
    platform: PathBuf,
    /// One measured pose: a fuse or cloud-obb JSON (platform frame); `-` reads stdin.
    #[arg(long, value_name = "F", required_unless_present = "poses", conflicts_with = "poses")]
    pose: Option<PathBuf>,
    /// A recorded sequence of measured poses, JSON Lines; one command per pose (closed loop).
    #[arg(long, value_name = "F")]
    poses: Option<PathBuf>,
    /// Target yaw of the box's long side, degrees (platform frame).
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    target_yaw_deg: Option<f64>,
    /// Target centre of the box, `x,y` in metres (platform frame).
    #[arg(long, value_name = "X,Y", value_parser = super::parse_xy, allow_hyphen_values = true)]
    target_xy_m: Option<[f64; 2]>,
    /// Conveying speed, m/s (scaled down when a wheel would exceed its max rpm).
    #[arg(long, default_value_t = PlanParams::default().speed_mps, value_name = "MPS")]
    speed_mps: f64,
    /// Rotation rate, degrees per second (scaled down alike).
    #[arg(long, default_value_t = PlanParams::default().omega_deg_s, value_name = "DEG_PER_S")]
    omega_deg_s: f64,
    /// Rotation stops once the yaw deviation is below this, degrees (the paper's 1°).
    #[arg(long, default_value_t = PlanParams::default().stop_deg, value_name = "DEG")]
    stop_deg: f64,
    /// Once stopped (--poses), rotation restarts only when the deviation grows past this, degrees.
    #[arg(long, default_value_t = 2.0, value_name = "DEG")]
    restart_deg: f64,
    /// A position error below this is not moved, metres.
    #[arg(long, default_value_t = PlanParams::default().tolerance_m, value_name = "M")]
    tolerance_m: f64,
    /// Draw the platform, the box, the active modules and each wheel's speed as an arrow (the first phase).
    #[arg(long, value_name = "F.png")]
    viz: Option<PathBuf>,
}

/// The box pose in a `fuse` or `cloud-obb` result (or a bare object with
/// `center_m`, `yaw_deg`, `size_m`).
fn pose_of(v: &Value, path: &Path) -> Result<BoxFootprint> {
    let bad = |why: String| Error::format(path, why);
    if let Some(s) = v.get("schema").and_then(Value::as_str)
        && s != schema("fuse")
        && s != schema("cloud-obb")
    {
        return Err(bad(format!("expected a fuse or cloud-obb result, got schema `{s}`")));
    }
    if v.get("error").is_some() {
        return Err(bad("the upstream stage found no box (an error object)".into()));
    }
    if let Some(f) = v.get("pose_frame").and_then(Value::as_str)
        && f != "platform"
    {
        return Err(bad(format!(
            "the pose is in the `{f}` frame, not the platform's: give the upstream stage a rig with camera_to_platform"
        )));
    }
    let nums = |key: &str, n: usize| -> Result<Vec<f64>> {
        let a = v.get(key).and_then(Value::as_array).ok_or_else(|| bad(format!("no `{key}` array")))?;
        let out: Vec<f64> = a.iter().filter_map(Value::as_f64).filter(|x| x.is_finite()).collect();
        if out.len() < n {
            return Err(bad(format!("`{key}` needs {n} finite numbers")));
        }
        Ok(out)
    };
    let c = nums("center_m", 2)?;
    let s = nums("size_m", 2)?;
    let yaw =
        v.get("yaw_deg").and_then(Value::as_f64).filter(|y| y.is_finite()).ok_or_else(|| bad("no `yaw_deg`".into()))?;
    Ok(BoxFootprint { center_m: [c[0], c[1]], yaw_deg: yaw, size_m: [s[0], s[1]] })
}

/// One wheel's command.
#[derive(Serialize)]
struct CommandOutput {
    id: u32,
    module: u32,
    speed_rpm: f64,
    duration_s: f64,
}

/// A rigid-body motion of the box.
#[derive(Serialize)]
struct MotionOutput {
    v_mps: [f64; 2],
    omega_deg_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    max_residual_mps: Option<f64>,
}

/// One phase of a plan.
#[derive(Serialize)]
struct PhaseOutput {
    kind: &'static str,
    duration_s: f64,
    scale: f64,
    motion: MotionOutput,
    wheels: Vec<CommandOutput>,
    forward_check: Option<MotionOutput>,
}

/// One module under the box.
#[derive(Serialize)]
struct ModuleOutput {
    id: u32,
    active: bool,
    d_m: f64,
}

/// The box as measured.
#[derive(Serialize)]
struct PoseOutput {
    center_m: [f64; 2],
    yaw_deg: f64,
    size_m: [f64; 2],
}

/// Where the box should go.
#[derive(Serialize)]
struct GoalOutput {
    yaw_deg: Option<f64>,
    xy_m: Option<[f64; 2]>,
}

/// The `freightsense.plan-wheels.v1` object of one plan; with `--poses`
/// also the pose's index, the deviation the stop rule saw and its state.
#[derive(Serialize)]
struct PlanOutput {
    schema: String,
    pose: PoseOutput,
    goal: GoalOutput,
    pose_used: bool,
    yaw_error_deg: f64,
    modules: Vec<ModuleOutput>,
    wheels: Vec<CommandOutput>,
    phases: Vec<PhaseOutput>,
    rotate_s: f64,
    translate_s: f64,
    paper_rotate_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    stopped: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    frame: Option<usize>,
}

/// A pose of `--poses` that could not be planned.
#[derive(Serialize)]
struct PoseError {
    schema: String,
    error: ErrorBody,
    frame: usize,
}

fn commands(w: &[WheelCommand]) -> Vec<CommandOutput> {
    w.iter()
        .map(|c| CommandOutput { id: c.id, module: c.module, speed_rpm: c.speed_rpm, duration_s: c.duration_s })
        .collect()
}

fn motion(m: &Motion, max_residual_mps: Option<f64>) -> MotionOutput {
    MotionOutput { v_mps: m.v_mps, omega_deg_s: m.omega_rad_s.to_degrees(), max_residual_mps }
}

fn phase(p: &Phase) -> PhaseOutput {
    PhaseOutput {
        kind: match p.kind {
            PhaseKind::Rotate => "rotate",
            PhaseKind::Translate => "translate",
            PhaseKind::Inward => "inward",
        },
        duration_s: p.duration_s,
        scale: p.scale,
        motion: motion(&p.motion, None),
        wheels: commands(&p.wheels),
        forward_check: p.forward.map(|(m, r)| motion(&m, Some(r))),
    }
}

fn plan_output(pose: &BoxFootprint, goal: &Goal, p: &Plan) -> PlanOutput {
    PlanOutput {
        schema: schema("plan-wheels"),
        pose: PoseOutput { center_m: pose.center_m, yaw_deg: pose.yaw_deg, size_m: pose.size_m },
        goal: GoalOutput { yaw_deg: goal.yaw_deg, xy_m: goal.xy_m },
        pose_used: p.pose_used,
        yaw_error_deg: p.yaw_error_deg,
        modules: p.modules.iter().map(|m| ModuleOutput { id: m.id, active: m.active, d_m: m.d_m }).collect(),
        wheels: commands(p.wheels_now()),
        phases: p.phases.iter().map(phase).collect(),
        rotate_s: p.rotate_s,
        translate_s: p.translate_s,
        paper_rotate_s: p.paper_rotate_s,
        stopped: None,
        frame: None,
    }
}

fn plan_error(e: PlanError) -> Error {
    match e {
        PlanError::OutsidePlatform(m) => Error::not_found(ErrorKind::OutsidePlatform, m),
        PlanError::NoWheels(m) => Error::not_found(ErrorKind::NoWheels, m),
    }
}

pub fn run(a: Args) -> Result<ExitCode> {
    for (name, v) in [("speed-mps", a.speed_mps), ("omega-deg-s", a.omega_deg_s), ("tolerance-m", a.tolerance_m)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::Invalid(format!("--{name} must be positive, got {v}")));
        }
    }
    if !(a.stop_deg >= 0.0 && a.restart_deg >= a.stop_deg) {
        return Err(Error::Invalid(format!(
            "--restart-deg ({}) must be at least --stop-deg ({}), both non-negative",
            a.restart_deg, a.stop_deg
        )));
    }
    if a.target_yaw_deg.is_none() && a.target_xy_m.is_none() {
        return Err(Error::Invalid("give a goal: --target-yaw-deg and/or --target-xy-m".into()));
    }
    let text = std::fs::read_to_string(&a.platform).map_err(|e| Error::io(&a.platform, e))?;
    let platform = Platform::from_json(&text).map_err(|m| Error::format(&a.platform, m))?;
    let params = PlanParams {
        speed_mps: a.speed_mps,
        omega_deg_s: a.omega_deg_s,
        stop_deg: a.stop_deg,
        tolerance_m: a.tolerance_m,
    };
    let goal = Goal { yaw_deg: a.target_yaw_deg, xy_m: a.target_xy_m };
    if let Some(path) = &a.pose {
        let pose = pose_of(&freightsense::io::json::read_first(path)?, shown(path))?;
        let p = plan(&platform, &pose, &goal, &params).map_err(plan_error)?;
        if let Some(viz) = &a.viz {
            freightsense::io::image::save_rgb(viz, &freightsense::viz::platform_view(&platform, &pose, &p, 800))?;
        }
        emit_output(&plan_output(&pose, &goal, &p))?;
        return Ok(ExitCode::SUCCESS);
    }
    let path = a.poses.as_ref().ok_or_else(|| super::usage("--pose or --poses"))?;
    let mut rule = StopRule::new(a.stop_deg, a.restart_deg);
    let mut failed = 0usize;
    for (k, v) in read_values(path)?.iter().enumerate() {
        let out = pose_of(v, shown(path)).and_then(|pose| {
            let deviation = a.target_yaw_deg.map_or(0.0, |t| (t - pose.yaw_deg + 90.0).rem_euclid(180.0) - 90.0);
            let rotate = rule.rotate(deviation);
            // Stopped: only the translation goal (if any) is planned.
            let g = Goal { yaw_deg: if rotate { goal.yaw_deg } else { None }, ..goal };
            let p = plan(&platform, &pose, &g, &PlanParams { stop_deg: 0.0, ..params }).map_err(plan_error)?;
            Ok(PlanOutput {
                yaw_error_deg: deviation,
                stopped: Some(rule.stopped),
                frame: Some(k),
                ..plan_output(&pose, &goal, &p)
            })
        });
        match out {
            Ok(o) => emit_output(&o)?,
            Err(e) => {
                failed += 1;
                eprintln!("freightsense plan-wheels: pose {k}: {e}");
                emit_output(&PoseError { schema: schema("plan-wheels"), error: ErrorBody::of(&e), frame: k })?;
            }
        }
    }
    Ok(if failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
}
