//! Express boxes on an omni-wheel conveyor platform, seen from above by a
//! D455-like RGB-D camera 0.9–1.4 m up, mostly straight down, some tilted.
//!
//! The platform has modules of nine omni-wheels whose rows, slots and seams
//! are the straight-line distractors that image methods must ignore; the
//! boxes carry tape, labels with barcodes and print on their tops.

use super::noise::D455Noise;
use super::render::{Hit, Scene, ray_box, ray_plane_z, rect_outline, render};
use super::sensor::{SensorModel, Shadow};
use super::texture::{hash, unit};
use freightsense::camera::CameraModel;
use freightsense::cloud::PointCloud;
use freightsense::depth::DepthImage;
use freightsense::error::Result;
use freightsense::geometry::wrap_yaw_deg;
use freightsense::io::rig::Rig;
use image::RgbImage;
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::path::Path;

/// One box: footprint centre, yaw of the long side, size, and its print.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxSpec {
    /// Centre of the footprint on the platform, metres.
    pub center_xy_m: [f64; 2],
    /// Yaw of the long side, degrees.
    pub yaw_deg: f64,
    /// Long side, short side, height, metres.
    pub size_m: [f64; 3],
    /// Seed of the top's texture.
    pub texture_seed: u64,
    /// Height of its bottom above the conveying surface (a carton on the
    /// layer below), metres.
    pub base_z_m: f64,
    /// Radius of the top's rounded edges (a carton's folded board), metres.
    pub edge_round_m: f64,
    /// How far the top's middle stands above its edges (negative: a sag), metres.
    pub crown_m: f64,
}

impl BoxSpec {
    /// A box standing on the conveying surface with sharp, flat top edges.
    pub fn plain(center_xy_m: [f64; 2], yaw_deg: f64, size_m: [f64; 3], texture_seed: u64) -> BoxSpec {
        BoxSpec { center_xy_m, yaw_deg, size_m, texture_seed, base_z_m: 0.0, edge_round_m: 0.0, crown_m: 0.0 }
    }

    /// Height of the top above the conveying surface, metres.
    pub fn top_z_m(&self) -> f64 {
        self.base_z_m + self.size_m[2]
    }

    /// Centre of the top face, metres.
    pub fn top_center_m(&self) -> [f64; 3] {
        [self.center_xy_m[0], self.center_xy_m[1], self.top_z_m()]
    }

    /// True when the top is not a flat face with sharp edges.
    fn shaped(&self) -> bool {
        self.edge_round_m > 0.0 || self.crown_m != 0.0
    }

    /// The top's height above the box's bottom at `(a, s)` in its own frame
    /// (a along the long side): the crown a paraboloid, the edges quarter
    /// circles of `edge_round_m`.
    fn top_height_at(&self, a: f64, s: f64) -> f64 {
        let (ha, hs) = (self.size_m[0] / 2.0, self.size_m[1] / 2.0);
        let crown = self.crown_m * (1.0 - (a / ha).powi(2)).max(0.0) * (1.0 - (s / hs).powi(2)).max(0.0);
        let d = (ha - a.abs()).min(hs - s.abs()).max(0.0);
        let r = self.edge_round_m;
        let drop = if d < r { r - (r * r - (r - d).powi(2)).max(0.0).sqrt() } else { 0.0 };
        self.size_m[2] + crown - drop
    }

    /// The hit of a ray (in the box's frame, origin at its bottom's centre)
    /// on a shaped box: the bounding box, then the top surface found by
    /// stepping along the ray onto it (the rays are within 40° of vertical,
    /// the surface within millimetres of flat, so a few steps converge).
    fn shaped_hit(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let top = self.size_m[2] + self.crown_m.max(0.0);
        let half = Vector3::new(self.size_m[0] / 2.0, self.size_m[1] / 2.0, top / 2.0);
        let centre = Vector3::new(0.0, 0.0, top / 2.0);
        let (t0, n) = ray_box(&(o - centre), d, &half)?;
        let p = o + d * t0;
        let edge_z = self.size_m[2] - self.edge_round_m;
        if (n.z.abs() < 0.5 && p.z <= edge_z) || d.z >= 0.0 {
            return Some((t0, n));
        }
        let mut t = t0;
        for _ in 0..6 {
            let q = o + d * t;
            t += (q.z - self.top_height_at(q.x, q.y)) / -d.z;
        }
        let q = o + d * t;
        if q.x.abs() <= half.x && q.y.abs() <= half.y && t > 0.0 {
            return Some((t, Vector3::z()));
        }
        // Past the rounded edge: the sides below it.
        let core = Vector3::new(half.x, half.y, edge_z / 2.0);
        ray_box(&(o - Vector3::new(0.0, 0.0, edge_z / 2.0)), d, &core).filter(|(_, n)| n.z.abs() < 0.5)
    }

