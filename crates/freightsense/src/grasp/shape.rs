//! What one object is and its measures: a lying cylinder's top is curved
//! across its axis; a flat top is a cuboid's rectangle or a standing
//! cylinder's disc, told apart by how much of its minimum-area rectangle the
//! top fills (a rectangle all of it, a disc π/4).

use crate::cloud::p64;
use crate::cloud_obb::boxfit::{BoxFit, BoxParams, fit_one, top_surface};
use crate::geometry::rect::{P2, convex_hull, min_area_rect};
use crate::geometry::{Circle2, wrap_yaw_deg};
use nalgebra::{Matrix3, Point3, Vector3};
use serde::Serialize;

/// The top fill below which a flat top is a disc: halfway between a disc's
/// π/4 and a sampled rectangle's ≈ 0.97.
pub const DISC_FILL: f64 = 0.88;
/// The sag ratio above which a top is curved (a lying cylinder's is ≈ 0.4,
/// a carton's crown under 0.1).
pub const CURVED_SAG: f64 = 0.2;

/// What the shape was decided from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Evidence {
    /// How far the top bends down across the footprint's short axis over
    /// its central 70 %, as a fraction of that half-width (a lying
    /// cylinder's ≈ 0.4, a flat top's ≈ 0).
    pub sag_ratio: f64,
    /// The same along the long axis (a lying cylinder's is flat along it).
    pub sag_ratio_along: f64,
    /// Area of the flat top's convex hull over its minimum-area rectangle's
    /// (a rectangle ≈ 1, a disc π/4); null for a curved top.
    pub top_fill: Option<f64>,
    /// RMS distance of a flat top's outline from its best circle, metres
    /// (a standing cylinder's rim is on it, a cuboid's corners are not;
    /// null for a curved top).
    pub rim_rms_m: Option<f64>,
    /// A lying cylinder's cross-section: RMS distance of the points from
    /// the fitted circle, metres (null for a flat top).
    pub section_rms_m: Option<f64>,
    /// A lying cylinder's cross-section: height of the circle's lowest
    /// point above the surface, metres (≈ 0 when it rests on it).
    pub section_gap_m: Option<f64>,
}

/// The geometry found for one object.
#[derive(Debug, Clone, PartialEq)]
pub enum Measured {
    /// A cuboid: the box fit of `cloud-obb`.
    Cuboid(Box<BoxFit>),
    /// A cylinder standing on its end.
    Standing {
        /// Centre of the top disc, platform frame, metres.
        top_center_m: [f64; 3],
        /// Diameter, metres.
        diameter_m: f64,
    },
    /// A cylinder lying on its side.
    Lying {
        /// The middle of the top line, platform frame, metres.
        top_center_m: [f64; 3],
        /// The axis direction, degrees from platform `+x`, in `[-90, 90)`.
        yaw_deg: f64,
        /// Diameter, metres.
        diameter_m: f64,
        /// Length along the axis, metres.
        length_m: f64,
    },
}

/// One object's shape, how sure, why, and its measures.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeFit {
    /// The measures.
    pub measured: Measured,
    /// How well the evidence supports the shape: 0.5 on a threshold, towards
    /// 1 far past it, under 0.5 where some evidence is against.
    pub confidence: f64,
    /// The evidence.
    pub evidence: Evidence,
}

/// Support for a decision from the signed margin of its evidence past the
/// threshold: 0.5 on it, towards 1 as the margin reaches `scale`, below
/// 0.5 when the evidence is against.
fn support(margin: f64, scale: f64) -> f64 {
    1.0 / (1.0 + (-3.0 * margin / scale).exp())
}

/// A standing cylinder's rim fits its circle within this many point
/// spacings (or 3 mm): the sampling's steps and the edge's noise.
const RIM_SPACINGS: f64 = 0.6;

