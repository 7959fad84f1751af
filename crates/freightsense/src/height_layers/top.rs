//! A detection's heights: its ROI read into a height histogram, and the top surface.

use super::*;

/// Parameters of the top-surface statistic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopParams {
    /// A mode counts as the top surface when its ±`window_m` holds this
    /// fraction of the box's valid pixels…
    pub min_fraction: f64,
    /// …and at least this many pixels.
    pub min_pixels: usize,
    /// Half-width of the window a mode's support is counted in, metres.
    pub window_m: f64,
    /// Rows above a pixel looked at for a depth edge ([`RoiRead::edge_rows`]).
    pub edge_rows: u32,
    /// A farther depth by this much in those rows is an edge, metres.
    pub edge_jump_m: f64,
    /// Loose fruit is read within this z-depth of its box centre's median, metres.
    pub loose_depth_band_m: f64,
}

impl Default for TopParams {
    fn default() -> Self {
        TopParams {
            min_fraction: 0.05,
            min_pixels: 20,
            window_m: 0.012,
            edge_rows: 3,
            edge_jump_m: 0.05,
            loose_depth_band_m: 0.06,
        }
    }
}

impl TopParams {
    /// How the box `roi` of an object of kind `cargo` is read in `depth`.
    pub fn read_for(&self, depth: &crate::depth::DepthImage, roi: &PixelBox, cargo: Cargo) -> RoiRead {
        let raw = |m: f64| (m / depth.scale).round().clamp(0.0, u16::MAX as f64) as u16;
        let edges = RoiRead {
            edge_rows: self.edge_rows,
            edge_jump_raw: raw(self.edge_jump_m),
            ..RoiRead::all(roi.upper_middle())
        };
        if cargo != Cargo::Loose {
            return edges;
        }
        let centre = roi.centre();
        match centre_depth_raw(depth, &centre) {
            Some(mid) => RoiRead {
                central: centre,
                raw_min: mid.saturating_sub(raw(self.loose_depth_band_m)).max(1),
                raw_max: mid.saturating_add(raw(self.loose_depth_band_m)),
                ..edges
            },
            None => RoiRead { central: centre, ..edges },
        }
    }
}

/// The median raw depth of the valid pixels of `b` (on a grid of at most
/// about 400), `None` when it has none.
fn centre_depth_raw(depth: &crate::depth::DepthImage, b: &PixelBox) -> Option<u16> {
    let (u1, v1) = (b.u1.min(depth.width), b.v1.min(depth.height));
    if u1 <= b.u0 || v1 <= b.v0 {
        return None;
    }
    let step = (((u1 - b.u0) as f64 * (v1 - b.v0) as f64 / 400.0).sqrt().ceil() as usize).max(1);
    let mut vals: Vec<u16> = (b.v0..v1)
        .step_by(step)
        .flat_map(|v| (b.u0..u1).step_by(step).map(move |u| (u, v)))
        .map(|(u, v)| depth.data[(v * depth.width + u) as usize])
        .filter(|&r| r != 0)
        .collect();
    if vals.is_empty() {
        return None;
    }
    let k = vals.len() / 2;
    Some(*vals.select_nth_unstable(k).1)
}

const BIN_M: f64 = 0.002;
/// A top mode whose density this many bins (8 mm) below its peak is under
/// half the peak's is a spike (a thin top face), not a plateau.
const SPIKE_BINS: usize = 4;
/// A top mode holding this fraction of a box's pixels is a surface, not a rim.
const FILL_SUPPORT: f64 = 0.25;
const HIST_LO_M: f64 = -0.3;
const HIST_BINS: usize = 1600;
/// Pixels of a box read in full; larger boxes are read on a coarser grid.
const MAX_ROI_PIXELS: usize = 40_000;

/// The heights of one box's pixels, as a histogram of 2 mm bins.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightHistogram {
    bins: Vec<u32>,
    /// The same for the pixels in the box's [`PixelBox::upper_middle`].
    central: Vec<u32>,
    /// Pixels with depth (inside the histogram's range or not).
    pub valid: usize,
    /// Pixels looked at.
    pub looked: usize,
    pub(super) sum_m: f64,
}

