//! Shape evidence of a fitted sphere (issue 7 item 5): is the surface it was fitted to doubly
//! curved like an apple, or curved in one direction only like a branch, the trunk or a post?
//!
//! On the fruits experiment most false positives of `pomona fruits --model` are spheres fitted
//! to points of a branch or the trunk that the classifier labelled apple: a sphere of an apple's
//! radius laid against a cylinder of similar radius holds the band of the cylinder within τ of
//! it, 100–300 points, and neither its colour nor its inlier count tells it from an apple. Its
//! surface does: along the cylinder's axis it is straight. [`shape_evidence`] fits a quadratic
//! height field to the inliers in their own tangent frame (the two larger principal axes of
//! their positions, the height along the third, oriented toward the sensor) and reports its two
//! principal curvatures, each multiplied by the sphere's radius (about 1 and 1 on an apple, 0
//! and r / R on a cylinder of radius R, 0 and 0 on a leaf).

//!
//! [`ShapeParams`] turns the evidence into the recall pass's rules
//! ([`super::fruit_points::RecallParams::shape`], on by default):
//!
//! - a first-pass fruit of at least [`ShapeParams::first_min_inliers`] inliers whose surface is
//!   not doubly curved like an apple ([`ShapeParams::is_curved`]: κ_min·r below
//!   [`ShapeParams::curved`], κ_max·r above [`ShapeParams::max_curvature`], or the two further
//!   apart than [`ShapeParams::max_anisotropy`] by more than [`ShapeParams::anisotropy_z`]
//!   standard errors) and whose shell is not mostly of the fruit colour
//!   (< [`ShapeParams::first_shell_colour`]) is dropped as a branch sphere;
//! - a recall candidate of at least [`ShapeParams::flat_min_inliers`] inliers that is not doubly
//!   curved needs a shell colour of [`ShapeParams::flat_shell_colour`] (posts, soil and twigs
//!   of the fruit colour);
//! - a recall candidate that is doubly curved (and no more than
//!   [`ShapeParams::max_curvature`]: a twig is curved far more tightly than an apple), with at
//!   least [`ShapeParams::low_min_shell_points`] shell points and explaining at least
//!   [`ShapeParams::low_min_cluster_share`] of its cluster, needs only
//!   [`ShapeParams::curved_shell_colour`] (main step) or
//!   [`ShapeParams::curved_small_shell_colour`] (small-apple step): an apple's own colour is
//!   not uniform (on the fruits experiment about half of a missed apple's points were above
//!   the scan's R − G threshold), so a round surface half of the fruit colour is an apple.
//!
//! The settings were chosen on the first 4 scenes of seeds 0, 1000 and 2000 of the fruits
//! experiment (`--diagnose`: every sphere's curvature, shell colour and truth), and the last
//! three (`max_curvature`, `low_min_shell_points`, `low_min_cluster_share`) after looking at
//! the false positives of scenes 4–7 of seed 0 too.
//!
//! **The anisotropy test** (`max_anisotropy`, `anisotropy_z`; after the hanging-apple
//! generator, 025cb64, and the model retrained on it, 678fbab). Tuned on seeds 1000 and 2000
//! (`fruits --scenes 8 --seed S --min-points 30 --breakdown-scenes 0 --model
//! models/default.json --diagnose`, apples at 0.8–2 m): of the first-pass fruits of at least
//! 50 inliers with a shell colour below 0.6 that the rules kept, 12 were false positives, all
//! on branch points, 7 of them with κ_min·r 0.38–0.66 and κ_max·r 1.78–2.46 (κ_max − κ_min
//! 1.20–2.08; 1.09–1.54 beyond 2 standard errors on 5 of them): a sphere on a bent branch or
//! a fork. The 46 true apples among them had κ_max − κ_min ≤ 1.21, at most 0.68 beyond 2
//! standard errors (their own shapes are not spheres: 0.24 on 874 points is 11 standard
//! errors, so a significance test alone would drop apples). With the test the rules drop 6
//! more first-pass fruits, all false positives (5 of them on the tuning seeds): seed 1000
//! 385 of 407 found either way, false positives 33 → 29; seed 2000 371 of 395, 25 → 24;
//! held out, seed 3000 443 of 472, 24 → 23. Without any shape rule (`fruits --no-shape`)
//! the same runs give 387 / 47 and 371 / 33 (seeds 1000, 2000).
//!
//! **Tried and left out** (session 10, `--diagnose` prints every dropped first-pass fruit as
//! a `DROP` line with [`ShapeEvidence::curvature_se`]): of the 21 first-pass fruits the rule
//! above dropped on the first 4 scenes of seeds 1000 and 3000, 3 were true apples, 66–192
//! inliers at 1.77–1.96 m with κ_min uncertain (κ_min + 2 se ≥ 0.45) and κ_max 1.08–1.48. Keeping
//! a fruit whose κ_min is uncertain (κ_min + 2 se ≥ 0.3) while κ_max ≤ 1.6 found those 3
//! (seed 3000: 222 → 225 of 240, false positives 20 → 20) but on the held-out views found
//! no apple and kept branch and leaf spheres (seed 0, 8 scenes: 365 of 389 found either way,
//! false positives 24 → 27; seed 2000: 193 of 197, 9 → 10): their κ_min is as uncertain
//! (se 0.13–0.33 at 0.95–1.5 m). The same with the standard error the sensor's depth noise
//! alone would give (1.5 mm × z²) instead of the residual scatter: seed 3000 +2 apples,
//! seed 0 false positives 24 → 28.
//!
//! **Tried and left out** (after the hanging-apple generator; seeds 1000 / 2000, 8 scenes
//! each, the command above, figures "found of 407 / 395, false positives" against 385 / 33
//! and 371 / 25 with the default rules):
//! - a z-test on a recall candidate's flatness: the 0.8 shell-colour minimum of a candidate
//!   that is not doubly curved only when κ_min·r + 2 se < [`ShapeParams::curved`] (else the
//!   step's own minimum): 387 / 34, 372 / 26: three apples more for two false positives more;
//! - the first-pass drop rule with the shell colour weighed by its number of points (dropped
//!   only when shell colour + 2·√(0.6·0.4 / shell points) < 0.6): 386 / 35, 371 / 26;
//! - a z-test on the drop itself (kept when κ_min·r + z se ≥ 0.3), judged from the `DROP`
//!   lines of the default run only: of the 21 fruits dropped on the two seeds, z = 2 would
//!   keep 3 true apples and 7 false positives, z = 1 2 apples and 4 false positives (the
//!   first-pass false positives' κ_min is as uncertain as the apples');
//! - the drop rule extended to first-pass fruits of 20–49 inliers (not doubly curved, shell
//!   colour below 0.5; their shells are mostly 0–0.35 of the fruit colour, the true apples'
//!   0.5 and more): 385 / 22, 371 / 14 on the tuning seeds, but held out, seed 3000, 443 → 441
//!   of 472 found (false positives 24 → 18): two apples at 2.0 m of 26 and 30 inliers (κ_min
//!   se 0.55–0.9, shell colour 0.32 / 0.48) were dropped. The same with any shape and a shell
//!   colour below 0.25 gave 385 / 22 and 371 / 15 and was not run on seed 3000.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::fruit::Sphere;

