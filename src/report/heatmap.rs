//! Confusion-matrix heat map: rows are the true class, columns the predicted class (ALGORITHMS.md
//! §9.1), each cell shaded by its share of the row (the class's recall on the diagonal) and
//! labelled with its count and that share.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::figure::{Drawable, msg};
use super::font::FAMILY;

/// The data of a heat map.
#[derive(Debug, Clone, PartialEq)]
pub struct HeatMap {
    /// Caption.
    pub caption: String,
    /// Class names, in matrix order.
    pub labels: Vec<String>,
    /// Counts, `counts[true][predicted]`.
    pub counts: Vec<Vec<u64>>,
}

impl HeatMap {
    /// A pixel size that fits the matrix.
    pub fn size(&self) -> (u32, u32) {
        let n = self.labels.len().max(1) as u32;
        (200 + 110 * n, 150 + 90 * n)
    }
}

/// White → dark blue by `t` in [0, 1].
fn shade(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(lerp(247.0, 8.0), lerp(251.0, 48.0), lerp(255.0, 107.0))
}

impl Drawable for HeatMap {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(msg)?;
        let n = self.labels.len();
        let (w, _h) = root.dim_in_pixel();
        let cell = 110i32;
        let cell_h = 90i32;
        let left = 150i32;
        let top = 90i32;
        let center = Pos::new(HPos::Center, VPos::Center);
        let title = TextStyle::from((FAMILY, 19).into_font()).pos(center);
        root.draw(&Text::new(
            self.caption.clone(),
            (w as i32 / 2, 22),
            title.clone(),
        ))
        .map_err(msg)?;
        let axis = TextStyle::from((FAMILY, 15).into_font()).pos(center);
        root.draw(&Text::new(
            "predicted class",
            (left + cell * n as i32 / 2, 52),
            axis.clone(),
        ))
        .map_err(msg)?;
        let side = TextStyle::from((FAMILY, 15).into_font())
            .pos(center)
            .transform(FontTransform::Rotate270);
        root.draw(&Text::new(
            "true class",
            (22, top + cell_h * n as i32 / 2),
            side,
        ))
        .map_err(msg)?;
        let label = TextStyle::from((FAMILY, 14).into_font()).pos(center);
        for (i, name) in self.labels.iter().enumerate() {
            let i = i as i32;
            root.draw(&Text::new(
                name.clone(),
                (left + cell * i + cell / 2, top - 14),
                label.clone(),
            ))
            .map_err(msg)?;
            root.draw(&Text::new(
                name.clone(),
                (left - 48, top + cell_h * i + cell_h / 2),
                label.clone(),
            ))
            .map_err(msg)?;
        }
        for (t, row) in self.counts.iter().enumerate().take(n) {
            let total: u64 = row.iter().sum();
            for (p, &c) in row.iter().enumerate().take(n) {
                let share = if total == 0 {
                    0.0
                } else {
                    c as f64 / total as f64
                };
                let x0 = left + cell * p as i32;
                let y0 = top + cell_h * t as i32;
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + cell, y0 + cell_h)],
                    shade(share).filled(),
                ))
                .map_err(msg)?;
                root.draw(&Rectangle::new(
                    [(x0, y0), (x0 + cell, y0 + cell_h)],
                    RGBColor(200, 200, 200),
                ))
                .map_err(msg)?;
                let ink = if share > 0.5 { WHITE } else { BLACK };
                let big = TextStyle::from((FAMILY, 20).into_font())
                    .pos(center)
                    .color(&ink);
                let small = TextStyle::from((FAMILY, 13).into_font())
                    .pos(center)
                    .color(&ink);
                root.draw(&Text::new(
                    c.to_string(),
                    (x0 + cell / 2, y0 + cell_h / 2 - 10),
                    big,
                ))
                .map_err(msg)?;
                root.draw(&Text::new(
                    format!("{:.1} %", 100.0 * share),
                    (x0 + cell / 2, y0 + cell_h / 2 + 14),
                    small,
                ))
                .map_err(msg)?;
            }
        }
        Ok(())
    }
}
