//! The conveying surface: on a roller or omni-wheel deck the objects rest on
//! the wheel tops, a plane parallel to the plate the wheels stand out of and
//! a few millimetres to centimetres above it. The plate holds most of the
//! points, so a plane fit finds the plate; this finds the wheel tops above it.
//!
//! The heights above the plate are binned into cells of about two points
//! and smoothed over 3×3 cells; the plate's local level (a median over 6 cm,
//! twice: the second time without the wheels the first found) is taken off,
//! and the groups of cells standing clear of the smoothed noise (hysteresis:
//! seeded above three times it, grown over cells above half that) are the
//! wheel tops. Wheels are alike, so a group many times the typical one (a
//! mat, a step, a box top) is not one, and a deck has its groups all over
//! the plate. The top is read from the groups' cores, all pooled
//! ([`pooled_top`]): one wheel's few points cannot fix it under the depth
//! noise, a deck's thousands can. Where the noise hides most wheels, those
//! found are the ones it lifted: the height is then reported as not
//! measured ([`Conveying::measured`]).

use crate::geometry::Plane;
use nalgebra::{Point3, Vector3};

/// Parameters of [`conveying_surface`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConveyingParams {
    /// The wheel tops are at least this far above the plate, metres: the
    /// groups are seeded above half of it or three times the smoothed
    /// plate's noise, whichever is more.
    pub min_offset_m: f64,
    /// And at most this far, metres (higher is an object, not a wheel).
    pub max_offset_m: f64,
    /// Raised groups must reach this fraction of the 10 cm blocks the plate
    /// is seen in: wheels are everywhere on a deck, a box top is in one place.
    pub min_cover: f64,
    /// Fewest raised groups (wheel tops) for a conveying surface.
    pub min_groups: usize,
    /// The height is measured only where the groups reach this fraction of
    /// the blocks: where the noise hides most wheels, those found are the
    /// ones it lifted, and their height is too high.
    pub min_measured_cover: f64,
    /// And where the height is this many times the smoothed plate's noise.
    pub min_snr: f64,
}

impl Default for ConveyingParams {
    fn default() -> Self {
        ConveyingParams {
            min_offset_m: 0.004,
            max_offset_m: 0.06,
            min_cover: 0.3,
            min_groups: 6,
            min_measured_cover: 0.75,
            min_snr: 3.5,
        }
    }
}

/// The conveying surface found above a plate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conveying {
    /// The wheels stand clear of the noise and are seen all over the plate,
    /// so `offset_m` is a measurement; `false`: wheel tops are seen, but
    /// their height is not to be trusted (too few found above the noise).
    pub measured: bool,
    /// `offset_m` over [`Conveying::plate_noise_m`].
    pub snr: f64,
    /// Height of the wheel tops above the plate, metres.
    pub offset_m: f64,
    /// One σ of that height: the jackknife's and the method's own
    /// ([`MODEL_SIGMA_FRACTION`] of the height), metres.
    pub sigma_m: f64,
    /// The jackknife's σ alone (over ten folds of the groups): what a second
    /// frame of the same deck would scatter by, metres.
    pub repeat_sigma_m: f64,
    /// Wheel-like raised groups the height is pooled from.
    pub groups: usize,
    /// Fraction of the plate's 10 cm blocks holding a raised group.
    pub cover: f64,
    /// The noise of the plate's smoothed height map (1.4826 × MAD), metres.
    pub plate_noise_m: f64,
}

/// The method's own error as a fraction of the height it finds: on the
/// development decks (`examples/deck_mounting`, seeds 25000–25019) the found
/// height was off by up to a quarter of it where the wheel edges were
/// fattened and flew, which no jackknife sees.
pub const MODEL_SIGMA_FRACTION: f64 = 0.12;
/// Side of the blocks the cover is counted in, metres.
const BLOCK_M: f64 = 0.1;
/// Half the central strip of a group the top is read from, in units of the
/// group's extent along each axis: a round tread within a quarter of its
/// length from its top is a parabola within a fraction of a millimetre.
const STRIP_HALF: f64 = 0.25;
/// How far around the raised cells the plate's level is not taken, metres.
const MASK_GROW_M: f64 = 0.015;
/// A group with more points than this many times the median group's is no wheel.
const MAX_GROUP_RATIO: usize = 8;
/// Of the raised groups' points, at least this fraction must be in wheel-like groups.
const MIN_ALIKE: f64 = 0.6;
/// Most cells the grid may have: its reach, 1.5 m around the camera's foot
/// at 3 mm cells (a D455 at 1 m), is as far as wheels are resolved.
const MAX_CELLS: usize = 1 << 20;

