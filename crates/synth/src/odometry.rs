//! Runs of an omnidirectional AGV over a factory floor, seen by its
//! downward-looking odometry camera: a procedural low-texture floor, paths
//! like the paper's (straight runs, sideways moves, on-spot spins, arcs,
//! omni drives, standstills), and a monochrome camera with vignetting, a dark
//! level, shot and read noise and motion blur. Truth is the robot's pose at
//! every frame.

use super::texture::{hash, lane, value_noise};
use freightsense::camera::{CameraModel, Distortion};
use freightsense::error::{Error, Result};
use freightsense::io::rig::Rig;
use freightsense::vo_odometry::trajectory::{Stamped, planar, write_tum};
use image::GrayImage;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use std::path::Path;

/// Smooth value noise in [−0.5, 0.5] with unit lattice spacing.
fn vnoise(x: f64, y: f64, s: u64) -> f32 {
    (value_noise(x, y, s) - 0.5) as f32
}

#[inline]
fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A painted lane line on the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lane {
    /// A point on the line's centre, world metres.
    pub point_m: [f64; 2],
    /// The line's direction, radians from world `x`.
    pub angle_rad: f64,
    /// Width, metres.
    pub width_m: f64,
    /// Reflectance inside it (0.82 for paint, about 0.1 for a saw-cut joint's groove).
    pub reflectance: f32,
}

/// A patch of floor with almost no texture (fresh coating, a polished spot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuietPatch {
    /// Centre, world metres.
    pub center_m: [f64; 2],
    /// Radius of the fully quiet disc, metres (it fades out over 0.1 m beyond).
    pub radius_m: f64,
    /// 0: a worn, matte quiet patch; 0 < c ≤ 1: fresh epoxy, keeping 1 − c
    /// of the floor's texture and mirroring the camera's lamp with gloss c.
    pub coating: f32,
}

/// A procedural, realistically low-texture factory floor: faint blotches
/// and micro-texture, specks, scuffs, painted lanes and near-uniform patches.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorTexture {
    /// Seed of the texture.
    pub seed: u64,
    /// Painted lanes.
    pub lanes: Vec<Lane>,
    /// Near-uniform patches.
    pub quiet: Vec<QuietPatch>,
    /// How much of the floor's own texture there is: 1 as generated, 0 a
    /// plain floor (freshly painted, nothing but its lanes and joints).
    pub grain: f32,
}

impl FloorTexture {
    /// Reflectance in [0, 1] at world point `(x, y)`, metres.
    pub fn reflectance(&self, x: f64, y: f64) -> f32 {
        let s = self.seed;
        let mut q = smoothstep(0.62, 0.8, vnoise(x / 0.45, y / 0.45, s ^ 11) + 0.5);
        for p in self.quiet.iter().filter(|p| p.coating == 0.0) {
            q = q.max(p.weight(x, y));
        }
        let blotch = 0.08 * vnoise(x / 0.12, y / 0.12, s ^ 1) + 0.05 * vnoise(x / 0.03, y / 0.03, s ^ 2);
        let micro = 0.05 * vnoise(x / 0.0015, y / 0.0015, s ^ 3) + 0.04 * vnoise(x / 0.0006, y / 0.0006, s ^ 4);
        let mut r = 0.42 + self.grain * (blotch * (1.0 - 0.8 * q) + micro * (1.0 - 0.6 * q));
        if q < 0.99 && self.grain > 0.0 {
            r += self.grain * (speck(x, y, s) + scuff(x, y, s)) * (1.0 - q);
        }
        for lane in &self.lanes {
            let (c, sn) = (lane.angle_rad.cos(), lane.angle_rad.sin());
            let d = (-(x - lane.point_m[0]) * sn + (y - lane.point_m[1]) * c).abs() as f32;
            let inside = 1.0 - smoothstep(lane.width_m as f32 / 2.0 - 0.001, lane.width_m as f32 / 2.0 + 0.001, d);
            if inside > 0.0 {
                let paint = lane.reflectance + 0.03 * vnoise(x / 0.004, y / 0.004, s ^ 5);
                r += inside * (paint - r);
            }
        }
        let e = self.gloss(x, y);
        if e > 0.0 {
            // Fresh epoxy: an even coat over the floor, its orange peel and
            // trapped dust ±1.5 % of reflectance (a faint patch of floor keeps
            // ±4 %), a trace of the floor's grain showing through.
            let coat = 0.5
                + self.grain
                    * (0.03 * vnoise(x / 0.0015, y / 0.0015, s ^ 6) + 0.02 * vnoise(x / 0.004, y / 0.004, s ^ 7));
            r += e * (coat - r);
        }
        r.clamp(0.0, 1.0)
    }

    /// How much of the camera's lamp the floor mirrors at `(x, y)`: the epoxy's coating, 0 elsewhere.
    pub fn gloss(&self, x: f64, y: f64) -> f32 {
        self.quiet.iter().filter(|p| p.coating > 0.0).map(|p| p.coating * p.weight(x, y)).fold(0.0, f32::max)
    }
}

