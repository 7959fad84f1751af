//! The forward RGB-D odometer: FAST-9 corners with BRIEF descriptors on the
//! colour image, lifted to 3D by the registered depth where it is valid,
//! matched to the keyframe (mutual best Hamming with a ratio test), a
//! RANSAC rigid 3D estimate (Kabsch on three matches, scored by reprojection
//! in the frame), refined by Levenberg–Marquardt on the reprojection error.
//! The keyframe changes only when too few of its points are seen again, so a
//! standing robot adds no drift.

use super::Tracking;
use super::rgbd::{RgbdAligner, RgbdAlignment, RgbdParams, RgbdPyramid, RgbdReference};
use super::trajectory::umeyama;
use crate::camera::CameraModel;
use crate::depth::DepthImage;
use crate::error::{Error, Result};
use crate::io::rig::Rig;
use image::GrayImage;
use imageproc::binary_descriptors::BinaryDescriptor;
use imageproc::binary_descriptors::brief::{BriefDescriptor, TestPair, brief};
use imageproc::point::Point;
use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{RngExt, SeedableRng};

/// Settings of the forward odometer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardParams {
    /// FAST-9 threshold, grey levels.
    pub fast_threshold: u8,
    /// Corners kept per frame (the strongest, one per 16 px cell).
    pub max_features: usize,
    /// Largest Hamming distance of a match (of 256 bits).
    pub max_hamming: u32,
    /// RANSAC hypotheses.
    pub ransac_iterations: usize,
    /// Reprojection error of an inlier, pixels.
    pub inlier_px: f64,
    /// Fewest inliers for a motion; fewer and the frame is lost.
    pub min_inliers: usize,
    /// Depth range trusted, metres.
    pub depth_range_m: (f64, f64),
    /// A frame seeing fewer than this fraction of the keyframe's points becomes the keyframe.
    pub keyframe_fraction: f64,
}

impl Default for ForwardParams {
    fn default() -> Self {
        ForwardParams {
            fast_threshold: 20,
            max_features: 700,
            max_hamming: 60,
            ransac_iterations: 200,
            inlier_px: 2.0,
            min_inliers: 15,
            depth_range_m: (0.3, 6.0),
            keyframe_fraction: 0.45,
        }
    }
}

/// One frame's forward odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForwardEstimate {
    /// The frame's time, ns.
    pub timestamp_ns: u64,
    /// The robot's pose in the odometry frame (the first frame's robot frame is the origin).
    pub pose: Isometry3<f64>,
    /// Whether the pose was measured.
    pub tracking: Tracking,
    /// What measured it.
    pub method: ForwardMethod,
    /// Matches consistent with the motion.
    pub inliers: usize,
    /// Matches to the keyframe.
    pub matches: usize,
    /// RMS reprojection error of the inliers, pixels.
    pub residual_px: f64,
    /// Whether this frame became the keyframe.
    pub keyframe: bool,
    /// 1σ of the camera's motion from its keyframe; `None` without a dense alignment.
    pub sigma: Option<StepUncertainty>,
}

/// 1σ of a forward frame's camera motion relative to its keyframe (the larger axis of each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepUncertainty {
    /// Of the rotation, radians.
    pub rotation_rad: f64,
    /// Of the translation, metres.
    pub position_m: f64,
}

impl StepUncertainty {
    /// From the dense alignment's covariance (rotation vector, translation),
    /// inflated for the pixels' correlated noise, and widened to cover how
    /// far the alignment moved from `other` (the prediction) when nothing
    /// else confirmed it.
    fn of(d: &RgbdAlignment, other: Option<&Isometry3<f64>>) -> StepUncertainty {
        let largest =
            |m: nalgebra::Matrix3<f64>| (m.symmetric_eigenvalues().max().max(0.0) * CORRELATION_INFLATION).sqrt();
        let mut s = StepUncertainty {
            rotation_rad: largest(d.covariance.fixed_view::<3, 3>(0, 0).into_owned()),
            position_m: largest(d.covariance.fixed_view::<3, 3>(3, 3).into_owned()),
        };
        if let Some(o) = other {
            let off = o.inverse() * d.motion;
            s.rotation_rad = s.rotation_rad.hypot(off.rotation.angle());
            s.position_m = s.position_m.hypot(off.translation.vector.norm());
        }
        s
    }
}