/// Settings of the shape rules (module docs). The shares are of the sensor-facing shell points
/// with the scan's fruit colour, as [`super::fruit_points::CandidateEvidence::shell_colour`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeParams {
    /// A surface is doubly curved when its smaller normalised curvature
    /// ([`ShapeEvidence::curvature`]) is at least this. Default 0.3.
    pub curved: f64,
    /// ... and its larger normalised curvature at most this (a sphere's cap gives about 1–1.5,
    /// a twig of radius r / 8 gives 8). Default 2.5.
    pub max_curvature: f64,
    /// ... and the two curvatures differ by no more than this beyond
    /// [`Self::anisotropy_z`] standard errors: κ_max − κ_min − z·√(se_min² + se_max²) ≤ this.
    /// A sphere laid on a bent branch or a branch fork is curved both ways but much more
    /// across the branch (κ 0.4–0.7 and 1.8–2.5); an apple's two curvatures differ less
    /// (module docs). Default 1.0.
    pub max_anisotropy: f64,
    /// Standard errors ([`ShapeEvidence::curvature_se`]) by which the curvature difference
    /// must exceed [`Self::max_anisotropy`] to count against a surface. Default 2.
    pub anisotropy_z: f64,
    /// A doubly curved candidate needs at least this many sensor-facing shell points for the
    /// lower shell-colour minimum. Default 10.
    pub low_min_shell_points: usize,
    /// ... and at least this cluster share
    /// ([`super::fruit_points::CandidateEvidence::cluster_share`]). Default 0.6.
    pub low_min_cluster_share: f64,
    /// A first-pass fruit with at least this many inliers that is not doubly curved is judged
    /// by its shell colour. Default 50.
    pub first_min_inliers: usize,
    /// ... and dropped when its shell colour is below this. Default 0.6.
    pub first_shell_colour: f64,
    /// A recall candidate with at least this many inliers that is not doubly curved needs
    /// [`Self::flat_shell_colour`]. Default 40.
    pub flat_min_inliers: usize,
    /// Shell-colour minimum of such a candidate. Default 0.8.
    pub flat_shell_colour: f64,
    /// Shell-colour minimum of a doubly curved candidate of the recall pass's main step (in
    /// place of [`super::fruit_points::RecallParams::min_shell_colour`] when lower). Default
    /// 0.45.
    pub curved_shell_colour: f64,
    /// The same for the small-apple step (in place of
    /// [`super::fruit_points::SmallParams::min_shell_colour`] when lower). Default 0.6.
    pub curved_small_shell_colour: f64,
}

