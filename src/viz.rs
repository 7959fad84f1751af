//! Overlays for people: PNG pictures of what an algorithm found.

use crate::cloud::boxfit::BoxesResult;
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_line_segment_mut};

const PALETTE: [[u8; 3]; 6] =
    [[230, 159, 0], [86, 180, 233], [0, 158, 115], [240, 228, 66], [0, 114, 178], [204, 121, 167]];

/// A top view of the points above the surface (grey), each box's cluster (in
/// its colour), its RANSAC edges (red) and fitted rectangle (white), with
/// platform `+x` to the right and `+y` up.
pub fn top_view(result: &BoxesResult, width_px: u32) -> RgbImage {
    let mut pts = result.kept.iter().map(|p| (p[0] as f64, p[1] as f64)).collect::<Vec<_>>();
    for b in &result.boxes {
        pts.extend(b.rect.corners().iter().map(|c| (c.x, c.y)));
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for (x, y) in &pts {
        x0 = x0.min(*x);
        y0 = y0.min(*y);
        x1 = x1.max(*x);
        y1 = y1.max(*y);
    }
    let pad = 0.05;
    let (x0, y0, x1, y1) = (x0 - pad, y0 - pad, x1 + pad, y1 + pad);
    let scale = width_px as f64 / (x1 - x0).max(1e-3);
    let height_px = ((y1 - y0) * scale).ceil().clamp(16.0, 4096.0) as u32;
    let mut img = RgbImage::from_pixel(width_px, height_px, Rgb([24, 24, 28]));
    let to_px = |x: f64, y: f64| (((x - x0) * scale) as f32, ((y1 - y) * scale) as f32);
    let dot = |img: &mut RgbImage, x: f64, y: f64, c: [u8; 3]| {
        let (u, v) = to_px(x, y);
        if u >= 0.0 && v >= 0.0 && (u as u32) < img.width() && (v as u32) < img.height() {
            img.put_pixel(u as u32, v as u32, Rgb(c));
        }
    };
    for p in &result.kept {
        dot(&mut img, p[0] as f64, p[1] as f64, [90, 90, 96]);
    }
    for (k, b) in result.boxes.iter().enumerate() {
        for p in &b.cluster {
            dot(&mut img, p[0] as f64, p[1] as f64, PALETTE[k % PALETTE.len()]);
        }
    }
    for b in &result.boxes {
        let c = b.rect.corners();
        for i in 0..4 {
            let (a, z) = (c[i], c[(i + 1) % 4]);
            draw_line_segment_mut(&mut img, to_px(a.x, a.y), to_px(z.x, z.y), Rgb([255, 255, 255]));
        }
        for e in &b.edges {
            draw_line_segment_mut(
                &mut img,
                to_px(e.start_m[0], e.start_m[1]),
                to_px(e.end_m[0], e.end_m[1]),
                Rgb([230, 40, 40]),
            );
        }
        let (u, v) = to_px(b.center_m[0], b.center_m[1]);
        draw_filled_circle_mut(&mut img, (u as i32, v as i32), 3, Rgb([255, 255, 255]));
        // The long axis from the centre, so the yaw can be read off.
        let (dx, dy) =
            (b.yaw_deg.to_radians().cos() * b.size_m[0] / 2.0, b.yaw_deg.to_radians().sin() * b.size_m[0] / 2.0);
        draw_line_segment_mut(&mut img, (u, v), to_px(b.center_m[0] + dx, b.center_m[1] + dy), Rgb([255, 255, 255]));
    }
    img
}
