//! Neighbour search: one k-d tree per cloud, shared by every stage that needs neighbours.
//!
//! [`NeighborIndex`] is a k-d tree built once over a cloud's positions. Two interchangeable
//! backends give identical results ([`Backend`]): a kiddo 6.3 `ImmutableKdTree`, and the
//! default, a compact bucket tree of our own ([`bucket_tree`]) chosen by measurement — kiddo's
//! kNN(31) was about 2× slower than Open3D's nanoflann on fragment.pcd, which made SOR and
//! normals slower than the peer. It answers the three query kinds of ALGORITHMS.md §0.3
//! ([`Search`]) exactly:
//!
//! - [`Search::Knn`]`(k)`: the min(k, N) nearest points. A query that is a cloud point gets
//!   itself back at distance 0.
//! - [`Search::Radius`]`(r)`: every point with d² < r² (strict, as Open3D/nanoflann).
//! - [`Search::Hybrid`]` { radius, max_nn }`: kNN(max_nn) first, then the prefix with d² < r²
//!   (the cap applies *before* the radius test, as Open3D's `KDTreeSearchParamHybrid`).
//!
//! Results are `(indices, sq_dists)`: **squared** distances, sorted by (sq_dist, index). Ties are
//! broken by index ascending, including a tie straddling the k-th boundary of a kNN query
//! (kiddo's own order among equal distances is arbitrary; this module fixes it up), so results
//! are exact and deterministic. The public API takes the plain radius in metres; it is squared
//! internally.
//!
//! Two ways to query:
//! - one point at a time with [`NeighborIndex::search_into`], which writes into a reusable
//!   [`NeighborBuf`] (no allocation once the buffer has grown);
//! - all points at once with [`NeighborIndex::neighborhoods`], which runs in parallel (rayon) and
//!   returns a compact CSR layout ([`Neighborhoods`]: offsets + indices + squared distances) that
//!   normals, FPFH, SOR and region growing can share.
//!
//! Non-finite points are left out of the tree (they are never anyone's neighbour), and a
//! non-finite query returns no neighbours.

mod bucket_tree;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use bucket_tree::BucketTree;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::num::NonZeroUsize;

/// Which neighbours a query returns (ALGORITHMS.md §0.3). Radii are in metres, never squared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Search {
    /// The min(k, N) nearest points, the query point itself included when it is in the cloud.
    Knn(usize),
    /// Every point with squared distance < r² (strict).
    Radius(f64),
    /// kNN(max_nn), then only the points with squared distance < radius².
    Hybrid {
        /// Radius in metres.
        radius: f64,
        /// Cap on the number of neighbours, applied before the radius test.
        max_nn: usize,
    },
}

impl Search {
    /// Checks the parameters: k ≥ 1, radius finite and > 0.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        match *self {
            Search::Knn(0) => bad("kNN search needs k >= 1".into()),
            Search::Radius(r) if !(r.is_finite() && r > 0.0) => {
                bad(format!("search radius must be finite and > 0, got {r}"))
            }
            Search::Hybrid { radius, .. } if !(radius.is_finite() && radius > 0.0) => bad(format!(
                "search radius must be finite and > 0, got {radius}"
            )),
            Search::Hybrid { max_nn: 0, .. } => bad("hybrid search needs max_nn >= 1".into()),
            _ => Ok(()),
        }
    }
}

impl std::fmt::Display for Search {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Search::Knn(k) => write!(f, "kNN({k})"),
            Search::Radius(r) => write!(f, "radius({r} m)"),
            Search::Hybrid { radius, max_nn } => write!(f, "hybrid({radius} m, max {max_nn})"),
        }
    }
}

/// Reusable result buffer for single queries: indices and squared distances, sorted by
/// (sq_dist, index). Reusing one buffer per thread avoids an allocation per query.
#[derive(Debug, Clone, Default)]
pub struct NeighborBuf {
    /// Point indices (rows of the indexed cloud).
    pub indices: Vec<usize>,
    /// Squared distances to the query, ascending.
    pub sq_dists: Vec<f64>,
    scratch: Vec<(f64, u32)>,
}

impl NeighborBuf {
    /// An empty buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of neighbours found by the last query.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// True when the last query found nothing.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    fn clear(&mut self) {
        self.indices.clear();
        self.sq_dists.clear();
        self.scratch.clear();
    }
}

