//! Fast Point Feature Histograms (Rusu, Blodow & Beetz 2009), ALGORITHMS.md §5.
//!
//! For every query point the descriptor is 33 bins: three 11-bin histograms of the Darboux-frame
//! angles θ (bins 0..11), α (11..22) and φ (22..33) between the point and its neighbours, as
//! PCL's `FPFHSignature33` and Open3D's `Feature.data` lay them out.
//!
//! Two conventions, chosen with [`FpfhConvention`]:
//! - [`FpfhConvention::Open3d`] reproduces `open3d.pipelines.registration.compute_fpfh_feature`
//!   (to ≤ 1e-9 per bin on the oracle cloud): the SPFH skips result position 0, the neighbour
//!   sum is weighted by 1/d² (squared distance), renormalised to 100 per block, and the point's
//!   own SPFH is added, so each block sums to 200.
//! - [`FpfhConvention::Pcl`] follows PCL's `FPFHEstimation`: the SPFH skips the point by index,
//!   the neighbour sum is weighted the same way and renormalised to 100, and no own-SPFH term is
//!   added (blocks sum to 100). PCL computes in f32; this is the same formula in f64.
//!
//! The pair features are evaluated in exactly the floating-point order of the peers (§5.1):
//! dot products as `(x·x' + y·y') + z·z'`, no fused multiply-add, textbook cross products and the
//! swap test as `acos(|a1|) > acos(|a2|)`. The swap test is discontinuous and neighbouring
//! normals are often nearly equal, so any other order flips bins on a few per cent of points.
//!
//! Only the SPFHs that the requested queries need are computed (the queries and their
//! neighbours), in parallel; the neighbour index is built once by the caller and shared.

use crate::error::{Error, Result};
use crate::search::{NeighborBuf, NeighborIndex, Search};
use rayon::prelude::*;
use std::f64::consts::PI;

/// Number of bins of an FPFH (and SPFH) descriptor: 3 features × 11 bins.
pub const FPFH_DIM: usize = 33;

/// Bins per angular feature.
pub const FPFH_BINS: usize = 11;

/// One 33-bin histogram.
pub type Histogram = [f64; FPFH_DIM];

/// Which peer's normalisation an FPFH follows (ALGORITHMS.md §5.3–5.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FpfhConvention {
    /// Open3D `compute_fpfh_feature`: blocks sum to 200 (neighbour term renormalised to 100 plus
    /// the point's own SPFH); a point with no neighbour but itself gets 33 zeros.
    #[default]
    Open3d,
    /// PCL `FPFHEstimation`: blocks sum to 100 (no own-SPFH term); the SPFH skips the point by
    /// index rather than by result position. Identity: Pcl = Open3d − SPFH on duplicate-free data.
    Pcl,
}

/// Parameters of [`compute_fpfh`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FpfhParams {
    /// Neighbourhood of both the SPFH and the FPFH stage (the peers use one search for both).
    /// The radius must exceed the normal-estimation radius.
    pub search: Search,
    /// Normalisation convention.
    pub convention: FpfhConvention,
    /// Also return each query's own SPFH in [`FpfhResult::spfh`] (costs 264 bytes per query).
    pub keep_spfh: bool,
}

impl Default for FpfhParams {
    /// The project default (ALGORITHMS.md §5.5 item 11): Hybrid(0.025 m, 100), Open3D convention.
    fn default() -> Self {
        FpfhParams {
            search: Search::Hybrid {
                radius: 0.025,
                max_nn: 100,
            },
            convention: FpfhConvention::Open3d,
            keep_spfh: false,
        }
    }
}

/// Output of [`compute_fpfh`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FpfhResult {
    /// Cloud row of each descriptor, in the caller's query order (0..N when all points were
    /// queried). Unlike Open3D's `indices` argument, the order is not re-sorted.
    pub indices: Vec<usize>,
    /// One 33-bin descriptor per query, parallel to `indices`.
    pub features: Vec<Histogram>,
    /// Each query's own SPFH (under the chosen convention) when `keep_spfh` was set, else empty.
    pub spfh: Vec<Histogram>,
    /// Number of neighbours (the point itself included) of each query, parallel to `indices`.
    pub neighbor_counts: Vec<usize>,
    /// How many SPFHs had to be computed (the queries and their neighbours).
    pub n_spfh: usize,
}