impl QuietPatch {
    /// 1 inside the disc, fading to 0 over 0.1 m beyond it.
    fn weight(&self, x: f64, y: f64) -> f32 {
        let d = ((x - self.center_m[0]).powi(2) + (y - self.center_m[1]).powi(2)).sqrt() - self.radius_m;
        1.0 - smoothstep(0.0, 0.1, d as f32)
    }
}

/// Dark specks: a few in a hundred 4 mm cells hold one, 0.3–0.9 mm across.
fn speck(x: f64, y: f64, s: u64) -> f32 {
    let c = 0.004;
    let (ix, iy) = ((x / c).floor() as i64, (y / c).floor() as i64);
    let h = hash(s ^ 21, ix, iy);
    if lane(h, 0) >= 0.05 {
        return 0.0;
    }
    let cx = (ix as f64 + 0.2 + 0.6 * lane(h, 1) as f64) * c;
    let cy = (iy as f64 + 0.2 + 0.6 * lane(h, 2) as f64) * c;
    let r = 0.00015 + 0.0003 * lane(h, 3) as f64;
    let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
    -(0.1 + 0.15 * lane(h, 4)) * (1.0 - smoothstep(r as f32 * 0.6, r as f32, d as f32))
}

/// Scuffs: thin straight marks, 20–70 mm long, in about a third of the 80 mm cells.
fn scuff(x: f64, y: f64, s: u64) -> f32 {
    let c = 0.08;
    let (ix, iy) = ((x / c).floor() as i64, (y / c).floor() as i64);
    let h = hash(s ^ 31, ix, iy);
    if lane(h, 0) >= 0.3 {
        return 0.0;
    }
    let cx = (ix as f64 + 0.5) * c;
    let cy = (iy as f64 + 0.5) * c;
    let a = lane(h, 1) as f64 * std::f64::consts::PI;
    let half = 0.01 + 0.025 * lane(h, 2) as f64;
    let (dx, dy) = (x - cx, y - cy);
    let along = (dx * a.cos() + dy * a.sin()).clamp(-half, half);
    let d = ((dx - along * a.cos()).powi(2) + (dy - along * a.sin()).powi(2)).sqrt();
    let amp = if lane(h, 3) < 0.5 { -0.06 } else { 0.05 };
    amp * (1.0 - smoothstep(0.0002, 0.0006, d as f32))
}

/// One commanded motion of the robot, in its own frame, held for a duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSegment {
    /// How long the command is held, seconds.
    pub duration_s: f64,
    /// Forward speed, m/s.
    pub vx_mps: f64,
    /// Leftward speed, m/s.
    pub vy_mps: f64,
    /// Turn rate, degrees per second (counter-clockwise seen from above).
    pub omega_dps: f64,
}

/// A continuous robot path: body velocities under acceleration limits,
/// integrated finely, so poses exist at any time (frame times and the
/// instants within an exposure alike).
#[derive(Debug, Clone, PartialEq)]
pub struct Path2 {
    step_s: f64,
    poses: Vec<[f64; 3]>,
}

impl Path2 {
    /// Integrates `segments` from `start` (x, y, yaw rad) with linear and
    /// angular acceleration limits (m/s², °/s²).
    pub fn integrate(start: [f64; 3], segments: &[DriveSegment], accel_mps2: f64, alpha_dps2: f64) -> Path2 {
        let step_s = 1e-4;
        let total: f64 = segments.iter().map(|s| s.duration_s).sum();
        let n = (total / step_s).ceil() as usize + 1;
        let (mut p, mut v) = (start, [0.0f64; 3]);
        let mut poses = Vec::with_capacity(n);
        let (mut seg, mut seg_end) = (0usize, segments.first().map_or(0.0, |s| s.duration_s));
        for k in 0..n {
            poses.push(p);
            let t = k as f64 * step_s;
            while t >= seg_end && seg + 1 < segments.len() {
                seg += 1;
                seg_end += segments[seg].duration_s;
            }
            let cmd = segments.get(seg).map_or([0.0; 3], |s| [s.vx_mps, s.vy_mps, s.omega_dps.to_radians()]);
            let limits = [accel_mps2 * step_s, accel_mps2 * step_s, alpha_dps2.to_radians() * step_s];
            for i in 0..3 {
                v[i] += (cmd[i] - v[i]).clamp(-limits[i], limits[i]);
            }
            let (c, s) = (p[2].cos(), p[2].sin());
            p = [p[0] + step_s * (c * v[0] - s * v[1]), p[1] + step_s * (s * v[0] + c * v[1]), p[2] + step_s * v[2]];
        }
        Path2 { step_s, poses }
    }

    /// Duration, seconds.
    pub fn duration_s(&self) -> f64 {
        (self.poses.len() - 1) as f64 * self.step_s
    }

