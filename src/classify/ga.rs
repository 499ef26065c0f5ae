//! Genetic-algorithm tuning of the SVM's (C, γ) (ALGORITHMS.md §8.3b, the project default), and
//! a grid search of the same budget to compare it with.
//!
//! Genes are u = log2 C and w = log2 γ within libsvm grid.py's ranges. Each generation keeps the
//! `elitism` best individuals and fills the rest by binary tournament, BLX-α crossover and
//! Gaussian mutation, clipped to the bounds. The fitness of (u, w) is the mean accuracy of a
//! grouped, stratified k-fold cross-validation (folds fixed once from the seed, [`super::cv`]);
//! fitnesses are cached by (u, w) rounded to 1e-6 and the new ones of a generation are evaluated
//! in parallel. Candidates are ranked by accuracy, then macro recall, then smaller C, then smaller
//! γ. The search stops after `patience` generations without an improvement of the best accuracy by
//! more than `min_improvement`. All random draws happen sequentially from one ChaCha8 stream, so
//! the seed fixes the result and the history. Nothing is printed: progress goes to an optional
//! callback (the CLI drives a progress bar with it) and the history is returned as data.

use std::cmp::Ordering;
use std::collections::HashMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::check_rows;
use super::cv::{Folds, grouped_stratified_folds};
use super::fitness::CvContext;
use super::svm::{SvmBackend, SvmParams};
use crate::{Error, Result};

/// GA parameters; the defaults are §8.3b.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaParams {
    /// Individuals per generation (20).
    pub population: usize,
    /// Generations after the initial population (50).
    pub max_generations: usize,
    /// Bounds of log2 C ([−5, 15]).
    pub log2_c: (f64, f64),
    /// Bounds of log2 γ ([−15, 3]).
    pub log2_gamma: (f64, f64),
    /// Probability that a pair of parents is recombined (0.8).
    pub crossover_prob: f64,
    /// α of BLX-α crossover (0.5).
    pub blx_alpha: f64,
    /// Per-gene mutation probability (0.2).
    pub mutation_prob: f64,
    /// Mutation σ as a fraction of the gene's range (0.1).
    pub mutation_sigma: f64,
    /// Best individuals copied unchanged into the next generation (2).
    pub elitism: usize,
    /// Generations without improvement before stopping (15).
    pub patience: usize,
    /// Smallest accuracy gain that counts as an improvement (1e-4).
    pub min_improvement: f64,
    /// Cross-validation folds (5).
    pub folds: usize,
    /// Seed of the folds and of the GA.
    pub seed: u64,
    /// Training budget of the fitness: each fold trains on at most this many samples, a grouped
    /// and stratified subset ([`CvContext`]); `None` trains on the whole training part. Validation
    /// always uses the whole fold, and the final model is trained on everything by the caller.
    #[serde(default = "default_budget")]
    pub max_train_samples: Option<usize>,
    /// What the GA maximises (the CV accuracy by default).
    #[serde(default)]
    pub objective: Objective,
}

/// The quantity a tuner ranks candidates by first; the other one is the first tie-break.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// Mean fold accuracy (§8.3b).
    #[default]
    Accuracy,
    /// Balanced accuracy, the mean of the per-class recalls pooled over the folds: for
    /// imbalanced problems (blocked apples), where always answering the majority class scores a
    /// high accuracy. The [`Fitness`] of a candidate then holds the balanced accuracy in
    /// `accuracy` and the plain accuracy in `macro_recall`.
    BalancedAccuracy,
}

impl Objective {
    /// `f` with its two values ordered for this objective (see [`Objective::BalancedAccuracy`]).
    pub fn order(self, f: Fitness) -> Fitness {
        match self {
            Objective::Accuracy => f,
            Objective::BalancedAccuracy => Fitness {
                accuracy: f.macro_recall,
                macro_recall: f.accuracy,
            },
        }
    }
}

fn default_budget() -> Option<usize> {
    Some(DEFAULT_TRAIN_BUDGET)
}

/// Default per-fold training budget of the GA fitness (see [`GaParams::max_train_samples`]).
pub const DEFAULT_TRAIN_BUDGET: usize = 1500;

impl Default for GaParams {
    fn default() -> Self {
        GaParams {
            population: 20,
            max_generations: 50,
            log2_c: (-5.0, 15.0),
            log2_gamma: (-15.0, 3.0),
            crossover_prob: 0.8,
            blx_alpha: 0.5,
            mutation_prob: 0.2,
            mutation_sigma: 0.1,
            elitism: 2,
            patience: 15,
            min_improvement: 1e-4,
            folds: 5,
            seed: 0,
            max_train_samples: default_budget(),
            objective: Objective::Accuracy,
        }
    }
}

