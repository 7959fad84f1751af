//! The standard Hough transform for lines, peak extraction with non-maximum
//! suppression, and the segments and sub-degree angle of each peak.
//!
//! A Hough accumulator quantises the angle to its bin (1° by default, as
//! OpenCV's `HoughLines` is usually run); the angle reported here is instead
//! the total-least-squares fit of the sub-pixel edge pixels that support the
//! peak, which is what reaches hundredths of a degree on a long edge.

use crate::geometry::{Line2, P2, wrap_deg};
use crate::hough_angle::edges::{EdgePixel, Edges};
use serde::Serialize;

/// Accumulator resolution and what makes a line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoughParams {
    /// ρ bin, pixels.
    pub rho_res_px: f64,
    /// θ bin, degrees.
    pub theta_res_deg: f64,
    /// Most lines returned.
    pub max_lines: usize,
    /// Fewest votes of a peak.
    pub min_votes: u32,
    /// Non-maximum suppression window half-widths: ρ (pixels) and θ (degrees).
    pub nms_rho_px: f64,
    /// See `nms_rho_px`.
    pub nms_theta_deg: f64,
    /// Edge pixels within this distance of a line support it, pixels.
    pub support_px: f64,
    /// Largest gap inside a segment, pixels.
    pub max_gap_px: f64,
    /// Shortest segment kept, pixels.
    pub min_segment_px: f64,
}

impl Default for HoughParams {
    fn default() -> Self {
        HoughParams {
            rho_res_px: 1.0,
            theta_res_deg: 1.0,
            max_lines: 16,
            min_votes: 20,
            nms_rho_px: 6.0,
            nms_theta_deg: 4.0,
            support_px: 1.5,
            max_gap_px: 6.0,
            min_segment_px: 15.0,
        }
    }
}

/// A run of edge pixels along a line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Segment {
    /// First end, pixels.
    pub start_px: [f64; 2],
    /// Second end, pixels.
    pub end_px: [f64; 2],
    /// Length, pixels.
    pub length_px: f64,
}

/// A line found by the transform and refined on its support.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HoughLine {
    /// The accumulator peak: normal angle (degrees, [0, 180)) and distance
    /// from the image origin (pixels), as OpenCV reports them.
    pub theta_deg: f64,
    /// See `theta_deg`.
    pub rho_px: f64,
    /// Votes of the peak.
    pub votes: u32,
    /// Image angle of the refined line, `atan2(dv, du)` in [-90, 90).
    pub angle_deg: f64,
    /// Edge pixels supporting the refined line.
    #[serde(rename = "support_count")]
    pub support: usize,
    /// RMS distance of the support from the line, pixels.
    pub rms_px: f64,
    /// Total length of its segments, pixels.
    pub length_px: f64,
    /// Its segments, longest first.
    pub segments: Vec<Segment>,
    /// A point on the refined line and its unit direction, for geometry.
    #[serde(skip)]
    pub line: Line2,
}

impl HoughLine {
    /// The two outermost segment ends: the line's extent, pixels.
    pub fn extent(&self) -> ([f64; 2], [f64; 2]) {
        let t =
            |q: &[f64; 2]| (q[0] - self.line.point.x) * self.line.dir.x + (q[1] - self.line.point.y) * self.line.dir.y;
        let ends = self.segments.iter().flat_map(|s| [s.start_px, s.end_px]);
        let lo = ends.clone().min_by(|a, b| t(a).total_cmp(&t(b))).unwrap_or_default();
        let hi = ends.max_by(|a, b| t(a).total_cmp(&t(b))).unwrap_or_default();
        (lo, hi)
    }
}

/// The Hough accumulator over (θ, ρ), ρ measured from `origin`.
struct Accumulator {
    votes: Vec<u32>,
    n_theta: usize,
    n_rho: usize,
}

/// Most fractional bits of a position in the voting loop (1/16 ρ-bin).
const MAX_POS_BITS: u32 = 4;