#[inline(always)]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    // Left to right, no FMA: the peers' evaluation order (§5.1).
    (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]
}

#[inline(always)]
fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Half-width of the band around |a1| = |a2| in which the swap test is evaluated literally with
/// `acos`. Outside it the order of |a1| and |a2| decides (acos is decreasing with slope ≤ −1, so
/// a gap of 1e-12 in the argument is thousands of ulps in the result).
const SWAP_BAND: f64 = 1e-12;

/// The Darboux-frame pair features `(θ, α, φ, distance)` of source (p1, n1) and target (p2, n2),
/// in PCL/Open3D's code convention (ALGORITHMS.md §5.1).
///
/// The point whose normal is more parallel to the connecting line becomes the frame source.
/// Coincident points, or a line parallel to the source normal, give `(0, 0, 0, L)` features
/// (binned as 5/16/27 by [`pair_bins`]). Normals must be unit length.
#[inline]
pub fn pair_features(p1: &[f64; 3], n1: &[f64; 3], p2: &[f64; 3], n2: &[f64; 3]) -> [f64; 4] {
    let d = [p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]];
    let len = dot(&d, &d).sqrt();
    if len == 0.0 {
        return [0.0; 4];
    }
    pair_features_checked(p1, n1, p2, n2).unwrap_or([0.0, 0.0, 0.0, len])
}

/// [`pair_features`], but `None` for the two degenerate cases where PCL's `computePairFeatures`
/// returns false (coincident points, or a connecting line parallel to the source normal). VFH
/// skips such pairs (ALGORITHMS.md §7.3) where FPFH bins them as zeros.
#[inline]
pub fn pair_features_checked(
    p1: &[f64; 3],
    n1: &[f64; 3],
    p2: &[f64; 3],
    n2: &[f64; 3],
) -> Option<[f64; 4]> {
    let mut d = [p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]];
    let len = dot(&d, &d).sqrt();
    if len == 0.0 {
        return None;
    }
    let a1 = dot(n1, &d) / len;
    let a2 = dot(n2, &d) / len;
    let (b1, b2) = (a1.abs(), a2.abs());
    let swap = if (b1 - b2).abs() <= SWAP_BAND {
        b1.acos() > b2.acos()
    } else {
        b1 < b2
    };
    let (u, nt, f3) = if swap {
        d = [-d[0], -d[1], -d[2]];
        (n2, n1, -a2)
    } else {
        (n1, n2, a1)
    };
    let mut v = cross(&d, u);
    let vn = dot(&v, &v).sqrt();
    if vn == 0.0 {
        return None;
    }
    v = [v[0] / vn, v[1] / vn, v[2] / vn];
    let w = cross(u, &v);
    let f2 = dot(&v, nt);
    let f1 = dot(&w, nt).atan2(dot(u, nt));
    Some([f1, f2, f3, len])
}

/// The three histogram positions (0..11, 11..22, 22..33) of a pair's features (§5.2), in
/// Open3D's exact arithmetic order; out-of-range values clamp to the end bins.
#[inline]
pub fn pair_bins(f: &[f64; 4]) -> [usize; 3] {
    #[inline(always)]
    fn clamp_bin(x: f64) -> usize {
        // `as` saturates (and maps NaN to 0), so this cannot panic.
        let b = x.floor() as i64;
        b.clamp(0, FPFH_BINS as i64 - 1) as usize
    }
    let b1 = clamp_bin((11.0 * (f[0] + PI)) / (2.0 * PI));
    let b2 = clamp_bin((11.0 * (f[1] + 1.0)) * 0.5);
    let b3 = clamp_bin((11.0 * (f[2] + 1.0)) * 0.5);
    [b1, FPFH_BINS + b2, 2 * FPFH_BINS + b3]
}

