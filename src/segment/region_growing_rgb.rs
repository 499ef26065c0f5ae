//! PCL `RegionGrowingRGB` (colour only), reproduced exactly (ALGORITHMS.md §3.1).
//!
//! 1. kNN lists of `region_neighbour_number` entries per point (the point included).
//! 2. Growth from seeds in index order: a neighbour among the first `neighbour_number` entries of
//!    the **current** point joins when its integer RGB distance² ≤ point threshold².
//! 3. Segment colour = truncated integer mean.
//! 4. Segment neighbours: min point distance² over the kNN lists, the `region_neighbour_number`
//!    nearest kept.
//! 5. Greedy colour merge in segment order (distance² ≤ distance threshold², colour² < region
//!    threshold²) into homogeneous regions.
//! 6. Regions with fewer than `min_cluster_size` points merge into the region of their nearest
//!    neighbouring segment, in region order.
//! 7. Clusters outside `[min, max]` are dropped (label −1).
//!
//! Conventions PCL leaves to FLANN are fixed as the oracle's reference (`rgbgrow_ref.py`) fixes
//! them: with [`RegionGrowingRgbParams::float32_distances`] (default on), squared distances are
//! evaluated on float32 points as FLANN's L2 does, `((dx·dx + dy·dy) + dz·dz)` in f32, and kNN
//! lists are sorted by (that d², index); the nearest region neighbour is the smallest
//! (distance, segment index). Thresholds are taken **unsquared** (the PCL setters square them);
//! [`RegionGrowingRgbParams::pcl_compat_defaults`] reproduces PCL's unsquared stored defaults.
//!
//! Speed: the kNN lists are computed in parallel and stored compactly (u32 index + f32 d²); the
//! growth is one sequential BFS over a single visit-order array; segment neighbour lists are
//! computed in parallel per segment; the small-region merge only ever looks for the nearest
//! neighbour of a small region, so it never sorts neighbour lists.

use super::{Segmentation, check_index, colors_u8, rgb_d2};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::{NeighborBuf, NeighborIndex, Search};
use rayon::prelude::*;

/// Parameters of [`region_growing_rgb`]. Thresholds are unsquared, in u8 colour units and
/// metres. `Default` is the PCL tutorial / project default (Appendix A): point colour 6, region
/// colour 5, distance 10, 30 growth neighbours, 100 region neighbours, min cluster 600.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegionGrowingRgbParams {
    /// Point-to-point colour threshold (u8 units): a neighbour joins when RGB distance² ≤ this².
    pub point_color_threshold: f64,
    /// Region-to-region colour threshold (u8 units): segments merge when mean-colour distance²
    /// < this².
    pub region_color_threshold: f64,
    /// Segments merge only when their nearest points are within this distance (metres; gates
    /// the colour merge only, not the growth).
    pub distance_threshold: f64,
    /// How many of each point's kNN entries the growth visits (PCL `setNumberOfNeighbours`).
    pub neighbour_number: usize,
    /// k of the point kNN lists and the number of nearest segments kept per segment (PCL
    /// `region_neighbour_number_`, fixed at 100 in PCL).
    pub region_neighbour_number: usize,
    /// Clusters with fewer points are merged into their nearest region, and dropped if still
    /// smaller at the end.
    pub min_cluster_size: usize,
    /// Clusters with more points are dropped.
    pub max_cluster_size: usize,
    /// Order kNN lists by FLANN-style float32 squared distances (exact PCL reproduction on
    /// float32 data). Off: the f64 distances of the neighbour index.
    pub float32_distances: bool,
}

impl Default for RegionGrowingRgbParams {
    fn default() -> Self {
        RegionGrowingRgbParams {
            point_color_threshold: 6.0,
            region_color_threshold: 5.0,
            distance_threshold: 10.0,
            neighbour_number: 30,
            region_neighbour_number: 100,
            min_cluster_size: 600,
            max_cluster_size: i32::MAX as usize,
            float32_distances: true,
        }
    }
}

