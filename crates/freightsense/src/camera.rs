//! The pinhole camera with optional Brown–Conrady distortion (OpenCV's
//! `k1 k2 p1 p2 k3` order), in the contract's pixel and optical frames.

use nalgebra::{Point2, Point3};

/// Lens distortion of a camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// An ideal pinhole.
    None,
    /// Brown–Conrady (OpenCV `plumb_bob`): radial `k1 k2 k3`, tangential `p1 p2`.
    BrownConrady {
        /// `[k1, k2, p1, p2, k3]`, OpenCV's order.
        coeffs: [f64; 5],
    },
}

/// Intrinsics of one camera stream: image size, focal lengths and principal
/// point in pixels, and distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along `u`, pixels.
    pub fx: f64,
    /// Focal length along `v`, pixels.
    pub fy: f64,
    /// Principal point `u`, pixels (pixel-centre origin).
    pub cx: f64,
    /// Principal point `v`, pixels.
    pub cy: f64,
    /// Lens distortion.
    pub distortion: Distortion,
}

impl CameraModel {
    /// A distortion-free camera.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        CameraModel { width, height, fx, fy, cx, cy, distortion: Distortion::None }
    }

    /// Applies the distortion to ideal normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match self.distortion {
            Distortion::None => (x, y),
            Distortion::BrownConrady { coeffs: [k1, k2, p1, p2, k3] } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
                (xd, yd)
            }
        }
    }

    /// The Jacobian of [`distort`](Self::distort) at `(x, y)`:
    /// `[[∂xd/∂x, ∂xd/∂y], [∂yd/∂x, ∂yd/∂y]]`, for Gauss–Newton through the lens.
    pub fn distort_jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        match self.distortion {
            Distortion::None => [[1.0, 0.0], [0.0, 1.0]],
            Distortion::BrownConrady { coeffs: [k1, k2, p1, p2, k3] } => {
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                // d(radial)/d(r²); d(r²)/dx = 2x.
                let dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
                [
                    [
                        radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x,
                        2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y,
                    ],
                    [
                        2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y,
                        radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x,
                    ],
                ]
            }
        }
    }

    /// Removes the distortion from distorted normalised coordinates.
    ///
    /// Brown–Conrady has no closed-form inverse; the fixed-point iteration
    /// OpenCV's `undistortPoints` uses converges in a few steps for the mild
    /// distortion of depth cameras, and is stopped at 1e-12 or 20 steps.
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        match self.distortion {
            Distortion::None => (xd, yd),
            Distortion::BrownConrady { coeffs: [k1, k2, p1, p2, k3] } => {
                let (mut x, mut y) = (xd, yd);
                for _ in 0..20 {
                    let r2 = x * x + y * y;
                    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                    let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
                    let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
                    let nx = (xd - dx) / radial;
                    let ny = (yd - dy) / radial;
                    let step = (nx - x).abs() + (ny - y).abs();
                    x = nx;
                    y = ny;
                    if step < 1e-12 {
                        break;
                    }
                }
                (x, y)
            }
        }
    }

    /// The ideal normalised coordinates `(x/z, y/z)` of the ray through pixel `(u, v)`.
    pub fn pixel_to_normalized(&self, u: f64, v: f64) -> (f64, f64) {
        self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }

    /// The pixel a camera-frame point projects to, or `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        if p.z <= 0.0 {
            return None;
        }
        let (xd, yd) = self.distort(p.x / p.z, p.y / p.z);
        Some(Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// The camera-frame point at z-depth `z_m` seen in pixel `(u, v)`.
    pub fn back_project(&self, u: f64, v: f64, z_m: f64) -> Point3<f64> {
        let (x, y) = self.pixel_to_normalized(u, v);
        Point3::new(x * z_m, y * z_m, z_m)
    }

    /// Normalised ray coordinates for every pixel, row-major, so that a depth
    /// image turns into points with one multiply per coordinate.
    pub fn normalized_grid(&self) -> Vec<[f32; 2]> {
        let mut grid = Vec::with_capacity(self.width as usize * self.height as usize);
        for v in 0..self.height {
            for u in 0..self.width {
                let (x, y) = self.pixel_to_normalized(u as f64, v as f64);
                grid.push([x as f32, y as f32]);
            }
        }
        grid
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distorted() -> CameraModel {
        CameraModel {
            distortion: Distortion::BrownConrady { coeffs: [-0.05, 0.02, 0.001, -0.0005, -0.003] },
            ..CameraModel::pinhole(1280, 720, 640.0, 640.0, 639.5, 359.5)
        }
    }

    #[test]
    fn undistort_inverts_distort_across_the_image() {
        let cam = distorted();
        for &(x, y) in &[(0.0, 0.0), (0.5, -0.3), (-0.9, 0.55), (0.99, 0.56)] {
            let (xd, yd) = cam.distort(x, y);
            let (xu, yu) = cam.undistort(xd, yd);
            assert!((xu - x).abs() < 1e-9 && (yu - y).abs() < 1e-9, "{x},{y} -> {xu},{yu}");
        }
    }

    #[test]
    fn the_distortion_jacobian_matches_finite_differences() {
        let cam = CameraModel {
            distortion: Distortion::BrownConrady { coeffs: [0.2624, -0.9531, -0.0054, 0.0026, 1.1633] },
            ..distorted()
        };
        let h = 1e-6;
        for &(x, y) in &[(0.0, 0.0), (0.5, -0.3), (-0.6, 0.45), (0.3, 0.2)] {
            let j = cam.distort_jacobian(x, y);
            let (xp, yp) = cam.distort(x + h, y);
            let (xm, ym) = cam.distort(x - h, y);
            let (xq, yq) = cam.distort(x, y + h);
            let (xn, yn) = cam.distort(x, y - h);
            let fd = [[(xp - xm) / (2.0 * h), (xq - xn) / (2.0 * h)], [(yp - ym) / (2.0 * h), (yq - yn) / (2.0 * h)]];
            for r in 0..2 {
                for c in 0..2 {
                    assert!((j[r][c] - fd[r][c]).abs() < 1e-6, "({x}, {y}) [{r}][{c}]: {} vs {}", j[r][c], fd[r][c]);
                }
            }
        }
    }

    #[test]
    fn back_projection_and_projection_round_trip() {
        let cam = distorted();
        let p = cam.back_project(100.25, 650.5, 1.3);
        assert!((p.z - 1.3).abs() < 1e-12, "depth is z-depth, not range");
        let px = cam.project(&p).unwrap();
        assert!((px.x - 100.25).abs() < 1e-6 && (px.y - 650.5).abs() < 1e-6);
        assert!(cam.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn principal_point_maps_to_the_optical_axis() {
        let cam = CameraModel::pinhole(640, 480, 525.0, 525.0, 320.0, 240.0);
        let p = cam.back_project(320.0, 240.0, 2.0);
        assert_eq!((p.x, p.y, p.z), (0.0, 0.0, 2.0));
    }
}
