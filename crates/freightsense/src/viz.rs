//! Overlays for people: PNG pictures of what an algorithm found.

use crate::cloud_obb::boxfit::BoxesResult;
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

/// The colour frame with, per region: its rectangle (yellow), edge pixels
/// (cyan), Hough lines' segments (blue), the sides matched to the box
/// (green) and the long edge (red).
pub fn hough_overlay(rgb: &RgbImage, results: &[crate::hough_angle::ImageResult]) -> RgbImage {
    use imageproc::drawing::draw_hollow_rect_mut;
    use imageproc::rect::Rect;
    let mut img = rgb.clone();
    for r in results {
        let roi = r.roi_px;
        draw_hollow_rect_mut(&mut img, Rect::at(roi.u as i32, roi.v as i32).of_size(roi.w, roi.h), Rgb([240, 228, 66]));
        for e in &r.edges.pixels {
            let (u, v) = (e.u.round() as u32, e.v.round() as u32);
            if u < img.width() && v < img.height() {
                img.put_pixel(u, v, Rgb([86, 220, 233]));
            }
        }
        let seg = |img: &mut RgbImage, a: [f64; 2], b: [f64; 2], c: [u8; 3], thick: bool| {
            for o in if thick { [-1.0f32, 0.0, 1.0].as_slice() } else { [0.0f32].as_slice() } {
                draw_line_segment_mut(img, (a[0] as f32 + o, a[1] as f32), (b[0] as f32 + o, b[1] as f32), Rgb(c));
                draw_line_segment_mut(img, (a[0] as f32, a[1] as f32 + o), (b[0] as f32, b[1] as f32 + o), Rgb(c));
            }
        };
        for l in &r.lines {
            for s in &l.segments {
                seg(&mut img, s.start_px, s.end_px, [0, 114, 178], false);
            }
        }
        for line in r.sides.iter().filter_map(|s| r.lines.get(s.line)) {
            let (a, b) = line.extent();
            seg(&mut img, a, b, [0, 200, 115], true);
        }
        if let Some(line) = r.long_edge.and_then(|l| r.lines.get(l)) {
            let (a, b) = line.extent();
            seg(&mut img, a, b, [230, 40, 40], true);
        }
    }
    img
}

/// The colour frame with each fused box's top outline (white) and, from its
/// centre, the cloud's yaw (orange), the image's (cyan) and the fused one
/// (white), each drawn along the box's long side.
pub fn fuse_overlay(rgb: &RgbImage, view: &crate::hough_angle::View, fused: &[crate::fuse::FusedBox]) -> RgbImage {
    use crate::hough_angle::CloudBox;
    use nalgebra::Point3;
    let mut img = rgb.clone();
    for f in fused {
        let b = CloudBox { yaw_deg: f.yaw_deg, square: f.square, center_m: f.center_m, size_m: f.size_m };
        let corners: Vec<_> = b.top_corners().iter().filter_map(|c| view.project(c)).collect();
        if corners.len() == 4 {
            for s in 0..4 {
                let (p, q) = (corners[s], corners[(s + 1) % 4]);
                draw_line_segment_mut(
                    &mut img,
                    (p.x as f32, p.y as f32),
                    (q.x as f32, q.y as f32),
                    Rgb([255, 255, 255]),
                );
            }
        }
        let c = Point3::new(f.center_m[0], f.center_m[1], f.center_m[2]);
        let ray = |yaw: f64, colour: [u8; 3], img: &mut RgbImage| {
            let r = 0.5 * f.size_m[0];
            let e = Point3::new(c.x + r * yaw.to_radians().cos(), c.y + r * yaw.to_radians().sin(), c.z);
            if let (Some(p), Some(q)) = (view.project(&c), view.project(&e)) {
                for o in [-1.0f32, 0.0, 1.0] {
                    draw_line_segment_mut(img, (p.x as f32 + o, p.y as f32), (q.x as f32 + o, q.y as f32), Rgb(colour));
                }
            }
        };
        ray(f.cloud_yaw_deg, [230, 159, 0], &mut img);
        if let Some(y) = f.image_yaw_deg {
            ray(y, [86, 220, 233], &mut img);
        }
        ray(f.yaw_deg, [255, 255, 255], &mut img);
        if let Some(p) = view.project(&c) {
            draw_filled_circle_mut(&mut img, (p.x as i32, p.y as i32), 3, Rgb([255, 255, 255]));
        }
    }
    img
}

