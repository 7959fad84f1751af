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
    /// Each occupied cell's run in `sorted`.
    cells: Vec<(u32, u32)>,
    /// For each cell, its occupied neighbour cells (itself first, then the
    /// face neighbours), as runs in `around`.
    around_start: Vec<u32>,
    around: Vec<u32>,
    /// Whether the dense column table served the neighbour lookups.
    dense: bool,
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

/// Cell coordinates → position in the cell list: through a dense table of
/// (x, y) columns when the occupied footprint is small (the usual case above
/// a platform: a column holds a few cells, stacked in z), a hash map otherwise.
enum CellIndex {
    Columns { lo: (i32, i32), dims: (i64, i64), first: Vec<u32>, coords: Vec<Cell> },
    Sparse(rustc_hash::FxHashMap<u64, u32>),
}

impl CellIndex {
    fn get(&self, c: Cell) -> Option<u32> {
        match self {
            CellIndex::Columns { lo, dims, first, coords } => {
                let (x, y) = (c.0 as i64 - lo.0 as i64, c.1 as i64 - lo.1 as i64);
                if x < 0 || y < 0 || x >= dims.0 || y >= dims.1 {
                    return None;
                }
                let col = (x + dims.0 * y) as usize;
                (first[col]..first[col + 1]).find(|&n| coords[n as usize].2 == c.2)
            }
            CellIndex::Sparse(map) => map.get(&cell_key(c)).copied(),
        }
    }
}

/// Where each column's run starts, for items given by their column: a
/// histogram turned into prefix sums (`columns + 1` entries).
fn column_starts(columns_of: impl Iterator<Item = usize>, columns: usize) -> Vec<u32> {
    let mut start = vec![0u32; columns + 1];
    for k in columns_of {
        start[k + 1] += 1;
    }
    for i in 0..columns {
        start[i + 1] += start[i];
    }
    start
}

/// Columns of a footprint up to this many cells get the dense table (16 MB).
const MAX_COLUMNS: i64 = 4_000_000;

impl CellGrid {
    /// Sorts `points` into cells of side `radius_m`.
    pub fn new(points: &[[f32; 3]], radius_m: f32) -> CellGrid {
        let inv = 1.0 / radius_m;
        let cell: Vec<Cell> = points
            .iter()
            .map(|p| ((p[0] * inv).floor() as i32, (p[1] * inv).floor() as i32, (p[2] * inv).floor() as i32))
            .collect();
        let lo = cell.iter().fold((i32::MAX, i32::MAX), |a, c| (a.0.min(c.0), a.1.min(c.1)));
        let hi = cell.iter().fold((i32::MIN, i32::MIN), |a, c| (a.0.max(c.0), a.1.max(c.1)));
        let dims = (hi.0 as i64 - lo.0 as i64 + 1, hi.1 as i64 - lo.1 as i64 + 1);
        let col = |c: &Cell| ((c.0 - lo.0) as i64 + dims.0 * (c.1 - lo.1) as i64) as usize;
        let (order, dense) = if !cell.is_empty() && dims.0.saturating_mul(dims.1) <= MAX_COLUMNS {
            // A counting sort by column, then by z inside each (short) column.
            let columns = (dims.0 * dims.1) as usize;
            let start = column_starts(cell.iter().map(col), columns);
            let mut fill = start.clone();
            let mut order = vec![0u32; points.len()];
            for (i, c) in cell.iter().enumerate() {
                let k = col(c);
                order[fill[k] as usize] = i as u32;
                fill[k] += 1;
            }
            for k in 0..columns {
                let run = &mut order[start[k] as usize..start[k + 1] as usize];
                if run.len() > 1 {
                    run.sort_unstable_by_key(|&i| cell[i as usize].2);
                }
            }
            (order, Some(columns))
        } else {
            let mut keyed: Vec<(u64, u32)> = cell.iter().enumerate().map(|(i, c)| (cell_key(*c), i as u32)).collect();
            keyed.par_sort_unstable();
            (keyed.into_iter().map(|(_, i)| i).collect(), None)
        };
        let sorted: Vec<[f32; 3]> = order.iter().map(|&i| points[i as usize]).collect();
        let mut cells = Vec::new();
        let mut coords = Vec::new();
        let mut s = 0;
        while s < order.len() {
            let c = cell[order[s] as usize];
            let e = s + order[s..].iter().take_while(|&&i| cell[i as usize] == c).count();
            cells.push((s as u32, e as u32));
            coords.push(c);
            s = e;
        }
        let index = match dense {
            Some(columns) => {
                let first = column_starts(coords.iter().map(col), columns);
                CellIndex::Columns { lo, dims, first, coords: coords.clone() }
            }
            None => CellIndex::Sparse(coords.iter().enumerate().map(|(n, c)| (cell_key(*c), n as u32)).collect()),
        };
        let offs = offsets();
        let mut around_start = Vec::with_capacity(cells.len() + 1);
        let mut around = Vec::with_capacity(cells.len() * 10);
        around_start.push(0);
        for (n, c) in coords.iter().enumerate() {
            around.push(n as u32);
            around.extend(offs.iter().filter_map(|o| index.get((c.0 + o.0, c.1 + o.1, c.2 + o.2))));
            around_start.push(around.len() as u32);
        }
        CellGrid { radius: radius_m, order, sorted, cells, around_start, around, dense: dense.is_some() }
    }

    /// Which cell index was built: `columns` (dense) or `hashed`.
    pub fn index_kind(&self) -> &'static str {
        if self.dense { "columns" } else { "hashed" }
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
                let (s, e) = self.cells[n];
                (s..e)
                    .map(|k| {
                        let p = self.sorted[k as usize];
                        let mut count = 0usize;
                        'cells: for &m in around {
                            let (a, b) = self.cells[m as usize];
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
        for &(s, e) in &self.cells {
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
        for (n, &(s, e)) in self.cells.iter().enumerate() {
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
    fn a_wide_footprint_takes_the_hashed_index_and_agrees() {
        // Two patches 140 m apart diagonally: far more columns than the dense table takes.
        let near = grid(0.0, 20, 0.002);
        let mut pts = near.clone();
        pts.extend(grid(100.0, 10, 0.002).into_iter().map(|[x, y, z]| [x, y + 100.0, z]));
        let wide = CellGrid::new(&pts, 0.0061);
        assert!(matches!(wide.index_kind(), "hashed"));
        let dense = CellGrid::new(&near, 0.0061);
        assert!(matches!(dense.index_kind(), "columns"));
        let counts = wide.neighbor_counts(1000);
        // A lattice point well inside has 28 others within 6.1 mm (i² + j² ≤ 9).
        assert_eq!(counts[10 * 20 + 10], 28);
        assert_eq!(&counts[..near.len()], &dense.neighbor_counts(1000)[..], "both indexes find the same neighbours");
        let keep = vec![true; pts.len()];
        let c = wide.clusters(&keep, 10);
        assert_eq!((c.len(), c[0].len(), c[1].len()), (2, 400, 100));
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