impl Default for ShapeParams {
    fn default() -> Self {
        ShapeParams {
            curved: 0.3,
            max_curvature: 2.5,
            max_anisotropy: 1.0,
            anisotropy_z: 2.0,
            low_min_shell_points: 10,
            low_min_cluster_share: 0.6,
            first_min_inliers: 50,
            first_shell_colour: 0.6,
            flat_min_inliers: 40,
            flat_shell_colour: 0.8,
            curved_shell_colour: 0.45,
            curved_small_shell_colour: 0.6,
        }
    }
}

impl ShapeParams {
    /// Checks the ranges: `curved` ≤ `max_curvature`, both finite; `max_anisotropy` and
    /// `anisotropy_z` finite and not negative; the shares in [0, 1].
    pub fn validate(&self) -> Result<()> {
        super::fruit_points::check_shares(
            "recall shape",
            &[
                ("first_shell_colour", self.first_shell_colour),
                ("flat_shell_colour", self.flat_shell_colour),
                ("curved_shell_colour", self.curved_shell_colour),
                ("curved_small_shell_colour", self.curved_small_shell_colour),
                ("low_min_cluster_share", self.low_min_cluster_share),
            ],
        )?;
        if !(self.curved.is_finite() && self.max_curvature.is_finite())
            || self.max_curvature < self.curved
        {
            return Err(Error::InvalidParameter(format!(
                "recall shape needs finite curved <= max_curvature, got {} and {}",
                self.curved, self.max_curvature
            )));
        }
        if !(self.max_anisotropy.is_finite()
            && self.max_anisotropy >= 0.0
            && self.anisotropy_z.is_finite()
            && self.anisotropy_z >= 0.0)
        {
            return Err(Error::InvalidParameter(format!(
                "recall shape needs finite, non-negative max_anisotropy and anisotropy_z, got {} and {}",
                self.max_anisotropy, self.anisotropy_z
            )));
        }
        Ok(())
    }

    /// Whether `e` says doubly curved like an apple: the smaller curvature at least
    /// [`Self::curved`], the larger at most [`Self::max_curvature`], and the two not
    /// significantly further apart than [`Self::max_anisotropy`] (an undefined curvature
    /// does not; an undefined standard error leaves the last test out).
    pub fn is_curved(&self, e: &ShapeEvidence) -> bool {
        let [lo, hi] = e.curvature;
        let spread = e.curvature_se[0].hypot(e.curvature_se[1]);
        let anisotropic = hi - lo - self.anisotropy_z * spread > self.max_anisotropy;
        lo >= self.curved && hi <= self.max_curvature && !anisotropic
    }

