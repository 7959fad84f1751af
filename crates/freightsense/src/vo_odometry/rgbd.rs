//! Dense RGB-D alignment: the rigid motion that carries a reference frame's
//! pixels, lifted by their depth, onto another frame's grey levels and depth
//! (the photometric and geometric residuals of Kerl, Sturm and Cremers,
//! "Robust odometry estimation for RGB-D cameras", 2013, and of Open3D's
//! hybrid term), by iteratively reweighted Gauss–Newton from coarse to fine
//! on an image pyramid, through the lens distortion. It needs no corners, so
//! it holds where features are too few or blurred.

use crate::camera::CameraModel;
use crate::depth::DepthImage;
use image::GrayImage;
use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};

/// Settings of the dense alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RgbdParams {
    /// Pyramid levels (level 0 is the full image, each next one half the size).
    pub levels: usize,
    /// The finest level aligned (1: half resolution); finer ones are not built into references.
    pub finest: usize,
    /// Most reference pixels per level (a regular subsample beyond it).
    pub max_points: usize,
    /// Smallest grey-level gradient of a photometric reference pixel, grey levels per pixel of its level.
    pub min_gradient: f32,
    /// Gauss–Newton iterations per level, at most.
    pub iterations: usize,
    /// Depth range trusted, metres.
    pub depth_range_m: (f64, f64),
}

impl Default for RgbdParams {
    fn default() -> Self {
        RgbdParams {
            levels: 4,
            finest: 1,
            max_points: 6000,
            min_gradient: 6.0,
            iterations: 10,
            depth_range_m: (0.3, 6.0),
        }
    }
}

/// One pyramid level: grey levels, their central-difference gradients, and
/// depth in metres (NaN where there is none).
struct RgbdLevel {
    width: usize,
    height: usize,
    grey: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    depth: Vec<f32>,
}

/// A frame's image pyramid for dense alignment.
pub struct RgbdPyramid {
    levels: Vec<RgbdLevel>,
}

/// One reference pixel: its camera-frame point, grey level, and whether its
/// grey gradient is strong enough for the photometric term.
#[derive(Clone, Copy)]
struct RefPoint {
    p: [f32; 3],
    grey: f32,
    photometric: bool,
}

/// A reference frame's pixels per level, lifted by their depth.
pub struct RgbdReference {
    levels: Vec<Vec<RefPoint>>,
}

/// The result of a dense alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RgbdAlignment {
    /// The motion `p_frame = motion · p_reference`.
    pub motion: Isometry3<f64>,
    /// Covariance of a left increment (rotation vector rad, translation m) of
    /// the motion: the inverse of the finest level's information.
    pub covariance: Matrix6<f64>,
    /// Robust scale of the photometric residual at the end, grey levels.
    pub grey_sigma: f64,
    /// Robust scale of the depth residual at the end, metres at 1 m (it is scaled by 1/z²).
    pub depth_sigma: f64,
    /// Fraction of the finest level's reference pixels that land in the frame.
    pub overlap: f64,
    /// Residuals in the finest level's last solve.
    pub residuals: usize,
}

/// The dense aligner for one camera: the pixel rays of each level, computed once.
pub struct RgbdAligner {
    params: RgbdParams,
    camera: CameraModel,
    /// Per level: undistorted normalised ray of each pixel's centre, row-major.
    rays: Vec<Vec<[f32; 2]>>,
}

/// Fewest residuals that make a solve.
const MIN_RESIDUALS: usize = 60;
/// Huber's threshold in robust standard deviations (95 % efficiency for Gaussian noise).
const HUBER_K: f64 = 1.345;
/// A step under this (radians, metres) ends a level's iterations.
const CONVERGED: f64 = 1e-5;
/// Neighbouring depths this far apart relative to their mean are an edge, not a surface.
const DEPTH_EDGE: f32 = 0.05;

impl RgbdAligner {
    /// An aligner for frames of `camera` (grey and registered depth of its size).
    pub fn new(camera: &CameraModel, params: RgbdParams) -> RgbdAligner {
        let mut rays = Vec::with_capacity(params.levels);
        let (mut w, mut h) = (camera.width as usize, camera.height as usize);
        for l in 0..params.levels {
            let s = (1usize << l) as f64;
            let mut grid = Vec::with_capacity(if l >= params.finest { w * h } else { 0 });
            if l >= params.finest {
                for v in 0..h {
                    for u in 0..w {
                        // A level pixel's centre in full-resolution pixels.
                        let (x, y) = camera.pixel_to_normalized((u as f64 + 0.5) * s - 0.5, (v as f64 + 0.5) * s - 0.5);
                        grid.push([x as f32, y as f32]);
                    }
                }
            }
            rays.push(grid);
            w /= 2;
            h /= 2;
        }
        RgbdAligner { params, camera: *camera, rays }
    }

