//! Touching boxes: one cluster of a pallet layer's cartons, or of boxes side
//! by side, cut into one piece per box along the seams between them.
//!
//! Cartons that touch leave no gap for the neighbourhood graph to break at,
//! but their seams still show in depth: the folded board's rounded edges and
//! any gap make a groove between two tops of one height, and tops of
//! different heights meet in a step. The cluster's heights are binned on a
//! grid; a closing (the local upper envelope) less the heights gives each
//! cell's dip below its surroundings. Straight seams are then found as
//! profiles: across each candidate direction (the cluster's footprint axes,
//! a few degrees either way) the cells' mean dip and mean height per strip;
//! a seam is a strip whose dip stands far out of the profile's own spread,
//! or a step in the mean height. The best seam cuts the piece in two and
//! each side is searched again, so a grid's seams and a brick pattern's
//! (rows first, then the cartons of each row) are found alike. A piece
//! narrower than the smallest box is never cut off, and a single box, whose
//! top has neither, stays whole.

use crate::cloud_obb::boxfit::chamfer_distance;
use crate::geometry::rect::{P2, min_area_rect};

/// What counts as a seam between touching boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct SeamParams {
    /// Narrowest piece a cut may leave on either side, metres.
    pub min_side_m: f64,
    /// Least height step between two boxes' tops, metres.
    pub min_step_m: f64,
    /// Least mean dip of a groove below the tops around it, metres.
    pub min_dip_m: f64,
    /// Least mean darkening of a seam's line in the colours, grey levels.
    pub min_dark: f64,
    /// How far a groove's mean dip must stand out of the profile, in robust
    /// standard deviations of the profile's strips.
    pub min_dip_score: f64,
    /// Most pieces one cluster is cut into.
    pub max_pieces: usize,
}

