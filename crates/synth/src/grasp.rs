//! Grasping scenes: cuboids and standing and lying cylinders of several
//! sizes on a conveyor belt, under a camera 0.5–0.9 m up, some touching a
//! neighbour, their tops printed or plain; and `grasp` measured on them.

use super::boxes::{BoxScene, BoxSceneOptions, BoxSpec, colored_cloud, write_scene};
use super::eval::{BoxSplit, percentile};
use super::render::{Hit, Scene, ray_box, ray_plane_z, render};
use super::sensor::SensorModel;
use super::texture::{hash, unit, value_noise};
use freightsense::camera::CameraModel;
use freightsense::cloud_obb::filter::transform_crop;
use freightsense::depth::DepthImage;
use freightsense::error::Result;
use freightsense::geometry::{P2, angle_diff_deg, wrap_yaw_deg};
use freightsense::grasp::gripper::{GripperTable, Shape};
use freightsense::grasp::{Axis, GraspObject, GraspParams, find_grasps};
use freightsense::io::rig::Rig;
use image::RgbImage;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::path::Path;

/// One object on the belt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solid {
    /// A box.
    Cuboid(BoxSpec),
    /// A cylinder on its end.
    Standing {
        /// Axis position on the belt, metres.
        center_xy_m: [f64; 2],
        /// Diameter, metres.
        diameter_m: f64,
        /// Height, metres.
        height_m: f64,
    },
    /// A cylinder on its side.
    Lying {
        /// Middle of the axis projected on the belt, metres.
        center_xy_m: [f64; 2],
        /// The axis direction, degrees from platform `+x`.
        yaw_deg: f64,
        /// Diameter, metres.
        diameter_m: f64,
        /// Length, metres.
        length_m: f64,
    },
}

/// A solid and its print.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    /// The geometry.
    pub solid: Solid,
    /// Printed (labels, bands, lettering) or one plain colour.
    pub textured: bool,
    /// Seed of its colours.
    pub seed: u64,
}

impl Solid {
    /// The shape `grasp` must report.
    pub fn shape(&self) -> Shape {
        match self {
            Solid::Cuboid(_) => Shape::Cuboid,
            _ => Shape::Cylinder,
        }
    }

    /// The cylinder's axis; `None` for a cuboid.
    pub fn axis(&self) -> Option<Axis> {
        match self {
            Solid::Cuboid(_) => None,
            Solid::Standing { .. } => Some(Axis::Vertical),
            Solid::Lying { .. } => Some(Axis::Horizontal),
        }
    }

    /// Centre of the top (a lying cylinder: the middle of its top line), metres.
    pub fn top_center_m(&self) -> [f64; 3] {
        match *self {
            Solid::Cuboid(b) => b.top_center_m(),
            Solid::Standing { center_xy_m: c, height_m, .. } => [c[0], c[1], height_m],
            Solid::Lying { center_xy_m: c, diameter_m, .. } => [c[0], c[1], diameter_m],
        }
    }

    /// Footprint centre on the belt, metres.
    fn center_xy(&self) -> P2 {
        let c = self.top_center_m();
        P2::new(c[0], c[1])
    }

    /// Points around the footprint's outline.
    fn outline(&self, n: usize) -> Vec<P2> {
        let rect = |c: [f64; 2], yaw: f64, a: f64, b: f64| {
            let (co, si) = (yaw.to_radians().cos(), yaw.to_radians().sin());
            super::render::rect_outline(a / 2.0, b / 2.0, n)
                .into_iter()
                .map(|(x, y)| P2::new(c[0] + co * x - si * y, c[1] + si * x + co * y))
                .collect()
        };
        match *self {
            Solid::Cuboid(b) => rect(b.center_xy_m, b.yaw_deg, b.size_m[0], b.size_m[1]),
            Solid::Standing { center_xy_m: c, diameter_m, .. } => (0..n)
                .map(|k| {
                    let a = k as f64 / n as f64 * std::f64::consts::TAU;
                    P2::new(c[0] + diameter_m / 2.0 * a.cos(), c[1] + diameter_m / 2.0 * a.sin())
                })
                .collect(),
            Solid::Lying { center_xy_m, yaw_deg, diameter_m, length_m } => {
                rect(center_xy_m, yaw_deg, length_m, diameter_m)
            }
        }
    }

