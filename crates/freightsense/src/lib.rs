//! freightsense: logistics vision on recorded RGB-D, point-cloud and MCAP
//! files. The library holds every algorithm as plain functions over plain
//! types; the `freightsense` binary only reads inputs, calls them and writes
//! JSON. Units, frames and formats follow `docs/CONVENTIONS.md`.
//!
//! One module per subcommand's algorithm, named after it (`cloud_obb`, `detect`,
//! `hough_angle`, `fuse`, `grasp`, `height_layers`, `occupancy_grid`, `plan_wheels`, `send`, `tag_pose`,
//! `rig`, `vo_odometry`); the pieces they share are `camera`, `cloud`,
//! `depth`, `geometry`, `io` and `viz`. The scene generator that measures
//! them is its own crate, `freightsense-synth`.

pub mod camera;
pub mod cloud;
pub mod cloud_obb;
pub mod depth;
pub mod detect;
pub mod error;
pub mod fuse;
pub mod geometry;
pub mod grasp;
pub mod height_layers;
pub mod hough_angle;
pub mod io;
pub mod merge;
pub mod occupancy_grid;
pub mod plan_wheels;
pub mod rig;
pub mod send;
pub mod tag_pose;
pub mod viz;
pub mod vo_odometry;

pub use error::{Error, ErrorKind, Result};
