//! Parametric Fuji apples: size distribution, shape (flattened poles, stalk cavity, calyx basin,
//! faint ribs) and colouring (red blush and streaks over yellow-green).
//!
//! The shape is a star-shaped surface `r(θ, φ)` around the centre, with θ measured from the stalk
//! end of the apple's axis and φ around it. Its **equatorial radius averages exactly the nominal
//! radius** (the ribs average out over φ), so the ground-truth radius is half the caliper
//! (equatorial) diameter, as in the real measurements.

use super::vecmath::*;
use crate::error::{Error, Result};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Default Fuji harvest diameter distribution, in metres.
///
/// Derived once from the caliper data of Bortolotti et al., *OpenAcces_RGBD_apple_dataset*
/// (`data_ground_truth/evaluation_ground_truth_data.csv`: 24 Fuji apples, the last measurement of
/// each in the final three dates 28/09–12/10/2022): mean 85.5 mm, sd 4.0 mm, min 76.5 mm,
/// max 93.5 mm (quartiles 82.7 / 86.3 / 87.2 mm). Only these summary numbers are in the source;
/// the data itself is read only when a path is given (see [`parse_apple_sizes`]).
pub const FUJI_DIAMETER: SizeDistribution = SizeDistribution::Normal {
    mean: 0.0855,
    sd: 0.0040,
    min: 0.0765,
    max: 0.0935,
};

/// Where apple diameters come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SizeDistribution {
    /// A normal distribution truncated to `[min, max]` (metres).
    Normal {
        /// Mean diameter.
        mean: f64,
        /// Standard deviation.
        sd: f64,
        /// Smallest diameter drawn.
        min: f64,
        /// Largest diameter drawn.
        max: f64,
    },
    /// Resample measured diameters (metres) uniformly.
    Empirical {
        /// Where the values came from (for the sidecar).
        source: String,
        /// The diameters.
        diameters: Vec<f64>,
    },
}

impl Default for SizeDistribution {
    fn default() -> Self {
        FUJI_DIAMETER
    }
}

impl SizeDistribution {
    /// Draws one diameter in metres.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> f64 {
        match self {
            SizeDistribution::Normal { mean, sd, min, max } => {
                for _ in 0..64 {
                    let d = mean + sd * gauss(rng);
                    if d >= *min && d <= *max {
                        return d;
                    }
                }
                mean.clamp(*min, *max)
            }
            SizeDistribution::Empirical { diameters, .. } => {
                if diameters.is_empty() {
                    return FUJI_DIAMETER.sample(rng);
                }
                diameters[rng.random_range(0..diameters.len())]
            }
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        match self {
            SizeDistribution::Normal { mean, sd, min, max } => {
                if !(*mean > 0.0 && *sd >= 0.0 && min <= max && *min > 0.0) {
                    return Err(Error::InvalidParameter(format!(
                        "apple size distribution: mean {mean}, sd {sd}, range [{min}, {max}]"
                    )));
                }
            }
            SizeDistribution::Empirical { diameters, source } => {
                if diameters.is_empty() || diameters.iter().any(|d| !(*d > 0.0 && *d < 0.3)) {
                    return Err(Error::InvalidParameter(format!(
                        "apple sizes from {source}: need positive diameters below 0.3 m"
                    )));
                }
            }
        }
        Ok(())
    }
}

/// Parses caliper diameters from the CSV layout of the apple-sizes data
/// (`ID,plant,<date>,<date>,…`, millimetres, empty or `NaN` where missing): for every row whose ID
/// is numeric (an apple, not a tennis ball), the last value among the final three date columns.
/// `source` names the file in errors.
pub fn parse_apple_sizes(source: &str, text: &str) -> Result<Vec<f64>> {
    let bad = |detail: String| Error::Malformed {
        path: source.into(),
        format: "CSV",
        detail,
    };
    let mut lines = text.lines();
    let header = lines.next().ok_or_else(|| bad("no header line".into()))?;
    let ncol = header.split(',').count();
    if ncol < 3 {
        return Err(bad(format!(
            "header has {ncol} columns, expected ID,plant,dates…"
        )));
    }
    let mut out = Vec::new();
    for (li, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let Some(id) = cells.first() else { continue };
        if id.is_empty() || id.parse::<i64>().is_err() {
            continue;
        }
        let first = ncol.saturating_sub(3).max(2);
        let mut last = None;
        for c in cells.iter().take(ncol).skip(first) {
            if c.is_empty() || c.eq_ignore_ascii_case("nan") {
                continue;
            }
            let v: f64 = c
                .parse()
                .map_err(|_| bad(format!("line {}: `{c}` is not a number", li + 2)))?;
            last = Some(v);
        }
        if let Some(mm) = last {
            out.push(mm / 1000.0);
        }
    }
    if out.is_empty() {
        return Err(bad("no apple diameters found".into()));
    }
    Ok(out)
}