/// What measured a forward frame's motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ForwardMethod {
    /// The feature matches' RANSAC and Levenberg–Marquardt fit.
    Features,
    /// The dense photometric (and depth) alignment, started from the features' fit or the prediction.
    Dense,
    /// Nothing: the constant-velocity prediction (the frame is lost).
    Prediction,
}

impl ForwardMethod {
    /// The name in the JSON output.
    pub fn name(self) -> &'static str {
        match self {
            ForwardMethod::Features => "features",
            ForwardMethod::Dense => "dense",
            ForwardMethod::Prediction => "prediction",
        }
    }
}

struct Feature {
    /// Pixel position (integer, the corner's).
    pixel: [u32; 2],
    descriptor: BriefDescriptor,
    /// Camera-frame point where the depth is valid.
    point: Option<Point3<f64>>,
}

struct ForwardKeyframe {
    /// Camera pose in the odometry frame.
    camera_pose: Isometry3<f64>,
    grey: GrayImage,
    features: Vec<Feature>,
    with_depth: usize,
    /// Its pixels for the dense alignment.
    reference: RgbdReference,
    /// Whether its depth was taken with its colour (see `depth_synced`).
    depth_synced: bool,
}

/// The forward odometer's state over a sequence.
pub struct ForwardOdometer {
    params: ForwardParams,
    camera: CameraModel,
    camera_to_robot: Isometry3<f64>,
    pairs: Vec<TestPair>,
    aligner: RgbdAligner,
    key: Option<ForwardKeyframe>,
    /// Last camera pose and the motion of the last step (cur ← prev, camera frames).
    last: Option<Isometry3<f64>>,
    step: Isometry3<f64>,
    /// Consecutive frames predicted rather than measured (lost or unreadable).
    unmeasured: usize,
    /// Whether the last frame was lost (not merely unreadable): the next
    /// measurement is then against a predicted keyframe, and not `ok`.
    recovering: bool,
    /// The last frame's time, ns.
    last_time_ns: Option<u64>,
}

/// Fewest inliers for a `degraded` measurement (below `min_inliers`), when it
/// also agrees with the constant-velocity prediction.
const DEGRADED_MIN_INLIERS: usize = 6;
/// How far a weak measurement may stray from the prediction and still count: radians, metres.
const DEGRADED_AGREE: (f64, f64) = (0.09, 0.08);
/// Frames a lost odometer goes on at the last velocity before it holds the pose (0.5 s at 30 fps).
const PREDICT_FRAMES: usize = 15;
/// The dense alignment's covariance is that of independent pixels; neighbours'
/// noise is correlated (blur, demosaicing, the pyramid's averaging), so its
/// variances are scaled by this (chosen on room runs 1 and 2).
const CORRELATION_INFLATION: f64 = 16.0;
/// Fewest of the keyframe's dense pixels that must land in the frame for the dense alignment to count.
const MIN_OVERLAP: f64 = 0.5;
/// How far the dense alignment may move from its start and still count: radians, metres (further is another minimum).
const DENSE_AGREE: (f64, f64) = (0.05, 0.05);
/// The keyframe is replaced when fewer of its dense pixels land in the frame than this.
const KEY_OVERLAP: f64 = 0.85;
/// The keyframe is replaced when the camera has turned this far from it, radians (8°).
const KEY_ROTATION_RAD: f64 = 0.14;
/// Motion between a colour frame and its depth frame under which the depth term is used: radians (0.1°), metres.
const SYNC_ROTATION_RAD: f64 = 0.0017;
/// See [`SYNC_ROTATION_RAD`].
const SYNC_TRANSLATION_M: f64 = 0.002;

