//! The network's input as Ultralytics prepares it: the image scaled to fit
//! the input by one ratio, centred on grey 114, RGB, /255, NCHW.

use image::RgbImage;

/// Grey of the padding (Ultralytics' `LetterBox`).
const PAD_GREY: u8 = 114;

/// Where the image went in the network's input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Input pixels per image pixel.
    pub ratio: f64,
    /// Padding left of the image, input pixels.
    pub pad_left: u32,
    /// Padding above the image, input pixels.
    pub pad_top: u32,
    /// The scaled image's size in the input, pixels.
    pub scaled: (u32, u32),
    /// The input's size, pixels.
    pub input: (u32, u32),
    /// The padding Ultralytics' `scale_boxes` (8.4) takes off when it maps
    /// boxes back, left and top, from the sizes it recomputes.
    pub box_pad: (f64, f64),
    /// The scales `scale_boxes` divides by, x and y: each side's rounded
    /// size over the image's (so y differs from x by the rounding of the
    /// scaled height, as in Ultralytics).
    pub box_gain: (f64, f64),
}

impl Letterbox {
    /// The letterbox of a `width × height` image into a `input_w × input_h`
    /// input, rounded as Ultralytics rounds it (Python's round, half to even;
    /// the odd padding pixel below and to the right).
    pub fn fit(width: u32, height: u32, input_w: u32, input_h: u32) -> Letterbox {
        Self::fit_to(width, height, (input_w, input_h), None)
    }

    /// The letterbox of a model with a dynamic input as Ultralytics'
    /// predictor makes it (`auto`): scaled to fit `imgsz`, then padded only
    /// up to a multiple of `stride` (a 1280×720 frame into 640: 640×384).
    pub fn fit_auto(width: u32, height: u32, imgsz: (u32, u32), stride: u32) -> Letterbox {
        Self::fit_to(width, height, imgsz, Some(stride.max(1)))
    }

    fn fit_to(width: u32, height: u32, (input_w, input_h): (u32, u32), stride: Option<u32>) -> Letterbox {
        // Zero sides have nothing to scale; one pixel keeps the arithmetic finite.
        let (width, height, input_w, input_h) = (width.max(1), height.max(1), input_w.max(1), input_h.max(1));
        let ratio = (input_w as f64 / width as f64).min(input_h as f64 / height as f64);
        let sw = ((width as f64 * ratio).round_ties_even() as u32).clamp(1, input_w);
        let sh = ((height as f64 * ratio).round_ties_even() as u32).clamp(1, input_h);
        let (input_w, input_h) = match stride {
            Some(s) => (sw + (input_w - sw) % s, sh + (input_h - sh) % s),
            None => (input_w, input_h),
        };
        let dw = (input_w - sw) as f64 / 2.0;
        let dh = (input_h - sh) as f64 / 2.0;
        // scale_boxes: the gain from the input's and the image's sizes, each
        // side rounded as LetterBox rounds it, the padding from those.
        let gain = (input_w as f64 / width as f64).min(input_h as f64 / height as f64);
        let side = |s: u32| (s as f64 * gain).round_ties_even().max(1.0);
        let (new_w, new_h) = (side(width), side(height));
        let pad = |input: u32, new: f64| ((input as f64 - new) / 2.0 - 0.1).round_ties_even();
        Letterbox {
            ratio,
            pad_left: (dw - 0.1).round_ties_even().max(0.0) as u32,
            pad_top: (dh - 0.1).round_ties_even().max(0.0) as u32,
            scaled: (sw, sh),
            input: (input_w, input_h),
            box_pad: (pad(input_w, new_w), pad(input_h, new_h)),
            box_gain: (new_w / width as f64, new_h / height as f64),
        }
    }

    /// A point of the input back in the image's pixels (box coordinates:
    /// the origin at the top-left pixel's corner), as Ultralytics'
    /// `scale_boxes` maps it ([`Letterbox::box_pad`], [`Letterbox::box_gain`]).
    pub fn to_image(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.box_pad.0) / self.box_gain.0, (y - self.box_pad.1) / self.box_gain.1)
    }

    /// The network's input tensor, `[3, H, W]` row-major, RGB in [0, 1]:
    /// `img` resized as OpenCV's `INTER_LINEAR` resizes bytes (pixel centres
    /// at half pixels; 11-bit fixed-point weights, the vertical pass rounded
    /// as its vectorised loop rounds it), and padded.
    pub fn tensor(&self, img: &RgbImage) -> Vec<f32> {
        let (iw, ih) = (self.input.0 as usize, self.input.1 as usize);
        let (sw, sh) = self.scaled;
        let mut out = vec![PAD_GREY as f32 / 255.0; 3 * iw * ih];
        let (w, h) = (img.width() as usize, img.height() as usize);
        if w == 0 || h == 0 {
            // Nothing to scale: the input is all padding.
            return out;
        }
        let raw = img.as_raw();
        let cols = taps(sw as usize, w);
        let rows = taps(sh as usize, h);
        let plane = iw * ih;
        // The horizontal pass of one source row, ×2048, per output column and channel.
        let pass = |y: usize| -> Vec<i32> {
            let row = &raw[y * w * 3..(y + 1) * w * 3];
            cols.iter()
                .flat_map(|&(x0, x1, a0, a1)| {
                    (0..3).map(move |c| row[x0 * 3 + c] as i32 * a0 + row[x1 * 3 + c] as i32 * a1)
                })
                .collect()
        };
        // Neighbouring output rows share source rows: each source row's pass is kept
        // while the next output row still reads it.
        let mut kept: [(usize, Vec<i32>); 2] = [(usize::MAX, Vec::new()), (usize::MAX, Vec::new())];
        for (dy, &(y0, y1, b0, b1)) in rows.iter().enumerate() {
            let mut row = |y: usize| match kept.iter_mut().find(|(k, _)| *k == y) {
                Some((_, v)) => std::mem::take(v),
                None => pass(y),
            };
            let top = row(y0);
            let bottom = if y1 == y0 { top.clone() } else { row(y1) };
            kept = [(y0, top), (y1, bottom)];
            let (top, bottom) = (&kept[0].1, &kept[1].1);
            let oy = dy + self.pad_top as usize;
            for (k, (t, b)) in top.iter().zip(bottom).enumerate() {
                // OpenCV's VResizeLinearVec_32s8u: 16-bit high products, then (· + 2) >> 2.
                let v = (((t >> 4) * b0) >> 16) + (((b >> 4) * b1) >> 16);
                let v = ((v + 2) >> 2).clamp(0, 255);
                let (dx, c) = (k / 3, k % 3);
                out[c * plane + oy * iw + dx + self.pad_left as usize] = v as f32 / 255.0;
            }
        }
        out
    }
}

