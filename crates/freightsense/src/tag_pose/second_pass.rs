//! The second pass: tags the reference library's decoder gives up on.
//!
//! The library decodes a quad's bits against one black/white level model
//! fitted over its border and corrects at most `max_hamming` bit errors. A
//! glare spot saturates a handful of cells (black reads white), a cable
//! across the tag merges its border with the cable's outline, strong blur
//! washes a lone cell to grey: each puts the tag past that budget although
//! most of its cells are still readable. The second pass (1) removes dark
//! lines thinner than a 5-pixel square by a grey closing (a tag's cells are
//! wider, or the first pass found the tag), (2) finds the library's quads on
//! that image at half resolution, and (3) decodes each quad no first-pass tag
//! covers by reading every cell as black, white or *unknown* (saturated,
//! between the levels, outside the image) against the levels of the cells
//! around it. A code is then taken only where the chance that a random
//! pattern matches some code of the family as well (in any of four turns)
//! is no higher than at the library's own setting, with the unknown cells
//! left out of the count: an erased cell costs no error but shrinks the
//! evidence, so a tag with nine unknown cells of 36 must match the other 27
//! exactly.

use super::detector::{Family, FamilyLayout, Pass, TagDetection};
use image::GrayImage;
use nalgebra::{Matrix3, Point2, Vector2, Vector3};

/// Half the side of the closing's square, pixels: dark lines up to 4 px wide vanish.
pub const CLOSING_RADIUS_PX: u32 = 2;

/// Grey level from which a pixel counts as saturated (no reading).
pub const SATURATED: u8 = 252;

/// A cell as read from the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// Darker than its surroundings' middle level.
    Black,
    /// Brighter than its surroundings' middle level.
    White,
    /// Saturated, too close to the middle level, or outside the image.
    Unknown,
}

/// A family's codes in the form the erasure decoder compares.
#[derive(Debug, Clone)]
pub struct CodeBook {
    /// The family.
    pub family: Family,
    layout: FamilyLayout,
    /// Chance, at the library's setting, that random bits match a code.
    reference_chance: f64,
}

/// `n` choose `k` as a float (small arguments).
fn choose(n: u32, k: u32) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

impl CodeBook {
    /// The code book of a family, held to the library's false-match chance at `max_hamming`.
    pub fn new(family: Family, max_hamming: u8) -> CodeBook {
        let layout = family.layout();
        let n = layout.bits.len() as u32;
        let reference_chance = Self::chance(layout.codes.len(), n, max_hamming as u32);
        CodeBook { family, layout, reference_chance }
    }

    /// Chance that `known` random bits lie within `errors` of one of `codes`
    /// codes in one of four turns.
    fn chance(codes: usize, known: u32, errors: u32) -> f64 {
        let near: f64 = (0..=errors.min(known)).map(|i| choose(known, i)).sum();
        4.0 * codes as f64 * near / 2f64.powi(known as i32)
    }

    /// The most errors accepted with `known` cells read, if any.
    fn errors_allowed(&self, known: u32) -> Option<u32> {
        (0..=3u32)
            .rev()
            .find(|&t| t < known && Self::chance(self.layout.codes.len(), known, t) <= self.reference_chance)
    }
}

/// The homography from tag coordinates (±1 at the detection square's
/// corners) to pixels, corners in the library's quad order.
fn tag_homography(corners: &[Point2<f64>; 4]) -> Option<Matrix3<f64>> {
    let model = [Vector2::new(-1.0, -1.0), Vector2::new(1.0, -1.0), Vector2::new(1.0, 1.0), Vector2::new(-1.0, 1.0)];
    super::pose::homography4(&model, &corners.map(|c| c.coords))
}

fn project(h: &Matrix3<f64>, x: f64, y: f64) -> Point2<f64> {
    let p = h * Vector3::new(x, y, 1.0);
    Point2::new(p.x / p.z, p.y / p.z)
}

