//! Dense direct alignment of two rectified floor images: the SE(2) motion
//! that makes them agree pixel by pixel, found coarse to fine on an image
//! pyramid by inverse-compositional Gauss–Newton with Huber weights, after a
//! brute-force translation search at the coarsest level. It uses every
//! textured pixel, so it keeps working where a faint floor starves keypoint
//! detectors of corners.

use super::FloatImage;
use super::rectify::FloorGrid;
use nalgebra::{Isometry2, Matrix3, Vector2, Vector3};
use std::sync::Arc;

/// Levels of the pyramid: 0.4 mm cells down to 3.2 mm.
pub const LEVELS: usize = 4;

/// Which cells of one pyramid level see the floor, and the level's grid:
/// fixed by the rectifier, so computed once per camera and shared by every
/// frame's pyramid.
#[derive(Debug, Clone)]
pub struct LevelMask {
    /// Which cells see the floor.
    pub valid: Vec<bool>,
    /// Cells whose bilinear neighbourhood (this cell and the three after it) all see the floor.
    pub valid4: Vec<bool>,
    /// Cells whose four neighbours see the floor, so a central-difference gradient exists.
    pub valid_cross: Vec<bool>,
    /// The level's grid.
    pub grid: FloorGrid,
    /// 1 / the number of valid cells in each valid cell's high-pass box (0 off the floor).
    inv_count: Vec<f32>,
}

impl LevelMask {
    fn new(valid: Vec<bool>, grid: FloorGrid) -> LevelMask {
        let (w, h) = (grid.width, grid.height);
        let mut valid4 = vec![false; valid.len()];
        let mut valid_cross = vec![false; valid.len()];
        for y in 0..h.saturating_sub(1) {
            for x in 0..w.saturating_sub(1) {
                let i = y * w + x;
                valid4[i] = valid[i] & valid[i + 1] & valid[i + w] & valid[i + w + 1];
                if x > 0 && y > 0 {
                    valid_cross[i] = valid[i - 1] & valid[i + 1] & valid[i - w] & valid[i + w];
                }
            }
        }
        let ones: Vec<f32> = valid.iter().map(|&v| v as u8 as f32).collect();
        let mut inv_count = vec![0f32; w * h];
        for_each_box_row(&row_sums(&ones, w, HIGH_PASS_RADIUS), w, HIGH_PASS_RADIUS, |y, counts| {
            let row = (&mut inv_count[y * w..(y + 1) * w], &valid[y * w..(y + 1) * w]);
            for ((inv, &ok), &n) in row.0.iter_mut().zip(row.1).zip(counts) {
                *inv = if ok && n > 0.5 { 1.0 / n } else { 0.0 };
            }
        });
        LevelMask { valid, valid4, valid_cross, grid, inv_count }
    }
}

/// The masks of every pyramid level, finest first (see [`LevelMask`]).
#[derive(Debug, Clone)]
pub struct PyramidShape {
    levels: Vec<Arc<LevelMask>>,
}

impl PyramidShape {
    /// The shape of the pyramids of images rectified onto `grid` with validity `valid`.
    pub fn new(valid: &[bool], grid: FloorGrid) -> PyramidShape {
        let mut levels = vec![Arc::new(LevelMask::new(valid.to_vec(), grid))];
        for _ in 1..LEVELS {
            let prev = levels.last().expect("one level");
            let (pw, g) = (prev.grid.width, prev.grid.cell_m);
            let grid = FloorGrid {
                width: prev.grid.width / 2,
                height: prev.grid.height / 2,
                cell_m: 2.0 * g,
                origin_m: [prev.grid.origin_m[0] + g / 2.0, prev.grid.origin_m[1] + g / 2.0],
            };
            let pv = &prev.valid;
            let mut v = vec![false; grid.width * grid.height];
            for y in 0..grid.height {
                for x in 0..grid.width {
                    let i = 2 * y * pw + 2 * x;
                    v[y * grid.width + x] = pv[i] && pv[i + 1] && pv[i + pw] && pv[i + pw + 1];
                }
            }
            levels.push(Arc::new(LevelMask::new(v, grid)));
        }
        PyramidShape { levels }
    }
}

/// One level of a rectified floor image: its values and its mask.
#[derive(Debug, Clone)]
pub struct Level {
    /// Corrected grey levels.
    pub image: FloatImage,
    /// Which cells see the floor, and the grid.
    pub mask: Arc<LevelMask>,
}

