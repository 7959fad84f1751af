//! Obstacles around an AGV, seen by its low-mounted depth cameras: boxes,
//! pallets, people-sized cylinders, tables (legs and a top over the band),
//! shelves overhanging the robot's band, thin poles and a beam above it, on
//! a floor with glossy patches that mirror what stands on them and the
//! lamps above (depth below the floor), phantom spots where a highlight
//! fools the stereo matcher (a disparity off by a few pixels), speckle,
//! dark surfaces with missing depth, and the stereo camera's fattening,
//! flying pixels and correlated noise. Truth is the grid of cells the clean
//! sensor saw an obstacle in, or saw the floor in with nothing standing there.

use super::noise::D455Noise;
use super::texture::{hash, unit, value_noise};
use freightsense::camera::CameraModel;
use freightsense::depth::DepthImage;
use freightsense::error::{Error, Result};
use freightsense::io::rig::Rig;
use freightsense::occupancy_grid::{FREE, GridLayout, GridParams, OCCUPIED, UNKNOWN};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::Path;

/// What a part of the scene is, for the truth and for people reading it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartKind {
    /// A carton or crate on the floor.
    Box,
    /// A Euro pallet (0.144 m tall).
    Pallet,
    /// A person-sized cylinder.
    Person,
    /// A table's leg.
    TableLeg,
    /// A table's top, over the floor.
    TableTop,
    /// A shelf's board overhanging into the robot's band.
    Shelf,
    /// The posts a shelf stands on.
    ShelfPost,
    /// A thin pole.
    Pole,
    /// A beam above the robot's band (no obstacle).
    Beam,
}

impl PartKind {
    /// The name in truth.json.
    pub fn name(self) -> &'static str {
        match self {
            PartKind::Box => "box",
            PartKind::Pallet => "pallet",
            PartKind::Person => "person",
            PartKind::TableLeg => "table_leg",
            PartKind::TableTop => "table_top",
            PartKind::Shelf => "shelf",
            PartKind::ShelfPost => "shelf_post",
            PartKind::Pole => "pole",
            PartKind::Beam => "beam",
        }
    }
}

/// A solid, robot-frame metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solid {
    /// A box turned by `yaw_rad` about the vertical.
    Cuboid {
        /// Centre.
        center: [f64; 3],
        /// Half sizes along its own axes.
        half: [f64; 3],
        /// Turn about z.
        yaw_rad: f64,
    },
    /// An upright cylinder from `z[0]` to `z[1]`.
    Cylinder {
        /// Axis position.
        center: [f64; 2],
        /// Radius.
        radius: f64,
        /// Bottom and top.
        z: [f64; 2],
    },
}

impl Solid {
    /// The nearest `t > 0` where `o + t d` enters the solid.
    fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        match *self {
            Solid::Cuboid { center, half, yaw_rad } => {
                let (s, c) = yaw_rad.sin_cos();
                let rel = o - Vector3::from(center);
                let lo = Vector3::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z);
                let ld = Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
                let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
                for a in 0..3 {
                    if ld[a].abs() < 1e-12 {
                        if lo[a].abs() > half[a] {
                            return None;
                        }
                        continue;
                    }
                    let (p, q) = ((-half[a] - lo[a]) / ld[a], (half[a] - lo[a]) / ld[a]);
                    t0 = t0.max(p.min(q));
                    t1 = t1.min(p.max(q));
                }
                (t0 <= t1 && t0 > 1e-9).then_some(t0)
            }
            Solid::Cylinder { center, radius, z } => {
                let (px, py) = (o.x - center[0], o.y - center[1]);
                let mut best: Option<f64> = None;
                let a = d.x * d.x + d.y * d.y;
                if a > 1e-12 {
                    let b = 2.0 * (px * d.x + py * d.y);
                    let cc = px * px + py * py - radius * radius;
                    let disc = b * b - 4.0 * a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / (2.0 * a);
                        let zz = o.z + t * d.z;
                        if t > 1e-9 && zz >= z[0] && zz <= z[1] {
                            best = Some(t);
                        }
                    }
                }
                for cap in z {
                    if d.z.abs() > 1e-12 {
                        let t = (cap - o.z) / d.z;
                        let (x, y) = (px + t * d.x, py + t * d.y);
                        if t > 1e-9 && x * x + y * y <= radius * radius && best.is_none_or(|b| t < b) {
                            best = Some(t);
                        }
                    }
                }
                best
            }
        }
    }

    /// Whether the solid stands over floor point `(x, y)`.
    fn covers(&self, x: f64, y: f64) -> bool {
        match *self {
            Solid::Cuboid { center, half, yaw_rad } => {
                let (s, c) = yaw_rad.sin_cos();
                let (rx, ry) = (x - center[0], y - center[1]);
                (c * rx + s * ry).abs() <= half[0] && (-s * rx + c * ry).abs() <= half[1]
            }
            Solid::Cylinder { center, radius, .. } => (x - center[0]).hypot(y - center[1]) <= radius,
        }
    }

    /// Bottom and top, metres.
    fn z_range(&self) -> [f64; 2] {
        match *self {
            Solid::Cuboid { center, half, .. } => [center[2] - half[2], center[2] + half[2]],
            Solid::Cylinder { z, .. } => z,
        }
    }
}

