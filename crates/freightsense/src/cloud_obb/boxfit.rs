//! The pose of rectangular boxes on a platform from a point cloud in the
//! platform frame (`cloud-obb`).
//!
//! Steps, each its own function: pass-through crop above the surface, one
//! radius-neighbour graph serving radius outlier removal and Euclidean
//! clustering, the top surface of each cluster (the densest height layer,
//! refitted as a plane), the top points re-projected along their camera rays
//! onto that plane (which cancels the depth noise laterally), a 2D opening that
//! keeps only a box-wide top face, the minimum-area rectangle, per-side
//! boundary points, the paper's repeated-RANSAC edge lines, and a final
//! rectangle fit with one shared orientation for all four sides.

use super::filter::{Crop, crop, grey_level};
use super::lattice::{Bracket, Lattice, bracket_angle, bracket_offset, side_normals};
use super::neighbors;
use crate::cloud::{PointCloud, p64};
use crate::cloud_obb::seams::{SeamParams, split_touching};
use crate::error::{Error, ErrorKind, Result};
use crate::geometry::plane::mean_and_covariance;
use crate::geometry::rect::{P2, Rect2, fit_shared_orientation, min_area_rect, ransac_line, rect_from_offsets};
use crate::geometry::{Plane, wrap_square_yaw_deg, wrap_yaw_deg};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::Serialize;

/// Tuning of [`fit_boxes`]; `Default` is what the CLI uses.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxParams {
    /// The volume kept above the surface.
    pub crop: Crop,
    /// Neighbour radius; `None` scales it from the cloud's spacing.
    pub radius_m: Option<f32>,
    /// Radius = this × median nearest-neighbour spacing when not given.
    pub radius_spacing_factor: f32,
    /// Radius outlier removal: fewer neighbours than this and a point goes.
    pub min_neighbors: usize,
    /// Clusters with fewer points are dropped as debris.
    pub min_cluster_points: usize,
    /// A box's top face must be at least this wide; thinner objects
    /// (a standing laptop, a board on edge) leave only a strip in their
    /// top layer and are rejected.
    pub min_top_width_m: f64,
    /// Long and short sides closer than this make the box square.
    pub square_tolerance_m: f64,
    /// The camera's orientation in the platform frame: its `x` axis gives the
    /// pixel lattice's angle for the sampling-bias correction of the edges,
    /// and the points' rays in its frame the lattice itself
    /// ([`super::lattice`]).
    pub camera_rotation: UnitQuaternion<f64>,
    /// RNG seed of the RANSAC steps.
    pub seed: u64,
    /// Touching boxes: what counts as a seam between them; `None` (the
    /// default): a cluster is one box. Not yet on by default: on the
    /// development split it separates a third of touching cartons
    /// (docs/BENCHMARKS.md, touching boxes).
    pub seams: Option<SeamParams>,
}

impl Default for BoxParams {
    fn default() -> Self {
        BoxParams {
            crop: Crop { min_z_m: 0.02, max_z_m: 1.5, x_m: None, y_m: None },
            radius_m: None,
            radius_spacing_factor: 3.0,
            min_neighbors: 6,
            min_cluster_points: 100,
            min_top_width_m: 0.04,
            square_tolerance_m: 0.01,
            camera_rotation: UnitQuaternion::identity(),
            seed: 1,
            seams: None,
        }
    }
}

/// One RANSAC edge line of a box's top face.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Edge {
    /// First end point (platform frame, on the top plane), metres.
    pub start_m: [f64; 3],
    /// Second end point, metres.
    pub end_m: [f64; 3],
    /// Length of the supported segment, metres.
    pub length_m: f64,
    /// Direction in the platform XY plane, wrapped to `[-90, 90)`, degrees.
    pub direction_deg: f64,
    /// Boundary points on the line.
    pub inliers: usize,
    /// RMS distance of those points from the line, metres.
    pub rms_m: f64,
}

/// One box found on the platform.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BoxFit {
    /// Yaw of the long top edge, CCW from platform `+x`, `[-90, 90)` (or
    /// `[-45, 45)` when square), degrees.
    pub yaw_deg: f64,
    /// Long and short side equal within the tolerance.
    pub square: bool,
    /// Centre of the top face, platform frame, metres.
    pub center_m: [f64; 3],
    /// Long side, short side, height of the top above the surface, metres.
    pub size_m: [f64; 3],
    /// Axis-aligned bounds of the box's points, metres.
    pub aabb_min_m: [f64; 3],
    /// Axis-aligned bounds of the box's points, metres.
    pub aabb_max_m: [f64; 3],
    /// The repeated-RANSAC edge lines of the top face, longest first.
    pub edges: Vec<Edge>,
    /// Points of the box's cluster after filtering.
    pub points_used: usize,
    /// Points of the top face used for the rectangle.
    pub top_points_count: usize,
    /// Yaw of the 3D PCA major axis (the paper's OBB), degrees.
    pub pca_yaw_deg: f64,
    /// Tilt of the fitted top plane from the platform, degrees.
    pub top_tilt_deg: f64,
    /// RMS of the top points from the top plane (depth noise), metres.
    pub top_rms_m: f64,
    /// How the yaw was obtained.
    pub method: &'static str,
    /// The fitted top rectangle (long side first), for drawing.
    #[serde(skip)]
    pub rect: Rect2,
    /// The cluster's points, for drawing (moved in by `fit_boxes_above`).
    #[serde(skip)]
    pub cluster: Vec<[f32; 3]>,
}

/// A cluster above the surface that is not reported as a box, and why.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Rejected {
    /// Points in the cluster.
    pub points_count: usize,
    /// Centroid, metres.
    pub centroid_m: [f64; 3],
    /// Direction of the cluster's main horizontal axis (2D PCA of its
    /// footprint), `[-90, 90)`, degrees: how a standing object is turned.
    pub axis_deg: f64,
    /// Why it is not a box.
    pub reason: String,
}

/// What the filtering did, for the report.
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct FilterStats {
    /// Points given.
    pub input_count: usize,
    /// Points inside the pass-through volume.
    pub above_surface_count: usize,
    /// Points removed by radius outlier removal.
    pub outlier_count: usize,
    /// Median nearest-neighbour spacing above the surface, metres.
    pub spacing_m: f64,
    /// Neighbour radius used, metres.
    pub radius_m: f64,
    /// Neighbours a point needs to stay.
    pub min_neighbor_count: usize,
    /// Clusters found.
    pub cluster_count: usize,
}

