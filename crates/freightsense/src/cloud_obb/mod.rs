//! `cloud-obb`: box pose from a camera-frame cloud: into the platform frame
//! (from the rig, or from the fitted support plane when the rig has none),
//! then the boxes (crop, neighbourhood graph, clusters, top faces, the
//! rectangle on the pixel lattice).

pub mod boxfit;
pub mod filter;
pub mod lattice;
pub mod neighbors;
pub mod seams;

use crate::cloud::PointCloud;
use crate::cloud::conveying::{Conveying, ConveyingParams, above_refitted_plate, raised};
use crate::cloud::p64;
use crate::cloud::plane::{PlaneFit, PlaneParams, dominant_plane, refine_on_inverse_depth};
use crate::cloud_obb::boxfit::{BoxParams, BoxesResult, fit_boxes_above};
use crate::cloud_obb::filter::transform_crop;
use crate::error::{Error, ErrorKind, Result};
use nalgebra::{Isometry3, Point3, Vector3};

/// Where the platform frame came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlatformSource {
    /// The rig's `camera_to_platform`.
    Rig,
    /// The dominant plane of the cloud (origin below the camera, `x` along
    /// the camera's `x` projected on the plane), raised to the wheel tops
    /// when a wheel deck's are measured above it.
    FittedPlane {
        /// The fitted plate.
        fit: PlaneFit,
        /// The wheel tops seen above it, measured or not
        /// ([`crate::cloud::conveying`]); the frame's origin is on them when measured.
        conveying: Option<Conveying>,
    },
}

/// The boxes of one cloud, and the frame they are reported in.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxPose {
    /// How the platform frame was obtained.
    pub source: PlatformSource,
    /// The camera-to-platform transform used.
    pub camera_to_platform: Isometry3<f64>,
    /// Points dropped for NaN or infinite coordinates.
    pub nonfinite_count: usize,
    /// The boxes and the filtering figures.
    pub result: BoxesResult,
}

/// Finds the boxes in `cloud` (camera frame). `camera_to_platform` comes from
/// the rig; without it the support plane is fitted with `plane`.
pub fn box_pose(
    mut cloud: PointCloud,
    camera_to_platform: Option<&Isometry3<f64>>,
    params: &BoxParams,
    plane: &PlaneParams,
) -> Result<BoxPose> {
    let nonfinite_count = cloud.retain_finite();
    if cloud.is_empty() {
        return Err(empty(nonfinite_count));
    }
    let (source, t) = match camera_to_platform {
        Some(t) => (PlatformSource::Rig, *t),
        None => {
            let origin = Point3::origin();
            let fit = dominant_plane(&cloud.points, &origin, plane).filter(|f| f.inlier_fraction >= 0.1).ok_or_else(
                || Error::not_found(ErrorKind::NoPlane, "no support plane: no plane holds 10 % of the points"),
            )?;
            // On a wheel deck the boxes rest on the wheel tops, not on the
            // plate the plane fit finds.
            let all: Vec<Point3<f64>> = cloud.points.iter().map(p64).collect();
            let (fit, conveying) = above_refitted_plate(
                &all,
                fit,
                |f| f.plane,
                |f, band| refine_on_inverse_depth(&all, f, band).0,
                plane.threshold_m,
                &ConveyingParams::default(),
            );
            let surface = match conveying.filter(|c| c.measured) {
                Some(c) => raised(&fit.plane, c.offset_m),
                None => fit.plane,
            };
            (PlatformSource::FittedPlane { fit, conveying }, surface.frame_transform(&origin, &Vector3::x()))
        }
    };
    // Colours serve only the seam search.
    let colors = cloud.colors.as_deref().filter(|_| params.seams.is_some());
    let (points, colors) = transform_crop(&cloud.points, colors, &t, &params.crop);
    box_pose_above(Above { points, colors }, cloud.len() + nonfinite_count, nonfinite_count, source, &t, params)
}

fn empty(nonfinite_count: usize) -> Error {
    Error::not_found(
        ErrorKind::EmptyCloud,
        format!("the cloud has no finite point ({nonfinite_count} NaN or infinite points dropped)"),
    )
}

/// The points above the surface, in the platform frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Above {
    /// The points, metres.
    pub points: Vec<[f32; 3]>,
    /// Each point's colour when the cloud has colours: the seams between
    /// touching boxes show in it.
    pub colors: Option<Vec<[u8; 3]>>,
}

/// The boxes from the points already mapped through `camera_to_platform` and
/// cropped to `params.crop` (by [`crate::cloud_obb::filter::platform_crop`], say
/// while reading), of a cloud of `input_count` points of which
/// `nonfinite_count` were dropped as NaN or infinite.
pub fn box_pose_above(
    above: Above,
    input_count: usize,
    nonfinite_count: usize,
    source: PlatformSource,
    camera_to_platform: &Isometry3<f64>,
    params: &BoxParams,
) -> Result<BoxPose> {
    if input_count == nonfinite_count {
        return Err(empty(nonfinite_count));
    }
    let t = *camera_to_platform;
    let camera_origin = Point3::from(t.translation.vector);
    let params = BoxParams { camera_rotation: t.rotation, ..params.clone() };
    let result = fit_boxes_above(
        above.points,
        above.colors,
        input_count.saturating_sub(nonfinite_count),
        &camera_origin,
        &params,
    )?;
    Ok(BoxPose { source, camera_to_platform: t, nonfinite_count, result })
}