    /// The pyramid of a frame: `grey` and `depth` of the camera's size.
    pub fn pyramid(&self, grey: &GrayImage, depth: &DepthImage) -> RgbdPyramid {
        let (w, h) = (grey.width() as usize, grey.height() as usize);
        let (lo, hi) = self.params.depth_range_m;
        let g0: Vec<f32> = grey.as_raw().iter().map(|&v| v as f32).collect();
        let d0: Vec<f32> = depth
            .data
            .iter()
            .map(|&raw| {
                let z = raw as f64 * depth.scale;
                if raw != 0 && (lo..=hi).contains(&z) { z as f32 } else { f32::NAN }
            })
            .collect();
        // Levels finer than the finest aligned one need no gradients.
        let mut levels = Vec::with_capacity(self.params.levels);
        let mut level = RgbdLevel::new(w, h, g0, d0, self.params.finest == 0);
        for l in 1..self.params.levels {
            let next = level.half(l >= self.params.finest);
            levels.push(level);
            level = next;
        }
        levels.push(level);
        RgbdPyramid { levels }
    }

    /// The reference pixels of a frame's pyramid: those with a depth, on
    /// every level from the finest aligned one up.
    pub fn reference(&self, pyramid: &RgbdPyramid) -> RgbdReference {
        let mut levels = Vec::with_capacity(self.params.levels);
        for (l, level) in pyramid.levels.iter().enumerate() {
            if l < self.params.finest {
                levels.push(Vec::new());
                continue;
            }
            let (w, h) = (level.width, level.height);
            let rays = &self.rays[l];
            let mut points = Vec::new();
            for v in 1..h.saturating_sub(1) {
                for u in 1..w.saturating_sub(1) {
                    let i = v * w + u;
                    let z = level.depth[i];
                    if !z.is_finite() {
                        continue;
                    }
                    let photometric = level.gx[i].hypot(level.gy[i]) >= self.params.min_gradient;
                    // Flat-coloured pixels still constrain the geometry: a
                    // regular third of them feed the depth term.
                    if !photometric && (u % 3 != 0 || v % 3 != 0) {
                        continue;
                    }
                    let [x, y] = rays[i];
                    points.push(RefPoint { p: [x * z, y * z, z], grey: level.grey[i], photometric });
                }
            }
            if points.len() > self.params.max_points {
                let step = points.len().div_ceil(self.params.max_points);
                points = points.into_iter().step_by(step).collect();
            }
            levels.push(points);
        }
        RgbdReference { levels }
    }

    /// Aligns `frame` to `reference` from `guess` (`p_frame = guess ·
    /// p_reference`); `None` when a level has too few residuals or its
    /// normal equations are singular.
    pub fn align(
        &self,
        reference: &RgbdReference,
        frame: &RgbdPyramid,
        guess: &Isometry3<f64>,
        depth_term: bool,
    ) -> Option<RgbdAlignment> {
        let mut t = *guess;
        let mut last = None;
        for l in (self.params.finest..self.params.levels).rev() {
            let solve = LevelSolve {
                camera: &self.camera,
                points: &reference.levels[l],
                level: &frame.levels[l],
                scale: (1usize << l) as f64,
                depth_term,
            };
            let mut sigma = (f64::NAN, f64::NAN);
            for _ in 0..self.params.iterations {
                let step = solve.normal_equations(&t, &mut sigma)?;
                let delta = step.information.cholesky().map(|c| -c.solve(&step.gradient))?;
                t = increment(&delta) * t;
                t.rotation.renormalize();
                last = Some(step);
                if delta.fixed_rows::<3>(0).norm() < CONVERGED && delta.fixed_rows::<3>(3).norm() < CONVERGED {
                    break;
                }
            }
        }
        let last = last?;
        let covariance = last.information.try_inverse()?;
        Some(RgbdAlignment {
            motion: t,
            covariance,
            grey_sigma: last.sigma.0,
            depth_sigma: last.sigma.1,
            overlap: last.landed as f64 / reference.levels[self.params.finest].len().max(1) as f64,
            residuals: last.residuals,
        })
    }
}

