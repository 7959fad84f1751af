//! `height-layers` measured against the trailer generator's truth: height
//! error binned by horizontal distance as in the paper's table, layers, and
//! the load volume of every frame, for this project's method and the paper's.

use super::D455Noise;
use super::eval::percentile;
use super::trailer::{BASKET_M, TrailerOptions, TrailerScene};
use freightsense::height_layers::{
    Detection, FrameParams, FrameResult, LayerCounts, PlaneChoice, Rays, measure_frame, platform_plane,
};

/// One detection's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightRow {
    /// Scene seed.
    pub seed: u64,
    /// Detected class.
    pub class: String,
    /// True horizontal distance, metres.
    pub distance_m: f64,
    /// Measured minus true height, metres (`None`: no height reported).
    pub error_m: Option<f64>,
    /// The height's stated one σ, metres.
    pub sigma_m: Option<f64>,
    /// Layer right.
    pub layer_ok: bool,
    /// The scene's platform is tilted against the rig's mounting.
    pub sloped: bool,
}

/// One frame's load outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    /// Scene seed.
    pub seed: u64,
    /// Measured load volume, m³.
    pub volume_m3: f64,
    /// True load volume, m³.
    pub truth_m3: f64,
    /// Measured baskets per layer equal the truth.
    pub baskets_ok: bool,
    /// The scene's platform is tilted against the rig's mounting.
    pub sloped: bool,
    /// The frame said its volume rests on a guess.
    pub guess: bool,
}

/// The rows of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HeightEval {
    /// Per detection.
    pub rows: Vec<HeightRow>,
    /// Per frame.
    pub frames: Vec<FrameRow>,
}

/// Distance bins of the table, metres.
pub const BINS_M: [(f64, f64); 5] = [(0.0, 0.5), (0.5, 0.8), (0.8, 1.1), (1.1, 1.4), (1.4, 1.8)];

impl HeightEval {
    /// The rows and frames of sloped (or level) scenes only.
    pub fn only_sloped(&self, sloped: bool) -> HeightEval {
        HeightEval {
            rows: self.rows.iter().filter(|r| r.sloped == sloped).cloned().collect(),
            frames: self.frames.iter().filter(|f| f.sloped == sloped).cloned().collect(),
        }
    }

    /// Absolute errors of the detections in `[lo, hi)` metres (all classes
    /// when `class` is `None`); missing heights count as infinite.
    pub fn errors(&self, lo: f64, hi: f64, class: Option<&str>) -> Vec<f64> {
        self.rows
            .iter()
            .filter(|r| r.distance_m >= lo && r.distance_m < hi && class.is_none_or(|c| r.class == c))
            .map(|r| r.error_m.map_or(f64::INFINITY, f64::abs))
            .collect()
    }

    /// Fraction of the measured heights within twice their stated σ of the
    /// truth (about 95 % when the σ is honest).
    pub fn within_two_sigma(&self) -> f64 {
        let measured: Vec<(f64, f64)> = self.rows.iter().filter_map(|r| Some((r.error_m?, r.sigma_m?))).collect();
        measured.iter().filter(|(e, s)| e.abs() <= 2.0 * s).count() as f64 / measured.len().max(1) as f64
    }

    /// Detections whose layer is wrong.
    pub fn layer_errors(&self) -> usize {
        self.rows.iter().filter(|r| !r.layer_ok).count()
    }

    /// Frames whose load volume is not the truth.
    pub fn volume_errors(&self) -> usize {
        self.frames.iter().filter(|f| (f.volume_m3 - f.truth_m3).abs() > 1e-9 || !f.baskets_ok).count()
    }

    /// The markdown table: per bin count, mean, p95 and max error in mm.
    pub fn markdown(&self) -> String {
        let mut s = String::from("| distance m | n | mean mm | p95 mm | max mm |\n|---|---|---|---|---|\n");
        for (lo, hi) in BINS_M.iter().copied().chain([(0.0, 10.0)]) {
            let e = self.errors(lo, hi, None);
            if e.is_empty() {
                continue;
            }
            let label = if hi > 5.0 { "all".to_string() } else { format!("{lo:.1}–{hi:.1}") };
            let mean = e.iter().sum::<f64>() / e.len() as f64;
            s += &format!(
                "| {label} | {} | {:.1} | {:.1} | {:.1} |\n",
                e.len(),
                mean * 1000.0,
                percentile(&e, 95.0) * 1000.0,
                e.iter().cloned().fold(0.0, f64::max) * 1000.0
            );
        }
        s + &format!(
            "\nlayer wrong: {} of {}; load volume wrong: {} of {} frames\n",
            self.layer_errors(),
            self.rows.len(),
            self.volume_errors(),
            self.frames.len()
        )
    }
}

