//! Heights of detected objects above a loading platform from a tilted depth
//! camera, the layer each stands on, and the load they make.
//!
//! Every valid depth pixel of a detection's box becomes a point
//! `z · (x_n, y_n, 1)` (z-depth, not range) and its height is its distance
//! from the platform plane. A 2D box around a basket also holds the platform,
//! the basket's sides and its inside, so the object's height is the highest
//! well-supported mode of the box's height histogram (its top surface), not
//! the box's mean.

use crate::camera::{CameraModel, Distortion};
use crate::cloud::plane::{PlaneFit, PlaneParams, dominant_plane, inverse_depth_covariance, refine_on_inverse_depth};
use crate::geometry::Plane;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One detector output: class, confidence and box in pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Class name (`basket`, `fullbasket`, `orange`, …).
    pub class: String,
    /// Confidence in [0, 1], when the detector gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// `[x1, y1, x2, y2]`: left, top, right, bottom edges in pixels.
    pub bbox_px: [f64; 4],
}

/// A detection box clipped to the image: pixel columns `u0..u1`, rows `v0..v1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelBox {
    /// First column.
    pub u0: u32,
    /// First row.
    pub v0: u32,
    /// One past the last column.
    pub u1: u32,
    /// One past the last row.
    pub v1: u32,
}

impl PixelBox {
    /// The pixels whose centres lie inside `bbox_px` and inside a `width × height`
    /// image, and whether clipping removed any; `None` when nothing is left.
    pub fn clip(bbox_px: &[f64; 4], width: u32, height: u32) -> (Option<PixelBox>, bool) {
        let [x1, y1, x2, y2] = *bbox_px;
        // Pixel k covers [k - 0.5, k + 0.5): its centre is inside when k ≥ x1 - 0.5.
        let lo = |a: f64| (a - 0.5).ceil().max(0.0);
        let (u0, v0) = (lo(x1), lo(y1));
        let (u1, v1) = ((x2 - 0.5).ceil().min(width as f64), (y2 - 0.5).ceil().min(height as f64));
        let clipped = x1 < -0.5 || y1 < -0.5 || x2 > width as f64 + 0.5 || y2 > height as f64 + 0.5;
        if !(u1 > u0 && v1 > v0) {
            return (None, true);
        }
        (Some(PixelBox { u0: u0 as u32, v0: v0 as u32, u1: u1 as u32, v1: v1 as u32 }), clipped)
    }

    /// Number of pixels.
    pub fn area(&self) -> usize {
        (self.u1 - self.u0) as usize * (self.v1 - self.v0) as usize
    }

    /// The middle 60 % of the columns and the top 35 % of the rows: where a
    /// downward-looking camera sees the far edge of an object's top (a
    /// basket's far rim, an orange's cap), and where neither a neighbour
    /// taken in at the box's sides nor a taller object in front, hiding the
    /// lower part, can be (that would hide the top, and there would be no
    /// detection).
    pub fn upper_middle(&self) -> PixelBox {
        let (w, h) = (self.u1 - self.u0, self.v1 - self.v0);
        let du = (w as f64 * 0.2).round() as u32;
        let keep_u = (w - 2 * du).max(1);
        let keep_v = ((h as f64 * 0.35).round() as u32).clamp(1, h);
        PixelBox { u0: self.u0 + du, v0: self.v0, u1: self.u0 + du + keep_u, v1: self.v0 + keep_v }
    }

    /// The middle half of the columns and of the rows: where a tight box
    /// around a compact object (a loose orange) holds the object and not
    /// what is beside it.
    pub fn centre(&self) -> PixelBox {
        let (w, h) = (self.u1 - self.u0, self.v1 - self.v0);
        let (du, dv) = (w / 4, h / 4);
        PixelBox {
            u0: self.u0 + du,
            v0: self.v0 + dv,
            u1: (self.u1 - du).max(self.u0 + du + 1),
            v1: (self.v1 - dv).max(self.v0 + dv + 1),
        }
    }

    /// True when pixel `(u, v)` is inside.
    pub fn contains(&self, u: u32, v: u32) -> bool {
        u >= self.u0 && u < self.u1 && v >= self.v0 && v < self.v1
    }
}

/// How each pixel's ray is found: closed form for a pinhole, a table otherwise.
#[derive(Debug, Clone)]
pub enum Rays {
    /// `x_n = (u - cx) / fx`, `y_n = (v - cy) / fy`.
    Pinhole {
        /// Focal length along u, px.
        fx: f64,
        /// Focal length along v, px.
        fy: f64,
        /// Principal point u, px.
        cx: f64,
        /// Principal point v, px.
        cy: f64,
    },
    /// Undistorted normalised coordinates per pixel, row-major.
    Table {
        /// [`CameraModel::normalized_grid`].
        grid: Vec<[f32; 2]>,
        /// Image width, px.
        width: u32,
    },
}

impl Rays {
    /// The rays of `camera` (a table is built only when it has distortion).
    pub fn of(camera: &CameraModel) -> Rays {
        match camera.distortion {
            Distortion::None => Rays::Pinhole { fx: camera.fx, fy: camera.fy, cx: camera.cx, cy: camera.cy },
            Distortion::BrownConrady { .. } => Rays::Table { grid: camera.normalized_grid(), width: camera.width },
        }
    }

    /// True when these rays and `depth` are of one image size, with one depth value per pixel.
    pub fn fit(&self, depth: &crate::depth::DepthImage) -> bool {
        let n = depth.width as usize * depth.height as usize;
        depth.data.len() == n
            && match self {
                Rays::Pinhole { .. } => true,
                Rays::Table { grid, width } => *width == depth.width && grid.len() == n,
            }
    }

    /// The normalised coordinates of pixel `(u, v)` (of an image these rays [`Rays::fit`]).
    pub fn at(&self, u: u32, v: u32) -> (f64, f64) {
        match self {
            Rays::Pinhole { fx, fy, cx, cy } => ((u as f64 - cx) / fx, (v as f64 - cy) / fy),
            Rays::Table { grid, width } => {
                let [x, y] = grid.get(v as usize * *width as usize + u as usize).copied().unwrap_or([f32::NAN; 2]);
                (x as f64, y as f64)
            }
        }
    }
}

/// A height function linear along each ray: `h = z · (k · (x_n, y_n, 1)) + offset`
/// for a pixel at z-depth `z`. Both models below have this form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightModel {
    /// Applied to the ray `(x_n, y_n, 1)`.
    pub k: Vector3<f64>,
    /// Added, metres.
    pub offset_m: f64,
}

impl HeightModel {
    /// Distance above `plane` (camera frame, normal towards the camera).
    pub fn above(plane: &Plane) -> HeightModel {
        HeightModel { k: plane.normal.into_inner(), offset_m: -plane.d }
    }

    /// The paper's model: `h = h0 − |OcP2| · cos θ`, θ the angle between the
    /// rays to P1 (the platform point below the camera) and to the pixel's
    /// point P2. With P2 = z · r, `|OcP2| · cos θ = z · (r · ê1)`.
    pub fn seed(h0_m: f64, p1_ray: &Vector3<f64>) -> HeightModel {
        HeightModel { k: -p1_ray.normalize(), offset_m: h0_m }
    }

    /// The height of the camera-frame point `p`.
    pub fn height(&self, p: &Point3<f64>) -> f64 {
        self.k.dot(&p.coords) + self.offset_m
    }
}

/// The platform plane in the camera frame from a rig's `camera_to_platform`.
pub fn platform_plane(camera_to_platform: &Isometry3<f64>) -> Plane {
    let to_cam = camera_to_platform.inverse();
    let normal = nalgebra::Unit::new_normalize(to_cam.rotation * Vector3::z());
    let origin = to_cam * Point3::origin();
    Plane { normal, d: normal.dot(&origin.coords) }
}

/// Parameters of [`fit_platform`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitParams {
    /// Every `stride`-th pixel in u and v is a candidate.
    pub stride: u32,
    /// With a prior plane, only points within this distance of it are used, metres.
    pub prior_band_m: f64,
    /// Points farther from the camera are not used, metres: the platform is
    /// near, the ground beyond it far.
    pub max_range_m: f64,
    /// RANSAC.
    pub ransac: PlaneParams,
    /// Each detection box is grown by this before its pixels are left out, px.
    pub exclude_margin_px: u32,
    /// A fit with fewer inliers is too weak to measure against.
    pub min_inliers: usize,
    /// A fit whose own height uncertainty at a detection is larger than
    /// this (one σ, metres) is too weak.
    pub max_height_sigma_m: f64,
}

impl Default for FitParams {
    fn default() -> Self {
        FitParams {
            stride: 6,
            prior_band_m: 0.25,
            max_range_m: 3.0,
            ransac: PlaneParams { threshold_m: 0.015, iterations: 150, sample_count: 800, seed: 1 },
            exclude_margin_px: 4,
            min_inliers: 300,
            max_height_sigma_m: 0.005,
        }
    }
}

/// A fitted platform and how far its support can be trusted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformFit {
    /// The RANSAC fit, refined on inverse depth.
    pub fit: PlaneFit,
    /// The fit's own uncertainty of a height (one σ, metres), the largest
    /// over the detections' centres: a strip of platform seen between rows
    /// of baskets pins the plane down along the strip, not across it.
    pub height_sigma_m: f64,
}

impl PlatformFit {
    /// True when the fit has the support `params` asks for.
    pub fn is_strong(&self, params: &FitParams) -> bool {
        self.fit.inlier_count >= params.min_inliers && self.height_sigma_m <= params.max_height_sigma_m
    }
}

