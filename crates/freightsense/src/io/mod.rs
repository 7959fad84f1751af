//! Reading and writing the contract's file formats. Every function names the
//! file in its errors.

pub mod detections;
pub mod foxglove;
pub mod frames;
pub mod image;
pub mod json;
pub mod map_server;
pub mod mcap;
pub mod mcap_write;
pub mod messages;
pub mod parquet;
pub mod ply;
pub mod rig;
pub mod shard;
