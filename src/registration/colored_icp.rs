//! Coloured ICP (Park, Zhou & Koltun, "Colored Point Cloud Registration Revisited", ICCV 2017;
//! Open3D `registration_colored_icp`).
//!
//! Why: a fruit is nearly a surface of revolution, so point-to-plane ICP between two turntable
//! frames slides to a near-identity fit — the geometry cannot see a turn about the symmetry
//! axis. The skin's colour (blush, streaks) can. Coloured ICP adds a photometric term to the
//! point-to-plane one, so the turn is pinned by the colour wherever the shape leaves it free.
//!
//! **Target preparation** ([`color_gradients`]): every target point p with normal n and
//! intensity I(p) = (r + g + b)/3 gets a colour gradient d_p, the least-squares solution of
//! d·(q' − p) = I(q) − I(p) over its neighbours q (Hybrid(radius, max_nn), the point itself
//! left out), q' = q projected onto p's tangent plane, plus the row (k − 1)·n·d = 0 that keeps
//! d in the tangent plane (k = the neighbourhood size). Fewer than 4 neighbours: d = 0.
//!
//! **Per iteration** (correspondences as [`super::registration_icp`]: the nearest target point
//! within max_corr): for each pair (s, q) with target normal n, gradient d and intensities
//! I_s, I_q, two residuals
//! - geometric: r_G = (s − q)·n, J_G = [s × n, n], weight λ (`lambda_geometric`);
//! - photometric: C(s) = d·M(s − q) + I_q with M = I − nnᵀ (the target's colour, linearised,
//!   at s projected onto q's tangent plane), r_C = I_s − C(s), J_C = [s × g, g] with
//!   g = −M·d, weight 1 − λ.
//!
//! Gauss–Newton: (JᵀJ)ξ = −Jᵀr (Cholesky, LU fallback; singular → identity), ΔT with
//! R = Rz·Ry·Rx, T ← ΔT·T, and Open3D's stopping rule (|Δfitness| and |Δrmse| below the
//! criteria). The result's fitness and rmse are the point-to-point figures of the last
//! evaluation, as Open3D reports them.

use super::evaluate::{check_max_corr, nearest_within, result_from};
use super::icp::{IcpCriteria, solve_step};
use super::{IDENTITY, RegistrationResult, Transform, check_transform, compose, transform_point};
use crate::error::{Error, Result};
use crate::search::{NeighborIndex, Search};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// Open3D's default weight of the geometric term (`lambda_geometric` = 0.968).
pub const DEFAULT_LAMBDA_GEOMETRIC: f64 = 0.968;

/// The intensity (r + g + b)/3 of every colour, the quantity coloured ICP matches.
pub fn intensities(colors: &[[f64; 3]]) -> Vec<f64> {
    colors.iter().map(|c| (c[0] + c[1] + c[2]) / 3.0).collect()
}

/// Per-point intensity gradients in the tangent plane (module documentation), in parallel.
///
/// `index` is built over `positions`; `normals` are unit length. Open3D uses
/// Hybrid(2·max_corr, 30). Errors: mismatched lengths or an invalid search.
pub fn color_gradients(
    positions: &[[f64; 3]],
    normals: &[[f64; 3]],
    intensity: &[f64],
    index: &NeighborIndex,
    search: Search,
) -> Result<Vec<[f64; 3]>> {
    if normals.len() != positions.len()
        || intensity.len() != positions.len()
        || index.len() != positions.len()
    {
        return Err(Error::InvalidInput(format!(
            "color_gradients: {} points, {} normals, {} intensities, an index over {}",
            positions.len(),
            normals.len(),
            intensity.len(),
            index.len()
        )));
    }
    index.map_neighborhoods(positions, search, |k, nb| {
        let n = Vector3::from(normals[k]);
        if nb.len() < 4 || !n.iter().all(|v| v.is_finite()) {
            return [0.0; 3];
        }
        let p = Vector3::from(positions[k]);
        let ip = intensity[k];
        let mut ata = Matrix3::<f64>::zeros();
        let mut atb = Vector3::<f64>::zeros();
        // Open3D skips the first neighbour (the point itself) and adds (k − 1)·n with b = 0.
        for &(_, j) in &nb[1..] {
            let q = Vector3::from(positions[j as usize]);
            let proj = q - n * (q - p).dot(&n);
            let a = proj - p;
            ata += a * a.transpose();
            atb += a * (intensity[j as usize] - ip);
        }
        let w = (nb.len() - 1) as f64;
        let a = n * w;
        ata += a * a.transpose();
        match ata.cholesky() {
            Some(ch) => {
                let x = ch.solve(&atb);
                if x.iter().all(|v| v.is_finite()) {
                    [x[0], x[1], x[2]]
                } else {
                    [0.0; 3]
                }
            }
            None => [0.0; 3],
        }
    })
}

