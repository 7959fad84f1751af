//! Times the kernels of `hough-angle` (one thread) on a region of a colour
//! frame, for the OpenCV comparison in benches/peers/.
//!
//! `cargo run --release --example hough_timing -- RGB U,V,W,H [REPEAT] [RIG OBB_JSON]`
//! prints `canny_ms hough_ms edge_pixels lines [as_run_ms]` (medians over
//! REPEAT runs): Canny and Hough over the whole region, and with a rig and a
//! `cloud-obb` result also the image path as `hough-angle --roi-from` runs it
//! (Canny, the outline band, Hough, side matching, the top-plane mapping).

use freightsense::hough_angle::edges::{CannyParams, Roi, canny};
use freightsense::hough_angle::hough::{HoughParams, hough_lines};
use freightsense::hough_angle::{CloudBox, ImageParams, View, box_in_image, image_path};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rgb = image::open(&args[0]).expect("a colour image").to_rgb8();
    let r: Vec<u32> = args[1].split(',').map(|x| x.parse().expect("u,v,w,h")).collect();
    let roi = Roi { u: r[0], v: r[1], w: r[2], h: r[3] };
    let repeat: usize = args.get(2).and_then(|x| x.parse().ok()).unwrap_or(21);
    let (mut tc, mut th) = (Vec::new(), Vec::new());
    let (mut n_edges, mut n_lines) = (0, 0);
    for _ in 0..repeat {
        let t = Instant::now();
        let e = canny(&rgb, roi, &CannyParams::default());
        tc.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let lines = hough_lines(&e, &HoughParams::default());
        th.push(t.elapsed().as_secs_f64() * 1e3);
        (n_edges, n_lines) = (e.pixels.len(), lines.len());
    }
    print!("{:.3} {:.3} {n_edges} {n_lines}", median(tc), median(th));
    if let (Some(rig), Some(obb)) = (args.get(3), args.get(4)) {
        let rig = freightsense::io::rig::Rig::load(std::path::Path::new(rig)).expect("a rig");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(obb).expect("the cloud-obb JSON")).expect("JSON");
        let b: CloudBox = serde_json::from_value(v["boxes"][0].clone()).expect("a box");
        let rows: [[f64; 4]; 4] = serde_json::from_value(v["camera_to_platform"].clone()).expect("a transform");
        let t = freightsense::io::rig::isometry_from_rows(&rows, "camera_to_platform").expect("a rigid transform");
        let view = View { camera: &rig.camera, camera_to_platform: &t };
        let mut ta = Vec::new();
        for _ in 0..repeat {
            let t0 = Instant::now();
            let (outline, roi) = box_in_image(&view, &b, 20.0).expect("the box is in view");
            let r =
                image_path(&rgb, roi, Some(&outline), Some((&view, b.center_m[2])), b.square, &ImageParams::default());
            ta.push(t0.elapsed().as_secs_f64() * 1e3);
            assert!(r.yaw_deg.is_some());
        }
        print!(" {:.3}", median(ta));
    }
    println!();
}
