//! Border extraction and surface-change scores on a range image, as PCL's
//! `RangeImageBorderExtractor` (ALGORITHMS.md §4.1.2, steps a–g).
//!
//! Obstacle borders are pixels whose neighbours in one image direction jump away from the local
//! surface; the far side is the *shadow* border and the pixels in between are *veil* points.
//! Every non-veil, non-shadow pixel gets a surface-change score: 1 with the 3-D border direction
//! on borders, otherwise sqrt(λ_max) of the covariance of the neighbours' normals (the main
//! principal curvature) with its direction.

use super::RangeImage;
use crate::normals::eigen3::sym_eigen3;
use rayon::prelude::*;

/// Parameters of the border extractor (PCL defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BorderParams {
    /// Pixels averaged along a direction for the border score (3).
    pub pixel_radius_borders: i32,
    /// Half window of the local plane fit (2).
    pub pixel_radius_plane_extraction: i32,
    /// Half window of the border-direction average (2).
    pub pixel_radius_border_direction: i32,
    /// Minimum border probability (0.8).
    pub minimum_border_probability: f32,
    /// Beam length of the principal-curvature estimate (2).
    pub pixel_radius_principal_curvature: i32,
}

impl Default for BorderParams {
    fn default() -> Self {
        BorderParams {
            pixel_radius_borders: 3,
            pixel_radius_plane_extraction: 2,
            pixel_radius_border_direction: 2,
            minimum_border_probability: 0.8,
            pixel_radius_principal_curvature: 2,
        }
    }
}

/// Pixel is an obstacle border (in some direction).
pub const OBSTACLE: u8 = 1;
/// Obstacle border towards −x.
pub const OBSTACLE_LEFT: u8 = 2;
/// Obstacle border towards +x.
pub const OBSTACLE_RIGHT: u8 = 4;
/// Obstacle border towards −y.
pub const OBSTACLE_TOP: u8 = 8;
/// Obstacle border towards +y.
pub const OBSTACLE_BOTTOM: u8 = 16;
/// Shadow border (background side of a jump).
pub const SHADOW: u8 = 32;
/// Veil point (between an obstacle and its shadow).
pub const VEIL: u8 = 64;

/// Output of [`extract`]: per-pixel border traits and surface change.
#[derive(Debug, Clone)]
pub struct Borders {
    /// Bit set of [`OBSTACLE`], [`SHADOW`], [`VEIL`], … per pixel.
    pub traits: Vec<u8>,
    /// Surface-change score per pixel (0 where undefined, veil or shadow).
    pub scores: Vec<f32>,
    /// Surface-change direction per pixel (zero where the score is 0).
    pub directions: Vec<[f32; 3]>,
}

impl Borders {
    /// True for veil or shadow pixels, which NARF skips.
    #[inline]
    pub fn is_veil_or_shadow(&self, i: usize) -> bool {
        self.traits[i] & (VEIL | SHADOW) != 0
    }
}

#[derive(Debug, Clone, Copy)]
struct Local {
    normal: [f32; 3],
    mean: [f32; 3],
    max_nb_d2: f32,
}

#[inline]
fn d2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (x, y, z) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    x * x + y * y + z * z
}

#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// (mean, eigenvalues ascending, eigenvectors) of [`pca`].
type Pca = ([f64; 3], [f64; 3], [[f64; 3]; 3]);

/// PCA of f32 samples (mean-centred, 1/n): (mean, eigenvalues ascending, eigenvectors).
/// One pass in f64 over the samples shifted by `origin` (a point near them, so the
/// second-moment formula loses no precision).
fn pca<'a>(samples: impl Iterator<Item = &'a [f32; 3]>, origin: [f32; 3]) -> Option<Pca> {
    let o = origin.map(f64::from);
    let mut n = 0usize;
    let mut s = [0.0f64; 3];
    let mut ss = [0.0f64; 6];
    for q in samples {
        let d = [
            f64::from(q[0]) - o[0],
            f64::from(q[1]) - o[1],
            f64::from(q[2]) - o[2],
        ];
        n += 1;
        for a in 0..3 {
            s[a] += d[a];
        }
        ss[0] += d[0] * d[0];
        ss[1] += d[0] * d[1];
        ss[2] += d[0] * d[2];
        ss[3] += d[1] * d[1];
        ss[4] += d[1] * d[2];
        ss[5] += d[2] * d[2];
    }
    if n < 3 {
        return None;
    }
    let inv = 1.0 / n as f64;
    let m = s.map(|v| v * inv);
    let c01 = ss[1] * inv - m[0] * m[1];
    let c02 = ss[2] * inv - m[0] * m[2];
    let c12 = ss[4] * inv - m[1] * m[2];
    let c = [
        [ss[0] * inv - m[0] * m[0], c01, c02],
        [c01, ss[3] * inv - m[1] * m[1], c12],
        [c02, c12, ss[5] * inv - m[2] * m[2]],
    ];
    let e = sym_eigen3(&c);
    Some(([m[0] + o[0], m[1] + o[1], m[2] + o[2]], e.values, e.vectors))
}

