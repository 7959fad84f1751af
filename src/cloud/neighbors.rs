//! Neighbourhoods through a cell list: the point spacing, and the radius
//! graph that radius outlier removal and Euclidean clustering share.

use rayon::prelude::*;

/// The median distance from a point to its nearest neighbour, over an evenly
/// spaced sample of at most `samples` points: the cloud's sampling density,
/// from which radii are scaled so one default serves 848×480 and decimated
/// clouds alike.
///
/// The nearest neighbours are found on a cell grid sized from the cloud's
/// footprint: a neighbour found nearer than the cell side is the nearest, so
/// the median is exact once more than half the sample finds one; otherwise
/// the cells grow and the search repeats. (A kd-tree gives the same answer;
/// building one over the points cost more than the whole search here.)
pub fn median_spacing(points: &[[f32; 3]], samples: usize) -> Option<f32> {
    if points.len() < 2 {
        return None;
    }
    let step = (points.len() / samples.max(1)).max(1);
    let sample: Vec<usize> = (0..points.len()).step_by(step).collect();
    let mut cell = 1.5 * footprint_spacing(points, &sample);
    for _ in 0..16 {
        let grid = CellGrid::sorted(points, cell);
        let mut d = grid.nearest_distances(&sample);
        let mid = d.len() / 2;
        d.select_nth_unstable_by(mid, f32::total_cmp);
        if d[mid] <= cell {
            return Some(d[mid]);
        }
        cell *= 4.0;
    }
    None
}

/// A first guess of the spacing: the side of the square each point would
/// cover if the points tiled the central 90 % of their (x, y) footprint.
fn footprint_spacing(points: &[[f32; 3]], sample: &[usize]) -> f32 {
    let spread = |axis: usize| {
        let mut v: Vec<f32> = sample.iter().map(|&i| points[i][axis]).collect();
        let (lo, hi) = (v.len() / 20, v.len() - 1 - v.len() / 20);
        let a = *v.select_nth_unstable_by(lo, f32::total_cmp).1;
        let b = *v.select_nth_unstable_by(hi, f32::total_cmp).1;
        (b - a).max(0.0)
    };
    let area = spread(0) * spread(1) / 0.81;
    (area / points.len() as f32).sqrt().max(1e-4)
}

/// Points sorted into cubes of side `radius` (a cell list): the spatial
/// index for fixed-radius work. Every neighbour of a point within the radius
/// lies in the 27 cells around its own.
///
/// A kd-tree answers the same question, but for a fixed radius the cell list
/// needs no tree walk and keeps each cell's points contiguous in memory:
/// measured on a 134k-point box cloud, kiddo's `within(..).unsorted()` graph
/// took 200 ms, this grid's neighbour counts and clusters a small fraction of
/// that (docs/BENCHMARKS.md).
#[derive(Debug, Clone)]
pub struct CellGrid {
    radius: f32,
    /// Original index of each point, in cell order.
    order: Vec<u32>,
    /// Coordinates in cell order.
    sorted: Vec<[f32; 3]>,
    /// The cell of each point, in cell order.
    cell_of: Vec<u32>,
    /// Each occupied cell's run in `sorted`.
    cells: Vec<(u32, u32)>,
    /// Each occupied cell's coordinates, in cell order.
    coords: Vec<Cell>,
    /// Column lookup, and where each column's cells start in `cells`.
    columns: Columns,
    first: Vec<u32>,
    /// For each cell, its occupied neighbour cells (itself first, then those
    /// of its own column, then the rest), as runs in `around`; empty for a
    /// grid built only for a few nearest-neighbour queries.
    around_start: Vec<u32>,
    around: Vec<u32>,
}

type Cell = (i32, i32, i32);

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

/// `v.floor() as i32`, without the libm call that baseline x86-64 (no
/// SSE4.1 `roundss`) makes of `floor`: a third of the grid's build time.
#[inline(always)]
fn floor(v: f32) -> i32 {
    let t = v as i32;
    t - ((t as f32) > v) as i32
}

#[derive(Debug, Clone)]
/// (x, y) cell column → column number: a dense table over the footprint's
/// bounding rectangle when that is not much larger than the point count (the
/// usual case above a platform), a hash map of the occupied columns otherwise
/// (scattered points, or cells much finer than the footprint).
enum Columns {
    Dense { lo: (i32, i32), dims: (i64, i64) },
    Hashed(rustc_hash::FxHashMap<(i32, i32), u32>),
}