/// One part of the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    /// What it is.
    pub kind: PartKind,
    /// Its shape and place.
    pub solid: Solid,
    /// A dark surface (black rubber, dark clothes): depth often missing.
    pub dark: bool,
}

/// A depth camera on the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct MountedCamera {
    /// `front`, `rear`, `left`, `right`.
    pub name: String,
    /// Intrinsics (848×480 as the D455's depth stream by default).
    pub camera: CameraModel,
    /// Where it really is.
    pub true_pose: Isometry3<f64>,
    /// Where its rig says it is (off by a mount that moved, when that effect is on).
    pub rig_pose: Isometry3<f64>,
}

/// Which of the real camera's and floor's effects a scene has, and how strong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleEffects {
    /// Glossy floor patches mirroring what stands on them: the fraction of a patch's pixels mirrored.
    pub gloss: f64,
    /// Phantom spots a frame (highlights matched at the wrong disparity).
    pub phantoms: u32,
    /// Fraction of pixels that are speckle (a depth anywhere along the ray).
    pub speckle: f64,
    /// Fraction of a dark surface's pixels without depth.
    pub dark_holes: f64,
    /// The stereo camera's noise, edges and holes.
    pub noise: D455Noise,
    /// How far the real mounting is off the rig's, degrees (tilt and yaw) and metres (height).
    pub mount_error: (f64, f64),
}

/// An obstacle scene.
#[derive(Debug, Clone)]
pub struct ObstacleScene {
    /// Seed.
    pub seed: u64,
    /// The parts.
    pub parts: Vec<Part>,
    /// Glossy floor discs: centre and radius, metres.
    pub gloss_patches: Vec<([f64; 2], f64)>,
    /// The cameras.
    pub cameras: Vec<MountedCamera>,
    /// Effects.
    pub effects: ObstacleEffects,
    /// The ceiling's height, metres.
    pub ceiling_m: f64,
}

/// The splits of the obstacle scenes: seeds and effect ranges the settings
/// were chosen on (`dev`) and ones they were not (`held_out`, wider ranges:
/// lower and higher cameras, steeper tilts, more phantoms and speckle).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstacleSplit {
    /// Seeds 1…, the ranges tuning looked at.
    Dev,
    /// Seeds 1001…, wider ranges, not tuned on.
    HeldOut,
}

impl ObstacleSplit {
    /// `dev` or `held-out`.
    pub fn parse(name: &str) -> Option<ObstacleSplit> {
        match name {
            "dev" => Some(ObstacleSplit::Dev),
            "held-out" | "held_out" => Some(ObstacleSplit::HeldOut),
            _ => None,
        }
    }

    /// The split's first seed.
    pub fn first_seed(self) -> u64 {
        match self {
            ObstacleSplit::Dev => 1,
            ObstacleSplit::HeldOut => 1001,
        }
    }
}

/// The robot's body: nothing is placed within this of its origin, metres.
const CLEAR_RADIUS_M: f64 = 0.9;

fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// Camera `k`'s pose: at `foot` on the robot, `h` up, facing `yaw` and tilted down by `tilt`.
fn camera_pose(foot: [f64; 2], h: f64, yaw: f64, tilt: f64) -> Isometry3<f64> {
    let (sy, cy) = yaw.sin_cos();
    let (st, ct) = tilt.sin_cos();
    let f = Vector3::new(cy * ct, sy * ct, -st);
    let r = Vector3::new(sy, -cy, 0.0);
    let down = f.cross(&r);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[r, down, f]));
    Isometry3::from_parts(Translation3::new(foot[0], foot[1], h), UnitQuaternion::from_rotation_matrix(&rot))
}

impl ObstacleScene {
    /// The scene of `seed` in `split`, with `cameras` cameras (1 front, 2 front
    /// and rear, 4 all sides) of `width`×`height`.
    pub fn sample(seed: u64, split: ObstacleSplit, cameras: usize, width: u32, height: u32) -> ObstacleScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0CC0_9A7C);
        let held = split == ObstacleSplit::HeldOut;
        let (h_lo, h_hi) = if held { (0.15, 0.42) } else { (0.2, 0.35) };
        let tilt_hi = if held { 20.0 } else { 15.0 };
        let sides: [(&str, [f64; 2], f64); 4] = [
            ("front", [0.45, 0.0], 0.0),
            ("rear", [-0.45, 0.0], 180.0),
            ("left", [0.0, 0.3], 90.0),
            ("right", [0.0, -0.3], -90.0),
        ];
        let mount = if held { (0.4, 0.004) } else { (0.2, 0.002) };
        let mut cams = Vec::new();
        let model = super::d455_camera(width, height);
        for (name, foot, yaw) in sides.iter().take(cameras.clamp(1, 4)) {
            let h = uniform(&mut rng, h_lo, h_hi);
            let tilt = uniform(&mut rng, 0.0, tilt_hi);
            let rig_pose = camera_pose(*foot, h, yaw.to_radians(), tilt.to_radians());
            // The real mount is off the rig's by up to the split's error.
            let true_pose = camera_pose(
                *foot,
                h + uniform(&mut rng, -mount.1, mount.1),
                (yaw + uniform(&mut rng, -mount.0, mount.0)).to_radians(),
                (tilt + uniform(&mut rng, -mount.0, mount.0)).to_radians(),
            );
            cams.push(MountedCamera { name: name.to_string(), camera: model, true_pose, rig_pose });
        }
        let mut parts = Vec::new();
        let count = rng.random_range(7..=12);
        let mut placed: Vec<([f64; 2], f64)> = Vec::new();
        for _ in 0..count {
            // A free spot: away from the robot and from what is already placed.
            let mut spot = None;
            for _ in 0..40 {
                let r = uniform(&mut rng, CLEAR_RADIUS_M + 0.3, 3.6);
                let a = uniform(&mut rng, 0.0, std::f64::consts::TAU);
                let c = [r * a.cos(), r * a.sin()];
                if placed.iter().all(|(p, pr)| (p[0] - c[0]).hypot(p[1] - c[1]) > pr + 0.8) {
                    spot = Some(c);
                    break;
                }
            }
            let Some(c) = spot else { continue };
            let yaw = uniform(&mut rng, 0.0, std::f64::consts::PI);
            let kind = rng.random_range(0..7);
            let reach = match kind {
                0 => {
                    let half =
                        [uniform(&mut rng, 0.15, 0.4), uniform(&mut rng, 0.15, 0.4), uniform(&mut rng, 0.1, 0.6)];
                    parts.push(Part {
                        kind: PartKind::Box,
                        solid: Solid::Cuboid { center: [c[0], c[1], half[2]], half, yaw_rad: yaw },
                        dark: rng.random::<f64>() < 0.2,
                    });
                    half[0].hypot(half[1])
                }
                1 => {
                    parts.push(Part {
                        kind: PartKind::Pallet,
                        solid: Solid::Cuboid { center: [c[0], c[1], 0.072], half: [0.6, 0.4, 0.072], yaw_rad: yaw },
                        dark: false,
                    });
                    0.72
                }
                2 => {
                    let r = uniform(&mut rng, 0.15, 0.25);
                    parts.push(Part {
                        kind: PartKind::Person,
                        solid: Solid::Cylinder { center: c, radius: r, z: [0.0, uniform(&mut rng, 1.5, 1.9)] },
                        dark: rng.random::<f64>() < 0.5,
                    });
                    r
                }
                3 => {
                    let (hx, hy, top) =
                        (uniform(&mut rng, 0.4, 0.7), uniform(&mut rng, 0.3, 0.45), uniform(&mut rng, 0.7, 0.8));
                    let (s, co) = yaw.sin_cos();
                    parts.push(Part {
                        kind: PartKind::TableTop,
                        solid: Solid::Cuboid { center: [c[0], c[1], top - 0.015], half: [hx, hy, 0.015], yaw_rad: yaw },
                        dark: false,
                    });
                    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                        let (lx, ly) = (sx * (hx - 0.05), sy * (hy - 0.05));
                        let p = [c[0] + co * lx - s * ly, c[1] + s * lx + co * ly];
                        parts.push(Part {
                            kind: PartKind::TableLeg,
                            solid: Solid::Cuboid {
                                center: [p[0], p[1], (top - 0.03) / 2.0],
                                half: [0.02, 0.02, (top - 0.03) / 2.0],
                                yaw_rad: yaw,
                            },
                            dark: false,
                        });
                    }
                    hx.hypot(hy)
                }
                4 => {
                    // A board at 0.3–0.6 m reaching 0.4 m towards the robot from posts at its back.
                    let (hx, z) = (uniform(&mut rng, 0.5, 0.9), uniform(&mut rng, 0.3, 0.6));
                    let toward = (-c[1]).atan2(-c[0]);
                    let (s, co) = toward.sin_cos();
                    let along = toward + std::f64::consts::FRAC_PI_2;
                    parts.push(Part {
                        kind: PartKind::Shelf,
                        solid: Solid::Cuboid { center: [c[0], c[1], z], half: [0.2, hx, 0.012], yaw_rad: toward },
                        dark: false,
                    });
                    for side in [-1.0, 1.0] {
                        let (bx, by) = (c[0] - 0.17 * co, c[1] - 0.17 * s);
                        let p = [bx + side * (hx - 0.03) * along.cos(), by + side * (hx - 0.03) * along.sin()];
                        parts.push(Part {
                            kind: PartKind::ShelfPost,
                            solid: Solid::Cuboid {
                                center: [p[0], p[1], 1.0],
                                half: [0.025, 0.025, 1.0],
                                yaw_rad: toward,
                            },
                            dark: false,
                        });
                    }
                    hx
                }
                5 => {
                    let r = uniform(&mut rng, 0.01, 0.025);
                    parts.push(Part {
                        kind: PartKind::Pole,
                        solid: Solid::Cylinder { center: c, radius: r, z: [0.0, uniform(&mut rng, 1.0, 2.0)] },
                        dark: false,
                    });
                    0.1
                }
                _ => {
                    let z = uniform(&mut rng, 1.95, 2.3);
                    parts.push(Part {
                        kind: PartKind::Beam,
                        solid: Solid::Cuboid { center: [c[0], c[1], z], half: [1.0, 0.08, 0.08], yaw_rad: yaw },
                        dark: false,
                    });
                    0.3
                }
            };
            placed.push((c, reach));
        }
        let gloss_patches = (0..rng.random_range(1..=3))
            .map(|_| {
                let (r, a) = (uniform(&mut rng, 1.0, 4.0), uniform(&mut rng, 0.0, std::f64::consts::TAU));
                ([r * a.cos(), r * a.sin()], uniform(&mut rng, 0.6, 1.6))
            })
            .collect();
        let mut noise =
            D455Noise::stereo(rng.random_range(1..=3), uniform(&mut rng, 0.3, 0.8), rng.random_range(4..=12));
        noise.dropout = uniform(&mut rng, 0.005, 0.03);
        let effects = ObstacleEffects {
            gloss: uniform(&mut rng, 0.2, if held { 0.8 } else { 0.6 }),
            phantoms: rng.random_range(0..=if held { 8 } else { 5 }),
            speckle: uniform(&mut rng, 0.0003, if held { 0.004 } else { 0.002 }),
            dark_holes: uniform(&mut rng, 0.3, 0.8),
            noise,
            mount_error: mount,
        };
        ObstacleScene { seed, parts, gloss_patches, cameras: cams, effects, ceiling_m: 3.0 }
    }

    /// The first surface along `o + t d` (`t` in units of `d`): distance and what it is
    /// (`Some(k)` part k, `None` floor or ceiling, with `true` for the floor).
    fn first_hit(&self, o: &Vector3<f64>, d: &Vector3<f64>, skip_floor: bool) -> Option<(f64, Hit)> {
        let mut best: Option<(f64, Hit)> = None;
        let mut take = |t: f64, h: Hit| {
            if best.is_none_or(|b| t < b.0) {
                best = Some((t, h));
            }
        };
        if d.z < 0.0 && !skip_floor {
            take(-o.z / d.z, Hit::Floor);
        }
        if d.z > 0.0 {
            take((self.ceiling_m - o.z) / d.z, Hit::Ceiling);
        }
        for (k, p) in self.parts.iter().enumerate() {
            if let Some(t) = p.solid.cast(o, d) {
                take(t, Hit::Part(k));
            }
        }
        best
    }

    fn glossy(&self, x: f64, y: f64) -> bool {
        self.gloss_patches.iter().any(|(c, r)| (x - c[0]).hypot(y - c[1]) < *r)
            && value_noise(x / 0.25, y / 0.25, self.seed ^ 0x6105) < self.effects.gloss
    }

    /// Every camera's clean view, rendered once for all the frames and the truth.
    fn views(&self) -> Vec<View> {
        (0..self.cameras.len()).map(|k| self.clean_view(k)).collect()
    }

    /// Camera `k`'s clean view: per pixel the first surface's z-depth and what it is.
    fn clean_view(&self, k: usize) -> View {
        let cam = &self.cameras[k];
        let (w, h) = (cam.camera.width, cam.camera.height);
        let o = cam.true_pose.translation.vector;
        let rot = cam.true_pose.rotation;
        (0..h)
            .into_par_iter()
            .flat_map_iter(|v| {
                (0..w).map(move |u| {
                    let (x, y) = cam.camera.pixel_to_normalized(u as f64, v as f64);
                    let d = rot * Vector3::new(x, y, 1.0);
                    match self.first_hit(&o, &d, false) {
                        Some((t, hit)) => (t, hit, o + d * t),
                        None => (f64::NAN, Hit::Nothing, o),
                    }
                })
            })
            .collect()
    }

    /// Camera `k`'s depth frame through the sensor model, noise drawn from `frame_seed`.
    pub fn render_depth(&self, k: usize, frame_seed: u64) -> DepthImage {
        self.depth_through(k, &self.clean_view(k), frame_seed)
    }

    /// `frames` depth frames of every camera (noise new each frame, the scene
    /// still) and the truth on `params`' cells, the clean views rendered once.
    pub fn render(&self, frames: usize, params: &GridParams) -> (Vec<Vec<DepthImage>>, TruthGrid) {
        let views = self.views();
        let depths = views
            .iter()
            .enumerate()
            .map(|(k, view)| (0..frames).map(|f| self.depth_through(k, view, f as u64)).collect())
            .collect();
        (depths, self.truth_of(&views, params))
    }

    /// Camera `k`'s clean `view` through the sensor model, noise drawn from `frame_seed`.
    fn depth_through(&self, k: usize, view: &View, frame_seed: u64) -> DepthImage {
        let cam = &self.cameras[k];
        let (w, h) = (cam.camera.width, cam.camera.height);
        let e = &self.effects;
        let s = self.seed ^ frame_seed.wrapping_mul(0x9E37_79B9) ^ (k as u64) << 40;
        let rot = cam.true_pose.rotation;
        // What the sensor matched before its noise: mirror images in the gloss, dark surfaces missing.
        let clean: Vec<f64> = view
            .par_iter()
            .enumerate()
            .map(|(i, &(t, hit, p))| match hit {
                Hit::Floor if self.glossy(p.x, p.y) => {
                    let (u, v) = ((i % w as usize) as f64, (i / w as usize) as f64);
                    let (x, y) = cam.camera.pixel_to_normalized(u, v);
                    let d = rot * Vector3::new(x, y, 1.0);
                    let mirrored = Vector3::new(d.x, d.y, -d.z);
                    match self.first_hit(&p, &mirrored, true) {
                        Some((t2, _)) => t + t2,
                        None => f64::NAN,
                    }
                }
                Hit::Part(j) if self.parts[j].dark && unit(hash(s ^ 0xDA4C, i as i64, 0)) < e.dark_holes => f64::NAN,
                _ => t,
            })
            .collect();
        let mut depth = e.noise.apply_depth(&clean, w, h, Rig::DEFAULT_DEPTH_SCALE, s);
        let mut rng = ChaCha8Rng::seed_from_u64(s ^ 0x5EC);
        let scale = depth.scale;
        // Phantom spots: a highlight on the gloss matched a few pixels of disparity off.
        let fx = cam.camera.fx;
        for _ in 0..e.phantoms {
            for _ in 0..60 {
                let (u, v) = (rng.random_range(0..w) as i64, rng.random_range(0..h) as i64);
                let (t, hit, p) = view[(v * w as i64 + u) as usize];
                if hit != Hit::Floor || !self.gloss_patches.iter().any(|(c, r)| (p.x - c[0]).hypot(p.y - c[1]) < *r) {
                    continue;
                }
                let disparity = 0.095 * fx / t;
                let off = uniform(&mut rng, 1.0, 4.0) * if rng.random::<bool>() { 1.0 } else { -1.0 };
                let f = disparity / (disparity + off).max(0.5);
                let r = rng.random_range(2..=6i64);
                for dv in -r..=r {
                    for du in -r..=r {
                        let (uu, vv) = (u + du, v + dv);
                        if du * du + dv * dv > r * r || uu < 0 || vv < 0 || uu >= w as i64 || vv >= h as i64 {
                            continue;
                        }
                        let i = (vv * w as i64 + uu) as usize;
                        let z = view[i].0 * f * (1.0 + 0.01 * (rng.random::<f64>() - 0.5));
                        depth.data[i] = (z / scale).round().clamp(0.0, 65535.0) as u16;
                    }
                }
                break;
            }
        }
        // Speckle: lone pixels at any depth.
        let n = (e.speckle * (w * h) as f64).round() as usize;
        for _ in 0..n {
            let i = rng.random_range(0..(w * h) as usize);
            depth.data[i] = (uniform(&mut rng, 0.3, 6.0) / scale).round() as u16;
        }
        depth
    }

    /// Camera `k`'s rig: intrinsics, 1 mm depth, `camera_to_robot` as the rig believes it.
    pub fn rig(&self, k: usize) -> Rig {
        Rig { camera_to_robot: Some(self.cameras[k].rig_pose), ..Rig::from_camera(self.cameras[k].camera) }
    }

    /// The truth grid on `params`' layout and band, from the cameras' clean views.
    fn truth_of(&self, views: &[View], params: &GridParams) -> TruthGrid {
        let layout = GridLayout::of(params);
        let n = layout.len();
        let (mut hits, mut seen_floor) = (vec![0u32; n], vec![false; n]);
        for (k, view) in views.iter().enumerate() {
            let rot_inv = self.cameras[k].true_pose.rotation.inverse();
            let o = self.cameras[k].true_pose.translation.vector;
            for &(_, hit, p) in view {
                // Within the sensor's range (z-depth), as the grid is asked to map.
                let z_depth = (rot_inv * (p - o)).z;
                if !(params.min_range_m..=params.max_range_m).contains(&z_depth) {
                    continue;
                }
                let Some(i) = layout.index(p.x, p.y) else { continue };
                match hit {
                    Hit::Floor => seen_floor[i] = true,
                    Hit::Part(_) if p.z >= params.min_height_m && p.z <= params.max_height_m => hits[i] += 1,
                    _ => {}
                }
            }
        }
        let mut labels = vec![UNKNOWN; n];
        let mut hanging = vec![false; n];
        for i in 0..n {
            let lowest = self.lowest_in_band(&layout, i, params);
            if hits[i] > 0 {
                labels[i] = OCCUPIED;
                hanging[i] = lowest.is_some_and(|z| z >= params.hanging_clearance_m);
            } else if seen_floor[i] && lowest.is_none() {
                labels[i] = FREE;
            }
        }
        TruthGrid { layout, labels, hanging, hits }
    }

    /// The lowest in-band point of anything standing over cell `i` (4×4 samples), if any.
    fn lowest_in_band(&self, layout: &GridLayout, i: usize, params: &GridParams) -> Option<f64> {
        let c = layout.center(i);
        let r = layout.resolution_m;
        let mut lowest: Option<f64> = None;
        for p in &self.parts {
            let [z0, z1] = p.solid.z_range();
            if z1 < params.min_height_m || z0 > params.max_height_m {
                continue;
            }
            let over = (0..16).any(|k| {
                let (a, b) = ((k % 4) as f64, (k / 4) as f64);
                p.solid.covers(c[0] + (a - 1.5) / 4.0 * r, c[1] + (b - 1.5) / 4.0 * r)
            });
            if over {
                let z = z0.max(params.min_height_m);
                lowest = Some(lowest.map_or(z, |l: f64| l.min(z)));
            }
        }
        lowest
    }

    /// The scene's truth.json: the truth grid `t` (on `params`' cells), the parts and the cameras.
    pub fn truth_json(&self, t: &TruthGrid, params: &GridParams) -> serde_json::Value {
        let parts: Vec<serde_json::Value> = self
            .parts
            .iter()
            .map(|p| {
                let solid = match p.solid {
                    Solid::Cuboid { center, half, yaw_rad } => serde_json::json!({
                        "shape": "cuboid", "center_m": center, "size_m": half.map(|h| 2.0 * h), "yaw_deg": yaw_rad.to_degrees()
                    }),
                    Solid::Cylinder { center, radius, z } => serde_json::json!({
                        "shape": "cylinder", "center_m": center, "radius_m": radius, "z_m": z
                    }),
                };
                serde_json::json!({"kind": p.kind.name(), "dark": p.dark, "solid": solid})
            })
            .collect();
        serde_json::json!({
            "schema": "freightsense.synth.obstacles.v1",
            "seed": self.seed,
            "resolution_m": t.layout.resolution_m,
            "width": t.layout.width,
            "height": t.layout.height,
            "origin_m": t.layout.origin_m,
            "band_m": [params.min_height_m, params.max_height_m],
            "range_m": [params.min_range_m, params.max_range_m],
            "labels": t.labels,
            "hanging": t.hanging.iter().enumerate().filter(|(_, h)| **h).map(|(i, _)| i).collect::<Vec<_>>(),
            "parts": parts,
            "cameras": self.cameras.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
            "gloss_patches": self.gloss_patches.iter().map(|(c, r)| serde_json::json!({"center_m": c, "radius_m": r})).collect::<Vec<_>>(),
            "effects": {
                "gloss": self.effects.gloss, "phantoms": self.effects.phantoms, "speckle": self.effects.speckle,
                "dark_holes": self.effects.dark_holes, "fatten_px": self.effects.noise.fatten_px,
                "correlated_fraction": self.effects.noise.correlated_fraction,
                "mount_error_deg": self.effects.mount_error.0, "mount_error_m": self.effects.mount_error.1
            }
        })
    }

    /// Writes `frames` frames per camera: with one frame `DIR/<camera>.png`
    /// and `DIR/<camera>.rig.json`; with more, a folder per camera
    /// `DIR/<camera>/` of `<t_ns>.png` at 30 fps with its `rig.json` (a parked
    /// robot, the noise new each frame). And `DIR/truth.json`, which it returns.
    pub fn write(&self, dir: &Path, frames: usize, params: &GridParams) -> Result<serde_json::Value> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let (depths, truth) = self.render(frames.max(1), params);
        for (k, depths) in depths.iter().enumerate() {
            let name = &self.cameras[k].name;
            let rig = freightsense::io::json::pretty(&self.rig(k).to_json());
            if frames <= 1 {
                let p = dir.join(format!("{name}.rig.json"));
                std::fs::write(&p, rig).map_err(|e| Error::io(&p, e))?;
                freightsense::io::image::save_depth(&dir.join(format!("{name}.png")), &depths[0])?;
            } else {
                let sub = dir.join(name);
                std::fs::create_dir_all(&sub).map_err(|e| Error::io(&sub, e))?;
                let p = sub.join("rig.json");
                std::fs::write(&p, rig).map_err(|e| Error::io(&p, e))?;
                for (f, depth) in depths.iter().enumerate() {
                    let t_ns = 1_000_000_000 + f as u64 * 33_333_333;
                    freightsense::io::image::save_depth(&sub.join(format!("{t_ns}.png")), depth)?;
                }
            }
        }
        let json = self.truth_json(&truth, params);
        let p = dir.join("truth.json");
        std::fs::write(&p, json.to_string()).map_err(|e| Error::io(&p, e))?;
        Ok(json)
    }
}