impl Level {
    /// The level's metric grid.
    #[inline]
    pub fn grid(&self) -> &FloorGrid {
        &self.mask.grid
    }

    /// Bilinear value at cell coordinates `(x, y)`, `None` off the floor.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        let w = self.image.width;
        if x0 + 1 >= w || y0 + 1 >= self.image.height {
            return None;
        }
        let i = y0 * w + x0;
        if !self.mask.valid4[i] {
            return None;
        }
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let d = &self.image.data;
        let top = d[i] + fx * (d[i + 1] - d[i]);
        let bottom = d[i + w] + fx * (d[i + w + 1] - d[i + w]);
        Some(top + fy * (bottom - top))
    }
}

/// A rectified floor image at every pyramid level, finest first.
#[derive(Debug, Clone)]
pub struct Pyramid {
    /// Levels, finest first.
    pub levels: Vec<Level>,
}

impl Pyramid {
    /// The pyramid of a rectified image of the given shape (its cells off
    /// the floor are ignored).
    pub fn new(image: FloatImage, shape: &PyramidShape) -> Pyramid {
        let mut levels = vec![Level { image, mask: shape.levels[0].clone() }];
        for mask in &shape.levels[1..] {
            let prev = &levels.last().expect("one level").image;
            let (w, h, pw) = (mask.grid.width, mask.grid.height, prev.width);
            let mut img = FloatImage::default();
            img.resize(w, h);
            for y in 0..h {
                let (r0, r1) = (&prev.data[2 * y * pw..][..2 * w], &prev.data[(2 * y + 1) * pw..][..2 * w]);
                let out = img.data[y * w..(y + 1) * w].iter_mut().zip(&mask.valid[y * w..(y + 1) * w]);
                for ((o, &ok), (a, b)) in out.zip(r0.chunks_exact(2).zip(r1.chunks_exact(2))) {
                    *o = if ok { 0.25 * (a[0] + a[1] + b[0] + b[1]) } else { 0.0 };
                }
            }
            levels.push(Level { image: img, mask: mask.clone() });
        }
        for level in &mut levels {
            high_pass(&mut level.image, &level.mask);
        }
        Pyramid { levels }
    }
}

/// Half-side of the local mean each level's image loses, cells.
const HIGH_PASS_RADIUS: usize = 4;

/// Running sums of each row of `values` over `radius` cells either side
/// (cells past the edge count as 0).
fn row_sums(values: &[f32], w: usize, radius: usize) -> Vec<f32> {
    let mut rows = vec![0f32; values.len()];
    for (row, out) in values.chunks_exact(w).zip(rows.chunks_exact_mut(w)) {
        let mut acc: f32 = row[..(radius + 1).min(w)].iter().sum();
        for x in 0..w {
            out[x] = acc;
            if x + radius + 1 < w {
                acc += row[x + radius + 1];
            }
            if x >= radius {
                acc -= row[x - radius];
            }
        }
    }
    rows
}

/// Calls `f(y, sums of row y)` with the column sums of `rows` over `radius`
/// rows either side, for every row in order, so a caller may overwrite the
/// values the row sums came from as it goes.
fn for_each_box_row(rows: &[f32], w: usize, radius: usize, mut f: impl FnMut(usize, &[f32])) {
    let h = rows.len() / w.max(1);
    let mut col = vec![0f32; w];
    for y in 0..(radius + 1).min(h) {
        col.iter_mut().zip(&rows[y * w..(y + 1) * w]).for_each(|(c, v)| *c += v);
    }
    for y in 0..h {
        f(y, &col);
        if y + radius + 1 < h {
            col.iter_mut().zip(&rows[(y + radius + 1) * w..][..w]).for_each(|(c, v)| *c += v);
        }
        if y >= radius {
            col.iter_mut().zip(&rows[(y - radius) * w..][..w]).for_each(|(c, v)| *c -= v);
        }
    }
}

/// Subtracts from each valid cell the mean of the valid cells within
/// [`HIGH_PASS_RADIUS`] (invalid cells hold 0). What is smooth over a few
/// cells is not the floor's grain but light: the lamp's reflection on a
/// glossy floor, which stays put in the image while the floor slides under
/// it and would otherwise pull the alignment to no motion; the robot's
/// shadow; the vignetting the flat field left.
fn high_pass(image: &mut FloatImage, mask: &LevelMask) {
    let w = image.width;
    let rows = row_sums(&image.data, w, HIGH_PASS_RADIUS);
    let data = &mut image.data;
    for_each_box_row(&rows, w, HIGH_PASS_RADIUS, |y, sums| {
        let (out, inv) = (&mut data[y * w..(y + 1) * w], &mask.inv_count[y * w..(y + 1) * w]);
        for ((v, s), i) in out.iter_mut().zip(sums).zip(inv) {
            *v -= s * i;
        }
    });
}

