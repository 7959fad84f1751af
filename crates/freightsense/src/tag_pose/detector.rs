//! AprilTag detection by the reference C library (AprilRobotics apriltag,
//! bundled by `apriltag-sys` and compiled statically).
//!
//! The crate's own safe binding (`apriltag`) does not say which family a
//! detection belongs to and hides the families' bit layouts, both of which
//! this toolkit needs (several families at once; the scene generator draws
//! real codes), so this module is the one thin safe wrapper over the C calls.
//! Every pointer the library returns is copied into plain Rust values and
//! freed before the function returns.

use super::second_pass::{CLOSING_RADIUS_PX, CodeBook, close_square, decode_quad, half, inside_quad};
use crate::error::{Error, Result};
use apriltag_sys as sys;
use image::GrayImage;
use nalgebra::Point2;
use std::ffi::CStr;
use std::fmt;
use std::str::FromStr;

/// The library's candidate quad (`struct quad` of `apriltag.h`), by value in
/// the array `apriltag_quad_thresh` returns.
#[repr(C)]
struct Quad {
    p: [[f32; 2]; 4],
    reversed_border: bool,
    h: *mut sys::matd_t,
    hinv: *mut sys::matd_t,
}

unsafe extern "C" {
    /// The library's quad search (thresholding, segmentation, quad fits),
    /// compiled into the same static library; not in the crate's bindings.
    fn apriltag_quad_thresh(td: *mut sys::apriltag_detector_t, im: *mut sys::image_u8) -> *mut sys::zarray;
    /// The C allocator's `free`, which the library's arrays come from.
    fn free(p: *mut std::ffi::c_void);
}

/// A tag family the detector knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Family {
    /// 36-bit codes, minimum Hamming distance 11: the common default.
    Tag36h11,
    /// 41-bit "standard" codes (the paper's family), border inside the data.
    TagStandard41h12,
    /// 52-bit standard codes.
    TagStandard52h13,
    /// 25-bit codes, distance 9.
    Tag25h9,
    /// 16-bit codes, distance 5 (few, large cells, more false positives).
    Tag16h5,
    /// Circular 21-bit codes.
    TagCircle21h7,
    /// Circular 49-bit codes.
    TagCircle49h12,
    /// 48-bit custom layout with a recursive centre.
    TagCustom48h12,
}

impl Family {
    /// Every family, in the order `--help` lists them.
    pub const ALL: [Family; 8] = [
        Family::Tag36h11,
        Family::TagStandard41h12,
        Family::TagStandard52h13,
        Family::Tag25h9,
        Family::Tag16h5,
        Family::TagCircle21h7,
        Family::TagCircle49h12,
        Family::TagCustom48h12,
    ];

