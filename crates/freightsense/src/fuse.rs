//! `fuse`: the box pose from the cloud and the image together.
//!
//! The cloud knows where the box is and which side is long; the image knows
//! where its top edges are to a fraction of a pixel. So the cloud's top
//! rectangle, projected into the image, picks the image lines that are box
//! edges (platform seams, wheel slots, tape and labels are not where the
//! outline is), each chosen line is mapped onto the box's top plane through
//! the camera model (a tilted camera's perspective then biases nothing) by
//! [`crate::hough_angle`], and the fused yaw keeps only image edges the cloud
//! confirms.

use crate::geometry::{P2, angle_diff_deg, wrap_square_yaw_deg, wrap_yaw_deg};
use crate::hough_angle::{CloudBox, ImageParams, ImageResult, SideEdge, View, box_in_image, combined_yaw, image_path};
use image::RgbImage;
use serde::Serialize;

/// Which rule gave the fused yaw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// Image and cloud agreed: their weighted mean.
    Fused,
    /// The cloud alone (no image side it could confirm). There is no
    /// image-only outcome: an image angle the cloud cannot confirm is not
    /// trusted (docs/CONVENTIONS.md).
    Cloud,
}

/// The fusion rules' settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuseParams {
    /// Image and cloud yaw agree within this, degrees.
    pub agree_deg: f64,
    /// An image side counts only if it lies within this of the cloud's side, metres.
    pub max_offset_m: f64,
    /// Weight of the image yaw against the cloud's (1 = equal).
    pub image_weight: f64,
}

impl Default for FuseParams {
    fn default() -> Self {
        FuseParams { agree_deg: 1.0, max_offset_m: 0.012, image_weight: 1.0 }
    }
}

/// The fused pose of one box.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FusedBox {
    /// Fused yaw of the long side, degrees.
    pub yaw_deg: f64,
    /// Centre of the top face, platform frame (the cloud's), metres.
    pub center_m: [f64; 3],
    /// Long, short, height (the cloud's), metres.
    pub size_m: [f64; 3],
    /// Whether the top is square (yaw then wraps to `[-45, 45)`).
    pub square: bool,
    /// Which rule fired.
    pub source: Source,
    /// The image's yaw from the edges the cloud confirmed, degrees.
    pub image_yaw_deg: Option<f64>,
    /// The cloud's yaw, degrees.
    pub cloud_yaw_deg: f64,
    /// Image sides confirmed by the cloud, of those matched.
    #[serde(rename = "confirmed_side_count")]
    pub sides_confirmed: usize,
    /// Image sides matched to the outline.
    #[serde(rename = "matched_side_count")]
    pub sides_matched: usize,
    /// Why that rule fired.
    pub decision: String,
}

/// Fuses one box's cloud pose with the image sides found for it.
///
/// An image side is a box edge only if the cloud confirms it: parallel to
/// the cloud's side (within `agree_deg`, modulo 90° so the cloud alone says
/// which side is long) and lying within `max_offset_m` of it on the top
/// plane. The confirmed sides' yaw is averaged with the cloud's, the image
/// weighted `image_weight` times (its edges are sub-pixel, the cloud's are a
/// few millimetres); with no confirmed side the cloud's yaw stands.
pub fn fuse(cloud: &CloudBox, sides: &[SideEdge], p: &FuseParams) -> FusedBox {
    let corners = cloud.top_corners();
    let confirmed: Vec<SideEdge> = sides
        .iter()
        .filter(|s| {
            let d = s.direction_deg + if s.side % 2 == 1 { 90.0 } else { 0.0 };
            let parallel = angle_diff_deg(d, cloud.yaw_deg, 180.0) <= p.agree_deg;
            let (a, b) = (corners[s.side % 4], corners[(s.side + 1) % 4]);
            let (a, b) = (P2::new(a.x, a.y), P2::new(b.x, b.y));
            let mid = P2::new(0.5 * (s.start_m[0] + s.end_m[0]), 0.5 * (s.start_m[1] + s.end_m[1]));
            let side = crate::geometry::Line2 { point: a, dir: (b - a).normalize() };
            parallel && side.distance(&mid) <= p.max_offset_m
        })
        .copied()
        .collect();
    let image_yaw = combined_yaw(&confirmed, cloud.square);
    let wrap = |y: f64| if cloud.square { wrap_square_yaw_deg(y) } else { wrap_yaw_deg(y) };
    let (yaw, source, decision) = match image_yaw {
        Some(iy) => {
            let diff = crate::geometry::wrap_deg(iy - cloud.yaw_deg, -90.0, 180.0);
            let w = p.image_weight;
            let yaw = wrap(cloud.yaw_deg + diff * w / (w + 1.0));
            (
                yaw,
                Source::Fused,
                format!(
                    "{} of {} image sides confirmed by the cloud (parallel within {}°, within {} m of its side); \
                     image {:.3}° and cloud {:.3}° differ by {:.3}°: weighted mean, image ×{}",
                    confirmed.len(),
                    sides.len(),
                    p.agree_deg,
                    p.max_offset_m,
                    iy,
                    cloud.yaw_deg,
                    diff.abs(),
                    w
                ),
            )
        }
        None if sides.is_empty() => {
            (cloud.yaw_deg, Source::Cloud, "no image edge along the box's outline: the cloud's yaw".to_string())
        }
        None => (
            cloud.yaw_deg,
            Source::Cloud,
            format!(
                "{} image side(s) found, none confirmed by the cloud (parallel within {}°, within {} m of its \
                 side): not box edges, the cloud's yaw",
                sides.len(),
                p.agree_deg,
                p.max_offset_m
            ),
        ),
    };
    FusedBox {
        yaw_deg: yaw,
        center_m: cloud.center_m,
        size_m: cloud.size_m,
        square: cloud.square,
        source,
        image_yaw_deg: image_yaw,
        cloud_yaw_deg: cloud.yaw_deg,
        sides_confirmed: confirmed.len(),
        sides_matched: sides.len(),
        decision,
    }
}

