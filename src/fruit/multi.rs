//! Several fruits per cluster (touching apples) and fruits split across clusters
//! (ALGORITHMS.md §10.4, after Mai et al. 2015).
//!
//! Per cluster: repeat RANSAC → refine → remove the support shell (points within
//! `removal_factor`·τ of the sphere) until no sphere has `n_min` = max(`min_inliers`,
//! `min_inlier_fraction`·|cluster|) inliers, fewer than `n_min` points remain, or
//! `max_spheres_per_cluster` spheres were found. Clusters run in parallel (rayon), each with its
//! own seed derived from [`RansacParams::seed`], the cluster index and the round, so the result is
//! deterministic. Afterwards, spheres whose centres are closer than `merge_factor`·(r1 + r2) are
//! the same fruit seen in two segments: their inliers are pooled and refitted (geometric LM from
//! the sphere with more inliers); if that refit leaves the radius bounds, the sphere with more
//! inliers is kept, as §10.4 says.

use rayon::prelude::*;

use super::ransac::{RansacParams, SphereFit, inliers_of, ransac_sphere_subset};
use super::sphere::{Sphere, fit_geometric};
use crate::error::{Error, Result};

/// Settings of the multi-fruit extraction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultiSphereParams {
    /// The RANSAC search for each sphere (threshold τ, radius bounds, confidence, seed).
    pub ransac: RansacParams,
    /// Absolute minimum inlier count of a fruit. Default 50.
    pub min_inliers: usize,
    /// Minimum inlier count as a fraction of the cluster size. Default 0.2.
    pub min_inlier_fraction: f64,
    /// The fraction rule asks for at most this many inliers (`usize::MAX`: no cap, §10.4). A
    /// cluster that merged an apple with leaves or other apples is large, and 0.2 of it can
    /// exceed the apple's own point count, so the apple is never extracted. Default
    /// `usize::MAX`.
    pub min_inlier_fraction_cap: usize,
    /// At most this many spheres per cluster (M_max). Default 20.
    pub max_spheres_per_cluster: usize,
    /// Support removed after each sphere: points within this many τ of it. Default 2.
    pub removal_factor: f64,
    /// Two spheres are one fruit when their centres are closer than this × (r1 + r2).
    /// Default 0.5.
    pub merge_factor: f64,
}

impl Default for MultiSphereParams {
    fn default() -> Self {
        MultiSphereParams {
            ransac: RansacParams::default(),
            min_inliers: 50,
            min_inlier_fraction: 0.2,
            min_inlier_fraction_cap: usize::MAX,
            max_spheres_per_cluster: 20,
            removal_factor: 2.0,
            merge_factor: 0.5,
        }
    }
}

/// One detected fruit.
#[derive(Debug, Clone, PartialEq)]
pub struct FruitSphere {
    /// Centre and radius, metres.
    pub sphere: Sphere,
    /// Indices of the input points supporting it (within τ), ascending. After a merge, the
    /// union of the merged spheres' supports that lie within τ of the merged sphere.
    pub inliers: Vec<usize>,
    /// Root mean square of ‖p − c‖ − r over `inliers`.
    pub rms: f64,
    /// Index of the cluster it was found in (the first one, after a merge).
    pub cluster: usize,
    /// Every cluster that contributed (more than one after a merge), ascending.
    pub clusters: Vec<usize>,
}

/// All fruits found, in the order (cluster, extraction round), merged spheres in place of the
/// first of their parts.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MultiSphereResult {
    /// The fruits.
    pub fruits: Vec<FruitSphere>,
    /// How many sphere pairs were merged.
    pub merges: usize,
}

