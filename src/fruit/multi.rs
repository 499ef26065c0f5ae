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
//!
//! **Two spheres for one** ([`split_two`], issue 7 item 2): whether the points of one sphere
//! are explained clearly better by two spheres of about a prior radius (two touching fruits
//! fitted together), by a penalised truncated-Gaussian likelihood (BIC); the recall pass of
//! `pipeline::fruits` runs it on the first-pass fruits larger than the scan's typical one
//! (`pipeline::fruit_points`, step 11).
//!
//! **Local proposals** ([`MultiSphereParams::local`], [`LocalProposals`]; off by default). A
//! uniform 4-point sample lands on a fruit of m points in a cluster of N with probability
//! (m/N)⁴ (about 1e-8 for a 40-point apple in a 4 000-point cluster), and the §10.4 loop stops
//! at the first round whose best sphere falls short of n_min, so a small apple in a large
//! cluster, or one below the fraction rule's n_min, is never proposed. The local phase runs
//! after the cluster-wide rounds: the points left that lie more than `clearance`·τ from every
//! sphere the cluster gave are seeds, taken in cluster order at a spacing of `spacing`·ρ; each
//! seed's ball (radius ρ = `ball`·r_max) is searched by [`ransac_sphere_local`] (the seed and
//! three ball points per sample), the best sphere is refined over all the points left, and it
//! is extracted like a round's sphere when it holds `min_inliers` (not the fraction rule) and
//! is not a sphere of the cluster found again. **Measured and not adopted** (session 14, the
//! fruits experiment `--scenes 8 --seed S --min-points 30 --breakdown-scenes 0 --model
//! models/default.json --diagnose`, `--local-proposals` for [`LocalProposals`]'s defaults):
//! model path, apples at 0.8–2 m found and false positives, before the recall pass's
//! front-facing step: 393 → 393 of 407 (seed 1000), 375 → 375 of 395 (seed 2000), false
//! positives 19 → 21 and 14 → 16; with it (the default): 394 → 395 and 377 → 377, false
//! positives 20 → 22 and 13 → 15. The ground-truth-cluster table's rows did not move, but it
//! fitted one sphere more on seed 1000 (on an apple too little seen to be scored) and two
//! false positives more outside 0.8–2 m on seed 2000. It costs time on large clusters: the
//! colour-threshold path's fruit stage took 120 → 217 ms a scene (median; consecutive runs at
//! load 5–7). Of the 34 apples the model path missed there (front-facing step off), one lay in
//! a large cluster that gave no sphere (51 of its points among 3 920 fruit-coloured points
//! that uniform samples never fitted within the radius bounds): the local phase proposed
//! spheres there, none within r/2 of the apple, and the recall pass's cluster-share rule would
//! reject one that was (51 inliers of 3 920). Most misses had a small cluster of their own or
//! no cluster at all (`fruit_points`, step 9).

use rayon::prelude::*;

use super::ransac::{
    RansacParams, SphereFit, inliers_of, ransac_sphere_local, ransac_sphere_subset,
};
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
    /// Local proposals after the cluster-wide rounds stop ([`LocalProposals`], module docs);
    /// `None` leaves them out (§10.4 as written). Default `None`.
    pub local: Option<LocalProposals>,
}

/// Local proposals (module docs): once the cluster-wide RANSAC rounds of a cluster stop, the
/// points left that lie away from every sphere the cluster gave are searched locally, seed by
/// seed, with [`ransac_sphere_local`] (the seed and three points of its ball), so that a small
/// apple in a large cluster (a uniform sample lands on it with probability (m/N)⁴) or one below
/// the fraction rule's inlier minimum is still proposed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalProposals {
    /// Radius of a seed's ball, in units of [`RansacParams::radius_max`]. Default 1.0 (a
    /// fruit's visible cap spans at most its diameter, so a seed on it has most of it in
    /// the ball).
    pub ball: f64,
    /// A point is a seed only when it lies farther than this many τ from the surface of every
    /// sphere the cluster gave (accepted or not): the noise tails of a fitted fruit are no new
    /// fruit. Default 3.
    pub clearance: f64,
    /// A point within this share of the ball radius of an earlier seed is not a seed (the seeds
    /// cover the points at this spacing). Default 0.5.
    pub spacing: f64,
    /// The local phase runs only when at least this many seed points remain. Default 20.
    pub min_points: usize,
    /// RANSAC iterations per seed at most (fewer when the ball's inlier ratio allows).
    /// Default 200.
    pub iterations: usize,
    /// At most this many seeds per cluster. Default 64.
    pub max_seeds: usize,
}

