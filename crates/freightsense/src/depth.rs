//! Depth images: 16-bit z-depth with its scale, and their point clouds.

use crate::camera::CameraModel;
use crate::cloud::{CloudFrame, PointCloud};
use rayon::prelude::*;

/// The contract's D455 depth RMS error at 4 m, as a fraction of the distance
/// (the datasheet's bound).
pub const D455_RMS_FRACTION_AT_4M: f64 = 0.02;

/// The contract's D455 depth RMS error at z-depth `z_m`, metres: growing with
/// the square of the distance, [`D455_RMS_FRACTION_AT_4M`] of 4 m at 4 m.
pub fn d455_depth_sigma_m(z_m: f64) -> f64 {
    D455_RMS_FRACTION_AT_4M * 4.0 * (z_m / 4.0).powi(2)
}

/// A registered z-depth image: metres = value × `scale`, 0 = no measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major raw values.
    pub data: Vec<u16>,
    /// Metres per unit.
    pub scale: f64,
}

impl DepthImage {
    /// The depth in metres at `(u, v)`, `None` where there is no measurement.
    /// Outside the image is no measurement.
    pub fn metres(&self, u: u32, v: u32) -> Option<f64> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let raw = *self.data.get(v as usize * self.width as usize + u as usize)?;
        (raw != 0).then_some(raw as f64 * self.scale)
    }

    /// Fraction of pixels with a measurement.
    pub fn valid_fraction(&self) -> f64 {
        self.data.iter().filter(|&&d| d != 0).count() as f64 / self.data.len().max(1) as f64
    }

    /// The camera-frame cloud of every `stride`-th pixel with a measurement.
    ///
    /// `grid` is `camera.normalized_grid()`, passed in so that a batch of frames
    /// undistorts the pixel rays once; an image or a grid of another size than
    /// `width`×`height` is an error.
    pub fn to_cloud(&self, grid: &[[f32; 2]], stride: u32) -> crate::Result<PointCloud> {
        let w = self.width as usize;
        let n = w * self.height as usize;
        if self.data.len() != n || grid.len() != n {
            return Err(crate::Error::Invalid(format!(
                "a {}×{} depth image holds {} values and its ray grid {}, not {n}",
                self.width,
                self.height,
                self.data.len(),
                grid.len()
            )));
        }
        let stride = stride.max(1) as usize;
        let scale = self.scale as f32;
        let rows: Vec<Vec<[f32; 3]>> = (0..self.height as usize)
            .into_par_iter()
            .step_by(stride)
            .map(|v| {
                let mut out = Vec::with_capacity(w / stride);
                for u in (0..w).step_by(stride) {
                    let raw = self.data[v * w + u];
                    if raw != 0 {
                        let z = raw as f32 * scale;
                        let [x, y] = grid[v * w + u];
                        out.push([x * z, y * z, z]);
                    }
                }
                out
            })
            .collect();
        Ok(PointCloud::new(CloudFrame::Camera, rows.concat()))
    }

    /// Same as [`DepthImage::to_cloud`], computing the ray grid from `camera`.
    pub fn to_cloud_with(&self, camera: &CameraModel, stride: u32) -> crate::Result<PointCloud> {
        self.to_cloud(&camera.normalized_grid(), stride)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_is_z_along_the_axis_not_range() {
        let cam = CameraModel::pinhole(4, 2, 2.0, 2.0, 1.5, 0.5);
        let d = DepthImage { width: 4, height: 2, data: vec![1000, 0, 0, 2000, 0, 0, 0, 0], scale: 0.001 };
        let c = d.to_cloud_with(&cam, 1).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c.points[0], [-0.75, -0.25, 1.0]);
        assert_eq!(c.points[1], [1.5 * 2.0 / 2.0, -0.25 * 2.0, 2.0]);
        assert_eq!(d.valid_fraction(), 0.25);
        assert_eq!(d.metres(3, 0), Some(2.0));
        assert_eq!(d.metres(1, 0), None);
    }
}