/// Glyphs 3 × 5 for the labels of [`height_overlay`] (rows top down, bit 2 = left).
const GLYPHS: [(char, [u8; 5]); 15] = [
    ('0', [7, 5, 5, 5, 7]),
    ('1', [2, 6, 2, 2, 7]),
    ('2', [7, 1, 7, 4, 7]),
    ('3', [7, 1, 7, 1, 7]),
    ('4', [5, 5, 7, 1, 1]),
    ('5', [7, 4, 7, 1, 7]),
    ('6', [7, 4, 7, 5, 7]),
    ('7', [7, 1, 1, 1, 1]),
    ('8', [7, 5, 7, 5, 7]),
    ('9', [7, 5, 7, 1, 7]),
    ('.', [0, 0, 0, 0, 2]),
    ('-', [0, 0, 7, 0, 0]),
    ('L', [4, 4, 4, 4, 7]),
    ('m', [0, 0, 7, 7, 5]),
    ('?', [7, 1, 3, 0, 2]),
];

/// Writes `text` with the 3 × 5 glyphs scaled by `scale`, on a dark backing.
fn draw_label(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: i64, color: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let mut put = |px: i64, py: i64, c: [u8; 3]| {
        if px >= 0 && py >= 0 && px < w && py < h {
            img.put_pixel(px as u32, py as u32, Rgb(c));
        }
    };
    let width = text.chars().count() as i64 * 4 * scale;
    for py in y - scale..y + 6 * scale {
        for px in x - scale..x + width {
            put(px, py, [0, 0, 0]);
        }
    }
    for (k, ch) in text.chars().enumerate() {
        let Some((_, rows)) = GLYPHS.iter().find(|(c, _)| *c == ch) else { continue };
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            put(x + (k as i64 * 4 + col) * scale + dx, y + r as i64 * scale + dy, color);
                        }
                    }
                }
            }
        }
    }
}

/// A colour ramp (blue, cyan, green, yellow, red) for `t` in [0, 1].
fn ramp(t: f64) -> [u8; 3] {
    let stops =
        [[40.0, 40.0, 160.0], [0.0, 170.0, 220.0], [40.0, 190.0, 60.0], [240.0, 220.0, 40.0], [220.0, 40.0, 30.0]];
    let x = t.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
    let (i, f) = ((x.floor() as usize).min(stops.len() - 2), x - x.floor());
    let c = |k: usize| stops[i][k] + (stops[i + 1][k] - stops[i][k]) * f;
    [c(0) as u8, c(1) as u8, c(2) as u8]
}

/// The frame with each detection's box in its class's colour (by the
/// class's index in `classes`) and its score above it.
pub fn detection_overlay(
    rgb: &RgbImage,
    detections: &[crate::height_layers::Detection],
    classes: &[String],
) -> RgbImage {
    let mut img = rgb.clone();
    let (w, h) = (img.width() as f64, img.height() as f64);
    for d in detections {
        let k = classes.iter().position(|c| *c == d.class).unwrap_or(classes.len());
        let c = PALETTE[k % PALETTE.len()];
        let [x1, y1, x2, y2] = d.bbox_px.map(|v| v.max(0.0));
        let (x2, y2) = (x2.min(w), y2.min(h));
        if x2 - x1 < 1.0 || y2 - y1 < 1.0 {
            continue;
        }
        for inset in 0..2u32 {
            let (u0, v0) = (x1 as i32 + inset as i32, y1 as i32 + inset as i32);
            let (bw, bh) = ((x2 - x1) as u32, (y2 - y1) as u32);
            if bw > 2 * inset && bh > 2 * inset {
                let rect = imageproc::rect::Rect::at(u0, v0).of_size(bw - 2 * inset, bh - 2 * inset);
                imageproc::drawing::draw_hollow_rect_mut(&mut img, rect, Rgb(c));
            }
        }
        let label = format!("{} {:.2}", d.class, d.score.unwrap_or(0.0));
        draw_label(&mut img, x1 as i64 + 3, (y1 as i64 - 12).max(0), &label, 2, c);
    }
    img
}

