//! The keypoint route of the paper: corners of the keyframe's rectified
//! floor image tracked into the frame (pyramidal Lucas–Kanade on patches
//! turned by the predicted rotation), filtered statistically (orientation and
//! length histograms, μ ± kσ) or by RANSAC, and a least-squares SE(2) motion.

use super::dense::Pyramid;
use nalgebra::{Isometry2, Vector2};
use rand::{RngExt, SeedableRng};

/// One floor point seen in the keyframe and in the frame, robot-frame metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Where it lies in the keyframe's robot frame.
    pub key_m: [f64; 2],
    /// Where it lies in the frame's robot frame.
    pub frame_m: [f64; 2],
}

/// How matches are cleaned of outliers before the motion is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Filter {
    /// The paper's: reject matches outside μ ± kσ of the orientation
    /// histogram (180 one-degree bins) or the length histogram (grid height / 3 bins).
    Histogram,
    /// Two-point RANSAC on the SE(2) motion.
    Ransac,
    /// Keep every match.
    None,
}

/// The level corners are found and tracked to (0.8 mm cells).
const FEATURE_LEVEL: usize = 1;
const PATCH: i32 = 4;

/// Corners of the keyframe: in each block of a 16×12 grid, the pixel with the
/// strongest smaller structure-tensor eigenvalue (Shi–Tomasi), robot metres.
pub fn corners(key: &Pyramid) -> Vec<[f64; 2]> {
    let level = &key.levels[FEATURE_LEVEL];
    let (w, h) = (level.image.width, level.image.height);
    let d = &level.image.data;
    let mut score = vec![0f32; w * h];
    let r = 3usize;
    for y in r + 1..h.saturating_sub(r + 1) {
        for x in r + 1..w.saturating_sub(r + 1) {
            if !level.mask.valid4[(y - r - 1) * w + x - r - 1] || !level.mask.valid4[(y + r) * w + x + r] {
                continue;
            }
            let (mut sxx, mut syy, mut sxy) = (0f32, 0f32, 0f32);
            for yy in y - r..=y + r {
                for xx in x - r..=x + r {
                    let i = yy * w + xx;
                    let gx = 0.5 * (d[i + 1] - d[i - 1]);
                    let gy = 0.5 * (d[i + w] - d[i - w]);
                    sxx += gx * gx;
                    syy += gy * gy;
                    sxy += gx * gy;
                }
            }
            let tr = 0.5 * (sxx + syy);
            score[y * w + x] = tr - (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
        }
    }
    let (bw, bh) = (w.div_ceil(16), h.div_ceil(12));
    let g = *level.grid();
    let mut out = Vec::new();
    for by in 0..12 {
        for bx in 0..16 {
            let mut best = (0f32, 0usize, 0usize);
            for y in by * bh..((by + 1) * bh).min(h) {
                for x in bx * bw..((bx + 1) * bw).min(w) {
                    if score[y * w + x] > best.0 {
                        best = (score[y * w + x], x, y);
                    }
                }
            }
            if best.0 > 0.0 {
                out.push([g.origin_m[0] + best.1 as f64 * g.cell_m, g.origin_m[1] + best.2 as f64 * g.cell_m]);
            }
        }
    }
    out
}

/// Tracks each keyframe corner into `frame` from the predicted motion
/// `guess` (`p_key = guess · p_frame`); keeps the tracks whose patches
/// correlate (ZNCC ≥ 0.6).
pub fn track(key: &Pyramid, frame: &Pyramid, corners: &[[f64; 2]], guess: &Isometry2<f64>) -> Vec<Match> {
    let b = guess.inverse();
    let rot = b.rotation;
    let mut out = Vec::with_capacity(corners.len());
    'corners: for &q in corners {
        let mut p = b * nalgebra::Point2::new(q[0], q[1]);
        for l in (FEATURE_LEVEL..key.levels.len()).rev() {
            let (kl, fl) = (&key.levels[l], &frame.levels[l]);
            let c = kl.grid().cell_m;
            for _ in 0..6 {
                let (mut h, mut g) = (nalgebra::Matrix2::<f64>::zeros(), Vector2::<f64>::zeros());
                for oy in -PATCH..=PATCH {
                    for ox in -PATCH..=PATCH {
                        let o = Vector2::new(ox as f64 * c, oy as f64 * c);
                        let kp = Vector2::new(q[0], q[1]) + o;
                        let fp = p.coords + rot * o;
                        let cells = |v: Vector2<f64>, lv: &super::dense::Level| {
                            (((v.x - lv.grid().origin_m[0]) / c) as f32, ((v.y - lv.grid().origin_m[1]) / c) as f32)
                        };
                        let (kx, ky) = cells(kp, kl);
                        let (fx, fy) = cells(fp, fl);
                        let (Some(t), Some(i), Some(ix0), Some(ix1), Some(iy0), Some(iy1)) = (
                            kl.sample(kx, ky),
                            fl.sample(fx, fy),
                            fl.sample(fx - 1.0, fy),
                            fl.sample(fx + 1.0, fy),
                            fl.sample(fx, fy - 1.0),
                            fl.sample(fx, fy + 1.0),
                        ) else {
                            continue 'corners;
                        };
                        let j = Vector2::new((ix1 - ix0) as f64 / (2.0 * c), (iy1 - iy0) as f64 / (2.0 * c));
                        h += j * j.transpose();
                        g += j * (i - t) as f64;
                    }
                }
                let Some(step) = h.try_inverse().map(|hi| -(hi * g)) else { continue 'corners };
                p.coords += step;
                if step.norm() < 0.02 * c {
                    break;
                }
            }
        }
        if patch_zncc(key, frame, q, p.coords, &rot) >= 0.6 {
            out.push(Match { key_m: q, frame_m: [p.x, p.y] });
        }
    }
    out
}

fn patch_zncc(key: &Pyramid, frame: &Pyramid, q: [f64; 2], p: Vector2<f64>, rot: &nalgebra::UnitComplex<f64>) -> f64 {
    let (kl, fl) = (&key.levels[FEATURE_LEVEL], &frame.levels[FEATURE_LEVEL]);
    let c = kl.grid().cell_m;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for oy in -PATCH..=PATCH {
        for ox in -PATCH..=PATCH {
            let o = Vector2::new(ox as f64 * c, oy as f64 * c);
            let kp = Vector2::new(q[0], q[1]) + o;
            let fp = p + rot * o;
            let t = kl.sample(((kp.x - kl.grid().origin_m[0]) / c) as f32, ((kp.y - kl.grid().origin_m[1]) / c) as f32);
            let i = fl.sample(((fp.x - fl.grid().origin_m[0]) / c) as f32, ((fp.y - fl.grid().origin_m[1]) / c) as f32);
            match (t, i) {
                (Some(t), Some(i)) => {
                    a.push(t as f64);
                    b.push(i as f64);
                }
                _ => return 0.0,
            }
        }
    }
    super::zncc(a.into_iter().zip(b))
}

/// The least-squares rigid motion taking `from` onto `to` (2D Kabsch).
pub fn rigid_2d(from: &[[f64; 2]], to: &[[f64; 2]]) -> Option<Isometry2<f64>> {
    if from.len() < 2 || from.len() != to.len() {
        return None;
    }
    let n = from.len() as f64;
    let mean = |v: &[[f64; 2]]| {
        let s = v.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [s[0] / n, s[1] / n]
    };
    let (mf, mt) = (mean(from), mean(to));
    let (mut dot, mut cross) = (0.0, 0.0);
    for (a, b) in from.iter().zip(to) {
        let (ax, ay, bx, by) = (a[0] - mf[0], a[1] - mf[1], b[0] - mt[0], b[1] - mt[1]);
        dot += ax * bx + ay * by;
        cross += ax * by - ay * bx;
    }
    if dot == 0.0 && cross == 0.0 {
        return None;
    }
    let theta = cross.atan2(dot);
    let (c, s) = (theta.cos(), theta.sin());
    let t = Vector2::new(mt[0] - (c * mf[0] - s * mf[1]), mt[1] - (s * mf[0] + c * mf[1]));
    Some(Isometry2::new(t, theta))
}

/// The mean and standard deviation of `values` read off a histogram of
/// `bins` bins over `[lo, hi)`, as the paper's filter does.
fn histogram_stats(values: &[f64], bins: usize, lo: f64, hi: f64) -> (f64, f64) {
    let mut counts = vec![0usize; bins.max(1)];
    let width = (hi - lo) / bins.max(1) as f64;
    for &v in values {
        let b = (((v - lo) / width).floor().max(0.0) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let n = values.len().max(1) as f64;
    let centre = |b: usize| lo + (b as f64 + 0.5) * width;
    let mean = counts.iter().enumerate().map(|(b, &c)| c as f64 * centre(b)).sum::<f64>() / n;
    let var = counts.iter().enumerate().map(|(b, &c)| c as f64 * (centre(b) - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt().max(width / 2.0))
}

/// The matches that pass the paper's statistical filter with factor `k`:
/// displacement orientation (180 one-degree bins) and length (`length_bins`
/// bins, the image height / 3) each within μ ± kσ.
pub fn histogram_filter(matches: &[Match], k: f64, length_bins: usize) -> Vec<Match> {
    if matches.len() < 3 {
        return matches.to_vec();
    }
    let disp: Vec<[f64; 2]> = matches.iter().map(|m| [m.frame_m[0] - m.key_m[0], m.frame_m[1] - m.key_m[1]]).collect();
    let lengths: Vec<f64> = disp.iter().map(|d| d[0].hypot(d[1])).collect();
    let max_len = lengths.iter().cloned().fold(0.0, f64::max) * 1.0001 + 1e-12;
    let (ml, sl) = histogram_stats(&lengths, length_bins.max(1), 0.0, max_len);
    // Orientation of a line, 0–180°, unwrapped about the histogram's peak
    // so the statistics do not straddle the wrap.
    let orient: Vec<f64> = disp.iter().map(|d| d[1].atan2(d[0]).to_degrees().rem_euclid(180.0)).collect();
    let mut counts = [0usize; 180];
    for &o in &orient {
        counts[(o as usize).min(179)] += 1;
    }
    let peak = counts.iter().enumerate().max_by_key(|c| *c.1).map_or(0, |c| c.0) as f64 + 0.5;
    let unwrapped: Vec<f64> = orient.iter().map(|o| peak + (o - peak + 90.0).rem_euclid(180.0) - 90.0).collect();
    let (mo, so) = histogram_stats(&unwrapped, 180, peak - 90.0, peak + 90.0);
    // A displacement shorter than a cell has no orientation worth testing.
    let cell = 0.0008;
    matches
        .iter()
        .zip(lengths.iter().zip(&unwrapped))
        .filter(|(_, (l, o))| (*l - ml).abs() <= k * sl && (**l < cell || ml < cell || (*o - mo).abs() <= k * so))
        .map(|(m, _)| *m)
        .collect()
}

/// The matches consistent with the best two-point SE(2) hypothesis
/// (`threshold_m` on the transfer error, deterministic from `seed`).
pub fn ransac_filter(matches: &[Match], threshold_m: f64, iterations: usize, seed: u64) -> Vec<Match> {
    if matches.len() < 3 {
        return matches.to_vec();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let inliers_of = |t: &Isometry2<f64>| -> Vec<Match> {
        matches.iter().filter(|m| transfer_error(t, m) <= threshold_m).copied().collect()
    };
    let mut best: Vec<Match> = Vec::new();
    for _ in 0..iterations {
        let i = rng.random_range(0..matches.len());
        let j = rng.random_range(0..matches.len());
        if i == j {
            continue;
        }
        let (a, b) = (matches[i], matches[j]);
        let Some(t) = rigid_2d(&[a.frame_m, b.frame_m], &[a.key_m, b.key_m]) else { continue };
        let inl = inliers_of(&t);
        if inl.len() > best.len() {
            best = inl;
        }
    }
    best
}

/// How far `t` puts a match's frame point from its keyframe point, metres.
pub fn transfer_error(t: &Isometry2<f64>, m: &Match) -> f64 {
    let p = t * nalgebra::Point2::new(m.frame_m[0], m.frame_m[1]);
    (p.x - m.key_m[0]).hypot(p.y - m.key_m[1])
}

/// The least-squares motion of a set of matches (`p_key = motion · p_frame`).
pub fn motion_of(matches: &[Match]) -> Option<Isometry2<f64>> {
    let from: Vec<_> = matches.iter().map(|m| m.frame_m).collect();
    let to: Vec<_> = matches.iter().map(|m| m.key_m).collect();
    rigid_2d(&from, &to)
}

/// The covariance of a least-squares motion of `matches` with residual RMS
/// `rms_m`, as a perturbation on its left (x, y m, θ rad, keyframe frame);
/// doubled, since the two coordinates of a match share its patch's error.
pub fn motion_covariance(matches: &[Match], motion: &Isometry2<f64>, rms_m: f64) -> nalgebra::Matrix3<f64> {
    let mut info = nalgebra::Matrix3::<f64>::zeros();
    for m in matches {
        let p = motion * nalgebra::Point2::new(m.frame_m[0], m.frame_m[1]);
        let j = nalgebra::Matrix2x3::new(1.0, 0.0, -p.y, 0.0, 1.0, p.x);
        info += j.transpose() * j;
    }
    // A single match or collinear ones leave the rotation free: unbounded.
    info.try_inverse().map_or(nalgebra::Matrix3::from_diagonal_element(f64::INFINITY), |c| c * (2.0 * rms_m * rms_m))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn moved(t: &Isometry2<f64>, n: usize) -> Vec<Match> {
        (0..n)
            .map(|k| {
                let f = [0.2 + 0.01 * (k % 10) as f64, -0.15 + 0.012 * (k / 10) as f64];
                let p = t * nalgebra::Point2::new(f[0], f[1]);
                Match { key_m: [p.x, p.y], frame_m: f }
            })
            .collect()
    }

    #[test]
    fn kabsch_recovers_a_motion_and_ransac_drops_outliers() {
        let t = Isometry2::new(Vector2::new(0.03, -0.01), 0.05);
        let mut m = moved(&t, 60);
        for k in 0..15 {
            m[k * 4].key_m[0] += 0.01;
        }
        let kept = ransac_filter(&m, 0.0005, 200, 1);
        assert_eq!(kept.len(), 45);
        let est = motion_of(&kept).unwrap();
        assert!((est.translation.vector - t.translation.vector).norm() < 1e-12);
        assert!((est.rotation.angle() - 0.05).abs() < 1e-12);
    }

    #[test]
    fn the_histogram_filter_rejects_matches_off_the_common_motion() {
        let t = Isometry2::new(Vector2::new(0.03, 0.0), 0.0);
        let mut m = moved(&t, 50);
        m[7].key_m = [m[7].key_m[0] - 0.06, m[7].key_m[1] + 0.02];
        let kept = histogram_filter(&m, 1.0, 100);
        assert_eq!(kept.len(), 49);
        assert!(!kept.contains(&m[7]));
    }
}