    /// The reference library's name of the family.
    pub fn name(self) -> &'static str {
        match self {
            Family::Tag36h11 => "tag36h11",
            Family::TagStandard41h12 => "tagStandard41h12",
            Family::TagStandard52h13 => "tagStandard52h13",
            Family::Tag25h9 => "tag25h9",
            Family::Tag16h5 => "tag16h5",
            Family::TagCircle21h7 => "tagCircle21h7",
            Family::TagCircle49h12 => "tagCircle49h12",
            Family::TagCustom48h12 => "tagCustom48h12",
        }
    }

    /// Cells across the detection square (the reference tables' `width_at_border`).
    pub fn width_at_border(self) -> u32 {
        match self {
            Family::Tag36h11 => 8,
            Family::TagStandard41h12 => 5,
            Family::TagStandard52h13 => 6,
            Family::Tag25h9 => 7,
            Family::Tag16h5 => 6,
            Family::TagCircle21h7 => 5,
            Family::TagCircle49h12 => 5,
            Family::TagCustom48h12 => 6,
        }
    }

    /// A fresh C family object (owned by the caller).
    fn create(self) -> *mut sys::apriltag_family_t {
        // SAFETY: the constructors allocate and fill a static table; no input.
        unsafe {
            match self {
                Family::Tag36h11 => sys::tag36h11_create(),
                Family::TagStandard41h12 => sys::tagStandard41h12_create(),
                Family::TagStandard52h13 => sys::tagStandard52h13_create(),
                Family::Tag25h9 => sys::tag25h9_create(),
                Family::Tag16h5 => sys::tag16h5_create(),
                Family::TagCircle21h7 => sys::tagCircle21h7_create(),
                Family::TagCircle49h12 => sys::tagCircle49h12_create(),
                Family::TagCustom48h12 => sys::tagCustom48h12_create(),
            }
        }
    }

    /// Frees a family object made by [`Family::create`].
    fn destroy(self, fam: *mut sys::apriltag_family_t) {
        // SAFETY: `fam` came from this family's constructor and is freed once.
        unsafe {
            match self {
                Family::Tag36h11 => sys::tag36h11_destroy(fam),
                Family::TagStandard41h12 => sys::tagStandard41h12_destroy(fam),
                Family::TagStandard52h13 => sys::tagStandard52h13_destroy(fam),
                Family::Tag25h9 => sys::tag25h9_destroy(fam),
                Family::Tag16h5 => sys::tag16h5_destroy(fam),
                Family::TagCircle21h7 => sys::tagCircle21h7_destroy(fam),
                Family::TagCircle49h12 => sys::tagCircle49h12_destroy(fam),
                Family::TagCustom48h12 => sys::tagCustom48h12_destroy(fam),
            }
        }
    }

    /// The family's codes and bit positions, for drawing tags.
    pub fn layout(self) -> FamilyLayout {
        let fam = self.create();
        // SAFETY: `fam` is a valid family; its arrays hold `ncodes` and `nbits`
        // entries as the C header documents; everything is copied out before
        // the family is freed.
        let layout = unsafe {
            let f = &*fam;
            FamilyLayout {
                codes: std::slice::from_raw_parts(f.codes, f.ncodes as usize).to_vec(),
                bits: (0..f.nbits as usize).map(|i| (*f.bit_x.add(i) as i32, *f.bit_y.add(i) as i32)).collect(),
                width_at_border: f.width_at_border,
                total_width: f.total_width,
                reversed_border: f.reversed_border,
            }
        };
        self.destroy(fam);
        layout
    }
}

impl fmt::Display for Family {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Family {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Family::ALL.into_iter().find(|f| f.name().eq_ignore_ascii_case(s)).ok_or_else(|| {
            let names: Vec<&str> = Family::ALL.iter().map(|f| f.name()).collect();
            format!("unknown tag family \"{s}\" (known: {})", names.join(", "))
        })
    }
}

/// How a family's code is laid out on the tag, in cells.
#[derive(Debug, Clone, PartialEq)]
pub struct FamilyLayout {
    /// The valid codes, one bit per data cell, most significant bit first.
    pub codes: Vec<u64>,
    /// Cell `(x, y)` of each bit, counted from the top-left cell inside the
    /// border (negative or past the border for the standard families).
    pub bits: Vec<(i32, i32)>,
    /// Cells across the detection square (the border's outer edge).
    pub width_at_border: i32,
    /// Cells across the whole printed tag, quiet zone included.
    pub total_width: i32,
    /// Whether the border is white inside a black ring (the standard families).
    pub reversed_border: bool,
}

impl FamilyLayout {
    /// The tag's cells as printed, `total_width²` row-major, `true` for white.
    pub fn cells(&self, id: usize) -> Option<Vec<bool>> {
        let code = *self.codes.get(id)?;
        let n = self.total_width as usize;
        // As the reference library's `apriltag_to_image`: black, one white
        // ring (the quiet zone of the classic families, the inner border of
        // the reversed ones), then the data cells relative to the detection
        // square's top-left corner.
        let mut white = vec![false; n * n];
        let ring_width = (self.width_at_border + if self.reversed_border { 0 } else { 2 }) as usize;
        let ring_start = (n - ring_width.min(n)) / 2;
        let ring_end = ring_start + ring_width - 1;
        for y in ring_start..=ring_end {
            for x in ring_start..=ring_end {
                if x == ring_start || y == ring_start || x == ring_end || y == ring_end {
                    white[y * n + x] = true;
                }
            }
        }
        let border_start = (self.total_width - self.width_at_border) / 2;
        let nbits = self.bits.len();
        for (i, &(bx, by)) in self.bits.iter().enumerate() {
            let (x, y) = (bx + border_start, by + border_start);
            if (0..n as i32).contains(&x) && (0..n as i32).contains(&y) {
                white[y as usize * n + x as usize] = (code >> (nbits - 1 - i)) & 1 == 1;
            }
        }
        Some(white)
    }
}

