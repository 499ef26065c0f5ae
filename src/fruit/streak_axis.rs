//! The apple's axis from its streak texture: a cue for the spheroid's axis (and a shape
//! template's) that needs neither the spur above the fruit (the wood cue, [`super::axis_cue`])
//! nor more than gravity's "roughly up".
//!
//! Fuji apples carry red streaks along their meridians: the colour changes fast across a
//! meridian and slowly along it (the generator's `Apple::albedo` draws them as noise stretched
//! 260/m across and 18/m along the axis: columns parallel to the axis, cut by the surface).
//! Two surface points on a line parallel to the axis then have nearly the same colour, and two
//! points a millimetre or more apart across it do not.
//!
//! The cue tests that on the pairs of neighbouring points of a fruit. The points are first
//! moved along their sensor rays onto the fruit's sphere (the pixel ray is exact, the depth is
//! noisy: centimetre-scale depth noise would otherwise swamp the millimetre steps); pairs within
//! `reach` point spacings are found with one neighbour index per fruit; isolated colour
//! outliers (lenticels, highlights) are left out; each pair's weight is the squared difference
//! of a shading-invariant colour measure ([`ColourMeasure`]: the sun and sky scale the albedo,
//! the measure is a ratio). For a candidate axis `a` the weights are regressed on a notch,
//! `w ≈ β − A·exp(−s²/ℓ²)` with `s` the pair's step across `a`; the axis is the `a` of largest
//! explained variance with `A > 0`, searched over a grid on the half sphere (the cue has no
//! sign) and refined, optionally under a prior about gravity ([`AxisPrior`]).
//!
//! Measured (the breakdown's axis-cue rows, at the true sphere, on the scan's colours; seeds
//! 1000 / 2000, 4 scenes each, 175 / 229 apples): alone, the cue's median error is 29.6 /
//! 37.1° (front-lit 24.3 / 24.9°, back-lit 45.4 / 50.1°: the dim, hazy colour there is
//! mostly sensor noise) against gravity's 29.7 / 25.6°; combined with gravity (prior 0.45
//! rad), 21.8 / 22.3°. As the spheroid's "up" with an axis prior of 0.35–0.7 rad it did not
//! move the position error (2.86 → 2.83–2.88 mm, 3.07 → 3.07–3.18 mm), so nothing uses it
//! by default. The pixel spacing (2–5 mm at 0.8–2 m) is about the streaks' cell size, and
//! the colour noise and the blush's smooth gradient mislead it: even noise-free, generated
//! apples at 1 m give errors from 4° to 85° (the unit tests).

use crate::search::{NeighborBuf, NeighborIndex, Search};
use crate::vec3::{V3, axpy, cross, dot, norm, scale, sub};

/// Which shading-invariant colour the pair weights are differences of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourMeasure {
    /// `(R − G) / (R + G + B)`: red against green, the streaks' main contrast (red over the
    /// yellow-green ground colour).
    RedGreen,
    /// The chromaticity `(R, G) / (R + G + B)`, both components.
    Chromaticity,
    /// `ln((R + ε) / (G + ε))`, ε = 0.02: the same contrast on a log scale (dark red streaks
    /// count as much as light ones).
    LogRedGreen,
}

impl ColourMeasure {
    /// The measure's components for colour `c` (RGB in [0, 1]); `None` for a black or
    /// non-finite colour.
    fn values(self, c: [f64; 3]) -> Option<[f64; 2]> {
        if !c.iter().all(|v| v.is_finite()) {
            return None;
        }
        let s = c[0] + c[1] + c[2];
        if s <= 1e-6 {
            return None;
        }
        Some(match self {
            ColourMeasure::RedGreen => [(c[0] - c[1]) / s, 0.0],
            ColourMeasure::Chromaticity => [c[0] / s, c[1] / s],
            ColourMeasure::LogRedGreen => [((c[0] + 0.02) / (c[1] + 0.02)).ln(), 0.0],
        })
    }
}

