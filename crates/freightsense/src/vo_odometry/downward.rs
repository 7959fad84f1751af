//! The downward odometer: each frame is flat-field corrected, binned,
//! rectified onto the floor in the robot frame and aligned to the current
//! keyframe from a constant-velocity prediction; the keyframe changes only
//! when the overlap runs low, the turn grows large or the floor leaves a
//! direction to the prior, so a standing robot adds no drift. Every frame
//! says how sure it is: a covariance from the information the frame confirms,
//! carried along the keyframes, and a tracking state judged from the
//! evidence: `ok` when the floor constrains the motion and the motion agrees
//! with what the last frames' velocity allows, `degraded` when either is
//! weak, `lost` when the frame does not align or contradicts the motion
//! prior outright; a lost frame's pose is the prior's prediction, never a
//! jump.

use super::FloatImage;
use super::dense::{self, Pyramid, PyramidShape, Template};
use super::flatfield::FlatField;
use super::matches::{self, Filter};
use super::rectify::Rectifier;
use crate::error::{Error, Result};
use crate::io::rig::Rig;
use image::GrayImage;
use nalgebra::{Isometry2, Matrix3, Vector2, Vector3};

/// How the frame-to-keyframe motion is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Dense direct alignment of the whole textured floor image.
    Dense,
    /// Tracked corner matches, filtered, and a least-squares fit.
    Matches,
}

impl Method {
    /// The name in the JSON output.
    pub fn name(self) -> &'static str {
        match self {
            Method::Dense => "dense",
            Method::Matches => "matches",
        }
    }
}

/// How far a frame's pose can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tracking {
    /// Measured: the floor constrains the motion and it agrees with the motion prior.
    Ok,
    /// Measured, but weakly constrained or at odds with the motion prior: its
    /// stated error covers the disagreement.
    Degraded,
    /// Not measured (no alignment, an unreadable frame, or one contradicting
    /// the prior outright): the pose is the motion prior's prediction.
    Lost,
}

impl Tracking {
    /// The name in the JSON output.
    pub fn name(self) -> &'static str {
        match self {
            Tracking::Ok => "ok",
            Tracking::Degraded => "degraded",
            Tracking::Lost => "lost",
        }
    }
}

/// One standard deviation of a frame's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Uncertainty {
    /// Of the frame's position relative to its keyframe, metres (the larger axis).
    pub step_position_m: f64,
    /// Of the frame's heading relative to its keyframe, radians.
    pub step_yaw_rad: f64,
    /// Of the pose in the odometry frame, accumulated over the keyframes, metres (the larger axis).
    pub position_m: f64,
    /// Of the heading in the odometry frame, radians.
    pub yaw_rad: f64,
}

/// The fastest change of speed the motion prior allows between frames, m/s²
/// (an AGV's emergency stop is under 1 g).
pub const MAX_ACCELERATION_MPS2: f64 = 10.0;
/// The fastest change of turn rate the motion prior allows, rad/s².
pub const MAX_ANGULAR_ACCELERATION_RPS2: f64 = 20.0;
/// How long a lost odometer goes on predicting with the last velocity before it holds the pose, seconds.
const PREDICT_FOR_S: f64 = 0.5;
/// The speed and turn rate a held pose's doubt grows by (an AGV's top speed), m/s and rad/s.
const MAX_SPEED_MPS: f64 = 2.0;
const MAX_TURN_RPS: f64 = std::f64::consts::PI;
/// Frames agreeing with a measured prior before a found-again odometer says `ok`.
const CONFIRM_FRAMES: usize = 3;
/// A step whose information on the position is this much weaker one way
/// than the other (a line with no texture beside it) is `degraded`: the weak
/// direction's σ then rests on the paint's faint marks and the flat field's
/// residue, whose errors the noise model does not know (the textured floor
/// runs' `ok` frames measure 0.04 and more, a plain floor's line under 0.003).
const MIN_ISOTROPY: f64 = 0.01;
/// The prior's least spread, the measurement floor of the prior test: metres, radians.
const PRIOR_FLOOR_M: f64 = 0.3e-3;
const PRIOR_FLOOR_RAD: f64 = 0.05f64 * std::f64::consts::PI / 180.0;
/// A measured step whose 1σ exceeds these is weakly constrained: `degraded`.
const DEGRADED_STEP_M: f64 = 0.5e-3;
const DEGRADED_STEP_RAD: f64 = 0.1f64 * std::f64::consts::PI / 180.0;

