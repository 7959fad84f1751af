//! The D455 noise model of the contract: depth RMS error growing with the
//! square of distance (2 % at 4 m, the datasheet's bound), holes and flying
//! pixels at depth edges, and RGB noise and blur; optionally the effects a
//! real stereo camera adds on top: foreground fattening (a depth edge
//! dilated by a few pixels, wobbling along the edge, as block matching
//! gives) and depth noise correlated over several pixels (not white).

use freightsense::depth::DepthImage;
use image::RgbImage;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// Parameters of the sensor model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct D455Noise {
    /// Depth RMS error at 4 m as a fraction of the distance (0.02).
    pub rms_fraction_at_4m: f64,
    /// Probability that any pixel has no depth.
    pub dropout: f64,
    /// Probability that a pixel on a depth edge has no depth.
    pub edge_hole: f64,
    /// Probability that a pixel on a depth edge is a flying pixel (a depth
    /// between the two surfaces).
    pub flying: f64,
    /// Depth jump that makes an edge, metres.
    pub edge_jump_m: f64,
    /// RGB noise, standard deviation in 8-bit levels.
    pub rgb_sigma: f64,
    /// RGB blur, Gaussian sigma in pixels.
    pub blur_sigma_px: f32,
    /// Foreground fattening: a nearer surface's depth spreads up to this
    /// many pixels over the farther one at a depth edge (0 = off); the
    /// width wobbles along the edge between 1 and this.
    pub fatten_px: u32,
    /// Depth noise correlated over `correlated_cell_px` pixels, its σ as a
    /// fraction of [`D455Noise::depth_sigma_m`] (0 = white noise only).
    pub correlated_fraction: f64,
    /// Size of the correlated noise's cells, pixels.
    pub correlated_cell_px: u32,
}

impl Default for D455Noise {
    fn default() -> Self {
        D455Noise {
            rms_fraction_at_4m: freightsense::depth::D455_RMS_FRACTION_AT_4M,
            dropout: 0.01,
            edge_hole: 0.2,
            flying: 0.15,
            edge_jump_m: 0.02,
            rgb_sigma: 3.0,
            blur_sigma_px: 0.8,
            fatten_px: 0,
            correlated_fraction: 0.0,
            correlated_cell_px: 8,
        }
    }
}

impl D455Noise {
    /// No noise at all (for tests of the geometry alone).
    pub fn none() -> Self {
        D455Noise {
            rms_fraction_at_4m: 0.0,
            dropout: 0.0,
            edge_hole: 0.0,
            flying: 0.0,
            edge_jump_m: 0.02,
            rgb_sigma: 0.0,
            blur_sigma_px: 0.0,
            fatten_px: 0,
            correlated_fraction: 0.0,
            correlated_cell_px: 8,
        }
    }

    /// The default model with a real stereo camera's edge and noise
    /// effects on: fattening up to `fatten_px` and correlated noise of
    /// `correlated_fraction` over `cell_px` pixels.
    pub fn stereo(fatten_px: u32, correlated_fraction: f64, cell_px: u32) -> Self {
        D455Noise { fatten_px, correlated_fraction, correlated_cell_px: cell_px.max(1), ..D455Noise::default() }
    }

    /// Depth RMS error at z-depth `z_m`, metres.
    pub fn depth_sigma_m(&self, z_m: f64) -> f64 {
        self.rms_fraction_at_4m * 4.0 * (z_m / 4.0).powi(2)
    }

