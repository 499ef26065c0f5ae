//! A compact, exact 3-D k-d tree with bucket leaves, specialised for the queries of
//! [`super::Search`] and their (sq_dist, index) order.
//!
//! Why it exists next to kiddo: on fragment.pcd, kNN(31) through kiddo 6.3's `nearest_n` costs
//! about 3 µs per query on this machine, which makes SOR and normals slower than Open3D
//! (nanoflann). This tree stores the points contiguously in tree order with their cloud row,
//! keeps the best k by (sq_dist, row) in a small buffer — so ties at the k-th
//! boundary are resolved by index during the search itself, with no fix-up — and prunes with
//! the incremental cell distance (the sum of per-axis offsets to the far cell).
//!
//! Layout: nodes in pre-order; a node covers a contiguous range `[lo, hi)` of the reordered
//! points, split at `mid = lo + (hi − lo) / 2` on its widest axis, so ranges are implied by the
//! recursion and only (axis, split value, right-child offset) is stored. Points with a
//! coordinate equal to the split value may lie on either side; the search bounds are written
//! for that (left ≤ split ≤ right).

use rayon::join;

/// Points per leaf (at most).
const LEAF: usize = 16;
/// Subtrees larger than this are built in parallel.
const PAR_BUILD: usize = 32_768;

#[derive(Debug, Clone, Copy, Default)]
struct Node {
    /// Split value (internal nodes).
    split: f64,
    /// Split axis 0..3, or 3 for a leaf.
    axis: u32,
    /// Offset from this node to its right child (internal nodes).
    right: u32,
}

/// The tree: reordered points, their cloud rows and the nodes.
#[derive(Debug, Clone, Default)]
pub(crate) struct BucketTree {
    pts: Vec<[f64; 3]>,
    ids: Vec<u32>,
    nodes: Vec<Node>,
}

fn node_count(n: usize) -> usize {
    if n <= LEAF {
        1
    } else {
        let l = n / 2;
        1 + node_count(l) + node_count(n - l)
    }
}

fn build_rec(items: &mut [([f64; 3], u32)], nodes: &mut [Node]) {
    let n = items.len();
    if n <= LEAF {
        nodes[0] = Node {
            split: 0.0,
            axis: 3,
            right: 0,
        };
        return;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (p, _) in items.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    let mid = n / 2;
    items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let split = items[mid].0[axis];
    let left_nodes = node_count(mid);
    let (head, rest) = nodes.split_at_mut(1);
    head[0] = Node {
        split,
        axis: axis as u32,
        right: (1 + left_nodes) as u32,
    };
    let (ln, rn) = rest.split_at_mut(left_nodes);
    let (li, ri) = items.split_at_mut(mid);
    if n > PAR_BUILD {
        join(|| build_rec(li, ln), || build_rec(ri, rn));
    } else {
        build_rec(li, ln);
        build_rec(ri, rn);
    }
}

#[inline]
fn sq_dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// Lower bound of the squared distance to a cell from the per-axis offsets, evaluated in the
/// same order as [`sq_dist`]: since float subtraction, squaring and addition are monotone, the
/// bound never exceeds the computed distance of any point in the cell (no slack needed, so
/// ties are never pruned by rounding).
#[inline]
fn lower_bound(off: &[f64; 3]) -> f64 {
    off[0] * off[0] + off[1] * off[1] + off[2] * off[2]
}

/// k-nearest state: an unsorted candidate buffer of at most 2k entries, compacted to the best
/// k (by (sq_dist, row)) when full, with `worst` the k-th distance at the last compaction.
/// Candidates at exactly `worst` are kept (they may win a tie by row), so the final selection is
/// exact; offers are amortised O(1) instead of an insertion into a sorted array.
struct Knn<'a> {
    q: [f64; 3],
    k: usize,
    out: &'a mut Vec<(f64, u32)>,
    worst: f64,
}

#[inline]
fn cmp(a: &(f64, u32), b: &(f64, u32)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

impl Knn<'_> {
    #[inline]
    fn offer(&mut self, cand: (f64, u32)) {
        self.out.push(cand);
        let len = self.out.len();
        if len == self.k && self.worst == f64::INFINITY {
            self.worst = self.out.iter().fold(0.0f64, |m, c| m.max(c.0));
        } else if len >= 2 * self.k {
            self.compact();
        }
    }

    fn compact(&mut self) {
        let k = self.k;
        if self.out.len() > k {
            self.out.select_nth_unstable_by(k - 1, cmp);
            self.out.truncate(k);
        }
        if self.out.len() == k {
            self.worst = self.out[..k].iter().fold(0.0f64, |m, c| m.max(c.0));
        }
    }

    fn finish(&mut self) {
        self.compact();
        self.out.sort_unstable_by(cmp);
    }
}