/// Settings of the downward odometer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DownwardParams {
    /// The motion estimator.
    pub method: Method,
    /// The match filter (for [`Method::Matches`]).
    pub filter: Filter,
    /// The histogram filter's k (μ ± kσ).
    pub k: f64,
    /// RANSAC's transfer-error threshold, metres.
    pub ransac_threshold_m: f64,
    /// Fewest filtered matches for a motion.
    pub min_matches: usize,
    /// Lowest correlation of an aligned frame with its keyframe; below it the frame is lost.
    pub min_zncc: f64,
    /// Smallest overlap with the keyframe (fraction of its textured pixels); below it the frame is lost.
    pub min_overlap: f64,
    /// A frame whose overlap with the keyframe drops below this becomes the keyframe.
    pub keyframe_overlap: f64,
    /// A frame turned more than this from the keyframe becomes the keyframe, degrees.
    pub keyframe_angle_deg: f64,
}

impl Default for DownwardParams {
    fn default() -> Self {
        DownwardParams {
            method: Method::Dense,
            filter: Filter::Ransac,
            k: 1.0,
            ransac_threshold_m: 0.0006,
            min_matches: 8,
            min_zncc: 0.3,
            min_overlap: 0.25,
            keyframe_overlap: 0.7,
            keyframe_angle_deg: 10.0,
        }
    }
}

/// One frame's odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameEstimate {
    /// The frame's time, ns.
    pub timestamp_ns: u64,
    /// The robot's pose in the odometry frame (the first frame's pose is the origin).
    pub pose: Isometry2<f64>,
    /// Whether the pose was measured.
    pub tracking: Tracking,
    /// Pixels (dense) or matches (matches) that agree with the motion.
    pub inliers: usize,
    /// Matches before filtering (matches method).
    pub matches: Option<usize>,
    /// RMS residual: grey levels (dense) or millimetres (matches).
    pub residual: f64,
    /// Fraction of the keyframe's textured floor seen again.
    pub overlap: f64,
    /// Correlation with the keyframe after alignment.
    pub zncc: f64,
    /// Whether this frame became the keyframe.
    pub keyframe: bool,
    /// How sure the estimate is.
    pub sigma: Uncertainty,
    /// The measured motion's deviation from the motion prior over what the
    /// prior allows (above 1: at odds with it; 0 without a prior, or when
    /// the floor leaves a direction unbounded).
    pub prior_ratio: f64,
    /// How evenly the floor constrains the step's position: the smaller over
    /// the larger eigenvalue of its information (1 for texture in every
    /// direction, near 0 for a single line, which leaves motion along it free).
    pub isotropy: f64,
}

struct Keyframe {
    pose: Isometry2<f64>,
    /// Covariance of `pose` (x, y m, θ rad in the odometry frame).
    cov: Matrix3<f64>,
    pyramid: Pyramid,
    template: Template,
    corners: Vec<[f64; 2]>,
}

/// How many pixels a side the odometer bins: 2 for frames of at least
/// 640×480 (the floor's micro-texture is finer than the optics resolve
/// there, and a quarter of the pixels is four times faster), 1 for frames a
/// camera already binned, which would lose the texture at a second binning.
pub fn odometry_binning(width: u32, height: u32) -> usize {
    if width >= 640 && height >= 480 { 2 } else { 1 }
}

