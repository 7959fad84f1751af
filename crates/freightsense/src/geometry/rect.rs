//! 2D lines and rectangles in a plane: convex hull, minimum-area rectangle,
//! total-least-squares and RANSAC line fits, and the rectangle fit with one
//! shared orientation for all four sides.

use nalgebra::{Matrix2, Vector2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A 2D point, metres.
pub type P2 = Vector2<f64>;

/// An infinite line through `point` along unit `dir`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line2 {
    /// A point on the line.
    pub point: P2,
    /// Unit direction.
    pub dir: P2,
}

impl Line2 {
    /// Perpendicular distance of `p` from the line.
    pub fn distance(&self, p: &P2) -> f64 {
        let d = p - self.point;
        (d.x * self.dir.y - d.y * self.dir.x).abs()
    }

    /// Total-least-squares line of at least two points.
    pub fn fit(points: &[P2]) -> Option<Line2> {
        if points.len() < 2 {
            return None;
        }
        let mean = points.iter().sum::<P2>() / points.len() as f64;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in points {
            let d = p - mean;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        if sxx + syy < 1e-18 {
            return None;
        }
        let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        Some(Line2 { point: mean, dir: P2::new(theta.cos(), theta.sin()) })
    }

    /// The extent of `points` along the line: the two end points of their projections.
    pub fn segment(&self, points: &[P2]) -> (P2, P2) {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in points {
            let t = (p - self.point).dot(&self.dir);
            lo = lo.min(t);
            hi = hi.max(t);
        }
        (self.point + self.dir * lo, self.point + self.dir * hi)
    }
}

/// A RANSAC line: the model, and the indices of its inliers.
#[derive(Debug, Clone)]
pub struct RansacLine {
    /// The line refitted to its inliers.
    pub line: Line2,
    /// Indices into the input of the points within the threshold.
    pub inliers: Vec<usize>,
}

/// RANSAC for one line: `iterations` random pairs, inlier band `threshold`
/// metres, deterministic from `seed`; the best model is refitted by TLS.
pub fn ransac_line(points: &[P2], threshold: f64, iterations: usize, seed: u64) -> Option<RansacLine> {
    if points.len() < 2 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(usize, Line2)> = None;
    for _ in 0..iterations {
        let i = rng.random_range(0..points.len());
        let j = rng.random_range(0..points.len());
        let d = points[j] - points[i];
        let len = d.norm();
        if len < 1e-9 {
            continue;
        }
        let line = Line2 { point: points[i], dir: d / len };
        let count = points.iter().filter(|p| line.distance(p) < threshold).count();
        if best.as_ref().is_none_or(|(c, _)| count > *c) {
            best = Some((count, line));
        }
    }
    let (_, mut line) = best?;
    let mut inliers = Vec::new();
    // Two refits: the first TLS line is a better centre for the final band.
    for _ in 0..2 {
        inliers = (0..points.len()).filter(|&k| line.distance(&points[k]) < threshold).collect();
        let pts: Vec<P2> = inliers.iter().map(|&k| points[k]).collect();
        line = Line2::fit(&pts).unwrap_or(line);
    }
    Some(RansacLine { line, inliers })
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, no repeated end.
pub fn convex_hull(points: &[P2]) -> Vec<P2> {
    let mut pts: Vec<P2> = points.to_vec();
    pts.sort_unstable_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: &P2, a: &P2, b: &P2| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let mut hull: Vec<P2> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &P2>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for p in iter {
            while hull.len() >= start + 2 && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull
}

/// An oriented rectangle: centre, the angle of its first axis, and half extents
/// along the first and second axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect2 {
    /// Centre, metres.
    pub center: P2,
    /// Angle of the first axis from `+x`, radians.
    pub angle_rad: f64,
    /// Half extent along the first axis and along the second, metres.
    pub half: [f64; 2],
}

impl Rect2 {
    /// Unit first and second axes.
    pub fn axes(&self) -> (P2, P2) {
        let a = P2::new(self.angle_rad.cos(), self.angle_rad.sin());
        (a, P2::new(-a.y, a.x))
    }

    /// The four corners, counter-clockwise.
    pub fn corners(&self) -> [P2; 4] {
        let (a, b) = self.axes();
        let (ha, hb) = (a * self.half[0], b * self.half[1]);
        [self.center + ha + hb, self.center - ha + hb, self.center - ha - hb, self.center + ha - hb]
    }

    /// Area, square metres.
    pub fn area(&self) -> f64 {
        4.0 * self.half[0] * self.half[1]
    }

    /// The same rectangle described with its long side as the first axis.
    pub fn long_first(self) -> Rect2 {
        if self.half[0] >= self.half[1] {
            self
        } else {
            Rect2 {
                center: self.center,
                angle_rad: self.angle_rad + std::f64::consts::FRAC_PI_2,
                half: [self.half[1], self.half[0]],
            }
        }
    }

    /// Side `s` (0: +first axis, 1: +second, 2: −first, 3: −second) as a line.
    pub fn side(&self, s: usize) -> Line2 {
        let (a, b) = self.axes();
        let (normal, along, h) = match s % 4 {
            0 => (a, b, self.half[0]),
            1 => (b, -a, self.half[1]),
            2 => (-a, -b, self.half[0]),
            _ => (-b, a, self.half[1]),
        };
        Line2 { point: self.center + normal * h, dir: along }
    }
}

/// The leftmost and rightmost point of each of about `sqrt(n)`·4 horizontal
/// bands: every other point lies on the segment between its band's two, so
/// these have the same convex hull as all points, at a fraction of the sort.
fn row_extremes(points: &[P2]) -> Vec<P2> {
    if points.len() < 64 {
        return points.to_vec();
    }
    let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
    let bands = ((points.len() as f64).sqrt() * 4.0) as usize;
    let scale = (bands as f64 - 1.0) / (hi - lo).max(1e-12);
    // Each band's extreme x and the index of the point holding it (the first
    // such point, as a strict comparison keeps); empty bands stay at ±∞.
    let mut left = vec![(f64::INFINITY, 0u32); bands];
    let mut right = vec![(f64::NEG_INFINITY, 0u32); bands];
    for (i, p) in points.iter().enumerate() {
        let b = ((p.y - lo) * scale) as usize;
        if p.x < left[b].0 {
            left[b] = (p.x, i as u32);
        }
        if p.x > right[b].0 {
            right[b] = (p.x, i as u32);
        }
    }
    left.iter()
        .zip(&right)
        .filter(|(l, _)| l.0.is_finite())
        .flat_map(|(l, r)| [points[l.1 as usize], points[r.1 as usize]])
        .collect()
}

/// The minimum-area rectangle enclosing `points` (rotating calipers over the
/// hull's edges), `None` for fewer than three non-collinear points.
pub fn min_area_rect(points: &[P2]) -> Option<Rect2> {
    let hull = convex_hull(&row_extremes(points));
    if hull.len() < 3 {
        return None;
    }
    let mut best: Option<Rect2> = None;
    for i in 0..hull.len() {
        let e = hull[(i + 1) % hull.len()] - hull[i];
        let len = e.norm();
        if len < 1e-12 {
            continue;
        }
        let a = e / len;
        let b = P2::new(-a.y, a.x);
        let (mut amin, mut amax, mut bmin, mut bmax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for p in &hull {
            let (s, t) = (p.dot(&a), p.dot(&b));
            amin = amin.min(s);
            amax = amax.max(s);
            bmin = bmin.min(t);
            bmax = bmax.max(t);
        }
        let rect = Rect2 {
            center: a * (amin + amax) / 2.0 + b * (bmin + bmax) / 2.0,
            angle_rad: a.y.atan2(a.x),
            half: [(amax - amin) / 2.0, (bmax - bmin) / 2.0],
        };
        if best.as_ref().is_none_or(|r| rect.area() < r.area()) {
            best = Some(rect);
        }
    }
    best
}

/// The first axis `a` shared by the four sides of a rectangle, fitted to
/// points known to lie on them (`sides[s]` on side `s` of [`Rect2::side`]'s
/// numbering; a side may be empty), with each side's mean offset along its
/// normal (`None` for an empty side).
///
/// With offsets eliminated the cost is `aᵀ(S₀₂ + R₉₀ᵀ S₁₃ R₉₀)a` for the first
/// axis `a`, so `a` is the smallest eigenvector of that 2×2 matrix: parallel
/// sides and perpendicular corners are enforced, not averaged afterwards.
/// `None` when no side has two points.
pub fn fit_shared_orientation(sides: &[Vec<P2>; 4], near_angle_rad: f64) -> Option<(P2, [Option<f64>; 4])> {
    let scatter = |pts: &[P2]| -> Matrix2<f64> {
        if pts.is_empty() {
            return Matrix2::zeros();
        }
        let m = pts.iter().sum::<P2>() / pts.len() as f64;
        pts.iter().map(|p| (p - m) * (p - m).transpose()).sum()
    };
    if sides.iter().all(|s| s.len() < 2) {
        return None;
    }
    let rot = Matrix2::new(0.0, -1.0, 1.0, 0.0);
    // Sides 0 and 2 have normal a; sides 1 and 3 have normal b = R₉₀ a.
    let s_a = scatter(&sides[0]) + scatter(&sides[2]);
    let s_b = scatter(&sides[1]) + scatter(&sides[3]);
    let m = s_a + rot.transpose() * s_b * rot;
    let eig = m.symmetric_eigen();
    let imin = if eig.eigenvalues[0] <= eig.eigenvalues[1] { 0 } else { 1 };
    let mut a: P2 = eig.eigenvectors.column(imin).into_owned();
    if a.dot(&P2::new(near_angle_rad.cos(), near_angle_rad.sin())) < 0.0 {
        a = -a;
    }
    let b = rot * a;
    let offsets = std::array::from_fn(|s| {
        let n = match s {
            0 => a,
            1 => b,
            2 => -a,
            _ => -b,
        };
        let pts = &sides[s];
        (!pts.is_empty()).then(|| pts.iter().map(|p| p.dot(&n)).sum::<f64>() / pts.len() as f64)
    });
    Some((a, offsets))
}

/// The rectangle with first axis `a` whose sides lie at `offsets` along their
/// outward normals (`a`, `b`, `−a`, `−b`).
pub fn rect_from_offsets(a: P2, offsets: [f64; 4]) -> Rect2 {
    let b = P2::new(-a.y, a.x);
    let [o0, o1, o2, o3] = offsets;
    Rect2 {
        center: a * (o0 - o2) / 2.0 + b * (o1 - o3) / 2.0,
        angle_rad: a.y.atan2(a.x),
        half: [(o0 + o2) / 2.0, (o1 + o3) / 2.0],
    }
}

/// Fits a rectangle to points on all four of its sides ([`fit_shared_orientation`]
/// then [`rect_from_offsets`]); `None` when a side has no point.
pub fn fit_rect_sides(sides: &[Vec<P2>; 4], near_angle_rad: f64) -> Option<Rect2> {
    let (a, o) = fit_shared_orientation(sides, near_angle_rad)?;
    Some(rect_from_offsets(a, [o[0]?, o[1]?, o[2]?, o[3]?]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rect_outline(r: &Rect2, per_side: usize) -> [Vec<P2>; 4] {
        std::array::from_fn(|s| {
            let line = r.side(s);
            let h = if s % 2 == 0 { r.half[1] } else { r.half[0] };
            (0..per_side).map(|k| line.point + line.dir * (-h + 2.0 * h * (k as f64 + 0.5) / per_side as f64)).collect()
        })
    }

    #[test]
    fn min_area_rect_of_a_rotated_rectangle() {
        let truth = Rect2 { center: P2::new(0.3, -0.1), angle_rad: 0.4, half: [0.2, 0.1] };
        let pts: Vec<P2> = rect_outline(&truth, 20).concat();
        let r = min_area_rect(&pts).unwrap().long_first();
        assert!((r.center - truth.center).norm() < 1e-9);
        assert!((r.half[0] - 0.2).abs() < 1e-9 && (r.half[1] - 0.1).abs() < 1e-9);
        let d = crate::geometry::angle_diff_deg(r.angle_rad.to_degrees(), 0.4f64.to_degrees(), 180.0);
        assert!(d < 1e-6, "{d}");
    }

    #[test]
    fn fit_rect_sides_recovers_the_rectangle_exactly() {
        let truth = Rect2 { center: P2::new(-0.05, 0.2), angle_rad: -1.1, half: [0.3, 0.12] };
        let sides = rect_outline(&truth, 15);
        let r = fit_rect_sides(&sides, truth.angle_rad).unwrap();
        assert!((r.center - truth.center).norm() < 1e-9);
        assert!((r.angle_rad - truth.angle_rad).abs() < 1e-9);
        assert!((r.half[0] - 0.3).abs() < 1e-9 && (r.half[1] - 0.12).abs() < 1e-9);
    }

    #[test]
    fn ransac_line_ignores_outliers() {
        let mut pts: Vec<P2> = (0..50).map(|i| P2::new(i as f64 * 0.01, 0.5 * i as f64 * 0.01 + 0.1)).collect();
        pts.extend((0..20).map(|i| P2::new(0.1 + i as f64 * 0.013, -0.3)));
        let r = ransac_line(&pts, 0.002, 200, 7).unwrap();
        assert_eq!(r.inliers.len(), 50);
        assert!((r.line.dir.y / r.line.dir.x - 0.5).abs() < 1e-9);
    }

    #[test]
    fn hull_of_a_square_with_interior_points() {
        let mut pts = vec![P2::new(0.0, 0.0), P2::new(1.0, 0.0), P2::new(1.0, 1.0), P2::new(0.0, 1.0)];
        pts.push(P2::new(0.5, 0.5));
        pts.push(P2::new(0.5, 0.0));
        assert_eq!(convex_hull(&pts).len(), 4);
    }
}
