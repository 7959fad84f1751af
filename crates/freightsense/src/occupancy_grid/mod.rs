//! `occupancy-grid`: a 2-D obstacle grid in the robot frame from an AGV's
//! depth cameras, by the cascade filter of the AGV paper.
//!
//! Per camera, every depth pixel becomes a point in the robot frame
//! (`camera_to_robot`), and the cascade runs:
//!
//! 1. **pass-through** (the paper's Eq. 4): depth inside `[min_range, max_range]`,
//!    inside the grid, not above the robot's band (`max_height_m`: a ceiling is
//!    no obstacle);
//! 2. **floor reflections** (Eq. 5): a glossy floor mirrors what stands on it and
//!    the lamps above, and a stereo camera measures the mirror image — below the
//!    floor. With the camera's tilt known (here its whole `camera_to_robot`),
//!    points more than `floor_band_m` below the floor are dropped;
//! 3. **cell analysis** (Eq. 6): points within `floor_band_m` of the floor are
//!    floor seen (free-space evidence); the others are binned into cells, and a
//!    cell is cleared when its highest point is below `min_height_m`, when it
//!    holds fewer than `min_points`, or when its points spread less than
//!    `min_spread_m` vertically — unless the floor was seen under it, which makes
//!    it a hanging obstacle (a table top, a shelf over the band) that a flat
//!    spread must not clear;
//! 4. **neighbours**: an occupied cell with fewer than `min_neighbours` occupied
//!    cells among its 8 neighbours is speckle — unless it holds `keep_points`
//!    or more (a thin pole fills one cell with many points).
//!
//! Free cells come from rays that reach the floor ([`free`]): a cell is free
//! where the floor was seen in it, or where it lies along a camera's azimuth
//! closer than the farthest floor seen and the nearest obstacle. The rest is
//! unknown. Values are `nav_msgs/OccupancyGrid`'s: −1 unknown, 0 free, 100
//! occupied, row-major from cell (0, 0) at `origin_m`.

pub mod free;

use crate::depth::DepthImage;
use crate::error::{Error, Result};
use nalgebra::Isometry3;
use serde::Serialize;

/// `nav_msgs/OccupancyGrid`'s value of a cell nothing was seen in.
pub const UNKNOWN: i8 = -1;
/// The value of a cell seen empty.
pub const FREE: i8 = 0;
/// The value of a cell holding an obstacle.
pub const OCCUPIED: i8 = 100;

/// The cascade's settings: the grid, the robot's height band and each
/// stage's thresholds (a stage is off with its threshold at 0, or `None`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridParams {
    /// Cell side, metres.
    pub resolution_m: f64,
    /// The grid reaches this far from the robot's origin along ±x and ±y, metres.
    pub extent_m: f64,
    /// The band's bottom: a cell whose highest point is lower is floor, metres above the floor.
    pub min_height_m: f64,
    /// The band's top (the robot's height with a margin): points above are not obstacles, metres.
    pub max_height_m: f64,
    /// Depth nearer than this is dropped (the camera's minimum range), metres of z-depth.
    pub min_range_m: f64,
    /// Depth farther than this is dropped (the threshold filter), metres of z-depth.
    pub max_range_m: f64,
    /// Points within this of the floor are the floor; with `reflections` on, points
    /// farther below it are mirror images and dropped, metres.
    pub floor_band_m: f64,
    /// Whether the floor-reflection stage runs (off: points below the floor band are kept as obstacles).
    pub reflections: bool,
    /// A cell with fewer points above the floor band is cleared (0 = off).
    pub min_points: u32,
    /// A cell below `hanging_clearance_m` whose points spread less than this
    /// vertically is cleared (a phantom spot, a film of floor noise), metres (0 = off).
    pub min_spread_m: f64,
    /// Each depth pixel off the floor takes the median of the depths within 3σ of
    /// its own in a window of this radius, pixels (0 = off): the D455's depth noise
    /// is centimetres at 2–3 m, and spills an obstacle into the cell before it.
    pub denoise_px: u32,
    /// An occupied cell with fewer occupied cells among its 8 neighbours is cleared (0 = off).
    pub min_neighbours: u32,
    /// An isolated cell with at least this many points is kept all the same (a thin pole).
    pub keep_points: u32,
    /// An occupied cell whose lowest point is at least this high, with the floor
    /// seen in it by a camera lower than that point, is `hanging`, metres.
    pub hanging_clearance_m: f64,
    /// An occupied cell whose highest point is below this is `floor_level`, metres.
    pub low_obstacle_m: f64,
}

