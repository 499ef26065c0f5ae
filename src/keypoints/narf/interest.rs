//! The NARF interest image (ALGORITHMS.md §4.1.3), PCL's complete variant.
//!
//! For pixel p, a region grows over 8-connected valid, non-veil, non-shadow pixels q that are
//! within the search radius r = support/2 of p in 3-D or at most 2 pixels away. Every q with a
//! surface-change score s ≥ min_surface_change_score adds
//! neg_q = (1 − ½·s·max(1 − f/o, 0))² and pos_q = s (pixel distance < 2) or s·(1 − f), with
//! f = ‖q − p‖/r, to an 18-cell histogram over the angle of q's direction in p's view frame.
//! I(p) = min neg · sqrt(max h1·h2·δ(c1, c2)).
//!
//! **Exact pruning.** Only values ≥ min_interest_value t matter (smaller ones are never
//! keypoints and cannot suppress one). Since neg ≤ 1 and h ≤ 1, I ≥ t needs two cells with
//! h ≥ t², i.e. surface changes with pos ≥ t², which lie within (1 − t²)·r of p in 3-D or in
//! its 3 × 3 window. The histogram over those "strong" pixels alone, without the connectivity
//! test, bounds I from above; pixels whose bound is below t get 0 without growing a region.

use super::NarfParams;
use super::border::Borders;
use super::range_image::RangeImage;
use crate::search::{NeighborIndex, Search};
use rayon::prelude::*;

#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
fn normalize(a: [f32; 3]) -> [f32; 3] {
    let l = dot(a, a).sqrt();
    a.map(|c| c / l)
}

/// x and y axes of PCL's rotation to the viewer frame at point `p` (sensor at the origin).
#[inline]
fn view_axes(p: [f32; 3]) -> ([f32; 3], [f32; 3]) {
    let z = normalize(p);
    let x = normalize(cross([0.0, -1.0, 0.0], z));
    let y = normalize(cross(z, x));
    (x, y)
}

/// Histogram cell (0..18) of direction `d` in the frame (x, y) (PCL `nkdGetDirectionAngle`).
#[inline]
fn cell(x: [f32; 3], y: [f32; 3], d: [f32; 3]) -> usize {
    let (ux, uy) = (dot(x, d), dot(y, d));
    let l = (ux * ux + uy * uy).sqrt();
    let c = (ux / l).clamp(-1.0, 1.0);
    let two = 2.0 * c.acos();
    let wrapped = if two >= std::f32::consts::PI {
        two - 2.0 * std::f32::consts::PI
    } else {
        two
    };
    let angle = 0.5 * wrapped;
    let v = ((angle + std::f32::consts::FRAC_PI_2) / std::f32::consts::PI * 18.0).floor();
    if v.is_nan() {
        0
    } else {
        (v.max(0.0) as usize).min(17)
    }
}

/// sqrt(max over cell pairs of h1·h2·δ).
#[inline]
fn angle_change(hist: &[f32; 18]) -> f32 {
    let mut best = 0.0f32;
    for c1 in 0..17 {
        if hist[c1] == 0.0 {
            continue;
        }
        for c2 in c1 + 1..18 {
            if hist[c2] == 0.0 {
                continue;
            }
            let t = 2.0 * (c2 - c1) as f32 / 18.0;
            let delta = if t <= 1.0 { t } else { 2.0 - t };
            best = best.max(hist[c1] * hist[c2] * delta);
        }
    }
    best.sqrt()
}

struct Scratch {
    stamp: Vec<u32>,
    cur: u32,
    queue: Vec<u32>,
    near: Vec<(f64, u32)>,
}

