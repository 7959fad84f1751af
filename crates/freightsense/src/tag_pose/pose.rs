//! The 6-DoF pose of a square planar tag from its four corners.
//!
//! IPPE (Collins & Bartoli, "Infinitesimal Plane-Based Pose Estimation",
//! IJCV 2014) gives both poses a planar square allows, in closed form, from the
//! homography of the undistorted corners; each is refined by Levenberg–Marquardt
//! on the reprojection error through the full lens model (distortion included,
//! which the reference library ignores). The one with the lower error is the
//! pose, and the ratio of the two errors says how sure that choice is.

use crate::camera::CameraModel;
use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector2, Vector3,
};

/// The tag's corners in the tag frame (`x` right, `y` down as read, `z` into
/// the tag), in the reference library's order `[BL, BR, TR, TL]`.
pub fn tag_corners_m(size_m: f64) -> [Point3<f64>; 4] {
    let h = size_m / 2.0;
    [Point3::new(-h, h, 0.0), Point3::new(h, h, 0.0), Point3::new(h, -h, 0.0), Point3::new(-h, -h, 0.0)]
}

/// A tag's pose in the camera frame and how well it is determined.
#[derive(Debug, Clone, PartialEq)]
pub struct TagPose {
    /// Tag frame → camera frame.
    pub tag_to_camera: Isometry3<f64>,
    /// RMS distance between the measured corners and the pose's projection, pixels.
    pub reprojection_error_px: f64,
    /// The same for the other planar solution, pixels.
    pub alternative_error_px: f64,
    /// `reprojection_error_px / alternative_error_px`: near 0 the choice is
    /// clear, near 1 the two mirror poses explain the corners equally well.
    pub ambiguity_ratio: f64,
    /// The other planar solution (tag frame → camera frame).
    pub alternative: Isometry3<f64>,
}

/// The homography taking model points `(x, y)` to image points, by the
/// direct linear transform on exactly four correspondences (`h33 = 1`).
pub fn homography4(model: &[Vector2<f64>; 4], image: &[Vector2<f64>; 4]) -> Option<Matrix3<f64>> {
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for i in 0..4 {
        let (x, y) = (model[i].x, model[i].y);
        let (u, v) = (image[i].x, image[i].y);
        a.fixed_view_mut::<1, 8>(2 * i, 0).copy_from_slice(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y]);
        a.fixed_view_mut::<1, 8>(2 * i + 1, 0).copy_from_slice(&[0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y]);
        b[2 * i] = u;
        b[2 * i + 1] = v;
    }
    let h = a.lu().solve(&b)?;
    Some(Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0))
}

/// IPPE's two rotations from the homography of a model centred on its origin
/// (model plane → normalised image), as in the paper's Algorithm 1.
fn ippe_rotations(h: &Matrix3<f64>) -> Option<[Rotation3<f64>; 2]> {
    let h = h / h[(2, 2)];
    // The Jacobian of the homography at the model origin, and the image of it.
    let j = nalgebra::Matrix2::new(
        h[(0, 0)] - h[(2, 0)] * h[(0, 2)],
        h[(0, 1)] - h[(2, 1)] * h[(0, 2)],
        h[(1, 0)] - h[(2, 0)] * h[(1, 2)],
        h[(1, 1)] - h[(2, 1)] * h[(1, 2)],
    );
    let (p, q) = (h[(0, 2)], h[(1, 2)]);
    // Rv turns the optical axis onto the ray through the origin's image.
    let ray = Vector3::new(p, q, 1.0).normalize();
    let rv = Rotation3::rotation_between(&Vector3::z(), &ray).unwrap_or_else(Rotation3::identity);
    let rvm = rv.matrix();
    let b = nalgebra::Matrix2::new(
        rvm[(0, 0)] - p * rvm[(2, 0)],
        rvm[(0, 1)] - p * rvm[(2, 1)],
        rvm[(1, 0)] - q * rvm[(2, 0)],
        rvm[(1, 1)] - q * rvm[(2, 1)],
    );
    let a = b.try_inverse()? * j;
    // The largest singular value of A scales it to the top-left 2×2 of a rotation.
    let gamma = a.svd(false, false).singular_values[0];
    if gamma.is_nan() || gamma <= 1e-12 {
        return None;
    }
    let r = a / gamma;
    let b0 = (1.0 - r[(0, 0)].powi(2) - r[(1, 0)].powi(2)).max(0.0).sqrt();
    let mut b1 = (1.0 - r[(0, 1)].powi(2) - r[(1, 1)].powi(2)).max(0.0).sqrt();
    if -(r[(0, 0)] * r[(0, 1)] + r[(1, 0)] * r[(1, 1)]) < 0.0 {
        b1 = -b1;
    }
    let build = |s: f64| {
        let c1 = Vector3::new(r[(0, 0)], r[(1, 0)], s * b0);
        let c2 = Vector3::new(r[(0, 1)], r[(1, 1)], s * b1);
        let m = Matrix3::from_columns(&[c1, c2, c1.cross(&c2)]);
        rv * nearest_rotation(&m)
    };
    Some([build(1.0), build(-1.0)])
}