/// The cells of a quad's grid (`total_width²`, from the family's least cell
/// coordinate): each cell's grey value, `None` where unread.
struct Grid {
    n: usize,
    min: i32,
    values: Vec<Option<f64>>,
    saturated: Vec<bool>,
}

impl Grid {
    fn read(img: &GrayImage, h: &Matrix3<f64>, layout: &FamilyLayout) -> Grid {
        let (wab, n) = (layout.width_at_border as f64, layout.total_width as usize);
        let min = (layout.width_at_border - layout.total_width) / 2;
        let mut values = Vec::with_capacity(n * n);
        let mut saturated = Vec::with_capacity(n * n);
        for gy in 0..n as i32 {
            for gx in 0..n as i32 {
                // Nine samples over the cell's middle half; the median keeps a
                // sharp neighbour's blur out, and half of them saturated makes
                // the cell unread.
                let (cx, cy) = ((gx + min) as f64 + 0.5, (gy + min) as f64 + 0.5);
                let mut s = Vec::with_capacity(9);
                for dy in [-0.25, 0.0, 0.25] {
                    for dx in [-0.25, 0.0, 0.25] {
                        let t = |c: f64| 2.0 * (c / wab - 0.5);
                        let p = project(h, t(cx + dx), t(cy + dy));
                        if let Some(v) = super::refine::sample(img, p.x, p.y) {
                            s.push(v);
                        }
                    }
                }
                let bright = s.iter().filter(|&&v| v >= SATURATED as f64).count();
                saturated.push(2 * bright > s.len());
                if s.len() < 9 {
                    values.push(None);
                    continue;
                }
                s.sort_by(f64::total_cmp);
                values.push(Some(s[4]));
            }
        }
        Grid { n, min, values, saturated }
    }

    fn saturated_at(&self, x: i32, y: i32) -> bool {
        let (gx, gy) = (x - self.min, y - self.min);
        gx >= 0
            && gy >= 0
            && gx < self.n as i32
            && gy < self.n as i32
            && self.saturated[gy as usize * self.n + gx as usize]
    }

    /// Makes the saturated cells unread (the printed white is not clipped,
    /// so a clipped cell is light from elsewhere), or ordinary (the white
    /// itself clips, and a clipped cell is just white).
    fn judge_saturation(&mut self, white_clips: bool) {
        for (v, s) in self.values.iter_mut().zip(self.saturated.iter_mut()) {
            if white_clips {
                *s = false;
            } else if *s {
                *v = None;
            }
        }
    }

    /// The read values of the cells just outside and just inside the detection square's edge.
    fn rings(&self, wab: i32, ring: impl Fn(i32, i32, i32) -> bool) -> (Vec<f64>, Vec<f64>) {
        let (mut outer, mut inner) = (Vec::new(), Vec::new());
        for y in -1..=wab {
            for x in -1..=wab {
                let Some(v) = self.at(x, y) else { continue };
                if ring(x, y, -1) {
                    outer.push(v);
                } else if ring(x, y, 0) {
                    inner.push(v);
                }
            }
        }
        (outer, inner)
    }

    fn at(&self, x: i32, y: i32) -> Option<f64> {
        let (gx, gy) = (x - self.min, y - self.min);
        if gx < 0 || gy < 0 || gx >= self.n as i32 || gy >= self.n as i32 {
            return None;
        }
        self.values[gy as usize * self.n + gx as usize]
    }
}

