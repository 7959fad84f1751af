//! Orchard baskets on a monorail transporter's trailer, seen by a D455 in
//! front of it, 0.75–0.95 m above the loading platform and tilted down at
//! it (45° as in the paper, also 30° and 60°).
//!
//! Standard baskets (490 × 350 × 260 mm) stand in rows on the platform,
//! empty or filled with oranges to the brim, one or two layers high; loose
//! oranges lie in free slots. Each visible top object gets a detection as a
//! detector would give it: the box of its visible pixels, jittered by a few
//! pixels, now and then a loose one. Some scenes are "sloped": the platform
//! is tilted against the mounting the rig file states, as when the camera
//! was knocked or the trailer frame twisted, so only a fitted plane measures
//! them right.

use super::noise::D455Noise;
use super::render::{Hit, Rendered, Scene, ray_box, ray_plane_z, ray_sphere, rect_outline, render};
use freightsense::camera::CameraModel;
use freightsense::error::{Error, Result};
use freightsense::height_layers::{Detection, LayerCounts};
use freightsense::io::rig::Rig;
use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde_json::{Value, json};
use std::path::Path;

/// Outer size of a standard basket: long, short, height, metres.
pub const BASKET_M: [f64; 3] = [0.49, 0.35, 0.26];
const WALL_M: f64 = 0.015;
const BOTTOM_M: f64 = 0.012;
const DECK_X: [f64; 2] = [-0.05, 2.25];
const DECK_HALF_WIDTH: f64 = 0.6;
const GROUND_Z: f64 = -0.65;
const ROW_PITCH: f64 = 0.37;
const COLUMN_Y: [f64; 2] = [0.255, -0.255];
/// Farther than this the D455 gives no depth (and the generator no hit).
const MAX_RANGE_M: f64 = 10.0;

/// One basket: where it stands, whether it is full, its oranges.
#[derive(Debug, Clone, PartialEq)]
pub struct Basket {
    /// Centre of its footprint on the platform, metres.
    pub center_xy_m: [f64; 2],
    /// Direction of its long side, degrees from platform `+x`.
    pub yaw_deg: f64,
    /// Height of its bottom above the platform: 0 on the first layer, one
    /// basket height on the second.
    pub base_z_m: f64,
    /// Filled with oranges to the brim.
    pub full: bool,
    /// Oranges on top of the fill, centre and radius in the basket frame.
    pub oranges: Vec<([f64; 3], f64)>,
    /// Plastic colour.
    pub color: [f64; 3],
    /// Top of the fill below the oranges, basket frame (origin at the box's
    /// centre), metres.
    pub fill_top_m: f64,
}

impl Basket {
    /// Height of its rim above the platform, metres.
    pub fn top_m(&self) -> f64 {
        self.base_z_m + BASKET_M[2]
    }

    /// The layer it stands on, counted from 1.
    pub fn layer(&self) -> u32 {
        (self.base_z_m / BASKET_M[2]).round() as u32 + 1
    }

    /// Its frame: origin at the centre of the outer box, x along the long side.
    fn frame(&self) -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(self.center_xy_m[0], self.center_xy_m[1], self.base_z_m + BASKET_M[2] / 2.0),
            Vector3::z() * self.yaw_deg.to_radians(),
        )
    }

    /// Points along the middle of the rim, platform frame.
    fn rim_samples(&self) -> Vec<Point3<f64>> {
        let f = self.frame();
        let (a, b, z) = (BASKET_M[0] / 2.0 - WALL_M / 2.0, BASKET_M[1] / 2.0 - WALL_M / 2.0, BASKET_M[2] / 2.0);
        rect_outline(a, b, 24).into_iter().map(|(x, y)| f * Point3::new(x, y, z)).collect()
    }
}

/// A loose orange on the platform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LooseOrange {
    /// Centre, platform frame, metres.
    pub center_m: [f64; 3],
    /// Radius, metres.
    pub radius_m: f64,
}

impl LooseOrange {
    fn samples(&self) -> Vec<Point3<f64>> {
        let c = Point3::from(self.center_m);
        let r = self.radius_m;
        let mut out = vec![c + Vector3::z() * r];
        for k in 0..4 {
            let phi = k as f64 * std::f64::consts::FRAC_PI_2;
            out.push(c + Vector3::new(0.5 * r * phi.cos(), 0.5 * r * phi.sin(), 0.866 * r));
        }
        out
    }
}

