//! R−G colour thresholding of red fruit (seed 001, Mai et al. 2015; ALGORITHMS.md §3.3).
//!
//! Per point, `d = R − G` on u8 values (a signed integer in [−255, 255]); a point is fruit iff
//! `d > T`. `T` is automatic by default: Otsu's threshold on the 511-bin histogram of `d`,
//! maximising the between-class variance ω0·ω1·(μ0 − μ1)² with class 0 = {d ≤ t}, smallest `t`
//! on ties. Seed 001 cites an automatic method we could not read; Otsu is our choice
//! ([UNVERIFIED]). A fixed threshold (default 30) is the fallback, and the chromaticity variant
//! `(R − G)/(R + G + B)` is available for illumination robustness (histogram of 511 bins over
//! [−1, 1], bin `round((c + 1)·255)`).

use super::{Segmentation, colors_u8};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// Which colour difference is thresholded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RgMeasure {
    /// `R − G` in u8 units (the paper's).
    Difference,
    /// `(R − G)/(R + G + B)`, quantised to 511 levels over [−1, 1] (black points give 0).
    Chromaticity,
}

/// How the threshold is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ThresholdMode {
    /// Otsu on the histogram of the measure.
    Otsu,
    /// A fixed threshold in the measure's units (u8 for `Difference`, [−1, 1] for
    /// `Chromaticity`).
    Fixed(f64),
}

/// Parameters of [`color_threshold`]. `Default`: R − G with Otsu.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColorThresholdParams {
    /// The measure thresholded.
    pub measure: RgMeasure,
    /// Otsu or a fixed threshold.
    pub mode: ThresholdMode,
}

impl Default for ColorThresholdParams {
    fn default() -> Self {
        ColorThresholdParams {
            measure: RgMeasure::Difference,
            mode: ThresholdMode::Otsu,
        }
    }
}

impl ColorThresholdParams {
    /// The fixed fallback of Appendix A: R − G > 30.
    pub fn fixed_default() -> Self {
        ColorThresholdParams {
            measure: RgMeasure::Difference,
            mode: ThresholdMode::Fixed(30.0),
        }
    }
}

/// Result of [`color_threshold`].
#[derive(Debug, Clone, PartialEq)]
pub struct ColorThresholdResult {
    /// The threshold used, in the measure's units (fruit iff measure > threshold).
    pub threshold: f64,
    /// Per point: fruit or not.
    pub mask: Vec<bool>,
    /// The fruit points, ascending.
    pub fruit: Vec<usize>,
    /// The same as a one-segment [`Segmentation`] (fruit = segment 0, rest −1).
    pub segmentation: Segmentation,
}

/// Otsu's threshold on a histogram: the bin `t` maximising ω0·ω1·(μ0 − μ1)² where class 0 is
/// bins `0..=t` (bin centres are the bin indices). Ties take the smallest `t`. Returns `None`
/// when the histogram is empty or holds a single occupied bin.
pub fn otsu(hist: &[u64]) -> Option<usize> {
    let total: u64 = hist.iter().sum();
    if total == 0 || hist.iter().filter(|&&h| h > 0).count() < 2 {
        return None;
    }
    let total_f = total as f64;
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &h)| i as f64 * h as f64)
        .sum();
    let (mut w0, mut s0) = (0u64, 0f64);
    let mut best: Option<(f64, usize)> = None;
    for (t, &h) in hist.iter().enumerate() {
        w0 += h;
        s0 += t as f64 * h as f64;
        let w1 = total - w0;
        if w0 == 0 || w1 == 0 {
            continue;
        }
        let (p0, p1) = (w0 as f64 / total_f, w1 as f64 / total_f);
        let (m0, m1) = (s0 / w0 as f64, (sum_all - s0) / w1 as f64);
        let var = p0 * p1 * (m0 - m1) * (m0 - m1);
        if best.is_none_or(|(b, _)| var > b) {
            best = Some((var, t));
        }
    }
    best.map(|(_, t)| t)
}

/// The measure of one u8 colour as a histogram bin in `0..511`.
fn bin(measure: RgMeasure, c: [u8; 3]) -> usize {
    match measure {
        RgMeasure::Difference => (i32::from(c[0]) - i32::from(c[1]) + 255) as usize,
        RgMeasure::Chromaticity => {
            let s = u32::from(c[0]) + u32::from(c[1]) + u32::from(c[2]);
            let v = if s == 0 {
                0.0
            } else {
                (f64::from(c[0]) - f64::from(c[1])) / f64::from(s)
            };
            (((v + 1.0) * 255.0).round() as usize).min(510)
        }
    }
}

