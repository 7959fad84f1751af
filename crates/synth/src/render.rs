//! A small ray caster: every pixel's ray (through the camera model, so lens
//! distortion is rendered too) meets the nearest surface of a [`Scene`].

use freightsense::camera::CameraModel;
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
    /// The object hit (0 = background), for ground-truth masks.
    pub id: u32,
}

/// Something a ray can hit, in world (platform) coordinates.
pub trait Scene: Sync {
    /// The nearest hit of the ray `origin + t · dir`, t > 0.
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit>;
}

/// A clean rendering: z-depth, colour and the object seen in each pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// Z-depth in metres, row-major, `NaN` where nothing is hit.
    pub depth: Vec<f64>,
    /// Colour.
    pub rgb: RgbImage,
    /// [`Hit::id`] per pixel, row-major.
    pub ids: Vec<u32>,
}

/// Renders clean z-depth, colour and object ids.
pub fn render(scene: &dyn Scene, camera: &CameraModel, camera_to_world: &Isometry3<f64>) -> Rendered {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let origin = Point3::from(camera_to_world.translation.vector);
    let rows: Vec<(Vec<f64>, Vec<u8>, Vec<u32>)> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut depth = Vec::with_capacity(w);
            let mut rgb = Vec::with_capacity(w * 3);
            let mut ids = Vec::with_capacity(w);
            for u in 0..w {
                let (x, y) = camera.pixel_to_normalized(u as f64, v as f64);
                // Direction with camera-frame z = 1: the hit's t is its z-depth.
                let dir = camera_to_world.rotation * Vector3::new(x, y, 1.0);
                match scene.hit(&origin, &dir) {
                    Some(hit) => {
                        depth.push(hit.t);
                        rgb.extend(hit.rgb.iter().map(|c| c.round().clamp(0.0, 255.0) as u8));
                        ids.push(hit.id);
                    }
                    None => {
                        depth.push(f64::NAN);
                        rgb.extend([0, 0, 0]);
                        ids.push(0);
                    }
                }
            }
            (depth, rgb, ids)
        })
        .collect();
    let mut depth = Vec::with_capacity(w * h);
    let mut rgb = Vec::with_capacity(w * h * 3);
    let mut ids = Vec::with_capacity(w * h);
    for (d, c, i) in rows {
        depth.extend(d);
        rgb.extend(c);
        ids.extend(i);
    }
    Rendered { depth, rgb: RgbImage::from_raw(camera.width, camera.height, rgb).expect("sized"), ids }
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

/// Ray against a sphere: the entry distance and the outward normal there.
pub fn ray_sphere(
    origin: &Point3<f64>,
    dir: &Vector3<f64>,
    center: &Point3<f64>,
    radius: f64,
) -> Option<(f64, Vector3<f64>)> {
    let oc = origin - center;
    let a = dir.norm_squared();
    let b = oc.dot(dir);
    let disc = b * b - a * (oc.norm_squared() - radius * radius);
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    (t > 0.0).then(|| (t, (origin + dir * t - center) / radius))
}

/// `n` points evenly around the outline of the rectangle `[-a, a] × [-b, b]`,
/// starting at `(-a, b)` and going clockwise.
pub fn rect_outline(a: f64, b: f64, n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|k| {
            let t = k as f64 / n as f64 * 4.0;
            match t as usize {
                0 => (-a + 2.0 * a * t.fract(), b),
                1 => (a, b - 2.0 * b * t.fract()),
                2 => (a - 2.0 * a * t.fract(), -b),
                _ => (-a, -b + 2.0 * b * t.fract()),
            }
        })
        .collect()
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