/// What a box's heights say about the object in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoiStats {
    /// The top surface's height (or the mean for the paper's statistic), metres.
    pub height_m: f64,
    /// 10th percentile of the box's heights, metres.
    pub p10_m: f64,
    /// 90th percentile, metres.
    pub p90_m: f64,
    /// Mean of the box's heights (the paper's Hc), metres.
    pub mean_m: f64,
    /// One σ of `height_m`, metres: the spread of the top's edge in the
    /// histogram (for the paper's statistics, of the box's heights), the
    /// plane's own uncertainty added once measured against a fitted one.
    pub sigma_m: f64,
    /// Which evidence decided the height (`None` for the paper's statistics).
    pub evidence: Option<Evidence>,
}

/// What the top surface of a box was seen as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Evidence {
    /// A thin top over little below it: a crate's rim (walls and floor lower).
    Rim,
    /// A top covering much of the box: fruit filling a crate, an orange's cap, a lid.
    FillSurface,
    /// Heights that go on below the top: a wall seen from close or at a grazing angle.
    Wall,
}

impl Evidence {
    /// Its name in the output.
    pub fn name(self) -> &'static str {
        match self {
            Evidence::Rim => "rim",
            Evidence::FillSurface => "fill_surface",
            Evidence::Wall => "wall",
        }
    }
}

/// The top surface of a box: its height, how sharp it is and what it looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopSurface {
    /// Its height, metres.
    pub height_m: f64,
    /// One σ of the height from the sharpness of its upper edge, metres.
    pub sigma_m: f64,
    /// What it was seen as.
    pub evidence: Evidence,
}

impl HeightHistogram {
    pub(super) fn new() -> Self {
        // One bin more at each end takes the heights out of range.
        HeightHistogram {
            bins: vec![0; HIST_BINS + 2],
            central: vec![0; HIST_BINS + 2],
            valid: 0,
            looked: 0,
            sum_m: 0.0,
        }
    }

    pub(super) fn add(&mut self, h: f64, central: bool) {
        self.valid += 1;
        self.sum_m += h;
        let b = ((h - HIST_LO_M) / BIN_M + 1.0).clamp(0.0, HIST_BINS as f64 + 1.0) as usize;
        self.bins[b] += 1;
        self.central[b] += central as u32;
    }

    /// The in-range bins.
    fn inner(&self) -> &[u32] {
        &self.bins[1..=HIST_BINS]
    }

    /// Fraction of the looked-at pixels with depth.
    pub fn valid_fraction(&self) -> f64 {
        self.valid as f64 / self.looked.max(1) as f64
    }

    fn percentile(&self, q: f64) -> f64 {
        let total: u32 = self.inner().iter().sum();
        let target = q * total as f64;
        let mut acc = 0.0;
        for (i, &c) in self.inner().iter().enumerate() {
            if c > 0 && acc + c as f64 >= target {
                let within = (target - acc) / c as f64;
                return HIST_LO_M + (i as f64 + within) * BIN_M;
            }
            acc += c as f64;
        }
        HIST_LO_M + HIST_BINS as f64 * BIN_M
    }