/// atan(a) for a in [0, 1], odd minimax-fit polynomial of degree 11 (|error| < 1.7e-6 rad).
#[inline(always)]
fn approx_atan01(a: f64) -> f64 {
    const C: [f64; 6] = [
        0.999_977_250_766_194_4,
        -0.332_623_593_413_677_4,
        0.193_545_368_314_839_84,
        -0.116_439_441_594_345_41,
        0.052_661_806_637_480_63,
        -0.011_724_919_520_395_224,
    ];
    let s = a * a;
    a * (C[0] + s * (C[1] + s * (C[2] + s * (C[3] + s * (C[4] + s * C[5])))))
}

/// atan2(y, x) to within 1.7e-6 rad (callers guarantee (x, y) is not tiny).
#[inline(always)]
fn approx_atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let r = if ay > ax {
        std::f64::consts::FRAC_PI_2 - approx_atan01(ax / ay)
    } else {
        approx_atan01(ay / ax)
    };
    let r = if x < 0.0 { PI - r } else { r };
    if y < 0.0 { -r } else { r }
}

/// The histogram bin of a scaled feature t = 11·(f − lo)/(hi − lo): `clamp(floor(t), 0, 10)`,
/// and whether t lies within `eps` of a bin edge. Truncation equals floor for t ≥ 0, and every
/// t < 0 clamps to bin 0 either way, so this is exact without a libm `floor` call.
#[inline(always)]
fn bin_and_edge(t: f64, eps: f64) -> (usize, bool) {
    let i = t as i64;
    let frac = t - i as f64;
    (
        i.clamp(0, FPFH_BINS as i64 - 1) as usize,
        !(eps..=1.0 - eps).contains(&frac),
    )
}

/// Bins of a degenerate pair: zero features fall in the middle bins (§5.2).
const ZERO_BINS: [usize; 3] = [5, FPFH_BINS + 5, 2 * FPFH_BINS + 5];

/// The bins of [`pair_features`] → [`pair_bins`], computed faster: reciprocals instead of
/// quotients and θ's bin from a polynomial atan2. Whenever the swap test is near a tie, a
/// feature lies near a bin edge (within 1e-4 bin for θ, 1e-9 for α and φ: far above the
/// approximation errors), or the pair is degenerate or nearly so, the literal evaluation is used
/// instead, so the bins are exactly those of the literal path.
#[inline]
fn pair_bins_fast(p1: &[f64; 3], n1: &[f64; 3], p2: &[f64; 3], n2: &[f64; 3]) -> [usize; 3] {
    pair_bins_fast_sym(p1, n1, p2, n2).0
}

/// [`pair_bins_fast`], and whether the swapped pair (p2, n2, p1, n1) has the same bins: true
/// unless the swap test is within its tie band (see [`symmetric_pass`]).
#[inline(always)]
fn pair_bins_fast_sym(
    p1: &[f64; 3],
    n1: &[f64; 3],
    p2: &[f64; 3],
    n2: &[f64; 3],
) -> ([usize; 3], bool) {
    let mut d = [p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]];
    let len = dot(&d, &d).sqrt();
    if len == 0.0 {
        return (ZERO_BINS, true);
    }
    // a1, a2 within an ulp or two of the literal quotients; a swap-test tie or an f3 near a
    // bin edge goes to the literal path below.
    let inv_len = 1.0 / len;
    let a1 = dot(n1, &d) * inv_len;
    let a2 = dot(n2, &d) * inv_len;
    let (b1, b2) = (a1.abs(), a2.abs());
    if (b1 - b2).abs() <= SWAP_BAND {
        return (pair_bins(&pair_features(p1, n1, p2, n2)), false);
    }
    let (u, nt, f3) = if b1 < b2 {
        d = [-d[0], -d[1], -d[2]];
        (n2, n1, -a2)
    } else {
        (n1, n2, a1)
    };
    let v = cross(&d, u);
    let vn = dot(&v, &v).sqrt();
    if vn == 0.0 {
        return (pair_bins(&pair_features(p1, n1, p2, n2)), true);
    }
    let inv = 1.0 / vn;
    let v = [v[0] * inv, v[1] * inv, v[2] * inv];
    let w = cross(u, &v);
    let f2 = dot(&v, nt);
    let (y, x) = (dot(&w, nt), dot(u, nt));
    let t2 = (11.0 * (f2 + 1.0)) * 0.5;
    let t3 = (11.0 * (f3 + 1.0)) * 0.5;
    let t1 = (approx_atan2(y, x) + PI) * (11.0 / (2.0 * PI));
    let (k1, e1) = bin_and_edge(t1, 1e-4);
    let (k2, e2) = bin_and_edge(t2, 1e-9);
    let (k3, e3) = bin_and_edge(t3, 1e-9);
    if e1 | e2 | e3 || x.abs().max(y.abs()) < 1e-6 {
        return (pair_bins(&pair_features(p1, n1, p2, n2)), true);
    }
    ([k1, FPFH_BINS + k2, 2 * FPFH_BINS + k3], true)
}

