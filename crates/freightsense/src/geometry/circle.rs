//! Circles in the plane: the algebraic (Kåsa) fit refined geometrically, for
//! a standing cylinder's top rim and a lying one's cross-section.

use super::rect::P2;
use nalgebra::{Matrix3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A circle: centre and radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle2 {
    /// Centre.
    pub center: P2,
    /// Radius.
    pub radius: f64,
}

impl Circle2 {
    /// Signed distance of `p` from the rim (positive outside).
    pub fn residual(&self, p: &P2) -> f64 {
        (p - self.center).norm() - self.radius
    }

    /// Root-mean-square distance of `points` from the rim.
    pub fn rms(&self, points: &[P2]) -> f64 {
        if points.is_empty() {
            return f64::INFINITY;
        }
        (points.iter().map(|p| self.residual(p).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
    }

    /// The least-squares circle through `points`: the algebraic fit
    /// (x² + y² + Dx + Ey + F = 0, linear, biased towards small circles on
    /// an arc) as the start of a Gauss–Newton fit of the geometric distances,
    /// which is unbiased. `None` for fewer than three points or collinear ones.
    pub fn fit(points: &[P2]) -> Option<Circle2> {
        if points.len() < 3 {
            return None;
        }
        // Centred for conditioning: metres-sized coordinates squared.
        let m = points.iter().sum::<P2>() / points.len() as f64;
        let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
        for p in points {
            let q = p - m;
            let row = Vector3::new(q.x, q.y, 1.0);
            a += row * row.transpose();
            b -= row * q.norm_squared();
        }
        let s = a.lu().solve(&b)?;
        let center = P2::new(-s.x / 2.0, -s.y / 2.0);
        let r2 = center.norm_squared() - s.z;
        if !(r2.is_finite() && r2 > 0.0) {
            return None;
        }
        let mut c = Circle2 { center: center + m, radius: r2.sqrt() };
        for _ in 0..20 {
            // Residual r_i = |p_i − c| − R; Jacobian rows (−u_i, −1) with u_i the unit direction.
            let (mut jtj, mut jtr) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
            for p in points {
                let d = p - c.center;
                let n = d.norm();
                if n < 1e-12 {
                    continue;
                }
                let j = Vector3::new(-d.x / n, -d.y / n, -1.0);
                jtj += j * j.transpose();
                jtr += j * (n - c.radius);
            }
            let step = jtj.lu().solve(&(-jtr))?;
            c = Circle2 { center: c.center + P2::new(step.x, step.y), radius: c.radius + step.z };
            if step.norm() < 1e-10 {
                break;
            }
        }
        (c.radius.is_finite() && c.radius > 0.0).then_some(c)
    }

    /// The circle through three points; `None` when they are collinear.
    pub fn through(a: &P2, b: &P2, c: &P2) -> Option<Circle2> {
        let (ab, ac) = (b - a, c - a);
        let d = 2.0 * ab.perp(&ac);
        if d.abs() < 1e-15 {
            return None;
        }
        let center = a + P2::new(
            (ac.y * ab.norm_squared() - ab.y * ac.norm_squared()) / d,
            (ab.x * ac.norm_squared() - ac.x * ab.norm_squared()) / d,
        );
        Some(Circle2 { center, radius: (center - a).norm() })
    }

    /// RANSAC for one circle: `iterations` random triples, inlier band
    /// `threshold`, deterministic from `seed`; the best model refitted by
    /// [`Circle2::fit`] to its inliers twice. Stray samples (a flying pixel,
    /// a neighbour's edge) do not pull it, as they pull a least-squares fit.
    pub fn fit_ransac(points: &[P2], threshold: f64, iterations: usize, seed: u64) -> Option<Circle2> {
        if points.len() < 3 {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let count = |c: &Circle2| points.iter().filter(|p| c.residual(p).abs() < threshold).count();
        let mut best: Option<(usize, Circle2)> = None;
        for _ in 0..iterations {
            let [i, j, k] = [0; 3].map(|_| rng.random_range(0..points.len()));
            let Some(c) = Circle2::through(&points[i], &points[j], &points[k]) else { continue };
            let n = count(&c);
            if best.as_ref().is_none_or(|(b, _)| n > *b) {
                best = Some((n, c));
            }
        }
        let (_, mut c) = best?;
        for _ in 0..2 {
            let inliers: Vec<P2> = points.iter().copied().filter(|p| c.residual(p).abs() < threshold).collect();
            c = Circle2::fit(&inliers).unwrap_or(c);
        }
        Some(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_arc_with_noise_gives_its_circle() {
        // A third of a circle: the algebraic fit alone is biased on an arc.
        let pts: Vec<P2> = (0..60)
            .map(|k| {
                let a = k as f64 / 60.0 * 2.0;
                let r = 0.05 + if k % 2 == 0 { 0.0005 } else { -0.0005 };
                P2::new(0.3 + r * a.cos(), -0.1 + r * a.sin())
            })
            .collect();
        let c = Circle2::fit(&pts).unwrap();
        assert!((c.center - P2::new(0.3, -0.1)).norm() < 2e-4, "{c:?}");
        assert!((c.radius - 0.05).abs() < 2e-4, "{c:?}");
        assert!(Circle2::fit(&[P2::new(0.0, 0.0), P2::new(1.0, 1.0), P2::new(2.0, 2.0)]).is_none());
    }

    #[test]
    fn ransac_ignores_a_stray_point() {
        let mut pts: Vec<P2> =
            (0..40).map(|k| (k as f64 * 0.157).sin_cos()).map(|(s, c)| P2::new(0.04 * c, 0.04 * s)).collect();
        pts.push(P2::new(0.2, 0.0));
        let c = Circle2::fit_ransac(&pts, 1e-3, 100, 1).unwrap();
        assert!((c.radius - 0.04).abs() < 1e-6 && c.center.norm() < 1e-6, "{c:?}");
    }
}
