//! `rig fit` and `rig check`: making and checking a camera mounting from a depth frame of the empty
//! platform (or trailer, or floor), for commissioning.
//!
//! The surface is fitted by RANSAC and refined on inverse depth (the D455's
//! error grows with the square of the depth, so inverse depth is the
//! maximum-likelihood fit); the fit's own covariance gives the uncertainty
//! of the tilt and the height, and a check passes only when the deviation
//! plus a margin for that uncertainty is within the thresholds.

use crate::camera::CameraModel;
use crate::cloud::conveying::{Conveying, ConveyingParams, above_refitted_plate, raised};
use crate::cloud::plane::{PlaneFit, PlaneParams, dominant_plane, inverse_depth_covariance, refine_on_inverse_depth};
use crate::depth::DepthImage;
use crate::error::{Error, ErrorKind, Result};
use crate::geometry::Plane;
use crate::geometry::rect::{P2, min_area_rect};
use crate::height_layers::Rays;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Parameters of [`fit_surface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceParams {
    /// Every `stride`-th pixel in u and v.
    pub stride: u32,
    /// Pixels farther than this are not used, metres.
    pub max_range_m: f64,
    /// RANSAC (its band is widened ×2 for the inverse-depth refinement).
    pub ransac: PlaneParams,
    /// A plane holding a smaller fraction of the pixels is not the surface.
    pub min_inlier_fraction: f64,
    /// Which surface the mounting is measured from.
    pub surface: Surface,
}

/// The surface a mounting is measured from: the one objects rest on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Surface {
    /// The tops of wheels or rollers above the fitted plate when they are
    /// measured ([`crate::cloud::conveying`]), else the plate.
    Auto(ConveyingParams),
    /// The fitted plane itself (a belt, a floor).
    Plate,
    /// The given height above the fitted plate (a deck's datasheet figure), metres.
    AbovePlate(f64),
}

/// Which surface a fit measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SurfaceKind {
    /// The measured wheel tops.
    WheelTops,
    /// The plate (or floor, or belt).
    Plate,
    /// A given height above the plate.
    GivenOffset,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        SurfaceParams {
            stride: 2,
            max_range_m: 6.0,
            ransac: PlaneParams { threshold_m: 0.02, iterations: 300, sample_count: 4000, seed: 1 },
            min_inlier_fraction: 0.3,
            surface: Surface::Auto(ConveyingParams::default()),
        }
    }
}

/// The surface fitted to a frame, with what a commissioning report needs.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceFit {
    /// The refined fit (camera frame, normal towards the camera): the
    /// conveying surface's plane, with the plate's inliers and residual.
    pub fit: PlaneFit,
    /// The surface measured from.
    pub surface: SurfaceKind,
    /// Its height above the fitted plate (`fit.plane` is the plate's moved
    /// up by it), metres; 0 for the plate.
    pub offset_m: f64,
    /// The wheel tops [`Surface::Auto`] saw above the plate, measured or not.
    pub conveying: Option<Conveying>,
    /// The camera's height above the surface, metres.
    pub camera_height_m: f64,
    /// Angle of the optical axis from straight down onto the surface, degrees.
    pub tilt_deg: f64,
    /// One σ of the height from the fit (and the wheel tops' height), metres.
    pub sigma_height_m: f64,
    /// The part of it a second frame of the same surface would scatter by
    /// (the wheel tops' method error, the same in both, left out), metres.
    pub sigma_height_repeat_m: f64,
    /// One σ of the surface's direction from the fit, degrees.
    pub sigma_tilt_deg: f64,
    /// Fraction of the image's pixels with depth.
    pub fill_fraction: f64,
    /// RMS of the inliers' depth about the plane along their rays, metres.
    pub depth_noise_m: f64,
    /// The median depth of the inliers, metres.
    pub median_depth_m: f64,
    /// Pixel indices (v · width + u) of the inliers, for pictures.
    pub inlier_pixels: Vec<u32>,
}

/// Fits the surface that most of a frame's depth lies on; `no_plane` when
/// no plane holds `min_inlier_fraction` of the pixels (a frame of clutter).
pub fn fit_surface(depth: &DepthImage, rays: &Rays, params: &SurfaceParams) -> Result<SurfaceFit> {
    let stride = params.stride.max(1);
    let (mut points, mut pixels) = (Vec::new(), Vec::new());
    for v in (0..depth.height).step_by(stride as usize) {
        for u in (0..depth.width).step_by(stride as usize) {
            let Some(z) = depth.metres(u, v) else { continue };
            let (x, y) = rays.at(u, v);
            let p = Point3::new(x * z, y * z, z);
            if p.coords.norm() <= params.max_range_m {
                points.push(p);
                pixels.push(v * depth.width + u);
            }
        }
    }
    let no_plane = |why: String| Error::not_found(ErrorKind::NoPlane, format!("no surface plane: {why}"));
    if points.len() < 100 {
        return Err(no_plane(format!("only {} pixels with depth within {} m", points.len(), params.max_range_m)));
    }
    let flat: Vec<[f32; 3]> = points.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    let start =
        dominant_plane(&flat, &Point3::origin(), &params.ransac).ok_or_else(|| no_plane("RANSAC found none".into()))?;
    let band = 2.0 * params.ransac.threshold_m;
    let (mut fit, mut inliers) = refine_on_inverse_depth(&points, &start, band);
    // Wheel tops are a few pixels wide, so every pixel is read for them.
    let dense = || {
        let mut all = Vec::with_capacity((depth.width * depth.height) as usize);
        for v in 0..depth.height {
            for u in 0..depth.width {
                let Some(z) = depth.metres(u, v) else { continue };
                let (x, y) = rays.at(u, v);
                let p = Point3::new(x * z, y * z, z);
                if p.coords.norm() <= params.max_range_m {
                    all.push(p);
                }
            }
        }
        all
    };
    let (mut conveying, mut surface, mut offset_m) = (None, SurfaceKind::Plate, 0.0);
    match params.surface {
        Surface::Plate => {}
        Surface::AbovePlate(m) => {
            (fit, inliers) = refine_on_inverse_depth(&points, &fit, band.min(0.5 * m));
            (surface, offset_m) = (SurfaceKind::GivenOffset, m);
        }
        Surface::Auto(c) => {
            ((fit, inliers), conveying) = above_refitted_plate(
                &dense(),
                (fit, inliers),
                |f| f.0.plane,
                |f, b| refine_on_inverse_depth(&points, &f.0, b),
                band,
                &c,
            );
            if let Some(w) = conveying.filter(|w| w.measured) {
                (surface, offset_m) = (SurfaceKind::WheelTops, w.offset_m);
            }
        }
    }
    let wheels = conveying.filter(|_| surface == SurfaceKind::WheelTops);
    if fit.inlier_fraction < params.min_inlier_fraction {
        return Err(no_plane(format!(
            "the best plane holds {:.0} % of the pixels, less than {:.0} % (is the platform empty and in view?)",
            fit.inlier_fraction * 100.0,
            params.min_inlier_fraction * 100.0
        )));
    }
    let plane = fit.plane;
    let n = plane.normal.into_inner();
    let on_plane = |p: &Point3<f64>| {
        let r = p.coords / p.z;
        plane.d / n.dot(&r) // z where the ray meets the plane
    };
    // Inverse depth is biased by the noise: E[1/z'] = (1/z)(1 + σ²/z²), so
    // the fitted plane sits nearer by that factor; undo it with the noise
    // the residuals show (a tenth of a millimetre at 1.4 m).
    let rel2 =
        inliers.iter().map(|p| ((p.z - on_plane(p)) / on_plane(p)).powi(2)).sum::<f64>() / inliers.len().max(1) as f64;
    let camera_height_m = plane.signed_distance(&Point3::origin()) * (1.0 + rel2) - offset_m;
    let tilt_deg = (-n.z).clamp(-1.0, 1.0).acos().to_degrees();
    let (sigma_plate_m, sigma_tilt_deg) = match inverse_depth_covariance(&plane, &inliers) {
        Some((m, cov)) => {
            let len = m.norm();
            let g = -m / len.powi(3);
            let sh = (g.transpose() * cov * g)[0].max(0.0).sqrt();
            let mh = m / len;
            let p = Matrix3::identity() - mh * mh.transpose();
            let cn = p * cov * p / (len * len);
            (sh, cn.trace().max(0.0).sqrt().to_degrees())
        }
        None => (f64::INFINITY, f64::INFINITY),
    };
    let sigma_height_m = sigma_plate_m.hypot(wheels.map_or(0.0, |c| c.sigma_m));
    let sigma_height_repeat_m = sigma_plate_m.hypot(wheels.map_or(0.0, |c| c.repeat_sigma_m));
    let mut zs: Vec<f64> = inliers.iter().map(|p| p.z).collect();
    let mid = zs.len() / 2;
    // No inlier (a caller's inlier fraction of 0) has no median depth.
    let median_depth_m = if zs.is_empty() { f64::NAN } else { *zs.select_nth_unstable_by(mid, f64::total_cmp).1 };
    let depth_noise_m =
        (inliers.iter().map(|p| (p.z - on_plane(p)).powi(2)).sum::<f64>() / inliers.len().max(1) as f64).sqrt();
    let inlier_pixels =
        points.iter().zip(&pixels).filter(|(p, _)| plane.signed_distance(p).abs() < band).map(|(_, &i)| i).collect();
    fit.plane = raised(&plane, offset_m);
    Ok(SurfaceFit {
        fit,
        surface,
        offset_m,
        conveying,
        camera_height_m,
        tilt_deg,
        sigma_height_m,
        sigma_height_repeat_m,
        sigma_tilt_deg,
        fill_fraction: depth.valid_fraction(),
        depth_noise_m,
        median_depth_m,
        inlier_pixels,
    })
}

/// Where the platform frame's origin and `x` axis come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    /// The surface point below the camera, `x` along the camera's `x`.
    Foot,
    /// Two pixels on the surface: the origin, and a point along `+x`.
    Pixels {
        /// The origin's pixel `(u, v)`.
        origin_px: (f64, f64),
        /// A pixel along the platform's `+x`.
        x_px: (f64, f64),
    },
    /// The surface's rectangular outline in the depth: its centre, `x` along its long side.
    Outline,
    /// An AprilTag lying on the surface: origin at its centre, `x` along its `x` axis.
    Tag {
        /// The tag frame in the camera frame (from `tags::estimate_tag_pose`).
        tag_to_camera: Isometry3<f64>,
        /// The tag's name for messages (`tag36h11 id 3`).
        name: String,
    },
}

/// Farthest a tag may tilt against the surface to count as lying on it, degrees.
pub const TAG_MAX_TILT_DEG: f64 = 10.0;
/// Farthest a tag's centre may be off the surface to count as lying on it, metres.
pub const TAG_MAX_OFFSET_M: f64 = 0.03;

/// The platform frame of a fitted surface: `camera_to_platform`.
pub fn platform_frame(
    surface: &SurfaceFit,
    camera: &CameraModel,
    depth: &DepthImage,
    origin: &Origin,
) -> Result<Isometry3<f64>> {
    let plane = surface.fit.plane;
    let foot = plane.frame_transform(&Point3::origin(), &Vector3::x());
    match origin {
        Origin::Foot => Ok(foot),
        Origin::Tag { tag_to_camera, name } => {
            let centre = Point3::from(tag_to_camera.translation.vector);
            // Tag z points into the tag, i.e. into the surface it lies on.
            let tag_z = tag_to_camera.rotation * Vector3::z();
            let tilt = (-tag_z).angle(&plane.normal).to_degrees();
            let off = plane.signed_distance(&centre).abs();
            if tilt > TAG_MAX_TILT_DEG || off > TAG_MAX_OFFSET_M {
                return Err(Error::not_found(
                    ErrorKind::TagNotOnSurface,
                    format!(
                        "{name} is not lying on the surface: tilted {tilt:.1}° against it, its centre {:.0} mm off \
                         (at most {TAG_MAX_TILT_DEG}° and {:.0} mm)",
                        off * 1000.0,
                        TAG_MAX_OFFSET_M * 1000.0
                    ),
                ));
            }
            // The origin where the ray through the tag's centre meets the
            // fitted surface: the depth fixes the height, the tag the place.
            let o = plane.intersect_ray(&Point3::origin(), &centre.coords).unwrap_or(centre);
            Ok(frame(&plane, &o, &(tag_to_camera.rotation * Vector3::x())))
        }
        Origin::Pixels { origin_px, x_px } => {
            let o = surface_point(&plane, camera, depth, *origin_px, "--origin-px")?;
            let x = surface_point(&plane, camera, depth, *x_px, "--x-px")?;
            let along = x - o;
            if along.norm() < 0.01 {
                return Err(Error::Invalid("--origin-px and --x-px are less than 1 cm apart on the surface".into()));
            }
            Ok(frame(&plane, &o, &along))
        }
        Origin::Outline => {
            let flat: Vec<P2> = surface
                .inlier_pixels
                .iter()
                .filter(|_| depth.width > 0)
                .map(|&i| {
                    let (u, v) = (i % depth.width, i / depth.width);
                    let z = depth.metres(u, v).unwrap_or(0.0);
                    let p = foot * camera.back_project(u as f64, v as f64, z);
                    P2::new(p.x, p.y)
                })
                .collect();
            let rect = min_area_rect(&flat)
                .ok_or_else(|| Error::not_found(ErrorKind::NoOutline, "the surface has no rectangular outline"))?
                .long_first();
            let to_cam = foot.inverse();
            let o = to_cam * Point3::new(rect.center.x, rect.center.y, 0.0);
            let along = to_cam.rotation * Vector3::new(rect.angle_rad.cos(), rect.angle_rad.sin(), 0.0);
            Ok(frame(&plane, &o, &along))
        }
    }
}

/// Where the ray of pixel `px` meets the surface, after checking the pixel
/// has depth and that depth lies on the surface.
fn surface_point(
    plane: &Plane,
    camera: &CameraModel,
    depth: &DepthImage,
    px: (f64, f64),
    flag: &str,
) -> Result<Point3<f64>> {
    let (u, v) = (px.0.round(), px.1.round());
    if !(u >= 0.0 && v >= 0.0 && u < depth.width as f64 && v < depth.height as f64) {
        return Err(Error::Invalid(format!(
            "{flag} {},{} is outside the {}×{} image",
            px.0, px.1, depth.width, depth.height
        )));
    }
    let z = depth
        .metres(u as u32, v as u32)
        .ok_or_else(|| Error::Invalid(format!("{flag} {},{}: the pixel has no depth", px.0, px.1)))?;
    let off = plane.signed_distance(&camera.back_project(u, v, z));
    if off.abs() > 0.05 {
        return Err(Error::Invalid(format!(
            "{flag} {},{}: the pixel is {:.0} mm off the fitted surface (not on the platform)",
            px.0,
            px.1,
            off * 1000.0
        )));
    }
    let (x, y) = camera.pixel_to_normalized(px.0, px.1);
    plane
        .intersect_ray(&Point3::origin(), &Vector3::new(x, y, 1.0))
        .ok_or_else(|| Error::Invalid(format!("{flag} {},{}: the ray misses the surface", px.0, px.1)))
}

/// `camera_to_platform` for a frame with origin `o` on `plane`, `z` its
/// normal, `x` along `along` projected onto it.
fn frame(plane: &Plane, o: &Point3<f64>, along: &Vector3<f64>) -> Isometry3<f64> {
    let z = plane.normal.into_inner();
    let x = (along - z * z.dot(along)).normalize();
    let y = z.cross(&x);
    let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::from(-(rot * o.coords)), rot)
}

/// How far a frame's surface is from a rig's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountCheck {
    /// Angle between the rig's surface and the fitted one, degrees.
    pub tilt_deg: f64,
    /// Fitted minus the rig's camera height, metres.
    pub height_error_m: f64,
    /// Within both thresholds, with twice the fit's uncertainty added.
    pub ok: bool,
}

/// The smallest margin a check allows for the measurement, degrees: four
/// times the tilt error p95 measured on generated frames (0.005°).
pub const TILT_FLOOR_DEG: f64 = 0.02;
/// The same for the height, metres (the error p95 is 0.03 mm; what the
/// fit's σ does not see is the bias the depth noise leaves).
pub const HEIGHT_FLOOR_M: f64 = 0.0002;

/// Compares a fitted surface with the rig's `camera_to_platform`: ok only
/// when the deviation plus a margin — twice the fit's repeat σ (a rig made
/// by `rig fit` on the same deck shares the wheel tops' method error), at least
/// [`TILT_FLOOR_DEG`] / [`HEIGHT_FLOOR_M`] — is within `max_tilt_deg` and
/// `max_height_error_m`, so a mounting moved by a threshold is flagged, not
/// passed by the noise.
pub fn check_mount(
    surface: &SurfaceFit,
    camera_to_platform: &Isometry3<f64>,
    max_tilt_deg: f64,
    max_height_error_m: f64,
) -> MountCheck {
    let rig = crate::height_layers::platform_plane(camera_to_platform);
    let tilt_deg = rig.normal.angle(&surface.fit.plane.normal).to_degrees();
    let height_error_m = surface.camera_height_m - rig.signed_distance(&Point3::origin());
    let ok = tilt_deg + (2.0 * surface.sigma_tilt_deg).max(TILT_FLOOR_DEG) <= max_tilt_deg
        && height_error_m.abs() + (2.0 * surface.sigma_height_repeat_m).max(HEIGHT_FLOOR_M) <= max_height_error_m;
    MountCheck { tilt_deg, height_error_m, ok }
}
