//! From fruit points to located fruits: cluster the points, fit every sphere in every cluster
//! ([`super::multi`]), merge fruits split across clusters, and describe each fruit (centre,
//! radius, inliers, RMS residual, estimated visible fraction, blocked flag).
//!
//! Which points are fruit is the caller's decision: the colour threshold of Mai et al.
//! ([`color_fruit_points`], ALGORITHMS.md §3.3) or the classifier's apple labels (the
//! `pipeline::fruits` module). Clustering is PCL's Euclidean cluster extraction (§3.4) over the
//! fruit points only, with its own neighbour index (the fruit points are a small part of a scan).
//!
//! Every sphere the extraction proposes must pass a line-of-sight test against the whole scan
//! ([`LocateParams::see_through`], [`SightIndex`]): a fruit is solid, so the sensor cannot
//! have seen points behind its front surface. On a colour-thresholded orchard scan most
//! candidate spheres are fitted to leaves and twigs and fail it. A cluster that merged an apple
//! with leaves is large, so the §10.4 rule n_min = 0.2·|cluster| is capped
//! ([`MultiSphereParams::min_inlier_fraction_cap`], 40 here) or the apple is never extracted.
//!
//! After RANSAC, each fruit is refitted once more with a noise-adaptive shell
//! ([`LocateParams::adaptive_shell`]): the RANSAC threshold τ suits a sensor whose noise is
//! below τ, but a Kinect's depth noise grows with the square of the range (σ ≈ 6 mm at 2 m), and
//! a τ-shell then truncates the noise distribution and drops half of a far fruit's points. The
//! adaptive step estimates the fruit's own noise (1.4826·MAD of its cluster residuals near the
//! sphere) and refits over the points within `k`·σ̂ (never less than τ), until that set is
//! stable.

use rayon::prelude::*;

use super::multi::{FruitSphere, MultiSphereParams, extract_spheres_with};
use super::ransac::inliers_of;
use super::ray_fit::{
    RayNoiseParams, Spheroid, SpheroidParams, fit_ray_weighted, fit_spheroid_ray_weighted,
    fit_spheroid_ray_weighted_from, spheroid_cost,
};
use super::sphere::{Sphere, fit_geometric};
use super::template::{TemplateParams, fit_template_ray_weighted};
use super::visibility::{SeeThroughParams, SightIndex, VisibilityParams, visible_fraction};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::search::NeighborIndex;
use crate::segment::{ColorThresholdParams, EuclideanParams, color_threshold, euclidean_clusters};
use crate::synth::apple::{FUJI_DIAMETER, SizeDistribution};

/// Settings of [`locate_fruits`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocateParams {
    /// Sphere extraction per cluster and the merge of split fruits (τ, radius bounds, seed…).
    pub spheres: MultiSphereParams,
    /// Euclidean clustering of the fruit points. Default ε 12.5 mm, min 20, max 200 000.
    pub clusters: EuclideanParams,
    /// Noise-adaptive refit: the shell half-width in units of the fruit's estimated noise σ̂
    /// (`None` keeps the RANSAC inliers within τ). Default `Some(2.5)`.
    pub adaptive_shell: Option<f64>,
    /// A fruit with an estimated visible fraction below this is flagged as blocked (more than
    /// half occluded). Default 0.5.
    pub blocked_below: f64,
    /// How the visible fraction is estimated.
    pub visibility: VisibilityParams,
    /// Final refit under the depth sensor's noise model, seen from the viewpoint
    /// ([`fit_ray_weighted`]); `None` keeps the geometric fit. Default `Some(default)`.
    pub ray_fit: Option<RayNoiseParams>,
    /// After the ray-weighted sphere, fit an oblate spheroid under the same noise model
    /// ([`fit_spheroid_ray_weighted`]) and report its centre and equatorial radius (half the
    /// caliper diameter) as the fruit's sphere. Needs `ray_fit`. Default
    /// `Some(SpheroidParams::default())`: apples are oblate, and a sphere fitted to one
    /// underestimates the caliper radius (by 1.8 mm on the synthetic Fuji shapes).
    pub spheroid: Option<SpheroidParams>,
    /// Line-of-sight test of every extracted sphere against all the scan points
    /// ([`SightIndex`]): a fruit is solid, so no point can have been seen behind its front
    /// surface. Rejects spheres fitted to leaves, twigs and concave patches. Valid for a scan
    /// from the one `viewpoint` given to [`locate_fruits`] (a depth image); set `None` for a
    /// cloud merged from several viewpoints. Default `Some(default)`.
    pub see_through: Option<SeeThroughParams>,
    /// Optional size prior: the cultivar's caliper-diameter distribution, a Gaussian prior on
    /// the spheroid's equatorial radius `a` and on the ray-weighted sphere's radius before it
    /// (which the spheroid starts from). It replaces `ray_fit.radius_prior` in those fits.
    /// Default `None`: a prior for the wrong cultivar biases every radius towards its mean.
    pub size_prior: Option<SizePrior>,
    /// Optional shape template (the fruits experiment's `--shape fuji`; the CLI has no option
    /// for it, since no axis cue makes it pay, see `fruit::template`): after the spheroid (or the
    /// ray-weighted sphere when the spheroid is off or failed), fit this cultivar shape under
    /// the same noise model and size prior ([`fit_template_ray_weighted`], its axis about
    /// [`TemplateParams::up`], which the caller sets like [`SpheroidParams::up`]) and report
    /// its centre and equatorial radius. Needs `ray_fit`. Kept only when its radius is within
    /// the radius bounds, it keeps more than 4 inliers and its centre stays within a quarter
    /// radius of its start. Default `None` (the spheroid): the one preset,
    /// [`FruitShape::fuji`](super::FruitShape::fuji), is the synthetic orchard generator's own
    /// mean shape, so a gain measured on that benchmark is optimistic.
    pub template: Option<TemplateParams>,
}

