//! `topics` on real MCAP files (rosbag2's own bags and the RGB-D recording of
//! real Kinect frames), and on damaged ones.

use crate::common::{arg, assert_fails, data, run};
use serde_json::Value;

fn channels(o: &Value) -> Vec<(String, String, u64)> {
    o["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["topic"].as_str().unwrap().to_string(),
                c["schema"].as_str().unwrap().to_string(),
                c["message_count"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn the_rgbd_recording_lists_the_realsense_topics() {
    let r = run(&["topics", &arg("mcap/pcl_box_floor_rgbd.mcap")], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let o = r.json();
    assert_eq!(
        (o["schema"].as_str(), o["profile"].as_str(), o["complete"].as_bool()),
        (Some("freightsense.topics.v1"), Some("ros2"), Some(true))
    );
    let mut c = channels(&o);
    c.sort();
    let want = [
        ("/camera/camera/aligned_depth_to_color/camera_info", "sensor_msgs/msg/CameraInfo", 3),
        ("/camera/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", 3),
        ("/camera/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", 3),
        ("/camera/camera/color/image_raw", "sensor_msgs/msg/Image", 3),
        ("/camera/camera/color/image_raw/compressed", "sensor_msgs/msg/CompressedImage", 3),
        ("/camera/camera/depth/color/points", "sensor_msgs/msg/PointCloud2", 1),
    ];
    assert_eq!(c, want.map(|(t, s, n)| (t.to_string(), s.to_string(), n)));
    assert_eq!(o["message_count"], 16);
    // The capture times of the PCL file names: 1355494975.814212 s, then +0.518 s.
    assert_eq!(o["start_time_ns"], 1_355_494_975_814_212_000u64);
    assert!((o["duration_s"].as_f64().unwrap() - 0.518183).abs() < 1e-6);
    assert!(
        o["channels"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["message_encoding"] == "cdr" && c["schema_encoding"] == "ros2msg")
    );
}

#[test]
fn rosbag2_bags_list_every_channel_even_an_empty_one() {
    let o = run(&["topics", &arg("mcap/talker.mcap")], None).json();
    let mut c = channels(&o);
    c.sort();
    assert_eq!(
        c,
        [
            ("/parameter_events", "rcl_interfaces/msg/ParameterEvent", 0),
            ("/rosout", "rcl_interfaces/msg/Log", 10),
            ("/topic", "std_msgs/msg/String", 10)
        ]
        .map(|(t, s, n)| (t.to_string(), s.to_string(), n))
    );
    let empty = o["channels"].as_array().unwrap().iter().find(|c| c["topic"] == "/parameter_events").unwrap().clone();
    assert!(empty["start_time_ns"].is_null());
    let o = run(&["topics", &arg("mcap/cdr_test_0.mcap")], None).json();
    assert_eq!(channels(&o).iter().map(|c| c.2).sum::<u64>(), 7);
}

#[test]
fn damaged_and_foreign_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(data("mcap/pcl_box_floor_rgbd.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let r = run(&["topics", cut.to_str().unwrap()], None);
    assert_fails(&r, 2, &["cut.mcap", "damaged at byte", "what could be read"]);
    let o = r.json();
    assert_eq!(o["complete"], false);
    let seen = o["message_count"].as_u64().unwrap();
    assert!(seen > 0 && seen < 16, "the messages before the cut are listed: {seen}");
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, "not a recording\n").unwrap();
    let r = run(&["topics", text.to_str().unwrap()], None);
    assert_fails(&r, 2, &["notes.mcap", "not an MCAP file"]);
    let r = run(&["topics", "/nonexistent/x.mcap"], None);
    assert_fails(&r, 2, &["/nonexistent/x.mcap"]);
}
