//! Neighbourhoods: point spacing through a kd-tree (kiddo), and the radius
//! graph that radius outlier removal and Euclidean clustering share.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::num::NonZero;

/// A kd-tree over 3D points in metres.
pub type Tree = ImmutableKdTree<f32, 3>;

/// Builds the tree; `None` for an empty set.
pub fn build_tree(points: &[[f32; 3]]) -> Option<Tree> {
    if points.is_empty() {
        return None;
    }
    ImmutableKdTree::new_from_slice(points).ok()
}

/// The median distance from a point to its nearest neighbour, over an evenly
/// spaced sample of at most `samples` points: the cloud's sampling density,
/// from which radii are scaled so one default serves 848×480 and decimated
/// clouds alike.
pub fn median_spacing(tree: &Tree, points: &[[f32; 3]], samples: usize) -> Option<f32> {
    if points.len() < 2 {
        return None;
    }
    let step = (points.len() / samples.max(1)).max(1);
    let two = NonZero::new(2).expect("2 is not zero");
    let mut d: Vec<f32> = points
        .par_iter()
        .step_by(step)
        .filter_map(|p| {
            let r = tree.query(p).nearest_n::<SquaredEuclidean<f32>>(two).execute();
            r.get(1).map(|x| x.distance.sqrt())
        })
        .collect();
    if d.is_empty() {
        return None;
    }
    let mid = d.len() / 2;
    d.select_nth_unstable_by(mid, f32::total_cmp);
    Some(d[mid])
}

/// Points sorted into cubes of side `radius` (a cell list): the spatial
/// index for fixed-radius work. Every neighbour of a point within the radius
/// lies in the 27 cells around its own.
///
/// A kd-tree answers the same question, but for a fixed radius the cell list
/// needs no tree walk and keeps each cell's points contiguous in memory:
/// measured on a 134k-point box cloud, kiddo's `within(..).unsorted()` graph
/// took 200 ms, this grid's neighbour counts and clusters a small fraction of
/// that (docs/BENCHMARKS.md). The kd-tree still serves the nearest-neighbour
/// spacing estimate, where it is the right tool.
#[derive(Debug, Clone)]
pub struct CellGrid {
    radius: f32,
    /// Original index of each point, in cell order.
    order: Vec<u32>,
    /// Coordinates in cell order.
    sorted: Vec<[f32; 3]>,
    /// Each occupied cell: its key and its run in `sorted`.
    cells: Vec<(u64, u32, u32)>,
    /// For each cell, its occupied neighbour cells (itself first, then the
    /// face neighbours), as runs in `around`.
    around_start: Vec<u32>,
    around: Vec<u32>,
}

type Cell = (i32, i32, i32);

fn cell_key(c: Cell) -> u64 {
    ((c.0 as u32 as u64) & 0x1F_FFFF)
        | (((c.1 as u32 as u64) & 0x1F_FFFF) << 21)
        | (((c.2 as u32 as u64) & 0x3F_FFFF) << 42)
}

/// The 26 neighbour offsets, the 6 face neighbours first (they hold most
/// neighbours, so counting can stop early).
fn offsets() -> Vec<Cell> {
    let mut v: Vec<Cell> = (-1..=1)
        .flat_map(|z| (-1..=1).flat_map(move |y| (-1..=1).map(move |x| (x, y, z))))
        .filter(|c| *c != (0, 0, 0))
        .collect();
    v.sort_by_key(|c| c.0.abs() + c.1.abs() + c.2.abs());
    v
}

/// Cell coordinates → position in the cell list: a dense table over the
/// occupied bounding box when it is small (the usual case above a platform),
/// a hash map otherwise.
enum CellIndex {
    Dense { lo: Cell, dims: (i64, i64, i64), table: Vec<u32> },
    Sparse(rustc_hash::FxHashMap<u64, u32>),
}

