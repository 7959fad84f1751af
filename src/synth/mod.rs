//! The deterministic scene generator: scenes with known truth, rendered by a
//! D455-like RGB-D camera with the contract's noise model, so every algorithm
//! is measured against ground truth.

pub mod boxes;
pub mod eval;
pub mod height_eval;
pub mod noise;
pub mod render;
pub mod trailer;

pub use noise::D455Noise;
