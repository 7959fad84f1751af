//! Measuring `cloud-obb` against the generator's truth: the figures that
//! tests assert and `docs/BENCHMARKS.md` reports come from here.

use super::boxes::{BoxScene, BoxSceneOptions, BoxSpec};
use super::noise::D455Noise;
use super::sensor::{Effect, SensorModel};
use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud_obb::box_pose;
use freightsense::cloud_obb::boxfit::{BoxFit, BoxParams};
use freightsense::geometry::angle_diff_deg;
use nalgebra::Point3;

/// The errors of one found box against its true box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxError {
    /// Seed of the scene the box is in.
    pub seed: u64,
    /// Yaw error, degrees (modulo 90° where the box is square, else 180°).
    pub yaw_deg: f64,
    /// The 3D-PCA yaw's error, same rule.
    pub pca_yaw_deg: f64,
    /// Distance between found and true top-face centres, metres.
    pub center_m: f64,
    /// Largest error of long, short and height, metres.
    pub size_m: f64,
    /// True long − short below twice the square tolerance: a yaw modulo 90°.
    pub near_square: bool,
    /// The box was reported square while it is clearly not (a symmetry error).
    pub false_square: bool,
}

/// The errors of one scene.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneErrors {
    /// Matched boxes.
    pub boxes: Vec<BoxError>,
    /// True boxes not found (or the whole scene failed).
    pub missed: usize,
    /// Found boxes with no true box nearby.
    pub spurious: usize,
}

/// Compares found boxes with the truth, matching by footprint centre.
pub fn compare(seed: u64, truth: &[BoxSpec], found: &[BoxFit], square_tolerance_m: f64) -> SceneErrors {
    let mut out = SceneErrors::default();
    let mut used = vec![false; found.len()];
    for t in truth {
        let tc = t.top_center_m();
        let best = found
            .iter()
            .enumerate()
            .filter(|(i, _)| !used[*i])
            .map(|(i, f)| (i, ((f.center_m[0] - tc[0]).powi(2) + (f.center_m[1] - tc[1]).powi(2)).sqrt()))
            .filter(|(_, d)| *d < 0.1)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((i, _)) = best else {
            out.missed += 1;
            continue;
        };
        used[i] = true;
        let f = &found[i];
        let diff = t.size_m[0] - t.size_m[1];
        let near_square = diff < 2.0 * square_tolerance_m;
        // Modulo 90° only where the truth is square: a non-square box found
        // square and turned by 90° is a long/short flip, and counts as one.
        let period = if near_square { 90.0 } else { 180.0 };
        let center =
            ((f.center_m[0] - tc[0]).powi(2) + (f.center_m[1] - tc[1]).powi(2) + (f.center_m[2] - tc[2]).powi(2))
                .sqrt();
        let truth_size = [t.size_m[0], t.size_m[1], t.top_z_m()];
        let size = (0..3).map(|k| (f.size_m[k] - truth_size[k]).abs()).fold(0.0, f64::max);
        out.boxes.push(BoxError {
            seed,
            yaw_deg: angle_diff_deg(f.yaw_deg, t.yaw_deg, period),
            pca_yaw_deg: angle_diff_deg(f.pca_yaw_deg, t.yaw_deg, if near_square { 90.0 } else { 180.0 }),
            center_m: center,
            size_m: size,
            near_square,
            false_square: f.square && !near_square,
        });
    }
    out.spurious = used.iter().filter(|u| !**u).count();
    out
}

