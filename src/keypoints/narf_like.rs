//! Point-based NARF-like keypoints for unorganised clouds (ALGORITHMS.md §4.2 option B), the
//! project default: the NARF interest value of Steder et al. computed on neighbourhoods of the
//! cloud instead of pixels of a range image, so no sensor pose or image is needed.
//!
//! 1. **Borders** (PCL `BoundaryEstimation`): the neighbours within `border_radius` are projected
//!    on the tangent plane; a point is a border point when the largest angular gap between them
//!    exceeds `border_angle` (π/2). Its border direction bisects that gap (it points into empty
//!    space).
//! 2. **Surface change**: 1 with the border direction on borders; elsewhere sqrt(λ_max) of the
//!    covariance (about the mean, 1/n) of the neighbours' normals, with the eigenvector of λ_max
//!    as direction (§4.1.2 g).
//! 3. **Interest**: over J = Radius(support/2) ∪ Knn(9), without the point itself, the NARF
//!    negative and positive scores (§4.1.3) with "pixel distance < 2" read as "among the 9
//!    nearest", an 18-cell histogram of direction angles in the view frame of the point, and
//!    I = neg · sqrt(max h1·h2·δ).
//! 4. **Selection**: I ≥ min_interest_value and no strictly larger I among the 9 nearest, then a
//!    greedy minimum distance of `min_distance_between_interest_points · support_size`.
//!
//! Everything is deterministic and independent of the point order (neighbour ties are broken by
//! position, never by index, where it matters: sorting candidates uses (I, position)).

use super::KeypointParams;
use crate::cloud::PointCloud;
use crate::error::Result;
use crate::normals::eigen3::sym_eigen3;
use crate::normals::{NormalParams, Orientation, estimate_normals};
use crate::search::{NeighborIndex, Search};
use crate::vec3::{cross, dot, sub};

type V3 = [f64; 3];

fn normalize(a: V3) -> Option<V3> {
    let l = dot(a, a).sqrt();
    (l > 0.0 && l.is_finite()).then(|| a.map(|v| v / l))
}
fn finite(a: &V3) -> bool {
    a.iter().all(|v| v.is_finite())
}

/// Per-point surface change: score in [0, 1] and a unit direction (zero when undefined).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceChange {
    /// 1 on borders, sqrt(λ_max) of the normal covariance elsewhere, 0 when undefined.
    pub score: f64,
    /// Border direction or main principal curvature direction.
    pub direction: V3,
    /// True when the point passed the border test.
    pub border: bool,
}