impl CellIndex {
    fn new(coords: &[Cell]) -> CellIndex {
        let lo = coords.iter().fold((i32::MAX, i32::MAX, i32::MAX), |a, c| (a.0.min(c.0), a.1.min(c.1), a.2.min(c.2)));
        let hi = coords.iter().fold((i32::MIN, i32::MIN, i32::MIN), |a, c| (a.0.max(c.0), a.1.max(c.1), a.2.max(c.2)));
        let dims = (hi.0 as i64 - lo.0 as i64 + 1, hi.1 as i64 - lo.1 as i64 + 1, hi.2 as i64 - lo.2 as i64 + 1);
        let volume = dims.0.saturating_mul(dims.1).saturating_mul(dims.2);
        if !coords.is_empty() && volume <= 2_000_000 {
            let mut table = vec![u32::MAX; volume as usize];
            for (n, c) in coords.iter().enumerate() {
                let i = (c.0 - lo.0) as i64 + dims.0 * ((c.1 - lo.1) as i64 + dims.1 * (c.2 - lo.2) as i64);
                table[i as usize] = n as u32;
            }
            CellIndex::Dense { lo, dims, table }
        } else {
            CellIndex::Sparse(coords.iter().enumerate().map(|(n, c)| (cell_key(*c), n as u32)).collect())
        }
    }

    fn get(&self, c: Cell) -> Option<u32> {
        match self {
            CellIndex::Dense { lo, dims, table } => {
                let (x, y, z) = (c.0 as i64 - lo.0 as i64, c.1 as i64 - lo.1 as i64, c.2 as i64 - lo.2 as i64);
                if x < 0 || y < 0 || z < 0 || x >= dims.0 || y >= dims.1 || z >= dims.2 {
                    return None;
                }
                let n = table[(x + dims.0 * (y + dims.1 * z)) as usize];
                (n != u32::MAX).then_some(n)
            }
            CellIndex::Sparse(map) => map.get(&cell_key(c)).copied(),
        }
    }
}

impl CellGrid {
    /// Sorts `points` into cells of side `radius_m`.
    pub fn new(points: &[[f32; 3]], radius_m: f32) -> CellGrid {
        let inv = 1.0 / radius_m;
        let cell_of = |p: &[f32; 3]| -> Cell {
            ((p[0] * inv).floor() as i32, (p[1] * inv).floor() as i32, (p[2] * inv).floor() as i32)
        };
        let mut keyed: Vec<(u64, u32)> =
            points.iter().enumerate().map(|(i, p)| (cell_key(cell_of(p)), i as u32)).collect();
        keyed.par_sort_unstable();
        let sorted: Vec<[f32; 3]> = keyed.iter().map(|&(_, i)| points[i as usize]).collect();
        let mut cells = Vec::new();
        let mut start = 0;
        while start < keyed.len() {
            let k = keyed[start].0;
            let end = start + keyed[start..].iter().take_while(|e| e.0 == k).count();
            cells.push((k, start as u32, end as u32));
            start = end;
        }
        let coords: Vec<Cell> = cells.iter().map(|&(_, s, _)| cell_of(&sorted[s as usize])).collect();
        let index = CellIndex::new(&coords);
        let offs = offsets();
        let mut around_start = Vec::with_capacity(cells.len() + 1);
        let mut around = Vec::with_capacity(cells.len() * 10);
        around_start.push(0);
        for (n, c) in coords.iter().enumerate() {
            around.push(n as u32);
            around.extend(offs.iter().filter_map(|o| index.get((c.0 + o.0, c.1 + o.1, c.2 + o.2))));
            around_start.push(around.len() as u32);
        }
        CellGrid {
            radius: radius_m,
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            sorted,
            cells,
            around_start,
            around,
        }
    }

    /// Cell `n` and its occupied neighbours.
    fn neighbor_cells(&self, n: usize) -> &[u32] {
        &self.around[self.around_start[n] as usize..self.around_start[n + 1] as usize]
    }