/// A target cloud prepared for coloured ICP: positions, unit normals, intensities, gradients
/// ([`color_gradients`]) and the neighbour index over the positions, all borrowed.
#[derive(Debug, Clone, Copy)]
pub struct ColoredTarget<'a> {
    /// Target points.
    pub positions: &'a [[f64; 3]],
    /// Unit normals of the target points.
    pub normals: &'a [[f64; 3]],
    /// Intensities of the target points ([`intensities`]).
    pub intensity: &'a [f64],
    /// Intensity gradients of the target points ([`color_gradients`]).
    pub gradients: &'a [[f64; 3]],
    /// Neighbour index over `positions`.
    pub index: &'a NeighborIndex,
}

/// Parameters of [`registration_colored_icp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColoredIcpParams {
    /// Correspondence threshold (metres): pairs need d² < max_corr².
    pub max_correspondence_distance: f64,
    /// Start transform (source → target).
    pub init: Transform,
    /// Weight λ of the geometric term; the photometric one gets 1 − λ. In [0, 1].
    pub lambda_geometric: f64,
    /// Stopping rule (Open3D's).
    pub criteria: IcpCriteria,
}

impl Default for ColoredIcpParams {
    /// 0.02 m, identity start, λ = 0.968, Open3D's criteria (1e-6, 1e-6, 30).
    fn default() -> Self {
        ColoredIcpParams {
            max_correspondence_distance: 0.02,
            init: IDENTITY,
            lambda_geometric: DEFAULT_LAMBDA_GEOMETRIC,
            criteria: IcpCriteria::default(),
        }
    }
}

/// Adds the normal equations of the joint geometric + photometric cost on the current pairs
/// (`moved` = the source already under the current transform) to (JᵀJ, Jᵀr).
fn accumulate(
    moved: &[[f64; 3]],
    source_intensity: &[f64],
    target: &ColoredTarget,
    pairs: &[(usize, usize)],
    lambda: f64,
    (jtj, jtr): (&mut Matrix6<f64>, &mut Vector6<f64>),
) {
    let (sg, sc) = (lambda.sqrt(), (1.0 - lambda).sqrt());
    for &(i, j) in pairs {
        let s = Vector3::from(moved[i]);
        let q = Vector3::from(target.positions[j]);
        let n = Vector3::from(target.normals[j]);
        let d = Vector3::from(target.gradients[j]);
        let c = s.cross(&n);
        let jg = Vector6::new(c[0], c[1], c[2], n[0], n[1], n[2]) * sg;
        let rg = (s - q).dot(&n) * sg;
        *jtj += jg * jg.transpose();
        *jtr += jg * rg;
        let m = Matrix3::identity() - n * n.transpose();
        let g = -(m * d);
        let predicted = d.dot(&(m * (s - q))) + target.intensity[j];
        let rc = (source_intensity[i] - predicted) * sc;
        let cg = s.cross(&g);
        let jc = Vector6::new(cg[0], cg[1], cg[2], g[0], g[1], g[2]) * sc;
        *jtj += jc * jc.transpose();
        *jtr += jc * rc;
    }
}

fn check_lengths(
    source: &[[f64; 3]],
    source_intensity: &[f64],
    target: &ColoredTarget,
) -> Result<()> {
    let nt = target.positions.len();
    if source_intensity.len() != source.len()
        || target.normals.len() != nt
        || target.intensity.len() != nt
        || target.gradients.len() != nt
        || target.index.len() != nt
    {
        return Err(Error::InvalidInput(format!(
            "registration_colored_icp: {} source points with {} intensities; {} target points with {} normals, {} intensities, {} gradients, an index over {}",
            source.len(),
            source_intensity.len(),
            nt,
            target.normals.len(),
            target.intensity.len(),
            target.gradients.len(),
            target.index.len()
        )));
    }
    Ok(())
}

fn check_params(params: &ColoredIcpParams) -> Result<()> {
    check_max_corr(
        params.max_correspondence_distance,
        "registration_colored_icp",
    )?;
    check_transform(&params.init, "registration_colored_icp init")?;
    let lambda = params.lambda_geometric;
    if !(0.0..=1.0).contains(&lambda) {
        return Err(Error::InvalidParameter(format!(
            "registration_colored_icp: lambda_geometric must be in [0, 1], got {lambda}"
        )));
    }
    Ok(())
}

