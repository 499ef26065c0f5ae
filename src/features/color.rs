//! Colour features of a keypoint: RGB and HSI (ALGORITHMS.md §6.1–6.2).
//!
//! HSI is the Gonzalez & Woods form used by Tao & Zhou 2017 (seed 002): hue from the angle
//! `acos(½((r−g)+(r−b)) / √((r−g)² + (r−b)(g−b)))`, mirrored to 2π − θ when b > g and reported
//! normalised to [0, 1); saturation `1 − 3·min(r,g,b)/(r+g+b)`; intensity the channel mean.
//! Hue is undefined for greys (r = g = b) and black: it is then 0 and
//! [`Hsi::hue_defined`] is false, so a caller can mask it.
//!
//! The colour of a keypoint is its own ([`ColorSupport::Point`], the paper's choice) or the mean
//! over a neighbourhood ([`ColorSupport::Neighborhood`]), in which hue is averaged as an angle.

use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};
use rayon::prelude::*;
use std::f64::consts::PI;

/// Below this the hue denominator √((r−g)² + (r−b)(g−b)) counts as zero (a grey), §6.2.
pub const GREY_EPS: f64 = 1e-12;

/// Hue, saturation and intensity of one colour, each in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hsi {
    /// Hue angle / 2π, in [0, 1): 0 red, 1/3 green, 2/3 blue. 0 when undefined.
    pub h: f64,
    /// Saturation, clamped to [0, 1]; 0 for black.
    pub s: f64,
    /// Intensity (r + g + b) / 3.
    pub i: f64,
    /// False for greys and black, where the hue has no meaning (and `h` is set to 0).
    pub hue_defined: bool,
}

/// Converts an RGB colour with channels in [0, 1] to HSI (ALGORITHMS.md §6.2).
pub fn rgb_to_hsi(rgb: [f64; 3]) -> Hsi {
    let [r, g, b] = rgb;
    let sum = r + g + b;
    let i = sum / 3.0;
    if sum <= 0.0 {
        // Black: saturation and hue undefined.
        return Hsi {
            h: 0.0,
            s: 0.0,
            i,
            hue_defined: false,
        };
    }
    let s = (1.0 - 3.0 * r.min(g).min(b) / sum).clamp(0.0, 1.0);
    let num = 0.5 * ((r - g) + (r - b));
    let den = ((r - g) * (r - g) + (r - b) * (g - b)).max(0.0).sqrt();
    if den < GREY_EPS {
        return Hsi {
            h: 0.0,
            s,
            i,
            hue_defined: false,
        };
    }
    let theta = (num / den).clamp(-1.0, 1.0).acos();
    let hue = if b <= g { theta } else { 2.0 * PI - theta };
    let mut h = hue / (2.0 * PI);
    if h >= 1.0 {
        h = 0.0;
    }
    Hsi {
        h,
        s,
        i,
        hue_defined: true,
    }
}

/// Where a keypoint's colour comes from (ALGORITHMS.md §6.3).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ColorSupport {
    /// The keypoint's own colour (the paper's choice).
    #[default]
    Point,
    /// The mean over the keypoint's neighbourhood (the point itself included): mean RGB, mean S
    /// and I of the neighbours' HSI, and the circular mean of the defined neighbour hues (mean of
    /// cos and sin). Pass the FPFH search to average over the FPFH neighbourhood.
    Neighborhood(Search),
}

/// The colour features of one keypoint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KeypointColor {
    /// Mean (or own) RGB, each in [0, 1].
    pub rgb: [f64; 3],
    /// HSI; with a neighbourhood, S and I are means and H the circular mean.
    pub hsi: Hsi,
}