/// One apple's shape and colouring, in the world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Apple {
    /// Centre (the point the shape is star-shaped around; the ground-truth centre).
    pub centre: V3,
    /// Nominal (mean equatorial) radius = half the caliper diameter.
    pub radius: f64,
    /// Unit axis pointing from the centre to the stalk cavity.
    pub axis: V3,
    /// Polar half-height as a fraction of the radius (< 1: flattened poles).
    pub flatten: f64,
    /// Depth of the stalk cavity as a fraction of the radius.
    pub cavity_depth: f64,
    /// Angular half-width of the cavity (radians).
    pub cavity_width: f64,
    /// Depth of the calyx basin as a fraction of the radius.
    pub calyx_depth: f64,
    /// Amplitude of the five faint ribs as a fraction of the radius.
    pub rib: f64,
    /// Phase of the ribs.
    pub rib_phase: f64,
    /// Conical taper (wider at the stalk end), fraction of the radius.
    pub taper: f64,
    /// Unit direction of the red blush (the side that faced the sun while growing).
    pub blush_dir: V3,
    /// Blush coverage in [0, 1].
    pub blush: f64,
    /// Per-apple noise seed.
    pub noise_seed: u64,
}

impl Apple {
    /// A random Fuji apple of the given diameter at `centre`, hanging with its stalk along
    /// `axis` (roughly up), blushing towards `sun_side`.
    pub fn random(
        rng: &mut ChaCha8Rng,
        centre: V3,
        diameter: f64,
        axis: V3,
        sun_side: V3,
    ) -> Apple {
        let blush_dir = normalize(axpy(sun_side, 0.6, random_unit(rng)));
        Apple {
            centre,
            radius: diameter / 2.0,
            axis: normalize(axis),
            flatten: rng.random_range(0.84..0.94),
            cavity_depth: rng.random_range(0.14..0.22),
            cavity_width: rng.random_range(0.32..0.45),
            calyx_depth: rng.random_range(0.06..0.11),
            rib: rng.random_range(0.006..0.02),
            rib_phase: rng.random_range(0.0..TAU),
            taper: rng.random_range(0.0..0.05),
            blush_dir,
            blush: rng.random_range(0.45..0.95),
            noise_seed: rng.random(),
        }
    }

    fn frame(&self) -> (V3, V3) {
        basis(self.axis)
    }

    /// Surface radius along polar angle `theta` (from the stalk end) and azimuth `phi`.
    pub fn radius_at(&self, theta: f64, phi: f64) -> f64 {
        let r = self.radius;
        let (s, c) = theta.sin_cos();
        let b = self.flatten * r;
        let ell = 1.0 / ((s * s) / (r * r) + (c * c) / (b * b)).sqrt();
        let cavity = self.cavity_depth * r * (-(theta / self.cavity_width).powi(2)).exp();
        let calyx = self.calyx_depth * r * (-((PI - theta) / 0.35).powi(2)).exp();
        let rib = self.rib * r * (5.0 * phi + self.rib_phase).sin() * s * s;
        let taper = self.taper * r * c * s;
        ell - cavity - calyx + rib + taper
    }

    /// Signed radial distance of `p` from the surface (positive outside): `‖p − c‖ − r(θ, φ)`.
    /// Close to the true distance away from the cavity (the surface is nearly normal to the
    /// radial direction there); used by tests to check that apple points lie on their apple.
    pub fn radial_offset(&self, p: V3) -> f64 {
        let (theta, phi, d) = self.polar(p);
        d - self.radius_at(theta, phi)
    }

    /// `(θ, φ, distance)` of `p` in the apple's polar frame.
    pub fn polar(&self, p: V3) -> (f64, f64, f64) {
        let (e1, e2) = self.frame();
        let l = sub(p, self.centre);
        let d = norm(l);
        if d < 1e-12 {
            return (0.0, 0.0, 0.0);
        }
        let theta = (dot(l, self.axis) / d).clamp(-1.0, 1.0).acos();
        let phi = dot(l, e2).atan2(dot(l, e1));
        (theta, phi, d)
    }

    /// Bounding radius of the shape (for culling).
    pub fn bounding_radius(&self) -> f64 {
        self.radius * (1.0 + self.rib + self.taper + 0.01)
    }