impl Default for LocalProposals {
    fn default() -> Self {
        LocalProposals {
            ball: 1.0,
            clearance: 3.0,
            spacing: 0.5,
            min_points: 20,
            iterations: 200,
            max_seeds: 64,
        }
    }
}

impl LocalProposals {
    /// Checks the domains: `ball`, `clearance` and `spacing` finite and positive,
    /// `iterations` at least 1.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("ball", self.ball),
            ("clearance", self.clearance),
            ("spacing", self.spacing),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidParameter(format!(
                    "local proposals {name} must be finite and positive, got {v}"
                )));
            }
        }
        if self.iterations == 0 {
            return Err(Error::InvalidParameter(
                "local proposals iterations must be at least 1".into(),
            ));
        }
        Ok(())
    }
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
            local: None,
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
        if let Some(l) = &self.local {
            l.validate()?;
        }
        Ok(())
    }
}

/// A test every extracted sphere must pass (sphere, inlier count) to be kept as a fruit; a
/// rejected sphere's support shell is still removed, so the extraction goes on past it.
pub type AcceptSphere<'a> = &'a (dyn Fn(&Sphere, usize) -> bool + Sync);

/// Iterative extraction inside one cluster: the cluster-wide rounds of §10.4, then the local
/// phase ([`MultiSphereParams::local`]).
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
    // Every sphere extracted here, kept or not (the local phase seeds away from them).
    let mut extracted: Vec<Sphere> = Vec::new();
    let mut rounds = 0;
    while rounds < params.max_spheres_per_cluster && remaining.len() >= n_min {
        let rp = RansacParams {
            seed: mix_seed(params.ransac.seed, cluster_index, rounds),
            ..params.ransac
        };
        let Some(fit) = ransac_sphere_subset(points, &remaining, &rp)? else {
            break;
        };
        if fit.inliers.len() < n_min {
            break;
        }
        rounds += 1;
        let mut out = Extracted {
            remaining: &mut remaining,
            extracted: &mut extracted,
            found: &mut found,
        };
        out.take(points, fit, cluster_index, params, accept);
    }
    if let Some(lp) = &params.local {
        local_phase(
            points,
            cluster_index,
            lp,
            params,
            accept,
            rounds,
            Extracted {
                remaining: &mut remaining,
                extracted: &mut extracted,
                found: &mut found,
            },
        )?;
    }
    Ok(found)
}

/// The state of one cluster's extraction: the points not yet removed (in cluster order), every
/// sphere extracted (kept or not) and the fruits kept.
struct Extracted<'a> {
    remaining: &'a mut Vec<usize>,
    extracted: &'a mut Vec<Sphere>,
    found: &'a mut Vec<FruitSphere>,
}

impl Extracted<'_> {
    /// Takes one extracted sphere out of the cluster: its support shell (`removal_factor`·τ)
    /// leaves `remaining`, it joins `extracted`, and, when `accept` keeps it, `found`.
    fn take(
        &mut self,
        points: &[[f64; 3]],
        fit: SphereFit,
        cluster_index: usize,
        params: &MultiSphereParams,
        accept: AcceptSphere<'_>,
    ) {
        let SphereFit {
            sphere,
            inliers,
            rms,
            ..
        } = fit;
        let mut remove = inliers_of(
            points,
            self.remaining,
            &sphere,
            params.removal_factor * params.ransac.threshold,
        );
        remove.sort_unstable();
        self.remaining.retain(|i| remove.binary_search(i).is_err());
        self.extracted.push(sphere);
        if accept(&sphere, inliers.len()) {
            self.found.push(FruitSphere {
                sphere,
                inliers,
                rms,
                cluster: cluster_index,
                clusters: vec![cluster_index],
            });
        }
    }
}

