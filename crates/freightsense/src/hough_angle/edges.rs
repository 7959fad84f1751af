//! Edges of a colour image region: Canny on the colour gradient, with a
//! sub-pixel position for every edge pixel.
//!
//! Not imageproc's `canny`: that takes a grey image, and grey levels lose
//! kraft cardboard against aluminium (close in luminance, far apart in hue).
//! Here the gradient of a pixel is the strongest of its three channels'
//! gradients (colour Canny), and each edge pixel is moved along its gradient
//! to the peak of the magnitude (a parabola through three samples), which the
//! line fits downstream need for angles finer than a tenth of a degree.

use image::RgbImage;
use serde::Serialize;

/// A pixel rectangle: left column, top row, width, height.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Roi {
    /// Left column.
    pub u: u32,
    /// Top row.
    pub v: u32,
    /// Width, pixels.
    pub w: u32,
    /// Height, pixels.
    pub h: u32,
}

impl Roi {
    /// The whole image.
    pub fn full(width: u32, height: u32) -> Roi {
        Roi { u: 0, v: 0, w: width, h: height }
    }

    /// The part of this rectangle inside a `width`×`height` image, if any.
    pub fn clip(self, width: u32, height: u32) -> Option<Roi> {
        let (u1, v1) =
            ((self.u as u64 + self.w as u64).min(width as u64), (self.v as u64 + self.h as u64).min(height as u64));
        (self.u < width && self.v < height && u1 > self.u as u64 && v1 > self.v as u64).then(|| Roi {
            u: self.u,
            v: self.v,
            w: (u1 - self.u as u64) as u32,
            h: (v1 - self.v as u64) as u32,
        })
    }

    /// The bounding rectangle of points (pixels), grown by `margin_px` and
    /// clipped to the image.
    pub fn around(points: &[[f64; 2]], margin_px: f64, width: u32, height: u32) -> Option<Roi> {
        let (mut u0, mut v0, mut u1, mut v1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            u0 = u0.min(p[0]);
            v0 = v0.min(p[1]);
            u1 = u1.max(p[0]);
            v1 = v1.max(p[1]);
        }
        let (u0, v0) = ((u0 - margin_px).floor().max(0.0), (v0 - margin_px).floor().max(0.0));
        let (u1, v1) = ((u1 + margin_px).ceil(), (v1 + margin_px).ceil());
        if !(u0.is_finite() && v0.is_finite() && u1.is_finite() && v1.is_finite()) || u1 <= u0 || v1 <= v0 {
            return None;
        }
        let w = (u1 - u0 + 1.0).min(u32::MAX as f64) as u32;
        let h = (v1 - v0 + 1.0).min(u32::MAX as f64) as u32;
        Roi { u: u0.min(u32::MAX as f64) as u32, v: v0.min(u32::MAX as f64) as u32, w, h }.clip(width, height)
    }
}

/// Canny's hysteresis thresholds on the gradient magnitude, in grey levels
/// per pixel; `None` chooses each from the region's gradient statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CannyParams {
    /// Weak threshold: an edge continues through pixels above it.
    pub low: Option<f32>,
    /// Strong threshold: an edge starts only at a pixel above it.
    pub high: Option<f32>,
}

/// One edge pixel: sub-pixel position (full-image pixel coordinates) and
/// gradient (grey levels per pixel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgePixel {
    /// Column, sub-pixel.
    pub u: f32,
    /// Row, sub-pixel.
    pub v: f32,
    /// Gradient along `u`.
    pub gx: f32,
    /// Gradient along `v`.
    pub gy: f32,
}

/// The edges of a region.
#[derive(Debug, Clone, PartialEq)]
pub struct Edges {
    /// The region searched.
    pub roi: Roi,
    /// Edge pixels, row by row.
    pub pixels: Vec<EdgePixel>,
    /// The thresholds used (low, high).
    pub thresholds: (f32, f32),
}

// Separable 5-tap binomial smoothing [1 4 6 4 1] and its derivative
// [-1 -2 0 2 1]: the gradient of a ramp of one grey level per pixel comes out
// as 8 · 16 = 128.
const GAIN: f32 = 1.0 / 128.0;