    fn corners(&self) -> Vec<Point3<f64>> {
        let (c, s) = (self.yaw_deg.to_radians().cos(), self.yaw_deg.to_radians().sin());
        let mut out = Vec::new();
        for (a, b) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
            let (la, lb) = (a * self.size_m[0] / 2.0, b * self.size_m[1] / 2.0);
            let p = Vector2::new(self.center_xy_m[0] + c * la - s * lb, self.center_xy_m[1] + s * la + c * lb);
            out.push(Point3::new(p.x, p.y, self.base_z_m));
            out.push(Point3::new(p.x, p.y, self.top_z_m()));
        }
        out
    }

    /// Points along the top face's outline, just inside it.
    fn top_outline_samples(&self) -> Vec<Point3<f64>> {
        let (c, s) = (self.yaw_deg.to_radians().cos(), self.yaw_deg.to_radians().sin());
        let (ha, hb) = (self.size_m[0] / 2.0 - 0.001, self.size_m[1] / 2.0 - 0.001);
        rect_outline(ha, hb, 32)
            .into_iter()
            .map(|(a, b)| {
                let z = self.base_z_m + self.top_height_at(a, b);
                Point3::new(self.center_xy_m[0] + c * a - s * b, self.center_xy_m[1] + s * a + c * b, z)
            })
            .collect()
    }

    /// True when this box cuts the segment from `eye` to `p`.
    fn blocks(&self, eye: &Point3<f64>, p: &Point3<f64>) -> bool {
        let to_local = self.local_frame().inverse();
        let (o, q) = (to_local * eye, to_local * p);
        let half = Vector3::new(self.size_m[0] / 2.0, self.size_m[1] / 2.0, self.size_m[2] / 2.0);
        ray_box(&o, &(q - o), &half).is_some_and(|(t, _)| t < 1.0 - 1e-9)
    }

    /// The box's own frame: origin at its centre, x along its long side.
    fn local_frame(&self) -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(self.center_xy_m[0], self.center_xy_m[1], self.base_z_m + self.size_m[2] / 2.0),
            Vector3::z() * self.yaw_deg.to_radians(),
        )
    }

    fn radius_m(&self) -> f64 {
        0.5 * (self.size_m[0].powi(2) + self.size_m[1].powi(2)).sqrt()
    }
}

/// What a box scene is sampled from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxSceneOptions {
    /// Image width (the D455 colour stream: 1280×720 or 848×480).
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Fewest and most boxes.
    pub box_count: (usize, usize),
    /// Fraction of scenes with the camera tilted 5–15°.
    pub tilted_fraction: f64,
    /// Fraction of boxes with a near-square top (aspect 1.00–1.04).
    pub near_square_fraction: f64,
}

impl Default for BoxSceneOptions {
    fn default() -> Self {
        BoxSceneOptions {
            width: 1280,
            height: 720,
            box_count: (1, 3),
            tilted_fraction: 0.35,
            near_square_fraction: 0.15,
        }
    }
}

/// A complete box scene: camera, mounting, boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxScene {
    /// The seed it was sampled from.
    pub seed: u64,
    /// Intrinsics.
    pub camera: CameraModel,
    /// The mounting.
    pub camera_to_platform: Isometry3<f64>,
    /// Camera tilt from straight down, degrees.
    pub tilt_deg: f64,
    /// The boxes.
    pub boxes: Vec<BoxSpec>,
    /// The wheels and the plate they stand out of.
    pub deck: Deck,
    /// Boxes seen only from the side: the lower layer under a pallet's top
    /// layer (rendered, not in the truth).
    pub under: Vec<BoxSpec>,
}

/// The omni-wheel deck: wheels standing out of a plate, their tops the
/// conveying surface (the platform frame's `z = 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deck {
    /// Height of the wheel tops above the plate, metres.
    pub protrusion_m: f64,
    /// Wheel radius, metres; `None`: flat-topped wheels 58 mm long (the
    /// contract scenes').
    pub wheel_radius_m: Option<f64>,
    /// Half the wheel's width along its axle, metres.
    pub wheel_half_width_m: f64,
}

impl Default for Deck {
    fn default() -> Self {
        Deck { protrusion_m: 0.03, wheel_radius_m: None, wheel_half_width_m: 0.012 }
    }
}

impl Deck {
    /// A deck of round wheels as real ones are: radius 25–50 mm standing
    /// 8–35 mm out of the plate, 16–32 mm wide.
    pub fn sample(rng: &mut impl rand::Rng) -> Deck {
        let r: f64 = rng.random_range(0.025..0.05);
        Deck {
            protrusion_m: rng.random_range(0.008..(0.035f64).min(0.8 * r)),
            wheel_radius_m: Some(r),
            wheel_half_width_m: rng.random_range(0.008..0.016),
        }
    }

