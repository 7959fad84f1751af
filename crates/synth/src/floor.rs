//! An empty platform (a flat, textured conveying surface) seen by a D455-like
//! camera 0.9–1.5 m above it, straight down or tilted up to 15°: the frames a
//! user takes to make or check a camera mounting.

use super::noise::D455Noise;
use super::render::{Hit, Scene, ray_plane_z, render};
use freightsense::camera::CameraModel;
use freightsense::depth::DepthImage;
use freightsense::io::rig::Rig;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The camera over an empty platform.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorScene {
    /// Seed it was sampled from.
    pub seed: u64,
    /// Intrinsics.
    pub camera: CameraModel,
    /// The true mounting.
    pub camera_to_platform: Isometry3<f64>,
}

impl FloorScene {
    /// Samples a mounting: height 0.9–1.5 m, tilt 0–15° about a random
    /// horizontal axis, any yaw.
    pub fn sample(seed: u64, width: u32, height: u32) -> FloorScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let h = rng.random_range(0.9..1.5);
        let tilt = rng.random_range(0.0f64..15.0).to_radians();
        let (psi, phi) = (rng.random_range(0.0..std::f64::consts::TAU), rng.random_range(0.0..std::f64::consts::TAU));
        let down = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            Vector3::new(psi.cos(), psi.sin(), 0.0),
            Vector3::new(psi.sin(), -psi.cos(), 0.0),
            -Vector3::z(),
        ]));
        let rot =
            Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(phi.cos(), phi.sin(), 0.0)), tilt) * down;
        let t = Isometry3::from_parts(
            Translation3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), h),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        FloorScene { seed, camera: super::d455_camera(width, height), camera_to_platform: t }
    }

    /// The same scene with the camera moved: rotated by `tilt_deg` about a
    /// horizontal axis through the camera, and shifted `up_m` upwards.
    pub fn knocked(&self, tilt_deg: f64, up_m: f64, axis_deg: f64) -> FloorScene {
        let a = axis_deg.to_radians();
        let turn = UnitQuaternion::from_axis_angle(
            &Unit::new_normalize(Vector3::new(a.cos(), a.sin(), 0.0)),
            tilt_deg.to_radians(),
        );
        let mut t = self.camera_to_platform;
        t.rotation = turn * t.rotation;
        t.translation.vector.z += up_m;
        FloorScene { camera_to_platform: t, ..self.clone() }
    }

    /// The rig of this mounting.
    pub fn rig(&self) -> Rig {
        Rig::over_platform(self.camera, self.camera_to_platform)
    }

    /// The depth frame through the noise model (`noise_seed` varies the noise only).
    pub fn render_depth(&self, noise: &D455Noise, noise_seed: u64) -> DepthImage {
        let clean = render(self, &self.camera, &self.camera_to_platform);
        noise.apply_depth(&clean.depth, self.camera.width, self.camera.height, 0.001, noise_seed)
    }
}

impl Scene for FloorScene {
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        ray_plane_z(origin, dir, 0.0).map(|t| {
            let p = origin + dir * t;
            let checker = (((p.x / 0.1).floor() + (p.y / 0.1).floor()) as i64).rem_euclid(2) as f64;
            Hit { t, rgb: [120.0 + 60.0 * checker, 120.0 + 60.0 * checker, 125.0], id: 0 }
        })
    }
}

/// One scene of [`evaluate_mounting`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountRow {
    /// Scene seed.
    pub seed: u64,
    /// True camera height, metres.
    pub height_m: f64,
    /// Fitted minus true camera height, metres.
    pub height_error_m: f64,
    /// Angle between the fitted and the true surface normal, degrees.
    pub tilt_error_deg: f64,
    /// The untouched mounting passes `rig check`.
    pub untouched_ok: bool,
    /// The mounting knocked by 0.5° is flagged.
    pub knocked_flagged: bool,
    /// The mounting moved 5 mm up is flagged.
    pub moved_flagged: bool,
}

