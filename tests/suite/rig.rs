//! `rig fit` and `rig check`: the fitted mounting against the truth of
//! generated empty-platform frames, the check's verdicts, the origin
//! options, the real Kinect floor frames, and bad input.

use crate::common::{arg, assert_fails, run};
use freightsense::depth::DepthImage;
use freightsense_synth::D455Noise;
use freightsense_synth::eval::percentile;
use freightsense_synth::floor::{FloorScene, evaluate_mounting};
use serde_json::{Value, json};
use std::path::Path;

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn fitted_mountings_meet_the_figures_and_the_check_flags_only_a_moved_camera() {
    let rows = evaluate_mounting(9100, 50, 848, 480);
    let h: Vec<f64> = rows.iter().map(|r| r.height_error_m.abs()).collect();
    let t: Vec<f64> = rows.iter().map(|r| r.tilt_error_deg).collect();
    println!("height p95 {:.5} m, tilt p95 {:.4}°", percentile(&h, 95.0), percentile(&t, 95.0));
    assert!(rows.iter().all(|r| (0.9..1.5).contains(&r.height_m)));
    assert!(h.iter().all(|&e| e <= 0.002), "height within 2 mm: {h:?}");
    assert!(t.iter().all(|&e| e <= 0.1), "tilt within 0.1°: {t:?}");
    assert!(rows.iter().all(|r| r.untouched_ok), "no false alarm over 50 noisy frames");
    assert!(rows.iter().all(|r| r.knocked_flagged), "a 0.5° knock is flagged");
    assert!(rows.iter().all(|r| r.moved_flagged), "a 5 mm move is flagged");
}

/// Writes a scene's depth (optionally masked) and rig into `dir`.
fn write_scene(dir: &Path, scene: &FloorScene, keep: impl Fn(u32, u32) -> bool) -> (String, String) {
    let mut d: DepthImage = scene.render_depth(&D455Noise::default(), 5);
    for v in 0..d.height {
        for u in 0..d.width {
            if !keep(u, v) {
                d.data[(v * d.width + u) as usize] = 0;
            }
        }
    }
    let dp = dir.join(format!("floor_{}.png", scene.seed));
    freightsense::io::image::save_depth(&dp, &d).unwrap();
    let rp = dir.join(format!("rig_{}.json", scene.seed));
    std::fs::write(&rp, scene.rig().to_json().to_string()).unwrap();
    (dp.to_string_lossy().into_owned(), rp.to_string_lossy().into_owned())
}

fn rows(v: &Value) -> nalgebra::Isometry3<f64> {
    let m: [[f64; 4]; 4] = serde_json::from_value(v.clone()).unwrap();
    freightsense::io::rig::isometry_from_rows(&m, "camera_to_platform").unwrap()
}