/// Decides the shape of the object `cluster` (platform frame) seen from
/// `origin` (the camera centre) and measures it.
pub fn fit_shape(
    cluster: &[[f32; 3]],
    origin: &Point3<f64>,
    params: &BoxParams,
    seed: u64,
) -> std::result::Result<ShapeFit, String> {
    let pts: Vec<Point3<f64>> = cluster.iter().map(p64).collect();
    let xy: Vec<P2> = pts.iter().map(|p| P2::new(p.x, p.y)).collect();
    let foot = min_area_rect(&xy).ok_or("its footprint has no area")?.long_first();
    let (u, v) = foot.axes();
    let sag_ratio = sag(&pts, &foot.center, &v, foot.half[1]);
    let sag_ratio_along = sag(&pts, &foot.center, &u, foot.half[0]);
    let mut evidence = Evidence {
        sag_ratio,
        sag_ratio_along,
        top_fill: None,
        rim_rms_m: None,
        section_rms_m: None,
        section_gap_m: None,
    };
    // A lying cylinder's top bends across its axis, not along it, and its
    // section's circle rests on the surface.
    if sag_ratio > CURVED_SAG
        && sag_ratio_along < sag_ratio / 2.0
        && let Ok(lying) = fit_lying(&pts, &foot.center, foot.angle_rad, seed)
    {
        let diameter = match lying.measured {
            Measured::Lying { diameter_m, .. } => diameter_m,
            _ => 0.0,
        };
        if lying.gap_m.abs() < REST_GAP_FRACTION * diameter {
            evidence.section_rms_m = Some(lying.rms_m);
            evidence.section_gap_m = Some(lying.gap_m);
            let confidence = support(sag_ratio - CURVED_SAG, 0.1)
                .min(support(REST_GAP_FRACTION * diameter - lying.gap_m.abs(), 0.1 * diameter));
            return Ok(ShapeFit { measured: lying.measured, confidence, evidence });
        }
    }
    // A flat top, the more surely the less it bends across (a can lying on
    // a carton bends and falls through to here, unsure). Along the long
    // axis a tall object's walls, seen from the side, bend the fit: not
    // evidence.
    let flat_support = support(CURVED_SAG - sag_ratio, 0.05);
    let (plane, idx, _) = top_surface(&pts)?;
    if plane.normal.z < 0.7 {
        return Err(format!("its top layer is tilted {:.0}° from the platform", plane.normal.z.acos().to_degrees()));
    }
    let flat: Vec<P2> = idx
        .iter()
        .filter_map(|&i| plane.intersect_ray(origin, &(pts[i] - origin)))
        .map(|p| P2::new(p.x, p.y))
        .collect();
    let hull = convex_hull(&flat);
    let hull_area = polygon_area(&hull);
    let rect = min_area_rect(&flat).ok_or("its top face has no area")?;
    let fill = hull_area / rect.area().max(1e-12);
    evidence.top_fill = Some(fill);
    let spacing = (hull_area / flat.len().max(1) as f64).sqrt();
    let rim = rim_points(&flat, hull_area, spacing);
    let circle = Circle2::fit_ransac(&rim, spacing, 200, seed);
    evidence.rim_rms_m = circle.map(|c| c.rms(&rim));
    if fill < DISC_FILL {
        let mut c = circle.ok_or("its top's outline fits no circle")?;
        // The rim on its circle within the sampling's and the noise's
        // reach, and the circle as wide as the object's footprint.
        let rim_limit = (RIM_SPACINGS * spacing).max(0.003);
        let width = 2.0 * foot.half[1];
        let d = 2.0 * c.radius;
        let confidence = support(DISC_FILL - fill, 0.08)
            .min(flat_support)
            .min(support(rim_limit - c.rms(&rim), rim_limit / 2.0))
            .min(support(0.15 * d - (d - width).abs(), 0.05 * d));
        if d > 1.5 * 2.0 * foot.half[0] {
            // A circle wider than the object (a stray arc of a merged
            // outline): the footprint's centre and width say more.
            c = Circle2 { center: foot.center, radius: foot.half[1] };
        }
        let z = (plane.d - plane.normal.x * c.center.x - plane.normal.y * c.center.y) / plane.normal.z;
        // The outermost sample of a bin lies on average half a spacing inside the rim.
        let diameter_m = 2.0 * (c.radius + RIM_INSET * spacing);
        return Ok(ShapeFit {
            measured: Measured::Standing { top_center_m: [c.center.x, c.center.y, z], diameter_m },
            confidence,
            evidence,
        });
    }
    let fit = fit_one(cluster, origin, params, seed)?;
    let confidence = support(fill - DISC_FILL, 0.08).min(flat_support);
    Ok(ShapeFit { measured: Measured::Cuboid(Box::new(fit)), confidence, evidence })
}

