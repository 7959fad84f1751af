//! `plan-wheels`: omni-wheel conveyor platforms: the platform description, which modules
//! to run under a box, and how fast each wheel turns to move and rotate it.
//!
//! Kinematics are rigid-body motion: a box moving with velocity `v` and
//! angular rate `ω` about its centre `c` drags the roller of a wheel at `p`
//! with drive direction `d` at surface speed `d · (v + ω ẑ × (p − c))`. The
//! paper's formulas are its special cases (two wheel rows; the rotation
//! circle), kept beside for comparison.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// A module of wheels with its own controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Module {
    /// Module id (the controller's CAN address).
    pub id: u32,
    /// Centre, platform frame, metres.
    pub center_m: [f64; 2],
    /// Radius of the circle the module's wheels lie in, metres (the paper's r1).
    pub radius_m: f64,
}

/// One omni-wheel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wheel {
    /// Wheel id, unique on the platform.
    pub id: u32,
    /// The module it belongs to.
    pub module: u32,
    /// Contact point, platform frame, metres.
    pub position_m: [f64; 2],
    /// Direction the wheel drives a box at positive speed (unit vector after loading).
    pub drive_dir: [f64; 2],
    /// Wheel diameter, metres.
    pub diameter_m: f64,
    /// Highest speed, revolutions per minute.
    pub max_rpm: f64,
    /// An edge wheel: pushes arriving boxes inward.
    #[serde(default)]
    pub edge: bool,
}

/// The wheels that rotate a box on the spot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationCircle {
    /// Centre (the platform origin), metres.
    pub center_m: [f64; 2],
    /// Radius, metres (the paper's R).
    pub radius_m: f64,
    /// The wheels on it, driving tangentially (counter-clockwise at positive speed).
    pub wheel_ids: Vec<u32>,
}

/// A platform description (`--platform F`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Platform {
    /// `freightsense.platform.v1`.
    pub schema: String,
    /// A name for people.
    #[serde(default)]
    pub name: String,
    /// The modules.
    pub modules: Vec<Module>,
    /// The wheels.
    pub wheels: Vec<Wheel>,
    /// The rotation circle.
    pub rotation_circle: RotationCircle,
}

/// The schema name of a platform file.
pub const PLATFORM_SCHEMA: &str = "freightsense.platform.v1";

impl Platform {
    /// Parses and validates a platform file: unique ids, non-zero drive
    /// directions (normalised here), each wheel inside its module.
    pub fn from_json(text: &str) -> Result<Platform, String> {
        let mut p: Platform = serde_json::from_str(text).map_err(|e| format!("not a platform file: {e}"))?;
        if p.schema != PLATFORM_SCHEMA {
            return Err(format!("schema is `{}`, expected `{PLATFORM_SCHEMA}`", p.schema));
        }
        if p.modules.is_empty() || p.wheels.is_empty() {
            return Err("a platform needs modules and wheels".into());
        }
        let mut ids = HashSet::new();
        for m in &p.modules {
            if !ids.insert(m.id) {
                return Err(format!("module id {} appears twice", m.id));
            }
            if !(m.radius_m.is_finite() && m.radius_m > 0.0) || m.center_m.iter().any(|c| !c.is_finite()) {
                return Err(format!("module {}: centre and a positive radius needed", m.id));
            }
        }
        let mut wheel_ids = HashSet::new();
        for w in &mut p.wheels {
            if !wheel_ids.insert(w.id) {
                return Err(format!("wheel id {} appears twice", w.id));
            }
            let Some(m) = p.modules.iter().find(|m| m.id == w.module) else {
                return Err(format!("wheel {}: module {} does not exist", w.id, w.module));
            };
            let d = Vector2::from(w.drive_dir);
            if !(d.norm().is_finite() && d.norm() > 1e-9) {
                return Err(format!("wheel {}: drive_dir is zero", w.id));
            }
            w.drive_dir = (d / d.norm()).into();
            if !(w.diameter_m > 0.0 && w.max_rpm > 0.0) {
                return Err(format!("wheel {}: diameter_m and max_rpm must be positive", w.id));
            }
            let off = (Vector2::from(w.position_m) - Vector2::from(m.center_m)).norm();
            if off.is_nan() || off > m.radius_m + 1e-9 {
                return Err(format!(
                    "wheel {} at {:?} is outside its module {} ({:.3} m from its centre, radius {:.3} m)",
                    w.id, w.position_m, m.id, off, m.radius_m
                ));
            }
        }
        for id in &p.rotation_circle.wheel_ids {
            if !wheel_ids.contains(id) {
                return Err(format!("rotation circle: wheel {id} does not exist"));
            }
        }
        Ok(p)
    }