    /// The top surface: the highest mode whose support reaches `params`'
    /// threshold. A broad top (a wall or filling up to it) is a cliff in the
    /// lightly smoothed histogram, whose edge is where it falls to half its
    /// height whatever the noise; a thin one (a rim's top face) is a spike,
    /// whose half-way point is the blur's width above its peak; the top is
    /// placed between the two by how much the histogram holds just below the
    /// peak. Its σ is the spread of that edge, its evidence the mode's share
    /// of the box and what lies below it.
    ///
    /// The mode must also be seen in the box's upper middle
    /// ([`PixelBox::upper_middle`]): a neighbour taken in at the box's sides,
    /// or a taller object in front seen where it hides the lower part of
    /// this one, is not the object. `None` when no mode is supported.
    pub fn top_surface(&self, params: &TopParams) -> Option<TopSurface> {
        let half = (params.window_m / BIN_M).round().max(1.0) as usize;
        let prefix_of = |bins: &[u32]| {
            let mut prefix = vec![0u64; HIST_BINS + 1];
            for (i, &c) in bins.iter().enumerate() {
                prefix[i + 1] = prefix[i] + c as u64;
            }
            prefix
        };
        let (pw, pc) = (prefix_of(self.inner()), prefix_of(&self.central[1..=HIST_BINS]));
        let window = |prefix: &[u64], i: usize| prefix[(i + half + 1).min(HIST_BINS)] - prefix[i.saturating_sub(half)];
        let need_whole = (params.min_fraction * pw[HIST_BINS] as f64).max(params.min_pixels as f64);
        let need_central = (params.min_fraction / 2.0 * pc[HIST_BINS] as f64).max(params.min_pixels as f64 / 2.0);
        let supported = |i: usize| window(&pw, i) as f64 >= need_whole && window(&pc, i) as f64 >= need_central;
        let smooth = |i: usize| {
            let w = [1.0, 2.0, 3.0, 2.0, 1.0];
            (0..5)
                .map(|k| {
                    let j = i as isize + k as isize - 2;
                    if (0..HIST_BINS as isize).contains(&j) { w[k] * self.inner()[j as usize] as f64 } else { 0.0 }
                })
                .sum::<f64>()
                / 9.0
        };
        // A supported mode at or below bin `from`: its peak bin.
        let mode_below = |from: usize| {
            let top = (0..=from).rev().find(|&i| supported(i))?;
            let lo = top.saturating_sub(2 * half);
            (lo..=top).max_by(|&a, &b| smooth(a).total_cmp(&smooth(b)).then(a.cmp(&b)))
        };
        let peak = mode_below(HIST_BINS - 1)?;
        // Where the smoothed histogram falls through `level` above bin `from`
        // (between a bin at or above it and the next, below it), in bins.
        let crossing = |from: usize, level: f64| {
            let mut j = from;
            while j + 1 < HIST_BINS && smooth(j + 1) >= level {
                j += 1;
            }
            let (a, b) = (smooth(j), smooth(j + 1));
            j as f64 + 0.5 + if a > b { (a - level) / (a - b) } else { 0.0 }
        };
        let top = smooth(peak);
        let edge = crossing(peak, top / 2.0);
        // A blurred step falls from 84 % to 16 % over two σ.
        let sigma_m = ((crossing(peak, 0.16 * top) - crossing(peak, 0.84 * top)) / 2.0).max(0.5) * BIN_M;
        let support = window(&pw, peak) as f64 / pw[HIST_BINS].max(1) as f64;
        // 2 to 4 cm below the top.
        let below = (peak.saturating_sub(20)..peak.saturating_sub(10)).map(smooth).fold(0.0, f64::max);
        let evidence = if support >= FILL_SUPPORT {
            Evidence::FillSurface
        } else if below >= top / 2.0 {
            Evidence::Wall
        } else {
            Evidence::Rim
        };
        // A thin top (a rim's top face: a spike of heights, little just
        // below it) is at its peak: half-way down its upper flank is the
        // blur's width above it. A broad top (a wall or filling up to it, a
        // plateau) is at the half-way point of its edge. A spike on a
        // plateau is between, by how far the plateau (the density a little
        // below the peak) falls short of the peak.
        let (l, c, r) = (smooth(peak.saturating_sub(1)), top, smooth(peak + 1));
        let d = l - 2.0 * c + r;
        let crest = peak as f64 + 0.5 + if d < 0.0 { (0.5 * (l - r) / d).clamp(-0.5, 0.5) } else { 0.0 };
        let spike = (1.0 - smooth(peak.saturating_sub(SPIKE_BINS)) / top).clamp(0.0, 1.0);
        let at = edge - (edge - crest).max(0.0) * spike;
        Some(TopSurface { height_m: HIST_LO_M + at * BIN_M, sigma_m, evidence })
    }