fn mix_seed(seed: u64, cluster: usize, round: usize) -> u64 {
    // SplitMix64 finaliser over (seed, cluster, round): independent streams per extraction.
    let mut z = seed
        ^ (cluster as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (round as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl MultiSphereParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> Result<()> {
        self.ransac.validate()?;
        if !(0.0..=1.0).contains(&self.min_inlier_fraction) {
            return Err(Error::InvalidParameter(format!(
                "min_inlier_fraction must lie in [0, 1], got {}",
                self.min_inlier_fraction
            )));
        }
        if !(self.removal_factor > 0.0 && self.removal_factor.is_finite()) {
            return Err(Error::InvalidParameter(format!(
                "removal_factor must be positive, got {}",
                self.removal_factor
            )));
        }
        if !(self.merge_factor >= 0.0 && self.merge_factor.is_finite()) {
            return Err(Error::InvalidParameter(format!(
                "merge_factor must be non-negative, got {}",
                self.merge_factor
            )));
        }
        Ok(())
    }
}

/// A test every extracted sphere must pass (sphere, inlier count) to be kept as a fruit; a
/// rejected sphere's support shell is still removed, so the extraction goes on past it.
pub type AcceptSphere<'a> = &'a (dyn Fn(&Sphere, usize) -> bool + Sync);

/// Iterative extraction inside one cluster.
fn extract_cluster(
    points: &[[f64; 3]],
    cluster_index: usize,
    cluster: &[usize],
    params: &MultiSphereParams,
    accept: AcceptSphere<'_>,
) -> Result<Vec<FruitSphere>> {
    let n_min = params
        .min_inliers
        .max(
            ((params.min_inlier_fraction * cluster.len() as f64).ceil() as usize)
                .min(params.min_inlier_fraction_cap),
        )
        .max(5);
    let mut remaining: Vec<usize> = cluster.to_vec();
    let mut found = Vec::new();
    let tau = params.ransac.threshold;
    for round in 0..params.max_spheres_per_cluster {
        if remaining.len() < n_min {
            break;
        }
        let rp = RansacParams {
            seed: mix_seed(params.ransac.seed, cluster_index, round),
            ..params.ransac
        };
        let Some(SphereFit {
            sphere,
            inliers,
            rms,
            ..
        }) = ransac_sphere_subset(points, &remaining, &rp)?
        else {
            break;
        };
        if inliers.len() < n_min {
            break;
        }
        let shell = inliers_of(points, &remaining, &sphere, params.removal_factor * tau);
        let mut remove = shell;
        remove.sort_unstable();
        remaining.retain(|i| remove.binary_search(i).is_err());
        if !accept(&sphere, inliers.len()) {
            continue;
        }
        found.push(FruitSphere {
            sphere,
            inliers,
            rms,
            cluster: cluster_index,
            clusters: vec![cluster_index],
        });
    }
    Ok(found)
}

/// Merges fruits whose centres are closer than `merge_factor`·(r1 + r2), repeatedly, the
/// fruit with more inliers absorbing the other.
fn merge_split_fruits(
    points: &[[f64; 3]],
    mut fruits: Vec<FruitSphere>,
    params: &MultiSphereParams,
) -> (Vec<FruitSphere>, usize) {
    let tau = params.ransac.threshold;
    let mut merges = 0;
    loop {
        let mut pair = None;
        'search: for a in 0..fruits.len() {
            for b in a + 1..fruits.len() {
                let (fa, fb) = (&fruits[a].sphere, &fruits[b].sphere);
                if fa.center_distance(fb) < params.merge_factor * (fa.radius + fb.radius) {
                    pair = Some((a, b));
                    break 'search;
                }
            }
        }
        let Some((a, b)) = pair else {
            break;
        };
        let fb = fruits.remove(b);
        let fa = &mut fruits[a];
        let (big, small) = if fb.inliers.len() > fa.inliers.len() {
            (fb.clone(), fa.clone())
        } else {
            (fa.clone(), fb.clone())
        };
        let mut pool: Vec<usize> = big.inliers.iter().chain(&small.inliers).copied().collect();
        pool.sort_unstable();
        pool.dedup();
        let mut merged = big.clone();
        if let Some(fit) = fit_geometric(points, &pool, &big.sphere, &params.ransac.lm)
            && params.ransac.radius_ok(fit.sphere.radius)
        {
            let inl = inliers_of(points, &pool, &fit.sphere, tau);
            if inl.len() >= big.inliers.len() {
                merged.sphere = fit.sphere;
                merged.rms = {
                    let ss: f64 = inl
                        .iter()
                        .map(|&i| fit.sphere.signed_distance(&points[i]).powi(2))
                        .sum();
                    if inl.is_empty() {
                        0.0
                    } else {
                        (ss / inl.len() as f64).sqrt()
                    }
                };
                merged.inliers = inl;
            }
        }
        let mut clusters: Vec<usize> = fa.clusters.iter().chain(&fb.clusters).copied().collect();
        clusters.sort_unstable();
        clusters.dedup();
        merged.cluster = fa.cluster.min(fb.cluster);
        merged.clusters = clusters;
        *fa = merged;
        merges += 1;
    }
    (fruits, merges)
}

/// Finds every fruit sphere in `clusters` (lists of indices into `points`, e.g. Euclidean
/// clusters of the fruit-coloured points; pass one cluster with every index to search the whole
/// cloud), then merges spheres split across clusters.
///
/// Errors on invalid parameters, an index outside `points` or a non-finite point.
pub fn extract_spheres(
    points: &[[f64; 3]],
    clusters: &[Vec<usize>],
    params: &MultiSphereParams,
) -> Result<MultiSphereResult> {
    extract_spheres_with(points, clusters, params, &|_, _| true)
}

/// [`extract_spheres`] keeping only the spheres that pass `accept` (called with the RANSAC
/// sphere and its inlier count, before the merge). Rejected spheres still take their support
/// shell out of the cluster and count as an extraction round.
pub fn extract_spheres_with(
    points: &[[f64; 3]],
    clusters: &[Vec<usize>],
    params: &MultiSphereParams,
    accept: AcceptSphere<'_>,
) -> Result<MultiSphereResult> {
    params.validate()?;
    // Largest clusters first, so that rayon does not leave the biggest one for last.
    let mut by_size: Vec<usize> = (0..clusters.len()).collect();
    by_size.sort_by_key(|&c| std::cmp::Reverse(clusters[c].len()));
    let mut per_cluster: Vec<(usize, Vec<FruitSphere>)> = by_size
        .par_iter()
        .map(|&ci| {
            Ok((
                ci,
                extract_cluster(points, ci, &clusters[ci], params, accept)?,
            ))
        })
        .collect::<Result<_>>()?;
    per_cluster.sort_by_key(|(ci, _)| *ci);
    let fruits: Vec<FruitSphere> = per_cluster.into_iter().flat_map(|(_, f)| f).collect();
    let (fruits, merges) = merge_split_fruits(points, fruits, params);
    Ok(MultiSphereResult { fruits, merges })
}