    /// The paper's platform: 20 modules of nine 58 mm wheels (120 rpm) in a
    /// 5 × 4 grid at 0.3 m pitch; the adjustment module at the origin holds
    /// the rotation circle (R = 0.1 m, four wheels on its diagonals driving
    /// tangentially); elsewhere wheels alternate x and y drive; the wheels
    /// on the platform's outer border are edge wheels driving inward.
    pub fn paper() -> Platform {
        let pitch = 0.3;
        let offset = 0.09;
        let (cols, rows) = ([-2i32, -1, 0, 1, 2], [-1i32, 0, 1, 2]);
        let mut modules = Vec::new();
        let mut wheels = Vec::new();
        let mut rot_ids = Vec::new();
        for &r in &rows {
            for &c in &cols {
                let id = modules.len() as u32 + 1;
                let center = [c as f64 * pitch, r as f64 * pitch];
                modules.push(Module { id, center_m: center, radius_m: 0.5 * pitch * std::f64::consts::SQRT_2 });
                for j in -1i32..=1 {
                    for i in -1i32..=1 {
                        let wid = id * 10 + ((j + 1) * 3 + (i + 1)) as u32;
                        let mut pos = [center[0] + i as f64 * offset, center[1] + j as f64 * offset];
                        let mut dir = if (i + j).rem_euclid(2) == 0 { [1.0, 0.0] } else { [0.0, 1.0] };
                        let mut edge = false;
                        if (c, r) == (0, 0) && i != 0 && j != 0 {
                            // The rotation circle on the adjustment module's diagonals.
                            let a = (j as f64).atan2(i as f64);
                            pos = [0.1 * a.cos(), 0.1 * a.sin()];
                            dir = [-a.sin(), a.cos()];
                            rot_ids.push(wid);
                        } else {
                            let outer_x = (c == cols[0] && i == -1) || (c == cols[4] && i == 1);
                            let outer_y = (r == rows[0] && j == -1) || (r == rows[3] && j == 1);
                            if outer_x {
                                dir = [-(i as f64), 0.0];
                                edge = true;
                            } else if outer_y {
                                dir = [0.0, -(j as f64)];
                                edge = true;
                            }
                        }
                        wheels.push(Wheel {
                            id: wid,
                            module: id,
                            position_m: pos,
                            drive_dir: dir,
                            diameter_m: 0.058,
                            max_rpm: 120.0,
                            edge,
                        });
                    }
                }
            }
        }
        Platform {
            schema: PLATFORM_SCHEMA.into(),
            name: "the paper's 20-module omni-wheel conveyor (layout chosen here, see docs/CONVENTIONS.md)".into(),
            modules,
            wheels,
            rotation_circle: RotationCircle { center_m: [0.0, 0.0], radius_m: 0.1, wheel_ids: rot_ids },
        }
    }

    /// The axis-aligned extent of the modules, `(min, max)`, metres.
    pub fn extent(&self) -> ([f64; 2], [f64; 2]) {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for m in &self.modules {
            let half = m.radius_m / std::f64::consts::SQRT_2;
            for k in 0..2 {
                lo[k] = lo[k].min(m.center_m[k] - half);
                hi[k] = hi[k].max(m.center_m[k] + half);
            }
        }
        (lo, hi)
    }
}

/// A box on the platform: footprint centre, yaw of the long side, size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxFootprint {
    /// Centre, platform frame, metres.
    pub center_m: [f64; 2],
    /// Yaw of the long side, degrees.
    pub yaw_deg: f64,
    /// Long and short side, metres.
    pub size_m: [f64; 2],
}