/// The wheel tops above `plate` (normal towards the camera) among `points`
/// (camera frame), or `None` when no conveying surface stands out of it.
pub fn conveying_surface(points: &[Point3<f64>], plate: &Plane, params: &ConveyingParams) -> Option<Conveying> {
    let to_plate = plate.frame_transform(&Point3::origin(), &Vector3::x());
    let flat: Vec<[f64; 3]> = points
        .iter()
        .map(|p| {
            let q = to_plate * p;
            [q.x, q.y, plate.signed_distance(p)]
        })
        .filter(|p| p[2] > -params.max_offset_m && p[2] <= params.max_offset_m + 0.02)
        .collect();
    if flat.len() < 200 {
        return None;
    }
    // Cells of about two points, from the spacing near the camera's foot;
    // the plate farther than the grid's reach is left out (a floor seen
    // aslant runs on for metres, its points sparse there).
    let cell = cell_size(&flat);
    let reach = 0.5 * (MAX_CELLS as f64).sqrt() * cell;
    let mut flat = flat;
    flat.retain(|p| p[0].abs() < reach && p[1].abs() < reach);
    let grid = Grid::new(&flat, cell)?;
    let smooth = grid.box_mean(&flat);
    // Twice: the wheels found with the plain median (grown by
    // [`MASK_GROW_M`]: a round wheel's flanks below the threshold and its
    // blurred edges are no plate either) are left out of the second, whose
    // level is then the plate's alone.
    let mut mask = vec![false; smooth.len()];
    let (mut raised, mut background, mut noise_smooth) = (Vec::new(), Vec::new(), 0.0);
    for _ in 0..2 {
        background = grid.local_median(&smooth, &mask);
        let d: Vec<f64> = smooth.iter().zip(&background).map(|(s, b)| s - b).collect();
        let mut valid: Vec<f64> = d.iter().copied().filter(|v| v.is_finite()).collect();
        if valid.len() < 100 {
            return None;
        }
        let mid = valid.len() / 2;
        let median = *valid.select_nth_unstable_by(mid, f64::total_cmp).1;
        let mut dev: Vec<f64> = valid.iter().map(|v| (v - median).abs()).collect();
        noise_smooth = 1.4826 * *dev.select_nth_unstable_by(mid, f64::total_cmp).1;
        let threshold = (0.5 * params.min_offset_m).max(3.0 * noise_smooth);
        // Hysteresis: a group is seeded where the smoothed map clears the
        // threshold and holds every connected cell above half of it, so
        // its outline follows the wheel, not the noise that lifted it.
        let strong: Vec<bool> = d.iter().map(|&v| v > threshold).collect();
        let weak: Vec<bool> = d.iter().map(|&v| v > 0.5 * threshold).collect();
        raised = vec![false; d.len()];
        for cells in grid.groups(&weak) {
            if cells.iter().any(|&c| strong[c]) {
                for c in cells {
                    raised[c] = true;
                }
            }
        }
        let grow = ((MASK_GROW_M / grid.cell).ceil() as usize).max(1);
        mask = grid.dilate(&raised, grow);
    }
    let found: Vec<(Vec<usize>, Vec<[f64; 3]>)> = grid
        .groups(&raised)
        .into_iter()
        .filter(|cells| cells.len() >= 4)
        .filter_map(|cells| grid.group_points(&cells, &raised, &background, &flat).map(|p| (cells, p)))
        .collect();
    if found.len() < params.min_groups {
        return None;
    }
    // Wheels are alike: a group many times the typical one is something
    // else (a mat, a box top, a step in the floor), and a surface whose
    // raised points lie mostly in such groups is no deck.
    let mut sizes: Vec<usize> = found.iter().map(|g| g.1.len()).collect();
    let mid = sizes.len() / 2;
    let typical = *sizes.select_nth_unstable(mid).1;
    let total: usize = found.iter().map(|g| g.1.len()).sum();
    let (groups, cells): (Vec<Vec<[f64; 3]>>, Vec<Vec<usize>>) =
        found.into_iter().filter(|g| g.1.len() <= MAX_GROUP_RATIO * typical).map(|(c, p)| (p, c)).unzip();
    let alike: usize = groups.iter().map(|g| g.len()).sum();
    let group_blocks: std::collections::HashSet<(i64, i64)> = cells
        .iter()
        .flatten()
        .map(|&c| {
            let (x, y) = grid.centre(c);
            ((x / BLOCK_M).floor() as i64, (y / BLOCK_M).floor() as i64)
        })
        .collect();
    let blocks: std::collections::HashSet<(i64, i64)> =
        flat.iter().map(|p| ((p[0] / BLOCK_M).floor() as i64, (p[1] / BLOCK_M).floor() as i64)).collect();
    let cover = group_blocks.len() as f64 / blocks.len().max(1) as f64;
    if groups.len() < params.min_groups || cover < params.min_cover || (alike as f64) < MIN_ALIKE * total as f64 {
        return None;
    }
    let all: Vec<usize> = (0..groups.len()).collect();
    let offset_m = pooled_top(&groups, &all)?;
    // Jackknife over ten folds of the groups.
    const FOLDS: usize = 10;
    let tops: Vec<f64> = (0..FOLDS)
        .filter_map(|k| {
            let keep: Vec<usize> = all.iter().copied().filter(|g| g % FOLDS != k).collect();
            pooled_top(&groups, &keep)
        })
        .collect();
    let mean = tops.iter().sum::<f64>() / tops.len().max(1) as f64;
    let folds = tops.len() as f64;
    let repeat_sigma_m = ((folds - 1.0) / folds * tops.iter().map(|t| (t - mean).powi(2)).sum::<f64>()).sqrt();
    if !(offset_m > 0.0 && offset_m <= params.max_offset_m) {
        return None;
    }
    let snr = offset_m / noise_smooth.max(1e-9);
    Some(Conveying {
        measured: cover >= params.min_measured_cover && snr >= params.min_snr,
        snr,
        offset_m,
        sigma_m: repeat_sigma_m.hypot(MODEL_SIGMA_FRACTION * offset_m),
        repeat_sigma_m,
        groups: groups.len(),
        cover,
        plate_noise_m: noise_smooth,
    })
}

