//! The occupancy grid against the truth of the obstacle scenes, four
//! cameras merged, on a split: `cargo run --release --example
//! occupancy_accuracy -- dev|held-out [COUNT]`. dev: seeds 1… (what the
//! settings were chosen on); held-out: seeds 1001… with wider effect ranges,
//! run only to report. Prints the summed cell counts and the figures, and
//! the per-scene F1 at the end.

use freightsense::occupancy_grid::{GridParams, Mapper, Observation};
use freightsense_synth::obstacles::{GridScore, ObstacleScene, ObstacleSplit};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let split = args.first().and_then(|s| ObstacleSplit::parse(s)).unwrap_or(ObstacleSplit::Dev);
    let count: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let params = GridParams::default();
    let mut total = GridScore::default();
    let mut rows = Vec::new();
    let mut seconds = 0.0;
    let mut frames = 0usize;
    for seed in split.first_seed()..split.first_seed() + count {
        let scene = ObstacleScene::sample(seed, split, 4, 848, 480);
        let (rendered, truth) = scene.render(1, &params);
        let depths: Vec<_> = rendered.into_iter().flatten().collect();
        let rigs: Vec<_> = (0..scene.cameras.len()).map(|k| scene.rig(k)).collect();
        let rays: Vec<_> = rigs.iter().map(|r| r.camera.normalized_grid()).collect();
        let poses: Vec<_> =
            rigs.iter().map(|r| r.camera_to_robot.expect("the generator's rigs have a mounting")).collect();
        let mapper = Mapper::new(params, &poses).expect("the default settings are valid");
        let obs: Vec<_> = depths.iter().zip(&rays).map(|(d, r)| Observation::Depth { depth: d, rays: r }).collect();
        let t = std::time::Instant::now();
        let grid = mapper.map(&obs).expect("generated frames fit their rigs");
        seconds += t.elapsed().as_secs_f64();
        frames += obs.len();
        let mut s = GridScore::default();
        s.add(&truth, &grid.data);
        total.add(&truth, &grid.data);
        rows.push(format!(
            "| {seed} | {:.3} | {:.3} | {:.3} | {}/{} | {} / {} |",
            s.f1(),
            s.precision(),
            s.recall(),
            s.hanging_found,
            s.hanging,
            s.false_positive,
            s.free
        ));
    }
    println!("split {split:?}, {count} scenes × 4 cameras 848×480");
    println!(
        "F1 {:.4} (precision {:.4}, recall {:.4}); hanging recall {:.4} ({}/{}); phantom cells {:.3} % of free ({} / {}); {:.2} ms per camera frame",
        total.f1(),
        total.precision(),
        total.recall(),
        total.hanging_recall(),
        total.hanging_found,
        total.hanging,
        100.0 * total.phantom_fraction(),
        total.false_positive,
        total.free,
        1e3 * seconds / frames as f64
    );
    println!("| seed | F1 | precision | recall | hanging | phantoms / free |\n|---|---|---|---|---|---|");
    for r in rows {
        println!("{r}");
    }
}
