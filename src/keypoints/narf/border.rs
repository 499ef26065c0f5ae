//! Border extraction and surface-change scores on a range image, as PCL's
//! `RangeImageBorderExtractor` (ALGORITHMS.md §4.1.2, steps a–g).
//!
//! Obstacle borders are pixels whose neighbours in one image direction jump away from the local
//! surface; the far side is the *shadow* border and the pixels in between are *veil* points.
//! Every non-veil, non-shadow pixel gets a surface-change score: 1 with the 3-D border direction
//! on borders, otherwise sqrt(λ_max) of the covariance of the neighbours' normals (the main
//! principal curvature) with its direction.

use super::RangeImage;
use crate::normals::eigen3::{eigvec_from_rows, sym_eigen3};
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

/// Local plane of a pixel (step a).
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

/// Sample moments about an origin, accumulated in f32 (the samples are offsets from a point
/// near them, so the second-moment formula loses no precision that matters here).
#[derive(Default, Clone, Copy)]
struct Moments {
    n: u32,
    s: [f32; 3],
    /// xx, xy, xz, yy, yz, zz.
    ss: [f32; 6],
}

impl Moments {
    #[inline]
    fn add(&mut self, d: [f32; 3]) {
        self.n += 1;
        for a in 0..3 {
            self.s[a] += d[a];
        }
        self.ss[0] += d[0] * d[0];
        self.ss[1] += d[0] * d[1];
        self.ss[2] += d[0] * d[2];
        self.ss[3] += d[1] * d[1];
        self.ss[4] += d[1] * d[2];
        self.ss[5] += d[2] * d[2];
    }

    /// (mean offset, covariance upper triangle xx, xy, xz, yy, yz, zz), 1/n, in f64.
    #[inline]
    fn covariance(&self) -> ([f64; 3], [f64; 6]) {
        let inv = 1.0 / f64::from(self.n);
        let m = self.s.map(|v| f64::from(v) * inv);
        let ss = self.ss.map(|v| f64::from(v) * inv);
        (
            m,
            [
                ss[0] - m[0] * m[0],
                ss[1] - m[0] * m[1],
                ss[2] - m[0] * m[2],
                ss[3] - m[1] * m[1],
                ss[4] - m[1] * m[2],
                ss[5] - m[2] * m[2],
            ],
        )
    }
}

/// Unit eigenvector of the smallest eigenvalue of the symmetric matrix `c` (upper triangle
/// xx, xy, xz, yy, yz, zz), sign arbitrary; `None` for the zero or a non-finite matrix.
///
/// The closed form of [`crate::normals::eigen3::sym_eigen3`] (Eberly 2014) reduced to what the
/// local plane needs: λ0 from the trigonometric solution of the characteristic cubic of the
/// scaled matrix, then the longest cross product of two rows of A − λ0·I. Where λ0 is a
/// double eigenvalue the plane normal is undefined anyway.
fn smallest_eigvec(c: &[f64; 6]) -> Option<[f64; 3]> {
    let scale = c.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    let inv = 1.0 / scale;
    let [a00, a01, a02, a11, a12, a22] = c.map(|v| v * inv);
    let off = a01 * a01 + a02 * a02 + a12 * a12;
    if off == 0.0 {
        // Diagonal: the axis of the smallest entry (the last one among equals, as sym_eigen3).
        let k = if a00 < a11 && a00 < a22 {
            0
        } else if a11 < a00 && a11 < a22 {
            1
        } else {
            2
        };
        let mut e = [0.0; 3];
        e[k] = 1.0;
        return Some(e);
    }
    let q = (a00 + a11 + a22) / 3.0;
    let (b00, b11, b22) = (a00 - q, a11 - q, a22 - q);
    let p = ((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off) / 6.0).sqrt();
    let c00 = b11 * b22 - a12 * a12;
    let c01 = a01 * b22 - a12 * a02;
    let c02 = a01 * a12 - b11 * a02;
    let det = (b00 * c00 - a01 * c01 + a02 * c02) / (p * p * p);
    let angle = (det * 0.5).clamp(-1.0, 1.0).acos() / 3.0;
    let lambda = q + p * 2.0 * (angle + 2.0 * std::f64::consts::PI / 3.0).cos();
    let a = [[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]];
    let e = eigvec_from_rows(&a, lambda);
    (e != [0.0; 3] && e.iter().all(|v| v.is_finite())).then_some(e)
}

