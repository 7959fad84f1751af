//! The objects of one cluster: objects that touch make one Euclidean
//! cluster, so the cluster's height map is region-grown where neighbouring
//! cells' tops step by less than a threshold (a low box beside a tall one
//! part), and each region is cut at its necks (two discs touching at a
//! point: an erosion leaves two cores, every cell goes to the nearer).

use crate::cloud_obb::boxfit::{chamfer_distance, fill_holes};
use std::collections::VecDeque;

/// How a cluster is cut into objects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentParams {
    /// Height-map cell side as a multiple of the point spacing.
    pub cell_spacing_factor: f64,
    /// Neighbouring cells whose tops differ by this much or more are
    /// different objects, metres.
    pub step_m: f64,
    /// Erosion that finds necks, metres (the contact of two round objects).
    pub neck_m: f64,
    /// Regions narrower than this join a neighbour, metres.
    pub min_width_m: f64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams { cell_spacing_factor: 1.5, step_m: 0.008, neck_m: 0.004, min_width_m: 0.02 }
    }
}

/// Splits the cluster `members` (indices into `pts`) into objects, each at
/// least `min_points` points; a cluster too large to map is one object.
pub fn split_objects(
    pts: &[[f32; 3]],
    members: &[u32],
    spacing_m: f64,
    params: &SegmentParams,
    min_points: usize,
) -> Vec<Vec<u32>> {
    let cell = (params.cell_spacing_factor * spacing_m).max(1e-3);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for &i in members {
        let p = pts[i as usize];
        x0 = x0.min(p[0] as f64);
        y0 = y0.min(p[1] as f64);
        x1 = x1.max(p[0] as f64);
        y1 = y1.max(p[1] as f64);
    }
    let w = ((x1 - x0) / cell) as usize + 1;
    let h = ((y1 - y0) / cell) as usize + 1;
    // A grid far larger than the points (a sparse chain of them, metres
    // long) is not mapped: the cluster stays one object.
    let cells = w.saturating_mul(h);
    if !(x1 >= x0 && y1 >= y0) || cells > 16_000_000 || cells > 64 * members.len().max(4096) {
        return vec![members.to_vec()];
    }
    let cell_of: Vec<usize> = members
        .iter()
        .map(|&i| {
            let p = pts[i as usize];
            ((p[1] as f64 - y0) / cell) as usize * w + ((p[0] as f64 - x0) / cell) as usize
        })
        .collect();
    let mut top = vec![f32::NEG_INFINITY; w * h];
    for (&c, &i) in cell_of.iter().zip(members) {
        top[c] = top[c].max(pts[i as usize][2]);
    }
    let occ: Vec<bool> = top.iter().map(|t| t.is_finite()).collect();
    let step = params.step_m as f32;
    let (regions, count) = components(w, h, &occ, |a, b| (top[a] - top[b]).abs() < step);
    let k_wide = ((params.min_width_m / 2.0 / cell).ceil() as u32).max(1);
    let regions = merge_thin(regions, count, w, h, k_wide);
    // Each region cut at its necks, on its own bounding box; labels
    // renumbered over all regions.
    let mut label = vec![0u32; w * h];
    let mut next = 0u32;
    let k = ((params.neck_m / cell).ceil() as u32).max(1);
    for (r, bounds) in region_bounds(&regions, count, w, h).into_iter().enumerate() {
        let Some(bounds) = bounds else { continue };
        let view = View::of(&regions, w, bounds, r as u32 + 1);
        let (pieces, n) = split_region(&view.mask, view.w, view.h, k);
        for (i, &p) in pieces.iter().enumerate() {
            let g = view.global(i, w);
            if p > 0 && (regions[g] == r as u32 + 1 || label[g] == 0) {
                label[g] = next + p;
            }
        }
        next += n;
    }
    let mut out = vec![Vec::new(); next as usize];
    for (&c, &i) in cell_of.iter().zip(members) {
        if label[c] > 0 {
            out[label[c] as usize - 1].push(i);
        }
    }
    out.retain(|o| o.len() >= min_points);
    out.sort_by_key(|o| std::cmp::Reverse(o.len()));
    out
}

/// One region's cells on its bounding box, two cells of margin around.
struct View {
    /// Column and row of the box's corner in the cluster's grid.
    x0: usize,
    y0: usize,
    /// The box's size, cells.
    w: usize,
    h: usize,
    /// The region's cells.
    mask: Vec<bool>,
}

impl View {
    /// The cluster grid's index of the box's cell `i`.
    fn global(&self, i: usize, w: usize) -> usize {
        (self.y0 + i / self.w) * w + self.x0 + i % self.w
    }
}