    /// The statistics, `None` with too few valid pixels.
    pub fn stats(&self, statistic: Statistic, params: &TopParams) -> Option<RoiStats> {
        if self.valid < params.min_pixels {
            return None;
        }
        let mean_m = self.sum_m / self.valid as f64;
        let (p10_m, p90_m) = (self.percentile(0.1), self.percentile(0.9));
        // The 10–90 % spread of a normal distribution is 2.56 σ.
        let spread = (p90_m - p10_m) / 2.56;
        let (height_m, sigma_m, evidence) = match statistic {
            Statistic::Top => {
                let t = self.top_surface(params)?;
                (t.height_m, t.sigma_m, Some(t.evidence))
            }
            Statistic::Mean => (mean_m, spread, None),
            Statistic::P90 => (p90_m, spread, None),
        };
        Some(RoiStats { height_m, p10_m, p90_m, mean_m, sigma_m, evidence })
    }
}

/// The counts of a histogram being filled row by row, in [`LANES`]
/// interleaved copies: neighbouring pixels of a surface mostly fall in the
/// same bin, and one counter incremented pixel after pixel waits each time
/// for its last store; pixels taken in turn by the copies do not.
struct LaneCounts {
    /// Bin `k` of lane `l` at `k · LANES + l`, the bins shifted by one as in [`HeightHistogram`].
    bins: Vec<u32>,
    /// The same for the central pixels.
    central: Vec<u32>,
    /// Pixels kept.
    valid: usize,
    /// Sum of their bin positions (in bins, shifted by one).
    sum_bins: f64,
}

/// Interleaved copies of [`LaneCounts`].
const LANES: usize = 2;

/// How a box's rows map to histogram bins: which depths count, every
/// `step`-th pixel read, a pixel's bin position `raw · g + c` with `g`
/// growing by `dg` a pixel along the row (heights linear along it, in bins).
struct RowGrid<'a> {
    read: &'a RoiRead,
    step: usize,
    dg: f64,
    c: f64,
}

impl LaneCounts {
    fn new() -> Self {
        LaneCounts {
            bins: vec![0; (HIST_BINS + 2) * LANES],
            central: vec![0; (HIST_BINS + 2) * LANES],
            valid: 0,
            sum_bins: 0.0,
        }
    }

    /// Adds every `grid.step`-th pixel of a row of raw depths whose first
    /// pixel's bin position is `raw · g0 + grid.c`, the pixels in `central`
    /// (indices into the row) counted as central too. A pixel outside the
    /// depth range of `grid.read`, or one below a farther depth (`ceiling`:
    /// per column, the farthest raw depth of the rows just above it in the
    /// image), is left out.
    fn add_row(&mut self, row: &[u16], ceiling: &[u16], grid: &RowGrid, g0: f64, central: std::ops::Range<usize>) {
        // The row in three runs (before, in and after `central`), each
        // starting on the `step` grid, so that the loop has no branch on it.
        let (n, step) = (row.len().min(ceiling.len()), grid.step);
        let on_grid = |i: usize| i.min(n).div_ceil(step) * step;
        let (c0, c1) = (on_grid(central.start), on_grid(central.end).max(on_grid(central.start)));
        let at = |i: usize| g0 + grid.dg * i as f64;
        let run = |i: usize, j: usize| (&row[i.min(n)..j.min(n)], &ceiling[i.min(n)..j.min(n)]);
        let (r, up) = run(0, c0);
        self.add_run::<false>(r, up, grid, at(0));
        let (r, up) = run(c0, c1);
        self.add_run::<true>(r, up, grid, at(c0));
        let (r, up) = run(c1, n);
        self.add_run::<false>(r, up, grid, at(c1));
    }

