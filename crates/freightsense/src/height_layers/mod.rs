//! `height-layers`: heights of detected objects above a loading platform from a tilted depth
//! camera, the layer each stands on, and the load they make.
//!
//! Every valid depth pixel of a detection's box becomes a point
//! `z · (x_n, y_n, 1)` (z-depth, not range) and its height is its distance
//! from the platform plane. A 2D box around a basket also holds the platform,
//! the basket's sides and its inside, so the object's height is the highest
//! well-supported mode of the box's height histogram (its top surface), not
//! the box's mean.

mod detection;
mod layers;
mod platform;
mod rays;
mod top;

pub use detection::*;
pub use layers::*;
pub use platform::*;
pub use rays::*;
pub use top::*;

use crate::camera::{CameraModel, Distortion};
use crate::cloud::plane::{PlaneFit, PlaneParams, dominant_plane, inverse_depth_covariance, refine_on_inverse_depth};
use crate::geometry::Plane;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Where the platform plane comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlaneChoice {
    /// The rig's `camera_to_platform` unless a strong fit of the platform in
    /// view disagrees with it by more than the fit's own uncertainty; then
    /// the fitted one, reported with the disagreement (the default: the rig
    /// is the mount's calibration, the surface under it may have moved).
    Auto(Plane),
    /// The rig's `camera_to_platform` always (also fitted, to warn when they disagree).
    Rig(Plane),
    /// Fitted to the depth outside the detections, near `prior` when given.
    Fit {
        /// The rig's plane, when the rig has one.
        prior: Option<Plane>,
    },
}

/// Which height model turns a pixel into a height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ModelChoice {
    /// Point-to-plane distance (this project's).
    Plane,
    /// The paper's `h0 − |OcP2| cos θ`, with the camera height and the ray to
    /// P1 from the platform plane unless given.
    Seed {
        /// Camera height above the platform, metres.
        h0_m: Option<f64>,
        /// Camera-frame ray to P1.
        p1_ray: Option<Vector3<f64>>,
    },
}

/// Everything [`measure_frame`] needs besides its inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameParams {
    /// The height model.
    pub model: ModelChoice,
    /// The box statistic.
    pub statistic: Statistic,
    /// Random pixels per box (the paper's sampling), or every pixel.
    pub samples: Option<usize>,
    /// The top-surface statistic.
    pub top: TopParams,
    /// Layers.
    pub layers: LayerParams,
    /// The plane fit.
    pub fit: FitParams,
    /// A rig plane further than this from the fitted one, degrees, is warned about.
    pub warn_tilt_deg: f64,
    /// … or further than this at the camera's foot, metres.
    pub warn_offset_m: f64,
    /// With [`PlaneChoice::Auto`], the rig's plane is replaced when it is
    /// further from the fitted one, at a detection, than this many of the
    /// fit's own σ…
    pub replace_sigmas: f64,
    /// … and than this, metres (below it either plane measures as well).
    pub replace_floor_m: f64,
    /// With no platform in view, the rig's plane is replaced by the one the
    /// baskets' rims imply when they differ by more than this at a
    /// detection, metres (and by `replace_sigmas` of the rims' residual).
    pub rim_replace_floor_m: f64,
    /// … and never by a plane further than this from the rig's at the
    /// camera's foot, metres: a slope turns the platform, a layer of
    /// undetected baskets' tops or the ground beyond lies a step away.
    pub replace_max_offset_m: f64,
}

impl FrameParams {
    /// The paper's method: its seed model (P1 and h0 from the platform
    /// plane) and the mean of 200 random pixels of each box.
    pub fn paper() -> FrameParams {
        FrameParams {
            model: ModelChoice::Seed { h0_m: None, p1_ray: None },
            statistic: Statistic::Mean,
            samples: Some(200),
            ..FrameParams::default()
        }
    }
}

impl Default for FrameParams {
    fn default() -> Self {
        FrameParams {
            model: ModelChoice::Plane,
            statistic: Statistic::Top,
            samples: None,
            top: TopParams::default(),
            layers: LayerParams::default(),
            fit: FitParams::default(),
            warn_tilt_deg: 1.0,
            warn_offset_m: 0.01,
            replace_sigmas: 3.0,
            replace_floor_m: 0.002,
            rim_replace_floor_m: 0.01,
            replace_max_offset_m: 0.1,
        }
    }
}

/// The platform plane a frame was measured against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformPlane {
    /// The plane used, camera frame, normal towards the camera.
    pub plane: Plane,
    /// `rig`, `fit` (the platform in view) or `rims` (the baskets' rims,
    /// when no platform is in view and they disagree with the rig).
    pub source: &'static str,
    /// The RANSAC fit, when one was made.
    pub fit: Option<PlaneFit>,
    /// Angle between the rig's plane and the fitted one, degrees.
    pub rig_vs_fit_deg: Option<f64>,
    /// Difference of the camera's height above the two, metres.
    pub rig_vs_fit_m: Option<f64>,
    /// The largest height difference of the two planes at a detection, metres.
    pub rig_vs_fit_at_detections_m: Option<f64>,
    /// The rig's plane was replaced by the fitted one ([`PlaneChoice::Auto`]).
    pub replaced_rig: bool,
    /// One σ of the plane's own height error at the detections, metres,
    /// when it was fitted (`None` for the rig's: a calibration says none).
    pub height_sigma_m: Option<f64>,
}