    /// The pose (x, y, yaw rad) at time `t_s`, interpolated.
    pub fn at(&self, t_s: f64) -> [f64; 3] {
        let f = (t_s / self.step_s).clamp(0.0, (self.poses.len() - 1) as f64);
        let k = (f.floor() as usize).min(self.poses.len() - 2);
        let a = f - k as f64;
        let (p, q) = (self.poses[k], self.poses[k + 1]);
        [p[0] + a * (q[0] - p[0]), p[1] + a * (q[1] - p[1]), p[2] + a * (q[2] - p[2])]
    }
}

/// The kinds of run the generator makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunKind {
    /// 1 m/s forward across a lane line, a standstill, 0.5 m/s sideways.
    Straight,
    /// A 370° on-spot turn at 90°/s over a lane line, a standstill, an arc.
    SpinArc,
    /// Diagonal drives while turning, over near-uniform patches, with standstills.
    Omni,
    /// 808×608: forward up to 1 m/s over a saw-cut joint and a lane line, then sideways.
    Joint,
    /// 404×304 binned, the camera 0.38 m off the centre: 180° on the spot at
    /// 90°/s, then an arc over fresh epoxy.
    SpinOffset,
    /// 404×304 binned: a diagonal drive while turning, a 3 cm/s creep, a
    /// stop, sideways, a 180° turn on the spot, over two epoxy patches.
    OmniCreep,
}

impl RunKind {
    /// The run's name in file names and reports.
    pub fn name(self) -> &'static str {
        match self {
            RunKind::Straight => "straight",
            RunKind::SpinArc => "spin_arc",
            RunKind::Omni => "omni",
            RunKind::Joint => "joint",
            RunKind::SpinOffset => "spin_offset",
            RunKind::OmniCreep => "omni_creep",
        }
    }

    /// Every kind, the first three the original runs, the last three the hard floors.
    pub const ALL: [RunKind; 6] =
        [RunKind::Straight, RunKind::SpinArc, RunKind::Omni, RunKind::Joint, RunKind::SpinOffset, RunKind::OmniCreep];

    /// Whether the camera bins its frames 2×2 on the sensor (404×304).
    pub fn binned(self) -> bool {
        matches!(self, RunKind::SpinOffset | RunKind::OmniCreep)
    }
}

/// Settings of a generated floor run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorRunOptions {
    /// Frames per second.
    pub fps: f64,
    /// Exposure time, seconds (motion blur).
    pub exposure_s: f64,
    /// True camera height minus the rig's, metres (the odometer's scale error).
    pub height_error_m: f64,
    /// Render without sensor noise.
    pub noiseless: bool,
    /// Bin the frames 2×2 on the sensor whatever the run (the hard floors' spin and creep runs always do).
    pub binned: bool,
    /// A plain floor: none of the floor's own texture, only the run's lanes,
    /// joints and coatings (where motion along a line is not observable).
    pub plain: bool,
}

impl Default for FloorRunOptions {
    fn default() -> Self {
        FloorRunOptions {
            fps: 30.0,
            exposure_s: 0.0006,
            height_error_m: 0.0,
            noiseless: false,
            binned: false,
            plain: false,
        }
    }
}

/// Full-scale signal of the floor camera for a white floor at the centre, DN.
const GAIN_DN: f32 = 230.0;
/// Read noise, DN.
const READ_NOISE_DN: f32 = 0.8;
/// Shot-noise variance per DN of signal (DN² per DN).
const SHOT_DN: f32 = 0.02;

/// A generated run: the floor, the path, the camera and its mounting.
#[derive(Debug, Clone)]
pub struct FloorRun {
    /// Which run it is.
    pub kind: RunKind,
    /// Seed.
    pub seed: u64,
    /// The odometry camera's sensor: 808×608, 4.8 µm pixels behind a 3.6 mm lens.
    pub camera: CameraModel,
    /// Whether frames leave the camera binned 2×2 (404×304).
    pub binned: bool,
    /// The lamp's reflection on glossy floor, fixed in the image.
    pub highlight: Option<Highlight>,
    /// The mounting as the rig states it (nominal height 0.15 m).
    pub rig_camera_to_robot: Isometry3<f64>,
    /// The true mounting (the rig's, `height_error_m` higher).
    pub true_camera_to_robot: Isometry3<f64>,
    /// The floor.
    pub texture: FloorTexture,
    /// The robot's path.
    pub path: Path2,
    /// Settings.
    pub options: FloorRunOptions,
}

/// The reflection of the camera's lamp on a glossy floor: it moves with the
/// camera, so it stays put in the image while the floor slides under it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Highlight {
    /// Centre, full-resolution pixels.
    pub center_px: [f64; 2],
    /// Gaussian radius, pixels.
    pub sigma_px: f64,
    /// Peak on a fully glossy floor, DN.
    pub amplitude_dn: f32,
}