impl BoxFootprint {
    /// True when `p` lies under the footprint.
    pub fn covers(&self, p: &[f64; 2]) -> bool {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        let (dx, dy) = (p[0] - self.center_m[0], p[1] - self.center_m[1]);
        let (a, b) = (c * dx + s * dy, -s * dx + c * dy);
        a.abs() <= self.size_m[0] / 2.0 && b.abs() <= self.size_m[1] / 2.0
    }

    /// Radius of the circle around the footprint (the paper's r2).
    pub fn radius_m(&self) -> f64 {
        0.5 * self.size_m[0].hypot(self.size_m[1])
    }

    /// The four corners.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        let (a, b) = (self.size_m[0] / 2.0, self.size_m[1] / 2.0);
        [(a, b), (-a, b), (-a, -b), (a, -b)]
            .map(|(x, y)| [self.center_m[0] + c * x - s * y, self.center_m[1] + s * x + c * y])
    }
}

/// A planar rigid motion of a box: velocity of its centre and angular rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Velocity, m/s.
    pub v_mps: [f64; 2],
    /// Angular rate, rad/s, counter-clockwise.
    pub omega_rad_s: f64,
}

/// Surface speed a wheel must run at under a box in `motion` about `center`, m/s.
pub fn surface_speed(w: &Wheel, motion: &Motion, center: &[f64; 2]) -> f64 {
    let r = Vector2::new(w.position_m[0] - center[0], w.position_m[1] - center[1]);
    let v = Vector2::from(motion.v_mps) + Vector2::new(-r.y, r.x) * motion.omega_rad_s;
    Vector2::from(w.drive_dir).dot(&v)
}

/// Revolutions per minute for a surface speed.
pub fn rpm(w: &Wheel, speed_mps: f64) -> f64 {
    speed_mps / (std::f64::consts::PI * w.diameter_m) * 60.0
}

/// The motion that wheel surface speeds imply, by least squares (the forward
/// check of a plan), and the largest residual, m/s. Where the wheels leave a
/// motion free (all driving one way, say) the smallest motion that explains
/// them is taken; `None` without wheels.
pub fn forward_motion(wheels: &[(&Wheel, f64)], center: &[f64; 2]) -> Option<(Motion, f64)> {
    if wheels.is_empty() {
        return None;
    }
    let a = nalgebra::DMatrix::from_fn(wheels.len(), 3, |i, j| {
        let w = wheels[i].0;
        let (d, r) = (w.drive_dir, [w.position_m[0] - center[0], w.position_m[1] - center[1]]);
        [d[0], d[1], -d[0] * r[1] + d[1] * r[0]][j]
    });
    let b = nalgebra::DVector::from_iterator(wheels.len(), wheels.iter().map(|(_, s)| *s));
    let x = a.clone().svd(true, true).solve(&b, 1e-12).ok()?;
    let residual = (&a * &x - &b).amax();
    Some((Motion { v_mps: [x[0], x[1]], omega_rad_s: x[2] }, residual))
}

/// Parameters of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanParams {
    /// Conveying speed, m/s (scaled down when a wheel would exceed its max rpm).
    pub speed_mps: f64,
    /// Rotation rate, degrees per second (scaled down alike).
    pub omega_deg_s: f64,
    /// A yaw error below this is not rotated away, degrees (the paper's 1°).
    pub stop_deg: f64,
    /// A position error below this is not moved, metres.
    pub tolerance_m: f64,
}

impl Default for PlanParams {
    fn default() -> Self {
        PlanParams { speed_mps: 0.2, omega_deg_s: 30.0, stop_deg: 1.0, tolerance_m: 0.005 }
    }
}

/// Where the box should go.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Goal {
    /// Yaw of the long side, degrees.
    pub yaw_deg: Option<f64>,
    /// Centre, metres.
    pub xy_m: Option<[f64; 2]>,
}

/// What a phase does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhaseKind {
    /// Rotate on the spot about the box centre.
    Rotate,
    /// Translate.
    Translate,
    /// Draw a box on the edge wheels inward.
    Inward,
}

/// One wheel's command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelCommand {
    /// Wheel id.
    pub id: u32,
    /// Its module.
    pub module: u32,
    /// Speed, rpm (signed: positive drives along `drive_dir`).
    pub speed_rpm: f64,
    /// How long, seconds.
    pub duration_s: f64,
}