/// The platform plane fitted by RANSAC to the depth pixels outside every
/// detection box (each grown by a few pixels, as a detector's box is off by a
/// few), refined by least squares on inverse depth. A `prior` (the
/// rig's plane) keeps the fit to points near it, so that the ground beyond
/// the trailer cannot win on a loaded platform. `probes` are the pixels
/// whose heights matter (the detections' centres) for the fit's uncertainty.
pub fn fit_platform(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    exclude: &[PixelBox],
    probes: &[(u32, u32)],
    prior: Option<&Plane>,
    params: &FitParams,
) -> Option<PlatformFit> {
    if !rays.fit(depth) {
        return None;
    }
    let exclude: Vec<PixelBox> = exclude
        .iter()
        .map(|b| {
            let m = params.exclude_margin_px;
            PixelBox {
                u0: b.u0.saturating_sub(m),
                v0: b.v0.saturating_sub(m),
                u1: (b.u1 + m).min(depth.width),
                v1: (b.v1 + m).min(depth.height),
            }
        })
        .collect();
    let max_range2 = params.max_range_m * params.max_range_m;
    let gather = |stride: u32| {
        let mut points = Vec::new();
        // Per row, which columns a detection covers.
        let mut blocked = vec![false; depth.width as usize];
        for v in (stride / 2..depth.height).step_by(stride as usize) {
            blocked.fill(false);
            for b in exclude.iter().filter(|b| (b.v0..b.v1).contains(&v)) {
                blocked[b.u0.min(b.u1) as usize..b.u1 as usize].fill(true);
            }
            let row = &depth.data[(v * depth.width) as usize..][..depth.width as usize];
            for u in (stride / 2..depth.width).step_by(stride as usize) {
                let raw = row[u as usize];
                if raw == 0 || blocked[u as usize] {
                    continue;
                }
                let z = raw as f64 * depth.scale;
                let (x, y) = rays.at(u, v);
                let p = Point3::new(x * z, y * z, z);
                if p.coords.norm_squared() > max_range2
                    || prior.is_some_and(|pl| pl.signed_distance(&p).abs() > params.prior_band_m)
                {
                    continue;
                }
                points.push([p.x as f32, p.y as f32, p.z as f32]);
            }
        }
        points
    };
    let mut points = gather(params.stride.max(1));
    // A loaded platform shows little of itself: look closer before giving up.
    if points.len() < 4 * params.min_inliers && params.stride > 3 {
        points = gather(3);
    }
    if points.len() < 3 {
        return None;
    }
    let fit = dominant_plane(&points, &Point3::origin(), &params.ransac)?;
    let all: Vec<Point3<f64>> = points.iter().map(crate::cloud::p64).collect();
    let (fit, inliers) = refine_on_inverse_depth(&all, &fit, 2.0 * params.ransac.threshold_m);
    Some(PlatformFit { fit, height_sigma_m: height_sigma(&fit.plane, &inliers, rays, probes) })
}

/// The largest difference, metres, of the heights that `a` and `b` give a
/// point on `b` along the rays of `probes` (the detections' centres), or at
/// the camera's foot without probes.
fn plane_gap_m(a: &Plane, b: &Plane, rays: &Rays, probes: &[(u32, u32)]) -> f64 {
    let on_b = |r: Vector3<f64>| b.intersect_ray(&Point3::origin(), &r);
    let foot = on_b(-b.normal.into_inner());
    probes
        .iter()
        .map(|&(u, v)| {
            let (x, y) = rays.at(u, v);
            on_b(Vector3::new(x, y, 1.0))
        })
        .chain([foot])
        .flatten()
        .map(|p| a.signed_distance(&p).abs())
        .fold(0.0, f64::max)
}

/// One σ of the height error that the plane fitted to `inliers` on inverse
/// depth carries at the worst of `probes` (the linear least-squares
/// covariance, carried from inverse depth to height along each ray).
fn height_sigma(plane: &Plane, inliers: &[Point3<f64>], rays: &Rays, probes: &[(u32, u32)]) -> f64 {
    let Some((m, cov)) = inverse_depth_covariance(plane, inliers) else { return f64::INFINITY };
    probes
        .iter()
        .map(|&(u, v)| {
            let (x, y) = rays.at(u, v);
            let r = Vector3::new(x, y, 1.0);
            let inv_z = m.dot(&r);
            if inv_z <= 0.0 {
                return f64::INFINITY; // the ray does not meet the platform
            }
            let sigma_inv_z = (r.transpose() * cov * r)[0].max(0.0).sqrt();
            sigma_inv_z / (inv_z * inv_z) * plane.normal.dot(&r).abs()
        })
        .fold(0.0, f64::max)
}

/// Parameters of the top-surface statistic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopParams {
    /// A mode counts as the top surface when its ±`window_m` holds this
    /// fraction of the box's valid pixels…
    pub min_fraction: f64,
    /// …and at least this many pixels.
    pub min_pixels: usize,
    /// Half-width of the window a mode's support is counted in, metres.
    pub window_m: f64,
    /// Rows above a pixel looked at for a depth edge ([`RoiRead::edge_rows`]).
    pub edge_rows: u32,
    /// A farther depth by this much in those rows is an edge, metres.
    pub edge_jump_m: f64,
    /// Loose fruit is read within this z-depth of its box centre's median, metres.
    pub loose_depth_band_m: f64,
}

impl Default for TopParams {
    fn default() -> Self {
        TopParams {
            min_fraction: 0.05,
            min_pixels: 20,
            window_m: 0.012,
            edge_rows: 3,
            edge_jump_m: 0.05,
            loose_depth_band_m: 0.06,
        }
    }
}

impl TopParams {
    /// How the box `roi` of an object of kind `cargo` is read in `depth`.
    pub fn read_for(&self, depth: &crate::depth::DepthImage, roi: &PixelBox, cargo: Cargo) -> RoiRead {
        let raw = |m: f64| (m / depth.scale).round().clamp(0.0, u16::MAX as f64) as u16;
        let edges = RoiRead {
            edge_rows: self.edge_rows,
            edge_jump_raw: raw(self.edge_jump_m),
            ..RoiRead::all(roi.upper_middle())
        };
        if cargo != Cargo::Loose {
            return edges;
        }
        let centre = roi.centre();
        match centre_depth_raw(depth, &centre) {
            Some(mid) => RoiRead {
                central: centre,
                raw_min: mid.saturating_sub(raw(self.loose_depth_band_m)).max(1),
                raw_max: mid.saturating_add(raw(self.loose_depth_band_m)),
                ..edges
            },
            None => RoiRead { central: centre, ..edges },
        }
    }
}

/// The median raw depth of the valid pixels of `b` (on a grid of at most
/// about 400), `None` when it has none.
fn centre_depth_raw(depth: &crate::depth::DepthImage, b: &PixelBox) -> Option<u16> {
    let (u1, v1) = (b.u1.min(depth.width), b.v1.min(depth.height));
    if u1 <= b.u0 || v1 <= b.v0 {
        return None;
    }
    let step = (((u1 - b.u0) as f64 * (v1 - b.v0) as f64 / 400.0).sqrt().ceil() as usize).max(1);
    let mut vals: Vec<u16> = (b.v0..v1)
        .step_by(step)
        .flat_map(|v| (b.u0..u1).step_by(step).map(move |u| (u, v)))
        .map(|(u, v)| depth.data[(v * depth.width + u) as usize])
        .filter(|&r| r != 0)
        .collect();
    if vals.is_empty() {
        return None;
    }
    let k = vals.len() / 2;
    Some(*vals.select_nth_unstable(k).1)
}

const BIN_M: f64 = 0.002;
/// A top mode whose density this many bins (8 mm) below its peak is under
/// half the peak's is a spike (a thin top face), not a plateau.
const SPIKE_BINS: usize = 4;
/// A top mode holding this fraction of a box's pixels is a surface, not a rim.
const FILL_SUPPORT: f64 = 0.25;
const HIST_LO_M: f64 = -0.3;
const HIST_BINS: usize = 1600;
/// Pixels of a box read in full; larger boxes are read on a coarser grid.
const MAX_ROI_PIXELS: usize = 40_000;

/// The heights of one box's pixels, as a histogram of 2 mm bins.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightHistogram {
    bins: Vec<u32>,
    /// The same for the pixels in the box's [`PixelBox::upper_middle`].
    central: Vec<u32>,
    /// Pixels with depth (inside the histogram's range or not).
    pub valid: usize,
    /// Pixels looked at.
    pub looked: usize,
    sum_m: f64,
}

/// What a box's heights say about the object in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoiStats {
    /// The top surface's height (or the mean for the paper's statistic), metres.
    pub height_m: f64,
    /// 10th percentile of the box's heights, metres.
    pub p10_m: f64,
    /// 90th percentile, metres.
    pub p90_m: f64,
    /// Mean of the box's heights (the paper's Hc), metres.
    pub mean_m: f64,
    /// One σ of `height_m`, metres: the spread of the top's edge in the
    /// histogram (for the paper's statistics, of the box's heights), the
    /// plane's own uncertainty added once measured against a fitted one.
    pub sigma_m: f64,
    /// Which evidence decided the height (`None` for the paper's statistics).
    pub evidence: Option<Evidence>,
}

/// What the top surface of a box was seen as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evidence {
    /// A thin top over little below it: a crate's rim (walls and floor lower).
    Rim,
    /// A top covering much of the box: fruit filling a crate, an orange's cap, a lid.
    FillSurface,
    /// Heights that go on below the top: a wall seen from close or at a grazing angle.
    Wall,
}

impl Evidence {
    /// Its name in the output.
    pub fn name(self) -> &'static str {
        match self {
            Evidence::Rim => "rim",
            Evidence::FillSurface => "fill_surface",
            Evidence::Wall => "wall",
        }
    }
}

/// The top surface of a box: its height, how sharp it is and what it looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopSurface {
    /// Its height, metres.
    pub height_m: f64,
    /// One σ of the height from the sharpness of its upper edge, metres.
    pub sigma_m: f64,
    /// What it was seen as.
    pub evidence: Evidence,
}

impl HeightHistogram {
    fn new() -> Self {
        // One bin more at each end takes the heights out of range.
        HeightHistogram {
            bins: vec![0; HIST_BINS + 2],
            central: vec![0; HIST_BINS + 2],
            valid: 0,
            looked: 0,
            sum_m: 0.0,
        }
    }