#[test]
fn rig_fit_writes_a_rig_that_loads_and_places_the_origin_where_asked() {
    let dir = tempfile::tempdir().unwrap();
    let scene = FloorScene::sample(31, 848, 480);
    let (depth, rig) = write_scene(dir.path(), &scene, |_, _| true);
    let out = dir.path().join("fitted.json");
    let viz = dir.path().join("fit.png");
    let r = run(
        &[
            "rig",
            "fit",
            "--depth",
            &depth,
            "--rig",
            &rig,
            "--origin-px",
            "300,200",
            "--x-px",
            "500,260",
            "--out",
            out.to_str().unwrap(),
            "--viz",
            viz.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!(o["schema"], "freightsense.rig-fit.v1");
    assert_eq!(o["origin"], "pixels");
    let truth_h = scene.camera_to_platform.translation.vector.z;
    assert!((o["height_m"].as_f64().unwrap() - truth_h).abs() < 0.002);
    for k in ["residual_m", "inlier_fraction", "tilt_deg", "fill_fraction", "depth_noise_m", "depth_noise_d455_model_m"]
    {
        assert!(o[k].is_number(), "{k}");
    }
    // The D455 model's noise at that depth is what the frame shows.
    assert!((o["depth_noise_ratio"].as_f64().unwrap() - 1.0).abs() < 0.15, "{}", o["depth_noise_ratio"]);
    let loaded = freightsense::io::rig::Rig::load(&out).unwrap();
    assert_eq!(loaded.to_json()["camera"], o["rig"]["camera"]);
    let t = loaded.camera_to_platform.unwrap();
    let reported = rows(&o["rig"]["camera_to_platform"]);
    assert!((t.to_homogeneous() - reported.to_homogeneous()).abs().max() < 1e-12, "the file holds the reported rig");
    // The origin pixel's surface point is the new origin; the x pixel lies on +x.
    let cam = &scene.camera;
    let on_floor = |u: f64, v: f64| {
        let (x, y) = cam.pixel_to_normalized(u, v);
        let ray = nalgebra::Vector3::new(x, y, 1.0);
        let to_floor = scene.camera_to_platform;
        let o = to_floor * nalgebra::Point3::origin();
        let d = to_floor.rotation * ray;
        o + d * (-o.z / d.z)
    };
    let p0 = t * (scene.camera_to_platform.inverse() * on_floor(300.0, 200.0));
    let p1 = t * (scene.camera_to_platform.inverse() * on_floor(500.0, 260.0));
    assert!(p0.coords.norm() < 0.003, "origin at {p0}");
    assert!(p1.y.abs() < 0.003 && p1.x > 0.1, "x pixel at {p1}");
    assert!(image::open(&viz).is_ok());
}

#[test]
fn the_outline_puts_the_origin_at_the_platforms_centre_along_its_long_side() {
    let dir = tempfile::tempdir().unwrap();
    let scene = FloorScene::sample(40, 848, 480);
    // The platform is the part of the floor inside a rectangle of platform
    // coordinates: 0.8 × 0.5 m centred at (0.1, -0.05), long side along x.
    let inside = |u: u32, v: u32| {
        let (x, y) = scene.camera.pixel_to_normalized(u as f64, v as f64);
        let o = scene.camera_to_platform * nalgebra::Point3::origin();
        let d = scene.camera_to_platform.rotation * nalgebra::Vector3::new(x, y, 1.0);
        let p = o + d * (-o.z / d.z);
        (p.x - 0.1).abs() < 0.4 && (p.y + 0.05).abs() < 0.25
    };
    let (depth, rig) = write_scene(dir.path(), &scene, inside);
    let r = run(&["rig", "fit", "--depth", &depth, "--rig", &rig, "--outline"], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let t = rows(&r.json()["camera_to_platform"]);
    let centre = t * (scene.camera_to_platform.inverse() * nalgebra::Point3::new(0.1, -0.05, 0.0));
    assert!(centre.coords.norm() < 0.01, "centre at {centre}");
    let along = t.rotation * (scene.camera_to_platform.inverse().rotation * nalgebra::Vector3::x());
    assert!(along.x.abs() > (1.0f64).to_radians().cos(), "x along the long side: {along}");
}

#[test]
fn rig_check_passes_an_untouched_mounting_and_stops_on_a_knocked_one() {
    let dir = tempfile::tempdir().unwrap();
    let scene = FloorScene::sample(52, 848, 480);
    let (depth, rig) = write_scene(dir.path(), &scene, |_, _| true);
    let r = run(&["rig", "check", "--depth", &depth, "--rig", &rig], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!((o["schema"].as_str(), o["ok"].as_bool()), (Some("freightsense.rig-check.v1"), Some(true)));
    assert!(o["tilt_deg"].as_f64().unwrap() < 0.05 && o["height_error_m"].as_f64().unwrap().abs() < 0.001);
    let knocked = scene.knocked(0.8, 0.0, 10.0);
    let (kd, _) = write_scene(dir.path(), &FloorScene { seed: 99, ..knocked }, |_, _| true);
    let r = run(&["rig", "check", "--depth", &kd, "--rig", &rig], None);
    assert_fails(&r, 1, &["rig_", "the mounting moved", "0.8"]);
    let o = r.json();
    assert_eq!((o["ok"].as_bool(), o["error"]["kind"].as_str()), (Some(false), Some("rig_moved")));
    assert!((o["tilt_deg"].as_f64().unwrap() - 0.8).abs() < 0.05);
}

#[test]
fn the_real_kinect_floor_frames_find_the_floor() {
    let mut fits = Vec::new();
    for f in ["142255.814212", "142256.068683", "142256.332395"] {
        let depth = arg(&format!("real/box_floor/frame_20121214T{f}_depth.png"));
        let r = run(&["rig", "fit", "--depth", &depth, "--rig", &arg("real/box_floor/rig.json")], None);
        assert_eq!(r.code, 0, "{}", r.stderr);
        fits.push(r.json());
    }
    let h: Vec<f64> = fits.iter().map(|o| o["height_m"].as_f64().unwrap()).collect();
    let t: Vec<f64> = fits.iter().map(|o| o["tilt_deg"].as_f64().unwrap()).collect();
    for o in &fits {
        assert!(o["inlier_fraction"].as_f64().unwrap() > 0.7 && o["residual_m"].as_f64().unwrap() < 0.01, "{o}");
        // A floor with a box on it is no wheel deck.
        assert_eq!(o["surface"], "plate", "{o}");
    }
    let spread = |v: &[f64]| v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread(&h) <= 0.003, "heights {h:?}");
    // The handheld Kinect moved between these frames (the box shifts 1.2–2 cm
    // and 1.6° in the floor's frame, the depth images differ by 3–10 mm
    // median): the tilts differ by that motion, 0.6°, not by the fit
    // (whose own σ is 0.007°). docs/BENCHMARKS.md has the figures.
    assert!(spread(&t) < 1.0, "tilts {t:?}");
    assert!(t.iter().all(|&x| (43.0..45.0).contains(&x)));
}

#[test]
fn bad_frames_and_inputs_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let scene = FloorScene::sample(60, 424, 240);
    let (depth, rig) = write_scene(dir.path(), &scene, |u, _| u > 200);
    // A frame of clutter: random depths.
    let mut rng = 12345u64;
    let clutter = DepthImage {
        width: 424,
        height: 240,
        data: (0..424 * 240)
            .map(|_| {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                500 + (rng >> 33) as u16 % 3000
            })
            .collect(),
        scale: 0.001,
    };
    let cp = dir.path().join("clutter.png");
    freightsense::io::image::save_depth(&cp, &clutter).unwrap();
    let r = run(&["rig", "fit", "--depth", cp.to_str().unwrap(), "--rig", &rig], None);
    assert_fails(&r, 1, &["no surface plane"]);
    assert_eq!(r.json()["error"]["kind"], "no_plane");
    // The origin pixel is in the masked half: no depth there.
    let r = run(&["rig", "fit", "--depth", &depth, "--rig", &rig, "--origin-px", "50,100", "--x-px", "300,100"], None);
    assert_fails(&r, 2, &["--origin-px 50,100", "no depth"]);
    // A CameraInfo of another size than the depth.
    let info = dir.path().join("info.yaml");
    std::fs::write(&info, "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 319.5, 0, 500, 239.5, 0, 0, 1]\n").unwrap();
    let r = run(&["rig", "fit", "--depth", &depth, "--camera-info", info.to_str().unwrap()], None);
    assert_fails(&r, 2, &["floor_60.png", "640×480", "424×240"]);
    // rig check needs a mounting to check.
    let bare = dir.path().join("bare.json");
    std::fs::write(&bare, json!({"camera": scene.rig().to_json()["camera"]}).to_string()).unwrap();
    let r = run(&["rig", "check", "--depth", &depth, "--rig", bare.to_str().unwrap()], None);
    assert_fails(&r, 2, &["bare.json", "camera_to_platform"]);
}

#[test]
fn intrinsics_come_from_a_recordings_camera_info() {
    let depth = arg("real/box_floor/frame_20121214T142255.814212_depth.png");
    let from_rig = run(&["rig", "fit", "--depth", &depth, "--rig", &arg("real/box_floor/rig.json")], None).json();
    let r = run(&["rig", "fit", "--depth", &depth, "--camera-info", &arg("mcap/pcl_box_floor_rgbd.mcap")], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!(o["rig"]["camera"], from_rig["rig"]["camera"], "K = [525 0 320; 0 525 240] in the recording");
    assert_eq!(o["height_m"], from_rig["height_m"]);
    let r = run(
        &[
            "rig",
            "fit",
            "--depth",
            &depth,
            "--camera-info",
            &arg("mcap/pcl_box_floor_rgbd.mcap"),
            "--camera-info-topic",
            "/nope",
        ],
        None,
    );
    assert_fails(
        &r,
        2,
        &[
            "pcl_box_floor_rgbd.mcap",
            "/nope",
            "/camera/camera/color/camera_info",
            "/camera/camera/aligned_depth_to_color/camera_info",
        ],
    );
}

#[test]
fn a_recording_is_fitted_frame_by_frame_with_the_spread() {
    let mcap = arg("mcap/pcl_box_floor_rgbd.mcap");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rig.json");
    let r = run(&["rig", "fit", "--mcap", &mcap, "--camera-info", &mcap, "--out", out.to_str().unwrap()], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    let frames = o["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[0]["timestamp_ns"], 1_355_494_975_814_212_000u64);
    // The same frames as the PNGs: the same fits.
    let png = run(
        &[
            "rig",
            "fit",
            "--depth",
            &arg("real/box_floor/frame_20121214T142255.814212_depth.png"),
            "--rig",
            &arg("real/box_floor/rig.json"),
        ],
        None,
    )
    .json();
    assert!((frames[0]["height_m"].as_f64().unwrap() - png["height_m"].as_f64().unwrap()).abs() < 1e-9);
    assert!(o["spread"]["height_m"].as_f64().unwrap() <= 0.003);
    assert!((o["spread"]["tilt_deg"].as_f64().unwrap() - 0.58).abs() < 0.02, "{}", o["spread"]);
    // Checked against its own fit, the recording shows the hand-held camera moving.
    let r = run(&["rig", "check", "--mcap", &mcap, "--rig", out.to_str().unwrap()], None);
    assert_fails(&r, 1, &["the mounting moved"]);
    let c = r.json();
    let oks: Vec<bool> = c["frames"].as_array().unwrap().iter().map(|f| f["ok"].as_bool().unwrap()).collect();
    // The rig is the fit of the median frame by height (the third): it passes, the moved one does not.
    assert!(oks[2] && oks.iter().any(|k| !k), "{oks:?}");
    let r = run(&["rig", "fit", "--mcap", &mcap, "--camera-info", &mcap, "--depth-topic", "/depth"], None);
    assert_fails(&r, 2, &["/depth", "/camera/camera/aligned_depth_to_color/image_raw"]);
}

/// An RGB frame of the scene's floor with tag36h11 `id` of side `size_m`
/// lying on it at platform `(x, y)`, its x axis at `yaw_deg`.
fn write_tag_rgb(dir: &Path, scene: &FloorScene, id: u32, size_m: f64, at: [f64; 2], yaw_deg: f64) -> String {
    use freightsense_synth::tags::{Placement, TagPainter, TagSpec};
    use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
    let yaw = yaw_deg.to_radians();
    let x = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let z = -Vector3::z();
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, z.cross(&x), z]));
    let tag_to_platform =
        Isometry3::from_parts(Translation3::new(at[0], at[1], 0.0), UnitQuaternion::from_rotation_matrix(&r));
    let tag = TagSpec {
        family: freightsense::tag_pose::Family::Tag36h11,
        id,
        size_m,
        tag_to_camera: scene.camera_to_platform.inverse() * tag_to_platform,
        placement: Placement::Floor,
    };
    let tags = [tag];
    let painter = TagPainter::new(&scene.camera, &tags);
    let clean = image::RgbImage::from_fn(scene.camera.width, scene.camera.height, |u, v| {
        let g = painter.paint(u as f64, v as f64, 120.0, 225.0, 30.0).round() as u8;
        image::Rgb([g, g, g])
    });
    let rgb = D455Noise::default().apply_rgb(&clean, 77);
    let p = dir.join("tag.png");
    rgb.save(&p).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn a_tag_on_the_surface_gives_the_origin_and_the_conveying_direction() {
    let dir = tempfile::tempdir().unwrap();
    let scene = FloorScene::sample(33, 848, 480);
    let (depth, rig) = write_scene(dir.path(), &scene, |_, _| true);
    let rgb = write_tag_rgb(dir.path(), &scene, 7, 0.15, [0.1, -0.05], 30.0);
    let r = run(
        &["rig", "fit", "--depth", &depth, "--rig", &rig, "--rgb", &rgb, "--tag-id", "7", "--tag-size", "0.15"],
        None,
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let v = r.json();
    assert_eq!(v["origin"], "tag");
    let t = rows(&v["camera_to_platform"]);
    // The tag's centre is the new origin, its x axis the new x.
    let centre = t * (scene.camera_to_platform.inverse() * nalgebra::Point3::new(0.1, -0.05, 0.0));
    assert!(centre.coords.norm() < 0.005, "centre at {centre}");
    let yaw = 30f64.to_radians();
    let along =
        t.rotation * (scene.camera_to_platform.inverse().rotation * nalgebra::Vector3::new(yaw.cos(), yaw.sin(), 0.0));
    assert!(along.x > (0.5f64).to_radians().cos(), "x along the tag's x: {along}");
    let height = t.translation.vector.z;
    let truth_height = scene.camera_to_platform.translation.vector.z;
    assert!((height - truth_height).abs() < 0.002, "height {height} vs {truth_height}");

    // A tag id that is not there is named with the ones that are.
    let r = run(
        &["rig", "fit", "--depth", &depth, "--rig", &rig, "--rgb", &rgb, "--tag-id", "8", "--tag-size", "0.15"],
        None,
    );
    assert_fails(&r, 1, &["tag36h11 id 8 is not in the image (seen: 7)"]);
    assert_eq!(r.json()["error"]["kind"], "no_tag");
    // --tag-id without the colour frame is a usage error.
    let r = run(&["rig", "fit", "--depth", &depth, "--rig", &rig, "--tag-id", "7", "--tag-size", "0.15"], None);
    assert_eq!(r.code, 2, "{}", r.stderr);
}

/// Dev deck `k` of `synth::floor::empty_deck` (848×480) written as a depth
/// frame and its true rig: the folder, the two paths, the camera's true
/// height above the wheel tops and the wheels' height above the plate.
fn write_deck(k: u64) -> (tempfile::TempDir, String, String, f64, f64) {
    use freightsense_synth::eval::BoxSplit;
    use freightsense_synth::floor::{deck_first_seed, empty_deck};
    let (scene, depth) = empty_deck(BoxSplit::Dev, deck_first_seed(BoxSplit::Dev) + k, 848, 480);
    let dir = tempfile::tempdir().unwrap();
    let dp = dir.path().join("deck.png");
    freightsense::io::image::save_depth(&dp, &depth).unwrap();
    let rp = dir.path().join("rig.json");
    std::fs::write(&rp, scene.rig().to_json().to_string()).unwrap();
    let (dp, rp) = (dp.to_string_lossy().into_owned(), rp.to_string_lossy().into_owned());
    (dir, dp, rp, scene.camera_to_platform.translation.vector.z, scene.deck.protrusion_m)
}

#[test]
fn on_a_wheel_deck_the_surface_is_the_wheel_tops_not_the_plate() {
    // A development deck (its wheels 12.4 mm out of the plate), every camera effect of the dev split drawn.
    let (_dir, dp, rp, truth, protrusion) = write_deck(7);
    let fit = |extra: &[&str]| {
        let out = run(&[&["rig", "fit", "--depth", &dp, "--rig", &rp][..], extra].concat(), None);
        assert_eq!(out.code, 0, "{}", out.stderr);
        serde_json::from_str::<Value>(&out.stdout).unwrap()
    };
    let tops = fit(&[]);
    assert_eq!(tops["surface"], "wheel_tops");
    let offset = tops["plate_offset_m"].as_f64().unwrap();
    assert!((offset - protrusion).abs() <= 0.002, "plate offset {offset} for wheels {protrusion} out of the plate");
    let h = tops["height_m"].as_f64().unwrap();
    assert!((h - truth).abs() <= 0.002, "camera {h} m above the wheel tops, truly {truth}");
    let sigma = tops["sigma_height_m"].as_f64().unwrap();
    assert!((h - truth).abs() <= 2.0 * sigma, "the error {} m is within 2σ = {}", h - truth, 2.0 * sigma);
    // The plate, when asked for, is the plate: the wheels' height farther.
    let plate = fit(&["--surface", "plate"]);
    assert_eq!(plate["surface"], "plate");
    assert!(plate["plate_offset_m"].is_null());
    let hp = plate["height_m"].as_f64().unwrap();
    assert!((hp - (truth + protrusion)).abs() <= 0.002, "camera {hp} m above the plate, truly {}", truth + protrusion);
    // The true rig passes its check on the deck.
    let out = run(&["rig", "check", "--depth", &dp, "--rig", &rp], None);
    assert_eq!(out.code, 0, "{}", out.stdout);
}

#[test]
fn wheel_tops_too_noisy_to_measure_leave_the_plate_and_say_so() {
    // A development deck whose correlated noise hides most of its wheels (15.3 mm out of the plate).
    let (_dir, dp, rp, truth, protrusion) = write_deck(14);
    let out = run(&["rig", "fit", "--depth", &dp, "--rig", &rp], None);
    assert_eq!(out.code, 0, "{}", out.stderr);
    let j: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(j["surface"], "plate");
    assert_eq!(j["wheel_tops"], "too_noisy");
    assert!(out.stderr.contains("too few clear of the depth noise") && out.stderr.contains("--plate-offset-m"));
    // The datasheet's height puts the surface on the wheel tops.
    let given = format!("{protrusion}");
    let out = run(&["rig", "fit", "--depth", &dp, "--rig", &rp, "--plate-offset-m", &given], None);
    assert_eq!(out.code, 0, "{}", out.stderr);
    let j: Value = serde_json::from_str(&out.stdout).unwrap();
    assert_eq!(j["surface"], "given_offset");
    assert!(j["wheel_tops"].is_null(), "not searched");
    let h = j["height_m"].as_f64().unwrap();
    assert!((h - truth).abs() <= 0.002, "camera {h} m above the wheel tops, truly {truth}");
    let r = run(&["rig", "fit", "--depth", &dp, "--rig", &rp, "--plate-offset-m=-0.01"], None);
    assert_fails(&r, 2, &["--plate-offset-m", "-0.01"]);
    let r = run(&["rig", "fit", "--depth", &dp, "--rig", &rp, "--plate-offset-m", "0.01", "--surface", "plate"], None);
    assert_eq!(r.code, 2, "a usage error");
    assert!(r.stderr.contains("--plate-offset-m") && r.stderr.contains("--surface"), "{}", r.stderr);
}
