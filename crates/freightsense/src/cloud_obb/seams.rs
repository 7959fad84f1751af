//! Touching boxes: one cluster of a pallet layer's cartons, or of boxes side
//! by side, cut into one piece per box along the seams between them.
//!
//! Cartons that touch leave no gap for the neighbourhood graph to break at,
//! but their seams still show: the folded board's rounded edges and any gap
//! make a groove between two tops of one height and a dark line in the
//! colours, and tops of different heights meet in a step. Across each
//! candidate direction (the cluster's footprint axes, up to 3° either way)
//! the inner points' mean height and grey level are profiled in strips a
//! third of the point spacing wide; a seam is a strip whose groove or dark
//! line stands far out of the profile's own spread, or a step between two
//! level tops, and it must show along three of the four segments of its
//! line. The best seam cuts the piece in two and each side is searched
//! again, so a grid's seams and a brick pattern's (rows first, then the
//! cartons of each row) are found alike. A piece narrower than the smallest
//! box is never cut off.
//!
//! Not on by default ([`crate::cloud_obb::boxfit::BoxParams::seams`]): on the
//! development split of touching scenes it separates a third of the cartons
//! (docs/BENCHMARKS.md), far from what a user needs.

use crate::cloud_obb::boxfit::chamfer_distance;
use crate::geometry::rect::{P2, min_area_rect};

/// What counts as a seam between touching boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct SeamParams {
    /// Narrowest piece a cut may leave on either side, metres.
    pub min_side_m: f64,
    /// Least height step between two boxes' tops, metres.
    pub min_step_m: f64,
    /// Least dip of a groove below the tops beside it, metres.
    pub min_dip_m: f64,
    /// Least darkening of a seam's line in the colours, as a fraction of the
    /// grey level beside it.
    pub min_dark: f64,
    /// How far a seam must stand out of its profile, in robust standard
    /// deviations: a step of the step profile, a groove's and a dark line's
    /// scores (added) of theirs; the depth alone counts at twice this.
    pub min_dip_score: f64,
    /// Most pieces one cluster is cut into.
    pub max_pieces: usize,
}

impl Default for SeamParams {
    fn default() -> Self {
        SeamParams {
            min_side_m: 0.08,
            min_step_m: 0.012,
            min_dip_m: 0.0015,
            min_dark: 0.05,
            min_dip_score: 4.0,
            max_pieces: 32,
        }
    }
}

/// Why a cut was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeamKind {
    /// A groove between tops of one height.
    Groove,
    /// A step between tops of different heights.
    Step,
}

/// One straight cut: the points of `piece` with `normal · xy > offset` go to
/// the new piece `new_piece`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seam {
    /// The piece cut.
    pub piece: usize,
    /// Unit normal of the cut line on the platform.
    pub normal: [f64; 2],
    /// The line's offset along the normal, metres.
    pub offset_m: f64,
    /// The piece made.
    pub new_piece: usize,
    /// Groove or step.
    pub kind: SeamKind,
    /// Groove: the dip's score; step: the step, metres.
    pub strength: f64,
}

/// The cuts of one cluster and each point's piece.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Split {
    /// The cuts, in the order made.
    pub seams: Vec<Seam>,
    /// The piece of each point (0 when nothing was cut).
    pub piece_of: Vec<u32>,
    /// How many pieces.
    pub pieces: usize,
}

impl Split {
    /// The point indices of each piece.
    pub fn members(&self) -> Vec<Vec<u32>> {
        let mut out = vec![Vec::new(); self.pieces];
        for (i, &p) in self.piece_of.iter().enumerate() {
            out[p as usize].push(i as u32);
        }
        out
    }
}

/// A cluster's points as the seam search reads them, and which of them lie
/// far enough inside the cluster to judge: its outline (side faces, flying
/// pixels, fattened edges) lies lower than the tops.
struct Cluster<'a> {
    points: &'a [[f32; 3]],
    grey: Option<&'a [f32]>,
    interior: Vec<bool>,
    spacing: f64,
}