/// `camera` binned 2×2: half the size, a binned pixel's centre the mean of its four.
pub fn binned_camera(camera: &CameraModel) -> CameraModel {
    CameraModel {
        width: camera.width / 2,
        height: camera.height / 2,
        fx: camera.fx / 2.0,
        fy: camera.fy / 2.0,
        cx: (camera.cx - 0.5) / 2.0,
        cy: (camera.cy - 0.5) / 2.0,
        ..*camera
    }
}

/// The floor camera of the paper's odometer: 808×608 px (the sensor's 608×808
/// mounted with its long side along the robot's `x`), 4.8 µm pixels, 3.6 mm
/// lens (f = 750 px), mild barrel distortion.
pub fn floor_camera() -> CameraModel {
    CameraModel {
        distortion: Distortion::BrownConrady { coeffs: [-0.08, 0.02, 0.0004, -0.0003, 0.0] },
        ..CameraModel::pinhole(808, 608, 750.0, 750.0, 405.2, 302.6)
    }
}

/// The floor camera's mounting: 0.15 m above the floor, 0.25 m ahead of and
/// 0.10 m to the right of the rotation centre, looking down with the image's
/// `u` along the robot's `x`, tilted `tilt_deg` (the tilt calibration's job).
pub fn floor_mounting(height_m: f64, tilt_deg: f64) -> Isometry3<f64> {
    let down = Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)));
    let axis = Unit::new_normalize(Vector3::new(30f64.to_radians().cos(), 30f64.to_radians().sin(), 0.0));
    let rot = Rotation3::from_axis_angle(&axis, tilt_deg.to_radians()) * down;
    Isometry3::from_parts(Translation3::new(0.25, -0.10, height_m), UnitQuaternion::from_rotation_matrix(&rot))
}