/// Everything [`fit_boxes`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxesResult {
    /// Boxes, largest top face first.
    pub boxes: Vec<BoxFit>,
    /// Clusters that are not boxes.
    pub rejected: Vec<Rejected>,
    /// Filter figures.
    pub stats: FilterStats,
    /// The points kept above the surface, for drawing.
    pub kept: Vec<[f32; 3]>,
}

/// Finds the boxes in a platform-frame cloud seen from `camera_origin` (the
/// camera centre in the platform frame; rays from it re-project the top points).
pub fn fit_boxes(cloud: &PointCloud, camera_origin: &Point3<f64>, params: &BoxParams) -> Result<BoxesResult> {
    let above = crop(cloud, &params.crop);
    fit_boxes_above(above.points, above.colors, cloud.len(), camera_origin, params)
}

/// [`fit_boxes`] on the points already cropped to `params.crop` (of a cloud
/// of `input_count` points), with their colours when the cloud has them.
pub fn fit_boxes_above(
    pts: Vec<[f32; 3]>,
    colors: Option<Vec<[u8; 3]>>,
    input_count: usize,
    camera_origin: &Point3<f64>,
    params: &BoxParams,
) -> Result<BoxesResult> {
    let mut stats = FilterStats { input_count, above_surface_count: pts.len(), ..Default::default() };
    if pts.len() < params.min_cluster_points.max(3) {
        return Err(Error::not_found(
            ErrorKind::NoBox,
            format!(
                "no box above the surface: {} of {} points lie between {} m and {} m above it",
                pts.len(),
                input_count,
                params.crop.min_z_m,
                params.crop.max_z_m
            ),
        ));
    }

    let Clustering { spacing, keep, clusters } = cluster(&pts, params, &mut stats);
    // Touching boxes make one cluster: cut along the seams between them.
    let clusters: Vec<Vec<u32>> = match &params.seams {
        None => clusters,
        Some(seams) => clusters
            .into_par_iter()
            .flat_map_iter(|members| {
                let cluster: Vec<[f32; 3]> = members.iter().map(|&i| pts[i as usize]).collect();
                let shade: Option<Vec<f32>> = colors
                    .as_ref()
                    .filter(|c| c.len() == pts.len())
                    .map(|c| members.iter().map(|&i| grey_level(c[i as usize])).collect());
                let split = split_touching(&cluster, shade.as_deref(), spacing as f64, seams);
                if split.pieces == 1 {
                    return vec![members];
                }
                split
                    .members()
                    .into_iter()
                    .map(|piece| piece.iter().map(|&k| members[k as usize]).collect::<Vec<u32>>())
                    .filter(|piece| piece.len() >= params.min_cluster_points)
                    .collect()
            })
            .collect(),
    };

    // Clusters are independent: one per worker.
    let fits: Vec<std::result::Result<BoxFit, Rejected>> = clusters
        .par_iter()
        .enumerate()
        .map(|(k, members)| {
            let cluster: Vec<[f32; 3]> = members.iter().map(|&i| pts[i as usize]).collect();
            match fit_one(&cluster, camera_origin, params, params.seed.wrapping_add(k as u64)) {
                Ok(fit) => Ok(BoxFit { cluster, ..fit }),
                Err(reason) => {
                    let pts: Vec<Point3<f64>> = cluster.iter().map(p64).collect();
                    let c = mean_and_covariance(pts.iter()).0;
                    let axis_deg = footprint_axis_deg(&pts);
                    Err(Rejected { points_count: cluster.len(), centroid_m: [c.x, c.y, c.z], axis_deg, reason })
                }
            }
        })
        .collect();
    let mut boxes = Vec::new();
    let mut rejected = Vec::new();
    for f in fits {
        match f {
            Ok(b) => boxes.push(b),
            Err(r) => rejected.push(r),
        }
    }
    if boxes.is_empty() {
        let why = if rejected.is_empty() {
            format!("no cluster of at least {} points above the surface", params.min_cluster_points)
        } else {
            format!("{} object(s) above the surface, none box-shaped: {}", rejected.len(), rejected[0].reason)
        };
        return Err(Error::not_found(ErrorKind::NoBox, format!("no box found: {why}")));
    }
    boxes.sort_by(|a, b| (b.size_m[0] * b.size_m[1]).total_cmp(&(a.size_m[0] * a.size_m[1])));
    // `keep` has one flag per point (neighbour counts of these points); a missing one drops it.
    let mut kept = pts;
    let mut flags = keep.iter();
    kept.retain(|_| flags.next().copied().unwrap_or(false));
    Ok(BoxesResult { boxes, rejected, stats, kept })
}

/// The points above the surface in objects: the sampling, which points
/// survived radius outlier removal, and the Euclidean clusters.
pub(crate) struct Clustering {
    /// Median nearest-neighbour spacing, metres.
    pub spacing: f32,
    /// Per point: kept by the outlier removal.
    pub keep: Vec<bool>,
    /// Point indices per cluster, largest first.
    pub clusters: Vec<Vec<u32>>,
}

/// Radius outlier removal and Euclidean clustering on one radius-neighbour
/// graph at `params`' radius, the figures written into `stats`.
pub(crate) fn cluster(pts: &[[f32; 3]], params: &BoxParams, stats: &mut FilterStats) -> Clustering {
    let spacing = neighbors::median_spacing(pts, 2000).unwrap_or(0.005).max(1e-4);
    let radius = params.radius_m.unwrap_or(params.radius_spacing_factor * spacing);
    let grid = neighbors::CellGrid::new(pts, radius);
    let keep: Vec<bool> =
        grid.neighbor_counts(params.min_neighbors).iter().map(|&c| c as usize >= params.min_neighbors).collect();
    stats.spacing_m = spacing as f64;
    stats.radius_m = radius as f64;
    stats.min_neighbor_count = params.min_neighbors;
    stats.outlier_count = keep.iter().filter(|k| !**k).count();
    let clusters = grid.clusters(&keep, params.min_cluster_points);
    stats.cluster_count = clusters.len();
    Clustering { spacing, keep, clusters }
}

