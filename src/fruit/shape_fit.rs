//! A shape-aware centre that does not start at the truth: the generator-shaped fruit of
//! [`super::shape_bound`] ([`ShapedFruit`]) fitted to a fruit's points by a robust maximum a
//! posteriori fit on the depths along the pixel rays, its axis searched from several starts on
//! cones about gravity's "up" (issue 7 item 5, position).
//!
//! **Why.** Every sphere or spheroid fit is biased by the apple's real shape (stalk cavity,
//! calyx basin, taper, ribs). [`super::shape_bound::fit_shape_map`] started *at the truth*
//! comes close to the shape-and-axis-unknown bound, but the truth is what an estimator does
//! not have, and the template of [`super::template`] (the mean shape on an axis from a gravity
//! prior, one start) was worse than the spheroid: the axis was the missing piece. Here every
//! start is a full fit, and the one of the highest posterior (lowest robust cost, data and
//! priors) is kept.
//!
//! **Model and cost.** Ray i from the viewpoint o, unit direction u_i, measured range z_i
//! (‖p_i − o‖), model range t_i(ψ) = the first intersection of the ray with the surface
//! ([`ShapedFruit::front_intersection_near`], Newton from the previous iterate's hit); a ray
//! that misses the current surface is continued by its closest approach to the centre (as
//! `fit_shape_map`). The noise is σ_i = σ̂₁·z_i^γ (γ the noise model's depth exponent, σ̂₁
//! estimated as 1.4826·MAD of the normalised residuals, first of the start sphere, then of the
//! best start's fit before the final polish). The cost is Σ ρ((z_i − t_i)/σ_i) + ½ Σ prior²,
//! ρ Huber's loss (threshold [`ShapeFitParams::huber`]) made constant beyond
//! [`ShapeFitParams::reject`] (leaf and flying pixels left in a fruit's inliers). Priors:
//! the radius (optional, the caller's size prior), the axis's tilt from up (isotropic Gaussian
//! of sd [`ShapeFitParams::axis_sd`] per component of the rotation vector from up) and, for
//! the free shape parameters, Gaussians of [`ShapeFitParams::shape_mean`] and
//! [`ShapeFitParams::shape_sd`]; the shape parameters not freed stay at their mean.
//! Iteration: Gauss–Newton with iteratively reweighted Huber weights, the step halved until the
//! cost does not rise (at most [`ShapeFitParams::iterations`] steps).
//!
//! **Starts.** Centre and radius from the caller's fit (the shipped sphere or spheroid), the
//! shape at the prior mean, and the axis: up, then [`ShapeFitParams::cone_azimuths`] axes on
//! each cone of [`ShapeFitParams::cone_tilts`] about up, then the caller's extra axes (e.g. the
//! spheroid's, turned towards up). The search runs on at most [`ShapeFitParams::max_points`]
//! of the points (a fixed stride); the best start is then polished on all of them.
//!
//! **Measured on ground-truth apple points** (`cargo run --release --example fruits --
//! --scenes 4 --seed S --min-points 30 --breakdown-scenes 0 --model models/default.json
//! --shape-fit-gt`, tuning seeds S = 1000 / 2000, apples at 0.8–2 m; every apple the default
//! spheroid finds, the shape fit started from its sphere; mean position error (mm) front-lit /
//! back-lit / occluded < 50 % / > 50 %). With the Fuji size prior (sd 2.0 mm on r), the
//! spheroid → these defaults: seed 1000 2.17 / 2.31 / 1.63 / 2.98 → 1.91 / 1.63 / 1.24 / 2.55,
//! seed 2000 2.16 / 2.66 / 1.75 / 3.36 → 1.98 / 2.43 / 1.57 / 3.11; radius 0.88 / 1.12 / 0.76 /
//! 1.24 → 0.81 / 0.85 / 0.63 / 1.07 and 0.76 / 1.12 / 0.70 / 1.32 → 0.82 / 1.10 / 0.81 / 1.20.
//! Without a size prior it does not pay: 2.61 / 2.89 / 1.72 / 3.98 → 2.82 / 1.97 / 1.69 / 3.59
//! and 2.44 / 3.37 / 1.93 / 4.35 → 2.70 / 3.60 / 1.93 / 4.90 (on a partial view the radius and
//! the centre depth are nearly one unknown, and the shape's extra freedom widens that valley).
//! How the defaults were reached (seed 1000, Fuji prior, the same four figures): centre, radius
//! and axis only ([`ShapeFree::PoseAxis`]), no model term, best mode 2.31 / 1.98 / 1.63 / 2.92;
//! with [`ShapeFitParams::model_sd`] 0.7 mm 2.43 / 1.77 / 1.70 / 2.83, 1.5 mm 2.37 / 1.79 / 1.61
//! / 2.88; all 13 free 2.02 / 1.68 / 1.30 / 2.68; with the posterior-weighted mean of the modes
//! 1.91 / 1.63 / 1.24 / 2.55. Two cones (0.3 and 0.7 rad, 8 axes each) instead of one were no
//! better (all free: 2.16 / 1.72 / 1.38 / 2.81; seed 2000 > 50 % 3.52 against 3.38). A
//! diagnostic fit started from the *true* axis alone (the truth read for the diagnosis only)
//! reached 1.74 / 1.30 / 0.96 / 2.39 (seed 2000: 1.65 / 1.86 / 1.22 / 2.50), and its cost was
//! below the search's on about 40 % of the apples in every condition: the search ends 9–25°
//! from the true axis, the truth-started fit 5–14°. So the posterior of a partial view has
//! several modes of nearly equal cost, and the lowest is often not the one nearest the truth;
//! more starts find lower modes, not better centres, and weighting the modes by their
//! posterior (an approximate posterior mean) is what helped.
//!
//! **Cost.** The range of every ray is a Newton search for the surface's first hit; the
//! Gauss–Newton steps also need its gradient (the shape derivatives of R analytic, the rest
//! as `ShapedFruit::depth_gradient`), the trial steps' costs only the range and the incidence.
//! A fruit of 119–411 points on average per condition (thinned to 300 for the search) takes
//! 18 000–41 000 ray evaluations over the 7 starts and the polish: 31–60 ms per fruit (about
//! 1.5 µs per evaluation; `--shape-fit-gt`, seed 1000, load 2.4 on 2 shared cores). With the
//! gradient by central differences and the trial costs computing it too (the first version,
//! the same results) 38–80 ms, run back to back at the same load. A model-path scene of 35–65 fruits:
//! 1.0–1.6 million evaluations, 2.4–5.5 s of wall time with the fruits in parallel (load 8).
//! Far outside issue 7 item 6 (every apple of a scan in 50 ms): see `pipeline::fruits`.
//!
//! **Fast variant (session 16).** [`ShapeFitParams::residual`] picks how a point's misfit is
//! computed. [`ShapeResidual::RayFast`] ([`ShapeFitParams::fast`]) is the reference's ray
//! residual by a cheaper route: F and ∇F of the surface fused into one pass per point
//! (`radial_at`: θ's sine and cosine from the point's coordinates, sin 5φ and cos 5φ from
//! (x + iy)⁵, so one atan2 and two exponentials), Newton from the previous hit stopped at a
//! 50 µm step (the Jacobian taken at that iterate), a ray that misses the surface told by its
//! closest approach to the centre instead of the 0.2 mm march, the march's other uses replaced
//! by a bracketed Newton–bisection, and each trial's cost and normal equations computed in one
//! pass (the accepted trial's linearisation is the next step's). Per ray it matches the
//! reference to 1 µm in range (unit test). [`ShapeResidual::Radial`] is the closed form
//! F(p)/‖∇F‖ at the measured point (no intersection at all).
//! Measured (`cargo run --release --example fruits -- --scenes 4 --seed S --min-points 30
//! --breakdown-scenes 0 --model models/default.json [--shape-fit FLAGS]`, S = 1000 / 2000,
//! apples at 0.8–2 m, mean position mm front-lit / back-lit / occluded < 50 % / > 50 %; every
//! run found 155 of 159 and 192 of 196 apples with 7 and 6 false positives, so the rows differ
//! only in position): without the shape fit 2.58 / 2.86 / 1.98 / 3.63 and 2.48 / 2.88 / 2.00 /
//! 3.69 (radius 0.99 / 1.32 / 0.80 / 1.52 and 0.80 / 1.12 / 0.77 / 1.28); the reference 2.22 /
//! 2.14 / 1.38 / 3.29 and 2.37 / 2.61 / 1.69 / 3.63 (radius 0.95 / 0.93 / 0.67 / 1.32 and 0.88
//! / 1.05 / 0.79 / 1.24), 27 500 evaluations per fruit; `--shape-fit-residual fast` 2.34 / 2.34
//! / 1.45 / 3.53 and 2.40 / 2.58 / 1.71 / 3.58 (radius 1.02 / 0.98 / 0.71 / 1.40 and 0.89 / 1.03
//! / 0.79 / 1.22), 22 000 evaluations per fruit. Stage wall time per scene, the two seeds side
//! by side, the reference and then the fast path at a load of 3–5 on the 2 shared cores: the
//! reference 1.31–2.40 s (mean 1.80 s, 34.9 ms per fruit), the fast path 0.19–0.43 s (mean
//! 0.30 s, 5.9 ms per fruit). Per ray the fast path is within 1 µm of the reference's range and
//! 2 % of its gradient, a few rays at the limb told apart differently (unit test); the tables
//! differ by up to 0.24 mm a condition: a multi-modal fit on 4 scenes is that sensitive (an earlier version of the fast path, its Newton stopped at 0.1 µm and each trial's
//! normal equations in a pass of their own, gave 2.21 / 2.34 / 1.34 / 3.51 and 2.41 / 2.59 /
//! 1.72 / 3.60). CPU per fit (one thread, 16 of the unit tests' generator
//! views of 461 points, a timing test not kept, load 6–7): the reference 73 ms (50 600
//! evaluations, 1.45 µs each), `fast` 10.0–10.2 ms (36 200, 0.28 µs), `fast` with 64 search
//! points 4.0–4.2 ms, with 64 points and 3 cone axes 3.0–3.3 ms, from up alone 2.7 ms.
//!
//! What the cheaper settings kept (the same runs; the first four with that earlier fast path,
//! the next four with one between it and this, its Newton stopped at 1 µm):
//! the search on 100 points 2.43 / 2.17 / 1.58 / 3.36 and 2.40 / 2.63 / 1.76 / 3.60 (15 800
//! evaluations per fruit); on 100 points without the polish 3.01 / 2.76 / 2.42 / 3.58 and 2.91
//! / 3.25 / 2.51 / 3.93, on 64 without it 3.27 / 3.07 / 2.80 / 3.75 and 3.14 / 3.39 / 2.83 /
//! 3.91, on 100 without it and 6 iterations 2.91 / 2.76 / 2.30 / 3.61 and 2.93 / 3.26 / 2.53 /
//! 3.94 (all worse than no shape fit); on 48 points 2.59 / 2.09 / 1.54 / 3.58 and 2.50 / 2.84 /
//! 1.83 / 3.89 (7 700 per fruit); 64 points and 3 cone axes 2.70 / 2.22 / 1.65 / 3.71 and 2.45 /
//! 2.66 / 1.85 / 3.57 (6 600); 64 points, polish on 150 2.94 / 2.65 / 2.17 / 3.73 and 2.82 /
//! 2.94 / 2.31 / 3.69 (6 400); 64 points, 6 iterations 2.70 / 2.27 / 1.73 / 3.65 and 2.47 /
//! 2.71 / 1.88 / 3.61 (7 200); up alone, no cones 2.81 / 2.25 / 1.96 / 3.48 and 2.61 / 2.71 /
//! 1.95 / 3.66 (6 100), with 64 points and 8 iterations 2.73 / 2.28 / 1.72 / 3.70 and 2.47 /
//! 2.68 / 1.84 / 3.62 (4 600); only the fruits of estimated visible fraction < 0.5
//! ([`ShapeFitParams::below_visible`]) 2.64 / 2.77 / 1.97 / 3.64 and 2.56 / 2.86 / 2.02 / 3.72
//! (the > 50 % column gains nothing: the fruits that column gains on are not the ones the
//! estimate calls occluded), with 64 points 2.74 / 2.73 / 1.98 / 3.76 and 2.58 / 2.89 / 2.04 /
//! 3.75. The closed-form [`ShapeResidual::Radial`] at the reference settings (its first
//! version, the same residual) 2.47 / 2.39 / 1.61 / 3.57 and 2.24 / 2.74 / 1.72 / 3.64 but the
//! radius worse than without a shape fit (1.36 / 1.12 / 1.09 / 1.52 and 1.00 / 1.24 / 1.05 /
//! 1.27: at the limb a point far behind the surface along its ray is near it along the normal,
//! so flying and mixed pixels beyond the silhouette pull the surface out, where the ray
//! residual calls their rays misses), 0.27–0.71 s per scene; the same with the exact ray
//! residual on the points of incidence cosine < 0.3 2.87 / 2.67 / 1.80 / 4.14 and 2.29 / 3.05 /
//! 1.89 / 3.87 (a cost that switches residuals as a point crosses the threshold); on the unit
//! tests' clean views the radial one with a miss test was worse again. So the polish on all of
//! a fruit's points carries the gain (on 150 of them, or none, it is lost), and the search
//! needs its starts (from up alone front-lit is worse than without a shape fit). One start and
//! the polish took 2.7 ms of CPU on a 461-point view, about nine times the 0.3 ms of one core
//! per fruit that a default stage may add (10 ms per scene of 40–65 fruits, issue 7 item 6).
//! No variant kept 60 % of the reference's > 50 % gain without a condition worse than no shape
//! fit at any cost near that, so the shape fit stays opt-in and the reference its default.
//!
//! **The YCB views** (the 12 of `tests/fruit_locate.rs`, issue 7's real-fruit check; a
//! temporary test, not kept, measured once and not tuned on): started from that test's sphere
//! fit on its inliers, no size prior (none is known for them), depth exponent 0 (their noise is
//! isotropic), "up" assumed to be +z of the mesh frame (the YCB objects rest upright in it; no
//! gravity is recorded), the shape fit's surface (its least-squares sphere, from 4 000 surface
//! points on near-uniform directions) came out 6.2 mm inside to 4.7 mm outside the mesh's
//! best-fit sphere, within 1 mm on 1 view of 12 (the reference; the fast path 3), its centre
//! 1.0–10.1 mm from the sphere fit's, against 8 of 12 for the sphere fit. On the apple's side
//! views (0 and 1), where the sphere fit is +1.7 to +1.9 mm off, the reference gave +4.71 /
//! −2.41 / +0.54 / −4.89 mm (views 0 and 1, 1 and 2 mm noise): not closer. Without a size prior
//! a partial view's radius and centre depth are nearly one unknown (above), and the generator's
//! shape prior is not the YCB fruit's.