/// Open3D `registration_colored_icp(source, target, max_corr, init, …, lambda_geometric)`
/// on a prepared target (module documentation).
///
/// Errors: a bad threshold or λ outside [0, 1], a non-finite init, or mismatched lengths.
pub fn registration_colored_icp(
    source: &[[f64; 3]],
    source_intensity: &[f64],
    target: &ColoredTarget,
    params: &ColoredIcpParams,
) -> Result<RegistrationResult> {
    check_params(params)?;
    check_lengths(source, source_intensity, target)?;
    let lambda = params.lambda_geometric;
    let max_corr = params.max_correspondence_distance;
    let mut transformation = params.init;
    let mut moved: Vec<[f64; 3]> = source
        .iter()
        .map(|p| transform_point(&transformation, p))
        .collect();
    let (pairs, d2) = nearest_within(&moved, target.index, max_corr)?;
    let mut result = result_from(transformation, source.len(), pairs, &d2);
    for _ in 0..params.criteria.max_iteration {
        let (mut jtj, mut jtr) = (Matrix6::zeros(), Vector6::zeros());
        accumulate(
            &moved,
            source_intensity,
            target,
            &result.correspondences,
            lambda,
            (&mut jtj, &mut jtr),
        );
        let update = solve_step(&jtj, &jtr);
        transformation = compose(&update, &transformation);
        for p in moved.iter_mut() {
            *p = transform_point(&update, p);
        }
        let (pairs, d2) = nearest_within(&moved, target.index, max_corr)?;
        let next = result_from(transformation, source.len(), pairs, &d2);
        let done = params.criteria.converged(&result, &next);
        result = next;
        if done {
            break;
        }
    }
    Ok(result)
}

/// Per pair the moved source and its correspondences, and the pooled result.
type Evaluated = (
    Vec<Vec<[f64; 3]>>,
    Vec<Vec<(usize, usize)>>,
    RegistrationResult,
);

/// One source → target problem of [`registration_colored_icp_joint`].
#[derive(Debug, Clone, Copy)]
pub struct ColoredPair<'a> {
    /// Source points.
    pub source: &'a [[f64; 3]],
    /// Their intensities.
    pub source_intensity: &'a [f64],
    /// The prepared target.
    pub target: ColoredTarget<'a>,
}