/// Reads the cells of a quad and decodes them with erasures: the tag, its
/// `hamming` the known data cells that disagree with the code and
/// `erased_cells` the data cells left unread; `None` when the border does
/// not hold or no code is sure enough.
pub fn decode_quad(img: &GrayImage, corners: &[Point2<f64>; 4], book: &CodeBook) -> Option<TagDetection> {
    let layout = &book.layout;
    let h = tag_homography(corners)?;
    let mut grid = Grid::read(img, &h, layout);
    let wab = layout.width_at_border;
    // The rings either side of the detection square's edge: white outside
    // and black inside for the classic families, the reverse for the
    // standard ones.
    let ring = |x: i32, y: i32, k: i32| {
        let (lo, hi) = (k, wab - 1 - k);
        (x == lo || x == hi || y == lo || y == hi) && (lo..=hi).contains(&x) && (lo..=hi).contains(&y)
    };
    let (mut outer, mut inner) = grid.rings(wab, ring);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    if outer.is_empty() || inner.is_empty() {
        return None;
    }
    let printed_white = if layout.reversed_border { median(&mut inner) } else { median(&mut outer) };
    grid.judge_saturation(printed_white >= SATURATED as f64);
    let (mut outer, mut inner) = grid.rings(wab, ring);
    let (outer_n, inner_n) = (4 * (wab + 1) as usize, 4 * (wab - 1) as usize);
    if 2 * outer.len() < outer_n || 2 * inner.len() < inner_n {
        return None;
    }
    let (o, i) = (median(&mut outer), median(&mut inner));
    let (white, black) = if layout.reversed_border { (i, o) } else { (o, i) };
    let contrast = white - black;
    if contrast < 20.0 {
        return None;
    }
    // Each cell against the middle of its 3×3 neighbourhood's extremes when
    // they span a black/white step (a glare's slope moves both), else against
    // the border's levels.
    let read = |x: i32, y: i32| -> (Cell, f64) {
        let Some(v) = grid.at(x, y) else { return (Cell::Unknown, 0.0) };
        let (mut lo, mut hi, mut unread_beside) = (f64::MAX, f64::MIN, false);
        for dy in -1..=1 {
            for dx in -1..=1 {
                if let Some(u) = grid.at(x + dx, y + dy) {
                    lo = lo.min(u);
                    hi = hi.max(u);
                }
                unread_beside |= grid.saturated_at(x + dx, y + dy);
            }
        }
        let mid = if hi - lo >= 0.5 * contrast { 0.5 * (hi + lo) } else { 0.5 * (white + black) };
        let d = v - mid;
        // Light only adds: a white reading beside a saturated cell may be a
        // black cell in the glare's halo, a black one is sure.
        if d.abs() < 0.15 * contrast || (d > 0.0 && unread_beside) {
            (Cell::Unknown, d)
        } else if d > 0.0 {
            (Cell::White, d)
        } else {
            (Cell::Black, d)
        }
    };
    // Every cell read once; the rings and the four turns look them up.
    let cells: Vec<(Cell, f64)> = (0..grid.n as i32)
        .flat_map(|gy| (0..grid.n as i32).map(move |gx| (gx, gy)))
        .map(|(gx, gy)| read(gx + grid.min, gy + grid.min))
        .collect();
    let classify = |x: i32, y: i32| {
        let (gx, gy) = (x - grid.min, y - grid.min);
        let inside = (0..grid.n as i32).contains(&gx) && (0..grid.n as i32).contains(&gy);
        if inside { cells[gy as usize * grid.n + gx as usize] } else { (Cell::Unknown, 0.0) }
    };
    // The rings must read as they are printed.
    let (mut ring_known, mut ring_wrong) = (0, 0);
    for y in -1..=wab {
        for x in -1..=wab {
            let expect_white = if ring(x, y, -1) {
                !layout.reversed_border
            } else if ring(x, y, 0) {
                layout.reversed_border
            } else {
                continue;
            };
            match classify(x, y).0 {
                Cell::Unknown => {}
                c => {
                    ring_known += 1;
                    ring_wrong += ((c == Cell::White) != expect_white) as u32;
                }
            }
        }
    }
    if 2 * ring_known < (outer_n + inner_n) as u32 || 8 * ring_wrong > ring_known {
        return None;
    }
    // The data cells in each of the four turns: turn r reads bit (x, y) at
    // the cell the tag frame turned by r·90° puts it on.
    let nbits = layout.bits.len();
    let turn = |(x, y): (i32, i32)| (wab - 1 - y, x);
    let mut best: Option<(u32, u32, usize, usize, f32)> = None; // errors, erased, turn, code, margin
    let mut second_errors = u32::MAX;
    for r in 0..4 {
        let (mut value, mut known) = (0u64, 0u64);
        let (mut ws, mut wn, mut bs, mut bn) = (0.0, 0u32, 0.0, 0u32);
        for (i, &bit) in layout.bits.iter().enumerate() {
            let mut p = bit;
            for _ in 0..r {
                p = turn(p);
            }
            let shift = nbits - 1 - i;
            match classify(p.0, p.1) {
                (Cell::White, d) => {
                    value |= 1 << shift;
                    known |= 1 << shift;
                    ws += d;
                    wn += 1;
                }
                (Cell::Black, d) => {
                    known |= 1 << shift;
                    bs -= d;
                    bn += 1;
                }
                (Cell::Unknown, _) => {}
            }
        }
        let k = known.count_ones();
        let margin = (ws / wn.max(1) as f64).min(bs / bn.max(1) as f64) as f32;
        for (c, &code) in layout.codes.iter().enumerate() {
            let e = ((code ^ value) & known).count_ones();
            match best {
                Some((be, ..)) if e >= be => second_errors = second_errors.min(e),
                _ => {
                    if let Some((be, ..)) = best {
                        second_errors = second_errors.min(be);
                    }
                    best = Some((e, nbits as u32 - k, r, c, margin));
                }
            }
        }
    }
    let (errors, erased, r, c, margin) = best?;
    let allowed = book.errors_allowed(nbits as u32 - erased)?;
    // Sure only when no other code or turn comes near.
    if errors > allowed || second_errors < errors + 3 {
        return None;
    }
    // The library's corner order for the turn: the tag frame's (-1, 1),
    // (1, 1), (1, -1), (-1, -1) through the homography composed with it.
    let rot = |(x, y): (f64, f64)| (0..r).fold((x, y), |(x, y), _| (-y, x));
    let corner = |x: f64, y: f64| {
        let (u, v) = rot((x, y));
        project(&h, u, v)
    };
    let corners_px = [corner(-1.0, 1.0), corner(1.0, 1.0), corner(1.0, -1.0), corner(-1.0, -1.0)];
    Some(TagDetection {
        family: book.family,
        id: c as u32,
        hamming: errors,
        decision_margin: margin,
        corners_px,
        center_px: project(&h, 0.0, 0.0),
        pass: Pass::Second,
        erased_cells: erased,
    })
}

