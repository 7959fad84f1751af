//! A simple textured room seen by an AGV's forward RGB-D camera while it
//! drives: walls with posters and shelving, a tiled floor, a ceiling, a few
//! crates, ray-cast per pixel, with the contract's D455 depth and colour
//! noise. Truth is the robot's pose at every frame.

use super::noise::D455Noise;
use super::odometry::{DriveSegment, Path2};
use super::texture::{hash, unit, value_noise as vnoise};
use freightsense::camera::CameraModel;
use freightsense::depth::DepthImage;
use freightsense::error::{Error, Result};
use freightsense::io::rig::Rig;
use freightsense::vo_odometry::trajectory::{Stamped, planar, write_tum};
use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use std::path::Path;

/// An axis-aligned crate, world metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crate {
    /// Lower corner.
    pub min_m: [f64; 3],
    /// Upper corner.
    pub max_m: [f64; 3],
}

/// The room: `[0, size.x] × [0, size.y] × [0, size.z]`, crates inside.
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    /// Extent, metres.
    pub size_m: [f64; 3],
    /// Crates standing on the floor.
    pub crates: Vec<Crate>,
    /// Texture seed.
    pub seed: u64,
}

/// A number in [0, 1) for lattice cell `(a, b)` of surface `id`, stream `s`.
fn cell(a: i64, b: i64, id: i64, s: u64) -> f64 {
    unit(hash(s ^ (id as u64).wrapping_mul(0x1656_67B1_9E37_79F9), a, b))
}

/// Brightness in [0, 1] of a surface point given in its own 2D coordinates
/// (metres), on surface `id`: noise, and rectangles (posters, labels) in 0.5 m cells.
fn surface_texture(u: f64, v: f64, id: i64, s: u64) -> f64 {
    let mut r = 0.45
        + 0.25 * (vnoise(u / 0.4, v / 0.4, s ^ id as u64) - 0.5)
        + 0.15 * (vnoise(u / 0.05, v / 0.05, s ^ 7 ^ id as u64) - 0.5);
    let c = 0.5;
    let (cx, cy) = ((u / c).floor() as i64, (v / c).floor() as i64);
    if cell(cx, cy, id, s ^ 99) < 0.55 {
        let (fu, fv) = (u / c - cx as f64, v / c - cy as f64);
        let x0 = 0.1 + 0.3 * cell(cx, cy, id, s ^ 1);
        let y0 = 0.1 + 0.3 * cell(cx, cy, id, s ^ 2);
        let x1 = x0 + 0.2 + 0.35 * cell(cx, cy, id, s ^ 3);
        let y1 = y0 + 0.2 + 0.35 * cell(cx, cy, id, s ^ 4);
        if fu > x0 && fu < x1 && fv > y0 && fv < y1 {
            let tone = cell(cx, cy, id, s ^ 5);
            r = 0.1 + 0.8 * tone + 0.08 * (vnoise(u / 0.02, v / 0.02, s ^ 11) - 0.5);
        }
    }
    r.clamp(0.0, 1.0)
}