impl Default for GridParams {
    fn default() -> Self {
        GridParams {
            resolution_m: 0.05,
            extent_m: 4.0,
            min_height_m: 0.05,
            max_height_m: 1.8,
            min_range_m: 0.3,
            max_range_m: 3.0,
            floor_band_m: 0.03,
            reflections: true,
            min_points: 2,
            min_spread_m: 0.02,
            denoise_px: 1,
            min_neighbours: 2,
            keep_points: 20,
            hanging_clearance_m: 0.1,
            low_obstacle_m: 0.15,
        }
    }
}

impl GridParams {
    /// Checks that the settings make a grid: positive sizes, a band, a range.
    pub fn check(&self) -> Result<()> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::Invalid(format!("--{name} must be positive, got {v}")))
            }
        };
        let not_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::Invalid(format!("--{name} must be 0 or more, got {v}")))
            }
        };
        positive("resolution-m", self.resolution_m)?;
        positive("extent-m", self.extent_m)?;
        positive("max-range-m", self.max_range_m)?;
        not_negative("min-range-m", self.min_range_m)?;
        not_negative("floor-band-m", self.floor_band_m)?;
        not_negative("min-spread-m", self.min_spread_m)?;
        if self.denoise_px > 3 {
            return Err(Error::Invalid(format!("--denoise-px is at most 3, got {}", self.denoise_px)));
        }
        not_negative("hanging-clearance-m", self.hanging_clearance_m)?;
        not_negative("low-obstacle-m", self.low_obstacle_m)?;
        if !(self.max_height_m.is_finite() && self.min_height_m.is_finite() && self.max_height_m > self.min_height_m) {
            return Err(Error::Invalid(format!(
                "--max-height-m ({}) must be above --min-height-m ({})",
                self.max_height_m, self.min_height_m
            )));
        }
        if self.max_range_m <= self.min_range_m {
            return Err(Error::Invalid(format!(
                "--max-range-m ({}) must be beyond --min-range-m ({})",
                self.max_range_m, self.min_range_m
            )));
        }
        let side = 2.0 * self.extent_m / self.resolution_m;
        if side > MAX_SIDE_CELLS as f64 {
            return Err(Error::Invalid(format!(
                "a grid of ±{} m at {} m cells is {side:.0} cells a side, more than {MAX_SIDE_CELLS}",
                self.extent_m, self.resolution_m
            )));
        }
        Ok(())
    }
}

/// The most pixels a median window holds (radius 3).
const MAX_WINDOW: usize = 49;

/// The largest grid side accepted, cells (a 100 m square at 2.5 cm).
pub const MAX_SIDE_CELLS: usize = 4096;

/// Where the cells are: `width` × `height` cells of `resolution_m`, cell
/// (0, 0)'s corner at `origin_m` in the robot frame, rows along +y.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridLayout {
    /// Cell side, metres.
    pub resolution_m: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// The robot-frame corner of cell (0, 0), metres.
    pub origin_m: [f64; 2],
}

impl GridLayout {
    /// The square grid of `params`, centred on the robot's origin.
    pub fn of(params: &GridParams) -> GridLayout {
        let side = (2.0 * params.extent_m / params.resolution_m).ceil().max(1.0) as usize;
        let half = side as f64 * params.resolution_m / 2.0;
        GridLayout { resolution_m: params.resolution_m, width: side, height: side, origin_m: [-half, -half] }
    }

