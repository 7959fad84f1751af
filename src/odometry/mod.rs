//! Visual odometry of an omnidirectional AGV from its downward-looking floor
//! camera: flat-field correction, rectification onto the floor in the robot
//! frame, frame-to-keyframe SE(2) motion (dense direct alignment, or tracked
//! patch matches with the paper's statistical filter or RANSAC), and the
//! trajectory with its evaluation.

pub mod dense;
pub mod downward;
pub mod flatfield;
pub mod forward;
pub mod matches;
pub mod rectify;
pub mod trajectory;

pub use downward::{DownwardOdometer, DownwardParams, FrameEstimate, Method, Tracking};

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