    /// Whether the recall candidate `c` is flat by these rules with a settled curvature: at
    /// least [`Self::flat_min_inliers`] inliers, not doubly curved ([`Self::is_curved`]), and
    /// the standard error of its smaller curvature below `max_se` (an undefined one is not).
    /// Such a candidate's shape is evidence against an apple whatever its colour
    /// ([`super::fruit_points::ChromaParams::flat_se`]).
    pub fn settled_flat(&self, c: &super::fruit_points::CandidateEvidence, max_se: f64) -> bool {
        c.inliers >= self.flat_min_inliers
            && !self.is_curved(&c.shape)
            && c.shape.curvature_se[0] < max_se
    }

    /// Whether a first-pass fruit of `inliers` inliers, shape `e` and shell colour
    /// `shell_colour` is dropped as a branch sphere.
    pub fn drops_first(&self, e: &ShapeEvidence, inliers: usize, shell_colour: f64) -> bool {
        inliers >= self.first_min_inliers
            && !self.is_curved(e)
            && shell_colour < self.first_shell_colour
    }

    /// The shell-colour minimum of a recall candidate with evidence `c`, when the step's own
    /// minimum is `base` (`small`: the small-apple step).
    pub fn shell_colour_needed(
        &self,
        c: &super::fruit_points::CandidateEvidence,
        base: f64,
        small: bool,
    ) -> f64 {
        let e = &c.shape;
        if self.is_curved(e) {
            if c.shell_points >= self.low_min_shell_points
                && c.cluster_share >= self.low_min_cluster_share
            {
                let curved = if small {
                    self.curved_small_shell_colour
                } else {
                    self.curved_shell_colour
                };
                curved.min(base)
            } else {
                base
            }
        } else if c.inliers >= self.flat_min_inliers {
            self.flat_shell_colour.max(base)
        } else {
            base
        }
    }
}

/// What [`shape_evidence`] measured on a sphere's inliers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ShapeEvidence {
    /// Inliers used.
    pub points: usize,
    /// The principal curvatures of the inliers' quadratic height field (positive: convex
    /// toward the sensor), times the sphere's radius, ascending: about [1, 1] on a sphere's
    /// cap, [0, r / R] on a cylinder of radius R. NaN when there are too few points or the fit
    /// is degenerate.
    pub curvature: [f64; 2],
    /// First-order standard errors of the two curvatures (same units), from the residual
    /// scatter of the height field: large on few or noisy points (a 60-point cap at 1.9 m),
    /// where the curvature says little. NaN when the curvatures are.
    pub curvature_se: [f64; 2],
}

impl ShapeEvidence {
    /// The smaller normalised curvature over the larger one (1 on a sphere, 0 on a cylinder);
    /// NaN when either is undefined or the larger is not positive.
    pub fn isotropy(&self) -> f64 {
        let [lo, hi] = self.curvature;
        if hi > 0.0 { lo / hi } else { f64::NAN }
    }
}