    /// The row-major index of the cell holding robot-frame `(x, y)`, if any.
    pub fn index(&self, x: f64, y: f64) -> Option<usize> {
        let c = (x - self.origin_m[0]) / self.resolution_m;
        let r = (y - self.origin_m[1]) / self.resolution_m;
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height)
            .then(|| r as usize * self.width + c as usize)
    }

    /// The robot-frame centre of cell `i`, metres.
    pub fn center(&self, i: usize) -> [f64; 2] {
        let (c, r) = (i % self.width, i / self.width);
        [
            self.origin_m[0] + (c as f64 + 0.5) * self.resolution_m,
            self.origin_m[1] + (r as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.width * self.height
    }

    /// Whether the grid has no cell (never, for a layout made by [`GridLayout::of`]).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What one camera saw: a depth frame with its pixel rays, or points in the camera frame.
#[derive(Debug, Clone, Copy)]
pub enum Observation<'a> {
    /// A z-depth frame and `camera.normalized_grid()` of its camera.
    Depth {
        /// The frame.
        depth: &'a DepthImage,
        /// One normalised ray per pixel.
        rays: &'a [[f32; 2]],
    },
    /// A cloud in the camera's frame, metres (a PLY or a PointCloud2).
    Points(&'a [[f32; 3]]),
}

/// How an occupied cell stands: on the floor and low, on the floor and tall,
/// or over seen floor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CellClass {
    /// All of it below `low_obstacle_m` (a pallet, a cable duct, a fork).
    FloorLevel,
    /// Standing on the floor and reaching above `low_obstacle_m`.
    Body,
    /// Its lowest point above `hanging_clearance_m` with the floor seen under it
    /// by a camera lower than that point (a table top, a shelf over the band):
    /// what a 2-D laser at wheel height misses.
    Hanging,
}

/// One occupied cell and what put it there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OccupiedCell {
    /// `[column, row]` in the grid.
    pub cell: [usize; 2],
    /// Its centre in the robot frame, metres.
    pub center_m: [f64; 2],
    /// Lowest point above the floor band, metres above the floor.
    pub z_min_m: f64,
    /// Highest point, metres above the floor.
    pub z_max_m: f64,
    /// Points in it (the evidence).
    pub points: u32,
    /// How it stands.
    pub class: CellClass,
    /// Seconds since it was last seen occupied (0 in the frame that saw it; with `--decay-s`, more).
    pub age_s: f64,
}

/// Points and cells one stage removed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Removed {
    /// Cells cleared (0 for point stages).
    pub cells: usize,
    /// Points dropped.
    pub points: usize,
}

/// What the cascade did, stage by stage (`null` for a stage switched off).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StageCounts {
    /// Pixels with a depth, or points read.
    pub input_points: usize,
    /// Pass-through: depth outside the range.
    pub out_of_range: usize,
    /// Pass-through: outside the grid.
    pub outside_grid: usize,
    /// Pass-through: above the band.
    pub above_band: usize,
    /// Mirror images below the floor.
    pub reflections: Option<Removed>,
    /// Points within the floor band: the floor seen.
    pub floor_points: usize,
    /// Points left for the cells.
    pub band_points: usize,
    /// Cells whose highest point is below the band.
    pub too_low: Removed,
    /// Cells with too few points.
    pub too_few: Option<Removed>,
    /// Cells too flat to stand up.
    pub too_flat: Option<Removed>,
    /// Isolated cells.
    pub isolated: Option<Removed>,
}

/// The grid of one frame (or one set of frames from several cameras).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Where the cells are.
    pub layout: GridLayout,
    /// −1 / 0 / 100 per cell, row-major from cell (0, 0).
    pub data: Vec<i8>,
    /// The occupied cells, in index order.
    pub cells: Vec<OccupiedCell>,
    /// What each stage removed.
    pub stages: StageCounts,
}

impl Grid {
    /// Cells of value `v`.
    pub fn count(&self, v: i8) -> usize {
        self.data.iter().filter(|&&d| d == v).count()
    }
}

/// Per cell, what the points in it said.
#[derive(Debug, Clone, Copy)]
struct CellStats {
    /// Points above the floor band.
    count: u32,
    z_min: f32,
    z_max: f32,
}

const EMPTY: CellStats = CellStats { count: 0, z_min: f32::INFINITY, z_max: f32::NEG_INFINITY };

/// The median of nine values by Devillard's 19 compare-exchanges (no branch).
fn median9(mut p: [u16; 9]) -> u16 {
    const PAIRS: [(usize, usize); 19] = [
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 1),
        (3, 4),
        (6, 7),
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 3),
        (5, 8),
        (4, 7),
        (3, 6),
        (1, 4),
        (2, 5),
        (4, 7),
        (4, 2),
        (6, 4),
        (4, 2),
    ];
    for (a, b) in PAIRS {
        let (x, y) = (p[a], p[b]);
        p[a] = x.min(y);
        p[b] = x.max(y);
    }
    p[4]
}

/// Points counted by what the pass-through and the floor made of them.
#[derive(Debug, Clone, Copy, Default)]
struct PointCounts {
    input: usize,
    out_of_range: usize,
    outside_grid: usize,
    above_band: usize,
    floor: usize,
    reflected: usize,
    band: usize,
}

