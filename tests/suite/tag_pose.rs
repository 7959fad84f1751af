//! `tag-pose` on real photos (parity with the reference library's own output)
//! and on generated scenes (accuracy against truth), its JSON and its errors.

use crate::common::{RosCompressed, RosImage, arg, assert_fails, cdr_bytes, data, header, run};
use freightsense::tag_pose::detector::REFERENCE_PIXEL_OFFSET;
use freightsense::tag_pose::{Detector, DetectorParams, MinContrast, PoseParams, gray_bt601};
use freightsense_synth::D455Noise;
use freightsense_synth::tag_eval::evaluate_tags;
use freightsense_synth::tags::{Placement, TagSceneOptions};
use nalgebra::{Quaternion, UnitQuaternion};
use serde_json::Value;

fn reference() -> Value {
    serde_json::from_str(&std::fs::read_to_string(data("apriltag/reference_detections.json")).unwrap()).unwrap()
}

fn centre(c: &[[f64; 2]]) -> [f64; 2] {
    let n = c.len() as f64;
    [c.iter().map(|p| p[0]).sum::<f64>() / n, c.iter().map(|p| p[1]).sum::<f64>() / n]
}

/// The detections the C library's own test expects (`id, (x y), …` per line).
fn c_test_expected(image: &str) -> Vec<(u32, [f64; 2])> {
    let txt = data(&format!("apriltag/{}", image.replace(".jpg", ".txt")));
    let Ok(text) = std::fs::read_to_string(txt) else { return Vec::new() };
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (id, rest) = l.split_once(',').unwrap();
            let nums: Vec<f64> =
                rest.replace(['(', ')', ','], " ").split_whitespace().map(|t| t.parse().unwrap()).collect();
            let pts: Vec<[f64; 2]> = nums.chunks(2).map(|p| [p[0], p[1]]).collect();
            (id.trim().parse().unwrap(), centre(&pts))
        })
        .collect()
}

