//! Touching boxes: pallet layers of cartons (a grid or a brick pattern, 4–16
//! cartons, gaps of 0–5 mm, one or two layers, one size or a size per row)
//! and two or three boxes side by side on the conveyor, with the rounded
//! edges and crowned or sagging tops of real cartons; and `cloud-obb`
//! measured on them (one result per carton, no merged one).

use super::boxes::{BoxScene, BoxSceneOptions, BoxSpec, colored_cloud};
use super::eval::{BoxSplit, percentile};
use super::sensor::SensorModel;
use freightsense::cloud::plane::PlaneParams;
use freightsense::cloud_obb::box_pose;
use freightsense::cloud_obb::boxfit::{BoxFit, BoxParams};
use freightsense::geometry::angle_diff_deg;
use nalgebra::{Rotation2, Vector2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How the boxes of a touching scene are arranged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// Rows and columns of cartons, every seam straight across the layer.
    Grid,
    /// Rows of cartons, every other row shifted by half a carton.
    Brick,
    /// Two or three boxes of their own sizes in a row on the conveyor, each
    /// turned a few degrees.
    SideBySide,
}

impl Layout {
    /// The layout's name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Grid => "grid",
            Layout::Brick => "brick",
            Layout::SideBySide => "side by side",
        }
    }
}

/// Where the seeds of touching scenes start: the box split's first seed plus this.
pub const TOUCHING_SEED_OFFSET: u64 = 7_000;

/// The touching scene of `seed`: the layout, then the scene (the camera
/// 1.1–1.7 m over the conveying surface, the boxes in the truth, a pallet's
/// lower layer in [`BoxScene::under`]).
pub fn touching_scene(seed: u64, opts: &BoxSceneOptions) -> (BoxScene, Layout) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x70C4);
    let (mut scene, look) = BoxScene::mounted(seed, &mut rng, opts, 1.1..1.7);
    let layout = [Layout::Grid, Layout::Brick, Layout::SideBySide][rng.random_range(0..3usize)];
    for attempt in 0..120 {
        // Later attempts shrink the cartons so that a low camera still sees the whole layer.
        let shrink = 1.0 - 0.6 * attempt as f64 / 120.0;
        let (top, under) = match layout {
            Layout::SideBySide => (side_by_side(&mut rng, shrink), Vec::new()),
            _ => pallet_layer(&mut rng, layout == Layout::Brick, shrink),
        };
        let (c, s) = (rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05));
        let yaw = rng.random_range(-90.0..90.0);
        let place = |b: &BoxSpec| {
            let p = Rotation2::new(f64::to_radians(yaw)) * Vector2::from(b.center_xy_m);
            BoxSpec { center_xy_m: [look.x + c + p.x, look.y + s + p.y], yaw_deg: b.yaw_deg + yaw, ..*b }
        };
        let top: Vec<BoxSpec> = top.iter().map(place).collect();
        if top.iter().all(|b| scene.in_plain_view(b, &top)) {
            scene.boxes = top;
            scene.under = under.iter().map(place).collect();
            break;
        }
    }
    (scene, layout)
}

/// The cartons of a pallet layer in its own frame (rows along x, stacked
/// along y), and the layer under it when there is one.
fn pallet_layer(rng: &mut ChaCha8Rng, brick: bool, shrink: f64) -> (Vec<BoxSpec>, Vec<BoxSpec>) {
    let rows = rng.random_range(2..=4usize);
    let cols = rng.random_range(2..=4usize);
    let gap: f64 = rng.random_range(0.0..0.005);
    let round = rng.random_range(0.002..0.008);
    // A layer is flat enough to stack on: its cartons' heights within millimetres.
    let height = rng.random_range(0.1..0.35) * shrink.max(0.5);
    let per_row_size = rng.random::<f64>() < 0.5;
    let sku = |rng: &mut ChaCha8Rng| {
        let long = rng.random_range(0.15..0.4) * shrink;
        let short = (long / rng.random_range(1.05..2.0)).max(0.1);
        // The long side along the row or across it.
        if rng.random::<f64>() < 0.5 { [long, short] } else { [short, long] }
    };
    let first = sku(rng);
    let mut top = Vec::new();
    let mut y = 0.0;
    for r in 0..rows {
        let [a, b] = if per_row_size && r > 0 { sku(rng) } else { first };
        let shift = if brick && r % 2 == 1 { a / 2.0 } else { 0.0 };
        let row_h = height + rng.random_range(-0.003..0.003);
        for k in 0..cols {
            let jitter = (gap / 2.0).min(0.0015);
            let x = shift + k as f64 * (a + gap) + rng.random_range(-jitter..=jitter);
            let yy = y + b / 2.0 + rng.random_range(-jitter..=jitter);
            let size = if a >= b { [a, b, row_h] } else { [b, a, row_h] };
            let yaw = if a >= b { 0.0 } else { 90.0 } + rng.random_range(-0.3..0.3);
            top.push(BoxSpec {
                edge_round_m: round,
                crown_m: rng.random_range(-0.003..0.003),
                ..BoxSpec::plain([x, yy], yaw, size, rng.random())
            });
        }
        y += b + gap;
    }
    // Centred on the layer's middle.
    let (x0, x1) = top.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), b| {
        let half = if b.yaw_deg.abs() < 45.0 { b.size_m[0] } else { b.size_m[1] } / 2.0;
        (lo.min(b.center_xy_m[0] - half), hi.max(b.center_xy_m[0] + half))
    });
    let (mx, my) = ((x0 + x1) / 2.0, (y - gap) / 2.0);
    for b in &mut top {
        b.center_xy_m = [b.center_xy_m[0] - mx, b.center_xy_m[1] - my];
    }
    let mut under = Vec::new();
    if rng.random::<f64>() < 0.4 {
        let lower = rng.random_range(0.1..0.3) * shrink.max(0.5);
        for b in &mut top {
            let mut u = *b;
            u.size_m[2] = lower;
            u.crown_m = 0.0;
            u.texture_seed = rng.random();
            under.push(u);
            b.base_z_m = lower;
        }
    }
    (top, under)
}

