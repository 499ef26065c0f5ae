//! The support refit (issue 7 item 5): every fruit of the model path refitted, last, on the
//! inliers that are its own, fruit-coloured ones.
//!
//! The ray-weighted fits ([`crate::fruit::ray_fit`]) measure a point inside a fruit's
//! silhouette along its pixel ray (the sensor's noisy direction) and a point outside it across
//! the ray (its precise direction). A few foreign points just beyond the silhouette — a leaf or
//! flying pixels at the limb, the cap of a touching neighbour — therefore pull the limb
//! outward at little cost to the fruit's own points: the sphere grows and its centre moves
//! back along the ray. Diagnosed with `--pair-errors` of the fruits experiment (`cargo run
//! --release --example fruits -- --scenes 8 --seed S --min-points 30 --breakdown-scenes 0
//! --model models/default.json --pair-errors`, seeds 1000 and 2000, 393 and 375 apples the
//! model path found at 0.8–2 m): the model path's mean position error 3.19 / 3.18 mm
//! against 2.30 / 2.40 mm for the ground-truth points with the same scan size prior on the same
//! apples; refitted from the model's sphere on its inliers without the foreign ones (from the
//! ground truth, an oracle) 2.69 / 2.77 mm, without the leaf, branch and other points alone
//! 2.87 / 2.91 mm, without the other apples' alone 2.98 / 3.04 mm. The excess is a tail: the
//! top 10 % of the apples by excess carry two thirds of it, most of them with 3–30 % foreign
//! inliers, their radius 3–9 mm large.
//!
//! Without the ground truth, [`refit_support`] removes from each fruit's inliers
//! - the points that are also inliers of another fruit and lie nearer that fruit's surface
//!   ([`SupportParams::exclusive`]: a point belongs to one fruit),
//! - the points facing away from the sensor ([`SupportParams::min_facing`], session 17, below), and
//! - the points whose chromatic redness (R − G)/(R + G + B) is below the classifier's leaf
//!   median plus [`SupportParams::chroma_share`] of the way to its apple median (the scan's
//!   own colours, [`chroma_medians`](super::fruit_points::chroma_medians); a share, not a threshold half-way, because a shaded or
//!   back-lit apple's own points are less red and losing them costs more than a leaf point
//!   left in: half-way removed 2.7 times as many points and gained less),
//!
//! and, when it removed any, refits the fruit on the rest alone (the same refinement,
//! [`refine_candidates`], from its sphere, with the scan's size prior). Measured on the same
//! runs (the refit from the model's sphere, per apple): mean position 3.19 → 3.01 and 3.18 →
//! 2.95 mm, radius 1.28 → 1.22 and 1.20 → 1.09 mm; in the pipeline and on held-out seeds, see
//! `pipeline::fruits`. What it leaves: against the ground-truth points with the scan prior,
//! the apples whose support lost a neighbour's cap that no other fruit holds (the size step's
//! refits of two apples fitted as one), and those whose own points the classifier lost.
//!
//! **Own-point recovery** ([`SupportParams::recover`], session 15). The same diagnosis on the
//! code above (seeds 1000 and 2000, 773 apples both paths found, with the trial refits
//! `addown` / `addlost` / `addrej` of `--pair-errors`): model path 2.92 mm against 2.37 mm
//! for the ground-truth points with the scan prior; the worst 10 % of the apples by excess
//! (77) carry 339 of its 425 mm; of them 47 lose most of their excess when the apple's own
//! points that the classifier did not call apple are added (`addlost`; 5 439 such points,
//! against 7 902 own points the classifier called apple but the fit left out), 29 when the
//! foreign inliers are removed (other apples 11, `other` points 8, leaf 5, branch 3, mixed 2;
//! some apples both), 23 are recall-pass fruits and 6 size-step refits. Over all 773 apples:
//! adding the classifier-lost own points 2.92 → 2.65 mm, removing every foreign inlier 2.92 →
//! 2.70 mm. So the support also gains, before the refit, the scan points within
//! [`RecoverParams::shell`] of the fruit's sphere, within [`RecoverParams::max_angle`] of its
//! pole facing the sensor, at least half-way from the leaf to the apple chroma median
//! ([`RecoverParams::chroma_share`]) and nearer its surface than any other fruit's. The limb
//! is left out because the fit measures a point outside the silhouette across its ray, where
//! one foreign point weighs most: with 90° and the support's own colour share (0.25) the mean
//! position on those 773 apples went only 2.92 → 2.86 mm, 83 apples worse by more than 1 mm;
//! with 75° and 0.5, 2.92 → 2.72 mm (86 better and 39 worse by more than 1 mm; the inliers
//! gained 3 603 own points and 130 foreign ones). The visible fraction of a fruit that gained
//! points is estimated without them (they cover the pole, not the silhouette evenly: with them
//! the blocked flag was right on 74 % instead of 82 % of the found apples of seed 1000, at 60°). In the pipeline
//! and on held-out seeds, see `pipeline::fruits`.
//!
//! **Back-facing inliers** ([`SupportParams::min_facing`], session 17). A point of a convex fruit
//! that the sensor sees faces it: its outward direction from the centre, p − c, makes a positive
//! cosine with its ray back to the sensor, v − p. The same diagnosis on the code above (seeds 1000
//! and 2000, 8 scenes each, `--pair-errors`; per inlier of the apples more than 50 % occluded, that
//! cosine against the fruit's reported sphere, from a per-inlier dump not kept): of 31 455 own
//! inliers 23 (0.07 %) are below 0, of 470 foreign ones 81 (17 %: 38 of the 39 points of neighbour
//! apples, behind the limb, 20 leaf, 22 mixed-pixel and 1 branch point); below 0.1 and 0.2 the own
//! points lost grow to 0.5 % and 1.8 % (the precise limb) for 19 % and 22 % of the foreign.
//! Refitted from the model's sphere without them (`--pair-errors --no-facing`, its trial refit
//! `facing`, before the calibration, 321 apples more than 50 % occluded / 459 less / 430 front-lit
//! / 350 back-lit): mean position 3.650 → 3.548 / 2.097 → 2.046 / 2.734 → 2.657 / 2.738 → 2.673 mm;
//! below 0.1 3.590 / 2.049 / 2.685 / 2.681 mm, below 0.2 3.650 / 2.117 / 2.757 / 2.736 mm; removing
//! every foreign inlier (an oracle) 3.414 / 1.855 / 2.463 / 2.537 mm. So the support also drops the
//! inliers whose cosine is below 0, and a fruit that lost any is refitted with the others. In the
//! pipeline and on held-out seeds, see `pipeline::fruits`.

