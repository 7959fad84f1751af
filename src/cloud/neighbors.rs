//! Radius neighbourhoods through a kd-tree (kiddo): point spacing, radius
//! outlier removal and Euclidean clustering share one neighbour graph.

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

/// Every point's neighbours within a radius, as compressed rows.
#[derive(Debug, Clone)]
pub struct NeighborGraph {
    offsets: Vec<usize>,
    neighbors: Vec<u32>,
}

impl NeighborGraph {
    /// The neighbours of point `i` (itself excluded).
    pub fn of(&self, i: usize) -> &[u32] {
        &self.neighbors[self.offsets[i]..self.offsets[i + 1]]
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// True when the graph has no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The radius-`radius_m` neighbour graph of `points`, each point keeping at
/// most its `max_neighbors` nearest (enough to decide outliers and connect
/// clusters, and a fixed cost per point however dense the cloud).
pub fn radius_graph(tree: &Tree, points: &[[f32; 3]], radius_m: f32, max_neighbors: usize) -> NeighborGraph {
    let r2 = radius_m * radius_m;
    let n = NonZero::new(max_neighbors + 1).expect("n + 1 is not zero");
    let rows: Vec<Vec<u32>> = points
        .par_iter()
        .enumerate()
        .with_min_len(1024)
        .map(|(i, p)| {
            tree.query(p)
                .nearest_n::<SquaredEuclidean<f32>>(n)
                .within(r2)
                .unsorted()
                .execute()
                .into_iter()
                .map(|x| x.item)
                .filter(|&j| j as usize != i)
                .collect()
        })
        .collect();
    let mut offsets = Vec::with_capacity(rows.len() + 1);
    offsets.push(0);
    for r in &rows {
        offsets.push(offsets.last().copied().unwrap_or(0) + r.len());
    }
    NeighborGraph { offsets, neighbors: rows.concat() }
}

/// Radius outlier removal (PCL's `RadiusOutlierRemoval`, Open3D's
/// `remove_radius_outlier`): true for points with at least `min_neighbors`
/// others inside the graph's radius.
pub fn radius_inliers(graph: &NeighborGraph, min_neighbors: usize) -> Vec<bool> {
    (0..graph.len()).map(|i| graph.of(i).len() >= min_neighbors).collect()
}

/// Euclidean clustering (PCL's `EuclideanClusterExtraction`) over the kept
/// points: connected components of the radius graph, largest first, each a
/// list of point indices; components under `min_points` are dropped.
pub fn clusters(graph: &NeighborGraph, keep: &[bool], min_points: usize) -> Vec<Vec<u32>> {
    let mut label = vec![u32::MAX; graph.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for seed in 0..graph.len() {
        if !keep[seed] || label[seed] != u32::MAX {
            continue;
        }
        let id = out.len() as u32;
        let mut members = vec![seed as u32];
        label[seed] = id;
        stack.push(seed as u32);
        while let Some(i) = stack.pop() {
            for &j in graph.of(i as usize) {
                if keep[j as usize] && label[j as usize] == u32::MAX {
                    label[j as usize] = id;
                    members.push(j);
                    stack.push(j);
                }
            }
        }
        out.push(members);
    }
    out.retain(|c| c.len() >= min_points);
    out.sort_by_key(|c| std::cmp::Reverse(c.len()));
    out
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
        let g = radius_graph(&tree, &pts, 3.0 * s, 24);
        let keep = radius_inliers(&g, 4);
        assert!(!keep[pts.len() - 1], "the lone point is an outlier");
        let c = clusters(&g, &keep, 10);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].len(), c[1].len()), (400, 100));
    }
}
