//! `grasp`: the objects on a conveyor seen from above, each a cuboid or a
//! cylinder (standing or lying) decided from its geometry, measured in the
//! platform frame, and where and with which gripper of a table to grip it.
//!
//! Steps: `cloud-obb`'s crop, outlier removal and clustering; each cluster
//! cut into objects on its height map ([`segment`]); each object's shape and
//! measures ([`shape`]); a gripper from the table and the grasp
//! ([`gripper`]).

pub mod gripper;
pub mod segment;
pub mod shape;

use crate::cloud::p64;
use crate::cloud_obb::boxfit::{BoxParams, FilterStats, Rejected, cluster};
use crate::error::{Error, ErrorKind, Result};
use crate::geometry::plane::mean_and_covariance;
use gripper::{GripperKind, GripperTable, Need, Shape, choose};
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;
use segment::{SegmentParams, split_objects};
use serde::Serialize;
use shape::{Evidence, Measured, fit_shape};

/// Tuning of [`find_grasps`]; `Default` is what the CLI uses.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspParams {
    /// The crop, clustering and box fit of `cloud-obb`; its
    /// `min_cluster_points` is the fewest points of an object however
    /// sparse the cloud (on a dense one, those of a `segment.min_width_m` square).
    pub boxes: BoxParams,
    /// How clusters are cut into objects.
    pub segment: SegmentParams,
    /// Free space each finger keeps from the object when it approaches, metres.
    pub clearance_m: f64,
    /// How far above the top the approach starts, metres.
    pub approach_m: f64,
    /// How far below the top the fingers close (less on an object under
    /// twice this high: at half its height), metres.
    pub hold_m: f64,
    /// Objects whose shape is less sure than this get no grasp.
    pub min_confidence: f64,
}

impl Default for GraspParams {
    fn default() -> Self {
        GraspParams {
            boxes: BoxParams { min_cluster_points: 10, min_top_width_m: 0.02, ..BoxParams::default() },
            segment: SegmentParams::default(),
            clearance_m: 0.01,
            approach_m: 0.1,
            hold_m: 0.02,
            min_confidence: 0.75,
        }
    }
}

/// Which way a cylinder's axis lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    /// Standing on its end.
    Vertical,
    /// Lying on its side.
    Horizontal,
}

/// Where and how to grip one object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Grasp {
    /// Where the gripper's fingertip centre starts its descent, metres.
    pub approach_m: [f64; 3],
    /// Where the fingertip centre is when the fingers close, metres.
    pub grasp_m: [f64; 3],
    /// Unit direction the fingers close along (parallel gripper); null for
    /// a three-finger gripper's radial close.
    pub closing_direction: Option<[f64; 3]>,
    /// Opening to approach with: the width closed across and the clearance on each side, metres.
    pub opening_m: f64,
    /// The width closed across, metres.
    pub width_m: f64,
    /// How far below the top the fingers close, metres.
    pub depth_m: f64,
}

impl Grasp {
    /// The grasp in another frame, `t` mapping platform points into it.
    pub fn transformed(&self, t: &Isometry3<f64>) -> Grasp {
        let p = |a: [f64; 3]| {
            let q = t * Point3::from(a);
            [q.x, q.y, q.z]
        };
        let closing_direction = self.closing_direction.map(|d| {
            let v = t.rotation * Vector3::from(d);
            [v.x, v.y, v.z]
        });
        Grasp { approach_m: p(self.approach_m), grasp_m: p(self.grasp_m), closing_direction, ..*self }
    }
}

/// One object: shape, measures, gripper and grasp.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspObject {
    /// Cuboid or cylinder.
    pub shape: Shape,
    /// A cylinder's axis; null for a cuboid.
    pub axis: Option<Axis>,
    /// How well the evidence supports the shape, 0–1 (0.5 on a threshold).
    pub confidence: f64,
    /// What decided it.
    pub evidence: Evidence,
    /// Centre of the top (a lying cylinder: the middle of its top line), platform frame, metres.
    pub center_m: [f64; 3],
    /// The footprint box: long, short, height (a standing cylinder:
    /// diameter, diameter, height; a lying one: length, diameter, top height), metres.
    pub size_m: [f64; 3],
    /// Yaw of a cuboid's long side or a lying cylinder's axis (docs/CONVENTIONS.md); null for a standing cylinder.
    pub yaw_deg: Option<f64>,
    /// A cylinder's diameter, metres; null for a cuboid.
    pub diameter_m: Option<f64>,
    /// A lying cylinder's length, metres; null otherwise.
    pub length_m: Option<f64>,
    /// The chosen gripper's kind; null when none fits.
    pub gripper: Option<GripperKind>,
    /// The chosen gripper's name in the table.
    pub gripper_name: Option<String>,
    /// The grasp in the platform frame; null when not reachable.
    pub grasp: Option<Grasp>,
    /// A gripper of the table can take it.
    pub reachable: bool,
    /// Why it cannot be taken; null when it can.
    pub reason: Option<String>,
    /// Points of the object.
    pub points_used: usize,
}