/// Every region's bounding box with its margin, `(x0, y0, x1, y1)` (`None`
/// for a label no cell has), in one pass over the grid: the morphology
/// then costs each region its own size, not the cluster's.
fn region_bounds(regions: &[u32], count: u32, w: usize, h: usize) -> Vec<Option<[usize; 4]>> {
    let mut bounds = vec![(usize::MAX, usize::MAX, 0usize, 0usize); count as usize];
    for (i, &l) in regions.iter().enumerate() {
        if l > 0 {
            let b = &mut bounds[l as usize - 1];
            let (x, y) = (i % w, i / w);
            *b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
        }
    }
    const PAD: usize = 2;
    bounds
        .iter()
        .map(|&(x0, y0, x1, y1)| {
            (x0 != usize::MAX)
                .then(|| [x0.saturating_sub(PAD), y0.saturating_sub(PAD), (x1 + PAD).min(w - 1), (y1 + PAD).min(h - 1)])
        })
        .collect()
}

impl View {
    /// The cells labelled `r` in the box `bounds` of a grid `w` wide; made
    /// one region at a time, so their memory is one region's.
    fn of(regions: &[u32], w: usize, [x0, y0, x1, y1]: [usize; 4], r: u32) -> View {
        let (vw, vh) = (x1 - x0 + 1, y1 - y0 + 1);
        let mask = (0..vw * vh).map(|i| regions[(y0 + i / vw) * w + x0 + i % vw] == r).collect();
        View { x0, y0, w: vw, h: vh, mask }
    }
}

/// A region cut at its necks: a piece label per cell (0 = none) and the
/// number of pieces (1 when it is one object). Holes in a top (dark print
/// the camera lost, edge pixels) are no necks: filled, and the outline
/// closed by two cells, before an erosion by `k` cells looks for cores.
fn split_region(mask: &[bool], w: usize, h: usize, k: u32) -> (Vec<u32>, u32) {
    let mut filled = close(mask, w, h, 2);
    fill_holes(&mut filled, w, h);
    let whole = || (filled.iter().map(|&m| u32::from(m)).collect::<Vec<u32>>(), 1);
    let dist = chamfer_distance(&filled, w, h);
    // Chamfer 3-4 units: 3 per cell step.
    let core: Vec<bool> = dist.iter().map(|&d| d > 3 * k).collect();
    let (cores, n) = components(w, h, &core, |_, _| true);
    let area = mask.iter().filter(|m| **m).count();
    let mut sizes = vec![0usize; n as usize + 1];
    for &c in &cores {
        sizes[c as usize] += 1;
    }
    // A core counts when it holds a tenth of the region (not a stray knob).
    let big: Vec<u32> = (1..=n).filter(|&c| sizes[c as usize] * 10 >= area).collect();
    if big.len() < 2 {
        return whole();
    }
    // Every region cell to the nearest big core, by breadth-first growth.
    let mut label = vec![0u32; w * h];
    let mut queue = VecDeque::new();
    for (i, &c) in cores.iter().enumerate() {
        if let Some(j) = big.iter().position(|&b| b == c) {
            label[i] = 1 + j as u32;
            queue.push_back(i);
        }
    }
    while let Some(i) = queue.pop_front() {
        for j in around(i, w, h) {
            if filled[j] && label[j] == 0 {
                label[j] = label[i];
                queue.push_back(j);
            }
        }
    }
    if !narrow_necks(&label, &filled, w, h, 1..1 + big.len() as u32) {
        return whole();
    }
    (label, big.len() as u32)
}

/// Morphological closing of `mask` by `r` cells (dilate, then erode).
fn close(mask: &[bool], w: usize, h: usize, r: u32) -> Vec<bool> {
    let outside: Vec<bool> = mask.iter().map(|m| !m).collect();
    let dilated: Vec<bool> = chamfer_distance(&outside, w, h).iter().map(|&d| d <= 3 * r).collect();
    // The grid's border counts as empty to the chamfer: a top against it keeps its edge.
    chamfer_distance(&dilated, w, h).iter().zip(mask).map(|(&d, &m)| m || d > 3 * r).collect()
}

/// True when the pieces `labels` of a region meet only at necks: each
/// contact between two pieces is shorter than half the narrower piece's
/// width (two discs touching at a point), not a long shared border (one
/// top that an erosion broke at its holes).
fn narrow_necks(label: &[u32], mask: &[bool], w: usize, h: usize, labels: std::ops::Range<u32>) -> bool {
    let n = labels.len();
    let mut area = vec![0usize; n];
    let mut contact = vec![0usize; n * n];
    for i in (0..w * h).filter(|&i| mask[i] && labels.contains(&label[i])) {
        let a = (label[i] - labels.start) as usize;
        area[a] += 1;
        let mut seen = vec![false; n];
        for j in around(i, w, h) {
            if mask[j] && label[j] != label[i] && labels.contains(&label[j]) {
                seen[(label[j] - labels.start) as usize] = true;
            }
        }
        for (b, s) in seen.iter().enumerate() {
            if *s {
                contact[a * n + b] += 1;
            }
        }
    }
    // Widths and contact lengths in cells: a piece's as the disc of its area.
    let width = |a: usize| 2.0 * (area[a] as f64 / std::f64::consts::PI).sqrt();
    (0..n).all(|a| (0..n).all(|b| a == b || (contact[a * n + b] as f64) < 0.5 * width(a).min(width(b))))
}

