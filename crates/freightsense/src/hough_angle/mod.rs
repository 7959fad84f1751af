//! `hough-angle`: the box's top edges and yaw from the colour image, and the
//! image path `fuse` runs: Canny on the colour gradient ([`edges`]), the
//! standard Hough transform and a sub-pixel fit of each line ([`hough`]),
//! the lines that are the box's sides (picked by the cloud's outline when
//! there is one), each mapped onto the box's top plane through the camera.

pub mod edges;
pub mod hough;

use crate::camera::CameraModel;
use crate::cloud_obb::boxfit::BoxFit;
use crate::geometry::{P2, angle_diff_deg, wrap_square_yaw_deg, wrap_yaw_deg};
use edges::{CannyParams, Edges, Roi, canny};
use hough::{HoughLine, HoughParams, hough_lines};
use image::RgbImage;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// A box as the cloud stage reports it (platform frame, metres, degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CloudBox {
    /// Yaw of the long top edge.
    pub yaw_deg: f64,
    /// Long and short sides equal within the noise.
    pub square: bool,
    /// Centre of the top face.
    pub center_m: [f64; 3],
    /// Long side, short side, height.
    pub size_m: [f64; 3],
}

impl From<&BoxFit> for CloudBox {
    fn from(b: &BoxFit) -> Self {
        CloudBox { yaw_deg: b.yaw_deg, square: b.square, center_m: b.center_m, size_m: b.size_m }
    }
}

impl CloudBox {
    /// The top face's corners, platform frame: sides 0 and 2 are the long
    /// sides, 1 and 3 the short ones (side `s` runs from corner `s` to `s + 1`).
    pub fn top_corners(&self) -> [Point3<f64>; 4] {
        let (c, s) = (self.yaw_deg.to_radians().cos(), self.yaw_deg.to_radians().sin());
        let (a, b) = (self.size_m[0] / 2.0, self.size_m[1] / 2.0);
        [(-a, -b), (a, -b), (a, b), (-a, b)].map(|(x, y)| {
            Point3::new(self.center_m[0] + c * x - s * y, self.center_m[1] + s * x + c * y, self.center_m[2])
        })
    }
}

/// Where the ray through pixel `(u, v)` meets the plane `z = height_m` of the
/// platform frame.
pub fn pixel_on_plane(
    camera: &CameraModel,
    camera_to_platform: &Isometry3<f64>,
    u: f64,
    v: f64,
    height_m: f64,
) -> Option<Point3<f64>> {
    let (x, y) = camera.pixel_to_normalized(u, v);
    let origin = Point3::from(camera_to_platform.translation.vector);
    let dir = camera_to_platform.rotation * Vector3::new(x, y, 1.0);
    if dir.z.abs() < 1e-9 {
        return None;
    }
    let t = (height_m - origin.z) / dir.z;
    (t > 0.0).then(|| origin + dir * t)
}

/// The camera geometry the image path needs to reason in the platform frame.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Intrinsics.
    pub camera: &'a CameraModel,
    /// The frame the box is expressed in.
    pub camera_to_platform: &'a Isometry3<f64>,
}

impl View<'_> {
    /// The image of a platform-frame point.
    pub fn project(&self, p: &Point3<f64>) -> Option<P2> {
        let q = self.camera.project(&(self.camera_to_platform.inverse() * p))?;
        Some(P2::new(q.x, q.y))
    }
}

/// How the image path searches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageParams {
    /// Canny thresholds.
    pub canny: CannyParams,
    /// Hough resolution and line rules.
    pub hough: HoughParams,
    /// Edge pixels farther than this from the projected outline are ignored, pixels.
    pub outline_band_px: f64,
    /// An image line belongs to an outline side within this angle, degrees.
    pub side_angle_deg: f64,
}

impl Default for ImageParams {
    fn default() -> Self {
        ImageParams {
            canny: CannyParams::default(),
            hough: HoughParams::default(),
            outline_band_px: 6.0,
            side_angle_deg: 6.0,
        }
    }
}

