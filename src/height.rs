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
    let gather = |stride: u32| {
        let mut points = Vec::new();
        for v in (stride / 2..depth.height).step_by(stride as usize) {
            let boxes: Vec<&PixelBox> = exclude.iter().filter(|b| (b.v0..b.v1).contains(&v)).collect();
            for u in (stride / 2..depth.width).step_by(stride as usize) {
                let raw = depth.data[(v * depth.width + u) as usize];
                if raw == 0 || boxes.iter().any(|b| (b.u0..b.u1).contains(&u)) {
                    continue;
                }
                let z = raw as f64 * depth.scale;
                let (x, y) = rays.at(u, v);
                let p = Point3::new(x * z, y * z, z);
                if p.coords.norm() > params.max_range_m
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
}

impl Default for TopParams {
    fn default() -> Self {
        TopParams { min_fraction: 0.05, min_pixels: 20, window_m: 0.012 }
    }
}

const BIN_M: f64 = 0.002;
const HIST_LO_M: f64 = -0.3;
const HIST_BINS: usize = 1600;
/// Pixels of a box read in full; larger boxes are read on a coarser grid.
const MAX_ROI_PIXELS: usize = 60_000;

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

    /// Adds every `step`-th of a row of raw depths whose bin positions are
    /// `raw · g + c` with `g` growing by `dg` a pixel (heights linear along
    /// the row, in bins),
    /// the pixels in `central` (indices into the row) counted as central too.
    /// The hot loop of a frame: one multiply-add and two increments a pixel.
    fn add_row(&mut self, row: &[u16], step: usize, g0: f64, dg: f64, c: f64, central: std::ops::Range<usize>) {
        let (mut g, dg, c1) = (g0 as f32, (dg * step as f64) as f32, c as f32 + 1.0);
        let (mut n, mut sum) = (0u32, 0.0f32);
        let top = HIST_BINS as i32 + 1;
        for (i, &raw) in row.iter().enumerate().step_by(step) {
            if raw != 0 {
                let b = raw as f32 * g + c1;
                sum += b;
                n += 1;
                let k = (b as i32).clamp(0, top) as usize;
                self.bins[k] += 1;
                if central.contains(&i) {
                    self.central[k] += 1;
                }
            }
            g += dg;
        }
        self.valid += n as usize;
        // Back from bin units (shifted by one) to metres.
        self.sum_m += (sum as f64 - n as f64) * BIN_M + n as f64 * HIST_LO_M;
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
    /// threshold, placed at its upper edge, where the lightly smoothed
    /// histogram falls to half the mode's peak. A basket's rim above its
    /// walls and the cap of an orange are both a cliff in the histogram
    /// (nothing above the top, much just below it); the edge of a cliff is
    /// at half its height whatever the noise, where a mode's peak or mean
    /// would sit below it.
    ///
    /// The mode must also be seen in the box's upper middle
    /// ([`PixelBox::upper_middle`]): a neighbour taken in at the box's sides,
    /// or a taller object in front seen where it hides the lower part of
    /// this one, is not the object. `None` when no mode is supported.
    pub fn top_surface(&self, params: &TopParams) -> Option<f64> {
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
        let level = smooth(peak) / 2.0;
        let mut j = peak;
        while j + 1 < HIST_BINS && smooth(j + 1) >= level {
            j += 1;
        }
        // Between bin j (at or above half) and j + 1 (below it).
        let (a, b) = (smooth(j), smooth(j + 1));
        let frac = if a > b { (a - level) / (a - b) } else { 0.0 };
        Some(HIST_LO_M + (j as f64 + 0.5 + frac) * BIN_M)
    }

    /// The statistics, `None` with too few valid pixels.
    pub fn stats(&self, statistic: Statistic, params: &TopParams) -> Option<RoiStats> {
        if self.valid < params.min_pixels {
            return None;
        }
        let mean_m = self.sum_m / self.valid as f64;
        let height_m = match statistic {
            Statistic::Top => self.top_surface(params)?,
            Statistic::Mean => mean_m,
        };
        Some(RoiStats { height_m, p10_m: self.percentile(0.1), p90_m: self.percentile(0.9), mean_m })
    }
}

/// Which number of a box's heights is the object's height.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    /// The top surface's mode (this project's).
    Top,
    /// The mean (the paper's Hc).
    Mean,
}

/// The heights of the pixels in `roi`: every pixel, or `samples` random ones
/// (the paper's sampling, deterministic from `seed`).
pub fn roi_histogram(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    model: &HeightModel,
    roi: &PixelBox,
    samples: Option<usize>,
    seed: u64,
) -> HeightHistogram {
    let mut hist = HeightHistogram::new();
    // A box that leaves the image, or an image the rays do not fit, reads what is inside (or nothing).
    let roi = &PixelBox { u1: roi.u1.min(depth.width), v1: roi.v1.min(depth.height), ..*roi };
    if roi.u1 <= roi.u0 || roi.v1 <= roi.v0 || !rays.fit(depth) {
        return hist;
    }
    let inner = roi.upper_middle();
    let w = depth.width;
    let scale = depth.scale;
    let pixel = |u: u32, v: u32, hist: &mut HeightHistogram| {
        let raw = depth.data[(v * w + u) as usize];
        if raw != 0 {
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
            for v in (roi.v0..roi.v1).step_by(step) {
                let row = &depth.data[(v * w) as usize..][roi.u0 as usize..roi.u1 as usize];
                let f = model.k.x * (roi.u0 as f64 - cx) / fx + model.k.y * (v as f64 - cy) / fy + model.k.z;
                let central = if (inner.v0..inner.v1).contains(&v) {
                    (inner.u0 - roi.u0) as usize..(inner.u1 - roi.u0) as usize
                } else {
                    0..0
                };
                hist.add_row(row, step, f * to_bins, model.k.x / fx * to_bins, c, central);
            }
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
    /// The rig's `camera_to_platform` (also fitted, to warn when they disagree).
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
        }
    }
}

/// The platform plane a frame was measured against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Platform {
    /// The plane used, camera frame, normal towards the camera.
    pub plane: Plane,
    /// `rig` or `fit`.
    pub source: &'static str,
    /// The RANSAC fit, when one was made.
    pub fit: Option<PlaneFit>,
    /// Angle between the rig's plane and the fitted one, degrees.
    pub rig_vs_fit_deg: Option<f64>,
    /// Difference of the camera's height above the two, metres.
    pub rig_vs_fit_m: Option<f64>,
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
        PlaneChoice::Rig(p) => Some(*p),
        PlaneChoice::Fit { prior } => *prior,
    };
    let probes: Vec<(u32, u32)> = exclude.iter().map(|b| ((b.u0 + b.u1) / 2, (b.v0 + b.v1) / 2)).collect();
    let fit = fit_platform(depth, rays, &exclude, &probes, prior.as_ref(), &params.fit);
    let strong = fit.filter(|f| f.is_strong(&params.fit)).map(|f| f.fit);
    let compare = |rig: &Plane, f: &PlaneFit| {
        (
            Some(rig.normal.angle(&f.plane.normal).to_degrees()),
            Some(rig.signed_distance(&Point3::origin()) - f.plane.signed_distance(&Point3::origin())),
        )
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
    let platform = match (plane, strong) {
        (PlaneChoice::Rig(p), strong) => {
            let (deg, m) = strong.as_ref().map_or((None, None), |f| compare(p, f));
            if deg.is_some_and(|d| d > params.warn_tilt_deg) || m.is_some_and(|m| m.abs() > params.warn_offset_m) {
                warnings.push(format!(
                    "the rig's platform is {:.1}° and {:.0} mm off the platform in view (was the camera knocked, \
                     or is the trailer twisted?); --plane fit measures against the one in view",
                    deg.unwrap_or(0.0),
                    m.unwrap_or(0.0) * 1000.0
                ));
            }
            Platform { plane: *p, source: "rig", fit: strong, rig_vs_fit_deg: deg, rig_vs_fit_m: m }
        }
        (PlaneChoice::Fit { .. }, Some(f)) => {
            let (deg, m) = prior.as_ref().map_or((None, None), |p| compare(p, &f));
            Platform { plane: f.plane, source: "fit", fit: Some(f), rig_vs_fit_deg: deg, rig_vs_fit_m: m }
        }
        (PlaneChoice::Fit { prior: Some(p) }, None) => {
            warnings.push(format!(
                "too little platform in view to fit it ({}); measured against the rig's plane",
                weak(&fit)
            ));
            Platform { plane: *p, source: "rig", fit: None, rig_vs_fit_deg: None, rig_vs_fit_m: None }
        }
        (PlaneChoice::Fit { prior: None }, None) => {
            return Err(crate::Error::not_found(
                "no_plane",
                format!("no platform plane: {} (give a rig with camera_to_platform and --plane rig)", weak(&fit)),
            ));
        }
    };
    let model = match params.model {
        ModelChoice::Plane => HeightModel::above(&platform.plane),
        ModelChoice::Seed { h0_m, p1_ray } => HeightModel::seed(
            h0_m.unwrap_or_else(|| platform.camera_height_m()),
            &p1_ray.unwrap_or_else(|| -platform.plane.normal.into_inner()),
        ),
    };
    let foot = Point3::origin() - platform.plane.normal.into_inner() * platform.camera_height_m();
    let mut objects = Vec::with_capacity(detections.len());
    for (k, (det, (roi, was_clipped))) in detections.iter().zip(clipped).enumerate() {
        let cargo = Cargo::of_class(&det.class);
        if cargo == Cargo::Unknown {
            warnings.push(format!("detection {k}: unknown class `{}` (kept, not counted in the load)", det.class));
        }
        if was_clipped {
            warnings.push(format!(
                "detection {k}: box {:?} reaches outside the {}×{} image{}",
                det.bbox_px,
                depth.width,
                depth.height,
                if roi.is_some() { "; clipped to it" } else { "; nothing of it is inside" }
            ));
        }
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
        let hist = roi_histogram(depth, rays, &model, &r, params.samples, k as u64 + 1);
        obj.valid_fraction = hist.valid_fraction();
        obj.valid_pixels = hist.valid;
        obj.stats = hist.stats(params.statistic, &params.top);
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
    let counts = LayerCounts::from_seen(objects.iter().filter_map(|o| Some((o.cargo, o.layer?))));
    Ok(FrameResult { platform, model, objects, counts, warnings })
}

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
        let p = std::f64::consts::FRAC_PI_4;
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(-p.sin(), 0.0, -p.cos()),
            Vector3::new(p.cos(), 0.0, -p.sin()),
        ]));
        let t = Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 1.0),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        );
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
        let a = roi_histogram(&depth, &Rays::of(&cam), &model, &roi, None, 0);
        let b = roi_histogram(&depth, &Rays::Table { grid: cam.normalized_grid(), width: 40 }, &model, &roi, None, 0);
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
}
