//! The NARF interest image (ALGORITHMS.md §4.1.3) in two variants ([`InterestMode`]).
//!
//! For pixel p, PCL grows a region over 8-connected valid, non-veil, non-shadow pixels q that
//! are within the search radius r = support/2 of p in 3-D or at most 2 pixels away. Every q
//! with a surface-change score s ≥ min_surface_change_score adds
//! neg_q = (1 − ½·s·max(1 − f/o, 0))² and pos_q = s (pixel distance < 2) or s·(1 − f), with
//! f = ‖q − p‖/r, to an 18-cell histogram over the angle of q's direction in p's view frame.
//! I(p) = min neg · sqrt(max h1·h2·δ(c1, c2)).
//!
//! **Complete** ([`InterestMode::Complete`]) is PCL's `calculateCompleteInterestImage`, region
//! growing included. Its cost is the region's area per pixel, O(W·H·(r/pixel)²): about 20 s
//! on the 640 × 480 oracle at support 0.2 m. Exact pruning: only values ≥ min_interest_value
//! t matter (smaller ones are never keypoints and cannot suppress one). Since neg ≤ 1 and
//! h ≤ 1, I ≥ t needs two cells with h ≥ t², i.e. surface changes with pos ≥ t², which lie
//! within (1 − t²)·r of p in 3-D or in its 3 × 3 window; the histogram over those alone,
//! without the connectivity test, bounds I from above.
//!
//! **Ball** ([`InterestMode::Ball`], the default) drops the connectivity test: every usable q
//! with s ≥ min_surface_change_score within r of p in 3-D, or in p's 3 × 3 window, counts
//! (q at pixel distance 2 beyond r cannot change the value, since pos ≤ 0 and neg_q = 1
//! there). PCL's own default, `calculateSparseInterestImage`, does the same in substance: it
//! judges connectivity once per batch from a batch centre with a 1.5·r region and then scores
//! the batch's pixels against that candidate list by 3-D distance alone. The two differ from
//! Complete only where a surface within r of p is not connected to p in the image (across a
//! veil); on the oracle both keep the ≥ 80 % agreement with PCL (tests/keypoints_narf.rs).
//! Speed: pixels are processed in 8 × 8 tiles that share one candidate list (one k-d tree
//! query per tile over the strong pixels); a tile whose histogram of per-tile upper bounds
//! (pos at the tile's 3-D bounding box distance, cells valid for all of its view frames) stays
//! below t is skipped whole, exactly as the pruning above. A candidate's histogram cell is
//! computed once per tile when it is provably the same for all the tile's pixels, else per
//! pixel; the unit test checks the result equals the brute-force ball value.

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

/// sqrt(max over cell pairs of h1·h2·δ): the one implementation shared with the NARF-like
/// detector ([`crate::keypoints::narf_like::angle_change`]), evaluated in f64.
#[inline]
fn angle_change(hist: &[f32; 18]) -> f32 {
    crate::keypoints::narf_like::angle_change(&hist.map(f64::from)) as f32
}

struct Scratch {
    stamp: Vec<u32>,
    cur: u32,
    queue: Vec<u32>,
    near: Vec<(f64, u32)>,
}

/// Which pixels count for a pixel's interest value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InterestMode {
    /// Every usable pixel within the search radius in 3-D (or in the 3 × 3 window), without
    /// PCL's connectivity test. Fast; the default (see the module doc).
    #[default]
    Ball,
    /// PCL's complete interest image: the 8-connected region grown from the pixel.
    Complete,
}

/// Interest value of every pixel (0 where skipped, invalid, veil or shadow, or provably below
/// `min_interest_value`).
pub fn interest_image(img: &RangeImage, b: &Borders, p: &NarfParams) -> Vec<f32> {
    match p.interest_mode {
        InterestMode::Ball => interest_image_ball(img, b, p),
        InterestMode::Complete => interest_image_complete(img, b, p),
    }
}