impl PlatformPlane {
    /// The camera's height above the plane, metres.
    pub fn camera_height_m(&self) -> f64 {
        self.plane.signed_distance(&Point3::origin())
    }
}

/// One detection measured.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectResult {
    /// As given.
    pub detection: Detection,
    /// The pixels used, `None` when the box lies outside the image.
    pub roi: Option<PixelBox>,
    /// The box was clipped to the image.
    pub clipped: bool,
    /// What its class means for the load.
    pub cargo: Cargo,
    /// The box's statistics, `None` without enough depth.
    pub stats: Option<RoiStats>,
    /// Fraction of its pixels with depth.
    pub valid_fraction: f64,
    /// Pixels with depth.
    pub valid_pixels: usize,
    /// Its layer, when it has a height.
    pub layer: Option<u32>,
    /// Horizontal distance from the point below the camera, metres.
    pub distance_m: Option<f64>,
    /// Why there is no height (`outside_image`, `no_valid_depth`, `no_top_surface`).
    pub reason: Option<&'static str>,
}

/// A measured frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// The plane used.
    pub platform: PlatformPlane,
    /// The height model used.
    pub model: HeightModel,
    /// One per detection, in input order.
    pub objects: Vec<ObjectResult>,
    /// The load this frame's baskets imply.
    pub counts: LayerCounts,
    /// Things a user should know (clipped boxes, unknown classes, a rig
    /// that disagrees with the platform it sees).
    pub warnings: Vec<String>,
}

impl FrameResult {
    /// True when the load rests on a guess: a basket without a height, or
    /// one whose height within two σ could be on another layer.
    pub fn volume_rests_on_guess(&self, layers: &LayerParams) -> bool {
        self.objects
            .iter()
            .filter(|o| o.cargo.is_basket())
            .any(|o| o.stats.is_none_or(|s| !layers.is_sure(s.height_m, s.sigma_m)))
    }
}