/// The local phase of one cluster ([`LocalProposals`], module docs), after `rounds`
/// extraction rounds.
fn local_phase(
    points: &[[f64; 3]],
    cluster_index: usize,
    lp: &LocalProposals,
    params: &MultiSphereParams,
    accept: AcceptSphere<'_>,
    mut rounds: usize,
    mut state: Extracted<'_>,
) -> Result<()> {
    let n_local = params.min_inliers.max(5);
    let clear = lp.clearance * params.ransac.threshold;
    let seeds: Vec<usize> = state
        .remaining
        .iter()
        .copied()
        .filter(|&i| {
            state
                .extracted
                .iter()
                .all(|s| s.residual(&points[i]) > clear)
        })
        .collect();
    if seeds.len() < lp.min_points.max(n_local) {
        return Ok(());
    }
    let rho = lp.ball * params.ransac.radius_max;
    let (rho2, gap2) = (rho * rho, (lp.spacing * rho).powi(2));
    let d2 = |a: &[f64; 3], b: &[f64; 3]| {
        (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
    };
    let mut covered = vec![false; seeds.len()];
    let mut tried = 0;
    for k in 0..seeds.len() {
        if tried >= lp.max_seeds || rounds >= params.max_spheres_per_cluster {
            break;
        }
        if covered[k] {
            continue;
        }
        let seed = seeds[k];
        let q = points[seed];
        for (c, &j) in covered.iter_mut().zip(&seeds) {
            if d2(&points[j], &q) < gap2 {
                *c = true;
            }
        }
        if !state.remaining.contains(&seed) {
            continue;
        }
        tried += 1;
        let ball: Vec<usize> = state
            .remaining
            .iter()
            .copied()
            .filter(|&j| d2(&points[j], &q) < rho2)
            .collect();
        if ball.len() < n_local {
            continue;
        }
        let rp = RansacParams {
            seed: mix_seed(params.ransac.seed ^ LOCAL_STREAM, cluster_index, tried),
            max_iterations: lp.iterations,
            ..params.ransac
        };
        let Some(fit) = ransac_sphere_local(points, seed, &ball, state.remaining, &rp)? else {
            continue;
        };
        // A new fruit only: not one extracted here already (a sphere on the noise tails of a
        // fitted fruit is about concentric with it).
        let dup = state.extracted.iter().any(|e| {
            e.center_distance(&fit.sphere) < params.merge_factor * (e.radius + fit.sphere.radius)
        });
        if fit.inliers.len() < n_local || dup {
            continue;
        }
        rounds += 1;
        state.take(points, fit, cluster_index, params, accept);
    }
    Ok(())
}

/// Seeds the local phase's random streams apart from the cluster-wide rounds'.
const LOCAL_STREAM: u64 = 0x5EED_10CA_1000_0000;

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

/// Settings of [`split_two`]: the two-sphere hypothesis for a sphere that may span two touching
/// fruits (issue 7 item 2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoSphereParams {
    /// The RANSAC search of each of the two spheres (τ, seed; the radius bounds should hold
    /// the prior's `radius` comfortably, e.g. ±15 %).
    pub ransac: RansacParams,
    /// The prior on each fruit's radius: (mean, standard deviation), metres (the scan's
    /// typical radius and its spread). The one sphere pays the same prior, so a sphere much
    /// larger than the scan's fruits is less likely than two of the typical size.
    pub radius: (f64, f64),
    /// Each of the two spheres needs at least this many inliers (within τ).
    pub min_inliers: usize,
    /// The two centres must lie at least this × (r1 + r2) apart (two fruits, not one fitted
    /// twice; [`MultiSphereParams::merge_factor`]).
    pub merge_factor: f64,
}