impl ForwardOdometer {
    /// An odometer for the colour camera of `rig` (depth registered to it, `camera_to_robot` known).
    pub fn new(rig: &Rig, params: ForwardParams) -> Result<ForwardOdometer> {
        let camera_to_robot = rig.camera_to_robot.ok_or_else(|| {
            Error::Invalid("the rig has no camera_to_robot; the robot's pose needs the camera's mounting".into())
        })?;
        Ok(ForwardOdometer {
            params,
            camera: rig.camera,
            camera_to_robot,
            pairs: test_pairs(0xB41E),
            aligner: RgbdAligner::new(&rig.camera, RgbdParams::default()),
            key: None,
            last: None,
            step: Isometry3::identity(),
            unmeasured: 0,
            recovering: false,
            last_time_ns: None,
        })
    }

    fn make_key(
        &self,
        camera_pose: Isometry3<f64>,
        grey: &GrayImage,
        features: Vec<Feature>,
        pyramid: &RgbdPyramid,
        depth_synced: bool,
    ) -> ForwardKeyframe {
        let with_depth = features.iter().filter(|f| f.point.is_some()).count();
        let reference = self.aligner.reference(pyramid);
        ForwardKeyframe { camera_pose, grey: grey.clone(), features, with_depth, reference, depth_synced }
    }

    fn robot_pose(&self, camera_pose: &Isometry3<f64>) -> Isometry3<f64> {
        // The odometry frame is the first frame's robot frame: camera pose
        // C at the start, so robot = camera_pose · C⁻¹ expressed from there.
        self.camera_to_robot * camera_pose * self.camera_to_robot.inverse()
    }

    fn features(&mut self, grey: &GrayImage, depth: &DepthImage) -> Result<Vec<Feature>> {
        let (w, h) = grey.dimensions();
        let cell = 16u32;
        let corners = imageproc::corners::corners_fast9(grey, self.params.fast_threshold);
        // One corner per cell (the strongest), away from the BRIEF patch border.
        let (cw, ch) = (w.div_ceil(cell), h.div_ceil(cell));
        let mut best: Vec<Option<imageproc::corners::Corner>> = vec![None; (cw * ch) as usize];
        for c in corners {
            if c.x < 18 || c.y < 18 || c.x + 18 >= w || c.y + 18 >= h {
                continue;
            }
            let i = ((c.y / cell) * cw + c.x / cell) as usize;
            if best[i].is_none_or(|b| c.score > b.score) {
                best[i] = Some(c);
            }
        }
        let mut kept: Vec<_> = best.into_iter().flatten().collect();
        kept.sort_by(|a, b| b.score.total_cmp(&a.score));
        kept.truncate(self.params.max_features);
        let points: Vec<Point<u32>> = kept.iter().map(|c| Point::new(c.x, c.y)).collect();
        if points.is_empty() {
            return Ok(Vec::new());
        }
        let (descriptors, _) =
            brief(grey, &points, 256, Some(&self.pairs)).map_err(|e| Error::Invalid(format!("BRIEF: {e}")))?;
        let (lo, hi) = self.params.depth_range_m;
        Ok(descriptors
            .into_iter()
            .map(|d| {
                let p = d.position();
                let (x, y) = self.camera.pixel_to_normalized(p.x as f64, p.y as f64);
                let point = valid_depth(depth, p.x, p.y, lo, hi).map(|z| Point3::new(x * z, y * z, z));
                Feature { pixel: [p.x, p.y], descriptor: d, point }
            })
            .collect())
    }