/// How a scene's platform is given to the method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlaneFrom {
    /// The rig file's (wrong on sloped scenes).
    Rig,
    /// Fitted near the rig's.
    Fit,
    /// The rig's unless the platform in view disagrees (the default).
    Auto,
}

/// A kind of loading scene the figures are reported on, one per way
/// `height-layers` went wrong on scenes it had not seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slice {
    /// Loaded trailers, every kind of basket and mounting mixed.
    Mixed,
    /// The platform pitched or rolled 2–3° from the rig's calibration.
    Sloped,
    /// One target on the centre line at 0.2–1.8 m, one or two layers, loose oranges beside.
    Near,
    /// Every basket full, fruit tops 15 mm below to 20 mm above the rim, up to 5 cm between fruit.
    Full,
    /// The camera at 60°.
    Steep,
    /// Every basket empty: the camera sees their floor through the opening.
    Empty,
}

impl Slice {
    /// Every slice, in the order of the tables.
    pub const ALL: [Slice; 6] = [Slice::Mixed, Slice::Sloped, Slice::Near, Slice::Full, Slice::Steep, Slice::Empty];

    /// Its name in the tables.
    pub fn name(self) -> &'static str {
        match self {
            Slice::Mixed => "mixed",
            Slice::Sloped => "platform 2–3° off the rig",
            Slice::Near => "one target, 0.2–1.8 m",
            Slice::Full => "full crates, fruit −15…+20 mm",
            Slice::Steep => "camera at 60°",
            Slice::Empty => "open empty crates",
        }
    }

    /// The generator settings of the slice.
    pub fn options(self) -> TrailerOptions {
        let full = TrailerOptions { fill_top_m: (-0.015, 0.02), fruit_gap_m: 0.05, ..TrailerOptions::default() };
        match self {
            Slice::Mixed => TrailerOptions { sloped_fraction: 0.3, slope_range_deg: (1.0, 4.0), ..full },
            Slice::Sloped => TrailerOptions { sloped_fraction: 1.0, slope_range_deg: (2.0, 3.0), ..full },
            Slice::Near => TrailerOptions { single_target_m: Some((0.2, 1.8)), sloped_fraction: 0.0, ..full },
            Slice::Full => TrailerOptions { full_fraction: 1.0, sloped_fraction: 0.0, ..full },
            Slice::Steep => TrailerOptions { pitch_deg: Some(60.0), sloped_fraction: 0.0, ..full },
            Slice::Empty => TrailerOptions { full_fraction: 0.0, sloped_fraction: 0.0, ..TrailerOptions::default() },
        }
    }
}

/// Which seeds and sensor effects a run uses: the split the method was
/// developed on, the first held-out split (looked at once, after which two
/// failure modes seen there were fixed), or the held-out split the figures
/// are reported on (other seeds, stronger and differently shaped sensor
/// effects than development), looked at only to report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Seeds 20000 + 1000 · slice, fattening up to 2 px, correlated noise 0.5 σ over 8 px.
    Dev,
    /// Seeds 40000 + 1000 · slice, fattening up to 3 px, correlated noise 1 σ over 14 px, 2 % dropout.
    Looked,
    /// Seeds 60000 + 1000 · slice, fattening up to 3 px, correlated noise 0.8 σ over 20 px, 3 % dropout.
    HeldOut,
}

impl Split {
    /// The first seed of `slice` in this split.
    pub fn first_seed(self, slice: Slice) -> u64 {
        let k = Slice::ALL.iter().position(|s| *s == slice).unwrap_or(0) as u64;
        match self {
            Split::Dev => 20_000 + 1000 * k,
            Split::Looked => 40_000 + 1000 * k,
            Split::HeldOut => 60_000 + 1000 * k,
        }
    }

