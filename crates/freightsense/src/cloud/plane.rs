//! The dominant plane of a cloud by RANSAC, refined by least squares.

use crate::geometry::Plane;
use nalgebra::{Matrix3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// A fitted plane and how well the cloud supports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneFit {
    /// The plane (normal towards the camera when fitted by [`dominant_plane`]).
    pub plane: Plane,
    /// Points within the threshold.
    pub inlier_count: usize,
    /// Fraction of all points that are inliers.
    pub inlier_fraction: f64,
    /// RMS distance of the inliers from the plane, metres.
    pub residual_m: f64,
}

/// Parameters of [`dominant_plane`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneParams {
    /// Inlier band half-width, metres.
    pub threshold_m: f64,
    /// RANSAC hypotheses.
    pub iterations: usize,
    /// Points scored per hypothesis (a fixed subsample keeps the cost flat).
    pub sample_count: usize,
    /// RNG seed: results are reproducible.
    pub seed: u64,
}

impl Default for PlaneParams {
    fn default() -> Self {
        PlaneParams { threshold_m: 0.02, iterations: 300, sample_count: 4000, seed: 1 }
    }
}

/// The plane supported by most points, its normal turned towards `viewer`.
pub fn dominant_plane(points: &[[f32; 3]], viewer: &Point3<f64>, params: &PlaneParams) -> Option<PlaneFit> {
    if points.len() < 3 {
        return None;
    }
    let step = (points.len() / params.sample_count.max(1)).max(1);
    let sample: Vec<Point3<f64>> = points.iter().step_by(step).map(super::p64).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let hypotheses: Vec<Plane> = (0..params.iterations)
        .filter_map(|_| {
            let pick = |rng: &mut ChaCha8Rng| sample[rng.random_range(0..sample.len())];
            let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
            Plane::through(&a, &b, &c)
        })
        .collect();
    let t = params.threshold_m;
    let best = hypotheses
        .par_iter()
        .map(|pl| (sample.iter().filter(|p| pl.signed_distance(p).abs() < t).count(), *pl))
        .max_by_key(|(count, _)| *count)?
        .1;
    let all: Vec<Point3<f64>> = points.iter().map(super::p64).collect();
    let mut plane = best;
    let mut inliers: Vec<Point3<f64>> = Vec::new();
    // The LS refit moves the band; two rounds settle it.
    for _ in 0..2 {
        inliers = all.iter().filter(|p| plane.signed_distance(p).abs() < t).copied().collect();
        plane = Plane::fit(inliers.iter())?;
    }
    let plane = plane.facing(viewer);
    let residual =
        (inliers.iter().map(|p| plane.signed_distance(p).powi(2)).sum::<f64>() / inliers.len().max(1) as f64).sqrt();
    Some(PlaneFit {
        plane,
        inlier_count: inliers.len(),
        inlier_fraction: inliers.len() as f64 / points.len() as f64,
        residual_m: residual,
    })
}

/// The RANSAC plane `start` refined on inverse depth ([`Plane::fit_inverse_depth`])
/// over the points within `band_m` of it, refitted until it settles; the
/// refined fit and its inliers. The depth noise of a stereo camera at a few
/// metres is along the rays and tilts a total-least-squares plane.
pub fn refine_on_inverse_depth(all: &[Point3<f64>], start: &PlaneFit, band_m: f64) -> (PlaneFit, Vec<Point3<f64>>) {
    let mut fit = *start;
    let mut inliers: Vec<Point3<f64>> = Vec::new();
    for _ in 0..6 {
        inliers = all.iter().filter(|p| fit.plane.signed_distance(p).abs() < band_m).copied().collect();
        let Some(plane) = Plane::fit_inverse_depth(inliers.iter()) else { break };
        let plane = plane.facing(&Point3::origin());
        let moved = plane.normal.angle(&fit.plane.normal) + (plane.d - fit.plane.d).abs();
        fit.plane = plane;
        if moved < 1e-6 {
            break;
        }
    }
    let n = inliers.len().max(1) as f64;
    fit.inlier_count = inliers.len();
    fit.inlier_fraction = inliers.len() as f64 / all.len().max(1) as f64;
    fit.residual_m = (inliers.iter().map(|p| fit.plane.signed_distance(p).powi(2)).sum::<f64>() / n).sqrt();
    (fit, inliers)
}

/// The uncertainty of a plane fitted to `inliers` on inverse depth: the
/// plane as `m · p = 1` and the covariance of `m` (linear least squares,
/// from the residuals), `None` when the points do not fix it.
pub fn inverse_depth_covariance(plane: &Plane, inliers: &[Point3<f64>]) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    // m = n / d, with d < 0 for a normal towards the camera.
    let m = plane.normal.into_inner() / plane.d;
    let mut a = Matrix3::zeros();
    let mut ss = 0.0;
    for p in inliers {
        let r = p.coords / p.z;
        a += r * r.transpose();
        ss += (1.0 / p.z - m.dot(&r)).powi(2);
    }
    let dof = inliers.len().saturating_sub(3).max(1) as f64;
    let a_inv = a.try_inverse()?;
    Some((m, a_inv * (ss / dof)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_floor_under_clutter() {
        let mut pts: Vec<[f32; 3]> = (0..4000)
            .map(|k| {
                let (x, y) = ((k % 80) as f32 * 0.01 - 0.4, (k / 80) as f32 * 0.01 - 0.25);
                [x, y, 1.2 + 0.1 * y] // floor seen by a tilted camera
            })
            .collect();
        pts.extend((0..1000).map(|k| [(k % 30) as f32 * 0.005, (k / 30) as f32 * 0.005, 0.9]));
        let fit = dominant_plane(&pts, &Point3::origin(), &PlaneParams::default()).unwrap();
        assert_eq!(fit.inlier_count, 4000);
        assert!(fit.residual_m < 1e-5);
        assert!(fit.plane.normal.z < 0.0, "normal faces the camera at the origin");
        assert!(fit.plane.signed_distance(&Point3::origin()) > 1.0);
    }
}