/// The height map of a frame in colour (blue at the platform to red at
/// `max_height_m`; black where there is no depth), each detection's box in
/// its layer's colour with its height in metres and its layer (`0.26 L1`).
pub fn height_overlay(
    depth: &crate::depth::DepthImage,
    rays: &crate::height_layers::Rays,
    frame: &crate::height_layers::FrameResult,
    max_height_m: f64,
) -> RgbImage {
    let mut img = RgbImage::new(depth.width, depth.height);
    let m = &frame.model;
    for v in 0..depth.height {
        for u in 0..depth.width {
            if let Some(z) = depth.metres(u, v) {
                let (x, y) = rays.at(u, v);
                let h = m.height(&nalgebra::Point3::new(x * z, y * z, z));
                img.put_pixel(u, v, Rgb(if h < -0.05 { [60, 60, 60] } else { ramp(h / max_height_m) }));
            }
        }
    }
    let layer_color = |l: Option<u32>| match l {
        Some(1) => [255, 255, 255],
        Some(2) => [255, 150, 0],
        Some(_) => [255, 60, 200],
        None => [140, 140, 140],
    };
    for o in &frame.objects {
        let Some(r) = o.roi.filter(|r| r.u1 > r.u0 && r.v1 > r.v0) else { continue };
        let c = layer_color(o.layer);
        let rect = imageproc::rect::Rect::at(r.u0 as i32, r.v0 as i32).of_size(r.u1 - r.u0, r.v1 - r.v0);
        imageproc::drawing::draw_hollow_rect_mut(&mut img, rect, Rgb(c));
        if r.u1 - r.u0 > 4 && r.v1 - r.v0 > 4 {
            let inner =
                imageproc::rect::Rect::at(r.u0 as i32 + 1, r.v0 as i32 + 1).of_size(r.u1 - r.u0 - 2, r.v1 - r.v0 - 2);
            imageproc::drawing::draw_hollow_rect_mut(&mut img, inner, Rgb(c));
        }
        let label = match (o.stats, o.layer) {
            (Some(s), Some(l)) => format!("{:.2}m L{l}", s.height_m),
            _ => "?".to_string(),
        };
        draw_label(&mut img, r.u0 as i64 + 4, r.v0 as i64 + 4, &label, 3, c);
    }
    img
}

/// A top view of an omni-wheel platform (`+x` right, `+y` up): modules
/// (active ones lit), wheels (edge wheels red), the box outline, and each
/// commanded wheel's speed as an arrow along its drive direction (the plan's
/// first phase, full length at the wheel's max rpm).
pub fn platform_view(
    platform: &crate::plan_wheels::Platform,
    pose: &crate::plan_wheels::BoxFootprint,
    plan: &crate::plan_wheels::Plan,
    width_px: u32,
) -> RgbImage {
    let (lo, hi) = platform.extent();
    let pad = 0.05;
    let scale = width_px as f64 / (hi[0] - lo[0] + 2.0 * pad);
    // A platform far longer than wide is drawn cut at 4096 px rather than allocated whole.
    let height_px = ((hi[1] - lo[1] + 2.0 * pad) * scale).ceil().clamp(16.0, 4096.0) as u32;
    let mut img = RgbImage::from_pixel(width_px, height_px, Rgb([24, 24, 28]));
    let to_px = |x: f64, y: f64| (((x - lo[0] + pad) * scale) as f32, ((hi[1] + pad - y) * scale) as f32);
    let active: std::collections::HashSet<u32> = plan.modules.iter().filter(|m| m.active).map(|m| m.id).collect();
    for m in &platform.modules {
        let half = m.radius_m / std::f64::consts::SQRT_2;
        let (x0, y0) = to_px(m.center_m[0] - half, m.center_m[1] + half);
        let side = (2.0 * half * scale) as u32;
        let color = if active.contains(&m.id) { Rgb([60, 90, 60]) } else { Rgb([44, 44, 50]) };
        let rect = imageproc::rect::Rect::at(x0 as i32 + 1, y0 as i32 + 1)
            .of_size(side.saturating_sub(2).max(1), side.saturating_sub(2).max(1));
        imageproc::drawing::draw_filled_rect_mut(&mut img, rect, color);
    }
    for w in &platform.wheels {
        let (u, v) = to_px(w.position_m[0], w.position_m[1]);
        let c = if w.edge { Rgb([200, 70, 60]) } else { Rgb([150, 150, 160]) };
        draw_filled_circle_mut(&mut img, (u as i32, v as i32), 3, c);
    }
    let corners = pose.corners();
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        draw_line_segment_mut(&mut img, to_px(a[0], a[1]), to_px(b[0], b[1]), Rgb([255, 255, 255]));
    }
    if let Some(phase) = plan.phases.first() {
        for cmd in &phase.wheels {
            let Some(w) = platform.wheels.iter().find(|w| w.id == cmd.id) else { continue };
            let len = 0.08 * cmd.speed_rpm / w.max_rpm;
            let (x, y) = (w.position_m[0], w.position_m[1]);
            let tip = (x + w.drive_dir[0] * len, y + w.drive_dir[1] * len);
            draw_line_segment_mut(&mut img, to_px(x, y), to_px(tip.0, tip.1), Rgb([240, 200, 40]));
            draw_filled_circle_mut(
                &mut img,
                {
                    let (u, v) = to_px(tip.0, tip.1);
                    (u as i32, v as i32)
                },
                2,
                Rgb([240, 200, 40]),
            );
        }
    }
    img
}