/// The downward odometer's state over a sequence.
pub struct DownwardOdometer {
    params: DownwardParams,
    flat: FlatField,
    rectifier: Rectifier,
    shape: PyramidShape,
    key: Option<Keyframe>,
    /// Last measured pose and its time.
    last: Option<(u64, Isometry2<f64>)>,
    /// Body twist (vx, vy m/s, ω rad/s) of the last measured step.
    twist: Option<[f64; 3]>,
    /// Covariance of the current pose.
    cov: Matrix3<f64>,
    /// When the odometer last measured a pose it trusted (ns), while lost.
    lost_since: Option<u64>,
    /// Consecutive frames at odds with the prior.
    disagreeing: usize,
    /// Measured frames since the odometer was last lost that agreed with a
    /// measured prior (`None` before it was ever lost).
    confirmed: Option<usize>,
    binned: FloatImage,
    rectified: FloatImage,
}

impl DownwardOdometer {
    /// An odometer for the camera of `rig` (with `camera_to_robot`) and its flat-field correction.
    pub fn new(rig: &Rig, flat: FlatField, params: DownwardParams) -> Result<DownwardOdometer> {
        let mount = rig.camera_to_robot.ok_or_else(|| {
            Error::Invalid("the rig has no camera_to_robot; the downward odometer needs the camera's mounting".into())
        })?;
        if flat.size() != (rig.camera.width, rig.camera.height) {
            return Err(Error::Invalid(format!(
                "the dark and flat frames are {}×{} but the rig's camera {}×{}",
                flat.size().0,
                flat.size().1,
                rig.camera.width,
                rig.camera.height
            )));
        }
        let bin = odometry_binning(rig.camera.width, rig.camera.height);
        let rectifier = Rectifier::new(&rig.camera, &mount, bin)?;
        let shape = PyramidShape::new(rectifier.valid(), *rectifier.grid());
        Ok(DownwardOdometer {
            params,
            flat: flat.binned(bin),
            rectifier,
            shape,
            key: None,
            last: None,
            twist: None,
            cov: Matrix3::zeros(),
            lost_since: None,
            disagreeing: 0,
            confirmed: None,
            binned: FloatImage::default(),
            rectified: FloatImage::default(),
        })
    }

    /// The current pose (the origin before the first frame).
    pub fn pose(&self) -> Isometry2<f64> {
        self.last.map_or_else(Isometry2::identity, |l| l.1)
    }

    fn pyramid(&mut self, frame: &GrayImage) -> Result<Pyramid> {
        self.flat.correct_binned(frame, &mut self.binned)?;
        self.rectifier.apply(&self.binned, &mut self.rectified)?;
        // The pyramid keeps the rectified image; the next frame's is written anew.
        Ok(Pyramid::new(std::mem::take(&mut self.rectified), &self.shape))
    }

    fn make_key(&self, pose: Isometry2<f64>, pyramid: Pyramid) -> Keyframe {
        let template = Template::new(&pyramid);
        let corners = if self.params.method == Method::Matches { matches::corners(&pyramid) } else { Vec::new() };
        Keyframe { pose, cov: self.cov, pyramid, template, corners }
    }

    /// The motion from the keyframe to a frame at `timestamp_ns` under the
    /// constant-velocity prior, and whether a measured velocity backs it.
    fn predict(&self, key: &Keyframe, timestamp_ns: u64) -> (Isometry2<f64>, bool) {
        match (self.last, self.twist) {
            (Some((t, pose)), Some(tw)) => {
                let dt = timestamp_ns.saturating_sub(t) as f64 * 1e-9;
                let step = Isometry2::new(Vector2::new(tw[0] * dt, tw[1] * dt), tw[2] * dt);
                (key.pose.inverse() * pose * step, true)
            }
            (Some((_, pose)), None) => (key.pose.inverse() * pose, false),
            _ => (Isometry2::identity(), false),
        }
    }