/// Interest value of every pixel (0 where skipped, invalid, veil or shadow, or provably below
/// `min_interest_value`).
pub fn interest_image(img: &RangeImage, b: &Borders, p: &NarfParams) -> Vec<f32> {
    let n = img.len();
    let (w, h) = (img.width() as i32, img.height() as i32);
    let r = 0.5 * p.support_size;
    let r2 = r * r;
    let r_inv = 1.0 / r;
    let o = p.optimal_distance_to_high_surface_change;
    let min_sc = p.min_surface_change_score;
    let t = p.min_interest_value;
    // Strong pixels for the upper bound.
    let prune = t > 0.0;
    let strong_min = min_sc.max(t * t);
    let strong: Vec<u32> = (0..n as u32)
        .filter(|&i| b.scores[i as usize] >= strong_min && img.is_valid(i as usize))
        .collect();
    let strong_pos: Vec<[f64; 3]> = strong
        .iter()
        .map(|&i| img.point(i as usize).map(f64::from))
        .collect();
    let tree = if prune {
        NeighborIndex::new(&strong_pos).ok()
    } else {
        None
    };
    let bound_r = f64::from((1.0 - t * t).max(0.0) * r) * (1.0 + 1e-5) + 1e-9;
    let usable = |i: usize| img.is_valid(i) && !b.is_veil_or_shadow(i);

    (0..n)
        .into_par_iter()
        .with_min_len(512)
        .map_init(
            || Scratch {
                stamp: vec![0; n],
                cur: 0,
                queue: Vec::new(),
                near: Vec::new(),
            },
            |s, i| {
                if !usable(i) {
                    return 0.0;
                }
                let pt = img.point(i);
                let (x, y) = ((i as i32) % w, (i as i32) / w);
                let (ax, ay) = view_axes(pt);
                if let Some(tree) = &tree {
                    // Upper bound from strong pixels near p (3-D ball and 3×3 window).
                    let mut hist = [0.0f32; 18];
                    let q = pt.map(f64::from);
                    let mut buf = crate::search::NeighborBuf::new();
                    let _ = &mut s.near;
                    tree.search_into(&q, Search::Radius(bound_r), &mut buf);
                    for &k in &buf.indices {
                        let j = strong[k] as usize;
                        let sc = b.scores[j];
                        let (x2, y2) = ((j as i32) % w, (j as i32) / w);
                        let cheb = (x2 - x).abs().max((y2 - y).abs());
                        let pos = if cheb < 2 {
                            sc
                        } else {
                            let f = (dist2(pt, img.point(j))).sqrt() * r_inv;
                            sc * (1.0 - f)
                        };
                        let c = cell(ax, ay, b.directions[j]);
                        hist[c] = hist[c].max(pos);
                    }
                    for y2 in (y - 1).max(0)..=(y + 1).min(h - 1) {
                        for x2 in (x - 1).max(0)..=(x + 1).min(w - 1) {
                            let j = (y2 * w + x2) as usize;
                            let sc = b.scores[j];
                            if sc >= strong_min && img.is_valid(j) {
                                let c = cell(ax, ay, b.directions[j]);
                                hist[c] = hist[c].max(sc);
                            }
                        }
                    }
                    if angle_change(&hist) < t * (1.0 - 1e-5) {
                        return 0.0;
                    }
                }
                // Exact value: region growing as PCL.
                s.cur = s.cur.wrapping_add(1);
                if s.cur == 0 {
                    s.stamp.iter_mut().for_each(|v| *v = 0);
                    s.cur = 1;
                }
                let cur = s.cur;
                s.queue.clear();
                s.queue.push(i as u32);
                s.stamp[i] = cur;
                let mut hist = [0.0f32; 18];
                let mut neg = 1.0f32;
                let mut k = 0;
                while k < s.queue.len() {
                    let j = s.queue[k] as usize;
                    k += 1;
                    if !usable(j) {
                        continue;
                    }
                    let (x2, y2) = ((j as i32) % w, (j as i32) / w);
                    let cheb = (x2 - x).abs().max((y2 - y).abs());
                    let dd = dist2(pt, img.point(j));
                    if cheb > 2 && dd > r2 {
                        continue;
                    }
                    for y3 in (y2 - 1).max(0)..=(y2 + 1).min(h - 1) {
                        let row = y3 * w;
                        for x3 in (x2 - 1).max(0)..=(x2 + 1).min(w - 1) {
                            let m = (row + x3) as usize;
                            if s.stamp[m] != cur {
                                s.stamp[m] = cur;
                                s.queue.push(m as u32);
                            }
                        }
                    }
                    let sc = b.scores[j];
                    if sc < min_sc {
                        continue;
                    }
                    let f = dd.sqrt() * r_inv;
                    let neg_q = (1.0 - 0.5 * sc * (1.0 - f / o).max(0.0)).powi(2);
                    let pos = if cheb < 2 { sc } else { sc * (1.0 - f) };
                    let c = cell(ax, ay, b.directions[j]);
                    hist[c] = hist[c].max(pos);
                    neg = neg.min(neg_q);
                }
                neg * angle_change(&hist)
            },
        )
        .collect()
}

#[inline]
fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    x * x + y * y + z * z
}