    /// Half the length of the wheel's footprint above the plate, metres.
    fn half_length_m(&self) -> f64 {
        match self.wheel_radius_m {
            None => 0.029,
            Some(r) => (r * r - (r - self.protrusion_m).powi(2)).max(0.0).sqrt(),
        }
    }
}

/// The first frame's time in a conveyor run, ns.
pub const CONVEYOR_START_NS: u64 = 1_000_000_000;
/// Time between a conveyor run's frames, ns.
pub const CONVEYOR_PERIOD_NS: u64 = 100_000_000;

const FLOOR_Z: f64 = -0.45;
const MODULE_PITCH: f64 = 0.3;
const PLATFORM_HALF: [f64; 2] = [1.5, 1.2];
const WHEEL_OFFSET: f64 = 0.09;

/// How a conveyor run's recording is written.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RunRecording {
    /// With `Some(n)`, also the cloud of every `n`-th depth pixel on the points topic.
    pub points_stride: Option<u32>,
    /// Compression, dialect and chunk size.
    pub writer: freightsense::io::mcap_write::WriterOptions,
}

impl BoxScene {
    /// Samples a scene from `seed`: the same seed gives the same scene.
    pub fn sample(seed: u64, opts: &BoxSceneOptions) -> BoxScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut scene, look) = BoxScene::mounted(seed, &mut rng, opts, 0.9..1.4);
        scene.place_boxes(&mut rng, opts, look);
        scene
    }

    /// A scene of `seed` with no box yet: the camera `height` above the
    /// conveying surface, straight down or tilted as `opts` says, and the
    /// point on the surface it looks at.
    pub(crate) fn mounted(
        seed: u64,
        rng: &mut ChaCha8Rng,
        opts: &BoxSceneOptions,
        height: std::ops::Range<f64>,
    ) -> (BoxScene, Point3<f64>) {
        let camera = super::d455_camera(opts.width, opts.height);
        let height = rng.random_range(height);
        let tilted = rng.random::<f64>() < opts.tilted_fraction;
        let tilt_deg: f64 = if tilted { rng.random_range(5.0..15.0) } else { rng.random_range(0.0..1.0) };
        let psi = rng.random_range(0.0..std::f64::consts::TAU);
        let phi = rng.random_range(0.0..std::f64::consts::TAU);
        let down = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            Vector3::new(psi.cos(), psi.sin(), 0.0),
            Vector3::new(psi.sin(), -psi.cos(), 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ]));
        let tilt = Rotation3::from_axis_angle(
            &Unit::new_normalize(Vector3::new(phi.cos(), phi.sin(), 0.0)),
            tilt_deg.to_radians(),
        );
        let rot = tilt * down;
        let axis = rot * Vector3::z();
        let look = Point3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), 0.0);
        let pos = look - axis * (height / -axis.z);
        let camera_to_platform =
            Isometry3::from_parts(Translation3::from(pos.coords), UnitQuaternion::from_rotation_matrix(&rot));
        let scene = BoxScene {
            seed,
            camera,
            camera_to_platform,
            tilt_deg,
            boxes: Vec::new(),
            deck: Deck::default(),
            under: Vec::new(),
        };
        (scene, look)
    }

    /// A conveyor run as one fixed camera sees it: `frames` scenes with the
    /// mounting of `sample(seed)` and boxes placed anew for each (frame `k`
    /// from seed `seed + k`), as boxes pass under a commissioned camera.
    pub fn conveyor_run(seed: u64, frames: usize, opts: &BoxSceneOptions) -> Vec<BoxScene> {
        let first = BoxScene::sample(seed, opts);
        let t = first.camera_to_platform;
        let axis = t.rotation * Vector3::z();
        let look = Point3::from(t.translation.vector) - axis * (t.translation.vector.z / axis.z);
        (0..frames as u64)
            .map(|k| {
                if k == 0 {
                    return first.clone();
                }
                let mut rng = ChaCha8Rng::seed_from_u64(seed + k);
                let mut scene = BoxScene { seed: seed + k, boxes: Vec::new(), ..first.clone() };
                scene.place_boxes(&mut rng, opts, Point3::new(look.x, look.y, 0.0));
                scene
            })
            .collect()
    }

    /// Places up to the options' box count of boxes around `look`, each in plain view.
    fn place_boxes(&mut self, rng: &mut ChaCha8Rng, opts: &BoxSceneOptions, look: Point3<f64>) {
        let count = rng.random_range(opts.box_count.0..=opts.box_count.1);
        for k in 0..count {
            for attempt in 0..200 {
                // Later attempts shrink the box so that a low camera still sees one whole.
                let shrink = 1.0 - 0.6 * (attempt as f64 / 200.0);
                let long = rng.random_range(0.15..0.6) * shrink;
                let aspect = if rng.random::<f64>() < opts.near_square_fraction {
                    rng.random_range(1.0..1.04)
                } else {
                    rng.random_range(1.05..2.5)
                };
                let short = (long / aspect).max(0.06);
                let spread = if k == 0 { 0.12 } else { 0.6 };
                let center = [look.x + rng.random_range(-spread..spread), look.y + rng.random_range(-spread..spread)];
                let yaw = rng.random_range(-90.0..90.0);
                let size = [long.max(short), short.min(long), rng.random_range(0.05..0.4) * shrink.max(0.5)];
                let b = BoxSpec::plain(center, yaw, size, rng.random());
                if self.fits(&b) {
                    self.boxes.push(b);
                    break;
                }
            }
        }
    }

    fn fits(&self, b: &BoxSpec) -> bool {
        let apart = self.boxes.iter().all(|o| {
            let d = Vector2::new(o.center_xy_m[0] - b.center_xy_m[0], o.center_xy_m[1] - b.center_xy_m[1]).norm();
            d > o.radius_m() + b.radius_m() + 0.05
        });
        apart && self.in_plain_view(b, &self.boxes)
    }

    /// True when the whole of `b` is in the image and its top's outline and
    /// each of `others`' hide nothing of each other.
    pub(crate) fn in_plain_view(&self, b: &BoxSpec, others: &[BoxSpec]) -> bool {
        let to_cam = self.camera_to_platform.inverse();
        let margin = 8.0;
        let visible = b.corners().iter().all(|p| {
            self.camera.project(&(to_cam * p)).is_some_and(|px| {
                px.x > margin
                    && px.y > margin
                    && px.x < self.camera.width as f64 - margin
                    && px.y < self.camera.height as f64 - margin
            })
        });
        // Every box's top outline must be in plain view: a box hidden in part
        // behind another cannot be measured, and its truth would be unfair.
        let origin = Point3::from(self.camera_to_platform.translation.vector);
        let unoccluded = |top_of: &BoxSpec, blocker: &BoxSpec| {
            top_of.top_outline_samples().iter().all(|p| !blocker.blocks(&origin, p))
        };
        let clear = others.iter().all(|o| o == b || (unoccluded(b, o) && unoccluded(o, b)));
        visible && clear
    }

    /// The rig a user would have for this mounting.
    pub fn rig(&self) -> Rig {
        Rig::over_platform(self.camera, self.camera_to_platform)
    }

    /// Ground truth as the `*.truth.json` object.
    pub fn truth_json(&self) -> serde_json::Value {
        let height = self.camera_to_platform.translation.vector.z;
        json!({
            "schema": "freightsense.synth-boxes.truth.v1",
            "seed": self.seed,
            "camera_height_m": height,
            "tilt_deg": self.tilt_deg,
            "boxes": self.boxes.iter().map(|b| json!({
                "yaw_deg": wrap_yaw_deg(b.yaw_deg),
                "center_m": b.top_center_m(),
                "size_m": b.size_m,
            })).collect::<Vec<_>>(),
        })
    }

    /// Renders the scene through the noise model: colour and depth.
    pub fn render(&self, noise: &D455Noise) -> (RgbImage, DepthImage) {
        self.render_through(&SensorModel::contract(*noise))
    }

    /// Renders the scene through a real camera's effects (shadows on the
    /// platform, the noise model, the occlusion band, holes on dark
    /// surfaces, the threshold filter, lighting): colour and depth.
    pub fn render_through(&self, model: &SensorModel) -> (RgbImage, DepthImage) {
        let lit = Lit { scene: self, shadow: model.shadow.as_ref() };
        let clean = render(&lit, &self.camera, &self.camera_to_platform);
        let cut_m = model.range_cut.map(|c| self.range_cut_m(c));
        model.apply(clean, &self.camera, self.seed, cut_m)
    }

    /// The z-depth where a threshold filter at `cut` (0: just past the deck
    /// under the optical axis, 1: past the floor) removes depth; never in
    /// front of any part of a box, whose truth would then be unfair.
    fn range_cut_m(&self, cut: f64) -> f64 {
        let t = self.camera_to_platform;
        let axis = t.rotation * Vector3::z();
        let at = |z: f64| (z - t.translation.vector.z) / axis.z;
        let (deck, floor) = (at(-self.deck.protrusion_m) + 0.05, at(FLOOR_Z) + 0.1);
        let to_cam = t.inverse();
        let boxes = self
            .boxes
            .iter()
            .chain(&self.under)
            .flat_map(|b| b.corners())
            .map(|p| (to_cam * p).z + 0.02)
            .fold(0.0, f64::max);
        (deck + cut * (floor - deck)).max(boxes)
    }

    /// Writes `NAME.rgb.png`, `NAME.depth.png`, `NAME.ply` (every
    /// `model.decimation`-th pixel in u and v, camera frame, with colour),
    /// `NAME.rig.json` and `NAME.truth.json` into `dir`.
    pub fn write(&self, dir: &Path, name: &str, model: &SensorModel) -> Result<()> {
        let (rgb, depth) = self.render_through(model);
        let comment = format!("freightsense synth boxes seed {} (camera optical frame, metres)", self.seed);
        write_scene(dir, name, (&rgb, &depth, &self.camera), model.decimation, &comment, self.rig(), self.truth_json())
    }

    /// Writes a conveyor run (see [`BoxScene::conveyor_run`]) as the
    /// RealSense wrapper would record it and as a frame folder: into `dir`,
    /// `recording.mcap` (colour, aligned depth and their CameraInfo on the
    /// wrapper's topics; with `points`, the cloud as PointCloud2 every
    /// `points`-th pixel; written as `options.writer` says), colour `<timestamp_ns>.png` and
    /// `depth/<timestamp_ns>.png`, `rig.json` and `truth.jsonl` (one line
    /// per frame, with `frame` and `timestamp_ns`). Frames are 0.1 s apart.
    pub fn write_conveyor_run(
        dir: &Path,
        scenes: &[BoxScene],
        noise: &D455Noise,
        options: &RunRecording,
    ) -> Result<serde_json::Value> {
        use freightsense::error::Error;
        use freightsense::io::mcap as topics;
        let depth_dir = dir.join("depth");
        std::fs::create_dir_all(&depth_dir).map_err(|e| Error::io(&depth_dir, e))?;
        let first = scenes.first().ok_or_else(|| Error::Invalid("a conveyor run needs a frame".into()))?;
        let mut w =
            freightsense::io::mcap_write::McapWriter::create_with(&dir.join("recording.mcap"), &options.writer)?;
        let mut truth = String::new();
        let frame_id = "camera_color_optical_frame";
        let info_depth = "/camera/camera/aligned_depth_to_color/camera_info";
        for (k, scene) in scenes.iter().enumerate() {
            let t = CONVEYOR_START_NS + k as u64 * CONVEYOR_PERIOD_NS;
            let (rgb, depth) = scene.render(noise);
            w.camera_info(topics::DEFAULT_CAMERA_INFO_TOPIC, t, frame_id, &scene.camera)?;
            w.camera_info(info_depth, t, frame_id, &scene.camera)?;
            w.colour(topics::DEFAULT_COLOUR_TOPIC, t, frame_id, &rgb)?;
            w.depth(topics::DEFAULT_DEPTH_TOPIC, t, frame_id, &depth)?;
            if let Some(stride) = options.points_stride {
                let cloud = depth.to_cloud_with(&scene.camera, stride)?;
                w.points(topics::DEFAULT_POINTS_TOPIC, t, frame_id, &cloud.points)?;
            }
            freightsense::io::image::save_rgb(&dir.join(format!("{t}.png")), &rgb)?;
            freightsense::io::image::save_depth(&depth_dir.join(format!("{t}.png")), &depth)?;
            let mut line = scene.truth_json();
            line["frame"] = json!(t.to_string());
            line["timestamp_ns"] = json!(t);
            truth += &(line.to_string() + "\n");
        }
        w.finish()?;
        let write = |name: &str, text: String| {
            let p = dir.join(name);
            std::fs::write(&p, text).map_err(|e| Error::io(&p, e))
        };
        write("rig.json", freightsense::io::json::pretty(&first.rig().to_json()))?;
        write("truth.jsonl", truth)?;
        Ok(json!({"frames": scenes.len(), "camera_height_m": first.camera_to_platform.translation.vector.z}))
    }

    fn platform_color(&self, x: f64, y: f64) -> [f64; 3] {
        let aluminium = [168.0, 171.0, 176.0];
        let g = |h: u64| (unit(h) - 0.5) * 10.0;
        let mx = ((x + PLATFORM_HALF[0]) / MODULE_PITCH).floor();
        let my = ((y + PLATFORM_HALF[1]) / MODULE_PITCH).floor();
        let lx = x + PLATFORM_HALF[0] - (mx + 0.5) * MODULE_PITCH;
        let ly = y + PLATFORM_HALF[1] - (my + 0.5) * MODULE_PITCH;
        // Module seams: dark gaps along the module borders.
        if MODULE_PITCH / 2.0 - lx.abs() < 0.004 || MODULE_PITCH / 2.0 - ly.abs() < 0.004 {
            return [45.0, 46.0, 50.0];
        }
        // Slots around the wheels: darker rectangles slightly larger than the wheels.
        if self.wheel_at(x, y, 0.012).is_some() {
            return [70.0, 70.0, 74.0];
        }
        let n = g(hash(7, (x * 500.0) as i64, (y * 500.0) as i64));
        [aluminium[0] + n, aluminium[1] + n, aluminium[2] + n]
    }

    /// The angle of the wheel whose footprint (grown by `grow`) covers `(x, y)`.
    fn wheel_at(&self, x: f64, y: f64, grow: f64) -> Option<f64> {
        let (d, angle) = self.wheel_near(x, y)?;
        let (dx, dy) = (d.x, d.y);
        let (a, b) = (dx * angle.cos() + dy * angle.sin(), -dx * angle.sin() + dy * angle.cos());
        let half = [self.deck.half_length_m(), self.deck.wheel_half_width_m];
        (a.abs() < half[0] + grow && b.abs() < half[1] + grow).then_some(angle)
    }

    /// Where `(x, y)` is from the centre of the wheel nearest it, and that
    /// wheel's rolling direction, on the platform.
    fn wheel_near(&self, x: f64, y: f64) -> Option<(Vector2<f64>, f64)> {
        if x.abs() > PLATFORM_HALF[0] || y.abs() > PLATFORM_HALF[1] {
            return None;
        }
        let mx = ((x + PLATFORM_HALF[0]) / MODULE_PITCH).floor();
        let my = ((y + PLATFORM_HALF[1]) / MODULE_PITCH).floor();
        let lx = x + PLATFORM_HALF[0] - (mx + 0.5) * MODULE_PITCH;
        let ly = y + PLATFORM_HALF[1] - (my + 0.5) * MODULE_PITCH;
        let si = (lx / WHEEL_OFFSET).round().clamp(-1.0, 1.0);
        let sj = (ly / WHEEL_OFFSET).round().clamp(-1.0, 1.0);
        let pattern = [0.0f64, 90.0, 45.0, -45.0];
        let angle = pattern[((si + 1.0) as usize + 3 * (sj + 1.0) as usize + (mx + my) as usize) % 4].to_radians();
        Some((Vector2::new(lx - si * WHEEL_OFFSET, ly - sj * WHEEL_OFFSET), angle))
    }

    /// The nearest hit of a ray on a round wheel (its tread or its side)
    /// above the plate: the wheels near where the ray crosses the tops' and
    /// the plate's heights.
    fn round_wheel_hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>, r: f64) -> Option<f64> {
        let plate = -self.deck.protrusion_m;
        let mut best: Option<f64> = None;
        for z in [0.0, plate] {
            let Some(t) = ray_plane_z(origin, dir, z) else { continue };
            let p = origin + dir * t;
            let Some((d, angle)) = self.wheel_near(p.x, p.y) else { continue };
            let (ca, sa) = (angle.cos(), angle.sin());
            // The wheel's frame: a along the rolling direction, b along the
            // axle, z up from the axle (at -r, the tops at 0).
            let (ox, oy) = (origin.x - (p.x - d.x), origin.y - (p.y - d.y));
            let (oa, ob) = (ox * ca + oy * sa, -ox * sa + oy * ca);
            let (da, db) = (dir.x * ca + dir.y * sa, -dir.x * sa + dir.y * ca);
            let oz = origin.z + r;
            let inside = |t: f64| (ob + t * db).abs() <= self.deck.wheel_half_width_m && origin.z + t * dir.z >= plate;
            // Tread: (oa + t da)² + (oz + t dz)² = r².
            let qa = da * da + dir.z * dir.z;
            let qb = 2.0 * (oa * da + oz * dir.z);
            let qc = oa * oa + oz * oz - r * r;
            let disc = qb * qb - 4.0 * qa * qc;
            if disc >= 0.0 && qa > 0.0 {
                let t = (-qb - disc.sqrt()) / (2.0 * qa);
                if t > 0.0 && inside(t) && best.is_none_or(|b| t < b) {
                    best = Some(t);
                }
            }
            // Sides: the discs at b = ±half width.
            if db.abs() > 1e-12 {
                for side in [-1.0, 1.0] {
                    let t = (side * self.deck.wheel_half_width_m - ob) / db;
                    let (a, z) = (oa + t * da, origin.z + t * dir.z);
                    if t > 0.0 && a * a + (z + r).powi(2) <= r * r && z >= plate && best.is_none_or(|b| t < b) {
                        best = Some(t);
                    }
                }
            }
        }
        best
    }

    fn box_color(&self, b: &BoxSpec, local: &Vector3<f64>, normal: &Vector3<f64>) -> [f64; 3] {
        let c = self.box_print(b, local, normal);
        // A rounded top edge turns away from the overhead light.
        let d = (b.size_m[0] / 2.0 - local.x.abs()).min(b.size_m[1] / 2.0 - local.y.abs());
        if normal.z > 0.5 && d < b.edge_round_m {
            let shade = 0.7 + 0.3 * d / b.edge_round_m;
            return c.map(|v| v * shade);
        }
        c
    }

    fn box_print(&self, b: &BoxSpec, local: &Vector3<f64>, normal: &Vector3<f64>) -> [f64; 3] {
        let t = b.texture_seed;
        let tint = (unit(hash(t, 1, 0)) - 0.5) * 30.0;
        let kraft = [182.0 + tint, 138.0 + tint * 0.8, 92.0 + tint * 0.6];
        if normal.z < 0.5 {
            // Sides are lit less than the top by the overhead light.
            let shade = 0.62 + 0.1 * normal.x.abs();
            return kraft.map(|c| c * shade);
        }
        let (a, s) = (local.x, local.y);
        let (half_a, half_s) = (b.size_m[0] / 2.0, b.size_m[1] / 2.0);
        // Tape along the long axis, over the flaps' seam.
        if unit(hash(t, 2, 0)) < 0.8 && s.abs() < 0.024 {
            return [202.0 + tint * 0.5, 168.0 + tint * 0.5, 118.0];
        }
        // A shipping label with a barcode.
        let la = (unit(hash(t, 3, 0)) - 0.5) * (half_a - 0.06).max(0.0);
        let ls = if unit(hash(t, 4, 0)) < 0.5 { 0.5 } else { -0.5 } * (half_s * 0.5).max(0.03);
        let (du, dv) = (a - la, s - ls);
        if du.abs() < 0.05 && dv.abs() < 0.035 {
            if dv > 0.005 && du.abs() < 0.042 {
                let stripe = (du / 0.0018).floor() as i64;
                if hash(t, 5, stripe).is_multiple_of(3) {
                    return [25.0, 25.0, 28.0];
                }
            }
            return [236.0, 236.0, 230.0];
        }
        // Printed lines and marks.
        for k in 0..3 {
            let h = hash(t, 10 + k, 0);
            if unit(h) < 0.5 {
                continue;
            }
            let ang = unit(hash(t, 20 + k, 0)) * std::f64::consts::PI;
            let off = (unit(hash(t, 30 + k, 0)) - 0.5) * half_s;
            let d = -a * ang.sin() + s * ang.cos() - off;
            if d.abs() < 0.003 && a.abs() < half_a * 0.8 && s.abs() < half_s * 0.8 {
                return [70.0, 52.0, 40.0];
            }
        }
        let grain = (unit(hash(t, (a * 800.0) as i64, (s * 800.0) as i64)) - 0.5) * 8.0;
        kraft.map(|c| c + grain)
    }
}