/// Settings of the streak cue ([`streak_axis`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreakParams {
    /// Pairs are the points within this many point spacings (the median nearest-neighbour
    /// distance on the sphere) of each other. Default 3.2: more pair directions than the
    /// pixel grid's 8-neighbourhood gives, so that some pairs lie close to any axis (median
    /// error on seeds 1000 / 2000 for reach 1.6, 2.4, 3.2, 4.5: 40.8 / 44.2, 33.0 / 42.1,
    /// 29.6 / 37.1, 36.6 / 41.6°; `POMONA_STREAK_SWEEP=1` in the fruits experiment).
    pub reach: f64,
    /// Width ℓ of the notch (m): a pair whose step has a component `s` across the axis counts
    /// as lying along it with weight `exp(−s²/ℓ²)`. Default 0.001 (the generator's streaks are
    /// 3.8 mm noise cells with a 1.7 mm octave; 0.7 mm: 34.7 / 41.2°, 1.5 mm: 30.1 / 37.5°
    /// median error on seeds 1000 / 2000).
    pub width: f64,
    /// A point whose colour measure differs by more than this from every point within reach
    /// is left out (a lenticel, a waxy highlight or a mixed pixel: isolated dots that no axis
    /// explains). Default 0.05 (measure units; without the rule 30.0 / 38.5° median error on
    /// seeds 1000 / 2000).
    pub outlier: f64,
    /// Fewest points with a colour; fewer, and there is no cue. Default 30.
    pub min_points: usize,
    /// The colour measure. Default [`ColourMeasure::RedGreen`] (chromaticity 28.9 / 41.5°,
    /// log R/G 36.3 / 43.9° median error on seeds 1000 / 2000).
    pub measure: ColourMeasure,
    /// Directions of the half-sphere grid searched before refinement. Default 600 (about 6°
    /// apart).
    pub grid: usize,
}

impl Default for StreakParams {
    fn default() -> Self {
        StreakParams {
            reach: 3.2,
            width: 0.001,
            outlier: 0.05,
            min_points: 30,
            measure: ColourMeasure::RedGreen,
            grid: 600,
        }
    }
}

/// A prior on the axis to combine the streaks with (gravity's "up": apples hang roughly
/// along it), sign-free like the cue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisPrior {
    /// The prior's direction (any length > 0).
    pub up: [f64; 3],
    /// Its standard deviation (rad).
    pub sd: f64,
    /// How many pairs carry one pair's worth of independent evidence (pairs share points and
    /// neighbouring pairs see the same streak): the streaks' log-likelihood is the fit's
    /// explained sum of squares over `2 σ² · pair_dependence`.
    pub pair_dependence: f64,
}

/// The streak cue of one fruit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreakAxis {
    /// Unit axis estimate with z ≥ 0 (its sign is arbitrary: the streaks do not tell stalk
    /// from calyx).
    pub axis: [f64; 3],
    /// Mean angle (rad) between the best grid direction and the best 2 % of the grid under
    /// the same objective: small when the optimum is sharp (the confidence; measured on
    /// seeds 1000/2000, the error grows with it).
    pub spread: f64,
    /// Depth of the notch at the axis: the share of the mean squared colour difference that
    /// disappears for pairs lying exactly along it (0: no streaks).
    pub contrast: f64,
    /// Number of pairs used.
    pub pairs: usize,
    /// Number of points used.
    pub points: usize,
}

/// Unit `v`, or `None` for a zero or non-finite vector.
fn unit(v: V3) -> Option<V3> {
    let n = norm(v);
    (n > 1e-12 && n.is_finite()).then(|| scale(v, 1.0 / n))
}