    fn add(&mut self, h: f64, central: bool) {
        self.valid += 1;
        self.sum_m += h;
        let b = ((h - HIST_LO_M) / BIN_M + 1.0).clamp(0.0, HIST_BINS as f64 + 1.0) as usize;
        self.bins[b] += 1;
        self.central[b] += central as u32;
    }

    /// The in-range bins.
    fn inner(&self) -> &[u32] {
        &self.bins[1..=HIST_BINS]
    }

    /// Fraction of the looked-at pixels with depth.
    pub fn valid_fraction(&self) -> f64 {
        self.valid as f64 / self.looked.max(1) as f64
    }

    fn percentile(&self, q: f64) -> f64 {
        let total: u32 = self.inner().iter().sum();
        let target = q * total as f64;
        let mut acc = 0.0;
        for (i, &c) in self.inner().iter().enumerate() {
            if c > 0 && acc + c as f64 >= target {
                let within = (target - acc) / c as f64;
                return HIST_LO_M + (i as f64 + within) * BIN_M;
            }
            acc += c as f64;
        }
        HIST_LO_M + HIST_BINS as f64 * BIN_M
    }

    /// The top surface: the highest mode whose support reaches `params`'
    /// threshold. A broad top (a wall or filling up to it) is a cliff in the
    /// lightly smoothed histogram, whose edge is where it falls to half its
    /// height whatever the noise; a thin one (a rim's top face) is a spike,
    /// whose half-way point is the blur's width above its peak; the top is
    /// placed between the two by how much the histogram holds just below the
    /// peak. Its σ is the spread of that edge, its evidence the mode's share
    /// of the box and what lies below it.
    ///
    /// The mode must also be seen in the box's upper middle
    /// ([`PixelBox::upper_middle`]): a neighbour taken in at the box's sides,
    /// or a taller object in front seen where it hides the lower part of
    /// this one, is not the object. `None` when no mode is supported.
    pub fn top_surface(&self, params: &TopParams) -> Option<TopSurface> {
        let half = (params.window_m / BIN_M).round().max(1.0) as usize;
        let prefix_of = |bins: &[u32]| {
            let mut prefix = vec![0u64; HIST_BINS + 1];
            for (i, &c) in bins.iter().enumerate() {
                prefix[i + 1] = prefix[i] + c as u64;
            }
            prefix
        };
        let (pw, pc) = (prefix_of(self.inner()), prefix_of(&self.central[1..=HIST_BINS]));
        let window = |prefix: &[u64], i: usize| prefix[(i + half + 1).min(HIST_BINS)] - prefix[i.saturating_sub(half)];
        let need_whole = (params.min_fraction * pw[HIST_BINS] as f64).max(params.min_pixels as f64);
        let need_central = (params.min_fraction / 2.0 * pc[HIST_BINS] as f64).max(params.min_pixels as f64 / 2.0);
        let supported = |i: usize| window(&pw, i) as f64 >= need_whole && window(&pc, i) as f64 >= need_central;
        let smooth = |i: usize| {
            let w = [1.0, 2.0, 3.0, 2.0, 1.0];
            (0..5)
                .map(|k| {
                    let j = i as isize + k as isize - 2;
                    if (0..HIST_BINS as isize).contains(&j) { w[k] * self.inner()[j as usize] as f64 } else { 0.0 }
                })
                .sum::<f64>()
                / 9.0
        };
        // A supported mode at or below bin `from`: its peak bin.
        let mode_below = |from: usize| {
            let top = (0..=from).rev().find(|&i| supported(i))?;
            let lo = top.saturating_sub(2 * half);
            (lo..=top).max_by(|&a, &b| smooth(a).total_cmp(&smooth(b)).then(a.cmp(&b)))
        };
        let peak = mode_below(HIST_BINS - 1)?;
        // Where the smoothed histogram falls through `level` above bin `from`
        // (between a bin at or above it and the next, below it), in bins.
        let crossing = |from: usize, level: f64| {
            let mut j = from;
            while j + 1 < HIST_BINS && smooth(j + 1) >= level {
                j += 1;
            }
            let (a, b) = (smooth(j), smooth(j + 1));
            j as f64 + 0.5 + if a > b { (a - level) / (a - b) } else { 0.0 }
        };
        let top = smooth(peak);
        let edge = crossing(peak, top / 2.0);
        // A blurred step falls from 84 % to 16 % over two σ.
        let sigma_m = ((crossing(peak, 0.16 * top) - crossing(peak, 0.84 * top)) / 2.0).max(0.5) * BIN_M;
        let support = window(&pw, peak) as f64 / pw[HIST_BINS].max(1) as f64;
        // 2 to 4 cm below the top.
        let below = (peak.saturating_sub(20)..peak.saturating_sub(10)).map(smooth).fold(0.0, f64::max);
        let evidence = if support >= FILL_SUPPORT {
            Evidence::FillSurface
        } else if below >= top / 2.0 {
            Evidence::Wall
        } else {
            Evidence::Rim
        };
        // A thin top (a rim's top face: a spike of heights, little just
        // below it) is at its peak: half-way down its upper flank is the
        // blur's width above it. A broad top (a wall or filling up to it, a
        // plateau) is at the half-way point of its edge. A spike on a
        // plateau is between, by how far the plateau (the density a little
        // below the peak) falls short of the peak.
        let (l, c, r) = (smooth(peak.saturating_sub(1)), top, smooth(peak + 1));
        let d = l - 2.0 * c + r;
        let crest = peak as f64 + 0.5 + if d < 0.0 { (0.5 * (l - r) / d).clamp(-0.5, 0.5) } else { 0.0 };
        let spike = (1.0 - smooth(peak.saturating_sub(SPIKE_BINS)) / top).clamp(0.0, 1.0);
        let at = edge - (edge - crest).max(0.0) * spike;
        Some(TopSurface { height_m: HIST_LO_M + at * BIN_M, sigma_m, evidence })
    }

    /// The statistics, `None` with too few valid pixels.
    pub fn stats(&self, statistic: Statistic, params: &TopParams) -> Option<RoiStats> {
        if self.valid < params.min_pixels {
            return None;
        }
        let mean_m = self.sum_m / self.valid as f64;
        let (p10_m, p90_m) = (self.percentile(0.1), self.percentile(0.9));
        // The 10–90 % spread of a normal distribution is 2.56 σ.
        let spread = (p90_m - p10_m) / 2.56;
        let (height_m, sigma_m, evidence) = match statistic {
            Statistic::Top => {
                let t = self.top_surface(params)?;
                (t.height_m, t.sigma_m, Some(t.evidence))
            }
            Statistic::Mean => (mean_m, spread, None),
            Statistic::P90 => (p90_m, spread, None),
        };
        Some(RoiStats { height_m, p10_m, p90_m, mean_m, sigma_m, evidence })
    }
}

/// The counts of a histogram being filled row by row, in [`LANES`]
/// interleaved copies: neighbouring pixels of a surface mostly fall in the
/// same bin, and one counter incremented pixel after pixel waits each time
/// for its last store; pixels taken in turn by the copies do not.
struct LaneCounts {
    /// Bin `k` of lane `l` at `k · LANES + l`, the bins shifted by one as in [`HeightHistogram`].
    bins: Vec<u32>,
    /// The same for the central pixels.
    central: Vec<u32>,
    /// Pixels kept.
    valid: usize,
    /// Sum of their bin positions (in bins, shifted by one).
    sum_bins: f64,
}

/// Interleaved copies of [`LaneCounts`].
const LANES: usize = 2;

/// How a box's rows map to histogram bins: which depths count, every
/// `step`-th pixel read, a pixel's bin position `raw · g + c` with `g`
/// growing by `dg` a pixel along the row (heights linear along it, in bins).
struct RowGrid<'a> {
    read: &'a RoiRead,
    step: usize,
    dg: f64,
    c: f64,
}

impl LaneCounts {
    fn new() -> Self {
        LaneCounts {
            bins: vec![0; (HIST_BINS + 2) * LANES],
            central: vec![0; (HIST_BINS + 2) * LANES],
            valid: 0,
            sum_bins: 0.0,
        }
    }

    /// Adds every `grid.step`-th pixel of a row of raw depths whose first
    /// pixel's bin position is `raw · g0 + grid.c`, the pixels in `central`
    /// (indices into the row) counted as central too. A pixel outside the
    /// depth range of `grid.read`, or one below a farther depth (`ceiling`:
    /// per column, the farthest raw depth of the rows just above it in the
    /// image), is left out.
    fn add_row(&mut self, row: &[u16], ceiling: &[u16], grid: &RowGrid, g0: f64, central: std::ops::Range<usize>) {
        // The row in three runs (before, in and after `central`), each
        // starting on the `step` grid, so that the loop has no branch on it.
        let (n, step) = (row.len().min(ceiling.len()), grid.step);
        let on_grid = |i: usize| i.min(n).div_ceil(step) * step;
        let (c0, c1) = (on_grid(central.start), on_grid(central.end).max(on_grid(central.start)));
        let at = |i: usize| g0 + grid.dg * i as f64;
        let run = |i: usize, j: usize| (&row[i.min(n)..j.min(n)], &ceiling[i.min(n)..j.min(n)]);
        let (r, up) = run(0, c0);
        self.add_run::<false>(r, up, grid, at(0));
        let (r, up) = run(c0, c1);
        self.add_run::<true>(r, up, grid, at(c0));
        let (r, up) = run(c1, n);
        self.add_run::<false>(r, up, grid, at(c1));
    }