impl BucketTree {
    /// Builds the tree over `pts`, whose cloud rows are `ids` (same length).
    pub(crate) fn new(pts: &[[f64; 3]], ids: Option<&[u32]>) -> Self {
        let mut items: Vec<([f64; 3], u32)> = match ids {
            Some(ids) => pts.iter().copied().zip(ids.iter().copied()).collect(),
            None => pts.iter().copied().zip(0u32..).collect(),
        };
        if items.is_empty() {
            return BucketTree::default();
        }
        let mut nodes = vec![Node::default(); node_count(items.len())];
        build_rec(&mut items, &mut nodes);
        BucketTree {
            pts: items.iter().map(|x| x.0).collect(),
            ids: items.iter().map(|x| x.1).collect(),
            nodes,
        }
    }

    /// The k nearest by (sq_dist, row), ascending, into `out` (cleared first).
    pub(crate) fn knn(&self, q: &[f64; 3], k: usize, out: &mut Vec<(f64, u32)>) {
        self.knn_into(q, k, out, true);
    }

    /// The same k points as [`Self::knn`] (the k best by (sq_dist, row)), in no particular
    /// order: skips the final sort, for callers that only need the set.
    pub(crate) fn knn_unsorted(&self, q: &[f64; 3], k: usize, out: &mut Vec<(f64, u32)>) {
        self.knn_into(q, k, out, false);
    }

    /// The k best by (sq_dist, row) into `out`, sorted when `sorted`, else merely compacted.
    fn knn_into(&self, q: &[f64; 3], k: usize, out: &mut Vec<(f64, u32)>, sorted: bool) {
        out.clear();
        if self.pts.is_empty() || k == 0 {
            return;
        }
        let mut s = Knn {
            q: *q,
            k,
            out,
            worst: f64::INFINITY,
        };
        self.knn_rec(0, 0, self.pts.len(), [0.0; 3], &mut s);
        if sorted {
            s.finish();
        } else {
            s.compact();
        }
    }

    fn knn_rec(&self, pos: usize, lo: usize, hi: usize, off: [f64; 3], s: &mut Knn<'_>) {
        let node = self.nodes[pos];
        if node.axis == 3 {
            for (p, &id) in self.pts[lo..hi].iter().zip(&self.ids[lo..hi]) {
                let d = sq_dist(&s.q, p);
                if d <= s.worst {
                    s.offer((d, id));
                }
            }
            return;
        }
        let a = node.axis as usize;
        let mid = lo + (hi - lo) / 2;
        let diff = s.q[a] - node.split;
        let (near, near_lo, near_hi, far, far_lo, far_hi) = if diff < 0.0 {
            (pos + 1, lo, mid, pos + node.right as usize, mid, hi)
        } else {
            (pos + node.right as usize, mid, hi, pos + 1, lo, mid)
        };
        self.knn_rec(near, near_lo, near_hi, off, s);
        // Lower bound of the far cell: this axis' offset becomes diff.
        let mut off_far = off;
        off_far[a] = diff;
        // `<=` keeps cells that may hold a tie with a smaller row.
        if lower_bound(&off_far) <= s.worst {
            self.knn_rec(far, far_lo, far_hi, off_far, s);
        }
    }

    /// Every point with sq_dist < r2 into `out` (cleared first), unsorted.
    pub(crate) fn within(&self, q: &[f64; 3], r2: f64, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if self.pts.is_empty() {
            return;
        }
        self.within_rec(0, 0, self.pts.len(), [0.0; 3], q, r2, out);
    }

    #[allow(clippy::too_many_arguments)]
    fn within_rec(
        &self,
        pos: usize,
        lo: usize,
        hi: usize,
        off: [f64; 3],
        q: &[f64; 3],
        r2: f64,
        out: &mut Vec<(f64, u32)>,
    ) {
        let node = self.nodes[pos];
        if node.axis == 3 {
            for (p, &id) in self.pts[lo..hi].iter().zip(&self.ids[lo..hi]) {
                let d = sq_dist(q, p);
                if d < r2 {
                    out.push((d, id));
                }
            }
            return;
        }
        let a = node.axis as usize;
        let mid = lo + (hi - lo) / 2;
        let diff = q[a] - node.split;
        let (near, near_lo, near_hi, far, far_lo, far_hi) = if diff < 0.0 {
            (pos + 1, lo, mid, pos + node.right as usize, mid, hi)
        } else {
            (pos + node.right as usize, mid, hi, pos + 1, lo, mid)
        };
        self.within_rec(near, near_lo, near_hi, off, q, r2, out);
        let mut off_far = off;
        off_far[a] = diff;
        if lower_bound(&off_far) < r2 {
            self.within_rec(far, far_lo, far_hi, off_far, q, r2, out);
        }
    }
}