#[test]
fn every_reference_tag_is_found_within_a_fifth_of_a_pixel_and_nothing_else() {
    let r = reference();
    let mut det = Detector::new(&DetectorParams::default()).unwrap();
    let mut checked = 0;
    for (name, v) in r["images"].as_object().unwrap() {
        let refs = v["tags"].as_array().unwrap();
        let rgb = freightsense::io::image::load_rgb(&data(&format!("apriltag/{name}"))).unwrap();
        let found = det.detect(&gray_bt601(&rgb));
        let mut matched = vec![false; found.len()];
        let mut worst: f64 = 0.0;
        for t in refs {
            let c: Vec<[f64; 2]> = serde_json::from_value(t["corners_px"].clone()).unwrap();
            let id = t["id"].as_u64().unwrap() as u32;
            // The reference's pixel centres are at i + 0.5, ours at i.
            let best = found
                .iter()
                .enumerate()
                .filter(|(_, d)| d.id == id)
                .map(|(i, d)| {
                    let e = d
                        .corners_px
                        .iter()
                        .zip(&c)
                        .map(|(a, b)| (a.x + REFERENCE_PIXEL_OFFSET - b[0]).hypot(a.y + REFERENCE_PIXEL_OFFSET - b[1]))
                        .fold(0.0, f64::max);
                    (i, e)
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let (i, e) = best.unwrap_or_else(|| panic!("{name}: tag {id} at {:?} not found", centre(&c)));
            assert!(e <= 0.2, "{name}: tag {id} corners {e:.3} px from the reference");
            matched[i] = true;
            checked += 1;
            worst = worst.max(e);
        }
        println!("{name}: {} reference tags, {} found, worst corner {worst:.3} px", refs.len(), found.len());
        // A tag the reference run lost (its JPEG decoder differs from ours)
        // must at least be one the C library's own test expects.
        let expected = c_test_expected(name);
        for (d, _) in found.iter().zip(&matched).filter(|(_, m)| !**m) {
            let c = [d.center_px.x + 0.5, d.center_px.y + 0.5];
            assert!(
                expected.iter().any(|(id, e)| *id == d.id && (e[0] - c[0]).hypot(e[1] - c[1]) < 2.0),
                "{name}: tag {} at {c:?} is in neither the reference nor the C test's expected list",
                d.id
            );
        }
    }
    assert_eq!(checked, 64);
}

fn tag_pose(args: &[&str]) -> Value {
    let r = run(args, None);
    assert_eq!(r.code, 0, "stderr: {}", r.stderr);
    r.json()
}

fn quat(v: &Value) -> UnitQuaternion<f64> {
    let q: Vec<f64> = serde_json::from_value(v.clone()).unwrap();
    UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// The poses of the Duckietown tags against the reference library's, within
/// `pos` of the distance and `rot_deg`.
fn agree_with_reference(extra: &[&str], pos: f64, rot_deg: f64) {
    let r = reference();
    let refs = r["images"]["duckietown/test_image.png"]["tags"].as_array().unwrap().clone();
    let rgb = arg("apriltag/duckietown/test_image.png");
    let rig = arg("apriltag/duckietown/test_image.rig.json");
    let mut args = vec!["tag-pose", "--rgb", &rgb, "--rig", &rig, "--tag-size", "0.065"];
    args.extend_from_slice(extra);
    let out = tag_pose(&args);
    let tags = out["tags"].as_array().unwrap();
    assert_eq!(tags.len(), 5);
    for t in tags {
        let want = refs.iter().find(|x| x["id"] == t["id"]).unwrap();
        let p: Vec<f64> = serde_json::from_value(t["position_m"].clone()).unwrap();
        let q: Vec<f64> = serde_json::from_value(want["position_m"].clone()).unwrap();
        let d = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let dp = p.iter().zip(&q).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        assert!(dp / d < pos, "{extra:?} tag {}: {:.3} % of the distance apart", t["id"], 100.0 * dp / d);
        let angle = quat(&t["rotation_quat_xyzw"]).angle_to(&quat(&want["rotation_quat_xyzw"])).to_degrees();
        assert!(angle < rot_deg, "{extra:?} tag {}: rotations {angle:.2}° apart", t["id"]);
        assert_eq!(t["family"], "tag36h11");
        assert!((t["distance_m"].as_f64().unwrap() - d).abs() / d < pos);
    }
}

#[test]
fn duckietown_poses_agree_with_the_reference_library() {
    // From the detector's own corners, IPPE + LM and the reference's
    // orthogonal iteration land on the same poses.
    agree_with_reference(&["--no-refine-corners"], 0.005, 0.5);
    // The refined corners move these small (22 px), far tags' poses by up to
    // 1.2 % and 2°; the truth of these photos is not known.
    agree_with_reference(&[], 0.015, 2.5);
}

#[test]
fn a_tag_turned_by_a_known_angle_measures_that_angle() {
    let pose = |angle: &str| {
        let out = tag_pose(&[
            "tag-pose",
            "--rgb",
            &arg(&format!("apriltag/duckietown/test_image_rotation_{angle}.png")),
            "--rig",
            &arg("apriltag/duckietown/rotation.rig.json"),
            "--tag-size",
            "0.065",
        ]);
        let t = &out["tags"].as_array().unwrap()[0];
        assert_eq!(t["id"], 76);
        quat(&t["rotation_quat_xyzw"])
    };
    let zero = pose("0");
    // The stand turns the tag about its vertical axis: the rotation between
    // two images is the difference of their nominal angles (the README's
    // tolerance: the stand's angles hold to a few degrees).
    for (name, deg) in [("30", 30.0), ("-30", 30.0), ("60", 60.0), ("-60", 60.0)] {
        let turned = zero.angle_to(&pose(name)).to_degrees();
        assert!((turned - deg).abs() < 4.0, "{name}: turned {turned:.1}°");
    }
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn generated_scenes_meet_the_recall_and_pose_figures() {
    let opts = TagSceneOptions::default();
    let params = DetectorParams { families: opts.families.clone(), ..Default::default() };
    let e = evaluate_tags(9300, 40, &opts, &D455Noise::default(), &params, &PoseParams::default());
    assert_eq!(e.false_positives, 0, "no tag is found that is not there");
    let normal = e.only(|r| r.hard.is_none());
    let standing = normal.only(|r| r.placement != Placement::Floor);
    assert!(standing.rows.len() >= 40);
    assert!(standing.recall() >= 0.97, "recall {}", standing.recall());
    assert!(normal.position_p95() <= 0.0075, "position p95 {:.3} %", 100.0 * normal.position_p95());
    assert!(normal.rotation_p95() <= 1.0, "rotation p95 {:.2}°", normal.rotation_p95());
    // Every pose that is badly off is one the output flags.
    for r in &normal.rows {
        if r.rotation_err_deg > 3.0 {
            assert!(r.ambiguous, "{r:?} is {:.1}° off and not flagged", r.rotation_err_deg);
        }
    }
}

#[test]
fn the_robot_pose_from_the_tag_map_matches_the_truth() {
    for scene in ["tags_9005", "tags_9006"] {
        let truth: Value =
            serde_json::from_str(&std::fs::read_to_string(data(&format!("synth/{scene}.truth.json"))).unwrap())
                .unwrap();
        let out = tag_pose(&[
            "tag-pose",
            "--rgb",
            &arg(&format!("synth/{scene}.rgb.png")),
            "--rig",
            &arg(&format!("synth/{scene}.rig.json")),
            "--tag-map",
            &arg(&format!("synth/{scene}.tagmap.json")),
            "--family",
            "tagStandard41h12,tag36h11",
        ]);
        assert_eq!(out["schema"], "freightsense.tag-pose.v1");
        let rp = &out["robot_pose"];
        let t = &truth["robot_pose"];
        let dx = rp["x_m"].as_f64().unwrap() - t["x_m"].as_f64().unwrap();
        let dy = rp["y_m"].as_f64().unwrap() - t["y_m"].as_f64().unwrap();
        assert!(dx.hypot(dy) < 0.02, "{scene}: {dx:.4}, {dy:.4} m off");
        let dyaw = (rp["yaw_deg"].as_f64().unwrap() - t["yaw_deg"].as_f64().unwrap() + 540.0) % 360.0 - 180.0;
        assert!(dyaw.abs() < 1.0, "{scene}: yaw {dyaw:.2}° off");
        assert!(!rp["tags_used"].as_array().unwrap().is_empty());
        for t in out["tags"].as_array().unwrap() {
            for key in [
                "id",
                "family",
                "hamming",
                "decision_margin",
                "pass",
                "erased_cell_count",
                "corners_px",
                "position_m",
                "rotation_quat_xyzw",
                "reprojection_error_px",
                "distance_m",
                "ambiguity_ratio",
                "ambiguous",
            ] {
                assert!(t.get(key).is_some_and(|v| !v.is_null()), "{scene}: tag lacks {key}");
            }
        }
    }
}

#[test]
fn cart_tags_give_their_docking_point_in_the_robot_frame() {
    let dir = tempfile::tempdir().unwrap();
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(data("synth/tags_9005.truth.json")).unwrap()).unwrap();
    let t0 = &truth["tags"][0];
    let carts = dir.path().join("carts.json");
    std::fs::write(
        &carts,
        format!(
            r#"{{"carts": [{{"id": {}, "family": {}, "name": "cart A", "dx_m": 0.0, "dy_m": 0.2, "dz_m": 0.5}}]}}"#,
            t0["id"], t0["family"]
        ),
    )
    .unwrap();
    let sizes: Vec<Value> = truth["tags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| serde_json::json!({"id": t["id"], "family": t["family"], "size_m": t["size_m"]}))
        .collect();
    let sizes_file = dir.path().join("sizes.json");
    std::fs::write(&sizes_file, serde_json::json!({ "tags": sizes }).to_string()).unwrap();
    let out = tag_pose(&[
        "tag-pose",
        "--rgb",
        &arg("synth/tags_9005.rgb.png"),
        "--rig",
        &arg("synth/tags_9005.rig.json"),
        "--tag-size",
        "0.1",
        "--tag-sizes",
        sizes_file.to_str().unwrap(),
        "--family",
        "tagStandard41h12,tag36h11",
        "--carts",
        carts.to_str().unwrap(),
    ]);
    let tags = out["tags"].as_array().unwrap();
    let cart_tag = tags.iter().find(|t| t["id"] == t0["id"] && t["family"] == t0["family"]).unwrap();
    // The truth's hooking point: the tag's true pose carried into the robot frame.
    let p: Vec<f64> = serde_json::from_value(t0["position_m"].clone()).unwrap();
    let q = quat(&t0["rotation_quat_xyzw"]);
    let rig = freightsense::io::rig::Rig::load(&data("synth/tags_9005.rig.json")).unwrap();
    let tag_to_camera = nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(p[0], p[1], p[2]), q);
    let want = rig.camera_to_robot.unwrap() * tag_to_camera * nalgebra::Point3::new(0.0, 0.2, 0.5);
    let got: Vec<f64> = serde_json::from_value(cart_tag["cart"]["dock_point_robot_m"].clone()).unwrap();
    let err = ((got[0] - want.x).powi(2) + (got[1] - want.y).powi(2) + (got[2] - want.z).powi(2)).sqrt();
    assert!(err < 0.02, "dock point {err:.4} m off");
    assert_eq!(cart_tag["cart"]["name"], "cart A");
    assert!(cart_tag["cart"]["dock_heading_deg"].as_f64().unwrap().abs() < 90.0);
    assert!(tags.iter().filter(|t| t.get("cart").is_some()).count() == 1);
}

#[test]
fn no_tag_is_a_valid_empty_result_and_the_overlay_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let viz = dir.path().join("v.png");
    // The box frame holds no tag.
    let out = tag_pose(&[
        "tag-pose",
        "--rgb",
        &arg("synth/boxes_0007.rgb.png"),
        "--rig",
        &arg("synth/boxes_0007.rig.json"),
        "--tag-size",
        "0.1",
        "--viz",
        viz.to_str().unwrap(),
    ]);
    assert_eq!(out["tags"], serde_json::json!([]));
    assert!(image::open(&viz).is_ok());
}

#[test]
fn bad_input_is_named_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let rgb = arg("synth/tags_9005.rgb.png");
    let rig = arg("synth/tags_9005.rig.json");
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_string_lossy().into_owned()
    };
    // A tag size of zero or less.
    let r = run(&["tag-pose", "--rgb", &rgb, "--rig", &rig, "--tag-size", "0"], None);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("positive metres"), "{}", r.stderr);
    // An image smaller than a tag can be.
    let tiny = dir.path().join("tiny.png");
    image::RgbImage::new(8, 8).save(&tiny).unwrap();
    let r = run(&["tag-pose", "--rgb", tiny.to_str().unwrap(), "--rig", &rig, "--tag-size", "0.1"], None);
    assert_fails(&r, 2, &["tiny.png", "smaller than the smallest tag"]);
    // A rig of another size.
    let r = run(
        &["tag-pose", "--rgb", &rgb, "--rig", &arg("apriltag/duckietown/test_image.rig.json"), "--tag-size", "0.1"],
        None,
    );
    assert_fails(&r, 2, &["1280×720", "640×480"]);
    // A tag map naming an unknown family, and one with a malformed pose.
    let map = write(
        "map.json",
        r#"{"tags": [{"id": 3, "family": "tag37h9", "position_m": [0, 0, 0], "rotation_quat_xyzw": [0, 0, 0, 1]}]}"#,
    );
    let r = run(&["tag-pose", "--rgb", &rgb, "--rig", &rig, "--tag-size", "0.1", "--tag-map", &map], None);
    assert_fails(&r, 2, &["map.json", "tags[0] (id 3)", "unknown tag family \"tag37h9\""]);
    let map = write(
        "map2.json",
        r#"{"tags": [{"id": 3, "family": "tag36h11", "position_m": [0, 0], "rotation_quat_xyzw": [0, 0, 0, 1]}]}"#,
    );
    let r = run(&["tag-pose", "--rgb", &rgb, "--rig", &rig, "--tag-size", "0.1", "--tag-map", &map], None);
    assert_fails(&r, 2, &["map2.json", "position_m must be three"]);
    let carts = write("carts.json", r#"{"carts": [{"id": 1, "family": "tagfoo", "dx_m": 0, "dy_m": 0, "dz_m": 0}]}"#);
    let r = run(&["tag-pose", "--rgb", &rgb, "--rig", &rig, "--tag-size", "0.1", "--carts", &carts], None);
    assert_fails(&r, 2, &["carts.json", "carts[0] (id 1)", "unknown tag family"]);
    // A map without camera_to_robot in the rig.
    let map = arg("synth/tags_9005.tagmap.json");
    let r = run(&["tag-pose", "--rgb", &rgb, "--rig", &arg("synth/boxes_0007.rig.json"), "--tag-map", &map], None);
    assert_eq!(r.code, 2, "{}", r.stderr);
    // An unknown --family.
    let r = run(&["tag-pose", "--rgb", &rgb, "--rig", &rig, "--tag-size", "0.1", "--family", "tag99"], None);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("unknown tag family"), "{}", r.stderr);
    // A missing file.
    let r = run(&["tag-pose", "--rgb", "/nonexistent/a.png", "--rig", &rig, "--tag-size", "0.1"], None);
    assert_fails(&r, 2, &["/nonexistent/a.png"]);
}