/// Quality of one (C, γ).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fitness {
    /// Mean accuracy over the validation folds, in [0, 1].
    pub accuracy: f64,
    /// Mean over classes of the recall pooled over all folds (the first tie-break).
    pub macro_recall: f64,
}

/// An evaluated individual.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// log2 C.
    pub log2_c: f64,
    /// log2 γ.
    pub log2_gamma: f64,
    /// Its fitness.
    pub fitness: Fitness,
}

impl Candidate {
    /// C = 2^u.
    pub fn c(&self) -> f64 {
        self.log2_c.exp2()
    }

    /// γ = 2^w.
    pub fn gamma(&self) -> f64 {
        self.log2_gamma.exp2()
    }
}

/// §8.3 ranking: higher accuracy, then higher macro recall, then smaller C, then smaller γ.
/// `Ordering::Less` means `a` is better.
pub fn rank(a: &Candidate, b: &Candidate) -> Ordering {
    b.fitness
        .accuracy
        .total_cmp(&a.fitness.accuracy)
        .then(b.fitness.macro_recall.total_cmp(&a.fitness.macro_recall))
        .then(a.log2_c.total_cmp(&b.log2_c))
        .then(a.log2_gamma.total_cmp(&b.log2_gamma))
}

/// One generation of the convergence history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Generation {
    /// 0 for the initial population.
    pub generation: usize,
    /// Best individual found so far.
    pub best: Candidate,
    /// Mean accuracy of this generation's population.
    pub mean_accuracy: f64,
    /// Distinct fitness evaluations so far (cache hits not counted).
    pub evaluations: usize,
    /// The whole population of this generation.
    pub population: Vec<Candidate>,
}

/// Outcome of a GA run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaResult {
    /// The best individual.
    pub best: Candidate,
    /// One entry per generation, starting with the initial population.
    pub history: Vec<Generation>,
    /// Distinct fitness evaluations (each is one k-fold cross-validation).
    pub evaluations: usize,
    /// True when the patience rule ended the run before `max_generations`.
    pub stopped_early: bool,
}

/// What the progress callback receives after each generation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaProgress {
    /// The generation just finished (0 = initial population).
    pub generation: usize,
    /// The generation limit.
    pub max_generations: usize,
    /// Best accuracy so far.
    pub best_accuracy: f64,
    /// Distinct fitness evaluations so far.
    pub evaluations: usize,
}

/// Progress callback type: called once per generation, from the calling thread.
pub type ProgressFn<'a> = &'a (dyn Fn(&GaProgress) + Sync);

fn cache_key(u: f64, w: f64) -> (i64, i64) {
    ((u * 1e6).round() as i64, (w * 1e6).round() as i64)
}

fn check_params(p: &GaParams) -> Result<()> {
    let bad = |m: String| Err(Error::InvalidParameter(format!("GA: {m}")));
    if p.population < 2 {
        return bad(format!(
            "population must be at least 2, got {}",
            p.population
        ));
    }
    if p.elitism >= p.population {
        return bad(format!(
            "elitism {} must be below the population {}",
            p.elitism, p.population
        ));
    }
    for (name, (lo, hi)) in [("log2 C", p.log2_c), ("log2 gamma", p.log2_gamma)] {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return bad(format!("{name} bounds [{lo}, {hi}] are not an interval"));
        }
    }
    for (name, v) in [
        ("crossover probability", p.crossover_prob),
        ("mutation probability", p.mutation_prob),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return bad(format!("{name} {v} is not in [0, 1]"));
        }
    }
    if !(p.blx_alpha >= 0.0 && p.mutation_sigma >= 0.0) {
        return bad("BLX alpha and mutation sigma must be non-negative".into());
    }
    Ok(())
}