/// A camera's clean view: per pixel the first surface's distance along the
/// ray (in units of its z-depth), what it is, and where.
type View = Vec<(f64, Hit, Vector3<f64>)>;

/// What a pixel's ray met first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hit {
    Floor,
    Ceiling,
    Part(usize),
    Nothing,
}

/// The truth grid: per cell −1 (not seen, or partly covered: not scored), 0
/// free (floor seen, nothing standing), 100 occupied (an obstacle in the band
/// seen in it); and which occupied cells hang (nothing in the band below
/// `hanging_clearance_m`).
#[derive(Debug, Clone, PartialEq)]
pub struct TruthGrid {
    /// The cells.
    pub layout: GridLayout,
    /// −1 / 0 / 100 per cell.
    pub labels: Vec<i8>,
    /// Hanging-obstacle cells.
    pub hanging: Vec<bool>,
    /// Clean rays that ended on an obstacle in the band in each cell.
    pub hits: Vec<u32>,
}

/// A grid scored against the truth, cells summed over scenes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GridScore {
    /// Occupied in both.
    pub true_positive: usize,
    /// Occupied in the grid, free in the truth: phantoms.
    pub false_positive: usize,
    /// Occupied in the truth, not in the grid.
    pub false_negative: usize,
    /// Truth's hanging cells.
    pub hanging: usize,
    /// Of those, occupied in the grid.
    pub hanging_found: usize,
    /// Truth's free cells.
    pub free: usize,
}