#[test]
fn a_frame_folder_gives_one_line_per_frame_in_order_and_a_bad_frame_an_error_record() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::copy(data("synth/tags_9005.rgb.png"), d.join("1000000000.png")).unwrap();
    std::fs::write(d.join("1500000000.png"), b"not a png").unwrap();
    std::fs::copy(data("synth/tags_9006.rgb.png"), d.join("2000000000.png")).unwrap();
    std::fs::copy(data("synth/tags_9005.rig.json"), d.join("rig.json")).unwrap();
    let viz = d.join("viz");
    let r = run(
        &[
            "tag-pose",
            "--frames",
            d.to_str().unwrap(),
            "--tag-size",
            "0.1",
            "--family",
            "tagStandard41h12,tag36h11",
            "--viz",
            viz.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(r.code, 1, "a failed frame makes the batch exit 1: {}", r.stderr);
    let lines: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3);
    let frames: Vec<&str> = lines.iter().map(|l| l["frame"].as_str().unwrap()).collect();
    assert_eq!(frames, ["1000000000", "1500000000", "2000000000"]);
    assert_eq!(lines[0]["timestamp_ns"], 1_000_000_000u64);
    assert_eq!(lines[1]["error"]["kind"], "bad_input");
    assert!(lines[1]["error"]["message"].as_str().unwrap().contains("1500000000.png"));
    for (line, scene) in [(&lines[0], "tags_9005"), (&lines[2], "tags_9006")] {
        let truth: Value =
            serde_json::from_str(&std::fs::read_to_string(data(&format!("synth/{scene}.truth.json"))).unwrap())
                .unwrap();
        assert_eq!(line["schema"], "freightsense.tag-pose.v1");
        assert_eq!(line["tags"].as_array().unwrap().len(), truth["tags"].as_array().unwrap().len());
    }
    assert!(viz.join("1000000000.png").is_file() && viz.join("2000000000.png").is_file());
    assert!(r.stderr.contains("1 of 3 frames failed"), "{}", r.stderr);
}

