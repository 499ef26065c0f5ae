//! Apple leaves: curved elliptical blades with a drooping midrib and cupped sides, different upper
//! and lower colours, and some yellowing.

use super::vecmath::*;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Samples along the midrib (including base and tip) and across the blade.
const ALONG: usize = 7;
const ACROSS: usize = 3;

/// One leaf blade, in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Leaf {
    /// Where the blade starts (end of the petiole).
    pub base: V3,
    /// Unit midrib direction.
    pub tangent: V3,
    /// Unit normal of the upper side.
    pub normal: V3,
    /// Blade length (m), about 6–10 cm.
    pub length: f64,
    /// Blade width (m), about 3–5 cm.
    pub width: f64,
    /// Midrib droop: tip offset along −normal as a fraction of the length.
    pub droop: f64,
    /// Cupping: edge offset along +normal as a fraction of the half-width.
    pub cup: f64,
    /// Upper-side albedo.
    pub upper: V3,
    /// Lower-side albedo (paler, greyer: apple leaves are pubescent underneath).
    pub lower: V3,
}

impl Leaf {
    /// A random leaf at `base` with upper normal biased towards `light` (unit) by `bias`
    /// (0 = isotropic) and midrib roughly along `outward`.
    pub fn random(rng: &mut ChaCha8Rng, base: V3, outward: V3, light: V3, bias: f64) -> Leaf {
        let mut normal = normalize(axpy(random_unit(rng), bias, light));
        if dot(normal, light) < -0.2 {
            normal = scale(normal, -1.0);
        }
        let t0 = axpy(outward, 0.8, random_unit(rng));
        let t0 = sub(t0, scale(normal, dot(t0, normal)));
        let tangent = normalize(t0);
        let yellow = if rng.random::<f64>() < 0.12 {
            rng.random_range(0.3..1.0)
        } else {
            rng.random_range(0.0..0.12)
        };
        let jit = rng.random_range(0.85..1.12);
        let green_up = [0.16 * jit, 0.34 * jit, 0.09 * jit];
        let green_low = [0.36 * jit, 0.47 * jit, 0.30 * jit];
        let yellow_c = [0.62, 0.58, 0.18];
        Leaf {
            base,
            tangent,
            normal,
            length: rng.random_range(0.06..0.10),
            width: rng.random_range(0.03..0.05),
            droop: rng.random_range(0.05..0.25),
            cup: rng.random_range(-0.1..0.3),
            upper: lerp(green_up, yellow_c, yellow),
            lower: lerp(green_low, [0.66, 0.62, 0.32], yellow),
        }
    }

    /// The blade's centre (for spacing tests).
    pub fn centre(&self) -> V3 {
        axpy(self.base, 0.5 * self.length, self.tangent)
    }

    /// A triangulated blade: vertices, blade coordinates `(s, w)` ∈ [0,1]×[−1,1] per vertex,
    /// and faces. The upper side is the side `normal` points to.
    pub fn mesh(&self) -> (Vec<V3>, Vec<[f64; 2]>, Vec<[u32; 3]>) {
        let side = cross(self.normal, self.tangent);
        let mut v = Vec::with_capacity(ALONG * ACROSS);
        let mut uv = Vec::with_capacity(ALONG * ACROSS);
        for i in 0..ALONG {
            let s = i as f64 / (ALONG - 1) as f64;
            // Elliptical outline with a slightly pointed tip.
            let half = 0.5 * self.width * (PI * s.powf(0.85)).sin().max(0.0).powf(0.8);
            for j in 0..ACROSS {
                let w = -1.0 + 2.0 * j as f64 / (ACROSS - 1) as f64;
                let along = s * self.length;
                let drop = -self.droop * self.length * s * s;
                let cup = self.cup * half * w * w;
                let p = axpy(
                    axpy(axpy(self.base, along, self.tangent), w * half, side),
                    drop + cup,
                    self.normal,
                );
                v.push(p);
                uv.push([s, w]);
            }
        }
        let mut f = Vec::with_capacity(2 * (ALONG - 1) * (ACROSS - 1));
        for i in 0..ALONG - 1 {
            for j in 0..ACROSS - 1 {
                let a = (i * ACROSS + j) as u32;
                let b = a + 1;
                let c = a + ACROSS as u32;
                let d = c + 1;
                // Counter-clockwise seen from the upper side (normal = side × … is +normal).
                f.push([a, c, d]);
                f.push([a, d, b]);
            }
        }
        (v, uv, f)
    }

    /// Albedo of the blade at blade coordinates `(s, w)`, upper or lower side: a paler midrib and
    /// faint vein/texture noise.
    pub fn albedo(upper_side: V3, lower_side: V3, upper: bool, s: f64, w: f64, noise: f64) -> V3 {
        let base = if upper { upper_side } else { lower_side };
        let midrib = smoothstep(0.12, 0.0, w.abs()) * smoothstep(1.0, 0.6, s);
        let c = lerp(base, [0.55, 0.62, 0.35], 0.35 * midrib);
        let edge = smoothstep(0.75, 1.0, w.abs());
        let c = scale(c, 1.0 - 0.08 * edge);
        scale(c, 0.9 + 0.2 * noise)
    }
}
