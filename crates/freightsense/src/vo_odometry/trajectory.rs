//! Trajectories: timestamped robot poses, the TUM text format `evo` reads,
//! and the evaluation `evo` does (ATE after Umeyama alignment, RPE between
//! consecutive poses) plus the drift and heading figures of an odometer.

use crate::error::{Error, Result};
use nalgebra::{Isometry3, Matrix3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use std::path::Path;

/// One pose of a trajectory: `p_world = pose · p_robot` at `timestamp_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped {
    /// Time of the pose, nanoseconds.
    pub timestamp_ns: u64,
    /// The robot's pose in the world (odometry) frame.
    pub pose: Isometry3<f64>,
}

/// The yaw of a pose about the world's `z`, radians.
pub fn yaw(pose: &Isometry3<f64>) -> f64 {
    let x = pose.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// A planar pose (`z = 0`, rotation about `z`) as a 3D isometry.
pub fn planar(x_m: f64, y_m: f64, yaw_rad: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x_m, y_m, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
    )
}

/// The trajectory in TUM format (`timestamp_s tx ty tz qx qy qz qw`, one
/// pose per line), as `evo` and the TUM tools read it.
pub fn write_tum(trajectory: &[Stamped]) -> String {
    let mut out = String::with_capacity(trajectory.len() * 96);
    for s in trajectory {
        let t = s.pose.translation.vector;
        let q = s.pose.rotation.coords; // x y z w
        // Nanoseconds are exact in the seconds' nine decimals.
        let secs = s.timestamp_ns / 1_000_000_000;
        let nanos = s.timestamp_ns % 1_000_000_000;
        out += &format!(
            "{secs}.{nanos:09} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n",
            t.x, t.y, t.z, q.x, q.y, q.z, q.w
        );
    }
    out
}

/// Reads a TUM trajectory (`#` comments and blank lines allowed; quaternions
/// are normalised, a zero one is an error naming the line).
pub fn read_tum(text: &str, path: &Path) -> Result<Vec<Stamped>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |what: &str| Error::format(path, format!("line {}: {what}", n + 1));
        let stamp = line.split_whitespace().next().unwrap_or("");
        let f: Vec<f64> = line
            .split_whitespace()
            .map(|t| t.parse::<f64>().map_err(|_| bad(&format!("`{t}` is not a number"))))
            .collect::<Result<_>>()?;
        if f.len() != 8 {
            return Err(bad(&format!("{} fields, want 8 (timestamp tx ty tz qx qy qz qw)", f.len())));
        }
        if f.iter().any(|v| !v.is_finite()) || f[0] < 0.0 {
            return Err(bad("a value is not finite, or the timestamp is negative"));
        }
        let q = Quaternion::new(f[7], f[4], f[5], f[6]);
        if q.norm() < 1e-9 {
            return Err(bad("the quaternion is zero"));
        }
        out.push(Stamped {
            timestamp_ns: seconds_to_ns(stamp).unwrap_or((f[0] * 1e9).round() as u64),
            pose: Isometry3::from_parts(Translation3::new(f[1], f[2], f[3]), UnitQuaternion::from_quaternion(q)),
        });
    }
    if out.is_empty() {
        return Err(Error::format(path, "no pose in the trajectory"));
    }
    Ok(out)
}

/// Decimal seconds to nanoseconds exactly (an `f64` loses the last digits
/// of a Unix time in ns); `None` for other notations.
fn seconds_to_ns(s: &str) -> Option<u64> {
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    if int.is_empty() || !int.bytes().all(|b| b.is_ascii_digit()) || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let mut digits: String = frac.chars().take(9).collect();
    while digits.len() < 9 {
        digits.push('0');
    }
    int.parse::<u64>().ok()?.checked_mul(1_000_000_000)?.checked_add(digits.parse().ok()?)
}

/// The rigid transform (and, with `with_scale`, the scale) that best maps
/// `from` onto `to` in least squares (Umeyama 1991), as `evo -a` aligns.
pub fn umeyama(from: &[Vector3<f64>], to: &[Vector3<f64>], with_scale: bool) -> (Isometry3<f64>, f64) {
    let n = from.len().max(1) as f64;
    let mf = from.iter().sum::<Vector3<f64>>() / n;
    let mt = to.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var = 0.0;
    for (a, b) in from.iter().zip(to) {
        cov += (b - mt) * (a - mf).transpose();
        var += (a - mf).norm_squared();
    }
    cov /= n;
    var /= n;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.expect("requested"), svd.v_t.expect("requested"));
    let mut s = Matrix3::identity();
    if (u.determinant() * vt.determinant()) < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * vt;
    let scale =
        if with_scale && var > 0.0 { (svd.singular_values.component_mul(&s.diagonal())).sum() / var } else { 1.0 };
    let t = mt - scale * r * mf;
    // U S Vᵀ is a rotation by construction; the iterative `from_matrix` would
    // never end on a NaN one (a NaN pose among the inputs).
    let rot = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r));
    (Isometry3::from_parts(Translation3::from(t), rot), scale)
}