use rayon::prelude::*;

use super::fruit_points::chroma_of;
use crate::error::{Error, Result};
use crate::fruit::{
    FruitCandidate, LocateParams, LocatedFruit, refine_candidates, visible_fraction,
};
use crate::search::{NeighborBuf, NeighborIndex, Search};

/// Settings of [`refit_support`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportParams {
    /// Remove the inliers that are also another fruit's and lie nearer its surface. Default
    /// `true`.
    pub exclusive: bool,
    /// Remove the inliers whose chromatic redness is below the classifier's leaf median plus
    /// this share of the way to its apple median; `None` keeps every colour. Default
    /// `Some(0.25)`.
    pub chroma_share: Option<f64>,
    /// Refit only a fruit with at least this many inliers removed. Default 1.
    pub min_removed: usize,
    /// Leave a fruit as it is when fewer than this many inliers would remain. Default 15.
    pub min_kept: usize,
    /// Remove the inliers that face away from the sensor: those whose outward direction from
    /// the fruit's centre makes a cosine below this with their ray back to the sensor
    /// (`dot(p − c, v − p) / (‖p − c‖ ‖v − p‖)`; below 0, the ray meets the sphere before the
    /// point, so a convex fruit could not show it). `None` keeps them. Default `Some(0.0)`
    /// (module documentation, "Back-facing inliers").
    pub min_facing: Option<f64>,
    /// Own-point recovery ([`RecoverParams`]): scan points near the sensor-facing part of a
    /// fruit's sphere, of fruit chroma and nearer its surface than any other fruit's, join its
    /// support (module documentation). `None` leaves it out; it also needs the colours, both
    /// chroma medians and a neighbour index. Default `Some(default)`.
    pub recover: Option<RecoverParams>,
}

/// Settings of the own-point recovery of [`refit_support`] ([`SupportParams::recover`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecoverParams {
    /// A recovered point lies within this distance (metres) of the fruit's sphere. Default
    /// 10 mm (2τ, twice the RANSAC inlier threshold).
    pub shell: f64,
    /// … at most this angle (radians) from the sphere's pole facing the sensor, seen from its
    /// centre: a point near the limb (π/2) is measured across its ray by the fit, where a
    /// foreign point weighs most. Default 75°.
    pub max_angle: f64,
    /// … with chromatic redness at least the leaf median plus this share of the way to the
    /// apple median (stricter than [`SupportParams::chroma_share`] when larger: a recovered
    /// point has not been called apple by the classifier). Default 0.5 (half-way).
    pub chroma_share: f64,
}