impl Room {
    /// Where the ray from `o` along `d` first meets the room, with its
    /// brightness: `(distance along d, brightness)`.
    pub fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, f64)> {
        let mut best: Option<(f64, f64)> = None;
        let mut consider = |t: f64, shade: f64| {
            if t > 1e-6 && best.is_none_or(|b| t < b.0) {
                best = Some((t, shade));
            }
        };
        // The room's six faces, seen from inside.
        for axis in 0..3 {
            if d[axis].abs() < 1e-12 {
                continue;
            }
            for (side, plane) in [(0i64, 0.0), (1, self.size_m[axis])] {
                let t = (plane - o[axis]) / d[axis];
                if t <= 0.0 {
                    continue;
                }
                let p = o + d * t;
                let (a, b) = ((axis + 1) % 3, (axis + 2) % 3);
                if p[a] < 0.0 || p[a] > self.size_m[a] || p[b] < 0.0 || p[b] > self.size_m[b] {
                    continue;
                }
                let id = axis as i64 * 2 + side;
                let shade = if axis == 2 && side == 0 {
                    // Floor: 0.6 m tiles with dark joints.
                    let (fu, fv) = ((p.x / 0.6).fract(), (p.y / 0.6).fract());
                    if fu < 0.015 || fv < 0.015 { 0.15 } else { surface_texture(p.x, p.y, id, self.seed) * 0.8 + 0.1 }
                } else {
                    surface_texture(p[a], p[b], id, self.seed)
                };
                consider(t, shade);
            }
        }
        for (k, c) in self.crates.iter().enumerate() {
            // Slab intersection with the box.
            let (mut t0, mut t1, mut hit_axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
            for axis in 0..3 {
                if d[axis].abs() < 1e-12 {
                    if o[axis] < c.min_m[axis] || o[axis] > c.max_m[axis] {
                        t0 = f64::INFINITY;
                    }
                    continue;
                }
                let (a, b) = ((c.min_m[axis] - o[axis]) / d[axis], (c.max_m[axis] - o[axis]) / d[axis]);
                let (near, far) = if a < b { (a, b) } else { (b, a) };
                if near > t0 {
                    t0 = near;
                    hit_axis = axis;
                }
                t1 = t1.min(far);
            }
            if t0 <= t1 && t0 > 0.0 {
                let p = o + d * t0;
                let (a, b) = ((hit_axis + 1) % 3, (hit_axis + 2) % 3);
                consider(t0, surface_texture(p[a], p[b], 10 + k as i64 * 3 + hit_axis as i64, self.seed));
            }
        }
        best
    }
}

/// A drive through the room, seen by the forward camera.
#[derive(Debug, Clone)]
pub struct RoomRun {
    /// Seed.
    pub seed: u64,
    /// The room.
    pub room: Room,
    /// The colour camera (depth registered to it).
    pub camera: CameraModel,
    /// The camera on the robot.
    pub camera_to_robot: Isometry3<f64>,
    /// The robot's path.
    pub path: Path2,
    /// Frames per second.
    pub fps: f64,
    /// Sensor noise.
    pub noise: D455Noise,
}