/// All neighbourhoods of a set of queries in compressed-sparse-row form.
///
/// Neighbourhood `i` is `indices[offsets[i]..offsets[i + 1]]` with squared distances
/// `sq_dists[offsets[i]..offsets[i + 1]]`, sorted by (sq_dist, index). Indices are `u32` to halve
/// the memory of large clouds (kiddo indexes at most 2³² points anyway).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Neighborhoods {
    /// `len() + 1` offsets into `indices` / `sq_dists`; `offsets[0] = 0`.
    pub offsets: Vec<usize>,
    /// Concatenated neighbour indices.
    pub indices: Vec<u32>,
    /// Concatenated squared distances, parallel to `indices`.
    pub sq_dists: Vec<f64>,
}

impl Neighborhoods {
    /// Number of neighbourhoods (queries).
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// True when there are no neighbourhoods.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The neighbour indices of query `i`. Panics if `i >= len()` (a programming error).
    pub fn indices_of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i]..self.offsets[i + 1]]
    }

    /// The squared distances of query `i`, parallel to [`Self::indices_of`].
    pub fn sq_dists_of(&self, i: usize) -> &[f64] {
        &self.sq_dists[self.offsets[i]..self.offsets[i + 1]]
    }

    /// Number of neighbours of query `i`.
    pub fn count(&self, i: usize) -> usize {
        self.offsets[i + 1] - self.offsets[i]
    }

    /// Iterates over `(indices, sq_dists)` of every query in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = (&[u32], &[f64])> + '_ {
        self.offsets
            .windows(2)
            .map(|w| (&self.indices[w[0]..w[1]], &self.sq_dists[w[0]..w[1]]))
    }
}

/// Which k-d tree implementation a [`NeighborIndex`] uses. Results are identical; only speed
/// differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// Our bucket k-d tree (the default: fastest by measurement for kNN with k ≈ 20–100).
    #[default]
    Bucket,
    /// kiddo 6.3 `ImmutableKdTree`, with the k-th-boundary tie fix-up.
    Kiddo,
}

enum Tree {
    Bucket(BucketTree),
    Kiddo(ImmutableKdTree<f64, 3>),
}

/// A k-d tree over one cloud's positions, built once and queried by every stage.
pub struct NeighborIndex {
    tree: Tree,
    /// Number of points of the indexed cloud (finite or not).
    n_points: usize,
    /// Number of finite (indexed) points.
    n_indexed: usize,
    /// Tree item → cloud row, when some rows were non-finite and left out.
    map: Option<Vec<u32>>,
}

impl std::fmt::Debug for NeighborIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NeighborIndex")
            .field("n_points", &self.n_points)
            .field("n_indexed", &self.n_indexed)
            .finish()
    }
}

fn is_finite3(p: &[f64; 3]) -> bool {
    p[0].is_finite() && p[1].is_finite() && p[2].is_finite()
}

