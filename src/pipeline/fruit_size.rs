//! Size consistency of the fruits of one scan (issue 7 item 5): the apples on a tree are of
//! similar size, so a sphere much larger than the scan's typical fruit is usually an apple
//! fitted together with the leaf or the neighbouring apple next to it (its centre then lies
//! behind the apple, often beyond r/2 of it, and the sphere is both a miss and a false
//! positive).
//!
//! [`typical_radius`] takes the median radius of the scan's well-seen fruits (many inliers, most
//! of the silhouette visible); [`refit_oversized`] refits every fruit larger than
//! [`SizeParams::max_ratio`] times it, on the fruit points around it, with the radius bound
//! lowered to [`SizeParams::refit_ratio`] times it, and replaces it by what the refit finds (usually one sphere; the
//! extraction may find more) when that explains most of its support. A scan with too few well-seen
//! fruits (a single apple, a sparse view) has no typical radius and is left as it is.

use crate::error::{Error, Result};
use crate::fruit::{LocateParams, LocatedFruit, SightIndex, Sphere, locate_fruits_with_sight};
use crate::search::{NeighborIndex, Search};

/// The scan as the size step ([`super::fruit_size::refit_oversized`]) sees it: positions
/// (metres), the sensor, a neighbour index of every point, the line-of-sight index if there is
/// one, and which points a refit may use (the first pass's fruit points).
pub struct FruitContext<'a> {
    /// Scan positions, metres.
    pub positions: &'a [[f64; 3]],
    /// The sensor position.
    pub viewpoint: [f64; 3],
    /// Neighbour index of `positions`.
    pub index: &'a NeighborIndex,
    /// Line-of-sight index of `positions` seen from `viewpoint`, if built.
    pub sight: Option<&'a SightIndex<'a>>,
    /// Per point: a fruit point a refit may use.
    pub fruit_mask: &'a [bool],
}

/// Settings of [`typical_radius`] and [`refit_oversized`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizeParams {
    /// A reference fruit has at least this many inliers. Default 80.
    pub reference_inliers: usize,
    /// A reference fruit has at least this estimated visible fraction. Default 0.5.
    pub reference_visible: f64,
    /// At least this many reference fruits, or the scan has no typical radius. Default 5.
    pub min_references: usize,
    /// A fruit is refitted when its radius exceeds this many times the typical radius (the
    /// refit's radius bound is [`SizeParams::refit_ratio`]). Default 1.2 (the caliper spread of one
    /// cultivar is about ±10 %).
    pub max_ratio: f64,
    /// The refit's radius bound, in units of the typical radius. Default 1.1: with the bound at
    /// `max_ratio` (1.2, as before session 14) the refits of apples fitted together with a
    /// neighbour's cap often ended at the bound, still holding the neighbour's points. On seeds
    /// 1000 / 2000 of the fruits experiment (8 scenes each, with the support refit and a scan
    /// prior of 3.5 %; 1.2 → 1.1): apples found at 0.8–2 m 394 → 395 / 376 → 376, false
    /// positives 14 → 13 / 12 → 12, mean position front-lit 3.02 → 2.99 / 2.95 → 2.84 mm,
    /// back-lit 2.68 → 2.81 / 2.93 → 2.92 mm, more than 50 % occluded 3.80 → 3.90 / 4.19 →
    /// 4.06 mm (a small, mixed gain; chosen on those seeds).
    pub refit_ratio: f64,
    /// The refit replaces the fruit when its spheres hold at least this share of the fruit's
    /// inliers. Default 0.5.
    pub keep_share: f64,
}

impl Default for SizeParams {
    fn default() -> Self {
        SizeParams {
            reference_inliers: 80,
            reference_visible: 0.5,
            min_references: 5,
            max_ratio: 1.2,
            refit_ratio: 1.1,
            keep_share: 0.5,
        }
    }
}