    /// [`Self::add_row`] over one run, every pixel of it `CENTRAL` or none.
    /// The hot loop of a frame: a few compares, one multiply-add and one or
    /// two increments a pixel.
    #[inline]
    fn add_run<const CENTRAL: bool>(&mut self, row: &[u16], ceiling: &[u16], grid: &RowGrid, g0: f64) {
        let (read, step) = (grid.read, grid.step);
        let (g0, dg, c1) = (g0 as f32, (grid.dg * step as f64) as f32, grid.c as f32 + 1.0);
        let (mut n, mut sum) = (0u32, [0.0f32; LANES]);
        let top = HIST_BINS as i32 + 1;
        let (lo, hi, jump) = (read.raw_min, read.raw_max, read.edge_jump_raw as u32);
        let (bins, cbins) = (&mut self.bins[..], &mut self.central[..]);
        // An index loop: zipped `step_by` iterators ran four times slower.
        let len = row.len().min(ceiling.len());
        let (mut i, mut j) = (0usize, 0u32);
        while i < len {
            let (raw, up) = (row[i], ceiling[i]);
            let lane = j as usize % LANES;
            let g = g0 + dg * j as f32;
            i += step;
            j += 1;
            if raw >= lo && raw <= hi && up as u32 <= raw as u32 + jump {
                let b = raw as f32 * g + c1;
                sum[lane] += b;
                n += 1;
                let k = (b as i32).clamp(0, top) as usize * LANES + lane;
                bins[k] += 1;
                if CENTRAL {
                    cbins[k] += 1;
                }
            }
        }
        self.valid += n as usize;
        self.sum_bins += sum.iter().map(|&s| s as f64).sum::<f64>();
    }

    /// Into `hist`, the lanes summed.
    fn fold_into(&self, hist: &mut HeightHistogram) {
        for (k, (b, c)) in hist.bins.iter_mut().zip(hist.central.iter_mut()).enumerate() {
            *b += self.bins[k * LANES..][..LANES].iter().sum::<u32>();
            *c += self.central[k * LANES..][..LANES].iter().sum::<u32>();
        }
        hist.valid += self.valid;
        // Back from bin units (shifted by one) to metres.
        hist.sum_m += (self.sum_bins - self.valid as f64) * BIN_M + self.valid as f64 * HIST_LO_M;
    }
}

/// Which number of a box's heights is the object's height.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    /// The top surface's mode (this project's).
    Top,
    /// The mean (the paper's Hc).
    Mean,
    /// The 90th percentile (the paper's model with a statistic that ignores the platform in the box).
    P90,
}

/// Which pixels of a box are read, and which of them must show its top.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RoiRead {
    /// Where the top must be seen: [`PixelBox::upper_middle`] for a basket,
    /// [`PixelBox::centre`] for loose fruit.
    pub central: PixelBox,
    /// Raw depths below this are left out (0: none; a raw 0 is never read).
    pub raw_min: u16,
    /// Raw depths above this are left out.
    pub raw_max: u16,
    /// Rows above a pixel that are looked at for a depth edge (0: none).
    pub edge_rows: u32,
    /// A pixel with a depth farther by more than this (raw units) in one
    /// of the `edge_rows` rows above is left out: a stereo camera spreads a
    /// near surface's depth a few pixels over the background beyond its
    /// upper edge (foreground fattening), and those pixels, read on their
    /// own rays, sit above the real top.
    pub edge_jump_raw: u16,
}

impl RoiRead {
    /// Every valid pixel, the top seen in `central`, no edge test.
    pub fn all(central: PixelBox) -> RoiRead {
        RoiRead { central, raw_min: 1, raw_max: u16::MAX, edge_rows: 0, edge_jump_raw: u16::MAX }
    }
}

/// The heights of the pixels in `roi` that `read` keeps: every pixel, or
/// `samples` random ones (the paper's sampling, deterministic from `seed`).
pub fn roi_histogram(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    model: &HeightModel,
    roi: &PixelBox,
    read: &RoiRead,
    samples: Option<usize>,
    seed: u64,
) -> HeightHistogram {
    let mut hist = HeightHistogram::new();
    // A box that leaves the image, or an image the rays do not fit, reads what is inside (or nothing).
    let roi = &PixelBox { u1: roi.u1.min(depth.width), v1: roi.v1.min(depth.height), ..*roi };
    if roi.u1 <= roi.u0 || roi.v1 <= roi.v0 || !rays.fit(depth) {
        return hist;
    }
    let inner = read.central;
    let w = depth.width;
    let scale = depth.scale;
    let keep = |u: u32, v: u32, raw: u16| {
        raw != 0
            && raw >= read.raw_min
            && raw <= read.raw_max
            && (1..=read.edge_rows.min(v))
                .all(|k| depth.data[((v - k) * w + u) as usize] as u32 <= raw as u32 + read.edge_jump_raw as u32)
    };
    let pixel = |u: u32, v: u32, hist: &mut HeightHistogram| {
        let raw = depth.data[(v * w + u) as usize];
        if keep(u, v, raw) {
            let (x, y) = rays.at(u, v);
            let f = model.k.x * x + model.k.y * y + model.k.z;
            hist.add(raw as f64 * scale * f + model.offset_m, inner.contains(u, v));
        }
    };
    match (samples, rays) {
        (Some(n), _) => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..n {
                pixel(rng.random_range(roi.u0..roi.u1), rng.random_range(roi.v0..roi.v1), &mut hist);
            }
            hist.looked = n;
        }
        (None, Rays::Pinhole { fx, fy, cx, cy }) => {
            // Along a row the ray factor k · r grows by k.x / fx per pixel;
            // in bin units a pixel's bin is raw · g + c.
            let to_bins = scale / BIN_M;
            let c = (model.offset_m - HIST_LO_M) / BIN_M;
            // A box of more than MAX_ROI_PIXELS is read on a coarser grid: its
            // histogram is as good, and a loose box around a near basket
            // would otherwise cost as much as the rest of the frame.
            let step = ((roi.area() as f64 / MAX_ROI_PIXELS as f64).sqrt().ceil() as usize).max(1);
            let cols = roi.u0 as usize..roi.u1 as usize;
            let mut ceiling = vec![0u16; cols.len()];
            let mut lanes = LaneCounts::new();
            let grid = RowGrid { read, step, dg: model.k.x / fx * to_bins, c };
            for v in (roi.v0..roi.v1).step_by(step) {
                let row = &depth.data[(v * w) as usize..][cols.clone()];
                ceiling.fill(0);
                for k in 1..=read.edge_rows.min(v) {
                    let above = &depth.data[((v - k) * w) as usize..][cols.clone()];
                    for (c, &a) in ceiling.iter_mut().zip(above) {
                        *c = (*c).max(a);
                    }
                }
                let f = model.k.x * (roi.u0 as f64 - cx) / fx + model.k.y * (v as f64 - cy) / fy + model.k.z;
                let central = if (inner.v0..inner.v1).contains(&v) {
                    inner.u0.saturating_sub(roi.u0) as usize..inner.u1.saturating_sub(roi.u0) as usize
                } else {
                    0..0
                };
                lanes.add_row(row, &ceiling, &grid, f * to_bins, central);
            }
            lanes.fold_into(&mut hist);
            hist.looked =
                (roi.v1 - roi.v0).div_ceil(step as u32) as usize * (roi.u1 - roi.u0).div_ceil(step as u32) as usize;
        }
        (None, Rays::Table { .. }) => {
            for v in roi.v0..roi.v1 {
                for u in roi.u0..roi.u1 {
                    pixel(u, v, &mut hist);
                }
            }
            hist.looked = roi.area();
        }
    }
    hist
}

/// Where the ray through the centre of `roi` meets the height `h_m`, camera frame.
pub fn roi_point_at_height(rays: &Rays, model: &HeightModel, roi: &PixelBox, h_m: f64) -> Option<Point3<f64>> {
    let (x, y) = rays.at((roi.u0 + roi.u1) / 2, (roi.v0 + roi.v1) / 2);
    let f = model.k.dot(&Vector3::new(x, y, 1.0));
    let z = (h_m - model.offset_m) / f;
    (z.is_finite() && z > 0.0).then(|| Point3::new(x * z, y * z, z))
}

/// How layers are told apart: at or above `threshold_m` an object is on the
/// second layer, each further `layer_height_m` one layer up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerParams {
    /// Height of one layer (a basket), metres.
    pub layer_height_m: f64,
    /// Height from which an object is on the second layer, metres.
    pub threshold_m: f64,
}

impl Default for LayerParams {
    fn default() -> Self {
        LayerParams { layer_height_m: 0.26, threshold_m: 0.30 }
    }
}

impl LayerParams {
    /// The layer, counted from 1, of an object whose top is at `height_m`.
    pub fn layer_of(&self, height_m: f64) -> u32 {
        if height_m < self.threshold_m {
            1
        } else {
            // Saturating: a height past any stack is the top layer the counts keep.
            let above = ((height_m - self.threshold_m) / self.layer_height_m).floor();
            (2.0 + above).min(MAX_LAYERS as f64) as u32
        }
    }
}

impl LayerParams {
    /// True when a height `height_m` ± two `sigma_m` stays on one layer.
    pub fn is_sure(&self, height_m: f64, sigma_m: f64) -> bool {
        let (lo, hi) = (height_m - 2.0 * sigma_m, height_m + 2.0 * sigma_m);
        self.layer_of(lo) == self.layer_of(hi)
    }
}

/// The most layers counted: no stack on a transporter is higher.
pub const MAX_LAYERS: u32 = 64;

/// What a detection's class means for the load.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cargo {
    /// An empty basket.
    Empty,
    /// A full basket.
    Full,
    /// Loose fruit: a known class that is not a basket.
    Loose,
    /// A class this project does not know: kept, not counted.
    Unknown,
}

impl Cargo {
    /// The paper's classes: `basket`, `fullbasket`, `orange`.
    pub fn of_class(class: &str) -> Cargo {
        match class {
            "basket" => Cargo::Empty,
            "fullbasket" => Cargo::Full,
            "orange" => Cargo::Loose,
            _ => Cargo::Unknown,
        }
    }

    /// True for a basket, empty or full.
    pub fn is_basket(self) -> bool {
        matches!(self, Cargo::Empty | Cargo::Full)
    }
}

/// Baskets per layer, lowest first.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LayerCounts {
    /// Baskets on each layer, hidden ones included.
    pub baskets: Vec<u32>,
    /// Full baskets on each layer.
    pub full: Vec<u32>,
}