/// A Gaussian prior on the fruit size, as growers measure it: the caliper (equatorial)
/// diameter's mean and standard deviation, metres. On a one-sided view the centre depth and the
/// radius are nearly degenerate (the front surface fixes c_z + r), so knowing the size also
/// places the centre along the ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizePrior {
    /// Mean caliper diameter (m).
    pub mean_diameter: f64,
    /// Standard deviation of the caliper diameter (m).
    pub sd_diameter: f64,
}

impl SizePrior {
    /// A prior of mean `mean_diameter` and standard deviation `sd_diameter` (metres).
    pub fn new(mean_diameter: f64, sd_diameter: f64) -> SizePrior {
        SizePrior {
            mean_diameter,
            sd_diameter,
        }
    }

    /// The mean and standard deviation of a size distribution (a truncated normal's own
    /// parameters, or the moments of measured diameters).
    pub fn from_distribution(d: &SizeDistribution) -> SizePrior {
        match d {
            SizeDistribution::Normal { mean, sd, .. } => SizePrior::new(*mean, *sd),
            SizeDistribution::Empirical { diameters, .. } => {
                let n = diameters.len().max(1) as f64;
                let m = diameters.iter().sum::<f64>() / n;
                let v = diameters.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
                SizePrior::new(m, v.sqrt())
            }
        }
    }

    /// The Fuji preset: [`FUJI_DIAMETER`] (caliper data of Bortolotti et al., 85.5 ± 4.0 mm).
    /// The synthetic orchard draws its apples from this same distribution, so on that
    /// benchmark this prior is the true one and its scores are optimistic.
    pub fn fuji() -> SizePrior {
        SizePrior::from_distribution(&FUJI_DIAMETER)
    }

    /// The prior on the radius: (mean, standard deviation) = half the diameter's.
    pub fn radius(&self) -> (f64, f64) {
        (0.5 * self.mean_diameter, 0.5 * self.sd_diameter)
    }

    /// Checks that the mean and the standard deviation are positive and finite.
    pub fn validate(&self) -> Result<()> {
        if !(self.mean_diameter.is_finite()
            && self.mean_diameter > 0.0
            && self.sd_diameter.is_finite()
            && self.sd_diameter > 0.0)
        {
            return Err(Error::InvalidParameter(format!(
                "size prior: mean diameter {} and standard deviation {} must be positive",
                self.mean_diameter, self.sd_diameter
            )));
        }
        Ok(())
    }
}