/// Runs the GA on an arbitrary fitness of (log2 C, log2 γ) (the SVM tuner uses [`cv_fitness`];
/// tests use synthetic functions).
pub fn ga_optimise<F>(
    fitness: F,
    params: &GaParams,
    progress: Option<ProgressFn>,
) -> Result<GaResult>
where
    F: Fn(f64, f64) -> Result<Fitness> + Sync,
{
    check_params(params)?;
    let (ulo, uhi) = params.log2_c;
    let (wlo, whi) = params.log2_gamma;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed ^ 0x6761_5f73_766d);
    let draw = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| {
        if hi > lo {
            rng.random_range(lo..=hi)
        } else {
            lo
        }
    };
    let mut genes: Vec<(f64, f64)> = (0..params.population)
        .map(|_| (draw(&mut rng, ulo, uhi), draw(&mut rng, wlo, whi)))
        .collect();
    let mut cache: HashMap<(i64, i64), Fitness> = HashMap::new();
    let mut evaluations = 0;
    let mut history: Vec<Generation> = Vec::new();
    let mut best: Option<Candidate> = None;
    let mut last_improved_acc = f64::NEG_INFINITY;
    let mut stale = 0;
    let mut stopped_early = false;
    let normal = |sigma: f64| {
        Normal::new(0.0, sigma.max(f64::MIN_POSITIVE))
            .map_err(|e| Error::InvalidParameter(format!("GA mutation: {e}")))
    };
    let nu = normal(params.mutation_sigma * (uhi - ulo))?;
    let nw = normal(params.mutation_sigma * (whi - wlo))?;

    for generation in 0..=params.max_generations {
        // Evaluate the distinct, uncached genes of this generation in parallel.
        let mut todo: Vec<(f64, f64)> = Vec::new();
        for &(u, w) in &genes {
            let k = cache_key(u, w);
            if !cache.contains_key(&k) && !todo.iter().any(|&(a, b)| cache_key(a, b) == k) {
                todo.push((u, w));
            }
        }
        let done: Vec<Fitness> = todo
            .par_iter()
            .map(|&(u, w)| fitness(u, w))
            .collect::<Result<_>>()?;
        evaluations += todo.len();
        for (&(u, w), f) in todo.iter().zip(done) {
            cache.insert(cache_key(u, w), f);
        }
        let population: Vec<Candidate> = genes
            .iter()
            .map(|&(u, w)| Candidate {
                log2_c: u,
                log2_gamma: w,
                fitness: cache[&cache_key(u, w)],
            })
            .collect();
        let mut ranked = population.clone();
        ranked.sort_by(rank);
        let gen_best = ranked[0];
        if best.is_none_or(|b| rank(&gen_best, &b) == Ordering::Less) {
            best = Some(gen_best);
        }
        let best_now = best.unwrap_or(gen_best);
        if best_now.fitness.accuracy > last_improved_acc + params.min_improvement {
            last_improved_acc = best_now.fitness.accuracy;
            stale = 0;
        } else {
            stale += 1;
        }
        let mean_accuracy =
            population.iter().map(|c| c.fitness.accuracy).sum::<f64>() / population.len() as f64;
        history.push(Generation {
            generation,
            best: best_now,
            mean_accuracy,
            evaluations,
            population: population.clone(),
        });
        if let Some(cb) = progress {
            cb(&GaProgress {
                generation,
                max_generations: params.max_generations,
                best_accuracy: best_now.fitness.accuracy,
                evaluations,
            });
        }
        if generation == params.max_generations {
            break;
        }
        if stale >= params.patience {
            stopped_early = true;
            break;
        }

        // Next generation: elites, then tournament + BLX-α + Gaussian mutation.
        let mut next: Vec<(f64, f64)> = ranked
            .iter()
            .take(params.elitism)
            .map(|c| (c.log2_c, c.log2_gamma))
            .collect();
        let n = population.len();
        let tournament = |rng: &mut ChaCha8Rng| {
            let a = rng.random_range(0..n);
            let b = rng.random_range(0..n);
            if rank(&population[a], &population[b]) == Ordering::Greater {
                population[b]
            } else {
                population[a]
            }
        };
        while next.len() < params.population {
            let p1 = tournament(&mut rng);
            let p2 = tournament(&mut rng);
            let (mut c1, mut c2) = ((p1.log2_c, p1.log2_gamma), (p2.log2_c, p2.log2_gamma));
            if rng.random::<f64>() < params.crossover_prob {
                let blx = |rng: &mut ChaCha8Rng, a: f64, b: f64| {
                    let (lo, hi) = (a.min(b), a.max(b));
                    let ext = params.blx_alpha * (hi - lo);
                    draw(rng, lo - ext, hi + ext)
                };
                c1 = (
                    blx(&mut rng, p1.log2_c, p2.log2_c),
                    blx(&mut rng, p1.log2_gamma, p2.log2_gamma),
                );
                c2 = (
                    blx(&mut rng, p1.log2_c, p2.log2_c),
                    blx(&mut rng, p1.log2_gamma, p2.log2_gamma),
                );
            }
            for child in [c1, c2] {
                if next.len() >= params.population {
                    break;
                }
                let (mut u, mut w) = child;
                if rng.random::<f64>() < params.mutation_prob {
                    u += nu.sample(&mut rng);
                }
                if rng.random::<f64>() < params.mutation_prob {
                    w += nw.sample(&mut rng);
                }
                next.push((u.clamp(ulo, uhi), w.clamp(wlo, whi)));
            }
        }
        genes = next;
    }
    let best = best.ok_or_else(|| Error::InvalidInput("GA: empty population".into()))?;
    Ok(GaResult {
        best,
        history,
        evaluations,
        stopped_early,
    })
}

