//! How much of a fruit the sensor saw: the fraction of the fitted sphere's silhouette (its
//! outline as seen from the viewpoint) that the fruit's own points cover.
//!
//! The silhouette of a sphere seen from a viewpoint is (to first order in r/d) the disk of
//! radius r centred on c, in the plane orthogonal to the viewing ray. Every inlier is projected
//! onto that plane and normalised by r, so the fruit becomes a set of points in the unit disk.
//! The disk is split into equal-area polar cells (rings at √(k/K), S sectors each) and the
//! estimate is the fraction of cells holding at least one point. The cell count follows the
//! point count (about one cell per [`VisibilityParams::points_per_cell`] points, so a covered
//! cell expects that many points whatever the fraction seen, and empty cells mean occlusion,
//! not sparse sampling). The outer rim beyond [`VisibilityParams::rim`] is left out: a depth
//! sensor loses the returns at grazing incidence there even when nothing occludes the fruit.
//!
//! The synthetic ground truth (`synth::orchard::AppleTruth::visible_fraction`) is the same
//! quantity measured in pixels, so the estimate can be checked against it.

use super::sphere::Sphere;

/// Settings of [`visible_fraction`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisibilityParams {
    /// Target number of points per cell of a fully seen fruit region. Default 4 (a covered
    /// cell is then empty by chance with probability e⁻⁴ ≈ 2 %).
    pub points_per_cell: f64,
    /// Fewest cells. Default 12.
    pub min_cells: usize,
    /// Most cells. Default 256.
    pub max_cells: usize,
    /// Normalised silhouette radius beyond which cells are ignored (grazing dropout).
    /// Default 0.95 (incidence 72°, where the Kinect model starts to lose returns).
    pub rim: f64,
}

impl Default for VisibilityParams {
    fn default() -> Self {
        VisibilityParams {
            points_per_cell: 4.0,
            min_cells: 12,
            max_cells: 256,
            rim: 0.95,
        }
    }
}

fn normalize(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Estimated fraction (in [0, 1]) of the silhouette of `sphere`, seen from `viewpoint`, that
/// the points `points[idx]` cover. 0 with no points, or when the viewpoint is inside the sphere.
pub fn visible_fraction(
    points: &[[f64; 3]],
    idx: &[usize],
    sphere: &Sphere,
    viewpoint: [f64; 3],
    params: &VisibilityParams,
) -> f64 {
    let c = sphere.center;
    let r = sphere.radius;
    let view = [
        c[0] - viewpoint[0],
        c[1] - viewpoint[1],
        c[2] - viewpoint[2],
    ];
    if idx.is_empty() || r.is_nan() || r <= 0.0 || dot(view, view) <= r * r {
        return 0.0;
    }
    let Some(w) = normalize(view) else {
        return 0.0;
    };
    // Any vector not parallel to w gives the plane's basis.
    let helper = if w[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let Some(e1) = normalize(cross(w, helper)) else {
        return 0.0;
    };
    let e2 = cross(w, e1);
    let n_cells = ((idx.len() as f64 / params.points_per_cell.max(1e-9)).round() as usize).clamp(
        params.min_cells.max(1),
        params.max_cells.max(params.min_cells.max(1)),
    );
    // K rings × S sectors ≈ n_cells with roughly square cells: S ≈ 2π·K·(mean ring radius)/Δr,
    // which for equal-area rings gives S ≈ π·K… use S = max(4, round(n/K)), K = round(√(n/π)).
    let rings = ((n_cells as f64 / std::f64::consts::PI).sqrt().round() as usize).max(1);
    let sectors = (n_cells as f64 / rings as f64).round().max(4.0) as usize;
    let rim2 = params.rim.clamp(0.05, 1.0).powi(2);
    let mut covered = vec![false; rings * sectors];
    for &i in idx {
        let Some(p) = points.get(i) else {
            continue;
        };
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let u = dot(d, e1) / r;
        let v = dot(d, e2) / r;
        let rho2 = u * u + v * v;
        if !rho2.is_finite() || rho2 >= rim2 {
            continue;
        }
        // Equal-area rings in the rim disk: ring k covers ρ²/rim² ∈ [k/K, (k+1)/K).
        let ring = ((rho2 / rim2 * rings as f64) as usize).min(rings - 1);
        let angle = v.atan2(u) + std::f64::consts::PI;
        let sector = ((angle / std::f64::consts::TAU * sectors as f64) as usize).min(sectors - 1);
        covered[ring * sectors + sector] = true;
    }
    covered.iter().filter(|&&b| b).count() as f64 / covered.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on the near hemisphere of a sphere seen from the origin, on a fine grid of
    /// projected positions; `keep` decides which projected positions survive.
    fn hemisphere(s: &Sphere, keep: impl Fn(f64, f64) -> bool) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        let n = 40;
        for a in 0..n {
            for b in 0..n {
                let u = (a as f64 + 0.5) / n as f64 * 2.0 - 1.0;
                let v = (b as f64 + 0.5) / n as f64 * 2.0 - 1.0;
                if u * u + v * v >= 1.0 || !keep(u, v) {
                    continue;
                }
                let h = (1.0 - u * u - v * v).sqrt();
                // Viewing along +z: the near side has z = c − r·h.
                out.push([
                    s.center[0] + s.radius * u,
                    s.center[1] + s.radius * v,
                    s.center[2] - s.radius * h,
                ]);
            }
        }
        out
    }

    #[test]
    fn full_half_and_empty_views() {
        let s = Sphere {
            center: [0.0, 0.0, 1.0],
            radius: 0.04,
        };
        let p = VisibilityParams::default();
        let full = hemisphere(&s, |_, _| true);
        let idx: Vec<usize> = (0..full.len()).collect();
        let f = visible_fraction(&full, &idx, &s, [0.0; 3], &p);
        assert!(f > 0.97, "full view {f}");
        let half = hemisphere(&s, |u, _| u < 0.0);
        let idx: Vec<usize> = (0..half.len()).collect();
        let h = visible_fraction(&half, &idx, &s, [0.0; 3], &p);
        assert!((h - 0.5).abs() < 0.08, "half view {h}");
        assert_eq!(visible_fraction(&half, &[], &s, [0.0; 3], &p), 0.0);
        // Viewpoint inside the sphere.
        assert_eq!(visible_fraction(&half, &idx, &s, [0.0, 0.0, 1.0], &p), 0.0);
    }
}