/// The height of the densest layer of `z` values (the top face of a box
/// seen from above: its points pile up at one height, the sides spread out).
pub(crate) fn top_layer_height(z: &[f64], bin_m: f64) -> f64 {
    let lo = z.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = z.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // Capped: a cluster kilometres tall (a hostile file) piles into the last bin, not into memory.
    let n = (((hi - lo) / bin_m).ceil() as usize).clamp(1, 1 << 20) + 1;
    let mut hist = vec![0u32; n];
    for &v in z {
        hist[(((v - lo) / bin_m) as usize).min(n - 1)] += 1;
    }
    let smooth = |i: usize| -> u32 {
        2 * hist[i] + if i > 0 { hist[i - 1] } else { 0 } + if i + 1 < n { hist[i + 1] } else { 0 }
    };
    let peak = (0..n).max_by_key(|&i| (smooth(i), i)).unwrap_or(0);
    lo + (peak as f64 + 0.5) * bin_m
}

/// The items of a filtered iterator, in a vector allocated once at the
/// filter's bound: growing one instead copies it at each step, and the
/// capacity never written is never touched.
fn collect_within<T>(bound: usize, items: impl Iterator<Item = T>) -> Vec<T> {
    let mut v = Vec::with_capacity(bound);
    v.extend(items);
    v
}

fn median(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f64::total_cmp);
    v[mid]
}

