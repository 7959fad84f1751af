use freightsense::cloud::boxfit::BoxParams;
use freightsense::cloud::plane::PlaneParams;
use freightsense::fusion::*;
use freightsense::synth::D455Noise;
use freightsense::synth::boxes::{BoxScene, BoxSceneOptions};
fn main() {
    let seed: u64 = std::env::args().nth(1).unwrap().parse().unwrap();
    let scene = BoxScene::sample(seed, &BoxSceneOptions::default());
    let (rgb, depth) = scene.render(&D455Noise::default());
    let pose = freightsense::pose::box_pose(depth.to_cloud_with(&scene.camera, 1), Some(&scene.camera_to_platform), &BoxParams::default(), &PlaneParams::default()).unwrap();
    let boxes: Vec<CloudBox> = pose.result.boxes.iter().map(CloudBox::from).collect();
    let view = View { camera: &scene.camera, camera_to_platform: &scene.camera_to_platform };
    println!("tilt {:.1} truth {:?}", scene.tilt_deg, scene.boxes.iter().map(|b| (b.yaw_deg, b.size_m)).collect::<Vec<_>>());
    for f in fuse_frame(&rgb, &view, &boxes, 20.0, &ImageParams::default(), &FuseParams::default()) {
        println!("cloud {:.3} fused {:.3} image {:?}", f.fused.cloud_yaw_deg, f.fused.yaw_deg, f.image.as_ref().and_then(|i| i.yaw_deg));
        if let Some(i) = &f.image { for s in &i.sides { let l = &i.lines[s.line]; println!("  side {} dir {:.3} len {:.3} m  line len {:.0}px rms {:.2} support {} segs {}", s.side, s.direction_deg, s.length_m, l.length_px, l.rms_px, l.support, l.segments.len()); } }
    }
    rgb.save("/tmp/dbg.png").unwrap();
}
