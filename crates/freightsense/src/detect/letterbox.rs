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
}

impl Letterbox {
    /// The letterbox of a `width × height` image into a `input_w × input_h`
    /// input, rounded as Ultralytics rounds it (Python's round, half to even;
    /// the odd padding pixel below and to the right).
    pub fn fit(width: u32, height: u32, input_w: u32, input_h: u32) -> Letterbox {
        let ratio = (input_w as f64 / width as f64).min(input_h as f64 / height as f64);
        let sw = ((width as f64 * ratio).round_ties_even() as u32).clamp(1, input_w);
        let sh = ((height as f64 * ratio).round_ties_even() as u32).clamp(1, input_h);
        let dw = (input_w - sw) as f64 / 2.0;
        let dh = (input_h - sh) as f64 / 2.0;
        Letterbox {
            ratio,
            pad_left: (dw - 0.1).round_ties_even().max(0.0) as u32,
            pad_top: (dh - 0.1).round_ties_even().max(0.0) as u32,
            scaled: (sw, sh),
            input: (input_w, input_h),
        }
    }

    /// A point of the input back in the image's pixels (box coordinates:
    /// the origin at the top-left pixel's corner), as Ultralytics'
    /// `scale_boxes` maps it.
    pub fn to_image(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.pad_left as f64) / self.ratio, (y - self.pad_top as f64) / self.ratio)
    }

    /// The network's input tensor, `[3, H, W]` row-major, RGB in [0, 1]:
    /// `img` resized bilinearly (pixel centres at half pixels, as OpenCV's
    /// `INTER_LINEAR`; within one grey level of it) and padded.
    pub fn tensor(&self, img: &RgbImage) -> Vec<f32> {
        let (iw, ih) = (self.input.0 as usize, self.input.1 as usize);
        let (sw, sh) = self.scaled;
        let mut out = vec![PAD_GREY as f32 / 255.0; 3 * iw * ih];
        let (w, h) = (img.width() as usize, img.height() as usize);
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