/// An image line chosen as one side of the box's top, mapped onto its plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SideEdge {
    /// Which side of the outline (0 and 2 long, 1 and 3 short).
    #[serde(rename = "side_index")]
    pub side: usize,
    /// Index of the line in `lines`.
    #[serde(rename = "line_index")]
    pub line: usize,
    /// Image angle of the line, degrees.
    pub image_angle_deg: f64,
    /// The line's extent (outermost segment ends) on the top plane, platform frame, metres.
    pub start_m: [f64; 3],
    /// See `start_m`.
    pub end_m: [f64; 3],
    /// Direction of that segment, CCW from platform `+x`, `[-90, 90)`.
    pub direction_deg: f64,
    /// Its length, metres.
    pub length_m: f64,
}

/// What the image path found for one box.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageResult {
    /// The region searched: `u, v, w, h`.
    #[serde(serialize_with = "roi_as_array")]
    pub roi_px: Roi,
    /// Canny's weak threshold used, grey levels per pixel.
    pub canny_low_grey_per_px: f32,
    /// Canny's strong threshold used, grey levels per pixel.
    pub canny_high_grey_per_px: f32,
    /// Edge pixels found (inside the outline band when there is an outline).
    pub edge_count: usize,
    /// Hough lines, strongest first.
    pub lines: Vec<HoughLine>,
    /// Index of the line taken as the box's long edge.
    #[serde(rename = "long_edge_index")]
    pub long_edge: Option<usize>,
    /// Image angle of the long edge, degrees, `[-90, 90)`.
    pub image_angle_deg: Option<f64>,
    /// Outline sides matched to lines, mapped onto the top plane.
    pub sides: Vec<SideEdge>,
    /// Yaw of the long side in the platform frame from the matched sides.
    pub yaw_deg: Option<f64>,
    /// Height of the top plane used, metres.
    pub top_height_m: Option<f64>,
    /// The edge pixels, for drawing.
    #[serde(skip)]
    pub edges: Edges,
}

fn roi_as_array<S: serde::Serializer>(r: &Roi, s: S) -> std::result::Result<S::Ok, S::Error> {
    [r.u, r.v, r.w, r.h].serialize(s)
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: &P2, a: &P2, b: &P2) -> f64 {
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + d * t)).norm()
}

/// Canny and Hough in `roi`; with an outline (the cloud's top rectangle in
/// the image), only edge pixels near it vote and lines are matched to its
/// sides; with `plane` (view and top height), the matched sides are mapped
/// onto the top plane and give a platform yaw.
pub fn image_path(
    rgb: &RgbImage,
    roi: Roi,
    outline: Option<&[P2; 4]>,
    plane: Option<(&View, f64)>,
    square: bool,
    params: &ImageParams,
) -> ImageResult {
    let mut edges = canny(rgb, roi, &params.canny);
    if let Some(o) = outline {
        edges.pixels.retain(|e| {
            let p = P2::new(e.u as f64, e.v as f64);
            (0..4).any(|s| segment_distance(&p, &o[s], &o[(s + 1) % 4]) <= params.outline_band_px)
        });
    }
    let lines = hough_lines(&edges, &params.hough);
    let mut result = ImageResult {
        roi_px: roi,
        canny_low_grey_per_px: edges.thresholds.0,
        canny_high_grey_per_px: edges.thresholds.1,
        edge_count: edges.pixels.len(),
        long_edge: None,
        image_angle_deg: None,
        sides: Vec::new(),
        yaw_deg: None,
        top_height_m: plane.map(|p| p.1),
        lines,
        edges,
    };
    let side_lines: Vec<(usize, usize)> = match outline {
        Some(o) => match_sides(&result.lines, o, params),
        None => rectangle_lines(&result.lines, roi, params),
    };
    // The long edge: the longest line on a long side.
    result.long_edge = side_lines
        .iter()
        .filter(|(s, _)| s % 2 == 0)
        .max_by(|a, b| result.lines[a.1].length_px.total_cmp(&result.lines[b.1].length_px))
        .map(|&(_, l)| l);
    result.image_angle_deg = result.long_edge.map(|l| result.lines[l].angle_deg);
    if let Some((view, h)) = plane {
        for &(side, l) in &side_lines {
            let (start, end) = result.lines[l].extent();
            let on = |q: [f64; 2]| pixel_on_plane(view.camera, view.camera_to_platform, q[0], q[1], h);
            let (Some(a), Some(b)) = (on(start), on(end)) else { continue };
            let d = b - a;
            result.sides.push(SideEdge {
                side,
                line: l,
                image_angle_deg: result.lines[l].angle_deg,
                start_m: a.into(),
                end_m: b.into(),
                direction_deg: wrap_yaw_deg(d.y.atan2(d.x).to_degrees()),
                length_m: d.xy().norm(),
            });
        }
        result.yaw_deg = combined_yaw(&result.sides, square);
    }
    result
}