    /// Turns clean z-depths in metres (`NaN` = no surface) into a noisy
    /// 16-bit depth image at `scale` metres per unit.
    pub fn apply_depth(&self, clean: &[f64], width: u32, height: u32, scale: f64, seed: u64) -> DepthImage {
        let (w, h) = (width as usize, height as usize);
        let fattened;
        let clean = if self.fatten_px > 0 {
            fattened = self.fatten(clean, w, h, seed);
            &fattened[..]
        } else {
            clean
        };
        let field = (self.correlated_fraction > 0.0).then(|| CorrelatedField::new(w, h, self.correlated_cell_px, seed));
        let data: Vec<u16> = (0..h)
            .into_par_iter()
            .flat_map_iter(|v| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (v as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                let row: Vec<u16> = (0..w)
                    .map(|u| {
                        let z = clean[v * w + u];
                        if !z.is_finite() || z <= 0.0 || rng.random::<f64>() < self.dropout {
                            return 0;
                        }
                        // The neighbour across the largest depth jump, if it is an edge.
                        let mut far = z;
                        for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                            let (nu, nv) = (u as i64 + du, v as i64 + dv);
                            if nu < 0 || nv < 0 || nu >= w as i64 || nv >= h as i64 {
                                continue;
                            }
                            let zn = clean[nv as usize * w + nu as usize];
                            if zn.is_finite() && (zn - z).abs() > (far - z).abs() {
                                far = zn;
                            }
                        }
                        let mut zz = z;
                        if (far - z).abs() > self.edge_jump_m {
                            let r: f64 = rng.random();
                            if r < self.edge_hole {
                                return 0;
                            }
                            if r < self.edge_hole + self.flying {
                                zz = z + rng.random::<f64>() * (far - z);
                            }
                        }
                        let n: f64 = rng.sample(StandardNormal);
                        let c = field.as_ref().map_or(0.0, |f| f.at(u, v) * self.correlated_fraction);
                        zz += (n + c) * self.depth_sigma_m(zz);
                        (zz / scale).round().clamp(0.0, 65535.0) as u16
                    })
                    .collect();
                row
            })
            .collect();
        DepthImage { width, height, data, scale }
    }

    /// Spreads each nearer surface over the farther one at its depth edges
    /// by 1 to `fatten_px` pixels (the width a smooth function of the
    /// position along the edge), as a stereo matcher's window does.
    fn fatten(&self, clean: &[f64], w: usize, h: usize, seed: u64) -> Vec<f64> {
        let k = self.fatten_px as i64;
        let phase = (seed % 1000) as f64 * 0.37;
        (0..h)
            .into_par_iter()
            .flat_map_iter(|v| {
                (0..w)
                    .map(|u| {
                        let z = clean[v * w + u];
                        // The wobble: a width that varies along any edge over a few tens of pixels.
                        let wob = 0.5 + 0.5 * ((u as f64 * 0.11 + phase).sin() * (v as f64 * 0.13 + phase).cos());
                        let reach = 1 + ((k - 1) as f64 * wob).round() as i64;
                        let mut near = if z.is_finite() { z } else { f64::INFINITY };
                        for d in 1..=reach {
                            for (du, dv) in [(-d, 0), (d, 0), (0, -d), (0, d)] {
                                let (nu, nv) = (u as i64 + du, v as i64 + dv);
                                if nu < 0 || nv < 0 || nu >= w as i64 || nv >= h as i64 {
                                    continue;
                                }
                                let zn = clean[nv as usize * w + nu as usize];
                                if zn.is_finite() && zn < near - self.edge_jump_m {
                                    near = zn;
                                }
                            }
                        }
                        if near.is_finite() { near } else { z }
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// Adds Gaussian noise and blur to a rendered colour image.
    pub fn apply_rgb(&self, clean: &RgbImage, seed: u64) -> RgbImage {
        let blurred = if self.blur_sigma_px > 0.0 {
            imageproc::filter::gaussian_blur_f32(clean, self.blur_sigma_px)
        } else {
            clean.clone()
        };
        if self.rgb_sigma <= 0.0 {
            return blurred;
        }
        let (w, _) = blurred.dimensions();
        let mut raw = blurred.into_raw();
        raw.par_chunks_mut(w as usize * 3).enumerate().for_each(|(v, row)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed.rotate_left(17) ^ v as u64);
            for c in row {
                let n: f64 = rng.sample(StandardNormal);
                *c = (*c as f64 + n * self.rgb_sigma).round().clamp(0.0, 255.0) as u8;
            }
        });
        RgbImage::from_raw(w, raw.len() as u32 / (w * 3), raw).expect("same size")
    }
}

/// A colour camera's processing between the sensor and the file, which the
/// contract's white RGB noise leaves out: noise on the Bayer mosaic (read
/// noise and shot noise growing with the signal) before bilinear
/// demosaicing, so it is correlated over 2–3 px and across channels; the
/// ISP's sharpening, which amplifies it; and JPEG compression, which turns
/// it into 8×8 blocks. A real frame's noise looks like this, not like
/// independent pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColourPipeline {
    /// Read noise on the mosaic, 8-bit levels.
    pub read_sigma: f64,
    /// Shot noise: the variance added per level of signal.
    pub shot_gain: f64,
    /// Unsharp-mask strength of the ISP (0 = none), over a 1 px σ blur.
    pub sharpen: f32,
    /// JPEG quality (`None`: stored losslessly).
    pub jpeg_quality: Option<u8>,
}

impl ColourPipeline {
    /// The pipeline of one scene: read noise 1.5–4 levels, shot gain 0–0.05,
    /// sharpening 0–1, and JPEG at quality 70–95 in four scenes of five.
    pub fn sample(seed: u64) -> ColourPipeline {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x15B_C0DE);
        ColourPipeline {
            read_sigma: rng.random_range(1.5..4.0),
            shot_gain: rng.random_range(0.0..0.05),
            sharpen: rng.random_range(0.0..1.0),
            jpeg_quality: rng.random_bool(0.8).then(|| rng.random_range(70..=95)),
        }
    }

    /// A clean (already blurred) colour image through the pipeline.
    pub fn apply(&self, clean: &RgbImage, seed: u64) -> RgbImage {
        let (w, h) = clean.dimensions();
        let (wu, hu) = (w as usize, h as usize);
        // The mosaic: RGGB, one channel a pixel, with its noise.
        let channel = |u: usize, v: usize| match (u % 2, v % 2) {
            (0, 0) => 0,
            (1, 1) => 2,
            _ => 1,
        };
        let src = clean.as_raw();
        let mut mosaic = vec![0f32; wu * hu];
        mosaic.par_chunks_mut(wu).enumerate().for_each(|(v, row)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed.rotate_left(23) ^ v as u64);
            for (u, m) in row.iter_mut().enumerate() {
                let x = src[(v * wu + u) * 3 + channel(u, v)] as f64;
                let sigma = (self.read_sigma * self.read_sigma + self.shot_gain * x).sqrt();
                let n: f64 = rng.sample(StandardNormal);
                *m = (x + sigma * n).clamp(0.0, 255.0) as f32;
            }
        });
        // Bilinear demosaicing: each missing channel the mean of the nearest
        // pixels that sampled it; past a border the mosaic is mirrored
        // (-1 → 1), which keeps its colour pattern, where clamping would not.
        let mirror = |i: i64, n: usize| {
            let n = n as i64;
            if n == 1 {
                0
            } else if i < 0 {
                -i
            } else if i >= n {
                2 * (n - 1) - i
            } else {
                i
            }
        };
        let at = |u: i64, v: i64| mosaic[mirror(v, hu) as usize * wu + mirror(u, wu) as usize];
        let mut raw = vec![0u8; wu * hu * 3];
        raw.par_chunks_mut(wu * 3).enumerate().for_each(|(v, row)| {
            let v = v as i64;
            for u in 0..wu as i64 {
                let mut px = [0f32; 3];
                let own = channel(u as usize, v as usize);
                px[own] = at(u, v);
                let cross = (at(u - 1, v) + at(u + 1, v) + at(u, v - 1) + at(u, v + 1)) / 4.0;
                let diag = (at(u - 1, v - 1) + at(u + 1, v - 1) + at(u - 1, v + 1) + at(u + 1, v + 1)) / 4.0;
                let horiz = (at(u - 1, v) + at(u + 1, v)) / 2.0;
                let vert = (at(u, v - 1) + at(u, v + 1)) / 2.0;
                match own {
                    0 | 2 => {
                        px[1] = cross;
                        px[2 - own] = diag;
                    }
                    _ => {
                        // A green pixel: red and blue beside it in its row or column.
                        let red_in_row = v % 2 == 0;
                        px[0] = if red_in_row { horiz } else { vert };
                        px[2] = if red_in_row { vert } else { horiz };
                    }
                }
                for c in 0..3 {
                    row[u as usize * 3 + c] = px[c].round().clamp(0.0, 255.0) as u8;
                }
            }
        });
        let mut img = RgbImage::from_raw(w, h, raw).expect("3 bytes a pixel");
        if self.sharpen > 0.0 {
            let soft = imageproc::filter::gaussian_blur_f32(&img, 1.0);
            for (p, q) in img.pixels_mut().zip(soft.pixels()) {
                for c in 0..3 {
                    let x = p[c] as f32;
                    p[c] = (x + self.sharpen * (x - q[c] as f32)).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        if let Some(q) = self.jpeg_quality {
            let mut bytes = Vec::new();
            let encoded = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, q).encode_image(&img);
            if let (Ok(()), Ok(decoded)) =
                (encoded, image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg))
            {
                img = decoded.to_rgb8();
            }
        }
        img
    }
}