    /// True when the footprint holds `p`.
    fn holds(&self, p: &P2) -> bool {
        let in_rect = |c: [f64; 2], yaw: f64, a: f64, b: f64| {
            let d = p - P2::new(c[0], c[1]);
            let (co, si) = (yaw.to_radians().cos(), yaw.to_radians().sin());
            (d.x * co + d.y * si).abs() <= a / 2.0 && (-d.x * si + d.y * co).abs() <= b / 2.0
        };
        match *self {
            Solid::Cuboid(b) => in_rect(b.center_xy_m, b.yaw_deg, b.size_m[0], b.size_m[1]),
            Solid::Standing { center_xy_m: c, diameter_m, .. } => (p - P2::new(c[0], c[1])).norm() <= diameter_m / 2.0,
            Solid::Lying { center_xy_m, yaw_deg, diameter_m, length_m } => {
                in_rect(center_xy_m, yaw_deg, length_m, diameter_m)
            }
        }
    }

    /// Moved by `d` on the belt.
    fn shifted(&self, d: P2) -> Solid {
        let mv = |c: [f64; 2]| [c[0] + d.x, c[1] + d.y];
        match *self {
            Solid::Cuboid(b) => Solid::Cuboid(BoxSpec { center_xy_m: mv(b.center_xy_m), ..b }),
            Solid::Standing { center_xy_m, diameter_m, height_m } => {
                Solid::Standing { center_xy_m: mv(center_xy_m), diameter_m, height_m }
            }
            Solid::Lying { center_xy_m, yaw_deg, diameter_m, length_m } => {
                Solid::Lying { center_xy_m: mv(center_xy_m), yaw_deg, diameter_m, length_m }
            }
        }
    }

    /// Overlaps `other` on the belt.
    fn overlaps(&self, other: &Solid) -> bool {
        self.outline(96).iter().any(|p| other.holds(p)) || other.outline(96).iter().any(|p| self.holds(p))
    }

    /// Top height, metres.
    fn height_m(&self) -> f64 {
        self.top_center_m()[2]
    }

    /// Corners of its bounding box, for the in-view check.
    fn bounds(&self) -> Vec<Point3<f64>> {
        let h = self.height_m();
        self.outline(16).iter().flat_map(|p| [Point3::new(p.x, p.y, 0.0), Point3::new(p.x, p.y, h)]).collect()
    }

    /// The nearest hit of a ray and its outward normal.
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<(f64, Vector3<f64>, Vector3<f64>)> {
        match *self {
            Solid::Cuboid(b) => {
                let frame = Isometry3::new(
                    Vector3::new(b.center_xy_m[0], b.center_xy_m[1], b.size_m[2] / 2.0),
                    Vector3::z() * b.yaw_deg.to_radians(),
                );
                let (o, d) = (frame.inverse() * origin, frame.inverse_transform_vector(dir));
                let half = Vector3::new(b.size_m[0] / 2.0, b.size_m[1] / 2.0, b.size_m[2] / 2.0);
                ray_box(&o, &d, &half).map(|(t, n)| (t, frame.rotation * n, (o + d * t).coords))
            }
            Solid::Standing { center_xy_m: c, diameter_m, height_m } => {
                let o = Vector3::new(origin.x - c[0], origin.y - c[1], origin.z);
                standing_hit(&o, dir, diameter_m / 2.0, height_m).map(|(t, n)| (t, n, o + dir * t))
            }
            Solid::Lying { center_xy_m: c, yaw_deg, diameter_m, length_m } => {
                let frame =
                    Isometry3::new(Vector3::new(c[0], c[1], diameter_m / 2.0), Vector3::z() * yaw_deg.to_radians());
                let (o, d) = (frame.inverse() * origin, frame.inverse_transform_vector(dir));
                lying_hit(&o.coords, &d, diameter_m / 2.0, length_m / 2.0)
                    .map(|(t, n)| (t, frame.rotation * n, o.coords + d * t))
            }
        }
    }
}