impl FloorRun {
    /// Builds the run `kind` from `seed`.
    pub fn new(kind: RunKind, seed: u64, options: FloorRunOptions) -> FloorRun {
        let start = [0.4, 0.3, 10f64.to_radians()];
        let seg = |d, vx, vy, w| DriveSegment { duration_s: d, vx_mps: vx, vy_mps: vy, omega_dps: w };
        let segments = match kind {
            RunKind::Straight => {
                vec![
                    seg(0.3, 0.0, 0.0, 0.0),
                    seg(2.2, 1.0, 0.0, 0.0),
                    seg(1.0, 0.0, 0.0, 0.0),
                    seg(1.6, 0.0, 0.5, 0.0),
                    seg(0.4, 0.0, 0.0, 0.0),
                ]
            }
            RunKind::SpinArc => {
                vec![
                    seg(0.2, 0.0, 0.0, 0.0),
                    seg(4.1, 0.0, 0.0, 90.0),
                    seg(0.7, 0.0, 0.0, 0.0),
                    seg(2.0, 0.6, 0.0, 30.0),
                    seg(0.4, 0.0, 0.0, 0.0),
                ]
            }
            RunKind::Omni => {
                vec![
                    seg(0.2, 0.0, 0.0, 0.0),
                    seg(2.0, 0.5, 0.3, 15.0),
                    seg(0.8, 0.0, 0.0, 0.0),
                    seg(2.0, -0.3, 0.5, -20.0),
                    seg(0.5, 0.0, 0.0, 0.0),
                ]
            }
            RunKind::Joint => vec![
                seg(0.3, 0.0, 0.0, 0.0),
                seg(2.4, 1.0, 0.0, 0.0),
                seg(0.6, 0.0, 0.0, 0.0),
                seg(1.6, 0.0, 0.5, 0.0),
                seg(0.4, 0.0, 0.0, 0.0),
            ],
            RunKind::SpinOffset => vec![
                seg(0.2, 0.0, 0.0, 0.0),
                seg(2.0, 0.0, 0.0, 90.0),
                seg(0.5, 0.0, 0.0, 0.0),
                seg(2.5, 0.5, 0.0, 25.0),
                seg(0.4, 0.0, 0.0, 0.0),
            ],
            RunKind::OmniCreep => vec![
                seg(0.2, 0.0, 0.0, 0.0),
                seg(2.0, 0.5, 0.3, 15.0),
                seg(3.0, 0.03, 0.0, 0.0),
                seg(1.0, 0.0, 0.0, 0.0),
                seg(1.5, 0.0, 0.4, 0.0),
                seg(2.0, 0.0, 0.0, 90.0),
                seg(0.3, 0.0, 0.0, 0.0),
            ],
        };
        let path = Path2::integrate(start, &segments, 1.5, 300.0);
        // The hard floors' particulars are drawn per seed, so a held-out seed
        // is a floor, a joint, a coating and a lamp nothing was tuned on.
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xF100_D0E5);
        let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rand::RngExt::random::<f64>(&mut rng);
        let point_at = |t: f64| {
            let p = path.at(t);
            [p[0], p[1]]
        };
        let (lanes, quiet) = match kind {
            RunKind::Straight => {
                let p = path.at(1.6);
                (vec![Lane { point_m: [p[0], p[1]], angle_rad: p[2] + 1.5, width_m: 0.05, reflectance: 0.82 }], vec![])
            }
            RunKind::SpinArc => {
                let p = path.at(0.0);
                (
                    vec![Lane { point_m: [p[0] + 0.2, p[1] - 0.05], angle_rad: 0.3, width_m: 0.05, reflectance: 0.82 }],
                    vec![],
                )
            }
            RunKind::Omni => (
                vec![],
                vec![
                    QuietPatch { center_m: point_at(1.2), radius_m: 0.45, coating: 0.0 },
                    QuietPatch { center_m: point_at(4.3), radius_m: 0.45, coating: 0.0 },
                ],
            ),
            RunKind::Joint => {
                let (j, l) = (path.at(uniform(0.9, 1.4)), path.at(uniform(1.9, 2.4)));
                let joint = Lane {
                    point_m: [j[0], j[1]],
                    angle_rad: j[2] + uniform(1.2, 1.95),
                    width_m: uniform(0.003, 0.006),
                    reflectance: uniform(0.06, 0.16) as f32,
                };
                let lane = Lane {
                    point_m: [l[0], l[1]],
                    angle_rad: l[2] + uniform(1.3, 1.85),
                    width_m: 0.05,
                    reflectance: 0.82,
                };
                (vec![joint, lane], vec![])
            }
            RunKind::SpinOffset => {
                let coat = uniform(0.85, 0.95) as f32;
                (vec![], vec![QuietPatch { center_m: point_at(uniform(4.0, 4.6)), radius_m: 0.4, coating: coat }])
            }
            RunKind::OmniCreep => {
                let coats = [uniform(0.85, 0.95) as f32, uniform(0.85, 0.95) as f32];
                (
                    vec![],
                    vec![
                        QuietPatch { center_m: point_at(uniform(1.0, 1.6)), radius_m: 0.35, coating: coats[0] },
                        QuietPatch { center_m: point_at(uniform(3.2, 4.4)), radius_m: 0.35, coating: coats[1] },
                    ],
                )
            }
        };
        let mut rig_camera_to_robot = floor_mounting(0.15, 1.5);
        if kind == RunKind::SpinOffset {
            let a = uniform(-50.0, 50.0).to_radians();
            rig_camera_to_robot.translation.vector.x = 0.38 * a.cos();
            rig_camera_to_robot.translation.vector.y = 0.38 * a.sin();
        }
        let glossy = matches!(kind, RunKind::SpinOffset | RunKind::OmniCreep);
        let highlight = glossy.then(|| Highlight {
            center_px: [uniform(250.0, 560.0), uniform(180.0, 430.0)],
            sigma_px: uniform(40.0, 90.0),
            amplitude_dn: uniform(20.0, 60.0) as f32,
        });
        let mut true_camera_to_robot = rig_camera_to_robot;
        true_camera_to_robot.translation.vector.z += options.height_error_m;
        FloorRun {
            kind,
            seed,
            camera: floor_camera(),
            binned: options.binned || kind.binned(),
            highlight,
            rig_camera_to_robot,
            true_camera_to_robot,
            texture: FloorTexture {
                seed: seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x5EED,
                lanes,
                quiet,
                grain: if options.plain { 0.0 } else { 1.0 },
            },
            path,
            options,
        }
    }

    /// The rig a user would have: intrinsics and the nominal mounting.
    pub fn rig(&self) -> Rig {
        Rig { camera_to_robot: Some(self.rig_camera_to_robot), ..Rig::from_camera(self.output_camera()) }
    }

    /// The camera as its frames come out: the sensor's, or binned 2×2.
    pub fn output_camera(&self) -> CameraModel {
        if self.binned { binned_camera(&self.camera) } else { self.camera }
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        (self.path.duration_s() * self.options.fps).floor() as usize
    }

    /// Time of frame `k`, nanoseconds (the first frame at 1 s).
    pub fn timestamp_ns(&self, k: usize) -> u64 {
        1_000_000_000 + (k as f64 * 1e9 / self.options.fps).round() as u64
    }

    fn time_s(&self, k: usize) -> f64 {
        k as f64 / self.options.fps
    }

    /// The robot's true pose at every frame.
    pub fn truth(&self) -> Vec<Stamped> {
        (0..self.frame_count())
            .map(|k| {
                let p = self.path.at(self.time_s(k));
                Stamped { timestamp_ns: self.timestamp_ns(k), pose: planar(p[0], p[1], p[2]) }
            })
            .collect()
    }

    /// Where each pixel's ray meets the floor, robot frame (x, y), row-major.
    fn floor_points(&self) -> Vec<[f64; 2]> {
        let t = &self.true_camera_to_robot;
        let (w, h) = (self.camera.width, self.camera.height);
        (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .map(|(u, v)| {
                let (x, y) = self.camera.pixel_to_normalized(u as f64, v as f64);
                let d = t.rotation * Vector3::new(x, y, 1.0);
                let c = t.translation.vector;
                let s = -c.z / d.z;
                [c.x + s * d.x, c.y + s * d.y]
            })
            .collect()
    }

    fn vignetting(&self) -> Vec<f32> {
        let (w, h) = (self.camera.width as f32, self.camera.height as f32);
        let rmax2 = (w * w + h * h) / 4.0;
        (0..self.camera.height)
            .flat_map(|v| (0..self.camera.width).map(move |u| (u, v)))
            .map(|(u, v)| {
                let (dx, dy) = (u as f32 - w / 2.0, v as f32 - h / 2.0);
                1.0 - 0.45 * (dx * dx + dy * dy) / rmax2
            })
            .collect()
    }

    fn dark_level(&self) -> Vec<f32> {
        let w = self.camera.width as i64;
        (0..(self.camera.width * self.camera.height) as i64)
            .map(|i| 6.0 + 3.0 * (lane(hash(self.seed ^ 77, i % w, i / w), 0) - 0.5))
            .collect()
    }

    /// The sensor's values as the camera's 8-bit frame (each 2×2 bin averaged when binned).
    fn to_image(&self, dn: Vec<f32>) -> GrayImage {
        let quantise = |v: f32| v.round().clamp(0.0, 255.0) as u8;
        let out = self.output_camera();
        let px = if self.binned {
            let w = self.camera.width as usize;
            (0..(out.width * out.height) as usize)
                .map(|b| {
                    let i = 2 * (b / out.width as usize) * w + 2 * (b % out.width as usize);
                    quantise(0.25 * (dn[i] + dn[i + 1] + dn[i + w] + dn[i + w + 1]))
                })
                .collect()
        } else {
            dn.into_iter().map(quantise).collect()
        };
        GrayImage::from_raw(out.width, out.height, px).expect("sized")
    }

    /// The dark frame D (lens capped), averaged over 64 frames.
    pub fn dark_frame(&self) -> GrayImage {
        self.to_image(self.averaged(self.dark_level(), 100))
    }

    /// The flat frame F (an even white target), averaged over 64 frames.
    pub fn flat_frame(&self) -> GrayImage {
        let dark = self.dark_level();
        let v = self.vignetting();
        let f = dark.iter().zip(&v).map(|(d, v)| d + 0.8 * GAIN_DN * v).collect();
        self.to_image(self.averaged(f, 101))
    }

    fn averaged(&self, clean: Vec<f32>, stream: u64) -> Vec<f32> {
        if self.options.noiseless {
            return clean;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ (stream << 32));
        clean
            .into_iter()
            .map(|s| {
                let sigma = (READ_NOISE_DN.powi(2) + SHOT_DN * s).sqrt() / 8.0;
                let n: f32 = StandardNormal.sample(&mut rng);
                s + sigma * n
            })
            .collect()
    }

    /// Renders frame `k`: the floor under the moving camera over the exposure,
    /// vignetted, on the dark level, with shot and read noise, 8 bit.
    pub fn render(&self, k: usize, cache: &RenderCache) -> GrayImage {
        let t0 = self.time_s(k);
        let e = self.options.exposure_s;
        // Enough sub-exposures that the blur is a smear, not copies.
        let p0 = self.path.at(t0 - e / 2.0);
        let p1 = self.path.at(t0 + e / 2.0);
        let smear = ((p1[0] - p0[0]).hypot(p1[1] - p0[1]) + 0.3 * (p1[2] - p0[2]).abs()) / 0.0002;
        let samples = (smear.ceil() as usize).clamp(1, 6);
        let poses: Vec<[f64; 4]> = (0..samples)
            .map(|i| {
                let t = t0 + e * ((i as f64 + 0.5) / samples as f64 - 0.5);
                let p = self.path.at(t);
                [p[0], p[1], p[2].cos(), p[2].sin()]
            })
            .collect();
        let w = self.camera.width as usize;
        let mut dn = vec![0f32; cache.floor.len()];
        dn.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
            let mut rng = ChaCha8Rng::seed_from_u64(hash(self.seed ^ 0xF100, k as i64, v as i64));
            for (u, out) in row.iter_mut().enumerate() {
                let i = v * w + u;
                let [x, y] = cache.floor[i];
                let mut acc = 0.0;
                for p in &poses {
                    acc += self.texture.reflectance(p[0] + p[2] * x - p[3] * y, p[1] + p[3] * x + p[2] * y);
                }
                let mut signal = GAIN_DN * cache.vignetting[i] * acc / samples as f32;
                if let Some(&lamp) = cache.highlight.get(i).filter(|&&l| l > 0.2) {
                    let p = &poses[samples / 2];
                    signal += lamp * self.texture.gloss(p[0] + p[2] * x - p[3] * y, p[1] + p[3] * x + p[2] * y);
                }
                let mut value = cache.dark[i] + signal;
                if !self.options.noiseless {
                    let n: f32 = StandardNormal.sample(&mut rng);
                    value += n * (READ_NOISE_DN.powi(2) + SHOT_DN * signal).sqrt();
                }
                *out = value;
            }
        });
        self.to_image(dn)
    }

    /// What rendering every frame shares: per-pixel floor points, vignetting, dark level.
    pub fn cache(&self) -> RenderCache {
        let highlight = self.highlight.map_or_else(Vec::new, |h| {
            let w = self.camera.width as usize;
            (0..(self.camera.width * self.camera.height) as usize)
                .map(|i| {
                    let (du, dv) = ((i % w) as f64 - h.center_px[0], (i / w) as f64 - h.center_px[1]);
                    h.amplitude_dn * (-(du * du + dv * dv) / (2.0 * h.sigma_px * h.sigma_px)).exp() as f32
                })
                .collect()
        });
        RenderCache { floor: self.floor_points(), vignetting: self.vignetting(), dark: self.dark_level(), highlight }
    }

    /// Writes the run as a frame folder: `<timestamp_ns>.png` per frame,
    /// `rig.json`, `dark.png`, `flat.png`, `truth.tum` (TUM) and `truth.json`.
    pub fn write(&self, dir: &Path) -> Result<serde_json::Value> {
        self.write_range(dir, 0..self.frame_count())
    }

    /// [`FloorRun::write`] for the frames in `frames` only (the truth too).
    pub fn write_range(&self, dir: &Path, frames: std::ops::Range<usize>) -> Result<serde_json::Value> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let cache = self.cache();
        let frames = frames.start.min(self.frame_count())..frames.end.min(self.frame_count());
        for k in frames.clone() {
            freightsense::io::image::save_gray(
                &dir.join(format!("{}.png", self.timestamp_ns(k))),
                &self.render(k, &cache),
            )?;
        }
        freightsense::io::image::save_gray(&dir.join("dark.png"), &self.dark_frame())?;
        freightsense::io::image::save_gray(&dir.join("flat.png"), &self.flat_frame())?;
        let truth = self.truth()[frames].to_vec();
        let summary = serde_json::json!({
            "run": self.kind.name(),
            "seed": self.seed,
            "frames": truth.len(),
            "fps_hz": self.options.fps,
            "exposure_s": self.options.exposure_s,
            "height_error_m": self.options.height_error_m,
            "binned": self.binned,
            "true_camera_height_m": self.true_camera_to_robot.translation.vector.z,
        });
        let files = [
            ("rig.json", freightsense::io::json::pretty(&self.rig().to_json())),
            ("truth.tum", write_tum(&truth)),
            ("truth.json", freightsense::io::json::pretty(&summary)),
        ];
        for (name, text) in files {
            let p = dir.join(name);
            std::fs::write(&p, text).map_err(|e| Error::io(&p, e))?;
        }
        Ok(summary)
    }
}