/// Measures one frame: the platform plane, each detection's height and
/// layer, and the load they imply. Fails only without a platform plane.
pub fn measure_frame(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    detections: &[Detection],
    plane: &PlaneChoice,
    params: &FrameParams,
) -> crate::Result<FrameResult> {
    if !rays.fit(depth) {
        return Err(crate::Error::Invalid(format!(
            "a {}×{} depth image of {} values does not fit the camera's rays",
            depth.width,
            depth.height,
            depth.data.len()
        )));
    }
    let mut warnings = Vec::new();
    let clipped: Vec<(Option<PixelBox>, bool)> =
        detections.iter().map(|d| PixelBox::clip(&d.bbox_px, depth.width, depth.height)).collect();
    let exclude: Vec<PixelBox> = clipped.iter().filter_map(|(b, _)| *b).collect();
    let prior = match plane {
        PlaneChoice::Rig(p) | PlaneChoice::Auto(p) => Some(*p),
        PlaneChoice::Fit { prior } => *prior,
    };
    let probes: Vec<(u32, u32)> = exclude.iter().map(|b| ((b.u0 + b.u1) / 2, (b.v0 + b.v1) / 2)).collect();
    let fit = fit_platform(depth, rays, &exclude, &probes, prior.as_ref(), &params.fit);
    let strong = fit.filter(|f| f.is_strong(&params.fit));
    let compare = |rig: &Plane, f: &PlatformFit| PlatformPlane {
        plane: *rig,
        source: "rig",
        fit: Some(f.fit),
        rig_vs_fit_deg: Some(rig.normal.angle(&f.fit.plane.normal).to_degrees()),
        rig_vs_fit_m: Some(rig.signed_distance(&Point3::origin()) - f.fit.plane.signed_distance(&Point3::origin())),
        rig_vs_fit_at_detections_m: Some(plane_gap_m(rig, &f.fit.plane, rays, &probes)),
        replaced_rig: false,
        height_sigma_m: None,
    };
    let unfitted = |p: &Plane| PlatformPlane {
        plane: *p,
        source: "rig",
        fit: None,
        rig_vs_fit_deg: None,
        rig_vs_fit_m: None,
        rig_vs_fit_at_detections_m: None,
        replaced_rig: false,
        height_sigma_m: None,
    };
    let weak = |f: &Option<PlatformFit>| match f {
        Some(f) => format!(
            "{} inliers, height uncertainty {:.1} mm at the detections (need {} and at most {:.1} mm)",
            f.fit.inlier_count,
            f.height_sigma_m * 1000.0,
            params.fit.min_inliers,
            params.fit.max_height_sigma_m * 1000.0
        ),
        None => "no plane among the depth pixels outside the detections".to_string(),
    };
    let off = |p: &PlatformPlane| {
        format!("{:.1}° and {:.0} mm", p.rig_vs_fit_deg.unwrap_or(0.0), p.rig_vs_fit_m.unwrap_or(0.0) * 1000.0)
    };
    // With --plane auto, whether the platform in view checked the rig.
    let mut fit_decided = false;
    let platform = match (plane, strong) {
        (PlaneChoice::Auto(p), Some(f)) => {
            let cmp = compare(p, &f);
            let gap = cmp.rig_vs_fit_at_detections_m.unwrap_or(0.0);
            let offset = cmp.rig_vs_fit_m.unwrap_or(0.0).abs();
            if offset > params.replace_max_offset_m {
                // A plane that far from the rig at the camera's foot is the
                // tops of baskets nobody detected, or the ground: not it.
                warnings.push(format!(
                    "the plane in view is {} off the rig's platform, too far at the camera's foot to be the \
                     platform (undetected baskets' tops?); measured against the rig's",
                    off(&cmp)
                ));
                cmp
            } else if gap > params.replace_floor_m && gap > params.replace_sigmas * f.height_sigma_m {
                fit_decided = true;
                warnings.push(format!(
                    "the rig's platform is {} off the platform in view ({:.0} mm at a detection, the fit's σ \
                     {:.1} mm); measured against the one in view",
                    off(&cmp),
                    gap * 1000.0,
                    f.height_sigma_m * 1000.0
                ));
                PlatformPlane {
                    plane: f.fit.plane,
                    source: "fit",
                    replaced_rig: true,
                    height_sigma_m: Some(f.height_sigma_m),
                    ..cmp
                }
            } else {
                fit_decided = true;
                cmp
            }
        }
        (PlaneChoice::Auto(p), None) => unfitted(p),
        (PlaneChoice::Rig(p), Some(f)) => {
            let cmp = compare(p, &f);
            if cmp.rig_vs_fit_deg.is_some_and(|d| d > params.warn_tilt_deg)
                || cmp.rig_vs_fit_m.is_some_and(|m| m.abs() > params.warn_offset_m)
            {
                warnings.push(format!(
                    "the rig's platform is {} off the platform in view (was the camera knocked, or is the \
                     trailer twisted?); --plane auto or fit measures against the one in view",
                    off(&cmp)
                ));
            }
            cmp
        }
        (PlaneChoice::Rig(p), None) => unfitted(p),
        (PlaneChoice::Fit { prior }, Some(f)) => match prior {
            Some(p) => PlatformPlane {
                plane: f.fit.plane,
                source: "fit",
                height_sigma_m: Some(f.height_sigma_m),
                ..compare(p, &f)
            },
            None => PlatformPlane {
                plane: f.fit.plane,
                source: "fit",
                fit: Some(f.fit),
                height_sigma_m: Some(f.height_sigma_m),
                ..unfitted(&f.fit.plane)
            },
        },
        (PlaneChoice::Fit { prior: Some(p) }, None) => {
            warnings.push(format!(
                "too little platform in view to fit it ({}); measured against the rig's plane",
                weak(&fit)
            ));
            unfitted(p)
        }
        (PlaneChoice::Fit { prior: None }, None) => {
            return Err(crate::Error::not_found(
                crate::ErrorKind::NoPlane,
                format!("no platform plane: {} (give a rig with camera_to_platform and --plane rig)", weak(&fit)),
            ));
        }
    };
    for (k, (det, (roi, was_clipped))) in detections.iter().zip(&clipped).enumerate() {
        if Cargo::of_class(&det.class) == Cargo::Unknown {
            warnings.push(format!("detection {k}: unknown class `{}` (kept, not counted in the load)", det.class));
        }
        if *was_clipped {
            warnings.push(format!(
                "detection {k}: box {:?} reaches outside the {}×{} image{}",
                det.bbox_px,
                depth.width,
                depth.height,
                if roi.is_some() { "; clipped to it" } else { "; nothing of it is inside" }
            ));
        }
    }
    let mut platform = platform;
    let mut objects = measure_objects(depth, rays, detections, &clipped, &platform, params);
    // No platform in view to check the rig against: the baskets' rims,
    // each on a whole number of layers, are the platform's evidence.
    if let (PlaneChoice::Auto(rig), false) = (plane, fit_decided)
        && let Some(rims) = rim_plane(rays, &objects, &platform.plane, &params.layers)
    {
        // The same comparison with the rig as a fit in view gets.
        let cmp = compare(rig, &PlatformFit { fit: rims, height_sigma_m: rims.residual_m });
        let gap = cmp.rig_vs_fit_at_detections_m.unwrap_or(0.0);
        let offset = cmp.rig_vs_fit_m.unwrap_or(0.0).abs();
        if gap > params.rim_replace_floor_m
            && gap > params.replace_sigmas * rims.residual_m
            && offset <= params.replace_max_offset_m
        {
            let mut rims = rims;
            let against = |rims: &PlaneFit, objects: &mut Vec<ObjectResult>| {
                let platform = PlatformPlane {
                    plane: rims.plane,
                    source: "rims",
                    replaced_rig: true,
                    height_sigma_m: Some(rims.residual_m),
                    ..compare(rig, &PlatformFit { fit: *rims, height_sigma_m: rims.residual_m })
                };
                *objects = measure_objects(depth, rays, detections, &clipped, &platform, params);
                platform
            };
            platform = against(&rims, &mut objects);
            // Each top was read against the rig's tilted plane; read
            // against the rims' own, they place it better.
            for _ in 0..RIM_ROUNDS {
                match rim_plane(rays, &objects, &rims.plane, &params.layers) {
                    Some(next) if plane_gap_m(&rims.plane, &next.plane, rays, &probes) > 0.001 => {
                        rims = next;
                        platform = against(&rims, &mut objects);
                    }
                    _ => break,
                }
            }
            warnings.push(format!(
                "no platform in view, and the rims of {} baskets put it {} off the rig's ({:.0} mm at a \
                 detection); measured against the rims' plane",
                rims.inlier_count,
                off(&platform),
                platform.rig_vs_fit_at_detections_m.unwrap_or(0.0) * 1000.0
            ));
        }
    }
    let model = model_of(&platform, params);
    let counts = LayerCounts::from_seen(objects.iter().filter_map(|o| Some((o.cargo, o.layer?))));
    Ok(FrameResult { platform, model, objects, counts, warnings })
}