    /// Processes the next frame, taken at `timestamp_ns`.
    pub fn process(&mut self, timestamp_ns: u64, frame: &GrayImage) -> Result<FrameEstimate> {
        let pyramid = self.pyramid(frame)?;
        let Some(key) = self.key.as_ref() else {
            let pose = self.pose();
            self.key = Some(self.make_key(pose, pyramid));
            self.last = Some((timestamp_ns, pose));
            return Ok(FrameEstimate {
                timestamp_ns,
                pose,
                tracking: Tracking::Ok,
                inliers: 0,
                matches: None,
                residual: 0.0,
                overlap: 1.0,
                zncc: 1.0,
                keyframe: true,
                sigma: Uncertainty::default(),
                prior_ratio: 0.0,
                isotropy: 1.0,
            });
        };
        let (guess, backed) = self.predict(key, timestamp_ns);
        // Lost, the prediction may be far off: the coarse search reaches further.
        let search = match (backed && self.lost_since.is_none(), self.last.is_some()) {
            (true, _) => 3,
            (false, true) => 10,
            _ => 8,
        };
        let estimate = match self.params.method {
            Method::Dense => dense::align(&key.template, &pyramid, &guess, search).map(|a| Step {
                motion: a.motion,
                inliers: a.inliers,
                matches: None,
                residual: a.residual,
                overlap: a.overlap,
                zncc: a.zncc,
                information: a.information,
            }),
            Method::Matches => self.match_step(key, &pyramid, &guess),
        };
        let good = estimate.filter(|e| {
            e.overlap >= self.params.min_overlap
                && e.zncc >= self.params.min_zncc
                && e.motion.translation.vector.iter().all(|v| v.is_finite())
                && e.information.iter().all(|v| v.is_finite())
        });
        let Some(mut step) = good else {
            return Ok(self.lose(timestamp_ns, Some(pyramid), estimate));
        };
        let dt = self.last.map_or(0.0, |(t, _)| timestamp_ns.saturating_sub(t) as f64 * 1e-9);
        // The measurement against the prior: what the prior allows is the
        // change of velocity the AGV can make in dt, plus both steps' noise.
        let measured = step_sigma(&step.motion, &dense::covariance_of(&step.information));
        let innovation = guess.inverse() * step.motion;
        let prior_ratio = if backed {
            let d = &innovation;
            let allow_t = 0.5 * MAX_ACCELERATION_MPS2 * dt * dt + 3.0 * measured.0 + PRIOR_FLOOR_M;
            let allow_r = 0.5 * MAX_ANGULAR_ACCELERATION_RPS2 * dt * dt + 3.0 * measured.1 + PRIOR_FLOOR_RAD;
            (d.translation.vector.norm() / allow_t).max(d.rotation.angle().abs() / allow_r)
        } else {
            0.0
        };
        if prior_ratio > 4.0 && self.disagreeing < 2 {
            // Far from anything the AGV can do: not a measurement of this motion.
            self.disagreeing += 1;
            return Ok(self.lose(timestamp_ns, Some(pyramid), Some(step)));
        }
        let at_odds = prior_ratio > 1.0;
        // Where the floor leaves a direction open (a line on a plain floor
        // constrains nothing along it) the motion prior fills it in.
        let isotropy = isotropy(&step.information);
        let spread = prior_spread(dt, self.twist.filter(|_| backed));
        let spread = (spread.0.max(PRIOR_FLOOR_M), spread.1.max(PRIOR_FLOOR_RAD));
        // A direction with a hundredth of the other's information is not
        // trusted at all (see MIN_ISOTROPY): the prior alone speaks for it.
        let trusted_information =
            if isotropy < MIN_ISOTROPY { without_weakest(&step.information) } else { step.information };
        let (motion, mut covariance) = fuse_with_prior(&step.motion, &trusted_information, &guess, spread);
        let kept = step_sigma(&step.motion, &dense::covariance_of(&trusted_information));
        // Only a direction the floor leaves weaker than `ok` allows is the
        // prior's to lead (a fast camera's floor-level spread is below that).
        let prior_led = kept.0 > spread.0.max(DEGRADED_STEP_M) || kept.1 > spread.1.max(DEGRADED_STEP_RAD);
        step.motion = motion;
        if at_odds {
            // Either the prior or the frame is wrong: the error may be the whole disagreement.
            let (t2, r2) = (innovation.translation.vector.norm_squared(), innovation.rotation.angle().powi(2));
            covariance[(0, 0)] += t2;
            covariance[(1, 1)] += t2;
            covariance[(2, 2)] += r2;
        }
        let key_pose = key.pose;
        let key_cov = key.cov;
        let mut pose = key_pose * step.motion;
        // A composed rotation drifts off the unit circle, and an inverse
        // (a conjugate) of one that has doubles the drift: keep it unit.
        pose.rotation.renormalize();
        self.cov = compose_covariance(&key_pose, &key_cov, &step.motion, &covariance);
        // A frame at odds with the prior does not teach it its velocity,
        // unless the disagreement persists (the AGV really braked or hit something).
        self.disagreeing = if at_odds { self.disagreeing + 1 } else { 0 };
        if !at_odds || self.disagreeing >= 3 {
            if let Some((_, prev)) = self.last.filter(|_| dt > 0.0) {
                let d = prev.inverse() * pose;
                let v = d.translation.vector / dt;
                self.twist = Some([v.x, v.y, d.rotation.angle() / dt]);
            } else {
                self.twist = None;
            }
        }
        self.last = Some((timestamp_ns, pose));
        self.lost_since = None;
        let turn = step.motion.rotation.angle().abs().to_degrees();
        // A prior-led frame is a keyframe, so the prior's doubt adds up frame by frame.
        let new_key = step.overlap < self.params.keyframe_overlap || turn > self.params.keyframe_angle_deg || prior_led;
        if new_key {
            self.key = Some(self.make_key(pose, pyramid));
        }
        let (sp, sr) = step_sigma(&step.motion, &covariance);
        // Found again after being lost, the prior is a prediction: the
        // odometer trusts itself again after a few frames agree with a measured one.
        let trusted = match self.confirmed.as_mut() {
            Some(n) => {
                if backed && !at_odds {
                    *n += 1;
                }
                *n >= CONFIRM_FRAMES
            }
            None => true,
        };
        let weak = measured.0 > DEGRADED_STEP_M || measured.1 > DEGRADED_STEP_RAD || isotropy < MIN_ISOTROPY;
        let tracking = if at_odds || !trusted || weak { Tracking::Degraded } else { Tracking::Ok };
        Ok(FrameEstimate {
            timestamp_ns,
            pose,
            tracking,
            inliers: step.inliers,
            matches: step.matches,
            residual: step.residual,
            overlap: step.overlap,
            zncc: step.zncc,
            keyframe: new_key,
            sigma: self.uncertainty(sp, sr),
            prior_ratio,
            isotropy,
        })
    }