/// The `p`-th percentile (0–100) by nearest rank; NaN for no data.
pub fn percentile(values: &[f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

/// Figures over many generated scenes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Summary {
    /// Scenes run.
    pub scenes: usize,
    /// All matched boxes' errors.
    pub errors: Vec<BoxError>,
    /// True boxes not found.
    pub missed: usize,
    /// Found boxes that are not there.
    pub spurious: usize,
}

impl Summary {
    fn pick(&self, f: impl Fn(&BoxError) -> f64, non_square_only: bool) -> Vec<f64> {
        self.errors.iter().filter(|e| !non_square_only || !e.near_square).map(f).collect()
    }
    /// Yaw errors of the boxes that are not near-square, degrees.
    pub fn yaw_non_square(&self) -> Vec<f64> {
        self.pick(|e| e.yaw_deg, true)
    }
    /// Yaw errors of the near-square boxes (modulo 90°), degrees.
    pub fn yaw_near_square(&self) -> Vec<f64> {
        self.errors.iter().filter(|e| e.near_square).map(|e| e.yaw_deg).collect()
    }
    /// PCA yaw errors of the boxes that are not near-square, degrees.
    pub fn pca_non_square(&self) -> Vec<f64> {
        self.pick(|e| e.pca_yaw_deg, true)
    }
    /// Centre errors, metres.
    pub fn center(&self) -> Vec<f64> {
        self.pick(|e| e.center_m, false)
    }
    /// Size errors, metres.
    pub fn size(&self) -> Vec<f64> {
        self.pick(|e| e.size_m, false)
    }
    /// Boxes wrongly reported square.
    pub fn false_squares(&self) -> usize {
        self.errors.iter().filter(|e| e.false_square).count()
    }

    /// A Markdown table of the figures, for `docs/BENCHMARKS.md`.
    pub fn markdown(&self) -> String {
        let row = |name: &str, v: &[f64], k: f64| {
            let max = v.iter().copied().fold(0.0, f64::max);
            format!(
                "| {name} | {} | {:.3} | {:.3} | {:.3} |\n",
                v.len(),
                percentile(v, 50.0) * k,
                percentile(v, 95.0) * k,
                max * k
            )
        };
        let mut s = String::from("| figure | boxes | median | p95 | max |\n|---|---|---|---|---|\n");
        s += &row("yaw error, non-square (°)", &self.yaw_non_square(), 1.0);
        s += &row("yaw error, near-square, mod 90° (°)", &self.yaw_near_square(), 1.0);
        s += &row("3D-PCA yaw error, non-square (°)", &self.pca_non_square(), 1.0);
        s += &row("centre error (mm)", &self.center(), 1000.0);
        s += &row("size error, worst of l/w/h (mm)", &self.size(), 1000.0);
        s += &format!(
            "\n{} scenes, {} boxes matched, {} missed, {} spurious, {} wrongly reported square.\n",
            self.scenes,
            self.errors.len(),
            self.missed,
            self.spurious,
            self.false_squares()
        );
        s
    }
}

/// Runs the whole `cloud-obb` path (noisy depth → camera-frame cloud → rig →
/// boxes) on the scenes of `seeds` and collects the errors.
pub fn evaluate_cloud_obb(
    seeds: impl Iterator<Item = u64>,
    opts: &BoxSceneOptions,
    noise: &D455Noise,
    params: &BoxParams,
) -> Summary {
    let mut sum = Summary::default();
    for seed in seeds {
        let scene = BoxScene::sample(seed, opts);
        let (_, depth) = scene.render(noise);
        sum.scenes += 1;
        let pose = depth
            .to_cloud_with(&scene.camera, 1)
            .and_then(|cloud| box_pose(cloud, Some(&scene.camera_to_platform), params, &PlaneParams::default()));
        match pose {
            Ok(pose) => {
                let e = compare(seed, &scene.boxes, &pose.result.boxes, params.square_tolerance_m);
                sum.missed += e.missed;
                sum.spurious += e.spurious;
                sum.errors.extend(e.boxes);
            }
            Err(_) => sum.missed += scene.boxes.len(),
        }
    }
    sum
}

/// One box's yaw errors: seed, cloud, image (if measured), fused, and the rule that fired.
pub type FuseRow = (u64, f64, Option<f64>, f64, freightsense::fuse::Source);

/// Yaw errors of the image path and the fusion against the truth.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FuseSummary {
    /// Scenes run.
    pub scenes: usize,
    /// Boxes the cloud stage found and matched (the rest count as missed).
    pub boxes: usize,
    /// True boxes not found.
    pub missed: usize,
    /// Per matched box: (seed, cloud yaw error, image yaw error if any, fused yaw error, source).
    pub rows: Vec<FuseRow>,
    /// Per matched box: distance of the fused top centre from the truth, metres.
    pub center_m: Vec<f64>,
}

