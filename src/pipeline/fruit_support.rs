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
//!   ([`SupportParams::exclusive`]: a point belongs to one fruit), and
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

use rayon::prelude::*;

use super::fruit_points::chroma_of;
use crate::error::{Error, Result};
use crate::fruit::{FruitCandidate, LocateParams, LocatedFruit, refine_candidates};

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
}

impl Default for SupportParams {
    fn default() -> Self {
        SupportParams {
            exclusive: true,
            chroma_share: Some(0.25),
            min_removed: 1,
            min_kept: 15,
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
}

/// Refits every fruit of `fruits` on its own, fruit-coloured inliers (module documentation):
/// removes the inliers another fruit explains better ([`SupportParams::exclusive`]) and, when
/// `colors` and both `medians` (apple, leaf; [`chroma_medians`](super::fruit_points::chroma_medians)) are given and the apple median
/// is the redder, the leaf-coloured ones ([`SupportParams::chroma_share`]); a fruit with at
/// least [`SupportParams::min_removed`] removed and [`SupportParams::min_kept`] left is refined
/// again on what is left, from its sphere, with `locate` ([`refine_candidates`]; the scan's size
/// prior when the caller fitted with one). Every fruit is judged against the fruits as given,
/// so the order does not matter; fruits keep their order.
pub fn refit_support(
    positions: &[[f64; 3]],
    colors: Option<&[[f64; 3]]>,
    medians: (Option<f64>, Option<f64>),
    viewpoint: [f64; 3],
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
    let all: &[LocatedFruit] = fruits;
    let kept: Vec<Option<Vec<usize>>> = all
        .par_iter()
        .enumerate()
        .map(|(k, f)| {
            // Fruits whose spheres reach each other may share inliers.
            let near: Vec<&LocatedFruit> = if params.exclusive {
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
                    coloured && {
                        let mine = f.sphere.signed_distance(p).abs();
                        !near.iter().any(|o| {
                            o.inliers.binary_search(&i).is_ok()
                                && o.sphere.signed_distance(p).abs() < mine
                        })
                    }
                })
                .collect();
            let removed = f.inliers.len() - keep.len();
            (removed >= params.min_removed && keep.len() >= params.min_kept).then_some(keep)
        })
        .collect();
    let mut report = SupportReport::default();
    let mut which = Vec::new();
    let mut candidates = Vec::new();
    for (k, keep) in kept.into_iter().enumerate() {
        if let Some(keep) = keep {
            let f = &fruits[k];
            report.refitted += 1;
            report.removed += f.inliers.len() - keep.len();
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
    for (k, g) in which.into_iter().zip(refitted) {
        fruits[k] = g;
    }
    Ok(report)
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
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        assert!(SupportParams::default().validate().is_ok());
    }
}