impl GridScore {
    /// Scores `data` (−1/0/100 per cell) against `truth` and adds it in.
    pub fn add(&mut self, truth: &TruthGrid, data: &[i8]) {
        for (i, (&t, &d)) in truth.labels.iter().zip(data).enumerate() {
            let occ = d == OCCUPIED;
            match t {
                OCCUPIED => {
                    if occ {
                        self.true_positive += 1;
                    } else {
                        self.false_negative += 1;
                    }
                    if truth.hanging[i] {
                        self.hanging += 1;
                        self.hanging_found += occ as usize;
                    }
                }
                FREE => {
                    self.free += 1;
                    self.false_positive += occ as usize;
                }
                _ => {}
            }
        }
    }

    /// Precision of the occupied cells.
    pub fn precision(&self) -> f64 {
        self.true_positive as f64 / (self.true_positive + self.false_positive).max(1) as f64
    }

    /// Recall of the occupied cells.
    pub fn recall(&self) -> f64 {
        self.true_positive as f64 / (self.true_positive + self.false_negative).max(1) as f64
    }

    /// F1 of the occupied cells.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 { 0.0 } else { 2.0 * p * r / (p + r) }
    }

    /// Recall on the hanging cells.
    pub fn hanging_recall(&self) -> f64 {
        self.hanging_found as f64 / self.hanging.max(1) as f64
    }

    /// Phantom cells as a fraction of the truth's free cells.
    pub fn phantom_fraction(&self) -> f64 {
        self.false_positive as f64 / self.free.max(1) as f64
    }
}