/// A grey closing by a `(2r + 1)²` square: dark lines thinner than the
/// square vanish, wider dark regions keep their outline.
pub fn close_square(img: &GrayImage, r: u32) -> GrayImage {
    let dilated = extreme_filter(img, r, u8::max);
    extreme_filter(&dilated, r, u8::min)
}

/// A separable `(2r + 1)²` max or min filter (edges clamp to the image),
/// written over whole rows so the compiler vectorises it. The same result
/// as imageproc's `grayscale_dilate`/`grayscale_erode` with a square mask
/// (a test checks it), which visit every mask row: 2.6 ms against 1.0 ms
/// for the closing of a 1280×720 frame, a tenth of a frame's detection.
fn extreme_filter(img: &GrayImage, r: u32, pick: impl Fn(u8, u8) -> u8 + Copy) -> GrayImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let r = r as usize;
    let src = img.as_raw();
    // Along rows: r passes of a 3-tap filter make the (2r + 1)-wide one.
    let mut rows = src.to_vec();
    let mut tmp = vec![0u8; w];
    for line in rows.chunks_exact_mut(w) {
        for _ in 0..r {
            tmp.copy_from_slice(line);
            for x in 1..w.saturating_sub(1) {
                line[x] = pick(pick(tmp[x - 1], tmp[x]), tmp[x + 1]);
            }
            if w > 1 {
                line[0] = pick(tmp[0], tmp[1]);
                line[w - 1] = pick(tmp[w - 1], tmp[w - 2]);
            }
        }
    }
    // Along columns: each output row the extreme of 2r + 1 input rows.
    let mut out = vec![0u8; w * h];
    for (y, o) in out.chunks_exact_mut(w).enumerate() {
        o.copy_from_slice(&rows[y * w..(y + 1) * w]);
        for yy in y.saturating_sub(r)..=(y + r).min(h - 1) {
            for (a, &b) in o.iter_mut().zip(&rows[yy * w..(yy + 1) * w]) {
                *a = pick(*a, b);
            }
        }
    }
    GrayImage::from_raw(w as u32, h as u32, out).expect("same size")
}

