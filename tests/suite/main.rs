//! The subcommands' integration tests, one module per test file, in one
//! binary: one build and link instead of fourteen. `tests/bad_input.rs` (run
//! again under the release profile) and `tests/fuzz.rs` (its own allocator)
//! stay apart.

#[path = "../common/mod.rs"]
mod common;

mod accuracy;
mod cloud_obb;
mod contract;
mod deploy;
mod detect;
mod fuse;
mod grasp;
mod guide;
mod height_layers;
mod mcap_integrity;
mod occupancy_grid;
mod panic_sites;
mod plan_wheels;
mod ply_real;
mod recordings;
mod rig;
mod send;
mod shard;
mod tag_pose;
mod topics;
mod vo_odometry;