/// The shape evidence of `sphere` from `inliers` (indices into `positions`), seen from
/// `viewpoint` (see the module docs). Fewer than 8 points, or points all on a line, give NaN
/// curvatures.
pub fn shape_evidence(
    positions: &[[f64; 3]],
    inliers: &[usize],
    sphere: &Sphere,
    viewpoint: [f64; 3],
) -> ShapeEvidence {
    use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
    let nan = ShapeEvidence {
        points: inliers.len(),
        curvature: [f64::NAN; 2],
        curvature_se: [f64::NAN; 2],
    };
    let pts: Vec<Vector3<f64>> = inliers
        .iter()
        .filter_map(|&i| positions.get(i))
        .map(|p| Vector3::from(*p))
        .collect();
    if pts.len() < 8 {
        return nan;
    }
    let n = pts.len() as f64;
    let mean = pts.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in &pts {
        let d = p - mean;
        cov += d * d.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(cov / n);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let (e1, e2) = (
        eig.eigenvectors.column(order[0]).into_owned(),
        eig.eigenvectors.column(order[1]).into_owned(),
    );
    let mut normal = eig.eigenvectors.column(order[2]).into_owned();
    if eig.eigenvalues[order[1]] <= 0.0 {
        return nan;
    }
    if normal.dot(&(Vector3::from(viewpoint) - mean)) < 0.0 {
        normal = -normal;
    }
    // h = a + b u + c v + d u² + e uv + f v², by the normal equations (scaled by the spread).
    let scale = eig.eigenvalues[order[0]].sqrt().max(1e-9);
    // A point's design row (1, u, v, u², uv, v²) and height h, in the tangent frame.
    let row_of = |p: &Vector3<f64>| {
        let d = p - mean;
        let (u, v, h) = (
            d.dot(&e1) / scale,
            d.dot(&e2) / scale,
            d.dot(&normal) / scale,
        );
        (Vector6::new(1.0, u, v, u * u, u * v, v * v), h)
    };
    let mut ata = Matrix6::zeros();
    let mut atb = Vector6::zeros();
    for p in &pts {
        let (row, h) = row_of(p);
        ata += row * row.transpose();
        atb += row * h;
    }
    let Some(chol) = ata.cholesky() else {
        return nan;
    };
    let x = chol.solve(&atb);
    // Height field h(u, v): the Hessian [[2d, e], [e, 2f]] (in 1/scale units); convex toward
    // the sensor means h falls away from the apex, so the curvature is minus the Hessian.
    let (hd, he, hf) = (2.0 * x[3], x[4], 2.0 * x[5]);
    let tr = -(hd + hf);
    let det = hd * hf - he * he;
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let k = |v: f64| v / scale * sphere.radius;
    let (lo, hi) = (tr / 2.0 - disc, tr / 2.0 + disc);
    if !(k(lo).is_finite() && k(hi).is_finite()) {
        return nan;
    }
    // Standard errors: the residual variance of the height field times (AᵀA)⁻¹ gives the
    // covariance of (d, e, f); a principal curvature λ with unit direction w moves by
    // −2(w_u² δd + w_u w_v δe + w_v² δf) to first order.
    let mut rss = 0.0;
    for p in &pts {
        let (row, h) = row_of(p);
        rss += (h - row.dot(&x)).powi(2);
    }
    let sigma2 = rss / (n - 6.0).max(1.0);
    let inv = chol.inverse();
    // sqrt(gᵀ (AᵀA)⁻¹ g) for the principal curvature λ (1/scale units per unit height noise).
    let spread = |lambda: f64| -> f64 {
        // (K − λI) w = 0 with K = −[[hd, he], [he, hf]].
        let a = (he, -hd - lambda);
        let b = (-hf - lambda, he);
        let (wu, wv) = if a.0.hypot(a.1) >= b.0.hypot(b.1) {
            a
        } else {
            b
        };
        let norm = wu.hypot(wv);
        let (wu, wv) = if norm > 1e-12 {
            (wu / norm, wv / norm)
        } else {
            (1.0, 0.0)
        };
        let g = nalgebra::Vector3::new(-2.0 * wu * wu, -2.0 * wu * wv, -2.0 * wv * wv);
        let c = inv.fixed_view::<3, 3>(3, 3);
        (g.transpose() * c * g)[(0, 0)].max(0.0).sqrt()
    };
    let (s_lo, s_hi) = (spread(lo), spread(hi));
    let sd = sigma2.sqrt();
    ShapeEvidence {
        points: pts.len(),
        curvature: [k(lo), k(hi)],
        curvature_se: [k(s_lo * sd), k(s_hi * sd)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sphere_cap_is_curved_both_ways_a_cylinder_one_way() {
        let r = 0.04;
        let c = [0.0, 0.0, 1.0];
        let cap = super::super::fruit_points::tests::cap(c, r);
        let idx: Vec<usize> = (0..cap.len()).collect();
        let s = Sphere {
            center: c,
            radius: r,
        };
        let e = shape_evidence(&cap, &idx, &s, [0.0; 3]);
        assert!(
            e.curvature[0] > 0.6 && e.isotropy() > 0.8,
            "sphere cap {e:?}"
        );
        // The band of a cylinder of radius r along x (axis through c) within ±20 mm of c.
        let mut band = Vec::new();
        for i in 0..21 {
            for j in 0..40 {
                let x = -0.02 + 0.002 * i as f64;
                let a = (j as f64 / 39.0 - 0.5) * 140f64.to_radians();
                band.push([x, r * a.sin(), 1.0 - r * a.cos()]);
            }
        }
        let idx: Vec<usize> = (0..band.len()).collect();
        let e = shape_evidence(&band, &idx, &s, [0.0; 3]);
        assert!(
            e.curvature[0].abs() < 0.1 && e.curvature[1] > 0.6 && e.isotropy() < 0.15,
            "cylinder band {e:?}"
        );
        let few = shape_evidence(&band, &idx[..5], &s, [0.0; 3]);
        assert!(few.curvature[0].is_nan() && few.isotropy().is_nan());
    }

    /// A surface curved both ways but far more across than along (a sphere on a bent branch)
    /// is not apple-like when the difference is beyond its standard errors, and is when they
    /// are too large to tell; an apple-like cap is either way.
    #[test]
    fn a_significantly_anisotropic_surface_is_not_curved_like_an_apple() {
        let sh = ShapeParams::default();
        let ev = |curvature: [f64; 2], curvature_se: [f64; 2]| ShapeEvidence {
            points: 150,
            curvature,
            curvature_se,
        };
        // Seed 1000's branch spheres: κ 0.51 / 1.80, se 0.06 / 0.08 (difference 1.29 − 0.2).
        let branch = ev([0.51, 1.80], [0.06, 0.08]);
        assert!(!sh.is_curved(&branch));
        assert!(sh.drops_first(&branch, 150, 0.4));
        assert!(!sh.drops_first(&branch, 150, 0.7));
        // The same curvatures on a few noisy points: not significant.
        assert!(sh.is_curved(&ev([0.51, 1.80], [0.3, 0.3])));
        // Apple-like: κ 1.11 / 1.83 on 730 points (se 0.04 / 0.08), and a round cap.
        assert!(sh.is_curved(&ev([1.11, 1.83], [0.04, 0.08])));
        assert!(sh.is_curved(&ev([1.0, 1.1], [0.01, 0.01])));
        // An undefined standard error leaves the test out.
        assert!(sh.is_curved(&ev([0.51, 1.80], [f64::NAN; 2])));
        let off = ShapeParams {
            max_anisotropy: f64::MAX,
            ..sh
        };
        assert!(off.is_curved(&branch));
        for bad in [-0.1, f64::NAN] {
            assert!(
                ShapeParams {
                    max_anisotropy: bad,
                    ..sh
                }
                .validate()
                .is_err()
            );
            assert!(
                ShapeParams {
                    anisotropy_z: bad,
                    ..sh
                }
                .validate()
                .is_err()
            );
        }
        assert!(sh.validate().is_ok());
    }

    /// The standard errors of the curvatures grow with the noise and shrink with the points.
    #[test]
    fn curvature_standard_errors_follow_the_noise() {
        let r = 0.04;
        let c = [0.0, 0.0, 1.0];
        let s = Sphere {
            center: c,
            radius: r,
        };
        let cap = super::super::fruit_points::tests::cap(c, r);
        // A deterministic ±1.5 mm depth ripple on every point.
        let noisy: Vec<[f64; 3]> = cap
            .iter()
            .enumerate()
            .map(|(i, p)| {
                [
                    p[0],
                    p[1],
                    p[2] + 0.0015 * ((i * 7919 % 13) as f64 / 6.0 - 1.0),
                ]
            })
            .collect();
        let all: Vec<usize> = (0..cap.len()).collect();
        let exact = shape_evidence(&cap, &all, &s, [0.0; 3]);
        let many = shape_evidence(&noisy, &all, &s, [0.0; 3]);
        let few_idx: Vec<usize> = (0..cap.len()).step_by(cap.len() / 40).collect();
        let few = shape_evidence(&noisy, &few_idx, &s, [0.0; 3]);
        assert!(exact.curvature_se[0] < 0.01, "{exact:?}");
        assert!(
            many.curvature_se[0] > exact.curvature_se[0]
                && few.curvature_se[0] > 2.0 * many.curvature_se[0],
            "{exact:?} {many:?} {few:?}"
        );
    }
}
