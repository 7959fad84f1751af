//! Flat-field correction C = (I − D)·m / (F − D), fused with the binning
//! (2×2 for full-size sensors, none for frames the camera already binned):
//! the dark frame D removes the sensor's offset and fixed pattern, the flat
//! frame F (an even white target) the vignetting and pixel gains, so the
//! floor's texture has the same contrast from the centre to the corners.

use super::FloatImage;
use crate::error::{Error, Result};
use image::GrayImage;

/// A pixel whose flat response is below this fraction of the mean is dead
/// (its gain would amplify noise); more than `MAX_DEAD` of them means the
/// flat frame is not a flat frame.
const DEAD_FRACTION: f32 = 0.05;
const MAX_DEAD: f64 = 0.01;

/// Per-pixel gain of one camera and the offset it leaves per binned pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatField {
    width: u32,
    height: u32,
    /// Side of a bin, pixels (1 or 2).
    bin: usize,
    /// The dark frame, DN.
    dark: Vec<f32>,
    /// m / (F − D) per pixel.
    unit_gain: Vec<f32>,
    /// m / (F − D) per pixel with the binning's 1/bin² folded in.
    gain: Vec<f32>,
    /// Σ gain · D over each bin, so a bin is Σ gain · I − offset.
    offset: Vec<f32>,
}

impl FlatField {
    /// The correction from a dark and a flat frame of the same size. Fails when
    /// they differ in size or the flat frame has no signal above the dark one
    /// (equal frames would divide by zero).
    pub fn new(dark: &GrayImage, flat: &GrayImage) -> Result<FlatField> {
        if dark.dimensions() != flat.dimensions() {
            return Err(Error::Invalid(format!(
                "the dark frame is {}×{} but the flat frame {}×{}",
                dark.width(),
                dark.height(),
                flat.width(),
                flat.height()
            )));
        }
        let diff: Vec<f32> = flat.as_raw().iter().zip(dark.as_raw()).map(|(&f, &d)| f as f32 - d as f32).collect();
        let m = diff.iter().sum::<f32>() / diff.len().max(1) as f32;
        if m < 1.0 {
            return Err(Error::Invalid(format!(
                "the flat frame is no brighter than the dark frame (mean F − D = {m:.2} DN): it cannot correct anything"
            )));
        }
        let dead = diff.iter().filter(|&&d| d < DEAD_FRACTION * m).count();
        if dead as f64 > MAX_DEAD * diff.len() as f64 {
            return Err(Error::Invalid(format!(
                "{:.1}% of the flat frame's pixels are no brighter than the dark frame's (F − D ≤ {:.1} DN); \
                 a flat frame images an even white target",
                100.0 * dead as f64 / diff.len() as f64,
                DEAD_FRACTION * m
            )));
        }
        // A dead pixel keeps a neutral gain rather than an unbounded one.
        let gain: Vec<f32> = diff.iter().map(|&d| if d < DEAD_FRACTION * m { 1.0 } else { m / d }).collect();
        let dark: Vec<f32> = dark.as_raw().iter().map(|&d| d as f32).collect();
        Ok(FlatField::from_parts(flat.width(), flat.height(), dark, gain))
    }

    fn from_parts(width: u32, height: u32, dark: Vec<f32>, unit_gain: Vec<f32>) -> FlatField {
        FlatField { width, height, bin: 0, dark, unit_gain, gain: Vec::new(), offset: Vec::new() }.binned(2)
    }

    /// The same correction binning `bin`×`bin` (1 or 2) pixels into one.
    pub fn binned(mut self, bin: usize) -> FlatField {
        let bin = bin.clamp(1, 2);
        if bin == self.bin {
            return self;
        }
        let scale = 1.0 / (bin * bin) as f32;
        self.gain = self.unit_gain.iter().map(|g| scale * g).collect();
        let (w, bw, bh) = (self.width as usize, self.width as usize / bin, self.height as usize / bin);
        self.offset = (0..bw * bh)
            .map(|b| {
                let i = bin * (b / bw) * w + bin * (b % bw);
                let taps: &[usize] = if bin == 2 { &[i, i + 1, i + w, i + w + 1] } else { &[i] };
                taps.iter().map(|&k| self.gain[k] * self.dark[k]).sum()
            })
            .collect();
        self.bin = bin;
        self
    }

    /// No correction (no dark or flat frame): offset 0, gain 1.
    pub fn identity(width: u32, height: u32) -> FlatField {
        let n = width as usize * height as usize;
        FlatField::from_parts(width, height, vec![0.0; n], vec![1.0; n])
    }