/// Fixed-point weight scale of OpenCV's linear resize (`INTER_RESIZE_COEF_SCALE`).
const COEF_SCALE: f32 = 2048.0;

/// Per output pixel along one axis (`n` of them from `len` source pixels):
/// the two source pixels and their weights ×2048, as OpenCV computes them
/// (a float32 position, the weight rounded to a short).
fn taps(n: usize, len: usize) -> Vec<(usize, usize, i32, i32)> {
    let scale = len as f64 / n as f64;
    (0..n)
        .map(|d| {
            let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = f.floor() as i64;
            let mut frac = f - s as f32;
            if s < 0 {
                (s, frac) = (0, 0.0);
            }
            if s >= len as i64 - 1 {
                (s, frac) = (len as i64 - 1, 0.0);
            }
            let a0 = ((1.0 - frac) * COEF_SCALE).round_ties_even() as i32;
            let s = s as usize;
            (s, (s + 1).min(len - 1), a0, COEF_SCALE as i32 - a0)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ultralytics' numbers for a 640×360 image into 320×320: ratio 0.5,
    /// 320×180 scaled, 70 px above and 70 below.
    #[test]
    fn ultralytics_rounding() {
        let lb = Letterbox::fit(640, 360, 320, 320);
        assert_eq!((lb.ratio, lb.scaled, lb.pad_left, lb.pad_top), (0.5, (320, 180), 0, 70));
        // 1280×721: 320×180.25 → 180, padding 70 above, 70 below.
        let lb = Letterbox::fit(1280, 721, 320, 320);
        assert_eq!((lb.scaled, lb.pad_top), ((320, 180), 70));
        // An odd padding: 100×99 into 64×64 scales to 64×63 (63.36 → 63), 0 above, 1 below.
        let lb = Letterbox::fit(100, 99, 64, 64);
        assert_eq!((lb.scaled, lb.pad_top), ((64, 63), 0));
        assert_eq!(lb.to_image(32.0, 0.0), (50.0, 0.0));
        // scale_boxes maps y back by the rounded height: 848×480 into 320 is 320×181,
        // y's gain 181/480 against x's 320/848.
        let lb = Letterbox::fit(848, 480, 320, 320);
        assert_eq!((lb.scaled, lb.pad_top, lb.box_pad), ((320, 181), 69, (0.0, 69.0)));
        assert_eq!(lb.box_gain, (320.0 / 848.0, 181.0 / 480.0));
        // A dynamic input: 1280×720 into 640 pads to 384 rows, 12 above.
        let lb = Letterbox::fit_auto(1280, 720, (640, 640), 32);
        assert_eq!(
            (lb.input, lb.scaled, lb.pad_top, lb.box_pad, lb.box_gain),
            ((640, 384), (640, 360), 12, (0.0, 12.0), (0.5, 0.5))
        );
        let empty = Letterbox::fit(0, 0, 320, 320);
        assert!(empty.ratio.is_finite() && empty.scaled.0 >= 1);
    }

    #[test]
    fn tensor_pads_grey_and_keeps_a_flat_colour() {
        let img = RgbImage::from_pixel(8, 4, image::Rgb([255, 0, 51]));
        let lb = Letterbox::fit(8, 4, 8, 8);
        let t = lb.tensor(&img);
        assert_eq!(t.len(), 3 * 64);
        assert_eq!(lb.pad_top, 2);
        assert_eq!(t[0], 114.0 / 255.0);
        let at = |c: usize, y: usize, x: usize| t[c * 64 + y * 8 + x];
        assert_eq!((at(0, 3, 4), at(1, 3, 4), at(2, 3, 4)), (1.0, 0.0, 0.2));
        assert_eq!(at(2, 7, 7), 114.0 / 255.0);
    }
}