/// Cross-validated fitness of one SVM parameter set on fixed folds: mean fold accuracy and the
/// macro recall of the pooled fold predictions. Every fold trains on all its training samples; the
/// folds are trained in parallel. For many evaluations on the same folds build a [`CvContext`]
/// once instead.
pub fn cv_fitness(
    rows: &[Vec<f64>],
    labels: &[i32],
    folds: &Folds,
    params: &SvmParams,
) -> Result<Fitness> {
    let precompute = params.backend == SvmBackend::Native;
    CvContext::new_with(rows, labels, None, folds, None, 0, precompute)?.fitness(params)
}

/// Tunes (C, γ) of an RBF C-SVC by the GA, with fitness = grouped stratified k-fold CV accuracy.
///
/// `rows` must already be scaled. `groups` gives the segment (or tree) id of each sample so no
/// group is split between training and validation; `None` treats samples as independent. `base`
/// supplies the other SVM settings (tolerance, shrinking, class weights).
pub fn tune_svm(
    rows: &[Vec<f64>],
    labels: &[i32],
    groups: Option<&[i64]>,
    base: &SvmParams,
    params: &GaParams,
    progress: Option<ProgressFn>,
) -> Result<GaResult> {
    check_rows("GA tuning", rows, Some(labels.len()))?;
    let folds = grouped_stratified_folds(labels, groups, params.folds, params.seed)?;
    let precompute = base.backend == SvmBackend::Native;
    let ctx = CvContext::new_with(
        rows,
        labels,
        groups,
        &folds,
        params.max_train_samples,
        params.seed,
        precompute,
    )?;
    ga_optimise(
        |u, w| {
            let p = SvmParams {
                c: u.exp2(),
                gamma: Some(w.exp2()),
                ..base.clone()
            };
            ctx.fitness(&p).map(|f| params.objective.order(f))
        },
        params,
        progress,
    )
}

/// Outcome of a grid search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridResult {
    /// The best grid point under the same ranking as the GA.
    pub best: Candidate,
    /// Every grid point, log2 C major.
    pub points: Vec<Candidate>,
}

/// Evenly spaced grid of about `budget` points over the GA's bounds, with the number of values
/// per axis proportional to the axis range (both ≥ 2 when the budget allows).
pub fn grid_for_budget(params: &GaParams, budget: usize) -> (Vec<f64>, Vec<f64>) {
    let (ulo, uhi) = params.log2_c;
    let (wlo, whi) = params.log2_gamma;
    let ratio = ((uhi - ulo) / (whi - wlo).max(1e-12)).max(1e-12);
    let nu = ((budget as f64 * ratio).sqrt().floor() as usize).clamp(1, budget.max(1));
    let nw = (budget / nu).max(1);
    let axis = |lo: f64, hi: f64, m: usize| -> Vec<f64> {
        if m == 1 {
            vec![0.5 * (lo + hi)]
        } else {
            (0..m)
                .map(|i| lo + (hi - lo) * i as f64 / (m - 1) as f64)
                .collect()
        }
    };
    (axis(ulo, uhi, nu), axis(wlo, whi, nw))
}

/// Exhaustive search over the grid `log2_c × log2_gamma` with the same folds and ranking as the
/// GA (for the comparison in the report); points are evaluated in parallel. Every fold trains on
/// all its training samples; [`grid_search_in`] takes a prepared (possibly budgeted) context.
pub fn grid_search(
    rows: &[Vec<f64>],
    labels: &[i32],
    folds: &Folds,
    base: &SvmParams,
    log2_c: &[f64],
    log2_gamma: &[f64],
) -> Result<GridResult> {
    let precompute = base.backend == SvmBackend::Native;
    let ctx = CvContext::new_with(rows, labels, None, folds, None, 0, precompute)?;
    grid_search_in(&ctx, base, log2_c, log2_gamma)
}

/// [`grid_search`] on a prepared context, so the GA and the grid can share one fitness (same
/// folds, same training budget).
pub fn grid_search_in(
    ctx: &CvContext,
    base: &SvmParams,
    log2_c: &[f64],
    log2_gamma: &[f64],
) -> Result<GridResult> {
    let grid: Vec<(f64, f64)> = log2_c
        .iter()
        .flat_map(|&u| log2_gamma.iter().map(move |&w| (u, w)))
        .collect();
    if grid.is_empty() {
        return Err(Error::InvalidParameter("grid search: empty grid".into()));
    }
    let points: Vec<Candidate> = grid
        .par_iter()
        .map(|&(u, w)| {
            let p = SvmParams {
                c: u.exp2(),
                gamma: Some(w.exp2()),
                ..base.clone()
            };
            Ok(Candidate {
                log2_c: u,
                log2_gamma: w,
                fitness: ctx.fitness(&p)?,
            })
        })
        .collect::<Result<_>>()?;
    let best = points
        .iter()
        .copied()
        .min_by(rank)
        .ok_or_else(|| Error::InvalidParameter("grid search: empty grid".into()))?;
    Ok(GridResult { best, points })
}