/// One cluster's box: top face, edges, rectangle; the reason when it is no box.
pub(crate) fn fit_one(
    cluster: &[[f32; 3]],
    origin: &Point3<f64>,
    params: &BoxParams,
    seed: u64,
) -> std::result::Result<BoxFit, String> {
    let pts: Vec<Point3<f64>> = cluster.iter().map(p64).collect();
    let (top_plane, top_idx, top_rms) = top_surface(&pts)?;
    if top_plane.normal.z < 0.7 {
        return Err(format!(
            "its top layer is tilted {:.0}° from the platform",
            top_plane.normal.z.acos().to_degrees()
        ));
    }
    // Each top point moved along its camera ray onto the top plane: the depth
    // error is along the ray, so this leaves only the pixel position.
    let to_camera = params.camera_rotation.inverse();
    let top: Vec<TopPoint> = collect_within(
        top_idx.len(),
        top_idx.iter().filter_map(|&i| {
            let ray = pts[i] - origin;
            let flat = top_plane.intersect_ray(origin, &ray)?;
            let r = to_camera * ray;
            Some(TopPoint {
                flat: P2::new(flat.x, flat.y),
                residual: top_plane.signed_distance(&pts[i]) / top_plane.normal.z,
                ray_h: P2::new(ray.x, ray.y),
                ray_v: -ray.z,
                image: [r.x / r.z, r.y / r.z],
            })
        }),
    );
    let flat: Vec<P2> = top.iter().map(|t| t.flat).collect();
    let first = min_area_rect(&flat).ok_or("its top layer has no area")?;
    let spacing = (first.area() / flat.len() as f64).sqrt();
    let keep = open_top_face(&flat, spacing, params.min_top_width_m).ok_or_else(|| {
        format!("no part of its top layer is {} m wide (a thin upright object, not a box)", params.min_top_width_m)
    })?;
    // Filtered in place: these vectors hold every top point, and fresh pages
    // cost more than the copy (a page fault per 4 KiB).
    let (top, face) = {
        let (mut top, mut flat) = (top, flat);
        // `keep` is ascending, so each point moves down or stays.
        for (j, &i) in keep.iter().enumerate() {
            top[j] = top[i];
            flat[j] = flat[i];
        }
        top.truncate(keep.len());
        flat.truncate(keep.len());
        (top, flat)
    };
    let rect0 = min_area_rect(&face).ok_or("its top face has no area")?.long_first();
    let spacing = (rect0.area() / face.len() as f64).sqrt();
    let sides = boundary_points(&face, &rect0, spacing);
    let edges = ransac_edges(&sides.concat(), spacing, &top_plane, seed);
    let nadir = P2::new(origin.x, origin.y);
    let lattice_x = params.camera_rotation * Vector3::x();
    let lattice_angle = lattice_x.y.atan2(lattice_x.x);
    let (rect, outline_sigma) =
        refine_rect(&top, &sides, &rect0, spacing, lattice_angle, &nadir, top_rms).unwrap_or((rect0, f64::INFINITY));
    let (rect, method) = match on_lattice(
        &pts,
        &top,
        (&rect, outline_sigma),
        spacing,
        &top_plane,
        origin,
        &params.camera_rotation,
        &nadir,
        top_rms,
    ) {
        Some(r) => (r, "top-face rectangle (edges bracketed on the pixel lattice, shared orientation)"),
        None => (rect, "top-face rectangle (shared-orientation fit of the four sides)"),
    };
    let rect = rect.long_first();
    let long = 2.0 * rect.half[0];
    let short = 2.0 * rect.half[1];
    let square = long - short < params.square_tolerance_m;
    let raw_yaw = rect.angle_rad.to_degrees();
    let yaw = if square { wrap_square_yaw_deg(raw_yaw) } else { wrap_yaw_deg(raw_yaw) };
    let top_z =
        (top_plane.d - top_plane.normal.x * rect.center.x - top_plane.normal.y * rect.center.y) / top_plane.normal.z;
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in &pts {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    Ok(BoxFit {
        yaw_deg: yaw,
        square,
        center_m: [rect.center.x, rect.center.y, top_z],
        size_m: [long, short, top_z],
        aabb_min_m: lo,
        aabb_max_m: hi,
        edges,
        points_used: pts.len(),
        top_points_count: top.len(),
        pca_yaw_deg: pca_yaw_deg(&pts),
        top_tilt_deg: top_plane.normal.z.clamp(-1.0, 1.0).acos().to_degrees(),
        top_rms_m: top_rms,
        method,
        rect,
        cluster: Vec::new(),
    })
}

/// The top face as a plane, the indices of its points and their RMS distance.
pub(crate) fn top_surface(pts: &[Point3<f64>]) -> std::result::Result<(Plane, Vec<usize>, f64), String> {
    let z: Vec<f64> = pts.iter().map(|p| p.z).collect();
    let peak = top_layer_height(&z, 0.004);
    // The noise of this layer sets its thickness (D455 noise grows with range).
    let mut near = collect_within(z.len(), z.iter().copied().filter(|v| (v - peak).abs() < 0.03));
    if near.len() < 10 {
        return Err("no dense top layer".into());
    }
    let med = median(&mut near);
    let mut dev: Vec<f64> = near.iter().map(|v| (v - med).abs()).collect();
    let sigma = 1.4826 * median(&mut dev);
    let band = (3.0 * sigma).clamp(0.003, 0.04);
    let mut idx = collect_within(pts.len(), (0..pts.len()).filter(|&i| (z[i] - med).abs() < band));
    let up = Point3::new(0.0, 0.0, 1e6);
    // 8000 points fix a plane to a small fraction of a millimetre; more only cost time.
    let fit = |idx: &[usize]| -> Option<Plane> {
        let step = idx.len().div_ceil(8000);
        Some(Plane::fit(idx.iter().step_by(step).map(|&i| &pts[i]))?.facing(&up))
    };
    let mut plane = fit(&idx).ok_or("top layer is degenerate")?;
    for _ in 0..2 {
        idx.clear();
        idx.extend((0..pts.len()).filter(|&i| plane.signed_distance(&pts[i]).abs() < band));
        plane = fit(&idx).ok_or("top layer is degenerate")?;
    }
    // A box rests level on the platform unless its points say otherwise: on
    // a small face, depth noise correlated over tens of pixels tilts a free
    // fit by degrees and its band then loses part of the face. The level
    // plane at the layer's median height competes with the fit: it is the
    // top when it holds as many points in the band, or when the fit's tilt
    // changes the height across the face by less than three times the
    // noise (a tilt the points cannot tell from noise).
    let mut at: Vec<f64> = idx.iter().map(|&i| z[i]).collect();
    let level = Plane { normal: Vector3::z_axis(), d: median(&mut at) };
    let level_idx = collect_within(pts.len(), (0..pts.len()).filter(|&i| (z[i] - level.d).abs() < band));
    let fit_rms = (idx.iter().map(|&i| plane.signed_distance(&pts[i]).powi(2)).sum::<f64>() / idx.len() as f64).sqrt();
    let (cx, cy) = idx.iter().fold((0.0, 0.0), |(x, y), &i| (x + pts[i].x, y + pts[i].y));
    let (cx, cy) = (cx / idx.len() as f64, cy / idx.len() as f64);
    let radius =
        (idx.iter().map(|&i| (pts[i].x - cx).powi(2) + (pts[i].y - cy).powi(2)).sum::<f64>() / idx.len() as f64).sqrt();
    let rise = radius * plane.normal.z.clamp(-1.0, 1.0).acos().tan();
    if level_idx.len() >= idx.len() || rise < 3.0 * fit_rms {
        let rms = (level_idx.iter().map(|&i| level.signed_distance(&pts[i]).powi(2)).sum::<f64>()
            / level_idx.len() as f64)
            .sqrt();
        return Ok((level, level_idx, rms));
    }
    Ok((plane, idx, fit_rms))
}

/// The top face within the top layer: the layer is eroded on an occupancy
/// grid by a disk of half `min_width` (a chamfer distance transform), the
/// largest connected core is kept, and
/// the face is every top point inside the core's minimum-area rectangle grown
/// back by the erosion radius and one cell. Strips thinner than `min_width`
/// (the top layer of an upright board) vanish; the rectangle keeps the face's
/// corners, which a grid opening would round off. Returns point indices,
/// ascending.
fn open_top_face(points: &[P2], spacing: f64, min_width: f64) -> Option<Vec<usize>> {
    let cell = 2.0 * spacing.max(1e-4);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in points {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    let w = ((x1 - x0) / cell) as usize + 1;
    let h = ((y1 - y0) / cell) as usize + 1;
    if w.saturating_mul(h) > 16_000_000 {
        return None;
    }
    let cell_of: Vec<u32> =
        points.iter().map(|p| (((p.y - y0) / cell) as usize * w + ((p.x - x0) / cell) as usize) as u32).collect();
    let mut occ = vec![false; w * h];
    for &c in &cell_of {
        occ[c as usize] = true;
    }
    fill_holes(&mut occ, w, h);
    let r = ((min_width / 2.0) / cell).ceil() as i64;
    let dist = chamfer_distance(&occ, w, h);
    // Chamfer 3-4 units: 3 per cell step.
    let eroded: Vec<bool> = dist.iter().map(|&d| d as i64 > 3 * r).collect();
    let core = largest_component(&eroded, w, h)?;
    let core_pts =
        collect_within(points.len(), points.iter().zip(&cell_of).filter(|(_, c)| core[**c as usize]).map(|(p, _)| *p));
    let mut rect = min_area_rect(&core_pts)?;
    let grow = r as f64 * cell + cell;
    rect.half[0] += grow;
    rect.half[1] += grow;
    let (a, b) = rect.axes();
    let keep = collect_within(
        points.len(),
        (0..points.len()).filter(|&i| {
            let d = points[i] - rect.center;
            d.dot(&a).abs() <= rect.half[0] && d.dot(&b).abs() <= rect.half[1]
        }),
    );
    (keep.len() >= 10).then_some(keep)
}

/// Marks occupied every empty cell that no path of empty cells joins to the
/// grid's border: the holes a stereo camera leaves inside a face (dark print,
/// a label's barcode, glossy tape), which would otherwise cut the eroded
/// face into pieces.
pub(crate) fn fill_holes(occ: &mut [bool], w: usize, h: usize) {
    let mut outside = vec![false; w * h];
    let mut stack: Vec<usize> = (0..w * h)
        .filter(|&i| {
            let (x, y) = (i % w, i / w);
            !occ[i] && (x == 0 || y == 0 || x + 1 == w || y + 1 == h)
        })
        .collect();
    for &i in &stack {
        outside[i] = true;
    }
    while let Some(i) = stack.pop() {
        let (x, y) = (i % w, i / w);
        let mut visit = |j: usize| {
            if !occ[j] && !outside[j] {
                outside[j] = true;
                stack.push(j);
            }
        };
        if x > 0 {
            visit(i - 1);
        }
        if x + 1 < w {
            visit(i + 1);
        }
        if y > 0 {
            visit(i - w);
        }
        if y + 1 < h {
            visit(i + w);
        }
    }
    for (o, out) in occ.iter_mut().zip(&outside) {
        *o |= !out;
    }
}

/// Chamfer (3-4) distance of every occupied cell to the nearest empty cell
/// or the grid's border, in thirds of a cell: two raster passes, so eroding by
/// a disk costs the same whatever its radius.
pub(crate) fn chamfer_distance(occ: &[bool], w: usize, h: usize) -> Vec<u32> {
    let mut d: Vec<u32> = occ.iter().map(|&o| if o { u32::MAX / 2 } else { 0 }).collect();
    let at = |d: &[u32], x: isize, y: isize| -> u32 {
        if x < 0 || y < 0 || x >= w as isize || y >= h as isize { 0 } else { d[y as usize * w + x as usize] }
    };
    for y in 0..h as isize {
        for x in 0..w as isize {
            let i = y as usize * w + x as usize;
            if d[i] == 0 {
                continue;
            }
            let m = (at(&d, x - 1, y) + 3)
                .min(at(&d, x, y - 1) + 3)
                .min(at(&d, x - 1, y - 1) + 4)
                .min(at(&d, x + 1, y - 1) + 4);
            d[i] = d[i].min(m);
        }
    }
    for y in (0..h as isize).rev() {
        for x in (0..w as isize).rev() {
            let i = y as usize * w + x as usize;
            if d[i] == 0 {
                continue;
            }
            let m = (at(&d, x + 1, y) + 3)
                .min(at(&d, x, y + 1) + 3)
                .min(at(&d, x + 1, y + 1) + 4)
                .min(at(&d, x - 1, y + 1) + 4);
            d[i] = d[i].min(m);
        }
    }
    d
}

fn largest_component(grid: &[bool], w: usize, h: usize) -> Option<Vec<bool>> {
    let mut label = vec![0u32; w * h];
    let mut best = (0usize, 0u32);
    let mut next = 1;
    let mut stack = Vec::new();
    for s in 0..w * h {
        if !grid[s] || label[s] != 0 {
            continue;
        }
        let mut size = 0;
        label[s] = next;
        stack.push(s);
        while let Some(i) = stack.pop() {
            size += 1;
            let (x, y) = ((i % w) as isize, (i / w) as isize);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
                        let j = ny as usize * w + nx as usize;
                        if grid[j] && label[j] == 0 {
                            label[j] = next;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        if size > best.0 {
            best = (size, next);
        }
        next += 1;
    }
    (best.0 > 0).then(|| label.iter().map(|&l| l == best.1).collect())
}

/// For each side of `rect`, the outermost point of every `spacing`-wide bin
/// along it (corners excluded): the face's outline, one point per bin.
fn boundary_points(points: &[P2], rect: &Rect2, spacing: f64) -> [Vec<P2>; 4] {
    std::array::from_fn(|s| side_outline(points, rect, s, spacing, 4.0 * spacing))
}

/// The outermost point of every `spacing`-wide bin along side `s`, among the
/// points from 4 spacings inside the side to `max_offset` beyond it.
fn side_outline(points: &[P2], rect: &Rect2, s: usize, spacing: f64, max_offset: f64) -> Vec<P2> {
    let band = 4.0 * spacing;
    let margin = 3.0 * spacing;
    let side = rect.side(s);
    let normal = P2::new(side.dir.y, -side.dir.x); // outward: the side's direction turned clockwise
    let half_len = if s.is_multiple_of(2) { rect.half[1] } else { rect.half[0] };
    let bins = ((2.0 * half_len) / spacing).ceil().max(1.0) as usize;
    let mut best: Vec<Option<(f64, P2)>> = vec![None; bins];
    for p in points {
        let d = p - side.point;
        let off = d.dot(&normal);
        let t = d.dot(&side.dir) + half_len;
        if off < -band || off > max_offset || t < margin || t > 2.0 * half_len - margin {
            continue;
        }
        let b = ((t / spacing) as usize).min(bins - 1);
        if best[b].is_none_or(|(o, _)| off > o) {
            best[b] = Some((off, *p));
        }
    }
    best.into_iter().flatten().map(|(_, p)| p).collect()
}

/// The paper's edge lines: RANSAC the longest line, take its inliers away,
/// repeat until four edges are found or too few points remain.
fn ransac_edges(boundary: &[P2], spacing: f64, top: &Plane, seed: u64) -> Vec<Edge> {
    let mut rest: Vec<P2> = boundary.to_vec();
    let mut edges = Vec::new();
    let height = |p: &P2| (top.d - top.normal.x * p.x - top.normal.y * p.y) / top.normal.z;
    for k in 0..4 {
        if rest.len() < 6 {
            break;
        }
        let Some(found) = ransac_line(&rest, 1.0 * spacing, 200, seed.wrapping_mul(31).wrapping_add(k)) else { break };
        if found.inliers.len() < 6 {
            break;
        }
        let inl: Vec<P2> = found.inliers.iter().map(|&i| rest[i]).collect();
        let (a, b) = found.line.segment(&inl);
        let rms = (inl.iter().map(|p| found.line.distance(p).powi(2)).sum::<f64>() / inl.len() as f64).sqrt();
        edges.push(Edge {
            start_m: [a.x, a.y, height(&a)],
            end_m: [b.x, b.y, height(&b)],
            length_m: (b - a).norm(),
            direction_deg: wrap_yaw_deg(found.line.dir.y.atan2(found.line.dir.x).to_degrees()),
            inliers: inl.len(),
            rms_m: rms,
        });
        let mut is_in = vec![false; rest.len()];
        for &i in &found.inliers {
            is_in[i] = true;
        }
        rest = rest.iter().zip(&is_in).filter(|(_, d)| !**d).map(|(p, _)| *p).collect();
    }
    edges
}

/// A point of the top face: its ray-projected position, its height above the
/// top plane as measured, and its camera ray (horizontal part, and how far it
/// drops), which tells how a point of a side face would project.
#[derive(Debug, Clone, Copy)]
struct TopPoint {
    flat: P2,
    residual: f64,
    ray_h: P2,
    ray_v: f64,
    image: [f64; 2],
}

/// The top rectangle. The camera sees the side faces that face it; their upper
/// points fall inside the top layer's noise band and, projected along their
/// rays, land outside the true edge, in a strip along it. The strip runs
/// parallel to the edge, so every side's outline serves the shared
/// orientation; the offsets differ: a side whose face is hidden has a clean
/// depth edge (its outermost points plus the mean sampling gap, half the
/// lattice step across the side), a visible side's edge comes from
/// [`visible_edge_offset`].
fn refine_rect(
    top: &[TopPoint],
    sides: &[Vec<P2>; 4],
    start: &Rect2,
    spacing: f64,
    lattice_angle: f64,
    nadir: &P2,
    sigma: f64,
) -> Option<(Rect2, f64)> {
    let visible: [bool; 4] = std::array::from_fn(|s| side_visible(start, s, nadir));
    let mut sets: [Vec<P2>; 4] = sides.clone();
    let mut rect = *start;
    for _ in 0..3 {
        let (a, offsets) = fit_shared_orientation(&sets, rect.angle_rad)?;
        let rel = a.y.atan2(a.x) - lattice_angle;
        // The step across a side is the same for both axes: |cos| and |sin| swap.
        let gap = 0.5 * spacing * rel.cos().abs().max(rel.sin().abs());
        let turned = Rect2 { angle_rad: a.y.atan2(a.x), ..rect };
        let o: [f64; 4] = std::array::from_fn(|s| match offsets[s] {
            Some(off) if !visible[s] => off + gap,
            _ => {
                let line = turned.side(s);
                let normal = P2::new(line.dir.y, -line.dir.x);
                line.point.dot(&normal) + visible_edge_offset(top, &turned, s, spacing, sigma).unwrap_or(0.0)
            }
        });
        rect = rect_from_offsets(a, o);
        // Points far off their side's line (flying pixels, a dent) are dropped
        // before the next round; lines through the outline, not the edges.
        for s in 0..4 {
            let Some(line) = crate::geometry::Line2::fit(&sets[s]) else { continue };
            let line = crate::geometry::Line2 { dir: if s % 2 == 0 { P2::new(-a.y, a.x) } else { a }, ..line };
            let d: Vec<f64> = sides[s].iter().map(|p| line.distance(p)).collect();
            let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt();
            let limit = (2.5 * rms).max(0.5 * spacing);
            sets[s] = sides[s].iter().zip(&d).filter(|(_, x)| **x <= limit).map(|(p, _)| *p).collect();
        }
    }
    // The orientation's formal σ: the outline's scatter about its sides
    // over the spread of its points along them.
    let (a, b) = rect.axes();
    let (mut r2, mut spread, mut n) = (0.0, 0.0, 0usize);
    for (s, set) in sets.iter().enumerate() {
        let line = rect.side(s);
        let dir = if s % 2 == 0 { b } else { a };
        let mean = set.iter().map(|p| p.dot(&dir)).sum::<f64>() / set.len().max(1) as f64;
        for p in set {
            r2 += line.distance(p).powi(2);
            spread += (p.dot(&dir) - mean).powi(2);
            n += 1;
        }
    }
    let sigma_angle = if n > 4 && spread > 0.0 { (r2 / (n - 4) as f64 / spread).sqrt() } else { f64::INFINITY };
    Some((rect, sigma_angle))
}

/// Whether the camera sees side `s`'s face: its centre is on the outer side.
fn side_visible(rect: &Rect2, s: usize, nadir: &P2) -> bool {
    let line = rect.side(s);
    (nadir - line.point).dot(&P2::new(line.dir.y, -line.dir.x)) > 0.0
}

/// The rectangle refitted on the pixel lattice ([`super::lattice`]), when
/// the top points' rays lie on one: each hidden side's brackets (its last
/// top points and the empty sites beyond them) give the shared orientation
/// and that side's offset; a visible side's offset comes from
/// [`visible_edge_offset`] at the new orientation. Brackets missed by more
/// than half their width (an edge hole, a flying pixel in the top band, a
/// hole near the edge) are dropped and the fit repeated.
#[allow(clippy::too_many_arguments)]
fn on_lattice(
    pts: &[Point3<f64>],
    top: &[TopPoint],
    (rect, outline_sigma): (&Rect2, f64),
    spacing: f64,
    plane: &Plane,
    origin: &Point3<f64>,
    rotation: &UnitQuaternion<f64>,
    nadir: &P2,
    sigma: f64,
) -> Option<Rect2> {
    let coords: Vec<[f64; 2]> = top.iter().map(|t| t.image).collect();
    let lattice = Lattice::recognise(&coords)?;
    let index: Vec<[i64; 2]> = coords.iter().map(|c| lattice.index(*c)).collect();
    let (mut lo, mut hi) = ([i64::MAX; 2], [i64::MIN; 2]);
    for i in &index {
        for k in 0..2 {
            lo[k] = lo[k].min(i[k]);
            hi[k] = hi[k].max(i[k]);
        }
    }
    let (w, h) = ((hi[0] - lo[0] + 3) as usize, (hi[1] - lo[1] + 3) as usize);
    if w.saturating_mul(h) > 16_000_000 {
        return None;
    }
    let cell = |i: [i64; 2]| ((i[1] - lo[1] + 1) as usize) * w + (i[0] - lo[0] + 1) as usize;
    let mut occupied = vec![false; w * h];
    for i in &index {
        occupied[cell(*i)] = true;
    }
    let visible: [bool; 4] = std::array::from_fn(|s| side_visible(rect, s, nadir));
    let band = 2.0 * spacing;
    let mut sides: [Vec<Bracket>; 4] = Default::default();
    let (ax, bx) = rect.axes();
    let lines: [crate::geometry::Line2; 4] = std::array::from_fn(|s| rect.side(s));
    let outward = side_normals(rect.angle_rad);
    for (t, i) in top.iter().zip(&index) {
        // Only points within the band of a side can bracket it.
        let d = t.flat - rect.center;
        if d.dot(&ax).abs() < rect.half[0] - band && d.dot(&bx).abs() < rect.half[1] - band {
            continue;
        }
        for d in [[1, 0], [-1, 0], [0, 1], [0, -1]] {
            let j = [i[0] + d[0], i[1] + d[1]];
            if occupied[cell(j)] {
                continue;
            }
            let c = lattice.site(j);
            let Some(out) = plane.intersect_ray(origin, &(rotation * Vector3::new(c[0], c[1], 1.0))) else {
                continue;
            };
            let outside = P2::new(out.x, out.y);
            let step = outside - t.flat;
            let len = step.norm();
            // The side this step crosses: the one its direction faces most.
            let Some((s, along)) =
                (0..4).map(|s| (s, outward[s].dot(&step) / len.max(1e-12))).max_by(|a, b| a.1.total_cmp(&b.1))
            else {
                continue;
            };
            if visible[s] || along < 0.5 {
                continue;
            }
            let line = &lines[s];
            let half_len = if s.is_multiple_of(2) { rect.half[1] } else { rect.half[0] };
            let rel = t.flat - line.point;
            let off = rel.dot(&outward[s]);
            if off.abs() > band || rel.dot(&line.dir).abs() > half_len - 3.0 * spacing {
                continue;
            }
            sides[s].push(Bracket { inside: t.flat, outside });
        }
    }
    // Each axis needs a hidden side with brackets to orient it.
    if (sides[0].len() + sides[2].len()) < 6 || (sides[1].len() + sides[3].len()) < 6 {
        return None;
    }
    // An even subsample bounds the scan's cost: 120 brackets a side fix its
    // line as well as a full-resolution side's thousand do.
    for side in sides.iter_mut() {
        let every = side.len().div_ceil(120).max(1);
        if every > 1 {
            *side = side.iter().step_by(every).copied().collect();
        }
    }
    // Priors on the orientation: the plane of each visible side face, and
    // the outline's least-squares orientation at half its formal σ (the
    // weight that did best on the development split and the contract's
    // scenes: it carries what the dithering of noise and fattening adds).
    let mut priors: Vec<(f64, f64)> =
        (0..4).filter(|&s| visible[s]).filter_map(|s| side_face_angle(pts, rect, s, plane, spacing)).collect();
    if outline_sigma.is_finite() {
        priors.push((rect.angle_rad, 0.5 * outline_sigma));
    }
    // Two rounds: the brackets missed by more than half their width at the
    // first angle are dropped before the second.
    let first = bracket_angle(&sides, rect.angle_rad, 2f64.to_radians(), &priors);
    for (s, n) in sides.iter_mut().zip(side_normals(first)) {
        if s.is_empty() {
            continue;
        }
        let (c, _) = bracket_offset(s, &n);
        s.retain(|b| {
            let (ia, ob) = (b.inside.dot(&n), b.outside.dot(&n));
            let miss = (ia - c).max(0.0).max(c - ob);
            miss <= 0.5 * (ob - ia).abs()
        });
    }
    let angle = bracket_angle(&sides, first, 0.3f64.to_radians(), &priors);
    let normals = side_normals(angle);
    let a = normals[0];
    let turned = Rect2 { angle_rad: angle, ..*rect };
    let offsets: [f64; 4] = std::array::from_fn(|s| {
        let line = turned.side(s);
        let here = line.point.dot(&normals[s]);
        if !sides[s].is_empty() {
            bracket_offset(&sides[s], &normals[s]).0
        } else if visible[s] {
            here + visible_edge_offset(top, &turned, s, spacing, sigma).unwrap_or(0.0)
        } else {
            here
        }
    });
    Some(rect_from_offsets(a, offsets))
}

/// The first axis's angle that the face below side `s` gives, and its σ
/// (radians): a box's side face is the vertical plane through its top edge,
/// so its points (below the top layer, above the bottom centimetre where
/// flying and fattened pixels gather) lie on the side's line in the
/// platform plane; a robust line through them, its σ from a jackknife over
/// eight stretches along the side (depth noise correlated over many pixels
/// leaves fewer independent points than there are). `None` with fewer than
/// 40 points.
fn side_face_angle(pts: &[Point3<f64>], rect: &Rect2, s: usize, plane: &Plane, spacing: f64) -> Option<(f64, f64)> {
    let line = rect.side(s);
    let normal = P2::new(line.dir.y, -line.dir.x);
    let half_len = if s.is_multiple_of(2) { rect.half[1] } else { rect.half[0] };
    let bottom = pts.iter().map(|p| p.z).fold(f64::INFINITY, f64::min) + 0.01;
    let width = (3.0 * spacing).max(0.01);
    let mut face: Vec<(f64, P2)> = pts
        .iter()
        .filter(|p| p.z > bottom && plane.signed_distance(p) < -0.01)
        .filter_map(|p| {
            let q = P2::new(p.x, p.y) - line.point;
            let along = q.dot(&line.dir);
            (q.dot(&normal).abs() < width && along.abs() < half_len - 2.0 * spacing)
                .then_some((along, P2::new(p.x, p.y)))
        })
        .collect();
    let fit = |set: &[(f64, P2)]| -> Option<crate::geometry::Line2> {
        set.iter().fold(Moments::default(), |m, x| m.with(&x.1)).line()
    };
    let mut l = fit(&face)?;
    for _ in 0..3 {
        let rms = (face.iter().map(|x| l.distance(&x.1).powi(2)).sum::<f64>() / face.len().max(1) as f64).sqrt();
        face.retain(|x| l.distance(&x.1) <= 2.5 * rms.max(1e-4));
        if face.len() < 40 {
            return None;
        }
        l = fit(&face)?;
    }
    // The first axis from the face's direction: side 0's face runs along b
    // (a turned a quarter), side 1's along −a, and so on round.
    let angle_of = |l: &crate::geometry::Line2| -> f64 {
        let d = if l.dir.dot(&line.dir) < 0.0 { -l.dir } else { l.dir };
        d.y.atan2(d.x) - (s as f64 + 1.0) * std::f64::consts::FRAC_PI_2
    };
    let angle = angle_of(&l);
    // The jackknife from each stretch's moments: the fit without stretch k
    // is the total's moments less k's.
    const BLOCKS: usize = 8;
    let (lo, hi) = face.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x.0), b.max(x.0)));
    let mut block = [Moments::default(); BLOCKS];
    for x in &face {
        let k = (((x.0 - lo) / (hi - lo).max(1e-9) * BLOCKS as f64) as usize).min(BLOCKS - 1);
        block[k] = block[k].with(&x.1);
    }
    let total = block.iter().fold(Moments::default(), |a, b| a.plus(b, 1.0));
    let parts: Vec<f64> = block
        .iter()
        .filter_map(|b| {
            total
                .plus(b, -1.0)
                .line()
                .map(|l| crate::geometry::wrap_deg((angle_of(&l) - angle).to_degrees(), -180.0, 360.0).to_radians())
        })
        .collect();
    let blocks = BLOCKS;
    let mean = parts.iter().sum::<f64>() / parts.len().max(1) as f64;
    let var = (blocks as f64 - 1.0) / blocks as f64 * parts.iter().map(|d| (d - mean).powi(2)).sum::<f64>();
    Some((angle, var.sqrt().max(0.01f64.to_radians())))
}

/// Sums of a set of 2D points, enough for its total-least-squares line.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    n: f64,
    x: f64,
    y: f64,
    xx: f64,
    xy: f64,
    yy: f64,
}

