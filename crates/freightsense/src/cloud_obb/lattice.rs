//! The pixel lattice behind a cloud made from a depth image, and box edges
//! fitted to it (`cloud-obb` on decimated clouds).
//!
//! A cloud deprojected from a depth image, whole or every n-th pixel, has its
//! points on rays through a regular grid of normalised image coordinates
//! (x/z, y/z). Where a box's top face ends, the last top point and the next
//! lattice site, which holds no top point, bracket the edge: the edge crosses
//! between them. Every such pair is an interval constraint, and a line that
//! meets all of a side's intervals is known far better than the points'
//! spacing (a digitised straight edge), where a least-squares line through
//! the outermost points keeps the staircase's bias: at every 4th pixel, 0.7°
//! of yaw on noise-free scenes.

use crate::geometry::rect::P2;

/// A regular grid of normalised image coordinates: site `(i, j)` is at
/// `phase + (i · step_x, j · step_y)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lattice {
    /// Grid step in x and y, normalised image units.
    pub step: [f64; 2],
    /// Position of site `(0, 0)`.
    pub phase: [f64; 2],
}

/// Distinct coordinates closer than this are one (f32 points give about 1e-7).
const SAME: f64 = 2e-5;

/// Step and phase of one axis, when the distinct values of `values` lie on
/// a regular grid.
fn axis(values: &mut [f64]) -> Option<(f64, f64)> {
    values.sort_by(f64::total_cmp);
    let mut distinct: Vec<f64> = Vec::new();
    let mut run = (0.0, 0usize);
    for &v in values.iter() {
        if run.1 > 0 && v - run.0 / run.1 as f64 > SAME {
            distinct.push(run.0 / run.1 as f64);
            run = (0.0, 0);
        }
        run = (run.0 + v, run.1 + 1);
    }
    if run.1 > 0 {
        distinct.push(run.0 / run.1 as f64);
    }
    if distinct.len() < 8 {
        return None;
    }
    let mut gaps: Vec<f64> = distinct.windows(2).map(|w| w[1] - w[0]).collect();
    let mid = gaps.len() / 2;
    let step = *gaps.select_nth_unstable_by(mid, f64::total_cmp).1;
    // Every gap must be a whole number of steps (a missing column is two).
    let k: Vec<f64> = distinct.iter().map(|v| ((v - distinct[0]) / step).round()).collect();
    let n = k.len() as f64;
    let (mk, mv) = (k.iter().sum::<f64>() / n, distinct.iter().sum::<f64>() / n);
    let skk: f64 = k.iter().map(|x| (x - mk).powi(2)).sum();
    if skk <= 0.0 {
        return None;
    }
    let step = k.iter().zip(&distinct).map(|(x, v)| (x - mk) * (v - mv)).sum::<f64>() / skk;
    let phase = mv - step * mk;
    let worst = k.iter().zip(&distinct).map(|(x, v)| (v - phase - step * x).abs()).fold(0.0, f64::max);
    (step > 0.0 && worst < 0.1 * step).then_some((step, phase))
}

impl Lattice {
    /// The lattice of these normalised coordinates (at most 4000 are
    /// looked at), `None` when they are not on one: a resampled or merged
    /// cloud, or a lens model the depth was deprojected through.
    pub fn recognise(coords: &[[f64; 2]]) -> Option<Lattice> {
        // One point from each of 4000 equal runs, at a hashed place in its
        // run: every n-th point would alias with the rows (a run as long as
        // a row's width divided evenly keeps the same columns every row).
        let runs = coords.len().min(4000);
        let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = (0..runs)
            .map(|k| {
                let (lo, hi) = (k * coords.len() / runs, (k + 1) * coords.len() / runs);
                let h = (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 33;
                let c = coords[lo + (h as usize) % (hi - lo).max(1)];
                (c[0], c[1])
            })
            .unzip();
        let (sx, px) = axis(&mut xs)?;
        let (sy, py) = axis(&mut ys)?;
        Some(Lattice { step: [sx, sy], phase: [px, py] })
    }

    /// The site nearest to a normalised coordinate.
    pub fn index(&self, c: [f64; 2]) -> [i64; 2] {
        [((c[0] - self.phase[0]) / self.step[0]).round() as i64, ((c[1] - self.phase[1]) / self.step[1]).round() as i64]
    }

    /// The normalised coordinate of a site.
    pub fn site(&self, i: [i64; 2]) -> [f64; 2] {
        [self.phase[0] + i[0] as f64 * self.step[0], self.phase[1] + i[1] as f64 * self.step[1]]
    }
}

/// One side's edge brackets: a top point and the empty site beyond it, on
/// the top plane (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bracket {
    /// The last top point.
    pub inside: P2,
    /// Where the next site's ray meets the top plane.
    pub outside: P2,
}

