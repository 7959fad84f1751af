//! `tag-pose`: AprilTags: detection by the reference library, the 6-DoF pose of each tag,
//! the robot's pose from a map of tags, and cart docking points.

pub mod detector;
pub mod map;
pub mod pose;
pub mod refine;
pub mod second_pass;

pub use detector::{
    Detector, DetectorParams, Family, FamilyLayout, MinContrast, Pass, TagDetection, flat_window_range,
};
pub use map::{Cart, Combine, Dock, MappedTag, RobotPose, TagFix, TagKey, TagMap};
pub use pose::{TagPose, estimate_tag_pose};

use crate::camera::CameraModel;
use image::{GrayImage, RgbImage};
use std::collections::BTreeMap;

/// When a tag's pose is flagged ambiguous: its mirror solution explains the
/// corners nearly as well relatively (`ambiguity_ratio` above `max_ratio`) or
/// absolutely (its error below `min_alternative_px`, within what the
/// detector's corner noise of 0.1–0.3 px can produce), so a flip cannot be
/// ruled out. Over generated scenes the absolute test catches every flipped
/// pose that the ratio alone lets through (docs/BENCHMARKS.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ambiguity {
    /// Largest `ambiguity_ratio` of a sure pose.
    pub max_ratio: f64,
    /// Smallest reprojection error of the mirror solution for a sure pose, pixels.
    pub min_alternative_px: f64,
}

impl Default for Ambiguity {
    fn default() -> Self {
        Ambiguity { max_ratio: 0.5, min_alternative_px: 0.5 }
    }
}

impl Ambiguity {
    /// Whether a pose is ambiguous by this rule.
    pub fn flags(&self, pose: &TagPose) -> bool {
        pose.ambiguity_ratio > self.max_ratio || pose.alternative_error_px < self.min_alternative_px
    }
}

/// Tag sizes: one for every tag, and per-tag exceptions.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TagSizes {
    /// The side of any tag not listed, metres.
    pub default_m: Option<f64>,
    /// Per-tag sides, metres.
    pub by_tag: BTreeMap<TagKey, f64>,
}

impl TagSizes {
    /// The side of one tag, if known.
    pub fn of(&self, key: &TagKey) -> Option<f64> {
        self.by_tag.get(key).copied().or(self.default_m)
    }
}

/// A detected tag with its pose (when its size is known and the corners allow one).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// What the detector found.
    pub detection: TagDetection,
    /// The side used for the pose, metres.
    pub size_m: Option<f64>,
    /// The pose, if any.
    pub pose: Option<TagPose>,
    /// Whether the pose's mirror solution is nearly as good (see [`Ambiguity`]).
    pub ambiguous: bool,
}

impl Observation {
    /// The tag's identity.
    pub fn key(&self) -> TagKey {
        TagKey { family: self.detection.family, id: self.detection.id }
    }
}

/// Grey levels from RGB by ITU-R BT.601 (`0.299 R + 0.587 G + 0.114 B`), in
/// OpenCV's fixed point: the weights the reference library's users feed it
/// (OpenCV, PIL) and JPEG's own luma, where the `image` crate's `to_luma8`
/// uses BT.709's and moves corners by up to 0.9 px on real photos.
pub fn gray_bt601(rgb: &RgbImage) -> GrayImage {
    let (w, h) = rgb.dimensions();
    let data = rgb
        .as_raw()
        .chunks_exact(3)
        .map(|p| ((p[0] as u32 * 4899 + p[1] as u32 * 9617 + p[2] as u32 * 1868 + 8192) >> 14) as u8)
        .collect();
    GrayImage::from_raw(w, h, data).expect("one grey value per pixel")
}

/// How detections become poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseParams {
    /// When a pose counts as ambiguous.
    pub ambiguity: Ambiguity,
    /// Refine the corners from the whole edges before the pose (see [`refine`]).
    pub refine_corners: bool,
}

impl Default for PoseParams {
    fn default() -> Self {
        PoseParams { ambiguity: Ambiguity::default(), refine_corners: true }
    }
}

/// Detects the tags in a grey image and estimates each one's pose.
pub fn observe(
    detector: &mut Detector,
    gray: &GrayImage,
    camera: &CameraModel,
    sizes: &TagSizes,
    params: &PoseParams,
) -> Vec<Observation> {
    // The second pass's tags are refined on the image it decoded them from,
    // where a thin dark line across an edge no longer pulls the edge fit.
    let (detections, closed) = detector.detect_passes(gray);
    detections
        .into_iter()
        .map(|mut detection| {
            if params.refine_corners {
                let cells = detection.family.width_at_border();
                let img = match (&closed, detection.pass) {
                    (Some(c), Pass::Second) => c,
                    _ => gray,
                };
                if let Some(c) = refine::refine_corners(img, camera, &detection.corners_px, cells) {
                    detection.corners_px = c;
                }
            }
            let ambiguity = &params.ambiguity;
            let key = TagKey { family: detection.family, id: detection.id };
            let size_m = sizes.of(&key);
            let pose = size_m.and_then(|s| estimate_tag_pose(camera, &detection.corners_px, s));
            let ambiguous = pose.as_ref().is_some_and(|p| ambiguity.flags(p));
            Observation { detection, size_m, pose, ambiguous }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bt601_keeps_grey_and_weighs_green_most() {
        let img = RgbImage::from_raw(3, 1, vec![77, 77, 77, 255, 0, 0, 0, 255, 0]).unwrap();
        let g = gray_bt601(&img);
        assert_eq!(g.as_raw(), &vec![77, 76, 150]);
    }
}