/// The contrast floor of the quad search's thresholding: a 12×12-pixel
/// window whose grey range is below it is left unbinarised, so it makes no
/// component and no candidate quad.
///
/// The reference library's fixed 5 grey levels lies inside the range of plain
/// sensor noise (a flat window's 144 pixels span about 5σ; σ ≈ 2 on a D455
/// colour frame), so every flat surface breaks into noise blobs whose quad
/// fits take nine tenths of the detection time. Scaled to the image's own
/// flat windows, the floor keeps flat regions out while a tag edge still
/// clears it (docs/BENCHMARKS.md, "tag-pose: speed").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MinContrast {
    /// `max(5, ⌈1.7·R⌉)` grey levels, `R` the image's flat-window range (`flat_window_range`).
    Auto,
    /// A fixed floor, grey levels (the reference library's is 5).
    Grey(u8),
}

impl MinContrast {
    /// Multiple of the flat-window range that makes the automatic floor:
    /// with white noise the range's first quartile is about 4.8σ and its
    /// far tail 7–8σ, so the floor sits at 8σ (where the earlier noise-σ
    /// rule put it), well below a tag's black/white step.
    pub const RANGE_MULTIPLE: f32 = 1.7;
    /// The reference library's fixed floor, also the automatic one's least.
    pub const REFERENCE: u8 = 5;

    /// The floor for one image, grey levels.
    pub fn for_image(self, gray: &GrayImage) -> u8 {
        match self {
            MinContrast::Grey(g) => g,
            MinContrast::Auto => {
                let floor = (Self::RANGE_MULTIPLE * flat_window_range(gray) as f32).ceil();
                floor.clamp(Self::REFERENCE as f32, 255.0) as u8
            }
        }
    }
}

impl fmt::Display for MinContrast {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MinContrast::Auto => f.write_str("auto"),
            MinContrast::Grey(g) => write!(f, "{g}"),
        }
    }
}

impl FromStr for MinContrast {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        if s == "auto" {
            return Ok(MinContrast::Auto);
        }
        s.parse::<u8>().map(MinContrast::Grey).map_err(|_| format!("`{s}` is neither `auto` nor a grey level 0–255"))
    }
}

/// The grey range of the image's flat windows: the first quartile, over
/// the 12×12-pixel windows the quad search thresholds (3×3 tiles of 4×4
/// pixels), of each window's maximum minus minimum.
///
/// This is the statistic the contrast floor acts on, so it holds whatever
/// the noise looks like: a camera's demosaicing, sharpening and JPEG
/// correlate the noise over a few pixels, which hides it from a pixel-scale
/// noise estimate (Immerkær's kernel, this function's predecessor, read σ ≈
/// 0.5 on such frames whose windows span 10–15 levels) but not from the
/// windows' own range. The first quartile needs only a quarter of the image
/// flat; edges and texture raise the upper ones.
pub fn flat_window_range(gray: &GrayImage) -> u8 {
    const TILE: usize = 4;
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    let (tw, th) = (w / TILE, h / TILE);
    if tw < 3 || th < 3 {
        return 0;
    }
    let px = gray.as_raw();
    let (mut lo, mut hi) = (vec![255u8; tw * th], vec![0u8; tw * th]);
    for y in 0..th * TILE {
        let row = &px[y * w..y * w + tw * TILE];
        let (l, h) = (&mut lo[(y / TILE) * tw..(y / TILE + 1) * tw], &mut hi[(y / TILE) * tw..(y / TILE + 1) * tw]);
        for ((tile, l), h) in row.chunks_exact(TILE).zip(l.iter_mut()).zip(h.iter_mut()) {
            for &v in tile {
                *l = (*l).min(v);
                *h = (*h).max(v);
            }
        }
    }
    let mut hist = [0u32; 256];
    let mut n = 0u32;
    for ty in 1..th - 1 {
        for tx in 1..tw - 1 {
            let (mut a, mut b) = (255u8, 0u8);
            for k in [(ty - 1) * tw, ty * tw, (ty + 1) * tw] {
                a = a.min(lo[k + tx - 1]).min(lo[k + tx]).min(lo[k + tx + 1]);
                b = b.max(hi[k + tx - 1]).max(hi[k + tx]).max(hi[k + tx + 1]);
            }
            hist[(b - a) as usize] += 1;
            n += 1;
        }
    }
    let mut seen = 0u32;
    hist.iter()
        .position(|&k| {
            seen += k;
            4 * seen >= n
        })
        .unwrap_or(0) as u8
}