/// The offset `c` along `normal` that best meets the brackets: the sum of the
/// squared amounts by which each bracket is missed (an inside point beyond
/// the line, an outside site short of it), each capped at half the
/// bracket's width so that a stray bracket (a hole near the edge, a flying
/// pixel in the top band) cannot pull the line, plus a weak pull to the
/// brackets' midpoints that centres the line where many lines meet all of
/// them. Returns the offset and the capped squared misses there (the pull
/// left out).
pub fn bracket_offset(brackets: &[Bracket], normal: &P2) -> (f64, f64) {
    const PULL: f64 = 1e-4;
    let ab: Vec<(f64, f64)> = brackets.iter().map(|b| (b.inside.dot(normal), b.outside.dot(normal))).collect();
    let miss = |a: f64, b: f64, c: f64| (a - c).max(0.0).max(c - b);
    let cap = |a: f64, b: f64| 0.5 * (b - a).abs();
    let cost = |c: f64| -> f64 { ab.iter().map(|&(a, b)| miss(a, b, c).powi(2).min(cap(a, b).powi(2))).sum() };
    let mut mids: Vec<f64> = ab.iter().map(|&(a, b)| 0.5 * (a + b)).collect();
    if mids.is_empty() {
        return (0.0, 0.0);
    }
    let mid = mids.len() / 2;
    let mut c = *mids.select_nth_unstable_by(mid, f64::total_cmp).1;
    // Brackets missed by more than twice their cap at the round's start are
    // left out, and the rest's convex piecewise quadratic minimised by
    // Newton steps; a few rounds settle which brackets count.
    for _ in 0..3 {
        let from = c;
        let active = |&(a, b): &(f64, f64)| miss(a, b, from) <= 2.0 * cap(a, b);
        for _ in 0..12 {
            let (mut g, mut h) = (0.0, 0.0);
            for &(a, b) in ab.iter().filter(|x| active(x)) {
                if a > c {
                    g -= a - c;
                    h += 1.0;
                }
                if b < c {
                    g += c - b;
                    h += 1.0;
                }
                g += PULL * (c - 0.5 * (a + b));
                h += PULL;
            }
            if h <= 0.0 {
                break;
            }
            let step = g / h;
            c -= step;
            if step.abs() < 1e-7 {
                break;
            }
        }
    }
    (c, cost(c))
}

/// The outward normals of a rectangle's sides 0–3 whose first axis `a` is at
/// `angle` (radians): `a`, `b`, `−a`, `−b`, `b` a quarter turn on from `a`.
pub fn side_normals(angle: f64) -> [P2; 4] {
    let a = P2::new(angle.cos(), angle.sin());
    let b = P2::new(-a.y, a.x);
    [a, b, -a, -b]
}

