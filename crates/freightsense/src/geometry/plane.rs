//! Planes in 3D: least-squares fits and the frame a plane defines.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

/// A plane `n · p = d` with unit normal `n`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Unit<Vector3<f64>>,
    /// Offset along the normal, metres.
    pub d: f64,
}

impl Plane {
    /// The plane through three points, `None` when they are (nearly) collinear.
    pub fn through(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> Option<Plane> {
        let n = (b - a).cross(&(c - a));
        let len = n.norm();
        if len < 1e-12 {
            return None;
        }
        let normal = Unit::new_unchecked(n / len);
        Some(Plane { normal, d: normal.dot(&a.coords) })
    }

    /// Signed distance of `p` from the plane, metres (positive on the normal's side).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.d
    }

    /// The plane with its normal flipped so that `p` lies on the positive side.
    pub fn facing(self, p: &Point3<f64>) -> Plane {
        if self.signed_distance(p) < 0.0 { Plane { normal: -self.normal, d: -self.d } } else { self }
    }

    /// The total-least-squares plane of `points` (normal = smallest principal
    /// axis), `None` for fewer than three points or a degenerate set.
    pub fn fit<'a>(points: impl Iterator<Item = &'a Point3<f64>> + Clone) -> Option<Plane> {
        let (mean, cov, n) = mean_and_covariance(points);
        if n < 3 {
            return None;
        }
        let eig = cov.symmetric_eigen();
        let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
        let normal = Unit::try_new(eig.eigenvectors.column(imin).into_owned(), 1e-12)?;
        Some(Plane { normal, d: normal.dot(&mean.coords) })
    }

    /// The plane that best explains points measured along rays from the
    /// origin by a stereo depth camera, `None` when they do not fix one.
    ///
    /// A stereo camera's depth error grows with the square of the depth, so
    /// its inverse depth has a constant error; and the rays are exact. With
    /// the plane written `m · p = 1`, a point `z · r` on it has `1/z = m · r`:
    /// linear least squares on inverse depth is then the maximum-likelihood
    /// plane. A total-least-squares fit instead treats the error as isotropic
    /// and is pulled a degree or more off by the noise along the rays of a
    /// platform seen at a grazing angle.
    pub fn fit_inverse_depth<'a>(points: impl Iterator<Item = &'a Point3<f64>>) -> Option<Plane> {
        let mut a = Matrix3::zeros();
        let mut b = Vector3::zeros();
        let mut n = 0usize;
        for p in points {
            if p.z <= 0.0 {
                continue;
            }
            let r = p.coords / p.z;
            a += r * r.transpose();
            b += r / p.z;
            n += 1;
        }
        if n < 3 {
            return None;
        }
        let m = a.cholesky()?.solve(&b);
        let len = m.norm();
        if !len.is_finite() || len < 1e-12 {
            return None;
        }
        Some(Plane { normal: Unit::new_unchecked(m / len), d: 1.0 / len })
    }

    /// Where the ray `origin + t · dir` meets the plane (t > 0), if it does.
    pub fn intersect_ray(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Point3<f64>> {
        let denom = self.normal.dot(dir);
        if denom.abs() < 1e-12 {
            return None;
        }
        let t = (self.d - self.normal.dot(&origin.coords)) / denom;
        (t > 0.0).then(|| origin + dir * t)
    }

    /// The rigid transform from the frame these points are in to a frame whose
    /// `z` is this plane's normal and whose origin lies on the plane below
    /// `viewer` (the foot of the perpendicular). `x` is `x_hint` projected on
    /// the plane (or any in-plane axis when the hint is along the normal).
    pub fn frame_transform(&self, viewer: &Point3<f64>, x_hint: &Vector3<f64>) -> Isometry3<f64> {
        let z = self.normal.into_inner();
        let mut x = x_hint - z * z.dot(x_hint);
        if x.norm() < 1e-9 {
            x = z.cross(&Vector3::x());
            if x.norm() < 1e-9 {
                x = z.cross(&Vector3::y());
            }
        }
        let x = x.normalize();
        let y = z.cross(&x);
        // Rows of R are the new axes expressed in the old frame.
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let origin = viewer - z * self.signed_distance(viewer);
        let t = -(rot * origin.coords);
        Isometry3::from_parts(Translation3::from(t), rot)
    }
}

/// Mean, covariance (divided by n) and count of a point set.
pub fn mean_and_covariance<'a>(
    points: impl Iterator<Item = &'a Point3<f64>> + Clone,
) -> (Point3<f64>, Matrix3<f64>, usize) {
    let mut n = 0usize;
    let mut sum = Vector3::zeros();
    for p in points.clone() {
        sum += p.coords;
        n += 1;
    }
    if n == 0 {
        return (Point3::origin(), Matrix3::zeros(), 0);
    }
    let mean = sum / n as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    (Point3::from(mean), cov / n as f64, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_tilted_plane() {
        let pts: Vec<Point3<f64>> = (0..100)
            .map(|i| {
                let (x, y) = ((i % 10) as f64 * 0.1, (i / 10) as f64 * 0.1);
                Point3::new(x, y, 0.5 + 0.2 * x - 0.1 * y)
            })
            .collect();
        let p = Plane::fit(pts.iter()).unwrap().facing(&Point3::new(0.0, 0.0, 10.0));
        let want = Vector3::new(-0.2, 0.1, 1.0).normalize();
        assert!((p.normal.into_inner() - want).norm() < 1e-9);
        assert!(pts.iter().all(|q| p.signed_distance(q).abs() < 1e-9));
    }

    #[test]
    fn frame_transform_puts_the_plane_at_z_zero_under_the_viewer() {
        let plane = Plane { normal: Unit::new_normalize(Vector3::new(0.0, -0.3, -1.0)), d: -1.0 };
        let viewer = Point3::origin();
        let plane = plane.facing(&viewer);
        let t = plane.frame_transform(&viewer, &Vector3::x());
        let v = t * viewer;
        assert!(v.x.abs() < 1e-12 && v.y.abs() < 1e-12 && v.z > 0.0);
        let on = Point3::new(0.3, 0.0, 0.0) + plane.normal.into_inner() * (plane.d - plane.normal.x * 0.3);
        assert!((t * on).z.abs() < 1e-9);
        assert!((t.rotation * Vector3::x()).y.abs() < 1e-12, "x hint stays in the xz plane");
    }
}