impl Scene for BoxScene {
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (k, b) in self.boxes.iter().chain(&self.under).enumerate() {
            let to_local = b.local_frame().inverse();
            let o = to_local * origin;
            let d = to_local.rotation * dir;
            let half = Vector3::new(b.size_m[0] / 2.0, b.size_m[1] / 2.0, b.size_m[2] / 2.0);
            let hit = if b.shaped() {
                let bottom = Vector3::new(0.0, 0.0, half.z);
                b.shaped_hit(&(o + bottom), &d).map(|(t, n)| (t, n, o + d * t))
            } else {
                ray_box(&o, &d, &half).map(|(t, n)| (t, n, o + d * t))
            };
            if let Some((t, n, local)) = hit
                && best.is_none_or(|h| t < h.t)
            {
                best = Some(Hit { t, rgb: self.box_color(b, &local.coords, &n), id: k as u32 + 1 });
            }
        }
        if best.is_some() {
            return best;
        }
        let wheel = match self.deck.wheel_radius_m {
            Some(r) => self.round_wheel_hit(origin, dir, r),
            None => ray_plane_z(origin, dir, 0.0).filter(|&t| {
                let p = origin + dir * t;
                self.wheel_at(p.x, p.y, 0.0).is_some()
            }),
        };
        if let Some(t) = wheel {
            let p = origin + dir * t;
            let hub = (p.x * 300.0).sin() * 12.0;
            return Some(Hit { t, rgb: [38.0 + hub.abs(), 38.0, 42.0], id: 0 });
        }
        if let Some(t) = ray_plane_z(origin, dir, -self.deck.protrusion_m) {
            let p = origin + dir * t;
            if p.x.abs() < PLATFORM_HALF[0] && p.y.abs() < PLATFORM_HALF[1] {
                return Some(Hit { t, rgb: self.platform_color(p.x, p.y), id: 0 });
            }
        }
        ray_plane_z(origin, dir, FLOOR_Z).map(|t| Hit { t, rgb: [60.0, 62.0, 58.0], id: 0 })
    }
}