/// One phase of a plan: a rigid motion held for a duration.
#[derive(Debug, Clone, PartialEq)]
pub struct Phase {
    /// What it does.
    pub kind: PhaseKind,
    /// The commanded motion (after scaling).
    pub motion: Motion,
    /// How long, seconds.
    pub duration_s: f64,
    /// The factor the nominal speeds were scaled by to respect every wheel's max rpm (≤ 1).
    pub scale: f64,
    /// The wheels under the footprint (all others stop).
    pub wheels: Vec<WheelCommand>,
    /// The motion the wheel speeds imply (least squares) and its largest residual, m/s.
    pub forward: Option<(Motion, f64)>,
}

/// A module's state under a box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModuleState {
    /// Module id.
    pub id: u32,
    /// Distance from the box centre to the module centre, metres.
    pub d_m: f64,
    /// Runs: d < r1 + r2.
    pub active: bool,
}

/// A plan for one measured pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Every module, active or not.
    pub modules: Vec<ModuleState>,
    /// Rotation first, then translation (or one inward phase).
    pub phases: Vec<Phase>,
    /// Time rotating, seconds.
    pub rotate_s: f64,
    /// Time translating (or drawing inward), seconds.
    pub translate_s: f64,
    /// False when the box was on the edge wheels: only drawn inward, its pose not acted on.
    pub pose_used: bool,
    /// The yaw still to turn, degrees (target − measured, shortest way).
    pub yaw_error_deg: f64,
    /// The paper's t = θR/(4 v0) for this rotation, with v0 the rotation
    /// wheels' surface speed in the rigid-body plan, seconds.
    pub paper_rotate_s: Option<f64>,
}

impl Plan {
    /// The wheel commands of the first phase (what runs now), none when the plan commands no motion.
    pub fn wheels_now(&self) -> &[WheelCommand] {
        self.phases.first().map_or(&[], |p| &p.wheels)
    }

    /// True when the plan moves the box: some phase of positive duration turns a wheel.
    pub fn moves(&self) -> bool {
        self.phases.iter().any(|p| p.duration_s > 0.0 && p.wheels.iter().any(|w| w.speed_rpm != 0.0))
    }
}

/// Why no plan can be made.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanError {
    /// The box centre is not over the platform.
    OutsidePlatform(String),
    /// No wheel under the box can drive it.
    NoWheels(String),
}

fn wrap_half_turn(deg: f64) -> f64 {
    (deg + 90.0).rem_euclid(180.0) - 90.0
}