    /// Processes the next frame: its grey image at `timestamp_ns` and the
    /// registered depth taken at `depth_timestamp_ns`.
    pub fn process(
        &mut self,
        timestamp_ns: u64,
        grey: &GrayImage,
        depth: &DepthImage,
        depth_timestamp_ns: u64,
    ) -> Result<ForwardEstimate> {
        let (w, h) = (self.camera.width, self.camera.height);
        if grey.dimensions() != (w, h) || (depth.width, depth.height) != (w, h) {
            return Err(Error::Invalid(format!(
                "the colour frame is {}×{} and the depth {}×{}, the rig's camera {w}×{h}",
                grey.width(),
                grey.height(),
                depth.width,
                depth.height
            )));
        }
        let features = self.features(grey, depth)?;
        let pyramid = self.aligner.pyramid(grey, depth);
        let depth_synced = self.depth_synced(timestamp_ns, depth_timestamp_ns);
        self.last_time_ns = Some(timestamp_ns);
        let Some(key) = &self.key else {
            let pose = self.last.unwrap_or_else(Isometry3::identity);
            self.last = Some(pose);
            self.key = Some(self.make_key(pose, grey, features, &pyramid, depth_synced));
            return Ok(ForwardEstimate {
                timestamp_ns,
                pose: self.robot_pose(&pose),
                tracking: Tracking::Ok,
                method: ForwardMethod::Features,
                inliers: 0,
                matches: 0,
                residual_px: 0.0,
                keyframe: true,
                sigma: Some(StepUncertainty { rotation_rad: 0.0, position_m: 0.0 }),
            });
        };
        let last = self.last.expect("a keyframe implies a last pose");
        // Predicted key → frame motion (p_frame = t · p_key), constant velocity.
        let predicted = self.step * last.inverse() * key.camera_pose;
        let pairs = match_features(&key.features, &features, self.params.max_hamming);
        // Corners sit on whole pixels; each match's position in the frame is
        // refined to a fraction of one by aligning the keyframe's patch.
        let (mut obs, mut both) = (Vec::new(), Vec::new());
        for &(k, c) in &pairs {
            let Some(kp) = key.features[k].point else { continue };
            let Some(p) = subpixel(&key.grey, key.features[k].pixel, grey, features[c].pixel) else { continue };
            let (x, y) = self.camera.pixel_to_normalized(p[0], p[1]);
            obs.push((kp, [x, y]));
            if let Some(fp) = features[c].point {
                both.push((kp, fp));
            }
        }
        let fit = self.fit(&obs, &both, &predicted);
        let within = |a: &Isometry3<f64>, b: &Isometry3<f64>, (rad, m): (f64, f64)| {
            let d = a.inverse() * b;
            d.rotation.angle() <= rad && d.translation.vector.norm() <= m
        };
        // A fit on few inliers is kept, as degraded, only where it agrees with the prediction.
        let measured = fit.filter(|f| {
            f.1 >= self.params.min_inliers
                || (f.1 >= DEGRADED_MIN_INLIERS && !self.recovering && within(&predicted, &f.0, DEGRADED_AGREE))
        });
        let strong = measured.is_some_and(|f| f.1 >= self.params.min_inliers) && !self.recovering;
        // The dense alignment starts from the features' motion, or the
        // prediction, and uses the depth term only where the depth was taken
        // with the colour (or the camera moved too little between them to matter).
        let guess = measured.map_or(predicted, |m| m.0);
        let dense = self
            .aligner
            .align(&key.reference, &pyramid, &guess, depth_synced && key.depth_synced)
            .filter(|d| d.overlap >= MIN_OVERLAP);
        // Strong features check the dense alignment (far from them it found
        // another minimum); weak ones, or none, leave it to the prior.
        let aligned = dense.is_some();
        let dense = dense.filter(|d| {
            if strong { within(&guess, &d.motion, DENSE_AGREE) } else { within(&predicted, &d.motion, DEGRADED_AGREE) }
        });
        let (inliers, residual_px) = fit.map_or((0, f64::NAN), |f| (f.1, f.2));
        let (motion, tracking, method, sigma) = match (measured, dense) {
            // Two independent measurements agree: the dense one is the finer.
            (Some(_), Some(d)) if strong => {
                (d.motion, Tracking::Ok, ForwardMethod::Dense, Some(StepUncertainty::of(&d, None)))
            }
            // Strong features the dense alignment contradicts, or weak ones: degraded.
            (Some(m), None) => {
                let tracking = if strong && !aligned { Tracking::Ok } else { Tracking::Degraded };
                (m.0, tracking, ForwardMethod::Features, None)
            }
            // Features too few or blurred: the dense alignment alone, within
            // the prior's reach; its stated error covers the prior's disagreement.
            (_, Some(d)) => {
                (d.motion, Tracking::Degraded, ForwardMethod::Dense, Some(StepUncertainty::of(&d, Some(&predicted))))
            }
            _ => {
                // Not measured: the motion goes on at the last velocity for a
                // while (a blurred turn keeps turning), then the pose is held.
                let pose = self.predict(last);
                self.recovering = true;
                self.key = Some(self.make_key(pose, grey, features, &pyramid, depth_synced));
                return Ok(ForwardEstimate {
                    timestamp_ns,
                    pose: self.robot_pose(&pose),
                    tracking: Tracking::Lost,
                    method: ForwardMethod::Prediction,
                    inliers,
                    matches: pairs.len(),
                    residual_px,
                    keyframe: true,
                    sigma: None,
                });
            }
        };
        self.unmeasured = 0;
        self.recovering = false;
        let mut camera_pose = key.camera_pose * motion.inverse();
        camera_pose.rotation.renormalize();
        // The last step, as the prediction above composes it: p_this = step · p_last.
        self.step = camera_pose.inverse() * last;
        self.last = Some(camera_pose);
        // The keyframe stays while the dense alignment sees most of it (a
        // standing robot adds no drift); features alone keep it while enough
        // of its points are found again.
        let new_key = match dense {
            Some(d) => d.overlap < KEY_OVERLAP || motion.rotation.angle() > KEY_ROTATION_RAD,
            None => (inliers as f64) < self.params.keyframe_fraction * key.with_depth as f64,
        };
        if new_key {
            self.key = Some(self.make_key(camera_pose, grey, features, &pyramid, depth_synced));
        }
        Ok(ForwardEstimate {
            timestamp_ns,
            pose: self.robot_pose(&camera_pose),
            tracking,
            method,
            inliers,
            matches: pairs.len(),
            residual_px,
            keyframe: new_key,
            sigma,
        })
    }