impl RegionGrowingRgbParams {
    /// What a PCL `RegionGrowingRGB` does when no setter is called: stored (squared) values
    /// 1225, 10 and 0.05, i.e. unsquared 35, √10 and √0.05 m; k 30; min cluster 10.
    pub fn pcl_compat_defaults() -> Self {
        RegionGrowingRgbParams {
            point_color_threshold: 35.0,
            region_color_threshold: 10f64.sqrt(),
            distance_threshold: 0.05f64.sqrt(),
            neighbour_number: 30,
            region_neighbour_number: 100,
            min_cluster_size: 10,
            max_cluster_size: i32::MAX as usize,
            float32_distances: true,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidParameter(m));
        for (name, v) in [
            ("point colour threshold", self.point_color_threshold),
            ("region colour threshold", self.region_color_threshold),
            ("distance threshold", self.distance_threshold),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        if self.neighbour_number == 0 || self.region_neighbour_number == 0 {
            return bad("neighbour numbers must be >= 1".into());
        }
        if self.min_cluster_size > self.max_cluster_size {
            return bad(format!(
                "min cluster size {} exceeds max {}",
                self.min_cluster_size, self.max_cluster_size
            ));
        }
        Ok(())
    }
}

/// Result of [`region_growing_rgb`]: the clusters plus the intermediate counts PCL logs.
#[derive(Debug, Clone, PartialEq)]
pub struct RegionGrowingRgbResult {
    /// Final clusters; ids in ascending order of the homogeneous region they came from.
    pub segmentation: Segmentation,
    /// Segments after growth (step 2).
    pub n_segments: usize,
    /// Homogeneous regions after the colour merge (step 5).
    pub n_regions: usize,
}

/// Compact kNN lists: `k` slots per row, `count[row]` of them used; point `i` is row `row[i]`
/// (rows follow the grid's cell order, for locality).
struct Knn {
    k: usize,
    row: Vec<u32>,
    idx: Vec<u32>,
    d2: Vec<f32>,
    count: Vec<u32>,
}

impl Knn {
    #[inline]
    fn row(&self, i: usize) -> (&[u32], &[f32]) {
        let r = self.row[i] as usize;
        let c = self.count[r] as usize;
        let o = r * self.k;
        (&self.idx[o..o + c], &self.d2[o..o + c])
    }
}

#[inline]
fn d2_f32(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    (dx * dx + dy * dy) + dz * dz
}

#[inline]
fn d2_f64(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    (dx * dx + dy * dy) + dz * dz
}

/// A packed, totally ordered (squared distance, index) key: sorting keys sorts by (d², index).
trait DistKey: Copy + Ord + Send {
    /// Packs a non-negative squared distance and an index.
    fn pack(d2: f64, i: u32) -> Self;
    /// The squared distance.
    fn d2(self) -> f64;
    /// The index.
    fn index(self) -> u32;
}

/// f32 distance bits (monotone for non-negative floats) above a u32 index.
impl DistKey for u64 {
    #[inline]
    fn pack(d2: f64, i: u32) -> Self {
        (u64::from((d2 as f32).to_bits()) << 32) | u64::from(i)
    }
    #[inline]
    fn d2(self) -> f64 {
        f64::from(f32::from_bits((self >> 32) as u32))
    }
    #[inline]
    fn index(self) -> u32 {
        self as u32
    }
}

/// f64 distance bits above a u32 index.
impl DistKey for u128 {
    #[inline]
    fn pack(d2: f64, i: u32) -> Self {
        (u128::from(d2.to_bits()) << 32) | u128::from(i)
    }
    #[inline]
    fn d2(self) -> f64 {
        f64::from_bits((self >> 32) as u64)
    }
    #[inline]
    fn index(self) -> u32 {
        self as u32
    }
}

/// Per-thread buffers of the grid kNN (reused across cells, so the inner loops never allocate).
struct Scratch<K> {
    /// Rows (in `sorted` order) of the current cell still without an exact answer.
    pending: Vec<usize>,
    /// Candidate points of the current block.
    cand: Vec<u32>,
    /// Packed (d², index) keys of one query.
    keys: Vec<K>,
    /// Candidate coordinates (f32 mode).
    c32: Vec<[f32; 3]>,
    /// Candidate coordinates (f64 mode).
    c64: Vec<[f64; 3]>,
}

impl<K> Default for Scratch<K> {
    fn default() -> Self {
        Scratch {
            pending: Vec::new(),
            cand: Vec::new(),
            keys: Vec::new(),
            c32: Vec::new(),
            c64: Vec::new(),
        }
    }
}

/// Largest ring (in cells) the grid search tries before falling back to the k-d tree.
const MAX_RING: i64 = 3;

/// The `k` nearest neighbours of every point, sorted by (d², index), in parallel.
///
/// An exact uniform-grid search accelerates the all-points query (kiddo's `nearest_n` is slow
/// for k ≈ 100): points are bucketed in cubic cells of side `h` (about the median kNN radius,
/// estimated on a sample with the shared index); for a query in cell C the candidates are the
/// cells within Chebyshev ring r of C, and the k best candidates are exact when the k-th
/// distance is below the query's distance to the block's boundary (every point outside the
/// block is farther), with a relative safety margin for rounding. Otherwise the ring grows, up
/// to [`MAX_RING`], and then the shared [`NeighborIndex`] answers (kNN(k + 12), re-ranked, as
/// the oracle's reference does).
///
/// In f32 mode distances are FLANN's float32 L2 on float32 points; otherwise the f64 d² the
/// neighbour index computes (the same expression, so the same order).
fn knn_lists(cloud: &PointCloud, index: &NeighborIndex, k: usize, f32_mode: bool) -> Knn {
    if f32_mode {
        knn_lists_keyed::<u64>(cloud, index, k, true)
    } else {
        knn_lists_keyed::<u128>(cloud, index, k, false)
    }
}

fn knn_lists_keyed<K: DistKey>(
    cloud: &PointCloud,
    index: &NeighborIndex,
    k: usize,
    f32_mode: bool,
) -> Knn {
    let n = cloud.len();
    let k = k.min(index.indexed_len()).max(1);
    let pos = &cloud.positions;
    let is_fin = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    let finite: Vec<usize> = (0..n).filter(|&i| is_fin(&pos[i])).collect();
    let p32: Vec<[f32; 3]> = if f32_mode {
        pos.par_iter()
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
            .collect()
    } else {
        Vec::new()
    };
    let dist = |q: usize, t: usize| -> f64 {
        if f32_mode {
            f64::from(d2_f32(&p32[q], &p32[t]))
        } else {
            d2_f64(&pos[q], &pos[t])
        }
    };

    // Cell size: the median k-th neighbour distance over a sample of about 2000 points.
    let step = (finite.len() / 2000).max(1);
    let sample: Vec<[f64; 3]> = finite.iter().step_by(step).map(|&i| pos[i]).collect();
    let mut radii: Vec<f64> = index
        .map_neighborhoods(&sample, Search::Knn(k), |_, nb| {
            nb.last().map_or(0.0, |&(d, _)| d.sqrt())
        })
        .unwrap_or_default();
    radii.retain(|r| r.is_finite() && *r > 0.0);
    radii.sort_unstable_by(f64::total_cmp);
    let h = radii.get(radii.len() / 2).copied().unwrap_or(0.0);
    let use_grid = h > 0.0 && h.is_finite();
    let cell = |x: f64| (x / h).floor() as i64;

    // Bucket the finite points by cell (sorted by key, then index).
    let mut sorted: Vec<([i64; 3], u32)> = finite
        .par_iter()
        .map(|&i| {
            let p = &pos[i];
            let kk = if use_grid {
                [cell(p[0]), cell(p[1]), cell(p[2])]
            } else {
                [0; 3]
            };
            (kk, i as u32)
        })
        .collect();
    sorted.par_sort_unstable();
    let mut cells: Vec<([i64; 3], usize, usize)> = Vec::new();
    for (j, &(kk, _)) in sorted.iter().enumerate() {
        match cells.last_mut() {
            Some(c) if c.0 == kk => c.2 = j + 1,
            _ => cells.push((kk, j, j + 1)),
        }
    }
    let cell_of: std::collections::HashMap<[i64; 3], usize> =
        cells.iter().enumerate().map(|(c, x)| (x.0, c)).collect();

    // Rows follow `sorted`; non-finite points get the last rows, with no neighbours.
    let mut row = vec![0u32; n];
    for (j, &(_, i)) in sorted.iter().enumerate() {
        row[i as usize] = j as u32;
    }
    let mut next = sorted.len();
    for (i, p) in pos.iter().enumerate() {
        if !is_fin(p) {
            row[i] = next as u32;
            next += 1;
        }
    }

    // Batches of consecutive cells of about 2048 points.
    let mut batches: Vec<(usize, usize)> = Vec::new();
    let mut c0 = 0;
    while c0 < cells.len() {
        let mut c1 = c0 + 1;
        while c1 < cells.len() && cells[c1].2 - cells[c0].1 < 2048 {
            c1 += 1;
        }
        batches.push((c0, c1));
        c0 = c1;
    }
    let gather = |c: usize, r: i64, out: &mut Vec<u32>| {
        out.clear();
        let kc = cells[c].0;
        for dx in -r..=r {
            for dy in -r..=r {
                for dz in -r..=r {
                    if let Some(&cc) = cell_of.get(&[kc[0] + dx, kc[1] + dy, kc[2] + dz]) {
                        let (_, s, e) = cells[cc];
                        out.extend(sorted[s..e].iter().map(|&(_, i)| i));
                    }
                }
            }
        }
    };
    let ask = if f32_mode { k + 12 } else { k };
    let parts: Vec<(Vec<u32>, Vec<f32>, Vec<u32>)> = batches
        .par_iter()
        .map_init(
            || (Scratch::<K>::default(), NeighborBuf::new()),
            |(sc, buf), &(c0, c1)| {
                let base = cells[c0].1;
                let npts = cells[c1 - 1].2 - base;
                let mut idx = vec![0u32; npts * k];
                let mut dst = vec![0f32; npts * k];
                let mut cnt = vec![0u32; npts];
                let mut put = |j: usize, keys: &[K]| {
                    let o = (j - base) * k;
                    for (t, &key) in keys.iter().enumerate() {
                        idx[o + t] = key.index();
                        dst[o + t] = key.d2() as f32;
                    }
                    cnt[j - base] = keys.len() as u32;
                };
                for (c, &(kc, s, e)) in cells.iter().enumerate().take(c1).skip(c0) {
                    sc.pending.clear();
                    sc.pending.extend(s..e);
                    let mut r = 1;
                    while !sc.pending.is_empty() && use_grid && r <= MAX_RING {
                        gather(c, r, &mut sc.cand);
                        if sc.cand.len() < k {
                            r += 1;
                            continue;
                        }
                        // Candidate coordinates, contiguous, in the distance's precision.
                        if f32_mode {
                            sc.c32.clear();
                            sc.c32.extend(sc.cand.iter().map(|&t| p32[t as usize]));
                        } else {
                            sc.c64.clear();
                            sc.c64.extend(sc.cand.iter().map(|&t| pos[t as usize]));
                        }
                        // The previous query of this block and its k-th d² among the
                        // candidates: by the triangle inequality every one of its k best lies
                        // within √d²ₖ + |q − prev| of the next query, so candidates beyond
                        // that (with a relative margin far above rounding) cannot be among the
                        // next query's k best.
                        let mut prev: Option<(usize, f64)> = None;
                        let Scratch {
                            pending,
                            cand,
                            keys,
                            c32,
                            c64,
                        } = &mut *sc;
                        pending.retain(|&j| {
                            let i = sorted[j].1 as usize;
                            // Distance from the query to the block's boundary.
                            let p = &pos[i];
                            let mut slack = f64::INFINITY;
                            for a in 0..3 {
                                let lo = (kc[a] - r) as f64 * h;
                                let hi = (kc[a] + r + 1) as f64 * h;
                                slack = slack.min(p[a] - lo).min(hi - p[a]);
                            }
                            let bound = slack * slack * (1.0 - 1e-5);
                            let cut = prev.map_or(f64::INFINITY, |(pi, pk)| {
                                let s = pk.sqrt() + d2_f64(p, &pos[pi]).sqrt();
                                s * s * 1.001 + 1e-300
                            });
                            let fill = |keys: &mut Vec<K>, cut: f64| {
                                keys.clear();
                                if f32_mode {
                                    let q = &p32[i];
                                    let cut = cut as f32;
                                    for (cp, &t) in c32.iter().zip(cand.iter()) {
                                        let d = d2_f32(q, cp);
                                        if d <= cut {
                                            keys.push(K::pack(f64::from(d), t));
                                        }
                                    }
                                } else {
                                    for (cp, &t) in c64.iter().zip(cand.iter()) {
                                        let d = d2_f64(p, cp);
                                        if d <= cut {
                                            keys.push(K::pack(d, t));
                                        }
                                    }
                                }
                            };
                            fill(keys, cut);
                            if keys.len() < k {
                                // Cannot happen (prev's k best pass the cut); stay exact anyway.
                                fill(keys, f64::INFINITY);
                            }
                            keys.select_nth_unstable(k - 1);
                            let kth = keys[k - 1].d2();
                            prev = Some((i, kth));
                            if kth >= bound {
                                return true;
                            }
                            keys.truncate(k);
                            keys.sort_unstable();
                            put(j, keys);
                            false
                        });
                        r += 1;
                    }
                    // Fallback: the shared k-d tree.
                    for &j in &sc.pending {
                        let i = sorted[j].1 as usize;
                        index.search_into(&pos[i], Search::Knn(ask), buf);
                        sc.keys.clear();
                        sc.keys
                            .extend(buf.indices.iter().map(|&t| K::pack(dist(i, t), t as u32)));
                        sc.keys.sort_unstable();
                        sc.keys.truncate(k);
                        put(j, &sc.keys);
                    }
                }
                (idx, dst, cnt)
            },
        )
        .collect();
    let mut idx = Vec::with_capacity(n * k);
    let mut d2 = Vec::with_capacity(n * k);
    let mut count = Vec::with_capacity(n);
    for (a, b, c) in parts {
        idx.extend_from_slice(&a);
        d2.extend_from_slice(&b);
        count.extend_from_slice(&c);
    }
    count.resize(n, 0);
    idx.resize(n * k, 0);
    d2.resize(n * k, 0.0);
    Knn {
        k,
        row,
        idx,
        d2,
        count,
    }
}

/// Segments a coloured cloud with PCL `RegionGrowingRGB` semantics (ALGORITHMS.md §3.1).
///
/// `index` must be built over `cloud` (it is shared with other stages). Non-finite points are
/// never seeds nor neighbours and end with label −1. Errors when the cloud has no colours or the
/// index does not match.
pub fn region_growing_rgb(
    cloud: &PointCloud,
    index: &NeighborIndex,
    params: &RegionGrowingRgbParams,
) -> Result<RegionGrowingRgbResult> {
    params.validate()?;
    check_index(cloud, index, "RegionGrowingRGB")?;
    let rgb = colors_u8(cloud, "RegionGrowingRGB")?;
    let n = cloud.len();
    if n == 0 {
        return Ok(RegionGrowingRgbResult {
            segmentation: Segmentation::default(),
            n_segments: 0,
            n_regions: 0,
        });
    }
    // PCL stores thresholds squared in float32.
    let sq32 = |t: f64| {
        let t = t as f32;
        f64::from(t * t)
    };
    let p2p = sq32(params.point_color_threshold);
    let r2r = sq32(params.region_color_threshold);
    let dthr = (params.distance_threshold as f32) * (params.distance_threshold as f32);

    let knn = knn_lists(
        cloud,
        index,
        params.region_neighbour_number,
        params.float32_distances,
    );
    let finite: Vec<bool> = cloud
        .positions
        .iter()
        .map(|p| p.iter().all(|v| v.is_finite()))
        .collect();

    // ---- 2. growth: one visit-order array; segment s is order[seg_start[s]..seg_start[s+1]].
    let grow_k = params.neighbour_number;
    let mut label = vec![-1i32; n];
    let mut order: Vec<u32> = Vec::with_capacity(n);
    let mut seg_start: Vec<usize> = Vec::new();
    for s in 0..n {
        if label[s] != -1 || !finite[s] {
            continue;
        }
        let seg = seg_start.len() as i32;
        seg_start.push(order.len());
        label[s] = seg;
        order.push(s as u32);
        let mut head = order.len() - 1;
        while head < order.len() {
            let c = order[head] as usize;
            head += 1;
            let cc = rgb[c];
            let (nb, _) = knn.row(c);
            for &q in &nb[..nb.len().min(grow_k)] {
                let q = q as usize;
                if label[q] != -1 {
                    continue;
                }
                if f64::from(rgb_d2(cc, rgb[q])) > p2p {
                    continue;
                }
                label[q] = seg;
                order.push(q as u32);
            }
        }
    }
    let nseg = seg_start.len();
    seg_start.push(order.len());
    let seg_points = |s: usize| &order[seg_start[s]..seg_start[s + 1]];

    // ---- 3. segment colours: truncated integer means.
    let seg_color: Vec<[u32; 3]> = (0..nseg)
        .into_par_iter()
        .map(|s| {
            let pts = seg_points(s);
            let mut sum = [0u64; 3];
            for &p in pts {
                for a in 0..3 {
                    sum[a] += u64::from(rgb[p as usize][a]);
                }
            }
            let m = pts.len() as u64;
            [
                (sum[0] / m) as u32,
                (sum[1] / m) as u32,
                (sum[2] / m) as u32,
            ]
        })
        .collect();

    // ---- 4. segment neighbours: min d² per neighbouring segment, the nk nearest kept, sorted
    // by (d², segment).
    let nk = params.region_neighbour_number;
    let seg_nb: Vec<Vec<(f32, u32)>> = (0..nseg)
        .into_par_iter()
        .with_min_len(64)
        .map_init(
            || (vec![f32::INFINITY; nseg], Vec::<u32>::new()),
            |(best, touched), s| {
                for &p in seg_points(s) {
                    let (nb, d2) = knn.row(p as usize);
                    for (&q, &d) in nb.iter().zip(d2) {
                        let b = label[q as usize];
                        if b == s as i32 || b < 0 {
                            continue;
                        }
                        let slot = &mut best[b as usize];
                        if *slot == f32::INFINITY {
                            touched.push(b as u32);
                            *slot = d;
                        } else if d < *slot {
                            *slot = d;
                        }
                    }
                }
                let mut out: Vec<(f32, u32)> =
                    touched.iter().map(|&b| (best[b as usize], b)).collect();
                for &b in touched.iter() {
                    best[b as usize] = f32::INFINITY;
                }
                touched.clear();
                out.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                out.truncate(nk);
                out
            },
        )
        .collect();

    // ---- 5. greedy colour merge into homogeneous regions.
    let mut seg_region = vec![-1i32; nseg];
    let mut region_pts: Vec<usize> = Vec::new();
    for i in 0..nseg {
        if seg_region[i] == -1 {
            seg_region[i] = region_pts.len() as i32;
            region_pts.push(seg_points(i).len());
        }
        let cur = seg_region[i];
        for &(d, j) in &seg_nb[i] {
            let j = j as usize;
            if d > dthr || seg_region[j] != -1 {
                continue;
            }
            let diff = rgb_d2_u32(seg_color[i], seg_color[j]) as f64;
            if diff < r2r {
                seg_region[j] = cur;
                region_pts[cur as usize] += seg_points(j).len();
            }
        }
    }
    let nreg = region_pts.len();

    // ---- 6. small-region merge, regions in index order.
    let mut region_segs: Vec<Vec<u32>> = vec![Vec::new(); nreg];
    for (s, &r) in seg_region.iter().enumerate() {
        region_segs[r as usize].push(s as u32);
    }
    let min_size = params.min_cluster_size;
    for r in 0..nreg {
        if region_pts[r] >= min_size || region_segs[r].is_empty() {
            continue;
        }
        // The nearest segment outside r by (distance, segment index), over r's segments' lists.
        let mut nearest: Option<(f32, u32)> = None;
        for &s in &region_segs[r] {
            for &(d, b) in &seg_nb[s as usize] {
                if seg_region[b as usize] == r as i32 {
                    continue;
                }
                if nearest.is_none_or(|(bd, bb)| (d, b) < (bd, bb)) {
                    nearest = Some((d, b));
                }
                // Lists are sorted: the first outside entry is this segment's nearest.
                break;
            }
        }
        let Some((_, b)) = nearest else { continue };
        let tgt = seg_region[b as usize] as usize;
        let moved = std::mem::take(&mut region_segs[r]);
        for &s in &moved {
            seg_region[s as usize] = tgt as i32;
        }
        region_segs[tgt].extend_from_slice(&moved);
        region_pts[tgt] += region_pts[r];
        region_pts[r] = 0;
    }

    // ---- 7. assemble, filter by size; cluster ids in region order.
    let mut region_cluster = vec![-1i32; nreg];
    let mut n_clusters = 0i32;
    for r in 0..nreg {
        let sz = region_pts[r];
        if !region_segs[r].is_empty() && sz >= min_size && sz <= params.max_cluster_size {
            region_cluster[r] = n_clusters;
            n_clusters += 1;
        }
    }
    let labels: Vec<i32> = label
        .par_iter()
        .map(|&s| {
            if s < 0 {
                -1
            } else {
                region_cluster[seg_region[s as usize] as usize]
            }
        })
        .collect();
    let segmentation = Segmentation::from_labels(labels)?;
    Ok(RegionGrowingRgbResult {
        segmentation,
        n_segments: nseg,
        n_regions: nreg,
    })
}

#[inline]
fn rgb_d2_u32(a: [u32; 3], b: [u32; 3]) -> u64 {
    let d = |x: u32, y: u32| {
        let t = i64::from(x) - i64::from(y);
        (t * t) as u64
    };
    d(a[0], b[0]) + d(a[1], b[1]) + d(a[2], b[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(pts: Vec<[f64; 3]>, cols: Vec<[u8; 3]>) -> PointCloud {
        PointCloud::from_rgb8(pts, &cols)
    }

    #[test]
    fn two_colours_on_a_line_give_two_clusters_without_merging() {
        // 20 red then 20 blue points on a line: growth keeps them apart, and the region colour
        // threshold keeps the segments apart.
        let pts: Vec<[f64; 3]> = (0..40).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect();
        let cols: Vec<[u8; 3]> = (0..40)
            .map(|i| if i < 20 { [200, 0, 0] } else { [0, 0, 200] })
            .collect();
        let c = cloud(pts, cols);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let p = RegionGrowingRgbParams {
            min_cluster_size: 1,
            ..Default::default()
        };
        let r = region_growing_rgb(&c, &idx, &p).unwrap();
        assert_eq!(r.n_segments, 2);
        assert_eq!(r.segmentation.clusters.len(), 2);
        assert_eq!(r.segmentation.clusters[0], (0..20).collect::<Vec<_>>());
        // With min 30, the region of 20 merges into its nearest neighbour: one cluster.
        let p = RegionGrowingRgbParams {
            min_cluster_size: 30,
            ..Default::default()
        };
        let r = region_growing_rgb(&c, &idx, &p).unwrap();
        assert_eq!(r.segmentation.clusters.len(), 1);
        assert_eq!(r.segmentation.clusters[0].len(), 40);
    }

    #[test]
    fn growth_compares_with_the_current_point_and_chains() {
        // A ramp of colour steps 5 (≤ 6) chains into one segment although its ends differ by 95.
        let pts: Vec<[f64; 3]> = (0..20).map(|i| [i as f64, 0.0, 0.0]).collect();
        let cols: Vec<[u8; 3]> = (0..20).map(|i| [(i * 5) as u8, 0, 0]).collect();
        let c = cloud(pts, cols);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        let p = RegionGrowingRgbParams {
            min_cluster_size: 1,
            neighbour_number: 3,
            ..Default::default()
        };
        let r = region_growing_rgb(&c, &idx, &p).unwrap();
        assert_eq!(r.n_segments, 1);
        // Step 7 > 6 everywhere: every point is its own segment; the colour merge (mean colour
        // distance² 49 ≥ 25) keeps them apart.
        let cols: Vec<[u8; 3]> = (0..20).map(|i| [(i * 7) as u8, 0, 0]).collect();
        let c = cloud((0..20).map(|i| [i as f64, 0.0, 0.0]).collect(), cols);
        let r = region_growing_rgb(&c, &idx, &p).unwrap();
        assert_eq!(r.n_segments, 20);
        assert_eq!(r.n_regions, 20);
    }

    #[test]
    fn missing_colours_and_wrong_index_are_errors() {
        let c = PointCloud::from_positions(vec![[0.0; 3], [1.0, 0.0, 0.0]]);
        let idx = NeighborIndex::from_cloud(&c).unwrap();
        assert!(region_growing_rgb(&c, &idx, &Default::default()).is_err());
        let c2 = cloud(vec![[0.0; 3]], vec![[1, 2, 3]]);
        assert!(region_growing_rgb(&c2, &idx, &Default::default()).is_err());
    }
}
