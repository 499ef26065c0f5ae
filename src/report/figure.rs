//! A figure rendered twice from the same drawing code: as SVG text and as a PNG image.
//!
//! Every plot of a report implements [`Drawable`] once, generically over the plotters backend,
//! and [`render`] runs it on the SVG and the bitmap backends. Text uses the embedded font of
//! [`super::font`], so the output is the same on every machine and needs no system fonts.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::io::Cursor;

use super::font;
use crate::error::{Error, Result};

/// One rendered figure: its file stem, its size in pixels, and both encodings.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File stem, e.g. `pr_classes` (written as `pr_classes.svg` and `pr_classes.png`).
    pub name: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The SVG document.
    pub svg: String,
    /// The PNG file bytes.
    pub png: Vec<u8>,
}

/// A picture that can draw itself on any plotters backend.
pub trait Drawable {
    /// Draws on `root` (already sized); errors are plotters' messages.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String>;
}

/// Turns a plotters error into a message.
pub(crate) fn msg<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Renders `what` at `width` × `height` as SVG and PNG under the file stem `name`.
pub fn render<D: Drawable>(name: &str, width: u32, height: u32, what: &D) -> Result<Figure> {
    if !font::ensure_registered() {
        return Err(Error::InvalidInput(
            "the embedded DejaVu font could not be registered with plotters".into(),
        ));
    }
    let fail = |backend: &str, e: String| {
        Error::InvalidInput(format!("drawing figure {name} ({backend}): {e}"))
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        what.draw(&root).map_err(|e| fail("svg", e))?;
        root.present().map_err(|e| fail("svg", msg(e)))?;
    }
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        what.draw(&root).map_err(|e| fail("png", e))?;
        root.present().map_err(|e| fail("png", msg(e)))?;
    }
    let png = encode_png(width, height, rgb).map_err(|e| fail("png", e))?;
    Ok(Figure {
        name: name.to_string(),
        width,
        height,
        svg,
        png,
    })
}

/// PNG bytes of an RGB8 buffer (row-major, `width * height * 3` bytes).
pub fn encode_png(width: u32, height: u32, rgb: Vec<u8>) -> std::result::Result<Vec<u8>, String> {
    let img = image::RgbImage::from_raw(width, height, rgb)
        .ok_or_else(|| format!("an RGB buffer of the wrong size for {width}x{height}"))?;
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(msg)?;
    Ok(out.into_inner())
}

/// The series colours, in order (a colour-blind-safe set, Okabe–Ito).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];

/// The colour of series `i` (cycling through [`PALETTE`]).
pub fn series_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}