/// Two unit vectors orthogonal to unit `a` and to each other.
fn tangent_basis(a: V3) -> (V3, V3) {
    let t = if a[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let e1 = unit(cross(a, t)).unwrap_or([0.0, 0.0, 1.0]);
    (e1, cross(a, e1))
}

/// `a` turned by the small angles `(u, v)` about its tangent basis, renormalised.
fn turn(a: V3, u: f64, v: f64) -> V3 {
    let (e1, e2) = tangent_basis(a);
    unit(axpy(axpy(a, u, e1), v, e2)).unwrap_or(a)
}

/// The point where the ray from `origin` through `p` first meets the sphere (`center`,
/// `radius`), or `p` moved radially onto the sphere when the ray misses it.
fn onto_sphere(p: V3, origin: Option<V3>, center: V3, radius: f64) -> Option<V3> {
    if let Some(o) = origin {
        let dir = sub(p, o);
        let dd = dot(dir, dir);
        let oc = sub(center, o);
        let b = dot(dir, oc);
        let disc = b * b - dd * (dot(oc, oc) - radius * radius);
        if dd > 0.0 && disc >= 0.0 {
            let t = (b - disc.sqrt()) / dd;
            if t > 0.0 {
                return Some(axpy(o, t, dir));
            }
        }
    }
    let r = unit(sub(p, center))?;
    Some(axpy(center, radius, r))
}

/// Half of a Fibonacci sphere of `2n` directions (those with z ≥ 0): about `n` directions
/// spread evenly over the half sphere, the axis's sign being free.
fn half_sphere(n: usize) -> Vec<V3> {
    let m = 2 * n.max(1);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..m)
        .filter_map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / m as f64;
            (z >= 0.0).then(|| {
                let r = (1.0 - z * z).sqrt();
                let phi = golden * i as f64;
                [r * phi.cos(), r * phi.sin(), z]
            })
        })
        .collect()
}

/// The pairs of one fruit: steps (m) and squared colour differences.
struct Pairs {
    steps: Vec<V3>,
    w: Vec<f64>,
    mean_w: f64,
    ss: f64,
    inv_width2: f64,
}

impl Pairs {
    /// The notch regression `w ≈ β − A·exp(−s²/ℓ²)` for axis `a`: `(explained sum of
    /// squares, A)`, or `None` when the colour does not change less along `a` (A ≤ 0).
    fn fit(&self, a: V3) -> Option<(f64, f64)> {
        let (mut sf, mut sff, mut swf) = (0.0, 0.0, 0.0);
        for (d, &w) in self.steps.iter().zip(&self.w) {
            let along = dot(*d, a);
            let s2 = (dot(*d, *d) - along * along).max(0.0);
            let f = (-s2 * self.inv_width2).exp();
            sf += f;
            sff += f * f;
            swf += w * f;
        }
        let n = self.w.len() as f64;
        let cov = swf - sf * self.mean_w;
        let var = sff - sf * sf / n;
        (cov < 0.0 && var > 0.0).then(|| (cov * cov / var, -cov / var))
    }
}