#[derive(Debug, Clone, Copy)]
struct TemplatePoint {
    /// Robot-frame position, metres (keyframe).
    q: [f32; 2],
    value: f32,
    /// dT/d(δx, δy, δθ): grey per metre, per metre, per radian.
    jac: [f32; 3],
}

/// A keyframe's template: its textured pixels with their Jacobians, per level.
#[derive(Debug, Clone)]
pub struct Template {
    points: Vec<Vec<TemplatePoint>>,
}

/// Fraction of the most textured pixels used per level, finest first: the
/// finest level's flattest pixels cost time and add only noise.
const USE_FRACTION: [f32; LEVELS] = [0.2, 0.6, 1.0, 1.0];

impl Template {
    /// The template of `pyramid` (a keyframe).
    pub fn new(pyramid: &Pyramid) -> Template {
        let points = pyramid
            .levels
            .iter()
            .enumerate()
            .map(|(l, level)| {
                let (w, h) = (level.image.width, level.image.height);
                let d = &level.image.data;
                let g = *level.grid();
                // Squared gradient per usable pixel (0 where a neighbour is off the floor).
                let mut mags = vec![0f32; w * h];
                let cross = &level.mask.valid_cross;
                for i in w + 1..(w * h).saturating_sub(w + 1) {
                    if cross[i] {
                        let gx = 0.5 * (d[i + 1] - d[i - 1]);
                        let gy = 0.5 * (d[i + w] - d[i - w]);
                        mags[i] = gx * gx + gy * gy + f32::MIN_POSITIVE;
                    }
                }
                // The threshold keeping the most textured fraction, from a subsample.
                let mut sample: Vec<f32> = mags.iter().step_by(7).copied().filter(|&m| m > 0.0).collect();
                let thr = if USE_FRACTION[l] < 1.0 && !sample.is_empty() {
                    let n = sample.len();
                    let k = (((1.0 - USE_FRACTION[l]) * n as f32) as usize).min(n - 1);
                    *sample.select_nth_unstable_by(k, f32::total_cmp).1
                } else {
                    f32::MIN_POSITIVE
                };
                let mut pts = Vec::new();
                for (i, &m) in mags.iter().enumerate() {
                    if m < thr || m <= 0.0 {
                        continue;
                    }
                    let (x, y) = (i % w, i / w);
                    let gx = 0.5 * (d[i + 1] - d[i - 1]);
                    let gy = 0.5 * (d[i + w] - d[i - w]);
                    let qx = g.origin_m[0] + x as f64 * g.cell_m;
                    let qy = g.origin_m[1] + y as f64 * g.cell_m;
                    let (mx, my) = (gx as f64 / g.cell_m, gy as f64 / g.cell_m);
                    pts.push(TemplatePoint {
                        q: [qx as f32, qy as f32],
                        value: d[i],
                        jac: [mx as f32, my as f32, (-qy * mx + qx * my) as f32],
                    });
                }
                pts
            })
            .collect();
        Template { points }
    }

    /// Template points at the finest level.
    pub fn len(&self) -> usize {
        self.points.first().map_or(0, Vec::len)
    }

    /// Whether the keyframe has no texture at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The outcome of aligning a frame to a keyframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// The motion from the keyframe to the frame, keyframe robot frame:
    /// `p_key = motion · p_frame`.
    pub motion: Isometry2<f64>,
    /// Template pixels at the finest level that land on the frame's floor.
    pub overlap: f64,
    /// Of those, the pixels within the Huber threshold.
    pub inliers: usize,
    /// RMS of the grey-level residual over the overlap.
    pub residual: f64,
    /// Normalised cross-correlation of template and warped frame over the overlap.
    pub zncc: f64,
    /// Covariance of `motion`'s error as a perturbation on its left (x, y
    /// metres and θ radians in the keyframe's robot frame), from the
    /// information the frame confirms at the finest level (see
    /// `confirmed_information`) and its residual noise, inflated by
    /// [`CORRELATION_INFLATION`]; infinite where a direction is unconstrained.
    pub covariance: Matrix3<f64>,
    /// The same as an information matrix (its inverse where bounded), which
    /// keeps the directions the floor does constrain when another is free.
    pub information: Matrix3<f64>,
}