impl SizeParams {
    /// Checks the ranges: `reference_visible` and `keep_share` in [0, 1], `max_ratio` ≥ 1,
    /// `min_references` ≥ 1.
    pub fn validate(&self) -> Result<()> {
        super::fruit_points::check_shares(
            "size",
            &[
                ("reference_visible", self.reference_visible),
                ("keep_share", self.keep_share),
            ],
        )?;
        if !(self.max_ratio.is_finite() && self.max_ratio >= 1.0) {
            return Err(Error::InvalidParameter(format!(
                "size max_ratio must be at least 1, got {}",
                self.max_ratio
            )));
        }
        if !(self.refit_ratio.is_finite() && self.refit_ratio >= 1.0) {
            return Err(Error::InvalidParameter(format!(
                "size refit_ratio must be at least 1, got {}",
                self.refit_ratio
            )));
        }
        if self.min_references == 0 {
            return Err(Error::InvalidParameter(
                "size min_references must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

/// The median radius of the well-seen `fruits` (see [`SizeParams`]), or `None` when there are
/// fewer than [`SizeParams::min_references`] of them.
pub fn typical_radius(fruits: &[LocatedFruit], params: &SizeParams) -> Option<f64> {
    let mut r: Vec<f64> = fruits
        .iter()
        .filter(|f| {
            f.inliers.len() >= params.reference_inliers
                && f.visible_fraction >= params.reference_visible
                && f.sphere.radius.is_finite()
        })
        .map(|f| f.sphere.radius)
        .collect();
    if r.len() < params.min_references.max(1) {
        return None;
    }
    let mid = r.len() / 2;
    Some(*r.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// What [`refit_oversized`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SizeReport {
    /// Fruits larger than the bound.
    pub oversized: usize,
    /// Of those, replaced by their refit.
    pub replaced: usize,
    /// Spheres the replacements added (more than `replaced` when a fruit was refitted as
    /// several).
    pub added: usize,
    /// Indices, into the fruits after the step, of the spheres the replacements added,
    /// ascending (which fruits came from this step, for diagnostics).
    pub refits: Vec<usize>,
}

/// Refits every fruit of `fruits` whose radius exceeds `max_ratio · typical` on the fruit
/// points (`ctx.fruit_mask`) within its radius plus twice τ of its centre, with the radius
/// bound `refit_ratio · typical`, and replaces it by the refit's spheres when they hold at least
/// `keep_share` of its inliers; refitted spheres that duplicate another fruit are dropped.
/// Fruits keep their order; a fruit refitted as several is replaced in place by all of them.
pub fn refit_oversized(
    ctx: &FruitContext<'_>,
    fruits: &mut Vec<LocatedFruit>,
    typical: f64,
    locate: &LocateParams,
    params: &SizeParams,
) -> Result<SizeReport> {
    params.validate()?;
    let mut report = SizeReport::default();
    if !(typical.is_finite() && typical > 0.0) {
        return Ok(report);
    }
    let bound = params.max_ratio * typical;
    let mut lp = *locate;
    lp.spheres.ransac.radius_max =
        (params.refit_ratio * typical).min(locate.spheres.ransac.radius_max);
    if lp.spheres.ransac.radius_max <= lp.spheres.ransac.radius_min {
        return Ok(report);
    }
    let tau = locate.spheres.ransac.threshold;
    let merge = locate.spheres.merge_factor;
    let mut buf = crate::search::NeighborBuf::new();
    let mut out: Vec<LocatedFruit> = Vec::with_capacity(fruits.len());
    let originals = std::mem::take(fruits);
    for (k, f) in originals.iter().enumerate() {
        if f.sphere.radius <= bound {
            out.push(f.clone());
            continue;
        }
        report.oversized += 1;
        ctx.index.search_unsorted_into(
            &f.sphere.center,
            Search::Radius(f.sphere.radius + 2.0 * tau),
            &mut buf,
        );
        let mut pool: Vec<usize> = buf
            .indices
            .iter()
            .copied()
            .filter(|&i| ctx.fruit_mask[i])
            .collect();
        pool.sort_unstable();
        let refit = if pool.len() >= lp.spheres.min_inliers {
            locate_fruits_with_sight(ctx.positions, &[pool], ctx.viewpoint, &lp, ctx.sight)?
        } else {
            Vec::new()
        };
        let mut held: Vec<usize> = refit
            .iter()
            .flat_map(|g| g.inliers.iter().copied())
            .filter(|i| f.inliers.binary_search(i).is_ok())
            .collect();
        held.sort_unstable();
        held.dedup();
        let duplicate = |s: &Sphere| {
            originals.iter().enumerate().any(|(j, o)| {
                j != k
                    && Sphere::center_distance(&o.sphere, s) < merge * (o.sphere.radius + s.radius)
            })
        };
        let fresh: Vec<LocatedFruit> = refit
            .into_iter()
            .filter(|g| !duplicate(&g.sphere))
            .collect();
        if !fresh.is_empty() && held.len() as f64 >= params.keep_share * f.inliers.len() as f64 {
            report.replaced += 1;
            report.added += fresh.len();
            for mut g in fresh {
                g.clusters = f.clusters.clone();
                report.refits.push(out.len());
                out.push(g);
            }
        } else {
            out.push(f.clone());
        }
    }
    *fruits = out;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::pipeline::fruit_points::tests::cap;

    fn fruit(center: [f64; 3], radius: f64, inliers: Vec<usize>, vis: f64) -> LocatedFruit {
        LocatedFruit {
            sphere: Sphere { center, radius },
            inliers,
            rms: 0.0,
            visible_fraction: vis,
            blocked: vis < 0.5,
            clusters: vec![0],
        }
    }

    #[test]
    fn typical_radius_is_the_median_of_well_seen_fruits() {
        let p = SizeParams::default();
        let many = |r: &[f64]| -> Vec<LocatedFruit> {
            r.iter()
                .map(|&r| fruit([0.0, 0.0, 1.0], r, (0..100).collect(), 0.8))
                .collect()
        };
        let mut fr = many(&[0.040, 0.041, 0.042, 0.043, 0.060]);
        assert_eq!(typical_radius(&fr, &p), Some(0.042));
        // Poorly seen fruits do not count: four references are too few.
        fr[0].visible_fraction = 0.2;
        assert_eq!(typical_radius(&fr, &p), None);
        fr[0].visible_fraction = 0.8;
        fr[1].inliers.truncate(10);
        assert_eq!(typical_radius(&fr, &p), None);
        assert_eq!(typical_radius(&[], &p), None);
    }

    #[test]
    fn an_oversized_sphere_is_refitted_to_the_apple() {
        // An apple of radius 40 mm whose front cap was fitted (wrongly) by a 58 mm sphere with
        // the same front pole: every cap point lies within 9 mm of that sphere.
        let a = [0.0, 0.0, 1.0];
        let pos = cap(a, 0.04);
        let mask = vec![true; pos.len()];
        let cloud = crate::cloud::PointCloud::from_positions(pos.clone());
        let index = NeighborIndex::from_cloud(&cloud).unwrap();
        let ctx = FruitContext {
            positions: &pos,
            viewpoint: [0.0; 3],
            index: &index,
            sight: None,
            fruit_mask: &mask,
        };
        let good = fruit([0.5, 0.0, 1.0], 0.041, Vec::new(), 0.9);
        let big = fruit([0.0, 0.0, 1.018], 0.058, (0..pos.len()).collect(), 0.6);
        let mut fruits = vec![good.clone(), big.clone()];
        let locate = LocateParams::default();
        let report =
            refit_oversized(&ctx, &mut fruits, 0.04, &locate, &SizeParams::default()).unwrap();
        assert_eq!(report.oversized, 1, "{report:?}");
        assert_eq!(report.replaced, 1, "{report:?}");
        assert_eq!(fruits[0], good, "a fruit within the bound is left alone");
        assert_eq!(fruits.len(), 2, "{fruits:?}");
        let d = fruits[1].sphere.center_distance(&Sphere {
            center: a,
            radius: 0.04,
        });
        assert!(d < 0.002, "centre off by {d}: {:?}", fruits[1].sphere);
        assert!(
            (fruits[1].sphere.radius - 0.04).abs() < 0.002,
            "{:?}",
            fruits[1].sphere
        );
        // A bound that the fruit does not exceed, or no valid typical radius: no change.
        for typical in [0.05, f64::NAN] {
            let mut same = vec![good.clone(), big.clone()];
            let r =
                refit_oversized(&ctx, &mut same, typical, &locate, &SizeParams::default()).unwrap();
            assert_eq!(r, SizeReport::default());
            assert_eq!(same, vec![good.clone(), big.clone()]);
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        for bad in [
            SizeParams {
                max_ratio: 0.9,
                ..SizeParams::default()
            },
            SizeParams {
                keep_share: f64::NAN,
                ..SizeParams::default()
            },
            SizeParams {
                reference_visible: 1.5,
                ..SizeParams::default()
            },
            SizeParams {
                min_references: 0,
                ..SizeParams::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        assert!(SizeParams::default().validate().is_ok());
    }
}