/// For each outline side, the longest line along it: within the angle
/// tolerance of the side's image direction and with its midpoint within the
/// outline band of the side.
fn match_sides(lines: &[HoughLine], outline: &[P2; 4], p: &ImageParams) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for s in 0..4 {
        let (a, b) = (outline[s], outline[(s + 1) % 4]);
        let side_angle = (b.y - a.y).atan2(b.x - a.x).to_degrees();
        let best = lines
            .iter()
            .enumerate()
            .filter(|(_, l)| angle_diff_deg(l.angle_deg, side_angle, 180.0) <= p.side_angle_deg)
            .filter(|(_, l)| {
                l.segments.first().is_some_and(|seg| {
                    let mid = P2::new(0.5 * (seg.start_px[0] + seg.end_px[0]), 0.5 * (seg.start_px[1] + seg.end_px[1]));
                    segment_distance(&mid, &a, &b) <= 2.0 * p.outline_band_px
                })
            })
            .max_by(|x, y| x.1.length_px.total_cmp(&y.1.length_px));
        if let Some((i, _)) = best {
            out.push((s, i));
        }
    }
    out
}

/// Without an outline: among the lines that end inside the region, the pair
/// of perpendicular directions with the most line length (a box top is a rectangle; a lone platform seam is not), the
/// longer-lined direction taken as the long sides (0, 2), the other as 1, 3.
fn rectangle_lines(lines: &[HoughLine], roi: Roi, p: &ImageParams) -> Vec<(usize, usize)> {
    let tol = p.side_angle_deg.min(2.0);
    // A line that runs out of the region is platform structure (a seam, a
    // wheel row), not the edge of a box inside it.
    let at_border = |q: [f64; 2]| {
        q[0] < roi.u as f64 + 3.0
            || q[1] < roi.v as f64 + 3.0
            || q[0] > (roi.u as f64 + roi.w as f64) - 4.0
            || q[1] > (roi.v as f64 + roi.h as f64) - 4.0
    };
    let inside: Vec<bool> = lines
        .iter()
        .map(|l| {
            let (a, b) = l.extent();
            !at_border(a) && !at_border(b)
        })
        .collect();
    let along = |dir: f64| -> Vec<usize> {
        (0..lines.len()).filter(|&i| inside[i] && angle_diff_deg(lines[i].angle_deg, dir, 180.0) <= tol).collect()
    };
    let total = |ids: &[usize]| ids.iter().map(|&i| lines[i].length_px).sum::<f64>();
    let best = (0..lines.len())
        .filter(|&i| inside[i])
        .map(|i| {
            let (a, b) = (along(lines[i].angle_deg), along(lines[i].angle_deg + 90.0));
            let score = if b.is_empty() { 0.5 * total(&a) } else { total(&a) + total(&b) };
            (score, a, b)
        })
        .max_by(|x, y| x.0.total_cmp(&y.0));
    let Some((_, a, b)) = best else { return Vec::new() };
    let longest = |ids: &[usize]| ids.iter().map(|&i| lines[i].length_px).fold(0.0, f64::max);
    let (long, short) = if longest(&a) >= longest(&b) { (a, b) } else { (b, a) };
    // The two longest lines of each direction stand for its two sides.
    let pick = |ids: Vec<usize>, sides: [usize; 2]| {
        let mut ids = ids;
        ids.sort_by(|x, y| lines[*y].length_px.total_cmp(&lines[*x].length_px));
        ids.into_iter().take(2).zip(sides).map(|(i, s)| (s, i)).collect::<Vec<_>>()
    };
    let mut out = pick(long, [0, 2]);
    out.extend(pick(short, [1, 3]));
    out
}