/// The detector's settings (the reference library's, with its defaults but
/// for the contrast floor).
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorParams {
    /// Families to look for.
    pub families: Vec<Family>,
    /// Bit errors corrected per family (0–2; the reference library's default 2).
    pub max_hamming: u8,
    /// Quad detection on an image decimated by this factor (1 = full resolution).
    pub decimate: f32,
    /// Gaussian blur before quad detection, pixels (0 = none).
    pub sigma: f32,
    /// Snap the quad edges to the full-resolution gradient.
    pub refine_edges: bool,
    /// Sharpening of the decoded bit image.
    pub decode_sharpening: f64,
    /// Threads the C library may use.
    pub threads: u8,
    /// Contrast floor of the quad search.
    pub min_contrast: MinContrast,
    /// Run the second pass (`second_pass`) over what the library's decoder gave up on.
    pub second_pass: bool,
}

impl DetectorParams {
    /// Refuses settings out of range, without building the (costly) decode tables.
    pub fn validate(&self) -> Result<()> {
        let params = self;
        if params.families.is_empty() {
            return Err(Error::Invalid("no tag family to detect".into()));
        }
        if params.max_hamming > 2 {
            return Err(Error::Invalid(format!(
                "--max-hamming {} is over 2 (the reference library's tables stop there)",
                params.max_hamming
            )));
        }
        if params.decimate.is_nan() || params.decimate < 1.0 || params.decimate.is_infinite() {
            return Err(Error::Invalid(format!("--decimate {} must be at least 1", params.decimate)));
        }
        if params.sigma.is_nan() || params.sigma < 0.0 || params.sigma.is_infinite() {
            return Err(Error::Invalid(format!("--sigma {} must be 0 or more", params.sigma)));
        }
        Ok(())
    }
}

impl Default for DetectorParams {
    fn default() -> Self {
        DetectorParams {
            families: vec![Family::Tag36h11],
            max_hamming: 2,
            decimate: 1.0,
            sigma: 0.0,
            refine_edges: true,
            decode_sharpening: 0.25,
            threads: 1,
            min_contrast: MinContrast::Auto,
            second_pass: true,
        }
    }
}

/// One tag the detector found, in the contract's pixel convention.
#[derive(Debug, Clone, PartialEq)]
pub struct TagDetection {
    /// The tag's family.
    pub family: Family,
    /// The tag's id in its family.
    pub id: u32,
    /// Bits corrected to reach the code.
    pub hamming: u32,
    /// The reference library's decoding confidence (grey levels).
    pub decision_margin: f32,
    /// The four detection corners in the reference library's order
    /// (`[BL, BR, TR, TL]` for an upright tag, counter-clockwise as seen),
    /// pixel-centre origin.
    pub corners_px: [Point2<f64>; 4],
    /// The tag centre (the diagonals' crossing), pixels.
    pub center_px: Point2<f64>,
    /// Which pass found the tag.
    pub pass: Pass,
    /// Data cells the second pass could not read (0 for the first pass).
    pub erased_cells: u32,
}

/// Which pass of the detector found a tag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pass {
    /// The reference library's detection.
    First,
    /// The second pass (`second_pass`): closed image, erasure decoding.
    Second,
}

impl Pass {
    /// The contract's name of the pass.
    pub fn name(self) -> &'static str {
        match self {
            Pass::First => "first",
            Pass::Second => "second",
        }
    }
}

/// The least image side the library's thresholding handles (one 4-pixel tile).
const MIN_SIDE_PX: u32 = 4;

/// The library's view of a grey image (it only reads the buffer, stride =
/// width), or `None` for a side under one 4-pixel tile, which its
/// thresholding reads past (no tag fits there anyway).
fn library_image(img: &GrayImage) -> Option<sys::image_u8> {
    let (w, h) = img.dimensions();
    (w >= MIN_SIDE_PX && h >= MIN_SIDE_PX).then(|| sys::image_u8 {
        width: w as i32,
        height: h as i32,
        stride: w as i32,
        buf: img.as_raw().as_ptr() as *mut u8,
    })
}

/// The reference library puts pixel centres at `i + 0.5`; the contract at `i`.
pub const REFERENCE_PIXEL_OFFSET: f64 = 0.5;

