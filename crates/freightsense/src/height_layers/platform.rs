//! The loading platform's plane fitted to the depth outside the detections.

use super::*;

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
pub(super) fn plane_gap_m(a: &Plane, b: &Plane, rays: &Rays, probes: &[(u32, u32)]) -> f64 {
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