/// Two or three boxes of their own sizes in a row, touching or nearly, each
/// turned up to 3° and shifted across the row.
fn side_by_side(rng: &mut ChaCha8Rng, shrink: f64) -> Vec<BoxSpec> {
    let n = rng.random_range(2..=3usize);
    let gap: f64 = rng.random_range(0.0..0.005);
    let round = rng.random_range(0.002..0.008);
    let mut out: Vec<BoxSpec> = Vec::new();
    let mut reach = 0.0;
    for _ in 0..n {
        let long = rng.random_range(0.15..0.5) * shrink;
        let short = (long / rng.random_range(1.05..2.5)).max(0.1);
        let turn: f64 = rng.random_range(-3.0..3.0);
        let along = rng.random::<f64>() < 0.5;
        let [a, b] = if along { [long, short] } else { [short, long] };
        // Half its extent along the row once turned.
        let half = 0.5 * (a * turn.to_radians().cos().abs() + b * turn.to_radians().sin().abs());
        let x = if out.is_empty() { 0.0 } else { reach + gap + half };
        reach = x + half;
        let y = rng.random_range(-0.3..0.3) * short;
        let yaw = if along { 0.0 } else { 90.0 } + turn;
        let height = rng.random_range(0.08..0.4) * shrink.max(0.5);
        out.push(BoxSpec {
            edge_round_m: round,
            crown_m: rng.random_range(-0.003..0.003),
            ..BoxSpec::plain([x, y], yaw, [long, short, height], rng.random())
        });
    }
    let mid = reach / 2.0;
    for b in &mut out {
        b.center_xy_m[0] -= mid;
    }
    out
}

/// One true carton's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartonResult {
    /// Seed of its scene.
    pub seed: u64,
    /// Its scene's layout.
    pub layout: Layout,
    /// Found as a box of its own with long and short sides within 10 mm.
    pub separate: bool,
    /// Matched to a found box (its centre within 0.1 m, one to one).
    pub matched: bool,
    /// Yaw error of the match, degrees (modulo 90° where it is near-square).
    pub yaw_deg: f64,
    /// Distance between the found and true top centres, metres.
    pub center_m: f64,
    /// Largest error of long, short and top height, metres.
    pub size_m: f64,
}

/// `cloud-obb` over touching scenes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TouchingEval {
    /// Scenes run.
    pub scenes: usize,
    /// Every true carton's outcome.
    pub cartons: Vec<CartonResult>,
    /// Found boxes over two or more true cartons' centres.
    pub merged: usize,
    /// Found boxes matched to no carton.
    pub spurious: usize,
    /// Scenes where `cloud-obb` failed outright.
    pub failed: usize,
}

impl TouchingEval {
    /// The figures as a markdown table, by layout and over all.
    pub fn markdown(&self) -> String {
        let mut s = String::from(
            "| layout | cartons | separate | yaw p95 | yaw max | centre p95 | size p95 |\n|---|---|---|---|---|---|---|\n",
        );
        let mut row = |name: &str, c: Vec<&CartonResult>| {
            let sep = c.iter().filter(|r| r.separate).count();
            let m: Vec<&&CartonResult> = c.iter().filter(|r| r.matched).collect();
            let yaw: Vec<f64> = m.iter().map(|r| r.yaw_deg).collect();
            let cen: Vec<f64> = m.iter().map(|r| r.center_m * 1e3).collect();
            let size: Vec<f64> = m.iter().map(|r| r.size_m * 1e3).collect();
            s += &format!(
                "| {name} | {} | {:.1} % | {:.2}° | {:.2}° | {:.1} mm | {:.1} mm |\n",
                c.len(),
                100.0 * sep as f64 / c.len().max(1) as f64,
                percentile(&yaw, 95.0),
                yaw.iter().copied().fold(0.0, f64::max),
                percentile(&cen, 95.0),
                percentile(&size, 95.0)
            );
        };
        for layout in [Layout::Grid, Layout::Brick, Layout::SideBySide] {
            row(layout.name(), self.cartons.iter().filter(|c| c.layout == layout).collect());
        }
        row("all", self.cartons.iter().collect());
        s += &format!(
            "\n{} scenes, {} merged results, {} spurious, {} scenes failed.\n",
            self.scenes, self.merged, self.spurious, self.failed
        );
        s
    }
}