    /// The next pose at the last velocity from `last` (held after
    /// `PREDICT_FRAMES` predicted frames), made the last pose.
    fn predict(&mut self, last: Isometry3<f64>) -> Isometry3<f64> {
        self.unmeasured += 1;
        if self.unmeasured > PREDICT_FRAMES {
            self.step = Isometry3::identity();
        }
        let mut pose = last * self.step.inverse();
        pose.rotation.renormalize();
        self.last = Some(pose);
        pose
    }

    /// Whether a depth frame taken at `depth_ns` for the colour frame at
    /// `colour_ns` shows the same scene: the camera's motion between the two,
    /// at the last step's speed, under 0.1° and 2 mm.
    fn depth_synced(&self, colour_ns: u64, depth_ns: u64) -> bool {
        let offset_s = colour_ns.abs_diff(depth_ns) as f64 * 1e-9;
        let Some(frame_s) = self.last_time_ns.map(|t| colour_ns.saturating_sub(t) as f64 * 1e-9).filter(|&s| s > 0.0)
        else {
            // No speed known yet: only a depth frame within a millisecond counts.
            return offset_s <= 1e-3;
        };
        let share = offset_s / frame_s;
        self.step.rotation.angle() * share <= SYNC_ROTATION_RAD
            && self.step.translation.vector.norm() * share <= SYNC_TRANSLATION_M
    }

    /// RANSAC over three-point Kabsch hypotheses, then LM on the inliers:
    /// the motion `p_frame = t · p_key`, its inlier count and RMS error (px).
    /// The current robot pose.
    pub fn pose(&self) -> Isometry3<f64> {
        self.robot_pose(&self.last.unwrap_or_else(Isometry3::identity))
    }

    /// A frame that could not be read: lost, its pose the constant-velocity
    /// prediction (held after 0.5 s); the next frame is matched to the
    /// keyframe from before the gap.
    pub fn skip(&mut self, timestamp_ns: u64) -> ForwardEstimate {
        if let Some(last) = self.last {
            self.predict(last);
            self.last_time_ns = Some(timestamp_ns);
        }
        ForwardEstimate {
            timestamp_ns,
            pose: self.pose(),
            tracking: Tracking::Lost,
            method: ForwardMethod::Prediction,
            inliers: 0,
            matches: 0,
            residual_px: f64::NAN,
            keyframe: false,
            sigma: None,
        }
    }

