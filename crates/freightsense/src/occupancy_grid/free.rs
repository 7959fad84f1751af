//! Free space from rays that reach the floor, per camera in polar cells
//! around its foot: along each azimuth the floor was seen from its nearest
//! to its farthest sighting, and what lies before the first obstacle on
//! that azimuth was crossed by those rays. Casting every pixel's ray through
//! the grid would cost tens of cell steps a pixel; binning the cells by
//! azimuth once per camera (the cameras do not move on the robot) costs one
//! pass over the grid a frame.

use super::{FREE, GridLayout, OCCUPIED, UNKNOWN};
use nalgebra::Isometry3;

/// Azimuth bins around a camera (0.5° each: under a 5 cm cell out to 5.7 m).
const BINS: usize = 720;
/// A cell the camera cannot reach.
const NONE: u16 = u16::MAX;

/// One camera's polar view of the grid: each cell's azimuth bin and ground
/// range from the camera's foot.
#[derive(Debug, Clone)]
pub struct CameraFan {
    bin: Vec<u16>,
    range: Vec<f32>,
    /// Angular half-width of each cell as seen from the foot, bins.
    half_bins: Vec<u16>,
}

fn bin_of(dx: f64, dy: f64) -> usize {
    let a = dy.atan2(dx).rem_euclid(std::f64::consts::TAU);
    ((a / std::f64::consts::TAU * BINS as f64) as usize).min(BINS - 1)
}

impl CameraFan {
    /// The fan of a camera at `camera_to_robot`, out to `max_range_m` on the ground.
    pub fn new(layout: &GridLayout, camera_to_robot: &Isometry3<f64>, max_range_m: f64) -> CameraFan {
        let foot = camera_to_robot.translation.vector;
        let n = layout.len();
        let (mut bin, mut range, mut half_bins) = (vec![NONE; n], vec![f32::INFINITY; n], vec![0u16; n]);
        let reach = max_range_m + layout.resolution_m;
        for i in 0..n {
            let c = layout.center(i);
            let (dx, dy) = (c[0] - foot.x, c[1] - foot.y);
            let r = dx.hypot(dy);
            if r > reach {
                continue;
            }
            bin[i] = bin_of(dx, dy) as u16;
            range[i] = r as f32;
            let half = (0.71 * layout.resolution_m).atan2(r.max(1e-3));
            half_bins[i] = ((half / std::f64::consts::TAU * BINS as f64).ceil() as usize).min(BINS / 2) as u16;
        }
        CameraFan { bin, range, half_bins }
    }
}

/// The grid's values: occupied where `occupied`, free where a camera saw the
/// floor in the cell or along its azimuth beyond it with no obstacle between,
/// unknown elsewhere. `floor[i]` has bit `k` set where camera `k` saw the floor.
pub fn classify(layout: &GridLayout, fans: &[CameraFan], floor: &[u8], occupied: &[bool]) -> Vec<i8> {
    let mut data: Vec<i8> = occupied.iter().map(|&o| if o { OCCUPIED } else { UNKNOWN }).collect();
    for (i, f) in floor.iter().enumerate() {
        if *f != 0 && !occupied[i] {
            data[i] = FREE;
        }
    }
    let res = layout.resolution_m as f32;
    for (k, fan) in fans.iter().enumerate() {
        let bit = 1u8 << k;
        let (mut near, mut far, mut block) = ([f32::INFINITY; BINS], [0f32; BINS], [f32::INFINITY; BINS]);
        for i in 0..layout.len() {
            let b = fan.bin[i];
            if b == NONE {
                continue;
            }
            let (b, r) = (b as usize, fan.range[i]);
            if floor[i] & bit != 0 {
                near[b] = near[b].min(r);
                far[b] = far[b].max(r);
            }
            if occupied[i] {
                // An obstacle shadows every azimuth it spans.
                let h = fan.half_bins[i] as usize;
                for d in 0..=2 * h {
                    let bb = (b + BINS + d - h) % BINS;
                    block[bb] = block[bb].min(r);
                }
            }
        }
        for ((v, &b), &r) in data.iter_mut().zip(&fan.bin).zip(&fan.range) {
            if b == NONE || *v != UNKNOWN {
                continue;
            }
            let b = b as usize;
            if r >= near[b] - res && r <= far[b].min(block[b] - res) {
                *v = FREE;
            }
        }
    }
    data
}