/// Position of the entry that comes first in (sq_dist, index) order: Open3D's "position 0"
/// of a sorted result, found in an unsorted one.
#[inline]
fn first_position(nb: &[usize], d2: &[f64]) -> usize {
    let mut best = 0;
    for k in 1..nb.len() {
        if d2[k] < d2[best] || (d2[k] == d2[best] && nb[k] < nb[best]) {
            best = k;
        }
    }
    best
}

/// The SPFH of `row` from its neighbourhood `nb` (the point itself included) with squared
/// distances `d2`, in any order: histogram increments are all equal, so their order does not
/// change the sums.
fn spfh_of(
    row: usize,
    nb: &[usize],
    d2: &[f64],
    positions: &[[f64; 3]],
    normals: &[[f64; 3]],
    convention: FpfhConvention,
) -> Histogram {
    let mut h = [0.0; FPFH_DIM];
    let m = nb.len();
    if m <= 1 {
        return h;
    }
    let incr = 100.0 / (m - 1) as f64;
    let (p, n) = (&positions[row], &normals[row]);
    let mut add = |j: usize| {
        for b in pair_bins_fast(p, n, &positions[j], &normals[j]) {
            h[b] += incr;
        }
    };
    match convention {
        // Open3D skips result position 0 of its sorted result, assuming it is the point itself.
        FpfhConvention::Open3d => {
            let p0 = first_position(nb, d2);
            nb[..p0].iter().chain(&nb[p0 + 1..]).for_each(|&j| add(j))
        }
        // PCL skips the point by index wherever it sits.
        FpfhConvention::Pcl => nb.iter().filter(|&&j| j != row).for_each(|&j| add(j)),
    }
    h
}

/// The FPFH of query `row` from its neighbourhood (in any order), the SPFH table and the slot
/// map.
///
/// The squared distances are recomputed as `(dx² + dy²) + dz²`, the same expression (and so the
/// same value) as the neighbour search's. Open3D skips position 0 of its sorted result, which is
/// a zero-distance entry (the point itself, or a duplicate), so skipping every zero-distance
/// entry, as both peers then do, is the same. The neighbour terms are summed in search order
/// rather than by ascending distance; that changes the bins by rounding only (≈ 1e-14).
fn fpfh_of(
    row: usize,
    nb: &[u32],
    positions: &[[f64; 3]],
    spfh: &[Histogram],
    slot: &[u32],
    convention: FpfhConvention,
) -> Histogram {
    let mut h = [0.0; FPFH_DIM];
    if convention == FpfhConvention::Open3d && nb.len() <= 1 {
        return h;
    }
    let p = positions[row];
    for &j in nb {
        let q = positions[j as usize];
        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
        let dist = dot(&d, &d);
        if dist == 0.0 {
            continue;
        }
        let inv = 1.0 / dist;
        let s = &spfh[slot[j as usize] as usize];
        for (hb, sb) in h.iter_mut().zip(s) {
            *hb += sb * inv;
        }
    }
    for block in h.chunks_exact_mut(FPFH_BINS) {
        let sum: f64 = block.iter().sum();
        if sum != 0.0 {
            let scale = 100.0 / sum;
            block.iter_mut().for_each(|v| *v *= scale);
        }
    }
    if convention == FpfhConvention::Open3d {
        let own = &spfh[slot[row] as usize];
        for (hb, &o) in h.iter_mut().zip(own) {
            *hb += o;
        }
    }
    h
}

/// Rows per parallel work item.
const CHUNK: usize = 512;