impl FuseSummary {
    /// The Markdown table for docs/BENCHMARKS.md.
    pub fn markdown(&self) -> String {
        let col = |f: &dyn Fn(&FuseRow) -> Option<f64>| {
            let v: Vec<f64> = self.rows.iter().filter_map(f).collect();
            if v.is_empty() {
                return "| – | – | – | – |".to_string();
            }
            let mut s = v.clone();
            s.sort_by(f64::total_cmp);
            format!(
                "| {} | {:.3} | {:.3} | {:.3} |",
                v.len(),
                percentile(&s, 50.0),
                percentile(&s, 95.0),
                s[s.len() - 1]
            )
        };
        let fused = self.rows.iter().filter(|r| r.4 == freightsense::fuse::Source::Fused).count();
        format!(
            "| yaw error (°) | boxes | median | p95 | max |\n|---|---|---|---|---|\n| fused {}\n| image (hough-angle) {}\n| cloud (cloud-obb) {}\n\n{} scenes, {} boxes, {} missed by the cloud stage; {} fused, {} from the cloud alone; centre p95 {:.1} mm.\n",
            col(&|r| Some(r.3)),
            col(&|r| r.2),
            col(&|r| Some(r.1)),
            self.scenes,
            self.boxes,
            self.missed,
            fused,
            self.rows.len() - fused,
            {
                let mut c = self.center_m.clone();
                c.sort_by(f64::total_cmp);
                if c.is_empty() { f64::NAN } else { percentile(&c, 95.0) * 1e3 }
            }
        )
    }
}

/// The settings the `fuse` path runs with: the cloud stage's, the image
/// path's and the fusion rules.
#[derive(Clone, Copy)]
struct FuseSetup<'a>(&'a BoxParams, &'a freightsense::hough_angle::ImageParams, &'a freightsense::fuse::FuseParams);

/// The `fuse` path on a rendered frame of `scene`, as `fuse --rgb --depth
/// --rig` runs it; `None` when the cloud stage finds no box.
fn fuse_scene(
    scene: &BoxScene,
    rgb: &image::RgbImage,
    depth: &freightsense::depth::DepthImage,
    FuseSetup(params, image, rules): FuseSetup,
) -> Option<Vec<freightsense::fuse::BoxFusion>> {
    use freightsense::fuse::fuse_frame;
    use freightsense::hough_angle::{CloudBox, View};
    let cloud = depth.to_cloud_with(&scene.camera, 1).ok()?;
    let pose = box_pose(cloud, Some(&scene.camera_to_platform), params, &PlaneParams::default()).ok()?;
    let boxes: Vec<CloudBox> = pose.result.boxes.iter().map(CloudBox::from).collect();
    let view = View { camera: &scene.camera, camera_to_platform: &pose.camera_to_platform };
    Some(fuse_frame(rgb, &view, &boxes, 20.0, image, rules))
}

/// The paper's experiment: one box turned through about 90° in ten steps of
/// about 10° (seeded), each frame through the whole `fuse` path. Returns the
/// true and the measured yaw of each frame (`None` where the box was missed).
pub fn turning_box(
    seed: u64,
    opts: &BoxSceneOptions,
    noise: &D455Noise,
    params: &BoxParams,
    image: &freightsense::hough_angle::ImageParams,
    rules: &freightsense::fuse::FuseParams,
) -> Vec<(f64, Option<f64>)> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut scene = BoxScene::sample(seed, &BoxSceneOptions { box_count: (1, 1), ..*opts });
    let mut yaw: f64 = rng.random_range(-60.0..-40.0);
    let mut out = Vec::new();
    for step in 0..=10 {
        if step > 0 {
            yaw += rng.random_range(8.5..11.5);
        }
        scene.boxes = vec![BoxSpec::plain([0.0, 0.0], yaw, [0.40, 0.27, 0.22], seed)];
        scene.seed = seed * 100 + step;
        let (rgb, depth) = scene.render(noise);
        let measured = fuse_scene(&scene, &rgb, &depth, FuseSetup(params, image, rules))
            .and_then(|f| f.first().map(|f| f.fused.yaw_deg));
        out.push((yaw, measured));
    }
    out
}

/// The whole `fuse` path on raw generated frames (depth → cloud boxes, colour
/// → image sides, fusion), measured against the truth.
pub fn evaluate_fuse(
    seeds: impl Iterator<Item = u64>,
    opts: &BoxSceneOptions,
    noise: &D455Noise,
    params: &BoxParams,
    image: &freightsense::hough_angle::ImageParams,
    rules: &freightsense::fuse::FuseParams,
) -> FuseSummary {
    let mut sum = FuseSummary::default();
    for seed in seeds {
        let scene = BoxScene::sample(seed, opts);
        let (rgb, depth) = scene.render(noise);
        fuse_into(&mut sum, &scene, &rgb, &depth, FuseSetup(params, image, rules));
    }
    sum
}

