//! freightsense: logistics vision on recorded RGB-D, point-cloud and MCAP
//! files. The library holds every algorithm as plain functions over plain
//! types; the `freightsense` binary only reads inputs, calls them and writes
//! JSON. Units, frames and formats follow `docs/CONVENTIONS.md`.

pub mod camera;
pub mod cloud;
pub mod depth;
pub mod edges;
pub mod error;
pub mod fusion;
pub mod geometry;
pub mod height;
pub mod hough;
pub mod io;
pub mod mounting;
pub mod odometry;
pub mod platform;
pub mod pose;
pub mod rig;
pub mod serial;
pub mod synth;
pub mod tags;
pub mod viz;

pub use error::{Error, ErrorKind, Result};