/// The wheels' common top. Every group's points are in its own frame
/// (centred, its long axis first, each axis scaled by the group's extent:
/// the wheels of a deck are alike), each group weighted alike. First the
/// tread's curvature along the long axis, shared, with each group's level
/// and tilts its own: the ridge of each group is where its fitted profile
/// peaks (a camera off to one side sees less of a wheel's far flank, so a
/// group's centre is not its ridge). Then the central strip around each
/// ridge (where a round tread is a parabola within a fraction of a
/// millimetre), all groups pooled, fitted with a quadratic along the long
/// axis and a line across: the top is its value at the ridge, refitted
/// without the points far below the fit (flying pixels at the wheels'
/// sides). One wheel's points are too noisy to fix the top; a deck's
/// thousands are not.
fn pooled_top(groups: &[Vec<[f64; 3]>], use_groups: &[usize]) -> Option<f64> {
    let ridges = ridges(groups, use_groups)?;
    let basis = |u: f64, v: f64| nalgebra::SVector::<f64, 4>::new(1.0, u, u * u, v);
    let strip = |u: f64, v: f64| u.abs() <= STRIP_HALF && v.abs() <= STRIP_HALF;
    let fit = |keep: &dyn Fn(f64, f64, f64) -> bool| {
        let mut ata = nalgebra::SMatrix::<f64, 4, 4>::zeros();
        let mut atb = nalgebra::SVector::<f64, 4>::zeros();
        let mut n = 0;
        for (&g, &ridge) in use_groups.iter().zip(&ridges) {
            let w = 1.0 / groups[g].len() as f64;
            for p in &groups[g] {
                let u = p[0] - ridge;
                if !(strip(u, p[1]) && keep(u, p[1], p[2])) {
                    continue;
                }
                let b = basis(u, p[1]);
                ata += w * b * b.transpose();
                atb += w * b * p[2];
                n += 1;
            }
        }
        (n >= 30).then(|| ata.try_inverse()).flatten().map(|inv| inv * atb)
    };
    let first = fit(&|_, _, _| true)?;
    let (mut n, mut ss) = (0usize, 0.0);
    for (&g, &ridge) in use_groups.iter().zip(&ridges) {
        for p in &groups[g] {
            let u = p[0] - ridge;
            if strip(u, p[1]) {
                ss += (p[2] - first.dot(&basis(u, p[1]))).powi(2);
                n += 1;
            }
        }
    }
    let sd = (ss / n.max(1) as f64).sqrt();
    let refit = fit(&|u, v, h| h - first.dot(&basis(u, v)) > -2.5 * sd).unwrap_or(first);
    Some(refit[0])
}