use super::ray_fit::perp_basis;
use super::shape_bound::{
    GENERATOR_RANGES, N_PARAMS, ShapedFruit, central_jacobian, generator_shape_sd, halving_step,
    tilt_on,
};
use super::sphere::Sphere;
use crate::error::{Error, Result};
use crate::vec3::{V3, add, axpy, cross, dot, norm, normalize, scale, sub};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Which of the [`ShapedFruit`]'s 13 parameters the fit estimates (the others stay at their
/// start: the prior mean shape).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeFree {
    /// Centre, radius and the axis (6 unknowns); the shape at the prior mean.
    PoseAxis,
    /// Centre, radius, axis, flattening, cavity depth and calyx depth (9 unknowns).
    PoseAxisDepths,
    /// All 13: centre, radius, axis and the seven shape parameters.
    All,
}

impl ShapeFree {
    /// The indices into ψ (`shape_bound::PARAM_NAMES`' order) of the unknowns.
    pub fn indices(self) -> Vec<usize> {
        match self {
            ShapeFree::PoseAxis => (0..6).collect(),
            ShapeFree::PoseAxisDepths => vec![0, 1, 2, 3, 4, 5, 6, 7, 9],
            ShapeFree::All => (0..N_PARAMS).collect(),
        }
    }
}

/// How a point's misfit to the surface is measured (module documentation, "Fast variant").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeResidual {
    /// The measured range against the model range along the pixel ray: the ray's first hit on
    /// the surface by Newton's iteration (a march and bisection when that fails). Exact; about
    /// 1.5 µs per point and iteration. The reference ([`ShapeFitParams::reference`]).
    Ray,
    /// The same residual as [`ShapeResidual::Ray`] (to 0.1 µm), cheaper: Newton's iteration
    /// with F and ∇F fused into one pass and stopped at 0.1 µm, a ray that misses the surface
    /// told by its closest approach instead of a march.
    RayFast,
    /// Closed form at the measured point p: the radial offset F(p) = ‖p − c‖ − R(θ, φ) over
    /// ‖∇F‖ (the distance to the surface along its normal to first order), its range noise
    /// seen along the normal, with an analytic Jacobian; no intersection. The first-order range
    /// residual F/(∇F·d) normalised by its sd is the same number.
    Radial,
}