/// What a trailer scene is sampled from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrailerOptions {
    /// Image width (1280 as the paper's D455).
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Fraction of scenes whose platform is tilted 2–6° against the rig's mounting.
    pub sloped_fraction: f64,
    /// Fraction of scenes with the camera at 30° or 60° instead of 45°.
    pub other_pitch_fraction: f64,
    /// The camera's pitch below the horizontal, degrees, ±1.5° (instead of
    /// the 45° / 30° / 60° mix).
    pub pitch_deg: Option<f64>,
    /// Range of a sloped platform's tilt against the rig, degrees.
    pub slope_range_deg: (f64, f64),
    /// Fraction of first-layer baskets that are full.
    pub full_fraction: f64,
    /// Where a full basket's fruit tops are, relative to its rim, metres.
    pub fill_top_m: (f64, f64),
    /// Largest gap between neighbouring fruit of a full basket, metres
    /// (0: packed); each basket draws its own in `[0, this)`.
    pub fruit_gap_m: f64,
    /// One target on the centre line below the camera, its centre at a
    /// horizontal distance in this range (metres), one or two layers, loose
    /// oranges beside, instead of a loaded trailer.
    pub single_target_m: Option<(f64, f64)>,
}

impl Default for TrailerOptions {
    fn default() -> Self {
        TrailerOptions {
            width: 1280,
            height: 720,
            sloped_fraction: 0.2,
            other_pitch_fraction: 0.3,
            pitch_deg: None,
            slope_range_deg: (2.0, 6.0),
            full_fraction: 0.75,
            fill_top_m: (-0.01, 0.01),
            fruit_gap_m: 0.0,
            single_target_m: None,
        }
    }
}

/// A loaded trailer and the camera that sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct TrailerScene {
    /// The seed it was sampled from.
    pub seed: u64,
    /// Intrinsics.
    pub camera: CameraModel,
    /// The true mounting over the platform (origin below the camera).
    pub camera_to_platform: Isometry3<f64>,
    /// The mounting the rig file states (differs from the truth when sloped).
    pub rig_camera_to_platform: Isometry3<f64>,
    /// Camera pitch below the horizontal, degrees.
    pub pitch_deg: f64,
    /// Tilt of the true platform against the rig's, degrees (0 = not sloped).
    pub slope_deg: f64,
    /// Every basket on the trailer, lower layers included.
    pub baskets: Vec<Basket>,
    /// Loose oranges.
    pub oranges: Vec<LooseOrange>,
}

/// A visible top object with its exact pixel box, the truth a detector learns.
#[derive(Debug, Clone, PartialEq)]
pub struct VisibleObject {
    /// `basket`, `fullbasket` or `orange`.
    pub class: &'static str,
    /// `[x1, y1, x2, y2]`: the edges of its visible pixels.
    pub bbox_px: [f64; 4],
    /// The object's top above the true platform, metres.
    pub height_m: f64,
    /// Its layer, counted from 1.
    pub layer: u32,
    /// Horizontal distance of its top's centre from the point below the camera, metres.
    pub distance_m: f64,
}

/// A detection with the truth behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthDetection {
    /// What the detector reports.
    pub detection: Detection,
    /// The object's top above the true platform, metres.
    pub height_m: f64,
    /// Its layer, counted from 1.
    pub layer: u32,
    /// Horizontal distance of its top's centre from the point below the camera, metres.
    pub distance_m: f64,
}

/// The true load of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadTruth {
    /// Baskets per layer, hidden ones included.
    pub baskets_per_layer: Vec<u32>,
    /// Full baskets per layer.
    pub full_per_layer: Vec<u32>,
    /// Full baskets × basket volume, cubic metres.
    pub load_volume_m3: f64,
}

fn object_id_basket(k: usize) -> u32 {
    k as u32 + 1
}

fn object_id_orange(k: usize) -> u32 {
    1000 + k as u32
}

fn shade(color: [f64; 3], normal: &Vector3<f64>) -> [f64; 3] {
    let light = Vector3::new(-0.3, 0.2, 0.93).normalize();
    let k = 0.45 + 0.55 * normal.dot(&light).max(0.0);
    color.map(|c| c * k)
}

/// Keeps the nearer of `best` and a new hit.
fn take(best: &mut Option<Hit>, t: f64, rgb: [f64; 3], id: u32) {
    if best.is_none_or(|b| t < b.t) {
        *best = Some(Hit { t, rgb, id });
    }
}

/// One slot's contents as the layout is planned.
#[derive(Debug, Clone, PartialEq)]
enum BasketPlacement {
    Basket(Basket),
    Orange(LooseOrange),
}

