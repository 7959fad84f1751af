//! The effects of a real depth camera that box scenes can be rendered
//! through, on top of the contract's D455 noise model: each one switchable,
//! and drawn at random per scene from ranges wider than any one camera, so
//! an algorithm is measured on what a user's camera gives rather than on
//! what it was tuned on.

use super::noise::D455Noise;
use super::render::Rendered;
use freightsense::camera::CameraModel;
use freightsense::depth::DepthImage;
use freightsense::error::{Error, Result};
use image::RgbImage;
use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One effect of a real RGB-D camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Effect {
    /// The cloud holds every 2nd–6th pixel in u and v (the RealSense
    /// decimation filter, many recorded point topics): ~1 cm spacing at 1 m.
    Decimation,
    /// No depth where the right imager cannot see what the left one does:
    /// a band beside every near object, as wide as the disparity step
    /// (baseline 50–95 mm, D435 to D455).
    Occlusion,
    /// Depth edges dilated by 1–3 px over the farther surface, the width
    /// wobbling along the edge (block matching's window).
    Fattening,
    /// More flying pixels and edge holes: each 10–40 % of the edge pixels.
    Flying,
    /// Holes on dark surfaces (rubber wheels, dark tape): 30–90 % of the
    /// pixels darker than 70 grey levels, and 1–5 % dropout everywhere.
    Holes,
    /// Depth noise correlated over 6–24 px, 0.5–1.2 σ of the white noise.
    Correlated,
    /// The threshold filter: no depth beyond a maximum range set between the
    /// platform and the floor (the floor cut, part of the deck with it).
    Threshold,
    /// Vignetting (10–40 % darker corners), a lighting gradient (±5–20 %
    /// across the image) and soft shadows of the boxes from an off-axis light.
    Lighting,
    /// RGB blur of 0.8–1.2 px σ (the contract's model has 0.8).
    Blur,
    /// The camera tilted 5–15° in 70 % of the scenes (the contract's scenes: 35 %).
    Mount,
}

impl Effect {
    /// Every effect, in the order `--effects` lists them.
    pub const ALL: [Effect; 10] = [
        Effect::Decimation,
        Effect::Occlusion,
        Effect::Fattening,
        Effect::Flying,
        Effect::Holes,
        Effect::Correlated,
        Effect::Threshold,
        Effect::Lighting,
        Effect::Blur,
        Effect::Mount,
    ];

    /// The effect's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Effect::Decimation => "decimation",
            Effect::Occlusion => "occlusion",
            Effect::Fattening => "fattening",
            Effect::Flying => "flying",
            Effect::Holes => "holes",
            Effect::Correlated => "correlated",
            Effect::Threshold => "threshold",
            Effect::Lighting => "lighting",
            Effect::Blur => "blur",
            Effect::Mount => "mount",
        }
    }

    /// Parses a comma-separated list of effect names, `all` or `none`.
    pub fn parse_list(text: &str) -> Result<Vec<Effect>> {
        match text.trim() {
            "all" => return Ok(Effect::ALL.to_vec()),
            "none" | "" => return Ok(Vec::new()),
            _ => {}
        }
        text.split(',')
            .map(|name| {
                let name = name.trim();
                Effect::ALL.iter().copied().find(|e| e.name() == name).ok_or_else(|| {
                    let names: Vec<&str> = Effect::ALL.iter().map(|e| e.name()).collect();
                    Error::Invalid(format!("unknown effect `{name}`: all, none or a list of {}", names.join(", ")))
                })
            })
            .collect()
    }
}

/// A soft shadow: the light's sample points (an area light) and how much
/// of the light a fully shadowed point loses.
#[derive(Debug, Clone, PartialEq)]
pub struct Shadow {
    /// Points of the area light, platform frame, metres.
    pub lights: Vec<Point3<f64>>,
    /// Fraction of the brightness lost in full shadow.
    pub strength: f64,
}

/// One scene's draw of the effects: what the renderer applies.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    /// The noise model, with fattening, flying pixels, dropout, correlated
    /// noise and blur as drawn.
    pub noise: D455Noise,
    /// The cloud holds every `decimation`-th pixel in u and v.
    pub decimation: u32,
    /// Stereo baseline of the occlusion band, metres (`None`: no band).
    pub baseline_m: Option<f64>,
    /// Probability that a pixel darker than [`DARK_GREY`] has no depth.
    pub dark_hole: f64,
    /// Where the threshold filter cuts, from 0 (just past the deck) to 1
    /// (past the floor); `None`: no cut.
    pub range_cut: Option<f64>,
    /// Brightness lost at the image corners (0 = no vignetting).
    pub vignette: f64,
    /// Gain change across the image in u and in v (a lighting gradient).
    pub gradient: [f64; 2],
    /// Shadows of the boxes on the platform (`None`: none).
    pub shadow: Option<Shadow>,
    /// Fraction of the scenes with a tilted camera.
    pub tilted_fraction: f64,
}