impl Default for RecoverParams {
    /// 10 mm, 75°, 0.5: chosen on seeds 1000 and 2000 of the fruits experiment among shells of
    /// 6 and 10 mm, angles of 45, 60, 75 and 85° (and 90° with a share of 0.25) and shares of
    /// 0.25, 0.5 and 0.75 (module documentation).
    fn default() -> Self {
        RecoverParams {
            shell: 0.01,
            max_angle: 75f64.to_radians(),
            chroma_share: 0.5,
        }
    }
}

impl RecoverParams {
    /// Checks the ranges: `shell` positive, `max_angle` in (0, π], `chroma_share` in [0, 1].
    pub fn validate(&self) -> Result<()> {
        let ok = self.shell.is_finite()
            && self.shell > 0.0
            && self.max_angle > 0.0
            && self.max_angle <= std::f64::consts::PI
            && (0.0..=1.0).contains(&self.chroma_share);
        if !ok {
            return Err(Error::InvalidParameter(format!(
                "support recover needs shell > 0, max_angle in (0, π] and chroma_share in \
                 [0, 1], got {self:?}"
            )));
        }
        Ok(())
    }
}

impl Default for SupportParams {
    fn default() -> Self {
        SupportParams {
            exclusive: true,
            chroma_share: Some(0.25),
            min_facing: Some(0.0),
            min_removed: 1,
            min_kept: 15,
            recover: Some(RecoverParams::default()),
        }
    }
}

impl SupportParams {
    /// Checks the ranges: `chroma_share` in [0, 1], `min_kept` ≥ 5 (a sphere fit needs more
    /// than 4 points), `min_removed` ≥ 1.
    pub fn validate(&self) -> Result<()> {
        if let Some(s) = self.chroma_share
            && !(s.is_finite() && (0.0..=1.0).contains(&s))
        {
            return Err(Error::InvalidParameter(format!(
                "support chroma_share must lie in [0, 1], got {s}"
            )));
        }
        if let Some(m) = self.min_facing
            && !(m.is_finite() && (-1.0..=1.0).contains(&m))
        {
            return Err(Error::InvalidParameter(format!(
                "support min_facing must lie in [-1, 1], got {m}"
            )));
        }
        if let Some(r) = &self.recover {
            r.validate()?;
        }
        if self.min_kept < 5 || self.min_removed == 0 {
            return Err(Error::InvalidParameter(format!(
                "support min_kept must be at least 5 and min_removed at least 1, got {} and {}",
                self.min_kept, self.min_removed
            )));
        }
        Ok(())
    }
}

/// What [`refit_support`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SupportReport {
    /// Fruits refitted on their reduced support.
    pub refitted: usize,
    /// Inliers removed from them, in all.
    pub removed: usize,
    /// Points the own-point recovery ([`SupportParams::recover`]) added to them, in all.
    pub recovered: usize,
}

