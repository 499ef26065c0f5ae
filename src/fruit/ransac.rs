//! RANSAC sphere detection (ALGORITHMS.md §10.2, the loop of PCL's `RandomSampleConsensus` with
//! `SampleConsensusModelSphere`), followed by our two-stage least-squares refinement (§10.3).
//!
//! Each iteration draws 4 distinct points (ChaCha8Rng seeded from [`RansacParams::seed`], so a
//! run is reproducible), solves the minimal sphere, and counts the points with
//! |‖p − c‖ − r| < τ (strict). A sample whose points are degenerate (coplanar, coincident) is
//! skipped without counting as an iteration (at most 10 × `max_iterations` skips); a model outside
//! the radius bounds counts as an iteration with 0 inliers, as in PCL. The most inliers win; the
//! first one wins ties. The number of iterations adapts to the inlier ratio w:
//! k = log(1 − p)/log(1 − w⁴), and the loop stops when `iterations ≥ k` or `max_iterations`.
//! The best model is then refined in two stages, each a fixed-point iteration "least-squares fit
//! (Kåsa start, then Levenberg–Marquardt) of the points within the shell of the current sphere,
//! recompute the shell, repeat until the set stops changing": first with a wide shell (2τ by
//! default), which forgets the particular winning sample, then with τ itself, so the final
//! sphere is the converged fit of exactly its own inliers |‖p − c‖ − r| < τ. PCL instead runs
//! one LM over the winning sample's inliers, which leaves its answer sample-dependent.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::sphere::{LmParams, Sphere, fit_algebraic, fit_geometric, sphere_from_four};
use crate::error::{Error, Result};

/// How RANSAC ranks the candidate models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Score {
    /// Most inliers wins, the first one on ties: PCL's `RandomSampleConsensus`.
    InlierCount,
    /// Lowest Σ min(e², τ²) wins (MSAC, Torr & Zisserman 2000): among models with similar inlier
    /// counts it prefers the one whose inliers fit tightly. On a partial cap a larger,
    /// shifted sphere can collect more uniform outliers in its (larger) shell than the true one
    /// and so win on the count; MSAC does not fall for it. The adaptive iteration count still
    /// uses the winner's inlier ratio.
    #[default]
    Msac,
}

/// Settings of one RANSAC sphere search. Defaults are the project's (Appendix A): τ = 5 mm,
/// r ∈ [25, 60] mm, p = 0.99, 1000 iterations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Inlier threshold τ on |‖p − c‖ − r|, metres (not squared). Default 0.005.
    pub threshold: f64,
    /// Smallest acceptable radius, metres. Default 0.025.
    pub radius_min: f64,
    /// Largest acceptable radius, metres. Default 0.060.
    pub radius_max: f64,
    /// Probability p of drawing at least one all-inlier sample; sets the adaptive iteration
    /// count. Default 0.99.
    pub confidence: f64,
    /// Hard cap on iterations (PCL's SACSegmentation uses 50 unless set). Default 1000.
    pub max_iterations: usize,
    /// How candidate models are ranked. Default [`Score::Msac`].
    pub score: Score,
    /// Refine the best sample (Kåsa then LM over its inliers). Default true.
    pub refine: bool,
    /// Refit rounds per refinement stage at most: each round fits the points within the stage's
    /// shell of the current sphere, then recomputes that set; the stage ends when the set stops
    /// changing. 1 with `wide_shell_factor` = 1 is PCL's `optimizeModelCoefficients` (one LM
    /// over the best sample's inliers). Default 10.
    pub refine_rounds: usize,
    /// A refinement stage ends when at most this fraction of the points changed membership in
    /// the last round (0 = only when the set is exactly stable). Default 5e-4: the last few
    /// points to flip move an 8 000-point fit by well under a micrometre.
    pub refine_set_tolerance: f64,
    /// The first refinement stage uses the points within `wide_shell_factor`·τ (a value ≤ 1
    /// skips it); the second and last uses τ, PCL's inlier definition, so the final sphere is
    /// the least-squares fit of exactly its own inliers. The wide stage makes the result
    /// independent of which minimal sample won (measured on the YCB views: identical over 20
    /// seeds). Default 2 (the §10.4 removal shell).
    pub wide_shell_factor: f64,
    /// Levenberg–Marquardt settings.
    pub lm: LmParams,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            threshold: 0.005,
            radius_min: 0.025,
            radius_max: 0.060,
            confidence: 0.99,
            max_iterations: 1000,
            score: Score::Msac,
            refine: true,
            refine_rounds: 10,
            wide_shell_factor: 2.0,
            refine_set_tolerance: 5e-4,
            lm: LmParams::default(),
            seed: 0,
        }
    }
}