/// Plans the wheel commands that bring `pose` to `goal`.
pub fn plan(platform: &Platform, pose: &BoxFootprint, goal: &Goal, params: &PlanParams) -> Result<Plan, PlanError> {
    let (lo, hi) = platform.extent();
    let c = pose.center_m;
    if !(c[0] >= lo[0] && c[0] <= hi[0] && c[1] >= lo[1] && c[1] <= hi[1]) {
        return Err(PlanError::OutsidePlatform(format!(
            "box centre ({:.3}, {:.3}) m is outside the platform ({:.3}..{:.3}, {:.3}..{:.3}) m",
            c[0], c[1], lo[0], hi[0], lo[1], hi[1]
        )));
    }
    let modules_at = |p: &BoxFootprint| -> Vec<ModuleState> {
        platform
            .modules
            .iter()
            .map(|m| {
                let d = (p.center_m[0] - m.center_m[0]).hypot(p.center_m[1] - m.center_m[1]);
                ModuleState { id: m.id, d_m: d, active: d < m.radius_m + p.radius_m() }
            })
            .collect()
    };
    let modules = modules_at(pose);
    let under = |p: &BoxFootprint| -> Vec<&Wheel> {
        let active: HashSet<u32> = modules_at(p).iter().filter(|m| m.active).map(|m| m.id).collect();
        platform.wheels.iter().filter(|w| active.contains(&w.module) && p.covers(&w.position_m)).collect()
    };
    let wheels_now = under(pose);
    let yaw_error_deg = goal.yaw_deg.map_or(0.0, |t| wrap_half_turn(t - pose.yaw_deg));
    let edge: Vec<&&Wheel> = wheels_now.iter().filter(|w| w.edge).collect();
    if !edge.is_empty() {
        let inward: Vector2<f64> = edge.iter().map(|w| Vector2::from(w.drive_dir)).sum();
        let dir = if inward.norm() > 1e-9 { inward / inward.norm() } else { Vector2::from(edge[0].drive_dir) };
        // Until no corner is beyond the innermost edge wheel along the inward direction.
        let reach = edge.iter().map(|w| Vector2::from(w.position_m).dot(&dir)).fold(f64::NEG_INFINITY, f64::max);
        let depth = pose.corners().iter().map(|q| reach - Vector2::from(*q).dot(&dir)).fold(0.0, f64::max);
        let motion = Motion { v_mps: (dir * params.speed_mps).into(), omega_rad_s: 0.0 };
        let phase =
            make_phase(PhaseKind::Inward, motion, depth.max(params.tolerance_m) / params.speed_mps, &wheels_now, pose)?;
        return Ok(Plan {
            modules,
            translate_s: phase.duration_s,
            phases: vec![phase],
            rotate_s: 0.0,
            pose_used: false,
            yaw_error_deg,
            paper_rotate_s: None,
        });
    }
    let mut phases = Vec::new();
    let mut paper_rotate_s = None;
    let mut after = *pose;
    // A zero error is never a phase, whatever the stop threshold: a phase of
    // no duration would still carry wheel speeds.
    if yaw_error_deg != 0.0 && yaw_error_deg.abs() >= params.stop_deg {
        let omega = params.omega_deg_s.to_radians() * yaw_error_deg.signum();
        let motion = Motion { v_mps: [0.0, 0.0], omega_rad_s: omega };
        let phase =
            make_phase(PhaseKind::Rotate, motion, yaw_error_deg.to_radians().abs() / omega.abs(), &wheels_now, pose)?;
        // The paper: ω = (va + vb + vc + vd) / R = θ / t, so t = θR / (4 v0).
        let rc = &platform.rotation_circle;
        let v0 = rc.radius_m * phase.motion.omega_rad_s.abs();
        paper_rotate_s = Some(yaw_error_deg.to_radians().abs() * rc.radius_m / (4.0 * v0));
        phases.push(phase);
        after.yaw_deg = pose.yaw_deg + yaw_error_deg;
    }
    if let Some(t) = goal.xy_m {
        let delta = Vector2::new(t[0] - c[0], t[1] - c[1]);
        if delta.norm() > 0.0 && delta.norm() >= params.tolerance_m {
            let motion = Motion { v_mps: (delta / delta.norm() * params.speed_mps).into(), omega_rad_s: 0.0 };
            let phase =
                make_phase(PhaseKind::Translate, motion, delta.norm() / params.speed_mps, &under(&after), &after)?;
            phases.push(phase);
        }
    }
    let time = |k: PhaseKind| phases.iter().filter(|p| p.kind == k).map(|p| p.duration_s).sum::<f64>();
    Ok(Plan {
        modules,
        rotate_s: time(PhaseKind::Rotate),
        translate_s: time(PhaseKind::Translate),
        phases,
        pose_used: true,
        yaw_error_deg,
        paper_rotate_s,
    })
}