/// A box scene under a light whose shadows the boxes cast on the platform.
struct Lit<'a> {
    scene: &'a BoxScene,
    shadow: Option<&'a Shadow>,
}

impl Scene for Lit<'_> {
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        let mut hit = self.scene.hit(origin, dir)?;
        if let Some(shadow) = self.shadow
            && hit.id == 0
        {
            let p = origin + dir * hit.t;
            let blocked = shadow
                .lights
                .iter()
                .filter(|l| self.scene.boxes.iter().chain(&self.scene.under).any(|b| b.blocks(l, &p)))
                .count();
            let gain = 1.0 - shadow.strength * blocked as f64 / shadow.lights.len().max(1) as f64;
            hit.rgb = hit.rgb.map(|c| c * gain);
        }
        Some(hit)
    }
}

/// Writes one rendered scene into `dir`: `NAME.rgb.png`, `NAME.depth.png`,
/// `NAME.ply` (every `stride`-th pixel in u and v, camera frame, with
/// colour, `comment` in its header), `NAME.rig.json` and `NAME.truth.json`
/// (`truth` with the PLY's `ply_stride`).
pub(crate) fn write_scene(
    dir: &Path,
    name: &str,
    (rgb, depth, camera): (&RgbImage, &DepthImage, &CameraModel),
    stride: u32,
    comment: &str,
    rig: Rig,
    mut truth: serde_json::Value,
) -> Result<()> {
    use freightsense::error::Error;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    freightsense::io::image::save_rgb(&dir.join(format!("{name}.rgb.png")), rgb)?;
    freightsense::io::image::save_depth(&dir.join(format!("{name}.depth.png")), depth)?;
    let cloud = colored_cloud(depth, rgb, camera, stride);
    freightsense::io::ply::write_ply(&dir.join(format!("{name}.ply")), &cloud, comment)?;
    let write_json = |file: String, v: serde_json::Value| -> Result<()> {
        let p = dir.join(file);
        std::fs::write(&p, freightsense::io::json::pretty(&v)).map_err(|e| Error::io(&p, e))
    };
    write_json(format!("{name}.rig.json"), rig.to_json())?;
    truth["ply_stride"] = json!(stride);
    write_json(format!("{name}.truth.json"), truth)
}