impl RoomRun {
    /// A 7.6 s drive at 30 fps: 0.6 m/s forward, a standstill, a 90° turn on
    /// the spot, an arc, a standstill; 640×480 D455 colour camera 0.24 m up.
    pub fn new(seed: u64) -> RoomRun {
        let seg = |d, vx, w| DriveSegment { duration_s: d, vx_mps: vx, vy_mps: 0.0, omega_dps: w };
        let segments = [
            seg(0.3, 0.0, 0.0),
            seg(3.0, 0.6, 0.0),
            seg(0.8, 0.0, 0.0),
            seg(2.0, 0.0, 45.0),
            seg(1.2, 0.5, 20.0),
            seg(0.3, 0.0, 0.0),
        ];
        let path = Path2::integrate([1.5, 2.0, 0.15], &segments, 1.0, 120.0);
        let room = Room {
            size_m: [8.0, 6.0, 3.0],
            crates: vec![
                Crate { min_m: [5.2, 3.2, 0.0], max_m: [6.0, 4.0, 0.8] },
                Crate { min_m: [6.5, 1.0, 0.0], max_m: [7.3, 1.6, 1.2] },
                Crate { min_m: [3.5, 4.8, 0.0], max_m: [4.4, 5.6, 0.6] },
            ],
            seed: seed ^ 0xA11,
        };
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]));
        let camera_to_robot =
            Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.24), UnitQuaternion::from_rotation_matrix(&rot));
        RoomRun {
            seed,
            room,
            camera: super::d455_camera(640, 480),
            camera_to_robot,
            path,
            fps: 30.0,
            noise: D455Noise::default(),
        }
    }

    /// The rig: intrinsics, depth scale 1 mm, the mounting.
    pub fn rig(&self) -> Rig {
        Rig { camera_to_robot: Some(self.camera_to_robot), ..Rig::from_camera(self.camera) }
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        (self.path.duration_s() * self.fps).floor() as usize
    }

    /// Time of frame `k`, ns (the first at 1 s).
    pub fn timestamp_ns(&self, k: usize) -> u64 {
        1_000_000_000 + (k as f64 * 1e9 / self.fps).round() as u64
    }

    /// The robot's true pose at every frame.
    pub fn truth(&self) -> Vec<Stamped> {
        (0..self.frame_count())
            .map(|k| {
                let p = self.path.at(k as f64 / self.fps);
                Stamped { timestamp_ns: self.timestamp_ns(k), pose: planar(p[0], p[1], p[2]) }
            })
            .collect()
    }

    /// Frame `k`: colour and depth with sensor noise.
    pub fn render(&self, k: usize) -> (RgbImage, DepthImage) {
        let p = self.path.at(k as f64 / self.fps);
        let cam = planar(p[0], p[1], p[2]) * self.camera_to_robot;
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let o = cam.translation.vector;
        let rows: Vec<(Vec<f64>, Vec<f64>)> = (0..h)
            .into_par_iter()
            .map(|v| {
                let (mut z, mut g) = (vec![f64::NAN; w], vec![0.0; w]);
                for u in 0..w {
                    let ray = self.camera.back_project(u as f64, v as f64, 1.0);
                    let d = cam.rotation * ray.coords;
                    if let Some((t, _)) = self.room.cast(&o, &d) {
                        z[u] = t; // ray has z = 1 in the camera: t is the z-depth
                    }
                    // Colour is the mean of 3×3 samples over the pixel, as a
                    // lens and sensor integrate it: sharp edges do not alias.
                    let mut acc = 0.0;
                    for sy in 0..3 {
                        for sx in 0..3 {
                            let (du, dv) = ((sx as f64 - 1.0) / 3.0, (sy as f64 - 1.0) / 3.0);
                            let ray = self.camera.back_project(u as f64 + du, v as f64 + dv, 1.0);
                            acc += self.room.cast(&o, &(cam.rotation * ray.coords)).map_or(0.0, |h| h.1);
                        }
                    }
                    g[u] = acc / 9.0;
                }
                (z, g)
            })
            .collect();
        let depth_clean: Vec<f64> = rows.iter().flat_map(|r| r.0.iter().copied()).collect();
        let mut rgb = RgbImage::new(w as u32, h as u32);
        for (v, (_, g)) in rows.iter().enumerate() {
            for (u, s) in g.iter().enumerate() {
                let c = (s * 230.0 + 15.0).clamp(0.0, 255.0);
                rgb.put_pixel(u as u32, v as u32, Rgb([c as u8, (c * 0.97) as u8, (c * 0.92) as u8]));
            }
        }
        let seed = self.seed.wrapping_mul(1_000_003).wrapping_add(k as u64);
        let depth = self.noise.apply_depth(&depth_clean, w as u32, h as u32, 0.001, seed);
        (self.noise.apply_rgb(&rgb, seed ^ 0x55), depth)
    }

    /// Writes the run as a frame folder: `<timestamp_ns>.png` colour frames,
    /// `depth/<timestamp_ns>.png` with `depth/depth.txt`, `rig.json`,
    /// `truth.tum`.
    pub fn write(&self, dir: &Path, frames: std::ops::Range<usize>) -> Result<serde_json::Value> {
        let depth_dir = dir.join("depth");
        std::fs::create_dir_all(&depth_dir).map_err(|e| Error::io(&depth_dir, e))?;
        let frames = frames.start.min(self.frame_count())..frames.end.min(self.frame_count());
        let mut index = String::from("# timestamp_s filename\n");
        for k in frames.clone() {
            let t = self.timestamp_ns(k);
            let (rgb, depth) = self.render(k);
            freightsense::io::image::save_rgb(&dir.join(format!("{t}.png")), &rgb)?;
            freightsense::io::image::save_depth(&depth_dir.join(format!("{t}.png")), &depth)?;
            index += &format!("{}.{:09} {t}.png\n", t / 1_000_000_000, t % 1_000_000_000);
        }
        let truth = self.truth()[frames].to_vec();
        let files = [
            (depth_dir.join("depth.txt"), index),
            (dir.join("rig.json"), freightsense::io::json::pretty(&self.rig().to_json())),
            (dir.join("truth.tum"), write_tum(&truth)),
        ];
        for (p, text) in files {
            std::fs::write(&p, text).map_err(|e| Error::io(&p, e))?;
        }
        Ok(serde_json::json!({"run": "room", "seed": self.seed, "frames": truth.len(), "fps_hz": self.fps}))
    }
}