impl Default for LocateParams {
    fn default() -> Self {
        LocateParams {
            spheres: MultiSphereParams {
                min_inliers: 20,
                min_inlier_fraction_cap: 40,
                ..MultiSphereParams::default()
            },
            clusters: EuclideanParams {
                tolerance: 0.0125,
                min_size: 20,
                max_size: 200_000,
            },
            adaptive_shell: Some(2.5),
            blocked_below: 0.5,
            visibility: VisibilityParams::default(),
            ray_fit: Some(RayNoiseParams::default()),
            spheroid: Some(SpheroidParams::default()),
            see_through: Some(SeeThroughParams::default()),
            size_prior: None,
            template: None,
        }
    }
}

/// One located fruit.
#[derive(Debug, Clone, PartialEq)]
pub struct LocatedFruit {
    /// Fitted centre and radius (metres).
    pub sphere: Sphere,
    /// Indices of the supporting points (into the positions given), ascending.
    pub inliers: Vec<usize>,
    /// RMS of ‖p − c‖ − r over the inliers (metres).
    pub rms: f64,
    /// Estimated fraction of the fruit's silhouette that the sensor saw ([`visible_fraction`]).
    pub visible_fraction: f64,
    /// More than half occluded by the visible-fraction rule (`visible_fraction < blocked_below`).
    pub blocked: bool,
    /// The clusters it was found in (more than one when a split fruit was merged), ascending.
    pub clusters: Vec<usize>,
}

/// The fruit points of a coloured cloud by the R−G threshold (Otsu by default, §3.3), with the
/// threshold used.
pub fn color_fruit_points(
    cloud: &PointCloud,
    params: &ColorThresholdParams,
) -> Result<(Vec<usize>, f64)> {
    let r = color_threshold(cloud, params)?;
    Ok((r.fruit, r.threshold))
}

/// Euclidean clusters (§3.4) of the points `subset` of `positions`, as lists of indices into
/// `positions`, largest first. Builds a neighbour index over the subset alone.
pub fn cluster_points(
    positions: &[[f64; 3]],
    subset: &[usize],
    params: &EuclideanParams,
) -> Result<Vec<Vec<usize>>> {
    if subset.is_empty() {
        return Ok(Vec::new());
    }
    if let Some(&bad) = subset.iter().find(|&&i| i >= positions.len()) {
        return Err(Error::InvalidInput(format!(
            "fruit point index {bad} is outside the {} points",
            positions.len()
        )));
    }
    let sub = PointCloud::from_positions(subset.iter().map(|&i| positions[i]).collect());
    let index = NeighborIndex::from_cloud(&sub)?;
    let seg = euclidean_clusters(&sub, &index, None, params)?;
    Ok(seg
        .clusters
        .into_iter()
        .map(|c| c.into_iter().map(|k| subset[k]).collect())
        .collect())
}

/// Median of a slice (reorders it); `None` when empty.
fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// The noise-adaptive refit of one fruit over its cluster's points `pool` (see the module
/// documentation). Returns the refitted sphere and its support, or `None` when a step fails or
/// leaves the radius bounds (the caller then keeps the RANSAC fit).
fn adaptive_refit(
    points: &[[f64; 3]],
    pool: &[usize],
    start: &FruitSphere,
    k: f64,
    params: &MultiSphereParams,
) -> Option<(Sphere, Vec<usize>)> {
    let tau = params.ransac.threshold;
    let mut sphere = start.sphere;
    let mut support = start.inliers.clone();
    for _ in 0..8 {
        // Noise from the residuals of the points within a generous window of the sphere (the
        // window bounds the influence of other fruits and leaves in the same cluster).
        let window = inliers_of(points, pool, &sphere, 3.0 * tau.max(k * tau));
        let mut abs: Vec<f64> = window
            .iter()
            .map(|&i| sphere.signed_distance(&points[i]))
            .collect();
        let centre = median(&mut abs.clone())?;
        for e in &mut abs {
            *e = (*e - centre).abs();
        }
        let sigma = 1.4826 * median(&mut abs)?;
        let shell = (k * sigma).max(tau);
        let mut next = inliers_of(points, pool, &sphere, shell);
        next.sort_unstable();
        if next.len() <= 4 {
            return None;
        }
        let fit = fit_geometric(points, &next, &sphere, &params.ransac.lm)?;
        if !params.ransac.radius_ok(fit.sphere.radius) {
            return None;
        }
        let stable = next == support;
        sphere = fit.sphere;
        support = next;
        if stable {
            break;
        }
    }
    Some((sphere, support))
}