fn accumulate(pixels: &[EdgePixel], origin: (f64, f64), half_diag: f64, p: &HoughParams) -> Accumulator {
    let n_theta = (180.0 / p.theta_res_deg).round().max(1.0) as usize;
    let half = (half_diag / p.rho_res_px).ceil() as usize + 1;
    let n_rho = 2 * half + 1;
    // Positions in 1/2^b bin as i16 and cos, sin in 1/2¹⁵ as i16: each
    // product's high half (SSE2's `pmulhw`, eight pixels at once) is the
    // position's projection in 1/2^(b-1) bin. `b` as large as keeps |x| < 2¹⁵.
    let pos_bits = ((32767.0 / (half as f64 + 1.0)).log2().floor() as i64).clamp(1, MAX_POS_BITS as i64) as u32;
    let fix = |v: f64| (v * (1u32 << pos_bits) as f64).round().clamp(-32767.0, 32767.0) as i16;
    let xs: Vec<i16> = pixels.iter().map(|e| fix((e.u as f64 - origin.0) / p.rho_res_px)).collect();
    let ys: Vec<i16> = pixels.iter().map(|e| fix((e.v as f64 - origin.1) / p.rho_res_px)).collect();
    let shift = pos_bits - 1;
    // `half` bins and a half in the projection's fixed point: never negative.
    // (+1: the two truncated products are low by one unit on average.)
    let offset = ((half as i32) << shift) + ((1 << shift) >> 1) + 1;
    let mut votes = vec![0u32; n_theta * n_rho];
    let mut proj = vec![0i16; pixels.len()];
    let trig = |v: f64| (v * 32768.0).round().clamp(-32767.0, 32767.0) as i16;
    // θ outside, pixels inside: accumulator rows stay in cache, and the
    // projections are one vectorised pass.
    let project = |t: usize, out: &mut [i16]| {
        let th = (t as f64 * 180.0 / n_theta as f64).to_radians();
        let (c, s) = (trig(th.cos()) as i32, trig(th.sin()) as i32);
        for ((q, &x), &y) in out.iter_mut().zip(&xs).zip(&ys) {
            *q = (((x as i32 * c) >> 16) + ((y as i32 * s) >> 16)) as i16;
        }
    };
    let mut next = vec![0i16; pixels.len()];
    // Two θ rows at a time: neighbouring edge pixels vote for the same bin,
    // and interleaving two rows' increments halves that dependency chain
    // (measured: 8 % off the voting).
    for t in (0..n_theta).step_by(2) {
        project(t, &mut proj);
        if t + 1 < n_theta {
            project(t + 1, &mut next);
            let (r0, r1) = votes[t * n_rho..(t + 2) * n_rho].split_at_mut(n_rho);
            for (&a, &b) in proj.iter().zip(&next) {
                r0[((a as i32 + offset) >> shift) as usize] += 1;
                r1[((b as i32 + offset) >> shift) as usize] += 1;
            }
        } else {
            let row = &mut votes[t * n_rho..(t + 1) * n_rho];
            for &q in &proj {
                row[((q as i32 + offset) >> shift) as usize] += 1;
            }
        }
    }
    Accumulator { votes, n_theta, n_rho }
}

/// Lines of an edge map, strongest first.
pub fn hough_lines(edges: &Edges, p: &HoughParams) -> Vec<HoughLine> {
    if edges.pixels.is_empty() {
        return Vec::new();
    }
    let roi = edges.roi;
    let origin = (roi.u as f64 + roi.w as f64 / 2.0, roi.v as f64 + roi.h as f64 / 2.0);
    // The ρ range covers every pixel, the region's or (for hand-made edges) any other.
    let reach = edges.pixels.iter().map(|e| (e.u as f64 - origin.0).hypot(e.v as f64 - origin.1)).fold(0.0, f64::max);
    let half_diag = (0.5 * ((roi.w as f64).powi(2) + (roi.h as f64).powi(2)).sqrt()).max(reach) + 2.0;
    let acc = accumulate(&edges.pixels, origin, half_diag, p);
    let mut lines: Vec<HoughLine> = Vec::new();
    for (t, r, votes) in peaks(&acc, p) {
        let theta = t as f64 * 180.0 / acc.n_theta as f64;
        let rho = (r as f64 - (acc.n_rho / 2) as f64) * p.rho_res_px;
        let Some(line) = refine(&edges.pixels, theta, rho, origin, votes, p) else { continue };
        // Two peaks of one edge refine to the same line: keep the first.
        let dup = lines.iter().any(|l| {
            crate::geometry::angle_diff_deg(l.angle_deg, line.angle_deg, 180.0) < 1.0
                && l.line.distance(&line.line.point) < 2.0 * p.support_px
        });
        if !dup {
            lines.push(line);
        }
        if lines.len() >= p.max_lines {
            break;
        }
    }
    lines
}