/// The `fuse` path on one rendered frame, its errors added to `sum`.
fn fuse_into(
    sum: &mut FuseSummary,
    scene: &BoxScene,
    rgb: &image::RgbImage,
    depth: &freightsense::depth::DepthImage,
    setup: FuseSetup,
) {
    let params = setup.0;
    sum.scenes += 1;
    let Some(fused) = fuse_scene(scene, rgb, depth, setup) else {
        sum.missed += scene.boxes.len();
        return;
    };
    for t in &scene.boxes {
        let tc = t.top_center_m();
        let hit = fused.iter().find(|f| (f.fused.center_m[0] - tc[0]).hypot(f.fused.center_m[1] - tc[1]) < 0.1);
        let Some(f) = hit else {
            sum.missed += 1;
            continue;
        };
        sum.boxes += 1;
        let near_square = t.size_m[0] - t.size_m[1] < 2.0 * params.square_tolerance_m;
        // Modulo 90° only where the truth is square (a flip counts).
        let period = if near_square { 90.0 } else { 180.0 };
        let err = |y: f64| angle_diff_deg(y, t.yaw_deg, period);
        let c = f.fused.center_m;
        sum.center_m.push(((c[0] - tc[0]).powi(2) + (c[1] - tc[1]).powi(2) + (c[2] - tc[2]).powi(2)).sqrt());
        sum.rows.push((
            scene.seed,
            err(f.fused.cloud_yaw_deg),
            f.image.as_ref().and_then(|i| i.yaw_deg).map(err),
            err(f.fused.yaw_deg),
            f.fused.source,
        ));
    }
}

/// Which seeds and camera effects a box evaluation uses: the split the
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxSplit {
    /// Seeds from 20000; each effect on with probability 0.7, drawn per scene.
    Dev,
    /// Seeds from 40000; every effect on, the cloud every 2nd–6th pixel.
    Looked,
    /// Seeds from 60000; every effect on, the cloud every 4th pixel.
    HeldOut,
}

impl BoxSplit {
    /// The split named `dev`, `looked` or `held-out`.
    pub fn parse(name: &str) -> Option<BoxSplit> {
        match name {
            "dev" => Some(BoxSplit::Dev),
            "looked" => Some(BoxSplit::Looked),
            "held-out" => Some(BoxSplit::HeldOut),
            _ => None,
        }
    }

    /// The first seed of the split.
    pub fn first_seed(self) -> u64 {
        match self {
            BoxSplit::Dev => 20_000,
            BoxSplit::Looked => 40_000,
            BoxSplit::HeldOut => 60_000,
        }
    }

    /// The camera effects of the scene of `seed`.
    pub fn model(self, seed: u64) -> SensorModel {
        use rand::{RngExt, SeedableRng};
        match self {
            BoxSplit::Dev => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5B11);
                let on: Vec<Effect> = Effect::ALL.iter().copied().filter(|_| rng.random::<f64>() < 0.7).collect();
                SensorModel::sample(seed, &on)
            }
            BoxSplit::Looked => SensorModel::sample(seed, &Effect::ALL),
            BoxSplit::HeldOut => SensorModel { decimation: 4, ..SensorModel::sample(seed, &Effect::ALL) },
        }
    }

    /// The scene of `seed` and its camera effects.
    pub fn scene(self, seed: u64, opts: &BoxSceneOptions) -> (BoxScene, SensorModel) {
        let model = self.model(seed);
        (BoxScene::sample(seed, &BoxSceneOptions { tilted_fraction: model.tilted_fraction, ..*opts }), model)
    }
}

/// The command line of the split examples: `[dev|looked|held-out]
/// [SCENES] [WIDTH HEIGHT] [--write DIR]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitArgs {
    /// The split (`dev` when not given).
    pub split: BoxSplit,
    /// Its name as given.
    pub name: String,
    /// How many scenes (40 when not given).
    pub count: u64,
    /// Image size (`default_size` when not given).
    pub opts: BoxSceneOptions,
    /// `--write DIR`: write the scenes' files there instead of measuring.
    pub write: Option<std::path::PathBuf>,
}