/// The frame dimmed, each tag's outline (green when its pose is sure, orange
/// when ambiguous, grey without a pose), its first corner marked, its id, and
/// its axes projected from the pose (x red, y green, z blue, half a side long).
pub fn tag_overlay(
    rgb: &RgbImage,
    camera: &crate::camera::CameraModel,
    tags: &[crate::tag_pose::Observation],
) -> RgbImage {
    let mut img = rgb.clone();
    for p in img.pixels_mut() {
        p.0 = p.0.map(|c| (c as u16 * 3 / 5) as u8);
    }
    for o in tags {
        let d = &o.detection;
        let c = match (&o.pose, o.ambiguous) {
            (None, _) => [170, 170, 170],
            (Some(_), true) => [255, 150, 0],
            (Some(_), false) => [60, 230, 90],
        };
        // The second pass's tags get a second outline 3 px inside the first.
        let insets: &[f64] = if d.pass == crate::tag_pose::Pass::Second { &[0.0, 3.0] } else { &[0.0] };
        for &inset in insets {
            let q = d.corners_px.map(|p| {
                let towards = d.center_px - p;
                p + towards * (inset / towards.norm().max(1.0))
            });
            for i in 0..4 {
                let (a, b) = (q[i], q[(i + 1) % 4]);
                draw_line_segment_mut(&mut img, (a.x as f32, a.y as f32), (b.x as f32, b.y as f32), Rgb(c));
            }
        }
        let c0 = d.corners_px[0];
        draw_filled_circle_mut(&mut img, (c0.x as i32, c0.y as i32), 3, Rgb(c));
        if let (Some(p), Some(size)) = (&o.pose, o.size_m) {
            let origin = p.tag_to_camera * nalgebra::Point3::origin();
            let axes = [
                (nalgebra::Vector3::x(), [230, 40, 40]),
                (nalgebra::Vector3::y(), [40, 230, 40]),
                (nalgebra::Vector3::z(), [60, 90, 255]),
            ];
            if let Some(o2) = camera.project(&origin) {
                for (axis, color) in axes {
                    let end = p.tag_to_camera * nalgebra::Point3::from(axis * size / 2.0);
                    if let Some(e2) = camera.project(&end) {
                        draw_line_segment_mut(
                            &mut img,
                            (o2.x as f32, o2.y as f32),
                            (e2.x as f32, e2.y as f32),
                            Rgb(color),
                        );
                    }
                }
            }
        }
        draw_label(&mut img, d.center_px.x as i64 + 6, d.center_px.y as i64 - 18, &d.id.to_string(), 3, c);
    }
    img
}

