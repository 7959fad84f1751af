//! The downward odometer: each frame is flat-field corrected, binned,
//! rectified onto the floor in the robot frame and aligned to the current
//! keyframe from a constant-velocity prediction; the keyframe changes only
//! when the overlap runs low, so a standing robot adds no drift. A frame that
//! does not align is flagged lost and the pose is held, never jumped.

use super::FloatImage;
use super::dense::{self, Pyramid, PyramidShape, Template};
use super::flatfield::FlatField;
use super::matches::{self, Filter};
use super::rectify::Rectifier;
use crate::error::{Error, Result};
use crate::rig::Rig;
use image::GrayImage;
use nalgebra::{Isometry2, Vector2};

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

/// Whether a frame's pose comes from a good alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tracking {
    /// Aligned; the pose is measured.
    Ok,
    /// Not aligned (or unreadable): the pose is held at the last good one.
    Lost,
}

impl Tracking {
    /// The name in the JSON output.
    pub fn name(self) -> &'static str {
        match self {
            Tracking::Ok => "ok",
            Tracking::Lost => "lost",
        }
    }
}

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
}

struct Keyframe {
    pose: Isometry2<f64>,
    pyramid: Pyramid,
    template: Template,
    corners: Vec<[f64; 2]>,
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
        let rectifier = Rectifier::new(&rig.camera, &mount, 2)?;
        let shape = PyramidShape::new(rectifier.valid(), *rectifier.grid());
        Ok(DownwardOdometer {
            params,
            flat,
            rectifier,
            shape,
            key: None,
            last: None,
            twist: None,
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
        Keyframe { pose, pyramid, template, corners }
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
            });
        };
        let (guess, search) = match (self.last, self.twist) {
            (Some((t, pose)), Some(tw)) => {
                let dt = timestamp_ns.saturating_sub(t) as f64 * 1e-9;
                let step = Isometry2::new(Vector2::new(tw[0] * dt, tw[1] * dt), tw[2] * dt);
                (key.pose.inverse() * pose * step, 3)
            }
            (Some((_, pose)), None) => (key.pose.inverse() * pose, 10),
            _ => (Isometry2::identity(), 8),
        };
        let estimate = match self.params.method {
            Method::Dense => dense::align(&key.template, &pyramid, &guess, search).map(|a| Step {
                motion: a.motion,
                inliers: a.inliers,
                matches: None,
                residual: a.residual,
                overlap: a.overlap,
                zncc: a.zncc,
            }),
            Method::Matches => self.match_step(key, &pyramid, &guess),
        };
        let good = estimate.filter(|e| {
            e.overlap >= self.params.min_overlap
                && e.zncc >= self.params.min_zncc
                && e.motion.translation.vector.iter().all(|v| v.is_finite())
        });
        let Some(step) = good else {
            return Ok(self.lose(timestamp_ns, Some(pyramid), estimate));
        };
        let key_pose = key.pose;
        let mut pose = key_pose * step.motion;
        // A composed rotation drifts off the unit circle, and an inverse
        // (a conjugate) of one that has doubles the drift: keep it unit.
        pose.rotation.renormalize();
        if let Some((t, prev)) = self.last {
            let dt = timestamp_ns.saturating_sub(t) as f64 * 1e-9;
            if dt > 0.0 {
                let d = prev.inverse() * pose;
                let v = d.translation.vector / dt;
                self.twist = Some([v.x, v.y, d.rotation.angle() / dt]);
            } else {
                self.twist = None;
            }
        }
        self.last = Some((timestamp_ns, pose));
        let turn = step.motion.rotation.angle().abs().to_degrees();
        let new_key = step.overlap < self.params.keyframe_overlap || turn > self.params.keyframe_angle_deg;
        if new_key {
            self.key = Some(self.make_key(pose, pyramid));
        }
        Ok(FrameEstimate {
            timestamp_ns,
            pose,
            tracking: Tracking::Ok,
            inliers: step.inliers,
            matches: step.matches,
            residual: step.residual,
            overlap: step.overlap,
            zncc: step.zncc,
            keyframe: new_key,
        })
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
        Some(Step { motion, inliers: kept.len(), matches: Some(all.len()), residual: rms * 1000.0, overlap, zncc: 1.0 })
    }

    /// A frame that could not be used: the pose is held, the next good frame
    /// starts a new keyframe (with `pyramid`, when the frame was readable).
    fn lose(&mut self, timestamp_ns: u64, pyramid: Option<Pyramid>, failed: Option<Step>) -> FrameEstimate {
        let pose = self.pose();
        let pyramid_given = pyramid.is_some();
        // The last velocity stays the best guess for finding the floor
        // again, from this frame on: it is the new keyframe, at the held pose.
        if let Some(p) = pyramid {
            self.key = Some(self.make_key(pose, p));
            self.last = Some((timestamp_ns, pose));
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
        if let Some(k) = self.key.as_mut() {
            k.pose = pose * current.inverse() * k.pose;
            k.pose.rotation.renormalize();
        }
        let t = self.last.map_or(0, |l| l.0);
        self.last = Some((t, pose));
    }
}

#[derive(Debug, Clone, Copy)]
struct Step {
    motion: Isometry2<f64>,
    inliers: usize,
    matches: Option<usize>,
    residual: f64,
    overlap: f64,
    zncc: f64,
}