/// A ray (from `o`, relative to the axis' foot) against a standing cylinder
/// of radius `r` and height `h`: its side and its top.
fn standing_hit(o: &Vector3<f64>, d: &Vector3<f64>, r: f64, h: f64) -> Option<(f64, Vector3<f64>)> {
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let (a, b, c) = (d.x * d.x + d.y * d.y, o.x * d.x + o.y * d.y, o.x * o.x + o.y * o.y - r * r);
    if a > 1e-15 && b * b - a * c >= 0.0 {
        let t = (-b - (b * b - a * c).sqrt()) / a;
        let z = o.z + t * d.z;
        if t > 0.0 && (0.0..=h).contains(&z) {
            let p = o + d * t;
            best = Some((t, Vector3::new(p.x, p.y, 0.0) / r));
        }
    }
    if d.z.abs() > 1e-15 {
        let t = (h - o.z) / d.z;
        let p = o + d * t;
        if t > 0.0 && p.x * p.x + p.y * p.y <= r * r && best.is_none_or(|(b, _)| t < b) {
            best = Some((t, Vector3::z()));
        }
    }
    best
}

/// A ray (in the cylinder's frame: axis along x through the origin) against
/// a lying cylinder of radius `r` and half length `half`: its side and ends.
fn lying_hit(o: &Vector3<f64>, d: &Vector3<f64>, r: f64, half: f64) -> Option<(f64, Vector3<f64>)> {
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let (a, b, c) = (d.y * d.y + d.z * d.z, o.y * d.y + o.z * d.z, o.y * o.y + o.z * o.z - r * r);
    if a > 1e-15 && b * b - a * c >= 0.0 {
        let t = (-b - (b * b - a * c).sqrt()) / a;
        let p = o + d * t;
        if t > 0.0 && p.x.abs() <= half {
            best = Some((t, Vector3::new(0.0, p.y, p.z) / r));
        }
    }
    if d.x.abs() > 1e-15 {
        for side in [-1.0, 1.0] {
            let t = (side * half - o.x) / d.x;
            let p = o + d * t;
            if t > 0.0 && p.y * p.y + p.z * p.z <= r * r && best.is_none_or(|(b, _)| t < b) {
                best = Some((t, Vector3::x() * side));
            }
        }
    }
    best
}

/// A grasping scene: the camera over the belt and the objects on it.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspScene {
    /// The seed it was sampled from.
    pub seed: u64,
    /// Intrinsics.
    pub camera: CameraModel,
    /// The mounting.
    pub camera_to_platform: Isometry3<f64>,
    /// The objects.
    pub objects: Vec<Object>,
}

/// Where the seeds of grasping scenes start: the box split's first seed plus this.
pub const GRASP_SEED_OFFSET: u64 = 9_000;

/// Half the belt's width, metres: past it the floor.
const BELT_HALF_M: f64 = 0.35;