/// One box through the image path and the fusion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoxFusion {
    /// The fused pose.
    pub fused: FusedBox,
    /// The image path's findings (`None` when the box is not in the image).
    pub image: Option<ImageResult>,
}

/// The image path and the fusion for each cloud box of a frame.
pub fn fuse_frame(
    rgb: &RgbImage,
    view: &View,
    boxes: &[CloudBox],
    margin_px: f64,
    image: &ImageParams,
    rules: &FuseParams,
) -> Vec<BoxFusion> {
    boxes
        .iter()
        .map(|b| {
            let found = box_in_image(view, b, margin_px).map(|(outline, roi)| {
                image_path(rgb, roi, Some(&outline), Some((view, b.center_m[2])), b.square, image)
            });
            let sides = found.as_ref().map(|r| r.sides.as_slice()).unwrap_or(&[]);
            BoxFusion { fused: fuse(b, sides, rules), image: found }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn side(side: usize, a: [f64; 2], b: [f64; 2]) -> SideEdge {
        let d = [b[0] - a[0], b[1] - a[1]];
        SideEdge {
            side,
            line: 0,
            image_angle_deg: 0.0,
            start_m: [a[0], a[1], 0.2],
            end_m: [b[0], b[1], 0.2],
            direction_deg: wrap_yaw_deg(d[1].atan2(d[0]).to_degrees()),
            length_m: d[0].hypot(d[1]),
        }
    }

    #[test]
    fn confirmed_sides_refine_the_cloud_and_others_are_vetoed() {
        let cloud = CloudBox { yaw_deg: 0.3, square: false, center_m: [0.0, 0.0, 0.2], size_m: [0.4, 0.2, 0.2] };
        // The box's true long sides at 0° (y = ±0.1), a platform seam at 0° 5 cm off.
        let good = [side(0, [-0.2, -0.1], [0.2, -0.1]), side(2, [0.2, 0.1], [-0.2, 0.1])];
        let f = fuse(&cloud, &good, &FuseParams::default());
        assert_eq!(f.source, Source::Fused);
        assert_eq!(f.sides_confirmed, 2);
        // Equal weights: the mean of 0.3 (cloud) and 0 (image).
        assert!((f.yaw_deg - 0.15).abs() < 1e-9, "{}", f.yaw_deg);
        let seam = [side(0, [-0.2, -0.15], [0.2, -0.15])];
        let f = fuse(&cloud, &seam, &FuseParams::default());
        assert_eq!((f.source, f.yaw_deg), (Source::Cloud, 0.3));
        assert!(f.decision.contains("none confirmed"), "{}", f.decision);
        // A wheel slot at 45° through the side's middle: not parallel.
        let slot = [side(0, [-0.05, -0.15], [0.05, -0.05])];
        assert_eq!(fuse(&cloud, &slot, &FuseParams::default()).source, Source::Cloud);
        assert_eq!(fuse(&cloud, &[], &FuseParams::default()).source, Source::Cloud);
    }

    #[test]
    fn short_sides_count_turned_by_a_right_angle() {
        let cloud = CloudBox { yaw_deg: 89.8, square: false, center_m: [0.0, 0.0, 0.2], size_m: [0.4, 0.2, 0.2] };
        // Long sides along y; the short sides run along x (at y = ±0.2).
        let s = [side(1, [0.1, 0.2], [-0.1, 0.2]), side(3, [-0.1, -0.2], [0.1, -0.2])];
        let f = fuse(&cloud, &s, &FuseParams::default());
        assert_eq!(f.source, Source::Fused);
        // Image says −90 ≡ 90; fused (89.8 + 90) / 2 = 89.9.
        assert!((f.yaw_deg - 89.9).abs() < 1e-9, "{}", f.yaw_deg);
    }
}
