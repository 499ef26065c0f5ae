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
//! Speed: candidates are cut to their *reach* (where they can still change a value at or
//! above min_interest_value), pixels are processed in 16 × 16 tiles that share one k-d tree
//! query, split into quadrants down to 2 × 2 pixels, each skipped whole when an upper bound of
//! its interest values stays below the threshold (see `interest_image_ball`); values below
//! the threshold are returned as 0. The unit test checks the result equals the brute-force
//! ball value at and above the threshold.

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
    cell_of_cos(cos_in_frame(x, y, d))
}

/// cos of the angle of `d`'s (x, y) components in the frame (NaN when both are 0).
#[inline]
fn cos_in_frame(x: [f32; 3], y: [f32; 3], d: [f32; 3]) -> f32 {
    let (ux, uy) = (dot(x, d), dot(y, d));
    let l = (ux * ux + uy * uy).sqrt();
    (ux / l).clamp(-1.0, 1.0)
}

/// The cell of PCL's angle ½·wrap(2·acos(c)), evaluated as PCL does (f32 `acos`).
#[inline]
fn cell_of_cos(c: f32) -> usize {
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

/// acos by Abramowitz & Stegun 4.4.46 (absolute error ≤ 2·10⁻⁸ rad in exact arithmetic,
/// a few 10⁻⁷ in f32), several times cheaper than libm's `acosf`.
#[inline]
#[allow(clippy::excessive_precision)] // the published coefficients
fn acos_approx(c: f32) -> f32 {
    let a = c.abs();
    let poly = ((((((-0.001_262_491_1 * a + 0.006_670_090_1) * a - 0.017_088_125_6) * a
        + 0.030_891_881)
        * a
        - 0.050_174_304_6)
        * a
        + 0.088_978_987_4)
        * a
        - 0.214_598_801_6)
        * a
        + 1.570_796_305;
    let r = (1.0 - a).max(0.0).sqrt() * poly;
    if c < 0.0 { std::f32::consts::PI - r } else { r }
}

/// [`cell`] without libm's `acos`: the cell is ⌊acos(c)·18/π⌋ + 9 (mod 18), read from the
/// approximation unless that lies within 10⁻³ of a cell boundary (≈ 1.7·10⁻⁴ rad, far above
/// the approximation and rounding errors); there, and for NaN, [`cell_of_cos`] decides. So the
/// result is always [`cell`]'s.
#[inline]
fn cell_fast(x: [f32; 3], y: [f32; 3], d: [f32; 3]) -> usize {
    let c = cos_in_frame(x, y, d);
    let m = acos_approx(c) * (18.0 / std::f32::consts::PI);
    let f = m - m.floor();
    if f > 1e-3 && f < 1.0 - 1e-3 {
        (m as usize + 9) % 18
    } else {
        cell_of_cos(c)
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

/// Side of the square pixel tiles that share one k-d tree query in the ball variant; each tile
/// is then split into quadrants down to [`LEAF`] (see [`interest_image_ball`]).
const TILE: i32 = 16;

/// Blocks of at most this side are evaluated pixel by pixel.
const LEAF: i32 = 2;

/// A strong pixel (usable, score ≥ min_surface_change_score) listed for one block.
#[derive(Clone, Copy)]
struct Cand {
    p: [f32; 3],
    s: f32,
    /// Squared 3-D distance beyond which it cannot change a value ≥ min_interest_value
    /// (outside the 3 × 3 window).
    reach2: f32,
    x: i32,
    y: i32,
    /// Histogram cell valid for every pixel of the block, or `AMBIGUOUS` (computed per pixel).
    cell: u8,
    dir: [f32; 3],
}

const AMBIGUOUS: u8 = u8::MAX;

/// Unit viewing ray of pixel (x, y) of a planar image (the view frame depends on it only).
#[inline]
fn ray(img: &RangeImage, x: f32, y: f32) -> [f32; 3] {
    normalize(img.point_at(x, y, 1.0))
}

/// A rectangle of pixels `[x0, x1) × [y0, y1)` with the 3-D bounding box of its usable pixels
/// and the view frame at its centre.
struct Block {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
    lo: [f32; 3],
    hi: [f32; 3],
    /// View-frame x and y axes at the block's centre ray.
    ax: [f32; 3],
    ay: [f32; 3],
    /// Bound on ‖(x_p·d, y_p·d) − (x_c·d, y_c·d)‖ over the block's pixels p and unit d.
    delta: f32,
}

impl Block {
    /// The block, or `None` when it holds no usable pixel.
    fn new(
        img: &RangeImage,
        usable: &impl Fn(usize) -> bool,
        (x0, y0, x1, y1): (i32, i32, i32, i32),
    ) -> Option<Block> {
        let w = img.width() as i32;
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
            return None;
        }
        // The frame's x axis depends on the pixel column only (it is horizontal, at the ray's
        // azimuth), so ‖Δx‖ is largest at an extreme column; the angle between rays is largest
        // at a corner (the rays within an angle of the centre ray meet the image plane in a
        // convex set). y = z × x, so ‖Δy‖ ≤ ‖Δz‖ + ‖Δx‖.
        let (cxp, cyp) = (0.5 * (x0 + x1 - 1) as f32, 0.5 * (y0 + y1 - 1) as f32);
        let zc = ray(img, cxp, cyp);
        let (ax, ay) = view_axes(zc);
        let (mut dx, mut dz) = (0.0f32, 0.0f32);
        for (xx, yy) in [(x0, y0), (x1 - 1, y0), (x0, y1 - 1), (x1 - 1, y1 - 1)] {
            let z = ray(img, xx as f32, yy as f32);
            let (bx, _) = view_axes(z);
            dx = dx.max(dist2(bx, ax).sqrt());
            dz = dz.max(dist2(z, zc).sqrt());
        }
        let dy = dz + dx;
        let delta = (dx * dx + dy * dy).sqrt() * (1.0 + 1e-3) + 1e-5;
        Some(Block {
            x0,
            y0,
            x1,
            y1,
            lo,
            hi,
            ax,
            ay,
            delta,
        })
    }

    /// Squared distance from `q` to the box (0 inside).
    #[inline]
    fn near_d2(&self, q: [f32; 3]) -> f32 {
        let mut s = 0.0f32;
        for a in 0..3 {
            let d = (self.lo[a] - q[a]).max(q[a] - self.hi[a]).max(0.0);
            s += d * d;
        }
        s
    }

    /// Squared distance from `q` to the farthest corner of the box.
    #[inline]
    fn far_d2(&self, q: [f32; 3]) -> f32 {
        let mut s = 0.0f32;
        for a in 0..3 {
            let d = (q[a] - self.lo[a]).abs().max((self.hi[a] - q[a]).abs());
            s += d * d;
        }
        s
    }

    /// True when pixel (x, y) lies in the block's 3 × 3 window ring (Chebyshev ≤ 1 of a pixel).
    #[inline]
    fn in_ring(&self, x: i32, y: i32) -> bool {
        x >= self.x0 - 1 && x <= self.x1 && y >= self.y0 - 1 && y <= self.y1
    }

    /// The cell of direction `d` for every pixel of the block, or `AMBIGUOUS` when it may
    /// differ between them. The (x, y) components u of `d` move by at most `delta` over the
    /// block, so their angle θ moves by at most asin(delta/‖u‖); the cell is a function of
    /// |θ| = acos(u_x/‖u‖) with boundaries every 10° (the one at 0 is not a boundary).
    fn cell_of(&self, d: [f32; 3]) -> u8 {
        let (ux, uy) = (dot(self.ax, d), dot(self.ay, d));
        let l = (ux * ux + uy * uy).sqrt();
        if l.is_nan() || l <= 2.0 * self.delta {
            return AMBIGUOUS;
        }
        // asin(x) ≤ x·(1 + x²/4) for 0 ≤ x ≤ ½; the approximations' errors (< 10⁻⁶ rad) are
        // far inside the 10⁻⁴ rad margin.
        let x = self.delta / l;
        let dt = x * (1.0 + 0.25 * x * x) + 1e-4;
        let alpha = acos_approx((ux / l).clamp(-1.0, 1.0));
        let k = 18.0 / std::f32::consts::PI;
        let m_hi = (alpha + dt) * k + 1e-3;
        let m_lo = ((alpha - dt) * k - 1e-3).max(0.0);
        if m_hi >= 18.0 || m_lo.floor() != m_hi.floor() {
            return AMBIGUOUS;
        }
        let c = (m_lo as usize + 9) % 18;
        if cell_fast(self.ax, self.ay, d) != c {
            return AMBIGUOUS;
        }
        c as u8
    }
}

/// Constants of one interest image.
struct BallCtx {
    r_inv: f32,
    o: f32,
    t: f32,
}

impl BallCtx {
    /// Keeps the candidates of `parent` that can count for a pixel of `blk` (in its window
    /// ring, or within their reach of its box), gives each the block's cell where provable, and
    /// returns an upper bound of the interest value over the block's pixels: the angle change
    /// of the histogram of per-candidate maxima of pos (s at the box distance; every cell when
    /// ambiguous) times the neg of the candidates that count for every pixel, taken at the far
    /// corner.
    fn refine(&self, parent: &[Cand], blk: &Block, out: &mut Vec<Cand>) -> f32 {
        out.clear();
        let mut hist = [0.0f32; 18];
        let mut neg = 1.0f32;
        for c in parent {
            let ring = blk.in_ring(c.x, c.y);
            let d2 = blk.near_d2(c.p);
            if !ring && d2 > c.reach2 {
                continue;
            }
            let cell = if c.cell == AMBIGUOUS {
                blk.cell_of(c.dir)
            } else {
                c.cell
            };
            let pos = if ring {
                c.s
            } else {
                c.s * (1.0 - d2.sqrt() * self.r_inv * (1.0 - 1e-5)).max(0.0)
            };
            if cell == AMBIGUOUS {
                for v in hist.iter_mut() {
                    *v = v.max(pos);
                }
            } else {
                hist[cell as usize] = hist[cell as usize].max(pos);
            }
            let far2 = blk.far_d2(c.p);
            if far2 <= c.reach2 * (1.0 - 1e-4) {
                let f = far2.sqrt() * self.r_inv * (1.0 + 1e-5);
                neg = neg.min((1.0 - 0.5 * c.s * (1.0 - f / self.o).max(0.0)).powi(2));
            }
            out.push(Cand { cell, ..*c });
        }
        if out.is_empty() {
            return 0.0;
        }
        neg * angle_change(&hist)
    }

    /// Splits `blk` into quadrants down to [`LEAF`], skipping those whose bound stays below t,
    /// and appends the values ≥ t of the leaf pixels to `res`. `levels[k]` is scratch.
    fn descend(
        &self,
        img: &RangeImage,
        usable: &impl Fn(usize) -> bool,
        blk: &Block,
        cands: &[Cand],
        levels: &mut [Vec<Cand>],
        res: &mut Vec<(usize, f32)>,
    ) {
        let (bw, bh) = (blk.x1 - blk.x0, blk.y1 - blk.y0);
        if bw.max(bh) <= LEAF {
            self.pixels(img, usable, blk, cands, res);
            return;
        }
        let Some((mine, rest)) = levels.split_first_mut() else {
            self.pixels(img, usable, blk, cands, res);
            return;
        };
        let (mx, my) = (blk.x0 + (bw + 1) / 2, blk.y0 + (bh + 1) / 2);
        for (x0, x1) in [(blk.x0, mx), (mx, blk.x1)] {
            for (y0, y1) in [(blk.y0, my), (my, blk.y1)] {
                if x0 >= x1 || y0 >= y1 {
                    continue;
                }
                let Some(sub) = Block::new(img, usable, (x0, y0, x1, y1)) else {
                    continue;
                };
                if self.refine(cands, &sub, mine) < self.t * (1.0 - 1e-4) {
                    continue;
                }
                let list = std::mem::take(mine);
                self.descend(img, usable, &sub, &list, rest, res);
                *mine = list;
            }
        }
    }

    /// Exact ball interest values of the block's usable pixels from its candidates.
    fn pixels(
        &self,
        img: &RangeImage,
        usable: &impl Fn(usize) -> bool,
        blk: &Block,
        cands: &[Cand],
        res: &mut Vec<(usize, f32)>,
    ) {
        let w = img.width() as i32;
        for y in blk.y0..blk.y1 {
            for x in blk.x0..blk.x1 {
                let i = (y * w + x) as usize;
                if !usable(i) {
                    continue;
                }
                let pt = img.point(i);
                let (px, py) = view_axes(pt);
                let mut hist = [0.0f32; 18];
                let mut neg = 1.0f32;
                for c in cands {
                    let cheb = (c.x - x).abs().max((c.y - y).abs());
                    let dd = dist2(pt, c.p);
                    let near = cheb <= 1;
                    if !near && dd > c.reach2 {
                        continue;
                    }
                    let f = dd.sqrt() * self.r_inv;
                    let neg_q = (1.0 - 0.5 * c.s * (1.0 - f / self.o).max(0.0)).powi(2);
                    let pos = if near { c.s } else { c.s * (1.0 - f) };
                    let k = if c.cell == AMBIGUOUS {
                        cell_fast(px, py, c.dir)
                    } else {
                        c.cell as usize
                    };
                    hist[k] = hist[k].max(pos);
                    neg = neg.min(neg_q);
                }
                let v = neg * angle_change(&hist);
                if v >= self.t && v > 0.0 {
                    res.push((i, v));
                }
            }
        }
    }
}

/// Ball variant (see the module doc): every usable strong pixel within r in 3-D, or in the
/// 3 × 3 window, counts; values below `min_interest_value` t are returned as 0.
///
/// Exact pruning. A value ≥ t needs two cells with h ≥ t² (h, δ and neg are ≤ 1), so a
/// candidate q of score s matters only through pos ≥ t², i.e. within (1 − t²/s)·r, or through
/// neg_q < 1, i.e. within o·r: beyond max(1 − t²/s, o)·r (its *reach*) it is dropped, which
/// leaves every value ≥ t unchanged and lowers no value below t to ≥ t. Pixels are processed
/// in tiles that share one k-d tree query over the strong pixels; a tile is split into
/// quadrants down to 2 × 2 pixels, each with its own candidate list and an upper bound of the
/// interest value (pos at the box distance, neg at the far corner, cells that are provably the
/// same for all of its view frames), and a block whose bound stays below t is skipped whole.
/// The unit test checks the result equals the brute-force ball value at and above t.
fn interest_image_ball(img: &RangeImage, b: &Borders, p: &NarfParams) -> Vec<f32> {
    let n = img.len();
    let (w, h) = (img.width() as i32, img.height() as i32);
    let r = 0.5 * p.support_size;
    let o = p.optimal_distance_to_high_surface_change;
    let min_sc = p.min_surface_change_score;
    let t = p.min_interest_value;
    let reach = |s: f32| {
        if t > 0.0 {
            r * (1.0 - t * t / s).max(o).min(1.0) * (1.0 + 1e-5)
        } else {
            r
        }
    };
    let usable = |i: usize| img.is_valid(i) && !b.is_veil_or_shadow(i);
    let strong: Vec<u32> = (0..n as u32)
        .filter(|&i| usable(i as usize) && b.scores[i as usize] >= min_sc)
        .collect();
    let mut out = vec![0.0f32; n];
    if strong.is_empty() {
        return out;
    }
    let cand_of = |j: usize| {
        let s = b.scores[j];
        Cand {
            p: img.point(j),
            s,
            reach2: reach(s).powi(2),
            x: (j as i32) % w,
            y: (j as i32) / w,
            cell: AMBIGUOUS,
            dir: b.directions[j],
        }
    };
    let reach2: Vec<f32> = strong
        .iter()
        .map(|&j| reach(b.scores[j as usize]).powi(2))
        .collect();
    let max_reach = reach2.iter().copied().fold(0.0f32, f32::max).sqrt();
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
    let ctx = BallCtx {
        r_inv: 1.0 / r,
        o,
        t,
    };
    let depth = (TILE / LEAF).max(1).ilog2() as usize + 1;
    let (tw, th) = ((w + TILE - 1) / TILE, (h + TILE - 1) / TILE);
    let tiles: Vec<Vec<(usize, f32)>> = (0..tw * th)
        .into_par_iter()
        .map_init(
            || {
                (
                    crate::search::NeighborBuf::new(),
                    Vec::<Cand>::new(),
                    vec![Vec::<Cand>::new(); depth + 1],
                )
            },
            |(buf, raw, levels), ti| {
                let (x0, y0) = ((ti % tw) * TILE, (ti / tw) * TILE);
                let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
                let Some(blk) = Block::new(img, &usable, (x0, y0, x1, y1)) else {
                    return Vec::new();
                };
                // Candidates: strong pixels within their reach of the box, plus the ring.
                let centre = [0, 1, 2].map(|a| f64::from(0.5 * (blk.lo[a] + blk.hi[a])));
                let half = (0..3)
                    .map(|a| f64::from(0.5 * (blk.hi[a] - blk.lo[a])).powi(2))
                    .sum::<f64>()
                    .sqrt();
                let q = (f64::from(max_reach) + half) * (1.0 + 1e-5) + 1e-7;
                tree.search_unsorted_into(&centre, Search::Radius(q), buf);
                raw.clear();
                for &k in &buf.indices {
                    let j = strong[k] as usize;
                    let (x, y) = ((j as i32) % w, (j as i32) / w);
                    if !blk.in_ring(x, y) && blk.near_d2(img.point(j)) <= reach2[k] {
                        raw.push(cand_of(j));
                    }
                }
                for y in (y0 - 1).max(0)..=y1.min(h - 1) {
                    for x in (x0 - 1).max(0)..=x1.min(w - 1) {
                        let j = (y * w + x) as usize;
                        if is_strong[j] {
                            raw.push(cand_of(j));
                        }
                    }
                }
                let (top, rest) = levels.split_first_mut().expect("depth ≥ 1");
                if ctx.refine(raw, &blk, top) < t * (1.0 - 1e-4) {
                    return Vec::new();
                }
                let mut res = Vec::new();
                ctx.descend(img, &usable, &blk, top, rest, &mut res);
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
