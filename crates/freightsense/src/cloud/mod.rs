//! Point clouds, shared by every subcommand that reads one: the cloud type,
//! its frame, and the dominant plane by RANSAC ([`plane`]).

pub mod conveying;
pub mod plane;

use nalgebra::Point3;

/// The frame a cloud's coordinates are given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudFrame {
    /// The camera's optical frame (x right, y down, z forward).
    Camera,
    /// The platform frame (z up from the conveying surface).
    Platform,
}

/// A point cloud in metres, with optional per-point colour.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud {
    /// The frame of `points`.
    pub frame: CloudFrame,
    /// Coordinates in metres.
    pub points: Vec<[f32; 3]>,
    /// RGB per point, when the source had it.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl PointCloud {
    /// A cloud without colour.
    pub fn new(frame: CloudFrame, points: Vec<[f32; 3]>) -> Self {
        PointCloud { frame, points, colors: None }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud holds no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Drops points with a NaN or infinite coordinate and returns how many went.
    pub fn retain_finite(&mut self) -> usize {
        let before = self.points.len();
        if self.points.iter().all(|p| p.iter().all(|c| c.is_finite())) {
            return 0;
        }
        let keep: Vec<bool> = self.points.iter().map(|p| p.iter().all(|c| c.is_finite())).collect();
        self.retain_mask(&keep);
        before - self.points.len()
    }

    /// Keeps the points whose `keep` entry is true (colours follow); a point
    /// (or colour) past the end of `keep` is dropped.
    pub fn retain_mask(&mut self, keep: &[bool]) {
        let mut i = 0;
        self.points.retain(|_| {
            i += 1;
            keep.get(i - 1).copied().unwrap_or(false)
        });
        if let Some(colors) = &mut self.colors {
            let mut i = 0;
            colors.retain(|_| {
                i += 1;
                keep.get(i - 1).copied().unwrap_or(false)
            });
        }
    }
}

/// A point as nalgebra's `f64` point, for fitting code.
pub fn p64(p: &[f32; 3]) -> Point3<f64> {
    Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}