/// Where each group's ridge is along its long axis (group units, within
/// ±0.4): a profile `a + b·u + c·u² + d·v` per group with the curvature `c`
/// shared, fitted by alternating the groups' own terms and the shared one.
fn ridges(groups: &[Vec<[f64; 3]>], use_groups: &[usize]) -> Option<Vec<f64>> {
    let mut c = 0.0;
    let mut own = vec![nalgebra::Vector3::<f64>::zeros(); use_groups.len()];
    for _ in 0..8 {
        for (k, &g) in use_groups.iter().enumerate() {
            let mut ata = nalgebra::Matrix3::<f64>::zeros();
            let mut atb = nalgebra::Vector3::<f64>::zeros();
            for p in &groups[g] {
                let b = nalgebra::Vector3::new(1.0, p[0], p[1]);
                ata += b * b.transpose();
                atb += b * (p[2] - c * p[0] * p[0]);
            }
            own[k] = ata.try_inverse().map_or(own[k], |inv| inv * atb);
        }
        let (mut num, mut den) = (0.0, 0.0);
        for (k, &g) in use_groups.iter().enumerate() {
            let w = 1.0 / groups[g].len() as f64;
            for p in &groups[g] {
                let rest = p[2] - own[k].dot(&nalgebra::Vector3::new(1.0, p[0], p[1]));
                num += w * rest * p[0] * p[0];
                den += w * p[0].powi(4);
            }
        }
        if den <= 0.0 {
            return None;
        }
        c = num / den;
    }
    Some(own.iter().map(|o| if c < 0.0 { (-o[1] / (2.0 * c)).clamp(-0.4, 0.4) } else { 0.0 }).collect())
}

/// The side of a cell holding about two points: 1.5 × the spacing of the
/// points within a metre of the camera's foot (or of all, when too few are),
/// from the points per occupied 2 cm square.
fn cell_size(flat: &[[f64; 3]]) -> f64 {
    let near: Vec<&[f64; 3]> = flat.iter().filter(|p| p[0].abs() < 1.0 && p[1].abs() < 1.0).collect();
    let pts: Vec<&[f64; 3]> = if near.len() >= 200 { near } else { flat.iter().collect() };
    let squares: std::collections::HashSet<(i64, i64)> =
        pts.iter().map(|p| ((p[0] / 0.02).floor() as i64, (p[1] / 0.02).floor() as i64)).collect();
    let area = squares.len() as f64 * 0.02 * 0.02;
    (1.5 * (area / pts.len().max(1) as f64).sqrt()).max(1e-3)
}

/// Square cells on the plate of about two points each, and the points sorted by cell.
struct Grid {
    cell: f64,
    origin: [f64; 2],
    width: usize,
    height: usize,
    /// Points of cell `c`: `order[starts[c]..starts[c + 1]]`.
    starts: Vec<u32>,
    order: Vec<u32>,
}