/// The mean colour of a set of rows (`rows` non-empty), as described for
/// [`ColorSupport::Neighborhood`].
pub fn mean_color(colors: &[[f64; 3]], rows: impl Iterator<Item = usize>) -> KeypointColor {
    let mut rgb = [0.0; 3];
    let (mut s, mut i, mut cs, mut sn) = (0.0, 0.0, 0.0, 0.0);
    let (mut n, mut n_hue) = (0usize, 0usize);
    for r in rows {
        let c = colors[r];
        for k in 0..3 {
            rgb[k] += c[k];
        }
        let hsi = rgb_to_hsi(c);
        s += hsi.s;
        i += hsi.i;
        if hsi.hue_defined {
            let a = 2.0 * PI * hsi.h;
            cs += a.cos();
            sn += a.sin();
            n_hue += 1;
        }
        n += 1;
    }
    if n == 0 {
        return KeypointColor::default();
    }
    let nf = n as f64;
    let mut hsi = Hsi {
        h: 0.0,
        s: s / nf,
        i: i / nf,
        hue_defined: false,
    };
    if n_hue > 0 {
        let (mc, ms) = (cs / n_hue as f64, sn / n_hue as f64);
        if (mc * mc + ms * ms).sqrt() > GREY_EPS {
            let mut h = ms.atan2(mc) / (2.0 * PI);
            if h < 0.0 {
                h += 1.0;
            }
            if h >= 1.0 {
                h = 0.0;
            }
            hsi.h = h;
            hsi.hue_defined = true;
        }
    }
    KeypointColor {
        rgb: [rgb[0] / nf, rgb[1] / nf, rgb[2] / nf],
        hsi,
    }
}

/// Colour features of the `rows` of a cloud (positions, colours in [0, 1]) under `support`.
///
/// `index` must be built over `positions`; it is only searched in the neighbourhood mode.
/// Errors: mismatched lengths, a row out of range, a non-finite colour, an invalid search.
pub fn keypoint_colors(
    positions: &[[f64; 3]],
    colors: &[[f64; 3]],
    index: &NeighborIndex,
    rows: &[usize],
    support: ColorSupport,
) -> Result<Vec<KeypointColor>> {
    let n = positions.len();
    if colors.len() != n {
        return Err(Error::InvalidInput(format!(
            "colour features: {} colours for {} points",
            colors.len(),
            n
        )));
    }
    if let Some(&bad) = rows.iter().find(|&&r| r >= n) {
        return Err(Error::InvalidInput(format!(
            "colour features: row {bad} is out of range for a cloud of {n} points"
        )));
    }
    let check = |r: usize| -> Result<()> {
        let c = colors[r];
        if c.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(Error::InvalidInput(format!(
                "colour features: point {r} has a non-finite colour {c:?}"
            )))
        }
    };
    match support {
        ColorSupport::Point => rows
            .iter()
            .map(|&r| {
                check(r)?;
                let c = colors[r];
                Ok(KeypointColor {
                    rgb: c,
                    hsi: rgb_to_hsi(c),
                })
            })
            .collect(),
        ColorSupport::Neighborhood(search) => {
            if index.len() != n {
                return Err(Error::InvalidInput(format!(
                    "colour features: the neighbour index covers {} points but the cloud has {}",
                    index.len(),
                    n
                )));
            }
            let q: Vec<[f64; 3]> = rows.iter().map(|&r| positions[r]).collect();
            let nbs = index.neighborhoods(&q, search)?;
            for &j in &nbs.indices {
                check(j as usize)?;
            }
            Ok((0..rows.len())
                .into_par_iter()
                .map(|k| {
                    let nb = nbs.indices_of(k);
                    if nb.is_empty() {
                        // A non-finite keypoint position finds nobody: fall back to its own colour.
                        let c = colors[rows[k]];
                        KeypointColor {
                            rgb: c,
                            hsi: rgb_to_hsi(c),
                        }
                    } else {
                        mean_color(colors, nb.iter().map(|&j| j as usize))
                    }
                })
                .collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circular_hue_mean_wraps_through_red() {
        // Hues just below and just above red average to red, not to cyan.
        let colors = vec![[1.0, 0.0, 0.05], [1.0, 0.05, 0.0]];
        let m = mean_color(&colors, 0..2);
        assert!(m.hsi.hue_defined);
        assert!(m.hsi.h < 1e-9 || m.hsi.h > 1.0 - 1e-9, "{}", m.hsi.h);
    }
}