/// Settings of [`fit_shape_search`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeFitParams {
    /// Which parameters are estimated. Default [`ShapeFree::All`] (measured better than
    /// [`ShapeFree::PoseAxis`] on the tuning seeds' ground-truth points, module documentation).
    pub free: ShapeFree,
    /// Standard deviation (rad) of the Gaussian prior on each component of the axis's tilt from
    /// up. Default 0.45 (module documentation of the experiment: the synthetic orchard's
    /// stalks point at their spur, a mean 32° from gravity).
    pub axis_sd: f64,
    /// The tilts (rad) of the cones of start axes about up; a tilt ≤ 0 adds no cone. Default
    /// [0.5, 0] (one cone at about 29°).
    pub cone_tilts: [f64; 2],
    /// Start axes per cone (evenly spaced in azimuth). Default 6.
    pub cone_azimuths: usize,
    /// Start from up itself. Default true (false: only the cones and the extra axes, e.g. a
    /// diagnostic fit from one given axis).
    pub up_start: bool,
    /// Means of the seven shape parameters (flatten, cavity depth, cavity width, calyx depth,
    /// ρ_a, ρ_b, taper). Default: the middle of the synthetic generator's ranges (the
    /// [`super::FruitShape::fuji`] preset, no ribs): optimistic on that benchmark, a guess on
    /// real fruit.
    pub shape_mean: [f64; 7],
    /// Standard deviations of the shape priors, same order. Default
    /// `shape_bound::generator_shape_sd(Gaussian)`.
    pub shape_sd: [f64; 7],
    /// The search runs on at most this many points (a fixed stride); the best start is then
    /// polished on all. Default 300.
    pub max_points: usize,
    /// Gauss–Newton steps at most per fit. Default 15.
    pub iterations: usize,
    /// Exponent γ of the depth noise σ ∝ z^γ. Default 2 (Kinect).
    pub depth_exponent: f64,
    /// Huber threshold on the normalised depth residual. Default 2.
    pub huber: f64,
    /// Normalised residuals beyond this cost a constant (weight 0). Default 3.5.
    pub reject: f64,
    /// Standard deviation (m) of the model's own misfit along the surface normal (the mean
    /// shape is not the fruit's; the sensor's range error is not the only error), added to the
    /// sensor's in each ray's range sd as model_sd / cos(incidence): it keeps grazing rays,
    /// where a shape misfit moves the hit far along the ray, from steering the fit. Default
    /// 1.5 mm (chosen among 0, 0.7, 1.0 and 1.5 mm on the tuning seeds, module documentation).
    pub model_sd: f64,
    /// Report the posterior-weighted mean of the starts' modes instead of the best one: each
    /// start's fit weighted by exp(−k·(cost − best cost)), k the search's thinning stride (its
    /// cost is on 1/k of the points), the offset of the weighted mean centre and radius from the
    /// best search fit added to the polished fit. Default true: a partial view's posterior has
    /// several modes of nearly equal cost, and the best one is often not the one nearest the
    /// truth (module documentation).
    pub mode_average: bool,
    /// The fit is dropped (`Ok(None)`) when its centre ends farther than this fraction of the
    /// start radius from the start centre. Default 0.25.
    pub max_shift: f64,
    /// The residual ([`ShapeResidual`]). Default [`ShapeResidual::Ray`].
    pub residual: ShapeResidual,
    /// [`refit_located`] refits only the fruits whose estimated visible fraction is below this
    /// (the others keep their sphere). Default infinity (every fruit).
    pub below_visible: f64,
    /// The best start is polished on at most this many of the points (a fixed stride; 0: no
    /// polish, the search's fit is reported). Default `usize::MAX` (all).
    pub polish_points: usize,
}

impl Default for ShapeFitParams {
    fn default() -> Self {
        let mid = |i: usize| 0.5 * (GENERATOR_RANGES[i].1 + GENERATOR_RANGES[i].2);
        ShapeFitParams {
            free: ShapeFree::All,
            axis_sd: 0.45,
            cone_tilts: [0.5, 0.0],
            cone_azimuths: 6,
            up_start: true,
            shape_mean: [mid(0), mid(1), mid(2), mid(3), 0.0, 0.0, mid(5)],
            shape_sd: generator_shape_sd(super::shape_bound::ShapePriorKind::Gaussian),
            max_points: 300,
            iterations: 15,
            depth_exponent: 2.0,
            huber: 2.0,
            reject: 3.5,
            model_sd: 1.5e-3,
            mode_average: true,
            max_shift: 0.25,
            residual: ShapeResidual::Ray,
            polish_points: usize::MAX,
            below_visible: f64::INFINITY,
        }
    }
}

impl ShapeFitParams {
    /// The reference fit: [`ShapeFitParams::default`] ([`ShapeResidual::Ray`], 7 starts, the
    /// search on 300 points, the polish on all), the settings every measurement of the module
    /// documentation before its "Fast variant" section was made with.
    pub fn reference() -> Self {
        Self::default()
    }

    /// The reference settings with the [`ShapeResidual::RayFast`] residual: the same estimator
    /// to about 1 µm per ray, about 7 times less CPU (module documentation, "Fast variant").
    pub fn fast() -> Self {
        ShapeFitParams {
            residual: ShapeResidual::RayFast,
            ..Self::default()
        }
    }

    /// Checks the settings: positive finite sds, thresholds, counts.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let ok = pos(self.axis_sd)
            && self.shape_sd.iter().all(|&s| pos(s))
            && self.shape_mean.iter().all(|v| v.is_finite())
            && self.cone_tilts.iter().all(|t| t.is_finite() && *t < 3.0)
            && self.max_points >= 10
            && self.iterations >= 1
            && pos(self.depth_exponent + 1.0)
            && pos(self.huber)
            && self.reject >= self.huber
            && self.model_sd.is_finite()
            && self.model_sd >= 0.0
            && pos(self.max_shift)
            && !self.below_visible.is_nan();
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidParameter(format!(
                "shape fit settings out of range: {self:?}"
            )))
        }
    }
}

/// The result of [`fit_shape_search`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeFit {
    /// The fitted surface (centre, nominal radius = mean equatorial radius, axis, shape).
    pub fruit: ShapedFruit,
    /// Its robust cost (data and priors) on the polish's points at the final σ̂ (the search's
    /// best cost when [`ShapeFitParams::polish_points`] is 0).
    pub cost: f64,
    /// The noise scale σ̂₁ (m at 1 m) of the final polish.
    pub sigma_at_1m: f64,
    /// Which start won (0 = up, then the cones' axes, then the extra axes).
    pub start: usize,
    /// Points the search ran on, and all the points (the polish's).
    pub search_points: usize,
    /// All the points with a positive range.
    pub points: usize,
    /// Ray evaluations (one model range and gradient per ray) over the whole search and polish.
    pub evaluations: usize,
}

impl ShapeFit {
    /// The fit as a sphere: its centre and nominal radius.
    pub fn sphere(&self) -> Sphere {
        Sphere {
            center: self.fruit.centre,
            radius: self.fruit.radius,
        }
    }
}

/// The smallest incidence cosine [`Problem::sd`] divides by (about 87°).
const MIN_COS: f64 = 0.05;

/// [`ShapeResidual::RayFast`]'s Newton iteration stops at a step below this (m): far below
/// the sensor's noise, where the reference iterates to 1e-13.
const FAST_NEWTON_TOL: f64 = 1e-7;

/// [`ShapeResidual::RayFast`] takes the Newton iterate's own gradient (and the step's t)
/// when its last step was below this (m).
const FAST_JACOBIAN_TOL: f64 = 5e-5;

/// [`ShapeResidual::RayFast`]'s Newton steps at most before its fallbacks.
const FAST_NEWTON_STEPS: usize = 8;

/// The rays: unit directions from the viewpoint, measured ranges and the measured points.
struct Rays {
    dirs: Vec<V3>,
    range: Vec<f64>,
    /// z^γ: σ_i / σ̂₁.
    noise: Vec<f64>,
    /// The measured points (origin + range · direction).
    points: Vec<V3>,
}

impl Rays {
    fn of(origin: V3, points: &[V3], stride: usize, gamma: f64) -> Rays {
        let mut r = Rays {
            dirs: Vec::new(),
            range: Vec::new(),
            noise: Vec::new(),
            points: Vec::new(),
        };
        for p in points.iter().step_by(stride.max(1)) {
            let q = sub(*p, origin);
            let z = norm(q);
            if z.is_finite() && z > 0.0 {
                r.dirs.push(scale(q, 1.0 / z));
                r.range.push(z);
                r.noise.push(z.powf(gamma));
                r.points.push(*p);
            }
        }
        r
    }
}

/// The Huber loss made constant beyond `reject`, and its IRLS weight.
fn robust(e: f64, k: f64, reject: f64) -> (f64, f64) {
    let a = e.abs();
    if a <= k {
        (0.5 * e * e, 1.0)
    } else if a <= reject {
        (k * a - 0.5 * k * k, k / a)
    } else {
        (k * reject - 0.5 * k * k, 0.0)
    }
}

/// 1.4826·MAD of the residuals.
fn mad_sigma(mut v: Vec<f64>) -> Option<f64> {
    if v.len() < 5 {
        return None;
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let m = median(&mut v);
    let mut d: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    let s = 1.4826 * median(&mut d);
    (s.is_finite() && s > 0.0).then_some(s)
}

/// One fit's fixed inputs.
struct Problem<'a> {
    origin: V3,
    rays: &'a Rays,
    sigma1: f64,
    up: V3,
    up_basis: (V3, V3),
    radius_prior: Option<(f64, f64)>,
    params: &'a ShapeFitParams,
    idx: Vec<usize>,
}