    /// For each point (in the caller's order), how many others lie within the
    /// radius, counted up to `cap` (a count of `cap` means "at least").
    pub fn neighbor_counts(&self, cap: usize) -> Vec<u32> {
        let r2 = self.radius * self.radius;
        let per_cell: Vec<Vec<(u32, u32)>> = (0..self.cells.len())
            .into_par_iter()
            .with_min_len(64)
            .map(|n| {
                let around = self.neighbor_cells(n);
                let (_, s, e) = self.cells[n];
                (s..e)
                    .map(|k| {
                        let p = self.sorted[k as usize];
                        let mut count = 0usize;
                        'cells: for &m in around {
                            let (_, a, b) = self.cells[m as usize];
                            for (j, q) in self.sorted[a as usize..b as usize].iter().enumerate() {
                                let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                                if d <= r2 && a as usize + j != k as usize {
                                    count += 1;
                                    if count >= cap {
                                        break 'cells;
                                    }
                                }
                            }
                        }
                        (self.order[k as usize], count as u32)
                    })
                    .collect()
            })
            .collect();
        let mut counts = vec![0; self.sorted.len()];
        for (i, c) in per_cell.into_iter().flatten() {
            counts[i as usize] = c;
        }
        counts
    }

    /// Euclidean clustering (PCL's `EuclideanClusterExtraction`) of the points
    /// with `keep[i]`, at the grid's radius: two neighbouring cells join when
    /// any two of their kept points are within the radius, and a cell's kept
    /// points are one cluster (a cell is one radius across). Clusters are
    /// point indices, largest first; those under `min_points` are dropped.
    pub fn clusters(&self, keep: &[bool], min_points: usize) -> Vec<Vec<u32>> {
        let r2 = self.radius * self.radius;
        // Kept points stay in cell order, so each cell's are one slice.
        let mut kept_pts: Vec<[f32; 3]> = Vec::with_capacity(self.sorted.len());
        let mut kept_run: Vec<(u32, u32)> = Vec::with_capacity(self.cells.len());
        for &(_, s, e) in &self.cells {
            let start = kept_pts.len() as u32;
            kept_pts.extend((s..e).filter(|&k| keep[self.order[k as usize] as usize]).map(|k| self.sorted[k as usize]));
            kept_run.push((start, kept_pts.len() as u32));
        }
        let cell_pts = |n: usize| &kept_pts[kept_run[n].0 as usize..kept_run[n].1 as usize];
        let mut parent: Vec<u32> = (0..self.cells.len() as u32).collect();
        fn find(parent: &mut [u32], mut x: u32) -> u32 {
            while parent[x as usize] != x {
                parent[x as usize] = parent[parent[x as usize] as usize];
                x = parent[x as usize];
            }
            x
        }
        // Union-find over cells; a pair already joined through others needs
        // no point test, which skips most pairs inside an object.
        for n in 0..self.cells.len() {
            let a = cell_pts(n);
            if a.is_empty() {
                continue;
            }
            for &m in self.neighbor_cells(n).iter().skip(1).filter(|&&m| m as usize > n) {
                let (ra, rb) = (find(&mut parent, n as u32), find(&mut parent, m));
                if ra == rb {
                    continue;
                }
                let b = cell_pts(m as usize);
                let touch = a.iter().any(|p| {
                    b.iter().any(|q| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2) <= r2)
                });
                if touch {
                    parent[ra.max(rb) as usize] = ra.min(rb);
                }
            }
        }
        let mut groups: rustc_hash::FxHashMap<u32, Vec<u32>> = rustc_hash::FxHashMap::default();
        for (n, &(_, s, e)) in self.cells.iter().enumerate() {
            if kept_run[n].0 == kept_run[n].1 {
                continue;
            }
            let root = find(&mut parent, n as u32);
            let members = groups.entry(root).or_default();
            members.extend((s..e).map(|k| self.order[k as usize]).filter(|&i| keep[i as usize]));
        }
        let mut out: Vec<Vec<u32>> = groups.into_values().filter(|c| c.len() >= min_points).collect();
        for c in &mut out {
            c.sort_unstable();
        }
        out.sort_by_key(|c| (std::cmp::Reverse(c.len()), c[0]));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(x0: f32, n: usize, s: f32) -> Vec<[f32; 3]> {
        (0..n * n).map(|k| [x0 + (k % n) as f32 * s, (k / n) as f32 * s, 0.1]).collect()
    }

    #[test]
    fn spacing_outliers_and_clusters() {
        let mut pts = grid(0.0, 20, 0.002);
        pts.extend(grid(0.5, 10, 0.002));
        pts.push([0.3, 0.3, 0.3]);
        let tree = build_tree(&pts).unwrap();
        let s = median_spacing(&tree, &pts, 100).unwrap();
        assert!((s - 0.002).abs() < 1e-5, "{s}");
        let grid = CellGrid::new(&pts, 3.0 * s);
        let counts = grid.neighbor_counts(4);
        let keep: Vec<bool> = counts.iter().map(|&c| c >= 4).collect();
        assert!(!keep[pts.len() - 1], "the lone point is an outlier");
        assert_eq!(counts[25], 4, "counting stops at the cap");
        let c = grid.clusters(&keep, 10);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].len(), c[1].len()), (400, 100));
    }
}