impl GraspScene {
    /// The scene of `seed`: the camera 0.5–0.9 m over the belt (tilted in
    /// `opts.tilted_fraction` of the scenes), one to five objects, a third
    /// placed against a neighbour (0–3 mm apart; two cuboids that touch
    /// differ in height by 2 cm at least, as equal ones are one top), half
    /// printed.
    pub fn sample(seed: u64, opts: &BoxSceneOptions) -> GraspScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6A25);
        let (mounted, look) = BoxScene::mounted(seed, &mut rng, opts, 0.5..0.9);
        let mut scene = GraspScene {
            seed,
            camera: mounted.camera,
            camera_to_platform: mounted.camera_to_platform,
            objects: Vec::new(),
        };
        let count = rng.random_range(1..=5usize);
        let mut tries = 0;
        while scene.objects.len() < count && tries < 400 {
            tries += 1;
            let solid = sample_solid(&mut rng);
            let touch = !scene.objects.is_empty() && rng.random::<f64>() < 0.33;
            let placed = if touch {
                let k = rng.random_range(0..scene.objects.len());
                against(&scene.objects[k].solid, solid, &mut rng)
            } else {
                let spread = 0.12 + 0.1 * (0.9 - scene.camera_to_platform.translation.vector.z).abs();
                let at =
                    P2::new(look.x + rng.random_range(-spread..spread), look.y + rng.random_range(-spread..spread));
                Some(solid.shifted(at - solid.center_xy()))
            };
            let Some(s) = placed else { continue };
            let clear = scene.objects.iter().all(|o| !o.solid.overlaps(&s));
            let equal_tops = scene.objects.iter().any(|o| {
                matches!((o.solid, s), (Solid::Cuboid(_), Solid::Cuboid(_)))
                    && (o.solid.height_m() - s.height_m()).abs() < 0.02
                    && near(&o.solid, &s, 0.01)
            });
            if clear && !equal_tops && scene.in_view(&s) {
                scene.objects.push(Object { solid: s, textured: rng.random::<f64>() < 0.5, seed: rng.random() });
            }
        }
        scene
    }

    /// True when every corner of the solid's bounds is in the image, 20 px in.
    fn in_view(&self, s: &Solid) -> bool {
        let to_cam = self.camera_to_platform.inverse();
        s.bounds().iter().all(|p| {
            self.camera.project(&(to_cam * p)).is_some_and(|px| {
                px.x > 20.0
                    && px.y > 20.0
                    && px.x < self.camera.width as f64 - 20.0
                    && px.y < self.camera.height as f64 - 20.0
            })
        })
    }

    /// The rig of the scene's camera.
    pub fn rig(&self) -> Rig {
        Rig::over_platform(self.camera, self.camera_to_platform)
    }

    /// The ground truth, `freightsense.synth-grasp.truth.v1`.
    pub fn truth_json(&self) -> serde_json::Value {
        json!({
            "schema": "freightsense.synth-grasp.truth.v1",
            "seed": self.seed,
            "objects": self.objects.iter().map(|o| {
                let (yaw, diameter, length, size) = match o.solid {
                    Solid::Cuboid(b) => (Some(wrap_yaw_deg(b.yaw_deg)), None, None, b.size_m),
                    Solid::Standing { diameter_m, height_m, .. } => (None, Some(diameter_m), None, [diameter_m, diameter_m, height_m]),
                    Solid::Lying { yaw_deg, diameter_m, length_m, .. } => (Some(wrap_yaw_deg(yaw_deg)), Some(diameter_m), Some(length_m), [length_m, diameter_m, diameter_m]),
                };
                json!({
                    "shape": o.solid.shape(),
                    "axis": o.solid.axis(),
                    "center_m": o.solid.top_center_m(),
                    "size_m": size,
                    "yaw_deg": yaw,
                    "diameter_m": diameter,
                    "length_m": length,
                    "textured": o.textured,
                })
            }).collect::<Vec<_>>(),
        })
    }

    /// Renders the scene through a camera's effects: colour and depth.
    pub fn render_through(&self, model: &SensorModel) -> (RgbImage, DepthImage) {
        let clean = render(self, &self.camera, &self.camera_to_platform);
        // The threshold filter cuts between the belt and the floor.
        let axis = self.camera_to_platform.rotation * Vector3::z();
        let belt = -self.camera_to_platform.translation.vector.z / axis.z;
        let cut_m = model.range_cut.map(|c| belt + 0.05 + c * 0.5);
        model.apply(clean, &self.camera, self.seed, cut_m)
    }

    /// Writes `NAME.rgb.png`, `NAME.depth.png`, `NAME.ply` (every
    /// `model.decimation`-th pixel, camera frame, with colour),
    /// `NAME.rig.json` and `NAME.truth.json` into `dir`.
    pub fn write(&self, dir: &Path, name: &str, model: &SensorModel) -> Result<()> {
        let (rgb, depth) = self.render_through(model);
        let comment = format!("freightsense synth grasp seed {} (camera optical frame, metres)", self.seed);
        write_scene(dir, name, (&rgb, &depth, &self.camera), model.decimation, &comment, self.rig(), self.truth_json())
    }

    /// The colour of object `k` at `local` (its own frame) with normal `n` (platform frame).
    fn color(&self, k: usize, local: &Vector3<f64>, n: &Vector3<f64>) -> [f64; 3] {
        let o = &self.objects[k];
        let hue = |i: i64| unit(hash(o.seed, i, 0));
        let base = [60.0 + 170.0 * hue(1), 60.0 + 170.0 * hue(2), 60.0 + 170.0 * hue(3)];
        let c = if o.textured {
            // A label and bands of print, in the object's own coordinates.
            let band = ((local.x * 60.0 + local.y * 25.0).sin() * 0.5 + 0.5) > 0.8;
            let letters =
                hash(o.seed, (local.x * 400.0).floor() as i64, (local.y * 400.0).floor() as i64).is_multiple_of(7);
            if band {
                base.map(|v| v * 0.7)
            } else if letters {
                base.map(|v| v * 0.35 + 20.0)
            } else {
                base.map(|v| v * (0.9 + 0.2 * value_noise(local.x * 120.0, local.y * 120.0, o.seed)))
            }
        } else {
            base
        };
        // The overhead light.
        let shade = 0.55 + 0.45 * n.z.max(0.0);
        c.map(|v| v * shade)
    }
}

