//! Exact ray casting against triangle soups: a bounding-volume hierarchy (BVH) built with the
//! binned surface-area heuristic, and closest-hit / any-hit queries.
//!
//! This module is generic: it knows nothing about trees, apples or sensors. A caller builds a
//! [`Bvh`] once from its triangles (each triangle keeps its index in the input slice, so the caller
//! can look up its own per-triangle data — class, colour, normals — from [`Hit::triangle`]), then
//! casts as many rays as it likes, from as many threads as it likes (`Bvh` is `Sync`; queries take
//! `&self` and allocate nothing on the heap).
//!
//! ```
//! use pomona::synth::raycast::{Bvh, Ray};
//! let tris = vec![[[0.0, -1.0, -1.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]]];
//! let bvh = Bvh::build(tris);
//! let hit = bvh.closest_hit(&Ray::new([-2.0, 0.0, 0.0], [1.0, 0.0, 0.0]), 0.0, f64::INFINITY);
//! assert!((hit.unwrap().t - 2.0).abs() < 1e-12);
//! ```
//!
//! Intersection is Möller–Trumbore in f64; both faces of a triangle are hit (leaves are seen from
//! both sides). Results are exact up to rounding and independent of thread count or order.

use crate::vec3::{cross, dot, sub};

/// A triangle as three vertices.
pub type Triangle = [[f64; 3]; 3];

/// A ray `origin + t · dir` (the direction need not be unit; `t` is then in units of `|dir|`).
#[derive(Debug, Clone, Copy)]
pub struct Ray {
    /// Start point.
    pub origin: [f64; 3],
    /// Direction.
    pub dir: [f64; 3],
    inv: [f64; 3],
}

impl Ray {
    /// A ray from `origin` along `dir` (precomputes the reciprocal direction for box tests).
    pub fn new(origin: [f64; 3], dir: [f64; 3]) -> Ray {
        Ray {
            origin,
            dir,
            inv: [1.0 / dir[0], 1.0 / dir[1], 1.0 / dir[2]],
        }
    }

    /// The point at parameter `t`.
    pub fn at(&self, t: f64) -> [f64; 3] {
        [
            self.origin[0] + t * self.dir[0],
            self.origin[1] + t * self.dir[1],
            self.origin[2] + t * self.dir[2],
        ]
    }
}

/// The closest intersection of a ray with the triangles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit point.
    pub t: f64,
    /// Index of the triangle in the slice given to [`Bvh::build`].
    pub triangle: usize,
    /// Barycentric coordinate of vertex 1 (the hit is `(1−u−v)·v0 + u·v1 + v·v2`).
    pub u: f64,
    /// Barycentric coordinate of vertex 2.
    pub v: f64,
}

#[derive(Debug, Clone, Copy)]
struct Aabb {
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        lo: [f64::INFINITY; 3],
        hi: [f64::NEG_INFINITY; 3],
    };

    fn grow_point(&mut self, p: &[f64; 3]) {
        for ((lo, hi), v) in self.lo.iter_mut().zip(self.hi.iter_mut()).zip(p) {
            *lo = lo.min(*v);
            *hi = hi.max(*v);
        }
    }

    fn grow(&mut self, b: &Aabb) {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(b.lo[a]);
            self.hi[a] = self.hi[a].max(b.hi[a]);
        }
    }

    fn area(&self) -> f64 {
        let d = [
            self.hi[0] - self.lo[0],
            self.hi[1] - self.lo[1],
            self.hi[2] - self.lo[2],
        ];
        if d[0] < 0.0 {
            return 0.0;
        }
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    }

    /// Slab test; returns the entry parameter when the box is hit within `[t0, t1]`.
    #[inline]
    fn hit(&self, r: &Ray, t0: f64, t1: f64) -> Option<f64> {
        let mut tmin = t0;
        let mut tmax = t1;
        for a in 0..3 {
            let ta = (self.lo[a] - r.origin[a]) * r.inv[a];
            let tb = (self.hi[a] - r.origin[a]) * r.inv[a];
            let (n, f) = if ta <= tb { (ta, tb) } else { (tb, ta) };
            // NaN (0 · ∞ for rays in the slab plane) leaves the interval unchanged.
            if n > tmin {
                tmin = n;
            }
            if f < tmax {
                tmax = f;
            }
            if tmin > tmax {
                return None;
            }
        }
        Some(tmin)
    }
}