/// The k-th smallest (1-based, 1 ≤ k ≤ K) of the non-NaN values `v` (k ≤ v.len()).
///
/// Branch-free insertion into the sorted K smallest: a compare-exchange chain per value, which
/// the compiler unrolls for a constant K. Data-dependent branches mispredicted often here (the
/// order of the window distances is irregular on slanted surfaces).
#[inline]
fn kth_smallest<const K: usize>(v: &[f32], k: usize) -> f32 {
    let mut best = [f32::INFINITY; K];
    for &d in v {
        let mut x = d;
        for b in best.iter_mut() {
            let lo = if *b < x { *b } else { x };
            x = if *b < x { x } else { *b };
            *b = lo;
        }
    }
    best[k - 1]
}

/// Reused buffers of [`Ctx::local_surface`]: the window offsets in order of increasing
/// pixel distance, and per valid window pixel its offset from the centre point and squared
/// distance.
struct LocalBuf {
    offsets: Vec<(i32, i32)>,
    k: usize,
    d2: Vec<f32>,
    rel: Vec<[f32; 3]>,
    sel: Vec<f32>,
}

impl LocalBuf {
    /// Buffers for the (2·radius + 1)² window; k = (radius/step + 1)² with step =
    /// max(1, radius/2), PCL's number of neighbours for δ.
    fn new(radius: i32) -> Self {
        let mut offsets: Vec<(i32, i32)> = (-radius..=radius)
            .flat_map(|oy| (-radius..=radius).map(move |ox| (ox, oy)))
            .collect();
        // Near pixels first: the k smallest distances are then mostly found early, so the
        // insertion below rarely runs for the outer ring.
        offsets.sort_by_key(|&(ox, oy)| (ox.abs().max(oy.abs()), ox * ox + oy * oy));
        let step = (radius / 2).max(1);
        let k = (((radius / step) + 1) * ((radius / step) + 1)) as usize;
        let m = offsets.len();
        LocalBuf {
            offsets,
            k,
            d2: vec![0.0; m],
            rel: vec![[0.0; 3]; m],
            sel: Vec::new(),
        }
    }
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

    /// Local plane of the valid pixel (x, y) (PCL `getSurfaceInformation`): the k-th smallest
    /// squared distance δ² in the window of `buf` (k = `buf.k`), the normal of the PCA of the
    /// window points within 4δ² (toward the sensor) and their mean.
    fn local_surface(&self, x: i32, y: i32, buf: &mut LocalBuf) -> Option<Local> {
        let p = self.img.point(self.idx(x, y));
        let k = buf.k;
        let mut cnt = 0usize;
        for &(ox, oy) in &buf.offsets {
            let (x2, y2) = (x + ox, y + oy);
            if !self.valid(x2, y2) {
                continue;
            }
            let q = self.img.point(self.idx(x2, y2));
            let r = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            buf.d2[cnt] = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
            buf.rel[cnt] = r;
            cnt += 1;
        }
        let kk = k.min(cnt);
        if kk == 0 {
            return None;
        }
        let d2s = &buf.d2[..cnt];
        let max_nb_d2 = match k {
            9 => kth_smallest::<9>(d2s, kk),
            1..=16 => kth_smallest::<16>(d2s, kk),
            _ => {
                buf.sel.clear();
                buf.sel.extend_from_slice(d2s);
                *buf.sel
                    .select_nth_unstable_by(kk - 1, |a, b| a.total_cmp(b))
                    .1
            }
        };
        let lim = 4.0 * max_nb_d2;
        let mut m = Moments::default();
        for (r, &d) in buf.rel[..cnt].iter().zip(&buf.d2[..cnt]) {
            if d <= lim {
                m.add(*r);
            }
        }
        if m.n < 3 {
            return None;
        }
        let (mo, cov) = m.covariance();
        let v = smallest_eigvec(&cov)?;
        let mut n = v.map(|c| c as f32);
        if !n.iter().all(|c| c.is_finite()) || dot(n, n) == 0.0 {
            return None;
        }
        // Toward the sensor at the origin.
        if dot(n, [-p[0], -p[1], -p[2]]) < 0.0 {
            n = n.map(|c| -c);
        }
        Some(Local {
            normal: n,
            mean: [0, 1, 2].map(|a| (f64::from(p[a]) + mo[a]) as f32),
            max_nb_d2,
        })
    }