impl Scene for GraspScene {
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (k, o) in self.objects.iter().enumerate() {
            if let Some((t, n, local)) = o.solid.hit(origin, dir)
                && best.is_none_or(|h| t < h.t)
            {
                best = Some(Hit { t, rgb: self.color(k, &local, &n), id: k as u32 + 1 });
            }
        }
        if best.is_some() {
            return best;
        }
        if let Some(t) = ray_plane_z(origin, dir, 0.0) {
            let p = origin + dir * t;
            if p.y.abs() < BELT_HALF_M {
                // Dark rubber with a fine weave, light enough for the stereo matcher.
                let weave = value_noise(p.x * 900.0, p.y * 900.0, 0xBE17) * 22.0;
                return Some(Hit { t, rgb: [78.0 + weave, 84.0 + weave, 80.0 + weave], id: 0 });
            }
        }
        ray_plane_z(origin, dir, -0.7).map(|t| Hit { t, rgb: [120.0, 118.0, 112.0], id: 0 })
    }
}

/// A random solid at the origin.
fn sample_solid(rng: &mut ChaCha8Rng) -> Solid {
    let yaw = rng.random_range(-90.0..90.0);
    match rng.random_range(0..10u32) {
        0..=3 => {
            let long = rng.random_range(0.04..0.16);
            let short = rng.random_range(0.03..long / 1.05f64).max(0.03);
            let height = rng.random_range(0.02..0.15);
            Solid::Cuboid(BoxSpec::plain([0.0, 0.0], yaw, [long.max(short), short, height], rng.random()))
        }
        4..=6 => Solid::Standing {
            center_xy_m: [0.0, 0.0],
            diameter_m: rng.random_range(0.03..0.12),
            height_m: rng.random_range(0.03..0.2),
        },
        _ => {
            let diameter_m: f64 = rng.random_range(0.03..0.09);
            let length_m = rng.random_range((1.3 * diameter_m).max(0.06)..0.22);
            Solid::Lying { center_xy_m: [0.0, 0.0], yaw_deg: yaw, diameter_m, length_m }
        }
    }
}

/// `solid` moved against `fixed` from a random side, 0–3 mm apart.
fn against(fixed: &Solid, solid: Solid, rng: &mut ChaCha8Rng) -> Option<Solid> {
    let a = rng.random_range(0.0..std::f64::consts::TAU);
    let dir = P2::new(a.cos(), a.sin());
    let gap = rng.random_range(0.0..0.003);
    let from = fixed.center_xy() - solid.center_xy();
    // Out from the neighbour's centre in half-millimetre steps until clear.
    let mut s = 0.0;
    while s < 0.5 {
        let moved = solid.shifted(from + dir * s);
        if !moved.overlaps(fixed) {
            return Some(solid.shifted(from + dir * (s + gap)));
        }
        s += 0.0005;
    }
    None
}

/// True when the footprints of `a` and `b` come within `d` of each other.
fn near(a: &Solid, b: &Solid, d: f64) -> bool {
    let pb = b.outline(96);
    a.outline(96).iter().any(|p| pb.iter().any(|q| (p - q).norm() < d))
}

/// One true object's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectResult {
    /// Seed of its scene.
    pub seed: u64,
    /// Its shape and axis.
    pub truth: (Shape, Option<Axis>),
    /// A found object was matched to it (top centres within 3 cm or half its size).
    pub matched: bool,
    /// Matched with the right shape and axis.
    pub shape_right: bool,
    /// Distance between the found and true top centres, metres.
    pub center_m: f64,
    /// Yaw error of a cuboid that is not near-square or a lying cylinder, degrees.
    pub yaw_deg: Option<f64>,
    /// Diameter error of a cylinder, metres.
    pub diameter_m: Option<f64>,
    /// The grasp's opening less the true width it closes across (negative: the fingers would hit it), metres.
    pub opening_margin_m: Option<f64>,
    /// Given a grasp.
    pub reachable: bool,
}