/// Regions too thin for an object (no cell `k` cells from their border: the
/// halo an oblique side wall's noisy points leave around a top) join the
/// neighbouring region they share most cells' borders with, or, with none,
/// are dropped (label 0).
fn merge_thin(mut regions: Vec<u32>, count: u32, w: usize, h: usize, k: u32) -> Vec<u32> {
    // Where each region went (itself, another, or 0: dropped), followed to
    // the end: a region merged into one that later merges moves with it.
    let mut into: Vec<u32> = (0..=count).collect();
    fn root(into: &[u32], mut r: u32) -> u32 {
        while into[r as usize] != r {
            r = into[r as usize];
        }
        r
    }
    for (r, bounds) in region_bounds(&regions, count, w, h).into_iter().enumerate() {
        let Some(bounds) = bounds else { continue };
        let r = r as u32 + 1;
        let view = View::of(&regions, w, bounds, r);
        // Measured as the top it is: its holes filled and its outline closed.
        let mut solid = close(&view.mask, view.w, view.h, 2);
        fill_holes(&mut solid, view.w, view.h);
        if chamfer_distance(&solid, view.w, view.h).iter().any(|&d| d > 3 * k) {
            continue;
        }
        let mut shared = std::collections::HashMap::new();
        for i in (0..view.mask.len()).filter(|&i| view.mask[i]) {
            for j in around(view.global(i, w), w, h) {
                let l = root(&into, regions[j]);
                if l != 0 && l != r {
                    *shared.entry(l).or_insert(0usize) += 1;
                }
            }
        }
        // Alone, it is debris (a piece of wall, flying pixels): dropped.
        into[r as usize] = shared.iter().max_by_key(|(l, n)| (**n, std::cmp::Reverse(**l))).map_or(0, |(&l, _)| l);
    }
    for l in regions.iter_mut() {
        *l = root(&into, *l);
    }
    regions
}

/// The 8-neighbours of cell `i` of a `w`×`h` grid.
fn around(i: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (x, y) = ((i % w) as i64, (i / w) as i64);
    (-1i64..=1)
        .flat_map(move |dy| (-1i64..=1).map(move |dx| (x + dx, y + dy)))
        .filter(move |&(a, b)| a >= 0 && b >= 0 && (a as usize) < w && (b as usize) < h && (a, b) != (x, y))
        .map(move |(a, b)| b as usize * w + a as usize)
}

/// 8-connected components of the cells with `occ`, two neighbours joined
/// when `joins` says so: a label per cell (0 = none) and the count.
fn components(w: usize, h: usize, occ: &[bool], joins: impl Fn(usize, usize) -> bool) -> (Vec<u32>, u32) {
    let mut label = vec![0u32; w * h];
    let mut n = 0;
    let mut stack = Vec::new();
    for s in 0..w * h {
        if !occ[s] || label[s] != 0 {
            continue;
        }
        n += 1;
        label[s] = n;
        stack.push(s);
        while let Some(i) = stack.pop() {
            for j in around(i, w, h) {
                if occ[j] && label[j] == 0 && joins(i, j) {
                    label[j] = n;
                    stack.push(j);
                }
            }
        }
    }
    (label, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat top of `r` metres radius at height `z`, sampled every 2 mm.
    fn disc(cx: f32, cy: f32, r: f32, z: f32) -> Vec<[f32; 3]> {
        let mut out = Vec::new();
        for i in -50..=50 {
            for j in -50..=50 {
                let (x, y) = (i as f32 * 0.002, j as f32 * 0.002);
                if x * x + y * y <= r * r {
                    out.push([cx + x, cy + y, z]);
                }
            }
        }
        out
    }

    #[test]
    fn touching_discs_and_a_lower_box_come_apart() {
        // Two discs of one height touching at a point, and a low box against the first.
        let mut pts = disc(0.0, 0.0, 0.04, 0.1);
        pts.extend(disc(0.08, 0.0, 0.04, 0.1));
        for i in 0..30 {
            for j in 0..30 {
                pts.push([-0.04 - 0.06 + i as f32 * 0.002, -0.03 + j as f32 * 0.002, 0.05]);
            }
        }
        let members: Vec<u32> = (0..pts.len() as u32).collect();
        let objects = split_objects(&pts, &members, 0.002, &SegmentParams::default(), 50);
        assert_eq!(objects.len(), 3, "{:?}", objects.iter().map(|o| o.len()).collect::<Vec<_>>());
        // Each disc's points stay on its side of the contact.
        for o in &objects[..2] {
            let xs: Vec<f32> = o.iter().map(|&i| pts[i as usize][0]).collect();
            let (lo, hi) = xs.iter().fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
            assert!(hi <= 0.046 || lo >= 0.034, "{lo} {hi}");
        }
    }
}