/// Coloured ICP for one transform shared by several source → target pairs: the normal
/// equations of every pair are summed before each Gauss–Newton step.
///
/// Why: the consecutive frames of a turntable seen by a fixed camera are all related by the
/// same rotation, so their registrations can be pooled; the photometric evidence of one pair
/// is weak (a few streaks), that of a whole turn is not. The stopping rule and the result's
/// fitness and rmse are over all pairs' correspondences together (the result lists no
/// correspondences).
///
/// Errors: as [`registration_colored_icp`], and no pairs.
pub fn registration_colored_icp_joint(
    pairs: &[ColoredPair],
    params: &ColoredIcpParams,
) -> Result<RegistrationResult> {
    check_params(params)?;
    if pairs.is_empty() {
        return Err(Error::InvalidInput(
            "registration_colored_icp_joint: no pairs".into(),
        ));
    }
    for p in pairs {
        check_lengths(p.source, p.source_intensity, &p.target)?;
    }
    let lambda = params.lambda_geometric;
    let max_corr = params.max_correspondence_distance;
    let n_source: usize = pairs.iter().map(|p| p.source.len()).sum();
    let evaluate = |t: &Transform| -> Result<Evaluated> {
        let mut moved_all = Vec::with_capacity(pairs.len());
        let mut corr = Vec::with_capacity(pairs.len());
        let mut d2_all = Vec::new();
        let mut count = 0;
        for p in pairs {
            let moved: Vec<[f64; 3]> = p.source.iter().map(|x| transform_point(t, x)).collect();
            let (c, d2) = nearest_within(&moved, p.target.index, max_corr)?;
            count += c.len();
            d2_all.extend(d2);
            moved_all.push(moved);
            corr.push(c);
        }
        let mut r = result_from(*t, n_source, vec![(0, 0); count], &d2_all);
        r.correspondences.clear();
        Ok((moved_all, corr, r))
    };
    let mut transformation = params.init;
    let (mut moved, mut corr, mut result) = evaluate(&transformation)?;
    for _ in 0..params.criteria.max_iteration {
        let (mut jtj, mut jtr) = (Matrix6::zeros(), Vector6::zeros());
        for ((p, m), c) in pairs.iter().zip(&moved).zip(&corr) {
            accumulate(
                m,
                p.source_intensity,
                &p.target,
                c,
                lambda,
                (&mut jtj, &mut jtr),
            );
        }
        // ΔT is estimated on the moved sources: T ← ΔT·T.
        let update = solve_step(&jtj, &jtr);
        transformation = compose(&update, &transformation);
        let next;
        (moved, corr, next) = evaluate(&transformation)?;
        let done = params.criteria.converged(&result, &next);
        result = next;
        if done {
            break;
        }
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registration::icp::{IcpEstimation, IcpParams, registration_icp};
    use crate::registration::{Axis, rotation_angle_deg};

    /// The colour pattern on the unit sphere: smooth, varying with longitude.
    fn paint(x: &[f64; 3]) -> f64 {
        let lon = x[1].atan2(x[0]);
        let r = (x[0] * x[0] + x[1] * x[1]).sqrt();
        0.5 + 0.3 * (3.0 * lon).sin() * r + 0.1 * (2.0 * lon + 3.0 * x[2]).cos()
    }

    /// n points of the unit sphere (a perfect surface of revolution about z) on a Fibonacci
    /// lattice turned by `offset` radians about z (deterministic), with their normals.
    fn sphere(n: usize, offset: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let p: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let phi = golden * i as f64 + offset;
                [r * phi.cos(), r * phi.sin(), z]
            })
            .collect();
        (p.clone(), p)
    }

    fn textured_sphere(n: usize) -> (Vec<[f64; 3]>, Vec<[f64; 3]>, Vec<f64>) {
        let (p, n) = sphere(n, 0.0);
        let c = p.iter().map(paint).collect();
        (p, n, c)
    }

    #[test]
    fn recovers_a_turn_about_the_symmetry_axis_that_point_to_plane_cannot() {
        let (src, _, src_i) = textured_sphere(6000);
        let turn = Axis {
            point: [0.0; 3],
            direction: [0.0, 0.0, 1.0],
        }
        .rotation(10f64.to_radians());
        let back = Axis {
            point: [0.0; 3],
            direction: [0.0, 0.0, 1.0],
        }
        .rotation(-10f64.to_radians());
        // The target is the same painted sphere turned by 10° (the true source → target
        // transform is `turn`), sampled on a different lattice so that no point lines up.
        let (tgt, tgt_n) = sphere(6100, 0.3);
        let tgt_i: Vec<f64> = tgt
            .iter()
            .map(|x| paint(&transform_point(&back, x)))
            .collect();
        let index = NeighborIndex::new(&tgt).unwrap();
        let grads = color_gradients(
            &tgt,
            &tgt_n,
            &tgt_i,
            &index,
            Search::Hybrid {
                radius: 0.2,
                max_nn: 30,
            },
        )
        .unwrap();
        let target = ColoredTarget {
            positions: &tgt,
            normals: &tgt_n,
            intensity: &tgt_i,
            gradients: &grads,
            index: &index,
        };
        let plane = registration_icp(
            &src,
            &tgt,
            Some(&tgt_n),
            &index,
            &IcpParams {
                max_correspondence_distance: 0.1,
                estimation: IcpEstimation::PointToPlane,
                ..Default::default()
            },
        )
        .unwrap();
        let plane_err = rotation_angle_deg(&plane.transformation, &turn);
        let mut t = IDENTITY;
        for (max_corr, iters) in [(0.1, 50), (0.05, 30)] {
            t = registration_colored_icp(
                &src,
                &src_i,
                &target,
                &ColoredIcpParams {
                    max_correspondence_distance: max_corr,
                    init: t,
                    criteria: IcpCriteria {
                        max_iteration: iters,
                        ..Default::default()
                    },
                    ..Default::default()
                },
            )
            .unwrap()
            .transformation;
        }
        let color_err = rotation_angle_deg(&t, &turn);
        println!("point-to-plane error {plane_err}°, coloured ICP error {color_err}°");
        // Point-to-plane stays near the start (the sphere fits itself at every turn).
        assert!(plane_err > 9.0, "point-to-plane error {plane_err}°");
        assert!(color_err < 0.1, "coloured ICP error {color_err}°");
    }

    #[test]
    fn bad_parameters_are_typed_errors() {
        let (p, n, i) = textured_sphere(50);
        let index = NeighborIndex::new(&p).unwrap();
        let g = vec![[0.0; 3]; p.len()];
        let target = ColoredTarget {
            positions: &p,
            normals: &n,
            intensity: &i,
            gradients: &g,
            index: &index,
        };
        let bad = ColoredIcpParams {
            lambda_geometric: 1.5,
            ..Default::default()
        };
        assert!(registration_colored_icp(&p, &i, &target, &bad).is_err());
        assert!(registration_colored_icp(&p, &i[1..], &target, &Default::default()).is_err());
    }
}