/// `grasp` over grasping scenes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GraspEval {
    /// Scenes run.
    pub scenes: usize,
    /// Every true object's outcome.
    pub objects: Vec<ObjectResult>,
    /// Found objects matched to none.
    pub spurious: usize,
    /// Scenes where `grasp` failed outright.
    pub failed: usize,
}

impl GraspEval {
    /// The figures as a markdown table, by shape and over all.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| objects | n | shape right | centre p95 | yaw p95 | diameter p95 | opening below size | grasped | grasped with a wrong shape |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        let mut row = |name: &str, o: Vec<&ObjectResult>| {
            let right = o.iter().filter(|r| r.shape_right).count();
            let cen: Vec<f64> = o.iter().filter(|r| r.shape_right).map(|r| r.center_m * 1e3).collect();
            let yaw: Vec<f64> = o.iter().filter(|r| r.shape_right).filter_map(|r| r.yaw_deg).collect();
            let dia: Vec<f64> =
                o.iter().filter(|r| r.shape_right).filter_map(|r| r.diameter_m.map(|d| d * 1e3)).collect();
            let below = o.iter().filter(|r| r.opening_margin_m.is_some_and(|m| m < 0.0)).count();
            let grasped = o.iter().filter(|r| r.reachable).count();
            let wrong = o.iter().filter(|r| r.reachable && !r.shape_right).count();
            let p = |v: &[f64], unit: &str| {
                if v.is_empty() { "–".to_string() } else { format!("{:.2}{unit}", percentile(v, 95.0)) }
            };
            s += &format!(
                "| {name} | {} | {:.1} % | {} | {} | {} | {below} | {grasped} | {wrong} |\n",
                o.len(),
                100.0 * right as f64 / o.len().max(1) as f64,
                p(&cen, " mm"),
                p(&yaw, "°"),
                p(&dia, " mm"),
            );
        };
        let kinds = [
            ("cuboids", (Shape::Cuboid, None)),
            ("standing cylinders", (Shape::Cylinder, Some(Axis::Vertical))),
            ("lying cylinders", (Shape::Cylinder, Some(Axis::Horizontal))),
        ];
        for (name, k) in kinds {
            row(name, self.objects.iter().filter(|o| o.truth == k).collect());
        }
        row("all", self.objects.iter().collect());
        s += &format!("\n{} scenes, {} spurious objects, {} scenes failed.\n", self.scenes, self.spurious, self.failed);
        s
    }
}

/// The grasping scene of `seed` in `split` (the box split's effects for the seed) and its effects.
pub fn split_scene(split: BoxSplit, seed: u64, opts: &BoxSceneOptions) -> (GraspScene, SensorModel) {
    let model = split.model(seed);
    (GraspScene::sample(seed, &BoxSceneOptions { tilted_fraction: model.tilted_fraction, ..*opts }), model)
}

/// Runs `grasp` (the rig's mounting, `params`, the default gripper table)
/// on `count` scenes of `split`, from its first seed plus [`GRASP_SEED_OFFSET`],
/// on the cloud `synth` writes (every `decimation`-th pixel).
pub fn evaluate_grasp(split: BoxSplit, count: u64, opts: &BoxSceneOptions, params: &GraspParams) -> GraspEval {
    let first = split.first_seed() + GRASP_SEED_OFFSET;
    let table = GripperTable::default();
    let mut out = GraspEval::default();
    for seed in first..first + count {
        let (scene, model) = split_scene(split, seed, opts);
        let (rgb, depth) = scene.render_through(&model);
        out.scenes += 1;
        let cloud = colored_cloud(&depth, &rgb, &scene.camera, model.decimation);
        let (pts, _) = transform_crop(&cloud.points, None, &scene.camera_to_platform, &params.boxes.crop);
        let found = match find_grasps(pts, cloud.points.len(), &scene.camera_to_platform, params, &table) {
            Ok(r) => r.objects,
            Err(_) => {
                out.failed += 1;
                Vec::new()
            }
        };
        score(&mut out, seed, &scene.objects, &found);
    }
    out
}