    /// [`Self::add_row`] over one run, every pixel of it `CENTRAL` or none.
    /// The hot loop of a frame: a few compares, one multiply-add and one or
    /// two increments a pixel.
    #[inline]
    fn add_run<const CENTRAL: bool>(&mut self, row: &[u16], ceiling: &[u16], grid: &RowGrid, g0: f64) {
        let (read, step) = (grid.read, grid.step);
        let (g0, dg, c1) = (g0 as f32, (grid.dg * step as f64) as f32, grid.c as f32 + 1.0);
        let (mut n, mut sum) = (0u32, [0.0f32; LANES]);
        let top = HIST_BINS as i32 + 1;
        let (lo, hi, jump) = (read.raw_min, read.raw_max, read.edge_jump_raw as u32);
        let (bins, cbins) = (&mut self.bins[..], &mut self.central[..]);
        // An index loop: zipped `step_by` iterators ran four times slower.
        let len = row.len().min(ceiling.len());
        let (mut i, mut j) = (0usize, 0u32);
        while i < len {
            let (raw, up) = (row[i], ceiling[i]);
            let lane = j as usize % LANES;
            let g = g0 + dg * j as f32;
            i += step;
            j += 1;
            if raw >= lo && raw <= hi && up as u32 <= raw as u32 + jump {
                let b = raw as f32 * g + c1;
                sum[lane] += b;
                n += 1;
                let k = (b as i32).clamp(0, top) as usize * LANES + lane;
                bins[k] += 1;
                if CENTRAL {
                    cbins[k] += 1;
                }
            }
        }
        self.valid += n as usize;
        self.sum_bins += sum.iter().map(|&s| s as f64).sum::<f64>();
    }

    /// Into `hist`, the lanes summed.
    fn fold_into(&self, hist: &mut HeightHistogram) {
        for (k, (b, c)) in hist.bins.iter_mut().zip(hist.central.iter_mut()).enumerate() {
            *b += self.bins[k * LANES..][..LANES].iter().sum::<u32>();
            *c += self.central[k * LANES..][..LANES].iter().sum::<u32>();
        }
        hist.valid += self.valid;
        // Back from bin units (shifted by one) to metres.
        hist.sum_m += (self.sum_bins - self.valid as f64) * BIN_M + self.valid as f64 * HIST_LO_M;
    }
}

/// Which number of a box's heights is the object's height.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    /// The top surface's mode (this project's).
    Top,
    /// The mean (the paper's Hc).
    Mean,
    /// The 90th percentile (the paper's model with a statistic that ignores the platform in the box).
    P90,
}

/// Which pixels of a box are read, and which of them must show its top.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RoiRead {
    /// Where the top must be seen: [`PixelBox::upper_middle`] for a basket,
    /// [`PixelBox::centre`] for loose fruit.
    pub central: PixelBox,
    /// Raw depths below this are left out (0: none; a raw 0 is never read).
    pub raw_min: u16,
    /// Raw depths above this are left out.
    pub raw_max: u16,
    /// Rows above a pixel that are looked at for a depth edge (0: none).
    pub edge_rows: u32,
    /// A pixel with a depth farther by more than this (raw units) in one
    /// of the `edge_rows` rows above is left out: a stereo camera spreads a
    /// near surface's depth a few pixels over the background beyond its
    /// upper edge (foreground fattening), and those pixels, read on their
    /// own rays, sit above the real top.
    pub edge_jump_raw: u16,
}

impl RoiRead {
    /// Every valid pixel, the top seen in `central`, no edge test.
    pub fn all(central: PixelBox) -> RoiRead {
        RoiRead { central, raw_min: 1, raw_max: u16::MAX, edge_rows: 0, edge_jump_raw: u16::MAX }
    }
}