/// The objects of one cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspResult {
    /// The objects, highest top first (the one nothing rests on).
    pub objects: Vec<GraspObject>,
    /// Clusters that are no object, with the reason.
    pub rejected: Vec<Rejected>,
    /// What the filtering did.
    pub stats: FilterStats,
}

/// The objects in the points above the surface (platform frame, cropped to
/// `params.boxes.crop`, of a cloud of `input_count` points) seen by a camera
/// mounted at `camera_to_platform`, each with a gripper of `table`.
pub fn find_grasps(
    pts: Vec<[f32; 3]>,
    input_count: usize,
    camera_to_platform: &Isometry3<f64>,
    params: &GraspParams,
    table: &GripperTable,
) -> Result<GraspResult> {
    let crop = params.boxes.crop;
    let mut stats = FilterStats { input_count, above_surface_count: pts.len(), ..Default::default() };
    if pts.len() < params.boxes.min_cluster_points.max(3) {
        return Err(Error::not_found(
            ErrorKind::NoBox,
            format!(
                "no object above the surface: {} of {input_count} points lie between {} m and {} m above it",
                pts.len(),
                crop.min_z_m,
                crop.max_z_m
            ),
        ));
    }
    let boxes = BoxParams { camera_rotation: camera_to_platform.rotation, ..params.boxes.clone() };
    let origin = Point3::from(camera_to_platform.translation.vector);
    let clustering = cluster(&pts, &boxes, &mut stats);
    let spacing = clustering.spacing as f64;
    // The fewest points of an object: a square as wide as the narrowest one kept.
    let min_points = boxes.min_cluster_points.max((params.segment.min_width_m / spacing.max(1e-4)).powi(2) as usize);
    let objects: Vec<Vec<u32>> = clustering
        .clusters
        .par_iter()
        .flat_map_iter(|m| split_objects(&pts, m, spacing, &params.segment, min_points))
        .collect();
    let found: Vec<std::result::Result<GraspObject, Rejected>> = objects
        .par_iter()
        .enumerate()
        .flat_map_iter(|(k, members)| {
            let object: Vec<[f32; 3]> = members.iter().map(|&i| pts[i as usize]).collect();
            let seed = boxes.seed.wrapping_add(k as u64);
            let fit = match fit_shape(&object, &origin, &boxes, seed) {
                Ok(f) if f.confidence >= params.min_confidence => {
                    return vec![Ok(grasp_object(f, object.len(), params, table))];
                }
                other => other,
            };
            // Uncertain: perhaps two touching objects whose tops the height
            // map joined (a box against a lying cylinder's flank). Kept
            // apart when both pieces are sure of their shapes.
            let pieces = layer_pieces(&object, spacing, min_points).into_iter().find_map(|pieces| {
                let fits: Vec<_> = pieces.iter().map(|p| (fit_shape(p, &origin, &boxes, seed), p.len())).collect();
                fits.iter()
                    .all(|(f, _)| f.as_ref().is_ok_and(|f| f.confidence >= params.min_confidence))
                    .then_some(fits)
            });
            match (pieces, fit) {
                (Some(fits), _) => fits
                    .into_iter()
                    .filter_map(|(f, n)| f.ok().map(|f| Ok(grasp_object(f, n, params, table))))
                    .collect::<Vec<_>>(),
                (None, Ok(f)) => vec![Ok(grasp_object(f, object.len(), params, table))],
                (None, Err(reason)) => {
                    let p: Vec<Point3<f64>> = object.iter().map(p64).collect();
                    let c = mean_and_covariance(p.iter()).0;
                    vec![Err(Rejected {
                        points_count: object.len(),
                        centroid_m: [c.x, c.y, c.z],
                        axis_deg: 0.0,
                        reason,
                    })]
                }
            }
        })
        .collect();
    let (mut found_objects, mut rejected) = (Vec::new(), Vec::new());
    for f in found {
        match f {
            Ok(o) => found_objects.push(o),
            Err(r) => rejected.push(r),
        }
    }
    if found_objects.is_empty() {
        let why = rejected.first().map_or_else(
            || format!("no cluster of at least {min_points} points above the surface"),
            |r| format!("{} cluster(s) above the surface, none an object: {}", rejected.len(), r.reason),
        );
        return Err(Error::not_found(ErrorKind::NoBox, format!("no object found: {why}")));
    }
    found_objects.sort_by(|a, b| b.center_m[2].total_cmp(&a.center_m[2]));
    Ok(GraspResult { objects: found_objects, rejected, stats })
}