#[test]
fn a_recording_gives_one_line_per_colour_frame_raw_or_compressed() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("tags.mcap");
    let scenes = ["tags_9005", "tags_9006"];
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&p).unwrap());
        let opts = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).chunk_size(Some(1 << 20));
        let mut w = opts.create(file).unwrap();
        let img_schema = w.add_schema("sensor_msgs/msg/Image", "ros2msg", b"").unwrap();
        let cmp_schema = w.add_schema("sensor_msgs/msg/CompressedImage", "ros2msg", b"").unwrap();
        let raw = w.add_channel(img_schema, "/camera/camera/color/image_raw", "cdr", &Default::default()).unwrap();
        let cmp =
            w.add_channel(cmp_schema, "/camera/camera/color/image_raw/compressed", "cdr", &Default::default()).unwrap();
        let mut seq = 0;
        let mut put = |w: &mut mcap::Writer<_>, ch: u16, t: u64, data: &[u8]| {
            seq += 1;
            let h = mcap::records::MessageHeader { channel_id: ch, sequence: seq, log_time: t, publish_time: t };
            w.write_to_known_channel(&h, data).unwrap();
        };
        for (k, scene) in scenes.iter().enumerate() {
            let t = (k as u64 + 1) * 1_000_000_000;
            let rgb = image::open(data(&format!("synth/{scene}.rgb.png"))).unwrap().to_rgb8();
            let (w_px, h_px) = rgb.dimensions();
            // The first as rgb8, the second as bgr8.
            let (encoding, bytes) = if k == 0 {
                ("rgb8", rgb.as_raw().clone())
            } else {
                ("bgr8", rgb.as_raw().chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]).collect())
            };
            let msg = RosImage {
                header: header(t),
                height: h_px,
                width: w_px,
                encoding: encoding.into(),
                is_bigendian: 0,
                step: w_px * 3,
                data: bytes,
            };
            put(&mut w, raw, t, &cdr_bytes(&msg));
            let mut png = Vec::new();
            rgb.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
            put(&mut w, cmp, t, &cdr_bytes(&RosCompressed { header: header(t), format: "png".into(), data: png }));
        }
        // A frame of the wrong encoding, between the two.
        let bad = RosImage {
            header: header(1_500_000_000),
            height: 720,
            width: 1280,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: 1280 * 4,
            data: vec![0; 16],
        };
        put(&mut w, raw, 1_500_000_000, &cdr_bytes(&bad));
        w.finish().unwrap();
    }
    let mcap_arg = p.to_str().unwrap();
    let rig = arg("synth/tags_9005.rig.json");
    let families = "tagStandard41h12,tag36h11";
    let r = run(&["tag-pose", "--mcap", mcap_arg, "--rig", &rig, "--tag-size", "0.1", "--family", families], None);
    assert_eq!(r.code, 1, "the bad frame fails the batch at the end: {}", r.stderr);
    let lines: Vec<Value> = r.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let frames: Vec<&str> = lines.iter().map(|l| l["frame"].as_str().unwrap()).collect();
    assert_eq!(frames, ["1000000000", "1500000000", "2000000000"], "log-time order");
    assert!(lines[1]["error"]["message"].as_str().unwrap().contains("32FC1"));
    let counts: Vec<usize> = [0, 2].iter().map(|&i| lines[i]["tags"].as_array().unwrap().len()).collect();
    let truth_counts: Vec<usize> = scenes
        .iter()
        .map(|s| {
            let t: Value =
                serde_json::from_str(&std::fs::read_to_string(data(&format!("synth/{s}.truth.json"))).unwrap())
                    .unwrap();
            t["tags"].as_array().unwrap().len()
        })
        .collect();
    assert_eq!(counts, truth_counts);
    // The compressed topic gives the same tags at the same corners.
    let c = run(
        &[
            "tag-pose",
            "--mcap",
            mcap_arg,
            "--rig",
            &rig,
            "--tag-size",
            "0.1",
            "--family",
            families,
            "--rgb-topic",
            "/camera/camera/color/image_raw/compressed",
            "--out-mcap",
            dir.path().join("out.mcap").to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(c.code, 0, "{}", c.stderr);
    let clines: Vec<Value> = c.stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(clines.len(), 2);
    assert_eq!(clines[0]["tags"], lines[0]["tags"]);
    assert_eq!(clines[1]["tags"], lines[2]["tags"]);
    // --out-mcap draws each tag's outline at its corners (Foxglove's pixel origin is 0.5 px off ours) and its axes.
    let out = std::fs::read(dir.path().join("out.mcap")).unwrap();
    let mut drawn = Vec::new();
    for m in mcap::MessageStream::new(&out).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/freightsense/tag-pose/annotations" {
            assert_eq!(m.channel.schema.as_ref().unwrap().name, "foxglove.ImageAnnotations");
            drawn.push((m.log_time, serde_json::from_slice::<Value>(&m.data).unwrap()));
        }
    }
    assert_eq!(drawn.len(), 2);
    for ((t, a), result) in drawn.iter().zip(&clines) {
        assert_eq!(*t, result["timestamp_ns"].as_u64().unwrap());
        let tags = result["tags"].as_array().unwrap();
        let outlines: Vec<&Value> = a["points"].as_array().unwrap().iter().filter(|p| p["type"] == 2).collect();
        assert_eq!((outlines.len(), a["texts"].as_array().unwrap().len()), (tags.len(), tags.len()));
        for (o, tag) in outlines.iter().zip(tags) {
            for (p, c) in o["points"].as_array().unwrap().iter().zip(tag["corners_px"].as_array().unwrap()) {
                let d = |k: &str, i| p[k].as_f64().unwrap() - 0.5 - c[i].as_f64().unwrap();
                assert!(d("x", 0).abs() < 1e-9 && d("y", 1).abs() < 1e-9, "{p} vs {c}");
            }
        }
        let axes = a["points"].as_array().unwrap().iter().filter(|p| p["type"] == 4).count();
        assert_eq!(axes, 3 * tags.iter().filter(|t| t["position_m"].is_array()).count());
    }
    // An unknown topic lists the ones there.
    let u = run(&["tag-pose", "--mcap", mcap_arg, "--rig", &rig, "--tag-size", "0.1", "--rgb-topic", "/x"], None);
    assert_fails(&u, 2, &["/x", "/camera/camera/color/image_raw"]);
}