impl RansacParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> Result<()> {
        if !(self.threshold > 0.0 && self.threshold.is_finite()) {
            return Err(Error::InvalidParameter(format!(
                "RANSAC sphere threshold must be positive and finite, got {}",
                self.threshold
            )));
        }
        if !(self.radius_min >= 0.0 && self.radius_min <= self.radius_max)
            || self.radius_max.is_nan()
        {
            return Err(Error::InvalidParameter(format!(
                "RANSAC sphere radius bounds must satisfy 0 <= min <= max, got [{}, {}]",
                self.radius_min, self.radius_max
            )));
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(Error::InvalidParameter(format!(
                "RANSAC confidence must lie in (0, 1), got {}",
                self.confidence
            )));
        }
        if !(0.0..1.0).contains(&self.refine_set_tolerance) {
            return Err(Error::InvalidParameter(format!(
                "RANSAC refine_set_tolerance must lie in [0, 1), got {}",
                self.refine_set_tolerance
            )));
        }
        if !(self.wide_shell_factor >= 0.0 && self.wide_shell_factor.is_finite()) {
            return Err(Error::InvalidParameter(format!(
                "RANSAC wide_shell_factor must be finite and non-negative, got {}",
                self.wide_shell_factor
            )));
        }
        if self.max_iterations == 0 {
            return Err(Error::InvalidParameter(
                "RANSAC max_iterations must be at least 1".into(),
            ));
        }
        Ok(())
    }

    /// True when the radius lies within the bounds.
    pub fn radius_ok(&self, r: f64) -> bool {
        r >= self.radius_min && r <= self.radius_max
    }
}

/// The result of one RANSAC sphere search.
#[derive(Debug, Clone, PartialEq)]
pub struct SphereFit {
    /// The final sphere (refined when refinement succeeded).
    pub sphere: Sphere,
    /// Indices (into the input points) with |‖p − c‖ − r| < τ for the final sphere, ascending.
    pub inliers: Vec<usize>,
    /// Root mean square of ‖p − c‖ − r over the final inliers.
    pub rms: f64,
    /// RANSAC iterations done (non-degenerate samples).
    pub iterations: usize,
    /// Degenerate samples skipped.
    pub skipped: usize,
    /// The best minimal-sample sphere, before refinement.
    pub sample_sphere: Sphere,
    /// Its inlier count.
    pub sample_inliers: usize,
    /// True when the final sphere is the least-squares refinement (false: the sample sphere).
    pub refined: bool,
}

/// Adaptive iteration count k = log(1 − p)/log(1 − w⁴), with 1 − w⁴ clamped to [ε, 1 − ε].
pub fn iterations_for(confidence: f64, inlier_ratio: f64) -> f64 {
    let w4 = inlier_ratio.clamp(0.0, 1.0).powi(4);
    let q = (1.0 - w4).clamp(f64::EPSILON, 1.0 - f64::EPSILON);
    (1.0 - confidence).ln() / q.ln()
}

/// Squared-distance shell test equivalent to |‖p − c‖ − r| < τ.
#[derive(Clone, Copy)]
struct Shell {
    c: [f64; 3],
    lo2: f64,
    hi2: f64,
}

impl Shell {
    fn new(s: &Sphere, tau: f64) -> Shell {
        let lo = s.radius - tau;
        Shell {
            c: s.center,
            lo2: if lo > 0.0 { lo * lo } else { -1.0 },
            hi2: (s.radius + tau) * (s.radius + tau),
        }
    }