/// Per-pixel constants of a run's renderer.
#[derive(Debug, Clone)]
pub struct RenderCache {
    floor: Vec<[f64; 2]>,
    vignetting: Vec<f32>,
    dark: Vec<f32>,
    /// The lamp's reflection per pixel on a fully glossy floor, DN (empty without one).
    highlight: Vec<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_path_obeys_its_commands() {
        let p = Path2::integrate(
            [0.0, 0.0, 0.0],
            &[DriveSegment { duration_s: 3.0, vx_mps: 1.0, vy_mps: 0.0, omega_dps: 0.0 }],
            1.5,
            300.0,
        );
        // Ramp 2/3 s at 1.5 m/s² (1/3 m), then 1 m/s.
        let end = p.at(3.0);
        assert!((end[0] - (1.0 / 3.0 + (3.0 - 2.0 / 3.0))).abs() < 1e-3, "{end:?}");
        assert!(end[1].abs() < 1e-12 && end[2].abs() < 1e-12);
    }

    #[test]
    fn the_spin_turns_about_the_robot_centre() {
        let run = FloorRun::new(RunKind::SpinArc, 1, FloorRunOptions::default());
        let (a, b) = (run.path.at(0.0), run.path.at(4.6));
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9);
        assert!((b[2] - a[2]).to_degrees() > 360.0, "{}", (b[2] - a[2]).to_degrees());
    }

    #[test]
    fn the_floor_is_low_texture_and_quiet_patches_quieter() {
        let run = FloorRun::new(RunKind::Omni, 3, FloorRunOptions::default());
        let std_at = |c: [f64; 2]| {
            let v: Vec<f32> = (0..4000)
                .map(|i| run.texture.reflectance(c[0] + (i % 64) as f64 * 0.0004, c[1] + (i / 64) as f64 * 0.0004))
                .collect();
            let m = v.iter().sum::<f32>() / v.len() as f32;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f32>() / v.len() as f32).sqrt()
        };
        let quiet = std_at(run.texture.quiet[0].center_m);
        let normal = std_at([5.0, 5.0]);
        assert!(normal < 0.05 && quiet < 0.6 * normal, "normal {normal} quiet {quiet}");
    }
}

