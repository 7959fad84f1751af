//! AprilTags seen by an AGV's forward D455 colour camera (1280×720, mild
//! Brown–Conrady distortion) mounted 0.24 m above the floor, as in the
//! paper's test: tags standing frontal to the camera, standing turned far
//! from it, and lying on the floor, 0.5–1.5 m away; hard cases (glare, a thin
//! cable across the border, strong blur) are flagged so they are reported
//! apart. Tags are drawn from the reference library's own code tables.

use super::noise::{ColourPipeline, D455Noise};
use freightsense::camera::{CameraModel, Distortion};
use freightsense::io::rig::Rig;
use freightsense::tag_pose::detector::{Family, FamilyLayout};
use freightsense::tag_pose::pose::tag_corners_m;
use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde_json::{Value, json};
use std::collections::HashMap;

/// How a tag is placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Placement {
    /// Standing, facing the camera within 25°.
    Frontal,
    /// Standing, turned 45–65° away from the camera.
    Turned,
    /// Lying flat on the floor.
    Floor,
}

impl Placement {
    /// The name in truth files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Placement::Frontal => "frontal",
            Placement::Turned => "turned",
            Placement::Floor => "floor",
        }
    }
}

/// A condition under which detectors are known to lose tags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Hard {
    /// A saturated reflection over part of the tag.
    Glare,
    /// A thin dark cable across the tag's border.
    Cable,
    /// Strong defocus or motion blur (σ 2–3 px).
    Blur,
}

impl Hard {
    /// The name in truth files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Hard::Glare => "glare",
            Hard::Cable => "cable",
            Hard::Blur => "blur",
        }
    }
}

/// One tag of a scene with its true pose.
#[derive(Debug, Clone, PartialEq)]
pub struct TagSpec {
    /// Family.
    pub family: Family,
    /// Id in the family.
    pub id: u32,
    /// Side between the detection corners, metres.
    pub size_m: f64,
    /// Tag frame → camera frame.
    pub tag_to_camera: Isometry3<f64>,
    /// How it stands.
    pub placement: Placement,
}

/// What a scene may hold.
#[derive(Debug, Clone, PartialEq)]
pub struct TagSceneOptions {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Families to draw from.
    pub families: Vec<Family>,
    /// Tag sizes to draw from, metres.
    pub sizes_m: Vec<f64>,
    /// Distance range of the tag centres from the camera, metres.
    pub distance_m: (f64, f64),
    /// Probability of a hard case in a scene.
    pub hard_fraction: f64,
    /// Whether the lens has distortion.
    pub distortion: bool,
    /// Render through a colour camera's processing (mosaic noise,
    /// demosaicing, sharpening, JPEG; [`ColourPipeline`]) instead of the
    /// contract's white noise, drawn per scene.
    pub camera_pipeline: bool,
}

impl Default for TagSceneOptions {
    fn default() -> Self {
        TagSceneOptions {
            width: 1280,
            height: 720,
            families: vec![Family::TagStandard41h12, Family::Tag36h11],
            sizes_m: vec![0.1, 0.1, 0.064, 0.216],
            distance_m: (0.5, 1.5),
            hard_fraction: 0.25,
            distortion: true,
            camera_pipeline: false,
        }
    }
}

/// A scene: the camera, its mounting on the robot, the tags and any hard case.
#[derive(Debug, Clone, PartialEq)]
pub struct TagScene {
    /// Seed it was sampled from.
    pub seed: u64,
    /// The colour camera.
    pub camera: CameraModel,
    /// Camera frame → robot frame (0.24 m above the floor, looking along `x`).
    pub camera_to_robot: Isometry3<f64>,
    /// The tags.
    pub tags: Vec<TagSpec>,
    /// The scene's hard case, if any.
    pub hard: Option<Hard>,
    /// Robot frame → world frame: where the robot stands in the plant whose
    /// map holds these tags.
    pub robot_to_world: Isometry3<f64>,
    /// The colour camera's processing, if the scene is rendered through one
    /// (drawn from its own stream, so the rest of the scene is the same).
    pub pipeline: Option<ColourPipeline>,
    /// Scene appearance parameters drawn with the scene.
    look: Look,
}