/// A left increment `exp(δ)`: `δ = (rotation vector, translation)`.
fn increment(delta: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(delta[3], delta[4], delta[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(delta[0], delta[1], delta[2])),
    )
}

impl RgbdLevel {
    fn new(width: usize, height: usize, grey: Vec<f32>, depth: Vec<f32>, gradients: bool) -> RgbdLevel {
        let n = if gradients { width * height } else { 0 };
        let (mut gx, mut gy) = (vec![0.0f32; n], vec![0.0f32; n]);
        for v in 1..if gradients { height.saturating_sub(1) } else { 0 } {
            for u in 1..width.saturating_sub(1) {
                let i = v * width + u;
                gx[i] = 0.5 * (grey[i + 1] - grey[i - 1]);
                gy[i] = 0.5 * (grey[i + width] - grey[i - width]);
            }
        }
        RgbdLevel { width, height, grey, gx, gy, depth }
    }

    /// The next level: 2×2 means of grey; of depth where the four agree (an
    /// edge's mean would be a point on neither surface).
    fn half(&self, gradients: bool) -> RgbdLevel {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut grey = Vec::with_capacity(w * h);
        let mut depth = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let i = 2 * v * self.width + 2 * u;
                let idx = [i, i + 1, i + self.width, i + self.width + 1];
                grey.push(0.25 * idx.iter().map(|&k| self.grey[k]).sum::<f32>());
                let (mut n, mut sum, mut lo, mut hi) = (0, 0.0f32, f32::INFINITY, 0.0f32);
                for &k in &idx {
                    let z = self.depth[k];
                    if z.is_finite() {
                        n += 1;
                        sum += z;
                        lo = lo.min(z);
                        hi = hi.max(z);
                    }
                }
                depth.push(if n > 0 && hi - lo <= DEPTH_EDGE * lo { sum / n as f32 } else { f32::NAN });
            }
        }
        RgbdLevel::new(w, h, grey, depth, gradients)
    }
}

/// One level's residuals against one frame level, with the level's intrinsics.
struct LevelSolve<'a> {
    camera: &'a CameraModel,
    points: &'a [RefPoint],
    level: &'a RgbdLevel,
    /// Full-resolution pixels per level pixel.
    scale: f64,
    /// Whether the depth residuals are used (the depth was taken with the colour).
    depth_term: bool,
}

/// The weighted normal equations of one iteration.
struct NormalEquations {
    information: Matrix6<f64>,
    gradient: Vector6<f64>,
    sigma: (f64, f64),
    landed: usize,
    residuals: usize,
}

/// One residual with its Jacobian row, before weighting.
struct Residual {
    r: f64,
    j: Vector6<f64>,
    depth: bool,
}

