//! AprilTags: detection by the reference library, the 6-DoF pose of each tag,
//! the robot's pose from a map of tags, and cart docking points.

pub mod detector;
pub mod pose;

pub use detector::{Detection, Detector, DetectorParams, Family, FamilyLayout};