#[derive(Debug, Clone, PartialEq)]
struct Look {
    gain: f64,
    white: f64,
    black: f64,
    floor_grey: f64,
    wall_grey: f64,
    clutter: Vec<(Point2<f64>, Point2<f64>, f64)>,
    glare: Option<(Point2<f64>, f64)>,
    cable: Option<(Point2<f64>, Point2<f64>, f64)>,
    blur_px: f32,
}

/// Height of the forward camera above the floor, metres (the paper's test).
pub const CAMERA_HEIGHT_M: f64 = 0.24;

/// The D455 colour stream at 1280×720 with a typical factory calibration's
/// mild distortion (90° horizontal field of view).
pub fn d455_colour(width: u32, height: u32, distortion: bool) -> CameraModel {
    let base = super::d455_camera(width, height);
    if distortion {
        CameraModel { distortion: Distortion::BrownConrady { coeffs: [-0.055, 0.066, 0.0004, 0.0006, -0.021] }, ..base }
    } else {
        base
    }
}

/// Camera optical frame → robot frame for a forward camera at `height_m`.
pub fn forward_camera_to_robot(height_m: f64) -> Isometry3<f64> {
    let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, height_m),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

impl TagScene {
    /// Samples 1–3 tags in view, not overlapping, and the scene's look.
    pub fn sample(seed: u64, opts: &TagSceneOptions) -> TagScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let camera = d455_colour(opts.width, opts.height, opts.distortion);
        let camera_to_robot = forward_camera_to_robot(CAMERA_HEIGHT_M);
        let robot_to_camera = camera_to_robot.inverse();
        let n = rng.random_range(1..=3usize);
        let mut tags: Vec<TagSpec> = Vec::new();
        let mut boxes: Vec<(Point2<f64>, Point2<f64>)> = Vec::new();
        let mut tries = 0;
        while tags.len() < n && tries < 200 {
            tries += 1;
            let family = opts.families[rng.random_range(0..opts.families.len())];
            let size_m = opts.sizes_m[rng.random_range(0..opts.sizes_m.len())];
            let placement = match rng.random_range(0..10) {
                0..=4 => Placement::Frontal,
                5..=7 => Placement::Turned,
                _ => Placement::Floor,
            };
            let d = rng.random_range(opts.distance_m.0..opts.distance_m.1);
            let bearing = rng.random_range(-35.0f64..35.0).to_radians();
            let (x, y) = (d * bearing.cos(), d * bearing.sin());
            // The tag's frame in the robot frame: z into the tag.
            let (z_axis, y_axis, centre_z) = match placement {
                Placement::Floor => {
                    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                    (Vector3::new(0.0, 0.0, -1.0), Vector3::new(yaw.cos(), yaw.sin(), 0.0), 0.0)
                }
                Placement::Frontal | Placement::Turned => {
                    let turn = if placement == Placement::Frontal {
                        rng.random_range(-25.0f64..25.0)
                    } else {
                        rng.random_range(45.0f64..65.0) * if rng.random_bool(0.5) { 1.0 } else { -1.0 }
                    };
                    let facing = bearing + turn.to_radians();
                    let lean = rng.random_range(-8.0f64..8.0).to_radians();
                    let z = Vector3::new(facing.cos() * lean.cos(), facing.sin() * lean.cos(), lean.sin());
                    let h = rng.random_range(size_m * 0.6..0.6);
                    (z, Vector3::new(0.0, 0.0, -1.0), h)
                }
            };
            // Standing tags are read upright with up to ±20° of roll; floor tags any way.
            let roll = if placement == Placement::Floor { 0.0 } else { rng.random_range(-20.0f64..20.0).to_radians() };
            let y0 = (y_axis - z_axis * z_axis.dot(&y_axis)).normalize();
            let x0 = y0.cross(&z_axis);
            let (xa, ya) = (x0 * roll.cos() + y0 * roll.sin(), y0 * roll.cos() - x0 * roll.sin());
            let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[xa, ya, z_axis]));
            let tag_to_robot = Isometry3::from_parts(
                Translation3::new(x, y, centre_z + 1e-4),
                UnitQuaternion::from_rotation_matrix(&rot),
            );
            let tag_to_camera = robot_to_camera * tag_to_robot;
            // The whole printed tag (quiet zone included) must be in view and
            // facing the camera, apart from every other tag.
            let layout = family.layout();
            let full = size_m * (layout.total_width + 2) as f64 / layout.width_at_border as f64;
            let Some(bb) = projected_box(&camera, &tag_to_camera, full + 0.02) else { continue };
            let margin = 4.0;
            if bb.0.x < margin
                || bb.0.y < margin
                || bb.1.x > opts.width as f64 - margin
                || bb.1.y > opts.height as f64 - margin
            {
                continue;
            }
            if boxes.iter().any(|b| b.0.x < bb.1.x && bb.0.x < b.1.x && b.0.y < bb.1.y && bb.0.y < b.1.y) {
                continue;
            }
            let towards = (tag_to_camera.rotation * Vector3::z()).dot(&tag_to_camera.translation.vector.normalize());
            if towards < 0.2 {
                continue;
            }
            let id = rng.random_range(0..layout.codes.len()) as u32;
            boxes.push(bb);
            tags.push(TagSpec { family, id, size_m, tag_to_camera, placement });
        }
        let hard = if rng.random_bool(opts.hard_fraction) {
            Some([Hard::Glare, Hard::Cable, Hard::Blur][rng.random_range(0..3)])
        } else {
            None
        };
        let gain = rng.random_range(0.65..1.15);
        let clutter = (0..rng.random_range(2..6))
            .map(|_| {
                let c =
                    Point2::new(rng.random_range(0.0..opts.width as f64), rng.random_range(0.0..opts.height as f64));
                let half = Point2::new(rng.random_range(15.0..120.0), rng.random_range(15.0..120.0));
                (c, half, rng.random_range(20.0..90.0))
            })
            .collect();
        let first = tags.first().map(|t| camera.project(&Point3::from(t.tag_to_camera.translation.vector)));
        let first_size = tags.first().and_then(|t| projected_box(&camera, &t.tag_to_camera, t.size_m));
        let glare = match (hard, first.flatten(), first_size) {
            (Some(Hard::Glare), Some(c), Some(bb)) => {
                let w = (bb.1.x - bb.0.x).max(bb.1.y - bb.0.y);
                let off = Point2::new(c.x + rng.random_range(-0.3..0.3) * w, c.y + rng.random_range(-0.3..0.3) * w);
                Some((off, rng.random_range(0.15..0.3) * w))
            }
            _ => None,
        };
        let cable = match (hard, first_size) {
            (Some(Hard::Cable), Some(bb)) => {
                // Along one edge of the tag, across its border.
                let a = Point2::new(bb.0.x - 30.0, rng.random_range(bb.0.y..bb.1.y));
                let b = Point2::new(bb.1.x + 30.0, rng.random_range(bb.0.y..bb.1.y));
                Some((a, b, rng.random_range(1.0..2.0)))
            }
            _ => None,
        };
        let blur_px = if hard == Some(Hard::Blur) { rng.random_range(2.0..3.0) } else { 0.0 };
        let look = Look {
            gain,
            white: rng.random_range(205.0..240.0),
            black: rng.random_range(15.0..45.0),
            floor_grey: rng.random_range(90.0..160.0),
            wall_grey: rng.random_range(120.0..200.0),
            clutter,
            glare,
            cable,
            blur_px,
        };
        let yaw = rng.random_range(-180.0f64..180.0).to_radians();
        let robot_to_world = Isometry3::from_parts(
            Translation3::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        );
        let pipeline = opts.camera_pipeline.then(|| ColourPipeline::sample(seed));
        TagScene { seed, camera, camera_to_robot, tags, hard, robot_to_world, pipeline, look }
    }

    /// The rig a user would have: the intrinsics and the forward mounting.
    pub fn rig(&self) -> Rig {
        let mut rig = Rig::from_camera(self.camera);
        rig.camera_to_robot = Some(self.camera_to_robot);
        rig
    }

    /// The true corners of each tag in the image (reference order, pixels).
    pub fn corners_px(&self, tag: &TagSpec) -> [Point2<f64>; 4] {
        tag_corners_m(tag.size_m)
            .map(|p| self.camera.project(&(tag.tag_to_camera * p)).unwrap_or(Point2::new(f64::NAN, f64::NAN)))
    }

    /// Renders the scene through the noise model (plus the hard case).
    pub fn render(&self, noise: &D455Noise) -> RgbImage {
        let cam = &self.camera;
        let (w, h) = (cam.width, cam.height);
        let painter = TagPainter::new(cam, &self.tags);
        let look = &self.look;
        let horizon_v = cam.cy;
        let mut raw = vec![0u8; (w * h * 3) as usize];
        raw.par_chunks_mut(w as usize * 3).enumerate().for_each(|(v, row)| {
            for u in 0..w as usize {
                let (uf, vf) = (u as f64, v as f64);
                let mut grey = if vf > horizon_v {
                    look.floor_grey + 12.0 * ((uf * 0.013).sin() + (vf * 0.021).cos())
                } else {
                    look.wall_grey + 8.0 * ((uf * 0.007 + vf * 0.011).sin())
                };
                for (c, half, g) in &look.clutter {
                    if (uf - c.x).abs() < half.x && (vf - c.y).abs() < half.y {
                        grey = *g;
                    }
                }
                grey = painter.paint(uf, vf, grey, look.white, look.black);
                if let Some((c, r)) = look.glare {
                    let d2 = ((uf - c.x).powi(2) + (vf - c.y).powi(2)) / (r * r);
                    grey += 400.0 * (-d2).exp();
                }
                if let Some((a, b, half)) = look.cable {
                    let ab = b - a;
                    let t = ((Point2::new(uf, vf) - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                    let dist = (Point2::new(uf, vf) - (a + ab * t)).norm();
                    let cover = (half + 0.5 - dist).clamp(0.0, 1.0);
                    grey = grey * (1.0 - cover) + 10.0 * cover;
                }
                let g = (grey * look.gain).clamp(0.0, 255.0);
                // A slightly warm tint, so the grey conversion is exercised.
                let px = [g * 1.02, g, g * 0.96].map(|c| c.round().clamp(0.0, 255.0) as u8);
                row[u * 3..u * 3 + 3].copy_from_slice(&px);
            }
        });
        let clean = RgbImage::from_raw(w, h, raw).expect("sized");
        let noise = D455Noise { blur_sigma_px: noise.blur_sigma_px.max(self.look.blur_px), ..*noise };
        match &self.pipeline {
            Some(p) => {
                let optics = D455Noise { rgb_sigma: 0.0, ..noise };
                p.apply(&optics.apply_rgb(&clean, 0), self.seed ^ 0x7A65)
            }
            None => noise.apply_rgb(&clean, self.seed ^ 0x7A65),
        }
    }

    /// The plant's tag map: every tag of the scene at its true world pose.
    pub fn tag_map_json(&self) -> Value {
        let tags: Vec<Value> = self
            .tags
            .iter()
            .map(|t| {
                let w = self.robot_to_world * self.camera_to_robot * t.tag_to_camera;
                let q = w.rotation.coords;
                json!({
                    "id": t.id,
                    "family": t.family.name(),
                    "size_m": t.size_m,
                    "position_m": w.translation.vector.as_slice(),
                    "rotation_quat_xyzw": [q.x, q.y, q.z, q.w],
                })
            })
            .collect();
        json!({"tags": tags})
    }

    /// Writes `NAME.rgb.png`, `NAME.rig.json`, `NAME.tagmap.json` and
    /// `NAME.truth.json` into `dir`; returns the truth.
    pub fn write(&self, dir: &std::path::Path, name: &str, noise: &D455Noise) -> freightsense::Result<Value> {
        use freightsense::error::Error;
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        freightsense::io::image::save_rgb(&dir.join(format!("{name}.rgb.png")), &self.render(noise))?;
        let truth = self.truth_json();
        for (suffix, value) in
            [("rig.json", self.rig().to_json()), ("tagmap.json", self.tag_map_json()), ("truth.json", truth.clone())]
        {
            let p = dir.join(format!("{name}.{suffix}"));
            std::fs::write(&p, freightsense::io::json::pretty(&value)).map_err(|e| Error::io(&p, e))?;
        }
        Ok(truth)
    }

    /// Ground truth as the `*.truth.json` object.
    pub fn truth_json(&self) -> Value {
        let tags: Vec<Value> = self
            .tags
            .iter()
            .map(|t| {
                let q = t.tag_to_camera.rotation.coords;
                let c = self.corners_px(t);
                json!({
                    "id": t.id,
                    "family": t.family.name(),
                    "size_m": t.size_m,
                    "placement": t.placement.name(),
                    "position_m": t.tag_to_camera.translation.vector.as_slice(),
                    "rotation_quat_xyzw": [q.x, q.y, q.z, q.w],
                    "distance_m": t.tag_to_camera.translation.vector.norm(),
                    "corners_px": c.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>(),
                })
            })
            .collect();
        json!({
            "schema": "freightsense.synth-tags.truth.v1",
            "seed": self.seed,
            "hard": self.hard.map(Hard::name),
            "robot_pose": {
                "x_m": self.robot_to_world.translation.x,
                "y_m": self.robot_to_world.translation.y,
                "yaw_deg": freightsense::tag_pose::map::yaw_deg(&self.robot_to_world),
            },
            "tags": tags,
        })
    }
}

/// Draws printed tags (with a cell of white paper around each) into an image,
/// supersampled 4×4: the tags' edges are where the corners are measured, so
/// they must be drawn without aliasing.
pub struct TagPainter<'a> {
    camera: &'a CameraModel,
    tags: &'a [TagSpec],
    layouts: HashMap<Family, FamilyLayout>,
    cells: Vec<Vec<bool>>,
    inverse: Vec<Isometry3<f64>>,
    boxes: Vec<Option<(Point2<f64>, Point2<f64>)>>,
}