/// The k-th smallest (1-based) of `v`, k ≤ v.len().
fn kth_smallest(v: &mut [f32], k: usize) -> f32 {
    if k <= 16 {
        // Insertion into a sorted prefix of the k smallest seen.
        let mut best = [f32::INFINITY; 16];
        for &x in v.iter() {
            if x < best[k - 1] {
                let mut j = k - 1;
                while j > 0 && best[j - 1] > x {
                    best[j] = best[j - 1];
                    j -= 1;
                }
                best[j] = x;
            }
        }
        if best[k - 1].is_finite() || v.iter().all(|x| !x.is_nan()) {
            return best[k - 1];
        }
    }
    let kth = k - 1;
    v.select_nth_unstable_by(kth, |a, b| a.total_cmp(b));
    v[kth]
}

/// Reused buffers of [`Ctx::local_surface`].
#[derive(Default)]
struct LocalBuf {
    d2: Vec<f32>,
    pts: Vec<[f32; 3]>,
    sel: Vec<f32>,
}

struct Ctx<'a> {
    img: &'a RangeImage,
    w: i32,
    h: i32,
}

impl Ctx<'_> {
    #[inline]
    fn inside(&self, x: i32, y: i32) -> bool {
        x >= 0 && y >= 0 && x < self.w && y < self.h
    }
    #[inline]
    fn idx(&self, x: i32, y: i32) -> usize {
        (y * self.w + x) as usize
    }
    #[inline]
    fn valid(&self, x: i32, y: i32) -> bool {
        self.inside(x, y) && self.img.is_valid(self.idx(x, y))
    }
    /// Range at (x, y), −∞ outside the image.
    #[inline]
    fn range(&self, x: i32, y: i32) -> f32 {
        if self.inside(x, y) {
            self.img.range(self.idx(x, y))
        } else {
            f32::NEG_INFINITY
        }
    }

    /// Local plane of pixel (x, y) (PCL `getSurfaceInformation`).
    fn local_surface(&self, x: i32, y: i32, radius: i32, buf: &mut LocalBuf) -> Option<Local> {
        let p = self.img.point(self.idx(x, y));
        buf.d2.clear();
        buf.pts.clear();
        for y2 in (y - radius).max(0)..=(y + radius).min(self.h - 1) {
            let row = y2 * self.w;
            for x2 in (x - radius).max(0)..=(x + radius).min(self.w - 1) {
                let i = (row + x2) as usize;
                if self.img.is_valid(i) {
                    let q = self.img.point(i);
                    buf.d2.push(d2(p, q));
                    buf.pts.push(q);
                }
            }
        }
        if buf.pts.is_empty() {
            return None;
        }
        let step = (radius / 2).max(1);
        let k = (((radius / step) + 1) * ((radius / step) + 1)) as usize;
        // The k-th smallest distance (the sample order does not matter to PCA).
        buf.sel.clear();
        buf.sel.extend_from_slice(&buf.d2);
        let max_nb_d2 = kth_smallest(&mut buf.sel, k.min(buf.pts.len()));
        let lim = 4.0 * max_nb_d2;
        let (mean, _, vecs) = pca(
            buf.pts
                .iter()
                .zip(&buf.d2)
                .filter(|e| *e.1 <= lim)
                .map(|e| e.0),
            p,
        )?;
        let v = vecs[0];
        let mut n = [v[0] as f32, v[1] as f32, v[2] as f32];
        if !n.iter().all(|c| c.is_finite()) || dot(n, n) == 0.0 {
            return None;
        }
        // Toward the sensor at the origin.
        if dot(n, [-p[0], -p[1], -p[2]]) < 0.0 {
            n = n.map(|c| -c);
        }
        Some(Local {
            normal: n,
            mean: mean.map(|c| c as f32),
            max_nb_d2,
        })
    }

    /// PCL `get1dPointAverage` starting at (x, y): `Err(+∞ or −∞)` or (point, range).
    fn avg1d(&self, x: i32, y: i32, dx: i32, dy: i32, n: i32) -> Result<([f32; 3], f32), f32> {
        let r0 = self.range(x, y);
        let (mut sum, mut rs, mut wsum) = if r0 == f32::INFINITY {
            return Err(f32::INFINITY);
        } else if r0.is_finite() {
            (self.img.point(self.idx(x, y)), r0, 1.0f32)
        } else {
            ([0.0; 3], 0.0, 0.0)
        };
        let (mut x2, mut y2) = (x, y);
        for _ in 1..n {
            x2 += dx;
            y2 += dy;
            if !self.valid(x2, y2) {
                continue;
            }
            let i = self.idx(x2, y2);
            let q = self.img.point(i);
            for a in 0..3 {
                sum[a] += q[a];
            }
            rs += self.img.range(i);
            wsum += 1.0;
        }
        if wsum <= 0.0 {
            return Err(f32::NEG_INFINITY);
        }
        let f = 1.0 / wsum;
        Ok((sum.map(|c| c * f), rs * f))
    }

    /// PCL `getNeighborDistanceChangeScore`.
    fn distance_change_score(
        &self,
        ls: &Local,
        x: i32,
        y: i32,
        dx: i32,
        dy: i32,
        radius: i32,
    ) -> f32 {
        let i = self.idx(x, y);
        let p = self.img.point(i);
        match self.avg1d(x + dx, y + dy, dx, dy, radius) {
            Err(r) => {
                if r < 0.0 {
                    0.0
                } else {
                    1.0
                }
            }
            Ok((q, qr)) => {
                let dd = d2(q, p);
                if dd <= ls.max_nb_d2 {
                    return 0.0;
                }
                let s = 1.0 - (ls.max_nb_d2 / dd).sqrt();
                if qr < self.img.range(i) { -s } else { s }
            }
        }
    }
}

