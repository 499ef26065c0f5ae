//! Ensemble of Shape Functions (Wohlkinger & Vincze 2011): one 640-bin descriptor per segment,
//! as PCL's `ESFEstimation` (ALGORITHMS.md §7.4), with a seeded random stream instead of PCL's
//! `rand()` seeded by the clock.
//!
//! The segment is demeaned and scaled so that its farthest point lies at 32, voxelised into a
//! 64³ occupancy grid (every point marks the 3×3×3 block around its voxel), and 20000 random
//! point triplets are drawn. Each triplet gives three D2 distances classified by a 3-D Bresenham
//! walk through the grid as IN, OUT or MIXED (plus the in-ratio of MIXED lines), one D3 (the
//! square root of the triangle area) classified the same way, and three A3 angles weighted by
//! the length of the opposite edge. Output order (64 bins each): A3 in | A3 out | A3 mix |
//! D3 in | D3 out | D3 mix | D2 in | D2 out | D2 mix | D2 ratio, with PCL's block weights, then
//! divided by the total so the vector sums to 1.
//!
//! PCL computes in f32; this is f64, so the peer comparison is statistical (different random
//! triplets in any case).

use crate::error::{Error, Result};
use crate::vec3::{dot, norm, sub};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Bins per ESF histogram.
pub const ESF_BINS: usize = 64;
/// Length of an ESF descriptor: 10 histograms × 64 bins.
pub const ESF_DIM: usize = 10 * ESF_BINS;
/// Grid size and half-size (PCL GRIDSIZE, GRIDSIZE_H).
const GRID: usize = 64;
const GRID_H: f64 = 32.0;

/// Parameters of [`esf`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct EsfParams {
    /// Number of accepted triplets (PCL: 20000).
    pub samples: usize,
    /// Seed of the triplet stream (ChaCha8).
    pub seed: u64,
}

impl Default for EsfParams {
    fn default() -> Self {
        EsfParams {
            samples: 20_000,
            seed: 0,
        }
    }
}

/// Voxel coordinate of a scaled value (PCL's asymmetric rule: floor + 32 below 0, ceil + 31
/// from 0).
#[inline]
fn voxel(x: f64) -> i32 {
    if x < 0.0 {
        x.floor() as i32 + GRID_H as i32
    } else {
        x.ceil() as i32 + GRID_H as i32 - 1
    }
}

struct Grid {
    occ: Vec<bool>,
}

impl Grid {
    fn new(pts: &[[f64; 3]]) -> Self {
        let mut occ = vec![false; GRID * GRID * GRID];
        for p in pts {
            let v = [voxel(p[0]), voxel(p[1]), voxel(p[2])];
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let (x, y, z) = (v[0] + dx, v[1] + dy, v[2] + dz);
                        let g = GRID as i32;
                        if (0..g).contains(&x) && (0..g).contains(&y) && (0..g).contains(&z) {
                            occ[(x as usize * GRID + y as usize) * GRID + z as usize] = true;
                        }
                    }
                }
            }
        }
        Grid { occ }
    }

    /// Occupancy; voxels outside the grid count as empty (PCL indexes out of bounds there, which
    /// cannot happen for points scaled into [−32, 32]).
    #[inline]
    fn get(&self, v: [i32; 3]) -> bool {
        let g = GRID as i32;
        if v.iter().all(|c| (0..g).contains(c)) {
            self.occ[(v[0] as usize * GRID + v[1] as usize) * GRID + v[2] as usize]
        } else {
            false
        }
    }

    /// PCL `lci`: a 3-D Bresenham walk from `s` towards `t`. Returns (class, ratio, voxel_in,
    /// voxel_count): class 0 IN, 1 OUT, 2 MIXED (with ratio = in / count).
    fn line(&self, s: [i32; 3], t: [i32; 3]) -> (u8, f64, i32, i32) {
        let d = [t[0] - s[0], t[1] - s[1], t[2] - s[2]];
        let inc = d.map(|v| if v < 0 { -1 } else { 1 });
        let len = d.map(i32::abs);
        let d2 = len.map(|v| 2 * v);
        let mut act = s;
        let mut count = 0;
        let mut inside = 0;
        // The major axis, then the two others in PCL's order.
        let (major, o1, o2) = if len[0] >= len[1] && len[0] >= len[2] {
            (0, 1, 2)
        } else if len[1] >= len[0] && len[1] >= len[2] {
            (1, 0, 2)
        } else {
            (2, 1, 0)
        };
        let l = len[major];
        let mut e1 = d2[o1] - l;
        let mut e2 = d2[o2] - l;
        for _ in 1..l {
            count += 1;
            inside += i32::from(self.get(act));
            if e1 > 0 {
                act[o1] += inc[o1];
                e1 -= d2[major];
            }
            if e2 > 0 {
                act[o2] += inc[o2];
                e2 -= d2[major];
            }
            e1 += d2[o1];
            e2 += d2[o2];
            act[major] += inc[major];
        }
        count += 1;
        inside += i32::from(self.get(act));
        if inside >= count - 1 {
            (0, 0.0, inside, count)
        } else if inside <= 7 {
            (1, 0.0, inside, count)
        } else {
            (2, f64::from(inside) / f64::from(count), inside, count)
        }
    }
}