/// Refits every fruit of `fruits` on its own, fruit-coloured inliers (module documentation):
/// removes the inliers another fruit explains better ([`SupportParams::exclusive`]), those
/// facing away from `viewpoint` ([`SupportParams::min_facing`]) and, when
/// `colors` and both `medians` (apple, leaf; [`chroma_medians`](super::fruit_points::chroma_medians)) are given and the apple median
/// is the redder, the leaf-coloured ones ([`SupportParams::chroma_share`]); a fruit with at
/// least [`SupportParams::min_removed`] removed and [`SupportParams::min_kept`] left is refined
/// again on what is left, from its sphere, with `locate` ([`refine_candidates`]; the scan's size
/// prior when the caller fitted with one). With [`SupportParams::recover`], both medians and
/// `index` (a neighbour index of `positions`), the fruit-coloured scan points near the
/// sensor-facing cap of its sphere that are nearer its surface than any other fruit's join its
/// support first ([`RecoverParams`]), and a fruit that gained any is refitted too (its visible
/// fraction then estimated without them: they sample the seen surface unevenly). Every fruit is judged
/// against the fruits as given, so the order does not matter; fruits keep their order.
#[allow(clippy::too_many_arguments)]
pub fn refit_support(
    positions: &[[f64; 3]],
    colors: Option<&[[f64; 3]]>,
    medians: (Option<f64>, Option<f64>),
    viewpoint: [f64; 3],
    index: Option<&NeighborIndex>,
    fruits: &mut [LocatedFruit],
    locate: &LocateParams,
    params: &SupportParams,
) -> Result<SupportReport> {
    params.validate()?;
    if let Some(&bad) = fruits
        .iter()
        .flat_map(|f| &f.inliers)
        .find(|&&i| i >= positions.len() || colors.is_some_and(|c| i >= c.len()))
    {
        return Err(Error::InvalidInput(format!(
            "fruit inlier {bad} is outside the {} points",
            positions.len()
        )));
    }
    let threshold = match (colors, medians, params.chroma_share) {
        (Some(_), (Some(apple), Some(leaf)), Some(share)) if apple > leaf => {
            Some(leaf + share * (apple - leaf))
        }
        _ => None,
    };
    let recover = match (params.recover, medians, colors, index) {
        (Some(rp), (Some(apple), Some(leaf)), Some(c), Some(ix)) if apple > leaf => {
            Some((rp, leaf + rp.chroma_share * (apple - leaf), c, ix))
        }
        _ => None,
    };
    let all: &[LocatedFruit] = fruits;
    let kept: Vec<Option<NewSupport>> = all
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            // Fruits whose spheres reach each other may share inliers.
            let near: Vec<&LocatedFruit> = if params.exclusive || recover.is_some() {
                all.iter()
                    .enumerate()
                    .filter(|&(j, o)| {
                        j != k
                            && o.sphere.center_distance(&f.sphere)
                                < 1.5 * (o.sphere.radius + f.sphere.radius)
                    })
                    .map(|(_, o)| o)
                    .collect()
            } else {
                Vec::new()
            };
            let recovered = recover.map_or_else(Vec::new, |(rp, t, c, ix)| {
                recover_points(positions, c, ix, viewpoint, f, &near, &rp, t)
            });
            let near: &[&LocatedFruit] = if params.exclusive { &near } else { &[] };
            let keep: Vec<usize> = f
                .inliers
                .iter()
                .copied()
                .filter(|&i| {
                    let p = &positions[i];
                    let coloured = match (threshold, colors) {
                        (Some(t), Some(c)) => chroma_of(&c[i]) >= t,
                        _ => true,
                    };
                    let facing = params
                        .min_facing
                        .is_none_or(|m| facing_cosine(p, &f.sphere.center, viewpoint) >= m);
                    coloured && facing && {
                        let mine = f.sphere.signed_distance(p).abs();
                        !near.iter().any(|o| {
                            o.inliers.binary_search(&i).is_ok()
                                && o.sphere.signed_distance(p).abs() < mine
                        })
                    }
                })
                .collect();
            let removed = f.inliers.len() - keep.len();
            let mut keep = keep;
            if !recovered.is_empty() {
                keep.extend_from_slice(&recovered);
                keep.sort_unstable();
            }
            ((removed >= params.min_removed || !recovered.is_empty())
                && keep.len() >= params.min_kept)
                .then_some(NewSupport {
                    keep,
                    removed,
                    recovered,
                })
        })
        .collect();
    let mut recovered_of = std::collections::HashMap::new();
    let mut report = SupportReport::default();
    let mut which = Vec::new();
    let mut candidates = Vec::new();
    for (k, keep) in kept.into_iter().enumerate() {
        if let Some(NewSupport {
            keep,
            removed,
            recovered,
        }) = keep
        {
            let f = &fruits[k];
            report.refitted += 1;
            report.removed += removed;
            report.recovered += recovered.len();
            if !recovered.is_empty() {
                recovered_of.insert(k, recovered);
            }
            which.push(k);
            candidates.push(FruitCandidate {
                sphere: f.sphere,
                inliers: keep.clone(),
                pool: keep,
                clusters: f.clusters.clone(),
            });
        }
    }
    let refitted = refine_candidates(positions, &candidates, viewpoint, locate)?;
    for (k, mut g) in which.into_iter().zip(refitted) {
        if let Some(extra) = recovered_of.get(&k) {
            // The visible fraction assumes the points sample the seen surface evenly; the
            // recovered ones are a chosen part of it (near the pole, of fruit colour), so it
            // is estimated on the others alone.
            let base: Vec<usize> = g
                .inliers
                .iter()
                .copied()
                .filter(|i| extra.binary_search(i).is_err())
                .collect();
            g.visible_fraction =
                visible_fraction(positions, &base, &g.sphere, viewpoint, &locate.visibility);
            g.blocked = g.visible_fraction < locate.blocked_below;
        }
        fruits[k] = g;
    }
    Ok(report)
}

