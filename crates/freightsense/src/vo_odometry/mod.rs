//! `vo-odometry`: visual odometry of an omnidirectional AGV from its
//! downward-looking floor camera (and, in [`forward`], its forward RGB-D camera): flat-field correction, rectification onto the floor in the robot
//! frame, frame-to-keyframe SE(2) motion (dense direct alignment, or tracked
//! patch matches with the paper's statistical filter or RANSAC), and the
//! trajectory with its evaluation.

pub mod dense;
pub mod downward;
pub mod flatfield;
pub mod forward;
pub mod matches;
pub mod rectify;
pub mod rgbd;
pub mod trajectory;

pub use downward::{DownwardOdometer, DownwardParams, FrameEstimate, Method, Tracking, Uncertainty};

/// A single-channel image of `f32` values (corrected grey levels), row-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FloatImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// The values, `width × height`.
    pub data: Vec<f32>,
}

impl FloatImage {
    /// Sets the size, reusing the buffer.
    pub fn resize(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, 0.0);
    }
}

/// Zero-mean normalised cross-correlation of value pairs (0 when either side is flat).
pub fn zncc(pairs: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    let (mut n, mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (a, b) in pairs {
        n += 1.0;
        sa += a;
        sb += b;
        saa += a * a;
        sbb += b * b;
        sab += a * b;
    }
    if n < 2.0 {
        return 0.0;
    }
    let cov = sab - sa * sb / n;
    let (va, vb) = (saa - sa * sa / n, sbb - sb * sb / n);
    if va <= 0.0 || vb <= 0.0 { 0.0 } else { cov / (va * vb).sqrt() }
}