/// The most cells a cluster's occupancy grid may have (a hostile file's
/// cluster spread over kilometres is not cut).
const MAX_CELLS: usize = 1 << 22;

impl<'a> Cluster<'a> {
    fn new(points: &'a [[f32; 3]], grey: Option<&'a [f32]>, spacing: f64) -> Option<Cluster<'a>> {
        // Cells of about two points, so that nearly every cell inside a top
        // holds one wherever the pixel lattice falls.
        let cell = (1.5 * spacing).max(0.003);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points {
            let (x, y) = (p[0] as f64, p[1] as f64);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        let w = ((x1 - x0) / cell) as usize + 1;
        let h = ((y1 - y0) / cell) as usize + 1;
        if !(x1 - x0).is_finite() || w.saturating_mul(h) > MAX_CELLS {
            return None;
        }
        let cell_of: Vec<usize> = points
            .iter()
            .map(|p| ((p[1] as f64 - y0) / cell) as usize * w + ((p[0] as f64 - x0) / cell) as usize)
            .collect();
        let mut occupied = vec![false; w * h];
        for &c in &cell_of {
            occupied[c] = true;
        }
        // Dropouts inside a top (1–5 % of a real camera's pixels) do not
        // make an outline: an empty cell with five occupied neighbours counts.
        let filled: Vec<bool> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as isize, (i / w) as isize);
                occupied[i]
                    || NEIGHBOURS
                        .iter()
                        .filter(|(dx, dy)| {
                            let (nx, ny) = (x + dx, y + dy);
                            nx >= 0
                                && ny >= 0
                                && (nx as usize) < w
                                && (ny as usize) < h
                                && occupied[ny as usize * w + nx as usize]
                        })
                        .count()
                        >= 5
            })
            .collect();
        let r = ((0.02 / cell).ceil() as usize).max(2);
        let dist = chamfer_distance(&filled, w, h);
        let interior = cell_of.iter().map(|&c| dist[c] as usize > 3 * r).collect();
        let grey = grey.filter(|g| g.len() == points.len());
        Some(Cluster { points, grey, interior, spacing })
    }
}

const NEIGHBOURS: [(isize, isize); 8] = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)];

/// Cuts the cluster `points` (platform frame, metres; `grey` their grey
/// levels when the cloud has colours; `spacing` the cloud's point spacing
/// near it) along the seams between touching boxes.
pub fn split_touching(points: &[[f32; 3]], grey: Option<&[f32]>, spacing: f64, params: &SeamParams) -> Split {
    let whole = Split { seams: Vec::new(), piece_of: vec![0; points.len()], pieces: 1 };
    let Some(cluster) = Cluster::new(points, grey, spacing) else { return whole };
    let flat: Vec<P2> = points.iter().map(|p| P2::new(p[0] as f64, p[1] as f64)).collect();
    let Some(rect) = min_area_rect(&flat) else { return whole };
    // Too short to hold two boxes side by side.
    if rect.half[0].max(rect.half[1]) < params.min_side_m {
        return whole;
    }
    let mut piece_of = vec![0u32; points.len()];
    let mut seams: Vec<Seam> = Vec::new();
    let mut pieces = 1usize;
    let mut todo = vec![0usize];
    while let Some(piece) = todo.pop() {
        if pieces >= params.max_pieces {
            break;
        }
        let Some(seam) = best_seam(&cluster, &piece_of, piece, rect.angle_rad, params) else { continue };
        let seam = Seam { new_piece: pieces, ..seam };
        for (k, p) in points.iter().enumerate() {
            if piece_of[k] as usize == piece && side(&seam, [p[0] as f64, p[1] as f64]) {
                piece_of[k] = pieces as u32;
            }
        }
        seams.push(seam);
        todo.push(piece);
        todo.push(pieces);
        pieces += 1;
    }
    if seams.is_empty() {
        return whole;
    }
    Split { seams, piece_of, pieces }
}