impl Grid {
    /// The grid of `cell`-sized squares over `flat`.
    fn new(flat: &[[f64; 3]], cell: f64) -> Option<Grid> {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in flat {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let (width, height) = (((hi[0] - lo[0]) / cell) as usize + 1, ((hi[1] - lo[1]) / cell) as usize + 1);
        if width.checked_mul(height)? > MAX_CELLS {
            return None;
        }
        let index = |p: &[f64; 3]| ((p[1] - lo[1]) / cell) as usize * width + ((p[0] - lo[0]) / cell) as usize;
        let mut starts = vec![0u32; width * height + 1];
        for p in flat {
            starts[index(p) + 1] += 1;
        }
        for c in 0..width * height {
            starts[c + 1] += starts[c];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; flat.len()];
        for (i, p) in flat.iter().enumerate() {
            let c = index(p);
            order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        Some(Grid { cell, origin: lo, width, height, starts, order })
    }

    fn points(&self, c: usize) -> &[u32] {
        &self.order[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    fn centre(&self, c: usize) -> (f64, f64) {
        (
            self.origin[0] + ((c % self.width) as f64 + 0.5) * self.cell,
            self.origin[1] + ((c / self.width) as f64 + 0.5) * self.cell,
        )
    }

    /// The cells within `r` cells of `c` (clipped at the grid's edge).
    fn around(&self, c: usize, r: usize) -> impl Iterator<Item = usize> + '_ {
        let (x, y) = (c % self.width, c / self.width);
        let (x0, x1) = (x.saturating_sub(r), (x + r).min(self.width - 1));
        let (y0, y1) = (y.saturating_sub(r), (y + r).min(self.height - 1));
        (y0..=y1).flat_map(move |yy| (x0..=x1).map(move |xx| yy * self.width + xx))
    }

    /// Each cell's mean height over its 3×3 block (`NaN` under three points):
    /// the noise averaged before anything is thresholded.
    fn box_mean(&self, flat: &[[f64; 3]]) -> Vec<f64> {
        let sums: Vec<(u32, f64)> = (0..self.width * self.height)
            .map(|c| {
                let p = self.points(c);
                (p.len() as u32, p.iter().map(|&i| flat[i as usize][2]).sum())
            })
            .collect();
        (0..self.width * self.height)
            .map(|c| {
                let (n, s) = self.around(c, 1).fold((0, 0.0), |(n, s), k| (n + sums[k].0, s + sums[k].1));
                if n >= 3 { s / n as f64 } else { f64::NAN }
            })
            .collect()
    }

    /// The plate's local level under each cell: the median, over a window
    /// of 6 cm (twice the longest wheel; the level changes slowly), of the
    /// mean smoothed heights of the cells not `masked` in blocks of about
    /// 9 mm; one median per tile of blocks.
    fn local_median(&self, smooth: &[f64], masked: &[bool]) -> Vec<f64> {
        let r = ((0.06 / self.cell).round() as usize).max(3);
        let b = (r / 7).max(1);
        let (bw, bh) = (self.width.div_ceil(b), self.height.div_ceil(b));
        let (mut sum, mut count) = (vec![0.0; bw * bh], vec![0u32; bw * bh]);
        for (c, (&v, &m)) in smooth.iter().zip(masked).enumerate() {
            if !m && v.is_finite() {
                let k = (c / self.width / b) * bw + (c % self.width) / b;
                sum[k] += v;
                count[k] += 1;
            }
        }
        let means: Vec<f64> =
            sum.iter().zip(&count).map(|(s, &n)| if n > 0 { s / n as f64 } else { f64::NAN }).collect();
        let (rb, tile) = ((r / b).max(1), (r / (3 * b)).max(1));
        let mut out = vec![f64::NAN; smooth.len()];
        let mut window = Vec::new();
        for ty in (0..bh).step_by(tile) {
            for tx in (0..bw).step_by(tile) {
                let (cx, cy) = ((tx + tile / 2).min(bw - 1), (ty + tile / 2).min(bh - 1));
                window.clear();
                for y in cy.saturating_sub(rb)..=(cy + rb).min(bh - 1) {
                    for x in cx.saturating_sub(rb)..=(cx + rb).min(bw - 1) {
                        let m = means[y * bw + x];
                        if m.is_finite() {
                            window.push(m);
                        }
                    }
                }
                if window.len() < 8 {
                    continue;
                }
                let mid = window.len() / 2;
                let level = *window.select_nth_unstable_by(mid, f64::total_cmp).1;
                for y in ty * b..((ty + tile) * b).min(self.height) {
                    for x in tx * b..((tx + tile) * b).min(self.width) {
                        out[y * self.width + x] = level;
                    }
                }
            }
        }
        out
    }

    /// `cells` grown by `r` cells (a square window: rows, then columns, each
    /// a running count over the window).
    fn dilate(&self, cells: &[bool], r: usize) -> Vec<bool> {
        let (w, h) = (self.width, self.height);
        // Set where any of `line(0..n)` within `r` of it is set.
        let grow = |n: usize, line: &dyn Fn(usize) -> bool, out: &mut dyn FnMut(usize, bool)| {
            let mut prefix = vec![0u32; n + 1];
            for i in 0..n {
                prefix[i + 1] = prefix[i] + u32::from(line(i));
            }
            for i in 0..n {
                out(i, prefix[(i + r + 1).min(n)] > prefix[i.saturating_sub(r)]);
            }
        };
        let mut rows = vec![false; cells.len()];
        for y in 0..h {
            grow(w, &|x| cells[y * w + x], &mut |x, v| rows[y * w + x] = v);
        }
        let mut out = vec![false; cells.len()];
        for x in 0..w {
            grow(h, &|y| rows[y * w + x], &mut |y, v| out[y * w + x] = v);
        }
        out
    }

    /// The 8-connected groups of raised cells.
    fn groups(&self, raised: &[bool]) -> Vec<Vec<usize>> {
        let mut seen = vec![false; raised.len()];
        let mut out = Vec::new();
        for start in 0..raised.len() {
            if !raised[start] || seen[start] {
                continue;
            }
            seen[start] = true;
            let (mut stack, mut cells) = (vec![start], Vec::new());
            while let Some(c) = stack.pop() {
                cells.push(c);
                for n in self.around(c, 1) {
                    if raised[n] && !seen[n] {
                        seen[n] = true;
                        stack.push(n);
                    }
                }
            }
            out.push(cells);
        }
        out
    }

    /// A group's core points (its cells whose neighbours are all raised) in
    /// its own frame: centred, its long axis first, each axis in units of the
    /// core's extent along it, heights above the local plate (metres);
    /// `None` under twelve points.
    fn group_points(
        &self,
        cells: &[usize],
        raised: &[bool],
        background: &[f64],
        flat: &[[f64; 3]],
    ) -> Option<Vec<[f64; 3]>> {
        // The group's core: the smoothing spread it a cell onto the plate
        // (and onto a wheel's sides), so its border cells are left out.
        let pts: Vec<[f64; 3]> = cells
            .iter()
            .filter(|&&c| background[c].is_finite() && self.around(c, 1).all(|k| raised[k]))
            .flat_map(|&c| self.points(c).iter().map(move |&i| (c, i)))
            .map(|(c, i)| {
                let p = flat[i as usize];
                [p[0], p[1], p[2] - background[c]]
            })
            .collect();
        if pts.len() < 12 {
            return None;
        }
        let n = pts.len() as f64;
        let (cx, cy) = (pts.iter().map(|p| p[0]).sum::<f64>() / n, pts.iter().map(|p| p[1]).sum::<f64>() / n);
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in &pts {
            let (x, y) = (p[0] - cx, p[1] - cy);
            sxx += x * x;
            sxy += x * y;
            syy += y * y;
        }
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let (c, s) = (angle.cos(), angle.sin());
        let local: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| {
                let (x, y) = (p[0] - cx, p[1] - cy);
                [c * x + s * y, -s * x + c * y]
            })
            .collect();
        // The extent along each axis from the spread (a uniform footprint of
        // length L has σ = L / √12), not the outermost, perhaps flying, points.
        let extent = |k: usize| (12.0 * local.iter().map(|q| q[k] * q[k]).sum::<f64>() / n).sqrt().max(1e-6);
        let (long, across) = (extent(0), extent(1));
        Some(local.iter().zip(&pts).map(|(q, p)| [q[0] / long, q[1] / across, p[2]]).collect())
    }
}

/// The wheel tops above a fitted plate, with the plate refitted without
/// them: wheel tops a centimetre up sit inside a plane fit's band and pull
/// it, so once seen, `refit(plate, band)` refits it within half their
/// height (at most `band_m`), and they are looked for again above it.
pub fn above_refitted_plate<T>(
    all: &[Point3<f64>],
    plate: T,
    plane: impl Fn(&T) -> Plane,
    refit: impl FnOnce(&T, f64) -> T,
    band_m: f64,
    params: &ConveyingParams,
) -> (T, Option<Conveying>) {
    let Some(seen) = conveying_surface(all, &plane(&plate), params) else { return (plate, None) };
    let plate = refit(&plate, band_m.min(0.5 * seen.offset_m));
    let found = conveying_surface(all, &plane(&plate), params);
    (plate, found)
}

/// What was seen above a plate, as reports name it: `measured`,
/// `too_noisy` (wheel tops seen, their height not measured) or `none`.
pub fn state_name(seen: Option<&Conveying>) -> &'static str {
    match seen {
        Some(c) if c.measured => "measured",
        Some(_) => "too_noisy",
        None => "none",
    }
}

/// `plate` moved `offset_m` towards the camera (its normal's side): the
/// conveying surface's plane.
pub fn raised(plate: &Plane, offset_m: f64) -> Plane {
    Plane { normal: plate.normal, d: plate.d + offset_m }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Unit;

    /// A camera 1.2 m above a plate, sampled every 4 mm with ±`noise`
    /// jitter, raised by `height(x, y)` (metres above the plate).
    fn surface(noise: f64, height: impl Fn(f64, f64) -> f64) -> (Vec<Point3<f64>>, Plane) {
        let plate = Plane { normal: Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)), d: -1.2 };
        let mut pts = Vec::new();
        let mut k = 0u64;
        for i in -150..150 {
            for j in -100..100 {
                let (x, y) = (i as f64 * 0.004, j as f64 * 0.004);
                k = k.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let jitter = ((k >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 2.0 * noise;
                pts.push(Point3::new(x, y, 1.2 - height(x, y) + jitter));
            }
        }
        (pts, plate)
    }

    /// Wheels every 90 mm, 24 mm wide: flat tops 58 mm long `offset` up, or
    /// round ones of radius `r` standing `offset` out of the plate.
    fn wheels(offset: f64, r: Option<f64>) -> impl Fn(f64, f64) -> f64 {
        move |x: f64, y: f64| {
            let (lx, ly) = (x.rem_euclid(0.09) - 0.045, y.rem_euclid(0.09) - 0.045);
            if ly.abs() >= 0.012 {
                return 0.0;
            }
            match r {
                None if lx.abs() < 0.029 => offset,
                None => 0.0,
                Some(r) => ((r * r - lx * lx).max(0.0).sqrt() - (r - offset)).max(0.0),
            }
        }
    }

    fn deck(offset: f64, noise: f64, with_wheels: bool) -> (Vec<Point3<f64>>, Plane) {
        let w = wheels(offset, None);
        surface(noise, move |x, y| if with_wheels { w(x, y) } else { 0.0 })
    }

    #[test]
    fn finds_wheel_tops_above_the_plate() {
        let (pts, plate) = deck(0.012, 0.002, true);
        let c = conveying_surface(&pts, &plate, &ConveyingParams::default()).expect("a deck");
        assert!(c.measured, "{c:?}");
        assert!((c.offset_m - 0.012).abs() < 0.001, "{c:?}");
        assert!(c.groups > 50 && c.cover > 0.8, "{c:?}");
        let up = raised(&plate, c.offset_m);
        assert!((up.signed_distance(&Point3::origin()) - (1.2 - c.offset_m)).abs() < 1e-12);
    }

    #[test]
    fn a_round_treads_top_is_its_ridge_not_its_mean() {
        // Radius 30 mm, 15 mm out of the plate: the tread's mean height over
        // its footprint is 10 mm, its ridge 15.
        let (pts, plate) = surface(0.002, wheels(0.015, Some(0.03)));
        let c = conveying_surface(&pts, &plate, &ConveyingParams::default()).expect("a deck");
        assert!((c.offset_m - 0.015).abs() < 0.0015, "{c:?}");
    }

    #[test]
    fn a_mat_on_the_floor_is_no_deck() {
        // One raised slab over a third of the view, 10 mm up: a carpet, a step.
        let (pts, plate) = surface(0.002, |x, _| if x > 0.2 { 0.01 } else { 0.0 });
        assert_eq!(conveying_surface(&pts, &plate, &ConveyingParams::default()), None);
    }

    #[test]
    fn dilation_grows_by_the_radius_in_every_direction() {
        let grid = Grid { cell: 1.0, origin: [0.0, 0.0], width: 7, height: 5, starts: vec![0; 36], order: vec![] };
        let mut cells = vec![false; 35];
        cells[0] = true; // a corner
        cells[2 * 7 + 5] = true; // (5, 2)
        let grown = grid.dilate(&cells, 1);
        let set: Vec<(usize, usize)> = (0..35).filter(|&c| grown[c]).map(|c| (c % 7, c / 7)).collect();
        let mut want = vec![(0, 0), (1, 0), (0, 1), (1, 1)];
        for y in 1..=3 {
            for x in 4..=6 {
                want.push((x, y));
            }
        }
        want.sort_by_key(|&(x, y)| (y, x));
        assert_eq!(set, want);
    }

    #[test]
    fn a_plain_plate_has_no_conveying_surface() {
        let (pts, plate) = deck(0.012, 0.002, false);
        assert_eq!(conveying_surface(&pts, &plate, &ConveyingParams::default()), None);
    }
}