impl Moments {
    fn with(self, p: &P2) -> Moments {
        Moments {
            n: self.n + 1.0,
            x: self.x + p.x,
            y: self.y + p.y,
            xx: self.xx + p.x * p.x,
            xy: self.xy + p.x * p.y,
            yy: self.yy + p.y * p.y,
        }
    }

    fn plus(self, o: &Moments, sign: f64) -> Moments {
        Moments {
            n: self.n + sign * o.n,
            x: self.x + sign * o.x,
            y: self.y + sign * o.y,
            xx: self.xx + sign * o.xx,
            xy: self.xy + sign * o.xy,
            yy: self.yy + sign * o.yy,
        }
    }

    /// The total-least-squares line, as [`crate::geometry::Line2::fit`] gives it.
    fn line(&self) -> Option<crate::geometry::Line2> {
        if self.n < 2.0 {
            return None;
        }
        let (mx, my) = (self.x / self.n, self.y / self.n);
        let (sxx, sxy, syy) = (self.xx - self.n * mx * mx, self.xy - self.n * mx * my, self.yy - self.n * my * my);
        if sxx + syy < 1e-18 {
            return None;
        }
        let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        Some(crate::geometry::Line2 { point: P2::new(mx, my), dir: P2::new(theta.cos(), theta.sin()) })
    }
}