/// The height model `params` asks for, over `platform`.
fn model_of(platform: &PlatformPlane, params: &FrameParams) -> HeightModel {
    match params.model {
        ModelChoice::Plane => HeightModel::above(&platform.plane),
        ModelChoice::Seed { h0_m, p1_ray } => HeightModel::seed(
            h0_m.unwrap_or_else(|| platform.camera_height_m()),
            &p1_ray.unwrap_or_else(|| -platform.plane.normal.into_inner()),
        ),
    }
}

/// Each detection measured against `platform`.
fn measure_objects(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    detections: &[Detection],
    clipped: &[(Option<PixelBox>, bool)],
    platform: &PlatformPlane,
    params: &FrameParams,
) -> Vec<ObjectResult> {
    let model = model_of(platform, params);
    let foot = Point3::origin() - platform.plane.normal.into_inner() * platform.camera_height_m();
    let mut objects = Vec::with_capacity(detections.len());
    for (k, (det, &(roi, was_clipped))) in detections.iter().zip(clipped).enumerate() {
        let cargo = Cargo::of_class(&det.class);
        let mut obj = ObjectResult {
            detection: det.clone(),
            roi,
            clipped: was_clipped,
            cargo,
            stats: None,
            valid_fraction: 0.0,
            valid_pixels: 0,
            layer: None,
            distance_m: None,
            reason: None,
        };
        let Some(r) = roi else {
            obj.reason = Some("outside_image");
            objects.push(obj);
            continue;
        };
        // The paper's methods read every pixel of the box, as the paper does.
        let read = if params.statistic == Statistic::Top && params.samples.is_none() {
            params.top.read_for(depth, &r, cargo)
        } else {
            RoiRead::all(r.upper_middle())
        };
        let hist = roi_histogram(depth, rays, &model, &r, &read, params.samples, k as u64 + 1);
        obj.valid_fraction = hist.valid_fraction();
        obj.valid_pixels = hist.valid;
        obj.stats = hist.stats(params.statistic, &params.top).map(|s| RoiStats {
            // The plane's own uncertainty adds to the box's.
            sigma_m: s.sigma_m.hypot(platform.height_sigma_m.unwrap_or(0.0)),
            ..s
        });
        match obj.stats {
            Some(s) => {
                obj.layer = Some(params.layers.layer_of(s.height_m));
                obj.distance_m =
                    roi_point_at_height(rays, &HeightModel::above(&platform.plane), &r, s.height_m).map(|p| {
                        let d = p - foot;
                        (d - platform.plane.normal.into_inner() * platform.plane.normal.dot(&d)).norm()
                    });
            }
            None => {
                obj.reason = Some(if hist.valid < params.top.min_pixels { "no_valid_depth" } else { "no_top_surface" })
            }
        }
        objects.push(obj);
    }
    objects
}