/// Canny edges of `img` inside `roi`, clipped to the image (none where it misses it).
pub fn canny(img: &RgbImage, roi: Roi, params: &CannyParams) -> Edges {
    let (iw, ih) = img.dimensions();
    let Some(roi) = roi.clip(iw, ih) else {
        return Edges { roi, pixels: Vec::new(), thresholds: (0.0, 0.0) };
    };
    // The work area: the ROI and two pixels around it for the kernels.
    let x0 = roi.u.saturating_sub(2) as usize;
    let y0 = roi.v.saturating_sub(2) as usize;
    let x1 = ((roi.u + roi.w + 2).min(iw)) as usize;
    let y1 = ((roi.v + roi.h + 2).min(ih)) as usize;
    let (w, h) = (x1 - x0, y1 - y0);
    let raw = img.as_raw();
    // All three channels at once on the interleaved rows (a channel's
    // neighbour is three values away): a horizontal pass (smooth and
    // derivative) into a ring of five rows, then the vertical pass for the row
    // in the middle, all in i16 (the largest value, 16 · 6 · 255, fits); the
    // squared magnitude in i32, the strongest channel kept.
    let mut packed = vec![0u32; w * h];
    let mut best = vec![0i32; w * h];
    let n = 3 * w;
    let mut ring_s = vec![0i16; 5 * n];
    let mut ring_d = vec![0i16; 5 * n];
    let (mut ex, mut ey) = (vec![0i16; n], vec![0i16; n]);
    for y in 0..h {
        let src = &raw[((y0 + y) * iw as usize + x0) * 3..((y0 + y) * iw as usize + x1) * 3];
        let slot = (y % 5) * n;
        let (srow, drow) = (&mut ring_s[slot..slot + n], &mut ring_d[slot..slot + n]);
        for i in 6..n.saturating_sub(6) {
            let q = |k: usize| src[k] as i16;
            let (q0, q1, q2, q3, q4) = (q(i - 6), q(i - 3), q(i), q(i + 3), q(i + 6));
            srow[i] = q0 + 4 * q1 + 6 * q2 + 4 * q3 + q4;
            drow[i] = -q0 - 2 * q1 + 2 * q3 + q4;
        }
        if y < 4 {
            continue;
        }
        // Rows y − 4 … y are in the ring; the output row is y − 2.
        let row = |k: usize| ((y - 4 + k) % 5) * n..((y - 4 + k) % 5) * n + n;
        let (d0, d1, d2, d3, d4) =
            (&ring_d[row(0)], &ring_d[row(1)], &ring_d[row(2)], &ring_d[row(3)], &ring_d[row(4)]);
        let (s0, s1, s3, s4) = (&ring_s[row(0)], &ring_s[row(1)], &ring_s[row(3)], &ring_s[row(4)]);
        for i in 0..n {
            ex[i] = d0[i] + 4 * d1[i] + 6 * d2[i] + 4 * d3[i] + d4[i];
            ey[i] = -s0[i] - 2 * s1[i] + 2 * s3[i] + s4[i];
        }
        let yo = y - 2;
        let (brow, grow) = (&mut best[yo * w..(yo + 1) * w], &mut packed[yo * w..(yo + 1) * w]);
        for x in 2..w.saturating_sub(2) {
            let (mut bm, mut bg) = (0i32, 0u32);
            for c in 0..3 {
                let (gx, gy) = (ex[3 * x + c], ey[3 * x + c]);
                let m = gx as i32 * gx as i32 + gy as i32 * gy as i32;
                let take = m > bm;
                bm = if take { m } else { bm };
                bg = if take { (gx as u16 as u32) | ((gy as u16 as u32) << 16) } else { bg };
            }
            brow[x] = bm;
            grow[x] = bg;
        }
    }
    // The ROI inside the work area, two pixels in from its border (where the
    // kernels reach outside it, `best` stayed 0).
    let (xa, xb) = ((roi.u as usize - x0).max(2), (roi.u as usize + roi.w as usize - x0).min(w.saturating_sub(2)));
    let (ya, yb) = ((roi.v as usize - y0).max(2), (roi.v as usize + roi.h as usize - y0).min(h.saturating_sub(2)));
    let (low, high) = thresholds(&best, w, (xa, xb), (ya, yb), params);
    // Thresholds in the raw units, squared: magnitudes stay squared until a peak needs them.
    let raw2 = |t: f32| ((t / GAIN) as f64).powi(2).min(i32::MAX as f64) as i32;
    let (low2, high2) = (raw2(low), raw2(high));

    // Non-maximum suppression along the gradient, quantised to 8 directions:
    // one state byte per pixel (0 nothing, 1 a peak, 2 an edge).
    const PEAK: u8 = 1;
    const EDGE: u8 = 2;
    let mut state = vec![0u8; w * h];
    let neighbours = |i: usize, (sx, sy): (isize, isize)| {
        let (x, y) = ((i % w) as isize, (i / w) as isize);
        (best[((y + sy) * w as isize + x + sx) as usize], best[((y - sy) * w as isize + x - sx) as usize])
    };
    let mut stack = Vec::new();
    for y in ya..yb {
        for x in xa..xb {
            let i = y * w + x;
            let m2 = best[i];
            if m2 < low2 {
                continue;
            }
            let (gxi, gyi) = unpack(packed[i]);
            let (a2, b2) = neighbours(i, step(gxi as f32, gyi as f32));
            if m2 > a2 && m2 >= b2 {
                state[i] = PEAK;
                if m2 >= high2 {
                    state[i] = EDGE;
                    stack.push(i);
                }
            }
        }
    }
    // Hysteresis: edges grow from strong peaks through weak ones.
    while let Some(i) = stack.pop() {
        let (x, y) = ((i % w) as isize, (i / w) as isize);
        for (ox, oy) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
            let j = (y + oy) as usize * w + (x + ox) as usize;
            if state[j] == PEAK {
                state[j] = EDGE;
                stack.push(j);
            }
        }
    }
    let mut pixels = Vec::new();
    for (i, _) in state.iter().enumerate().filter(|(_, s)| **s == EDGE) {
        let (gxi, gyi) = unpack(packed[i]);
        let (fx, fy) = (gxi as f32 * GAIN, gyi as f32 * GAIN);
        let st = step(fx, fy);
        // The peak of the parabola through the magnitudes (not their squares),
        // along the (quantised) step, towards `+step`.
        let (a2, b2) = neighbours(i, st);
        let (m, a, b) = ((best[i] as f32).sqrt(), (a2 as f32).sqrt(), (b2 as f32).sqrt());
        let denom = a - 2.0 * m + b;
        let offset = if denom < 0.0 { (0.5 * (b - a) / denom).clamp(-0.5, 0.5) } else { 0.0 };
        pixels.push(EdgePixel {
            u: (x0 + i % w) as f32 + offset * st.0 as f32,
            v: (y0 + i / w) as f32 + offset * st.1 as f32,
            gx: fx,
            gy: fy,
        });
    }
    Edges { roi, pixels, thresholds: (low, high) }
}