/// The factor on the covariance for what the information matrix assumes
/// away: neighbouring cells' noise is correlated (binning, the rectifier's
/// bilinear taps, the lens's blur), and the residual is also the floor's
/// unmodelled detail, not only noise. Chosen on the development seeds of the
/// floor runs so that `ok` frames' step errors fall within 3σ (docs/BENCHMARKS.md).
pub const CORRELATION_INFLATION: f64 = 16.0;

/// Cell coordinates on `level` of the frame point `b · q` for keyframe point `q`.
#[inline]
fn warp_to_cells(b: &[f32; 6], q: [f32; 2]) -> (f32, f32) {
    (b[0] * q[0] + b[1] * q[1] + b[2], b[3] * q[0] + b[4] * q[1] + b[5])
}

/// `b` (keyframe metres → frame metres) composed with the level's metres → cells.
fn cell_affine(b: &Isometry2<f64>, grid: &FloorGrid) -> [f32; 6] {
    let r = b.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = b.translation.vector;
    let s = 1.0 / grid.cell_m;
    [
        (m[(0, 0)] * s) as f32,
        (m[(0, 1)] * s) as f32,
        ((t.x - grid.origin_m[0]) * s) as f32,
        (m[(1, 0)] * s) as f32,
        (m[(1, 1)] * s) as f32,
        ((t.y - grid.origin_m[1]) * s) as f32,
    ]
}

/// Mean absolute difference of a level's template under `b`, and the
/// fraction of its points that land on the frame.
fn mad(points: &[TemplatePoint], level: &Level, b: &Isometry2<f64>) -> (f32, f32) {
    let a = cell_affine(b, level.grid());
    let (mut sum, mut n) = (0.0f32, 0usize);
    for p in points {
        let (x, y) = warp_to_cells(&a, p.q);
        if let Some(v) = level.sample(x, y) {
            sum += (v - p.value).abs();
            n += 1;
        }
    }
    (if n > 0 { sum / n as f32 } else { f32::INFINITY }, n as f32 / points.len().max(1) as f32)
}

/// Aligns `frame` to the keyframe `template`, starting from `guess`
/// (keyframe → frame motion, as [`Alignment::motion`]); `search_cells` is
/// the reach of the coarse translation search, in coarsest-level cells.
pub fn align(template: &Template, frame: &Pyramid, guess: &Isometry2<f64>, search_cells: i32) -> Option<Alignment> {
    // b maps keyframe points to frame points: the inverse of the motion.
    let b = guess.inverse();
    let top = LEVELS - 1;
    let coarse = &frame.levels[top];
    let pts = &template.points[top];
    if pts.is_empty() || template.is_empty() {
        return None;
    }
    let step = coarse.grid().cell_m;
    let mut best = (f32::INFINITY, b);
    for dy in -search_cells..=search_cells {
        for dx in -search_cells..=search_cells {
            let mut cand = b;
            cand.translation.vector += Vector2::new(dx as f64 * step, dy as f64 * step);
            let (cost, frac) = mad(pts, coarse, &cand);
            if frac > 0.4 && cost < best.0 {
                best = (cost, cand);
            }
        }
    }
    if !best.0.is_finite() {
        return None;
    }
    // The coarse levels see only the floor's large-scale texture; where
    // that is faint (a near-uniform patch) they can pull away from a good
    // prediction, so the fine levels also start from the prediction and the
    // better-correlating result is kept.
    let from_coarse = refine(template, frame, best.1, LEVELS - 1);
    let moved = |x: &Isometry2<f64>| {
        let d = *guess * *x;
        d.translation.vector.norm() > 0.5 * frame.levels[1].grid().cell_m || d.rotation.angle().abs() > 0.002
    };
    let from_guess = match &from_coarse {
        Some(r) if !moved(&r.b) => None,
        _ => refine(template, frame, b, 1),
    };
    let score = |r: &Option<Refined>| r.as_ref().map_or(f64::NEG_INFINITY, |r| r.zncc);
    let best = if score(&from_guess) > score(&from_coarse) { from_guess? } else { from_coarse? };
    // The information is of the increment δ with b ← b·exp(δ)⁻¹, so the
    // motion b⁻¹ ← exp(δ)·b⁻¹: a perturbation on the motion's left.
    let information = best.information / (best.sigma * best.sigma * CORRELATION_INFLATION);
    Some(Alignment {
        motion: best.b.inverse(),
        overlap: best.n as f64 / template.points[0].len().max(1) as f64,
        inliers: best.inliers,
        residual: best.residual,
        zncc: best.zncc,
        covariance: covariance_of(&information),
        information,
    })
}