/// The platform that the baskets' rims imply: each basket's top is a whole
/// number of layers above it. Planes through three tops, each lowered by one
/// of the layers around what `plane` says, are tried; the one that puts the
/// most tops on a whole layer (within `RIM_TOLERANCE_M`) wins, the nearest to
/// `plane` among equals (a plane a layer lower fits the tops as well), and is
/// refitted on those tops. Needs four baskets (one more than a plane, so that
/// the residual says how well they agree); the residual is its uncertainty.
fn rim_plane(rays: &Rays, objects: &[ObjectResult], plane: &Plane, layers: &LayerParams) -> Option<PlaneFit> {
    let up = plane.normal.into_inner();
    let model = HeightModel::above(plane);
    let step = layers.layer_height_m;
    let tops: Vec<(Point3<f64>, u32)> = objects
        .iter()
        .filter(|o| o.cargo.is_basket() && !o.clipped)
        .filter_map(|o| {
            let (s, r) = (o.stats?, o.roi?);
            Some((roi_point_at_height(rays, &model, &r, s.height_m)?, o.layer?))
        })
        .take(MAX_RIM_TOPS)
        .collect();
    if tops.len() < 4 {
        return None;
    }
    // The tops on a whole layer above `cand`, each lowered to the platform.
    let feet_on = |cand: &Plane| -> Vec<Point3<f64>> {
        tops.iter()
            .filter_map(|(t, _)| {
                let h = cand.signed_distance(t);
                let l = (h / step).round();
                (l >= 1.0 && (h - l * step).abs() < RIM_TOLERANCE_M).then(|| t - cand.normal.into_inner() * l * step)
            })
            .collect()
    };
    let moved = |cand: &Plane| {
        tops.iter().map(|(t, _)| (cand.signed_distance(t) - plane.signed_distance(t)).abs()).sum::<f64>()
    };
    let n = tops.len();
    let mut best: Option<(usize, f64, Plane)> = None;
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                for shift in 0..27u32 {
                    let lowered = |(t, l): &(Point3<f64>, u32), d: u32| {
                        let l = *l as i64 + d as i64 - 1;
                        (l >= 1).then(|| t - up * l as f64 * step)
                    };
                    let (Some(a), Some(b), Some(c)) =
                        (lowered(&tops[i], shift % 3), lowered(&tops[j], shift / 3 % 3), lowered(&tops[k], shift / 9))
                    else {
                        continue;
                    };
                    let Some(cand) = Plane::through(&a, &b, &c).map(|p| p.facing(&Point3::origin())) else { continue };
                    let score = (feet_on(&cand).len(), moved(&cand));
                    if best.is_none_or(|(count, m, _)| score.0 > count || (score.0 == count && score.1 < m)) {
                        best = Some((score.0, score.1, cand));
                    }
                }
            }
        }
    }
    let (_, _, cand) = best?;
    let feet = feet_on(&cand);
    if feet.len() < 4 {
        return None;
    }
    let fitted = Plane::fit(feet.iter())?.facing(&Point3::origin());
    let residual_m =
        (feet.iter().map(|p| fitted.signed_distance(p).powi(2)).sum::<f64>() / (feet.len() - 3) as f64).sqrt();
    Some(PlaneFit {
        plane: fitted,
        inlier_count: feet.len(),
        inlier_fraction: feet.len() as f64 / n as f64,
        residual_m,
    })
}