/// What the forward odometer made of a generated room run.
#[derive(Debug, Clone)]
pub struct RoomReport {
    /// Trajectory figures against the truth.
    pub evaluation: freightsense::vo_odometry::trajectory::Evaluation,
    /// Frames flagged lost.
    pub lost_frames: usize,
    /// The per-frame estimates.
    pub estimates: Vec<freightsense::vo_odometry::forward::ForwardEstimate>,
    /// Mean time per frame in the odometer (rendering excluded), seconds.
    pub seconds_per_frame: f64,
    /// Each frame's step error against the truth, with what it stated.
    pub errors: Vec<StepError>,
}

/// One forward frame's error in the camera's motion from its keyframe, and its stated 1σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepError {
    /// The frame's tracking state.
    pub tracking: freightsense::vo_odometry::Tracking,
    /// Rotation error, radians.
    pub rotation_rad: f64,
    /// Translation error, metres.
    pub position_m: f64,
    /// What the frame stated.
    pub sigma: Option<freightsense::vo_odometry::forward::StepUncertainty>,
}

impl StepError {
    /// How many stated σ the step is off (the larger of rotation and translation); `None` without a σ.
    pub fn ratio(&self) -> Option<f64> {
        let s = self.sigma?;
        Some((self.rotation_rad / s.rotation_rad.max(1e-12)).max(self.position_m / s.position_m.max(1e-12)))
    }
}

/// The camera's step errors of `estimates` (robot poses) against `truth`,
/// each relative to the frame's keyframe, as `p_frame = T · p_key` left
/// increments; `camera_to_robot` turns robot poses into the camera's.
pub fn step_errors(
    truth: &[Stamped],
    estimates: &[freightsense::vo_odometry::forward::ForwardEstimate],
    camera_to_robot: &Isometry3<f64>,
) -> Vec<StepError> {
    let camera = |robot: &Isometry3<f64>| robot * camera_to_robot;
    let mut key = 0usize;
    let mut out = Vec::with_capacity(estimates.len());
    for (k, e) in estimates.iter().enumerate() {
        let motion = |a: &Isometry3<f64>, b: &Isometry3<f64>| camera(b).inverse() * camera(a);
        let t_est = motion(&estimates[key].pose, &e.pose);
        let t_true = motion(&truth[key].pose, &truth[k].pose);
        let d = t_est * t_true.inverse();
        out.push(StepError {
            tracking: e.tracking,
            rotation_rad: d.rotation.angle(),
            position_m: d.translation.vector.norm(),
            sigma: e.sigma,
        });
        if e.keyframe {
            key = k;
        }
    }
    out
}

/// Renders `run` in memory and runs the forward odometer over it.
pub fn run_forward(run: &RoomRun, params: freightsense::vo_odometry::forward::ForwardParams) -> Result<RoomReport> {
    use freightsense::vo_odometry::forward::ForwardOdometer;
    let mut odo = ForwardOdometer::new(&run.rig(), params)?;
    let mut estimates = Vec::with_capacity(run.frame_count());
    let mut busy = 0.0;
    for k in 0..run.frame_count() {
        let (rgb, depth) = run.render(k);
        let t0 = std::time::Instant::now();
        let grey = image::DynamicImage::ImageRgb8(rgb).to_luma8();
        // The generator renders colour and depth at the same instant.
        estimates.push(odo.process(run.timestamp_ns(k), &grey, &depth, run.timestamp_ns(k))?);
        busy += t0.elapsed().as_secs_f64();
    }
    let est: Vec<Stamped> = estimates.iter().map(|e| Stamped { timestamp_ns: e.timestamp_ns, pose: e.pose }).collect();
    let truth = run.truth();
    let camera_to_robot = run.rig().camera_to_robot.unwrap_or_else(Isometry3::identity);
    Ok(RoomReport {
        evaluation: freightsense::vo_odometry::trajectory::evaluate(&truth, &est)?,
        errors: step_errors(&truth, &estimates, &camera_to_robot),
        lost_frames: estimates.iter().filter(|e| e.tracking == freightsense::vo_odometry::Tracking::Lost).count(),
        seconds_per_frame: busy / estimates.len().max(1) as f64,
        estimates,
    })
}
