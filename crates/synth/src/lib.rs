//! freightsense-synth, behind `freightsense synth`: the deterministic scene
//! generator. Scenes with known truth, rendered by a D455-like RGB-D camera
//! with the contract's noise model (and, in [`sensor`], a real camera's
//! effects), and the evaluation harnesses ([`eval`], [`height_eval`],
//! [`tag_eval`], [`room`]'s step errors) that measure the library's
//! algorithms against that truth. Apart from the library, so the product's
//! API exports no evaluation code.

pub mod boxes;
pub mod eval;
pub mod floor;
pub mod grasp;
pub mod height_eval;
pub mod noise;
pub mod obstacles;
pub mod odometry;
pub mod plan_cases;
pub mod render;
pub mod room;
pub mod sensor;
pub mod tag_eval;
pub mod tags;
pub mod texture;
pub mod touching;
pub mod trailer;

pub use noise::D455Noise;

/// The generator's colour camera: a pinhole with fx = fy = width / 2 (90°
/// horizontal field of view, as the D455's colour stream), centred.
pub fn d455_camera(width: u32, height: u32) -> freightsense::camera::CameraModel {
    let (w, h) = (width as f64, height as f64);
    freightsense::camera::CameraModel::pinhole(width, height, w / 2.0, w / 2.0, (w - 1.0) / 2.0, (h - 1.0) / 2.0)
}