/// The axis of the fruit whose points are `points[idx]` with colours `colors[idx]`, on the
/// sphere (`center`, `radius`), seen from `origin` (the sensor's position in the points'
/// frame; `None`: the points are moved radially onto the sphere instead of along their rays),
/// combined with `prior` when given. See the module documentation. `None` when fewer than
/// `params.min_points` points have a finite position and colour, or when no axis makes the
/// colour change less along it than across it (no streaks).
#[allow(clippy::too_many_arguments)]
pub fn streak_axis(
    points: &[[f64; 3]],
    colors: &[[f64; 3]],
    idx: &[usize],
    center: [f64; 3],
    radius: f64,
    origin: Option<[f64; 3]>,
    prior: Option<&AxisPrior>,
    params: &StreakParams,
) -> Option<StreakAxis> {
    if !(radius > 0.0 && radius.is_finite() && center.iter().all(|v| v.is_finite())) {
        return None;
    }
    let mut q = Vec::with_capacity(idx.len());
    let mut col = Vec::with_capacity(idx.len());
    for &i in idx {
        let (Some(p), Some(c)) = (points.get(i), colors.get(i)) else {
            continue;
        };
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let (Some(v), Some(s)) = (
            params.measure.values(*c),
            onto_sphere(*p, origin, center, radius),
        ) else {
            continue;
        };
        q.push(s);
        col.push(v);
    }
    if q.len() < params.min_points.max(3) {
        return None;
    }
    let index = NeighborIndex::new(&q).ok()?;
    let mut buf = NeighborBuf::new();
    let mut nn: Vec<f64> = Vec::with_capacity(q.len());
    for p in &q {
        index.search_into(p, Search::Knn(2), &mut buf);
        if let Some(&d2) = buf.sq_dists.get(1) {
            nn.push(d2.sqrt());
        }
    }
    nn.sort_by(f64::total_cmp);
    let spacing = nn.get(nn.len() / 2).copied().filter(|s| *s > 1e-9)?;
    let diff = |i: usize, j: usize| {
        let (a, b) = (col[i], col[j]);
        (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
    };
    let mut raw: Vec<(usize, usize)> = Vec::new();
    let mut closest = vec![f64::INFINITY; q.len()];
    for (i, p) in q.iter().enumerate() {
        index.search_unsorted_into(p, Search::Radius(params.reach * spacing), &mut buf);
        for &j in &buf.indices {
            if j > i {
                let w = diff(i, j);
                closest[i] = closest[i].min(w);
                closest[j] = closest[j].min(w);
                raw.push((i, j));
            }
        }
    }
    let tau2 = params.outlier * params.outlier;
    let (mut steps, mut w) = (Vec::new(), Vec::new());
    for &(i, j) in &raw {
        if closest[i] <= tau2 && closest[j] <= tau2 {
            steps.push(sub(q[j], q[i]));
            w.push(diff(i, j));
        }
    }
    if w.len() < 20 {
        return None;
    }
    let mean_w = w.iter().sum::<f64>() / w.len() as f64;
    if mean_w < 1e-12 {
        return None; // no colour variation at all (rounding aside)
    }
    let ss = w.iter().map(|x| (x - mean_w).powi(2)).sum::<f64>();
    let pairs = Pairs {
        steps,
        w,
        mean_w,
        ss,
        inv_width2: 1.0 / (params.width * params.width),
    };
    let grid = half_sphere(params.grid);
    let fits: Vec<Option<(f64, f64)>> = grid.iter().map(|&a| pairs.fit(a)).collect();
    let best_expl = fits.iter().flatten().map(|f| f.0).fold(0.0, f64::max);
    if best_expl <= 0.0 {
        return None;
    }
    let n = pairs.w.len() as f64;
    let sigma2 = ((pairs.ss - best_expl) / n).max(1e-30);
    let prior = prior.and_then(|p| {
        let up = unit(p.up)?;
        (p.sd > 0.0 && p.pair_dependence > 0.0).then_some((up, p))
    });
    // The objective: the streaks' log-likelihood (0 where A ≤ 0) plus the prior's.
    let objective = |a: V3, fit: Option<(f64, f64)>| {
        let streak = fit.map_or(0.0, |f| f.0);
        match prior {
            Some((up, p)) => {
                let th = dot(a, up).abs().min(1.0).acos();
                streak / (2.0 * sigma2 * p.pair_dependence) - th * th / (2.0 * p.sd * p.sd)
            }
            None => streak,
        }
    };
    let mut scored: Vec<(f64, usize)> = grid
        .iter()
        .zip(&fits)
        .enumerate()
        .map(|(k, (&a, &f))| (objective(a, f), k))
        .collect();
    scored.sort_by(|x, y| y.0.total_cmp(&x.0));
    let top = (grid.len() / 50).max(3);
    let g0 = grid[scored[0].1];
    let spread = scored
        .iter()
        .take(top)
        .map(|&(_, k)| dot(grid[k], g0).abs().min(1.0).acos())
        .sum::<f64>()
        / top.min(scored.len()) as f64;
    let mut best: Option<(f64, V3)> = None;
    let step0 = (std::f64::consts::TAU / grid.len() as f64).sqrt() * 0.5;
    for &(o0, k) in scored.iter().take(3) {
        let (mut o, mut a) = (o0, grid[k]);
        let mut step = step0;
        while step > 1e-3 {
            let mut moved = false;
            for (u, v) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
                let b = turn(a, u, v);
                let ob = objective(b, pairs.fit(b));
                if ob > o {
                    (o, a) = (ob, b);
                    moved = true;
                }
            }
            if !moved {
                step *= 0.5;
            }
        }
        if best.is_none_or(|(ob, _)| o > ob) {
            best = Some((o, a));
        }
    }
    let (_, axis) = best?;
    let contrast = pairs
        .fit(axis)
        .map_or(0.0, |(_, amp)| (amp / mean_w.max(1e-30)).clamp(0.0, 1.0));
    let axis = if axis[2] < 0.0 {
        scale(axis, -1.0)
    } else {
        axis
    };
    Some(StreakAxis {
        axis,
        spread,
        contrast,
        pairs: pairs.w.len(),
        points: q.len(),
    })
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::apple::Apple;
    use crate::synth::vecmath::gauss;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn angle_deg(a: V3, b: V3) -> f64 {
        dot(a, b).abs().min(1.0).acos().to_degrees()
    }

    /// A partial view of a sphere of `radius` at `center` from the origin, on a pixel grid
    /// of focal length 365 px (a Kinect v2): the front surface points and their colours
    /// `paint(p) · shading(p)`, with seeded per-channel noise of sd `noise`.
    fn view(
        center: V3,
        radius: f64,
        paint: &dyn Fn(V3) -> V3,
        noise: f64,
        rng: &mut ChaCha8Rng,
    ) -> (Vec<V3>, Vec<V3>) {
        let f = 365.0;
        let half = (radius / center[2] * f).ceil() as i64 + 1;
        let sun = unit([0.3, -0.6, -0.7]).unwrap();
        let (mut pts, mut cols) = (Vec::new(), Vec::new());
        for v in -half..=half {
            for u in -half..=half {
                let dir = [
                    center[0] / center[2] + u as f64 / f,
                    center[1] / center[2] + v as f64 / f,
                    1.0,
                ];
                let Some(p) = onto_sphere(dir, Some([0.0; 3]), center, radius) else {
                    continue;
                };
                let n = unit(sub(p, center)).unwrap();
                if dot(n, dir) >= 0.0 {
                    continue; // radial fallback: the ray missed the sphere
                }
                let shade = 0.4 + 0.6 * dot(n, sun).max(0.0);
                let c = paint(p);
                pts.push(p);
                cols.push([0, 1, 2].map(|k| (c[k] * shade + noise * gauss(rng)).clamp(0.0, 1.0)));
            }
        }
        (pts, cols)
    }

    /// Generated Fuji apples (`Apple::random`, its albedo sampled on the pixels of a partial
    /// view at 1 m, shaded): the cue finds the axis of most of them. Measured on these 8
    /// apples (axes up to 60° from up, blush to one side): errors 3.6, 4.2, 8.9, 10.2, 26.2,
    /// 28.7, 73.7, 84.5° without colour noise, 2.1, 4.4, 5.0, 7.3, 19.9, 23.1, 26.8, 39.7°
    /// with noise sd 0.01 (a random axis is within 12° with probability 2 %); contrast
    /// 0.61–1.0. Bounds: at least 4 of 8 within 12°, contrast ≥ 0.55.
    #[test]
    fn finds_the_axis_of_generated_apples() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let params = StreakParams::default();
        for noise in [0.0, 0.01] {
            let mut errs = Vec::new();
            for k in 0..8 {
                let center = [0.05 * (k as f64 - 4.0), 0.02, 1.0];
                // Axes tilted up to 60° from up, mostly across the view; the blush to one side.
                let tilt = 0.15 * k as f64;
                let axis = unit([tilt.sin(), -tilt.cos(), 0.3 * tilt.sin()]).unwrap();
                let side = if k % 2 == 0 { 1.0 } else { -1.0 };
                let apple = Apple::random(&mut rng, center, 0.085, axis, [side, 0.0, 0.0]);
                let paint = |p: V3| apple.albedo(p);
                let (pts, cols) = view(center, apple.radius, &paint, noise, &mut rng);
                let idx: Vec<usize> = (0..pts.len()).collect();
                let cue = streak_axis(
                    &pts,
                    &cols,
                    &idx,
                    center,
                    apple.radius,
                    Some([0.0; 3]),
                    None,
                    &params,
                )
                .expect("a generated apple has streaks");
                let err = angle_deg(cue.axis, apple.axis);
                println!(
                    "apple {k}, noise {noise}: error {err:.1}°, spread {:.1}°, contrast {:.3}",
                    cue.spread.to_degrees(),
                    cue.contrast
                );
                assert!(cue.pairs > 1000 && cue.points == pts.len());
                assert!(cue.contrast >= 0.55, "contrast {}", cue.contrast);
                errs.push(err);
            }
            let close = errs.iter().filter(|e| **e <= 12.0).count();
            assert!(close >= 4, "noise {noise}: errors {errs:?}");
        }
    }

    /// A uniformly coloured sphere has no streaks: no cue without noise (every pair's colour
    /// difference is 0, rounding aside); with noise, the optimum is a noise peak of low
    /// contrast (measured 0.425, 0.467, 0.491 on these seeds, bound 0.55, where the generated
    /// apples' are 0.61–1.0); with a prior of sd 0.3 rad (17°), the axis stays near the prior's
    /// (measured 12.4, 10.7, 13.8°, bound 17°).
    #[test]
    fn a_uniform_sphere_gives_no_cue() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let center = [0.02, -0.01, 1.1];
        let r = 0.042;
        let paint = |_: V3| [0.7, 0.2, 0.15];
        let params = StreakParams::default();
        let (pts, cols) = view(center, r, &paint, 0.0, &mut rng);
        let idx: Vec<usize> = (0..pts.len()).collect();
        let origin = Some([0.0; 3]);
        assert!(streak_axis(&pts, &cols, &idx, center, r, origin, None, &params).is_none());
        let up = unit([0.2, -1.0, 0.1]).unwrap();
        let prior = AxisPrior {
            up,
            sd: 0.3,
            pair_dependence: 10.0,
        };
        for _ in 0..3 {
            let (pts, cols) = view(center, r, &paint, 0.01, &mut rng);
            let idx: Vec<usize> = (0..pts.len()).collect();
            if let Some(c) = streak_axis(&pts, &cols, &idx, center, r, origin, None, &params) {
                println!("uniform + noise: contrast {:.3}", c.contrast);
                assert!(c.contrast < 0.55, "contrast {}", c.contrast);
            }
            let c = streak_axis(&pts, &cols, &idx, center, r, origin, Some(&prior), &params);
            if let Some(c) = c {
                let e = angle_deg(c.axis, up);
                println!("uniform + noise, prior: {e:.1}° from it");
                assert!(e < 17.0, "{:?} vs {up:?}", c.axis);
            }
        }
        // Too few points, a bad sphere: no cue.
        assert!(streak_axis(&pts, &cols, &idx[..20], center, r, origin, None, &params).is_none());
        assert!(streak_axis(&pts, &cols, &idx, center, 0.0, origin, None, &params).is_none());
    }
}