impl LevelSolve<'_> {
    /// Residuals at `t`, their robust scales (updated in `sigma`), Huber
    /// weights, and the normal equations.
    fn normal_equations(&self, t: &Isometry3<f64>, sigma: &mut (f64, f64)) -> Option<NormalEquations> {
        let c = self.camera;
        let (fx, fy) = (c.fx / self.scale, c.fy / self.scale);
        // Level pixel u ↔ full pixel (u + 0.5)·s − 0.5.
        let (cx, cy) = ((c.cx + 0.5) / self.scale - 0.5, (c.cy + 0.5) / self.scale - 0.5);
        let (w, h) = (self.level.width, self.level.height);
        let mut res = Vec::with_capacity(self.points.len() * 2);
        let mut landed = 0;
        for rp in self.points {
            let q = t * Point3::new(rp.p[0] as f64, rp.p[1] as f64, rp.p[2] as f64);
            if q.z <= 1e-3 {
                continue;
            }
            let (xn, yn) = (q.x / q.z, q.y / q.z);
            let (xd, yd) = c.distort(xn, yn);
            let (u, v) = (fx * xd + cx, fy * yd + cy);
            if !(u >= 0.0 && v >= 0.0 && u < (w - 1) as f64 && v < (h - 1) as f64) {
                continue;
            }
            landed += 1;
            let (u0, v0) = (u.floor() as usize, v.floor() as usize);
            let (a, b) = ((u - u0 as f64) as f32, (v - v0 as f64) as f32);
            let i = v0 * w + u0;
            let k = [i, i + 1, i + w, i + w + 1];
            let wts = [(1.0 - a) * (1.0 - b), a * (1.0 - b), (1.0 - a) * b, a * b];
            let lerp = |img: &[f32]| -> f32 { k.iter().zip(&wts).map(|(&k, &w)| img[k] * w).sum() };
            // d(u, v)/dq through the lens: intrinsics · distortion · projection.
            let jd = c.distort_jacobian(xn, yn);
            let iz = 1.0 / q.z;
            let dn = [[iz, 0.0, -xn * iz], [0.0, iz, -yn * iz]];
            let mut duv = [[0.0f64; 3]; 2];
            for (r, f) in [(0, fx), (1, fy)] {
                for col in 0..3 {
                    duv[r][col] = f * (jd[r][0] * dn[0][col] + jd[r][1] * dn[1][col]);
                }
            }
            // A row g·dq becomes (q × g, g) for the increment (rotation, translation).
            let row = |g: Vector3<f64>| -> Vector6<f64> {
                let rot = q.coords.cross(&g);
                Vector6::new(rot.x, rot.y, rot.z, g.x, g.y, g.z)
            };
            if rp.photometric {
                let (gu, gv) = (lerp(&self.level.gx) as f64, lerp(&self.level.gy) as f64);
                let g = Vector3::new(
                    gu * duv[0][0] + gv * duv[1][0],
                    gu * duv[0][1] + gv * duv[1][1],
                    gu * duv[0][2] + gv * duv[1][2],
                );
                res.push(Residual { r: (lerp(&self.level.grey) - rp.grey) as f64, j: row(g), depth: false });
            }
            let z = k.map(|k| self.level.depth[k]);
            let (zl, zh) = z.iter().fold((f32::INFINITY, 0.0f32), |(l, h), &v| (l.min(v), h.max(v)));
            // (`min` and `max` pass over NaN, so each depth is checked.)
            if self.depth_term && z.iter().all(|z| z.is_finite()) && zh - zl <= DEPTH_EDGE * zl {
                // The bilinear depth and its exact slopes; scaled by 1/z² as the sensor's noise grows.
                let zf = (z[0] * wts[0] + z[1] * wts[1] + z[2] * wts[2] + z[3] * wts[3]) as f64;
                let dzu = ((z[1] - z[0]) * (1.0 - b) + (z[3] - z[2]) * b) as f64;
                let dzv = ((z[2] - z[0]) * (1.0 - a) + (z[3] - z[1]) * a) as f64;
                let g = Vector3::new(
                    dzu * duv[0][0] + dzv * duv[1][0],
                    dzu * duv[0][1] + dzv * duv[1][1],
                    dzu * duv[0][2] + dzv * duv[1][2] - 1.0,
                );
                let n = 1.0 / (q.z * q.z).max(0.25);
                res.push(Residual { r: (zf - q.z) * n, j: row(g) * n, depth: true });
            }
        }
        if res.len() < MIN_RESIDUALS {
            return None;
        }
        // Robust scales (1.4826 · median absolute residual) of each kind.
        let scale_of = |depth: bool, prior: f64| -> f64 {
            let mut a: Vec<f64> = res.iter().filter(|r| r.depth == depth).map(|r| r.r.abs()).collect();
            if a.len() < MIN_RESIDUALS / 2 {
                return prior;
            }
            let m = a.len() / 2;
            let (_, med, _) = a.select_nth_unstable_by(m, f64::total_cmp);
            (1.4826 * *med).max(if depth { 1e-4 } else { 0.5 })
        };
        *sigma = (scale_of(false, 8.0), scale_of(true, 0.01));
        // The upper triangle of JᵀWJ, mirrored after (the accumulation is the solve's cost).
        let mut information = Matrix6::zeros();
        let mut gradient = Vector6::zeros();
        for r in &res {
            let s = if r.depth { sigma.1 } else { sigma.0 };
            let e = r.r.abs() / s;
            let w = if e <= HUBER_K { 1.0 } else { HUBER_K / e } / (s * s);
            for a in 0..6 {
                let wa = w * r.j[a];
                for b in a..6 {
                    information[(a, b)] += wa * r.j[b];
                }
                gradient[a] += wa * r.r;
            }
        }
        information.fill_lower_triangle_with_upper_triangle();
        Some(NormalEquations { information, gradient, sigma: *sigma, landed, residuals: res.len() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured wall 2 m ahead with a box in front, rendered from `pose` (camera-to-world).
    fn render(camera: &CameraModel, pose: &Isometry3<f64>) -> (GrayImage, DepthImage) {
        let (w, h) = (camera.width, camera.height);
        let mut grey = GrayImage::new(w, h);
        let mut depth = DepthImage { width: w, height: h, data: vec![0; (w * h) as usize], scale: 0.001 };
        let texture = |x: f64, y: f64| -> f64 {
            128.0
                + 50.0 * (7.0 * x).sin() * (5.0 * y).cos()
                + 30.0 * (19.0 * x + 3.0 * y).sin()
                + 20.0 * (23.0 * y).cos()
        };
        for v in 0..h {
            for u in 0..w {
                let (x, y) = camera.pixel_to_normalized(u as f64, v as f64);
                let o = pose.translation.vector;
                let d = pose.rotation * Vector3::new(x, y, 1.0);
                // Planes z = 2 (wall) and a box face z = 1.4 over x ∈ [−0.3, 0.2], y ∈ [−0.2, 0.3].
                let hit = |zp: f64| (zp - o.z) / d.z;
                let sb = hit(1.4);
                let pb = o + d * sb;
                let (s, p) = if (-0.3..0.2).contains(&pb.x) && (-0.2..0.3).contains(&pb.y) {
                    (sb, pb)
                } else {
                    let sw = hit(2.0);
                    (sw, o + d * sw)
                };
                let g = texture(p.x, p.y) + if s == sb { 30.0 } else { 0.0 };
                grey.put_pixel(u, v, image::Luma([g.clamp(0.0, 255.0) as u8]));
                // z-depth along the camera's axis.
                let zc = (pose.rotation.inverse() * (d * s)).z;
                depth.data[(v * w + u) as usize] = (zc / 0.001).round() as u16;
            }
        }
        (grey, depth)
    }

    fn camera() -> CameraModel {
        CameraModel {
            distortion: crate::camera::Distortion::BrownConrady { coeffs: [0.2624, -0.9531, -0.0054, 0.0026, 1.1633] },
            ..CameraModel::pinhole(320, 240, 258.6, 258.2, 159.3, 127.6)
        }
    }

    #[test]
    fn a_turn_and_a_shift_are_recovered_from_no_guess() {
        let cam = camera();
        let aligner = RgbdAligner::new(&cam, RgbdParams { finest: 0, levels: 4, ..RgbdParams::default() });
        let key_pose = Isometry3::identity();
        let frame_pose = Isometry3::from_parts(
            Translation3::new(0.03, -0.02, 0.04),
            UnitQuaternion::from_euler_angles(0.02, -0.04, 0.03),
        );
        let (g0, d0) = render(&cam, &key_pose);
        let (g1, d1) = render(&cam, &frame_pose);
        let reference = aligner.reference(&aligner.pyramid(&g0, &d0));
        let a = aligner.align(&reference, &aligner.pyramid(&g1, &d1), &Isometry3::identity(), true).expect("aligned");
        // p_frame = frame_pose⁻¹ · key_pose · p_key.
        let truth = frame_pose.inverse() * key_pose;
        let err = truth.inverse() * a.motion;
        assert!(err.rotation.angle().to_degrees() < 0.05, "rotation error {:.4}°", err.rotation.angle().to_degrees());
        assert!(err.translation.vector.norm() < 1e-3, "translation error {:.5} m", err.translation.vector.norm());
        assert!(a.overlap > 0.8, "overlap {}", a.overlap);
        let sd = a.covariance[(0, 0)].sqrt().to_degrees();
        assert!(sd > 0.0 && sd < 0.05, "rotation σ {sd}°");
    }

    #[test]
    fn a_frame_of_nothing_but_holes_is_not_aligned() {
        let cam = camera();
        let aligner = RgbdAligner::new(&cam, RgbdParams::default());
        let (g0, d0) = render(&cam, &Isometry3::identity());
        let reference = aligner.reference(&aligner.pyramid(&g0, &d0));
        let blank = DepthImage { data: vec![0; d0.data.len()], ..d0.clone() };
        let black = GrayImage::new(cam.width, cam.height);
        // No grey gradient and no depth: nothing constrains the motion, the normal equations are singular.
        assert!(aligner.align(&reference, &aligner.pyramid(&black, &blank), &Isometry3::identity(), true).is_none());
    }
}
