//! Times Canny + Hough (the kernels of `hough-angle`, one thread) on a region
//! of a colour frame, for the OpenCV comparison in benches/peers/.
//!
//! `cargo run --release --example hough_timing -- RGB U,V,W,H [REPEAT]` prints
//! `canny_ms hough_ms edge_pixels lines` (medians over REPEAT runs).

use freightsense::edges::{CannyParams, Roi, canny};
use freightsense::hough::{HoughParams, hough_lines};
use std::time::Instant;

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
    tc.sort_by(f64::total_cmp);
    th.sort_by(f64::total_cmp);
    println!("{:.3} {:.3} {n_edges} {n_lines}", tc[repeat / 2], th[repeat / 2]);
}
