//! Precision–recall plots: one panel per class, one curve per model (Tao & Zhou Figs. 9 and 10),
//! or one panel with one curve per class.
//!
//! Curves are drawn as scikit-learn's `PrecisionRecallDisplay` draws them: recall on x,
//! precision on y, as a step function (`drawstyle="steps-post"` over the points in order of
//! increasing recall), so the area under the drawn steps is the average precision.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::figure::{Drawable, msg, series_color};
use super::font::FAMILY;
use crate::metrics::PrCurve;

/// One curve with its legend text.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Legend text, e.g. `Color-FPFH (AP 0.912)`.
    pub label: String,
    /// Recall values, in the order of [`PrCurve::recall`].
    pub recall: Vec<f64>,
    /// Precision values, parallel to `recall`.
    pub precision: Vec<f64>,
}

impl Curve {
    /// A curve from a [`PrCurve`].
    pub fn from_pr(label: impl Into<String>, pr: &PrCurve) -> Curve {
        Curve {
            label: label.into(),
            recall: pr.recall.clone(),
            precision: pr.precision.clone(),
        }
    }

    /// The step polyline (recall, precision) from recall 0 upward, as scikit-learn draws it
    /// (steps-post over its descending-recall arrays): on each interval between consecutive
    /// recalls the precision is the one at the interval's higher-recall end, so the area under
    /// the steps is the average precision.
    pub fn steps(&self) -> Vec<(f64, f64)> {
        let mut pts: Vec<(f64, f64)> = self
            .recall
            .iter()
            .zip(&self.precision)
            .map(|(&r, &p)| (r, p))
            .collect();
        // sklearn's arrays run from high recall to recall 0; walk them backwards.
        pts.reverse();
        let mut out = Vec::with_capacity(2 * pts.len());
        if let Some(&first) = pts.first() {
            out.push(first);
        }
        for w in pts.windows(2) {
            let (r0, _) = w[0];
            let (r1, p1) = w[1];
            out.push((r0, p1));
            out.push((r1, p1));
        }
        out
    }
}

/// One panel: a title and its curves.
#[derive(Debug, Clone, PartialEq)]
pub struct PrPanel {
    /// Panel title, e.g. `apple`.
    pub title: String,
    /// The curves.
    pub curves: Vec<Curve>,
}

/// Panels side by side under a common caption.
#[derive(Debug, Clone, PartialEq)]
pub struct PrFigure {
    /// Caption over all panels.
    pub caption: String,
    /// The panels, left to right.
    pub panels: Vec<PrPanel>,
}

impl PrFigure {
    /// A reasonable pixel size for this many panels.
    pub fn size(&self) -> (u32, u32) {
        let n = self.panels.len().max(1) as u32;
        (420 * n, 460)
    }
}

impl Drawable for PrFigure {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(msg)?;
        let body = root
            .titled(&self.caption, (FAMILY, 20).into_font())
            .map_err(msg)?;
        let panels = body.split_evenly((1, self.panels.len().max(1)));
        for (area, panel) in panels.iter().zip(&self.panels) {
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, (FAMILY, 17))
                .margin(12)
                .x_label_area_size(38)
                .y_label_area_size(48)
                .build_cartesian_2d(0f64..1.0f64, 0f64..1.05f64)
                .map_err(msg)?;
            chart
                .configure_mesh()
                .x_desc("recall")
                .y_desc("precision")
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 14))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(msg)?;
            for (i, curve) in panel.curves.iter().enumerate() {
                let color = series_color(i);
                chart
                    .draw_series(LineSeries::new(curve.steps(), color.stroke_width(2)))
                    .map_err(msg)?
                    .label(curve.label.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
                    });
            }
            if !panel.curves.is_empty() {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::LowerLeft)
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(160, 160, 160))
                    .label_font((FAMILY, 13))
                    .draw()
                    .map_err(msg)?;
            }
        }
        Ok(())
    }
}
