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
    /// The padding Ultralytics' `scale_boxes` takes off when it maps boxes
    /// back, left and top: computed from the unrounded scaled size, so a
    /// pixel more than the tensor's own padding when that size rounds down
    /// across a half (a 3280×2464 image into 640: 80 against 79 above).
    pub box_pad: (f64, f64),
    /// The scale `scale_boxes` divides by: recomputed from the input's and
    /// the image's sizes, which for a stride-padded input can differ from
    /// [`Letterbox::ratio`] in the last digits.
    pub box_gain: f64,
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
        let box_gain = (input_w as f64 / width as f64).min(input_h as f64 / height as f64);
        let unrounded = |input: u32, side: u32| ((input as f64 - side as f64 * box_gain) / 2.0 - 0.1).round_ties_even();
        Letterbox {
            ratio,
            pad_left: (dw - 0.1).round_ties_even().max(0.0) as u32,
            pad_top: (dh - 0.1).round_ties_even().max(0.0) as u32,
            scaled: (sw, sh),
            input: (input_w, input_h),
            box_pad: (unrounded(input_w, width), unrounded(input_h, height)),
            box_gain,
        }
    }

    /// A point of the input back in the image's pixels (box coordinates:
    /// the origin at the top-left pixel's corner), as Ultralytics'
    /// `scale_boxes` maps it ([`Letterbox::box_pad`], [`Letterbox::box_gain`]).
    pub fn to_image(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.box_pad.0) / self.box_gain, (y - self.box_pad.1) / self.box_gain)
    }

    /// The network's input tensor, `[3, H, W]` row-major, RGB in [0, 1]:
    /// `img` resized bilinearly (pixel centres at half pixels, as OpenCV's
    /// `INTER_LINEAR`; within one grey level of it) and padded.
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
        let (fx, fy) = (w as f64 / sw as f64, h as f64 / sh as f64);
        // Per output column its two source columns and weight, computed once.
        let taps = |n: u32, f: f64, len: usize| -> Vec<(usize, usize, f32)> {
            (0..n)
                .map(|d| {
                    let s = ((d as f64 + 0.5) * f - 0.5).max(0.0);
                    let i0 = (s.floor() as usize).min(len - 1);
                    let i1 = (i0 + 1).min(len - 1);
                    (i0, i1, (s - i0 as f64).clamp(0.0, 1.0) as f32)
                })
                .collect()
        };
        let cols = taps(sw, fx, w);
        let rows = taps(sh, fy, h);
        let plane = iw * ih;
        for (dy, &(y0, y1, wy)) in rows.iter().enumerate() {
            let oy = dy + self.pad_top as usize;
            for (dx, &(x0, x1, wx)) in cols.iter().enumerate() {
                let ox = dx + self.pad_left as usize;
                for c in 0..3 {
                    let p = |x: usize, y: usize| raw[(y * w + x) * 3 + c] as f32;
                    let top = p(x0, y0) + (p(x1, y0) - p(x0, y0)) * wx;
                    let bottom = p(x0, y1) + (p(x1, y1) - p(x0, y1)) * wx;
                    // Rounded to a byte, as the uint8 image Ultralytics feeds.
                    let v = (top + (bottom - top) * wy).round().clamp(0.0, 255.0);
                    out[c * plane + oy * iw + ox] = v / 255.0;
                }
            }
        }
        out
    }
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
        // Ultralytics' scale_boxes pads by round((640 - 2464 · 0.195…) / 2 - 0.1) = 80,
        // the tensor by round((640 - 481) / 2 - 0.1) = 79.
        let lb = Letterbox::fit(3280, 2464, 640, 640);
        assert_eq!((lb.scaled, lb.pad_top, lb.box_pad), ((640, 481), 79, (0.0, 80.0)));
        // A dynamic input: 1280×720 into 640 pads to 384 rows, 12 above.
        let lb = Letterbox::fit_auto(1280, 720, (640, 640), 32);
        assert_eq!(
            (lb.input, lb.scaled, lb.pad_top, lb.box_pad, lb.box_gain),
            ((640, 384), (640, 360), 12, (0.0, 12.0), 0.5)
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