/// One camera's points on their way into the cells: its pose as f32, the
/// grid, and the stats they go into. The subcommand's hot loop.
struct Bins<'a> {
    m: nalgebra::Matrix3<f32>,
    t: [f32; 3],
    origin: [f32; 2],
    inv_res: f32,
    width: usize,
    height: usize,
    band: f32,
    top: f32,
    reflections: bool,
    bit: u8,
    stats: &'a mut [CellStats],
    floor: &'a mut [u8],
    counts: PointCounts,
}

impl Bins<'_> {
    /// A camera-frame point inside the range.
    #[inline(always)]
    fn add(&mut self, x: f32, y: f32, z: f32) {
        let (m, t) = (&self.m, &self.t);
        let pz = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)] * z + t[2];
        if pz > self.top {
            self.counts.above_band += 1;
            return;
        }
        let px = m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)] * z + t[0];
        let py = m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)] * z + t[1];
        let (c, r) = ((px - self.origin[0]) * self.inv_res, (py - self.origin[1]) * self.inv_res);
        if !(c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height) {
            self.counts.outside_grid += 1;
            return;
        }
        let i = r as usize * self.width + c as usize;
        if pz.abs() <= self.band {
            self.counts.floor += 1;
            self.floor[i] |= self.bit;
        } else if pz < -self.band && self.reflections {
            self.counts.reflected += 1;
        } else {
            self.counts.band += 1;
            let cell = &mut self.stats[i];
            cell.count += 1;
            cell.z_min = cell.z_min.min(pz);
            cell.z_max = cell.z_max.max(pz);
        }
    }

    /// Every pixel of a depth frame; those off the floor through the median (`rad` > 0).
    fn depth(&mut self, depth: &DepthImage, rays: &[[f32; 2]], near: f32, far: f32, rad: usize) {
        let scale = depth.scale as f32;
        let (w, h) = (depth.width as usize, depth.height as usize);
        let (lo_raw, hi_raw) = ((near / scale).ceil() as u32, (far / scale).floor() as u32);
        // σ(z) = this × z², the D455's error model.
        let sigma_per_m2 = crate::depth::d455_depth_sigma_m(1.0) as f32;
        let mut window = [0u16; MAX_WINDOW];
        let (m2, tz, band) = ([self.m[(2, 0)], self.m[(2, 1)], self.m[(2, 2)]], self.t[2], self.band);
        for (v, (row, row_rays)) in depth.data.chunks_exact(w).zip(rays.chunks_exact(w)).enumerate() {
            for (u, (&d, ray)) in row.iter().zip(row_rays).enumerate() {
                if d == 0 {
                    continue;
                }
                self.counts.input += 1;
                if !(lo_raw..=hi_raw).contains(&(d as u32)) {
                    self.counts.out_of_range += 1;
                    continue;
                }
                let mut z = d as f32 * scale;
                // Only points in the band are worth the median: the floor's noise
                // cannot make an obstacle, an obstacle's moves it a cell.
                let height = z * (m2[0] * ray[0] + m2[1] * ray[1] + m2[2]) + tz;
                if rad > 0 && height > band && height <= self.top {
                    let gate = (3.0 * sigma_per_m2 * z * z + 0.02) / scale;
                    let (lo, hi) = (d as f32 - gate, d as f32 + gate);
                    let inside = |q: u16| q != 0 && (q as f32) >= lo && (q as f32) <= hi;
                    // The common case, a full 3×3 inside the gate, by a sorting network:
                    // the insertion below branches on every value.
                    let full = (rad == 1 && u >= 1 && v >= 1 && u + 1 < w && v + 1 < h)
                        .then(|| {
                            let at = |dv: usize, du: usize| depth.data[(v + dv - 1) * w + u + du - 1];
                            [at(0, 0), at(0, 1), at(0, 2), at(1, 0), at(1, 1), at(1, 2), at(2, 0), at(2, 1), at(2, 2)]
                        })
                        .filter(|p| p.iter().all(|&q| inside(q)));
                    if let Some(p) = full {
                        z = median9(p) as f32 * scale;
                    } else {
                        let mut n = 0;
                        for vv in v.saturating_sub(rad)..(v + rad + 1).min(h) {
                            let nrow = &depth.data[vv * w..(vv + 1) * w];
                            for &q in &nrow[u.saturating_sub(rad)..(u + rad + 1).min(w)] {
                                if inside(q) {
                                    // Insertion into the sorted window (at most 49 values).
                                    let mut j = n;
                                    while j > 0 && window[j - 1] > q {
                                        window[j] = window[j - 1];
                                        j -= 1;
                                    }
                                    window[j] = q;
                                    n += 1;
                                }
                            }
                        }
                        z = window[n / 2] as f32 * scale;
                    }
                }
                self.add(ray[0] * z, ray[1] * z, z);
            }
        }
    }
}