/// The mean distance, in point spacings, of the outermost top sample of a
/// rim bin inside the true rim.
const RIM_INSET: f64 = 0.5;

/// Area of a simple polygon (shoelace).
fn polygon_area(poly: &[P2]) -> f64 {
    let n = poly.len();
    (0..n).map(|i| poly[i].perp(&poly[(i + 1) % n])).sum::<f64>().abs() / 2.0
}

/// The outline of a flat top: in angular bins about its centroid, about one
/// sample of the rim each, the sample farthest from the centroid.
fn rim_points(flat: &[P2], area: f64, spacing: f64) -> Vec<P2> {
    if flat.is_empty() {
        return Vec::new();
    }
    let c = flat.iter().sum::<P2>() / flat.len() as f64;
    let radius = (area / std::f64::consts::PI).sqrt();
    let bins = ((std::f64::consts::TAU * radius / spacing.max(1e-6)) as usize).clamp(16, 720);
    let mut best: Vec<Option<(f64, P2)>> = vec![None; bins];
    for p in flat {
        let d = p - c;
        let a = d.y.atan2(d.x) + std::f64::consts::PI;
        let k = ((a / std::f64::consts::TAU * bins as f64) as usize).min(bins - 1);
        let r = d.norm();
        if best[k].is_none_or(|(b, _)| r > b) {
            best[k] = Some((r, *p));
        }
    }
    best.into_iter().flatten().map(|(_, p)| p).collect()
}

/// How far the top bends down across `dir` (through `center`, over the
/// central 70 % of `half`), as a fraction of that half-width: a parabola
/// fitted to the heights of the points there (a flat top's wall points lie
/// at its edge, outside).
fn sag(pts: &[Point3<f64>], center: &P2, dir: &P2, half: f64) -> f64 {
    let reach = 0.7 * half;
    if reach <= 0.0 {
        return 0.0;
    }
    let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    let mut used = 0;
    for p in pts {
        let s = (P2::new(p.x, p.y) - center).dot(dir) / reach;
        if s.abs() < 1.0 {
            let row = Vector3::new(1.0, s, s * s);
            a += row * row.transpose();
            b += row * p.z;
            used += 1;
        }
    }
    if used < 10 {
        return 0.0;
    }
    match a.lu().solve(&b) {
        Some(c) => -c.z / reach,
        None => 0.0,
    }
}

/// The band about a lying cylinder's cross-section circle that holds its
/// surface's points, metres (the depth noise at a metre and some).
const SECTION_BAND_M: f64 = 0.004;

/// A lying cylinder's section circle rests on the surface: its lowest point
/// within this fraction of its diameter of it.
const REST_GAP_FRACTION: f64 = 0.2;

/// A lying cylinder's fit.
struct Lying {
    measured: Measured,
    rms_m: f64,
    gap_m: f64,
}

