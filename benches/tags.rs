//! Speed of `tag-pose` on a generated 1280×720 frame (three tags, two
//! families, one thread): the whole step (grey, detection, corner refinement,
//! pose) and its parts.
//!
//! `cargo bench --bench tags`; results in docs/BENCHMARKS.md.

use criterion::{Criterion, criterion_group, criterion_main};
use freightsense::tag_pose::refine::refine_corners;
use freightsense::tag_pose::{
    Detector, DetectorParams, PoseParams, TagKey, TagSizes, estimate_tag_pose, gray_bt601, observe,
};
use freightsense_synth::D455Noise;
use freightsense_synth::tags::{TagScene, TagSceneOptions};
use std::hint::black_box;

fn bench_tags(c: &mut Criterion) {
    let opts = TagSceneOptions { hard_fraction: 0.0, ..Default::default() };
    let scene = TagScene::sample(9005, &opts);
    let rgb = scene.render(&D455Noise::default());
    let params = DetectorParams { families: opts.families.clone(), threads: 1, ..Default::default() };
    let mut det = Detector::new(&params).unwrap();
    let mut sizes = TagSizes::default();
    for t in &scene.tags {
        sizes.by_tag.insert(TagKey { family: t.family, id: t.id }, t.size_m);
    }
    let gray = gray_bt601(&rgb);
    let found = det.detect(&gray);
    assert_eq!(found.len(), scene.tags.len());
    let mut g = c.benchmark_group("tag_pose_1280x720_3_tags");
    g.sample_size(20);
    g.bench_function("whole_step", |b| {
        b.iter(|| {
            black_box(observe(&mut det, &gray_bt601(black_box(&rgb)), &scene.camera, &sizes, &PoseParams::default()))
        })
    });
    g.bench_function("detect_only", |b| b.iter(|| black_box(det.detect(black_box(&gray)))));
    g.finish();
    let d = &found[0];
    c.bench_function("refine_corners_one_tag", |b| {
        b.iter(|| black_box(refine_corners(&gray, &scene.camera, black_box(&d.corners_px), d.family.width_at_border())))
    });
    let size = sizes.of(&TagKey { family: d.family, id: d.id }).unwrap();
    c.bench_function("ippe_lm_pose_one_tag", |b| {
        b.iter(|| black_box(estimate_tag_pose(&scene.camera, black_box(&d.corners_px), size)))
    });
}

criterion_group!(benches, bench_tags);
criterion_main!(benches);
