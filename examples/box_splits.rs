//! `cloud-obb`, `fuse` and the simple peer on a split of box scenes rendered
//! through a real camera's effects (decimated clouds, occlusion bands,
//! fattening, flying pixels, holes, correlated noise, the threshold filter,
//! lighting, blur, tilted mounts): the tables of docs/BENCHMARKS.md.
//!
//! `cargo run --release --example box_splits -- [dev|looked|held-out] [SCENES]`

use freightsense_synth::boxes::BoxSceneOptions;
use freightsense_synth::eval::{BoxSplit, evaluate_split, percentile};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map_or("dev", String::as_str);
    let Some(split) = BoxSplit::parse(name) else {
        eprintln!("split `{name}`: dev, looked or held-out");
        std::process::exit(2);
    };
    let count = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(40);
    let t = std::time::Instant::now();
    let e = evaluate_split(split, count, &BoxSceneOptions::default());
    println!("split {name}, seeds {}..{}\n", split.first_seed(), split.first_seed() + count);
    println!("cloud-obb:\n\n{}", e.cloud.markdown());
    println!("fuse:\n\n{}", e.fuse.markdown());
    let p = &e.peer_yaw_deg;
    let max = p.iter().copied().fold(0.0, f64::max);
    println!(
        "simple peer (minimum-area rectangle of the true box's top points), non-square boxes: {} boxes, yaw p50 {:.3}°, p95 {:.3}°, max {:.3}°",
        p.len(),
        percentile(p, 50.0),
        percentile(p, 95.0),
        max
    );
    let mut worst = e.cloud.errors.clone();
    worst.sort_by(|a, b| b.yaw_deg.total_cmp(&a.yaw_deg));
    for w in worst.iter().take(5) {
        eprintln!(
            "worst cloud yaw: seed {} yaw {:.3}° centre {:.1} mm size {:.1} mm",
            w.seed,
            w.yaw_deg,
            w.center_m * 1e3,
            w.size_m * 1e3
        );
    }
    let mut fw = e.fuse.rows.clone();
    fw.sort_by(|a, b| b.3.total_cmp(&a.3));
    for r in fw.iter().take(5) {
        eprintln!("worst fused yaw: seed {} fused {:.3}° cloud {:.3}° image {:?}", r.0, r.3, r.1, r.2);
    }
    eprintln!("({:.1} s)", t.elapsed().as_secs_f64());
}