    /// Sets the robot's pose (a tag's absolute fix), keeping the keyframe's
    /// place relative to the camera.
    pub fn reset(&mut self, robot_pose: Isometry3<f64>) {
        let c = self.camera_to_robot;
        let camera = c.inverse() * robot_pose * c;
        let last = self.last.unwrap_or_else(Isometry3::identity);
        if let Some(k) = self.key.as_mut() {
            k.camera_pose = camera * last.inverse() * k.camera_pose;
        }
        self.last = Some(camera);
    }

    /// RANSAC over three-point Kabsch hypotheses (from `both`, keyframe and
    /// frame points), scored and then refined by LM on the reprojection of
    /// the keyframe points `obs` into the frame: the motion `p_frame = t ·
    /// p_key`, its inlier count and RMS error (px).
    fn fit(
        &self,
        obs: &[(Point3<f64>, [f64; 2])],
        both: &[(Point3<f64>, Point3<f64>)],
        predicted: &Isometry3<f64>,
    ) -> Option<(Isometry3<f64>, usize, f64)> {
        let f = self.camera.fx.max(self.camera.fy);
        let thr = self.params.inlier_px / f;
        if obs.len() < 3 {
            return None;
        }
        let inliers_of = |t: &Isometry3<f64>| -> Vec<usize> {
            (0..obs.len()).filter(|&i| reprojection(t, &obs[i]).is_some_and(|e| e < thr)).collect()
        };
        let mut best = inliers_of(predicted);
        let mut best_t = *predicted;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x0F0D);
        if both.len() >= 3 {
            for _ in 0..self.params.ransac_iterations {
                let idx: Vec<usize> = (0..3).map(|_| rng.random_range(0..both.len())).collect();
                if idx[0] == idx[1] || idx[1] == idx[2] || idx[0] == idx[2] {
                    continue;
                }
                let from: Vec<Vector3<f64>> = idx.iter().map(|&i| both[i].0.coords).collect();
                let to: Vec<Vector3<f64>> = idx.iter().map(|&i| both[i].1.coords).collect();
                let (t, _) = umeyama(&from, &to, false);
                let inl = inliers_of(&t);
                if inl.len() > best.len() {
                    best = inl;
                    best_t = t;
                }
            }
        }
        if best.len() < 3 {
            return None;
        }
        let chosen: Vec<_> = best.iter().map(|&i| obs[i]).collect();
        let refined = levenberg_marquardt(best_t, &chosen);
        let final_inliers = inliers_of(&refined);
        let rms = (final_inliers.iter().map(|&i| reprojection(&refined, &obs[i]).unwrap_or(0.0).powi(2)).sum::<f64>()
            / final_inliers.len().max(1) as f64)
            .sqrt()
            * f;
        Some((refined, final_inliers.len(), rms))
    }
}

/// BRIEF's 256 test pairs in the 31×31 patch, Gaussian about its centre
/// (σ 6.6 px, as `imageproc` draws them) but from a fixed seed: the library
/// draws them from the thread's generator, and a run must repeat exactly.
fn test_pairs(seed: u64) -> Vec<TestPair> {
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(16.0f32, 6.6).expect("a valid σ");
    let mut pairs = Vec::with_capacity(256);
    while pairs.len() < 256 {
        let c: [f32; 4] = std::array::from_fn(|_| normal.sample(&mut rng));
        if c.iter().all(|&v| (0.0..31.0).contains(&v)) {
            pairs.push(TestPair { p0: Point::new(c[0] as u32, c[1] as u32), p1: Point::new(c[2] as u32, c[3] as u32) });
        }
    }
    pairs
}

/// Bilinear grey value at `(x, y)`, `None` off the image.
fn bilinear(img: &GrayImage, x: f64, y: f64) -> Option<f64> {
    let (w, h) = img.dimensions();
    if x < 0.0 || y < 0.0 || x >= (w - 1) as f64 || y >= (h - 1) as f64 {
        return None;
    }
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let p = |u, v| img.get_pixel(u, v).0[0] as f64;
    let top = p(x0, y0) + fx * (p(x0 + 1, y0) - p(x0, y0));
    let bottom = p(x0, y0 + 1) + fx * (p(x0 + 1, y0 + 1) - p(x0, y0 + 1));
    Some(top + fy * (bottom - top))
}