/// Rounds of reading the tops against the rims' plane and refitting it.
const RIM_ROUNDS: usize = 3;
/// A basket's top within this of a whole layer above a plane is on it, metres.
const RIM_TOLERANCE_M: f64 = 0.015;
/// The rims tried for the platform: enough for a plane, few enough to try
/// every three of them.
const MAX_RIM_TOPS: usize = 12;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::depth::DepthImage;

    #[test]
    fn clipping_keeps_pixel_centres_inside() {
        assert_eq!(
            PixelBox::clip(&[10.0, 20.0, 30.0, 25.0], 100, 100),
            (Some(PixelBox { u0: 10, v0: 20, u1: 30, v1: 25 }), false)
        );
        let (b, clipped) = PixelBox::clip(&[-20.0, 90.0, 30.0, 140.0], 100, 100);
        assert_eq!((b, clipped), (Some(PixelBox { u0: 0, v0: 90, u1: 30, v1: 100 }), true));
        assert_eq!(PixelBox::clip(&[120.0, 0.0, 150.0, 10.0], 100, 100), (None, true));
    }

    #[test]
    fn rig_plane_and_both_models_agree_on_a_level_platform() {
        // Camera 1 m up, pitched 45° down; a point 0.3 m above the platform.
        let t = camera_to_platform(45.0, 1.0);
        let plane = platform_plane(&t);
        let q = t.inverse() * Point3::new(0.8, 0.1, 0.3);
        assert!((HeightModel::above(&plane).height(&q) - 0.3).abs() < 1e-12);
        let down = t.inverse().rotation * -Vector3::z();
        assert!((HeightModel::seed(1.0, &down).height(&q) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn the_top_surface_is_the_highest_supported_mode_not_the_mean() {
        let mut h = HeightHistogram::new();
        // Platform, a basket's side wall (uniform), its rim, a few flyers above.
        for k in 0..4000 {
            h.add(0.001 * (k % 7) as f64, k % 2 == 0);
        }
        for k in 0..3000 {
            h.add(0.26 * k as f64 / 3000.0, k % 2 == 0);
        }
        for k in 0..800 {
            h.add(0.26 + 0.001 * ((k % 3) as f64 - 1.0), k % 2 == 0);
        }
        for k in 0..30 {
            h.add(0.5 + k as f64 * 0.01, true);
        }
        // A neighbour's top taken in at the box's border only.
        for k in 0..900 {
            h.add(0.52 + 0.001 * (k % 5) as f64, false);
        }
        h.looked = h.valid;
        let s = h.stats(Statistic::Top, &TopParams::default()).unwrap();
        assert!((s.height_m - 0.26).abs() < 0.004, "{}", s.height_m);
        assert!(s.mean_m < 0.15, "the mean sits far below the rim: {}", s.mean_m);
        assert!(s.p10_m < 0.01 && s.p90_m > 0.2, "{s:?}");
    }

    #[test]
    fn pinhole_rows_and_the_ray_table_give_the_same_heights() {
        let cam = CameraModel::pinhole(40, 30, 30.0, 30.0, 19.5, 14.5);
        let depth = DepthImage {
            width: 40,
            height: 30,
            data: (0..1200).map(|i| 800 + (i % 40) as u16 * 3).collect(),
            scale: 0.001,
        };
        let model = HeightModel { k: Vector3::new(0.1, -0.7, -0.7).normalize(), offset_m: 1.0 };
        let roi = PixelBox { u0: 5, v0: 3, u1: 33, v1: 27 };
        let read = TopParams::default().read_for(&depth, &roi, Cargo::Empty);
        let a = roi_histogram(&depth, &Rays::of(&cam), &model, &roi, &read, None, 0);
        let b = roi_histogram(
            &depth,
            &Rays::Table { grid: cam.normalized_grid(), width: 40 },
            &model,
            &roi,
            &read,
            None,
            0,
        );
        assert_eq!(a.valid, roi.area());
        assert!((a.sum_m - b.sum_m).abs() < 1e-3, "{} {}", a.sum_m, b.sum_m);
    }

    #[test]
    fn layers_and_hidden_baskets() {
        let p = LayerParams::default();
        assert_eq!(
            (p.layer_of(0.07), p.layer_of(0.26), p.layer_of(0.31), p.layer_of(0.52), p.layer_of(0.79)),
            (1, 1, 2, 2, 3)
        );
        let c = LayerCounts::from_seen([
            (Cargo::Full, 1),
            (Cargo::Empty, 1),
            (Cargo::Empty, 2),
            (Cargo::Loose, 1),
            (Cargo::Unknown, 1),
        ]);
        assert_eq!(c.baskets, vec![3, 1]);
        assert_eq!(c.full, vec![2, 0]);
        assert_eq!(c.layers_full(1), 1);
        let mut run = LayerCounts { baskets: vec![4], full: vec![4] };
        run.keep_max(&c);
        assert_eq!((run.baskets, run.full), (vec![4, 1], vec![4, 0]));
    }

    /// A camera `height_m` above a platform, pitched `pitch_deg` down
    /// along its x axis.
    fn camera_to_platform(pitch_deg: f64, height_m: f64) -> Isometry3<f64> {
        let p = pitch_deg.to_radians();
        let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(-p.sin(), 0.0, -p.cos()),
            Vector3::new(p.cos(), 0.0, -p.sin()),
        ]));
        Isometry3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, height_m),
            nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    /// A camera 1.2 m above a platform, pitched 50° down, the platform then
    /// turned by `tilt_deg` about its y axis (a slope the rig does not
    /// know): the rig's `camera_to_platform` and the true one.
    fn mounting(tilt_deg: f64) -> (Isometry3<f64>, Isometry3<f64>) {
        let rig = camera_to_platform(50.0, 1.2);
        let slope = Isometry3::rotation(Vector3::y() * tilt_deg.to_radians());
        (rig, slope * rig)
    }

    /// Six flat basket tops (0.3 × 0.25 m, at the given heights, in rows
    /// 0.6, 0.95 and 1.3 m ahead) seen by a 320 × 240 camera mounted as `truth`, the platform around them in view
    /// or not: the depth image (noise-free) and the detections.
    fn tops_scene(
        truth: &Isometry3<f64>,
        heights: [f64; 6],
        platform: bool,
    ) -> (DepthImage, CameraModel, Vec<Detection>) {
        let cam = CameraModel::pinhole(320, 240, 200.0, 200.0, 159.5, 119.5);
        let rects: Vec<(f64, f64, f64)> =
            (0..6).map(|k| (0.6 + 0.35 * (k / 2) as f64, -0.2 + 0.4 * (k % 2) as f64, heights[k])).collect();
        let inside = |(x, y, _): &(f64, f64, f64), p: &Point3<f64>| (p.x - x).abs() < 0.15 && (p.y - y).abs() < 0.125;
        let (o, mut data) = (truth.translation.vector, Vec::with_capacity(320 * 240));
        for v in 0..240 {
            for u in 0..320 {
                let d = truth.rotation * Vector3::new((u as f64 - 159.5) / 200.0, (v as f64 - 119.5) / 200.0, 1.0);
                let hit = |h: f64| Some((h - o.z) / d.z).filter(|t| *t > 0.0).map(|t| (t, Point3::from(o + d * t)));
                let top = rects
                    .iter()
                    .filter_map(|r| hit(r.2).filter(|(_, p)| inside(r, p)).map(|(t, _)| t))
                    .fold(f64::INFINITY, f64::min);
                let floor =
                    hit(0.0).filter(|(_, p)| platform && (0.3..2.5).contains(&p.x) && p.y.abs() < 0.8).map(|(t, _)| t);
                let z = if top.is_finite() { Some(top) } else { floor };
                data.push(z.map_or(0, |z| (z / 0.001).round() as u16));
            }
        }
        let dets = rects
            .iter()
            .map(|&(x, y, h)| {
                let corners = [(-0.15, -0.125), (0.15, -0.125), (-0.15, 0.125), (0.15, 0.125)]
                    .map(|(dx, dy)| truth.inverse() * Point3::new(x + dx, y + dy, h))
                    .map(|c| (200.0 * c.x / c.z + 159.5, 200.0 * c.y / c.z + 119.5));
                let (us, vs) = (corners.map(|c| c.0), corners.map(|c| c.1));
                let lo = |a: [f64; 4]| a.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = |a: [f64; 4]| a.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                Detection { class: "basket".into(), score: None, bbox_px: [lo(us), lo(vs), hi(us), hi(vs)] }
            })
            .collect();
        (DepthImage { width: 320, height: 240, data, scale: 0.001 }, cam, dets)
    }

    /// `tops_scene` measured with `--plane auto` against the rig's mounting.
    fn auto_frame(rig: &Isometry3<f64>, truth: &Isometry3<f64>, tops: [f64; 6], platform: bool) -> FrameResult {
        let (depth, cam, dets) = tops_scene(truth, tops, platform);
        let auto = PlaneChoice::Auto(platform_plane(rig));
        measure_frame(&depth, &Rays::of(&cam), &dets, &auto, &FrameParams::default()).unwrap()
    }

    fn heights(r: &FrameResult) -> Vec<f64> {
        r.objects.iter().map(|o| o.stats.map_or(f64::NAN, |s| s.height_m)).collect()
    }

    #[test]
    fn auto_replaces_a_rig_plane_the_platform_in_view_disagrees_with() {
        let (rig, truth) = mounting(3.0);
        let tops = [0.26, 0.26, 0.26, 0.26, 0.52, 0.26];
        let auto = auto_frame(&rig, &truth, tops, true);
        assert_eq!((auto.platform.source, auto.platform.replaced_rig), ("fit", true), "{:?}", auto.warnings);
        assert!(auto.platform.rig_vs_fit_at_detections_m.unwrap() > 0.02);
        for (h, t) in heights(&auto).iter().zip(tops) {
            assert!((h - t).abs() < 0.003, "{:?}", heights(&auto));
        }
        let layers: Vec<Option<u32>> = auto.objects.iter().map(|o| o.layer).collect();
        assert_eq!(layers, [1, 1, 1, 1, 2, 1].map(Some));
        // The rig alone measures against the slope it does not know.
        let (depth, cam, dets) = tops_scene(&truth, tops, true);
        let rig_only = PlaneChoice::Rig(platform_plane(&rig));
        let rigged = measure_frame(&depth, &Rays::of(&cam), &dets, &rig_only, &FrameParams::default()).unwrap();
        assert_eq!((rigged.platform.source, rigged.platform.replaced_rig), ("rig", false));
        assert!(heights(&rigged).iter().zip(tops).any(|(h, t)| (h - t).abs() > 0.02), "{:?}", heights(&rigged));
    }

    #[test]
    fn auto_keeps_a_rig_plane_the_platform_in_view_agrees_with() {
        let (rig, _) = mounting(0.0);
        let r = auto_frame(&rig, &rig, [0.26; 6], true);
        assert_eq!((r.platform.source, r.platform.replaced_rig, r.platform.height_sigma_m), ("rig", false, None));
        assert!(r.platform.rig_vs_fit_at_detections_m.unwrap() < 0.001);
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }

    #[test]
    fn with_no_platform_in_view_the_rims_stand_in_for_it() {
        let (rig, truth) = mounting(3.0);
        let tops = [0.26, 0.26, 0.26, 0.26, 0.52, 0.52];
        let r = auto_frame(&rig, &truth, tops, false);
        assert_eq!((r.platform.source, r.platform.replaced_rig), ("rims", true), "{:?}", r.warnings);
        assert!(r.platform.rig_vs_fit_deg.unwrap() > 2.5, "{:?}", r.platform);
        for (h, t) in heights(&r).iter().zip(tops) {
            assert!((h - t).abs() < 0.004, "{:?}", heights(&r));
        }
        assert!(r.warnings.iter().any(|w| w.contains("rims of 6 baskets")), "{:?}", r.warnings);
        // Level, the rims agree with the rig and change nothing.
        assert_eq!(auto_frame(&rig, &rig, tops, false).platform.source, "rig");
    }

    /// Heights drawn about `h` with a triangular spread of ±`half_m`.
    fn around(h: &mut HeightHistogram, at: f64, half_m: f64, n: usize) {
        for k in 0..n {
            let a = (k % 17) as f64 / 16.0 + (k % 13) as f64 / 12.0 - 1.0;
            h.add(at + a * half_m, true);
        }
    }

    #[test]
    fn a_thin_top_is_at_its_peak_a_broad_one_at_its_edge() {
        // A rim's top face alone: a spike.
        let mut rim = HeightHistogram::new();
        around(&mut rim, 0.26, 0.004, 2000);
        for k in 0..8000 {
            rim.add(0.02 * (k % 10) as f64 / 10.0, true); // the crate's floor
        }
        let t = rim.top_surface(&TopParams::default()).unwrap();
        assert!((t.height_m - 0.26).abs() < 0.0015, "{t:?}");
        assert_eq!(t.evidence, Evidence::Rim);
        // A wall up to the top, seen side-on: a plateau with an edge.
        let mut wall = HeightHistogram::new();
        for k in 0..4000 {
            around(&mut wall, 0.1 + 0.16 * k as f64 / 4000.0, 0.003, 1);
        }
        let t = wall.top_surface(&TopParams::default()).unwrap();
        assert!((t.height_m - 0.26).abs() < 0.003, "{t:?}");
        assert_eq!(t.evidence, Evidence::Wall);
        // Filling over most of the box.
        let mut full = HeightHistogram::new();
        around(&mut full, 0.25, 0.008, 3000);
        around(&mut full, 0.05, 0.01, 1000);
        let t = full.top_surface(&TopParams::default()).unwrap();
        assert_eq!(t.evidence, Evidence::FillSurface);
        // The stated σ grows with the top's blur.
        let mut blurred = HeightHistogram::new();
        around(&mut blurred, 0.26, 0.012, 2000);
        assert!(
            blurred.top_surface(&TopParams::default()).unwrap().sigma_m
                > 1.5 * rim.top_surface(&TopParams::default()).unwrap().sigma_m
        );
    }

    #[test]
    fn a_layer_is_sure_only_when_two_sigma_stay_on_it() {
        let p = LayerParams::default();
        assert!(p.is_sure(0.26, 0.005));
        assert!(!p.is_sure(0.29, 0.01), "0.29 + 2 σ reaches the second layer's 0.30");
        assert!(p.is_sure(0.52, 0.015));
    }

    #[test]
    fn the_rows_just_below_a_farther_background_are_left_out() {
        // Background 2 m at rows 0–9, a surface 1 m from row 10: a stereo
        // camera smears the surface's depth up into the background's rows.
        let data = (0..20 * 16).map(|i| if i / 16 < 10 { 2000 } else { 1000 }).collect();
        let depth = DepthImage { width: 16, height: 20, data, scale: 0.001 };
        let cam = CameraModel::pinhole(16, 20, 20.0, 20.0, 7.5, 9.5);
        let model = HeightModel { k: Vector3::new(0.0, -0.7, -0.7).normalize(), offset_m: 1.0 };
        let roi = PixelBox { u0: 0, v0: 0, u1: 16, v1: 20 };
        let read = TopParams::default().read_for(&depth, &roi, Cargo::Empty);
        let h = roi_histogram(&depth, &Rays::of(&cam), &model, &roi, &read, None, 0);
        assert_eq!(h.valid, 16 * 20 - 16 * 3, "rows 10, 11 and 12 are dropped");
        let all = roi_histogram(&depth, &Rays::of(&cam), &model, &roi, &RoiRead::all(roi), None, 0);
        assert_eq!(all.valid, 16 * 20);
    }

    #[test]
    fn loose_fruit_is_read_within_its_own_depth() {
        // An orange at 1 m in the middle of its box, a crate wall 10 cm behind it.
        let data = (0..40 * 40)
            .map(|i| if (10..30).contains(&(i % 40)) && (10..30).contains(&(i / 40)) { 1000 } else { 1100 })
            .collect();
        let depth = DepthImage { width: 40, height: 40, data, scale: 0.001 };
        let roi = PixelBox { u0: 0, v0: 0, u1: 40, v1: 40 };
        let read = TopParams::default().read_for(&depth, &roi, Cargo::Loose);
        assert_eq!((read.raw_min, read.raw_max), (940, 1060));
        assert_eq!(read.central, roi.centre());
        let basket = TopParams::default().read_for(&depth, &roi, Cargo::Full);
        assert_eq!((basket.raw_min, basket.raw_max), (1, u16::MAX));
    }
}