/// `rig fit` and `rig check` on scenes `first..first + count`: the fitted
/// mounting against the truth, and the check of the true rig against the
/// untouched frame, a frame knocked by 0.5° and one moved by 5 mm (default
/// thresholds 0.5° and 5 mm).
pub fn evaluate_mounting(first: u64, count: u64, width: u32, height: u32) -> Vec<MountRow> {
    use freightsense::height_layers::Rays;
    use freightsense::rig::{SurfaceParams, check_mount, fit_surface};
    let noise = D455Noise::default();
    let params = SurfaceParams::default();
    (first..first + count)
        .map(|seed| {
            let scene = FloorScene::sample(seed, width, height);
            let rays = Rays::of(&scene.camera);
            let fit =
                |s: &FloorScene| fit_surface(&s.render_depth(&noise, seed ^ 0xF1), &rays, &params).expect("a floor");
            let f = fit(&scene);
            let true_plane = freightsense::height_layers::platform_plane(&scene.camera_to_platform);
            let flagged = |s: &FloorScene| !check_mount(&fit(s), &scene.camera_to_platform, 0.5, 0.005).ok;
            MountRow {
                seed,
                height_m: scene.camera_to_platform.translation.vector.z,
                height_error_m: f.camera_height_m - scene.camera_to_platform.translation.vector.z,
                tilt_error_deg: true_plane.normal.angle(&f.fit.plane.normal).to_degrees(),
                untouched_ok: check_mount(&f, &scene.camera_to_platform, 0.5, 0.005).ok,
                knocked_flagged: flagged(&scene.knocked(0.5, 0.0, seed as f64 * 37.0)),
                moved_flagged: flagged(&scene.knocked(0.0, 0.005, 0.0)),
            }
        })
        .collect()
}

/// One scene of [`evaluate_deck_mounting`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckRow {
    /// Scene seed.
    pub seed: u64,
    /// How far the wheel tops stand out of the plate, metres.
    pub protrusion_m: f64,
    /// The wheels' radius, metres.
    pub wheel_radius_m: f64,
    /// Fitted minus true camera height above the wheel tops, metres.
    pub height_error_m: f64,
    /// Angle between the fitted and the true surface normal, degrees.
    pub tilt_error_deg: f64,
    /// The plate offset found (`None`: the plate was taken as the surface).
    pub offset_m: Option<f64>,
    /// The fit's stated σ of the height, metres.
    pub sigma_height_m: f64,
}

/// The first seed of an omni-wheel deck split: seeds apart from the box
/// scenes' and the camera effects of [`crate::eval::BoxSplit`].
pub fn deck_first_seed(split: crate::eval::BoxSplit) -> u64 {
    split.first_seed() + 5_000
}

/// The empty omni-wheel deck of `seed` (a box scene's mounting, no boxes,
/// [`crate::boxes::Deck::sample`]'s wheels) and its depth through the split's
/// camera effects.
pub fn empty_deck(
    split: crate::eval::BoxSplit,
    seed: u64,
    width: u32,
    height: u32,
) -> (crate::boxes::BoxScene, DepthImage) {
    use crate::boxes::{BoxScene, BoxSceneOptions, Deck};
    let model = split.model(seed);
    let opts = BoxSceneOptions { width, height, tilted_fraction: model.tilted_fraction, ..Default::default() };
    let mut scene = BoxScene::sample(seed, &opts);
    scene.boxes.clear();
    scene.deck = Deck::sample(&mut ChaCha8Rng::seed_from_u64(seed ^ 0xDEC));
    let (_, depth) = scene.render_through(&model);
    (scene, depth)
}

/// `rig fit` on empty omni-wheel decks (round wheels 8–35 mm out of the
/// plate, [`crate::boxes::Deck::sample`]) seen through a split's camera
/// effects: the fitted surface against the wheel tops.
pub fn evaluate_deck_mounting(split: crate::eval::BoxSplit, count: u64, width: u32, height: u32) -> Vec<DeckRow> {
    use freightsense::height_layers::Rays;
    use freightsense::rig::{SurfaceParams, fit_surface};
    let first = deck_first_seed(split);
    (first..first + count)
        .map(|seed| {
            let (scene, depth) = empty_deck(split, seed, width, height);
            let fit = fit_surface(&depth, &Rays::of(&scene.camera), &SurfaceParams::default());
            let true_plane = freightsense::height_layers::platform_plane(&scene.camera_to_platform);
            let truth = scene.camera_to_platform.translation.vector.z;
            match fit {
                Ok(f) => DeckRow {
                    seed,
                    protrusion_m: scene.deck.protrusion_m,
                    wheel_radius_m: scene.deck.wheel_radius_m.unwrap_or(f64::NAN),
                    height_error_m: f.camera_height_m - truth,
                    tilt_error_deg: true_plane.normal.angle(&f.fit.plane.normal).to_degrees(),
                    offset_m: f.conveying.filter(|c| c.measured).map(|c| c.offset_m),
                    sigma_height_m: f.sigma_height_m,
                },
                Err(_) => DeckRow {
                    seed,
                    protrusion_m: scene.deck.protrusion_m,
                    wheel_radius_m: scene.deck.wheel_radius_m.unwrap_or(f64::NAN),
                    height_error_m: f64::INFINITY,
                    tilt_error_deg: f64::INFINITY,
                    offset_m: None,
                    sigma_height_m: f64::INFINITY,
                },
            }
        })
        .collect()
}