impl SplitArgs {
    /// Parses `args` (the program's arguments after its name); the error
    /// names a split that is none of the three.
    pub fn parse(mut args: Vec<String>, default_size: (u32, u32)) -> std::result::Result<SplitArgs, String> {
        let write = args.iter().position(|a| a == "--write").map(|i| {
            let dir = args.get(i + 1).cloned().unwrap_or_else(|| ".".into());
            args.drain(i..(i + 2).min(args.len()));
            std::path::PathBuf::from(dir)
        });
        let name = args.first().cloned().unwrap_or_else(|| "dev".into());
        let split = BoxSplit::parse(&name).ok_or_else(|| format!("split `{name}`: dev, looked or held-out"))?;
        let count = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(40);
        let width = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(default_size.0);
        let height = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(default_size.1);
        Ok(SplitArgs { split, name, count, opts: BoxSceneOptions { width, height, ..Default::default() }, write })
    }
}

/// Every method's errors over a split: `cloud-obb` on the decimated cloud,
/// `fuse` on the full depth and colour, and the simple peer.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SplitEval {
    /// `cloud-obb` on the scene's cloud (every `decimation`-th pixel).
    pub cloud: Summary,
    /// `fuse` on the frame.
    pub fuse: FuseSummary,
    /// The simple peer's yaw error per non-square box: the minimum-area
    /// rectangle of the true box's top points (segmented with the truth,
    /// which favours the peer), as OpenCV's `minAreaRect` gives it.
    pub peer_yaw_deg: Vec<f64>,
}

/// Runs `cloud-obb`, `fuse` and the simple peer on `count` scenes of a split.
pub fn evaluate_split(split: BoxSplit, count: u64, opts: &BoxSceneOptions) -> SplitEval {
    use freightsense::fuse::FuseParams;
    use freightsense::hough_angle::ImageParams;
    let params = BoxParams::default();
    let mut out = SplitEval::default();
    for seed in split.first_seed()..split.first_seed() + count {
        let (scene, model) = split.scene(seed, opts);
        let (rgb, depth) = scene.render_through(&model);
        out.cloud.scenes += 1;
        // The peer first: the cloud then moves into the fit.
        let cloud = depth.to_cloud_with(&scene.camera, model.decimation);
        if let Ok(c) = &cloud {
            out.peer_yaw_deg.extend(peer_min_area_yaw(&scene, c, params.square_tolerance_m));
        }
        let pose = cloud.and_then(|c| box_pose(c, Some(&scene.camera_to_platform), &params, &PlaneParams::default()));
        match pose {
            Ok(pose) => {
                let e = compare(seed, &scene.boxes, &pose.result.boxes, params.square_tolerance_m);
                out.cloud.missed += e.missed;
                out.cloud.spurious += e.spurious;
                out.cloud.errors.extend(e.boxes);
            }
            Err(_) => out.cloud.missed += scene.boxes.len(),
        }
        let setup = FuseSetup(&params, &ImageParams::default(), &FuseParams::default());
        fuse_into(&mut out.fuse, &scene, &rgb, &depth, setup);
    }
    out
}

/// The simple peer on one scene: for each non-square true box, the yaw error
/// of the minimum-area rectangle of the points above the platform within its
/// footprint (grown by 2 cm) and within 2 cm of its top.
fn peer_min_area_yaw(scene: &BoxScene, cloud: &freightsense::cloud::PointCloud, square_tolerance_m: f64) -> Vec<f64> {
    use freightsense::geometry::rect::{P2, min_area_rect};
    let t = scene.camera_to_platform;
    let pts: Vec<Point3<f64>> =
        cloud.points.iter().map(|p| t * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
    scene
        .boxes
        .iter()
        .filter(|b| b.size_m[0] - b.size_m[1] >= 2.0 * square_tolerance_m)
        .map(|b| {
            let (c, s) = (b.yaw_deg.to_radians().cos(), b.yaw_deg.to_radians().sin());
            let top: Vec<P2> = pts
                .iter()
                .filter(|p| {
                    let (dx, dy) = (p.x - b.center_xy_m[0], p.y - b.center_xy_m[1]);
                    let (a, q) = (c * dx + s * dy, -s * dx + c * dy);
                    a.abs() < b.size_m[0] / 2.0 + 0.02
                        && q.abs() < b.size_m[1] / 2.0 + 0.02
                        && (p.z - b.size_m[2]).abs() < 0.02
                })
                .map(|p| P2::new(p.x, p.y))
                .collect();
            min_area_rect(&top)
                .map_or(90.0, |r| angle_diff_deg(r.long_first().angle_rad.to_degrees(), b.yaw_deg, 180.0))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(|x| x as f64).collect();
        assert_eq!(percentile(&v, 95.0), 95.0);
        assert_eq!(percentile(&v, 50.0), 50.0);
        assert_eq!(percentile(&[3.0], 95.0), 3.0);
    }
}