#[derive(Debug, Clone, Copy)]
struct Node {
    bounds: Aabb,
    /// Leaf: first index into `order`; inner: index of the right child (the left child
    /// follows its parent: depth-first layout).
    start: u32,
    /// Leaf: number of triangles (> 0); inner: 0.
    count: u32,
}

/// A bounding-volume hierarchy over triangles (binned SAH, up to 4 triangles per leaf).
#[derive(Debug, Clone)]
pub struct Bvh {
    tris: Vec<Triangle>,
    order: Vec<u32>,
    nodes: Vec<Node>,
}

const BINS: usize = 16;
const LEAF_SIZE: usize = 4;

impl Bvh {
    /// Builds the hierarchy. Degenerate triangles are kept (they are never hit). Large subtrees
    /// are built in parallel; the result does not depend on the thread count.
    pub fn build(tris: Vec<Triangle>) -> Bvh {
        let n = tris.len();
        let mut boxes = Vec::with_capacity(n);
        let mut centroids = Vec::with_capacity(n);
        for t in &tris {
            let mut b = Aabb::EMPTY;
            for p in t {
                b.grow_point(p);
            }
            boxes.push(b);
            centroids.push([
                (t[0][0] + t[1][0] + t[2][0]) / 3.0,
                (t[0][1] + t[1][1] + t[2][1]) / 3.0,
                (t[0][2] + t[1][2] + t[2][2]) / 3.0,
            ]);
        }
        let mut order: Vec<u32> = (0..n as u32).collect();
        let nodes = if n == 0 {
            vec![Node {
                bounds: Aabb::EMPTY,
                start: 0,
                count: 0,
            }]
        } else {
            let ctx = BuildCtx {
                boxes: &boxes,
                centroids: &centroids,
            };
            ctx.build_par(&mut order, 0)
        };
        Bvh { tris, order, nodes }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// True when there are no triangles.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The triangles, in input order.
    pub fn triangles(&self) -> &[Triangle] {
        &self.tris
    }

    /// The closest hit with `t` in `(t_min, t_max)`, if any.
    pub fn closest_hit(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<Hit> {
        if self.tris.is_empty() {
            return None;
        }
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        let mut stack = [0u32; 128];
        let mut sp = 0usize;
        let mut ni = 0usize;
        self.nodes[0].bounds.hit(ray, t_min, t_best)?;
        loop {
            let node = &self.nodes[ni];
            if node.count > 0 {
                let s = node.start as usize;
                for &ti in &self.order[s..s + node.count as usize] {
                    if let Some((t, u, v)) = intersect(&self.tris[ti as usize], ray, t_min, t_best)
                    {
                        // `intersect` only accepts t < t_best, so this is strictly closer; ties
                        // keep the first found, and traversal order depends only on the ray.
                        {
                            t_best = t;
                            best = Some(Hit {
                                t,
                                triangle: ti as usize,
                                u,
                                v,
                            });
                        }
                    }
                }
            } else {
                let l = ni + 1;
                let r = node.start as usize;
                let tl = self.nodes[l].bounds.hit(ray, t_min, t_best);
                let tr = self.nodes[r].bounds.hit(ray, t_min, t_best);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, r) } else { (r, l) };
                        if sp < stack.len() {
                            stack[sp] = far as u32;
                            sp += 1;
                        }
                        ni = near;
                        continue;
                    }
                    (Some(_), None) => {
                        ni = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        ni = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            // Pop the next node that can still hold a closer hit.
            loop {
                if sp == 0 {
                    return best;
                }
                sp -= 1;
                let cand = stack[sp] as usize;
                if self.nodes[cand].bounds.hit(ray, t_min, t_best).is_some() {
                    ni = cand;
                    break;
                }
            }
        }
    }

    /// True when any triangle is hit with `t` in `(t_min, t_max)` (shadow rays; stops at the first).
    pub fn any_hit(&self, ray: &Ray, t_min: f64, t_max: f64) -> bool {
        if self.tris.is_empty() {
            return false;
        }
        let mut stack = [0u32; 128];
        let mut sp = 1usize;
        stack[0] = 0;
        while sp > 0 {
            sp -= 1;
            let ni = stack[sp] as usize;
            let node = &self.nodes[ni];
            if node.bounds.hit(ray, t_min, t_max).is_none() {
                continue;
            }
            if node.count > 0 {
                let s = node.start as usize;
                for &ti in &self.order[s..s + node.count as usize] {
                    if intersect(&self.tris[ti as usize], ray, t_min, t_max).is_some() {
                        return true;
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = node.start;
                stack[sp + 1] = ni as u32 + 1;
                sp += 2;
            }
        }
        false
    }
}

/// Shared read-only data of a build.
struct BuildCtx<'a> {
    boxes: &'a [Aabb],
    centroids: &'a [[f64; 3]],
}

/// Subtrees larger than this are built on two threads.
const PAR_THRESHOLD: usize = 8192;

impl BuildCtx<'_> {
    /// Bounds, and the split (or `None` for a leaf) of `idx`; partitions `idx` in place and
    /// returns the size of the left part.
    fn split(&self, idx: &mut [u32]) -> (Aabb, Option<usize>) {
        let mut bounds = Aabb::EMPTY;
        let mut cb = Aabb::EMPTY;
        for &i in idx.iter() {
            bounds.grow(&self.boxes[i as usize]);
            cb.grow_point(&self.centroids[i as usize]);
        }
        if idx.len() <= LEAF_SIZE {
            return (bounds, None);
        }
        let Some((axis, pos)) = best_split(idx, self.boxes, self.centroids, &cb, bounds.area())
        else {
            return (bounds, None);
        };
        let mut m = 0;
        for k in 0..idx.len() {
            if self.centroids[idx[k] as usize][axis] < pos {
                idx.swap(k, m);
                m += 1;
            }
        }
        if m == 0 || m == idx.len() {
            m = idx.len() / 2;
        }
        (bounds, Some(m))
    }

    /// Builds the subtree over `idx` (whose first element is `order[base]`) as a depth-first
    /// node list with local indices.
    fn build_par(&self, idx: &mut [u32], base: usize) -> Vec<Node> {
        if idx.len() <= PAR_THRESHOLD {
            let mut nodes = Vec::with_capacity(idx.len() / 2 + 1);
            self.build_seq(idx, base, &mut nodes);
            return nodes;
        }
        let (bounds, split) = self.split(idx);
        let Some(m) = split else {
            return vec![Node {
                bounds,
                start: base as u32,
                count: idx.len() as u32,
            }];
        };
        let (li, ri) = idx.split_at_mut(m);
        let (left, right) =
            rayon::join(|| self.build_par(li, base), || self.build_par(ri, base + m));
        let mut nodes = Vec::with_capacity(1 + left.len() + right.len());
        nodes.push(Node {
            bounds,
            start: (1 + left.len()) as u32,
            count: 0,
        });
        let right_off = 1 + left.len();
        for (sub, off) in [(left, 1usize), (right, right_off)] {
            nodes.extend(sub.into_iter().map(|mut n| {
                if n.count == 0 {
                    n.start += off as u32;
                }
                n
            }));
        }
        nodes
    }

    /// Sequential depth-first build appending to `nodes` (indices relative to `nodes[0]`).
    fn build_seq(&self, idx: &mut [u32], base: usize, nodes: &mut Vec<Node>) {
        let me = nodes.len();
        let (bounds, split) = self.split(idx);
        nodes.push(Node {
            bounds,
            start: base as u32,
            count: idx.len() as u32,
        });
        if let Some(m) = split {
            nodes[me].count = 0;
            let (li, ri) = idx.split_at_mut(m);
            self.build_seq(li, base, nodes);
            nodes[me].start = nodes.len() as u32;
            self.build_seq(ri, base + m, nodes);
        }
    }
}

/// Chooses the SAH-best (axis, centroid position) split, or `None` when a leaf is cheaper.
fn best_split(
    idx: &[u32],
    boxes: &[Aabb],
    centroids: &[[f64; 3]],
    cb: &Aabb,
    parent_area: f64,
) -> Option<(usize, f64)> {
    let mut lo = [0.0; 3];
    let mut scale = [0.0; 3];
    let mut usable = [false; 3];
    for axis in 0..3 {
        lo[axis] = cb.lo[axis];
        let ext = cb.hi[axis] - lo[axis];
        usable[axis] = ext > 0.0;
        scale[axis] = if ext > 0.0 { BINS as f64 / ext } else { 0.0 };
    }
    // One pass over the triangles bins all three axes.
    let mut bin_box = [[Aabb::EMPTY; BINS]; 3];
    let mut bin_n = [[0usize; BINS]; 3];
    for &i in idx {
        let c = &centroids[i as usize];
        let bx = &boxes[i as usize];
        for axis in 0..3 {
            let b = (((c[axis] - lo[axis]) * scale[axis]) as usize).min(BINS - 1);
            bin_n[axis][b] += 1;
            bin_box[axis][b].grow(bx);
        }
    }
    let mut best: Option<(f64, usize, f64)> = None;
    for axis in 0..3 {
        if !usable[axis] {
            continue;
        }
        let (bin_box, bin_n) = (&bin_box[axis], &bin_n[axis]);
        // Sweep from the right to get suffix areas and counts.
        let mut right_area = [0.0; BINS];
        let mut right_n = [0usize; BINS];
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for b in (1..BINS).rev() {
            acc.grow(&bin_box[b]);
            cnt += bin_n[b];
            right_area[b] = acc.area();
            right_n[b] = cnt;
        }
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for b in 0..BINS - 1 {
            acc.grow(&bin_box[b]);
            cnt += bin_n[b];
            if cnt == 0 || right_n[b + 1] == 0 {
                continue;
            }
            let cost = acc.area() * cnt as f64 + right_area[b + 1] * right_n[b + 1] as f64;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, lo[axis] + (b + 1) as f64 / scale[axis]));
            }
        }
    }
    let (cost, axis, pos) = best?;
    // Leaf cost: intersect every triangle; inner cost: traversal + children (in area units).
    let leaf_cost = parent_area * idx.len() as f64;
    if idx.len() <= 16 && cost + parent_area >= leaf_cost {
        return None;
    }
    Some((axis, pos))
}