/// A trajectory plot for odometry: the path seen from above (`+x` right,
/// `+y` up, equal scale, a 10 cm grid) in white where tracked and red where
/// lost, tag resets as yellow dots, an optional true path in green; below it
/// the inlier count per frame (red bars where lost).
pub fn trajectory_plot(
    poses: &[(f64, f64)],
    lost: &[bool],
    resets: &[bool],
    inliers: &[usize],
    truth: Option<&[(f64, f64)]>,
    width_px: u32,
) -> RgbImage {
    let strip = width_px / 4;
    let (plot_w, plot_h) = (width_px, width_px * 3 / 4);
    let mut img = RgbImage::from_pixel(plot_w, plot_h + strip, Rgb([24, 24, 28]));
    let all = poses.iter().chain(truth.unwrap_or(&[]));
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for (x, y) in all {
        x0 = x0.min(*x);
        y0 = y0.min(*y);
        x1 = x1.max(*x);
        y1 = y1.max(*y);
    }
    if !x0.is_finite() {
        return img;
    }
    let margin = 20.0;
    let span = ((x1 - x0) / (plot_w as f64 - 2.0 * margin)).max((y1 - y0) / (plot_h as f64 - 2.0 * margin)).max(1e-4);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let to_px = |x: f64, y: f64| {
        ((plot_w as f64 / 2.0 + (x - cx) / span) as f32, (plot_h as f64 / 2.0 - (y - cy) / span) as f32)
    };
    let grid = 0.1;
    let mut g = (x0 / grid).floor() * grid;
    while g <= x1 + grid && (x1 - x0) / grid < 200.0 {
        draw_line_segment_mut(&mut img, to_px(g, y0 - grid), to_px(g, y1 + grid), Rgb([48, 48, 56]));
        g += grid;
    }
    let mut g = (y0 / grid).floor() * grid;
    while g <= y1 + grid && (y1 - y0) / grid < 200.0 {
        draw_line_segment_mut(&mut img, to_px(x0 - grid, g), to_px(x1 + grid, g), Rgb([48, 48, 56]));
        g += grid;
    }
    if let Some(t) = truth {
        for w in t.windows(2) {
            draw_line_segment_mut(&mut img, to_px(w[0].0, w[0].1), to_px(w[1].0, w[1].1), Rgb([0, 158, 115]));
        }
    }
    for (k, w) in poses.windows(2).enumerate() {
        let c = if lost.get(k + 1) == Some(&true) { [220, 40, 30] } else { [240, 240, 240] };
        draw_line_segment_mut(&mut img, to_px(w[0].0, w[0].1), to_px(w[1].0, w[1].1), Rgb(c));
    }
    for (k, p) in poses.iter().enumerate() {
        if resets.get(k) == Some(&true) {
            let (u, v) = to_px(p.0, p.1);
            draw_filled_circle_mut(&mut img, (u as i32, v as i32), 4, Rgb([240, 228, 66]));
        }
    }
    if let Some(p) = poses.first() {
        let (u, v) = to_px(p.0, p.1);
        draw_filled_circle_mut(&mut img, (u as i32, v as i32), 4, Rgb([86, 180, 233]));
    }
    let max = inliers.iter().copied().max().unwrap_or(0).max(1) as f64;
    let n = inliers.len().max(1) as f64;
    for (k, &c) in inliers.iter().enumerate() {
        let u0 = (k as f64 / n * plot_w as f64) as u32;
        let u1 = (((k + 1) as f64 / n * plot_w as f64) as u32).max(u0 + 1).min(plot_w);
        let is_lost = lost.get(k) == Some(&true);
        let h =
            if is_lost { strip.saturating_sub(4) } else { ((c as f64 / max) * strip.saturating_sub(8) as f64) as u32 };
        let colour = if is_lost { Rgb([220, 40, 30]) } else { Rgb([86, 180, 233]) };
        for u in u0..u1 {
            for v in (plot_h + strip - h)..(plot_h + strip) {
                img.put_pixel(u, v, colour);
            }
        }
    }
    img
}

/// A top view of an occupancy grid, `+x` right and `+y` up: unknown dark,
/// free light, occupied cells by class (body red, hanging orange, floor
/// level yellow), the cameras' feet green and the robot's origin blue.
pub fn grid_view(grid: &crate::occupancy_grid::Grid, cameras: &[[f64; 2]]) -> RgbImage {
    use crate::occupancy_grid::{CellClass, FREE};
    let l = &grid.layout;
    let px = (800 / l.width.max(l.height)).clamp(1, 16) as u32;
    let (w, h) = (l.width as u32 * px, l.height as u32 * px);
    let mut img = RgbImage::from_pixel(w, h, Rgb([50, 50, 56]));
    let mut fill = |i: usize, c: [u8; 3]| {
        let (col, row) = ((i % l.width) as u32, (i / l.width) as u32);
        for dy in 0..px {
            for dx in 0..px {
                img.put_pixel(col * px + dx, h - 1 - (row * px + dy), Rgb(c));
            }
        }
    };
    // Every occupied cell is in `cells`, drawn below in its class's colour.
    for (i, &v) in grid.data.iter().enumerate() {
        if v == FREE {
            fill(i, [225, 225, 225]);
        }
    }
    for c in &grid.cells {
        let color = match c.class {
            CellClass::Body => [200, 40, 40],
            CellClass::Hanging => [240, 140, 0],
            CellClass::FloorLevel => [230, 210, 60],
        };
        fill(c.cell[1] * l.width + c.cell[0], color);
    }
    let to_px = |x: f64, y: f64| {
        let u = (x - l.origin_m[0]) / l.resolution_m * px as f64;
        let v = h as f64 - (y - l.origin_m[1]) / l.resolution_m * px as f64;
        (u as i32, v as i32)
    };
    for c in cameras {
        draw_filled_circle_mut(&mut img, to_px(c[0], c[1]), 4, Rgb([0, 180, 60]));
    }
    let (u, v) = to_px(0.0, 0.0);
    draw_line_segment_mut(&mut img, (u as f32 - 8.0, v as f32), (u as f32 + 8.0, v as f32), Rgb([40, 90, 230]));
    draw_line_segment_mut(&mut img, (u as f32, v as f32 - 8.0), (u as f32, v as f32 + 8.0), Rgb([40, 90, 230]));
    img
}