/// The cosine between the outward direction of `p` from `center` and its ray back to
/// `viewpoint` ([`SupportParams::min_facing`]); 1 when either is of zero length (a point at
/// the centre or at the sensor says nothing about facing).
fn facing_cosine(p: &[f64; 3], center: &[f64; 3], viewpoint: [f64; 3]) -> f64 {
    let out = [p[0] - center[0], p[1] - center[1], p[2] - center[2]];
    let back = [
        viewpoint[0] - p[0],
        viewpoint[1] - p[1],
        viewpoint[2] - p[2],
    ];
    let n =
        (out.iter().map(|v| v * v).sum::<f64>() * back.iter().map(|v| v * v).sum::<f64>()).sqrt();
    if n > 0.0 && n.is_finite() {
        out.iter().zip(&back).map(|(a, b)| a * b).sum::<f64>() / n
    } else {
        1.0
    }
}

/// A fruit's new support in [`refit_support`]: the points it keeps (recovered ones included,
/// ascending), how many of its inliers it lost, and the recovered points (ascending).
struct NewSupport {
    keep: Vec<usize>,
    removed: usize,
    recovered: Vec<usize>,
}

/// The scan points [`SupportParams::recover`] adds to `f`'s support: within `rp.shell` of its
/// sphere, at most `rp.max_angle` from its pole facing `viewpoint` (seen from its centre), of
/// chromatic redness at least `threshold`, not inliers already, and nearer `f`'s surface than
/// that of any fruit of `near`; ascending.
#[allow(clippy::too_many_arguments)]
fn recover_points(
    positions: &[[f64; 3]],
    colors: &[[f64; 3]],
    index: &NeighborIndex,
    viewpoint: [f64; 3],
    f: &LocatedFruit,
    near: &[&LocatedFruit],
    rp: &RecoverParams,
    threshold: f64,
) -> Vec<usize> {
    let shell = rp.shell;
    let c = f.sphere.center;
    let to_sensor = [
        viewpoint[0] - c[0],
        viewpoint[1] - c[1],
        viewpoint[2] - c[2],
    ];
    let n_sensor = (0..3)
        .map(|a| to_sensor[a] * to_sensor[a])
        .sum::<f64>()
        .sqrt();
    let min_cos = rp.max_angle.cos();
    let mut buf = NeighborBuf::new();
    index.search_unsorted_into(&c, Search::Radius(f.sphere.radius + shell), &mut buf);
    let mut out: Vec<usize> = buf
        .indices
        .iter()
        .copied()
        .filter(|&i| {
            let (Some(p), Some(col)) = (positions.get(i), colors.get(i)) else {
                return false;
            };
            let d = f.sphere.signed_distance(p).abs();
            let off = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            let n_off = (0..3).map(|a| off[a] * off[a]).sum::<f64>().sqrt();
            let cos = (0..3).map(|a| off[a] * to_sensor[a]).sum::<f64>();
            let facing = n_off > 0.0 && cos > min_cos * n_off * n_sensor;
            d <= shell
                && facing
                && chroma_of(col) >= threshold
                && f.inliers.binary_search(&i).is_err()
                && !near.iter().any(|o| o.sphere.signed_distance(p).abs() < d)
        })
        .collect();
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::class::Class;
    use crate::fruit::Sphere;
    use crate::pipeline::fruit_points::chroma_medians;
    use crate::pipeline::fruit_points::tests::cap;

    fn fruit(center: [f64; 3], radius: f64, inliers: Vec<usize>) -> LocatedFruit {
        LocatedFruit {
            sphere: Sphere { center, radius },
            inliers,
            rms: 0.0,
            visible_fraction: 0.8,
            blocked: false,
            clusters: vec![0],
        }
    }

    #[test]
    fn chroma_medians_by_class() {
        let colors = [
            [0.8, 0.2, 0.0],
            [0.6, 0.2, 0.2],
            [0.2, 0.6, 0.2],
            [0.0, 0.0, 0.0],
        ];
        let labels = [Class::Apple.id(), Class::Apple.id(), Class::Leaf.id(), 3];
        let (a, l) = chroma_medians(&colors, &labels);
        assert!((a.unwrap() - 0.6).abs() < 1e-12, "{a:?}");
        assert!((l.unwrap() + 0.4).abs() < 1e-12, "{l:?}");
        assert_eq!(chroma_medians(&colors[..1], &labels[..1]).1, None);
    }

    /// An apple's cap (r = 40 mm, 1 m from the sensor, apple red) with a green leaf patch just
    /// beyond its limb on one side, the fruit fitted (wrongly) to both: a sphere 6 mm larger,
    /// its centre 8 mm further back, that holds the leaf. The refit drops the leaf points and
    /// finds the apple; without the colour rule nothing is removed and the fruit stays wrong.
    #[test]
    fn leaf_points_beyond_the_limb_are_removed_and_the_fruit_refitted() {
        let a = [0.0, 0.0, 1.0];
        let mut pos = cap(a, 0.04);
        let n_apple = pos.len();
        let wrong = Sphere {
            center: [0.0, 0.0, 1.008],
            radius: 0.046,
        };
        // The leaf: on the wrong sphere, at polar angles 72–88° and a quarter turn of azimuth.
        for i in 0..8 {
            let theta = (72.0 + 2.0 * i as f64).to_radians();
            for j in 0..12 {
                let phi = std::f64::consts::FRAC_PI_2 * j as f64 / 12.0;
                pos.push([
                    wrong.center[0] + wrong.radius * theta.sin() * phi.cos(),
                    wrong.center[1] + wrong.radius * theta.sin() * phi.sin(),
                    wrong.center[2] - wrong.radius * theta.cos(),
                ]);
            }
        }
        let red = [0.55, 0.12, 0.08];
        let green = [0.15, 0.45, 0.12];
        let colors: Vec<[f64; 3]> = (0..pos.len())
            .map(|i| if i < n_apple { red } else { green })
            .collect();
        let labels: Vec<i32> = (0..pos.len())
            .map(|i| {
                if i < n_apple {
                    Class::Apple
                } else {
                    Class::Leaf
                }
                .id()
            })
            .collect();
        let medians = chroma_medians(&colors, &labels);
        let start = vec![fruit(wrong.center, wrong.radius, (0..pos.len()).collect())];
        let locate = LocateParams::default();
        let run = |params: &SupportParams| {
            let mut fruits = start.clone();
            let r = refit_support(
                &pos,
                Some(&colors),
                medians,
                [0.0; 3],
                None,
                &mut fruits,
                &locate,
                params,
            )
            .unwrap();
            (r, fruits)
        };
        let (report, fruits) = run(&SupportParams::default());
        assert_eq!(report.refitted, 1, "{report:?}");
        assert_eq!(report.removed, pos.len() - n_apple, "{report:?}");
        let f = &fruits[0];
        assert!(
            f.inliers.iter().all(|&i| i < n_apple),
            "a leaf point is still an inlier"
        );
        let truth = Sphere {
            center: a,
            radius: 0.04,
        };
        let d = f.sphere.center_distance(&truth);
        assert!(d < 0.001, "centre off by {d}: {:?}", f.sphere);
        assert!((f.sphere.radius - 0.04).abs() < 0.001, "{:?}", f.sphere);
        // Without the colour rule (and no other fruit), nothing is removed.
        let (report, fruits) = run(&SupportParams {
            chroma_share: None,
            ..SupportParams::default()
        });
        assert_eq!(report, SupportReport::default());
        assert_eq!(fruits, start);
    }

    /// An apple's cap (r = 40 mm, 1 m from the sensor) fitted (wrongly) together with apple-red
    /// points beyond its limb on one side, on the wrong sphere's far half (polar angles
    /// 95–113° from its pole facing the sensor): a neighbour's points that a convex fruit
    /// could not show. The facing rule drops exactly those and the refit finds the apple;
    /// without it (the colours say nothing here) nothing is removed and the fruit stays wrong.
    #[test]
    fn back_facing_points_are_removed_and_the_fruit_refitted() {
        let a = [0.0, 0.0, 1.0];
        let mut pos = cap(a, 0.04);
        let n_apple = pos.len();
        let wrong = Sphere {
            center: [0.006, 0.0, 1.006],
            radius: 0.046,
        };
        for i in 0..10 {
            let theta = (95.0 + 2.0 * i as f64).to_radians();
            for j in 0..12 {
                let phi = -0.5 + j as f64 / 12.0;
                pos.push([
                    wrong.center[0] + wrong.radius * theta.sin() * phi.cos(),
                    wrong.center[1] + wrong.radius * theta.sin() * phi.sin(),
                    wrong.center[2] - wrong.radius * theta.cos(),
                ]);
            }
        }
        for p in &pos[n_apple..] {
            assert!(facing_cosine(p, &wrong.center, [0.0; 3]) < 0.0, "{p:?}");
        }
        for p in &pos[..n_apple] {
            assert!(facing_cosine(p, &wrong.center, [0.0; 3]) > 0.0, "{p:?}");
        }
        let red = [0.55, 0.12, 0.08];
        let colors = vec![red; pos.len()];
        let labels = vec![Class::Apple.id(); pos.len()];
        let mut leaf_colors = colors.clone();
        leaf_colors.push([0.15, 0.45, 0.12]);
        let mut leaf_labels = labels.clone();
        leaf_labels.push(Class::Leaf.id());
        let medians = chroma_medians(&leaf_colors, &leaf_labels);
        let start = vec![fruit(wrong.center, wrong.radius, (0..pos.len()).collect())];
        let run = |params: &SupportParams| {
            let mut fruits = start.clone();
            let r = refit_support(
                &pos,
                Some(&colors),
                medians,
                [0.0; 3],
                None,
                &mut fruits,
                &LocateParams::default(),
                params,
            )
            .unwrap();
            (r, fruits)
        };
        let (report, fruits) = run(&SupportParams::default());
        assert_eq!(report.refitted, 1, "{report:?}");
        assert_eq!(report.removed, pos.len() - n_apple, "{report:?}");
        let f = &fruits[0];
        assert!(
            f.inliers.iter().all(|&i| i < n_apple),
            "a foreign point is kept"
        );
        let d = f.sphere.center_distance(&Sphere {
            center: a,
            radius: 0.04,
        });
        assert!(d < 0.001, "centre off by {d}: {:?}", f.sphere);
        let (report, fruits) = run(&SupportParams {
            min_facing: None,
            ..SupportParams::default()
        });
        assert_eq!(report, SupportReport::default());
        assert_eq!(fruits, start);
    }

    /// Two fruits that share points: each shared point stays with the fruit whose surface is
    /// nearer. The apple A's points held by B (B's sphere fitted across both caps) leave B,
    /// and B, refitted on its own points, finds its apple.
    #[test]
    fn shared_points_go_to_the_nearer_fruit() {
        let (ca, cb) = ([0.0, 0.0, 1.0], [0.085, 0.0, 1.0]);
        let mut pos = cap(ca, 0.04);
        let n_a = pos.len();
        pos.extend(cap(cb, 0.04));
        // B's inliers: its own cap and the half of A's cap nearer B.
        let b_inliers: Vec<usize> = (0..pos.len())
            .filter(|&i| i >= n_a || pos[i][0] > 0.0)
            .collect();
        let a_fit = fruit(ca, 0.04, (0..n_a).collect());
        let b_fit = fruit([0.078, 0.0, 1.004], 0.044, b_inliers);
        let mut fruits = vec![a_fit.clone(), b_fit];
        let params = SupportParams {
            chroma_share: None,
            ..SupportParams::default()
        };
        let report = refit_support(
            &pos,
            None,
            (None, None),
            [0.0; 3],
            None,
            &mut fruits,
            &LocateParams::default(),
            &params,
        )
        .unwrap();
        assert_eq!(report.refitted, 1, "only B loses points: {report:?}");
        assert_eq!(fruits[0], a_fit, "A keeps its own points and sphere");
        let b = &fruits[1];
        assert!(
            b.inliers.iter().all(|&i| i >= n_a),
            "B still holds A's points"
        );
        let d = b.sphere.center_distance(&Sphere {
            center: cb,
            radius: 0.04,
        });
        assert!(d < 0.001, "B's centre off by {d}: {:?}", b.sphere);
    }

    /// An apple's cap (r = 40 mm, 1 m from the sensor) of which the classifier kept only the
    /// half with x < 0, the fruit fitted to it 3 mm off; beside it a green leaf patch on its
    /// sphere, apple-red points on its far side, and a second fruit B whose cap touches it. The
    /// recovery adds exactly the lost half of the cap: not the leaf (colour), not the far side
    /// (not facing the sensor), not B's points (nearer B's surface), not points beyond the
    /// shell; the refit on the whole cap finds the apple. Without the index or with the switch
    /// off nothing is recovered.
    #[test]
    fn the_lost_half_of_a_cap_is_recovered_and_nothing_else() {
        let (ca, cb) = ([0.0, 0.0, 1.0], [0.0805, 0.0, 1.0]);
        let r = 0.04;
        let mut pos = cap(ca, r);
        let n_a = pos.len();
        let lost: Vec<usize> = (0..n_a).filter(|&i| pos[i][0] >= 0.0).collect();
        let kept: Vec<usize> = (0..n_a).filter(|&i| pos[i][0] < 0.0).collect();
        let b0 = pos.len();
        pos.extend(cap(cb, r));
        let n_b = pos.len();
        // A green leaf lying on A's sphere, above it; red points on A's far side; red points
        // 15 mm in front of A's surface (beyond a 10 mm shell).
        let on = |theta: f64, phi: f64, rr: f64| {
            [
                ca[0] + rr * theta.sin() * phi.cos(),
                ca[1] + rr * theta.sin() * phi.sin(),
                ca[2] - rr * theta.cos(),
            ]
        };
        let leaf0 = pos.len();
        for i in 0..10 {
            pos.push(on((20.0 + 2.0 * i as f64).to_radians(), 1.7, r));
        }
        let far0 = pos.len();
        for i in 0..10 {
            pos.push(on((120.0 + 3.0 * i as f64).to_radians(), 0.3 * i as f64, r));
        }
        for i in 0..10 {
            pos.push(on((10.0 + 3.0 * i as f64).to_radians(), 2.5, r + 0.015));
        }
        let red = [0.55, 0.12, 0.08];
        let green = [0.15, 0.45, 0.12];
        let colors: Vec<[f64; 3]> = (0..pos.len())
            .map(|i| {
                if (leaf0..far0).contains(&i) {
                    green
                } else {
                    red
                }
            })
            .collect();
        let labels: Vec<i32> = (0..pos.len())
            .map(|i| {
                if (leaf0..far0).contains(&i) {
                    Class::Leaf
                } else {
                    Class::Apple
                }
                .id()
            })
            .collect();
        let medians = chroma_medians(&colors, &labels);
        let cloud = crate::cloud::PointCloud::from_positions(pos.clone());
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        let a_start = fruit([0.0, 0.0, 1.003], 0.041, kept.clone());
        let b_fit = fruit(cb, r, (b0..n_b).collect());
        let start = vec![a_start, b_fit.clone()];
        let params = SupportParams {
            recover: Some(RecoverParams {
                shell: 0.01,
                max_angle: std::f64::consts::FRAC_PI_2,
                chroma_share: 0.5,
            }),
            ..SupportParams::default()
        };
        let run = |params: &SupportParams, index: Option<&NeighborIndex>| {
            let mut fruits = start.clone();
            let r = refit_support(
                &pos,
                Some(&colors),
                medians,
                [0.0; 3],
                index,
                &mut fruits,
                &LocateParams::default(),
                params,
            )
            .unwrap();
            (r, fruits)
        };
        let (report, fruits) = run(&params, Some(&index));
        assert_eq!(report.recovered, lost.len(), "{report:?}");
        assert_eq!(report.refitted, 1, "only A gains points: {report:?}");
        assert_eq!(fruits[1], b_fit, "B is left as it was");
        let a = &fruits[0];
        assert!(
            a.inliers.iter().all(|&i| i < n_a),
            "A holds a point that is not its own"
        );
        let held_lost = lost
            .iter()
            .filter(|i| a.inliers.binary_search(i).is_ok())
            .count();
        assert!(
            held_lost as f64 > 0.95 * lost.len() as f64,
            "A holds {held_lost} of the {} lost points",
            lost.len()
        );
        let d = a.sphere.center_distance(&Sphere {
            center: ca,
            radius: r,
        });
        assert!(d < 0.001, "A's centre off by {d}: {:?}", a.sphere);
        // The same with no index or the switch off: nothing recovered, nothing changes.
        let off = SupportParams {
            recover: None,
            ..params
        };
        for (p, ix) in [(params, None), (off, Some(&index))] {
            let (report, fruits) = run(&p, ix);
            assert_eq!(report, SupportReport::default());
            assert_eq!(fruits, start);
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        for bad in [
            SupportParams {
                chroma_share: Some(1.5),
                ..SupportParams::default()
            },
            SupportParams {
                min_kept: 4,
                ..SupportParams::default()
            },
            SupportParams {
                min_removed: 0,
                ..SupportParams::default()
            },
            SupportParams {
                min_facing: Some(1.5),
                ..SupportParams::default()
            },
            SupportParams {
                min_facing: Some(f64::NAN),
                ..SupportParams::default()
            },
            SupportParams {
                recover: Some(RecoverParams {
                    shell: 0.0,
                    max_angle: 1.0,
                    chroma_share: 0.5,
                }),
                ..SupportParams::default()
            },
            SupportParams {
                recover: Some(RecoverParams {
                    shell: 0.01,
                    max_angle: f64::NAN,
                    chroma_share: 0.5,
                }),
                ..SupportParams::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        assert!(SupportParams::default().validate().is_ok());
    }
}