/// Möller–Trumbore ray/triangle intersection (two-sided). Returns `(t, u, v)`.
#[inline]
pub fn intersect(tri: &Triangle, r: &Ray, t_min: f64, t_max: f64) -> Option<(f64, f64, f64)> {
    let e1 = sub(tri[1], tri[0]);
    let e2 = sub(tri[2], tri[0]);
    let p = cross(r.dir, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(r.origin, tri[0]);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(r.dir, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = dot(e2, q) * inv;
    (t > t_min && t < t_max).then_some((t, u, v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Oracle: brute force over every triangle must agree with the BVH on random rays.
    #[test]
    fn bvh_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut tris = Vec::new();
        for _ in 0..2000 {
            let c: [f64; 3] = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let mut t = [[0.0; 3]; 3];
            for v in &mut t {
                for a in 0..3 {
                    v[a] = c[a] + rng.random_range(-0.05..0.05);
                }
            }
            tris.push(t);
        }
        let bvh = Bvh::build(tris.clone());
        for _ in 0..500 {
            let o = [
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                -3.0,
            ];
            let d = [
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                1.0,
            ];
            let ray = Ray::new(o, d);
            let mut brute: Option<(f64, usize)> = None;
            for (i, t) in tris.iter().enumerate() {
                if let Some((tt, _, _)) = intersect(t, &ray, 0.0, f64::INFINITY)
                    && brute.is_none_or(|(b, _)| tt < b)
                {
                    brute = Some((tt, i));
                }
            }
            let got = bvh.closest_hit(&ray, 0.0, f64::INFINITY);
            assert_eq!(got.map(|h| h.triangle), brute.map(|b| b.1));
            assert_eq!(bvh.any_hit(&ray, 0.0, f64::INFINITY), brute.is_some());
        }
    }
}