impl Problem<'_> {
    /// The model range and its gradient along ray `i`, the hit searched near `guess`, and the
    /// cosine of the incidence there (0 when the ray misses the surface: then the closest
    /// approach to the centre stands in for the hit).
    fn model(&self, f: &ShapedFruit, i: usize, guess: Option<f64>) -> (f64, [f64; N_PARAMS], f64) {
        let (t, g, cos) = self.model_with(f, i, guess, true);
        (t, g.unwrap_or([0.0; N_PARAMS]), cos)
    }

    /// [`Problem::model`], the gradient computed only when `gradient` is set (a cost needs the
    /// range and the incidence alone). The gradient is [`ShapedFruit::depth_gradient`]'s with
    /// the shape derivatives of R analytic instead of by central differences
    /// ([`depth_gradient_at`]).
    fn model_with(
        &self,
        f: &ShapedFruit,
        i: usize,
        guess: Option<f64>,
        gradient: bool,
    ) -> (f64, Option<[f64; N_PARAMS]>, f64) {
        if self.params.residual == ShapeResidual::RayFast {
            return self.model_fast(f, i, guess, gradient);
        }
        let d = self.rays.dirs[i];
        let t = f.front_intersection_near(self.origin, d, guess.unwrap_or(self.rays.range[i]));
        if let Some(t) = t {
            let p = axpy(self.origin, t, d);
            if let Some(n) = f.offset_gradient(p) {
                let dfdt = dot(n, d);
                if dfdt.is_finite() && dfdt.abs() > 1e-9 * norm(d) * norm(n) {
                    let cos = (dfdt / norm(n)).abs();
                    if !gradient {
                        return (t, None, cos);
                    }
                    if let Some(g) = depth_gradient_at(f, p, n, dfdt) {
                        return (t, Some(g), cos);
                    }
                }
            }
        }
        let mut g = [0.0; N_PARAMS];
        g[..3].copy_from_slice(&d);
        (dot(d, sub(f.centre, self.origin)), Some(g), 0.0)
    }

    /// [`Problem::model_with`] for [`ShapeResidual::RayFast`]: Newton's iteration on
    /// F(o + t d) from `guess` (else the measured range) with [`radial_at`]'s fused F and ∇F,
    /// stopped at a step below [`FAST_NEWTON_TOL`], accepted within 5 mm of its start on a
    /// surface entered from outside (as [`ShapedFruit::front_intersection_near`]); the gradient
    /// −(∂F/∂ψ)/(∇F·d) from one more fused evaluation at the hit. When Newton fails, a ray
    /// whose closest approach to the centre lies outside the surface misses it (the closest
    /// approach stands in, as for the reference), and any other falls back to the march of
    /// [`ShapedFruit::front_intersection`].
    fn model_fast(
        &self,
        f: &ShapedFruit,
        i: usize,
        guess: Option<f64>,
        gradient: bool,
    ) -> (f64, Option<[f64; N_PARAMS]>, f64) {
        let d = self.rays.dirs[i];
        let q = sub(f.centre, self.origin);
        let t_ca = dot(q, d);
        let misses =
            || radial_at(f, axpy(self.origin, t_ca, d), false).is_none_or(|c| c.offset > 0.0);
        let miss = || {
            let mut g = [0.0; N_PARAMS];
            g[..3].copy_from_slice(&d);
            (t_ca, Some(g), 0.0)
        };
        // A ray that missed the last iterate (no guess) is tested for a miss first.
        if guess.is_none() && misses() {
            return miss();
        }
        let t0 = guess.unwrap_or(self.rays.range[i]);
        let at_hit = |t: f64| -> Option<(f64, Option<[f64; N_PARAMS]>, f64)> {
            let ev = radial_at(f, axpy(self.origin, t, d), gradient)?;
            let dfdt = dot(ev.grad, d);
            if !(dfdt.is_finite() && dfdt.abs() > 1e-9 * ev.grad_norm) {
                return None;
            }
            let g = gradient.then(|| ev.jac.map(|v| -v / dfdt));
            Some((t, g, dfdt.abs() / ev.grad_norm))
        };
        let mut t = t0;
        let mut converged = None;
        for _ in 0..FAST_NEWTON_STEPS {
            let Some(ev) = radial_at(f, axpy(self.origin, t, d), gradient) else {
                break;
            };
            let slope = dot(ev.grad, d);
            if slope.is_nan() || slope >= 0.0 {
                break;
            }
            let step = ev.offset / slope;
            t -= step;
            if !t.is_finite() || (t - t0).abs() > 5e-3 {
                break;
            }
            if step.abs() < FAST_JACOBIAN_TOL && t > 0.0 {
                // The last step was below 50 µm: t is the hit to about 0.1 µm (quadratic
                // convergence, curvature radii of centimetres), and the gradient at the point
                // before it is the hit's to that step's change of the surface's slope (0.1 %).
                if slope.abs() > 1e-9 * ev.grad_norm {
                    let g = gradient.then(|| ev.jac.map(|v| -v / slope));
                    return (t, g, slope.abs() / ev.grad_norm);
                }
                converged = Some(t);
                break;
            }
        }
        let t = match converged {
            Some(t) if t > 0.0 => Some(t),
            _ => {
                if misses() {
                    None
                } else {
                    // F > 0 where the ray enters the bounding sphere, ≤ 0 at the closest
                    // approach: the front crossing lies between.
                    let rb = f.bounding_radius();
                    let miss2 = (dot(q, q) - t_ca * t_ca).max(0.0);
                    let t_in = t_ca - (rb * rb - miss2).max(0.0).sqrt();
                    bracketed_root(
                        |t| {
                            radial_at(f, axpy(self.origin, t, d), false)
                                .map(|e| (e.offset, dot(e.grad, d)))
                        },
                        t_in,
                        t_ca,
                    )
                    .filter(|&t| t > 0.0)
                }
            }
        };
        t.and_then(at_hit).unwrap_or_else(miss)
    }

    /// The range sd of ray `i` at incidence cosine `cos`: the sensor's σ̂₁·z^γ and the model's
    /// own misfit [`ShapeFitParams::model_sd`] along the normal, seen along the ray.
    fn sd(&self, i: usize, cos: f64) -> f64 {
        let s = self.sigma1 * self.rays.noise[i];
        let m = self.params.model_sd / cos.max(MIN_COS);
        (s * s + m * m).sqrt()
    }

    /// The prior residuals over the unknowns.
    fn prior(&self, f: &ShapedFruit) -> Vec<f64> {
        let mut r = Vec::with_capacity(11);
        if let Some((m, sd)) = self.radius_prior {
            r.push((f.radius - m) / sd);
        }
        let u = tilt_on(self.up, f.axis, self.up_basis);
        r.push(u[0] / self.params.axis_sd);
        r.push(u[1] / self.params.axis_sd);
        for &k in &self.idx {
            if k >= 6 {
                r.push(
                    (f.shape[k - 6] - self.params.shape_mean[k - 6]) / self.params.shape_sd[k - 6],
                );
            }
        }
        r
    }

    /// The cost and each ray's hit (for the next search), counting evaluations.
    fn cost(
        &self,
        f: &ShapedFruit,
        guesses: &[Option<f64>],
        evals: &mut usize,
    ) -> (f64, Vec<Option<f64>>) {
        let p = self.params;
        let mut hits = Vec::with_capacity(guesses.len());
        let mut c = 0.0;
        for (i, &g) in guesses.iter().enumerate() {
            let (t, _, cos) = self.model_with(f, i, g, false);
            let e = (self.rays.range[i] - t) / self.sd(i, cos);
            c += robust(e, p.huber, p.reject).0;
            hits.push((cos > 0.0).then_some(t));
        }
        *evals += guesses.len();
        let pr = self.prior(f);
        (c + 0.5 * pr.iter().map(|v| v * v).sum::<f64>(), hits)
    }

    /// Robust Gauss–Newton from `start`: the fit, its cost and its hits.
    fn fit(
        &self,
        start: &ShapedFruit,
        evals: &mut usize,
    ) -> Option<(ShapedFruit, f64, Vec<Option<f64>>)> {
        let p = self.params;
        let n = self.idx.len();
        let m = self.rays.dirs.len();
        let mut f = *start;
        let (mut c, mut hits) = self.cost(&f, &vec![None; m], evals);
        for _ in 0..p.iterations {
            let mut a = DMatrix::<f64>::zeros(n, n);
            let mut b = DVector::<f64>::zeros(n);
            for (i, &guess) in hits.iter().enumerate() {
                let (t, g, cos) = self.model(&f, i, guess);
                let s = self.sd(i, cos);
                let e = (self.rays.range[i] - t) / s;
                let w = robust(e, p.huber, p.reject).1 / (s * s);
                if w == 0.0 {
                    continue;
                }
                let r = self.rays.range[i] - t;
                for (ii, &ki) in self.idx.iter().enumerate() {
                    b[ii] += w * r * g[ki];
                    for (jj, &kj) in self.idx.iter().enumerate().take(ii + 1) {
                        a[(ii, jj)] += w * g[ki] * g[kj];
                    }
                }
            }
            *evals += m;
            for ii in 0..n {
                for jj in 0..ii {
                    a[(jj, ii)] = a[(ii, jj)];
                }
            }
            // The priors' residuals and their Jacobian (central differences over the unknowns).
            let r0 = self.prior(&f);
            let jac = central_jacobian(&f, &self.idx, r0.len(), |g| self.prior(g));
            a += jac.transpose() * &jac;
            b -= jac.transpose() * DVector::from_vec(r0);
            let Some(chol) = a.cholesky() else {
                break;
            };
            let step = chol.solve(&b);
            let Some((trial, ct, th)) = halving_step(&f, &self.idx, step.as_slice(), 8, c, |g| {
                self.cost(g, &hits, evals)
            }) else {
                break;
            };
            let gain = c - ct;
            (f, c, hits) = (trial, ct, th);
            if gain < 1e-4 {
                break;
            }
        }
        (f.centre.iter().all(|v| v.is_finite()) && f.radius.is_finite() && c.is_finite())
            .then_some((f, c, hits))
    }

    /// σ̂₁ from the normalised residuals of `f` (MAD) on the rays within 45° of the normal,
    /// where the model's misfit counts least.
    fn sigma_of(&self, f: &ShapedFruit, hits: &[Option<f64>]) -> Option<f64> {
        let res: Vec<f64> = hits
            .iter()
            .enumerate()
            .filter_map(|(i, &g)| {
                let (t, _, cos) = self.model_with(f, i, g, false);
                (cos > 0.7).then(|| (self.rays.range[i] - t) / self.rays.noise[i])
            })
            .collect();
        mad_sigma(res)
    }
}

