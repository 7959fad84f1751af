//! Geometry shared by the algorithms: angle conventions, planes, 2D lines,
//! rectangles and circles.

pub mod circle;
pub mod plane;
pub mod rect;

pub use circle::Circle2;
pub use plane::Plane;
pub use rect::{Line2, P2, Rect2};

/// Wraps an angle in degrees into `[lo, lo + period)`.
pub fn wrap_deg(a: f64, lo: f64, period: f64) -> f64 {
    let mut x = (a - lo) % period;
    if x < 0.0 {
        x += period;
    }
    // `%` can return `period` itself for tiny negative inputs after the add.
    if x >= period {
        x -= period;
    }
    x + lo
}

/// The contract's box yaw range `[-90, 90)` (a box's long edge is undirected).
pub fn wrap_yaw_deg(a: f64) -> f64 {
    wrap_deg(a, -90.0, 180.0)
}

/// A heading's range `[-180, 180)`: a robot's yaw is directed, unlike a box's.
pub fn wrap_heading_deg(a: f64) -> f64 {
    wrap_deg(a, -180.0, 360.0)
}

/// The yaw range of a square box, `[-45, 45)` (four-fold symmetric).
pub fn wrap_square_yaw_deg(a: f64) -> f64 {
    wrap_deg(a, -45.0, 90.0)
}

/// The smallest difference between two angles of period `period` degrees.
pub fn angle_diff_deg(a: f64, b: f64, period: f64) -> f64 {
    wrap_deg(a - b, -period / 2.0, period).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_wrapping_follows_the_contract() {
        assert_eq!(wrap_yaw_deg(90.0), -90.0);
        assert_eq!(wrap_yaw_deg(-90.0), -90.0);
        assert_eq!(wrap_yaw_deg(135.0), -45.0);
        assert_eq!(wrap_yaw_deg(-100.0), 80.0);
        assert_eq!(wrap_square_yaw_deg(50.0), -40.0);
        assert_eq!(wrap_square_yaw_deg(45.0), -45.0);
        assert!((angle_diff_deg(89.9, -89.9, 180.0) - 0.2).abs() < 1e-9);
        assert!((angle_diff_deg(44.0, -44.0, 90.0) - 2.0).abs() < 1e-9);
    }
}