/// 1.4826 × the median absolute deviation: the standard deviation of the
/// values' normal part, whatever their outliers (0 for none).
fn robust_spread(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.len() / 2;
    let median = *v.select_nth_unstable_by(m, f64::total_cmp).1;
    let mut dev: Vec<f64> = v.iter().map(|x| (x - median).abs()).collect();
    1.4826 * *dev.select_nth_unstable_by(m, f64::total_cmp).1
}

fn side(s: &Seam, xy: [f64; 2]) -> bool {
    s.normal[0] * xy[0] + s.normal[1] * xy[1] > s.offset_m
}

/// The strongest seam across `piece`: over the directions of the footprint's
/// axes and a few degrees either way, a step first, else the groove with
/// the highest score.
fn best_seam(cluster: &Cluster, piece_of: &[u32], piece: usize, axis: f64, params: &SeamParams) -> Option<Seam> {
    let mut best: Option<Seam> = None;
    let better = |s: &Seam, b: &Option<Seam>| match b {
        None => true,
        Some(b) => (s.kind == SeamKind::Step, s.strength) > (b.kind == SeamKind::Step, b.strength),
    };
    for quarter in [0.0, std::f64::consts::FRAC_PI_2] {
        for step in -6..=6 {
            let angle = axis + quarter + (0.5 * step as f64).to_radians();
            let normal = [angle.cos(), angle.sin()];
            if let Some(s) = seam_across(cluster, piece_of, piece, normal, params)
                && better(&s, &best)
            {
                best = Some(s);
            }
        }
    }
    best
}

/// Segments along a seam's line that must each show it: a true seam runs
/// straight across the piece, a patch of noise or print does not.
const SEGMENTS: usize = 4;

/// The profiles of one piece across one direction: per strip along the
/// normal and per segment along the line, the sums of its inner points'
/// heights and grey levels and their count.
struct Profile {
    lo: f64,
    bin: f64,
    n: usize,
    height: Vec<[f64; SEGMENTS]>,
    shade: Vec<[f64; SEGMENTS]>,
    count: Vec<[u32; SEGMENTS]>,
    valid: Vec<bool>,
}

/// Which segments a sum takes: one, or all.
#[derive(Clone, Copy)]
enum Along {
    All,
    Segment(usize),
}