/// The inverse of a positive semi-definite information matrix, or an
/// unbounded (infinite) covariance where a direction holds almost none: an
/// inverse through that direction would be rounding noise, not a variance.
pub fn covariance_of(information: &Matrix3<f64>) -> Matrix3<f64> {
    let e = information.symmetric_eigen();
    let top = e.eigenvalues.max();
    // NaN entries, or a non-positive top, count as no information too.
    if !information.iter().all(|v| v.is_finite()) || top.is_nan() || top <= 0.0 || e.eigenvalues.min() <= 1e-9 * top {
        return Matrix3::from_diagonal_element(f64::INFINITY);
    }
    e.eigenvectors * Matrix3::from_diagonal(&e.eigenvalues.map(|v| 1.0 / v)) * e.eigenvectors.transpose()
}

/// Gauss–Newton from level `top` down to the finest.
fn refine(template: &Template, frame: &Pyramid, mut b: Isometry2<f64>, top: usize) -> Option<Refined> {
    let mut last = None;
    let mut noise = 0.0f64;
    let mut residuals: Vec<(usize, f32)> = Vec::with_capacity(template.points[0].len());
    for l in (0..=top).rev() {
        let level = &frame.levels[l];
        let pts = &template.points[l];
        let max_iter = [4, 6, 10, 12][l];
        let mut scale = None;
        for _ in 0..max_iter {
            let a = cell_affine(&b, level.grid());
            residuals.clear();
            for (k, p) in pts.iter().enumerate() {
                let (x, y) = warp_to_cells(&a, p.q);
                if let Some(v) = level.sample(x, y) {
                    residuals.push((k, p.value - v));
                }
            }
            if residuals.len() < 16 {
                return None;
            }
            let sigma = *scale.get_or_insert_with(|| robust_sigma(&residuals));
            let huber = 1.345 * sigma;
            let mut h = Matrix3::<f64>::zeros();
            let mut g = Vector3::<f64>::zeros();
            let (mut ss, mut inl) = (0.0f64, 0usize);
            for &(k, r) in &residuals {
                let j = pts[k].jac;
                let w = if r.abs() <= huber {
                    inl += 1;
                    1.0
                } else {
                    huber / r.abs()
                };
                let (j0, j1, j2) = ((j[0] * w) as f64, (j[1] * w) as f64, (j[2] * w) as f64);
                let jd = [j[0] as f64, j[1] as f64, j[2] as f64];
                h[(0, 0)] += j0 * jd[0];
                h[(0, 1)] += j0 * jd[1];
                h[(0, 2)] += j0 * jd[2];
                h[(1, 1)] += j1 * jd[1];
                h[(1, 2)] += j1 * jd[2];
                h[(2, 2)] += j2 * jd[2];
                let rw = r as f64;
                g += Vector3::new(j0 * rw, j1 * rw, j2 * rw);
                ss += (r as f64) * (r as f64);
            }
            h[(1, 0)] = h[(0, 1)];
            h[(2, 0)] = h[(0, 2)];
            h[(2, 1)] = h[(1, 2)];
            // r = T(q) − I(b q); T(W(q; δ)) ≈ T(q) + J δ, so δ = −H⁻¹ Σ Jᵀ r.
            let delta = -h.cholesky()?.solve(&g);
            let dw = Isometry2::new(Vector2::new(delta.x, delta.y), delta.z);
            b *= dw.inverse();
            b.rotation.renormalize();
            last = Some((residuals.len(), inl, (ss / residuals.len() as f64).sqrt()));
            if l == 0 {
                noise = sigma as f64;
            }
            let cell = level.grid().cell_m;
            if delta.x.hypot(delta.y) < 0.01 * cell && delta.z.abs() < 0.01 * cell / 0.3 {
                break;
            }
        }
    }
    let (n, inliers, residual) = last?;
    // The residuals are the finest level's last iteration's.
    let zncc = zncc_of(&template.points[0], &residuals);
    let information = confirmed_information(&template.points[0], &residuals, &frame.levels[0], &b, noise);
    Some(Refined { b, n, inliers, residual, zncc, information, sigma: noise })
}