/// The C detector with its families, reusable across images.
pub struct Detector {
    td: *mut sys::apriltag_detector_t,
    families: Vec<(Family, *mut sys::apriltag_family_t)>,
    min_contrast: MinContrast,
    /// The second pass's code books, one per family (empty when it is off).
    books: Vec<CodeBook>,
}

// SAFETY: the detector owns its C objects exclusively; the C library keeps no
// thread-local state, so moving it to another thread is sound.
unsafe impl Send for Detector {}

impl Detector {
    /// A detector for `params`, or an error for parameters out of range.
    pub fn new(params: &DetectorParams) -> Result<Detector> {
        params.validate()?;
        // SAFETY: creation has no preconditions; a null return is checked.
        let td = unsafe { sys::apriltag_detector_create() };
        if td.is_null() {
            return Err(Error::Invalid("the AprilTag detector could not be created".into()));
        }
        let mut det = Detector { td, families: Vec::new(), min_contrast: params.min_contrast, books: Vec::new() };
        let mut seen = params.families.clone();
        seen.sort();
        seen.dedup();
        for family in seen {
            let fam = family.create();
            // SAFETY: `td` and `fam` are valid; the family outlives the
            // detector because `Drop` destroys the detector first.
            unsafe { sys::apriltag_detector_add_family_bits(td, fam, params.max_hamming as i32) };
            det.families.push((family, fam));
            if params.second_pass {
                det.books.push(CodeBook::new(family, params.max_hamming));
            }
        }
        // SAFETY: `td` is valid and exclusively ours; plain field writes.
        unsafe {
            let t = &mut *td;
            t.quad_decimate = params.decimate;
            t.quad_sigma = params.sigma;
            t.refine_edges = params.refine_edges as i32;
            t.decode_sharpening = params.decode_sharpening;
            t.nthreads = params.threads.max(1) as i32;
        }
        Ok(det)
    }

    /// Every tag in a grey image: the first pass's in the library's order,
    /// then the second pass's (when it is on).
    pub fn detect(&mut self, gray: &GrayImage) -> Vec<TagDetection> {
        self.detect_passes(gray).0
    }

    /// As [`Detector::detect`], with the closed image the second pass decoded
    /// its tags on (`None` when the pass is off), for refining them there.
    pub fn detect_passes(&mut self, gray: &GrayImage) -> (Vec<TagDetection>, Option<GrayImage>) {
        let mut out = self.first_pass(gray);
        // At half resolution the image must still hold one tile.
        let big_enough = gray.width() >= 2 * MIN_SIDE_PX && gray.height() >= 2 * MIN_SIDE_PX;
        let closed = (!self.books.is_empty() && big_enough).then(|| close_square(gray, CLOSING_RADIUS_PX));
        if let Some(c) = &closed {
            let more = self.second_pass(c, &out);
            out.extend(more);
        }
        (out, closed)
    }

    /// The reference library's detections alone, at this image's contrast floor.
    pub fn first_pass(&mut self, gray: &GrayImage) -> Vec<TagDetection> {
        let Some(mut im) = library_image(gray) else { return Vec::new() };
        let floor = self.min_contrast.for_image(gray);
        // SAFETY: `td` is valid and exclusively ours; a plain field write.
        unsafe { (*self.td).qtp.min_white_black_diff = floor as i32 };
        let mut out = Vec::new();
        // SAFETY: `im` describes `gray`'s buffer exactly (stride = width) and
        // lives across the call; the returned array holds `size` detection
        // pointers, copied out and then freed with the library's destructor.
        unsafe {
            let za = sys::apriltag_detector_detect(self.td, &mut im);
            if za.is_null() {
                return out;
            }
            let n = (*za).size.max(0) as usize;
            let items = (*za).data as *const *mut sys::apriltag_detection_t;
            for i in 0..n {
                let d = &**items.add(i);
                let family = self.family_of(d.family);
                let Some(family) = family else { continue };
                let p = |q: [f64; 2]| Point2::new(q[0] - REFERENCE_PIXEL_OFFSET, q[1] - REFERENCE_PIXEL_OFFSET);
                out.push(TagDetection {
                    family,
                    id: d.id as u32,
                    hamming: d.hamming as u32,
                    decision_margin: d.decision_margin,
                    corners_px: [p(d.p[0]), p(d.p[1]), p(d.p[2]), p(d.p[3])],
                    center_px: p(d.c),
                    pass: Pass::First,
                    erased_cells: 0,
                });
            }
            sys::apriltag_detections_destroy(za);
        }
        out
    }