/// What the downward odometer made of a generated run.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The run's name.
    pub name: String,
    /// Trajectory figures against the truth.
    pub evaluation: freightsense::vo_odometry::trajectory::Evaluation,
    /// Frames flagged lost.
    pub lost_frames: usize,
    /// The per-frame estimates.
    pub estimates: Vec<freightsense::vo_odometry::FrameEstimate>,
    /// Mean time per frame in the odometer (rendering excluded), seconds.
    pub seconds_per_frame: f64,
    /// Each frame's error against the truth, beside what it stated.
    pub errors: Vec<FrameError>,
}

/// One frame's error against the truth, and its stated 1σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameError {
    /// The frame's tracking state.
    pub tracking: freightsense::vo_odometry::Tracking,
    /// Error of the position relative to the frame's keyframe, metres.
    pub step_position_m: f64,
    /// Error of the heading relative to the keyframe, radians.
    pub step_yaw_rad: f64,
    /// Error of the pose's position, the starts aligned, metres.
    pub position_m: f64,
    /// Error of the heading, the starts aligned, radians.
    pub yaw_rad: f64,
    /// What the frame stated.
    pub sigma: freightsense::vo_odometry::Uncertainty,
}

impl FrameError {
    /// How many stated σ the step is off (the larger of position and heading).
    pub fn step_ratio(&self) -> f64 {
        (self.step_position_m / self.sigma.step_position_m.max(1e-12))
            .max(self.step_yaw_rad / self.sigma.step_yaw_rad.max(1e-12))
    }