/// Where the keyframe's 9×9 patch at `key_px` lies in `frame`, to a fraction
/// of a pixel, starting at the matched corner `start` (Lucas–Kanade on the
/// translation); `None` when it drifts more than 1.5 px or leaves the image.
fn subpixel(key: &GrayImage, key_px: [u32; 2], frame: &GrayImage, start: [u32; 2]) -> Option<[f64; 2]> {
    const R: i32 = 4;
    let mut p = [start[0] as f64, start[1] as f64];
    for _ in 0..6 {
        let (mut h, mut g) = (nalgebra::Matrix2::<f64>::zeros(), nalgebra::Vector2::<f64>::zeros());
        for dy in -R..=R {
            for dx in -R..=R {
                let t = key.get_pixel((key_px[0] as i32 + dx) as u32, (key_px[1] as i32 + dy) as u32).0[0] as f64;
                let (x, y) = (p[0] + dx as f64, p[1] + dy as f64);
                let i = bilinear(frame, x, y)?;
                let gx = (bilinear(frame, x + 1.0, y)? - bilinear(frame, x - 1.0, y)?) / 2.0;
                let gy = (bilinear(frame, x, y + 1.0)? - bilinear(frame, x, y - 1.0)?) / 2.0;
                let j = nalgebra::Vector2::new(gx, gy);
                h += j * j.transpose();
                g += j * (i - t);
            }
        }
        let step = -(h.try_inverse()? * g);
        p = [p[0] + step.x, p[1] + step.y];
        if (p[0] - start[0] as f64).hypot(p[1] - start[1] as f64) > 1.5 {
            return None;
        }
        if step.norm() < 0.01 {
            break;
        }
    }
    Some(p)
}

/// The depth at a corner: the median of its 3×3 neighbourhood, when all nine
/// are measured and within 8 % of each other (a corner on a depth edge, or a
/// flying pixel, has none; stereo noise at a few metres stays well inside).
fn valid_depth(depth: &DepthImage, u: u32, v: u32, lo: f64, hi: f64) -> Option<f64> {
    let mut z = [0.0f64; 9];
    for (k, zk) in z.iter_mut().enumerate() {
        let (du, dv) = (k as i32 % 3 - 1, k as i32 / 3 - 1);
        *zk = depth.metres((u as i32 + du) as u32, (v as i32 + dv) as u32)?;
    }
    z.sort_by(f64::total_cmp);
    let m = z[4];
    // Stereo depth noise grows with the square of the distance.
    ((lo..=hi).contains(&m) && z[8] - z[0] <= 0.05 * m + 0.02 * m * m).then_some(m)
}

/// Mutual best matches under `max_hamming` that pass Lowe's ratio test (0.8).
fn match_features(key: &[Feature], frame: &[Feature], max_hamming: u32) -> Vec<(usize, usize)> {
    let best_of = |a: &[Feature], b: &[Feature]| -> Vec<Option<(usize, u32, u32)>> {
        a.iter()
            .map(|fa| {
                let (mut best, mut second) = ((usize::MAX, u32::MAX), u32::MAX);
                for (j, fb) in b.iter().enumerate() {
                    let d = fa.descriptor.hamming_distance(&fb.descriptor);
                    if d < best.1 {
                        second = best.1;
                        best = (j, d);
                    } else if d < second {
                        second = d;
                    }
                }
                (best.0 != usize::MAX).then_some((best.0, best.1, second))
            })
            .collect()
    };
    let forward = best_of(key, frame);
    let backward = best_of(frame, key);
    forward
        .iter()
        .enumerate()
        .filter_map(|(i, m)| {
            let (j, d, second) = (*m)?;
            let mutual = backward[j].is_some_and(|b| b.0 == i);
            (mutual && d <= max_hamming && (d as f64) < 0.8 * second as f64).then_some((i, j))
        })
        .collect()
}

