//! RGB, grey and 16-bit depth images.

use crate::depth::DepthImage;
use crate::error::{Error, Result};
use image::{DynamicImage, GrayImage, ImageReader, RgbImage};
use std::path::Path;

/// The decoder's bounds: a header that claims a larger image is refused
/// before anything is allocated for it (16384 px a side, 256 MiB; a D455 frame
/// is 1280×720).
pub fn decode_limits() -> image::Limits {
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(16384);
    limits.max_image_height = Some(16384);
    limits.max_alloc = Some(256 << 20);
    limits
}

/// Decodes a PNG or JPEG held in memory within [`decode_limits`].
pub fn decode_bytes(bytes: &[u8], format: Option<image::ImageFormat>) -> image::ImageResult<DynamicImage> {
    let mut reader = ImageReader::new(std::io::Cursor::new(bytes));
    match format {
        Some(f) => reader.set_format(f),
        None => reader = reader.with_guessed_format()?,
    }
    reader.limits(decode_limits());
    reader.decode()
}

fn open(path: &Path) -> Result<DynamicImage> {
    let reader = ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let mut reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    if reader.format().is_none() {
        return Err(Error::format(path, "not a PNG or JPEG image"));
    }
    reader.limits(decode_limits());
    reader.decode().map_err(|e| match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => Error::format(path, format!("cannot decode image: {other}")),
    })
}

/// Loads an 8-bit colour image (gray is expanded to RGB; 16-bit is refused).
pub fn load_rgb(path: &Path) -> Result<RgbImage> {
    let img = open(path)?;
    match img {
        DynamicImage::ImageRgb8(rgb) => Ok(rgb),
        DynamicImage::ImageLuma8(_) | DynamicImage::ImageLumaA8(_) | DynamicImage::ImageRgba8(_) => Ok(img.to_rgb8()),
        other => {
            Err(Error::format(path, format!("colour image must be 8-bit RGB or gray, this one is {:?}", other.color())))
        }
    }
}

/// Loads an 8-bit grey image, as a monochrome camera writes it (colour is
/// turned into luma; 16-bit is refused).
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    let img = open(path)?;
    match img {
        DynamicImage::ImageLuma8(g) => Ok(g),
        DynamicImage::ImageLumaA8(_) | DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => Ok(img.to_luma8()),
        other => Err(Error::format(
            path,
            format!("a camera frame must be 8-bit grey or RGB, this one is {:?}", other.color()),
        )),
    }
}

/// Writes a grey image (PNG or JPEG by the file's extension).
pub fn save_gray(path: &Path, img: &GrayImage) -> Result<()> {
    img.save(path).map_err(|e| Error::format(path, format!("cannot write image: {e}")))
}

/// Loads a 16-bit single-channel depth PNG with `scale` metres per unit.
pub fn load_depth(path: &Path, scale: f64) -> Result<DepthImage> {
    let img = open(path)?;
    match img {
        DynamicImage::ImageLuma16(d) => {
            let (width, height) = d.dimensions();
            Ok(DepthImage { width, height, data: d.into_raw(), scale })
        }
        other => Err(Error::format(
            path,
            format!(
                "depth must be a 16-bit single-channel PNG, this one is {:?} (an 8-bit or colour \
                 image has lost the depth values)",
                other.color()
            ),
        )),
    }
}

/// Writes a depth image as a 16-bit PNG.
pub fn save_depth(path: &Path, depth: &DepthImage) -> Result<()> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(depth.width, depth.height, depth.data.clone())
        .ok_or_else(|| Error::Invalid("depth buffer does not match its size".into()))?;
    img.save(path).map_err(|e| Error::format(path, format!("cannot write PNG: {e}")))
}

/// Writes an RGB image (PNG or JPEG by the file's extension).
pub fn save_rgb(path: &Path, rgb: &RgbImage) -> Result<()> {
    rgb.save(path).map_err(|e| Error::format(path, format!("cannot write image: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eight_bit_depth_is_refused_with_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d8.png");
        image::GrayImage::new(4, 4).save(&p).unwrap();
        let err = load_depth(&p, 0.001).unwrap_err().to_string();
        assert!(err.contains("d8.png") && err.contains("16-bit"), "{err}");
    }

    #[test]
    fn depth_round_trips_through_png() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        let d = DepthImage { width: 3, height: 2, data: vec![0, 1, 65535, 1200, 7, 0], scale: 0.001 };
        save_depth(&p, &d).unwrap();
        assert_eq!(load_depth(&p, 0.001).unwrap(), d);
    }

    #[test]
    fn a_missing_file_names_itself() {
        let err = load_rgb(Path::new("/nonexistent/x.png")).unwrap_err().to_string();
        assert!(err.starts_with("/nonexistent/x.png:"), "{err}");
    }
}