/// Ways to cut an object in two at one of its flat layers: the four heights
/// (4 mm bins) that stand out most from their neighbours' counts, each
/// layer taken where the height map is flat there (a box's top, not a
/// cylinder's flank passing through that height); a piece is the layer's
/// footprint with what lies under it, the other the rest, each at least
/// `min_points`.
fn layer_pieces(object: &[[f32; 3]], spacing: f64, min_points: usize) -> Vec<[Vec<[f32; 3]>; 2]> {
    const BIN: f32 = 0.004;
    let lo = object.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    let n = ((object.iter().map(|p| p[2]).fold(lo, f32::max) - lo) / BIN) as usize + 1;
    if !(3..=100_000).contains(&n) {
        return Vec::new();
    }
    let mut hist = vec![0f32; n];
    for p in object {
        hist[((p[2] - lo) / BIN) as usize] += 1.0;
    }
    let mut bumps: Vec<(usize, f32)> = (1..n - 1).map(|i| (i, hist[i] - (hist[i - 1] + hist[i + 1]) / 2.0)).collect();
    bumps.retain(|b| b.1 > 0.0);
    bumps.sort_by(|a, b| b.1.total_cmp(&a.1));
    // The height map: each cell's highest point.
    let cell = (1.5 * spacing).max(1e-3) as f32;
    let key = |p: &[f32; 3]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut top: std::collections::HashMap<(i64, i64), f32> = std::collections::HashMap::new();
    for p in object {
        let t = top.entry(key(p)).or_insert(f32::NEG_INFINITY);
        *t = t.max(p[2]);
    }
    let around = |(x, y): (i64, i64)| (-1..=1).flat_map(move |dy| (-1..=1).map(move |dx| (x + dx, y + dy)));
    bumps
        .into_iter()
        .take(4)
        .filter_map(|(i, _)| {
            let z = lo + (i as f32 + 0.5) * BIN;
            // Flat cells at the layer, grown by one cell (the rim's jitter).
            let flat: Vec<(i64, i64)> = top
                .iter()
                .filter(|(c, t)| {
                    (**t - z).abs() < 1.5 * BIN
                        && around(**c).all(|d| top.get(&d).is_none_or(|u| (u - **t).abs() < BIN))
                })
                .map(|(c, _)| *c)
                .collect();
            let cells: std::collections::HashSet<(i64, i64)> = flat.into_iter().flat_map(around).collect();
            let (a, b): (Vec<[f32; 3]>, Vec<[f32; 3]>) =
                object.iter().partition(|p| p[2] < z + 1.5 * BIN && cells.contains(&key(p)));
            (a.len() >= min_points && b.len() >= min_points).then_some([a, b])
        })
        .collect()
}