/// The wheel commands for `motion` held `duration_s`, scaled down together
/// when a wheel would exceed its max rpm (the duration grows alike).
fn make_phase(
    kind: PhaseKind,
    motion: Motion,
    duration_s: f64,
    wheels: &[&Wheel],
    pose: &BoxFootprint,
) -> Result<Phase, PlanError> {
    if wheels.is_empty() {
        return Err(PlanError::NoWheels(format!(
            "no wheel of an active module lies under the box at ({:.3}, {:.3}) m",
            pose.center_m[0], pose.center_m[1]
        )));
    }
    let speeds: Vec<f64> = wheels.iter().map(|w| surface_speed(w, &motion, &pose.center_m)).collect();
    let scale = wheels
        .iter()
        .zip(&speeds)
        .map(|(w, s)| {
            let r = rpm(w, *s).abs();
            if r > w.max_rpm { w.max_rpm / r } else { 1.0 }
        })
        .fold(1.0, f64::min);
    let motion =
        Motion { v_mps: [motion.v_mps[0] * scale, motion.v_mps[1] * scale], omega_rad_s: motion.omega_rad_s * scale };
    let duration_s = duration_s / scale;
    let commands: Vec<WheelCommand> = wheels
        .iter()
        .zip(&speeds)
        .map(|(w, s)| WheelCommand { id: w.id, module: w.module, speed_rpm: rpm(w, s * scale), duration_s })
        .collect();
    let pairs: Vec<(&Wheel, f64)> = wheels.iter().zip(&speeds).map(|(w, s)| (*w, s * scale)).collect();
    let forward = forward_motion(&pairs, &pose.center_m);
    // Wheels that all drive one way cannot turn a box or move it across:
    // the motion they imply must be the one commanded.
    if let Some((m, _)) = forward {
        let off = (m.v_mps[0] - motion.v_mps[0]).abs().max((m.v_mps[1] - motion.v_mps[1]).abs());
        if off > 1e-9 || (m.omega_rad_s - motion.omega_rad_s).abs() > 1e-9 {
            return Err(PlanError::NoWheels(format!(
                "the {} wheels under the box at ({:.3}, {:.3}) m cannot produce this motion (v {:?} m/s, ω {:.1}°/s)",
                wheels.len(),
                pose.center_m[0],
                pose.center_m[1],
                motion.v_mps,
                motion.omega_rad_s.to_degrees()
            )));
        }
    }
    Ok(Phase { kind, motion, duration_s, scale, wheels: commands, forward })
}

/// The paper's stop rule with hysteresis: rotation stops once the deviation
/// is below `stop_deg` and starts again only past `restart_deg`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopRule {
    /// Stop below this, degrees.
    pub stop_deg: f64,
    /// Once stopped, restart only above this, degrees.
    pub restart_deg: f64,
    /// Stopped now.
    pub stopped: bool,
}

impl StopRule {
    /// A rule that has not stopped yet.
    pub fn new(stop_deg: f64, restart_deg: f64) -> StopRule {
        StopRule { stop_deg, restart_deg, stopped: false }
    }