/// The offset (along the outward normal, from side `s` of `rect`) of a side
/// whose face the camera sees, by maximum likelihood over the top points near
/// it: a point inside the edge is a top point (height residual ≈ 0); a point
/// projected a distance `d` beyond the edge is a side-face point, which lies
/// `d / tan θ` below the top (θ its ray's slope across the side). The robust
/// cost is minimised over offsets on a 1 mm grid, then 0.05 mm around the best.
fn visible_edge_offset(top: &[TopPoint], rect: &Rect2, s: usize, spacing: f64, sigma: f64) -> Option<f64> {
    let line = rect.side(s);
    let normal = P2::new(line.dir.y, -line.dir.x);
    let half_len = if s.is_multiple_of(2) { rect.half[1] } else { rect.half[0] };
    let margin = 4.0 * spacing;
    let sigma = sigma.max(1e-4);
    let near: Vec<(f64, f64, f64)> = top
        .iter()
        .filter_map(|t| {
            let d = t.flat - line.point;
            let along = d.dot(&line.dir);
            let off = d.dot(&normal);
            if along.abs() > half_len - margin || !(-0.03..=0.03).contains(&off) {
                return None;
            }
            let slope = (t.ray_h.dot(&normal).abs() / t.ray_v.max(1e-6)).max(1e-3);
            // In units of the noise, so the cost below needs no division:
            // the residual, and the drop per metre beyond the edge.
            Some((off, t.residual / sigma, 1.0 / (slope * sigma)))
        })
        .collect();
    if near.len() < 20 {
        return None;
    }
    // An even subsample bounds the search's cost; 2000 points fix one offset.
    let step = near.len().div_ceil(2000);
    let near: Vec<(f64, f64, f64)> = near.into_iter().step_by(step).collect();
    let lo = near.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
    let hi = near.iter().map(|x| x.0).fold(f64::NEG_INFINITY, f64::max);
    let cost = |e: f64| -> f64 {
        near.iter()
            .map(|&(off, r, drop)| {
                let below = if off > e { (off - e) * drop } else { 0.0 };
                (r + below).powi(2).min(9.0)
            })
            .sum()
    };
    // The cost is smooth at the scale of the noise (millimetres): a 1 mm scan
    // finds the basin, a 0.05 mm scan ±1 mm around it the minimum.
    let best = |from: f64, to: f64, step: f64| -> f64 {
        let n = (((to - from) / step).ceil() as usize).min(400);
        (0..=n)
            .map(|k| from + (to - from) * k as f64 / n.max(1) as f64)
            .map(|e| (e, cost(e)))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .map_or(from, |(e, _)| e)
    };
    let coarse = best(lo, hi, 0.001);
    Some(best(coarse - 0.001, coarse + 0.001, 0.00005))
}