/// Reprojection error (normalised units) of a keyframe point seen at `ray`.
fn reprojection(t: &Isometry3<f64>, (p, ray): &(Point3<f64>, [f64; 2])) -> Option<f64> {
    let q = t * p;
    (q.z > 1e-6).then(|| (q.x / q.z - ray[0]).hypot(q.y / q.z - ray[1]))
}

/// Levenberg–Marquardt on the normalised reprojection error over 6-DoF
/// (left-multiplied increments: rotation vector, translation).
fn levenberg_marquardt(mut t: Isometry3<f64>, obs: &[(Point3<f64>, [f64; 2])]) -> Isometry3<f64> {
    let cost = |t: &Isometry3<f64>| -> f64 { obs.iter().map(|o| reprojection(t, o).map_or(1.0, |e| e * e)).sum() };
    let mut lambda = 1e-3;
    let mut c = cost(&t);
    for _ in 0..15 {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        for (p, ray) in obs {
            let q = t * p;
            if q.z <= 1e-6 {
                continue;
            }
            let iz = 1.0 / q.z;
            let (u, v) = (q.x * iz, q.y * iz);
            let r = [u - ray[0], v - ray[1]];
            // d(u, v)/dq, then dq/d(ω, τ) = [−[q]×, I].
            let du = Vector3::new(iz, 0.0, -q.x * iz * iz);
            let dv = Vector3::new(0.0, iz, -q.y * iz * iz);
            let qv = q.coords;
            let ju = Vector6::new((qv.cross(&du)).x, (qv.cross(&du)).y, (qv.cross(&du)).z, du.x, du.y, du.z);
            let jv = Vector6::new((qv.cross(&dv)).x, (qv.cross(&dv)).y, (qv.cross(&dv)).z, dv.x, dv.y, dv.z);
            h += ju * ju.transpose() + jv * jv.transpose();
            g += ju * r[0] + jv * r[1];
        }
        let mut damped = h;
        for i in 0..6 {
            damped[(i, i)] *= 1.0 + lambda;
        }
        let Some(delta) = damped.cholesky().map(|c| -c.solve(&g)) else { break };
        let inc = Isometry3::from_parts(
            Translation3::new(delta[3], delta[4], delta[5]),
            UnitQuaternion::from_scaled_axis(Vector3::new(delta[0], delta[1], delta[2])),
        );
        let cand = inc * t;
        let cc = cost(&cand);
        if cc < c {
            t = cand;
            c = cc;
            lambda = (lambda * 0.3).max(1e-9);
            if delta.norm() < 1e-10 {
                break;
            }
        } else {
            lambda *= 10.0;
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_depth_frame_counts_as_the_colour_s_only_when_the_camera_barely_moved_between_them() {
        let camera = CameraModel::pinhole(640, 480, 385.0, 385.0, 319.5, 239.5);
        let rig = Rig { camera_to_robot: Some(Isometry3::identity()), ..Rig::from_camera(camera) };
        let mut odo = ForwardOdometer::new(&rig, ForwardParams::default()).unwrap();
        let ms = 1_000_000u64;
        // No speed known yet: within a millisecond only.
        assert!(odo.depth_synced(1000 * ms, 1000 * ms));
        assert!(!odo.depth_synced(1000 * ms, 1015 * ms));
        odo.last_time_ns = Some(1000 * ms - 33 * ms);
        // Turning 3° a frame (90°/s, TUM fr1/rpy), 15 ms apart: 1.4° between them.
        odo.step = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(0.0, 0.0523, 0.0));
        assert!(!odo.depth_synced(1000 * ms, 1015 * ms));
        assert!(odo.depth_synced(1000 * ms, 1000 * ms));
        // Standing still, any offset within the pairing tolerance is the same scene.
        odo.step = Isometry3::identity();
        assert!(odo.depth_synced(1000 * ms, 1015 * ms));
        // Driving 0.6 m/s (2 cm a frame), 3 ms apart: 1.8 mm, under the 2 mm allowed; 5 ms is not.
        odo.step = Isometry3::translation(0.0, 0.0, 0.02);
        assert!(odo.depth_synced(1000 * ms, 1003 * ms));
        assert!(!odo.depth_synced(1000 * ms, 1005 * ms));
    }
}