/// Grey level below which a surface is dark enough for the stereo matcher
/// to lose it ([`SensorModel::dark_hole`]).
pub const DARK_GREY: f64 = 70.0;

impl SensorModel {
    /// The contract's model alone: no effect on.
    pub fn contract(noise: D455Noise) -> SensorModel {
        SensorModel {
            noise,
            decimation: 1,
            baseline_m: None,
            dark_hole: 0.0,
            range_cut: None,
            vignette: 0.0,
            gradient: [0.0, 0.0],
            shadow: None,
            tilted_fraction: 0.35,
        }
    }

    /// Draws the `effects` for the scene of `seed` (the same seed and
    /// effects give the same model); the rest stay as the contract's model.
    pub fn sample(seed: u64, effects: &[Effect]) -> SensorModel {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5E_450E);
        let mut m = SensorModel::contract(D455Noise::default());
        // Every range is drawn whether or not its effect is on, so switching
        // one effect does not change how the others are drawn.
        let decimation = rng.random_range(2..=6u32);
        let baseline = rng.random_range(0.05..0.095);
        let fatten = rng.random_range(1..=3u32);
        let (flying, edge_hole) = (rng.random_range(0.1..0.4), rng.random_range(0.1..0.4));
        let (dark, dropout) = (rng.random_range(0.3..0.9), rng.random_range(0.01..0.05));
        let (corr, cell) = (rng.random_range(0.5..1.2), rng.random_range(6..=24u32));
        let cut = rng.random_range(0.0..1.0);
        let vignette = rng.random_range(0.1..0.4);
        let gradient = [rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2)];
        let light_dir = rng.random_range(0.0..std::f64::consts::TAU);
        let (light_off, light_h) = (rng.random_range(0.5..1.5), rng.random_range(1.8..3.0));
        let strength = rng.random_range(0.25..0.6);
        let blur = rng.random_range(0.8..1.2f32);
        for e in effects {
            match e {
                Effect::Decimation => m.decimation = decimation,
                Effect::Occlusion => m.baseline_m = Some(baseline),
                Effect::Fattening => m.noise.fatten_px = fatten,
                Effect::Flying => (m.noise.flying, m.noise.edge_hole) = (flying, edge_hole),
                Effect::Holes => (m.dark_hole, m.noise.dropout) = (dark, dropout),
                Effect::Correlated => (m.noise.correlated_fraction, m.noise.correlated_cell_px) = (corr, cell),
                Effect::Threshold => m.range_cut = Some(cut),
                Effect::Lighting => {
                    m.vignette = vignette;
                    m.gradient = gradient;
                    let centre = Point3::new(light_off * light_dir.cos(), light_off * light_dir.sin(), light_h);
                    // A 0.3 m square light: four samples give a penumbra.
                    let lights = [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
                        .map(|(a, b)| centre + nalgebra::Vector3::new(0.15 * a, 0.15 * b, 0.0))
                        .to_vec();
                    m.shadow = Some(Shadow { lights, strength });
                }
                Effect::Blur => m.noise.blur_sigma_px = blur,
                Effect::Mount => m.tilted_fraction = 0.7,
            }
        }
        m
    }

    /// A clean rendering of `camera` through the model: the noise, the
    /// occlusion band, holes on dark surfaces, the threshold filter at
    /// `cut_m` (z-depth, metres) and the lighting; colour and depth.
    pub fn apply(
        &self,
        clean: Rendered,
        camera: &CameraModel,
        seed: u64,
        cut_m: Option<f64>,
    ) -> (RgbImage, DepthImage) {
        let (w, h) = (camera.width, camera.height);
        let mut depth = self.noise.apply_depth(&clean.depth, w, h, 0.001, seed ^ 0xD455);
        let mut lost = match self.baseline_m {
            Some(b) => occlusion_band(&clean.depth, w as usize, camera.fx, b),
            None => vec![false; depth.data.len()],
        };
        if self.dark_hole > 0.0 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x401E5);
            for (l, px) in lost.iter_mut().zip(clean.rgb.pixels()) {
                let grey = 0.299 * px.0[0] as f64 + 0.587 * px.0[1] as f64 + 0.114 * px.0[2] as f64;
                let hole = rng.random::<f64>() < self.dark_hole;
                *l |= grey < DARK_GREY && hole;
            }
        }
        let cut_units = cut_m.map_or(u16::MAX, |c| (c / depth.scale) as u16);
        for (d, l) in depth.data.iter_mut().zip(&lost) {
            if *l || *d > cut_units {
                *d = 0;
            }
        }
        let mut rgb = clean.rgb;
        self.light(&mut rgb);
        (self.noise.apply_rgb(&rgb, seed ^ 0xC0105), depth)
    }

    /// Applies vignetting and the lighting gradient to a clean colour image.
    pub fn light(&self, rgb: &mut RgbImage) {
        if self.vignette == 0.0 && self.gradient == [0.0, 0.0] {
            return;
        }
        let (w, h) = (rgb.width() as f64, rgb.height() as f64);
        for (u, v, px) in rgb.enumerate_pixels_mut() {
            let (x, y) = (u as f64 / w - 0.5, v as f64 / h - 0.5);
            // r² is 1 at the corners.
            let r2 = 2.0 * (x * x + y * y);
            let gain = (1.0 + self.gradient[0] * x * 2.0 + self.gradient[1] * y * 2.0) * (1.0 - self.vignette * r2);
            for c in px.0.iter_mut() {
                *c = (*c as f64 * gain).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// The stereo occlusion band of a clean z-depth image (`NaN` = nothing):
/// true where the right imager, `baseline_m` to the +x side of the left one
/// (whose frame the depth is in), does not see the surface the left imager
/// sees, because a nearer surface to its right covers it. Row by row, a
/// pixel `u` lands at `u − fx·b/z` in the right image; it is hidden when a
/// pixel to its right lands at or left of it.
pub fn occlusion_band(clean: &[f64], width: usize, fx: f64, baseline_m: f64) -> Vec<bool> {
    let mut hidden = vec![false; clean.len()];
    for (row, out) in clean.chunks(width).zip(hidden.chunks_mut(width)) {
        let mut leftmost = f64::INFINITY;
        for u in (0..row.len()).rev() {
            let z = row[u];
            if !z.is_finite() || z <= 0.0 {
                continue;
            }
            let r = u as f64 - fx * baseline_m / z;
            if leftmost < r - 0.5 {
                out[u] = true;
            }
            leftmost = leftmost.min(r);
        }
    }
    hidden
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_lies_left_of_a_near_object_as_wide_as_the_disparity_step() {
        // A near strip (1 m) at columns 50–69 on a far wall (2 m), fx 600, b 0.1:
        // disparities 60 and 30 px, so the 29 px left of the strip are hidden
        // (column 20 lands where column 50 does, and is seen).
        let w = 120;
        let row: Vec<f64> = (0..w).map(|u| if (50..70).contains(&u) { 1.0 } else { 2.0 }).collect();
        let band = occlusion_band(&row, w, 600.0, 0.1);
        let hidden: Vec<usize> = (0..w).filter(|&u| band[u]).collect();
        assert_eq!(hidden, (21..50).collect::<Vec<_>>());
    }

    #[test]
    fn effects_parse_and_draw_deterministically() {
        assert_eq!(Effect::parse_list("all").unwrap().len(), Effect::ALL.len());
        assert_eq!(Effect::parse_list("decimation, holes").unwrap(), vec![Effect::Decimation, Effect::Holes]);
        let e = Effect::parse_list("glare").unwrap_err().to_string();
        assert!(e.contains("unknown effect `glare`") && e.contains("occlusion"), "{e}");
        let a = SensorModel::sample(7, &Effect::ALL);
        assert_eq!(a, SensorModel::sample(7, &Effect::ALL));
        assert!((2..=6).contains(&a.decimation) && (1..=3).contains(&a.noise.fatten_px));
        // One effect off leaves the others' draws alone.
        let b = SensorModel::sample(7, &[Effect::Fattening]);
        assert_eq!((b.noise.fatten_px, b.decimation, b.baseline_m), (a.noise.fatten_px, 1, None));
        assert_eq!(SensorModel::sample(7, &[]), SensorModel::contract(D455Noise::default()));
    }
}