impl LayerCounts {
    /// The load that a frame's baskets imply: each basket seen on layer `l`
    /// stands on `l − 1` baskets the camera cannot see, and those count as
    /// full (a basket is stacked only on a filled one).
    pub fn from_seen(seen: impl IntoIterator<Item = (Cargo, u32)>) -> LayerCounts {
        let mut c = LayerCounts::default();
        for (cargo, layer) in seen {
            if !cargo.is_basket() || layer == 0 || layer > MAX_LAYERS {
                continue;
            }
            let l = layer as usize;
            if c.baskets.len() < l {
                c.baskets.resize(l, 0);
                c.full.resize(l, 0);
            }
            for below in 0..l - 1 {
                c.baskets[below] += 1;
                c.full[below] += 1;
            }
            c.baskets[l - 1] += 1;
            c.full[l - 1] += (cargo == Cargo::Full) as u32;
        }
        c
    }

    /// Keeps, layer by layer, the larger count: a loading run only adds
    /// baskets, so a count that drops means the layer is hidden, not emptied.
    pub fn keep_max(&mut self, frame: &LayerCounts) {
        if self.baskets.len() < frame.baskets.len() {
            self.baskets.resize(frame.baskets.len(), 0);
            self.full.resize(frame.baskets.len(), 0);
        }
        for (l, (&b, &f)) in frame.baskets.iter().zip(&frame.full).enumerate() {
            self.baskets[l] = self.baskets[l].max(b);
            self.full[l] = self.full[l].max(f);
        }
    }

    /// Baskets and full baskets per layer up to the highest layer in use
    /// (at least one), the two of the same length.
    pub fn per_layer(&self) -> (Vec<u32>, Vec<u32>) {
        let n = self.baskets.iter().rposition(|&b| b > 0).map_or(1, |i| i + 1);
        let take = |v: &[u32]| (0..n).map(|i| v.get(i).copied().unwrap_or(0)).collect();
        (take(&self.baskets), take(&self.full))
    }

    /// Full baskets × `basket_volume_m3`.
    pub fn volume_m3(&self, basket_volume_m3: f64) -> f64 {
        self.full.iter().sum::<u32>() as f64 * basket_volume_m3
    }

    /// Layers, from the bottom, that hold at least `per_layer` full baskets
    /// (and at least one).
    pub fn layers_full(&self, per_layer: u32) -> u32 {
        self.full.iter().take_while(|&&f| f >= per_layer.max(1)).count() as u32
    }
}

/// Where the platform plane comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlaneChoice {
    /// The rig's `camera_to_platform` unless a strong fit of the platform in
    /// view disagrees with it by more than the fit's own uncertainty; then
    /// the fitted one, reported with the disagreement (the default: the rig
    /// is the mount's calibration, the surface under it may have moved).
    Auto(Plane),
    /// The rig's `camera_to_platform` always (also fitted, to warn when they disagree).
    Rig(Plane),
    /// Fitted to the depth outside the detections, near `prior` when given.
    Fit {
        /// The rig's plane, when the rig has one.
        prior: Option<Plane>,
    },
}

/// Which height model turns a pixel into a height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModelChoice {
    /// Point-to-plane distance (this project's).
    Plane,
    /// The paper's `h0 − |OcP2| cos θ`, with the camera height and the ray to
    /// P1 from the platform plane unless given.
    Seed {
        /// Camera height above the platform, metres.
        h0_m: Option<f64>,
        /// Camera-frame ray to P1.
        p1_ray: Option<Vector3<f64>>,
    },
}

/// Everything [`measure_frame`] needs besides its inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameParams {
    /// The height model.
    pub model: ModelChoice,
    /// The box statistic.
    pub statistic: Statistic,
    /// Random pixels per box (the paper's sampling), or every pixel.
    pub samples: Option<usize>,
    /// The top-surface statistic.
    pub top: TopParams,
    /// Layers.
    pub layers: LayerParams,
    /// The plane fit.
    pub fit: FitParams,
    /// A rig plane further than this from the fitted one, degrees, is warned about.
    pub warn_tilt_deg: f64,
    /// … or further than this at the camera's foot, metres.
    pub warn_offset_m: f64,
    /// With [`PlaneChoice::Auto`], the rig's plane is replaced when it is
    /// further from the fitted one, at a detection, than this many of the
    /// fit's own σ…
    pub replace_sigmas: f64,
    /// … and than this, metres (below it either plane measures as well).
    pub replace_floor_m: f64,
    /// With no platform in view, the rig's plane is replaced by the one the
    /// baskets' rims imply when they differ by more than this at a
    /// detection, metres (and by `replace_sigmas` of the rims' residual).
    pub rim_replace_floor_m: f64,
    /// … and never by a plane further than this from the rig's at the
    /// camera's foot, metres: a slope turns the platform, a layer of
    /// undetected baskets' tops or the ground beyond lies a step away.
    pub replace_max_offset_m: f64,
}

impl FrameParams {
    /// The paper's method: its seed model (P1 and h0 from the platform
    /// plane) and the mean of 200 random pixels of each box.
    pub fn paper() -> FrameParams {
        FrameParams {
            model: ModelChoice::Seed { h0_m: None, p1_ray: None },
            statistic: Statistic::Mean,
            samples: Some(200),
            ..FrameParams::default()
        }
    }
}

impl Default for FrameParams {
    fn default() -> Self {
        FrameParams {
            model: ModelChoice::Plane,
            statistic: Statistic::Top,
            samples: None,
            top: TopParams::default(),
            layers: LayerParams::default(),
            fit: FitParams::default(),
            warn_tilt_deg: 1.0,
            warn_offset_m: 0.01,
            replace_sigmas: 3.0,
            replace_floor_m: 0.002,
            rim_replace_floor_m: 0.01,
            replace_max_offset_m: 0.1,
        }
    }
}

/// The platform plane a frame was measured against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Platform {
    /// The plane used, camera frame, normal towards the camera.
    pub plane: Plane,
    /// `rig`, `fit` (the platform in view) or `rims` (the baskets' rims,
    /// when no platform is in view and they disagree with the rig).
    pub source: &'static str,
    /// The RANSAC fit, when one was made.
    pub fit: Option<PlaneFit>,
    /// Angle between the rig's plane and the fitted one, degrees.
    pub rig_vs_fit_deg: Option<f64>,
    /// Difference of the camera's height above the two, metres.
    pub rig_vs_fit_m: Option<f64>,
    /// The largest height difference of the two planes at a detection, metres.
    pub rig_vs_fit_at_detections_m: Option<f64>,
    /// The rig's plane was replaced by the fitted one ([`PlaneChoice::Auto`]).
    pub replaced_rig: bool,
    /// One σ of the plane's own height error at the detections, metres,
    /// when it was fitted (`None` for the rig's: a calibration says none).
    pub height_sigma_m: Option<f64>,
}

impl Platform {
    /// The camera's height above the plane, metres.
    pub fn camera_height_m(&self) -> f64 {
        self.plane.signed_distance(&Point3::origin())
    }
}

/// One detection measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectResult {
    /// As given.
    pub detection: Detection,
    /// The pixels used, `None` when the box lies outside the image.
    pub roi: Option<PixelBox>,
    /// The box was clipped to the image.
    pub clipped: bool,
    /// What its class means for the load.
    pub cargo: Cargo,
    /// The box's statistics, `None` without enough depth.
    pub stats: Option<RoiStats>,
    /// Fraction of its pixels with depth.
    pub valid_fraction: f64,
    /// Pixels with depth.
    pub valid_pixels: usize,
    /// Its layer, when it has a height.
    pub layer: Option<u32>,
    /// Horizontal distance from the point below the camera, metres.
    pub distance_m: Option<f64>,
    /// Why there is no height (`outside_image`, `no_valid_depth`, `no_top_surface`).
    pub reason: Option<&'static str>,
}

/// A measured frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// The plane used.
    pub platform: Platform,
    /// The height model used.
    pub model: HeightModel,
    /// One per detection, in input order.
    pub objects: Vec<ObjectResult>,
    /// The load this frame's baskets imply.
    pub counts: LayerCounts,
    /// Things a user should know (clipped boxes, unknown classes, a rig
    /// that disagrees with the platform it sees).
    pub warnings: Vec<String>,
}

impl FrameResult {
    /// True when the load rests on a guess: a basket without a height, or
    /// one whose height within two σ could be on another layer.
    pub fn volume_rests_on_guess(&self, layers: &LayerParams) -> bool {
        self.objects
            .iter()
            .filter(|o| o.cargo.is_basket())
            .any(|o| o.stats.is_none_or(|s| !layers.is_sure(s.height_m, s.sigma_m)))
    }
}