/// The rotation nearest a matrix (Frobenius), never a reflection.
fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.expect("requested"), svd.v_t.expect("requested"));
    let d = (u * vt).determinant().signum();
    let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    Rotation3::from_matrix_unchecked(u * fix * vt)
}

/// The translation that best explains normalised image points for a given
/// rotation (linear least squares on the projection equations).
fn translation_for(r: &Rotation3<f64>, model: &[Point3<f64>; 4], norm: &[Vector2<f64>; 4]) -> Option<Vector3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (p, m) in model.iter().zip(norm) {
        let q = r * p.coords;
        // x·(qz + tz) = qx + tx  and  y·(qz + tz) = qy + ty.
        let rows = [(Vector3::new(1.0, 0.0, -m.x), m.x * q.z - q.x), (Vector3::new(0.0, 1.0, -m.y), m.y * q.z - q.y)];
        for (a, b) in rows {
            ata += a * a.transpose();
            atb += a * b;
        }
    }
    ata.try_inverse().map(|inv| inv * atb)
}

/// RMS reprojection error of a pose, pixels (infinite if a corner is behind).
pub fn reprojection_rms(
    camera: &CameraModel,
    pose: &Isometry3<f64>,
    model: &[Point3<f64>; 4],
    px: &[Point2<f64>; 4],
) -> f64 {
    let mut sum = 0.0;
    for (p, m) in model.iter().zip(px) {
        match camera.project(&(pose * p)) {
            Some(q) => sum += (q - m).norm_squared(),
            None => return f64::INFINITY,
        }
    }
    (sum / 4.0).sqrt()
}