/// The heights of the pixels in `roi` that `read` keeps: every pixel, or
/// `samples` random ones (the paper's sampling, deterministic from `seed`).
pub fn roi_histogram(
    depth: &crate::depth::DepthImage,
    rays: &Rays,
    model: &HeightModel,
    roi: &PixelBox,
    read: &RoiRead,
    samples: Option<usize>,
    seed: u64,
) -> HeightHistogram {
    let mut hist = HeightHistogram::new();
    // A box that leaves the image, or an image the rays do not fit, reads what is inside (or nothing).
    let roi = &PixelBox { u1: roi.u1.min(depth.width), v1: roi.v1.min(depth.height), ..*roi };
    if roi.u1 <= roi.u0 || roi.v1 <= roi.v0 || !rays.fit(depth) {
        return hist;
    }
    let inner = read.central;
    let w = depth.width;
    let scale = depth.scale;
    let keep = |u: u32, v: u32, raw: u16| {
        raw != 0
            && raw >= read.raw_min
            && raw <= read.raw_max
            && (1..=read.edge_rows.min(v))
                .all(|k| depth.data[((v - k) * w + u) as usize] as u32 <= raw as u32 + read.edge_jump_raw as u32)
    };
    let pixel = |u: u32, v: u32, hist: &mut HeightHistogram| {
        let raw = depth.data[(v * w + u) as usize];
        if keep(u, v, raw) {
            let (x, y) = rays.at(u, v);
            let f = model.k.x * x + model.k.y * y + model.k.z;
            hist.add(raw as f64 * scale * f + model.offset_m, inner.contains(u, v));
        }
    };
    match (samples, rays) {
        (Some(n), _) => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..n {
                pixel(rng.random_range(roi.u0..roi.u1), rng.random_range(roi.v0..roi.v1), &mut hist);
            }
            hist.looked = n;
        }
        (None, Rays::Pinhole { fx, fy, cx, cy }) => {
            // Along a row the ray factor k · r grows by k.x / fx per pixel;
            // in bin units a pixel's bin is raw · g + c.
            let to_bins = scale / BIN_M;
            let c = (model.offset_m - HIST_LO_M) / BIN_M;
            // A box of more than MAX_ROI_PIXELS is read on a coarser grid: its
            // histogram is as good, and a loose box around a near basket
            // would otherwise cost as much as the rest of the frame.
            let step = ((roi.area() as f64 / MAX_ROI_PIXELS as f64).sqrt().ceil() as usize).max(1);
            let cols = roi.u0 as usize..roi.u1 as usize;
            let mut ceiling = vec![0u16; cols.len()];
            let mut lanes = LaneCounts::new();
            let grid = RowGrid { read, step, dg: model.k.x / fx * to_bins, c };
            for v in (roi.v0..roi.v1).step_by(step) {
                let row = &depth.data[(v * w) as usize..][cols.clone()];
                ceiling.fill(0);
                for k in 1..=read.edge_rows.min(v) {
                    let above = &depth.data[((v - k) * w) as usize..][cols.clone()];
                    for (c, &a) in ceiling.iter_mut().zip(above) {
                        *c = (*c).max(a);
                    }
                }
                let f = model.k.x * (roi.u0 as f64 - cx) / fx + model.k.y * (v as f64 - cy) / fy + model.k.z;
                let central = if (inner.v0..inner.v1).contains(&v) {
                    inner.u0.saturating_sub(roi.u0) as usize..inner.u1.saturating_sub(roi.u0) as usize
                } else {
                    0..0
                };
                lanes.add_row(row, &ceiling, &grid, f * to_bins, central);
            }
            lanes.fold_into(&mut hist);
            hist.looked =
                (roi.v1 - roi.v0).div_ceil(step as u32) as usize * (roi.u1 - roi.u0).div_ceil(step as u32) as usize;
        }
        (None, Rays::Table { .. }) => {
            for v in roi.v0..roi.v1 {
                for u in roi.u0..roi.u1 {
                    pixel(u, v, &mut hist);
                }
            }
            hist.looked = roi.area();
        }
    }
    hist
}

/// Where the ray through the centre of `roi` meets the height `h_m`, camera frame.
pub fn roi_point_at_height(rays: &Rays, model: &HeightModel, roi: &PixelBox, h_m: f64) -> Option<Point3<f64>> {
    let (x, y) = rays.at((roi.u0 + roi.u1) / 2, (roi.v0 + roi.v1) / 2);
    let f = model.k.dot(&Vector3::new(x, y, 1.0));
    let z = (h_m - model.offset_m) / f;
    (z.is_finite() && z > 0.0).then(|| Point3::new(x * z, y * z, z))
}