    fn uncertainty(&self, step_position_m: f64, step_yaw_rad: f64) -> Uncertainty {
        Uncertainty {
            step_position_m,
            step_yaw_rad,
            position_m: position_sigma(&self.cov),
            yaw_rad: sigma_of(self.cov[(2, 2)]),
        }
    }

    fn match_step(&self, key: &Keyframe, pyramid: &Pyramid, guess: &Isometry2<f64>) -> Option<Step> {
        let all = matches::track(&key.pyramid, pyramid, &key.corners, guess);
        let bins = (self.rectifier.grid().height / 3).max(1);
        let kept = match self.params.filter {
            Filter::Histogram => matches::histogram_filter(&all, self.params.k, bins),
            Filter::Ransac => matches::ransac_filter(&all, self.params.ransac_threshold_m, 200, 7),
            Filter::None => all.clone(),
        };
        if kept.len() < self.params.min_matches {
            return None;
        }
        let motion = matches::motion_of(&kept)?;
        let rms =
            (kept.iter().map(|m| matches::transfer_error(&motion, m).powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
        // Matches cover the overlap as far as the corners spread over it.
        let overlap = all.len() as f64 / key.corners.len().max(1) as f64;
        let information = matches::motion_covariance(&kept, &motion, rms)
            .try_inverse()
            .filter(|i| i.iter().all(|v| v.is_finite()))
            .unwrap_or_else(Matrix3::zeros);
        Some(Step {
            motion,
            inliers: kept.len(),
            matches: Some(all.len()),
            residual: rms * 1000.0,
            overlap,
            zncc: 1.0,
            information,
        })
    }

    /// A frame that could not be used: the pose is the motion prior's
    /// prediction (the last velocity, for at most [`PREDICT_FOR_S`], then
    /// held), its covariance grown by what the AGV could have done meanwhile;
    /// the next frames align to this one (with `pyramid`, when the frame was
    /// readable), or across the gap to the keyframe before it.
    fn lose(&mut self, timestamp_ns: u64, pyramid: Option<Pyramid>, failed: Option<Step>) -> FrameEstimate {
        let since = *self.lost_since.get_or_insert(self.last.map_or(timestamp_ns, |l| l.0));
        let holding = timestamp_ns.saturating_sub(since) as f64 * 1e-9 > PREDICT_FOR_S;
        if holding {
            self.twist = Some([0.0; 3]);
        }
        let (prev_t, prev) = self.last.unwrap_or((timestamp_ns, Isometry2::identity()));
        let dt = timestamp_ns.saturating_sub(prev_t) as f64 * 1e-9;
        let tw = self.twist.unwrap_or([0.0; 3]);
        let mut pose = prev * Isometry2::new(Vector2::new(tw[0] * dt, tw[1] * dt), tw[2] * dt);
        pose.rotation.renormalize();
        // Unmeasured: the velocity may have changed by the limits' worth, and may be off by a third.
        // Held, the AGV may be anywhere its top speed reaches.
        let (grow_t, grow_r) = prior_spread(dt, (!holding).then_some(tw));
        self.cov += Matrix3::from_diagonal(&nalgebra::Vector3::new(grow_t * grow_t, grow_t * grow_t, grow_r * grow_r));
        let pyramid_given = pyramid.is_some();
        if pyramid_given {
            self.last = Some((timestamp_ns, pose));
        }
        self.confirmed = Some(0);
        if let Some(p) = pyramid {
            self.key = Some(self.make_key(pose, p));
        }
        FrameEstimate {
            timestamp_ns,
            pose,
            tracking: Tracking::Lost,
            inliers: failed.map_or(0, |s| s.inliers),
            matches: failed.and_then(|s| s.matches),
            residual: failed.map_or(f64::NAN, |s| s.residual),
            overlap: failed.map_or(0.0, |s| s.overlap),
            zncc: failed.map_or(0.0, |s| s.zncc),
            keyframe: pyramid_given,
            sigma: self.uncertainty(grow_t, grow_r),
            prior_ratio: 0.0,
            isotropy: failed.map_or(0.0, |s| isotropy(&s.information)),
        }
    }

    /// A frame that could not be read: reported lost at its time with the
    /// pose held; the next frame is aligned to the keyframe from before the
    /// gap, with the prediction spanning it.
    pub fn skip(&mut self, timestamp_ns: u64) -> FrameEstimate {
        self.lose(timestamp_ns, None, None)
    }

    /// Sets the current pose (a tag's absolute fix), keeping the keyframe's
    /// place relative to the robot so the next frames go on from there.
    pub fn reset(&mut self, pose: Isometry2<f64>) {
        let current = self.pose();
        // A fix from a tag is as good as the tag: the odometry's accumulated doubt starts again.
        self.cov = Matrix3::zeros();
        if let Some(k) = self.key.as_mut() {
            k.cov = Matrix3::zeros();
            k.pose = pose * current.inverse() * k.pose;
            k.pose.rotation.renormalize();
        }
        let t = self.last.map_or(0, |l| l.0);
        self.last = Some((t, pose));
    }
}

/// How far the motion over `dt` may depart from the constant-velocity
/// prediction of `twist` (x, y m/s, ω rad/s), 1σ: the velocity may change by
/// the limits' worth and be off by a third; without a measured velocity
/// (none, or held) the AGV may be anywhere its top speed reaches. Metres
/// and radians.
fn prior_spread(dt: f64, twist: Option<[f64; 3]>) -> (f64, f64) {
    match twist {
        Some(tw) => (
            0.5 * MAX_ACCELERATION_MPS2 * dt * dt + 0.3 * tw[0].hypot(tw[1]) * dt,
            0.5 * MAX_ANGULAR_ACCELERATION_RPS2 * dt * dt + 0.3 * tw[2].abs() * dt,
        ),
        None => (MAX_SPEED_MPS * dt, MAX_TURN_RPS * dt),
    }
}

/// `information` without any of it along the position's weakest direction
/// (the line's, on a plain floor), its couplings to the other two included.
fn without_weakest(information: &Matrix3<f64>) -> Matrix3<f64> {
    let e = information.fixed_view::<2, 2>(0, 0).into_owned().symmetric_eigen();
    let k = if e.eigenvalues[0] <= e.eigenvalues[1] { 0 } else { 1 };
    let u = Vector3::new(e.eigenvectors[(0, k)], e.eigenvectors[(1, k)], 0.0);
    let p = Matrix3::identity() - u * u.transpose();
    p * information * p
}

/// The step `motion` (information `information`, a perturbation on its
/// left) fused with the prior's prediction `guess`, whose 1σ is `spread`
/// (metres, radians):
/// where the floor constrains the motion the prior weighs nothing, where it
/// does not the motion and its covariance are the prior's. The fused motion
/// and its covariance, always bounded.
fn fuse_with_prior(
    motion: &Isometry2<f64>,
    information: &Matrix3<f64>,
    guess: &Isometry2<f64>,
    spread: (f64, f64),
) -> (Isometry2<f64>, Matrix3<f64>) {
    let (st, sr) = spread;
    let prior = Matrix3::from_diagonal(&Vector3::new(1.0 / (st * st), 1.0 / (st * st), 1.0 / (sr * sr)));
    // The prediction as a perturbation on the measured motion's left.
    let d = guess * motion.inverse();
    let towards = Vector3::new(d.translation.x, d.translation.y, d.rotation.angle());
    // A positive prior on a positive semi-definite information: invertible.
    let covariance =
        (information + prior).try_inverse().unwrap_or_else(|| prior.map(|v| if v > 0.0 { 1.0 / v } else { 0.0 }));
    let e = covariance * (prior * towards);
    let mut fused = Isometry2::new(Vector2::new(e.x, e.y), e.z) * motion;
    fused.rotation.renormalize();
    (fused, covariance)
}

#[derive(Debug, Clone, Copy)]
struct Step {
    motion: Isometry2<f64>,
    inliers: usize,
    matches: Option<usize>,
    residual: f64,
    overlap: f64,
    zncc: f64,
    /// Of `motion`, a perturbation on its left (see [`dense::Alignment::information`]).
    information: Matrix3<f64>,
}

/// 1σ of a step's position (larger axis, metres) and heading (radians), from
/// the covariance of a perturbation on the motion's left.
fn step_sigma(motion: &Isometry2<f64>, cov: &Matrix3<f64>) -> (f64, f64) {
    // An unbounded direction (infinite variance) would turn into NaN below.
    if !cov.iter().all(|v| v.is_finite()) {
        return (f64::INFINITY, f64::INFINITY);
    }
    let t = motion.translation.vector;
    let a = nalgebra::Matrix2x3::new(1.0, 0.0, -t.y, 0.0, 1.0, t.x);
    (largest_sigma(&(a * cov * a.transpose())), sigma_of(cov[(2, 2)]))
}

/// The eigenvalues of a symmetric 2×2 matrix, smaller first.
fn eigenvalues(c: &nalgebra::Matrix2<f64>) -> (f64, f64) {
    let (m, d) = (0.5 * (c[(0, 0)] + c[(1, 1)]), 0.5 * (c[(0, 0)] - c[(1, 1)]));
    let r = (d * d + c[(0, 1)] * c[(1, 0)]).max(0.0).sqrt();
    (m - r, m + r)
}

/// The square root of the larger eigenvalue of a 2×2 covariance.
fn largest_sigma(c: &nalgebra::Matrix2<f64>) -> f64 {
    sigma_of(eigenvalues(c).1)
}

/// The square root of a variance, clamped at 0, and unbounded for a NaN
/// (`f64::max` would turn a NaN into 0: a σ of nothing, which reads as `ok`).
fn sigma_of(variance: f64) -> f64 {
    if variance.is_nan() { f64::INFINITY } else { variance.max(0.0).sqrt() }
}

/// The smaller over the larger eigenvalue of the information on the step's
/// position with its heading held (the information's position block): how
/// evenly the floor's texture constrains the position, not the coupling of
/// position and heading that the camera's lever arm adds.
fn isotropy(information: &Matrix3<f64>) -> f64 {
    let (lo, hi) = eigenvalues(&information.fixed_view::<2, 2>(0, 0).into_owned());
    if hi > 0.0 && hi.is_finite() { (lo / hi).max(0.0) } else { 0.0 }
}

/// 1σ of a pose covariance's position, larger axis, metres.
fn position_sigma(cov: &Matrix3<f64>) -> f64 {
    largest_sigma(&cov.fixed_view::<2, 2>(0, 0).into_owned())
}

/// The covariance of `key · motion` in the odometry frame from the key's
/// (odometry frame) and the motion's (a perturbation on its left, key frame).
fn compose_covariance(
    key: &Isometry2<f64>,
    key_cov: &Matrix3<f64>,
    motion: &Isometry2<f64>,
    motion_cov: &Matrix3<f64>,
) -> Matrix3<f64> {
    let r = key.rotation.to_rotation_matrix();
    let g = r * motion.translation.vector;
    let a = Matrix3::new(1.0, 0.0, -g.y, 0.0, 1.0, g.x, 0.0, 0.0, 1.0);
    let m = r.matrix();
    let b = Matrix3::new(m[(0, 0)], m[(0, 1)], -g.y, m[(1, 0)], m[(1, 1)], g.x, 0.0, 0.0, 1.0);
    a * key_cov * a.transpose() + b * motion_cov * b.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_prior_fills_only_the_direction_the_floor_leaves_open() {
        // The floor fixes y and the heading to 10 µm / 0.001°, x not at all (a line along x).
        let info = Matrix3::from_diagonal(&Vector3::new(0.0, 1e10, 1e10));
        let measured = Isometry2::new(Vector2::new(0.030, 0.002), 0.001);
        let guess = Isometry2::new(Vector2::new(0.010, 0.004), 0.003);
        let (fused, cov) = fuse_with_prior(&measured, &info, &guess, (0.005, 0.01));
        // The prior's 0.002 rad more turn moves its x by 0.002 × y = 4 µm in the measured heading.
        assert!((fused.translation.x - 0.010).abs() < 1e-5, "x is the prior's: {fused}");
        assert!((fused.translation.y - 0.002).abs() < 1e-6, "y stays measured: {fused}");
        assert!((fused.rotation.angle() - 0.001).abs() < 1e-6, "the heading stays measured: {fused}");
        assert!((cov[(0, 0)].sqrt() - 0.005).abs() < 1e-6, "x's σ is the prior's: {cov}");
        assert!(cov[(1, 1)].sqrt() < 2e-5, "y's σ is the floor's: {cov}");
    }

    #[test]
    fn the_weakest_position_direction_is_taken_out_with_its_couplings() {
        // Strong across (y) and in heading, weak along x, coupled to the heading.
        let info = Matrix3::new(1e4, 0.0, 3e3, 0.0, 1e8, 0.0, 3e3, 0.0, 1e8);
        let kept = without_weakest(&info);
        assert!(kept.column(0).norm() < 1e-6 && kept.row(0).norm() < 1e-6, "{kept}");
        assert_eq!(kept[(1, 1)], 1e8);
        assert_eq!(kept[(2, 2)], 1e8);
    }

    #[test]
    fn an_unbounded_step_has_an_unbounded_sigma_not_nan() {
        let (p, r) =
            step_sigma(&Isometry2::new(Vector2::new(0.01, 0.0), 0.0), &Matrix3::from_diagonal_element(f64::INFINITY));
        assert!(p.is_infinite() && r.is_infinite(), "{p} {r}");
        // A NaN variance is no bound either, not a σ of 0 (which reads as `ok`).
        assert!(sigma_of(f64::NAN).is_infinite());
        assert_eq!(sigma_of(-1e-30), 0.0);
        assert_eq!(isotropy(&Matrix3::from_diagonal(&Vector3::new(0.0, 1.0, 1.0))), 0.0);
        assert!((isotropy(&Matrix3::from_diagonal(&Vector3::new(2.0, 4.0, 1e-3))) - 0.5).abs() < 1e-12);
    }
}