const DIRS: [(i32, i32); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
const DIR_FLAGS: [u8; 4] = [OBSTACLE_LEFT, OBSTACLE_RIGHT, OBSTACLE_TOP, OBSTACLE_BOTTOM];

/// Runs the whole border extractor on `img`.
pub fn extract(img: &RangeImage, p: &BorderParams) -> Borders {
    let ctx = Ctx {
        img,
        w: img.width() as i32,
        h: img.height() as i32,
    };
    let (w, h) = (ctx.w, ctx.h);
    let n = img.len();
    // (a) local surfaces, in parallel by rows.
    let surface: Vec<Option<Local>> = (0..h)
        .into_par_iter()
        .flat_map_iter(|y| {
            let mut buf = LocalBuf::default();
            let ctx = &ctx;
            (0..w)
                .map(move |x| {
                    if ctx.valid(x, y) {
                        ctx.local_surface(x, y, p.pixel_radius_plane_extraction, &mut buf)
                    } else {
                        None
                    }
                })
                .collect::<Vec<_>>()
        })
        .collect();
    // (b) directional border scores: [left, right, top, bottom][pixel].
    let mut scores: [Vec<f32>; 4] = std::array::from_fn(|d| {
        let (dx, dy) = DIRS[d];
        (0..n)
            .into_par_iter()
            .map(|i| {
                let (x, y) = ((i as i32) % w, (i as i32) / w);
                match &surface[i] {
                    Some(ls) => ctx.distance_change_score(ls, x, y, dx, dy, p.pixel_radius_borders),
                    None => 0.0,
                }
            })
            .collect()
    });
    // (c) neighbour boost.
    let minp = p.minimum_border_probability;
    for s in scores.iter_mut() {
        let old = &*s;
        let new: Vec<f32> = (0..n)
            .into_par_iter()
            .map(|i| {
                let (x, y) = ((i as i32) % w, (i as i32) / w);
                let b = old[i];
                if b + 0.5 * (1.0 - b) < minp {
                    return b;
                }
                let (mut sum, mut cnt) = (0.0f32, 0.0f32);
                for y2 in y - 1..=y + 1 {
                    for x2 in x - 1..=x + 1 {
                        if ctx.inside(x2, y2) && !(x2 == x && y2 == y) {
                            sum += old[ctx.idx(x2, y2)];
                            cnt += 1.0;
                        }
                    }
                }
                let avg = sum / cnt;
                if avg * b < 0.0 {
                    b
                } else {
                    b + 0.5 * avg * (1.0 - b.abs())
                }
            })
            .collect();
        *s = new;
    }
    // (d) shadow borders, sequential in PCL's order (scores change in place).
    let mut shadow_idx = vec![[-1i64; 4]; n];
    let mut any_shadow = vec![false; n];
    for y in 0..h {
        for x in 0..w {
            let i = ctx.idx(x, y);
            for d in 0..4 {
                let (dx, dy) = DIRS[d];
                let od = d ^ 1;
                let b = scores[d][i];
                if b < minp {
                    continue;
                }
                if b == 1.0
                    && ctx.inside(x + dx, y + dy)
                    && img.range(ctx.idx(x + dx, y + dy)) == f32::INFINITY
                {
                    shadow_idx[i][d] = ctx.idx(x + dx, y + dy) as i64;
                    any_shadow[i] = true;
                    continue;
                }
                let mut best = 0.0f32;
                let mut found: i64 = -1;
                for k in 1..=p.pixel_radius_borders {
                    let (x2, y2) = (x + k * dx, y + k * dy);
                    if !ctx.inside(x2, y2) {
                        continue;
                    }
                    let v = scores[od][ctx.idx(x2, y2)];
                    if v < best {
                        best = v;
                        found = ctx.idx(x2, y2) as i64;
                    }
                }
                if found >= 0 {
                    let nb = b * 0.9f32.max(1.0 - (1.0 + best).powi(3));
                    scores[d][i] = nb;
                    if nb >= minp {
                        shadow_idx[i][d] = found;
                        any_shadow[i] = true;
                        continue;
                    }
                }
                scores[d][i] = 0.0;
            }
        }
    }
    // (e) non-maximum along the direction; obstacle / shadow / veil traits.
    let mut traits = vec![0u8; n];
    for y in 0..h {
        for x in 0..w {
            let i = ctx.idx(x, y);
            if !any_shadow[i] {
                continue;
            }
            for d in 0..4 {
                let sidx = shadow_idx[i][d];
                if sidx < 0 {
                    continue;
                }
                let (dx, dy) = DIRS[d];
                let s = &scores[d];
                let b = s[i];
                let is_max = 'm: {
                    if ctx.inside(x - dx, y - dy) && s[ctx.idx(x - dx, y - dy)] > b {
                        break 'm false;
                    }
                    for k in 1..=p.pixel_radius_borders {
                        let (x2, y2) = (x + k * dx, y + k * dy);
                        if !ctx.inside(x2, y2) {
                            continue;
                        }
                        let j = ctx.idx(x2, y2);
                        if j as i64 == sidx {
                            break 'm true;
                        }
                        if s[j] > b {
                            break 'm false;
                        }
                    }
                    true
                };
                if !is_max {
                    continue;
                }
                traits[i] |= OBSTACLE | DIR_FLAGS[d];
                let sidx = sidx as usize;
                traits[sidx] |= SHADOW;
                let step = dy * w + dx;
                let mut j = i as i64 + step as i64;
                while j != sidx as i64 && j >= 0 && (j as usize) < n {
                    traits[j as usize] |= VEIL;
                    j += step as i64;
                }
            }
        }
    }
    // (f) 3-D border directions, then their average over the window.
    let raw_dir: Vec<Option<[f32; 3]>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let t = traits[i];
            if t & OBSTACLE == 0 {
                return None;
            }
            let mut dx = 0;
            let mut dy = 0;
            if t & OBSTACLE_RIGHT != 0 {
                dx += 1;
            }
            if t & OBSTACLE_LEFT != 0 {
                dx -= 1;
            }
            if t & OBSTACLE_TOP != 0 {
                dy -= 1;
            }
            if t & OBSTACLE_BOTTOM != 0 {
                dy += 1;
            }
            if dx == 0 && dy == 0 {
                return None;
            }
            let (x, y) = ((i as i32) % w, (i as i32) / w);
            let pt = img.point(i);
            let mut nbp = img.point_at((x + dx) as f32, (y + dy) as f32, img.range(i));
            if let Some(ls) = &surface[i] {
                let view = nbp;
                let lambda = dot(ls.normal, ls.mean) / dot(ls.normal, view);
                nbp = view.map(|c| lambda * c);
            }
            let d = [nbp[0] - pt[0], nbp[1] - pt[1], nbp[2] - pt[2]];
            let l = dot(d, d).sqrt();
            Some(d.map(|c| c / l))
        })
        .collect();
    let rad = p.pixel_radius_border_direction;
    let min_w = rad + 1;
    let min_cos = (120.0f32).to_radians().cos();
    let border_dir: Vec<Option<[f32; 3]>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let bd = raw_dir[i]?;
            let (x, y) = ((i as i32) % w, (i as i32) / w);
            let mut avg = bd;
            let mut wsum = 1.0f32;
            let ls = surface[i].as_ref()?;
            for y2 in (y - rad).max(0)..=(y + rad).min(h - 1) {
                for x2 in (x - rad).max(0)..=(x + rad).min(w - 1) {
                    let j = ctx.idx(x2, y2);
                    if j == i {
                        continue;
                    }
                    let Some(nd) = raw_dir[j] else { continue };
                    if dot(nd, bd) < min_cos {
                        continue;
                    }
                    let between = ctx.distance_change_score(ls, x, y, x2 - x, y2 - y, 1);
                    if between.abs() >= 0.95 * minp {
                        continue;
                    }
                    for a in 0..3 {
                        avg[a] += nd[a];
                    }
                    wsum += 1.0;
                }
            }
            if (wsum.round() as i32) < min_w {
                return None;
            }
            let l = dot(avg, avg).sqrt();
            Some(avg.map(|c| c / l))
        })
        .collect();
    // (g) surface change.
    let prc = p.pixel_radius_principal_curvature;
    let sc: Vec<(f32, [f32; 3])> = (0..n)
        .into_par_iter()
        .map(|i| {
            let none = (0.0, [0.0; 3]);
            if traits[i] & (VEIL | SHADOW) != 0 {
                return none;
            }
            if let Some(d) = border_dir[i] {
                return (1.0, d);
            }
            if surface[i].is_none() {
                return none;
            }
            let (x, y) = ((i as i32) % w, (i as i32) / w);
            let mut beams = [true; 9];
            beams[4] = false;
            let mut arr = [[0.0f32; 3]; 64];
            let mut cnt = 0usize;
            for step in 1..=prc {
                let mut b = 0;
                for oy in [-1, 0, 1] {
                    for ox in [-1, 0, 1] {
                        let beam = b;
                        b += 1;
                        if !beams[beam] {
                            continue;
                        }
                        let (x2, y2) = (x + ox * step, y + oy * step);
                        if !ctx.valid(x2, y2) {
                            continue;
                        }
                        let j = ctx.idx(x2, y2);
                        if traits[j] & (VEIL | SHADOW) != 0 {
                            beams[beam] = false;
                            continue;
                        }
                        if let Some(ls2) = &surface[j]
                            && cnt < arr.len()
                        {
                            arr[cnt] = ls2.normal;
                            cnt += 1;
                        }
                    }
                }
            }
            let Some((_, vals, vecs)) = pca(arr[..cnt].iter(), [0.0; 3]) else {
                return none;
            };
            let mag = vals[2].max(0.0).sqrt() as f32;
            let v = vecs[2];
            let dir = [v[0] as f32, v[1] as f32, v[2] as f32];
            if !mag.is_finite() || !dir.iter().all(|c| c.is_finite()) {
                return none;
            }
            (mag, dir)
        })
        .collect();
    let (scores, directions) = sc.into_iter().unzip();
    Borders {
        traits,
        scores,
        directions,
    }
}