    /// The library's candidate quads of a grey image at its contrast floor
    /// (what the first pass decodes; their count is what its time follows).
    pub fn candidates(&mut self, gray: &GrayImage) -> Vec<[Point2<f64>; 4]> {
        // SAFETY: `td` is valid and exclusively ours.
        if unsafe { (*self.td).wp.is_null() } {
            // The quad search runs on the worker pool a detection creates.
            self.first_pass(&GrayImage::new(16, 16));
        }
        let floor = self.min_contrast.for_image(gray);
        // SAFETY: as in `first_pass`.
        unsafe { (*self.td).qtp.min_white_black_diff = floor as i32 };
        self.quads(gray)
    }

    /// The second pass (see [`second_pass`](super::second_pass)) after the
    /// first pass on the same image, given that image grey-closed
    /// ([`close_square`] by [`CLOSING_RADIUS_PX`]): the quads of the closed
    /// image at half resolution that no first-pass tag covers, decoded with
    /// erasures. It searches at the contrast floor the first pass measured
    /// on the full image (the closing and halving only lower a window's
    /// noise range), and finds nothing before a first pass has made the
    /// library's worker pool.
    pub fn second_pass(&mut self, closed: &GrayImage, first: &[TagDetection]) -> Vec<TagDetection> {
        // At half resolution the image must still hold one tile.
        if self.books.is_empty() || closed.width() < 2 * MIN_SIDE_PX || closed.height() < 2 * MIN_SIDE_PX {
            return Vec::new();
        }
        let small = half(closed);
        let mut found: Vec<TagDetection> = Vec::new();
        for quad in self.quads(&small) {
            // Half-resolution pixel i spans full-resolution pixels 2i and 2i + 1.
            let q = quad.map(|p| Point2::new(2.0 * p.x + 0.5, 2.0 * p.y + 0.5));
            let centre = Point2::from((q[0].coords + q[1].coords + q[2].coords + q[3].coords) / 4.0);
            if first.iter().any(|d| inside_quad(&d.corners_px, centre)) {
                continue;
            }
            let sureness = |d: &TagDetection| (d.hamming, d.erased_cells);
            let best = self.books.iter().filter_map(|b| decode_quad(closed, &q, b)).min_by_key(sureness);
            let Some(d) = best else { continue };
            // The same tag from two quads (its outer and inner outline): the surer reading.
            match found
                .iter()
                .position(|f| f.family == d.family && f.id == d.id && inside_quad(&f.corners_px, d.center_px))
            {
                Some(k) if sureness(&d) < sureness(&found[k]) => found[k] = d,
                Some(_) => {}
                None => found.push(d),
            }
        }
        found
    }

    /// The reference library's candidate quads of an image, in contract pixels
    /// (library corner order). Needs the worker pool a first detection makes.
    fn quads(&mut self, img: &GrayImage) -> Vec<[Point2<f64>; 4]> {
        // SAFETY: `td` is valid and exclusively ours.
        if unsafe { (*self.td).wp.is_null() } {
            return Vec::new();
        }
        let Some(mut im) = library_image(img) else { return Vec::new() };
        let mut quads = Vec::new();
        // SAFETY: `im` describes `img`'s buffer (the library only reads it);
        // the worker pool exists (checked above); the returned array holds
        // `size` quads by value, copied out, their matrices (null at this
        // stage, but freed as the library frees them) and the array freed.
        unsafe {
            let za = apriltag_quad_thresh(self.td, &mut im);
            if za.is_null() {
                return quads;
            }
            let n = (*za).size.max(0) as usize;
            let items = (*za).data as *mut Quad;
            for i in 0..n {
                let q = &*items.add(i);
                let p = |k: usize| {
                    Point2::new(q.p[k][0] as f64 - REFERENCE_PIXEL_OFFSET, q.p[k][1] as f64 - REFERENCE_PIXEL_OFFSET)
                };
                quads.push([p(0), p(1), p(2), p(3)]);
                sys::matd_destroy(q.h);
                sys::matd_destroy(q.hinv);
            }
            free((*za).data as *mut std::ffi::c_void);
            free(za as *mut std::ffi::c_void);
        }
        quads
    }

