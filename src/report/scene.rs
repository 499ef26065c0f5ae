//! A picture of a classified scene (Tao & Zhou Fig. 8): every point splatted in its class
//! colour with a depth buffer, nearer points drawn darker-free and farther ones slightly
//! dimmed, and each fitted fruit drawn as the outline of its sphere.
//!
//! Projection: when every point lies in front of the sensor (z > 0, the sensor frame of
//! Pomona's scans), a pinhole view from the origin (u = x/z, v = y/z, image rows downward, as
//! the Kinect model of `synth`); otherwise an orthographic side view (u = x, v = −z, depth y),
//! which suits clouds with z up such as the maize scans. The PNG is drawn directly; the SVG
//! embeds the same raster as a PNG image and draws the outlines and legend as vectors.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::figure::{Figure, encode_png, msg};
use super::font::{self, FAMILY};
use super::html::base64;
use crate::class::Class;
use crate::error::{Error, Result};

/// A fitted fruit to outline: sphere centre and radius, metres, in the cloud's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FruitOutline {
    /// Centre.
    pub centre: [f64; 3],
    /// Radius.
    pub radius: f64,
}

/// What [`render_scene`] draws.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneView {
    /// Caption above the picture.
    pub caption: String,
    /// Point positions.
    pub positions: Vec<[f64; 3]>,
    /// Class of each point (`None` = not classified, drawn light grey).
    pub classes: Vec<Option<Class>>,
    /// Fitted fruits (may be empty).
    pub fruits: Vec<FruitOutline>,
}

struct Projection {
    perspective: bool,
    scale: f64,
    u0: f64,
    v0: f64,
}

impl Projection {
    fn raw(&self, p: &[f64; 3]) -> (f64, f64, f64) {
        if self.perspective {
            (p[0] / p[2], p[1] / p[2], p[2])
        } else {
            (p[0], -p[2], p[1])
        }
    }

    fn pixel(&self, p: &[f64; 3]) -> (f64, f64, f64) {
        let (u, v, d) = self.raw(p);
        ((u - self.u0) * self.scale, (v - self.v0) * self.scale, d)
    }

    fn radius_px(&self, centre: &[f64; 3], r: f64) -> f64 {
        if self.perspective {
            r / centre[2] * self.scale
        } else {
            r * self.scale
        }
    }
}

const CAPTION_H: u32 = 34;
const LEGEND_H: u32 = 30;
const MARGIN: f64 = 12.0;

