//! The library's algorithms on generated scenes, where the truth is known:
//! the tests that need the generator, so the library itself does not.

use freightsense::cloud::{CloudFrame, PointCloud, p64};
use freightsense::cloud_obb::boxfit::{BoxParams, fit_boxes};
use freightsense::height_layers::Rays;
use freightsense::rig::{Origin, SurfaceParams, check_mount, fit_surface, platform_frame};
use freightsense::tag_pose::refine::refine_corners;
use freightsense::tag_pose::{Detector, DetectorParams, gray_bt601};
use freightsense::vo_odometry::rectify::Rectifier;
use freightsense_synth::D455Noise;
use freightsense_synth::boxes::{BoxScene, BoxSceneOptions};
use freightsense_synth::eval;
use freightsense_synth::floor::FloorScene;
use freightsense_synth::odometry::{floor_camera, floor_mounting};
use freightsense_synth::tags::{TagScene, TagSceneOptions};
use nalgebra::{Isometry3, Point3, Vector3};

#[test]
fn a_noise_free_scene_is_measured_to_the_pixel() {
    let opts = BoxSceneOptions { width: 848, height: 480, box_count: (2, 2), ..Default::default() };
    let scene = BoxScene::sample(11, &opts);
    let (_, depth) = scene.render(&D455Noise::none());
    let t = scene.camera_to_platform;
    let cam = depth.to_cloud_with(&scene.camera, 1).unwrap();
    let points = cam.points.iter().map(|p| (t * p64(p)).coords.cast::<f32>().into()).collect();
    let cloud = PointCloud::new(CloudFrame::Platform, points);
    let origin = Point3::from(t.translation.vector);
    let r = fit_boxes(&cloud, &origin, &BoxParams::default()).unwrap();
    let e = eval::compare(11, &scene.boxes, &r.boxes, 0.01);
    assert_eq!((e.missed, e.spurious, e.boxes.len()), (0, 0, 2));
    for b in &e.boxes {
        // Without noise only the pixel lattice is left: a fraction of a degree and of a pixel.
        assert!(b.yaw_deg < 0.3 && b.center_m < 0.002 && b.size_m < 0.003, "{b:?}");
        assert!(!b.false_square);
    }
    assert!(r.boxes.iter().all(|b| b.edges.len() == 4));
}

#[test]
fn a_fitted_frame_reproduces_the_mounting_and_a_knock_is_seen() {
    let scene = FloorScene::sample(4, 424, 240);
    let depth = scene.render_depth(&D455Noise::default(), 1);
    let s = fit_surface(&depth, &Rays::of(&scene.camera), &SurfaceParams::default()).unwrap();
    let truth = scene.camera_to_platform.translation.vector.z;
    assert!((s.camera_height_m - truth).abs() < 0.003, "{} vs {truth}", s.camera_height_m);
    let t = platform_frame(&s, &scene.camera, &depth, &Origin::Foot).unwrap();
    let c = check_mount(&s, &scene.camera_to_platform, 0.5, 0.005);
    assert!(c.ok && c.tilt_deg < 0.1, "{c:?}");
    // The fitted frame's z is the surface normal: the true frame's up.
    let up = (t.inverse().rotation * Vector3::z()).dot(&(scene.camera_to_platform.inverse().rotation * Vector3::z()));
    assert!(up > (0.1f64).to_radians().cos());
    let knocked = scene.knocked(1.0, 0.0, 30.0).render_depth(&D455Noise::default(), 1);
    let k = fit_surface(&knocked, &Rays::of(&scene.camera), &SurfaceParams::default()).unwrap();
    let c = check_mount(&k, &scene.camera_to_platform, 0.5, 0.005);
    assert!(!c.ok && (c.tilt_deg - 1.0).abs() < 0.1, "{c:?}");
}

#[test]
fn the_grid_covers_the_footprint_at_the_binned_resolution() {
    let r = Rectifier::new(&floor_camera(), &floor_mounting(0.15, 1.5), 2).unwrap();
    let g = r.grid();
    assert!((g.cell_m - 0.0004).abs() < 1e-12);
    // 808×608 px at 0.2 mm: about 162×122 mm, barrel distortion widening it.
    assert!((400..=440).contains(&g.width) && (300..=335).contains(&g.height), "{g:?}");
    let valid = r.valid().iter().filter(|&&v| v).count() as f64 / r.valid().len() as f64;
    assert!(valid > 0.9, "{valid}");
}

#[test]
fn a_camera_looking_sideways_is_refused() {
    let e = Rectifier::new(&floor_camera(), &Isometry3::translation(0.0, 0.0, 0.2), 2).unwrap_err();
    assert!(e.to_string().contains("180° from straight down"), "{e}");
}

#[test]
fn refined_corners_are_closer_to_the_truth_than_the_detectors() {
    let opts = TagSceneOptions { hard_fraction: 0.0, ..Default::default() };
    let params = DetectorParams { families: opts.families.clone(), ..Default::default() };
    let mut det = Detector::new(&params).unwrap();
    let (mut before, mut after, mut n) = (0.0f64, 0.0f64, 0);
    for seed in [9001, 9002, 9005] {
        let scene = TagScene::sample(seed, &opts);
        let gray = gray_bt601(&scene.render(&D455Noise::default()));
        for d in det.detect(&gray) {
            let t = scene.tags.iter().find(|t| t.id == d.id && t.family == d.family).unwrap();
            let truth = scene.corners_px(t);
            let refined = refine_corners(&gray, &scene.camera, &d.corners_px, d.family.width_at_border()).unwrap();
            for k in 0..4 {
                before = before.max((d.corners_px[k] - truth[k]).norm());
                after = after.max((refined[k] - truth[k]).norm());
            }
            n += 1;
        }
    }
    assert!(n >= 6, "{n} tags");
    assert!(after < 0.2 && after < before, "worst corner {before:.3} px → {after:.3} px");
}