impl Columns {
    fn get(&self, x: i32, y: i32) -> Option<usize> {
        match self {
            Columns::Dense { lo, dims } => {
                let (x, y) = (x as i64 - lo.0 as i64, y as i64 - lo.1 as i64);
                (x >= 0 && y >= 0 && x < dims.0 && y < dims.1).then(|| (x + dims.0 * y) as usize)
            }
            Columns::Hashed(map) => map.get(&(x, y)).map(|&k| k as usize),
        }
    }
}

impl CellGrid {
    /// Sorts `points` into cells of side `radius_m`: a counting sort by
    /// (x, y) column, then by z inside each (short) column, so a cell's
    /// neighbours are found by scanning nine columns.
    pub fn new(points: &[[f32; 3]], radius_m: f32) -> CellGrid {
        let mut grid = CellGrid::sorted(points, radius_m);
        let mut around = Vec::with_capacity(grid.cells.len() * 16);
        let mut around_start = Vec::with_capacity(grid.cells.len() + 1);
        around_start.push(0);
        for n in 0..grid.cells.len() {
            grid.push_neighbor_cells(n, &mut around);
            around_start.push(around.len() as u32);
        }
        grid.around = around;
        grid.around_start = around_start;
        grid
    }

    /// The points sorted into cells, without the neighbour table.
    fn sorted(points: &[[f32; 3]], radius_m: f32) -> CellGrid {
        let inv = 1.0 / radius_m;
        let cell: Vec<Cell> =
            points.iter().map(|p| (floor(p[0] * inv), floor(p[1] * inv), floor(p[2] * inv))).collect();
        let lo = cell.iter().fold((i32::MAX, i32::MAX), |a, c| (a.0.min(c.0), a.1.min(c.1)));
        let hi = cell.iter().fold((i32::MIN, i32::MIN), |a, c| (a.0.max(c.0), a.1.max(c.1)));
        let dims = (hi.0 as i64 - lo.0 as i64 + 1, hi.1 as i64 - lo.1 as i64 + 1);
        let (columns, point_col, count) = if dims.0.saturating_mul(dims.1) <= (2 * points.len() as i64).max(4096) {
            let columns = Columns::Dense { lo, dims };
            let point_col: Vec<u32> = cell.iter().map(|c| columns.get(c.0, c.1).unwrap_or(0) as u32).collect();
            (columns, point_col, (dims.0 * dims.1).max(0) as usize)
        } else {
            let mut map = rustc_hash::FxHashMap::default();
            let point_col: Vec<u32> = cell
                .iter()
                .map(|c| {
                    let next = map.len() as u32;
                    *map.entry((c.0, c.1)).or_insert(next)
                })
                .collect();
            let count = map.len();
            (Columns::Hashed(map), point_col, count)
        };
        let start = column_starts(point_col.iter().map(|&k| k as usize), count);
        let mut fill = start.clone();
        let mut order = vec![0u32; points.len()];
        for (i, &k) in point_col.iter().enumerate() {
            order[fill[k as usize] as usize] = i as u32;
            fill[k as usize] += 1;
        }
        let mut s = 0;
        while s < order.len() {
            let e = start[point_col[order[s] as usize] as usize + 1] as usize;
            if e - s > 1 {
                order[s..e].sort_unstable_by_key(|&i| cell[i as usize].2);
            }
            s = e;
        }
        let sorted: Vec<[f32; 3]> = order.iter().map(|&i| points[i as usize]).collect();
        let mut cells: Vec<(u32, u32)> = Vec::new();
        let mut coords = Vec::new();
        let mut cell_col = Vec::new();
        let mut cell_of = Vec::with_capacity(order.len());
        for (s, &i) in order.iter().enumerate() {
            let c = cell[i as usize];
            if coords.last() != Some(&c) {
                if let Some(last) = cells.last_mut() {
                    *last = (last.0, s as u32);
                }
                cells.push((s as u32, s as u32));
                coords.push(c);
                cell_col.push(point_col[i as usize] as usize);
            }
            cell_of.push(cells.len() as u32 - 1);
        }
        if let Some(last) = cells.last_mut() {
            *last = (last.0, order.len() as u32);
        }
        let first = column_starts(cell_col.iter().copied(), count);
        CellGrid {
            radius: radius_m,
            order,
            sorted,
            cell_of,
            cells,
            coords,
            columns,
            first,
            around_start: Vec::new(),
            around: Vec::new(),
        }
    }

