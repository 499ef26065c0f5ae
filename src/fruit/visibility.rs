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

use rayon::prelude::*;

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

/// Settings of the line-of-sight test ([`SightIndex::seen_through`]): a fitted fruit is solid,
/// so the sensor cannot have seen any point *behind* its front surface along a ray that crosses
/// it. A sphere fitted to leaves, twigs or a concave patch has scan points inside or behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeeThroughParams {
    /// The tested ball's radius as a fraction of the fruit's radius. It keeps the fruit's limb
    /// (grazing dropout, flying pixels, a few millimetres of fit error) out of the test.
    /// Default 0.5 (0.7 also rejected true apples whose RANSAC sphere is off by a few mm, on
    /// the colour path of the fruits experiment's first two scenes).
    pub shrink: f64,
    /// Depth tolerance (metres) beyond the tested ball's entry point before a point counts as
    /// seen through the fruit (the fruit's own noisy points lie in front of it). Default 0.01.
    pub margin: f64,
    /// A fruit is rejected when more than `max_fraction` × its inlier count (and more than
    /// `min_allowed`) points were seen through it. Default 0.05.
    pub max_fraction: f64,
    /// Points seen through a fruit that are always tolerated (stray flying pixels). Default 3.
    pub min_allowed: usize,
    /// Angular cell size (radians) of the index. Default 0.005 (5 mm at 1 m).
    pub cell: f64,
}

impl Default for SeeThroughParams {
    fn default() -> Self {
        SeeThroughParams {
            shrink: 0.5,
            margin: 0.01,
            max_fraction: 0.05,
            min_allowed: 3,
            cell: 0.005,
        }
    }
}

impl SeeThroughParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> crate::error::Result<()> {
        let ok = self.shrink > 0.0
            && self.shrink <= 1.0
            && self.margin.is_finite()
            && self.margin >= 0.0
            && self.max_fraction.is_finite()
            && self.max_fraction >= 0.0
            && self.cell.is_finite()
            && self.cell > 1e-5;
        if ok {
            Ok(())
        } else {
            Err(crate::error::Error::InvalidParameter(format!(
                "see-through test: shrink in (0, 1], margin and max_fraction >= 0, cell > 1e-5 rad; got {self:?}"
            )))
        }
    }
}

/// Every point of a single-viewpoint scan binned by its viewing direction (azimuth about the
/// viewing axis +z, elevation), so that the points whose rays cross a given sphere are found
/// without scanning the cloud. Built once per scan; queries are read-only (shareable across
/// threads). Only meaningful for a scan taken from one viewpoint (a depth image, a synthetic
/// view); a merged multi-view cloud has points behind every fruit.
#[derive(Debug, Clone)]
pub struct SightIndex<'a> {
    points: &'a [[f64; 3]],
    viewpoint: [f64; 3],
    cell: f64,
    az0: f64,
    el0: f64,
    n_az: usize,
    n_el: usize,
    /// CSR offsets into `order`, one per cell plus one.
    start: Vec<u32>,
    order: Vec<u32>,
}

fn direction(p: &[f64; 3], v: [f64; 3]) -> Option<(f64, f64)> {
    let d = [p[0] - v[0], p[1] - v[1], p[2] - v[2]];
    let n = dot(d, d).sqrt();
    (n > 0.0 && n.is_finite()).then(|| (d[0].atan2(d[2]), (d[1] / n).clamp(-1.0, 1.0).asin()))
}

impl<'a> SightIndex<'a> {
    /// Whether this index bins exactly `points` (the same slice) seen from `viewpoint` in cells
    /// of `cell` radians, so that a caller may reuse it instead of building another.
    pub fn built_for(&self, points: &[[f64; 3]], viewpoint: [f64; 3], cell: f64) -> bool {
        std::ptr::eq(self.points, points) && self.viewpoint == viewpoint && self.cell == cell
    }

