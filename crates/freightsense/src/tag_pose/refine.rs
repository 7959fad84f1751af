//! Sub-pixel refinement of a tag's corners from its whole edges.
//!
//! The reference library fits its quad edges in the distorted image, where a
//! lens bends straight edges, and places each edge point by a coarse gradient
//! average. Here every edge is sampled about once a pixel, each sample placed at
//! the centroid of the grey-level gradient across the edge, the samples are undistorted, a straight line is
//! fitted to them by total least squares, and adjacent lines meet at the
//! corners.

use crate::camera::CameraModel;
use image::GrayImage;
use nalgebra::{Matrix2, Point2, Point3, Vector2};

/// Grey level at a sub-pixel position (bilinear; pixel centres at integers).
pub(super) fn sample(img: &GrayImage, x: f64, y: f64) -> Option<f64> {
    let (w, h) = img.dimensions();
    if x < 0.0 || y < 0.0 || x > (w - 1) as f64 || y > (h - 1) as f64 {
        return None;
    }
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let p = |u, v| img.get_pixel(u, v).0[0] as f64;
    let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
    let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

/// A line `n · x = d` with unit normal, fitted to weighted points by total least squares.
fn fit_line(points: &[(Vector2<f64>, f64)]) -> Option<(Vector2<f64>, f64)> {
    let wsum: f64 = points.iter().map(|p| p.1).sum();
    if points.len() < 3 || wsum <= 0.0 {
        return None;
    }
    let mean = points.iter().map(|(p, w)| p * *w).sum::<Vector2<f64>>() / wsum;
    let mut cov = Matrix2::zeros();
    for (p, w) in points {
        let d = p - mean;
        cov += d * d.transpose() * *w;
    }
    let eig = cov.symmetric_eigen();
    let k = if eig.eigenvalues[0] < eig.eigenvalues[1] { 0 } else { 1 };
    let n: Vector2<f64> = eig.eigenvectors.column(k).into();
    Some((n, n.dot(&mean)))
}

/// The corners refined from the edges between them, or `None` when an edge
/// has too few clear samples (then the detector's corners stand).
///
/// `cells` is the number of cells across the detection square: the search
/// across an edge stays within 0.4 of a cell (as seen across that edge) so
/// the next cell's edge is never taken for it.
pub fn refine_corners(
    gray: &GrayImage,
    camera: &CameraModel,
    corners: &[Point2<f64>; 4],
    cells: u32,
) -> Option<[Point2<f64>; 4]> {
    let centre = corners.iter().map(|c| c.coords).sum::<Vector2<f64>>() / 4.0;
    let mut lines = Vec::with_capacity(4);
    for i in 0..4 {
        let (a, b) = (corners[i].coords, corners[(i + 1) % 4].coords);
        let along = b - a;
        let len = along.norm();
        if len < 4.0 {
            return None;
        }
        let dir = along / len;
        let mut normal = Vector2::new(-dir.y, dir.x);
        if normal.dot(&((a + b) / 2.0 - centre)) < 0.0 {
            normal = -normal;
        }
        // The cells' size across this edge: the tag's extent to the opposite
        // edge (foreshortening can make it far smaller than along the edge).
        let (c, d) = (corners[(i + 2) % 4].coords, corners[(i + 3) % 4].coords);
        let across = ((c - a).dot(&normal)).abs().min((d - a).dot(&normal).abs());
        let reach = (0.4 * across / cells.max(1) as f64).clamp(0.5, 2.5);
        let step = 0.25;
        let n_steps = (reach / step).round() as i32;
        let mut samples = Vec::new();
        let count = len.round() as usize;
        for k in 0..count {
            // Keep a cell's width away from the corners, where the other edge bends in.
            let s = (k as f64 + 0.5) / count as f64;
            let margin = 1.0 / cells.max(1) as f64;
            if s < margin || s > 1.0 - margin {
                continue;
            }
            let p = a + along * s;
            let profile: Option<Vec<f64>> = (-n_steps - 1..=n_steps + 1)
                .map(|j| {
                    let q = p + normal * (j as f64 * step);
                    sample(gray, q.x, q.y)
                })
                .collect();
            let Some(profile) = profile else { continue };
            // Central differences across the edge.
            let grad: Vec<f64> =
                (1..profile.len() - 1).map(|j| (profile[j + 1] - profile[j - 1]) / (2.0 * step)).collect();
            let gmax = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
            if gmax <= 0.0 {
                continue;
            }
            // The centroid of the gradient magnitude above half its peak: the
            // edge's centre for a symmetric blur, steadier in noise than the peak.
            let (mut sw, mut st) = (0.0, 0.0);
            for (j, g) in grad.iter().enumerate() {
                let m = g.abs() - 0.5 * gmax;
                if m > 0.0 {
                    sw += m;
                    st += m * (j as f64 - n_steps as f64) * step;
                }
            }
            let t = st / sw;
            let e = p + normal * t;
            samples.push((e, gmax));
        }
        // Samples without a clear edge (a standard family's border next to a
        // white data cell) carry no position.
        let mut mags: Vec<f64> = samples.iter().map(|s| s.1).collect();
        if mags.is_empty() {
            return None;
        }
        mags.sort_by(f64::total_cmp);
        let strong = mags[mags.len() * 3 / 4] * 0.5;
        let pts: Vec<(Vector2<f64>, f64)> = samples
            .iter()
            .filter(|s| s.1 >= strong)
            .map(|(e, g)| {
                let (x, y) = camera.pixel_to_normalized(e.x, e.y);
                (Vector2::new(x, y), *g)
            })
            .collect();
        lines.push(fit_line(&pts)?);
    }
    let mut out = [Point2::origin(); 4];
    for i in 0..4 {
        // Corner i joins the edge into it (i − 1 → i) and the edge out of it.
        let (n1, d1) = lines[(i + 3) % 4];
        let (n2, d2) = lines[i];
        let m = Matrix2::new(n1.x, n1.y, n2.x, n2.y);
        let x = m.try_inverse()? * Vector2::new(d1, d2);
        let px = camera.project(&Point3::new(x.x, x.y, 1.0))?;
        // A refinement that moves a corner by more than a pixel found another edge.
        if (px - corners[i]).norm() > 1.5 {
            return None;
        }
        out[i] = px;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_edge_without_contrast_leaves_the_corners_alone() {
        let flat = GrayImage::from_pixel(100, 100, image::Luma([128]));
        let cam = CameraModel::pinhole(100, 100, 80.0, 80.0, 49.5, 49.5);
        let c = [Point2::new(20.0, 80.0), Point2::new(80.0, 80.0), Point2::new(80.0, 20.0), Point2::new(20.0, 20.0)];
        assert!(refine_corners(&flat, &cam, &c, 8).is_none());
    }
}