/// The long sides' direction from the matched sides (short sides turned by
/// 90°), weighted by length on the plane.
pub fn combined_yaw(sides: &[SideEdge], square: bool) -> Option<f64> {
    let reference = sides.iter().max_by(|a, b| a.length_m.total_cmp(&b.length_m))?;
    let base = reference.direction_deg + if reference.side % 2 == 1 { 90.0 } else { 0.0 };
    let (mut sum, mut weight) = (0.0, 0.0);
    for s in sides {
        let d = s.direction_deg + if s.side % 2 == 1 { 90.0 } else { 0.0 };
        // Into ±90° of the reference (a side's direction is only known mod 180°).
        let d = base + crate::geometry::wrap_deg(d - base, -90.0, 180.0);
        sum += d * s.length_m;
        weight += s.length_m;
    }
    let yaw = sum / weight.max(1e-12);
    Some(if square { wrap_square_yaw_deg(yaw) } else { wrap_yaw_deg(yaw) })
}

/// Pixels added around a box's projected bounds by default: the image's edge
/// detector needs the background on both sides of every side.
pub const ROI_MARGIN_PX: f64 = 20.0;

/// The outline and ROI of a cloud box in the image: the top rectangle's
/// corners, and the bounds of the whole box (top and its footprint on the
/// surface) grown by `margin_px`.
pub fn box_in_image(view: &View, b: &CloudBox, margin_px: f64) -> Option<([P2; 4], Roi)> {
    let top = b.top_corners();
    let outline = [view.project(&top[0])?, view.project(&top[1])?, view.project(&top[2])?, view.project(&top[3])?];
    let mut pts: Vec<[f64; 2]> = outline.iter().map(|p| [p.x, p.y]).collect();
    for c in &top {
        let q = view.project(&Point3::new(c.x, c.y, 0.0))?;
        pts.push([q.x, q.y]);
    }
    let roi = Roi::around(&pts, margin_px, view.camera.width, view.camera.height)?;
    Some((outline, roi))
}

/// The height of the densest layer of depth points above 2 cm inside `roi`
/// (platform frame): the top of a box seen from above, for `yaw_deg` when no
/// cloud result gives it.
pub fn top_height_in(
    depth: &crate::depth::DepthImage,
    camera: &CameraModel,
    camera_to_platform: &Isometry3<f64>,
    roi: Roi,
) -> Option<f64> {
    let mut z = Vec::new();
    for v in roi.v..roi.v.saturating_add(roi.h).min(depth.height) {
        for u in roi.u..roi.u.saturating_add(roi.w).min(depth.width) {
            if let Some(d) = depth.metres(u, v) {
                let p = camera_to_platform * camera.back_project(u as f64, v as f64, d);
                if p.z > 0.02 {
                    z.push(p.z);
                }
            }
        }
    }
    if z.len() < 20 {
        return None;
    }
    // The densest 5 mm layer (as the cloud stage finds a top), then the mean
    // of the points in it.
    let peak = crate::cloud_obb::boxfit::top_layer_height(&z, 0.005);
    let inside: Vec<f64> = z.into_iter().filter(|v| (v - peak).abs() <= 0.0025).collect();
    (!inside.is_empty()).then(|| inside.iter().sum::<f64>() / inside.len() as f64)
}