/// The image at half resolution, each pixel the mean of a 2×2 block.
pub fn half(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width() / 2, img.height() / 2);
    GrayImage::from_fn(w, h, |x, y| {
        let g = |dx, dy| img.get_pixel(2 * x + dx, 2 * y + dy)[0] as u32;
        image::Luma([((g(0, 0) + g(1, 0) + g(0, 1) + g(1, 1) + 2) / 4) as u8])
    })
}

/// Whether a point lies inside a convex quad (either winding).
pub fn inside_quad(q: &[Point2<f64>; 4], p: Point2<f64>) -> bool {
    let side = |a: Point2<f64>, b: Point2<f64>| (b - a).perp(&(p - a));
    let s: Vec<f64> = (0..4).map(|i| side(q[i], q[(i + 1) % 4])).collect();
    s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tag `id` of `family` drawn axis-aligned at `cell` pixels a cell, with its corners.
    fn drawn(family: Family, id: usize, cell: u32) -> (GrayImage, [Point2<f64>; 4]) {
        let l = family.layout();
        let cells = l.cells(id).unwrap();
        let n = l.total_width as u32;
        let margin = 3 * cell;
        let size = n * cell + 2 * margin;
        let img = GrayImage::from_fn(size, size, |x, y| {
            let (cx, cy) = (x.wrapping_sub(margin) / cell, y.wrapping_sub(margin) / cell);
            let white = !(x >= margin && y >= margin && cx < n && cy < n) || cells[(cy * n + cx) as usize];
            image::Luma([if white { 220 } else { 30 }])
        });
        let img = imageproc::filter::gaussian_blur_f32(&img, 1.0);
        let off = (n - l.width_at_border as u32) / 2;
        let lo = (margin + off * cell) as f64 - 0.5;
        let hi = (margin + (off + l.width_at_border as u32) * cell) as f64 - 0.5;
        // The library's quad order: tag (-1,-1), (1,-1), (1,1), (-1,1).
        (img, [Point2::new(lo, lo), Point2::new(hi, lo), Point2::new(hi, hi), Point2::new(lo, hi)])
    }

    #[test]
    fn a_clean_quad_decodes_to_its_id_with_no_error() {
        for (family, id) in [(Family::Tag36h11, 7), (Family::TagStandard41h12, 100)] {
            let (img, quad) = drawn(family, id, 12);
            let d = decode_quad(&img, &quad, &CodeBook::new(family, 2)).expect("decoded");
            assert_eq!((d.id, d.hamming, d.erased_cells), (id as u32, 0, 0), "{family}");
        }
    }

    #[test]
    fn every_turn_of_the_quad_gives_the_librarys_id_and_corner_order() {
        for family in [Family::Tag36h11, Family::TagStandard41h12] {
            let (img, _) = drawn(family, 33, 12);
            // The tag turned a quarter, so its top is not the image's.
            let img = image::imageops::rotate90(&img);
            let lib = super::super::Detector::new(&super::super::DetectorParams {
                families: vec![family],
                second_pass: false,
                ..Default::default()
            })
            .unwrap()
            .first_pass(&img);
            assert_eq!(lib.len(), 1, "{family}: {lib:?}");
            let c = lib[0].corners_px;
            // The library's corners (-1,1), (1,1), (1,-1), (-1,-1) are the quad
            // (-1,-1), (1,-1), (1,1), (-1,1) backwards; start it at each corner.
            let quad = [c[3], c[2], c[1], c[0]];
            for k in 0..4 {
                let q = [quad[k], quad[(k + 1) % 4], quad[(k + 2) % 4], quad[(k + 3) % 4]];
                let d = decode_quad(&img, &q, &CodeBook::new(family, 2)).expect("decoded");
                assert_eq!(d.id, 33, "{family}, start {k}");
                for (a, b) in d.corners_px.iter().zip(&c) {
                    assert!((a - b).norm() < 1e-6, "{family}, start {k}: {a} vs the library's {b}");
                }
            }
        }
    }

    #[test]
    fn a_saturated_spot_is_read_as_unknown_cells_not_as_errors() {
        let (mut img, quad) = drawn(Family::Tag36h11, 42, 12);
        // A saturated disc of three quarters of a cell's radius over the data.
        let (cx, cy) = (img.width() as f64 / 2.0 + 6.0, img.height() as f64 / 2.0 + 4.0);
        for (x, y, p) in img.enumerate_pixels_mut() {
            if (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) < 81.0 {
                p[0] = 255;
            }
        }
        // The library reads the clipped black cells as white and corrects them as errors...
        let lib =
            super::super::Detector::new(&super::super::DetectorParams { second_pass: false, ..Default::default() })
                .unwrap()
                .detect(&img);
        assert!(lib.len() == 1 && lib[0].id == 42 && lib[0].hamming >= 1, "{lib:?}");
        // ...the erasure decoder leaves them out and finds no error.
        let d = decode_quad(&img, &quad, &CodeBook::new(Family::Tag36h11, 2)).expect("decoded");
        assert_eq!(d.id, 42);
        assert!(d.erased_cells >= 1 && d.hamming == 0, "{d:?}");
    }

    #[test]
    fn a_quad_on_something_else_decodes_to_nothing() {
        // A black square ringed by white with random-looking stripes inside.
        let img = GrayImage::from_fn(160, 160, |x, y| {
            let inside = (30..130).contains(&x) && (30..130).contains(&y);
            let border = inside && !((42..118).contains(&x) && (42..118).contains(&y));
            let v = if border || (inside && ((x * 7 + y * 3) / 11) % 3 == 0) { 30 } else { 220 };
            image::Luma([v])
        });
        let q =
            [Point2::new(29.5, 29.5), Point2::new(129.5, 29.5), Point2::new(129.5, 129.5), Point2::new(29.5, 129.5)];
        assert!(decode_quad(&img, &q, &CodeBook::new(Family::Tag36h11, 2)).is_none());
    }

    #[test]
    fn the_accepted_errors_shrink_with_the_cells_read() {
        let book = CodeBook::new(Family::Tag36h11, 2);
        assert_eq!(book.errors_allowed(36), Some(2));
        assert!(book.errors_allowed(30).unwrap() < 2);
        assert_eq!(book.errors_allowed(20), None);
    }

    #[test]
    fn the_closing_is_imageprocs_grayscale_closing_by_a_square() {
        let img = GrayImage::from_fn(97, 61, |x, y| image::Luma([((x * 37 + y * 101 + x * y * 7) % 251) as u8]));
        for r in [1u8, 2, 3] {
            let reference = imageproc::morphology::grayscale_close(&img, &imageproc::morphology::Mask::square(r));
            assert_eq!(close_square(&img, r as u32), reference, "radius {r}");
        }
    }

    #[test]
    fn closing_removes_a_thin_dark_line_and_keeps_a_wide_block() {
        let img = GrayImage::from_fn(60, 60, |x, y| {
            let v = if (20..40).contains(&x) && (20..40).contains(&y) || y == 10 || y == 11 { 20 } else { 200 };
            image::Luma([v])
        });
        let c = close_square(&img, 2);
        assert_eq!(c.get_pixel(5, 10)[0], 200);
        assert_eq!(c.get_pixel(30, 30)[0], 20);
        assert_eq!(c.get_pixel(20, 20)[0], 20);
        assert_eq!(c.get_pixel(19, 30)[0], 200);
    }
}