/// Measures one frame: the platform plane, each detection's height and
/// layer, and the load they imply. Fails only without a platform plane.
pub fn measure_frame(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    detections: &[Detection],
    plane: &PlaneChoice,
    params: &FrameParams,
) -> crate::Result<FrameResult> {
    if !rays.fit(depth) {
        return Err(crate::Error::Invalid(format!(
            "a {}×{} depth image of {} values does not fit the camera's rays",
            depth.width,
            depth.height,
            depth.data.len()
        )));
    }
    let mut warnings = Vec::new();
    let clipped: Vec<(Option<PixelBox>, bool)> =
        detections.iter().map(|d| PixelBox::clip(&d.bbox_px, depth.width, depth.height)).collect();
    let exclude: Vec<PixelBox> = clipped.iter().filter_map(|(b, _)| *b).collect();
    let prior = match plane {
        PlaneChoice::Rig(p) | PlaneChoice::Auto(p) => Some(*p),
        PlaneChoice::Fit { prior } => *prior,
    };
    let probes: Vec<(u32, u32)> = exclude.iter().map(|b| ((b.u0 + b.u1) / 2, (b.v0 + b.v1) / 2)).collect();
    let fit = fit_platform(depth, rays, &exclude, &probes, prior.as_ref(), &params.fit);
    let strong = fit.filter(|f| f.is_strong(&params.fit));
    let compare = |rig: &Plane, f: &PlatformFit| Platform {
        plane: *rig,
        source: "rig",
        fit: Some(f.fit),
        rig_vs_fit_deg: Some(rig.normal.angle(&f.fit.plane.normal).to_degrees()),
        rig_vs_fit_m: Some(rig.signed_distance(&Point3::origin()) - f.fit.plane.signed_distance(&Point3::origin())),
        rig_vs_fit_at_detections_m: Some(plane_gap_m(rig, &f.fit.plane, rays, &probes)),
        replaced_rig: false,
        height_sigma_m: None,
    };
    let unfitted = |p: &Plane| Platform {
        plane: *p,
        source: "rig",
        fit: None,
        rig_vs_fit_deg: None,
        rig_vs_fit_m: None,
        rig_vs_fit_at_detections_m: None,
        replaced_rig: false,
        height_sigma_m: None,
    };
    let weak = |f: &Option<PlatformFit>| match f {
        Some(f) => format!(
            "{} inliers, height uncertainty {:.1} mm at the detections (need {} and at most {:.1} mm)",
            f.fit.inlier_count,
            f.height_sigma_m * 1000.0,
            params.fit.min_inliers,
            params.fit.max_height_sigma_m * 1000.0
        ),
        None => "no plane among the depth pixels outside the detections".to_string(),
    };
    let off = |p: &Platform| {
        format!("{:.1}° and {:.0} mm", p.rig_vs_fit_deg.unwrap_or(0.0), p.rig_vs_fit_m.unwrap_or(0.0) * 1000.0)
    };
    // With --plane auto, whether the platform in view checked the rig.
    let mut fit_decided = false;
    let platform = match (plane, strong) {
        (PlaneChoice::Auto(p), Some(f)) => {
            let cmp = compare(p, &f);
            let gap = cmp.rig_vs_fit_at_detections_m.unwrap_or(0.0);
            let offset = cmp.rig_vs_fit_m.unwrap_or(0.0).abs();
            if offset > params.replace_max_offset_m {
                // A plane that far from the rig at the camera's foot is the
                // tops of baskets nobody detected, or the ground: not it.
                warnings.push(format!(
                    "the plane in view is {} off the rig's platform, too far at the camera's foot to be the \
                     platform (undetected baskets' tops?); measured against the rig's",
                    off(&cmp)
                ));
                cmp
            } else if gap > params.replace_floor_m && gap > params.replace_sigmas * f.height_sigma_m {
                fit_decided = true;
                warnings.push(format!(
                    "the rig's platform is {} off the platform in view ({:.0} mm at a detection, the fit's σ \
                     {:.1} mm); measured against the one in view",
                    off(&cmp),
                    gap * 1000.0,
                    f.height_sigma_m * 1000.0
                ));
                Platform {
                    plane: f.fit.plane,
                    source: "fit",
                    replaced_rig: true,
                    height_sigma_m: Some(f.height_sigma_m),
                    ..cmp
                }
            } else {
                fit_decided = true;
                cmp
            }
        }
        (PlaneChoice::Auto(p), None) => unfitted(p),
        (PlaneChoice::Rig(p), Some(f)) => {
            let cmp = compare(p, &f);
            if cmp.rig_vs_fit_deg.is_some_and(|d| d > params.warn_tilt_deg)
                || cmp.rig_vs_fit_m.is_some_and(|m| m.abs() > params.warn_offset_m)
            {
                warnings.push(format!(
                    "the rig's platform is {} off the platform in view (was the camera knocked, or is the \
                     trailer twisted?); --plane auto or fit measures against the one in view",
                    off(&cmp)
                ));
            }
            cmp
        }
        (PlaneChoice::Rig(p), None) => unfitted(p),
        (PlaneChoice::Fit { prior }, Some(f)) => match prior {
            Some(p) => {
                Platform { plane: f.fit.plane, source: "fit", height_sigma_m: Some(f.height_sigma_m), ..compare(p, &f) }
            }
            None => Platform {
                plane: f.fit.plane,
                source: "fit",
                fit: Some(f.fit),
                height_sigma_m: Some(f.height_sigma_m),
                ..unfitted(&f.fit.plane)
            },
        },
        (PlaneChoice::Fit { prior: Some(p) }, None) => {
            warnings.push(format!(
                "too little platform in view to fit it ({}); measured against the rig's plane",
                weak(&fit)
            ));
            unfitted(p)
        }
        (PlaneChoice::Fit { prior: None }, None) => {
            return Err(crate::Error::not_found(
                crate::ErrorKind::NoPlane,
                format!("no platform plane: {} (give a rig with camera_to_platform and --plane rig)", weak(&fit)),
            ));
        }
    };
    for (k, (det, (roi, was_clipped))) in detections.iter().zip(&clipped).enumerate() {
        if Cargo::of_class(&det.class) == Cargo::Unknown {
            warnings.push(format!("detection {k}: unknown class `{}` (kept, not counted in the load)", det.class));
        }
        if *was_clipped {
            warnings.push(format!(
                "detection {k}: box {:?} reaches outside the {}×{} image{}",
                det.bbox_px,
                depth.width,
                depth.height,
                if roi.is_some() { "; clipped to it" } else { "; nothing of it is inside" }
            ));
        }
    }
    let mut platform = platform;
    let mut objects = measure_objects(depth, rays, detections, &clipped, &platform, params);
    // No platform in view to check the rig against: the baskets' rims,
    // each on a whole number of layers, are the platform's evidence.
    if let (PlaneChoice::Auto(rig), false) = (plane, fit_decided)
        && let Some(rims) = rim_plane(rays, &objects, &platform.plane, &params.layers)
    {
        // The same comparison with the rig as a fit in view gets.
        let cmp = compare(rig, &PlatformFit { fit: rims, height_sigma_m: rims.residual_m });
        let gap = cmp.rig_vs_fit_at_detections_m.unwrap_or(0.0);
        let offset = cmp.rig_vs_fit_m.unwrap_or(0.0).abs();
        if gap > params.rim_replace_floor_m
            && gap > params.replace_sigmas * rims.residual_m
            && offset <= params.replace_max_offset_m
        {
            let mut rims = rims;
            let against = |rims: &PlaneFit, objects: &mut Vec<ObjectResult>| {
                let platform = Platform {
                    plane: rims.plane,
                    source: "rims",
                    replaced_rig: true,
                    height_sigma_m: Some(rims.residual_m),
                    ..compare(rig, &PlatformFit { fit: *rims, height_sigma_m: rims.residual_m })
                };
                *objects = measure_objects(depth, rays, detections, &clipped, &platform, params);
                platform
            };
            platform = against(&rims, &mut objects);
            // Each top was read against the rig's tilted plane; read
            // against the rims' own, they place it better.
            for _ in 0..RIM_ROUNDS {
                match rim_plane(rays, &objects, &rims.plane, &params.layers) {
                    Some(next) if plane_gap_m(&rims.plane, &next.plane, rays, &probes) > 0.001 => {
                        rims = next;
                        platform = against(&rims, &mut objects);
                    }
                    _ => break,
                }
            }
            warnings.push(format!(
                "no platform in view, and the rims of {} baskets put it {} off the rig's ({:.0} mm at a \
                 detection); measured against the rims' plane",
                rims.inlier_count,
                off(&platform),
                platform.rig_vs_fit_at_detections_m.unwrap_or(0.0) * 1000.0
            ));
        }
    }
    let model = model_of(&platform, params);
    let counts = LayerCounts::from_seen(objects.iter().filter_map(|o| Some((o.cargo, o.layer?))));
    Ok(FrameResult { platform, model, objects, counts, warnings })
}

/// The height model `params` asks for, over `platform`.
fn model_of(platform: &Platform, params: &FrameParams) -> HeightModel {
    match params.model {
        ModelChoice::Plane => HeightModel::above(&platform.plane),
        ModelChoice::Seed { h0_m, p1_ray } => HeightModel::seed(
            h0_m.unwrap_or_else(|| platform.camera_height_m()),
            &p1_ray.unwrap_or_else(|| -platform.plane.normal.into_inner()),
        ),
    }
}

/// Each detection measured against `platform`.
fn measure_objects(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    detections: &[Detection],
    clipped: &[(Option<PixelBox>, bool)],
    platform: &Platform,
    params: &FrameParams,
) -> Vec<ObjectResult> {
    let model = model_of(platform, params);
    let foot = Point3::origin() - platform.plane.normal.into_inner() * platform.camera_height_m();
    let mut objects = Vec::with_capacity(detections.len());
    for (k, (det, &(roi, was_clipped))) in detections.iter().zip(clipped).enumerate() {
        let cargo = Cargo::of_class(&det.class);
        let mut obj = ObjectResult {
            detection: det.clone(),
            roi,
            clipped: was_clipped,
            cargo,
            stats: None,
            valid_fraction: 0.0,
            valid_pixels: 0,
            layer: None,
            distance_m: None,
            reason: None,
        };
        let Some(r) = roi else {
            obj.reason = Some("outside_image");
            objects.push(obj);
            continue;
        };
        // The paper's methods read every pixel of the box, as the paper does.
        let read = if params.statistic == Statistic::Top && params.samples.is_none() {
            params.top.read_for(depth, &r, cargo)
        } else {
            RoiRead::all(r.upper_middle())
        };
        let hist = roi_histogram(depth, rays, &model, &r, &read, params.samples, k as u64 + 1);
        obj.valid_fraction = hist.valid_fraction();
        obj.valid_pixels = hist.valid;
        obj.stats = hist.stats(params.statistic, &params.top).map(|s| RoiStats {
            // The plane's own uncertainty adds to the box's.
            sigma_m: s.sigma_m.hypot(platform.height_sigma_m.unwrap_or(0.0)),
            ..s
        });
        match obj.stats {
            Some(s) => {
                obj.layer = Some(params.layers.layer_of(s.height_m));
                obj.distance_m =
                    roi_point_at_height(rays, &HeightModel::above(&platform.plane), &r, s.height_m).map(|p| {
                        let d = p - foot;
                        (d - platform.plane.normal.into_inner() * platform.plane.normal.dot(&d)).norm()
                    });
            }
            None => {
                obj.reason = Some(if hist.valid < params.top.min_pixels { "no_valid_depth" } else { "no_top_surface" })
            }
        }
        objects.push(obj);
    }
    objects
}