/// Unit-σ Gaussian noise on a coarse grid, bilinearly interpolated: noise
/// correlated over about one cell.
struct CorrelatedField {
    cells: Vec<f64>,
    cols: usize,
    cell: f64,
}

impl CorrelatedField {
    fn new(w: usize, h: usize, cell_px: u32, seed: u64) -> Self {
        let cell = cell_px.max(1) as usize;
        let (cols, rows) = (w / cell + 2, h / cell + 2);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xC0_44E1);
        // Bilinear interpolation halves the variance in the middle of a
        // cell; scaled so the field's RMS is about one.
        let cells = (0..cols * rows).map(|_| rng.sample::<f64, _>(StandardNormal) * 1.5).collect();
        CorrelatedField { cells, cols, cell: cell as f64 }
    }

    fn at(&self, u: usize, v: usize) -> f64 {
        let (x, y) = (u as f64 / self.cell, v as f64 / self.cell);
        let (i, j) = (x as usize, y as usize);
        let (fx, fy) = (x - i as f64, y - j as f64);
        let c = |a: usize, b: usize| self.cells[b * self.cols + a];
        (c(i, j) * (1.0 - fx) + c(i + 1, j) * fx) * (1.0 - fy) + (c(i, j + 1) * (1.0 - fx) + c(i + 1, j + 1) * fx) * fy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_noise_grows_with_the_square_of_distance_and_meets_the_datasheet() {
        let m = D455Noise::default();
        assert!((m.depth_sigma_m(4.0) - 0.08).abs() < 1e-12, "2 % at 4 m");
        assert!((m.depth_sigma_m(2.0) / m.depth_sigma_m(1.0) - 4.0).abs() < 1e-12);
        // The measured RMS of a flat wall at 2 m matches the model.
        let clean = vec![2.0; 200 * 200];
        let d = D455Noise { dropout: 0.0, ..m }.apply_depth(&clean, 200, 200, 0.0001, 3);
        let rms = (d.data.iter().map(|&v| (v as f64 * 0.0001 - 2.0).powi(2)).sum::<f64>() / d.data.len() as f64).sqrt();
        assert!((rms / m.depth_sigma_m(2.0) - 1.0).abs() < 0.03, "rms {rms}");
    }

    #[test]
    fn edges_get_holes_and_flying_pixels_and_the_result_is_deterministic() {
        let mut clean = vec![1.0; 100 * 100];
        for v in 0..100 {
            for u in 50..100 {
                clean[v * 100 + u] = 1.5;
            }
        }
        let m = D455Noise { rms_fraction_at_4m: 0.0, dropout: 0.0, ..Default::default() };
        let a = m.apply_depth(&clean, 100, 100, 0.001, 9);
        assert_eq!(a, m.apply_depth(&clean, 100, 100, 0.001, 9));
        let edge: Vec<u16> = (0..100).flat_map(|v| [a.data[v * 100 + 49], a.data[v * 100 + 50]]).collect();
        let holes = edge.iter().filter(|&&d| d == 0).count();
        let flying = edge.iter().filter(|&&d| d > 1000 && d < 1500).count();
        assert!(holes > 20 && holes < 60, "{holes}");
        assert!(flying > 10 && flying < 50, "{flying}");
        assert!(a.data[10 * 100 + 10] == 1000 && a.data[10 * 100 + 90] == 1500);
    }

    #[test]
    fn fattening_spreads_a_near_surface_one_to_n_pixels_over_the_far_one() {
        // A near strip (1 m) at columns 40–59 on a far wall (2 m).
        let clean: Vec<f64> = (0..100 * 100).map(|i| if (40..60).contains(&(i % 100)) { 1.0 } else { 2.0 }).collect();
        let m = D455Noise::stereo(3, 0.0, 8);
        // Seed 10 puts the left edge where the wobble is widest.
        let f = m.fatten(&clean, 100, 100, 10);
        let mut widths = Vec::new();
        for v in 0..100 {
            let near: Vec<usize> = (0..100).filter(|&u| f[v * 100 + u] < 1.5).collect();
            let (lo, hi) = (near[0], *near.last().unwrap());
            assert_eq!(near.len(), hi - lo + 1, "row {v}: one run");
            assert!((37..=39).contains(&lo) && (60..=62).contains(&hi), "row {v}: {lo}..={hi}");
            widths.push(near.len());
        }
        assert!(widths.iter().min() < widths.iter().max(), "the width wobbles along the edge");
        assert_eq!(D455Noise::default().fatten_px, 0, "off by default");
    }

    #[test]
    fn correlated_noise_is_shared_by_neighbouring_pixels() {
        let clean = vec![2.0; 200 * 200];
        let lag_one = |m: D455Noise| {
            let d = D455Noise { dropout: 0.0, ..m }.apply_depth(&clean, 200, 200, 0.0001, 5);
            let e: Vec<f64> = d.data.iter().map(|&v| v as f64 * 0.0001 - 2.0).collect();
            let var = e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64;
            let cov = (0..200)
                .flat_map(|v| (0..199).map(move |u| (v, u)))
                .map(|(v, u)| e[v * 200 + u] * e[v * 200 + u + 1])
                .sum::<f64>()
                / (200.0 * 199.0);
            cov / var
        };
        assert!(lag_one(D455Noise::default()) < 0.1);
        assert!(lag_one(D455Noise::stereo(0, 1.0, 14)) > 0.3);
    }

    #[test]
    fn the_colour_pipeline_correlates_its_noise_and_is_deterministic() {
        let flat = RgbImage::from_pixel(128, 128, image::Rgb([120, 120, 120]));
        let p = ColourPipeline { read_sigma: 3.0, shot_gain: 0.0, sharpen: 0.0, jpeg_quality: None };
        let out = p.apply(&flat, 7);
        assert_eq!(out, p.apply(&flat, 7));
        let g: Vec<f64> = out.pixels().map(|q| q[1] as f64 - 120.0).collect();
        let at = |u: usize, v: usize| g[v * 128 + u];
        let (mut var, mut cov) = (0.0, 0.0);
        for v in 2..126 {
            for u in 2..126 {
                var += at(u, v) * at(u, v);
                cov += at(u, v) * at(u + 1, v);
            }
        }
        // Demosaicing averages neighbours: adjacent pixels share noise (white
        // noise would give a correlation near 0), and the spread per pixel
        // drops below the mosaic's σ.
        let corr = cov / var;
        let sigma = (var / (124.0 * 124.0)).sqrt();
        assert!(corr > 0.3, "neighbour correlation {corr:.2}");
        assert!(sigma < 3.0 && sigma > 1.0, "σ {sigma:.2}");
        // JPEG and sharpening keep the image's size and mean.
        let q = ColourPipeline { sharpen: 0.8, jpeg_quality: Some(80), ..p }.apply(&flat, 7);
        assert_eq!(q.dimensions(), (128, 128));
        let mean = q.pixels().map(|x| x[1] as f64).sum::<f64>() / (128.0 * 128.0);
        assert!((mean - 120.0).abs() < 2.0, "{mean}");
        assert_eq!(ColourPipeline::sample(3), ColourPipeline::sample(3));
    }
}