    /// PCL `get1dPointAverage` starting at (x, y): `Err(+∞ or −∞)` or (point, range).
    #[inline]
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

    /// PCL `getNeighborDistanceChangeScore` of the pixel (x, y) with δ² = `max_nb_d2`.
    #[inline]
    fn distance_change_score(
        &self,
        max_nb_d2: f32,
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
                if dd <= max_nb_d2 {
                    return 0.0;
                }
                let s = 1.0 - (max_nb_d2 / dd).sqrt();
                if qr < self.img.range(i) { -s } else { s }
            }
        }
    }
}

const DIRS: [(i32, i32); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
const DIR_FLAGS: [u8; 4] = [OBSTACLE_LEFT, OBSTACLE_RIGHT, OBSTACLE_TOP, OBSTACLE_BOTTOM];

/// Runs the whole border extractor on `img` (every surface-change score computed).
pub fn extract(img: &RangeImage, p: &BorderParams) -> Borders {
    extract_with_floor(img, p, 0.0)
}

/// [`extract`], except that a principal-curvature score (step g) that is provably below
/// `score_floor` is returned as 0 with a zero direction, without its eigen-decomposition.
///
/// NARF ignores surface changes below `min_surface_change_score`, so [`super::narf_keypoints`]
/// passes that value and gets the same keypoints for less work. The test is exact: the score
/// is sqrt(λ_max) of the normals' covariance and λ_max ≤ its trace, so a trace below
/// score_floor² (with a 10⁻³ relative margin for rounding) rules the score out. Border pixels
/// (score 1) are unaffected.
pub fn extract_with_floor(img: &RangeImage, p: &BorderParams, score_floor: f32) -> Borders {
    let ctx = Ctx {
        img,
        w: img.width() as i32,
        h: img.height() as i32,
    };
    let (w, h) = (ctx.w, ctx.h);
    let wu = w as usize;
    let n = img.len();
    let rpe = p.pixel_radius_plane_extraction;
    // (a) local surfaces, in parallel by rows: the normal and δ² (< 0 where undefined).
    let mut normals = vec![[0.0f32; 3]; n];
    let mut nb_d2 = vec![-1.0f32; n];
    normals
        .par_chunks_mut(wu)
        .zip(nb_d2.par_chunks_mut(wu))
        .enumerate()
        .for_each_init(
            || LocalBuf::new(rpe),
            |buf, (y, (nrow, drow))| {
                let y = y as i32;
                for x in 0..w {
                    if !img.is_valid(ctx.idx(x, y)) {
                        continue;
                    }
                    if let Some(ls) = ctx.local_surface(x, y, buf) {
                        nrow[x as usize] = ls.normal;
                        drow[x as usize] = ls.max_nb_d2;
                    }
                }
            },
        );
    let has_surface = |i: usize| nb_d2[i] >= 0.0;
    // (b) directional border scores [left, right, top, bottom] per pixel.
    let rb = p.pixel_radius_borders;
    let mut raw = vec![[0.0f32; 4]; n];
    raw.par_chunks_mut(wu).enumerate().for_each(|(y, row)| {
        let y = y as i32;
        for x in 0..w {
            let i = ctx.idx(x, y);
            if !has_surface(i) {
                continue;
            }
            let md = nb_d2[i];
            let s = &mut row[x as usize];
            for (d, &(dx, dy)) in DIRS.iter().enumerate() {
                s[d] = ctx.distance_change_score(md, x, y, dx, dy, rb);
            }
        }
    });
    // (c) neighbour boost.
    let minp = p.minimum_border_probability;
    let mut scores = vec![[0.0f32; 4]; n];
    scores.par_chunks_mut(wu).enumerate().for_each(|(y, row)| {
        let y = y as i32;
        for x in 0..w {
            let i = ctx.idx(x, y);
            let out = &mut row[x as usize];
            for d in 0..4 {
                let b = raw[i][d];
                out[d] = b;
                if b + 0.5 * (1.0 - b) < minp {
                    continue;
                }
                let (mut sum, mut cnt) = (0.0f32, 0.0f32);
                for y2 in y - 1..=y + 1 {
                    for x2 in x - 1..=x + 1 {
                        if ctx.inside(x2, y2) && !(x2 == x && y2 == y) {
                            sum += raw[ctx.idx(x2, y2)][d];
                            cnt += 1.0;
                        }
                    }
                }
                let avg = sum / cnt;
                if avg * b >= 0.0 {
                    out[d] = b + 0.5 * avg * (1.0 - b.abs());
                }
            }
        }
    });
    drop(raw);
    // (d) shadow borders, sequential in PCL's order (scores change in place).
    let mut shadow_idx: Vec<(usize, [i64; 4])> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let i = ctx.idx(x, y);
            let mut sh = [-1i64; 4];
            let mut any = false;
            for d in 0..4 {
                let b = scores[i][d];
                if b < minp {
                    continue;
                }
                let (dx, dy) = DIRS[d];
                let od = d ^ 1;
                if b == 1.0
                    && ctx.inside(x + dx, y + dy)
                    && img.range(ctx.idx(x + dx, y + dy)) == f32::INFINITY
                {
                    sh[d] = ctx.idx(x + dx, y + dy) as i64;
                    any = true;
                    continue;
                }
                let mut best = 0.0f32;
                let mut found: i64 = -1;
                for k in 1..=rb {
                    let (x2, y2) = (x + k * dx, y + k * dy);
                    if !ctx.inside(x2, y2) {
                        continue;
                    }
                    let v = scores[ctx.idx(x2, y2)][od];
                    if v < best {
                        best = v;
                        found = ctx.idx(x2, y2) as i64;
                    }
                }
                if found >= 0 {
                    let nb = b * 0.9f32.max(1.0 - (1.0 + best).powi(3));
                    scores[i][d] = nb;
                    if nb >= minp {
                        sh[d] = found;
                        any = true;
                        continue;
                    }
                }
                scores[i][d] = 0.0;
            }
            if any {
                shadow_idx.push((i, sh));
            }
        }
    }
    // (e) non-maximum along the direction; obstacle / shadow / veil traits.
    let mut traits = vec![0u8; n];
    for &(i, sh) in &shadow_idx {
        let (x, y) = ((i % wu) as i32, (i / wu) as i32);
        for d in 0..4 {
            let sidx = sh[d];
            if sidx < 0 {
                continue;
            }
            let (dx, dy) = DIRS[d];
            let b = scores[i][d];
            let is_max = 'm: {
                if ctx.inside(x - dx, y - dy) && scores[ctx.idx(x - dx, y - dy)][d] > b {
                    break 'm false;
                }
                for k in 1..=rb {
                    let (x2, y2) = (x + k * dx, y + k * dy);
                    if !ctx.inside(x2, y2) {
                        continue;
                    }
                    let j = ctx.idx(x2, y2);
                    if j as i64 == sidx {
                        break 'm true;
                    }
                    if scores[j][d] > b {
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
    drop(scores);
    // (f) 3-D border directions of the obstacle pixels, then their average over the window.
    let obstacles: Vec<usize> = shadow_idx
        .iter()
        .map(|e| e.0)
        .filter(|&i| traits[i] & OBSTACLE != 0)
        .collect();
    let mut raw_dir: Vec<Option<[f32; 3]>> = vec![None; n];
    let dirs: Vec<(usize, Option<[f32; 3]>)> = obstacles
        .par_iter()
        .map_init(
            || LocalBuf::new(rpe),
            |buf, &i| {
                let t = traits[i];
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
                    return (i, None);
                }
                let (x, y) = ((i % wu) as i32, (i / wu) as i32);
                let pt = img.point(i);
                let mut nbp = img.point_at((x + dx) as f32, (y + dy) as f32, img.range(i));
                if has_surface(i)
                    && let Some(ls) = ctx.local_surface(x, y, buf)
                {
                    let view = nbp;
                    let lambda = dot(ls.normal, ls.mean) / dot(ls.normal, view);
                    nbp = view.map(|c| lambda * c);
                }
                let d = [nbp[0] - pt[0], nbp[1] - pt[1], nbp[2] - pt[2]];
                let l = dot(d, d).sqrt();
                (i, Some(d.map(|c| c / l)))
            },
        )
        .collect();
    for &(i, d) in &dirs {
        raw_dir[i] = d;
    }
    let rad = p.pixel_radius_border_direction;
    let min_w = rad + 1;
    let min_cos = (120.0f32).to_radians().cos();
    let border_dir: Vec<(usize, Option<[f32; 3]>)> = dirs
        .par_iter()
        .map(|&(i, bd)| {
            let Some(bd) = bd else { return (i, None) };
            if !has_surface(i) {
                return (i, None);
            }
            let (x, y) = ((i % wu) as i32, (i / wu) as i32);
            let mut avg = bd;
            let mut wsum = 1.0f32;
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
                    let between = ctx.distance_change_score(nb_d2[i], x, y, x2 - x, y2 - y, 1);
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
                return (i, None);
            }
            let l = dot(avg, avg).sqrt();
            (i, Some(avg.map(|c| c / l)))
        })
        .collect();
    drop(raw_dir);
    // (g) surface change: 1 on borders with a direction, otherwise the main principal
    // curvature of the normals along the beams.
    let prc = p.pixel_radius_principal_curvature;
    let floor2 = f64::from(score_floor).powi(2) * (1.0 - 1e-3);
    // What a beam does at each pixel: skip it (invalid, or no local plane), stop (veil or
    // shadow), or take its normal.
    const SKIP: u8 = 0;
    const STOP: u8 = 1;
    const TAKE: u8 = 2;
    let code: Vec<u8> = (0..n)
        .into_par_iter()
        .with_min_len(4096)
        .map(|i| {
            if !img.is_valid(i) {
                SKIP
            } else if traits[i] & (VEIL | SHADOW) != 0 {
                STOP
            } else if has_surface(i) {
                TAKE
            } else {
                SKIP
            }
        })
        .collect();
    let beam_dirs: [(i32, i32); 8] = [
        (-1, -1),
        (0, -1),
        (1, -1),
        (-1, 0),
        (1, 0),
        (-1, 1),
        (0, 1),
        (1, 1),
    ];
    let mut scores = vec![0.0f32; n];
    let mut directions = vec![[0.0f32; 3]; n];
    scores
        .par_chunks_mut(wu)
        .zip(directions.par_chunks_mut(wu))
        .enumerate()
        .for_each(|(y, (srow, drow))| {
            let y = y as i32;
            for x in 0..w {
                let i = ctx.idx(x, y);
                if code[i] != TAKE {
                    continue;
                }
                // Shifted by the pixel's own normal: the neighbours' normals are close to it.
                let o = normals[i];
                let mut open = [true; 8];
                let mut m = Moments::default();
                for step in 1..=prc {
                    for (beam, &(ox, oy)) in beam_dirs.iter().enumerate() {
                        if !open[beam] {
                            continue;
                        }
                        let (x2, y2) = (x + ox * step, y + oy * step);
                        if !ctx.inside(x2, y2) {
                            continue;
                        }
                        let j = ctx.idx(x2, y2);
                        match code[j] {
                            TAKE if m.n < 64 => {
                                let q = normals[j];
                                m.add([q[0] - o[0], q[1] - o[1], q[2] - o[2]]);
                            }
                            STOP => open[beam] = false,
                            _ => {}
                        }
                    }
                }
                if m.n < 3 {
                    continue;
                }
                let (_, c) = m.covariance();
                if c[0] + c[3] + c[5] < floor2 {
                    continue;
                }
                let e = sym_eigen3(&[[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]]);
                let mag = e.values[2].max(0.0).sqrt() as f32;
                let v = e.vectors[2];
                let dir = [v[0] as f32, v[1] as f32, v[2] as f32];
                if !mag.is_finite() || !dir.iter().all(|c| c.is_finite()) {
                    continue;
                }
                srow[x as usize] = mag;
                drow[x as usize] = dir;
            }
        });
    for &(i, d) in &border_dir {
        if let Some(d) = d
            && traits[i] & (VEIL | SHADOW) == 0
        {
            scores[i] = 1.0;
            directions[i] = d;
        }
    }
    Borders {
        traits,
        scores,
        directions,
    }
}