    /// The sensor model of this split.
    pub fn noise(self) -> D455Noise {
        match self {
            Split::Dev => D455Noise::stereo(2, 0.5, 8),
            Split::Looked => D455Noise { dropout: 0.02, ..D455Noise::stereo(3, 1.0, 14) },
            Split::HeldOut => D455Noise { dropout: 0.03, ..D455Noise::stereo(3, 0.8, 20) },
        }
    }
}

/// Measures one rendered scene.
pub fn measure_scene(
    scene: &TrailerScene,
    depth: &freightsense::depth::DepthImage,
    detections: &[Detection],
    plane: PlaneFrom,
    params: &FrameParams,
) -> freightsense::Result<FrameResult> {
    let rig_plane = platform_plane(&scene.rig_camera_to_platform);
    let choice = match plane {
        PlaneFrom::Rig => PlaneChoice::Rig(rig_plane),
        PlaneFrom::Fit => PlaneChoice::Fit { prior: Some(rig_plane) },
        PlaneFrom::Auto => PlaneChoice::Auto(rig_plane),
    };
    measure_frame(depth, &Rays::of(&scene.camera), detections, &choice, params)
}

/// Runs `methods` (each a plane source and parameters) on the scenes
/// `first..first + count`, rendering each scene once through `noise`.
pub fn evaluate_height(
    first: u64,
    count: u64,
    opts: &TrailerOptions,
    noise: &D455Noise,
    methods: &[(PlaneFrom, FrameParams)],
) -> Vec<HeightEval> {
    let mut out = vec![HeightEval::default(); methods.len()];
    for seed in first..first + count {
        let scene = TrailerScene::sample(seed, opts);
        let (_, depth, clean) = scene.render(noise);
        let truth = scene.detections(&clean);
        let dets: Vec<Detection> = truth.iter().map(|t| t.detection.clone()).collect();
        let load = scene.load_truth();
        let sloped = scene.slope_deg > 0.0;
        for (eval, (plane, params)) in out.iter_mut().zip(methods) {
            let Ok(r) = measure_scene(&scene, &depth, &dets, *plane, params) else {
                eval.frames.push(FrameRow {
                    seed,
                    volume_m3: f64::NAN,
                    truth_m3: load.load_volume_m3,
                    baskets_ok: false,
                    sloped,
                    guess: true,
                });
                continue;
            };
            for (t, o) in truth.iter().zip(&r.objects) {
                eval.rows.push(HeightRow {
                    seed,
                    class: t.detection.class.clone(),
                    distance_m: t.distance_m,
                    error_m: o.stats.map(|s| s.height_m - t.height_m),
                    sigma_m: o.stats.map(|s| s.sigma_m),
                    layer_ok: o.layer == Some(t.layer),
                    sloped,
                });
            }
            let guess = r.volume_rests_on_guess(&params.layers);
            eval.frames.push(FrameRow { guess, ..frame_row(seed, &r.counts, &load, sloped) });
        }
    }
    out
}

fn frame_row(seed: u64, counts: &LayerCounts, load: &super::trailer::LoadTruth, sloped: bool) -> FrameRow {
    let (baskets, _) = counts.per_layer();
    FrameRow {
        seed,
        volume_m3: counts.volume_m3(BASKET_M.iter().product()),
        truth_m3: load.load_volume_m3,
        baskets_ok: baskets == load.baskets_per_layer,
        sloped,
        guess: false,
    }
}

/// A loading run measured frame by frame, with the counts carried from
/// frame to frame (`carry`) or each frame alone.
pub fn evaluate_sequence(seed: u64, opts: &TrailerOptions, params: &FrameParams, carry: bool) -> Vec<FrameRow> {
    let mut state = LayerCounts::default();
    let mut rows = Vec::new();
    for scene in TrailerScene::loading_sequence(seed, opts) {
        let (_, depth, clean) = scene.render(&D455Noise::default());
        let dets: Vec<Detection> = scene.detections(&clean).into_iter().map(|t| t.detection).collect();
        let load = scene.load_truth();
        let counts = match measure_scene(&scene, &depth, &dets, PlaneFrom::Rig, params) {
            Ok(r) => r.counts,
            Err(_) => LayerCounts::default(),
        };
        if carry {
            state.keep_max(&counts);
        } else {
            state = counts;
        }
        rows.push(frame_row(scene.seed, &state, &load, false));
    }
    rows
}