/// The neighbour lists of one chunk of queries, kept for the FPFH pass (one search per query).
struct NbChunk {
    offsets: Vec<usize>,
    idx: Vec<u32>,
}

impl NbChunk {
    fn of(&self, k: usize) -> &[u32] {
        &self.idx[self.offsets[k]..self.offsets[k + 1]]
    }
}

fn check_normal(normals: &[[f64; 3]], row: usize) -> Result<()> {
    let n = normals[row];
    if n.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::InvalidInput(format!(
            "FPFH needs finite normals, but point {row} has normal {n:?} (estimate or filter normals first)"
        )))
    }
}

/// Pass 1 for every point of the cloud under a pure radius search, with each pair evaluated
/// once.
///
/// Radius neighbourhoods are symmetric (j ∈ N(i) ⇔ i ∈ N(j): the squared distance is the same
/// expression either way round), and outside the swap-test tie band the pair bins are too:
/// swapping the arguments negates `d`, `a1` and `a2` exactly and flips the swap test, so the
/// same frame and features are computed bit for bit. Each pair (i, j), i < j, is therefore
/// binned once and counted for both points; pairs inside the tie band are evaluated in each
/// direction. Both conventions then count every neighbour j ≠ i: PCL skips i by index, and
/// when Open3D's position 0 is a duplicate of i rather than i itself, the self pair it counts
/// instead falls in the same (zero-feature) bins as the skipped duplicate. A bin's value is
/// `incr` added `count` times from zero, the same sum as the peers' sequence of increments.
///
/// Counts are gathered per contiguous block of rows (one array per block, covering rows from
/// the block's first row on), then merged. Returns the SPFH of every row and the neighbour
/// lists in row order.
fn symmetric_pass(
    positions: &[[f64; 3]],
    normals: &[[f64; 3]],
    index: &NeighborIndex,
    search: Search,
) -> (Vec<Histogram>, Vec<NbChunk>) {
    let n = positions.len();
    let blocks = (2 * rayon::current_num_threads()).clamp(1, n.div_ceil(CHUNK).max(1));
    let per = n.div_ceil(blocks).div_ceil(CHUNK) * CHUNK;
    let starts: Vec<usize> = (0..n).step_by(per.max(1)).collect();
    let parts: Vec<(usize, Vec<[u32; FPFH_DIM]>, Vec<NbChunk>)> = starts
        .par_iter()
        .map(|&lo| {
            let hi = (lo + per).min(n);
            let mut counts = vec![[0u32; FPFH_DIM]; n - lo];
            let mut chunks = Vec::with_capacity((hi - lo).div_ceil(CHUNK));
            let mut buf = NeighborBuf::new();
            for c0 in (lo..hi).step_by(CHUNK) {
                let c1 = (c0 + CHUNK).min(hi);
                let mut ch = NbChunk {
                    offsets: Vec::with_capacity(c1 - c0 + 1),
                    idx: Vec::new(),
                };
                ch.offsets.push(0);
                for i in c0..c1 {
                    index.search_unsorted_into(&positions[i], search, &mut buf);
                    let (p, nn) = (&positions[i], &normals[i]);
                    for &j in &buf.indices {
                        if j <= i {
                            continue;
                        }
                        let (q, nq) = (&positions[j], &normals[j]);
                        let (bi, sym) = pair_bins_fast_sym(p, nn, q, nq);
                        let bj = if sym {
                            bi
                        } else {
                            pair_bins_fast(q, nq, p, nn)
                        };
                        for b in bi {
                            counts[i - lo][b] += 1;
                        }
                        for b in bj {
                            counts[j - lo][b] += 1;
                        }
                    }
                    ch.idx.extend(buf.indices.iter().map(|&j| j as u32));
                    ch.offsets.push(ch.idx.len());
                }
                chunks.push(ch);
            }
            (lo, counts, chunks)
        })
        .collect();
    let mut sizes = vec![0usize; n];
    let mut row = 0;
    for (_, _, chunks) in &parts {
        for ch in chunks {
            for w in ch.offsets.windows(2) {
                sizes[row] = w[1] - w[0];
                row += 1;
            }
        }
    }
    let mut spfh = vec![[0.0; FPFH_DIM]; n];
    spfh.par_iter_mut().enumerate().for_each(|(i, h)| {
        let m = sizes[i];
        if m <= 1 {
            return;
        }
        let incr = 100.0 / (m - 1) as f64;
        for (b, hb) in h.iter_mut().enumerate() {
            let mut c = 0u32;
            for (lo, counts, _) in &parts {
                if i >= *lo {
                    c += counts[i - lo][b];
                }
            }
            let mut v = 0.0;
            for _ in 0..c {
                v += incr;
            }
            *hb = v;
        }
    });
    let chunks = parts.into_iter().flat_map(|(_, _, ch)| ch).collect();
    (spfh, chunks)
}