/// Scores one scene's found objects against its true ones.
fn score(out: &mut GraspEval, seed: u64, truth: &[Object], found: &[GraspObject]) {
    let mut used = vec![false; found.len()];
    for t in truth {
        let s = &t.solid;
        let tc = s.top_center_m();
        let reach = match *s {
            Solid::Cuboid(b) => b.size_m[1],
            Solid::Standing { diameter_m, .. } | Solid::Lying { diameter_m, .. } => diameter_m,
        };
        let best = (0..found.len())
            .filter(|&i| !used[i])
            .map(|i| (i, (found[i].center_m[0] - tc[0]).hypot(found[i].center_m[1] - tc[1])))
            .filter(|(_, d)| *d < 0.03f64.max(reach / 2.0))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let mut r = ObjectResult {
            seed,
            truth: (s.shape(), s.axis()),
            matched: false,
            shape_right: false,
            center_m: f64::NAN,
            yaw_deg: None,
            diameter_m: None,
            opening_margin_m: None,
            reachable: false,
        };
        if let Some((i, _)) = best {
            used[i] = true;
            let f = &found[i];
            r.matched = true;
            r.shape_right = (f.shape, f.axis) == r.truth;
            let c = f.center_m;
            r.center_m = ((c[0] - tc[0]).powi(2) + (c[1] - tc[1]).powi(2) + (c[2] - tc[2]).powi(2)).sqrt();
            r.reachable = f.reachable;
            match (*s, f.yaw_deg, f.diameter_m) {
                (Solid::Cuboid(b), Some(y), _) if b.size_m[0] - b.size_m[1] >= 0.01 => {
                    // Found square (sides within 1 cm), its yaw is modulo 90°.
                    let period = if f.size_m[0] - f.size_m[1] < 0.01 { 90.0 } else { 180.0 };
                    r.yaw_deg = Some(angle_diff_deg(y, b.yaw_deg, period));
                }
                (Solid::Lying { yaw_deg, .. }, Some(y), _) => r.yaw_deg = Some(angle_diff_deg(y, yaw_deg, 180.0)),
                _ => {}
            }
            if let (Solid::Standing { diameter_m, .. } | Solid::Lying { diameter_m, .. }, Some(d)) = (*s, f.diameter_m)
            {
                r.diameter_m = Some((d - diameter_m).abs());
            }
            if let Some(g) = &f.grasp {
                // The true width across the closing direction (a cuboid's rectangle's extent along it).
                let width = match (*s, g.closing_direction) {
                    (Solid::Cuboid(b), Some(dir)) => {
                        let a = b.yaw_deg.to_radians();
                        let (u, v) = (P2::new(a.cos(), a.sin()), P2::new(-a.sin(), a.cos()));
                        let d = P2::new(dir[0], dir[1]);
                        b.size_m[0] * u.dot(&d).abs() + b.size_m[1] * v.dot(&d).abs()
                    }
                    (Solid::Cuboid(b), None) => b.size_m[0].hypot(b.size_m[1]),
                    _ => reach,
                };
                r.opening_margin_m = Some(g.opening_m - width);
            }
        }
        out.objects.push(r);
    }
    out.spurious += used.iter().filter(|u| !**u).count();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_deterministic_in_view_and_without_overlap() {
        let opts = BoxSceneOptions { width: 640, height: 360, ..Default::default() };
        for seed in 0..10 {
            let a = GraspScene::sample(seed, &opts);
            assert_eq!(a, GraspScene::sample(seed, &opts));
            assert!((1..=5).contains(&a.objects.len()), "seed {seed}");
            for (i, o) in a.objects.iter().enumerate() {
                assert!(a.in_view(&o.solid));
                for p in &a.objects[i + 1..] {
                    assert!(!o.solid.overlaps(&p.solid), "seed {seed}");
                }
            }
        }
    }

    #[test]
    fn a_clean_render_puts_each_top_at_its_height() {
        let opts = BoxSceneOptions { width: 640, height: 360, ..Default::default() };
        let scene = GraspScene::sample(3, &opts);
        let (_, depth) = scene.render_through(&SensorModel::contract(super::super::D455Noise::none()));
        let to_cam = scene.camera_to_platform.inverse();
        for o in &scene.objects {
            let cam = to_cam * Point3::from(o.solid.top_center_m());
            let px = scene.camera.project(&cam).unwrap();
            let z = depth.metres(px.x.round() as u32, px.y.round() as u32).unwrap();
            assert!((z - cam.z).abs() < 0.003, "{z} vs {}", cam.z);
        }
    }
}
