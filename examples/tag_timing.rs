//! Time per image of detection and pose (one thread, both families at once)
//! on a folder of `freightsense synth tags` scenes, with each image's tags,
//! as JSON lines for `benches/peers/tags_pupil.py`.
//!
//! `cargo run --release --example tag_timing -- DIR [REPEAT] [FAMILY,FAMILY] [auto|GREY]`
//! (the last the contrast floor, `--min-contrast`)

use freightsense::io::rig::Rig;
use freightsense::tag_pose::{
    Detector, DetectorParams, Family, MinContrast, PoseParams, TagKey, TagSizes, gray_bt601, observe,
};
use serde_json::{Value, json};
use std::time::Instant;

fn main() {
    let dir = std::env::args().nth(1).expect("a folder of synth tags scenes");
    let repeat: usize = std::env::args().nth(2).map(|s| s.parse().expect("a number")).unwrap_or(3);
    let mut truths: Vec<_> = std::fs::read_dir(&dir)
        .expect("a readable folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".truth.json"))
        .collect();
    truths.sort();
    let families: Vec<Family> = match std::env::args().nth(3) {
        Some(list) => list.split(',').map(|f| f.parse().expect("a tag family")).collect(),
        None => vec![Family::TagStandard41h12, Family::Tag36h11],
    };
    let min_contrast: MinContrast =
        std::env::args().nth(4).map(|s| s.parse().expect("auto or a grey level")).unwrap_or(MinContrast::Auto);
    let params = DetectorParams { families, threads: 1, min_contrast, ..Default::default() };
    let mut det = Detector::new(&params).expect("valid parameters");
    for t in truths {
        let prefix = t.to_string_lossy().replace(".truth.json", "");
        let truth: Value = serde_json::from_str(&std::fs::read_to_string(&t).unwrap()).unwrap();
        let rig = Rig::load(std::path::Path::new(&format!("{prefix}.rig.json"))).unwrap();
        let rgb = freightsense::io::image::load_rgb(std::path::Path::new(&format!("{prefix}.rgb.png"))).unwrap();
        let mut sizes = TagSizes::default();
        for tag in truth["tags"].as_array().unwrap() {
            let family: Family = tag["family"].as_str().unwrap().parse().unwrap();
            sizes
                .by_tag
                .insert(TagKey { family, id: tag["id"].as_u64().unwrap() as u32 }, tag["size_m"].as_f64().unwrap());
        }
        let mut times = Vec::new();
        let mut obs = Vec::new();
        for _ in 0..repeat {
            let t0 = Instant::now();
            let gray = gray_bt601(&rgb);
            obs = observe(&mut det, &gray, &rig.camera, &sizes, &PoseParams::default());
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        let tags: Vec<Value> = obs
            .iter()
            .map(|o| {
                let p = o.pose.as_ref();
                json!({
                    "id": o.detection.id,
                    "family": o.detection.family.name(),
                    "corners_px": o.detection.corners_px.iter().map(|c| [c.x, c.y]).collect::<Vec<_>>(),
                    "position_m": p.map(|p| p.tag_to_camera.translation.vector.as_slice().to_vec()),
                    "rotation_quat_xyzw": p.map(|p| { let q = p.tag_to_camera.rotation; [q.i, q.j, q.k, q.w] }),
                    "ambiguous": o.ambiguous,
                })
            })
            .collect();
        println!("{}", json!({"name": prefix, "ms": times[times.len() / 2], "tags": tags}));
    }
}
