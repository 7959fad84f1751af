//! A detector's boxes as `height-layers` reads them, in pixels.

use super::*;

/// One detector output: class, confidence and box in pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Class name (`basket`, `fullbasket`, `orange`, …).
    pub class: String,
    /// Confidence in [0, 1], when the detector gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
    /// `[x1, y1, x2, y2]`: left, top, right, bottom edges in pixels.
    pub bbox_px: [f64; 4],
}

/// A detection box clipped to the image: pixel columns `u0..u1`, rows `v0..v1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelBox {
    /// First column.
    pub u0: u32,
    /// First row.
    pub v0: u32,
    /// One past the last column.
    pub u1: u32,
    /// One past the last row.
    pub v1: u32,
}

impl PixelBox {
    /// The pixels whose centres lie inside `bbox_px` and inside a `width × height`
    /// image, and whether clipping removed any; `None` when nothing is left.
    pub fn clip(bbox_px: &[f64; 4], width: u32, height: u32) -> (Option<PixelBox>, bool) {
        let [x1, y1, x2, y2] = *bbox_px;
        // Pixel k covers [k - 0.5, k + 0.5): its centre is inside when k ≥ x1 - 0.5.
        let lo = |a: f64| (a - 0.5).ceil().max(0.0);
        let (u0, v0) = (lo(x1), lo(y1));
        let (u1, v1) = ((x2 - 0.5).ceil().min(width as f64), (y2 - 0.5).ceil().min(height as f64));
        let clipped = x1 < -0.5 || y1 < -0.5 || x2 > width as f64 + 0.5 || y2 > height as f64 + 0.5;
        if !(u1 > u0 && v1 > v0) {
            return (None, true);
        }
        (Some(PixelBox { u0: u0 as u32, v0: v0 as u32, u1: u1 as u32, v1: v1 as u32 }), clipped)
    }

    /// Number of pixels.
    pub fn area(&self) -> usize {
        (self.u1 - self.u0) as usize * (self.v1 - self.v0) as usize
    }

    /// The middle 60 % of the columns and the top 35 % of the rows: where a
    /// downward-looking camera sees the far edge of an object's top (a
    /// basket's far rim, an orange's cap), and where neither a neighbour
    /// taken in at the box's sides nor a taller object in front, hiding the
    /// lower part, can be (that would hide the top, and there would be no
    /// detection).
    pub fn upper_middle(&self) -> PixelBox {
        let (w, h) = (self.u1 - self.u0, self.v1 - self.v0);
        let du = (w as f64 * 0.2).round() as u32;
        let keep_u = (w - 2 * du).max(1);
        let keep_v = ((h as f64 * 0.35).round() as u32).clamp(1, h);
        PixelBox { u0: self.u0 + du, v0: self.v0, u1: self.u0 + du + keep_u, v1: self.v0 + keep_v }
    }

    /// The middle half of the columns and of the rows: where a tight box
    /// around a compact object (a loose orange) holds the object and not
    /// what is beside it.
    pub fn centre(&self) -> PixelBox {
        let (w, h) = (self.u1 - self.u0, self.v1 - self.v0);
        let (du, dv) = (w / 4, h / 4);
        PixelBox {
            u0: self.u0 + du,
            v0: self.v0 + dv,
            u1: (self.u1 - du).max(self.u0 + du + 1),
            v1: (self.v1 - dv).max(self.v0 + dv + 1),
        }
    }

    /// True when pixel `(u, v)` is inside.
    pub fn contains(&self, u: u32, v: u32) -> bool {
        u >= self.u0 && u < self.u1 && v >= self.v0 && v < self.v1
    }
}