/// PCL's complete interest image with exact pruning (see the module doc).
fn interest_image_complete(img: &RangeImage, b: &Borders, p: &NarfParams) -> Vec<f32> {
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

/// Side of the square pixel tiles that share one candidate list in the ball variant.
const TILE: i32 = 8;

/// A strong pixel (usable, score ≥ min_surface_change_score) listed for one tile.
#[derive(Clone, Copy)]
struct Cand {
    x: i32,
    y: i32,
    p: [f32; 3],
    s: f32,
    /// Histogram cell valid for every pixel of the tile, or `AMBIGUOUS` (computed per pixel).
    cell: u8,
    dir: [f32; 3],
}

const AMBIGUOUS: u8 = u8::MAX;

/// Unit viewing ray of pixel (x, y) of a planar image (the view frame depends on it only).
#[inline]
fn ray(img: &RangeImage, x: f32, y: f32) -> [f32; 3] {
    normalize(img.point_at(x, y, 1.0))
}

/// The histogram cell of angle θ = atan2(u_y, u_x), as [`cell`] computes it from u.
#[inline]
fn cell_of_theta(theta: f32) -> usize {
    cell(
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [theta.cos(), theta.sin(), 0.0],
    )
}

/// The cell of direction `d` for every pixel of a tile whose view frames lie within `eps`
/// radians (rotation) of the frame (x, y), or `AMBIGUOUS` when it may differ between pixels.
fn tile_cell(x: [f32; 3], y: [f32; 3], d: [f32; 3], eps: f32) -> u8 {
    let (ux, uy) = (dot(x, d), dot(y, d));
    let l = (ux * ux + uy * uy).sqrt();
    // A frame rotated by ω moves u by at most 2ω (x also turns when z does); generous margin.
    let du = 4.0 * eps + 1e-4;
    if l <= 4.0 * du {
        return AMBIGUOUS;
    }
    let dt = (du / l).asin() * 1.5 + 1e-4;
    let t = uy.atan2(ux);
    let (a, b) = (t - dt, t + dt);
    // ψ(θ) is discontinuous or turns at θ ∈ {0, ±π/2, ±π}.
    use std::f32::consts::{FRAC_PI_2, PI};
    for k in [-PI, -FRAC_PI_2, 0.0, FRAC_PI_2, PI] {
        if a <= k + 1e-3 && b >= k - 1e-3 {
            return AMBIGUOUS;
        }
    }
    let c0 = cell_of_theta(a);
    if cell_of_theta(b) != c0 || cell_of_theta(t) != c0 || cell(x, y, d) != c0 {
        return AMBIGUOUS;
    }
    c0 as u8
}

/// Ball variant (see the module doc): every usable strong pixel within r in 3-D, or in the
/// 3 × 3 window, counts; pixels share per-tile candidate lists and whole tiles whose upper bound
/// stays below `min_interest_value` are skipped.
fn interest_image_ball(img: &RangeImage, b: &Borders, p: &NarfParams) -> Vec<f32> {
    let n = img.len();
    let (w, h) = (img.width() as i32, img.height() as i32);
    let r = 0.5 * p.support_size;
    let r_inv = 1.0 / r;
    let o = p.optimal_distance_to_high_surface_change;
    let min_sc = p.min_surface_change_score;
    let t = p.min_interest_value;
    // Exact cut: a q farther than (1 − t²)·r (and outside the 3 × 3 window) has pos < t², so
    // it cannot be in the best pair of a value ≥ t, and neg_q = 1 beyond o·r.
    let r_use = if t > 0.0 {
        r.min(r * (1.0 - t * t).max(o)) * (1.0 + 1e-5)
    } else {
        r
    };
    let r_use2 = r_use * r_use;
    let usable = |i: usize| img.is_valid(i) && !b.is_veil_or_shadow(i);
    let strong: Vec<u32> = (0..n as u32)
        .filter(|&i| usable(i as usize) && b.scores[i as usize] >= min_sc)
        .collect();
    let mut out = vec![0.0f32; n];
    if strong.is_empty() {
        return out;
    }
    let strong_pos: Vec<[f64; 3]> = strong
        .iter()
        .map(|&i| img.point(i as usize).map(f64::from))
        .collect();
    let Ok(tree) = NeighborIndex::new(&strong_pos) else {
        return out;
    };
    let is_strong = {
        let mut v = vec![false; n];
        for &i in &strong {
            v[i as usize] = true;
        }
        v
    };
    let (tw, th) = ((w + TILE - 1) / TILE, (h + TILE - 1) / TILE);
    let tiles: Vec<Vec<(usize, f32)>> = (0..tw * th)
        .into_par_iter()
        .map_init(
            || (crate::search::NeighborBuf::new(), Vec::<Cand>::new()),
            |(buf, cands), ti| {
                let (x0, y0) = ((ti % tw) * TILE, (ti / tw) * TILE);
                let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
                let mut lo = [f32::INFINITY; 3];
                let mut hi = [f32::NEG_INFINITY; 3];
                let mut any = false;
                for y in y0..y1 {
                    for x in x0..x1 {
                        let i = (y * w + x) as usize;
                        if usable(i) {
                            any = true;
                            let q = img.point(i);
                            for a in 0..3 {
                                lo[a] = lo[a].min(q[a]);
                                hi[a] = hi[a].max(q[a]);
                            }
                        }
                    }
                }
                if !any {
                    return Vec::new();
                }
                // Frame at the tile centre and the largest rotation to a pixel's frame.
                let (cxp, cyp) = (0.5 * (x0 + x1 - 1) as f32, 0.5 * (y0 + y1 - 1) as f32);
                let zc = ray(img, cxp, cyp);
                let (ax, ay) = view_axes(zc);
                let mut eps = 0.0f32;
                for (xx, yy) in [(x0, y0), (x1 - 1, y0), (x0, y1 - 1), (x1 - 1, y1 - 1)] {
                    let z = ray(img, xx as f32, yy as f32);
                    eps = eps.max(dot(z, zc).min(1.0).acos());
                }
                let box_d2 = |q: [f32; 3]| {
                    let mut s = 0.0f32;
                    for a in 0..3 {
                        let d = (lo[a] - q[a]).max(q[a] - hi[a]).max(0.0);
                        s += d * d;
                    }
                    s
                };
                // Candidates: strong pixels within r of the box, plus the window ring.
                cands.clear();
                let centre = [0, 1, 2].map(|a| f64::from(0.5 * (lo[a] + hi[a])));
                let half = (0..3)
                    .map(|a| f64::from(0.5 * (hi[a] - lo[a])).powi(2))
                    .sum::<f64>()
                    .sqrt();
                let reach = f64::from(r_use) + half;
                tree.search_into(&centre, Search::Radius(reach * (1.0 + 1e-5) + 1e-7), buf);
                let lim = r_use2 * (1.0 + 1e-4) + 1e-9;
                let mut hist = [0.0f32; 18];
                let mut push = |j: usize, cands: &mut Vec<Cand>, near: bool| {
                    let q = img.point(j);
                    let d2b = box_d2(q);
                    let s = b.scores[j];
                    let dir = b.directions[j];
                    let c = tile_cell(ax, ay, dir, eps);
                    // Upper bound of pos over the tile.
                    let pos = if near {
                        s
                    } else {
                        s * (1.0 - d2b.sqrt() * r_inv * (1.0 - 1e-5)).max(0.0)
                    };
                    if c == AMBIGUOUS {
                        for v in hist.iter_mut() {
                            *v = v.max(pos);
                        }
                    } else {
                        hist[c as usize] = hist[c as usize].max(pos);
                    }
                    let (x, y) = ((j as i32) % w, (j as i32) / w);
                    cands.push(Cand {
                        x,
                        y,
                        p: q,
                        s,
                        cell: c,
                        dir,
                    });
                };
                let in_ring = |x: i32, y: i32| x >= x0 - 1 && x <= x1 && y >= y0 - 1 && y <= y1;
                for &k in &buf.indices {
                    let j = strong[k] as usize;
                    let (x, y) = ((j as i32) % w, (j as i32) / w);
                    if !in_ring(x, y) && box_d2(img.point(j)) <= lim {
                        push(j, cands, false);
                    }
                }
                // The window ring (Chebyshev ≤ 1 from the tile) counts at any distance.
                for y in (y0 - 1).max(0)..=y1.min(h - 1) {
                    for x in (x0 - 1).max(0)..=x1.min(w - 1) {
                        let j = (y * w + x) as usize;
                        if is_strong[j] {
                            push(j, cands, true);
                        }
                    }
                }
                if cands.is_empty() || angle_change(&hist) < t * (1.0 - 1e-4) {
                    return Vec::new();
                }
                let mut res = Vec::new();
                for y in y0..y1 {
                    for x in x0..x1 {
                        let i = (y * w + x) as usize;
                        if !usable(i) {
                            continue;
                        }
                        let pt = img.point(i);
                        let (px, py) = view_axes(pt);
                        let mut hist = [0.0f32; 18];
                        let mut neg = 1.0f32;
                        for c in cands.iter() {
                            let cheb = (c.x - x).abs().max((c.y - y).abs());
                            let dd = dist2(pt, c.p);
                            if cheb > 1 && dd > r_use2 {
                                continue;
                            }
                            let f = dd.sqrt() * r_inv;
                            let neg_q = (1.0 - 0.5 * c.s * (1.0 - f / o).max(0.0)).powi(2);
                            let pos = if cheb < 2 { c.s } else { c.s * (1.0 - f) };
                            let k = if c.cell == AMBIGUOUS {
                                cell(px, py, c.dir)
                            } else {
                                c.cell as usize
                            };
                            hist[k] = hist[k].max(pos);
                            neg = neg.min(neg_q);
                        }
                        let v = neg * angle_change(&hist);
                        if v > 0.0 {
                            res.push((i, v));
                        }
                    }
                }
                res
            },
        )
        .collect();
    for tile in tiles {
        for (i, v) in tile {
            out[i] = v;
        }
    }
    out
}

#[inline]
fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    x * x + y * y + z * z
}