/// The information the frame confirms: Σ w J_Tᵀ J_I over the template's
/// gradients J_T and the frame's own gradients J_I at the warped points
/// (rotated into the keyframe), symmetrised and kept positive semi-definite.
/// Where the frame matches the keyframe both are the floor's gradient and
/// this is the information; their noises are independent, so unlike Jᵀ J
/// it holds no noise share; and along a direction the alignment did not
/// find (a wrong offset along a line, texture that only looks aligned) the
/// two gradients do not correlate and the information there is near none.
fn confirmed_information(
    points: &[TemplatePoint],
    residuals: &[(usize, f32)],
    level: &Level,
    b: &Isometry2<f64>,
    sigma: f64,
) -> Matrix3<f64> {
    let a = cell_affine(b, level.grid());
    let huber = 1.345 * sigma;
    let inv_cell = 1.0 / level.grid().cell_m;
    // Frame gradient (cells) → keyframe metres: Rᵀ ∇I / cell.
    let (c, s) = (b.rotation.cos_angle(), b.rotation.sin_angle());
    let mut m = Matrix3::<f64>::zeros();
    let mut pairs = Vec::with_capacity(residuals.len());
    for &(k, r) in residuals {
        let p = &points[k];
        let (x, y) = warp_to_cells(&a, p.q);
        let (Some(xp), Some(xm), Some(yp), Some(ym)) =
            (level.sample(x + 1.0, y), level.sample(x - 1.0, y), level.sample(x, y + 1.0), level.sample(x, y - 1.0))
        else {
            continue;
        };
        let (gx, gy) = (0.5 * (xp - xm) as f64 * inv_cell, 0.5 * (yp - ym) as f64 * inv_cell);
        let (kx, ky) = (c * gx + s * gy, -s * gx + c * gy);
        let (qx, qy) = (p.q[0] as f64, p.q[1] as f64);
        let jf = Vector3::new(kx, ky, -qy * kx + qx * ky);
        let jt = Vector3::new(p.jac[0] as f64, p.jac[1] as f64, p.jac[2] as f64);
        let w = if (r.abs() as f64) <= huber { 1.0 } else { huber / r.abs() as f64 };
        m += jt * jf.transpose() * w;
        pairs.push((jt, jf, w));
    }
    let e = (0.5 * (m + m.transpose())).symmetric_eigen();
    // Each direction's information is a sum of products of two noisy
    // gradients; what does not stand CONFIRMED_SE standard errors above
    // none is not information (a plain floor's along-line direction).
    let vals = Vector3::from_fn(|i, _| {
        let v = e.eigenvectors.column(i);
        let var: f64 = pairs.iter().map(|(jt, jf, w)| (w * jt.dot(&v) * jf.dot(&v)).powi(2)).sum();
        (e.eigenvalues[i] - CONFIRMED_SE * var.sqrt()).max(0.0)
    });
    e.eigenvectors * Matrix3::from_diagonal(&vals) * e.eigenvectors.transpose()
}

/// Standard errors a direction's confirmed information must exceed to count.
const CONFIRMED_SE: f64 = 3.0;

/// The outcome of [`refine`]: the warp, and at the finest level the overlap
/// count, inliers, RMS residual and correlation (of its last iteration).
struct Refined {
    b: Isometry2<f64>,
    n: usize,
    inliers: usize,
    residual: f64,
    zncc: f64,
    /// The information the frame confirms at the finest level (see [`confirmed_information`]), per unit noise variance.
    information: Matrix3<f64>,
    /// The robust residual noise there, grey levels.
    sigma: f64,
}

/// ZNCC of template values and the frame's values (`value − residual`).
fn zncc_of(points: &[TemplatePoint], residuals: &[(usize, f32)]) -> f64 {
    super::zncc(residuals.iter().map(|&(k, r)| {
        let t = points[k].value as f64;
        (t, t - r as f64)
    }))
}

/// 1.4826 × the median absolute residual (the noise level of a Gaussian), from a subsample.
fn robust_sigma(residuals: &[(usize, f32)]) -> f32 {
    let stride = (residuals.len() / 2000).max(1);
    let mut a: Vec<f32> = residuals.iter().step_by(stride).map(|r| r.1.abs()).collect();
    let mid = a.len() / 2;
    let (_, m, _) = a.select_nth_unstable_by(mid, f32::total_cmp);
    (1.4826 * *m).max(0.5)
}