/// The root of `g` (value and derivative at t) in [`lo`, `hi`] with g(lo) > 0 ≥ g(hi): Newton's
/// step when it stays inside the bracket, bisection otherwise, to [`FAST_NEWTON_TOL`] (at most
/// 60 steps). `None` when `g` is undefined at a step or the bracket does not hold.
fn bracketed_root(g: impl Fn(f64) -> Option<(f64, f64)>, lo: f64, hi: f64) -> Option<f64> {
    let (mut a, mut b) = (lo, hi);
    if !(g(a)?.0 > 0.0 && g(b)?.0 <= 0.0) {
        return None;
    }
    let mut t = 0.5 * (a + b);
    for _ in 0..60 {
        let (v, slope) = g(t)?;
        if v > 0.0 {
            a = t;
        } else {
            b = t;
        }
        let newton = t - v / slope;
        let next = if newton.is_finite() && newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        if (next - t).abs() < FAST_NEWTON_TOL || b - a < FAST_NEWTON_TOL {
            return Some(next);
        }
        t = next;
    }
    Some(t)
}

/// The closed-form residual of [`ShapeResidual::Radial`] at a point: F(p) = ‖p − c‖ − R(θ, φ),
/// ‖∇F‖, and (when asked) ∂F/∂ψ over the 13 parameters.
#[derive(Debug, Clone, Copy)]
struct RadialEval {
    /// F(p) (m; positive outside).
    offset: f64,
    /// ∇F at p.
    grad: V3,
    /// ‖∇F‖.
    grad_norm: f64,
    /// ∂F/∂ψ (zero when not asked for).
    jac: [f64; N_PARAMS],
}

/// F, ∇F and ∂F/∂ψ of `f` at `p` in one pass (module documentation of [`super::shape_bound`]:
/// ∂F/∂c = −∇F, ∂F/∂r = −R/r, ∂F/∂α = −(e₁ × q)·∇F, ∂F/∂β = −(e₂ × q)·∇F, ∂F/∂shape =
/// −∂R/∂shape, here analytic). θ's sine and cosine come from the point's coordinates in the
/// fruit's frame and sin 5φ, cos 5φ from (x + iy)⁵, so one atan2 and two exponentials per
/// point. `None` on the axis or at the centre (as [`ShapedFruit::offset_gradient`]).
fn radial_at(f: &ShapedFruit, p: V3, jacobian: bool) -> Option<RadialEval> {
    use std::f64::consts::PI;
    let local = f.local(p)?;
    let super::shape_bound::LocalPoint {
        q,
        e2,
        x,
        y,
        z,
        rho,
        d,
        ..
    } = local;
    let (sn, cs) = (rho / d, z / d);
    let theta = rho.atan2(z);
    let (c1, s1) = (x / rho, y / rho);
    let (c2, s2) = (c1 * c1 - s1 * s1, 2.0 * c1 * s1);
    let (c4, s4) = (c2 * c2 - s2 * s2, 2.0 * c2 * s2);
    let (c5, s5) = (c4 * c1 - s4 * s1, s4 * c1 + c4 * s1);
    let r = f.radius;
    let sh = &f.shape;
    let f2 = sh[0] * sh[0];
    let qq = sn * sn + cs * cs / f2;
    let qs = qq.sqrt();
    let ell = r / qs;
    let cav = (-(theta / sh[2]).powi(2)).exp();
    let u = PI - theta;
    let cw = super::shape_bound::CALYX_WIDTH;
    let calyx = (-(u / cw).powi(2)).exp();
    let ribs = sh[4] * s5 + sh[5] * c5;
    let big_r =
        ell - sh[1] * r * cav - sh[3] * r * calyx + r * sn * sn * ribs + sh[6] * r * cs * sn;
    let d_ell = -r * sn * cs * (1.0 - 1.0 / f2) / (qq * qs);
    let d_cav = sh[1] * r * cav * (-2.0 * theta / (sh[2] * sh[2]));
    let d_calyx = sh[3] * r * calyx * (2.0 * u / (cw * cw));
    let r_theta =
        d_ell - d_cav - d_calyx + r * 2.0 * sn * cs * ribs + sh[6] * r * (cs * cs - sn * sn);
    let r_phi = r * sn * sn * 5.0 * (sh[4] * c5 - sh[5] * s5);
    let (grad_theta, grad_phi) = local.angle_gradients(f);
    let n = sub(
        sub(scale(q, 1.0 / d), scale(grad_theta, r_theta)),
        scale(grad_phi, r_phi),
    );
    let grad_norm = norm(n);
    let offset = d - big_r;
    if !(offset.is_finite() && grad_norm.is_finite() && grad_norm > 0.0) {
        return None;
    }
    let mut jac = [0.0; N_PARAMS];
    if jacobian {
        for k in 0..3 {
            jac[k] = -n[k];
        }
        jac[3] = -big_r / r;
        jac[4] = -dot(cross(f.e1, q), n);
        jac[5] = -dot(cross(e2, q), n);
        jac[6] = -r * cs * cs / (sh[0] * f2 * qq * qs);
        jac[7] = r * cav;
        jac[8] = sh[1] * r * cav * 2.0 * theta * theta / sh[2].powi(3);
        jac[9] = r * calyx;
        jac[10] = -r * sn * sn * s5;
        jac[11] = -r * sn * sn * c5;
        jac[12] = -r * cs * sn;
        if !jac.iter().all(|v| v.is_finite()) {
            return None;
        }
    }
    Some(RadialEval {
        offset,
        grad: n,
        grad_norm,
        jac,
    })
}

/// The normal equations of one linearisation of the [`ShapeResidual::Radial`] cost.
struct Normal {
    /// JᵀWJ over the unknowns (lower triangle filled, then mirrored).
    a: DMatrix<f64>,
    /// −JᵀWe.
    b: DVector<f64>,
}