#[test]
fn the_contrast_floor_keeps_every_tag_of_the_reference_floor_and_a_floor_above_the_tags_finds_none() {
    let base = ["tag-pose", "--rgb", &arg("synth/tags_9005.rgb.png"), "--rig", &arg("synth/tags_9005.rig.json")];
    let with = |floor: &str| {
        let mut a = base.to_vec();
        a.extend(["--tag-size", "0.1", "--family", "tagStandard41h12,tag36h11", "--min-contrast", floor]);
        tag_pose(&a)["tags"].clone()
    };
    let auto = with("auto");
    assert!(auto.as_array().unwrap().len() >= 2, "{auto}");
    // The automatic floor (8σ of this image's noise) finds exactly what the
    // reference library's 5 grey levels do, corners and all.
    assert_eq!(auto, with("5"));
    assert_eq!(with("255"), serde_json::json!([]));
    let mut a = base.to_vec();
    a.extend(["--tag-size", "0.1", "--min-contrast", "high"]);
    let r = run(&a, None);
    assert_eq!(r.code, 2);
    assert!(
        r.stderr.contains("'high' for '--min-contrast") && r.stderr.contains("neither `auto` nor a grey level"),
        "{}",
        r.stderr
    );
}

#[test]
#[ignore = "slow sweep: cargo test --locked -- --ignored"]
fn the_second_pass_adds_hard_case_tags_and_no_false_positive() {
    // Every scene a hard case (seeds no parameter was chosen on).
    let opts = TagSceneOptions { hard_fraction: 1.0, ..Default::default() };
    let eval = |second_pass| {
        let params = DetectorParams { families: opts.families.clone(), second_pass, ..Default::default() };
        evaluate_tags(9400, 60, &opts, &D455Noise::default(), &params, &PoseParams::default())
    };
    let (lib, both) = (eval(false), eval(true));
    assert_eq!((lib.false_positives, both.false_positives), (0, 0));
    for h in ["glare", "cable", "blur"] {
        let recall =
            |e: &freightsense_synth::tag_eval::TagEval| e.only(|r| r.hard.map(|x| x.name()) == Some(h)).recall();
        let n = lib.only(|r| r.hard.map(|x| x.name()) == Some(h)).rows.len();
        println!("{h}: {n} tags, library {:.3}, with the second pass {:.3}", recall(&lib), recall(&both));
        assert!(recall(&both) >= recall(&lib), "{h}: the second pass lost a tag");
    }
    let cable =
        |e: &freightsense_synth::tag_eval::TagEval| e.only(|r| r.hard.map(|x| x.name()) == Some("cable")).recall();
    assert!(cable(&both) >= cable(&lib) + 0.15, "cable: {:.3} against {:.3}", cable(&both), cable(&lib));
    // The tags both find are the same tags with the same corners.
    for (a, b) in lib.rows.iter().zip(&both.rows).filter(|(a, _)| a.found) {
        assert!(b.found && (a.corner_err_px - b.corner_err_px).abs() < 1e-9, "{a:?} / {b:?}");
    }
}