/// How far an estimated trajectory is from the truth, the way `evo` measures
/// it, plus the odometer's drift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Poses matched by timestamp.
    pub poses: usize,
    /// Length of the true path, metres.
    pub path_length_m: f64,
    /// Absolute trajectory error after SE(3) Umeyama alignment (`evo_ape -a`), RMSE, metres.
    pub ate_rmse_m: f64,
    /// The end-point error with both trajectories starting at the same pose
    /// (`evo --align_origin`), as a percentage of the path length.
    pub drift_pct: f64,
    /// End-point error with the starts aligned, metres.
    pub final_error_m: f64,
    /// RMSE of the heading error with the starts aligned, degrees.
    pub heading_rmse_deg: f64,
    /// Relative pose error between consecutive poses (`evo_rpe --delta 1`), translation RMSE, metres.
    pub rpe_trans_rmse_m: f64,
    /// The same, rotation RMSE, degrees.
    pub rpe_rot_rmse_deg: f64,
}

impl Evaluation {
    /// The columns of [`Evaluation::markdown_row`], with a first column named `first`.
    pub fn markdown_header(first: &str) -> String {
        format!(
            "| {first} | frames | path m | drift % | heading RMSE ° | ATE m | RPE mm | lost | ms/frame |\n|---|---|---|---|---|---|---|---|---|"
        )
    }

    /// One row of the benchmark tables in docs/BENCHMARKS.md.
    pub fn markdown_row(&self, name: &str, lost_frames: usize, seconds_per_frame: f64) -> String {
        format!(
            "| {name} | {} | {:.2} | {:.3} | {:.3} | {:.4} | {:.3} | {lost_frames} | {:.2} |",
            self.poses,
            self.path_length_m,
            self.drift_pct,
            self.heading_rmse_deg,
            self.ate_rmse_m,
            self.rpe_trans_rmse_m * 1000.0,
            seconds_per_frame * 1000.0
        )
    }
}

/// Compares `estimate` with `truth`, pose by pose at equal timestamps (within
/// 1 ms); poses without a partner are left out, fewer than two is an error.
pub fn evaluate(truth: &[Stamped], estimate: &[Stamped]) -> Result<Evaluation> {
    let mut pairs: Vec<(Isometry3<f64>, Isometry3<f64>)> = Vec::new();
    let mut j = 0;
    for e in estimate {
        while j + 1 < truth.len() && truth[j + 1].timestamp_ns <= e.timestamp_ns {
            j += 1;
        }
        let best = [j, j + 1]
            .into_iter()
            .filter(|&k| k < truth.len())
            .min_by_key(|&k| truth[k].timestamp_ns.abs_diff(e.timestamp_ns));
        if let Some(k) = best.filter(|&k| truth[k].timestamp_ns.abs_diff(e.timestamp_ns) <= 1_000_000) {
            pairs.push((truth[k].pose, e.pose));
        }
    }
    if pairs.len() < 2 {
        return Err(Error::Invalid(format!(
            "only {} poses of the estimate match the truth's timestamps; need two",
            pairs.len()
        )));
    }
    let path_length_m =
        pairs.windows(2).map(|w| (w[1].0.translation.vector - w[0].0.translation.vector).norm()).sum::<f64>();
    let from: Vec<_> = pairs.iter().map(|p| p.1.translation.vector).collect();
    let to: Vec<_> = pairs.iter().map(|p| p.0.translation.vector).collect();
    let (align, _) = umeyama(&from, &to, false);
    let n = pairs.len() as f64;
    let ate = (pairs
        .iter()
        .map(|(t, e)| ((align * Point3::from(e.translation.vector)).coords - t.translation.vector).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let origin = pairs[0].0 * pairs[0].1.inverse();
    let anchored: Vec<_> = pairs.iter().map(|(t, e)| (*t, origin * e)).collect();
    let last = anchored.last().expect("two or more");
    let final_error_m = (last.0.translation.vector - last.1.translation.vector).norm();
    let heading = anchored.iter().map(|(t, e)| wrap_pi(yaw(e) - yaw(t)).powi(2)).sum::<f64>() / n;
    let (mut rt, mut rr) = (0.0, 0.0);
    for w in pairs.windows(2) {
        let dt = w[0].0.inverse() * w[1].0;
        let de = w[0].1.inverse() * w[1].1;
        let err = dt.inverse() * de;
        rt += err.translation.vector.norm_squared();
        rr += err.rotation.angle().powi(2);
    }
    let m = (pairs.len() - 1) as f64;
    Ok(Evaluation {
        poses: pairs.len(),
        path_length_m,
        ate_rmse_m: ate,
        drift_pct: if path_length_m > 0.0 { 100.0 * final_error_m / path_length_m } else { 0.0 },
        final_error_m,
        heading_rmse_deg: heading.sqrt().to_degrees(),
        rpe_trans_rmse_m: (rt / m).sqrt(),
        rpe_rot_rmse_deg: (rr / m).sqrt().to_degrees(),
    })
}

/// An angle wrapped into (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI { w + t } else { w }
}

/// A run of consecutive lost frames: poses predicted, not measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// Index of its first lost frame.
    pub first_index: usize,
    /// Index of its last lost frame.
    pub last_index: usize,
    /// Time from the last measured frame before it (its first frame, at the
    /// start of a run) to the frame that ended it (its last frame, at the end), ns.
    pub unmeasured_ns: u64,
}