    /// Appends cell `n` and its occupied neighbours to `out`.
    fn push_neighbor_cells(&self, n: usize, out: &mut Vec<u32>) {
        let c = self.coords[n];
        out.push(n as u32);
        for (dx, dy) in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)] {
            let Some(k) = self.columns.get(c.0 + dx, c.1 + dy) else { continue };
            // A column's cells are in z order (a box's side is a tall column).
            let (a, b) = (self.first[k] as usize, self.first[k + 1] as usize);
            let from = a + self.coords[a..b].partition_point(|d| d.2 < c.2 - 1);
            for (m, d) in self.coords[from..b].iter().enumerate() {
                if d.2 > c.2 + 1 {
                    break;
                }
                if from + m != n {
                    out.push((from + m) as u32);
                }
            }
        }
    }

    /// Which cell index was built: `columns` (dense) or `hashed`.
    pub fn index_kind(&self) -> &'static str {
        if matches!(self.columns, Columns::Dense { .. }) { "columns" } else { "hashed" }
    }

    /// Cell `n` and its occupied neighbours.
    fn neighbor_cells(&self, n: usize) -> &[u32] {
        &self.around[self.around_start[n] as usize..self.around_start[n + 1] as usize]
    }

    /// The distance from each given point (by its index in the caller's
    /// order) to its nearest other point among the 27 cells around it;
    /// infinite when those cells hold no other point.
    fn nearest_distances(&self, points: &[usize]) -> Vec<f32> {
        let mut position = vec![0u32; self.order.len()];
        for (k, &i) in self.order.iter().enumerate() {
            position[i as usize] = k as u32;
        }
        let mut around = Vec::with_capacity(32);
        points
            .iter()
            .map(|&i| {
                let k = position[i] as usize;
                let p = self.sorted[k];
                let mut best = f32::INFINITY;
                around.clear();
                self.push_neighbor_cells(self.cell_of[k] as usize, &mut around);
                for &m in &around {
                    let (a, b) = self.cells[m as usize];
                    for (j, q) in self.sorted[a as usize..b as usize].iter().enumerate() {
                        let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                        if d < best && a as usize + j != k {
                            best = d;
                        }
                    }
                }
                best.sqrt()
            })
            .collect()
    }

    /// For each point (in the caller's order), how many others lie within the
    /// radius, counted up to `cap` (a count of `cap` means "at least").
    pub fn neighbor_counts(&self, cap: usize) -> Vec<u32> {
        let r2 = self.radius * self.radius;
        let mut in_order = vec![0u32; self.sorted.len()];
        const CHUNK: usize = 4096;
        in_order.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
            for (j, slot) in out.iter_mut().enumerate() {
                let k = c * CHUNK + j;
                let p = self.sorted[k];
                let mut count = 0usize;
                'cells: for &m in self.neighbor_cells(self.cell_of[k] as usize) {
                    let (a, b) = self.cells[m as usize];
                    for (i, q) in self.sorted[a as usize..b as usize].iter().enumerate() {
                        let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                        if d <= r2 && a as usize + i != k {
                            count += 1;
                            if count >= cap {
                                break 'cells;
                            }
                        }
                    }
                }
                *slot = count as u32;
            }
        });
        let mut counts = vec![0; self.sorted.len()];
        for (k, &i) in self.order.iter().enumerate() {
            counts[i as usize] = in_order[k];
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
        // Each root cell's cluster size, then a label per point, then the
        // members gathered in index order: ascending without a sort, and each
        // cluster allocated once at its size.
        const NONE: u32 = u32::MAX;
        let mut size = vec![0u32; self.cells.len()];
        for n in 0..self.cells.len() {
            let kept = kept_run[n].1 - kept_run[n].0;
            if kept > 0 {
                let root = find(&mut parent, n as u32);
                parent[n] = root;
                size[root as usize] += kept;
            }
        }
        let mut slot = vec![NONE; self.cells.len()];
        let mut out: Vec<Vec<u32>> = Vec::new();
        for (root, &count) in size.iter().enumerate() {
            if count > 0 && count as usize >= min_points {
                slot[root] = out.len() as u32;
                out.push(Vec::with_capacity(count as usize));
            }
        }
        let mut label = vec![NONE; self.order.len()];
        for (k, &i) in self.order.iter().enumerate() {
            if keep[i as usize] {
                label[i as usize] = slot[parent[self.cell_of[k] as usize] as usize];
            }
        }
        for (i, &l) in label.iter().enumerate() {
            if l != NONE {
                out[l as usize].push(i as u32);
            }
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
        let s = median_spacing(&pts, 100).unwrap();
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