impl Profile {
    fn new(cluster: &Cluster, piece_of: &[u32], piece: usize, normal: [f64; 2], min_side: f64) -> Option<Profile> {
        let pts = cluster.points;
        let u_of = |p: &[f32; 3]| normal[0] * p[0] as f64 + normal[1] * p[1] as f64;
        let v_of = |p: &[f32; 3]| -normal[1] * p[0] as f64 + normal[0] * p[1] as f64;
        let (mut lo, mut hi, mut vlo, mut vhi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (k, p) in pts.iter().enumerate() {
            if piece_of[k] as usize == piece && cluster.interior[k] {
                let (u, v) = (u_of(p), v_of(p));
                lo = lo.min(u);
                hi = hi.max(u);
                vlo = vlo.min(v);
                vhi = vhi.max(v);
            }
        }
        // The inner points lie 2 cm inside the outline.
        if (hi - lo).is_nan() || hi - lo + 0.04 < 2.0 * min_side {
            return None;
        }
        let bin = (cluster.spacing / 3.0).clamp(0.002, 0.006);
        let n = ((hi - lo) / bin) as usize + 1;
        let seg_len = ((vhi - vlo) / SEGMENTS as f64).max(1e-6);
        let mut prof = Profile {
            lo,
            bin,
            n,
            height: vec![[0.0; SEGMENTS]; n],
            shade: vec![[0.0; SEGMENTS]; n],
            count: vec![[0; SEGMENTS]; n],
            valid: Vec::new(),
        };
        for (k, p) in pts.iter().enumerate() {
            if cluster.interior[k] && piece_of[k] as usize == piece {
                let b = (((u_of(p) - lo) / bin) as usize).min(n - 1);
                let s = (((v_of(p) - vlo) / seg_len) as usize).min(SEGMENTS - 1);
                prof.height[b][s] += p[2] as f64;
                if let Some(g) = cluster.grey {
                    prof.shade[b][s] += g[k] as f64;
                }
                prof.count[b][s] += 1;
            }
        }
        let totals: Vec<u32> = prof.count.iter().map(|c| c.iter().sum()).collect();
        let mut nonzero: Vec<u32> = totals.iter().copied().filter(|&c| c > 0).collect();
        if nonzero.len() < 8 {
            return None;
        }
        let mid = nonzero.len() / 2;
        let typical = *nonzero.select_nth_unstable(mid).1;
        let min_count = (typical / 3).max(3);
        prof.valid = totals.iter().map(|&c| c >= min_count).collect();
        Some(prof)
    }

    /// The mean of `v` over the valid strips of `range`, along `along`.
    fn mean(&self, v: &[[f64; SEGMENTS]], range: std::ops::Range<usize>, along: Along) -> Option<f64> {
        let (mut s, mut c) = (0.0, 0u32);
        for b in range.filter(|&b| b < self.n && self.valid[b]) {
            match along {
                Along::All => {
                    s += v[b].iter().sum::<f64>();
                    c += self.count[b].iter().sum::<u32>();
                }
                Along::Segment(k) => {
                    s += v[b][k];
                    c += self.count[b][k];
                }
            }
        }
        (c > 0).then(|| s / c as f64)
    }

    fn at(&self, b: usize) -> f64 {
        self.lo + (b as f64 + 0.5) * self.bin
    }
}

/// The best seam across `piece` perpendicular to `normal`, from the
/// profiles along the normal of its inner points' mean height and grey
/// level, in strips a third of the point spacing wide (the points of a
/// long strip fall all over the pixel lattice, so a groove narrower than
/// the spacing still shows); a seam must show in 3 of the 4 segments of
/// its line.
fn seam_across(
    cluster: &Cluster,
    piece_of: &[u32],
    piece: usize,
    normal: [f64; 2],
    params: &SeamParams,
) -> Option<Seam> {
    let prof = Profile::new(cluster, piece_of, piece, normal, params.min_side_m)?;
    let (n, bin) = (prof.n, prof.bin);
    // Cuts only where both sides keep the smallest box (the inner points
    // start 2 cm inside the outline).
    let margin = ((params.min_side_m - 0.02).max(0.02) / bin).ceil() as usize;
    let allowed = |b: usize| b >= margin && b + margin < n && prof.valid[b];
    // Windows of 2 cm, a centimetre off the seam (where flying pixels,
    // side faces and rounded edges are); the seam itself 8 mm wide.
    let k = ((0.02 / bin).ceil() as usize).max(2);
    let near = ((0.01 / bin).ceil() as usize).max(2);
    let half = ((0.004 / bin).round() as usize).max(1);
    let windows = |b: usize| -> Option<(std::ops::Range<usize>, std::ops::Range<usize>)> {
        Some((b.checked_sub(near + k)?..b - near, b + near + 1..b + near + 1 + k))
    };
    // A step: two level tops either side, as different as two boxes' and
    // far out of the profile of such differences (noise, crowned tops);
    // each side level within half the step over its 2 cm, so that a top
    // beside a side face or a slope is none.
    let level = |r: std::ops::Range<usize>, along: Along| -> Option<f64> {
        let m = (r.start + r.end) / 2;
        let (x, y) = (prof.mean(&prof.height, r.start..m, along)?, prof.mean(&prof.height, m..r.end, along)?);
        Some((x + y) / 2.0).filter(|_| (x - y).abs() < params.min_step_m / 2.0)
    };
    let step_at = |b: usize, along: Along| -> Option<f64> {
        let (l, r) = windows(b)?;
        Some(level(r, along)? - level(l, along)?)
    };
    let steps: Vec<Option<f64>> = (0..n).map(|b| step_at(b, Along::All)).collect();
    let step_spread = robust_spread(steps.iter().flatten().map(|d| d.abs()).collect());
    let shows = |seg_ok: &dyn Fn(usize) -> Option<bool>| -> bool {
        let votes: Vec<bool> = (0..SEGMENTS).filter_map(seg_ok).collect();
        votes.len() >= SEGMENTS - 1 && votes.iter().filter(|v| **v).count() >= SEGMENTS - 1
    };
    let mut step_candidates: Vec<(usize, f64)> = (0..n)
        .filter(|&b| allowed(b))
        .filter_map(|b| Some((b, steps[b]?)))
        .filter(|&(_, d)| d.abs() >= params.min_step_m && d.abs() >= params.min_dip_score * step_spread)
        .collect();
    step_candidates.sort_by(|a, c| c.1.abs().total_cmp(&a.1.abs()));
    for &(b, d) in step_candidates.iter().take(8) {
        if shows(&|s| step_at(b, Along::Segment(s)).map(|e| e * d.signum() >= 0.5 * d.abs())) {
            let seam =
                Seam { piece, normal, offset_m: prof.at(b), new_piece: 0, kind: SeamKind::Step, strength: d.abs() };
            return Some(seam);
        }
    }
    // A groove, or a dark line between two tops in the colours: how far the
    // mean over the seam's width lies below the windows either side (the
    // lower one, so that a step is neither), taken in each segment of the
    // line and the second weakest kept (a seam runs across the piece; print,
    // tape and noise do not line up along it); then in robust standard
    // deviations of that profile. The two cues' scores add where both are known.
    // The lower window's mean beside the seam, and the mean over its width.
    let top_hat = |v: &[[f64; SEGMENTS]], b: usize, along: Along| -> Option<(f64, f64)> {
        if !prof.valid[b] || b < half {
            return None;
        }
        let (l, r) = windows(b)?;
        let here = prof.mean(v, b - half..b + half + 1, along)?;
        Some((prof.mean(v, l, along)?.min(prof.mean(v, r, along)?), here))
    };
    let along_line = |v: &[[f64; SEGMENTS]], b: usize, relative: bool| -> Option<f64> {
        let mut d: Vec<f64> = (0..SEGMENTS)
            .filter_map(|s| {
                let (around, here) = top_hat(v, b, Along::Segment(s))?;
                // Grey levels as a fraction of the level around: a seam's
                // shadow darkens a dim top as much as a bright one.
                if relative {
                    return (around > 1.0).then(|| (around - here) / around);
                }
                Some(around - here)
            })
            .collect();
        if d.len() < SEGMENTS - 1 {
            return None;
        }
        d.sort_by(f64::total_cmp);
        Some(if d.len() == SEGMENTS { d[1] } else { d[0] })
    };
    // A seam's score: how far out of the profile it stands (robust σ), where
    // it is at least `least` deep along the line.
    let scored = |v: &[[f64; SEGMENTS]], least: f64, relative: bool| -> Option<Vec<f64>> {
        let depth: Vec<Option<f64>> = (0..n).map(|b| along_line(v, b, relative)).collect();
        let mut vals: Vec<f64> = depth.iter().flatten().copied().collect();
        if vals.len() < 8 {
            return None;
        }
        let m = vals.len() / 2;
        let median = *vals.select_nth_unstable_by(m, f64::total_cmp).1;
        let spread = robust_spread(vals) + 1e-9;
        Some(
            depth
                .iter()
                .map(|d| d.map_or(0.0, |d| if d >= least { ((d - median) / spread).max(0.0) } else { 0.0 }))
                .collect(),
        )
    };
    let by_height = scored(&prof.height, params.min_dip_m, false)?;
    let by_shade = match cluster.grey {
        Some(_) => scored(&prof.shade, params.min_dark, true)?,
        None => vec![0.0; n],
    };
    let (b, score) =
        (0..n).filter(|&b| allowed(b)).map(|b| (b, by_height[b] + by_shade[b])).max_by(|a, c| a.1.total_cmp(&c.1))?;
    // The depth alone is trusted only far above the threshold: on single
    // boxes its noise (5–10 mm a point at 1–1.7 m) lines up by chance.
    let trusted = by_shade[b] >= params.min_dip_score / 2.0 || by_height[b] >= 2.0 * params.min_dip_score;
    (score >= params.min_dip_score && trusted).then_some(Seam {
        piece,
        normal,
        offset_m: prof.at(b),
        new_piece: 0,
        kind: SeamKind::Groove,
        strength: score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lattice of points 5 mm apart over `boxes` (x0, x1, y0, y1, top
    /// height), each top's edges rounded by `round` m.
    fn tops(boxes: &[(f64, f64, f64, f64, f64)], round: f64) -> Vec<[f32; 3]> {
        let mut out = Vec::new();
        for &(x0, x1, y0, y1, z) in boxes {
            let mut x = x0 + 0.0025;
            while x < x1 {
                let mut y = y0 + 0.0025;
                while y < y1 {
                    let d = (x - x0).min(x1 - x).min(y - y0).min(y1 - y);
                    let drop = if d < round { round - (round * round - (round - d).powi(2)).sqrt() } else { 0.0 };
                    // ±1 mm of deterministic noise: a real top is never flat.
                    let noise = 0.001 * ((out.len() as f64 * 12.9898).sin() * 43758.5453).fract();
                    out.push([x as f32, y as f32, (z - drop + noise) as f32]);
                    y += 0.005;
                }
                x += 0.005;
            }
        }
        out
    }

    /// Each point's grey level: kraft (180 ± 4) darkened to 70 % at the
    /// rounded edge, within `round` of the nearest box side.
    fn shades(pts: &[[f32; 3]], boxes: &[(f64, f64, f64, f64, f64)], round: f64) -> Vec<f32> {
        pts.iter()
            .enumerate()
            .map(|(k, p)| {
                let (x, y) = (p[0] as f64, p[1] as f64);
                let d = boxes
                    .iter()
                    .filter(|b| x >= b.0 && x <= b.1 && y >= b.2 && y <= b.3)
                    .map(|b| (x - b.0).min(b.1 - x).min(y - b.2).min(b.3 - y))
                    .fold(f64::INFINITY, f64::min);
                let grain = 4.0 * ((k as f64 * 78.233).sin() * 12345.678).fract();
                let shade = if d < round { 0.7 + 0.3 * d / round } else { 1.0 };
                ((180.0 + grain) * shade) as f32
            })
            .collect()
    }

    #[test]
    fn a_grid_of_touching_cartons_is_cut_at_its_seams_and_one_box_is_not() {
        // 3 × 2 cartons 0.3 × 0.2 m, no gap, edges rounded by 5 mm: too
        // shallow a groove for the depth at 5 mm spacing, seen in the colours.
        let mut boxes = Vec::new();
        for i in 0..3 {
            for j in 0..2 {
                let (x, y) = (i as f64 * 0.3, j as f64 * 0.2);
                boxes.push((x, x + 0.3, y, y + 0.2, 0.25));
            }
        }
        let pts = tops(&boxes, 0.005);
        let grey = shades(&pts, &boxes, 0.005);
        assert_eq!(split_touching(&pts, None, 0.005, &SeamParams::default()).pieces, 1);
        let split = split_touching(&pts, Some(&grey), 0.005, &SeamParams::default());
        assert_eq!(split.pieces, 6, "{:?}", split.seams);
        for m in split.members() {
            assert!((m.len() as f64 - pts.len() as f64 / 6.0).abs() < 0.05 * pts.len() as f64 / 6.0, "{}", m.len());
        }
        let one = [(0.0, 0.6, 0.0, 0.4, 0.25)];
        let pts = tops(&one, 0.005);
        assert_eq!(split_touching(&pts, Some(&shades(&pts, &one, 0.005)), 0.005, &SeamParams::default()).pieces, 1);
    }

    #[test]
    fn tops_of_different_heights_are_cut_at_the_step() {
        let pts = tops(&[(0.0, 0.3, 0.0, 0.2, 0.25), (0.3, 0.5, 0.0, 0.2, 0.18)], 0.002);
        let split = split_touching(&pts, None, 0.005, &SeamParams::default());
        assert_eq!(split.pieces, 2);
        assert_eq!(split.seams[0].kind, SeamKind::Step);
        assert!((split.seams[0].offset_m.abs() - 0.3).abs() < 0.01, "{:?}", split.seams[0]);
    }
}