impl Problem<'_> {
    /// The normalised radial residual of point `i` under `f`: F/(‖∇F‖ s), s the range noise
    /// seen along the normal (√((σ̂₁ z^γ cos)² + model_sd²), cos the incidence at p), with its
    /// Jacobian over all 13 parameters (per unit of s, s held fixed) when asked for, and cos.
    fn radial_residual(
        &self,
        f: &ShapedFruit,
        i: usize,
        jacobian: bool,
    ) -> Option<(f64, [f64; N_PARAMS], f64)> {
        let ev = radial_at(f, self.rays.points[i], jacobian)?;
        let cos = (dot(ev.grad, self.rays.dirs[i]) / ev.grad_norm).abs();
        let sensor = self.sigma1 * self.rays.noise[i] * cos;
        let m = self.params.model_sd;
        let s = (sensor * sensor + m * m).sqrt();
        let k = 1.0 / (ev.grad_norm * s);
        let mut j = ev.jac;
        if jacobian {
            for v in j.iter_mut() {
                *v *= k;
            }
        }
        Some((ev.offset * k, j, cos))
    }

    /// The normalised residual of ray `i` under `f` by [`ShapeResidual::RayFast`] (the hit
    /// searched from `guess`) or [`ShapeResidual::Radial`], its Jacobian over the 13 parameters
    /// when asked for, and the hit's ray parameter (for the next search; `None` on a miss).
    fn residual_fast(
        &self,
        f: &ShapedFruit,
        i: usize,
        guess: Option<f64>,
        jacobian: bool,
    ) -> Option<(f64, [f64; N_PARAMS], Option<f64>)> {
        if self.params.residual == ShapeResidual::Radial {
            return self
                .radial_residual(f, i, jacobian)
                .map(|(e, j, _)| (e, j, None));
        }
        let (t, g, cos) = self.model_fast(f, i, guess, jacobian);
        let s = self.sd(i, cos);
        let mut j = [0.0; N_PARAMS];
        if let Some(g) = g {
            for (jk, gk) in j.iter_mut().zip(g) {
                *jk = -gk / s;
            }
        }
        Some(((self.rays.range[i] - t) / s, j, (cos > 0.0).then_some(t)))
    }

    /// The cost of `f` (data and priors) by the fast residuals ([`Problem::residual_fast`]),
    /// each ray's hit, and, when `normal` is set, the normal equations at `f` (IRLS weights at
    /// `f`) in the same pass, counting evaluations. Rays without a residual (on the axis) are
    /// left out.
    fn cost_fast(
        &self,
        f: &ShapedFruit,
        guesses: &[Option<f64>],
        normal: bool,
        evals: &mut usize,
    ) -> (f64, Vec<Option<f64>>, Option<Normal>) {
        let p = self.params;
        let n = self.idx.len();
        let mut a = [[0.0; N_PARAMS]; N_PARAMS];
        let mut b = [0.0; N_PARAMS];
        let mut c = 0.0;
        let mut jv = [0.0; N_PARAMS];
        let mut hits = Vec::with_capacity(guesses.len());
        for (i, &guess) in guesses.iter().enumerate() {
            let Some((e, j, hit)) = self.residual_fast(f, i, guess, normal) else {
                hits.push(None);
                continue;
            };
            hits.push(hit);
            let (rho, w) = robust(e, p.huber, p.reject);
            c += rho;
            if normal && w > 0.0 {
                for (ii, &ki) in self.idx.iter().enumerate() {
                    jv[ii] = j[ki];
                }
                for ii in 0..n {
                    let wj = w * jv[ii];
                    b[ii] -= wj * e;
                    let row = &mut a[ii];
                    for jj in 0..=ii {
                        row[jj] += wj * jv[jj];
                    }
                }
            }
        }
        *evals += guesses.len();
        let pr = self.prior(f);
        let c = c + 0.5 * pr.iter().map(|v| v * v).sum::<f64>();
        if !normal {
            return (c, hits, None);
        }
        let am = DMatrix::from_fn(n, n, |ii, jj| a[ii.max(jj)][ii.min(jj)]);
        let bm = DVector::from_column_slice(&b[..n]);
        let (ja, jb) = self.prior_normal(f, &pr);
        (
            c,
            hits,
            Some(Normal {
                a: am + ja,
                b: bm + jb,
            }),
        )
    }

    /// The priors' part of the normal equations at `f` (residuals `r0`): JₚᵀJₚ and −Jₚᵀrₚ, the
    /// Jacobian by central differences over the unknowns.
    fn prior_normal(&self, f: &ShapedFruit, r0: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
        let jac = central_jacobian(f, &self.idx, r0.len(), |g| self.prior(g));
        let jt = jac.transpose();
        (&jt * &jac, -(jt * DVector::from_column_slice(r0)))
    }

    /// Robust Gauss–Newton by the fast residuals from `start` (the step halved until the cost
    /// does not rise; each accepted trial's linearisation, computed with its cost, is the next
    /// step's): the fit and its cost.
    fn fit_fast(&self, start: &ShapedFruit, evals: &mut usize) -> Option<(ShapedFruit, f64)> {
        let mut f = *start;
        let m = self.rays.dirs.len();
        let first: Vec<Option<f64>> = self.rays.range.iter().map(|&z| Some(z)).collect();
        let (mut c, mut hits, mut normal) = self.cost_fast(&f, &first, true, evals);
        debug_assert_eq!(first.len(), m);
        for _ in 0..self.params.iterations {
            let Some(nq) = normal.take() else {
                break;
            };
            let Some(chol) = nq.a.cholesky() else {
                break;
            };
            let step = chol.solve(&nq.b);
            let Some((trial, ct, (th, nt))) =
                halving_step(&f, &self.idx, step.as_slice(), 8, c, |g| {
                    let (ct, th, nt) = self.cost_fast(g, &hits, true, evals);
                    (ct, (th, nt))
                })
            else {
                break;
            };
            let gain = c - ct;
            (f, c, hits, normal) = (trial, ct, th, nt);
            if gain < 1e-4 {
                break;
            }
        }
        (f.centre.iter().all(|v| v.is_finite()) && f.radius.is_finite() && c.is_finite())
            .then_some((f, c))
    }

    /// σ̂₁ from the radial residuals of `f` (MAD of the first-order range residuals over z^γ)
    /// on the points within 45° of the normal, as [`Problem::sigma_of`].
    fn sigma_radial(&self, f: &ShapedFruit) -> Option<f64> {
        let res: Vec<f64> = (0..self.rays.points.len())
            .filter_map(|i| {
                let ev = radial_at(f, self.rays.points[i], false)?;
                let cos = (dot(ev.grad, self.rays.dirs[i]) / ev.grad_norm).abs();
                (cos > 0.7).then(|| ev.offset / (ev.grad_norm * cos) / self.rays.noise[i])
            })
            .collect();
        mad_sigma(res)
    }

    /// One start's fit by the configured residual: the fit and its cost.
    fn fit_any(&self, start: &ShapedFruit, evals: &mut usize) -> Option<(ShapedFruit, f64)> {
        match self.params.residual {
            ShapeResidual::Ray => self.fit(start, evals).map(|(f, c, _)| (f, c)),
            ShapeResidual::RayFast | ShapeResidual::Radial => self.fit_fast(start, evals),
        }
    }
}

/// ∂t/∂ψ of the front hit `p` of a ray with the surface `f`, `n` = ∇F at `p` and `dfdt` =
/// ∇F·d (module documentation of [`super::shape_bound`]: implicit differentiation), the
/// derivatives of R in the seven shape parameters analytic. `None` when not finite.
fn depth_gradient_at(f: &ShapedFruit, p: V3, n: V3, dfdt: f64) -> Option<[f64; N_PARAMS]> {
    let q = sub(p, f.centre);
    let e2 = f.e2();
    let theta = norm(cross(q, f.axis)).atan2(dot(q, f.axis));
    let phi = dot(q, e2).atan2(dot(q, f.e1));
    let r = f.radius;
    let sh = &f.shape;
    let (sn, cs) = theta.sin_cos();
    let qq = sn * sn + cs * cs / (sh[0] * sh[0]);
    let cav = (-(theta / sh[2]).powi(2)).exp();
    let calyx = (-((std::f64::consts::PI - theta) / super::shape_bound::CALYX_WIDTH).powi(2)).exp();
    let (s5, c5) = (5.0 * phi).sin_cos();
    let d_shape = [
        r * cs * cs / (sh[0].powi(3) * qq * qq.sqrt()),
        -r * cav,
        -sh[1] * r * cav * 2.0 * theta * theta / sh[2].powi(3),
        -r * calyx,
        r * sn * sn * s5,
        r * sn * sn * c5,
        r * cs * sn,
    ];
    let mut g = [0.0; N_PARAMS];
    for k in 0..3 {
        g[k] = n[k] / dfdt;
    }
    g[3] = f.radius_at(theta, phi) / r / dfdt;
    g[4] = dot(cross(f.e1, q), n) / dfdt;
    g[5] = dot(cross(e2, q), n) / dfdt;
    for k in 0..7 {
        g[6 + k] = d_shape[k] / dfdt;
    }
    g.iter().all(|v| v.is_finite()).then_some(g)
}

/// The axis `a` turned to the hemisphere of `up` (a stalk axis points roughly up).
fn towards(a: V3, up: V3) -> V3 {
    if dot(a, up) < 0.0 { scale(a, -1.0) } else { a }
}

/// The start axes: up, the cones about it, then `extra` (turned towards up).
fn start_axes(up: V3, params: &ShapeFitParams, extra: &[V3]) -> Vec<V3> {
    let (b1, b2) = perp_basis(up);
    let mut axes = if params.up_start {
        vec![up]
    } else {
        Vec::new()
    };
    for &tilt in params.cone_tilts.iter().filter(|t| **t > 0.0) {
        for k in 0..params.cone_azimuths {
            let phi = std::f64::consts::TAU * k as f64 / params.cone_azimuths as f64;
            let side = add(scale(b1, phi.cos()), scale(b2, phi.sin()));
            axes.push(normalize(add(
                scale(up, tilt.cos()),
                scale(side, tilt.sin()),
            )));
        }
    }
    for &e in extra {
        let n = norm(e);
        if n.is_finite() && n > 0.0 {
            axes.push(towards(scale(e, 1.0 / n), up));
        }
    }
    axes
}

