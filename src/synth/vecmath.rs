//! Small 3-vector helpers and deterministic procedural noise used by the scene generator.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

pub use crate::vec3::*;

/// Distance from `p` to the segment `a`–`b`.
pub fn segment_distance(p: V3, a: V3, b: V3) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2 > 0.0 {
        (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    norm(sub(p, axpy(a, t, ab)))
}

/// A uniformly distributed unit vector.
pub fn random_unit(rng: &mut ChaCha8Rng) -> V3 {
    let z: f64 = rng.random_range(-1.0..1.0);
    let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let s = (1.0 - z * z).max(0.0).sqrt();
    [s * phi.cos(), s * phi.sin(), z]
}

/// A standard normal deviate.
pub fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(rand_distr::StandardNormal)
}

/// Hermite smoothstep of `x` between edges `a < b`.
#[inline]
pub fn smoothstep(a: f64, b: f64, x: f64) -> f64 {
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// A 64-bit mixing hash (SplitMix64 finaliser), for deriving sub-seeds and noise lattices.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A sub-seed for the `index`-th item of kind `tag` under `seed` (stable across versions).
pub fn sub_seed(seed: u64, tag: u64, index: u64) -> u64 {
    mix64(mix64(seed ^ mix64(tag)) ^ index.wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

#[inline]
fn lattice(seed: u64, x: i64, y: i64, z: i64) -> f64 {
    let h = mix64(
        seed ^ (x as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7)
            ^ (y as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (z as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
    );
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth 3-D value noise in [0, 1] with unit lattice spacing (deterministic in `seed`).
pub fn value_noise(seed: u64, p: V3) -> f64 {
    let fl = [p[0].floor(), p[1].floor(), p[2].floor()];
    let i = [fl[0] as i64, fl[1] as i64, fl[2] as i64];
    let f = [p[0] - fl[0], p[1] - fl[1], p[2] - fl[2]];
    let w = [
        f[0] * f[0] * (3.0 - 2.0 * f[0]),
        f[1] * f[1] * (3.0 - 2.0 * f[1]),
        f[2] * f[2] * (3.0 - 2.0 * f[2]),
    ];
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let wx = if dx == 1 { w[0] } else { 1.0 - w[0] };
                let wy = if dy == 1 { w[1] } else { 1.0 - w[1] };
                let wz = if dz == 1 { w[2] } else { 1.0 - w[2] };
                acc += wx * wy * wz * lattice(seed, i[0] + dx, i[1] + dy, i[2] + dz);
            }
        }
    }
    acc
}

/// Two octaves of [`value_noise`] at base frequency `freq` (cycles per metre), in [0, 1].
pub fn fbm(seed: u64, p: V3, freq: f64) -> f64 {
    0.65 * value_noise(seed, scale(p, freq))
        + 0.35 * value_noise(seed ^ 0x5555, scale(p, 2.7 * freq))
}