#[test]
fn a_tag_a_cable_crosses_is_found_by_the_second_pass_and_says_so() {
    // Generated scene 9020 (dev split): a 2–4 px cable across the first tag's
    // border, which the reference library's decoder gives up on.
    let dir = tempfile::tempdir().unwrap();
    let scene = freightsense_synth::tags::TagScene::sample(9020, &TagSceneOptions::default());
    assert_eq!(scene.hard.map(|h| h.name()), Some("cable"));
    let truth = scene.write(dir.path(), "s", &D455Noise::default()).unwrap();
    let cabled = &truth["tags"][0];
    let p = |s: &str| dir.path().join(s).to_str().unwrap().to_string();
    let (viz, rgb, rig) = (p("v.png"), p("s.rgb.png"), p("s.rig.json"));
    let run_with = |extra: &[&str]| {
        let mut a = vec!["tag-pose", "--rgb", &rgb[..], "--rig", &rig[..]];
        a.extend(["--tag-size", "0.1", "--family", "tagStandard41h12,tag36h11"]);
        a.extend(extra);
        tag_pose(&a)["tags"].as_array().unwrap().clone()
    };
    let is_cabled = |t: &Value| t["id"] == cabled["id"] && t["family"] == cabled["family"];
    let first_only = run_with(&["--no-second-pass"]);
    assert!(!first_only.iter().any(is_cabled), "the library alone finds it: {first_only:?}");
    assert!(first_only.iter().all(|t| t["pass"] == "first" && t["erased_cell_count"] == 0));
    let both = run_with(&["--viz", &viz]);
    let t = both.iter().find(|t| is_cabled(t)).expect("the second pass finds the cabled tag");
    assert_eq!(t["pass"], "second");
    // Its corners are the true ones (refined on the closed image).
    let truth_c: Vec<[f64; 2]> = serde_json::from_value(cabled["corners_px"].clone()).unwrap();
    let found_c: Vec<[f64; 2]> = serde_json::from_value(t["corners_px"].clone()).unwrap();
    for (a, b) in found_c.iter().zip(&truth_c) {
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1.0, "corner {a:?} vs truth {b:?}");
    }
    // Nothing else is added: every other tag is the first pass's, as before.
    assert_eq!(both.len(), first_only.len() + 1);
    assert!(image::open(&viz).is_ok());
}