impl Gap {
    /// Frames it spans.
    pub fn frames(&self) -> usize {
        self.last_index - self.first_index + 1
    }
}

/// Finds the gaps in a stream of frames as they arrive.
#[derive(Debug, Clone, Default)]
pub struct Gaps {
    /// The open gap's first index and the time it was last measured before it.
    open: Option<(usize, u64)>,
    last_measured_ns: Option<u64>,
    last: Option<(usize, u64)>,
}

impl Gaps {
    /// Frame `index` at `t_ns`, lost or measured: the gap it ends, if any.
    pub fn push(&mut self, index: usize, t_ns: u64, lost: bool) -> Option<Gap> {
        self.last = Some((index, t_ns));
        if lost {
            if self.open.is_none() {
                self.open = Some((index, self.last_measured_ns.unwrap_or(t_ns)));
            }
            return None;
        }
        self.last_measured_ns = Some(t_ns);
        let (first_index, since) = self.open.take()?;
        Some(Gap { first_index, last_index: index - 1, unmeasured_ns: t_ns.saturating_sub(since) })
    }

    /// The gap still open at the end of the run.
    pub fn finish(&self) -> Option<Gap> {
        let (first_index, since) = self.open?;
        let (last_index, t) = self.last?;
        Some(Gap { first_index, last_index, unmeasured_ns: t.saturating_sub(since) })
    }
}

/// Absolute poses that reset the drift (tag fixes), each applied once: at
/// the first frame within [`Resets::TOLERANCE_NS`] of its time.
#[derive(Debug, Clone, Default)]
pub struct Resets<P> {
    /// The fixes not yet applied, `(timestamp_ns, pose)`.
    left: Vec<(u64, P)>,
}

impl<P> Resets<P> {
    /// How far a fix's time may lie from its frame's, nanoseconds (20 ms).
    pub const TOLERANCE_NS: u64 = 20_000_000;

    /// The fixes, in any order.
    pub fn new(fixes: Vec<(u64, P)>) -> Self {
        Self { left: fixes }
    }