/// The platform that the baskets' rims imply: each basket's top is a whole
/// number of layers above it. Planes through three tops, each lowered by one
/// of the layers around what `plane` says, are tried; the one that puts the
/// most tops on a whole layer (within `RIM_TOLERANCE_M`) wins, the nearest to
/// `plane` among equals (a plane a layer lower fits the tops as well), and is
/// refitted on those tops. Needs four baskets (one more than a plane, so that
/// the residual says how well they agree); the residual is its uncertainty.
fn rim_plane(rays: &Rays, objects: &[ObjectResult], plane: &Plane, layers: &LayerParams) -> Option<PlaneFit> {
    let up = plane.normal.into_inner();
    let model = HeightModel::above(plane);
    let step = layers.layer_height_m;
    let tops: Vec<(Point3<f64>, u32)> = objects
        .iter()
        .filter(|o| o.cargo.is_basket() && !o.clipped)
        .filter_map(|o| {
            let (s, r) = (o.stats?, o.roi?);
            Some((roi_point_at_height(rays, &model, &r, s.height_m)?, o.layer?))
        })
        .take(MAX_RIM_TOPS)
        .collect();
    if tops.len() < 4 {
        return None;
    }
    // The tops on a whole layer above `cand`, each lowered to the platform.
    let feet_on = |cand: &Plane| -> Vec<Point3<f64>> {
        tops.iter()
            .filter_map(|(t, _)| {
                let h = cand.signed_distance(t);
                let l = (h / step).round();
                (l >= 1.0 && (h - l * step).abs() < RIM_TOLERANCE_M).then(|| t - cand.normal.into_inner() * l * step)
            })
            .collect()
    };
    let moved = |cand: &Plane| {
        tops.iter().map(|(t, _)| (cand.signed_distance(t) - plane.signed_distance(t)).abs()).sum::<f64>()
    };
    let n = tops.len();
    let mut best: Option<(usize, f64, Plane)> = None;
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                for shift in 0..27u32 {
                    let lowered = |(t, l): &(Point3<f64>, u32), d: u32| {
                        let l = *l as i64 + d as i64 - 1;
                        (l >= 1).then(|| t - up * l as f64 * step)
                    };
                    let (Some(a), Some(b), Some(c)) =
                        (lowered(&tops[i], shift % 3), lowered(&tops[j], shift / 3 % 3), lowered(&tops[k], shift / 9))
                    else {
                        continue;
                    };
                    let Some(cand) = Plane::through(&a, &b, &c).map(|p| p.facing(&Point3::origin())) else { continue };
                    let score = (feet_on(&cand).len(), moved(&cand));
                    if best.is_none_or(|(count, m, _)| score.0 > count || (score.0 == count && score.1 < m)) {
                        best = Some((score.0, score.1, cand));
                    }
                }
            }
        }
    }
    let (_, _, cand) = best?;
    let feet = feet_on(&cand);
    if feet.len() < 4 {
        return None;
    }
    let fitted = Plane::fit(feet.iter())?.facing(&Point3::origin());
    let residual_m =
        (feet.iter().map(|p| fitted.signed_distance(p).powi(2)).sum::<f64>() / (feet.len() - 3) as f64).sqrt();
    Some(PlaneFit {
        plane: fitted,
        inlier_count: feet.len(),
        inlier_fraction: feet.len() as f64 / n as f64,
        residual_m,
    })
}

