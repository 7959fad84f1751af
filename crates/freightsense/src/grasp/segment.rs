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
        SegmentParams { cell_spacing_factor: 1.5, step_m: 0.012, neck_m: 0.004, min_width_m: 0.02 }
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
    if !(x1 >= x0 && y1 >= y0) || w.saturating_mul(h) > 16_000_000 {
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
    let regions = merge_thin(regions, count, w, h, ((params.min_width_m / 2.0 / cell).ceil() as u32).max(1));
    // Each region cut at its necks; labels renumbered over all regions.
    let mut label = vec![0u32; w * h];
    let mut next = 0u32;
    let k = ((params.neck_m / cell).ceil() as u32).max(1);
    for r in 1..=count {
        let mut mask: Vec<bool> = regions.iter().map(|&l| l == r).collect();
        if !mask.iter().any(|m| *m) {
            continue;
        }
        // Holes in a top (dark print the camera lost, edge pixels) are no
        // necks: filled, and the outline closed by two cells.
        let mut filled = close(&mask, w, h, 2);
        fill_holes(&mut filled, w, h);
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
            for (l, m) in label.iter_mut().zip(&mask) {
                if *m {
                    *l = next + 1;
                }
            }
            next += 1;
            continue;
        }
        mask = filled;
        // Every region cell to the nearest big core, by breadth-first growth.
        let mut queue = VecDeque::new();
        for (i, &c) in cores.iter().enumerate() {
            if let Some(j) = big.iter().position(|&b| b == c) {
                label[i] = next + 1 + j as u32;
                queue.push_back(i);
            }
        }
        while let Some(i) = queue.pop_front() {
            for j in around(i, w, h) {
                if mask[j] && label[j] == 0 {
                    label[j] = label[i];
                    queue.push_back(j);
                }
            }
        }
        if !narrow_necks(&label, &mask, w, h, next + 1..next + 1 + big.len() as u32) {
            for (l, m) in label.iter_mut().zip(&mask) {
                if *m {
                    *l = next + 1;
                }
            }
            next += 1;
            continue;
        }
        next += big.len() as u32;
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
    for i in (0..w * h).filter(|&i| mask[i]) {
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
/// neighbouring region they share most cells' borders with.
fn merge_thin(mut regions: Vec<u32>, count: u32, w: usize, h: usize, k: u32) -> Vec<u32> {
    for r in 1..=count {
        let mask: Vec<bool> = regions.iter().map(|&l| l == r).collect();
        if chamfer_distance(&mask, w, h).iter().any(|&d| d > 3 * k) {
            continue;
        }
        let mut shared = std::collections::HashMap::new();
        for i in (0..w * h).filter(|&i| mask[i]) {
            for j in around(i, w, h) {
                let l = regions[j];
                if l != 0 && l != r {
                    *shared.entry(l).or_insert(0usize) += 1;
                }
            }
        }
        if let Some((&to, _)) = shared.iter().max_by_key(|(l, n)| (**n, std::cmp::Reverse(**l))) {
            for (l, m) in regions.iter_mut().zip(&mask) {
                if *m {
                    *l = to;
                }
            }
        }
    }
    regions
}

/// The 8-neighbours of cell `i` of a `w`×`h` grid.
fn around(i: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (x, y) = ((i % w) as i64, (i / w) as i64);
    (-1i64..=1).flat_map(move |dy| (-1i64..=1).map(move |dx| (x + dx, y + dy))).filter_map(move |(a, b)| {
        (a >= 0 && b >= 0 && (a as usize) < w && (b as usize) < h && (a, b) != (x, y))
            .then(|| b as usize * w + a as usize)
    })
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