/// The touching scene of `seed` in `split` (the box split's effects for the
/// seed) and its effects.
pub fn split_scene(split: BoxSplit, seed: u64, opts: &BoxSceneOptions) -> (BoxScene, Layout, SensorModel) {
    let model = split.model(seed);
    let (scene, layout) = touching_scene(seed, &BoxSceneOptions { tilted_fraction: model.tilted_fraction, ..*opts });
    (scene, layout, model)
}

/// Runs `cloud-obb` (the rig's mounting, `params`) on `count` touching
/// scenes of `split`, from its first seed plus [`TOUCHING_SEED_OFFSET`].
pub fn evaluate_touching(split: BoxSplit, count: u64, opts: &BoxSceneOptions, params: &BoxParams) -> TouchingEval {
    let first = split.first_seed() + TOUCHING_SEED_OFFSET;
    let mut out = TouchingEval::default();
    for seed in first..first + count {
        let (scene, layout, model) = split_scene(split, seed, opts);
        let (rgb, depth) = scene.render_through(&model);
        out.scenes += 1;
        // The cloud as `synth` writes the PLY: every `decimation`-th pixel, with colour.
        let cloud = colored_cloud(&depth, &rgb, &scene.camera, model.decimation);
        let pose = box_pose(cloud, Some(&scene.camera_to_platform), params, &PlaneParams::default());
        let found = match pose {
            Ok(p) => p.result.boxes,
            Err(_) => {
                out.failed += 1;
                Vec::new()
            }
        };
        score(&mut out, seed, layout, &scene.boxes, &found, params.square_tolerance_m);
    }
    out
}

/// Scores one scene's found boxes against its cartons.
fn score(out: &mut TouchingEval, seed: u64, layout: Layout, truth: &[BoxSpec], found: &[BoxFit], square_tol: f64) {
    out.merged += found.iter().filter(|f| truth.iter().filter(|t| covers(f, t.center_xy_m)).count() >= 2).count();
    let mut used = vec![false; found.len()];
    for t in truth {
        let tc = t.top_center_m();
        let best = (0..found.len())
            .filter(|&i| !used[i])
            .map(|i| (i, (found[i].center_m[0] - tc[0]).hypot(found[i].center_m[1] - tc[1])))
            .filter(|(_, d)| *d < 0.1)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((i, _)) = best else {
            out.cartons.push(CartonResult {
                seed,
                layout,
                separate: false,
                matched: false,
                yaw_deg: f64::NAN,
                center_m: f64::NAN,
                size_m: f64::NAN,
            });
            continue;
        };
        used[i] = true;
        let f = &found[i];
        let near_square = t.size_m[0] - t.size_m[1] < 2.0 * square_tol;
        let sides = (f.size_m[0] - t.size_m[0]).abs().max((f.size_m[1] - t.size_m[1]).abs());
        let c = f.center_m;
        out.cartons.push(CartonResult {
            seed,
            layout,
            separate: sides <= 0.01,
            matched: true,
            yaw_deg: angle_diff_deg(f.yaw_deg, t.yaw_deg, if near_square { 90.0 } else { 180.0 }),
            center_m: ((c[0] - tc[0]).powi(2) + (c[1] - tc[1]).powi(2) + (c[2] - tc[2]).powi(2)).sqrt(),
            size_m: sides.max((f.size_m[2] - t.top_z_m()).abs()),
        });
    }
    out.spurious += used.iter().filter(|u| !**u).count();
}

/// True when the found box's top rectangle holds the point `xy`.
fn covers(f: &BoxFit, xy: [f64; 2]) -> bool {
    let (a, b) = f.rect.axes();
    let d = nalgebra::Vector2::new(xy[0] - f.rect.center.x, xy[1] - f.rect.center.y);
    d.dot(&a).abs() <= f.rect.half[0] && d.dot(&b).abs() <= f.rect.half[1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layers_touch_without_overlap_and_stay_in_view() {
        let opts = BoxSceneOptions { width: 848, height: 480, ..Default::default() };
        for seed in 0..12 {
            let (scene, layout) = touching_scene(seed, &opts);
            assert!(scene.boxes.len() >= 2, "seed {seed}: {} boxes", scene.boxes.len());
            let count = if layout == Layout::SideBySide { 2..=3 } else { 4..=16 };
            assert!(count.contains(&scene.boxes.len()), "seed {seed}: {} boxes", scene.boxes.len());
            // Every two cartons' centres at least their half sides apart less a jitter.
            for (i, a) in scene.boxes.iter().enumerate() {
                for b in &scene.boxes[i + 1..] {
                    let d = (a.center_xy_m[0] - b.center_xy_m[0]).hypot(a.center_xy_m[1] - b.center_xy_m[1]);
                    assert!(d >= (a.size_m[1] + b.size_m[1]) / 2.0 - 0.004, "seed {seed}: overlap {d}");
                }
            }
        }
    }
}