/// Rounds of reading the tops against the rims' plane and refitting it.
const RIM_ROUNDS: usize = 3;
/// A basket's top within this of a whole layer above a plane is on it, metres.
const RIM_TOLERANCE_M: f64 = 0.015;
/// The rims tried for the platform: enough for a plane, few enough to try
/// every three of them.
const MAX_RIM_TOPS: usize = 12;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::depth::DepthImage;

    #[test]
    fn clipping_keeps_pixel_centres_inside() {
        assert_eq!(
            PixelBox::clip(&[10.0, 20.0, 30.0, 25.0], 100, 100),
            (Some(PixelBox { u0: 10, v0: 20, u1: 30, v1: 25 }), false)
        );
        let (b, clipped) = PixelBox::clip(&[-20.0, 90.0, 30.0, 140.0], 100, 100);
        assert_eq!((b, clipped), (Some(PixelBox { u0: 0, v0: 90, u1: 30, v1: 100 }), true));
        assert_eq!(PixelBox::clip(&[120.0, 0.0, 150.0, 10.0], 100, 100), (None, true));
    }

    #[test]
    fn rig_plane_and_both_models_agree_on_a_level_platform() {
        // Camera 1 m up, pitched 45° down; a point 0.3 m above the platform.
        let t = camera_to_platform(45.0, 1.0);
        let plane = platform_plane(&t);
        let q = t.inverse() * Point3::new(0.8, 0.1, 0.3);
        assert!((HeightModel::above(&plane).height(&q) - 0.3).abs() < 1e-12);
        let down = t.inverse().rotation * -Vector3::z();
        assert!((HeightModel::seed(1.0, &down).height(&q) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn the_top_surface_is_the_highest_supported_mode_not_the_mean() {
        let mut h = HeightHistogram::new();
        // Platform, a basket's side wall (uniform), its rim, a few flyers above.
        for k in 0..4000 {
            h.add(0.001 * (k % 7) as f64, k % 2 == 0);
        }
        for k in 0..3000 {
            h.add(0.26 * k as f64 / 3000.0, k % 2 == 0);
        }
        for k in 0..800 {
            h.add(0.26 + 0.001 * ((k % 3) as f64 - 1.0), k % 2 == 0);
        }
        for k in 0..30 {
            h.add(0.5 + k as f64 * 0.01, true);
        }
        // A neighbour's top taken in at the box's border only.
        for k in 0..900 {
            h.add(0.52 + 0.001 * (k % 5) as f64, false);
        }
        h.looked = h.valid;
        let s = h.stats(Statistic::Top, &TopParams::default()).unwrap();
        assert!((s.height_m - 0.26).abs() < 0.004, "{}", s.height_m);
        assert!(s.mean_m < 0.15, "the mean sits far below the rim: {}", s.mean_m);
        assert!(s.p10_m < 0.01 && s.p90_m > 0.2, "{s:?}");
    }

    #[test]
    fn pinhole_rows_and_the_ray_table_give_the_same_heights() {
        let cam = CameraModel::pinhole(40, 30, 30.0, 30.0, 19.5, 14.5);
        let depth = DepthImage {
            width: 40,
            height: 30,
            data: (0..1200).map(|i| 800 + (i % 40) as u16 * 3).collect(),
            scale: 0.001,
        };
        let model = HeightModel { k: Vector3::new(0.1, -0.7, -0.7).normalize(), offset_m: 1.0 };
        let roi = PixelBox { u0: 5, v0: 3, u1: 33, v1: 27 };
        let read = TopParams::default().read_for(&depth, &roi, Cargo::Empty);
        let a = roi_histogram(&depth, &Rays::of(&cam), &model, &roi, &read, None, 0);
        let b = roi_histogram(
            &depth,
            &Rays::Table { grid: cam.normalized_grid(), width: 40 },
            &model,
            &roi,
            &read,
            None,
            0,
        );
        assert_eq!(a.valid, roi.area());
        assert!((a.sum_m - b.sum_m).abs() < 1e-3, "{} {}", a.sum_m, b.sum_m);
    }

    #[test]
    fn layers_and_hidden_baskets() {
        let p = LayerParams::default();
        assert_eq!(
            (p.layer_of(0.07), p.layer_of(0.26), p.layer_of(0.31), p.layer_of(0.52), p.layer_of(0.79)),
            (1, 1, 2, 2, 3)
        );
        let c = LayerCounts::from_seen([
            (Cargo::Full, 1),
            (Cargo::Empty, 1),
            (Cargo::Empty, 2),
            (Cargo::Loose, 1),
            (Cargo::Unknown, 1),
        ]);
        assert_eq!(c.baskets, vec![3, 1]);
        assert_eq!(c.full, vec![2, 0]);
        assert_eq!(c.layers_full(1), 1);
        let mut run = LayerCounts { baskets: vec![4], full: vec![4] };
        run.keep_max(&c);
        assert_eq!((run.baskets, run.full), (vec![4, 1], vec![4, 0]));
    }

    /// A camera `height_m` above a platform, pitched `pitch_deg` down
    /// along its x axis.
    fn camera_to_platform(pitch_deg: f64, height_m: f64) -> Isometry3<f64> {
        let p = pitch_deg.to_radians();
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(-p.sin(), 0.0, -p.cos()),
            Vector3::new(p.cos(), 0.0, -p.sin()),
        ]));
        Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, height_m),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    /// A camera 1.2 m above a platform, pitched 50° down, the platform then
    /// turned by `tilt_deg` about its y axis (a slope the rig does not
    /// know): the rig's `camera_to_platform` and the true one.
    fn mounting(tilt_deg: f64) -> (Isometry3<f64>, Isometry3<f64>) {
        let rig = camera_to_platform(50.0, 1.2);
        let slope = Isometry3::rotation(Vector3::y() * tilt_deg.to_radians());
        (rig, slope * rig)
    }

    /// Six flat basket tops (0.3 × 0.25 m, at the given heights, in rows
    /// 0.6, 0.95 and 1.3 m ahead) seen by a 320 × 240 camera mounted as `truth`, the platform around them in view
    /// or not: the depth image (noise-free) and the detections.
    fn tops_scene(
        truth: &Isometry3<f64>,
        heights: [f64; 6],
        platform: bool,
    ) -> (DepthImage, CameraModel, Vec<Detection>) {
        let cam = CameraModel::pinhole(320, 240, 200.0, 200.0, 159.5, 119.5);
        let rects: Vec<(f64, f64, f64)> =
            (0..6).map(|k| (0.6 + 0.35 * (k / 2) as f64, -0.2 + 0.4 * (k % 2) as f64, heights[k])).collect();
        let inside = |(x, y, _): &(f64, f64, f64), p: &Point3<f64>| (p.x - x).abs() < 0.15 && (p.y - y).abs() < 0.125;
        let (o, mut data) = (truth.translation.vector, Vec::with_capacity(320 * 240));
        for v in 0..240 {
            for u in 0..320 {
                let d = truth.rotation * Vector3::new((u as f64 - 159.5) / 200.0, (v as f64 - 119.5) / 200.0, 1.0);
                let hit = |h: f64| Some((h - o.z) / d.z).filter(|t| *t > 0.0).map(|t| (t, Point3::from(o + d * t)));
                let top = rects
                    .iter()
                    .filter_map(|r| hit(r.2).filter(|(_, p)| inside(r, p)).map(|(t, _)| t))
                    .fold(f64::INFINITY, f64::min);
                let floor =
                    hit(0.0).filter(|(_, p)| platform && (0.3..2.5).contains(&p.x) && p.y.abs() < 0.8).map(|(t, _)| t);
                let z = if top.is_finite() { Some(top) } else { floor };
                data.push(z.map_or(0, |z| (z / 0.001).round() as u16));
            }
        }
        let dets = rects
            .iter()
            .map(|&(x, y, h)| {
                let corners = [(-0.15, -0.125), (0.15, -0.125), (-0.15, 0.125), (0.15, 0.125)]
                    .map(|(dx, dy)| truth.inverse() * Point3::new(x + dx, y + dy, h))
                    .map(|c| (200.0 * c.x / c.z + 159.5, 200.0 * c.y / c.z + 119.5));
                let (us, vs) = (corners.map(|c| c.0), corners.map(|c| c.1));
                let lo = |a: [f64; 4]| a.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = |a: [f64; 4]| a.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                Detection { class: "basket".into(), score: None, bbox_px: [lo(us), lo(vs), hi(us), hi(vs)] }
            })
            .collect();
        (DepthImage { width: 320, height: 240, data, scale: 0.001 }, cam, dets)
    }

    /// `tops_scene` measured with `--plane auto` against the rig's mounting.
    fn auto_frame(rig: &Isometry3<f64>, truth: &Isometry3<f64>, tops: [f64; 6], platform: bool) -> FrameResult {
        let (depth, cam, dets) = tops_scene(truth, tops, platform);
        let auto = PlaneChoice::Auto(platform_plane(rig));
        measure_frame(&depth, &Rays::of(&cam), &dets, &auto, &FrameParams::default()).unwrap()
    }

    fn heights(r: &FrameResult) -> Vec<f64> {
        r.objects.iter().map(|o| o.stats.map_or(f64::NAN, |s| s.height_m)).collect()
    }

    #[test]
    fn auto_replaces_a_rig_plane_the_platform_in_view_disagrees_with() {
        let (rig, truth) = mounting(3.0);
        let tops = [0.26, 0.26, 0.26, 0.26, 0.52, 0.26];
        let auto = auto_frame(&rig, &truth, tops, true);
        assert_eq!((auto.platform.source, auto.platform.replaced_rig), ("fit", true), "{:?}", auto.warnings);
        assert!(auto.platform.rig_vs_fit_at_detections_m.unwrap() > 0.02);
        for (h, t) in heights(&auto).iter().zip(tops) {
            assert!((h - t).abs() < 0.003, "{:?}", heights(&auto));
        }
        let layers: Vec<Option<u32>> = auto.objects.iter().map(|o| o.layer).collect();
        assert_eq!(layers, [1, 1, 1, 1, 2, 1].map(Some));
        // The rig alone measures against the slope it does not know.
        let (depth, cam, dets) = tops_scene(&truth, tops, true);
        let rig_only = PlaneChoice::Rig(platform_plane(&rig));
        let rigged = measure_frame(&depth, &Rays::of(&cam), &dets, &rig_only, &FrameParams::default()).unwrap();
        assert_eq!((rigged.platform.source, rigged.platform.replaced_rig), ("rig", false));
        assert!(heights(&rigged).iter().zip(tops).any(|(h, t)| (h - t).abs() > 0.02), "{:?}", heights(&rigged));
    }

    #[test]
    fn auto_keeps_a_rig_plane_the_platform_in_view_agrees_with() {
        let (rig, _) = mounting(0.0);
        let r = auto_frame(&rig, &rig, [0.26; 6], true);
        assert_eq!((r.platform.source, r.platform.replaced_rig, r.platform.height_sigma_m), ("rig", false, None));
        assert!(r.platform.rig_vs_fit_at_detections_m.unwrap() < 0.001);
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }

    #[test]
    fn with_no_platform_in_view_the_rims_stand_in_for_it() {
        let (rig, truth) = mounting(3.0);
        let tops = [0.26, 0.26, 0.26, 0.26, 0.52, 0.52];
        let r = auto_frame(&rig, &truth, tops, false);
        assert_eq!((r.platform.source, r.platform.replaced_rig), ("rims", true), "{:?}", r.warnings);
        assert!(r.platform.rig_vs_fit_deg.unwrap() > 2.5, "{:?}", r.platform);
        for (h, t) in heights(&r).iter().zip(tops) {
            assert!((h - t).abs() < 0.004, "{:?}", heights(&r));
        }
        assert!(r.warnings.iter().any(|w| w.contains("rims of 6 baskets")), "{:?}", r.warnings);
        // Level, the rims agree with the rig and change nothing.
        assert_eq!(auto_frame(&rig, &rig, tops, false).platform.source, "rig");
    }

    /// Heights drawn about `h` with a triangular spread of ±`half_m`.
    fn around(h: &mut HeightHistogram, at: f64, half_m: f64, n: usize) {
        for k in 0..n {
            let a = (k % 17) as f64 / 16.0 + (k % 13) as f64 / 12.0 - 1.0;
            h.add(at + a * half_m, true);
        }
    }

    #[test]
    fn a_thin_top_is_at_its_peak_a_broad_one_at_its_edge() {
        // A rim's top face alone: a spike.
        let mut rim = HeightHistogram::new();
        around(&mut rim, 0.26, 0.004, 2000);
        for k in 0..8000 {
            rim.add(0.02 * (k % 10) as f64 / 10.0, true); // the crate's floor
        }
        let t = rim.top_surface(&TopParams::default()).unwrap();
        assert!((t.height_m - 0.26).abs() < 0.0015, "{t:?}");
        assert_eq!(t.evidence, Evidence::Rim);
        // A wall up to the top, seen side-on: a plateau with an edge.
        let mut wall = HeightHistogram::new();
        for k in 0..4000 {
            around(&mut wall, 0.1 + 0.16 * k as f64 / 4000.0, 0.003, 1);
        }
        let t = wall.top_surface(&TopParams::default()).unwrap();
        assert!((t.height_m - 0.26).abs() < 0.003, "{t:?}");
        assert_eq!(t.evidence, Evidence::Wall);
        // Filling over most of the box.
        let mut full = HeightHistogram::new();
        around(&mut full, 0.25, 0.008, 3000);
        around(&mut full, 0.05, 0.01, 1000);
        let t = full.top_surface(&TopParams::default()).unwrap();
        assert_eq!(t.evidence, Evidence::FillSurface);
        // The stated σ grows with the top's blur.
        let mut blurred = HeightHistogram::new();
        around(&mut blurred, 0.26, 0.012, 2000);
        assert!(
            blurred.top_surface(&TopParams::default()).unwrap().sigma_m
                > 1.5 * rim.top_surface(&TopParams::default()).unwrap().sigma_m
        );
    }

    #[test]
    fn a_layer_is_sure_only_when_two_sigma_stay_on_it() {
        let p = LayerParams::default();
        assert!(p.is_sure(0.26, 0.005));
        assert!(!p.is_sure(0.29, 0.01), "0.29 + 2 σ reaches the second layer's 0.30");
        assert!(p.is_sure(0.52, 0.015));
    }

    #[test]
    fn the_rows_just_below_a_farther_background_are_left_out() {
        // Background 2 m at rows 0–9, a surface 1 m from row 10: a stereo
        // camera smears the surface's depth up into the background's rows.
        let data = (0..20 * 16).map(|i| if i / 16 < 10 { 2000 } else { 1000 }).collect();
        let depth = DepthImage { width: 16, height: 20, data, scale: 0.001 };
        let cam = CameraModel::pinhole(16, 20, 20.0, 20.0, 7.5, 9.5);
        let model = HeightModel { k: Vector3::new(0.0, -0.7, -0.7).normalize(), offset_m: 1.0 };
        let roi = PixelBox { u0: 0, v0: 0, u1: 16, v1: 20 };
        let read = TopParams::default().read_for(&depth, &roi, Cargo::Empty);
        let h = roi_histogram(&depth, &Rays::of(&cam), &model, &roi, &read, None, 0);
        assert_eq!(h.valid, 16 * 20 - 16 * 3, "rows 10, 11 and 12 are dropped");
        let all = roi_histogram(&depth, &Rays::of(&cam), &model, &roi, &RoiRead::all(roi), None, 0);
        assert_eq!(all.valid, 16 * 20);
    }

    #[test]
    fn loose_fruit_is_read_within_its_own_depth() {
        // An orange at 1 m in the middle of its box, a crate wall 10 cm behind it.
        let data = (0..40 * 40)
            .map(|i| if (10..30).contains(&(i % 40)) && (10..30).contains(&(i / 40)) { 1000 } else { 1100 })
            .collect();
        let depth = DepthImage { width: 40, height: 40, data, scale: 0.001 };
        let roi = PixelBox { u0: 0, v0: 0, u1: 40, v1: 40 };
        let read = TopParams::default().read_for(&depth, &roi, Cargo::Loose);
        assert_eq!((read.raw_min, read.raw_max), (940, 1060));
        assert_eq!(read.central, roi.centre());
        let basket = TopParams::default().read_for(&depth, &roi, Cargo::Full);
        assert_eq!((basket.raw_min, basket.raw_max), (1, u16::MAX));
    }
}
