//! A small ray caster: every pixel's ray (through the camera model, so lens
//! distortion is rendered too) meets the nearest surface of a [`Scene`].

use crate::camera::CameraModel;
use image::RgbImage;
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

/// A ray hit: distance along the ray and the surface colour there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter (with a camera-frame direction of z = 1 it is the z-depth).
    pub t: f64,
    /// Colour of the surface at the hit.
    pub rgb: [f64; 3],
}

/// Something a ray can hit, in world (platform) coordinates.
pub trait Scene: Sync {
    /// The nearest hit of the ray `origin + t · dir`, t > 0.
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit>;
}

/// Renders clean z-depth (metres, `NaN` where nothing is hit) and colour.
pub fn render(scene: &dyn Scene, camera: &CameraModel, camera_to_world: &Isometry3<f64>) -> (Vec<f64>, RgbImage) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let origin = Point3::from(camera_to_world.translation.vector);
    let rows: Vec<(Vec<f64>, Vec<u8>)> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut depth = Vec::with_capacity(w);
            let mut rgb = Vec::with_capacity(w * 3);
            for u in 0..w {
                let (x, y) = camera.pixel_to_normalized(u as f64, v as f64);
                // Direction with camera-frame z = 1: the hit's t is its z-depth.
                let dir = camera_to_world.rotation * Vector3::new(x, y, 1.0);
                match scene.hit(&origin, &dir) {
                    Some(hit) => {
                        depth.push(hit.t);
                        rgb.extend(hit.rgb.iter().map(|c| c.round().clamp(0.0, 255.0) as u8));
                    }
                    None => {
                        depth.push(f64::NAN);
                        rgb.extend([0, 0, 0]);
                    }
                }
            }
            (depth, rgb)
        })
        .collect();
    let mut depth = Vec::with_capacity(w * h);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for (d, c) in rows {
        depth.extend(d);
        rgb.extend(c);
    }
    (depth, RgbImage::from_raw(camera.width, camera.height, rgb).expect("sized"))
}

/// Ray against an axis-aligned box `[-half, half]` in its own frame: the
/// entry distance and the outward normal of the face hit.
pub fn ray_box(origin: &Point3<f64>, dir: &Vector3<f64>, half: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut normal = Vector3::zeros();
    for k in 0..3 {
        if dir[k].abs() < 1e-15 {
            if origin[k].abs() > half[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((-half[k] - origin[k]) / dir[k], (half[k] - origin[k]) / dir[k]);
        let (near, far) = if a < b { (a, b) } else { (b, a) };
        if near > t0 {
            t0 = near;
            normal = Vector3::zeros();
            normal[k] = -dir[k].signum();
        }
        t1 = t1.min(far);
    }
    (t0 <= t1 && t0 > 0.0).then_some((t0, normal))
}

/// Ray against the horizontal plane `z = height`.
pub fn ray_plane_z(origin: &Point3<f64>, dir: &Vector3<f64>, height: f64) -> Option<f64> {
    if dir.z.abs() < 1e-15 {
        return None;
    }
    let t = (height - origin.z) / dir.z;
    (t > 0.0).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_box_hits_the_top_face_from_above() {
        let (t, n) =
            ray_box(&Point3::new(0.0, 0.0, 2.0), &Vector3::new(0.0, 0.0, -1.0), &Vector3::new(0.1, 0.1, 0.5)).unwrap();
        assert_eq!((t, n), (1.5, Vector3::z()));
        assert!(
            ray_box(&Point3::new(0.3, 0.0, 2.0), &Vector3::new(0.0, 0.0, -1.0), &Vector3::new(0.1, 0.1, 0.5)).is_none()
        );
    }
}