/// The generator-shaped fruit fitted to `points` seen from `origin` (module documentation):
/// the axis searched from several starts about the unit vector `up` (and `extra_axes`), the
/// centre and radius started at `start`, an optional Gaussian `radius_prior` (mean, sd; m).
/// `Ok(None)` when no start converges or the best fit's centre leaves the start by more than
/// [`ShapeFitParams::max_shift`] of its radius. Errors: invalid settings, a start that is not
/// finite and positive, an `up` that is not a finite non-zero vector, fewer than 10 points.
pub fn fit_shape_search(
    origin: V3,
    points: &[V3],
    start: &Sphere,
    up: V3,
    extra_axes: &[V3],
    radius_prior: Option<(f64, f64)>,
    params: &ShapeFitParams,
) -> Result<Option<ShapeFit>> {
    params.validate()?;
    if !(start.center.iter().all(|v| v.is_finite())
        && start.radius.is_finite()
        && start.radius > 0.0)
    {
        return Err(Error::InvalidInput(format!("shape fit start {start:?}")));
    }
    let nu = norm(up);
    if !(nu.is_finite() && nu > 0.0) {
        return Err(Error::InvalidInput(format!("shape fit up {up:?}")));
    }
    if let Some((m, sd)) = radius_prior
        && !(m.is_finite() && m > 0.0 && sd.is_finite() && sd > 0.0)
    {
        return Err(Error::InvalidParameter(format!(
            "shape fit radius prior ({m}, {sd})"
        )));
    }
    let up = scale(up, 1.0 / nu);
    let all = Rays::of(origin, points, 1, params.depth_exponent);
    if all.dirs.len() < 10 {
        return Err(Error::InvalidInput(format!(
            "shape fit needs 10 points, got {}",
            all.dirs.len()
        )));
    }
    let stride = all.dirs.len().div_ceil(params.max_points);
    let search = Rays::of(origin, points, stride, params.depth_exponent);
    let mut problem = Problem {
        origin,
        rays: &search,
        sigma1: 1.0,
        up,
        up_basis: perp_basis(up),
        radius_prior,
        params,
        idx: params.free.indices(),
    };
    let mut evals = 0;
    // σ̂₁ from the start sphere's normalised range residuals.
    let sphere_res: Vec<f64> = (0..search.dirs.len())
        .filter_map(|i| {
            super::bound::front_intersection(origin, search.dirs[i], start)
                .map(|t| (search.range[i] - t) / search.noise[i])
        })
        .collect();
    let Some(s0) = mad_sigma(sphere_res) else {
        return Ok(None);
    };
    problem.sigma1 = s0;
    let mut best: Option<(ShapedFruit, f64, usize)> = None;
    let mut modes: Vec<(ShapedFruit, f64)> = Vec::new();
    for (k, axis) in start_axes(up, params, extra_axes).into_iter().enumerate() {
        let f0 = ShapedFruit {
            centre: start.center,
            radius: start.radius,
            axis,
            e1: perp_basis(axis).0,
            shape: params.shape_mean,
        };
        if let Some((f, c)) = problem.fit_any(&f0, &mut evals) {
            modes.push((f, c));
            if best.is_none_or(|b| c < b.1) {
                best = Some((f, c, k));
            }
        }
    }
    let Some((f, best_cost, start_k)) = best else {
        return Ok(None);
    };
    // The posterior-weighted mean's offset from the best mode (centre, radius).
    let mut offset = ([0.0; 3], 0.0);
    if params.mode_average {
        let (mut sw, mut sc, mut sr) = (0.0, [0.0; 3], 0.0);
        for (m, c) in &modes {
            let w = (-(stride as f64) * (c - best_cost)).exp();
            sw += w;
            sc = axpy(sc, w, sub(m.centre, f.centre));
            sr += w * (m.radius - f.radius);
        }
        if sw > 0.0 {
            offset = (scale(sc, 1.0 / sw), sr / sw);
        }
    }
    // Polish on all the points at the σ̂ of the best fit's residuals.
    let polish_rays;
    let (mut f, c) = if params.polish_points > 0 {
        problem.rays = if params.polish_points >= all.dirs.len() {
            &all
        } else {
            let k = all.dirs.len().div_ceil(params.polish_points);
            polish_rays = Rays::of(origin, points, k, params.depth_exponent);
            &polish_rays
        };
        let sigma = match params.residual {
            ShapeResidual::Ray | ShapeResidual::RayFast => {
                let hits0: Vec<Option<f64>> = match params.residual {
                    ShapeResidual::Ray => vec![None; problem.rays.dirs.len()],
                    _ => problem.rays.range.iter().map(|&z| Some(z)).collect(),
                };
                let (_, hits) = problem.cost(&f, &hits0, &mut evals);
                problem.sigma_of(&f, &hits)
            }
            ShapeResidual::Radial => problem.sigma_radial(&f),
        };
        if let Some(s) = sigma {
            problem.sigma1 = s;
        }
        let Some(fc) = problem.fit_any(&f, &mut evals) else {
            return Ok(None);
        };
        fc
    } else {
        (f, best_cost)
    };
    f.centre = add(f.centre, offset.0);
    f.radius += offset.1;
    if norm(sub(f.centre, start.center)) > params.max_shift * start.radius {
        return Ok(None);
    }
    Ok(Some(ShapeFit {
        fruit: f,
        cost: c,
        sigma_at_1m: problem.sigma1,
        start: start_k,
        search_points: search.dirs.len(),
        points: all.dirs.len(),
        evaluations: evals,
    }))
}

/// What [`refit_located`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShapeFitReport {
    /// Fruits refitted (their sphere replaced by the shape fit's centre and nominal radius).
    pub refitted: usize,
    /// Fruits left as they were (too few points, no convergence, or a centre that moved too far).
    pub kept: usize,
    /// Points over all the fits.
    pub points: usize,
    /// Ray evaluations over all the fits.
    pub evaluations: usize,
}