impl TrailerScene {
    fn empty(seed: u64, opts: &TrailerOptions, rng: &mut ChaCha8Rng) -> TrailerScene {
        let camera = super::d455_camera(opts.width, opts.height);
        let mix = if rng.random::<f64>() < opts.other_pitch_fraction {
            if rng.random::<bool>() { 30.0 } else { 60.0 }
        } else {
            45.0
        };
        let pitch_deg: f64 = opts.pitch_deg.unwrap_or(mix) + rng.random_range(-1.5..1.5);
        let h0 = rng.random_range(0.75..0.95);
        let p = pitch_deg.to_radians();
        // Optical axes in platform coordinates: looking along +x, tilted down.
        let z_cam = Vector3::new(p.cos(), 0.0, -p.sin());
        let x_cam = Vector3::new(0.0, -1.0, 0.0);
        let y_cam = z_cam.cross(&x_cam);
        let level = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_cam, y_cam, z_cam]));
        let wobble = Rotation3::from_euler_angles(
            rng.random_range(-1.5f64..1.5).to_radians(),
            0.0,
            rng.random_range(-2.0f64..2.0).to_radians(),
        );
        let rot = wobble * level;
        let camera_to_platform = Isometry3::from_parts(
            Translation3::new(rng.random_range(-0.02..0.02), rng.random_range(-0.03..0.03), h0),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        let sloped = rng.random::<f64>() < opts.sloped_fraction;
        let slope_deg: f64 =
            if sloped { rng.random_range(opts.slope_range_deg.0..opts.slope_range_deg.1) } else { 0.0 };
        let axis_angle = rng.random_range(0.0..std::f64::consts::TAU);
        let err = UnitQuaternion::from_axis_angle(
            &Unit::new_normalize(Vector3::new(axis_angle.cos(), axis_angle.sin(), 0.0)),
            slope_deg.to_radians(),
        );
        // The rig a user has is the truth seen through the tilt: a nominal,
        // level mounting while the platform actually tilts under the camera.
        let rig_camera_to_platform = Isometry3::from_parts(Translation3::identity(), err) * camera_to_platform;
        TrailerScene {
            seed,
            camera,
            camera_to_platform,
            rig_camera_to_platform,
            pitch_deg,
            slope_deg,
            baskets: Vec::new(),
            oranges: Vec::new(),
        }
    }

    /// Samples a scene from `seed`: every top object is in view and at least
    /// 60 % visible, so that a single frame holds the whole load.
    pub fn sample(seed: u64, opts: &TrailerOptions) -> TrailerScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut scene = TrailerScene::empty(seed, opts, &mut rng);
        if let Some(range) = opts.single_target_m {
            scene.place_single_target(&mut rng, opts, range);
            return scene;
        }
        let x_front = rng.random_range(0.03..0.15);
        for row in (0..5).rev() {
            for &y in &COLUMN_Y {
                let options =
                    scene.slot_options(&mut rng, opts, x_front + BASKET_M[1] / 2.0 + row as f64 * ROW_PITCH, y);
                for option in options {
                    let mut trial = scene.clone();
                    trial.place(&option);
                    if trial.all_tops_visible() {
                        scene = trial;
                        break;
                    }
                }
            }
        }
        scene
    }

    /// A loading run: the frames after each basket or orange is put on the
    /// trailer, first layer back to front, then the second. Later baskets may
    /// hide earlier ones (only the one just placed must be visible), as they
    /// do on a real trailer.
    pub fn loading_sequence(seed: u64, opts: &TrailerOptions) -> Vec<TrailerScene> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut scene = TrailerScene::empty(seed, opts, &mut rng);
        // Always the paper's mounting: the run is about what gets hidden.
        scene = TrailerScene { pitch_deg: 45.0, slope_deg: 0.0, ..scene };
        let x_front = rng.random_range(0.03..0.15);
        let mut plan: Vec<Vec<BasketPlacement>> = Vec::new();
        for row in (0..5).rev() {
            for &y in &COLUMN_Y {
                let options =
                    scene.slot_options(&mut rng, opts, x_front + BASKET_M[1] / 2.0 + row as f64 * ROW_PITCH, y);
                // The first option whose objects are each visible when placed.
                plan.push(options.into_iter().next().unwrap_or_default());
            }
        }
        let mut frames = Vec::new();
        for layer in 1..=2u32 {
            for slot in &plan {
                for p in slot {
                    let on_layer = match p {
                        BasketPlacement::Basket(b) => b.layer() == layer,
                        BasketPlacement::Orange(_) => layer == 1,
                    };
                    if !on_layer {
                        continue;
                    }
                    let mut trial = scene.clone();
                    trial.place(std::slice::from_ref(p));
                    let just_placed = match p {
                        BasketPlacement::Basket(_) => {
                            trial.top_visible(&trial.baskets.last().expect("placed").rim_samples())
                        }
                        BasketPlacement::Orange(o) => trial.top_visible(&o.samples()),
                    };
                    let supported = match p {
                        BasketPlacement::Basket(b) if b.layer() == 2 => {
                            scene.baskets.iter().any(|l| l.layer() == 1 && l.center_xy_m == b.center_xy_m)
                        }
                        _ => true,
                    };
                    if just_placed && supported {
                        scene = trial;
                        frames.push(scene.clone());
                    }
                }
            }
        }
        frames
    }

    /// One basket (or a stack of two) on the centre line, its centre at a
    /// horizontal distance in `range` from the point below the camera, and
    /// one to three loose oranges beside it; the first draw whose top is in
    /// view (at most 20 tries, then the last).
    fn place_single_target(&mut self, rng: &mut ChaCha8Rng, opts: &TrailerOptions, range: (f64, f64)) {
        let foot = self.camera_to_platform.translation.vector;
        let fwd = self.camera_to_platform.rotation * Vector3::z();
        let fwd = Vector3::new(fwd.x, fwd.y, 0.0).normalize();
        let side = Vector3::new(-fwd.y, fwd.x, 0.0);
        let empty = self.clone();
        for _ in 0..20 {
            *self = empty.clone();
            let d = rng.random_range(range.0..range.1);
            let c = foot + fwd * d;
            let full = rng.random::<f64>() < opts.full_fraction.max(0.5);
            let mut lower = self.basket(rng, opts, c.x, c.y, 0.0, full);
            lower.yaw_deg = fwd.y.atan2(fwd.x).to_degrees() + 90.0 + rng.random_range(-4.0..4.0);
            self.baskets.push(lower.clone());
            if full && rng.random::<bool>() {
                let upper_full = rng.random::<f64>() < 0.7;
                let mut upper = self.basket(rng, opts, c.x, c.y, BASKET_M[2], upper_full);
                upper.center_xy_m = lower.center_xy_m;
                upper.yaw_deg = lower.yaw_deg + rng.random_range(-1.5..1.5);
                self.baskets.push(upper);
            }
            for _ in 0..rng.random_range(1..=3) {
                let r = rng.random_range(0.034..0.042);
                let s = if rng.random::<bool>() { 1.0 } else { -1.0 } * rng.random_range(0.26..0.4);
                let p = c + side * s + fwd * rng.random_range(-0.15..0.15);
                self.oranges.push(LooseOrange { center_m: [p.x, p.y, r], radius_m: r });
            }
            let top = self.baskets.len() - 1;
            if self.top_visible(&self.baskets[top].rim_samples()) {
                return;
            }
        }
    }

    /// A basket at `(x, y)`, its bottom at `base_z_m`, empty or full.
    fn basket(&self, rng: &mut ChaCha8Rng, opts: &TrailerOptions, x: f64, y: f64, base_z_m: f64, full: bool) -> Basket {
        let colors = [[40.0, 140.0, 70.0], [30.0, 90.0, 170.0], [190.0, 50.0, 40.0], [60.0, 60.0, 65.0]];
        let mut b = Basket {
            center_xy_m: [x + rng.random_range(-0.015..0.015), y + rng.random_range(-0.02..0.02)],
            yaw_deg: 90.0 + rng.random_range(-4.0..4.0),
            base_z_m,
            full,
            oranges: Vec::new(),
            color: colors[rng.random_range(0..colors.len())],
            fill_top_m: BASKET_M[2] / 2.0 - 0.045,
        };
        if full {
            let r_mean = rng.random_range(0.036..0.041);
            let gap = if opts.fruit_gap_m > 0.0 { rng.random_range(0.0..opts.fruit_gap_m) } else { 0.0 };
            let (ia, ib) = (BASKET_M[0] / 2.0 - WALL_M, BASKET_M[1] / 2.0 - WALL_M);
            let pitch = 2.0 * r_mean + gap;
            let (na, nb) = (((2.0 * ia / pitch).floor() as i32).max(1), ((2.0 * ib / pitch).floor() as i32).max(1));
            let (lo, hi) = opts.fill_top_m;
            let mut tops = 0.0;
            for i in 0..na {
                for j in 0..nb {
                    let r = r_mean * rng.random_range(0.93..1.07);
                    let cx = -ia + (i as f64 + 0.5) * 2.0 * ia / na as f64 + rng.random_range(-0.004..0.004);
                    let cy = -ib + (j as f64 + 0.5) * 2.0 * ib / nb as f64 + rng.random_range(-0.004..0.004);
                    // Each orange's top within the fill range of the rim.
                    let top = BASKET_M[2] / 2.0 + rng.random_range(lo..hi);
                    tops += top;
                    b.oranges.push(([cx.clamp(-ia + r, ia - r), cy.clamp(-ib + r, ib - r), top - r], r));
                }
            }
            if gap > 0.0 {
                // Between spaced fruit the camera sees the layer below.
                b.fill_top_m = tops / (na * nb) as f64 - 1.6 * r_mean;
            }
        }
        b
    }

    /// What a slot may hold, most loaded first; an empty slot is always last.
    fn slot_options(&self, rng: &mut ChaCha8Rng, opts: &TrailerOptions, x: f64, y: f64) -> Vec<Vec<BasketPlacement>> {
        let basket = |base_z_m: f64, full: bool, rng: &mut ChaCha8Rng| self.basket(rng, opts, x, y, base_z_m, full);
        let u: f64 = rng.random();
        let mut out = Vec::new();
        if u < 0.72 {
            let full = rng.random::<f64>() < opts.full_fraction;
            let lower = basket(0.0, full, rng);
            if full && rng.random::<f64>() < 0.4 {
                let upper_full = rng.random::<f64>() < 0.7;
                let mut upper = basket(BASKET_M[2], upper_full, rng);
                // A stacked basket sits square on the one below.
                upper.center_xy_m = lower.center_xy_m;
                upper.yaw_deg = lower.yaw_deg + rng.random_range(-1.5..1.5);
                out.push(vec![BasketPlacement::Basket(lower.clone()), BasketPlacement::Basket(upper)]);
            }
            out.push(vec![BasketPlacement::Basket(lower)]);
        } else if u < 0.88 {
            let n = rng.random_range(1..=2);
            let oranges = (0..n)
                .map(|_| {
                    let r = rng.random_range(0.034..0.042);
                    BasketPlacement::Orange(LooseOrange {
                        center_m: [x + rng.random_range(-0.1..0.1), y + rng.random_range(-0.15..0.15), r],
                        radius_m: r,
                    })
                })
                .collect();
            out.push(oranges);
        }
        out.push(Vec::new());
        out
    }

    fn place(&mut self, placements: &[BasketPlacement]) {
        for p in placements {
            match p {
                BasketPlacement::Basket(b) => self.baskets.push(b.clone()),
                BasketPlacement::Orange(o) => self.oranges.push(*o),
            }
        }
    }

    /// True when no basket stands on `k`.
    fn is_top(&self, k: usize) -> bool {
        let b = &self.baskets[k];
        !self.baskets.iter().any(|o| o.layer() == b.layer() + 1 && o.center_xy_m == b.center_xy_m)
    }

    fn all_tops_visible(&self) -> bool {
        (0..self.baskets.len()).filter(|&k| self.is_top(k)).all(|k| self.top_visible(&self.baskets[k].rim_samples()))
            && self.oranges.iter().all(|o| self.top_visible(&o.samples()))
    }

    /// At least 60 % of `samples` are in the image and not hidden.
    fn top_visible(&self, samples: &[Point3<f64>]) -> bool {
        let to_cam = self.camera_to_platform.inverse();
        let origin = Point3::from(self.camera_to_platform.translation.vector);
        let seen = samples
            .iter()
            .filter(|p| {
                let c = to_cam * *p;
                let Some(px) = self.camera.project(&c) else { return false };
                let inside = px.x > 2.0
                    && px.y > 2.0
                    && px.x < self.camera.width as f64 - 3.0
                    && px.y < self.camera.height as f64 - 3.0;
                let dir = self.camera_to_platform.rotation * (c.coords / c.z);
                inside && self.hit(&origin, &dir).is_some_and(|h| (h.t - c.z).abs() < 0.004)
            })
            .count();
        seen as f64 >= 0.6 * samples.len() as f64
    }

    /// The rig a user has for this mounting (the stated, not the true, mounting).
    pub fn rig(&self) -> Rig {
        Rig::over_platform(self.camera, self.rig_camera_to_platform)
    }

    /// The true load, hidden baskets included.
    pub fn load_truth(&self) -> LoadTruth {
        let mut counts = LayerCounts { baskets: vec![0u32; 2], full: vec![0u32; 2] };
        for b in &self.baskets {
            let l = b.layer() as usize - 1;
            counts.baskets[l] += 1;
            counts.full[l] += b.full as u32;
        }
        let volume = counts.volume_m3(BASKET_M.iter().product::<f64>());
        let (baskets, full) = counts.per_layer();
        LoadTruth { baskets_per_layer: baskets, full_per_layer: full, load_volume_m3: volume }
    }

    /// Renders the scene through the noise model, with the clean rendering
    /// (for its object ids).
    pub fn render(&self, noise: &D455Noise) -> (RgbImage, freightsense::depth::DepthImage, Rendered) {
        let clean = render(self, &self.camera, &self.camera_to_platform);
        let depth = noise.apply_depth(&clean.depth, self.camera.width, self.camera.height, 0.001, self.seed ^ 0xD455);
        let rgb = noise.apply_rgb(&clean.rgb, self.seed ^ 0xC0105);
        (rgb, depth, clean)
    }

    /// Every visible top object of the clean rendering: its class and the
    /// exact box of its pixels (edges, so the last pixel's right side), the
    /// labels a detector is trained on. An orange counts when at least half
    /// of it is in view.
    pub fn visible_objects(&self, clean: &Rendered) -> Vec<VisibleObject> {
        let w = self.camera.width;
        let bbox_of = |id: u32| {
            let mut bb = [u32::MAX, u32::MAX, 0, 0];
            let mut n = 0usize;
            for (i, _) in clean.ids.iter().enumerate().filter(|(_, v)| **v == id) {
                let (u, v) = (i as u32 % w, i as u32 / w);
                bb = [bb[0].min(u), bb[1].min(v), bb[2].max(u), bb[3].max(v)];
                n += 1;
            }
            (n > 30).then_some([bb[0] as f64, bb[1] as f64, bb[2] as f64 + 1.0, bb[3] as f64 + 1.0])
        };
        let foot = self.camera_to_platform.translation.vector;
        let mut objects: Vec<(u32, &'static str, f64, u32, [f64; 2])> = Vec::new();
        for (k, b) in self.baskets.iter().enumerate() {
            if self.is_top(k) && self.top_visible(&b.rim_samples()) {
                let class = if b.full { "fullbasket" } else { "basket" };
                objects.push((object_id_basket(k), class, b.top_m(), b.layer(), b.center_xy_m));
            }
        }
        let to_cam = self.camera_to_platform.inverse();
        let pixels_of = |id: u32| clean.ids.iter().filter(|&&v| v == id).count() as f64;
        for (k, o) in self.oranges.iter().enumerate() {
            let c = to_cam * Point3::from(o.center_m);
            let disc_px = std::f64::consts::PI * (self.camera.fx * o.radius_m / c.z).powi(2);
            if self.top_visible(&o.samples()) && pixels_of(object_id_orange(k)) >= 0.5 * disc_px {
                objects.push((object_id_orange(k), "orange", 2.0 * o.radius_m, 1, [o.center_m[0], o.center_m[1]]));
            }
        }
        objects
            .into_iter()
            .filter_map(|(id, class, height_m, layer, xy)| {
                Some(VisibleObject {
                    class,
                    bbox_px: bbox_of(id)?,
                    height_m,
                    layer,
                    distance_m: ((xy[0] - foot.x).powi(2) + (xy[1] - foot.y).powi(2)).sqrt(),
                })
            })
            .collect()
    }

    /// Detections of every visible top object ([`Self::visible_objects`]) as
    /// a detector would give them: each side jittered by a few pixels
    /// (σ 2.5 px, less on small objects), one in eight grown loose by 5–12 %
    /// a side.
    pub fn detections(&self, clean: &Rendered) -> Vec<TruthDetection> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0xDE7EC7);
        let (w, h) = (self.camera.width, self.camera.height);
        let mut out = Vec::new();
        for object in self.visible_objects(clean) {
            let mut bbox = object.bbox_px;
            // A detector's box is off by a few pixels, less on a small object.
            let sigma = 2.5f64.min(0.08 * (bbox[2] - bbox[0]).min(bbox[3] - bbox[1]));
            for c in &mut bbox {
                let n: f64 = rng.sample(StandardNormal);
                *c += (sigma * n).clamp(-3.0 * sigma, 3.0 * sigma);
            }
            if rng.random::<f64>() < 0.125 {
                let (bw, bh) = (bbox[2] - bbox[0], bbox[3] - bbox[1]);
                let grow = [rng.random_range(0.05..0.12), rng.random_range(0.05..0.12)];
                bbox = [bbox[0] - grow[0] * bw, bbox[1] - grow[1] * bh, bbox[2] + grow[0] * bw, bbox[3] + grow[1] * bh];
            }
            let bbox = [
                bbox[0].clamp(0.0, w as f64),
                bbox[1].clamp(0.0, h as f64),
                bbox[2].clamp(0.0, w as f64),
                bbox[3].clamp(0.0, h as f64),
            ];
            let score = (0.97 - rng.random_range(0.0..0.3f64)).clamp(0.3, 1.0);
            out.push(TruthDetection {
                detection: Detection {
                    class: object.class.to_string(),
                    score: Some((score * 1000.0).round() / 1000.0),
                    bbox_px: bbox,
                },
                height_m: object.height_m,
                layer: object.layer,
                distance_m: object.distance_m,
            });
        }
        out
    }

    /// Ground truth as the `*.truth.json` object.
    pub fn truth_json(&self, detections: &[TruthDetection]) -> Value {
        let load = self.load_truth();
        let platform_to_camera = self.camera_to_platform.inverse();
        json!({
            "schema": "freightsense.synth-trailer.truth.v1",
            "seed": self.seed,
            "pitch_deg": self.pitch_deg,
            "slope_deg": self.slope_deg,
            "camera_height_m": self.camera_to_platform.translation.vector.z,
            "camera_to_platform": freightsense::io::rig::isometry_to_rows(&self.camera_to_platform),
            "platform_normal_camera": (platform_to_camera.rotation * Vector3::z()).as_slice(),
            "detections": detections.iter().map(|d| json!({
                "class": d.detection.class,
                "bbox_px": d.detection.bbox_px,
                "height_m": d.height_m,
                "layer": d.layer,
                "distance_m": d.distance_m,
            })).collect::<Vec<_>>(),
            "baskets_per_layer": load.baskets_per_layer,
            "full_baskets_per_layer": load.full_per_layer,
            "load_volume_m3": load.load_volume_m3,
        })
    }

    /// Writes `NAME.depth.png`, `NAME.rgb.png`, `NAME.rig.json`,
    /// `NAME.detections.json` and `NAME.truth.json` into `dir`.
    pub fn write(&self, dir: &Path, name: &str, noise: &D455Noise) -> Result<Value> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let (rgb, depth, clean) = self.render(noise);
        let dets = self.detections(&clean);
        freightsense::io::image::save_rgb(&dir.join(format!("{name}.rgb.png")), &rgb)?;
        freightsense::io::image::save_depth(&dir.join(format!("{name}.depth.png")), &depth)?;
        let write_json = |file: String, v: &Value| -> Result<()> {
            let p = dir.join(file);
            std::fs::write(&p, freightsense::io::json::pretty(v)).map_err(|e| Error::io(&p, e))
        };
        write_json(format!("{name}.rig.json"), &self.rig().to_json())?;
        let det_json = json!({
            "detections": dets.iter().map(|d| freightsense::io::json::value_of(&d.detection)).collect::<Vec<_>>()
        });
        write_json(format!("{name}.detections.json"), &det_json)?;
        let truth = self.truth_json(&dets);
        write_json(format!("{name}.truth.json"), &truth)?;
        Ok(truth)
    }

    fn deck_color(&self, x: f64, y: f64) -> [f64; 3] {
        // Planks across the trailer, with grain.
        let plank = ((x / 0.12).floor() as i64).rem_euclid(7) as f64;
        let grain = ((x * 400.0).sin() * 0.5 + (y * 37.0 + plank).sin() * 0.5) * 6.0;
        if (x / 0.12).fract().abs() < 0.04 {
            return [60.0, 48.0, 36.0];
        }
        [150.0 + plank * 3.0 + grain, 118.0 + plank * 2.0 + grain, 84.0 + grain]
    }
}