/// Two spheres where one was (see [`split_two`]), with the log-likelihood gain of the pair over
/// the one sphere (after the penalty).
#[derive(Debug, Clone, PartialEq)]
pub struct TwoSphereSplit {
    /// The two spheres, the one with more inliers first.
    pub spheres: [SphereFit; 2],
    /// ℓ(two) − ℓ(one) − 2 ln n (nats; positive when kept).
    pub gain: f64,
}

/// The truncated-Gaussian negative log-likelihood (in units of 1/(2σ²)) of the points `pool`
/// under the nearer of `spheres`: Σ min(e², τ²), e the distance to the nearer surface.
fn truncated_cost(points: &[[f64; 3]], pool: &[usize], spheres: &[Sphere], tau: f64) -> f64 {
    pool.iter()
        .map(|&i| {
            spheres
                .iter()
                .map(|s| s.residual(&points[i]).powi(2))
                .fold(tau * tau, f64::min)
        })
        .sum()
}

/// **The two-sphere hypothesis** (issue 7 item 2): whether the points `pool` (indices into
/// `points`; the fruit points around `one`) are explained clearly better by two spheres of
/// about the prior's radius than by the one sphere `one`. The first sphere is RANSAC's best on
/// the pool, the second RANSAC's best on what the first's support (2τ) leaves; each must hold
/// `min_inliers` and the two must be distinct fruits. They are kept when the penalised
/// log-likelihood of the pair beats the one sphere's: with the residuals truncated at τ
/// (an MSAC likelihood, σ̂ from the one sphere's inliers, 1.4826·MAD, at least τ/4) and each
/// radius under the Gaussian prior, ℓ(two) − ℓ(one) must exceed the BIC penalty of the four
/// more parameters, 2 ln n. No threshold is tuned: a split needs the evidence.
///
/// Returns `None` when no such pair is found. Errors on invalid RANSAC settings or indices
/// outside `points`.
pub fn split_two(
    points: &[[f64; 3]],
    pool: &[usize],
    one: &Sphere,
    params: &TwoSphereParams,
) -> Result<Option<TwoSphereSplit>> {
    let n_min = params.min_inliers.max(5);
    if pool.len() < 2 * n_min {
        return Ok(None);
    }
    let tau = params.ransac.threshold;
    let Some(a) = ransac_sphere_subset(points, pool, &params.ransac)? else {
        return Ok(None);
    };
    if a.inliers.len() < n_min {
        return Ok(None);
    }
    let rest: Vec<usize> = pool
        .iter()
        .copied()
        .filter(|&i| a.sphere.residual(&points[i]) > 2.0 * tau)
        .collect();
    let rp = RansacParams {
        seed: mix_seed(params.ransac.seed, 1, 1),
        ..params.ransac
    };
    let Some(b) = ransac_sphere_subset(points, &rest, &rp)? else {
        return Ok(None);
    };
    if b.inliers.len() < n_min
        || a.sphere.center_distance(&b.sphere)
            < params.merge_factor * (a.sphere.radius + b.sphere.radius)
    {
        return Ok(None);
    }
    // σ̂ from the one sphere's own inliers.
    let mut e: Vec<f64> = pool
        .iter()
        .map(|&i| one.signed_distance(&points[i]))
        .filter(|e| e.abs() < tau)
        .collect();
    if e.len() < 5 {
        return Ok(None);
    }
    let mid = e.len() / 2;
    let med = *e.select_nth_unstable_by(mid, f64::total_cmp).1;
    let mut dev: Vec<f64> = e.iter().map(|v| (v - med).abs()).collect();
    let mad = *dev.select_nth_unstable_by(mid, f64::total_cmp).1;
    let sigma = (1.4826 * mad).max(0.25 * tau);
    let (r0, sd) = params.radius;
    let prior = |r: f64| {
        if sd > 0.0 {
            (r - r0).powi(2) / (2.0 * sd * sd)
        } else {
            0.0
        }
    };
    let two2 = 2.0 * sigma * sigma;
    let nll_one = truncated_cost(points, pool, &[*one], tau) / two2 + prior(one.radius);
    let nll_two = truncated_cost(points, pool, &[a.sphere, b.sphere], tau) / two2
        + prior(a.sphere.radius)
        + prior(b.sphere.radius);
    let gain = nll_one - nll_two - 2.0 * (pool.len() as f64).ln();
    if gain <= 0.0 {
        return Ok(None);
    }
    Ok(Some(TwoSphereSplit {
        spheres: [a, b],
        gain,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A 45-point cap of an apple (first in the cluster's order, so that the local phase's
    /// seed budget reaches it) beside a 1 m × 1 m noisy patch of 3 000 points (bark, a patch
    /// of soil), 44 mm from its edge, as one cluster seen from the origin.
    fn patch_and_cap() -> (Vec<[f64; 3]>, Sphere) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let apple = Sphere {
            center: [0.575, 0.0, 1.03],
            radius: 0.04,
        };
        let mut pts = Vec::new();
        while pts.len() < 45 {
            let theta: f64 = rng.random_range(0.0..50f64.to_radians());
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let r = apple.radius + rng.random_range(-0.001..0.001);
            pts.push([
                apple.center[0] + r * theta.sin() * phi.cos(),
                apple.center[1] + r * theta.sin() * phi.sin(),
                apple.center[2] - r * theta.cos(),
            ]);
        }
        for _ in 0..3000 {
            pts.push([
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                1.0 + rng.random_range(-0.003..0.003),
            ]);
        }
        (pts, apple)
    }

    fn params(local: Option<LocalProposals>) -> MultiSphereParams {
        MultiSphereParams {
            min_inliers: 20,
            min_inlier_fraction_cap: 40,
            local,
            ..MultiSphereParams::default()
        }
    }

    /// The cluster-wide rounds never propose the small cap beside the large patch (a uniform
    /// sample lands on it with probability (45/3045)⁴); the local phase does, deterministically.
    #[test]
    fn local_proposals_find_a_small_cap_beside_a_large_patch() {
        let (pts, apple) = patch_and_cap();
        let cluster: Vec<usize> = (0..pts.len()).collect();
        let near = |r: &MultiSphereResult| {
            r.fruits
                .iter()
                .any(|f| f.sphere.center_distance(&apple) < 0.005)
        };
        let old = extract_spheres(&pts, std::slice::from_ref(&cluster), &params(None)).unwrap();
        assert!(
            !near(&old),
            "{:?}",
            old.fruits.iter().map(|f| f.sphere).collect::<Vec<_>>()
        );
        let p = params(Some(LocalProposals::default()));
        let new = extract_spheres(&pts, std::slice::from_ref(&cluster), &p).unwrap();
        assert!(
            near(&new),
            "{:?}",
            new.fruits.iter().map(|f| f.sphere).collect::<Vec<_>>()
        );
        assert_eq!(
            new,
            extract_spheres(&pts, std::slice::from_ref(&cluster), &p).unwrap()
        );
    }

    /// One clean fruit per cluster (the ground-truth clusters): the local phase adds nothing.
    #[test]
    fn local_proposals_leave_a_single_fruit_alone() {
        let apple = Sphere {
            center: [0.0, 0.0, 1.2],
            radius: 0.042,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<[f64; 3]> = (0..600)
            .map(|_| {
                let theta: f64 = rng.random_range(0.0..75f64.to_radians());
                let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let r = apple.radius + rng.random_range(-0.004..0.004);
                [
                    apple.center[0] + r * theta.sin() * phi.cos(),
                    apple.center[1] + r * theta.sin() * phi.sin(),
                    apple.center[2] - r * theta.cos(),
                ]
            })
            .collect();
        let cluster: Vec<usize> = (0..pts.len()).collect();
        let old = extract_spheres(&pts, std::slice::from_ref(&cluster), &params(None)).unwrap();
        let new = extract_spheres(
            &pts,
            std::slice::from_ref(&cluster),
            &params(Some(LocalProposals::default())),
        )
        .unwrap();
        assert_eq!(old.fruits.len(), 1);
        assert_eq!(old, new);
    }

    #[test]
    fn invalid_local_proposals_are_errors() {
        let pts = vec![[0.0; 3]; 10];
        let cluster: Vec<usize> = (0..10).collect();
        for l in [
            LocalProposals {
                ball: 0.0,
                ..Default::default()
            },
            LocalProposals {
                iterations: 0,
                ..Default::default()
            },
        ] {
            assert!(
                extract_spheres(&pts, std::slice::from_ref(&cluster), &params(Some(l))).is_err()
            );
        }
    }

    /// The sensor-facing cap (polar angle below 60° from the ray to the origin) of `s`, on a
    /// grid of about 2 mm, with uniform noise of ±1 mm along the radius.
    fn noisy_cap(s: &Sphere, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        let steps = 25;
        for i in 0..steps {
            let theta = 60f64.to_radians() * (i as f64 + 0.5) / steps as f64;
            let ring = ((std::f64::consts::TAU * s.radius * theta.sin()) / 0.002)
                .ceil()
                .max(1.0) as usize;
            for j in 0..ring {
                let phi = std::f64::consts::TAU * j as f64 / ring as f64;
                let r = s.radius + rng.random_range(-0.001..0.001);
                out.push([
                    s.center[0] + r * theta.sin() * phi.cos(),
                    s.center[1] + r * theta.sin() * phi.sin(),
                    s.center[2] - r * theta.cos(),
                ]);
            }
        }
        out
    }

    fn two_sphere_params(typical: f64) -> TwoSphereParams {
        TwoSphereParams {
            ransac: RansacParams {
                radius_min: 0.85 * typical,
                radius_max: 1.15 * typical,
                ..RansacParams::default()
            },
            radius: (typical, 0.05 * typical),
            min_inliers: 20,
            merge_factor: 0.5,
        }
    }

    /// Two touching apples under one large sphere are split into two spheres on the apples;
    /// one apple under its own sphere is not split.
    #[test]
    fn two_touching_apples_are_split_and_one_apple_is_not() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let r = 0.042;
        let a = Sphere {
            center: [-r, 0.0, 1.2],
            radius: r,
        };
        let b = Sphere {
            center: [r, 0.0, 1.2],
            radius: r,
        };
        let mut pts = noisy_cap(&a, &mut rng);
        pts.extend(noisy_cap(&b, &mut rng));
        let pool: Vec<usize> = (0..pts.len()).collect();
        // The one sphere: the least-squares sphere of both caps (a spanning sphere, as RANSAC
        // with the radius bound at 60 mm can give), started behind the pair.
        let start = Sphere {
            center: [0.0, 0.0, 1.23],
            radius: 0.06,
        };
        let one = fit_geometric(&pts, &pool, &start, &Default::default())
            .expect("the spanning fit converges")
            .sphere;
        assert!(one.radius > 1.2 * r, "{one:?}");
        let params = two_sphere_params(r);
        let split = split_two(&pts, &pool, &one, &params)
            .unwrap()
            .expect("two touching apples are split");
        assert!(split.gain > 0.0);
        for truth in [&a, &b] {
            let d = split
                .spheres
                .iter()
                .map(|f| f.sphere.center_distance(truth))
                .fold(f64::INFINITY, f64::min);
            assert!(d < 0.003, "nearest split sphere {d} m from {truth:?}");
        }
        // One apple, fitted by its own sphere: nothing to split.
        let single = noisy_cap(&a, &mut rng);
        let idx: Vec<usize> = (0..single.len()).collect();
        let own = fit_geometric(&single, &idx, &a, &Default::default())
            .expect("the apple's fit converges")
            .sphere;
        assert!(split_two(&single, &idx, &own, &params).unwrap().is_none());
    }
}
