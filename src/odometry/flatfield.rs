//! Flat-field correction C = (I − D)·m / (F − D), fused with 2×2 binning:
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

/// Per-pixel offset and gain of one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatField {
    width: u32,
    height: u32,
    dark: Vec<f32>,
    gain: Vec<f32>,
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
        let gain = diff.iter().map(|&d| if d < DEAD_FRACTION * m { 1.0 } else { m / d }).collect();
        let dark = dark.as_raw().iter().map(|&d| d as f32).collect();
        Ok(FlatField { width: flat.width(), height: flat.height(), dark, gain })
    }

    /// No correction (no dark or flat frame): offset 0, gain 1.
    pub fn identity(width: u32, height: u32) -> FlatField {
        let n = width as usize * height as usize;
        FlatField { width, height, dark: vec![0.0; n], gain: vec![1.0; n] }
    }

    /// The frame size it applies to.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Corrects `frame` and bins it 2×2 (mean of four), into `out`.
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
        let (w, bw, bh) = (self.width as usize, self.width as usize / 2, self.height as usize / 2);
        out.resize(bw, bh);
        let px = frame.as_raw();
        for by in 0..bh {
            let (r0, r1) = (2 * by * w, (2 * by + 1) * w);
            let row = &mut out.data[by * bw..(by + 1) * bw];
            for (bx, o) in row.iter_mut().enumerate() {
                let (a, b) = (r0 + 2 * bx, r1 + 2 * bx);
                let c = |i: usize| (px[i] as f32 - self.dark[i]) * self.gain[i];
                *o = 0.25 * (c(a) + c(a + 1) + c(b) + c(b + 1));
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
    fn a_flat_equal_to_the_dark_frame_is_refused() {
        let d = GrayImage::from_pixel(4, 4, image::Luma([10]));
        let e = FlatField::new(&d, &d).unwrap_err().to_string();
        assert!(e.contains("no brighter than the dark frame"), "{e}");
        let e = FlatField::new(&d, &GrayImage::new(4, 2)).unwrap_err().to_string();
        assert_eq!(e, "the dark frame is 4×4 but the flat frame 4×2");
    }
}