/// Direction of the major axis of the points' XY footprint, degrees.
fn footprint_axis_deg(pts: &[Point3<f64>]) -> f64 {
    let flat: Vec<Point3<f64>> = pts.iter().map(|p| Point3::new(p.x, p.y, 0.0)).collect();
    pca_yaw_deg(&flat)
}

/// Yaw of the major axis of the 3D PCA of the points (the paper's OBB).
fn pca_yaw_deg(pts: &[Point3<f64>]) -> f64 {
    let (_, cov, _) = mean_and_covariance(pts.iter());
    let eig = cov.symmetric_eigen();
    let imax = (0..3).max_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b])).unwrap_or(0);
    let v: Vector3<f64> = eig.eigenvectors.column(imax).into_owned();
    wrap_yaw_deg(v.y.atan2(v.x).to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chamfer_distance_is_three_per_cell() {
        let (w, h) = (7, 5);
        let occ: Vec<bool> = (0..w * h).map(|i| i % w != 0).collect();
        let d = chamfer_distance(&occ, w, h);
        // Column 3, row 2: three cells from the empty column 0, two from the top and bottom border.
        assert_eq!(d[2 * w + 3], 9);
        assert_eq!(d[2 * w + 1], 3);
        assert_eq!(d[0], 0);
    }
}