impl Scene for TrailerScene {
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let half = Vector3::new(BASKET_M[0] / 2.0, BASKET_M[1] / 2.0, BASKET_M[2] / 2.0);
        for (k, b) in self.baskets.iter().enumerate() {
            let to_local = b.frame().inverse();
            let o = to_local * origin;
            let d = to_local.rotation * dir;
            let Some((t_box, _)) = ray_box(&o, &d, &(half + Vector3::repeat(0.001))) else {
                continue;
            };
            if best.is_some_and(|h| h.t < t_box) {
                continue;
            }
            let from_local = b.frame().rotation;
            let part = |center: Vector3<f64>, half: Vector3<f64>, best: &mut Option<Hit>, color: [f64; 3]| {
                if let Some((t, n)) = ray_box(&(o - center), &d, &half) {
                    take(best, t, shade(color, &(from_local * n)), object_id_basket(k));
                }
            };
            let (a, s, z) = (half.x, half.y, half.z);
            part(Vector3::new(0.0, 0.0, -z + BOTTOM_M / 2.0), Vector3::new(a, s, BOTTOM_M / 2.0), &mut best, b.color);
            for sign in [-1.0, 1.0] {
                part(
                    Vector3::new(sign * (a - WALL_M / 2.0), 0.0, 0.0),
                    Vector3::new(WALL_M / 2.0, s, z),
                    &mut best,
                    b.color,
                );
                part(
                    Vector3::new(0.0, sign * (s - WALL_M / 2.0), 0.0),
                    Vector3::new(a, WALL_M / 2.0, z),
                    &mut best,
                    b.color,
                );
            }
            if b.full {
                let orange = [232.0, 128.0, 24.0];
                let fill_top = b.fill_top_m;
                part(
                    Vector3::new(0.0, 0.0, (-z + BOTTOM_M + fill_top) / 2.0),
                    Vector3::new(a - WALL_M, s - WALL_M, (fill_top - (-z + BOTTOM_M)) / 2.0),
                    &mut best,
                    [170.0, 90.0, 20.0],
                );
                for (c, r) in &b.oranges {
                    if let Some((t, n)) = ray_sphere(&o, &d, &Point3::from(*c), *r) {
                        take(&mut best, t, shade(orange, &(from_local * n)), object_id_basket(k));
                    }
                }
            }
        }
        for (k, orange) in self.oranges.iter().enumerate() {
            if let Some((t, n)) = ray_sphere(origin, dir, &Point3::from(orange.center_m), orange.radius_m) {
                take(&mut best, t, shade([236.0, 132.0, 28.0], &n), object_id_orange(k));
            }
        }
        if best.is_some() {
            return best;
        }
        if let Some(t) = ray_plane_z(origin, dir, 0.0) {
            let p = origin + dir * t;
            if (DECK_X[0]..DECK_X[1]).contains(&p.x) && p.y.abs() < DECK_HALF_WIDTH {
                return Some(Hit { t, rgb: shade(self.deck_color(p.x, p.y), &Vector3::z()), id: 0 });
            }
        }
        ray_plane_z(origin, dir, GROUND_Z).filter(|t| t * dir.norm() < MAX_RANGE_M).map(|t| Hit {
            t,
            rgb: [92.0, 104.0, 60.0],
            id: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_deterministic_and_loaded() {
        let opts = TrailerOptions { width: 640, height: 360, ..Default::default() };
        let a = TrailerScene::sample(3, &opts);
        assert_eq!(a, TrailerScene::sample(3, &opts));
        assert!(!a.baskets.is_empty());
        for b in a.baskets.iter().filter(|b| b.layer() == 2) {
            let below = a.baskets.iter().find(|l| l.layer() == 1 && l.center_xy_m == b.center_xy_m).unwrap();
            assert!(below.full, "a second-layer basket stands on a full one");
        }
        let h = a.camera_to_platform.translation.vector.z;
        assert!((0.75..0.95).contains(&h));
    }

    #[test]
    fn a_clean_render_puts_a_basket_rim_at_its_height() {
        let opts = TrailerOptions {
            width: 640,
            height: 360,
            sloped_fraction: 0.0,
            other_pitch_fraction: 0.0,
            ..Default::default()
        };
        let scene = TrailerScene::sample(5, &opts);
        let (_, depth, clean) = scene.render(&D455Noise::none());
        let to_cam = scene.camera_to_platform.inverse();
        let mut checked = 0;
        for (k, b) in scene.baskets.iter().enumerate().filter(|(k, _)| scene.is_top(*k)) {
            for p in b.rim_samples() {
                let c = to_cam * p;
                let Some(px) = scene.camera.project(&c) else { continue };
                let (u, v) = (px.x.round() as u32, px.y.round() as u32);
                if u >= 640 || v >= 360 || clean.ids[(v * 640 + u) as usize] != object_id_basket(k) {
                    continue;
                }
                let z = depth.metres(u, v).unwrap();
                let q = scene.camera_to_platform * scene.camera.back_project(u as f64, v as f64, z);
                assert!((q.z - b.top_m()).abs() < 0.006, "rim at {} vs {}", q.z, b.top_m());
                checked += 1;
            }
        }
        assert!(checked > 20, "{checked}");
    }

    #[test]
    fn a_single_target_stands_on_the_centre_line_with_oranges_beside_it() {
        let opts = TrailerOptions { width: 640, height: 360, single_target_m: Some((0.2, 1.8)), ..Default::default() };
        for seed in 0..6 {
            let scene = TrailerScene::sample(seed, &opts);
            assert!((1..=2).contains(&scene.baskets.len()), "seed {seed}: {} baskets", scene.baskets.len());
            assert!(scene.baskets.iter().all(|b| b.center_xy_m == scene.baskets[0].center_xy_m), "one stack");
            assert!((1..=3).contains(&scene.oranges.len()), "seed {seed}");
        }
    }
}