/// Local maxima of the accumulator with at least `min_votes`, by votes.
fn peaks(acc: &Accumulator, p: &HoughParams) -> Vec<(usize, usize, u32)> {
    let wr = (p.nms_rho_px / p.rho_res_px).round().max(1.0) as isize;
    let wt = (p.nms_theta_deg / p.theta_res_deg).round().max(1.0) as isize;
    let (nt, nr) = (acc.n_theta as isize, acc.n_rho as isize);
    let at = |t: isize, r: isize| -> u32 {
        // θ wraps around with ρ negated: (θ + 180°, ρ) is (θ, −ρ).
        let (t, r) = if t < 0 {
            (t + nt, nr - 1 - r)
        } else if t >= nt {
            (t - nt, nr - 1 - r)
        } else {
            (t, r)
        };
        if r < 0 || r >= nr { 0 } else { acc.votes[(t * nr + r) as usize] }
    };
    // Candidates: cells with enough votes not beaten by a direct neighbour
    // (cheap, and most cells fail it); then the full window, strongest first,
    // only until enough peaks are confirmed.
    let mut candidates: Vec<(u32, isize, isize)> = Vec::new();
    for t in 0..nt {
        let row = &acc.votes[(t * nr) as usize..((t + 1) * nr) as usize];
        for r in 1..nr - 1 {
            let v = row[r as usize];
            if v < p.min_votes || row[r as usize - 1] > v || row[r as usize + 1] > v {
                continue;
            }
            if (t > 0 && acc.votes[((t - 1) * nr + r) as usize] > v)
                || (t + 1 < nt && acc.votes[((t + 1) * nr + r) as usize] > v)
            {
                continue;
            }
            candidates.push((v, t, r));
        }
    }
    // Most confirmed peaks are among the strongest few hundred candidates:
    // order those first and the rest only if they do not suffice.
    let key = |&(v, t, r): &(u32, isize, isize)| (std::cmp::Reverse(v), t, r);
    let head = candidates.len().min(32 * p.max_lines.max(1));
    if head < candidates.len() {
        candidates.select_nth_unstable_by_key(head, key);
    }
    candidates[..head].sort_unstable_by_key(key);
    let mut out = Vec::new();
    for k in 0..candidates.len() {
        if k == head {
            candidates[head..].sort_unstable_by_key(key);
        }
        let (v, t, r) = candidates[k];
        // Strictly above earlier cells, at least later ones: one peak per plateau.
        let mut is_max = true;
        'win: for dt in -wt..=wt {
            for dr in -wr..=wr {
                if dt == 0 && dr == 0 {
                    continue;
                }
                let o = at(t + dt, r + dr);
                let earlier = (dt, dr) < (0, 0);
                if o > v || (earlier && o == v) {
                    is_max = false;
                    break 'win;
                }
            }
        }
        if is_max {
            out.push((t as usize, r as usize, v));
            if out.len() >= p.max_lines * 4 {
                break;
            }
        }
    }
    out
}