/// The lying cylinder: for axis angles near the footprint's long side, the
/// circle through the cross-section (across-axis coordinate, height) of the
/// points; the angle whose circle fits best, refined by golden section.
fn fit_lying(pts: &[Point3<f64>], center: &P2, angle_rad: f64, seed: u64) -> std::result::Result<Lying, String> {
    let section_points = |a: f64, pts: &[Point3<f64>]| -> Vec<P2> {
        let v = P2::new(-a.sin(), a.cos());
        pts.iter().map(|p| P2::new((P2::new(p.x, p.y) - center).dot(&v), p.z)).collect()
    };
    // The section's inliers at the footprint's angle (an end cap seen
    // obliquely, a neighbour's edge are not on the circle), then the angle
    // whose least-squares circle through them fits best.
    let first = section_points(angle_rad, pts);
    let sparse: Vec<P2> = first.iter().step_by(first.len().div_ceil(2000).max(1)).copied().collect();
    let c0 = Circle2::fit_ransac(&sparse, SECTION_BAND_M, 100, seed).ok_or("its cross-section fits no circle")?;
    let inliers: Vec<Point3<f64>> =
        pts.iter().zip(&first).filter(|(_, q)| c0.residual(q).abs() < SECTION_BAND_M).map(|(p, _)| *p).collect();
    let section = |a: f64, pts: &[Point3<f64>]| -> Option<(Circle2, f64)> {
        let sz = section_points(a, pts);
        let c = Circle2::fit(&sz)?;
        Some((c, c.rms(&sz)))
    };
    // The angle from an even sample of the inliers (two thousand fix it to
    // a hundredth of a degree), the circle at it from all of them.
    let sample: Vec<Point3<f64>> = inliers.iter().step_by(inliers.len().div_ceil(2000).max(1)).copied().collect();
    let cost = |a: f64| section(a, &sample).map_or(f64::INFINITY, |(_, r)| r);
    // A coarse scan of ±6°, then golden section around the best.
    let step = 1f64.to_radians();
    let best =
        (-6..=6).map(|k| angle_rad + k as f64 * step).min_by(|x, y| cost(*x).total_cmp(&cost(*y))).unwrap_or(angle_rad);
    let (mut lo, mut hi) = (best - step, best + step);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..24 {
        let (m1, m2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if cost(m1) < cost(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    let a = (lo + hi) / 2.0;
    let (c, rms_m) = section(a, &inliers).ok_or("its cross-section fits no circle")?;
    let u = P2::new(a.cos(), a.sin());
    let v = P2::new(-a.sin(), a.cos());
    let mut along: Vec<f64> = pts.iter().map(|p| (P2::new(p.x, p.y) - center).dot(&u)).collect();
    along.sort_unstable_by(f64::total_cmp);
    let pick = |q: f64| along[((along.len() - 1) as f64 * q).round() as usize];
    let (a0, a1) = (pick(0.002), pick(0.998));
    let mid = center + u * (a0 + a1) / 2.0 + v * c.center.x;
    let top = c.center.y + c.radius;
    Ok(Lying {
        measured: Measured::Lying {
            top_center_m: [mid.x, mid.y, top],
            yaw_deg: wrap_yaw_deg(a.to_degrees()),
            diameter_m: 2.0 * c.radius,
            length_m: a1 - a0,
        },
        rms_m,
        gap_m: c.center.y - c.radius,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_curved_top_is_a_lying_cylinder_and_a_disc_a_standing_one() {
        // A lying cylinder along 30°, radius 3 cm, 16 cm long, sampled from above every 2 mm.
        let (r, a) = (0.03f64, 30f64.to_radians());
        let mut lying = Vec::new();
        for i in -40..=40 {
            for j in -15..=15 {
                let (s, t) = (i as f64 * 0.002, j as f64 * 0.002);
                if t.abs() < r {
                    let z = r + (r * r - t * t).sqrt();
                    lying.push([
                        (0.2 + s * a.cos() - t * a.sin()) as f32,
                        (s * a.sin() + t * a.cos()) as f32,
                        z as f32,
                    ]);
                }
            }
        }
        let origin = Point3::new(0.2, 0.0, 0.6);
        let fit = fit_shape(&lying, &origin, &BoxParams::default(), 1).unwrap();
        match fit.measured {
            Measured::Lying { yaw_deg, diameter_m, length_m, top_center_m } => {
                assert!((yaw_deg - 30.0).abs() < 0.5, "{yaw_deg}");
                assert!((diameter_m - 0.06).abs() < 0.002, "{diameter_m}");
                assert!((length_m - 0.16).abs() < 0.005, "{length_m}");
                assert!((top_center_m[0] - 0.2).abs() < 0.003 && (top_center_m[2] - 0.06).abs() < 0.002);
            }
            other => panic!("{other:?}"),
        }
        assert!(fit.confidence > 0.9, "{fit:?}");
        // A standing one: a disc of radius 4 cm at 10 cm.
        let mut standing = Vec::new();
        for i in -25..=25 {
            for j in -25..=25 {
                let (x, y) = (i as f64 * 0.002 + 0.001, j as f64 * 0.002 + 0.001);
                if x * x + y * y <= 0.04f64.powi(2) {
                    standing.push([x as f32, y as f32, 0.1]);
                }
            }
        }
        let fit = fit_shape(&standing, &Point3::new(0.0, 0.0, 0.6), &BoxParams::default(), 1).unwrap();
        match fit.measured {
            Measured::Standing { diameter_m, top_center_m } => {
                assert!((diameter_m - 0.08).abs() < 0.002, "{diameter_m}");
                assert!(top_center_m[0].abs() < 1e-3 && (top_center_m[2] - 0.1).abs() < 1e-3);
            }
            other => panic!("{other:?}"),
        }
        assert!(fit.evidence.top_fill.unwrap() < 0.82);
    }
}