#[inline]
fn cmp_pair(a: &(f64, u32), b: &(f64, u32)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

impl NeighborIndex {
    /// Builds the tree over `positions`. Non-finite rows are skipped (never returned as
    /// neighbours). Errors when there are more than `u32::MAX` points.
    pub fn new(positions: &[[f64; 3]]) -> Result<Self> {
        Self::with_backend(positions, Backend::default())
    }

    /// As [`Self::new`] with an explicit backend.
    pub fn with_backend(positions: &[[f64; 3]], backend: Backend) -> Result<Self> {
        if positions.len() > u32::MAX as usize {
            return Err(Error::InvalidInput(format!(
                "{} points exceed the neighbour index limit of {}",
                positions.len(),
                u32::MAX
            )));
        }
        let all_finite = positions.iter().all(is_finite3);
        let (tree, map, n_indexed) = if all_finite {
            (
                Self::build(positions, None, backend)?,
                None,
                positions.len(),
            )
        } else {
            let mut pts = Vec::new();
            let mut map = Vec::new();
            for (i, p) in positions.iter().enumerate() {
                if is_finite3(p) {
                    pts.push(*p);
                    map.push(i as u32);
                }
            }
            let n = pts.len();
            (Self::build(&pts, Some(&map), backend)?, Some(map), n)
        };
        Ok(NeighborIndex {
            tree,
            n_points: positions.len(),
            n_indexed,
            map,
        })
    }

    fn build(pts: &[[f64; 3]], rows: Option<&[u32]>, backend: Backend) -> Result<Tree> {
        Ok(match backend {
            Backend::Bucket => Tree::Bucket(BucketTree::new(pts, rows)),
            Backend::Kiddo if pts.is_empty() => Tree::Bucket(BucketTree::new(pts, rows)),
            Backend::Kiddo => {
                Tree::Kiddo(ImmutableKdTree::new_from_slice(pts).map_err(|e| {
                    Error::InvalidInput(format!("cannot build the k-d tree: {e:?}"))
                })?)
            }
        })
    }

    /// Builds the index over a cloud's positions.
    pub fn from_cloud(cloud: &PointCloud) -> Result<Self> {
        Self::new(&cloud.positions)
    }

    /// Number of rows of the indexed cloud (including non-finite rows, which are not indexed).
    pub fn len(&self) -> usize {
        self.n_points
    }

    /// True when the cloud had no points.
    pub fn is_empty(&self) -> bool {
        self.n_points == 0
    }

    /// Number of finite points actually in the tree.
    pub fn indexed_len(&self) -> usize {
        self.n_indexed
    }

    #[inline]
    fn row(&self, item: u32) -> u32 {
        match &self.map {
            Some(m) => m[item as usize],
            None => item,
        }
    }

    /// Raw kNN into `out` as (sq_dist, row), sorted by (sq_dist, row), exact at the k-th
    /// boundary.
    fn knn_raw(&self, q: &[f64; 3], k: usize, out: &mut Vec<(f64, u32)>) {
        out.clear();
        let n = self.n_indexed;
        if k == 0 || n == 0 || !is_finite3(q) {
            return;
        }
        let kk = k.min(n);
        let tree = match &self.tree {
            Tree::Bucket(t) => {
                // Rows are stored in the tree; ties are ordered during the search.
                t.knn(q, kk, out);
                return;
            }
            Tree::Kiddo(t) => t,
        };
        // Ask for one extra so a tie at the k-th distance is visible.
        let ask = if kk < n { kk + 1 } else { kk };
        let Some(ask_nz) = NonZeroUsize::new(ask) else {
            return;
        };
        let res = tree
            .query(q)
            .nearest_n::<SquaredEuclidean<f64>>(ask_nz)
            .execute();
        out.extend(res.iter().map(|r| (r.distance, self.row(r.item))));
        out.sort_unstable_by(cmp_pair);
        if out.len() > kk {
            let dk = out[kk - 1].0;
            if out[kk].0 == dk {
                // A tie group straddles the boundary: collect every point at distance ≤ dk and
                // keep the first k by (distance, index).
                out.clear();
                tree.query(q)
                    .within::<SquaredEuclidean<f64>>(dk)
                    .unsorted()
                    .visit(|r| out.push((r.distance, self.row(r.item))));
                out.sort_unstable_by(cmp_pair);
            }
            out.truncate(kk);
        }
    }

    /// Raw radius query (d² < r²) into `out`, sorted by (sq_dist, row).
    fn radius_raw(&self, q: &[f64; 3], r2: f64, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if self.n_indexed == 0 || !is_finite3(q) {
            return;
        }
        let tree = match &self.tree {
            Tree::Bucket(t) => {
                t.within(q, r2, out);
                out.sort_unstable_by(cmp_pair);
                return;
            }
            Tree::Kiddo(t) => t,
        };
        tree.query(q)
            .within::<SquaredEuclidean<f64>>(r2)
            .unsorted()
            .exclusive_boundaries()
            .visit(|r| out.push((r.distance, self.row(r.item))));
        // kiddo's exclusive test and ours agree; keep the guard in case of a boundary rounding.
        out.retain(|&(d, _)| d < r2);
        out.sort_unstable_by(cmp_pair);
    }

    fn raw(&self, q: &[f64; 3], search: Search, out: &mut Vec<(f64, u32)>) {
        match search {
            Search::Knn(k) => self.knn_raw(q, k, out),
            Search::Radius(r) => self.radius_raw(q, r * r, out),
            Search::Hybrid { radius, max_nn } => {
                self.knn_raw(q, max_nn, out);
                let r2 = radius * radius;
                let keep = out.partition_point(|&(d, _)| d < r2);
                out.truncate(keep);
            }
        }
    }

    /// Raw query into `out` with the same result set as [`Self::raw`] but in no particular
    /// order (the bucket tree skips its final sort; kiddo results stay sorted).
    fn raw_unsorted(&self, q: &[f64; 3], search: Search, out: &mut Vec<(f64, u32)>) {
        let Tree::Bucket(t) = &self.tree else {
            return self.raw(q, search, out);
        };
        out.clear();
        if self.n_indexed == 0 || !is_finite3(q) {
            return;
        }
        match search {
            Search::Knn(k) => t.knn_unsorted(q, k.min(self.n_indexed), out),
            Search::Radius(r) => t.within(q, r * r, out),
            Search::Hybrid { radius, max_nn } => {
                t.knn_unsorted(q, max_nn.min(self.n_indexed), out);
                let r2 = radius * radius;
                out.retain(|&(d, _)| d < r2);
            }
        }
    }

    /// As [`Self::search_into`], but the neighbours come in no particular order. The set (and
    /// each entry's squared distance) is exactly that of [`Self::search_into`]; only the
    /// (sq_dist, index) sort is skipped, which is a quarter of the cost of a radius query. For
    /// consumers that treat a neighbourhood as a set (FPFH histograms, counts). The order is
    /// deterministic.
    pub fn search_unsorted_into(&self, query: &[f64; 3], search: Search, buf: &mut NeighborBuf) {
        buf.clear();
        let mut scratch = std::mem::take(&mut buf.scratch);
        self.raw_unsorted(query, search, &mut scratch);
        buf.indices.extend(scratch.iter().map(|&(_, i)| i as usize));
        buf.sq_dists.extend(scratch.iter().map(|&(d, _)| d));
        buf.scratch = scratch;
    }

    /// One query: writes the neighbours of `query` into `buf` (cleared first), sorted by
    /// (sq_dist, index). Invalid parameters (k = 0, radius ≤ 0) yield an empty result; call
    /// [`Search::validate`] first to get an error instead.
    pub fn search_into(&self, query: &[f64; 3], search: Search, buf: &mut NeighborBuf) {
        buf.clear();
        let mut scratch = std::mem::take(&mut buf.scratch);
        self.raw(query, search, &mut scratch);
        buf.indices.extend(scratch.iter().map(|&(_, i)| i as usize));
        buf.sq_dists.extend(scratch.iter().map(|&(d, _)| d));
        buf.scratch = scratch;
    }

    /// One query returning fresh vectors `(indices, sq_dists)`; convenient, but allocates.
    pub fn search(&self, query: &[f64; 3], search: Search) -> (Vec<usize>, Vec<f64>) {
        let mut buf = NeighborBuf::new();
        self.search_into(query, search, &mut buf);
        (buf.indices, buf.sq_dists)
    }

    /// Calls `f(query_index, neighbours)` for every query, in parallel, with per-thread reusable
    /// buffers (no per-query allocation once they have grown). `neighbours` holds
    /// `(sq_dist, index)` pairs sorted by (sq_dist, index). Queries are visited in a
    /// space-filling-curve order for cache locality, so `f` sees them in no particular order.
    /// This is the fastest way to consume neighbourhoods once; use [`Self::neighborhoods`] to
    /// keep them.
    pub fn for_each_neighborhood<F>(&self, queries: &[[f64; 3]], search: Search, f: F) -> Result<()>
    where
        F: Fn(usize, &[(f64, u32)]) + Sync,
    {
        search.validate()?;
        let order = locality_order(queries);
        order
            .par_iter()
            .with_min_len(256)
            .for_each_init(Vec::new, |buf, &i| {
                let i = i as usize;
                self.raw(&queries[i], search, buf);
                f(i, buf);
            });
        Ok(())
    }

    /// Maps every query's neighbourhood through `f(query_index, neighbours)` in parallel
    /// (`neighbours` as in [`Self::for_each_neighborhood`]) and returns the results in query
    /// order.
    pub fn map_neighborhoods<T, F>(
        &self,
        queries: &[[f64; 3]],
        search: Search,
        f: F,
    ) -> Result<Vec<T>>
    where
        T: Send,
        F: Fn(usize, &[(f64, u32)]) -> T + Sync,
    {
        search.validate()?;
        let order = locality_order(queries);
        let permuted: Vec<T> = order
            .par_iter()
            .with_min_len(256)
            .map_init(Vec::new, |buf, &i| {
                let i = i as usize;
                self.raw(&queries[i], search, buf);
                f(i, buf)
            })
            .collect();
        let mut slots: Vec<Option<T>> = Vec::with_capacity(queries.len());
        slots.resize_with(queries.len(), || None);
        for (v, &i) in permuted.into_iter().zip(&order) {
            slots[i as usize] = Some(v);
        }
        Ok(slots.into_iter().flatten().collect())
    }

    /// Every query's neighbourhood, computed in parallel, in CSR form (see [`Neighborhoods`]).
    ///
    /// Typical use: `index.neighborhoods(&cloud.positions, Search::Knn(30))` for the
    /// neighbourhoods of the cloud's own points.
    pub fn neighborhoods(&self, queries: &[[f64; 3]], search: Search) -> Result<Neighborhoods> {
        search.validate()?;
        const BLOCK: usize = 2048;
        let blocks: Vec<(Vec<usize>, Vec<u32>, Vec<f64>)> = queries
            .par_chunks(BLOCK)
            .map(|chunk| {
                let mut counts = Vec::with_capacity(chunk.len());
                let mut idx = Vec::new();
                let mut dst = Vec::new();
                let mut buf = Vec::new();
                for q in chunk {
                    self.raw(q, search, &mut buf);
                    counts.push(buf.len());
                    idx.extend(buf.iter().map(|&(_, i)| i));
                    dst.extend(buf.iter().map(|&(d, _)| d));
                }
                (counts, idx, dst)
            })
            .collect();
        let total: usize = blocks.iter().map(|b| b.1.len()).sum();
        let mut out = Neighborhoods {
            offsets: Vec::with_capacity(queries.len() + 1),
            indices: Vec::with_capacity(total),
            sq_dists: Vec::with_capacity(total),
        };
        out.offsets.push(0);
        let mut acc = 0usize;
        for (counts, idx, dst) in blocks {
            for c in counts {
                acc += c;
                out.offsets.push(acc);
            }
            out.indices.extend_from_slice(&idx);
            out.sq_dists.extend_from_slice(&dst);
        }
        Ok(out)
    }
}

/// Query indices sorted along a Morton (Z-order) curve over the queries' bounding box, so that
/// consecutive queries are spatial neighbours and walk the same tree cells (cache locality).
/// Non-finite queries go last.
fn locality_order(queries: &[[f64; 3]]) -> Vec<u32> {
    let n = queries.len();
    if n < 2048 {
        return (0..n as u32).collect();
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for q in queries.iter().filter(|q| is_finite3(q)) {
        for a in 0..3 {
            lo[a] = lo[a].min(q[a]);
            hi[a] = hi[a].max(q[a]);
        }
    }
    let ext = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f64, f64::max);
    if !(ext.is_finite() && ext > 0.0) {
        return (0..n as u32).collect();
    }
    let scale = f64::from((1u32 << 21) - 1) / ext;
    // Spread the low 21 bits of v to every third bit.
    fn spread(v: u64) -> u64 {
        let mut x = v & 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        x = (x | x << 2) & 0x1249249249249249;
        x
    }
    let mut keyed: Vec<(u64, u32)> = queries
        .par_iter()
        .enumerate()
        .map(|(i, q)| {
            let key = if is_finite3(q) {
                let c = [0, 1, 2].map(|a| (((q[a] - lo[a]) * scale) as u64).min((1 << 21) - 1));
                spread(c[0]) | spread(c[1]) << 1 | spread(c[2]) << 2
            } else {
                u64::MAX
            };
            (key, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knn_includes_self_and_breaks_ties_by_index() {
        // Four points on a unit square around the origin plus the origin: from the origin, the
        // four corners tie; kNN(3) must return the origin then corners 1 and 2 (lowest indices).
        let pts = vec![
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
        ];
        let idx = NeighborIndex::new(&pts).unwrap();
        let (i, d) = idx.search(&[0.0, 0.0, 0.0], Search::Knn(3));
        assert_eq!(i, vec![1, 0, 2]);
        assert_eq!(d, vec![0.0, 1.0, 1.0]);
    }

    #[test]
    fn radius_is_strict() {
        let pts = vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let idx = NeighborIndex::new(&pts).unwrap();
        let (i, _) = idx.search(&[0.0, 0.0, 0.0], Search::Radius(1.0));
        assert_eq!(i, vec![0, 1]);
    }

    #[test]
    fn non_finite_rows_are_never_neighbours() {
        let pts = vec![[0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let idx = NeighborIndex::new(&pts).unwrap();
        let (i, _) = idx.search(&[0.0, 0.0, 0.0], Search::Knn(5));
        assert_eq!(i, vec![0, 2]);
        assert!(
            idx.search(&[f64::NAN, 0.0, 0.0], Search::Knn(2))
                .0
                .is_empty()
        );
    }
}
