//! Rectification of the (binned) floor image onto a metric grid of the floor
//! in the robot frame: each cell's floor point goes through the mounting,
//! the lens distortion and the intrinsics to a pixel, sampled bilinearly.
//! After it, a robot motion is a rigid SE(2) motion of the grid about the
//! robot's centre, whatever the camera's offset, tilt and lens.

use super::FloatImage;
use crate::camera::CameraModel;
use crate::error::{Error, Result};
use nalgebra::{Isometry3, Point3};

/// A metric grid on the floor, robot frame: cell `(i, j)` is the floor point
/// `x = x0 + i·cell, y = y0 + j·cell`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorGrid {
    /// Cells along the robot's `x`.
    pub width: usize,
    /// Cells along the robot's `y`.
    pub height: usize,
    /// Side of a cell, metres.
    pub cell_m: f64,
    /// Robot-frame `(x, y)` of cell (0, 0), metres.
    pub origin_m: [f64; 2],
}

#[derive(Debug, Clone, Copy)]
struct Tap {
    index: u32,
    weights: [f32; 4],
}

/// The lookup table from a binned camera image to its floor grid.
#[derive(Debug, Clone)]
pub struct Rectifier {
    grid: FloorGrid,
    taps: Vec<Option<Tap>>,
    valid: Vec<bool>,
    source: (usize, usize),
}

impl Rectifier {
    /// The table for `camera` (full-resolution intrinsics) mounted at
    /// `camera_to_robot` over the floor `z = 0`, sampling an image binned
    /// `bin`×`bin`. Fails when the camera does not look down at the floor.
    pub fn new(camera: &CameraModel, camera_to_robot: &Isometry3<f64>, bin: usize) -> Result<Rectifier> {
        let c = camera_to_robot.translation.vector;
        let axis = camera_to_robot.rotation * nalgebra::Vector3::z();
        if c.z <= 0.0 || axis.z > -0.7 {
            return Err(Error::Invalid(format!(
                "camera_to_robot puts the camera {:.3} m above the floor looking {:.0}° from straight down; \
                 a downward odometry camera sits above the floor within 45° of straight down",
                c.z,
                (-axis.z).clamp(-1.0, 1.0).acos().to_degrees()
            )));
        }
        let floor_of = |u: f64, v: f64| {
            let (x, y) = camera.pixel_to_normalized(u, v);
            let d = camera_to_robot.rotation * nalgebra::Vector3::new(x, y, 1.0);
            let s = -c.z / d.z;
            [c.x + s * d.x, c.y + s * d.y]
        };
        let (w, h) = (camera.width as f64, camera.height as f64);
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let steps = 64;
        for k in 0..=steps {
            let f = k as f64 / steps as f64;
            for (u, v) in
                [(f * (w - 1.0), 0.0), (f * (w - 1.0), h - 1.0), (0.0, f * (h - 1.0)), (w - 1.0, f * (h - 1.0))]
            {
                let p = floor_of(u, v);
                for i in 0..2 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
        }
        // One cell per binned pixel at the image centre keeps the grid's
        // resolution that of the image.
        let cell_m = c.z / camera.fx.max(camera.fy) * bin as f64;
        let (sw, sh) = (camera.width as usize / bin, camera.height as usize / bin);
        let (cells_x, cells_y) = ((hi[0] - lo[0]) / cell_m, (hi[1] - lo[1]) / cell_m);
        // A corner ray at or above the horizon gives no floor extent; a grid
        // much larger than the binned image means one (wide lens, steep tilt).
        let limit = 16.0 * (sw * sh).max(1) as f64;
        if !(cells_x.is_finite() && cells_y.is_finite() && cells_x * cells_y <= limit) || sw < 2 || sh < 2 {
            return Err(Error::Invalid(format!(
                "the {}×{} camera at this mounting does not see a bounded patch of floor ({:.0}×{:.0} cells of {:.2} mm): \
                 check its intrinsics and camera_to_robot",
                camera.width,
                camera.height,
                cells_x,
                cells_y,
                cell_m * 1e3
            )));
        }
        let gw = cells_x.floor() as usize;
        let gh = cells_y.floor() as usize;
        // The dense alignment halves the grid three times and needs 2×2 cells at the top.
        let least = 2 << (crate::vo_odometry::dense::LEVELS - 1);
        if gw < least || gh < least {
            return Err(Error::Invalid(format!(
                "the camera sees {gw}×{gh} floor cells; odometry needs at least {least}×{least}"
            )));
        }
        let grid = FloorGrid { width: gw, height: gh, cell_m, origin_m: [lo[0] + cell_m / 2.0, lo[1] + cell_m / 2.0] };
        let inv = camera_to_robot.inverse();
        let b = bin as f64;
        let mut taps = Vec::with_capacity(gw * gh);
        for j in 0..gh {
            for i in 0..gw {
                let p = Point3::new(grid.origin_m[0] + i as f64 * cell_m, grid.origin_m[1] + j as f64 * cell_m, 0.0);
                let tap = camera.project(&(inv * p)).and_then(|px| {
                    // A binned pixel's centre is the mean of its pixels' centres.
                    let (bu, bv) = ((px.x - (b - 1.0) / 2.0) / b, (px.y - (b - 1.0) / 2.0) / b);
                    if bu < 0.0 || bv < 0.0 || bu >= (sw - 1) as f64 || bv >= (sh - 1) as f64 {
                        return None;
                    }
                    let (u0, v0) = (bu.floor(), bv.floor());
                    let (fu, fv) = ((bu - u0) as f32, (bv - v0) as f32);
                    Some(Tap {
                        index: (v0 as usize * sw + u0 as usize) as u32,
                        weights: [(1.0 - fu) * (1.0 - fv), fu * (1.0 - fv), (1.0 - fu) * fv, fu * fv],
                    })
                });
                taps.push(tap);
            }
        }
        let valid = taps.iter().map(Option::is_some).collect();
        Ok(Rectifier { grid, taps, valid, source: (sw, sh) })
    }

    /// The grid it writes.
    pub fn grid(&self) -> &FloorGrid {
        &self.grid
    }

    /// Which cells see the floor through the image (row-major).
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// Resamples the binned image `src` onto the grid, into `out` (cells
    /// outside the image are 0 and marked invalid by [`Rectifier::valid`]).
    pub fn apply(&self, src: &FloatImage, out: &mut FloatImage) -> Result<()> {
        if (src.width, src.height) != self.source || src.data.len() != src.width * src.height {
            return Err(Error::Invalid(format!(
                "the binned image is {}×{}, the rectifier was made for {}×{}",
                src.width, src.height, self.source.0, self.source.1
            )));
        }
        out.resize(self.grid.width, self.grid.height);
        let (s, w) = (&src.data, src.width);
        for (o, tap) in out.data.iter_mut().zip(&self.taps) {
            *o = match tap {
                Some(t) => {
                    let i = t.index as usize;
                    t.weights[0] * s[i]
                        + t.weights[1] * s[i + 1]
                        + t.weights[2] * s[i + w]
                        + t.weights[3] * s[i + w + 1]
                }
                None => 0.0,
            };
        }
        Ok(())
    }
}