/// The object's output fields and its grasp from its shape fit.
fn grasp_object(fit: shape::ShapeFit, points_used: usize, params: &GraspParams, table: &GripperTable) -> GraspObject {
    let yaw_dirs = |yaw_deg: f64| {
        let a = yaw_deg.to_radians();
        ([a.cos(), a.sin(), 0.0], [-a.sin(), a.cos(), 0.0])
    };
    // Closing directions go with the widths of the need, in its order.
    let (shape, axis, center_m, size_m, yaw_deg, diameter_m, length_m, need, dirs) = match &fit.measured {
        Measured::Cuboid(b) => {
            let (along, across) = yaw_dirs(b.yaw_deg);
            let hold = params.hold_m.min(b.size_m[2] / 2.0);
            let need = Need { shape: Shape::Cuboid, widths_m: [b.size_m[1], b.size_m[0]], depth_m: hold };
            (Shape::Cuboid, None, b.center_m, b.size_m, Some(b.yaw_deg), None, None, need, [Some(across), Some(along)])
        }
        Measured::Standing { top_center_m, diameter_m } => {
            let h = top_center_m[2];
            let need = Need { shape: Shape::Cylinder, widths_m: [*diameter_m; 2], depth_m: params.hold_m.min(h / 2.0) };
            let size = [*diameter_m, *diameter_m, h];
            let dir = Some([0.0, 1.0, 0.0]);
            (Shape::Cylinder, Some(Axis::Vertical), *top_center_m, size, None, Some(*diameter_m), None, need, [dir; 2])
        }
        Measured::Lying { top_center_m, yaw_deg, diameter_m, length_m } => {
            let (_, across) = yaw_dirs(*yaw_deg);
            // Closed across the axis at its height, where the section is widest.
            let need = Need { shape: Shape::Cylinder, widths_m: [*diameter_m; 2], depth_m: diameter_m / 2.0 };
            let size = [*length_m, *diameter_m, top_center_m[2]];
            let (y, d, l) = (Some(*yaw_deg), Some(*diameter_m), Some(*length_m));
            (Shape::Cylinder, Some(Axis::Horizontal), *top_center_m, size, y, d, l, need, [Some(across); 2])
        }
    };
    let mut object = GraspObject {
        shape,
        axis,
        confidence: fit.confidence,
        evidence: fit.evidence,
        center_m,
        size_m,
        yaw_deg,
        diameter_m,
        length_m,
        gripper: None,
        gripper_name: None,
        grasp: None,
        reachable: false,
        reason: None,
        points_used,
    };
    if fit.confidence < params.min_confidence {
        object.reason =
            Some(format!("shape uncertain: confidence {:.2} below {:.2}", fit.confidence, params.min_confidence));
        return object;
    }
    match choose(table, &need, params.clearance_m) {
        Ok(c) => {
            let top = Vector3::from(center_m);
            let closing_direction = match c.gripper.kind {
                GripperKind::ThreeFinger => None,
                GripperKind::Parallel => dirs[c.across],
            };
            let grasp = Grasp {
                approach_m: (top + Vector3::z() * params.approach_m).into(),
                grasp_m: (top - Vector3::z() * need.depth_m).into(),
                closing_direction,
                opening_m: c.opening_m,
                width_m: need.widths_m[c.across],
                depth_m: need.depth_m,
            };
            object.gripper = Some(c.gripper.kind);
            object.gripper_name = Some(c.gripper.name.clone());
            object.grasp = Some(grasp);
            object.reachable = true;
        }
        Err(why) => object.reason = Some(why),
    }
    object
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// The surface a camera 0.6 m straight above sees, every 1.5 mm: a box
    /// 6 × 4 cm with its top at 5 cm against the flank of a cylinder of 4 cm
    /// radius lying along y, both resting on the surface (not in the cloud).
    fn box_against_a_lying_cylinder() -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for i in -80..=80 {
            for j in -40..=40 {
                let (x, y) = (i as f64 * 0.0015, j as f64 * 0.0015);
                let cyl =
                    if (x - 0.04).abs() < 0.04 { 0.04 + (0.04f64.powi(2) - (x - 0.04).powi(2)).sqrt() } else { 0.0 };
                let boxed = if (-0.06..=0.0).contains(&x) && y.abs() <= 0.02 { 0.05 } else { 0.0 };
                let z = cyl.max(boxed);
                if z > 0.02 {
                    pts.push([x as f32, y as f32, z as f32]);
                }
            }
        }
        pts
    }

    #[test]
    fn a_box_against_a_lying_cylinder_is_two_objects_with_their_grasps() {
        let pts = box_against_a_lying_cylinder();
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let t = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.6), down);
        let n = pts.len();
        let r = find_grasps(pts, n, &t, &GraspParams::default(), &GripperTable::default()).unwrap();
        let shapes: Vec<(Shape, Option<Axis>)> = r.objects.iter().map(|o| (o.shape, o.axis)).collect();
        assert_eq!(shapes, [(Shape::Cylinder, Some(Axis::Horizontal)), (Shape::Cuboid, None)], "{:?}", r.objects);
        let (cyl, cuboid) = (&r.objects[0], &r.objects[1]);
        assert!((cyl.diameter_m.unwrap() - 0.08).abs() < 0.002 && (cyl.center_m[0] - 0.04).abs() < 0.002);
        assert!((cyl.yaw_deg.unwrap().abs() - 90.0).abs() < 1.0, "{:?}", cyl.yaw_deg);
        assert!(
            (cuboid.size_m[0] - 0.06).abs() < 0.004 && (cuboid.size_m[1] - 0.04).abs() < 0.004,
            "{:?}",
            cuboid.size_m
        );
        // The box closes across its 4 cm side with the parallel gripper, the cylinder in the three-finger one.
        let g = cuboid.grasp.unwrap();
        assert_eq!(cuboid.gripper, Some(GripperKind::Parallel));
        assert!((g.width_m - cuboid.size_m[1]).abs() < 1e-12 && g.opening_m >= 0.04 + 0.02 - 0.004);
        assert!(
            g.closing_direction.unwrap()[0].abs() < 0.05,
            "across the short side, along y: {:?}",
            g.closing_direction
        );
        assert_eq!(cyl.gripper, Some(GripperKind::ThreeFinger));
        assert!((cyl.grasp.unwrap().grasp_m[2] - 0.04).abs() < 0.002, "closed at the axis height");
    }
}