    #[inline]
    fn contains(&self, p: &[f64; 3]) -> bool {
        let d2 =
            (p[0] - self.c[0]).powi(2) + (p[1] - self.c[1]).powi(2) + (p[2] - self.c[2]).powi(2);
        d2 > self.lo2 && d2 < self.hi2
    }
}

/// Inlier count and MSAC cost Σ min(e², τ²) of a model over the subset.
fn score_model(points: &[[f64; 3]], subset: &[usize], s: &Sphere, tau: f64) -> (usize, f64) {
    let shell = Shell::new(s, tau);
    let mut count = 0usize;
    let mut inlier_cost = 0.0;
    for &i in subset {
        let p = &points[i];
        if shell.contains(p) {
            count += 1;
            inlier_cost += s.signed_distance(p).powi(2);
        }
    }
    (
        count,
        inlier_cost + (subset.len() - count) as f64 * tau * tau,
    )
}

/// Membership of each subset position in the shell |‖p − c‖ − r| < shell.
fn shell_flags(points: &[[f64; 3]], subset: &[usize], sphere: &Sphere, shell: f64) -> Vec<bool> {
    let sh = Shell::new(sphere, shell);
    subset.iter().map(|&i| sh.contains(&points[i])).collect()
}

/// The subset indices whose flag is set.
fn flagged(subset: &[usize], flags: &[bool]) -> Vec<usize> {
    subset
        .iter()
        .zip(flags)
        .filter_map(|(&i, &f)| f.then_some(i))
        .collect()
}

/// Indices of `subset` whose residual to `sphere` is below `tau` (strict), in subset order;
/// indices outside `points` are skipped.
pub fn inliers_of(points: &[[f64; 3]], subset: &[usize], sphere: &Sphere, tau: f64) -> Vec<usize> {
    let shell = Shell::new(sphere, tau);
    subset
        .iter()
        .copied()
        .filter(|&i| points.get(i).is_some_and(|p| shell.contains(p)))
        .collect()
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

/// RANSAC sphere over all `points`. See [`ransac_sphere_subset`].
pub fn ransac_sphere(points: &[[f64; 3]], params: &RansacParams) -> Result<Option<SphereFit>> {
    let all: Vec<usize> = (0..points.len()).collect();
    ransac_sphere_subset(points, &all, params)
}

/// RANSAC sphere over `points[subset]`; inlier indices refer to `points`.
///
/// `Ok(None)` when no valid sphere was found (fewer than 4 points, only degenerate samples, or
/// no model within the radius bounds with at least one inlier). Errors on invalid parameters, an
/// index outside `points`, or a non-finite point in the subset.
pub fn ransac_sphere_subset(
    points: &[[f64; 3]],
    subset: &[usize],
    params: &RansacParams,
) -> Result<Option<SphereFit>> {
    params.validate()?;
    if let Some(&i) = subset.iter().find(|&&i| i >= points.len()) {
        return Err(Error::InvalidInput(format!(
            "RANSAC subset index {i} is outside the {} points",
            points.len()
        )));
    }
    if let Some(&i) = subset
        .iter()
        .find(|&&i| !points[i].iter().all(|v| v.is_finite()))
    {
        return Err(Error::InvalidInput(format!(
            "point {i} has a non-finite coordinate {:?}",
            points[i]
        )));
    }
    let n = subset.len();
    if n < 4 {
        return Ok(None);
    }
    let draw = |rng: &mut ChaCha8Rng| {
        let mut pick = [0usize; 4];
        let mut filled = 0;
        while filled < 4 {
            let j = rng.random_range(0..n);
            if !pick[..filled].contains(&j) {
                pick[filled] = j;
                filled += 1;
            }
        }
        pick.map(|j| points[subset[j]])
    };
    let k_for = |count: usize| iterations_for(params.confidence, count as f64 / n as f64);
    Ok(search(points, subset, subset, params, draw, k_for))
}

/// Local RANSAC (NAPSAC, Nasuto & Craddock 2002, with the anchor fixed): every minimal sample is
/// the point `anchor` and three distinct points drawn uniformly from `ball` (the points near
/// it); each model is scored over `ball` ([`RansacParams::score`]) and the iteration count
/// adapts to the inlier ratio w over `ball`, k = log(1 − p)/log(1 − w³) (three points are
/// drawn), capped at `params.max_iterations`. The best model is then refined as in
/// [`ransac_sphere_subset`] over `subset` (the whole cluster, say), whose points within τ are
/// its inliers.
///
/// Why: a uniform 4-point sample from a cluster of N points lands on a fruit of m points with
/// probability (m/N)⁴ (about 1e-8 for a 40-point apple in a 4 000-point cluster), so a
/// cluster-wide search never proposes it; with the anchor on the fruit and the other points
/// from its neighbourhood the probability is the fruit's share of that neighbourhood, cubed.
///
/// `Ok(None)` when `ball` holds fewer than 3 points other than `anchor`, every sample was
/// degenerate, or no model within the radius bounds had an inlier. Errors on invalid
/// parameters, an index outside `points` or a non-finite point.
pub fn ransac_sphere_local(
    points: &[[f64; 3]],
    anchor: usize,
    ball: &[usize],
    subset: &[usize],
    params: &RansacParams,
) -> Result<Option<SphereFit>> {
    params.validate()?;
    for &i in std::iter::once(&anchor).chain(ball).chain(subset) {
        let Some(p) = points.get(i) else {
            return Err(Error::InvalidInput(format!(
                "local RANSAC index {i} is outside the {} points",
                points.len()
            )));
        };
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "point {i} has a non-finite coordinate {p:?}"
            )));
        }
    }
    let others: Vec<usize> = ball.iter().copied().filter(|&i| i != anchor).collect();
    let m = others.len();
    if m < 3 {
        return Ok(None);
    }
    let draw = |rng: &mut ChaCha8Rng| {
        let mut pick = [0usize; 3];
        let mut filled = 0;
        while filled < 3 {
            let j = rng.random_range(0..m);
            if !pick[..filled].contains(&j) {
                pick[filled] = j;
                filled += 1;
            }
        }
        [
            points[anchor],
            points[others[pick[0]]],
            points[others[pick[1]]],
            points[others[pick[2]]],
        ]
    };
    // Three points are drawn, so the all-inlier chance of a sample is w³.
    let k_for = |count: usize| {
        let w3 = (count as f64 / ball.len().max(1) as f64)
            .clamp(0.0, 1.0)
            .powi(3);
        let q = (1.0 - w3).clamp(f64::EPSILON, 1.0 - f64::EPSILON);
        (1.0 - params.confidence).ln() / q.ln()
    };
    Ok(search(points, ball, subset, params, draw, k_for))
}