/// Largest angular gap between the tangent-plane projections of `nbrs - p` (PCL
/// `BoundaryEstimation::isBoundaryPoint`) and the unit vector bisecting it. `None` when no
/// neighbour differs from `p`.
pub fn largest_gap(p: V3, n: V3, nbrs: impl Iterator<Item = V3>) -> Option<(f64, V3)> {
    // e1: any unit vector perpendicular to n (the axis least aligned with n, made orthogonal).
    let a = if n[0].abs() <= n[1].abs() && n[0].abs() <= n[2].abs() {
        [1.0, 0.0, 0.0]
    } else if n[1].abs() <= n[2].abs() {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let e1 = normalize(cross(n, a))?;
    let e2 = cross(n, e1);
    let mut angles: Vec<f64> = nbrs
        .filter_map(|q| {
            let d = sub(q, p);
            (d != [0.0; 3]).then(|| dot(d, e2).atan2(dot(d, e1)))
        })
        .collect();
    if angles.is_empty() {
        return None;
    }
    angles.sort_by(f64::total_cmp);
    let mut best = 2.0 * std::f64::consts::PI - angles[angles.len() - 1] + angles[0];
    let mut start = angles[angles.len() - 1];
    for w in angles.windows(2) {
        let g = w[1] - w[0];
        if g > best {
            best = g;
            start = w[0];
        }
    }
    let mid = start + 0.5 * best;
    let (s, c) = mid.sin_cos();
    let dir = [
        c * e1[0] + s * e2[0],
        c * e1[1] + s * e2[1],
        c * e1[2] + s * e2[2],
    ];
    Some((best, dir))
}

/// Surface change of every point (steps 1–2). `normals` must be oriented consistently (toward
/// the sensor); NaN normals give score 0.
pub fn surface_changes(
    positions: &[V3],
    normals: &[V3],
    index: &NeighborIndex,
    border_radius: f64,
    border_angle: f64,
) -> Result<Vec<SurfaceChange>> {
    let none = SurfaceChange {
        score: 0.0,
        direction: [0.0; 3],
        border: false,
    };
    index.map_neighborhoods(positions, Search::Radius(border_radius), |i, nb| {
        let p = positions[i];
        let n = normals[i];
        if !finite(&n) || nb.len() < 3 {
            return none;
        }
        let others = nb
            .iter()
            .filter(|&&(_, j)| j as usize != i)
            .map(|&(_, j)| positions[j as usize]);
        if let Some((gap, dir)) = largest_gap(p, n, others)
            && gap > border_angle
        {
            return SurfaceChange {
                score: 1.0,
                direction: dir,
                border: true,
            };
        }
        // Normal covariance about the mean, 1/n.
        let mut mean = [0.0; 3];
        let mut cnt = 0usize;
        for &(_, j) in nb {
            let m = normals[j as usize];
            if finite(&m) {
                for a in 0..3 {
                    mean[a] += m[a];
                }
                cnt += 1;
            }
        }
        if cnt < 3 {
            return none;
        }
        let k = cnt as f64;
        mean = mean.map(|v| v / k);
        let mut c = [[0.0; 3]; 3];
        for &(_, j) in nb {
            let m = normals[j as usize];
            if !finite(&m) {
                continue;
            }
            let d = sub(m, mean);
            for a in 0..3 {
                for b in a..3 {
                    c[a][b] += d[a] * d[b];
                }
            }
        }
        for a in 0..3 {
            for b in a..3 {
                c[a][b] /= k;
                c[b][a] = c[a][b];
            }
        }
        let e = sym_eigen3(&c);
        let score = e.values[2].max(0.0).sqrt();
        match normalize(e.vectors[2]) {
            Some(direction) if score.is_finite() => SurfaceChange {
                score,
                direction,
                border: false,
            },
            _ => none,
        }
    })
}

/// Histogram cell (0..18) of a direction `d` seen from the view frame (x', y') of a point.
fn angle_cell(x_axis: V3, y_axis: V3, d: V3) -> Option<usize> {
    let (ux, uy) = (dot(x_axis, d), dot(y_axis, d));
    let l = (ux * ux + uy * uy).sqrt();
    if l <= 0.0 || !l.is_finite() {
        return None;
    }
    let cx = (ux / l).clamp(-1.0, 1.0);
    let two = 2.0 * cx.acos();
    // wrap into [−π, π)
    let wrapped = if two >= std::f64::consts::PI {
        two - 2.0 * std::f64::consts::PI
    } else {
        two
    };
    let psi = 0.5 * wrapped;
    let cell = ((psi + std::f64::consts::FRAC_PI_2) / std::f64::consts::PI * 18.0).floor();
    Some((cell.max(0.0) as usize).min(17))
}

/// The NARF angle-change value of an 18-cell histogram: sqrt(max h1·h2·δ(c1, c2)).
pub fn angle_change(hist: &[f64; 18]) -> f64 {
    let mut best = 0.0f64;
    for c1 in 0..17 {
        if hist[c1] == 0.0 {
            continue;
        }
        for c2 in c1 + 1..18 {
            if hist[c2] == 0.0 {
                continue;
            }
            let t = 2.0 * (c2 - c1) as f64 / 18.0;
            let delta = if t <= 1.0 { t } else { 2.0 - t };
            best = best.max(hist[c1] * hist[c2] * delta);
        }
    }
    best.sqrt()
}

/// NARF-like keypoints of `positions` (indices, strongest first). `normals`, when given, must
/// have one entry per position; when `None` they are estimated here with
/// [`NormalParams::default`] oriented toward `sensor`.
pub fn narf_like_keypoints(
    positions: &[V3],
    normals: Option<&[V3]>,
    sensor: V3,
    params: &KeypointParams,
) -> Result<Vec<usize>> {
    if positions.is_empty() {
        return Ok(Vec::new());
    }
    let index = NeighborIndex::new(positions)?;
    let estimated;
    let normals: Vec<V3> = match normals {
        Some(n) => n
            .iter()
            .zip(positions)
            .map(|(&m, &p)| {
                if finite(&m) && dot(m, sub(sensor, p)) < 0.0 {
                    m.map(|v| -v)
                } else {
                    m
                }
            })
            .collect(),
        None => {
            let mut cloud = PointCloud::from_positions(positions.to_vec());
            cloud.viewpoint = Some(sensor);
            let np = NormalParams {
                orientation: Orientation::TowardViewpoint(sensor),
                ..NormalParams::default()
            };
            estimated = estimate_normals(&cloud, &index, &np)?;
            estimated.normals.clone()
        }
    };
    let sc = surface_changes(
        positions,
        &normals,
        &index,
        params.border_radius,
        params.border_angle,
    )?;
    let r = 0.5 * params.support_size;
    let k = params.immediate_neighbors;
    let o = params.optimal_distance_to_high_surface_change;
    let min_sc = params.min_surface_change_score;
    let knn = index.neighborhoods(positions, Search::Knn(k))?;
    let interest: Vec<f64> = index.map_neighborhoods(positions, Search::Radius(r), |i, nb| {
        let p = positions[i];
        let Some(z) = normalize(sub(p, sensor)).or_else(|| normalize(normals[i])) else {
            return 0.0;
        };
        let Some(x_axis) = normalize(cross([0.0, -1.0, 0.0], z)) else {
            return 0.0;
        };
        let y_axis = cross(z, x_axis);
        let near = knn.indices_of(i);
        let mut hist = [0.0f64; 18];
        let mut neg = 1.0f64;
        let mut visit = |j: usize, immediate: bool| {
            if j == i {
                return;
            }
            let s = sc[j].score;
            if s < min_sc || s <= 0.0 {
                return;
            }
            let f = dot(sub(positions[j], p), sub(positions[j], p)).sqrt() / r;
            let n_q = (1.0 - 0.5 * s * (1.0 - f / o).max(0.0)).powi(2);
            let pos = if immediate { s } else { s * (1.0 - f) };
            if let Some(c) = angle_cell(x_axis, y_axis, sc[j].direction) {
                hist[c] = hist[c].max(pos);
            }
            neg = neg.min(n_q);
        };
        for &(_, j) in nb {
            let j = j as usize;
            visit(j, near.contains(&(j as u32)));
        }
        // Immediate neighbours outside the radius.
        for (&j, &d2) in near.iter().zip(knn.sq_dists_of(i)) {
            if d2 >= r * r {
                visit(j as usize, true);
            }
        }
        neg * angle_change(&hist)
    })?;
    // Candidates: interest ≥ threshold and a (non-strict) maximum among the kNN.
    let mut cand: Vec<usize> = (0..positions.len())
        .filter(|&i| {
            interest[i] >= params.min_interest_value
                && interest[i] > 0.0
                && knn
                    .indices_of(i)
                    .iter()
                    .all(|&j| interest[j as usize] <= interest[i])
        })
        .collect();
    // Strongest first; ties by position so the result does not depend on the point order.
    cand.sort_by(|&a, &b| {
        interest[b].total_cmp(&interest[a]).then_with(|| {
            let (pa, pb) = (positions[a], positions[b]);
            pa[0]
                .total_cmp(&pb[0])
                .then(pa[1].total_cmp(&pb[1]))
                .then(pa[2].total_cmp(&pb[2]))
        })
    });
    let min_d2 = (params.min_distance_between_interest_points * params.support_size).powi(2);
    let mut out: Vec<usize> = Vec::new();
    for c in cand {
        if let Some(cap) = params.max_keypoints
            && out.len() >= cap
        {
            break;
        }
        let pc = positions[c];
        if out.iter().all(|&a| {
            let d = sub(positions[a], pc);
            dot(d, d) >= min_d2
        }) {
            out.push(c);
        }
    }
    Ok(out)
}