/// Refits every fruit of `located` on its inliers (`positions`, seen from `viewpoint`) with
/// [`fit_shape_search`] (gravity's `up`, an optional `radius_prior`), replacing its sphere by
/// the fit's centre and nominal radius; a fruit whose fit returns nothing, or that has fewer
/// than 10 inliers, keeps its sphere. The inliers, visible fraction and blocked flag are left
/// as they were. Errors: invalid settings, `up` or prior (as [`fit_shape_search`]).
pub fn refit_located(
    positions: &[V3],
    viewpoint: V3,
    located: &mut [super::LocatedFruit],
    up: V3,
    radius_prior: Option<(f64, f64)>,
    params: &ShapeFitParams,
) -> Result<ShapeFitReport> {
    params.validate()?;
    let fits: Vec<Result<Option<ShapeFit>>> = located
        .par_iter()
        .map(|fruit| {
            let pts: Vec<V3> = fruit
                .inliers
                .iter()
                .filter_map(|&i| positions.get(i).copied())
                .collect();
            if pts.len() < 10 || fruit.visible_fraction >= params.below_visible {
                return Ok(None);
            }
            fit_shape_search(
                viewpoint,
                &pts,
                &fruit.sphere,
                up,
                &[],
                radius_prior,
                params,
            )
        })
        .collect();
    let mut report = ShapeFitReport::default();
    for (fruit, fit) in located.iter_mut().zip(fits) {
        match fit? {
            Some(fit) => {
                fruit.sphere = fit.sphere();
                report.refitted += 1;
                report.points += fit.points;
                report.evaluations += fit.evaluations;
            }
            None => report.kept += 1,
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fruit::shape_bound::stepped;
    use crate::synth::apple::Apple;
    use crate::synth::kinect::CameraPose;
    use crate::synth::vecmath::gauss;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A seeded generator apple (sensor frame = world frame) at 1.2 m, its axis tilted from up
    /// (−y, the camera convention) by `tilt_deg` towards +x, seen on a pixel grid of 1.5 mrad
    /// with Kinect noise σ = 1.5 mm·z²; returns the truth and the noisy points.
    fn view(seed: u64, tilt_deg: f64, keep: impl Fn(V3) -> bool) -> (ShapedFruit, Vec<V3>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let t = tilt_deg.to_radians();
        let axis = [t.sin(), -t.cos(), 0.0];
        let a = Apple::random(&mut rng, [0.02, -0.01, 1.2], 0.085, axis, [1.0, 0.0, 0.0]);
        let pose = CameraPose {
            position: [0.0; 3],
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        };
        let f = ShapedFruit::in_sensor_frame(&a, &pose);
        let mut pts = Vec::new();
        let step = 0.0015;
        for i in -40..=40 {
            for j in -40..=40 {
                let d = normalize([
                    0.02 / 1.2 + i as f64 * step,
                    -0.01 / 1.2 + j as f64 * step,
                    1.0,
                ]);
                let Some(t) = f.front_intersection([0.0; 3], d) else {
                    continue;
                };
                let p = scale(d, t + 0.0015 * t * t * gauss(&mut rng));
                if keep(p) {
                    pts.push(p);
                }
            }
        }
        (f, pts)
    }

    /// The problem of a view's rays under `f` (σ̂₁ 1.5 mm, no radius prior), `params` given.
    fn problem_of<'a>(rays: &'a Rays, params: &'a ShapeFitParams) -> Problem<'a> {
        let up = [0.0, -1.0, 0.0];
        Problem {
            origin: [0.0; 3],
            rays,
            sigma1: 1.5e-3,
            up,
            up_basis: perp_basis(up),
            radius_prior: None,
            params,
            idx: (0..N_PARAMS).collect(),
        }
    }

    #[test]
    fn fast_ray_residual_is_the_reference_one() {
        // The measured points of one apple against a surface moved off it (centre 1.5 mm, axis
        // turned, radius and shape changed), the rays' guesses the measured ranges.
        let (truth, pts) = view(7, 30.0, |_| true);
        let mut f = truth.rotated(0.1, -0.05);
        f.centre = add(f.centre, [0.001, -0.0005, 0.001]);
        f.radius += 0.001;
        f.shape[1] -= 0.03;
        let rays = Rays::of([0.0; 3], &pts, 1, 2.0);
        let reference = ShapeFitParams::default();
        let fast = ShapeFitParams {
            residual: ShapeResidual::RayFast,
            ..reference
        };
        let (pr, pf) = (problem_of(&rays, &reference), problem_of(&rays, &fast));
        let (mut hits, mut misses, mut differ) = (0, 0, 0);
        for i in 0..rays.dirs.len() {
            let guess = Some(rays.range[i]);
            let (tr, gr, cr) = pr.model_with(&f, i, guess, true);
            let (tf, gf, cf) = pf.model_with(&f, i, guess, true);
            if (cr > 0.0) != (cf > 0.0) {
                differ += 1;
                continue;
            }
            if cr == 0.0 {
                misses += 1;
                continue;
            }
            hits += 1;
            assert!((tr - tf).abs() < 1e-6, "ray {i}: t {tr} vs {tf}");
            assert!(
                (cr - cf).abs() < 1e-2 * cr.max(0.1),
                "ray {i}: cos {cr} vs {cf}"
            );
            let (gr, gf) = (gr.expect("gradient"), gf.expect("gradient"));
            let scale_g = gr.iter().map(|v| v.abs()).fold(0.0, f64::max);
            for k in 0..N_PARAMS {
                assert!(
                    (gr[k] - gf[k]).abs() < 2e-2 * scale_g,
                    "ray {i} parameter {k}: {} vs {}",
                    gr[k],
                    gf[k]
                );
            }
        }
        eprintln!("{hits} hits, {misses} misses, {differ} differ");
        assert!(hits > 1000 && misses > 0, "{hits} hits, {misses} misses");
        assert!(differ * 200 < hits, "{differ} rays told apart differently");
    }

    #[test]
    fn fast_variants_find_the_tilted_axis_for_less() {
        // As finds_a_tilted_axis_and_beats_the_sphere_start, by the fast residual at the
        // reference settings and at a cheaper setting: at least as far below the sphere.
        let cheap = ShapeFitParams {
            residual: ShapeResidual::RayFast,
            max_points: 64,
            cone_azimuths: 3,
            ..Default::default()
        };
        let full = ShapeFitParams {
            residual: ShapeResidual::RayFast,
            ..Default::default()
        };
        for params in [full, cheap] {
            let (mut sphere_err, mut shape_err, mut evals, mut ref_evals) = (0.0, 0.0, 0, 0);
            for seed in 0..6 {
                let (truth, pts) = view(seed, 35.0, |_| true);
                let idx: Vec<usize> = (0..pts.len()).collect();
                let start = crate::fruit::sphere::fit_algebraic(&pts, &idx).expect("sphere");
                let up = [0.0, -1.0, 0.0];
                let fit = fit_shape_search([0.0; 3], &pts, &start, up, &[], None, &params)
                    .expect("valid input")
                    .expect("converges");
                let reference = ShapeFitParams::default();
                let r = fit_shape_search([0.0; 3], &pts, &start, up, &[], None, &reference)
                    .expect("valid input")
                    .expect("converges");
                sphere_err += norm(sub(start.center, truth.centre));
                shape_err += norm(sub(fit.fruit.centre, truth.centre));
                evals += fit.evaluations;
                ref_evals += r.evaluations;
            }
            eprintln!(
                "{:?} {}: sphere {:.2} mm, shape fit {:.2} mm, {evals} evaluations (reference {ref_evals})",
                params.residual,
                params.max_points,
                sphere_err / 6.0 * 1e3,
                shape_err / 6.0 * 1e3
            );
            assert!(shape_err < 0.5 * sphere_err, "{shape_err} vs {sphere_err}");
            assert!(
                evals <= ref_evals + ref_evals / 10,
                "{evals} vs {ref_evals}"
            );
        }
    }

    #[test]
    fn finds_a_tilted_axis_and_beats_the_sphere_start() {
        // Axis 35° from up: the up start alone lands on a worse optimum; the search finds it.
        let mut sphere_err = 0.0;
        let mut shape_err = 0.0;
        for seed in 0..6 {
            let (truth, pts) = view(seed, 35.0, |_| true);
            let idx: Vec<usize> = (0..pts.len()).collect();
            let start = crate::fruit::sphere::fit_algebraic(&pts, &idx).expect("sphere");
            let fit = fit_shape_search(
                [0.0; 3],
                &pts,
                &start,
                [0.0, -1.0, 0.0],
                &[],
                None,
                &ShapeFitParams::default(),
            )
            .expect("valid input")
            .expect("converges");
            sphere_err += norm(sub(start.center, truth.centre));
            shape_err += norm(sub(fit.fruit.centre, truth.centre));
            let angle = dot(fit.fruit.axis, truth.axis)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            assert!(angle < 20.0, "seed {seed}: axis {angle:.1}° off");
        }
        eprintln!(
            "mean centre error: sphere {:.2} mm, shape fit {:.2} mm",
            sphere_err / 6.0 * 1e3,
            shape_err / 6.0 * 1e3
        );
        assert!(shape_err < 0.5 * sphere_err, "{shape_err} vs {sphere_err}");
    }

    #[test]
    fn refit_located_moves_fruits_towards_the_truth() {
        let mut positions = Vec::new();
        let mut located = Vec::new();
        let mut truths = Vec::new();
        for seed in 10..13 {
            let (truth, pts) = view(seed, 30.0, |_| true);
            let idx: Vec<usize> = (positions.len()..positions.len() + pts.len()).collect();
            let start =
                crate::fruit::sphere::fit_algebraic(&pts, &(0..pts.len()).collect::<Vec<_>>())
                    .expect("sphere");
            positions.extend(pts);
            located.push(crate::fruit::LocatedFruit {
                sphere: start,
                inliers: idx,
                rms: 0.0,
                visible_fraction: 1.0,
                blocked: false,
                clusters: vec![0],
            });
            truths.push(truth);
        }
        // A fruit with too few inliers keeps its sphere.
        let tiny = crate::fruit::LocatedFruit {
            inliers: vec![0, 1, 2],
            ..located[0].clone()
        };
        located.push(tiny.clone());
        let before: Vec<f64> = located
            .iter()
            .zip(&truths)
            .map(|(f, t)| norm(sub(f.sphere.center, t.centre)))
            .collect();
        let report = refit_located(
            &positions,
            [0.0; 3],
            &mut located,
            [0.0, -1.0, 0.0],
            None,
            &ShapeFitParams::default(),
        )
        .expect("valid input");
        assert_eq!((report.refitted, report.kept), (3, 1));
        assert!(report.evaluations > report.points);
        assert_eq!(located[3], tiny);
        let after: Vec<f64> = located
            .iter()
            .zip(&truths)
            .map(|(f, t)| norm(sub(f.sphere.center, t.centre)))
            .collect();
        let (b, a): (f64, f64) = (before.iter().sum(), after.iter().sum());
        assert!(a < 0.6 * b, "centre errors {before:?} → {after:?}");
    }

    #[test]
    fn radial_jacobian_matches_differences_of_the_offset() {
        let (f, pts) = view(5, 40.0, |_| true);
        let idx: Vec<usize> = (0..N_PARAMS).collect();
        let mut checked = 0;
        for p in pts.iter().step_by(11) {
            // Points off the surface too (the measured points are).
            for off in [-0.004, 0.0, 0.003] {
                let p = axpy(*p, off, normalize(*p));
                let Some(ev) = radial_at(&f, p, true) else {
                    continue;
                };
                assert!((ev.offset - f.surface_offset(p)).abs() < 1e-12);
                let n = f.offset_gradient(p).expect("gradient");
                assert!(norm(sub(n, ev.grad)) < 1e-9 * norm(n));
                for k in 0..N_PARAMS {
                    let h = if k < 4 { 1e-7 } else { 1e-6 };
                    let mut e = [0.0; N_PARAMS];
                    e[k] = h;
                    let fp = stepped(&f, &idx, &e).surface_offset(p);
                    e[k] = -h;
                    let fm = stepped(&f, &idx, &e).surface_offset(p);
                    let want = (fp - fm) / (2.0 * h);
                    assert!(
                        (ev.jac[k] - want).abs() <= 1e-5 * (1.0 + want.abs()),
                        "parameter {k}: {} vs {want}",
                        ev.jac[k]
                    );
                }
                checked += 1;
            }
        }
        assert!(checked > 100, "{checked} points checked");
    }

    #[test]
    fn analytic_gradient_matches_the_bounds() {
        let (f, pts) = view(3, 40.0, |_| true);
        let mut checked = 0;
        for p in pts.iter().step_by(7) {
            let d = normalize(*p);
            let Some(t) = f.front_intersection([0.0; 3], d) else {
                continue;
            };
            let hit = scale(d, t);
            let (Some(want), Some(n)) = (f.depth_gradient([0.0; 3], d, t), f.offset_gradient(hit))
            else {
                continue;
            };
            let got = depth_gradient_at(&f, hit, n, dot(n, d)).expect("finite");
            for k in 0..N_PARAMS {
                assert!(
                    (got[k] - want[k]).abs() <= 1e-6 * (1.0 + want[k].abs()),
                    "parameter {k}: {} vs {}",
                    got[k],
                    want[k]
                );
            }
            checked += 1;
        }
        assert!(checked > 100, "{checked} rays checked");
    }

    #[test]
    fn rejects_bad_input() {
        let s = Sphere {
            center: [0.0, 0.0, 1.0],
            radius: 0.04,
        };
        let p = ShapeFitParams::default();
        let pts = vec![[0.0, 0.0, 0.96]; 5];
        assert!(fit_shape_search([0.0; 3], &pts, &s, [0.0, -1.0, 0.0], &[], None, &p).is_err());
        let (_, pts) = view(1, 0.0, |_| true);
        assert!(fit_shape_search([0.0; 3], &pts, &s, [0.0; 3], &[], None, &p).is_err());
        let bad = Sphere { radius: -1.0, ..s };
        assert!(fit_shape_search([0.0; 3], &pts, &bad, [0.0, -1.0, 0.0], &[], None, &p).is_err());
        let bad_p = ShapeFitParams { axis_sd: 0.0, ..p };
        assert!(fit_shape_search([0.0; 3], &pts, &s, [0.0, -1.0, 0.0], &[], None, &bad_p).is_err());
    }
}