/// The camera-frame cloud of a depth image with each point's colour.
pub fn colored_cloud(depth: &DepthImage, rgb: &RgbImage, camera: &CameraModel, stride: u32) -> PointCloud {
    let grid = camera.normalized_grid();
    let stride = stride.max(1);
    let mut points = Vec::new();
    let mut colors = Vec::new();
    for v in (0..depth.height).step_by(stride as usize) {
        for u in (0..depth.width).step_by(stride as usize) {
            if let Some(z) = depth.metres(u, v) {
                let [x, y] = grid[(v * depth.width + u) as usize];
                points.push([x * z as f32, y * z as f32, z as f32]);
                colors.push(rgb.get_pixel(u, v).0);
            }
        }
    }
    PointCloud { frame: freightsense::cloud::CloudFrame::Camera, points, colors: Some(colors) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_is_deterministic_and_boxes_are_in_view() {
        let opts = BoxSceneOptions::default();
        let a = BoxScene::sample(42, &opts);
        assert_eq!(a, BoxScene::sample(42, &opts));
        assert!(!a.boxes.is_empty());
        let to_cam = a.camera_to_platform.inverse();
        for b in &a.boxes {
            assert!(b.size_m[0] >= b.size_m[1]);
            for c in b.corners() {
                let px = a.camera.project(&(to_cam * c)).unwrap();
                assert!(px.x > 0.0 && px.y > 0.0 && px.x < 1280.0 && px.y < 720.0);
            }
        }
        let h = a.camera_to_platform.translation.vector.z;
        assert!((0.9..1.4).contains(&h));
    }

    #[test]
    fn clean_render_puts_the_box_top_at_its_height() {
        let mut scene = BoxScene::sample(5, &BoxSceneOptions { width: 320, height: 180, ..Default::default() });
        scene.boxes.truncate(1);
        let (_, depth) = scene.render(&D455Noise::none());
        let b = scene.boxes[0];
        let top = Point3::new(b.center_xy_m[0], b.center_xy_m[1], b.size_m[2]);
        let cam = scene.camera_to_platform.inverse() * top;
        let px = scene.camera.project(&cam).unwrap();
        let z = depth.metres(px.x.round() as u32, px.y.round() as u32).unwrap();
        // One millimetre of quantisation, plus the tilt across half a pixel.
        assert!((z - cam.z).abs() < 0.003, "{z} vs {}", cam.z);
    }
}