#[inline]
fn unit(v: [f64; 3]) -> [f64; 3] {
    let l = norm(v);
    [v[0] / l, v[1] / l, v[2] / l]
}

/// Index of `round(x·63)` in 0..64, or `None` outside.
#[inline]
fn round_bin(x: f64) -> Option<usize> {
    let b = (x * (ESF_BINS - 1) as f64).round();
    (0.0..ESF_BINS as f64).contains(&b).then_some(b as usize)
}

/// The ESF of the points `rows` of `positions` (ALGORITHMS.md §7.4).
///
/// Errors when a row is out of range or not finite, when there are fewer than 3 distinct
/// points, or when 100 × `samples` draws do not yield `samples` valid triangles (collinear or
/// nearly coincident data).
pub fn esf(positions: &[[f64; 3]], rows: &[usize], params: &EsfParams) -> Result<Vec<f64>> {
    let n_all = positions.len();
    if params.samples == 0 {
        return Err(Error::InvalidParameter("ESF: samples must be >= 1".into()));
    }
    let mut pts = Vec::with_capacity(rows.len());
    for &r in rows {
        let p = *positions.get(r).ok_or_else(|| {
            Error::InvalidInput(format!(
                "ESF: segment row {r} is out of range for a cloud of {n_all} points"
            ))
        })?;
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "ESF: segment point {r} has a non-finite position {p:?}"
            )));
        }
        pts.push(p);
    }
    let n = pts.len();
    if n < 3 {
        return Err(Error::InvalidInput(format!(
            "ESF needs at least 3 points in a segment, got {n}"
        )));
    }
    // Demean and scale so the farthest point is at GRID_H.
    let mut c = [0.0; 3];
    for p in &pts {
        for a in 0..3 {
            c[a] += p[a];
        }
    }
    c = c.map(|v| v / n as f64);
    for p in pts.iter_mut() {
        *p = sub(*p, c);
    }
    let max_d = pts.iter().map(|p| norm(*p)).fold(0.0f64, f64::max);
    if max_d <= 0.0 {
        return Err(Error::InvalidInput(
            "ESF: every point of the segment coincides".into(),
        ));
    }
    let scale = GRID_H / max_d;
    for p in pts.iter_mut() {
        *p = p.map(|v| v * scale);
    }
    let grid = Grid::new(&pts);
    let vox: Vec<[i32; 3]> = pts
        .iter()
        .map(|p| [voxel(p[0]), voxel(p[1]), voxel(p[2])])
        .collect();

    let s_n = params.samples;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut d2v = Vec::with_capacity(3 * s_n);
    let mut wt_d2 = Vec::with_capacity(3 * s_n);
    let mut d3v = Vec::with_capacity(s_n);
    let mut wt_d3 = Vec::with_capacity(s_n);
    let mut h_ratio = [0.0; ESF_BINS];
    let mut a3 = [[0.0; ESF_BINS]; 3]; // in, out, mix
    let pih = std::f64::consts::FRAC_PI_2;
    let max_draws = s_n.saturating_mul(100);
    let mut draws = 0usize;
    while d3v.len() < s_n {
        draws += 1;
        if draws > max_draws {
            return Err(Error::InvalidInput(format!(
                "ESF: only {} of {s_n} valid triangles in {max_draws} draws (collinear or \
                 degenerate segment of {n} points)",
                d3v.len()
            )));
        }
        let i1 = rng.random_range(0..n);
        let i2 = rng.random_range(0..n);
        let i3 = rng.random_range(0..n);
        if i1 == i2 || i1 == i3 || i2 == i3 {
            continue;
        }
        let (p1, p2, p3) = (pts[i1], pts[i2], pts[i3]);
        let v21 = sub(p2, p1);
        let v31 = sub(p3, p1);
        let v23 = sub(p2, p3);
        let (a, b, cc) = (norm(v21), norm(v31), norm(v23));
        let s = (a + b + cc) * 0.5;
        let heron = s * (s - a) * (s - b) * (s - cc);
        if heron <= 0.001 {
            continue;
        }
        let (u21, u31, u23) = (unit(v21), unit(v31), unit(v23));
        let angle = |x: f64| ((x.abs().min(1.0)).acos() / pih * (ESF_BINS - 1) as f64).round();
        let th = [
            angle(dot(u21, u31)),
            angle(dot(u23, u31)),
            angle(dot(u23, u21)),
        ];
        if th.iter().any(|&t| !(0.0..ESF_BINS as f64).contains(&t)) {
            continue;
        }
        let th = th.map(|t| t as usize);
        d2v.push(a);
        d2v.push(b);
        d2v.push(cc);
        let mut vsum = 0;
        let mut psum = 0;
        let mut pc = [0; 3];
        for (k, (s_, t_)) in [(i1, i2), (i1, i3), (i2, i3)].into_iter().enumerate() {
            let (class, ratio, inside, count) = grid.line(vox[s_], vox[t_]);
            wt_d2.push(class);
            if class == 2 {
                h_ratio[round_bin(ratio).unwrap_or(ESF_BINS - 1)] += 1.0;
            }
            vsum += inside;
            psum += count;
            pc[k] = count;
        }
        d3v.push(heron.sqrt().sqrt());
        // PCL pairs th1 with edge 2–3, th2 with edge 1–2, th3 with edge 1–3.
        let w = [pc[2], pc[0], pc[1]].map(|p| f64::from(p) / 32.0);
        let (cls, wd3) = if vsum <= 21 {
            (1, 0.0)
        } else if psum - vsum < 4 {
            (0, 1.0)
        } else {
            (2, f64::from(vsum) / f64::from(psum))
        };
        for k in 0..3 {
            a3[cls][th[k]] += w[k];
        }
        wt_d3.push(wd3);
    }

    let maxd2 = d2v.iter().copied().fold(0.0f64, f64::max);
    let maxd3 = d3v.iter().copied().fold(0.0f64, f64::max);
    let mut d3h = [[0.0; ESF_BINS]; 3]; // in, out, mix
    for (&d, &w) in d3v.iter().zip(&wt_d3) {
        let cls = if w >= 0.999 {
            0
        } else if w <= 0.001 {
            1
        } else {
            2
        };
        if let Some(b) = round_bin(d / maxd3) {
            d3h[cls][b] += 1.0;
        }
    }
    let mut d2h = [[0.0; ESF_BINS]; 3]; // in, out, mix
    for (&d, &cls) in d2v.iter().zip(&wt_d2) {
        if let Some(b) = round_bin(d / maxd2) {
            d2h[cls as usize][b] += 1.0;
        }
    }

    let blocks: [(&[f64; ESF_BINS], f64); 10] = [
        (&a3[0], 0.5),
        (&a3[1], 0.5),
        (&a3[2], 0.5),
        (&d3h[0], 0.5),
        (&d3h[1], 0.5),
        (&d3h[2], 1.0),
        (&d2h[0], 0.5),
        (&d2h[1], 2.0),
        (&d2h[2], 2.0),
        (&h_ratio, 1.0),
    ];
    let mut hist = Vec::with_capacity(ESF_DIM);
    for (h, w) in blocks {
        hist.extend(h.iter().map(|v| v * w));
    }
    let sum: f64 = hist.iter().sum();
    if sum > 0.0 {
        hist.iter_mut().for_each(|v| *v /= sum);
    }
    Ok(hist)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_rule_is_pcls() {
        assert_eq!(voxel(-32.0), 0);
        assert_eq!(voxel(-0.5), 31);
        assert_eq!(voxel(0.0), 31);
        assert_eq!(voxel(0.5), 32);
        assert_eq!(voxel(32.0), 63);
    }

    #[test]
    fn a_straight_line_through_occupied_voxels_is_in() {
        let pts: Vec<[f64; 3]> = (0..20).map(|i| [i as f64 - 10.0, 0.0, 0.0]).collect();
        let g = Grid::new(&pts);
        let (class, _, inside, count) = g.line([22, 31, 31], [41, 31, 31]);
        assert_eq!(count, 19);
        assert_eq!(inside, 19);
        assert_eq!(class, 0);
        // A line far from the points is OUT.
        let (class, _, inside, _) = g.line([0, 0, 0], [0, 40, 0]);
        assert_eq!((class, inside), (1, 0));
    }
}