/// How much lower (in the units of [`spheroid_cost`], half a χ²) another axis start's cost must
/// be to replace the fit from `up`: 3 is the 95 % point of χ²₂/2 (the two axis angles), so noise
/// on a round fruit, whose axis is undefined, does not pick a start at random.
const AXIS_START_MARGIN: f64 = 3.0;

/// The spheroid fit of one fruit over `window`, from the sphere `sphere`: from `shape.up`, and
/// with [`SpheroidParams::axis_starts`] (and the sphere fit's noise scale `sigma1`) also from
/// the two axes orthogonal to it, along the view ray and across it, keeping the acceptable fit
/// of the lowest [`spheroid_cost`]. With `start` (an earlier pass's spheroid of the same fruit)
/// the fit from `shape.up` starts from it instead of from `sphere`. A fit is acceptable when its equatorial radius is within
/// the radius bounds, it keeps more than 4 inliers and its centre stays within a quarter radius
/// of the sphere's (a fit that ran off along the degenerate depth direction is not kept).
#[allow(clippy::too_many_arguments)]
fn best_spheroid(
    points: &[[f64; 3]],
    window: &[usize],
    viewpoint: [f64; 3],
    sphere: &Sphere,
    rp: &RayNoiseParams,
    sp: &SpheroidParams,
    sigma1: Option<f64>,
    spheres: &MultiSphereParams,
    start: Option<&Spheroid>,
) -> Option<(Spheroid, Vec<usize>)> {
    let fit = |shape: &SpheroidParams, start: Option<&Spheroid>| {
        match start {
            Some(s) => fit_spheroid_ray_weighted_from(points, window, viewpoint, s, rp, shape),
            None => fit_spheroid_ray_weighted(points, window, viewpoint, sphere, rp, shape),
        }
        .filter(|(sh, inl)| {
            spheres.ransac.radius_ok(sh.a)
                && inl.len() > 4
                && Sphere::center_distance(
                    &Sphere {
                        center: sh.center,
                        radius: sh.a,
                    },
                    sphere,
                ) < 0.25 * sphere.radius
        })
    };
    let first = fit(sp, start);
    let Some(sigma) = sigma1.filter(|_| sp.axis_starts) else {
        return first;
    };
    let ray = [
        sphere.center[0] - viewpoint[0],
        sphere.center[1] - viewpoint[1],
        sphere.center[2] - viewpoint[2],
    ];
    let up = sp.up;
    // The view ray's component orthogonal to `up`, and the axis orthogonal to both.
    let d = ray[0] * up[0] + ray[1] * up[1] + ray[2] * up[2];
    let along = [ray[0] - d * up[0], ray[1] - d * up[1], ray[2] - d * up[2]];
    let across = [
        up[1] * along[2] - up[2] * along[1],
        up[2] * along[0] - up[0] * along[2],
        up[0] * along[1] - up[1] * along[0],
    ];
    let cost = |(sh, _): &(Spheroid, Vec<usize>)| {
        spheroid_cost(points, window, viewpoint, sh, sigma, rp, sp).unwrap_or(f64::INFINITY)
    };
    let mut best = first.map(|f| (cost(&f), f));
    for axis in [along, across] {
        if (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt() < 1e-9 {
            continue;
        }
        let shape = SpheroidParams {
            up: axis,
            axis_prior: None,
            ..*sp
        };
        if let Some(f) = fit(&shape, None) {
            let c = cost(&f);
            if best
                .as_ref()
                .is_none_or(|(bc, _)| c < *bc - AXIS_START_MARGIN)
            {
                best = Some((c, f));
            }
        }
    }
    best.map(|(_, f)| f)
}

fn rms_of(points: &[[f64; 3]], idx: &[usize], s: &Sphere) -> f64 {
    if idx.is_empty() {
        return 0.0;
    }
    let ss: f64 = idx
        .iter()
        .map(|&i| s.signed_distance(&points[i]).powi(2))
        .sum();
    (ss / idx.len() as f64).sqrt()
}

/// Fits every fruit in `clusters` (lists of indices into `points`, e.g. from [`cluster_points`])
/// and describes it as seen from `viewpoint` (the sensor; the origin for a cloud in the sensor
/// frame). Fruits come in the order of [`extract_spheres`] (cluster, then extraction round).
///
/// Errors on invalid parameters, an index outside `points` or a non-finite point.
pub fn locate_fruits(
    points: &[[f64; 3]],
    clusters: &[Vec<usize>],
    viewpoint: [f64; 3],
    params: &LocateParams,
) -> Result<Vec<LocatedFruit>> {
    locate_fruits_with_sight(points, clusters, viewpoint, params, None)
}

/// [`locate_fruits`] with a line-of-sight index the caller already built for these `points`
/// and `viewpoint` (a scan fitted twice, as by the recall pass, bins it once). An index built
/// for another slice, viewpoint or cell size is not used; one is built instead. The same as
/// [`find_candidates`] then [`refine_candidates`].
pub fn locate_fruits_with_sight(
    points: &[[f64; 3]],
    clusters: &[Vec<usize>],
    viewpoint: [f64; 3],
    params: &LocateParams,
    sight: Option<&SightIndex>,
) -> Result<Vec<LocatedFruit>> {
    check_refine_params(params)?;
    let candidates = find_candidates(points, clusters, viewpoint, params, sight)?;
    refine_candidates(points, &candidates, viewpoint, params)
}

/// A fruit found by the search stages of [`locate_fruits`] (RANSAC extraction, line-of-sight
/// test, merge of split fruits, noise-adaptive refit), before the refinement under the
/// sensor's noise model ([`refine_candidates`]).
///
/// Why it is a type of its own: the search does not depend on [`LocateParams::size_prior`], [`LocateParams::ray_fit`],
/// [`LocateParams::spheroid`], [`LocateParams::visibility`] or
/// [`LocateParams::blocked_below`]. A caller that fits one scan again with another size prior
/// (`pipeline::fruits`, the scan's own size prior) refines the same candidates twice and gets
/// the result a second full [`locate_fruits`] would give (the same with
/// [`refine_candidates`]; up to the fits' stopping tolerances when [`refine_candidates_from`]
/// starts them from the first pass's), without a second search (on
/// the orchard scan of `cargo bench --bench sphere -- orchard_none`, 191 693 points, the search
/// is about 18 of the 71 ms CPU of one pass; the refinement, mostly the spheroid, is the rest).
#[derive(Debug, Clone, PartialEq)]
pub struct FruitCandidate {
    /// The sphere after the noise-adaptive refit (or RANSAC's, when that refit is off or
    /// failed): the start of the refinement.
    pub sphere: Sphere,
    /// Its support (indices into the points), ascending.
    pub inliers: Vec<usize>,
    /// Every point of the clusters it was found in, ascending: the refinement takes its
    /// window from these.
    pub pool: Vec<usize>,
    /// The clusters it was found in (more than one when a split fruit was merged), ascending.
    pub clusters: Vec<usize>,
}

fn check_refine_params(params: &LocateParams) -> Result<()> {
    if !(params.blocked_below.is_finite() && (0.0..=1.0).contains(&params.blocked_below)) {
        return Err(Error::InvalidParameter(format!(
            "blocked_below must lie in [0, 1], got {}",
            params.blocked_below
        )));
    }
    if let Some(sp) = &params.size_prior {
        sp.validate()?;
    }
    if let Some(t) = &params.template {
        t.shape.validate()?;
    }
    Ok(())
}

/// The search stages of [`locate_fruits_with_sight`]: every sphere in every cluster (RANSAC,
/// [`super::multi`]) that passes the line-of-sight test ([`LocateParams::see_through`], with
/// `sight` when it was built for these `points` and `viewpoint`), fruits split across clusters
/// merged, each refitted with the noise-adaptive shell ([`LocateParams::adaptive_shell`]).
/// Deterministic for a given [`LocateParams::spheres`] seed. Only `spheres`, `see_through` and
/// `adaptive_shell` of `params` are used.
///
/// Errors on invalid parameters, an index outside `points` or a non-finite point.
pub fn find_candidates(
    points: &[[f64; 3]],
    clusters: &[Vec<usize>],
    viewpoint: [f64; 3],
    params: &LocateParams,
    sight: Option<&SightIndex>,
) -> Result<Vec<FruitCandidate>> {
    if let Some(k) = params.adaptive_shell
        && !(k.is_finite() && k > 0.0)
    {
        return Err(Error::InvalidParameter(format!(
            "adaptive_shell must be positive, got {k}"
        )));
    }
    let found = match &params.see_through {
        Some(st) => {
            st.validate()?;
            let mut own = None;
            let sight = SightIndex::reuse_or_build(sight, &mut own, points, viewpoint, st.cell);
            extract_spheres_with(points, clusters, &params.spheres, &|s, n| {
                sight.accepts(s, n, st)
            })?
        }
        None => extract_spheres_with(points, clusters, &params.spheres, &|_, _| true)?,
    };
    // Each fruit's refit is independent: in parallel, collected in order (deterministic).
    Ok(found
        .fruits
        .into_par_iter()
        .map(|f| {
            let mut pool: Vec<usize> = f
                .clusters
                .iter()
                .flat_map(|&c| clusters[c].iter().copied())
                .collect();
            pool.sort_unstable();
            pool.dedup();
            let (sphere, inliers) = match params.adaptive_shell {
                Some(k) => adaptive_refit(points, &pool, &f, k, &params.spheres)
                    .unwrap_or((f.sphere, f.inliers)),
                None => (f.sphere, f.inliers),
            };
            FruitCandidate {
                sphere,
                inliers,
                pool,
                clusters: f.clusters,
            }
        })
        .collect())
}

/// The refinement stages of [`locate_fruits_with_sight`] on candidates from
/// [`find_candidates`] (for the same `points` and `viewpoint`): the ray-weighted sphere
/// ([`LocateParams::ray_fit`]) and spheroid ([`LocateParams::spheroid`]) with the size prior
/// [`LocateParams::size_prior`], then the visible fraction and the blocked flag. Fruits come
/// in the candidates' order. Calling it again with another `size_prior` (or noise model) on the
/// same candidates is a second pass of [`locate_fruits`] without its search: the same result,
/// at the refinement's cost alone ([`refine_candidates_from`] also starts that pass's fits
/// from the first pass's).
///
/// Errors on invalid parameters or a candidate index outside `points`.
pub fn refine_candidates(
    points: &[[f64; 3]],
    candidates: &[FruitCandidate],
    viewpoint: [f64; 3],
    params: &LocateParams,
) -> Result<Vec<LocatedFruit>> {
    Ok(
        refine_candidates_from(points, candidates, viewpoint, params, None)?
            .into_iter()
            .map(|r| r.fruit)
            .collect(),
    )
}

/// A fruit refined by [`refine_candidates_from`], with the fits it came from, so that a later
/// pass over the same candidate can start from them.
#[derive(Debug, Clone, PartialEq)]
pub struct RefinedFruit {
    /// The located fruit, as [`refine_candidates`] gives it.
    pub fruit: LocatedFruit,
    /// The ray-weighted sphere fit ([`LocateParams::ray_fit`]) when it ran and was kept.
    pub ray_sphere: Option<Sphere>,
    /// The spheroid ([`LocateParams::spheroid`]) when it ran and was kept.
    pub spheroid: Option<Spheroid>,
}

/// [`refine_candidates`], keeping each fruit's ray-weighted sphere and spheroid; with `starts`
/// (an earlier call's result on the same `candidates`, one per candidate, e.g. without the size
/// prior), each fit starts from the earlier one of its candidate instead of from the
/// candidate's sphere. The fits converge to the same optimum from either start up to their
/// stopping tolerances where the optimum is well defined, in fewer steps (the scan-prior pass
/// of `pipeline::fruits`: see `cargo bench --bench sphere -- orchard`).
///
/// Errors on invalid parameters, a candidate index outside `points`, or `starts` of another
/// length than `candidates`.
pub fn refine_candidates_from(
    points: &[[f64; 3]],
    candidates: &[FruitCandidate],
    viewpoint: [f64; 3],
    params: &LocateParams,
    starts: Option<&[RefinedFruit]>,
) -> Result<Vec<RefinedFruit>> {
    check_refine_params(params)?;
    if let Some(&bad) = candidates
        .iter()
        .flat_map(|c| c.pool.iter().chain(&c.inliers))
        .find(|&&i| i >= points.len())
    {
        return Err(Error::InvalidInput(format!(
            "candidate point index {bad} is outside the {} points",
            points.len()
        )));
    }
    if let Some(st) = starts
        && st.len() != candidates.len()
    {
        return Err(Error::InvalidInput(format!(
            "{} starts for {} candidates",
            st.len(),
            candidates.len()
        )));
    }
    Ok(candidates
        .par_iter()
        .enumerate()
        .map(|(k, f)| refine_one(points, f, viewpoint, params, starts.map(|s| &s[k])))
        .collect())
}

/// [`refine_candidates_from`] of one candidate.
fn refine_one(
    points: &[[f64; 3]],
    f: &FruitCandidate,
    viewpoint: [f64; 3],
    params: &LocateParams,
    start: Option<&RefinedFruit>,
) -> RefinedFruit {
    let mut sphere = f.sphere;
    let mut inliers = f.inliers.clone();
    let (mut ray_sphere, mut spheroid) = (None, None);
    if let Some(rp) = &params.ray_fit {
        let prior = params.size_prior.map(|s| s.radius());
        let with_prior = RayNoiseParams {
            radius_prior: prior.or(rp.radius_prior),
            ..*rp
        };
        let window = inliers_of(
            points,
            &f.pool,
            &sphere,
            (3.0 * params.spheres.ransac.threshold).max(0.4 * sphere.radius),
        );
        let mut sigma1 = None;
        let init = start.and_then(|s| s.ray_sphere).unwrap_or(sphere);
        if let Some(fit) = fit_ray_weighted(points, &window, viewpoint, &init, &with_prior)
            && params.spheres.ransac.radius_ok(fit.sphere.radius)
            && fit.inliers.len() > 4
        {
            sphere = fit.sphere;
            inliers = fit.inliers;
            sigma1 = Some(fit.sigma_at_1m);
            ray_sphere = Some(sphere);
        }
        if let Some(sp) = &params.spheroid
            && let Some((sh, inl)) = best_spheroid(
                points,
                &window,
                viewpoint,
                &sphere,
                &with_prior,
                sp,
                sigma1,
                &params.spheres,
                start.and_then(|s| s.spheroid.as_ref()),
            )
        {
            sphere = Sphere {
                center: sh.center,
                radius: sh.a,
            };
            inliers = inl;
            spheroid = Some(sh);
        }
        if let Some(tp) = &params.template
            && let Some(t) =
                fit_template_ray_weighted(points, &window, viewpoint, &sphere, &with_prior, tp)
                    .filter(|t| {
                        params.spheres.ransac.radius_ok(t.radius)
                            && t.inliers.len() > 4
                            && t.sphere().center_distance(&sphere) < 0.25 * sphere.radius
                    })
        {
            sphere = t.sphere();
            inliers = t.inliers;
        }
    }
    let vis = visible_fraction(points, &inliers, &sphere, viewpoint, &params.visibility);
    RefinedFruit {
        fruit: LocatedFruit {
            sphere,
            rms: rms_of(points, &inliers, &sphere),
            inliers,
            visible_fraction: vis,
            blocked: vis < params.blocked_below,
            clusters: f.clusters.clone(),
        },
        ray_sphere,
        spheroid,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Fuji preset is the generator's caliper distribution; the moments of measured
    /// diameters are their mean and (population) standard deviation; invalid priors are
    /// rejected, by `validate` and by `locate_fruits`.
    #[test]
    fn size_prior_presets_and_validation() {
        let f = SizePrior::fuji();
        assert_eq!((f.mean_diameter, f.sd_diameter), (0.0855, 0.0040));
        assert_eq!(f.radius(), (0.04275, 0.0020));
        let e = SizePrior::from_distribution(&SizeDistribution::Empirical {
            source: "test".into(),
            diameters: vec![0.07, 0.08, 0.09],
        });
        assert!((e.mean_diameter - 0.08).abs() < 1e-12);
        assert!((e.sd_diameter - (2.0f64 / 3.0).sqrt() * 0.01).abs() < 1e-12);
        for (m, sd) in [(0.08, 0.0), (0.08, -0.01), (0.0, 0.004), (f64::NAN, 0.004)] {
            assert!(SizePrior::new(m, sd).validate().is_err(), "({m}, {sd})");
        }
        let params = LocateParams {
            size_prior: Some(SizePrior::new(0.08, 0.0)),
            ..LocateParams::default()
        };
        let pts = vec![[0.0, 0.0, 1.0]; 30];
        let all: Vec<usize> = (0..pts.len()).collect();
        assert!(locate_fruits(&pts, &[all], [0.0; 3], &params).is_err());
    }
}