/// Builds grids for a fixed set of cameras: the per-camera tables free space
/// needs are made once, so that a batch pays for them once.
#[derive(Debug, Clone)]
pub struct Mapper {
    params: GridParams,
    layout: GridLayout,
    cameras: Vec<free::CameraFan>,
    poses: Vec<Isometry3<f64>>,
}

/// The most cameras one grid merges (one bit each in a cell's floor mask).
pub const MAX_CAMERAS: usize = 8;

impl Mapper {
    /// A mapper for cameras at `camera_to_robot` poses.
    pub fn new(params: GridParams, camera_to_robot: &[Isometry3<f64>]) -> Result<Mapper> {
        params.check()?;
        if camera_to_robot.is_empty() || camera_to_robot.len() > MAX_CAMERAS {
            return Err(Error::Invalid(format!(
                "an occupancy grid takes 1 to {MAX_CAMERAS} cameras, got {}",
                camera_to_robot.len()
            )));
        }
        let layout = GridLayout::of(&params);
        let cameras = camera_to_robot.iter().map(|t| free::CameraFan::new(&layout, t, params.max_range_m)).collect();
        Ok(Mapper { params, layout, cameras, poses: camera_to_robot.to_vec() })
    }

    /// The grid's cells.
    pub fn layout(&self) -> &GridLayout {
        &self.layout
    }

    /// The settings.
    pub fn params(&self) -> &GridParams {
        &self.params
    }

    /// The grid of one observation per camera, in the order the cameras were given.
    pub fn map(&self, observations: &[Observation]) -> Result<Grid> {
        if observations.len() != self.poses.len() {
            return Err(Error::Invalid(format!(
                "{} observations for {} cameras",
                observations.len(),
                self.poses.len()
            )));
        }
        let p = &self.params;
        let mut stats = vec![EMPTY; self.layout.len()];
        let mut floor = vec![0u8; self.layout.len()];
        let mut stages = StageCounts { reflections: p.reflections.then(Removed::default), ..StageCounts::default() };
        for (k, (obs, pose)) in observations.iter().zip(&self.poses).enumerate() {
            self.bin_points(k, obs, pose, &mut stats, &mut floor, &mut stages)?;
        }
        let mut occupied = self.analyse(&stats, &mut stages);
        self.isolate(&stats, &mut occupied, &mut stages);
        let cells: Vec<OccupiedCell> =
            occupied.iter().enumerate().filter(|(_, o)| **o).map(|(i, _)| self.cell(i, &stats[i], floor[i])).collect();
        let data = free::classify(&self.layout, &self.cameras, &floor, &occupied);
        Ok(Grid { layout: self.layout, data, cells, stages })
    }