    fn family_of(&self, ptr: *mut sys::apriltag_family_t) -> Option<Family> {
        self.families.iter().find(|(_, f)| *f == ptr).map(|(fam, _)| *fam).or_else(|| {
            // SAFETY: a detection's family pointer is one we added, or at
            // least a valid family whose name is a C string.
            let name = unsafe { CStr::from_ptr((*ptr).name) }.to_str().ok()?;
            name.parse().ok()
        })
    }
}

impl Drop for Detector {
    fn drop(&mut self) {
        // SAFETY: the detector is destroyed before the families it points to,
        // each exactly once.
        unsafe { sys::apriltag_detector_destroy(self.td) };
        for (family, fam) in self.families.drain(..) {
            family.destroy(fam);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn family_names_round_trip_and_unknown_ones_list_the_known() {
        for f in Family::ALL {
            assert_eq!(f.name().parse::<Family>().unwrap(), f);
        }
        let e = "tag99h1".parse::<Family>().unwrap_err();
        assert!(e.contains("tag99h1") && e.contains("tagStandard41h12"), "{e}");
    }

    #[test]
    fn layouts_match_the_published_family_sizes() {
        let l = Family::Tag36h11.layout();
        assert_eq!((l.codes.len(), l.bits.len(), l.width_at_border, l.total_width), (587, 36, 8, 10));
        assert!(!l.reversed_border);
        for f in Family::ALL {
            assert_eq!(f.layout().width_at_border as u32, f.width_at_border(), "{f}");
        }
        let s = Family::TagStandard41h12.layout();
        assert_eq!((s.codes.len(), s.bits.len(), s.width_at_border, s.total_width), (2115, 41, 5, 9));
        assert!(s.reversed_border);
    }

    #[test]
    fn a_drawn_tag_is_found_with_its_id_and_corners() {
        // Draw tag36h11 id 7 at 20 px a cell, axis-aligned, on white.
        let l = Family::Tag36h11.layout();
        let cells = l.cells(7).unwrap();
        let n = l.total_width as u32;
        let cell = 20u32;
        let margin = 40u32;
        let size = n * cell + 2 * margin;
        let img = GrayImage::from_fn(size, size, |x, y| {
            let (cx, cy) = (x.wrapping_sub(margin) / cell, y.wrapping_sub(margin) / cell);
            let inside = x >= margin && y >= margin && cx < n && cy < n;
            let white = !inside || cells[(cy * n + cx) as usize];
            image::Luma([if white { 230 } else { 25 }])
        });
        // A lens never draws a hard step; the edge refinement needs a gradient.
        let img = imageproc::filter::gaussian_blur_f32(&img, 1.2);
        let mut det = Detector::new(&DetectorParams::default()).unwrap();
        let found = det.detect(&img);
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!((found[0].family, found[0].id, found[0].hamming), (Family::Tag36h11, 7, 0));
        // Pixel i spans [i - 0.5, i + 0.5] in the contract's convention, so the
        // border's outer edge at pixel boundary `margin + cell` lies at that − 0.5.
        // The library's own edge fit is ~0.15 px inside on a blurred step; a
        // wrong half-pixel convention would be 0.35–0.65 px off.
        let lo = (margin + cell) as f64 - 0.5;
        let hi = (margin + (n - 1) * cell) as f64 - 0.5;
        let expect = [(lo, hi), (hi, hi), (hi, lo), (lo, lo)];
        for (c, (eu, ev)) in found[0].corners_px.iter().zip(expect) {
            assert!((c.x - eu).abs() < 0.25 && (c.y - ev).abs() < 0.25, "{c} vs ({eu}, {ev})");
        }
    }

    /// A scene of flat patches, a ramp and hard steps, with Gaussian noise σ.
    fn noisy_scene(sigma: f64, seed: u64) -> GrayImage {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        GrayImage::from_fn(640, 360, |x, y| {
            let base = if x < 200 {
                40.0 + 0.3 * y as f64
            } else if (x / 40 + y / 40) % 2 == 0 {
                60.0
            } else {
                190.0
            };
            let n: f64 = rng.sample(rand_distr::StandardNormal);
            image::Luma([(base + sigma * n).round().clamp(0.0, 255.0) as u8])
        })
    }

    #[test]
    fn the_flat_window_range_reads_white_and_correlated_noise_alike() {
        for (sigma, seed) in [(1.0, 1), (2.0, 2), (3.0, 3), (6.0, 4)] {
            let r = flat_window_range(&noisy_scene(sigma, seed)) as f64;
            // 144 white-noise pixels span about 4.8σ at the first quartile.
            assert!((r / sigma - 4.8).abs() < 0.6 + 1.0 / sigma, "σ {sigma}: range {r}");
        }
        // σ 6 noise correlated over 3 px by a 3×3 box blur (σ 2 left, and a
        // pixel-scale estimate would read a fraction of that): the windows
        // still span 8–14 levels, and the floor sits well above them.
        let white = noisy_scene(6.0, 5);
        let correlated = imageproc::filter::box_filter(&white, 1, 1);
        let floor = MinContrast::Auto.for_image(&correlated);
        let r = flat_window_range(&correlated);
        assert!((8..=14).contains(&r), "{r}");
        // 1.7 × 8–14 levels: the floor clears the windows' noise, well above the reference's 5.
        assert!((14..=24).contains(&floor), "{floor} for range {r}");
        assert_eq!(flat_window_range(&GrayImage::from_pixel(64, 64, image::Luma([128]))), 0);
        assert_eq!(flat_window_range(&GrayImage::new(8, 8)), 0);
    }

    #[test]
    fn the_automatic_contrast_floor_follows_the_noise_and_never_drops_below_the_reference() {
        let clean = GrayImage::from_pixel(64, 64, image::Luma([128]));
        assert_eq!(MinContrast::Auto.for_image(&clean), MinContrast::REFERENCE);
        let floor = MinContrast::Auto.for_image(&noisy_scene(2.0, 7));
        assert!((15..=18).contains(&floor), "{floor}");
        assert_eq!(MinContrast::Grey(9).for_image(&noisy_scene(2.0, 7)), 9);
        assert_eq!("auto".parse::<MinContrast>().unwrap(), MinContrast::Auto);
        assert_eq!("12".parse::<MinContrast>().unwrap(), MinContrast::Grey(12));
        assert_eq!("300".parse::<MinContrast>().unwrap_err(), "`300` is neither `auto` nor a grey level 0–255");
    }

    #[test]
    fn a_noisy_tag_is_found_under_the_automatic_floor() {
        // The drawn tag of the test above at 12 px a cell with σ 3 noise: the
        // floor (25 levels) sits far below its 205-level step.
        let l = Family::Tag36h11.layout();
        let cells = l.cells(3).unwrap();
        let (n, cell, margin) = (l.total_width as u32, 12u32, 60u32);
        let clean = GrayImage::from_fn(n * cell + 2 * margin, n * cell + 2 * margin, |x, y| {
            let (cx, cy) = (x.wrapping_sub(margin) / cell, y.wrapping_sub(margin) / cell);
            let white = !(x >= margin && y >= margin && cx < n && cy < n) || cells[(cy * n + cx) as usize];
            image::Luma([if white { 230 } else { 25 }])
        });
        let clean = imageproc::filter::gaussian_blur_f32(&clean, 1.0);
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let noisy = GrayImage::from_fn(clean.width(), clean.height(), |x, y| {
            let n: f64 = rng.sample(rand_distr::StandardNormal);
            image::Luma([(clean.get_pixel(x, y)[0] as f64 + 3.0 * n).round().clamp(0.0, 255.0) as u8])
        });
        assert!(MinContrast::Auto.for_image(&noisy) > 20);
        let found = Detector::new(&DetectorParams::default()).unwrap().detect(&noisy);
        assert_eq!(found.iter().map(|d| d.id).collect::<Vec<_>>(), [3], "{found:?}");
    }

    #[test]
    fn tiny_and_empty_images_give_no_tag_and_no_fault() {
        let mut det = Detector::new(&DetectorParams::default()).unwrap();
        for (w, h) in [(0, 0), (0, 9), (3, 40), (5, 5), (7, 30), (9, 9)] {
            assert!(det.detect(&GrayImage::from_pixel(w, h, image::Luma([90]))).is_empty(), "{w}×{h}");
        }
        assert!(det.candidates(&GrayImage::new(2, 2)).is_empty());
    }

    #[test]
    fn out_of_range_parameters_are_refused() {
        let p = DetectorParams { max_hamming: 3, ..Default::default() };
        assert!(Detector::new(&p).is_err());
        let p = DetectorParams { decimate: 0.5, ..Default::default() };
        assert!(Detector::new(&p).is_err());
        let p = DetectorParams { families: vec![], ..Default::default() };
        assert!(Detector::new(&p).is_err());
    }
}
