//! Recall, false positives and pose accuracy of `tag-pose` over generated tag
//! scenes, against their truth.

use super::eval::percentile;
use super::noise::D455Noise;
use super::tags::{Hard, Placement, TagScene, TagSceneOptions};
use freightsense::tag_pose::{Detector, DetectorParams, PoseParams, TagSizes, gray_bt601, observe};
use rayon::prelude::*;

/// One true tag and what was found of it.
#[derive(Debug, Clone, PartialEq)]
pub struct TagRow {
    /// Scene seed.
    pub seed: u64,
    /// How the tag stands.
    pub placement: Placement,
    /// The scene's hard case.
    pub hard: Option<Hard>,
    /// Distance of the tag centre, metres.
    pub distance_m: f64,
    /// Whether it was detected with its family and id.
    pub found: bool,
    /// Largest corner error, pixels (NaN if not found).
    pub corner_err_px: f64,
    /// Position error over distance (NaN if not found).
    pub position_err_fraction: f64,
    /// Rotation error, degrees (NaN if not found).
    pub rotation_err_deg: f64,
    /// The pose's ambiguity ratio.
    pub ambiguity_ratio: f64,
    /// Whether the pose was flagged ambiguous.
    pub ambiguous: bool,
}

/// The rows of many scenes and the detections that matched no tag.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TagEval {
    /// Scenes run.
    pub scenes: usize,
    /// One per true tag.
    pub rows: Vec<TagRow>,
    /// Detections with no true tag (wrong id or nothing there).
    pub false_positives: usize,
}

/// Runs detection and pose on scenes `first..first + count`.
pub fn evaluate_tags(
    first: u64,
    count: u64,
    opts: &TagSceneOptions,
    noise: &D455Noise,
    params: &DetectorParams,
    params_pose: &PoseParams,
) -> TagEval {
    let per_scene: Vec<(Vec<TagRow>, usize)> = (first..first + count)
        .into_par_iter()
        // One detector per worker: its decode tables take longer to build than a frame.
        .map_init(
            || Detector::new(params).expect("valid parameters"),
            |det, seed| {
                let scene = TagScene::sample(seed, opts);
                let gray = gray_bt601(&scene.render(noise));
                let sizes = TagSizes {
                    default_m: None,
                    by_tag: scene
                        .tags
                        .iter()
                        .map(|t| (freightsense::tag_pose::TagKey { family: t.family, id: t.id }, t.size_m))
                        .collect(),
                };
                let obs = observe(det, &gray, &scene.camera, &sizes, params_pose);
                let mut used = vec![false; obs.len()];
                let mut rows = Vec::new();
                for t in &scene.tags {
                    let truth = scene.corners_px(t);
                    // The same tag where it is: every corner within 5 px (the
                    // diagonals' crossing is no test, perspective moves it off
                    // the corners' mean by 10 px on a near, tilted tag).
                    let hit = obs.iter().enumerate().find(|(_, o)| {
                        o.detection.family == t.family
                            && o.detection.id == t.id
                            && o.detection.corners_px.iter().zip(&truth).all(|(a, b)| (a - b).norm() < 5.0)
                    });
                    let mut row = TagRow {
                        seed,
                        placement: t.placement,
                        hard: scene.hard,
                        distance_m: t.tag_to_camera.translation.vector.norm(),
                        found: hit.is_some(),
                        corner_err_px: f64::NAN,
                        position_err_fraction: f64::NAN,
                        rotation_err_deg: f64::NAN,
                        ambiguity_ratio: f64::NAN,
                        ambiguous: false,
                    };
                    if let Some((i, o)) = hit {
                        used[i] = true;
                        // Corners compared order-free: the detector reads the tag's
                        // own orientation, the truth is in the same reference order.
                        row.corner_err_px =
                            o.detection.corners_px.iter().zip(&truth).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
                        if let Some(p) = &o.pose {
                            let dt = p.tag_to_camera.translation.vector - t.tag_to_camera.translation.vector;
                            row.position_err_fraction = dt.norm() / row.distance_m;
                            row.rotation_err_deg =
                                p.tag_to_camera.rotation.angle_to(&t.tag_to_camera.rotation).to_degrees();
                            row.ambiguity_ratio = p.ambiguity_ratio;
                            row.ambiguous = o.ambiguous;
                        }
                    }
                    rows.push(row);
                }
                (rows, used.iter().filter(|u| !**u).count())
            },
        )
        .collect();
    let mut eval = TagEval { scenes: count as usize, ..Default::default() };
    for (rows, fp) in per_scene {
        eval.rows.extend(rows);
        eval.false_positives += fp;
    }
    eval
}

impl TagEval {
    /// The rows that pass a filter.
    pub fn only(&self, keep: impl Fn(&TagRow) -> bool) -> TagEval {
        TagEval {
            scenes: self.scenes,
            rows: self.rows.iter().filter(|r| keep(r)).cloned().collect(),
            false_positives: 0,
        }
    }

    /// Fraction of the tags found.
    pub fn recall(&self) -> f64 {
        self.rows.iter().filter(|r| r.found).count() as f64 / self.rows.len().max(1) as f64
    }

    fn values(&self, f: impl Fn(&TagRow) -> f64) -> Vec<f64> {
        self.rows.iter().map(f).filter(|v| v.is_finite()).collect()
    }

    /// 95th percentile of the position error over distance.
    pub fn position_p95(&self) -> f64 {
        percentile(&self.values(|r| r.position_err_fraction), 95.0)
    }

    /// 95th percentile of the rotation error, degrees.
    pub fn rotation_p95(&self) -> f64 {
        percentile(&self.values(|r| r.rotation_err_deg), 95.0)
    }

    /// 95th percentile of the largest corner error, pixels.
    pub fn corner_p95(&self) -> f64 {
        percentile(&self.values(|r| r.corner_err_px), 95.0)
    }

    /// Poses more than 10° off (a flipped planar solution), and how many of
    /// them were flagged ambiguous.
    pub fn flips(&self) -> (usize, usize) {
        let bad: Vec<&TagRow> = self.rows.iter().filter(|r| r.rotation_err_deg > 10.0).collect();
        (bad.len(), bad.iter().filter(|r| r.ambiguous).count())
    }

    /// One Markdown table row: `| set | tags | recall | corner p95 | position p95 | rotation p95 | flips |`.
    pub fn markdown_row(&self, name: &str) -> String {
        let (flips, flagged) = self.flips();
        format!(
            "| {name} | {} | {:.1} % | {:.2} px | {:.2} % | {:.2}° | {flips} ({flagged} flagged) |",
            self.rows.len(),
            100.0 * self.recall(),
            self.corner_p95(),
            100.0 * self.position_p95(),
            self.rotation_p95()
        )
    }
}