/// The hypothesise-and-score loop both searches share: minimal samples from `draw` (which owns
/// the sampling), each model within the radius bounds scored over `scored`
/// ([`RansacParams::score`]), until the adaptive count `k_for(best inlier count)`, the
/// iteration cap or the skip cap (10 × the cap, degenerate samples) is reached; the best model
/// is then refined over `subset`, whose points within τ are its inliers. `None` when no model
/// had an inlier.
fn search(
    points: &[[f64; 3]],
    scored: &[usize],
    subset: &[usize],
    params: &RansacParams,
    mut draw: impl FnMut(&mut ChaCha8Rng) -> [[f64; 3]; 4],
    k_for: impl Fn(usize) -> f64,
) -> Option<SphereFit> {
    let tau = params.threshold;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let max_skip = params.max_iterations.saturating_mul(10);
    // (model, inlier count, MSAC cost)
    let mut best: Option<(Sphere, usize, f64)> = None;
    let mut k_est = f64::INFINITY;
    let (mut iterations, mut skipped) = (0usize, 0usize);
    while (iterations as f64) < k_est && iterations < params.max_iterations && skipped < max_skip {
        let sample = draw(&mut rng);
        let Some(model) = sphere_from_four(&sample) else {
            skipped += 1;
            continue;
        };
        iterations += 1;
        if !params.radius_ok(model.radius) {
            continue;
        }
        let (count, cost) = score_model(points, scored, &model, tau);
        if count == 0 {
            continue;
        }
        let better = match (params.score, best) {
            (_, None) => true,
            (Score::InlierCount, Some(b)) => count > b.1,
            (Score::Msac, Some(b)) => cost < b.2,
        };
        if better {
            best = Some((model, count, cost));
            k_est = k_for(count);
        }
    }
    let (sample_sphere, sample_inliers, _) = best?;
    let (sphere, refined) = refine_over(points, subset, &sample_sphere, params);
    let mut inliers = inliers_of(points, subset, &sphere, tau);
    inliers.sort_unstable();
    let rms = rms_of(points, &inliers, &sphere);
    Some(SphereFit {
        sphere,
        inliers,
        rms,
        iterations,
        skipped,
        sample_sphere,
        sample_inliers,
        refined,
    })
}