    /// How many stated σ the pose is off (the larger of position and heading).
    pub fn pose_ratio(&self) -> f64 {
        (self.position_m / self.sigma.position_m.max(1e-12)).max(self.yaw_rad / self.sigma.yaw_rad.max(1e-12))
    }
}

/// Every frame's error against `truth` (same frames), relative to the frame's
/// keyframe (the last earlier frame that became one) and overall.
pub fn frame_errors(truth: &[Stamped], estimates: &[freightsense::vo_odometry::FrameEstimate]) -> Vec<FrameError> {
    let flat = |p: &Isometry3<f64>| {
        nalgebra::Isometry2::new(
            nalgebra::Vector2::new(p.translation.x, p.translation.y),
            freightsense::vo_odometry::trajectory::yaw(p),
        )
    };
    let t0 = flat(&truth[0].pose);
    let truth2: Vec<_> = truth.iter().map(|t| t0.inverse() * flat(&t.pose)).collect();
    let mut key = 0usize;
    let mut out = Vec::with_capacity(estimates.len());
    for (k, e) in estimates.iter().enumerate() {
        let off = |est: nalgebra::Isometry2<f64>, tru: nalgebra::Isometry2<f64>| {
            let d = tru.inverse() * est;
            (d.translation.vector.norm(), d.rotation.angle().abs())
        };
        let (sp, sr) = off(estimates[key].pose.inverse() * e.pose, truth2[key].inverse() * truth2[k]);
        let (p, r) = off(e.pose, truth2[k]);
        out.push(FrameError {
            tracking: e.tracking,
            step_position_m: sp,
            step_yaw_rad: sr,
            position_m: p,
            yaw_rad: r,
            sigma: e.sigma,
        });
        if e.keyframe {
            key = k;
        }
    }
    out
}

/// Renders `run` in memory and runs the downward odometer over it, with the
/// run's own dark and flat frames.
pub fn run_odometer(run: &FloorRun, params: freightsense::vo_odometry::DownwardParams) -> Result<RunReport> {
    use freightsense::vo_odometry::trajectory::{evaluate, planar};
    let flat = freightsense::vo_odometry::flatfield::FlatField::new(&run.dark_frame(), &run.flat_frame())?;
    let mut odo = freightsense::vo_odometry::DownwardOdometer::new(&run.rig(), flat, params)?;
    let cache = run.cache();
    let mut estimates = Vec::with_capacity(run.frame_count());
    let mut busy = 0.0;
    for k in 0..run.frame_count() {
        let frame = run.render(k, &cache);
        let t0 = std::time::Instant::now();
        estimates.push(odo.process(run.timestamp_ns(k), &frame)?);
        busy += t0.elapsed().as_secs_f64();
    }
    let est: Vec<Stamped> = estimates
        .iter()
        .map(|e| Stamped {
            timestamp_ns: e.timestamp_ns,
            pose: planar(e.pose.translation.x, e.pose.translation.y, e.pose.rotation.angle()),
        })
        .collect();
    let mut name = run.kind.name().to_string();
    if run.options.height_error_m != 0.0 {
        name += &format!(" (height {:+.0} mm)", run.options.height_error_m * 1000.0);
    }
    let truth = run.truth();
    Ok(RunReport {
        name,
        errors: frame_errors(&truth, &estimates),
        evaluation: evaluate(&truth, &est)?,
        lost_frames: estimates.iter().filter(|e| e.tracking == freightsense::vo_odometry::Tracking::Lost).count(),
        seconds_per_frame: busy / estimates.len().max(1) as f64,
        estimates,
    })
}