/// Levenberg–Marquardt on the eight corner residuals, the rotation updated on
/// the left by an axis-angle step and the translation additively.
fn refine(
    camera: &CameraModel,
    start: Isometry3<f64>,
    model: &[Point3<f64>; 4],
    px: &[Point2<f64>; 4],
) -> Isometry3<f64> {
    let residuals = |pose: &Isometry3<f64>| -> Option<SVector<f64, 8>> {
        let mut r = SVector::<f64, 8>::zeros();
        for (i, (p, m)) in model.iter().zip(px).enumerate() {
            let q = camera.project(&(pose * p))?;
            r[2 * i] = q.x - m.x;
            r[2 * i + 1] = q.y - m.y;
        }
        Some(r)
    };
    let step = |pose: &Isometry3<f64>, d: &SVector<f64, 6>| -> Isometry3<f64> {
        let dr = UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
        Isometry3::from_parts(
            Translation3::from(pose.translation.vector + Vector3::new(d[3], d[4], d[5])),
            dr * pose.rotation,
        )
    };
    let mut pose = start;
    let Some(mut r) = residuals(&pose) else { return start };
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let mut jac = SMatrix::<f64, 8, 6>::zeros();
        for k in 0..6 {
            let scale = if k < 3 { 1e-6 } else { 1e-6 * pose.translation.vector.norm().max(1e-3) };
            let mut d = SVector::<f64, 6>::zeros();
            d[k] = scale;
            let (Some(rp), Some(rm)) = (residuals(&step(&pose, &d)), residuals(&step(&pose, &(-d)))) else {
                return pose;
            };
            jac.set_column(k, &((rp - rm) / (2.0 * scale)));
        }
        let jtj = jac.transpose() * jac;
        let g = jac.transpose() * r;
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for k in 0..6 {
                a[(k, k)] *= 1.0 + lambda;
                a[(k, k)] += 1e-12;
            }
            let Some(d) = a.cholesky().map(|c| c.solve(&(-g))) else {
                lambda *= 10.0;
                continue;
            };
            let cand = step(&pose, &d);
            if let Some(rc) = residuals(&cand) {
                let c = rc.norm_squared();
                if c < cost {
                    let gain = cost - c;
                    pose = cand;
                    r = rc;
                    cost = c;
                    lambda = (lambda / 10.0).max(1e-9);
                    improved = gain > 1e-14 * cost.max(1e-12) && d.norm() > 1e-12;
                    break;
                }
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    pose
}

/// Whether four points in order form a convex quadrilateral with some area
/// (the image of a square seen from its front can be nothing else), pixels:
/// each turn must bend by more than a thousandth of the diagonals' product.
fn is_convex_quad(p: &[Vector2<f64>; 4]) -> bool {
    let cross = |i: usize| {
        let (a, b, c) = (p[i], p[(i + 1) % 4], p[(i + 2) % 4]);
        (b - a).perp(&(c - b))
    };
    let c: Vec<f64> = (0..4).map(cross).collect();
    let scale = (p[2] - p[0]).norm() * (p[3] - p[1]).norm();
    c.iter().all(|&v| v > 1e-3 * scale) || c.iter().all(|&v| v < -1e-3 * scale)
}

/// Both planar poses of a square tag of side `size_m` from its corners
/// (pixels, reference order), the better one first, or `None` when the
/// corners are degenerate (collinear, behind the camera).
pub fn estimate_tag_pose(camera: &CameraModel, corners_px: &[Point2<f64>; 4], size_m: f64) -> Option<TagPose> {
    if !is_convex_quad(&corners_px.map(|c| c.coords)) {
        return None;
    }
    let model = tag_corners_m(size_m);
    let norm: [Vector2<f64>; 4] = corners_px.map(|c| {
        let (x, y) = camera.pixel_to_normalized(c.x, c.y);
        Vector2::new(x, y)
    });
    if norm.iter().any(|n| !n.iter().all(|v| v.is_finite())) {
        return None;
    }
    let model2 = model.map(|p| Vector2::new(p.x, p.y));
    let h = homography4(&model2, &norm)?;
    let rotations = ippe_rotations(&h)?;
    let mut candidates: Vec<(Isometry3<f64>, f64, f64)> = Vec::with_capacity(2);
    for rot in rotations {
        let t = translation_for(&rot, &model, &norm)?;
        if t.z <= 0.0 {
            continue;
        }
        // The printed face must look at the camera: a solution seen from
        // behind is no pose at all.
        if (rot * Vector3::z()).dot(&t) <= 0.0 {
            continue;
        }
        let start = Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&rot));
        let start_err = reprojection_rms(camera, &start, &model, corners_px);
        let refined = refine(camera, start, &model, corners_px);
        let mut err = reprojection_rms(camera, &refined, &model, corners_px);
        if (refined.rotation * Vector3::z()).dot(&refined.translation.vector) <= 0.0 {
            err = f64::INFINITY;
        }
        let (pose, err) = if err <= start_err { (refined, err) } else { (start, start_err) };
        candidates.push((pose, err, start_err));
    }
    candidates.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (best, best_err, _) = *candidates.first()?;
    let (alternative, alt_err) = match candidates.get(1) {
        // The second solution may refine onto the first: then there is no
        // second minimum near, and its unrefined error bounds the ambiguity.
        Some((pose, err, start_err)) => {
            if pose.rotation.angle_to(&best.rotation) < 1e-3 {
                (*pose, start_err.max(*err))
            } else {
                (*pose, *err)
            }
        }
        None => (best, f64::INFINITY),
    };
    let ambiguity_ratio = if alt_err > 0.0 && alt_err.is_finite() { (best_err / alt_err).min(1.0) } else { 0.0 };
    Some(TagPose {
        tag_to_camera: best,
        reprojection_error_px: best_err,
        alternative_error_px: alt_err,
        ambiguity_ratio,
        alternative,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;

    fn d455_colour() -> CameraModel {
        CameraModel {
            distortion: Distortion::BrownConrady { coeffs: [-0.055, 0.066, 0.0004, 0.0006, -0.021] },
            ..CameraModel::pinhole(1280, 720, 640.0, 640.0, 639.5, 359.5)
        }
    }

    fn project(cam: &CameraModel, pose: &Isometry3<f64>, size: f64) -> [Point2<f64>; 4] {
        tag_corners_m(size).map(|p| cam.project(&(pose * p)).unwrap())
    }

    fn pose(t: [f64; 3], rpy_deg: [f64; 3]) -> Isometry3<f64> {
        let [r, p, y] = rpy_deg.map(f64::to_radians);
        Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_euler_angles(r, p, y))
    }

    #[test]
    fn exact_corners_give_the_exact_pose_through_distortion() {
        let cam = d455_colour();
        for (t, rpy) in [
            ([0.0, 0.0, 0.8], [0.0, 0.0, 0.0]),
            ([0.3, -0.2, 1.2], [25.0, -10.0, 70.0]),
            ([-0.5, 0.25, 1.0], [-40.0, 30.0, -120.0]),
            ([0.6, 0.3, 0.7], [60.0, 5.0, 10.0]),
        ] {
            let truth = pose(t, rpy);
            let est = estimate_tag_pose(&cam, &project(&cam, &truth, 0.1), 0.1).unwrap();
            let dt = (est.tag_to_camera.translation.vector - truth.translation.vector).norm();
            let dr = est.tag_to_camera.rotation.angle_to(&truth.rotation).to_degrees();
            assert!(dt < 1e-6 && dr < 1e-4, "{t:?} {rpy:?}: {dt} m {dr}°");
            assert!(est.reprojection_error_px < 1e-6);
            assert!(est.tag_to_camera.rotation.to_rotation_matrix().matrix().determinant() > 0.0);
        }
    }

    #[test]
    fn the_mirror_pose_is_reported_with_its_error_ratio() {
        // A small, far, nearly frontal tag: the two planar solutions explain
        // noisy corners almost equally, and the ratio must say so.
        let cam = d455_colour();
        let truth = pose([0.1, 0.0, 3.0], [8.0, 0.0, 0.0]);
        let mut px = project(&cam, &truth, 0.064);
        px[0].x += 0.3;
        px[2].y -= 0.3;
        let est = estimate_tag_pose(&cam, &px, 0.064).unwrap();
        assert!(est.ambiguity_ratio > 0.3, "{}", est.ambiguity_ratio);
        // A large, near, strongly tilted tag is unambiguous.
        let truth = pose([0.0, 0.0, 0.6], [45.0, 0.0, 0.0]);
        let est = estimate_tag_pose(&cam, &project(&cam, &truth, 0.2), 0.2).unwrap();
        assert!(est.ambiguity_ratio < 0.01, "{}", est.ambiguity_ratio);
        assert!(est.alternative.rotation.angle_to(&truth.rotation).to_degrees() > 10.0);
    }

    #[test]
    fn degenerate_corners_give_no_pose() {
        let cam = d455_colour();
        let line = [Point2::new(10.0, 10.0), Point2::new(20.0, 20.0), Point2::new(30.0, 30.0), Point2::new(40.0, 40.0)];
        assert!(estimate_tag_pose(&cam, &line, 0.1).is_none());
    }
}