/// The two i16 gradient components packed in a u32.
fn unpack(g: u32) -> (i16, i16) {
    (g as u16 as i16, (g >> 16) as u16 as i16)
}

/// The neighbour step closest to the gradient direction.
fn step(gx: f32, gy: f32) -> (isize, isize) {
    // Octants by slope (tan 22.5° = 0.4142), without an `atan2` per pixel.
    const T: f32 = 0.414_213_57;
    let (ax, ay) = (gx.abs(), gy.abs());
    let sx = if gx >= 0.0 { 1 } else { -1 };
    let sy = if gy >= 0.0 { 1 } else { -1 };
    if ay <= T * ax {
        (sx, 0)
    } else if ax <= T * ay {
        (0, sy)
    } else {
        (sx, sy)
    }
}

/// Thresholds from the region's gradient statistics unless given: the
/// strong threshold above the busiest fifth of the region and well above its
/// noise (four times the median magnitude), the weak one at 40 % of it.
fn thresholds(
    mag2: &[i32],
    w: usize,
    (xa, xb): (usize, usize),
    (ya, yb): (usize, usize),
    params: &CannyParams,
) -> (f32, f32) {
    let auto_high = || {
        // Every third pixel is a fair sample of the statistics, at a third of the cost.
        let mut m: Vec<i32> =
            (ya..yb).flat_map(|y| mag2[y * w + xa..y * w + xb.max(xa)].iter().step_by(3).copied()).collect();
        if m.is_empty() {
            return 8.0;
        }
        let n = m.len();
        let grey = |v: i32| (v as f32).sqrt() * GAIN;
        let p80 = grey(*m.select_nth_unstable(n * 4 / 5).1);
        let median = grey(*m.select_nth_unstable(n / 2).1);
        p80.max(4.0 * median).max(2.0)
    };
    let high = params.high.unwrap_or_else(auto_high);
    let low = params.low.unwrap_or(0.4 * high).min(high);
    (low, high)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use image::Rgb;

    /// A `w`×`h` image of a rectangle (half sides `half`, turned by
    /// `angle_deg` about the image centre) in `fg` on `bg`, anti-aliased by
    /// 4×4 supersampling: a test scene with exactly known edges.
    pub(crate) fn rectangle_image(
        w: u32,
        h: u32,
        half: (f64, f64),
        angle_deg: f64,
        fg: [u8; 3],
        bg: [u8; 3],
    ) -> RgbImage {
        let (c, s) = (angle_deg.to_radians().cos(), angle_deg.to_radians().sin());
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        RgbImage::from_fn(w, h, |x, y| {
            let mut inside = 0;
            for k in 0..16 {
                let (px, py) =
                    (x as f64 + (k % 4) as f64 / 4.0 - 0.375 - cx, y as f64 + (k / 4) as f64 / 4.0 - 0.375 - cy);
                let (a, b) = (c * px + s * py, -s * px + c * py);
                inside += (a.abs() < half.0 && b.abs() < half.1) as u32;
            }
            let t = inside as f64 / 16.0;
            Rgb(std::array::from_fn(|k| (fg[k] as f64 * t + bg[k] as f64 * (1.0 - t)).round() as u8))
        })
    }

    #[test]
    fn colour_edges_where_grey_levels_are_equal() {
        // Equal luminance (0.299 R + 0.587 G + 0.114 B ≈ 150), different hue.
        let img = rectangle_image(160, 160, (40.0, 40.0), 0.0, [200, 140, 60], [120, 170, 180]);
        let e = canny(&img, Roi::full(160, 160), &CannyParams::default());
        // The left side lies at u = 40 (pixel centres at integers): sub-pixel positions find it.
        let left: Vec<&EdgePixel> =
            e.pixels.iter().filter(|p| (p.u - 40.0).abs() < 1.5 && (p.v - 80.0).abs() < 30.0).collect();
        assert!(left.len() > 50, "{} pixels on the left side", left.len());
        let mean = left.iter().map(|p| p.u).sum::<f32>() / left.len() as f32;
        assert!((mean - 40.0).abs() < 0.05, "left side at {mean}");
        // Nothing but the outline: no edge far inside or outside the square.
        assert!(e.pixels.iter().all(|p| (p.u - 80.0).abs() > 35.0 || (p.v - 80.0).abs() > 35.0));
    }

    #[test]
    fn roi_clipping_and_bounds() {
        assert_eq!(Roi { u: 10, v: 10, w: 100, h: 100 }.clip(50, 60), Some(Roi { u: 10, v: 10, w: 40, h: 50 }));
        assert_eq!(Roi { u: 60, v: 0, w: 10, h: 10 }.clip(50, 60), None);
        let r = Roi::around(&[[10.2, 20.0], [30.0, 40.7]], 2.0, 100, 100).unwrap();
        assert_eq!(r, Roi { u: 8, v: 18, w: 25, h: 26 });
        assert_eq!(Roi::around(&[[-50.0, -50.0], [-10.0, -10.0]], 2.0, 100, 100), None);
    }
}