/// The first axis's angle (radians, within `half_range` of `start`) that
/// the sides' brackets give, each side `s` with its outward normal (`a`,
/// `b`, `−a`, `−b` for `a` at that angle, `b` a quarter turn on); sides with
/// no brackets are left out. A digitised edge seldom fixes one angle: every
/// angle whose lines meet all the brackets is as likely, and near a simple
/// slope of the lattice that range spans a degree or more. So the angle is
/// the mean over a 0.02° scan, each angle weighted by the likelihood of its
/// misses (Gaussian, σ a sixth of the brackets' mean width): the centre of
/// the range when the brackets agree, the best fit when noise leaves none.
/// Each `(angle, σ)` of `priors` (a side face's plane, say) multiplies the
/// weights by its Gaussian.
pub fn bracket_angle(sides: &[Vec<Bracket>; 4], start: f64, half_range: f64, priors: &[(f64, f64)]) -> f64 {
    let cost = |angle: f64| -> f64 {
        sides.iter().zip(side_normals(angle)).filter(|(s, _)| !s.is_empty()).map(|(s, n)| bracket_offset(s, &n).1).sum()
    };
    let widths: Vec<f64> = sides.iter().flatten().map(|b| (b.outside - b.inside).norm()).collect();
    if widths.is_empty() {
        return start;
    }
    let sigma = widths.iter().sum::<f64>() / widths.len() as f64 / 6.0;
    let prior = |t: f64| -> f64 {
        priors
            .iter()
            .map(|(a, s)| {
                crate::geometry::wrap_deg((t - a).to_degrees(), -180.0, 360.0).to_radians().powi(2) / (2.0 * s * s)
            })
            .sum()
    };
    let score = |t: f64| cost(t) / (2.0 * sigma * sigma) + prior(t);
    let scan = |from: f64, half: f64, step: f64| -> Vec<(f64, f64)> {
        let n = (half / step).ceil() as i64;
        (-n..=n).map(|k| from + k as f64 * step).map(|t| (t, score(t))).collect()
    };
    // A 0.1° scan finds the likely region, a 0.02° scan ±0.3° around its
    // best weighs it (the likelihood is negligible further out).
    let coarse = scan(start, half_range, 0.1f64.to_radians());
    let centre = coarse.iter().min_by(|a, b| a.1.total_cmp(&b.1)).map_or(start, |c| c.0);
    let fine = scan(centre, 0.3f64.to_radians(), 0.02f64.to_radians());
    let best = fine.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
    let (mut sum, mut weight) = (0.0, 0.0);
    for (t, c) in &fine {
        let w = (-(c - best)).exp();
        sum += w * t;
        weight += w;
    }
    if weight > 0.0 { sum / weight } else { start }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strided_grid_is_recognised_and_a_scattered_cloud_is_not() {
        let mut coords = Vec::new();
        for v in (0..480).step_by(4) {
            for u in (0..640).step_by(4) {
                coords.push([(u as f64 - 319.5) / 600.0, (v as f64 - 239.5) / 600.0]);
            }
        }
        let l = Lattice::recognise(&coords).unwrap();
        assert!((l.step[0] - 4.0 / 600.0).abs() < 1e-9 && (l.step[1] - 4.0 / 600.0).abs() < 1e-9);
        let i = l.index(coords[1234]);
        let back = l.site(i);
        assert!((back[0] - coords[1234][0]).abs() < 1e-9 && (back[1] - coords[1234][1]).abs() < 1e-9);
        // The same directions jittered by a tenth of a pixel are no lattice.
        let jittered: Vec<[f64; 2]> =
            coords.iter().enumerate().map(|(k, c)| [c[0] + ((k * 7919) % 13) as f64 * 1.3e-5, c[1]]).collect();
        assert!(Lattice::recognise(&jittered).is_none());
    }

    #[test]
    fn brackets_of_a_digitised_edge_give_its_angle_far_below_the_spacing() {
        // A half-plane x·cos t + y·sin t <= 0.1 sampled on a 6 mm grid: the
        // last inside site and the next site of every row bracket the edge.
        let t = 3.3f64.to_radians();
        let n = P2::new(t.cos(), t.sin());
        let s = 0.006;
        let brackets: Vec<Bracket> = (-25..=25)
            .map(|j| {
                let y = j as f64 * s;
                let i = ((0.1 - y * t.sin()) / t.cos() / s).floor();
                Bracket { inside: P2::new(i * s, y), outside: P2::new((i + 1.0) * s, y) }
            })
            .collect();
        // A stray bracket 3 cm inside (a hole near the edge) is capped, not followed.
        let mut brackets = brackets;
        brackets.push(Bracket { inside: P2::new(0.064, 0.0), outside: P2::new(0.07, 0.0) });
        let sides = [brackets.clone(), Vec::new(), Vec::new(), Vec::new()];
        let found = bracket_angle(&sides, 0.0, 5f64.to_radians(), &[]);
        assert!((found - t).abs().to_degrees() < 0.05, "{}", found.to_degrees());
        let (c, _) = bracket_offset(&brackets, &n);
        assert!((c - 0.1).abs() < 0.001, "{c}");
    }
}