impl<'a> TagPainter<'a> {
    /// Prepares the tags' cells and image bounds.
    pub fn new(camera: &'a CameraModel, tags: &'a [TagSpec]) -> TagPainter<'a> {
        let layouts: HashMap<Family, FamilyLayout> = tags.iter().map(|t| (t.family, t.family.layout())).collect();
        let cells = tags.iter().map(|t| layouts[&t.family].cells(t.id as usize).unwrap_or_default()).collect();
        let inverse = tags.iter().map(|t| t.tag_to_camera.inverse()).collect();
        let boxes = tags
            .iter()
            .map(|t| {
                let l = &layouts[&t.family];
                let side = t.size_m * (l.total_width + 2) as f64 / l.width_at_border as f64 * 1.05;
                projected_box(camera, &t.tag_to_camera, side)
            })
            .collect();
        TagPainter { camera, tags, layouts, cells, inverse, boxes }
    }

    /// The grey level of pixel `(u, v)` with the tags over `background`.
    pub fn paint(&self, u: f64, v: f64, background: f64, white: f64, black: f64) -> f64 {
        let mut grey = background;
        for (i, t) in self.tags.iter().enumerate() {
            let Some(bb) = self.boxes[i] else { continue };
            if u < bb.0.x || u > bb.1.x || v < bb.0.y || v > bb.1.y {
                continue;
            }
            let l = &self.layouts[&t.family];
            let (mut sum, mut hits) = (0.0, 0);
            for sy in 0..4 {
                for sx in 0..4 {
                    let su = u - 0.375 + sx as f64 * 0.25;
                    let sv = v - 0.375 + sy as f64 * 0.25;
                    let (x, y) = self.camera.pixel_to_normalized(su, sv);
                    let ray = Vector3::new(x, y, 1.0);
                    if let Some(s) = tag_sample(&self.inverse[i], &ray, t.size_m, l, &self.cells[i]) {
                        sum += if s { white } else { black };
                        hits += 1;
                    }
                }
            }
            if hits > 0 {
                grey = (sum + grey * (16 - hits) as f64) / 16.0;
            }
        }
        grey
    }
}