    /// The fix for a frame at `t_ns`, if one not yet applied lies within
    /// the tolerance (the nearest of them); it is not given again, so a fix
    /// between two frames 33 ms apart resets one of them, not both.
    pub fn take_at(&mut self, t_ns: u64) -> Option<P> {
        let (k, gap) = self.left.iter().map(|f| f.0.abs_diff(t_ns)).enumerate().min_by_key(|&(_, gap)| gap)?;
        (gap <= Self::TOLERANCE_NS).then(|| self.left.swap_remove(k).1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_is_the_run_of_lost_frames_with_the_time_left_unmeasured() {
        let ms = 1_000_000;
        let mut g = Gaps::default();
        let lost = [false, false, true, true, true, false, true, false, true, true];
        let ended: Vec<_> = lost.iter().enumerate().filter_map(|(k, &l)| g.push(k, k as u64 * 33 * ms, l)).collect();
        // Frames 2–4 lost: measured at frame 1 (33 ms), again at frame 5 (165 ms).
        assert_eq!(ended[0], Gap { first_index: 2, last_index: 4, unmeasured_ns: 132 * ms });
        assert_eq!(ended[0].frames(), 3);
        assert_eq!(ended[1], Gap { first_index: 6, last_index: 6, unmeasured_ns: 66 * ms });
        assert_eq!(ended.len(), 2);
        // The run ends inside frames 8–9: unmeasured from frame 7 to its last frame.
        assert_eq!(g.finish(), Some(Gap { first_index: 8, last_index: 9, unmeasured_ns: 66 * ms }));
        let mut none = Gaps::default();
        assert_eq!(none.push(0, 0, false), None);
        assert_eq!(none.finish(), None);
    }

    fn real_groundtruth() -> Vec<Stamped> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../testdata/real/vo/freiburg1_xyz-groundtruth.txt");
        read_tum(&std::fs::read_to_string(&p).unwrap(), &p).unwrap()
    }

    #[test]
    fn the_real_tum_file_reads_and_writes_back_the_same_poses() {
        let gt = real_groundtruth();
        assert_eq!(gt.len(), 3000);
        assert_eq!(gt[0].timestamp_ns, 1_305_031_098_665_900_000);
        let again = read_tum(&write_tum(&gt), Path::new("mem")).unwrap();
        assert_eq!(again.len(), gt.len());
        for (a, b) in gt.iter().zip(&again) {
            assert_eq!(a.timestamp_ns, b.timestamp_ns);
            assert!((a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-8);
            assert!(a.pose.rotation.angle_to(&b.pose.rotation) < 1e-8);
        }
    }

    #[test]
    fn a_rigidly_moved_copy_has_no_ate_and_a_perturbed_one_its_known_error() {
        let gt = real_groundtruth();
        let moved =
            Isometry3::from_parts(Translation3::new(1.0, -2.0, 0.5), UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7));
        let est: Vec<_> = gt.iter().map(|s| Stamped { pose: moved * s.pose, ..*s }).collect();
        let e = evaluate(&gt, &est).unwrap();
        assert!(e.ate_rmse_m < 1e-9 && e.final_error_m < 1e-9 && e.rpe_trans_rmse_m < 1e-9, "{e:?}");
        // Alternating ±1 cm along x: an ATE of 1 cm after alignment.
        let est: Vec<_> = gt
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let d = if k % 2 == 0 { 0.01 } else { -0.01 };
                Stamped { pose: Translation3::new(d, 0.0, 0.0) * s.pose, ..*s }
            })
            .collect();
        let e = evaluate(&gt, &est).unwrap();
        assert!((e.ate_rmse_m - 0.01).abs() < 2e-4, "{e:?}");
        assert!(e.heading_rmse_deg < 1e-6);
    }

    #[test]
    fn a_bad_line_is_named() {
        let err = read_tum("# c\n1.0 0 0 0 0 0 0 1\n2.0 0 0 x 0 0 0 1\n", Path::new("t.txt")).unwrap_err();
        assert_eq!(err.to_string(), "t.txt: line 3: `x` is not a number");
        let err = read_tum("1.0 0 0 0 0 0 0\n", Path::new("t.txt")).unwrap_err();
        assert!(err.to_string().contains("7 fields"), "{err}");
    }

    #[test]
    fn umeyama_recovers_scale() {
        let pts: Vec<Vector3<f64>> =
            (0..10).map(|k| Vector3::new(k as f64, (k * k) as f64 * 0.1, (k % 3) as f64)).collect();
        let t =
            Isometry3::from_parts(Translation3::new(0.3, 0.2, 0.1), UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0));
        let moved: Vec<_> = pts.iter().map(|p| 2.0 * (t * Point3::from(*p)).coords).collect();
        let (_, s) = umeyama(&pts, &moved, true);
        assert!((s - 2.0).abs() < 1e-9);
    }

    #[test]
    fn a_reset_applies_once_at_the_first_frame_within_20_ms() {
        let mut r = Resets::new(vec![(100_000_000, 'a'), (140_000_000, 'b')]);
        // Frames 33 ms apart: 'a' is within 20 ms of the frame at 83 ms and of the one at 116 ms.
        assert_eq!(r.take_at(50_000_000), None);
        assert_eq!(r.take_at(83_000_000), Some('a'));
        assert_eq!(r.take_at(116_000_000), None, "'a' is not applied twice, 'b' is 24 ms away");
        assert_eq!(r.take_at(149_000_000), Some('b'));
        assert_eq!(r.take_at(182_000_000), None);
        // Two fixes near one frame: the nearer first, the other at the next frame within reach.
        let mut r = Resets::new(vec![(110_000_000, 'x'), (101_000_000, 'y')]);
        assert_eq!(r.take_at(100_000_000), Some('y'));
        assert_eq!(r.take_at(115_000_000), Some('x'));
    }
}