#[test]
fn on_frames_from_a_camera_pipeline_the_automatic_floor_still_rises_and_keeps_every_tag() {
    // Mosaic noise, demosaicing, sharpening and JPEG correlate the noise
    // over a few pixels; a pixel-scale noise estimate read a quarter of it
    // and dropped the floor to the reference's 5 (no speed-up left).
    let opts = TagSceneOptions { camera_pipeline: true, ..Default::default() };
    let detect = |floor: MinContrast, gray: &image::GrayImage| {
        let params = DetectorParams { families: opts.families.clone(), min_contrast: floor, ..Default::default() };
        let found = Detector::new(&params).unwrap().detect(gray);
        found.iter().map(|d| (d.family, d.id, d.corners_px.map(|c| (c.x, c.y)))).collect::<Vec<_>>()
    };
    for seed in 9000..9008 {
        let gray = gray_bt601(&freightsense_synth::tags::TagScene::sample(seed, &opts).render(&D455Noise::default()));
        let floor = MinContrast::Auto.for_image(&gray);
        assert!(floor > MinContrast::REFERENCE + 2, "seed {seed}: floor {floor}");
        assert_eq!(detect(MinContrast::Auto, &gray), detect(MinContrast::Grey(5), &gray), "seed {seed}");
    }
}