    /// Pass-through and reflections, then each point into its cell.
    fn bin_points(
        &self,
        k: usize,
        obs: &Observation,
        pose: &Isometry3<f64>,
        stats: &mut [CellStats],
        floor: &mut [u8],
        st: &mut StageCounts,
    ) -> Result<()> {
        let p = &self.params;
        let m = pose.rotation.to_rotation_matrix().matrix().map(|v| v as f32);
        let t = pose.translation.vector.map(|v| v as f32);
        let mut bins = Bins {
            m,
            t: [t.x, t.y, t.z],
            origin: [self.layout.origin_m[0] as f32, self.layout.origin_m[1] as f32],
            inv_res: (1.0 / p.resolution_m) as f32,
            width: self.layout.width,
            height: self.layout.height,
            band: p.floor_band_m as f32,
            top: p.max_height_m as f32,
            reflections: p.reflections,
            bit: 1u8 << k,
            stats,
            floor,
            counts: PointCounts::default(),
        };
        let (near, far) = (p.min_range_m as f32, p.max_range_m as f32);
        match obs {
            Observation::Depth { depth, rays } => {
                let n = depth.width as usize * depth.height as usize;
                if depth.data.len() != n || rays.len() != n {
                    return Err(Error::Invalid(format!(
                        "a {}×{} depth image holds {} values and its ray grid {}, not {n}",
                        depth.width,
                        depth.height,
                        depth.data.len(),
                        rays.len()
                    )));
                }
                bins.depth(depth, rays, near, far, p.denoise_px as usize);
            }
            Observation::Points(points) => {
                for q in points.iter() {
                    if !q.iter().all(|v| v.is_finite()) {
                        continue;
                    }
                    bins.counts.input += 1;
                    if !(near..=far).contains(&q[2]) {
                        bins.counts.out_of_range += 1;
                        continue;
                    }
                    bins.add(q[0], q[1], q[2]);
                }
            }
        }
        let c = bins.counts;
        st.input_points += c.input;
        st.out_of_range += c.out_of_range;
        st.outside_grid += c.outside_grid;
        st.above_band += c.above_band;
        st.floor_points += c.floor;
        st.band_points += c.band;
        if let Some(r) = &mut st.reflections {
            r.points += c.reflected;
        }
        Ok(())
    }

    /// The cell analysis: which cells with points stand as obstacles.
    fn analyse(&self, stats: &[CellStats], st: &mut StageCounts) -> Vec<bool> {
        let p = &self.params;
        let mut too_few = (p.min_points > 0).then(Removed::default);
        let mut too_flat = (p.min_spread_m > 0.0).then(Removed::default);
        let occupied = stats
            .iter()
            .map(|s| {
                if s.count == 0 {
                    return false;
                }
                let drop = |r: &mut Removed| {
                    r.cells += 1;
                    r.points += s.count as usize;
                    false
                };
                if (s.z_max as f64) < p.min_height_m {
                    return drop(&mut st.too_low);
                }
                if let Some(r) = &mut too_few
                    && s.count < p.min_points
                {
                    return drop(r);
                }
                if let Some(r) = &mut too_flat
                    && ((s.z_max - s.z_min) as f64) < p.min_spread_m
                    && (s.z_max as f64) < p.hanging_clearance_m
                {
                    return drop(r);
                }
                true
            })
            .collect();
        st.too_few = too_few;
        st.too_flat = too_flat;
        occupied
    }

    /// Whether a cell's points hang over floor seen beneath them.
    /// Only a camera below the points sees the floor *under* them: one above
    /// sees the floor beside a box's top in the same cell.
    fn hangs(&self, s: &CellStats, floor: u8) -> bool {
        let z = s.z_min as f64;
        z >= self.params.hanging_clearance_m
            && self.poses.iter().enumerate().any(|(k, t)| floor & (1 << k) != 0 && t.translation.z < z)
    }

    /// The neighbour filter: isolated cells with little evidence are speckle.
    fn isolate(&self, stats: &[CellStats], occupied: &mut [bool], st: &mut StageCounts) {
        let p = &self.params;
        if p.min_neighbours == 0 {
            return;
        }
        let (w, h) = (self.layout.width, self.layout.height);
        let mut removed = Removed::default();
        let mut clear = Vec::new();
        for i in 0..occupied.len() {
            if !occupied[i] || stats[i].count >= p.keep_points {
                continue;
            }
            let (c, r) = (i % w, i / w);
            let mut n = 0;
            for rr in r.saturating_sub(1)..=(r + 1).min(h - 1) {
                for cc in c.saturating_sub(1)..=(c + 1).min(w - 1) {
                    if (rr, cc) != (r, c) && occupied[rr * w + cc] {
                        n += 1;
                    }
                }
            }
            if n < p.min_neighbours {
                clear.push(i);
                removed.cells += 1;
                removed.points += stats[i].count as usize;
            }
        }
        // Cleared after the count, so that the result does not depend on the scan order.
        for i in clear {
            occupied[i] = false;
        }
        st.isolated = Some(removed);
    }

    fn cell(&self, i: usize, s: &CellStats, floor: u8) -> OccupiedCell {
        let p = &self.params;
        let class = if self.hangs(s, floor) {
            CellClass::Hanging
        } else if (s.z_max as f64) < p.low_obstacle_m {
            CellClass::FloorLevel
        } else {
            CellClass::Body
        };
        OccupiedCell {
            cell: [i % self.layout.width, i / self.layout.width],
            center_m: self.layout.center(i),
            z_min_m: s.z_min as f64,
            z_max_m: s.z_max as f64,
            points: s.count,
            class,
            age_s: 0.0,
        }
    }
}

