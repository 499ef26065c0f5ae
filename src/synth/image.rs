//! Pictures of a frame for checking realism by eye: what the colour camera saw, and the
//! ground-truth class of every returned point.

use super::kinect::Frame;
use crate::class::Class;
use crate::cloud::color_to_u8;
use crate::error::{Error, Result};
use image::ImageEncoder;

/// Colour of pixels with no depth return in the class picture.
pub const NO_RETURN: [u8; 3] = [18, 18, 28];

/// The colour camera's view (registered to depth, full frame including the sky) as RGB8.
pub fn camera_rgb(frame: &Frame) -> Vec<u8> {
    frame
        .image
        .iter()
        .flat_map(|c| [color_to_u8(c[0]), color_to_u8(c[1]), color_to_u8(c[2])])
        .collect()
}

/// Ground-truth classes of the returned points ([`Class::color`]); pixels without a return are
/// [`NO_RETURN`].
pub fn classes_rgb(frame: &Frame) -> Vec<u8> {
    frame
        .labels
        .iter()
        .flat_map(|&l| Class::from_id(l).map_or(NO_RETURN, Class::color))
        .collect()
}

/// Encodes an RGB8 buffer of `width × height` as PNG bytes (deterministic).
pub fn encode_png(rgb: &[u8], width: usize, height: usize) -> Result<Vec<u8>> {
    if rgb.len() != width * height * 3 {
        return Err(Error::InvalidInput(format!(
            "image buffer of {} bytes for {width}×{height} RGB",
            rgb.len()
        )));
    }
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Adaptive,
    )
    .write_image(
        rgb,
        width as u32,
        height as u32,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| Error::InvalidInput(format!("PNG encoding failed: {e}")))?;
    Ok(out)
}

/// Shrinks an RGB8 image by an integer factor `k`: block averages (`average`) or each block's
/// top-left pixel (class pictures, whose colours must stay exact). Returns the image and its size.
pub fn downsample(
    rgb: &[u8],
    width: usize,
    height: usize,
    k: usize,
    average: bool,
) -> (Vec<u8>, usize, usize) {
    if k <= 1 {
        return (rgb.to_vec(), width, height);
    }
    let (w2, h2) = (width / k, height / k);
    let mut out = Vec::with_capacity(w2 * h2 * 3);
    for y in 0..h2 {
        for x in 0..w2 {
            for c in 0..3 {
                if average {
                    let mut sum = 0u32;
                    for dy in 0..k {
                        for dx in 0..k {
                            sum += u32::from(rgb[((y * k + dy) * width + x * k + dx) * 3 + c]);
                        }
                    }
                    let n = (k * k) as u32;
                    out.push(((sum + n / 2) / n) as u8);
                } else {
                    out.push(rgb[((y * k) * width + x * k) * 3 + c]);
                }
            }
        }
    }
    (out, w2, h2)
}