/// The two-stage refinement of [`ransac_sphere_subset`] (module docs) from `start` over
/// `points[subset]`: the refined sphere and whether refinement succeeded (false: `start`
/// itself, also when `params.refine` is off).
fn refine_over(
    points: &[[f64; 3]],
    subset: &[usize],
    start: &Sphere,
    params: &RansacParams,
) -> (Sphere, bool) {
    let tau = params.threshold;
    let n = subset.len();
    let mut sphere = *start;
    let mut refined = false;
    if params.refine {
        let wide = params.wide_shell_factor * tau;
        let shells: &[f64] = if params.wide_shell_factor > 1.0 {
            &[wide, tau]
        } else {
            &[tau]
        };
        // Intermediate rounds only need the sphere to well below the point spacing; the last fit
        // uses the full LM tolerance.
        let coarse = LmParams {
            step_tol: params.lm.step_tol.max(1e-7),
            ..params.lm
        };
        let set_tol = (params.refine_set_tolerance * n as f64).floor() as usize;
        let mut first = true;
        let mut last_set: Vec<usize> = Vec::new();
        for &shell in shells {
            let mut flags = shell_flags(points, subset, &sphere, shell);
            let mut inl = flagged(subset, &flags);
            for _ in 0..params.refine_rounds.max(1) {
                if inl.len() <= 4 {
                    break;
                }
                let start = if first {
                    first = false;
                    fit_algebraic(points, &inl)
                        .filter(|s| params.radius_ok(s.radius))
                        .unwrap_or(sphere)
                } else {
                    sphere
                };
                let Some(fit) = fit_geometric(points, &inl, &start, &coarse) else {
                    break;
                };
                if !params.radius_ok(fit.sphere.radius) {
                    break;
                }
                let new_flags = shell_flags(points, subset, &fit.sphere, shell);
                let new_inl = flagged(subset, &new_flags);
                if new_inl.len() <= 4 {
                    break;
                }
                sphere = fit.sphere;
                refined = true;
                let changed = flags.iter().zip(&new_flags).filter(|(a, b)| a != b).count();
                flags = new_flags;
                inl = new_inl;
                if changed <= set_tol {
                    break;
                }
            }
            last_set = inl;
        }
        if refined
            && last_set.len() > 4
            && let Some(fit) = fit_geometric(points, &last_set, &sphere, &params.lm)
            && params.radius_ok(fit.sphere.radius)
        {
            sphere = fit.sphere;
        }
    }
    (sphere, refined)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iteration_count_from_confidence() {
        // w = 0.5: log(0.01)/log(1 − 1/16) = 71.36.
        let k = iterations_for(0.99, 0.5);
        assert!((k - 71.36).abs() < 0.01, "{k}");
        // All inliers: 1 − w⁴ is clamped, so k is tiny but finite.
        assert!(iterations_for(0.99, 1.0) < 1.0);
    }

    #[test]
    fn invalid_parameters_are_errors() {
        let pts = vec![[0.0; 3]; 10];
        for p in [
            RansacParams {
                threshold: 0.0,
                ..Default::default()
            },
            RansacParams {
                radius_min: 0.1,
                radius_max: 0.05,
                ..Default::default()
            },
            RansacParams {
                confidence: 1.0,
                ..Default::default()
            },
        ] {
            assert!(ransac_sphere(&pts, &p).is_err());
        }
        assert!(ransac_sphere_subset(&pts, &[0, 1, 2, 99], &RansacParams::default()).is_err());
    }
}