    /// Takes a measured deviation; true when the box should rotate.
    pub fn rotate(&mut self, deviation_deg: f64) -> bool {
        let d = deviation_deg.abs();
        self.stopped = if self.stopped { d <= self.restart_deg } else { d < self.stop_deg };
        !self.stopped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_platform_is_valid_and_round_trips() {
        let p = Platform::paper();
        assert_eq!(p.modules.len(), 20);
        assert_eq!(p.wheels.len(), 180);
        assert_eq!(p.rotation_circle.wheel_ids.len(), 4);
        let back = Platform::from_json(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!((back.modules, back.rotation_circle), (p.modules.clone(), p.rotation_circle.clone()));
        for (a, b) in back.wheels.iter().zip(&p.wheels) {
            assert_eq!((a.id, a.module, a.position_m, a.edge), (b.id, b.module, b.position_m, b.edge));
            assert!((a.drive_dir[0] - b.drive_dir[0]).abs() < 1e-15 && (a.drive_dir[1] - b.drive_dir[1]).abs() < 1e-15);
        }
        // The border of the 15 × 12 grid of wheels.
        assert_eq!(p.wheels.iter().filter(|w| w.edge).count(), 2 * 15 + 2 * 12 - 4);
    }

    #[test]
    fn rigid_body_speeds_invert_exactly_and_the_paper_counts_the_circle_four_times() {
        let p = Platform::paper();
        let pose = BoxFootprint { center_m: [0.0, 0.0], yaw_deg: 20.0, size_m: [0.4, 0.3] };
        let plan =
            plan(&p, &pose, &Goal { yaw_deg: Some(50.0), xy_m: Some([0.3, 0.3]) }, &PlanParams::default()).unwrap();
        assert_eq!(plan.phases.len(), 2);
        for ph in &plan.phases {
            let (m, res) = ph.forward.unwrap();
            assert!(res < 1e-12);
            assert!((m.omega_rad_s - ph.motion.omega_rad_s).abs() < 1e-9);
            assert!((m.v_mps[0] - ph.motion.v_mps[0]).abs() < 1e-9 && (m.v_mps[1] - ph.motion.v_mps[1]).abs() < 1e-9);
        }
        let rot = &plan.phases[0];
        assert!((rot.duration_s * rot.motion.omega_rad_s.to_degrees() - 30.0).abs() < 1e-9);
        assert!((plan.paper_rotate_s.unwrap() * 4.0 - plan.rotate_s).abs() < 1e-9);
    }

    /// The frames `send` makes of a plan's first phase.
    fn frames(p: &Plan) -> Vec<crate::send::ControllerCommand> {
        let speeds: Vec<_> = p
            .wheels_now()
            .iter()
            .map(|w| crate::send::WheelSpeed::new(w.module as f64, w.id as f64, w.speed_rpm, w.duration_s).unwrap())
            .collect();
        crate::send::wheel_commands(&speeds)
    }

    #[test]
    fn no_plan_that_commands_no_motion_ever_turns_a_wheel() {
        use rand::{RngExt, SeedableRng};
        let platform = Platform::paper();
        let (lo, hi) = platform.extent();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        let (mut stopped, mut moving, mut refused) = (0, 0, 0);
        for _ in 0..20_000 {
            let pose = BoxFootprint {
                center_m: [rng.random_range(lo[0] - 0.1..hi[0] + 0.1), rng.random_range(lo[1] - 0.1..hi[1] + 0.1)],
                yaw_deg: rng.random_range(-180.0..180.0),
                size_m: [rng.random_range(0.1..0.6), rng.random_range(0.05..0.4)],
            };
            // Goals as the stop rule leaves them: none, the measured yaw itself, a near one, any.
            let yaw = match rng.random_range(0..4) {
                0 => None,
                1 => Some(pose.yaw_deg),
                2 => Some(pose.yaw_deg + rng.random_range(-1.5..1.5)),
                _ => Some(rng.random_range(-180.0..180.0)),
            };
            let xy = match rng.random_range(0..3) {
                0 => None,
                1 => Some(pose.center_m),
                _ => Some([rng.random_range(lo[0]..hi[0]), rng.random_range(lo[1]..hi[1])]),
            };
            let params = PlanParams {
                stop_deg: [0.0, 1.0, rng.random_range(0.0..3.0)][rng.random_range(0..3)],
                ..PlanParams::default()
            };
            let Ok(p) = plan(&platform, &pose, &Goal { yaw_deg: yaw, xy_m: xy }, &params) else {
                refused += 1;
                continue;
            };
            for ph in &p.phases {
                assert!(ph.duration_s > 0.0, "a phase of no duration: {ph:?}");
            }
            let f = frames(&p);
            // A phase under half a millisecond is 0 ms on the wire: a stop too.
            if p.moves() && p.phases[0].duration_s >= 0.0005 {
                moving += 1;
                assert!(f.iter().all(|c| matches!(c, crate::send::ControllerCommand::Wheels { .. })), "{f:?}");
            } else {
                stopped += 1;
                assert_eq!(f, [crate::send::ControllerCommand::StopAll], "{pose:?} {yaw:?} {xy:?} {params:?}");
            }
            // Nothing to do at all is always a stop.
            if yaw.is_none() && xy.is_none() && p.pose_used {
                assert!(!p.moves() && f == [crate::send::ControllerCommand::StopAll]);
            }
        }
        assert!(stopped > 1000 && moving > 1000 && refused > 100, "{stopped} {moving} {refused}");
    }

    #[test]
    fn a_stopped_rotation_has_no_phase_even_at_a_zero_threshold() {
        // The CLI plans a stopped box with no yaw goal and a threshold of 0:
        // before, that made a rotation phase of 0 s with the wheels at 15–17 rpm.
        let p = plan(
            &Platform::paper(),
            &BoxFootprint { center_m: [0.0, 0.0], yaw_deg: 0.962, size_m: [0.3, 0.2] },
            &Goal::default(),
            &PlanParams { stop_deg: 0.0, ..PlanParams::default() },
        )
        .unwrap();
        assert!(p.phases.is_empty() && p.wheels_now().is_empty() && !p.moves());
        assert_eq!(frames(&p), [crate::send::ControllerCommand::StopAll]);
    }

    #[test]
    fn the_stop_rule_ignores_the_overshoot_after_stopping() {
        let mut r = StopRule::new(1.0, 2.0);
        assert!(r.rotate(5.0));
        assert!(!r.rotate(0.962));
        assert!(!r.rotate(1.445));
        assert!(r.rotate(2.5));
    }
}