/// Whether the ray through a sub-pixel hits the printed tag, and if so
/// whether it sees white.
fn tag_sample(
    camera_to_tag: &Isometry3<f64>,
    ray: &Vector3<f64>,
    size_m: f64,
    layout: &FamilyLayout,
    cells: &[bool],
) -> Option<bool> {
    let o = camera_to_tag.translation.vector;
    let d = camera_to_tag.rotation * ray;
    if d.z.abs() < 1e-12 {
        return None;
    }
    let s = -o.z / d.z;
    if s <= 0.0 {
        return None;
    }
    let p = o + d * s;
    let n = layout.total_width as f64;
    let cell = size_m / layout.width_at_border as f64;
    let (cx, cy) = (p.x / cell + n / 2.0, p.y / cell + n / 2.0);
    // One cell of white paper around the printed tag.
    if cx < -1.0 || cy < -1.0 || cx >= n + 1.0 || cy >= n + 1.0 {
        return None;
    }
    if cx < 0.0 || cy < 0.0 || cx >= n || cy >= n {
        return Some(true);
    }
    Some(cells[cy as usize * layout.total_width as usize + cx as usize])
}

/// The pixel bounding box of a square of side `side_m` centred on the tag, or
/// `None` when part of it is behind the camera.
fn projected_box(
    camera: &CameraModel,
    tag_to_camera: &Isometry3<f64>,
    side_m: f64,
) -> Option<(Point2<f64>, Point2<f64>)> {
    let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    // Edges sampled, since distortion bends them.
    for i in 0..=8 {
        let f = i as f64 / 8.0 - 0.5;
        for (x, y) in [(f, -0.5), (f, 0.5), (-0.5, f), (0.5, f)] {
            let p = tag_to_camera * Point3::new(x * side_m, y * side_m, 0.0);
            if p.z < 0.05 {
                return None;
            }
            let q = camera.project(&p)?;
            lo = Point2::new(lo.x.min(q.x), lo.y.min(q.y));
            hi = Point2::new(hi.x.max(q.x), hi.y.max(q.y));
        }
    }
    Some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_deterministic_and_every_tag_faces_the_camera_in_view() {
        let opts = TagSceneOptions::default();
        for seed in 0..20 {
            let a = TagScene::sample(seed, &opts);
            assert_eq!(a, TagScene::sample(seed, &opts));
            assert!(!a.tags.is_empty(), "seed {seed}");
            for t in &a.tags {
                let d = t.tag_to_camera.translation.vector.norm();
                assert!((0.4..1.6).contains(&d), "seed {seed}: {d}");
                for c in a.corners_px(t) {
                    assert!(c.x > 0.0 && c.y > 0.0 && c.x < 1280.0 && c.y < 720.0);
                }
                // Right-handed tag frame.
                assert!(t.tag_to_camera.rotation.to_rotation_matrix().matrix().determinant() > 0.999);
            }
        }
    }
}