/// Renders the scene `width` pixels wide (height follows the cloud's aspect, within
/// [200, 2·width]) as PNG and SVG under the stem `name`. Errors on an empty cloud, a class list
/// of the wrong length, or non-finite positions.
pub fn render_scene(name: &str, view: &SceneView, width: u32) -> Result<Figure> {
    let n = view.positions.len();
    if n == 0 {
        return Err(Error::InvalidInput(format!(
            "scene picture {name}: the cloud is empty"
        )));
    }
    if view.classes.len() != n {
        return Err(Error::InvalidInput(format!(
            "scene picture {name}: {} classes for {n} points",
            view.classes.len()
        )));
    }
    if let Some(i) = view
        .positions
        .iter()
        .position(|p| p.iter().any(|c| !c.is_finite()))
    {
        return Err(Error::InvalidInput(format!(
            "scene picture {name}: point {i} is not finite"
        )));
    }
    if !font::ensure_registered() {
        return Err(Error::InvalidInput(
            "the embedded DejaVu font could not be registered".into(),
        ));
    }
    let width = width.max(200);
    let perspective = view.positions.iter().all(|p| p[2] > 1e-3);
    let mut proj = Projection {
        perspective,
        scale: 1.0,
        u0: 0.0,
        v0: 0.0,
    };
    let (mut umin, mut umax, mut vmin, mut vmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let (mut dmin, mut dmax) = (f64::MAX, f64::MIN);
    for p in &view.positions {
        let (u, v, d) = proj.raw(p);
        umin = umin.min(u);
        umax = umax.max(u);
        vmin = vmin.min(v);
        vmax = vmax.max(v);
        dmin = dmin.min(d);
        dmax = dmax.max(d);
    }
    let du = (umax - umin).max(1e-9);
    let dv = (vmax - vmin).max(1e-9);
    let inner_w = width as f64 - 2.0 * MARGIN;
    proj.scale = inner_w / du;
    let img_h = ((dv * proj.scale) + 2.0 * MARGIN).clamp(200.0, 2.0 * width as f64) as u32;
    proj.scale = proj.scale.min((img_h as f64 - 2.0 * MARGIN) / dv);
    proj.u0 = umin - (inner_w / proj.scale - du) / 2.0 - MARGIN / proj.scale;
    proj.v0 = vmin - MARGIN / proj.scale;
    let height = CAPTION_H + img_h + LEGEND_H;

    // Splat size from the point density: about one splat per point over the cloud's area.
    let area = (du * dv * proj.scale * proj.scale).max(1.0);
    let splat = ((area / n as f64).sqrt() * 0.9).clamp(1.0, 6.0).round() as i64;
    let (w, h) = (width as i64, img_h as i64);
    let mut depth = vec![f64::INFINITY; (w * h) as usize];
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    for px in rgb.chunks_exact_mut(3) {
        px.copy_from_slice(&[246, 246, 246]);
    }
    let drange = (dmax - dmin).max(1e-9);
    for (p, c) in view.positions.iter().zip(&view.classes) {
        let (x, y, d) = proj.pixel(p);
        let base = c.map(Class::color).unwrap_or([200, 200, 200]);
        let dim = 1.0 - 0.35 * (d - dmin) / drange;
        let col = base.map(|v| (v as f64 * dim).round() as u8);
        let (x0, y0) = (x.floor() as i64 - splat / 2, y.floor() as i64 - splat / 2);
        for yy in y0.max(0)..(y0 + splat).min(h) {
            for xx in x0.max(0)..(x0 + splat).min(w) {
                let k = (yy * w + xx) as usize;
                if d < depth[k] {
                    depth[k] = d;
                    rgb[3 * k..3 * k + 3].copy_from_slice(&col);
                }
            }
        }
    }
    let fail = |e: String| Error::InvalidInput(format!("drawing scene picture {name}: {e}"));
    let raster_png = encode_png(width, img_h, rgb.clone()).map_err(fail)?;
    let circles: Vec<(f64, f64, f64)> = view
        .fruits
        .iter()
        .filter(|f| !perspective || f.centre[2] > 1e-3)
        .map(|f| {
            let (x, y, _) = proj.pixel(&f.centre);
            (x, y, proj.radius_px(&f.centre, f.radius))
        })
        .collect();
    let legend: Vec<(String, [u8; 3])> = Class::TREE
        .iter()
        .map(|c| (c.name().to_string(), c.color()))
        .chain(std::iter::once((
            "unclassified".to_string(),
            [200, 200, 200],
        )))
        .collect();

    // PNG: caption band, raster, outlines, legend.
    let mut full = vec![255u8; (width * height * 3) as usize];
    let row = width as usize * 3;
    for y in 0..img_h as usize {
        let dst = (y + CAPTION_H as usize) * row;
        full[dst..dst + row].copy_from_slice(&rgb[y * row..(y + 1) * row]);
    }
    {
        let root = BitMapBackend::with_buffer(&mut full, (width, height)).into_drawing_area();
        let center = Pos::new(HPos::Center, VPos::Center);
        root.draw(&Text::new(
            view.caption.clone(),
            (width as i32 / 2, CAPTION_H as i32 / 2),
            TextStyle::from((FAMILY, 17).into_font()).pos(center),
        ))
        .map_err(|e| fail(msg(e)))?;
        for &(x, y, r) in &circles {
            let c = (x.round() as i32, y.round() as i32 + CAPTION_H as i32);
            let r = r.round().max(2.0) as i32;
            root.draw(&Circle::new(c, r, RGBColor(255, 215, 0).stroke_width(3)))
                .map_err(|e| fail(msg(e)))?;
            root.draw(&Circle::new(c, r + 2, BLACK.stroke_width(1)))
                .map_err(|e| fail(msg(e)))?;
        }
        let ly = (CAPTION_H + img_h + LEGEND_H / 2) as i32;
        let mut lx = 14i32;
        let left = Pos::new(HPos::Left, VPos::Center);
        for (label, col) in &legend {
            root.draw(&Rectangle::new(
                [(lx, ly - 7), (lx + 14, ly + 7)],
                RGBColor(col[0], col[1], col[2]).filled(),
            ))
            .map_err(|e| fail(msg(e)))?;
            root.draw(&Text::new(
                label.clone(),
                (lx + 20, ly),
                TextStyle::from((FAMILY, 14).into_font()).pos(left),
            ))
            .map_err(|e| fail(msg(e)))?;
            lx += 30 + 9 * label.len() as i32;
        }
        if !circles.is_empty() {
            root.draw(&Circle::new(
                (lx + 7, ly),
                7,
                RGBColor(255, 215, 0).stroke_width(3),
            ))
            .map_err(|e| fail(msg(e)))?;
            root.draw(&Text::new(
                format!("fitted fruit ({})", circles.len()),
                (lx + 20, ly),
                TextStyle::from((FAMILY, 14).into_font()).pos(left),
            ))
            .map_err(|e| fail(msg(e)))?;
        }
        root.present().map_err(|e| fail(msg(e)))?;
    }
    let png = encode_png(width, height, full).map_err(fail)?;

    // SVG: the raster as an embedded PNG, outlines and legend as vectors.
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width}\" height=\"{height}\" \
         viewBox=\"0 0 {width} {height}\" font-family=\"DejaVu Sans, sans-serif\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"{}\" font-size=\"17\" text-anchor=\"middle\" \
         dominant-baseline=\"middle\">{}</text>\n\
         <image x=\"0\" y=\"{CAPTION_H}\" width=\"{width}\" height=\"{img_h}\" \
         href=\"data:image/png;base64,{}\"/>\n",
        width / 2,
        CAPTION_H / 2,
        xml_escape(&view.caption),
        base64(&raster_png)
    );
    for &(x, y, r) in &circles {
        svg.push_str(&format!(
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{:.1}\" fill=\"none\" stroke=\"#ffd700\" \
             stroke-width=\"3\"/><circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{:.1}\" fill=\"none\" \
             stroke=\"black\" stroke-width=\"1\"/>\n",
            x,
            y + CAPTION_H as f64,
            r.max(2.0),
            x,
            y + CAPTION_H as f64,
            r.max(2.0) + 2.0
        ));
    }
    let ly = CAPTION_H + img_h + LEGEND_H / 2;
    let mut lx = 14u32;
    for (label, col) in &legend {
        svg.push_str(&format!(
            "<rect x=\"{lx}\" y=\"{}\" width=\"14\" height=\"14\" fill=\"rgb({},{},{})\"/>\
             <text x=\"{}\" y=\"{ly}\" font-size=\"14\" dominant-baseline=\"middle\">{}</text>\n",
            ly - 7,
            col[0],
            col[1],
            col[2],
            lx + 20,
            xml_escape(label)
        ));
        lx += 30 + 9 * label.len() as u32;
    }
    if !circles.is_empty() {
        svg.push_str(&format!(
            "<circle cx=\"{}\" cy=\"{ly}\" r=\"7\" fill=\"none\" stroke=\"#ffd700\" \
             stroke-width=\"3\"/><text x=\"{}\" y=\"{ly}\" font-size=\"14\" \
             dominant-baseline=\"middle\">fitted fruit ({})</text>\n",
            lx + 7,
            lx + 20,
            circles.len()
        ));
    }
    svg.push_str("</svg>\n");
    Ok(Figure {
        name: name.to_string(),
        width,
        height,
        svg,
        png,
    })
}

/// Escapes `&`, `<`, `>` and `"` for XML/HTML text and attributes.
pub fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c => out.push(c),
        }
    }
    out
}