/// Keeps cells seen occupied recently (`--decay-s`) in a run processed in
/// order: a cell occupied in a frame less than `decay_s` ago stays occupied
/// unless the current frame sees it free. The grid is the robot's, so this
/// is for a robot standing or creeping (flicker, a camera's dropout), not for
/// one driving past.
#[derive(Debug, Clone, Default)]
pub struct Persistence {
    last: Vec<Option<(f64, OccupiedCell)>>,
}

impl Persistence {
    /// Folds `grid`, seen at `t_s`, into the memory and adds to it the cells
    /// remembered from less than `decay_s` before.
    pub fn apply(&mut self, grid: &mut Grid, t_s: f64, decay_s: f64) {
        if self.last.len() != grid.data.len() {
            self.last = vec![None; grid.data.len()];
        }
        for c in &grid.cells {
            self.last[c.cell[1] * grid.layout.width + c.cell[0]] = Some((t_s, *c));
        }
        let mut added = false;
        for (i, slot) in self.last.iter_mut().enumerate() {
            let Some((seen, cell)) = slot else { continue };
            let age = t_s - *seen;
            if grid.data[i] == FREE || !(0.0..decay_s).contains(&age) {
                *slot = None;
                continue;
            }
            if grid.data[i] != OCCUPIED {
                grid.data[i] = OCCUPIED;
                grid.cells.push(OccupiedCell { age_s: age, ..*cell });
                added = true;
            }
        }
        if added {
            grid.cells.sort_by_key(|c| (c.cell[1], c.cell[0]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A camera 0.3 m up at the robot's front looking along +x (optical z).
    fn forward_camera() -> Isometry3<f64> {
        let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        Isometry3::from_parts(Translation3::new(0.3, 0.0, 0.3), UnitQuaternion::from_rotation_matrix(&r))
    }

    /// Camera-frame points of robot-frame ones.
    fn in_camera(pts: &[[f64; 3]]) -> Vec<[f32; 3]> {
        let inv = forward_camera().inverse();
        pts.iter()
            .map(|p| {
                let q = inv * nalgebra::Point3::new(p[0], p[1], p[2]);
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect()
    }

    fn grid_of(pts: &[[f64; 3]], params: GridParams) -> Grid {
        let m = Mapper::new(params, &[forward_camera()]).unwrap();
        let cloud = in_camera(pts);
        m.map(&[Observation::Points(&cloud)]).unwrap()
    }

    /// Floor points on a 1 cm lattice over `[x0, x1] × [y0, y1]`.
    fn floor(x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        let mut x = x0;
        while x < x1 {
            let mut y = y0;
            while y < y1 {
                v.push([x, y, 0.0]);
                y += 0.01;
            }
            x += 0.01;
        }
        v
    }

    fn value_at(g: &Grid, x: f64, y: f64) -> i8 {
        g.data[g.layout.index(x, y).unwrap()]
    }

    #[test]
    fn a_wall_is_occupied_the_floor_before_it_free_and_behind_it_unknown() {
        let mut pts = floor(1.0, 2.0, -0.5, 0.5);
        for k in 0..200 {
            for j in 0..40 {
                pts.push([2.02, -0.5 + k as f64 * 0.005, 0.05 + j as f64 * 0.02]);
            }
        }
        let g = grid_of(&pts, GridParams::default());
        assert_eq!(value_at(&g, 2.02, 0.0), OCCUPIED);
        assert_eq!(value_at(&g, 1.5, 0.0), FREE);
        assert_eq!(value_at(&g, 3.0, 0.0), UNKNOWN);
        let c = g.cells.iter().find(|c| (c.center_m[0] - 2.025).abs() < 0.03 && c.center_m[1].abs() < 0.03).unwrap();
        assert_eq!(c.class, CellClass::Body);
        assert!((c.z_max_m - 0.83).abs() < 1e-3 && (c.z_min_m - 0.05).abs() < 1e-3, "{c:?}");
    }

    #[test]
    fn mirror_images_below_the_floor_are_dropped_and_counted() {
        let mut pts = floor(1.0, 2.0, -0.5, 0.5);
        // A lamp mirrored in the floor, and one speck of noise in the same cell.
        pts.extend((0..50).map(|k| [1.51, 0.01 + k as f64 * 0.0008, -0.4 - k as f64 * 0.002]));
        pts.push([1.52, 0.02, 0.3]);
        let g = grid_of(&pts, GridParams::default());
        assert_eq!(g.stages.reflections.unwrap().points, 50);
        assert!(g.cells.is_empty(), "the speck alone is too few points");
        // Kept, the mirror images lend the speck their count and a spread of 0.8 m: a ghost.
        let g = grid_of(&pts, GridParams { reflections: false, ..GridParams::default() });
        assert_eq!(g.stages.reflections, None);
        assert_eq!(g.cells.len(), 1);
        assert_eq!(g.cells[0].points, 51);
    }

    #[test]
    fn a_table_top_over_seen_floor_is_hanging_and_a_lone_speck_is_cleared() {
        let mut pts = floor(1.0, 2.5, -0.6, 0.6);
        // A 0.6 × 0.6 m top at 0.72 m, 1 cm thick, seen from below.
        for a in 0..60 {
            for b in 0..60 {
                pts.push([1.5 + a as f64 * 0.01, -0.3 + b as f64 * 0.01, 0.72]);
            }
        }
        pts.push([1.2, 0.45, 0.4]);
        let g = grid_of(&pts, GridParams::default());
        let top = g.cells.iter().filter(|c| c.class == CellClass::Hanging).count();
        assert_eq!(top, 144, "12 × 12 cells of the top");
        assert_eq!(value_at(&g, 1.2, 0.45), FREE, "the speck is cleared and its floor seen");
        assert_eq!(g.stages.too_few.unwrap().points, 1);
    }

    #[test]
    fn a_thin_pole_alone_is_kept_by_its_points() {
        let mut pts = floor(1.0, 2.0, -0.5, 0.5);
        for j in 0..100 {
            pts.push([1.51, 0.01, 0.05 + j as f64 * 0.01]);
        }
        let g = grid_of(&pts, GridParams::default());
        assert_eq!(value_at(&g, 1.51, 0.01), OCCUPIED);
        assert_eq!(g.stages.isolated.unwrap().cells, 0);
        let g = grid_of(&pts, GridParams { keep_points: 1000, ..GridParams::default() });
        assert_eq!(value_at(&g, 1.51, 0.01), FREE, "without the exemption the lone pole is speckle");
    }

    #[test]
    fn remembered_cells_stay_until_seen_free_or_too_old() {
        let mut pts = floor(1.0, 2.0, -0.5, 0.5);
        for j in 0..40 {
            for k in 0..10 {
                pts.push([2.02, k as f64 * 0.004, 0.05 + j as f64 * 0.02]);
            }
        }
        let seen = grid_of(&pts, GridParams::default());
        let empty = grid_of(&floor(1.0, 1.9, -0.5, 0.5), GridParams::default());
        let mut mem = Persistence::default();
        let mut g = seen.clone();
        mem.apply(&mut g, 0.0, 1.0);
        let mut g = empty.clone();
        mem.apply(&mut g, 0.5, 1.0);
        assert_eq!(value_at(&g, 2.02, 0.01), OCCUPIED, "unknown now, seen 0.5 s ago");
        assert!(g.cells.iter().all(|c| c.age_s == 0.5));
        let mut g = empty.clone();
        mem.apply(&mut g, 1.2, 1.0);
        assert_eq!(value_at(&g, 2.02, 0.01), UNKNOWN, "older than the decay");
    }

    #[test]
    fn the_network_median_is_the_sorted_middle() {
        let mut state = 12345u64;
        for _ in 0..20000 {
            let mut p = [0u16; 9];
            for v in &mut p {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                *v = (state >> 40) as u16 % 50;
            }
            let mut sorted = p;
            sorted.sort_unstable();
            assert_eq!(median9(p), sorted[4], "{p:?}");
        }
    }

    #[test]
    fn settings_that_make_no_grid_are_refused() {
        let bad = GridParams { max_height_m: 0.01, ..GridParams::default() };
        assert!(bad.check().unwrap_err().to_string().contains("--max-height-m"));
        let bad = GridParams { resolution_m: 0.0001, ..GridParams::default() };
        assert!(bad.check().unwrap_err().to_string().contains("cells a side"));
        assert!(Mapper::new(GridParams::default(), &[]).is_err());
    }
}