/// Computes FPFH descriptors (ALGORITHMS.md §5) for `query` rows (all points when `None`).
///
/// `index` must be built over `positions`; `normals` are used as given (unit length expected,
/// they are not re-normalised). SPFHs are computed only for the queries and their neighbours,
/// in parallel; with the Open3D convention the values equal those of Open3D's full-cloud call.
/// Each query is searched once (its neighbour list is kept for the FPFH pass); the other
/// neighbours are searched once for their SPFH.
///
/// Errors: mismatched lengths, an invalid search, a query row out of range or with a
/// non-finite position, or a non-finite normal at any point the descriptors depend on.
pub fn compute_fpfh(
    positions: &[[f64; 3]],
    normals: &[[f64; 3]],
    index: &NeighborIndex,
    params: &FpfhParams,
    query: Option<&[usize]>,
) -> Result<FpfhResult> {
    let n = positions.len();
    let search = params.search;
    search.validate()?;
    if normals.len() != n {
        return Err(Error::InvalidInput(format!(
            "FPFH: {} normals for {} points",
            normals.len(),
            n
        )));
    }
    if index.len() != n {
        return Err(Error::InvalidInput(format!(
            "FPFH: the neighbour index covers {} points but the cloud has {}",
            index.len(),
            n
        )));
    }
    // Unique sorted query rows; `order` keeps the caller's list.
    let (rows_q, order): (Vec<usize>, Option<Vec<usize>>) = match query {
        None => ((0..n).collect(), None),
        Some(q) => {
            if let Some(&bad) = q.iter().find(|&&r| r >= n) {
                return Err(Error::InvalidInput(format!(
                    "FPFH: query row {bad} is out of range for a cloud of {n} points"
                )));
            }
            let mut u = q.to_vec();
            u.sort_unstable();
            u.dedup();
            (u, Some(q.to_vec()))
        }
    };
    for &r in &rows_q {
        let p = positions[r];
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "FPFH: query point {r} has a non-finite position {p:?}"
            )));
        }
        check_normal(normals, r)?;
    }
    let convention = params.convention;
    let nq = rows_q.len();
    // SPFH of row `r` from a fresh search (its neighbours are left in `buf`).
    let spfh_at = |r: usize, buf: &mut NeighborBuf| {
        index.search_unsorted_into(&positions[r], search, buf);
        spfh_of(
            r,
            &buf.indices,
            &buf.sq_dists,
            positions,
            normals,
            convention,
        )
    };

    // Slot of every row whose SPFH is needed: queries first, then their other neighbours.
    const NONE: u32 = u32::MAX;
    let mut slot = vec![NONE; n];
    for (k, &r) in rows_q.iter().enumerate() {
        slot[r] = k as u32;
    }

    // Pass 1: search each query once, compute its SPFH and keep its neighbour list. A pure
    // radius search over the whole cloud has symmetric neighbourhoods, so each pair is
    // evaluated once for both of its points (see `symmetric_pass`).
    let symmetric = query.is_none() && matches!(search, Search::Radius(_));
    let (spfh, chunks) = if symmetric {
        symmetric_pass(positions, normals, index, search)
    } else {
        let mut spfh = vec![[0.0; FPFH_DIM]; nq];
        let chunks: Vec<NbChunk> = spfh
            .par_chunks_mut(CHUNK)
            .zip(rows_q.par_chunks(CHUNK))
            .map_init(NeighborBuf::new, |buf, (hs, rows)| {
                let mut ch = NbChunk {
                    offsets: Vec::with_capacity(rows.len() + 1),
                    idx: Vec::new(),
                };
                ch.offsets.push(0);
                for (h, &r) in hs.iter_mut().zip(rows) {
                    *h = spfh_at(r, buf);
                    ch.idx.extend(buf.indices.iter().map(|&j| j as u32));
                    ch.offsets.push(ch.idx.len());
                }
                ch
            })
            .collect();
        (spfh, chunks)
    };
    let mut spfh = spfh;

    // Pass 2: the SPFHs of the queries' other neighbours.
    let mut rows_r: Vec<usize> = Vec::new();
    if nq < n {
        for ch in &chunks {
            for &j in &ch.idx {
                let j = j as usize;
                if slot[j] == NONE {
                    slot[j] = (nq + rows_r.len()) as u32;
                    rows_r.push(j);
                }
            }
        }
        for &r in &rows_r {
            check_normal(normals, r)?;
        }
        let mut extra = vec![[0.0; FPFH_DIM]; rows_r.len()];
        extra
            .par_chunks_mut(CHUNK)
            .zip(rows_r.par_chunks(CHUNK))
            .for_each_init(NeighborBuf::new, |buf, (hs, rows)| {
                for (h, &r) in hs.iter_mut().zip(rows) {
                    *h = spfh_at(r, buf);
                }
            });
        spfh.extend_from_slice(&extra);
    }

    // Pass 3: FPFH of every query from the kept neighbour lists.
    let mut feats = vec![[0.0; FPFH_DIM]; nq];
    feats
        .par_chunks_mut(CHUNK)
        .zip(chunks.par_iter())
        .zip(rows_q.par_chunks(CHUNK))
        .for_each(|((out, ch), rows)| {
            for (k, (o, &r)) in out.iter_mut().zip(rows).enumerate() {
                *o = fpfh_of(r, ch.of(k), positions, &spfh, &slot, convention);
            }
        });
    let counts: Vec<usize> = chunks
        .iter()
        .flat_map(|ch| ch.offsets.windows(2).map(|w| w[1] - w[0]))
        .collect();
    drop(chunks);

    let n_spfh = spfh.len();
    let keep = params.keep_spfh;
    Ok(match order {
        None => FpfhResult {
            indices: rows_q,
            features: feats,
            spfh: if keep { spfh } else { Vec::new() },
            neighbor_counts: counts,
            n_spfh,
        },
        Some(q) => {
            // Every caller row has a slot < nq (assigned above).
            let ks: Vec<usize> = q.iter().map(|&r| slot[r] as usize).collect();
            FpfhResult {
                features: ks.iter().map(|&k| feats[k]).collect(),
                spfh: if keep {
                    ks.iter().map(|&k| spfh[k]).collect()
                } else {
                    Vec::new()
                },
                neighbor_counts: ks.iter().map(|&k| counts[k]).collect(),
                indices: q,
                n_spfh,
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_patch_fills_the_middle_bins() {
        // §5.5 oracle (c): all normals (0,0,1) on a plane -> features (0,0,0) -> bins 5/16/27.
        let mut pts = Vec::new();
        for i in 0..7 {
            for j in 0..7 {
                pts.push([i as f64 * 0.01 + 0.001 * j as f64, j as f64 * 0.01, 0.0]);
            }
        }
        let nrm = vec![[0.0, 0.0, 1.0]; pts.len()];
        let idx = NeighborIndex::new(&pts).unwrap();
        for (conv, want) in [
            (FpfhConvention::Open3d, 200.0),
            (FpfhConvention::Pcl, 100.0),
        ] {
            let params = FpfhParams {
                search: Search::Knn(8),
                convention: conv,
                keep_spfh: true,
            };
            let r = compute_fpfh(&pts, &nrm, &idx, &params, None).unwrap();
            for (f, s) in r.features.iter().zip(&r.spfh) {
                for b in 0..FPFH_DIM {
                    let (wf, ws) = if [5, 16, 27].contains(&b) {
                        (want, 100.0)
                    } else {
                        (0.0, 0.0)
                    };
                    assert!((f[b] - wf).abs() < 1e-9, "{conv:?} bin {b}: {}", f[b]);
                    assert!((s[b] - ws).abs() < 1e-9, "{conv:?} spfh bin {b}: {}", s[b]);
                }
            }
        }
    }

    #[test]
    fn two_point_hand_example() {
        // §5.5 oracle (e). p1 = 0, n1 = z; p2 = (1,0,0), n2 = (0, sin t, cos t)... use
        // n2 = (0.6, 0, 0.8): a1 = 0, a2 = 0.6 -> swap: u = n2, nt = n1, d = (-1,0,0), f3 = -0.6.
        // v = d × u = (-1,0,0) × (0.6,0,0.8) = (0*0.8-0*0, 0*0.6-(-1)*0.8, -1*0-0*0.6)
        //   = (0, 0.8, 0) -> v = (0,1,0); w = u × v = (0.6,0,0.8) × (0,1,0) = (-0.8, 0, 0.6).
        // f2 = v·n1 = 0; f1 = atan2(w·n1, u·n1) = atan2(0.6, 0.8).
        let f = pair_features(
            &[0.0, 0.0, 0.0],
            &[0.0, 0.0, 1.0],
            &[1.0, 0.0, 0.0],
            &[0.6, 0.0, 0.8],
        );
        assert!((f[0] - 0.6f64.atan2(0.8)).abs() < 1e-15);
        assert!(f[1].abs() < 1e-15);
        assert!((f[2] + 0.6).abs() < 1e-15);
        assert_eq!(f[3], 1.0);
        // Bins: f1 = 0.6435 -> floor(11*(0.6435+pi)/(2pi)) = floor(6.627) = 6; f2 = 0 -> 5;
        // f3 = -0.6 -> floor(11*0.4*0.5) = floor(2.2) = 2.
        assert_eq!(pair_bins(&f), [6, 16, 24]);
    }

    #[test]
    fn coincident_points_give_zero_features_in_bins_5() {
        let f = pair_features(&[1.0; 3], &[0.0, 0.0, 1.0], &[1.0; 3], &[1.0, 0.0, 0.0]);
        assert_eq!(f, [0.0; 4]);
        assert_eq!(pair_bins(&f), [5, 16, 27]);
    }

    #[test]
    fn nan_normals_are_an_error() {
        let pts = vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]];
        let mut nrm = vec![[0.0, 0.0, 1.0]; 3];
        nrm[2] = [f64::NAN; 3];
        let idx = NeighborIndex::new(&pts).unwrap();
        let p = FpfhParams {
            search: Search::Knn(3),
            ..Default::default()
        };
        assert!(compute_fpfh(&pts, &nrm, &idx, &p, Some(&[0])).is_err());
        assert!(compute_fpfh(&pts, &nrm[..2], &idx, &p, None).is_err());
        assert!(compute_fpfh(&pts, &nrm, &idx, &p, Some(&[5])).is_err());
    }

    #[test]
    fn fast_bins_equal_literal_bins() {
        // Random unit normals, including near-equal pairs (swap-test ties) and pairs near
        // bin edges; the fast path must give the literal bins every time.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let unit = |rng: &mut rand_chacha::ChaCha8Rng| {
            let v: [f64; 3] = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let l = dot(&v, &v).sqrt();
            [v[0] / l, v[1] / l, v[2] / l]
        };
        for k in 0..400_000 {
            let p1 = [0.0, 0.0, 0.0];
            let p2 = unit(&mut rng);
            let n1 = unit(&mut rng);
            let n2 = match k % 4 {
                0 => n1,
                1 => {
                    let e = unit(&mut rng);
                    let m = [
                        n1[0] + 1e-9 * e[0],
                        n1[1] + 1e-9 * e[1],
                        n1[2] + 1e-9 * e[2],
                    ];
                    let l = dot(&m, &m).sqrt();
                    [m[0] / l, m[1] / l, m[2] / l]
                }
                _ => unit(&mut rng),
            };
            let lit = pair_bins(&pair_features(&p1, &n1, &p2, &n2));
            assert_eq!(pair_bins_fast(&p1, &n1, &p2, &n2), lit, "pair {k}");
        }
    }
}