    /// A closed triangle mesh of the surface: `rings` latitude rings × `segments` around.
    /// Returns vertices and faces (counter-clockwise seen from outside).
    pub fn mesh(&self, rings: usize, segments: usize) -> (Vec<V3>, Vec<[u32; 3]>) {
        let (e1, e2) = self.frame();
        let point = |theta: f64, phi: f64| {
            let r = self.radius_at(theta, phi);
            let (s, c) = theta.sin_cos();
            let dir = add(
                scale(self.axis, c),
                add(scale(e1, s * phi.cos()), scale(e2, s * phi.sin())),
            );
            axpy(self.centre, r, dir)
        };
        let mut v = vec![point(0.0, 0.0)];
        for i in 1..rings {
            let theta = PI * i as f64 / rings as f64;
            for j in 0..segments {
                v.push(point(theta, TAU * j as f64 / segments as f64));
            }
        }
        v.push(point(PI, 0.0));
        let mut f = Vec::new();
        let ring = |i: usize, j: usize| (1 + (i - 1) * segments + j % segments) as u32;
        for j in 0..segments {
            f.push([0, ring(1, j), ring(1, j + 1)]);
        }
        for i in 1..rings - 1 {
            for j in 0..segments {
                let (a, b, c, d) = (
                    ring(i, j),
                    ring(i, j + 1),
                    ring(i + 1, j),
                    ring(i + 1, j + 1),
                );
                f.push([a, d, b]);
                f.push([a, c, d]);
            }
        }
        let last = (v.len() - 1) as u32;
        for j in 0..segments {
            f.push([last, ring(rings - 1, j + 1), ring(rings - 1, j)]);
        }
        (v, f)
    }

    /// Fuji colouring (albedo in [0, 1]) at surface point `p`.
    pub fn albedo(&self, p: V3) -> V3 {
        let (theta, _, _) = self.polar(p);
        let n = normalize(sub(p, self.centre));
        let ground = [0.80, 0.76, 0.36];
        let x = dot(n, self.blush_dir);
        // Coverage 1 → red everywhere; 0.5 → red over the sun-facing half.
        let edge = 1.0 - 2.0 * self.blush;
        let b = smoothstep(edge - 0.45, edge + 0.45, x);
        // Streaks run along the meridians: noise stretched along the axis, so that stripes of
        // irregular width converge at the poles.
        let l = sub(p, self.centre);
        let along = dot(l, self.axis);
        let perp = sub(l, scale(self.axis, along));
        let q = add(scale(perp, 260.0), scale(self.axis, along * 18.0));
        let st = value_noise(self.noise_seed, q) * 0.7
            + 0.3 * value_noise(self.noise_seed ^ 9, scale(q, 2.3));
        let streak = smoothstep(0.35, 0.75, st);
        let mottle = fbm(self.noise_seed ^ 0xA5, p, 45.0);
        let light_red = [0.80, 0.30, 0.20];
        let dark_red = [0.55, 0.08, 0.09];
        let red = lerp(
            light_red,
            dark_red,
            (0.6 * b + 0.3 * streak + 0.2 * mottle).clamp(0.0, 1.0),
        );
        // Solid blush on the sun side, streaks reaching beyond it over the ground colour.
        let amount = (b * (0.75 + 0.25 * streak)
            + (1.0 - b) * 0.8 * streak * (0.3 + 0.7 * self.blush))
            .clamp(0.0, 1.0);
        let mut c = lerp(ground, red, amount);
        // Russet green-brown in the stalk cavity, slightly darker calyx.
        let cav = smoothstep(0.45, 0.15, theta);
        c = lerp(c, [0.42, 0.42, 0.20], 0.7 * cav);
        let calyx = smoothstep(PI - 0.3, PI - 0.05, theta);
        c = lerp(c, [0.35, 0.30, 0.18], 0.6 * calyx);
        // Lenticels: small pale dots.
        let dots = value_noise(self.noise_seed ^ 0x77, scale(p, 600.0));
        if dots > 0.86 {
            c = lerp(c, [0.85, 0.80, 0.55], 0.5);
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Property: the mean equatorial radius equals the nominal radius (ribs cancel over φ).
    #[test]
    fn equatorial_radius_is_nominal() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = Apple::random(&mut rng, [0.0; 3], 0.085, [0.1, 0.0, 1.0], [1.0, 0.0, 0.0]);
        let n = 3600;
        let mean: f64 = (0..n)
            .map(|j| a.radius_at(PI / 2.0, TAU * j as f64 / n as f64))
            .sum::<f64>()
            / n as f64;
        assert!(
            (mean - 0.0425).abs() < 1e-6,
            "mean equatorial radius {mean}"
        );
        assert!(
            a.radius_at(0.0, 0.0) < 0.0425 * 0.9,
            "stalk end must be flattened"
        );
    }

    /// Oracle: the CSV layout of the caliper data (last of the final three columns).
    #[test]
    fn parses_caliper_csv() {
        let text = "ID,plant,a,b,c,d\n1,1,40,,80.5,\nTB1,1,60,60,60,60\n2,,41,42,NaN,83\n";
        let d = parse_apple_sizes("x.csv", text).unwrap();
        assert_eq!(d, vec![0.0805, 0.083]);
        assert!(parse_apple_sizes("x.csv", "ID,plant,a\n").is_err());
    }
}