    /// The frame size it applies to.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Corrects `frame` and bins it (the mean of each bin), into `out`.
    pub fn correct_binned(&self, frame: &GrayImage, out: &mut FloatImage) -> Result<()> {
        if frame.dimensions() != (self.width, self.height) {
            return Err(Error::Invalid(format!(
                "the frame is {}×{}, the dark and flat frames {}×{}",
                frame.width(),
                frame.height(),
                self.width,
                self.height
            )));
        }
        let px = frame.as_raw();
        if self.bin == 1 {
            out.resize(self.width as usize, self.height as usize);
            for (o, ((&p, g), off)) in out.data.iter_mut().zip(px.iter().zip(&self.gain).zip(&self.offset)) {
                *o = p as f32 * g - off;
            }
            return Ok(());
        }
        let (w, bw, bh) = (self.width as usize, self.width as usize / 2, self.height as usize / 2);
        out.resize(bw, bh);
        for by in 0..bh {
            let rows = |r: usize| (&px[r * w..][..2 * bw], &self.gain[r * w..][..2 * bw]);
            let ((p0, g0), (p1, g1)) = (rows(2 * by), rows(2 * by + 1));
            let out_row = out.data[by * bw..(by + 1) * bw].iter_mut().zip(&self.offset[by * bw..(by + 1) * bw]);
            let top = p0.chunks_exact(2).zip(g0.chunks_exact(2));
            let bottom = p1.chunks_exact(2).zip(g1.chunks_exact(2));
            for ((o, off), ((pa, ga), (pb, gb))) in out_row.zip(top.zip(bottom)) {
                *o = pa[0] as f32 * ga[0] + pa[1] as f32 * ga[1] + pb[0] as f32 * gb[0] + pb[1] as f32 * gb[1] - off;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vignetting_and_offset_are_removed() {
        let (w, h) = (8u32, 6u32);
        let vig = |x: u32, y: u32| 1.0 - 0.04 * ((x as f32 - 4.0).powi(2) + (y as f32 - 3.0).powi(2)) / 4.0;
        let dark = GrayImage::from_fn(w, h, |x, _| image::Luma([5 + (x % 2) as u8]));
        let flat = GrayImage::from_fn(w, h, |x, y| {
            image::Luma([(dark.get_pixel(x, y).0[0] as f32 + 200.0 * vig(x, y)).round() as u8])
        });
        let frame = GrayImage::from_fn(w, h, |x, y| {
            image::Luma([(dark.get_pixel(x, y).0[0] as f32 + 100.0 * vig(x, y)).round() as u8])
        });
        let ff = FlatField::new(&dark, &flat).unwrap();
        let mut out = FloatImage::default();
        ff.correct_binned(&frame, &mut out).unwrap();
        assert_eq!((out.width, out.height), (4, 3));
        let mean = out.data.iter().sum::<f32>() / out.data.len() as f32;
        for v in &out.data {
            assert!((v - mean).abs() < 1.0, "{v} vs {mean}");
        }
    }

    #[test]
    fn unbinned_the_correction_keeps_every_pixel() {
        let dark = GrayImage::from_fn(4, 2, |x, _| image::Luma([4 + x as u8]));
        let flat = GrayImage::from_fn(4, 2, |x, _| image::Luma([104 + x as u8 + 20 * (x % 2) as u8]));
        let frame = GrayImage::from_fn(4, 2, |x, _| image::Luma([54 + x as u8 + 10 * (x % 2) as u8]));
        let ff = FlatField::new(&dark, &flat).unwrap().binned(1);
        let mut out = FloatImage::default();
        ff.correct_binned(&frame, &mut out).unwrap();
        assert_eq!((out.width, out.height), (4, 2));
        // Half the flat's signal everywhere: m/2 with m = 110.
        for v in &out.data {
            assert!((v - 55.0).abs() < 1e-3, "{:?}", out.data);
        }
    }

    #[test]
    fn a_flat_equal_to_the_dark_frame_is_refused() {
        let d = GrayImage::from_pixel(4, 4, image::Luma([10]));
        let e = FlatField::new(&d, &d).unwrap_err().to_string();
        assert!(e.contains("no brighter than the dark frame"), "{e}");
        let e = FlatField::new(&d, &GrayImage::new(4, 2)).unwrap_err().to_string();
        assert_eq!(e, "the dark frame is 4×4 but the flat frame 4×2");
    }
}