/// The support, fit and segments of the peak (θ, ρ about `origin`).
fn refine(
    pixels: &[EdgePixel],
    theta_deg: f64,
    rho: f64,
    origin: (f64, f64),
    votes: u32,
    p: &HoughParams,
) -> Option<HoughLine> {
    let th = theta_deg.to_radians();
    let normal = P2::new(th.cos(), th.sin());
    let mut line = Line2 { point: P2::new(origin.0, origin.1) + normal * rho, dir: P2::new(-normal.y, normal.x) };
    // A pixel supports the line only if its gradient is across it (within
    // 30°): crossing edges and texture do not pull the fit.
    let across = |e: &EdgePixel, l: &Line2| {
        let g2 = (e.gx as f64).powi(2) + (e.gy as f64).powi(2);
        let along = e.gx as f64 * l.dir.x + e.gy as f64 * l.dir.y;
        g2 > 0.0 && along * along < 0.25 * g2
    };
    let band = p.support_px.max(0.5 * p.rho_res_px + 1.0);
    // Candidates once, by a plain distance test: the rounds below look at a
    // few hundred pixels, not the whole edge map.
    let reach = 3.0 * band + 2.0;
    let candidates: Vec<EdgePixel> = pixels
        .iter()
        .filter(|e| ((e.u as f64 - line.point.x) * normal.x + (e.v as f64 - line.point.y) * normal.y).abs() <= reach)
        .copied()
        .collect();
    let mut support: Vec<P2> = Vec::new();
    for round in 0..3 {
        let tol = if round == 0 { band } else { p.support_px };
        let near: Vec<&EdgePixel> = candidates
            .iter()
            .filter(|e| across(e, &line) && line.distance(&P2::new(e.u as f64, e.v as f64)) <= tol)
            .collect();
        // One edge has one polarity: the two sides of a dark seam or of a
        // box's visible side face are parallel edges a few pixels apart with
        // opposite gradients, and must not be fitted as one.
        let normal = P2::new(-line.dir.y, line.dir.x);
        let sign = |e: &&EdgePixel| e.gx as f64 * normal.x + e.gy as f64 * normal.y > 0.0;
        let positive = near.iter().filter(|e| sign(e)).count();
        let keep = positive * 2 >= near.len();
        support = near.iter().filter(|e| sign(e) == keep).map(|e| P2::new(e.u as f64, e.v as f64)).collect();
        if support.len() < 2 {
            return None;
        }
        line = Line2::fit(&support)?;
    }
    // Segments: the support ordered along the line, split at gaps.
    let mut ts: Vec<(f64, usize)> =
        support.iter().enumerate().map(|(i, q)| ((q - line.point).dot(&line.dir), i)).collect();
    ts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut s = 0;
    for k in 1..=ts.len() {
        if k == ts.len() || ts[k].0 - ts[k - 1].0 > p.max_gap_px {
            if ts[k - 1].0 - ts[s].0 >= p.min_segment_px {
                runs.push((s, k));
            }
            s = k;
        }
    }
    if runs.is_empty() {
        return None;
    }
    let kept: Vec<P2> = runs.iter().flat_map(|&(a, b)| ts[a..b].iter().map(|&(_, i)| support[i])).collect();
    let line = Line2::fit(&kept)?;
    let at = |t: f64| line.point + line.dir * t;
    let mut segments: Vec<Segment> = runs
        .iter()
        .map(|&(a, b)| {
            let (t0, t1) =
                ((support[ts[a].1] - line.point).dot(&line.dir), (support[ts[b - 1].1] - line.point).dot(&line.dir));
            let (p0, p1) = (at(t0), at(t1));
            Segment { start_px: [p0.x, p0.y], end_px: [p1.x, p1.y], length_px: (t1 - t0).abs() }
        })
        .collect();
    segments.sort_by(|a, b| b.length_px.total_cmp(&a.length_px));
    let rms = (kept.iter().map(|q| line.distance(q).powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    Some(HoughLine {
        theta_deg,
        // ρ about the image origin, as OpenCV's `HoughLines` reports it.
        rho_px: rho + origin.0 * normal.x + origin.1 * normal.y,
        votes,
        angle_deg: wrap_deg(line.dir.y.atan2(line.dir.x).to_degrees(), -90.0, 180.0),
        support: kept.len(),
        rms_px: rms,
        length_px: segments.iter().map(|s| s.length_px).sum(),
        segments,
        line,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hough_angle::edges::{CannyParams, Roi, canny};
    use image::{Rgb, RgbImage};

    /// A dark bar on light ground at `angle_deg`.
    fn bar(angle_deg: f64) -> RgbImage {
        crate::hough_angle::edges::tests::rectangle_image(
            240,
            200,
            (90.0, 20.0),
            angle_deg,
            [50, 50, 50],
            [200, 200, 200],
        )
    }

    #[test]
    fn sub_degree_angles_from_a_one_degree_accumulator() {
        for angle in [0.0, 12.34, -33.3, 47.77, 89.6] {
            let img = bar(angle);
            let e = canny(&img, Roi::full(240, 200), &CannyParams::default());
            let lines = hough_lines(&e, &HoughParams::default());
            assert!(lines.len() >= 2, "{angle}: {} lines", lines.len());
            let long: Vec<&HoughLine> = lines.iter().filter(|l| l.length_px > 120.0).collect();
            assert_eq!(long.len(), 2, "{angle}: the bar's two long sides");
            for l in long {
                let err = crate::geometry::angle_diff_deg(l.angle_deg, angle, 180.0);
                assert!(err < 0.05, "{angle}: line at {} ({err}°)", l.angle_deg);
                assert!(l.rms_px < 0.3, "{angle}: rms {}", l.rms_px);
            }
        }
    }

    #[test]
    fn nothing_from_nothing() {
        let img = RgbImage::from_pixel(50, 50, Rgb([90, 90, 90]));
        let e = canny(&img, Roi::full(50, 50), &CannyParams::default());
        assert!(e.pixels.is_empty());
        assert!(hough_lines(&e, &HoughParams::default()).is_empty());
    }
}