    /// `given` when it was built for exactly these `points`, `viewpoint` and `cell`
    /// ([`Self::built_for`]), else a new index kept in `own`: callers that may be handed the
    /// scan's shared index reuse it and build one only when they must.
    pub fn reuse_or_build<'s>(
        given: Option<&'s SightIndex<'a>>,
        own: &'s mut Option<SightIndex<'a>>,
        points: &'a [[f64; 3]],
        viewpoint: [f64; 3],
        cell: f64,
    ) -> &'s SightIndex<'a> {
        match given {
            Some(x) if x.built_for(points, viewpoint, cell) => x,
            _ => own.insert(SightIndex::new(points, viewpoint, cell)),
        }
    }

    /// Bins every finite point of `points` seen from `viewpoint` into cells of `cell` radians.
    pub fn new(points: &'a [[f64; 3]], viewpoint: [f64; 3], cell: f64) -> SightIndex<'a> {
        let cell = if cell.is_finite() && cell > 1e-5 {
            cell
        } else {
            0.005
        };
        // Two transcendental calls per point: in parallel (the index is built once per scan).
        let dirs: Vec<Option<(f64, f64)>> = points
            .par_iter()
            .with_min_len(4096)
            .map(|p| direction(p, viewpoint))
            .collect();
        let (mut az0, mut az1, mut el0, mut el1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(a, e) in dirs.iter().flatten() {
            az0 = az0.min(a);
            az1 = az1.max(a);
            el0 = el0.min(e);
            el1 = el1.max(e);
        }
        if az0 > az1 {
            return SightIndex {
                points,
                viewpoint,
                cell,
                az0: 0.0,
                el0: 0.0,
                n_az: 0,
                n_el: 0,
                start: vec![0],
                order: Vec::new(),
            };
        }
        let n_az = ((az1 - az0) / cell) as usize + 1;
        let n_el = ((el1 - el0) / cell) as usize + 1;
        let cell_of = |a: f64, e: f64| {
            let i = (((a - az0) / cell) as usize).min(n_az - 1);
            let j = (((e - el0) / cell) as usize).min(n_el - 1);
            j * n_az + i
        };
        let mut start = vec![0u32; n_az * n_el + 1];
        for &(a, e) in dirs.iter().flatten() {
            start[cell_of(a, e) + 1] += 1;
        }
        for k in 1..start.len() {
            start[k] += start[k - 1];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; start[start.len() - 1] as usize];
        for (i, d) in dirs.iter().enumerate() {
            if let Some((a, e)) = d {
                let c = cell_of(*a, *e);
                order[fill[c] as usize] = i as u32;
                fill[c] += 1;
            }
        }
        SightIndex {
            points,
            viewpoint,
            cell,
            az0,
            el0,
            n_az,
            n_el,
            start,
            order,
        }
    }

    /// How many scan points lie behind the front surface of the ball (centre `sphere.center`,
    /// radius `shrink`·`sphere.radius`) by more than `margin`, along their own viewing ray: points
    /// the sensor could not have seen if the fruit were there. 0 when the viewpoint is inside.
    pub fn seen_through(&self, sphere: &Sphere, shrink: f64, margin: f64) -> usize {
        let v = self.viewpoint;
        let c = [
            sphere.center[0] - v[0],
            sphere.center[1] - v[1],
            sphere.center[2] - v[2],
        ];
        let rs = shrink * sphere.radius;
        let dist2 = dot(c, c);
        if self.n_az == 0 || rs.is_nan() || rs <= 0.0 || dist2 <= rs * rs || !dist2.is_finite() {
            return 0;
        }
        let dist = dist2.sqrt();
        let Some((ca, ce)) = direction(&sphere.center, v) else {
            return 0;
        };
        let alpha = (rs / dist).asin();
        let e_lo = ce - alpha;
        let e_hi = ce + alpha;
        let cos_min = e_lo.abs().max(e_hi.abs()).min(1.5).cos().max(0.05);
        let half_az = (alpha / cos_min).min(std::f64::consts::PI);
        let bin = |x: f64, x0: f64, n: usize| -> usize {
            let k = ((x - x0) / self.cell).floor();
            if k > 0.0 { (k as usize).min(n - 1) } else { 0 }
        };
        let (i0, i1) = (
            bin(ca - half_az, self.az0, self.n_az),
            bin(ca + half_az, self.az0, self.n_az),
        );
        let (j0, j1) = (
            bin(e_lo, self.el0, self.n_el),
            bin(e_hi, self.el0, self.n_el),
        );
        let mut count = 0;
        for j in j0..=j1 {
            for i in i0..=i1 {
                let k = j * self.n_az + i;
                for &q in &self.order[self.start[k] as usize..self.start[k + 1] as usize] {
                    let p = &self.points[q as usize];
                    let d = [p[0] - v[0], p[1] - v[1], p[2] - v[2]];
                    let len = dot(d, d).sqrt();
                    if len <= 0.0 {
                        continue;
                    }
                    let t_ca = dot(d, c) / len;
                    if t_ca <= 0.0 {
                        continue;
                    }
                    let h2 = dist2 - t_ca * t_ca;
                    if h2 >= rs * rs {
                        continue;
                    }
                    let t_in = t_ca - (rs * rs - h2).sqrt();
                    if len > t_in + margin {
                        count += 1;
                    }
                }
            }
        }
        count
    }

    /// True when the fruit passes the line-of-sight test of `params` with `inliers` supporting
    /// points.
    pub fn accepts(&self, sphere: &Sphere, inliers: usize, params: &SeeThroughParams) -> bool {
        let allowed = (params.max_fraction * inliers as f64)
            .floor()
            .max(params.min_allowed as f64) as usize;
        self.seen_through(sphere, params.shrink, params.margin) <= allowed
    }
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

    #[test]
    fn points_behind_a_fruit_are_seen_through() {
        let s = Sphere {
            center: [0.0, 0.0, 1.0],
            radius: 0.04,
        };
        let mut pts = hemisphere(&s, |_, _| true);
        let own = pts.len();
        // A leaf in front of the fruit and a wall far beside it are allowed.
        pts.push([0.0, 0.0, 0.9]);
        pts.push([0.2, 0.0, 1.5]);
        let idx = SightIndex::new(&pts, [0.0; 3], 0.005);
        let p = SeeThroughParams::default();
        assert_eq!(idx.seen_through(&s, p.shrink, p.margin), 0);
        assert!(idx.accepts(&s, own, &p));
        // A wall straight behind it could not have been seen: 25 points through the fruit.
        for a in 0..5 {
            for b in 0..5 {
                pts.push([(a as f64 - 2.0) * 0.005, (b as f64 - 2.0) * 0.005, 1.3]);
            }
        }
        let idx = SightIndex::new(&pts, [0.0; 3], 0.005);
        assert_eq!(idx.seen_through(&s, p.shrink, p.margin), 25);
        assert!(!idx.accepts(&s, 100, &p));
        // The far (concave) side of a sphere fitted to a patch is behind its front surface.
        let back: Vec<[f64; 3]> = hemisphere(&s, |_, _| true)
            .iter()
            .map(|q| [q[0], q[1], 2.0 * s.center[2] - q[2]])
            .collect();
        // The points are uniform in projected position, so about shrink² (a quarter) of them
        // fall in the cone of the shrunk ball, all behind its front: the patch is rejected.
        let idx = SightIndex::new(&back, [0.0; 3], 0.005);
        let n = idx.seen_through(&s, p.shrink, p.margin);
        assert!(n > back.len() / 5, "{n} of {}", back.len());
        assert!(!idx.accepts(&s, back.len(), &p));
    }
}