/// Bin index → measure value.
fn bin_value(measure: RgMeasure, b: usize) -> f64 {
    match measure {
        RgMeasure::Difference => b as f64 - 255.0,
        RgMeasure::Chromaticity => b as f64 / 255.0 - 1.0,
    }
}

/// Thresholds a coloured cloud's R − G (or chromaticity) into fruit / not fruit.
///
/// With Otsu on a histogram holding a single value (a uniform cloud) there is no split; the
/// fixed fallback of 30 (or 30/255 in chromaticity) is used instead. Errors when the cloud has
/// no colours or a fixed threshold is NaN.
pub fn color_threshold(
    cloud: &PointCloud,
    params: &ColorThresholdParams,
) -> Result<ColorThresholdResult> {
    let rgb = colors_u8(cloud, "R−G thresholding")?;
    let bins: Vec<usize> = rgb.iter().map(|&c| bin(params.measure, c)).collect();
    let threshold = match params.mode {
        ThresholdMode::Fixed(t) => {
            if t.is_nan() {
                return Err(Error::InvalidParameter("R−G threshold is NaN".into()));
            }
            t
        }
        ThresholdMode::Otsu => {
            let mut hist = vec![0u64; 511];
            for &b in &bins {
                hist[b] += 1;
            }
            match otsu(&hist) {
                Some(t) => bin_value(params.measure, t),
                None => match params.measure {
                    RgMeasure::Difference => 30.0,
                    RgMeasure::Chromaticity => 30.0 / 255.0,
                },
            }
        }
    };
    let mask: Vec<bool> = bins
        .iter()
        .map(|&b| bin_value(params.measure, b) > threshold)
        .collect();
    let fruit: Vec<usize> = (0..mask.len()).filter(|&i| mask[i]).collect();
    let segmentation = if fruit.is_empty() {
        Segmentation {
            labels: vec![-1; mask.len()],
            clusters: Vec::new(),
        }
    } else {
        Segmentation {
            labels: mask.iter().map(|&m| if m { 0 } else { -1 }).collect(),
            clusters: vec![fruit.clone()],
        }
    };
    Ok(ColorThresholdResult {
        threshold,
        mask,
        fruit,
        segmentation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_falls_between_two_modes() {
        // Two modes at bins 100 and 300 with some spread: T in (100, 300).
        let mut h = vec![0u64; 511];
        for d in -5i32..=5 {
            h[(100 + d) as usize] += 50 - u64::from(d.unsigned_abs()) * 5;
            h[(300 + d) as usize] += 30 - u64::from(d.unsigned_abs()) * 3;
        }
        let t = otsu(&h).unwrap();
        assert!((105..295).contains(&t), "t = {t}");
        // Exactly two occupied bins: any t between them separates perfectly; ties → smallest.
        let mut h = vec![0u64; 10];
        h[2] = 5;
        h[7] = 5;
        assert_eq!(otsu(&h), Some(2));
        assert_eq!(otsu(&[0, 4, 0]), None);
        assert_eq!(otsu(&[]), None);
    }

    #[test]
    fn red_and_green_points_are_separated_exactly() {
        let cols: Vec<[u8; 3]> = (0..200)
            .map(|i| {
                let j = (i % 7) as u8;
                if i % 3 == 0 {
                    [180 + j, 40 + j, 30]
                } else {
                    [60 + j, 120 + j, 40]
                }
            })
            .collect();
        let c = PointCloud::from_rgb8(vec![[0.0; 3]; 200], &cols);
        let r = color_threshold(&c, &Default::default()).unwrap();
        let want: Vec<usize> = (0..200).filter(|i| i % 3 == 0).collect();
        assert_eq!(r.fruit, want);
        assert!(r.threshold >= -60.0 && r.threshold < 140.0);
        let r = color_threshold(
            &c,
            &ColorThresholdParams {
                measure: RgMeasure::Chromaticity,
                mode: ThresholdMode::Otsu,
            },
        )
        .unwrap();
        assert_eq!(r.fruit, want);
        let r = color_threshold(&c, &ColorThresholdParams::fixed_default()).unwrap();
        assert_eq!(r.threshold, 30.0);
        assert_eq!(r.fruit, want);
    }
}
