//! Each pixel's ray through the lens, and a height model over it.

use super::*;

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