impl Default for SeamParams {
    fn default() -> Self {
        SeamParams {
            min_side_m: 0.08,
            min_step_m: 0.012,
            min_dip_m: 0.0004,
            min_dark: 4.0,
            min_dip_score: 6.0,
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

/// The best seam across `piece` perpendicular to `normal`, from the
/// profiles along the normal of its inner points' mean height and grey
/// level, in strips a third of the point spacing wide (the points of a
/// long strip fall all over the pixel lattice, so a groove narrower than
/// the spacing still shows).
fn seam_across(
    cluster: &Cluster,
    piece_of: &[u32],
    piece: usize,
    normal: [f64; 2],
    params: &SeamParams,
) -> Option<Seam> {
    let pts = cluster.points;
    let u_of = |p: &[f32; 3]| normal[0] * p[0] as f64 + normal[1] * p[1] as f64;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (k, p) in pts.iter().enumerate() {
        if piece_of[k] as usize == piece {
            let u = u_of(p);
            lo = lo.min(u);
            hi = hi.max(u);
        }
    }
    if (hi - lo).is_nan() || hi - lo < 2.0 * params.min_side_m {
        return None;
    }
    let bin = (cluster.spacing / 3.0).clamp(0.002, 0.006);
    let n = ((hi - lo) / bin) as usize + 1;
    let (mut shade, mut height, mut count) = (vec![0.0; n], vec![0.0; n], vec![0u32; n]);
    for (k, p) in pts.iter().enumerate() {
        if cluster.interior[k] && piece_of[k] as usize == piece {
            let b = (((u_of(p) - lo) / bin) as usize).min(n - 1);
            height[b] += p[2] as f64;
            if let Some(g) = cluster.grey {
                shade[b] += g[k] as f64;
            }
            count[b] += 1;
        }
    }
    let mut counts: Vec<u32> = count.iter().copied().filter(|&c| c > 0).collect();
    if counts.len() < 8 {
        return None;
    }
    let mid = counts.len() / 2;
    let typical = *counts.select_nth_unstable(mid).1;
    let min_count = (typical / 3).max(3);
    let valid: Vec<bool> = count.iter().map(|&c| c >= min_count).collect();
    // Cuts only where both sides keep the smallest box.
    let margin = (params.min_side_m / bin).ceil() as usize;
    let allowed = |b: usize| b >= margin && b + margin < n && valid[b];
    let at = |b: usize| lo + (b as f64 + 0.5) * bin;
    // The mean over 2 cm of strips.
    let k = ((0.02 / bin).ceil() as usize).max(2);
    let side_mean = |v: &[f64], range: std::ops::Range<usize>| -> Option<f64> {
        let (mut s, mut c) = (0.0, 0usize);
        for b in range.filter(|&b| valid[b]) {
            s += v[b];
            c += count[b] as usize;
        }
        (c > 0).then(|| s / c as f64)
    };
    // A step: two level tops, the mean height over 2 cm either side (past
    // the centimetre at the step, where flying pixels and side faces are)
    // as different as two boxes' and far out of the profile of such
    // differences (noise, crowned tops); each side level within half the
    // step over its 2 cm, so that a top beside a side face or a slope is none.
    let near = ((0.01 / bin).ceil() as usize).max(2);
    let level = |a: usize, b: usize| -> Option<f64> {
        let (a, b) = (a.min(n), b.min(n));
        let m = (a + b) / 2;
        let (x, y) = (side_mean(&height, a..m)?, side_mean(&height, m..b)?);
        Some((x + y) / 2.0).filter(|_| (x - y).abs() < params.min_step_m / 2.0)
    };
    let steps: Vec<Option<f64>> = (0..n)
        .map(|b| {
            let l = level(b.checked_sub(near + k)?, b - near)?;
            let r = level(b + near + 1, b + near + 1 + k)?;
            Some((r - l).abs())
        })
        .collect();
    let step_spread = robust_spread(steps.iter().flatten().copied().collect());
    let step = (0..n)
        .filter(|&b| allowed(b))
        .filter_map(|b| Some((b, steps[b]?)))
        .filter(|&(_, d)| d >= params.min_step_m && d >= params.min_dip_score * step_spread)
        .max_by(|a, c| a.1.total_cmp(&c.1));
    if let Some((b, d)) = step {
        return Some(Seam { piece, normal, offset_m: at(b), new_piece: 0, kind: SeamKind::Step, strength: d });
    }
    // A groove, or a dark line between two tops in the colours: how far the
    // mean over the seam's width lies below the 2 cm a centimetre off on
    // either side (the lower side, so that a step is neither), in robust
    // standard deviations of that profile; the two scores add where both
    // are known.
    // A seam is 4–20 mm wide (two rounded edges and a gap): 8 mm of strips.
    let half = ((0.004 / bin).round() as usize).max(1);
    let top_hat = |v: &[f64]| -> Vec<Option<f64>> {
        (0..n)
            .map(|b| {
                if !valid[b] || b < half || b + half >= n {
                    return None;
                }
                let here = side_mean(v, b - half..b + half + 1)?;
                let l = side_mean(v, b.saturating_sub(near + k)..b.saturating_sub(near))?;
                let r = side_mean(v, (b + near + 1).min(n)..(b + near + 1 + k).min(n))?;
                Some(l.min(r) - here)
            })
            .collect()
    };
    let scored = |depth: Vec<Option<f64>>, least: f64| -> Option<Vec<f64>> {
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
                .map(|d| d.map_or(0.0, |d| if d - median >= least { ((d - median) / spread).max(0.0) } else { 0.0 }))
                .collect(),
        )
    };
    let by_height = scored(top_hat(&height), params.min_dip_m)?;
    let by_shade = match cluster.grey {
        Some(_) => scored(top_hat(&shade), params.min_dark)?,
        None => vec![0.0; n],
    };
    let (b, score) =
        (0..n).filter(|&b| allowed(b)).map(|b| (b, by_height[b] + by_shade[b])).max_by(|a, c| a.1.total_cmp(&c.1))?;
    (score >= params.min_dip_score).then_some(Seam {
        piece,
        normal,
        offset_m: at(b),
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

    #[test]
    fn a_grid_of_touching_cartons_is_cut_at_its_seams_and_one_box_is_not() {
        // 3 × 2 cartons 0.3 × 0.2 m, no gap, edges rounded by 5 mm.
        let mut boxes = Vec::new();
        for i in 0..3 {
            for j in 0..2 {
                let (x, y) = (i as f64 * 0.3, j as f64 * 0.2);
                boxes.push((x, x + 0.3, y, y + 0.2, 0.25));
            }
        }
        let pts = tops(&boxes, 0.005);
        let split = split_touching(&pts, None, 0.005, &SeamParams::default());
        assert_eq!(split.pieces, 6, "{:?}", split.seams);
        for m in split.members() {
            assert!((m.len() as f64 - pts.len() as f64 / 6.0).abs() < 0.05 * pts.len() as f64 / 6.0, "{}", m.len());
        }
        let one = tops(&[(0.0, 0.6, 0.0, 0.4, 0.25)], 0.005);
        assert_eq!(split_touching(&one, None, 0.005, &SeamParams::default()).pieces, 1);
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
