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
        let mut d = ColumnSort::new(points, cell).nearest_distances(points, &sample);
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
    /// Coordinates in cell order, one vector per axis (so a cell's run is
    /// three contiguous slices, which the distance loops vectorise over).
    axes: [Vec<f32>; 3],
    /// The cell of each point, in cell order.
    cell_of: Vec<u32>,
    /// Each occupied cell's run in `axes`.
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

/// A column and its eight neighbours, its own first (so a cell's neighbour
/// list starts with the cells most likely within the radius).
const AROUND: [(i32, i32); 9] = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)];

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
/// Clamped to ±2^30 cells, so a neighbour cell (±1) never overflows for a
/// point kilometres away (a damaged file).
#[inline(always)]
fn floor(v: f32) -> i32 {
    let t = v.clamp(-1073741824.0, 1073741824.0) as i32;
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

/// Points ordered by their (x, y) cell column (a counting sort), cells of a
/// given side: what the spacing search needs, and the first step of a
/// [`CellGrid`].
struct ColumnSort {
    columns: Columns,
    /// Where each column's run starts in `order` (`columns + 1` entries).
    start: Vec<u32>,
    /// Point indices, column by column.
    order: Vec<u32>,
    /// Each point's column.
    point_col: Vec<u32>,
    /// Each point's cell, computed once (a `floor` per coordinate is a good
    /// part of the grid's cost, and sorting and scanning need the cell again).
    point_cell: Vec<Cell>,
}

impl ColumnSort {
    fn new(points: &[[f32; 3]], side_m: f32) -> ColumnSort {
        let inv = 1.0 / side_m;
        let cells: Vec<Cell> =
            points.iter().map(|p| (floor(p[0] * inv), floor(p[1] * inv), floor(p[2] * inv))).collect();
        let lo = cells.iter().fold((i32::MAX, i32::MAX), |a, c| (a.0.min(c.0), a.1.min(c.1)));
        let hi = cells.iter().fold((i32::MIN, i32::MIN), |a, c| (a.0.max(c.0), a.1.max(c.1)));
        let dims = (hi.0 as i64 - lo.0 as i64 + 1, hi.1 as i64 - lo.1 as i64 + 1);
        let (columns, point_col, count) = if dims.0.saturating_mul(dims.1) <= (2 * points.len() as i64).max(4096) {
            let columns = Columns::Dense { lo, dims };
            let point_col: Vec<u32> = cells.iter().map(|c| columns.get(c.0, c.1).unwrap_or(0) as u32).collect();
            (columns, point_col, (dims.0 * dims.1).max(0) as usize)
        } else {
            let mut map = rustc_hash::FxHashMap::default();
            let point_col: Vec<u32> = cells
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
        ColumnSort { columns, start, order, point_col, point_cell: cells }
    }

    /// The distance from each given point to its nearest other point in the
    /// nine columns around its own and the cell layers next to its own (the
    /// 27 cells); infinite when those hold no other point.
    fn nearest_distances(&self, points: &[[f32; 3]], query: &[usize]) -> Vec<f32> {
        query
            .iter()
            .map(|&i| {
                let p = points[i];
                let (x, y, z0) = self.point_cell[i];
                let mut best = f32::INFINITY;
                for (dx, dy) in AROUND {
                    let Some(k) = self.columns.get(x + dx, y + dy) else { continue };
                    for &j in &self.order[self.start[k] as usize..self.start[k + 1] as usize] {
                        let q = points[j as usize];
                        if (self.point_cell[j as usize].2 - z0).abs() > 1 || j as usize == i {
                            continue;
                        }
                        let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                        best = best.min(d);
                    }
                }
                best.sqrt()
            })
            .collect()
    }
}

/// How many of the points `range` of the per-axis coordinates `axes` lie
/// within `sqrt(r2)` of `p`: a branch-free loop over three contiguous slices,
/// which the compiler vectorises (a cell holds a dozen points, and an early
/// exit per point cost more in mispredicted branches than it saved).
fn count_within(p: &[f32; 3], axes: &[Vec<f32>; 3], range: std::ops::Range<usize>, r2: f32) -> usize {
    let [xs, ys, zs] = axes;
    let (xs, ys, zs) = (&xs[range.clone()], &ys[range.clone()], &zs[range]);
    xs.iter()
        .zip(ys)
        .zip(zs)
        .filter(|((x, y), z)| (p[0] - **x).powi(2) + (p[1] - **y).powi(2) + (p[2] - **z).powi(2) <= r2)
        .count()
}

impl CellGrid {
    /// Sorts `points` into cells of side `radius_m`: a counting sort by
    /// (x, y) column, then by z inside each (short) column, so a cell's
    /// neighbours are found by scanning nine columns.
    pub fn new(points: &[[f32; 3]], radius_m: f32) -> CellGrid {
        let mut grid = CellGrid::sorted(points, radius_m);
        let (coords, first) = (&grid.coords, &grid.first);
        let mut around = Vec::with_capacity(grid.cells.len() * 16);
        let mut around_start = Vec::with_capacity(grid.cells.len() + 1);
        around_start.push(0);
        // Cells lie column by column, z ascending inside each: walking a
        // column's cells upwards, each neighbour column's window of z − 1 ..
        // z + 1 only moves up, so one cursor per neighbour column replaces a
        // lookup and a binary search per cell.
        for k in 0..first.len() - 1 {
            let (a, b) = (first[k] as usize, first[k + 1] as usize);
            if a == b {
                continue;
            }
            let (x, y) = (coords[a].0, coords[a].1);
            let mut windows = [(0usize, 0usize); 9];
            let mut used = 0;
            for (dx, dy) in AROUND {
                if let Some(c) = grid.columns.get(x + dx, y + dy) {
                    windows[used] = (first[c] as usize, first[c + 1] as usize);
                    used += 1;
                }
            }
            for n in a..b {
                let z = coords[n].2;
                around.push(n as u32);
                for w in &mut windows[..used] {
                    while w.0 < w.1 && coords[w.0].2 < z - 1 {
                        w.0 += 1;
                    }
                    let mut m = w.0;
                    while m < w.1 && coords[m].2 <= z + 1 {
                        if m != n {
                            around.push(m as u32);
                        }
                        m += 1;
                    }
                }
                around_start.push(around.len() as u32);
            }
        }
        grid.around = around;
        grid.around_start = around_start;
        grid
    }

    /// The points sorted into cells, without the neighbour table.
    fn sorted(points: &[[f32; 3]], radius_m: f32) -> CellGrid {
        let ColumnSort { columns, start, mut order, point_col, point_cell } = ColumnSort::new(points, radius_m);
        let count = start.len() - 1;
        let mut s = 0;
        while s < order.len() {
            let e = start[point_col[order[s] as usize] as usize + 1] as usize;
            if e - s > 1 {
                order[s..e].sort_unstable_by_key(|&i| point_cell[i as usize].2);
            }
            s = e;
        }
        let axes: [Vec<f32>; 3] = std::array::from_fn(|a| order.iter().map(|&i| points[i as usize][a]).collect());
        let mut cells: Vec<(u32, u32)> = Vec::new();
        let mut coords = Vec::new();
        let mut cell_col = Vec::new();
        let mut cell_of = Vec::with_capacity(order.len());
        for (s, &i) in order.iter().enumerate() {
            let c = point_cell[i as usize];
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
            axes,
            cell_of,
            cells,
            coords,
            columns,
            first,
            around_start: Vec::new(),
            around: Vec::new(),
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

    /// For each point (in the caller's order), how many others lie within the
    /// radius, counted up to `cap` (a count of `cap` means "at least").
    pub fn neighbor_counts(&self, cap: usize) -> Vec<u32> {
        let r2 = self.radius * self.radius;
        let [xs, ys, zs] = &self.axes;
        let mut in_order = vec![0u32; xs.len()];
        const CHUNK: usize = 4096;
        in_order.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
            for (j, slot) in out.iter_mut().enumerate() {
                let k = c * CHUNK + j;
                let p = [xs[k], ys[k], zs[k]];
                // A whole cell at a time; the point itself is counted in its
                // own cell, which comes first, and taken off at the end.
                let mut count = 0usize;
                for &m in self.neighbor_cells(self.cell_of[k] as usize) {
                    let (a, b) = (self.cells[m as usize].0 as usize, self.cells[m as usize].1 as usize);
                    count += count_within(&p, &self.axes, a..b, r2);
                    if count > cap {
                        break;
                    }
                }
                *slot = count.saturating_sub(1).min(cap) as u32;
            }
        });
        let mut counts = vec![0; xs.len()];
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
        let [xs, ys, zs] = &self.axes;
        let mut kept_pts: Vec<[f32; 3]> = Vec::with_capacity(xs.len());
        let mut kept_run: Vec<(u32, u32)> = Vec::with_capacity(self.cells.len());
        for &(s, e) in &self.cells {
            let start = kept_pts.len() as u32;
            kept_pts.extend(
                (s as usize..e as usize)
                    .filter(|&k| keep.get(self.order[k] as usize).copied().unwrap_or(false))
                    .map(|k| [xs[k], ys[k], zs[k]]),
            );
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
            // Only this loop's own unions move n's root, so it is found once.
            let mut ra = find(&mut parent, n as u32);
            for &m in self.neighbor_cells(n).iter().skip(1).filter(|&&m| m as usize > n) {
                let rb = find(&mut parent, m);
                if ra == rb {
                    continue;
                }
                let b = cell_pts(m as usize);
                // Scalar with an early exit: touching cells are found within
                // a few points (the vectorised `count_within` measured no faster here).
                let touch = a.iter().any(|p| {
                    b.iter().any(|q| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2) <= r2)
                });
                if touch {
                    parent[ra.max(rb) as usize] = ra.min(rb);
                    ra = ra.min(rb);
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
    fn neighbour_counts_and_spacing_equal_a_brute_force_search() {
        // A floor patch, a wall (tall columns) and loose points, scattered.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut pts: Vec<[f32; 3]> = Vec::new();
        for _ in 0..1500 {
            pts.push([rng.random_range(0.0..0.1), rng.random_range(0.0..0.1), rng.random_range(0.0..0.002)]);
            pts.push([0.05 + rng.random_range(-0.001..0.001), rng.random_range(0.0..0.1), rng.random_range(0.0..0.1)]);
        }
        for _ in 0..100 {
            pts.push([rng.random_range(-0.1..0.2), rng.random_range(-0.1..0.2), rng.random_range(-0.1..0.2)]);
        }
        let r = 0.006f32;
        let d2 = |p: &[f32; 3], q: &[f32; 3]| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
        let brute: Vec<u32> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| pts.iter().enumerate().filter(|&(j, q)| j != i && d2(p, q) <= r * r).count() as u32)
            .collect();
        assert_eq!(CellGrid::new(&pts, r).neighbor_counts(usize::MAX), brute);
        let mut nearest: Vec<f32> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let m = pts
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(_, q)| d2(p, q))
                    .fold(f32::INFINITY, f32::min);
                m.sqrt()
            })
            .collect();
        let mid = nearest.len() / 2;
        let exact = *nearest.select_nth_unstable_by(mid, f32::total_cmp).1;
        let est = median_spacing(&pts, pts.len()).unwrap();
        assert!((est - exact).abs() < 1e-7, "{est} vs {exact}");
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
