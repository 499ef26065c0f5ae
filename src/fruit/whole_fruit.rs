//! The whole fruit's least-squares sphere from one partial view (issue 7 item 5, the YCB
//! check): the radius of the sphere best fitted to the *whole* fruit surface, which is what
//! the YCB oracle reports, estimated from the points one view saw.
//!
//! **Why.** On the YCB apple's side views (views 0 and 1 look horizontally, +z up) the
//! least-squares sphere of the exact visible surface is +1.58 / +1.63 mm larger than the whole
//! mesh's (`tests/fruit_locate.rs`), and our sphere fit is within 0.27 mm of it: a sphere fitted
//! to the side of that apple is larger than the whole apple's. The view's residual pattern
//! ([`patch_shape`]) says why: the points near the top and bottom of the silhouette lie
//! *outside* the fitted sphere (coefficient of w², w the vertical direction across the view,
//! +5.17 / +3.66 mm, the horizontal one −1.64 / −1.37 mm): the plastic apple has broad
//! shoulders, and its stalk cavity and calyx, which pull the whole fruit's sphere in, face
//! away from a side view.
//!
//! **The generator's apples do not show that bias; they show the opposite.** Measured with
//! `cargo run --release --example whole_fruit -- --apples 100 --seed S --step 2.5 [--noise
//! 0.0015]` (experiments/whole_fruit.rs: `synth::apple::Apple::random` apples, Fuji diameters,
//! the stalk axis up with the orchard's jitter, 20 000 area-weighted surface samples as the YCB
//! oracle takes them, camera 0.4 m from the centre at a random azimuth, visible = facing the
//! camera and first hit of its ray), visible sphere minus whole-surface sphere, seed 50000,
//! no noise (mean ± sd over 100 apples): at elevation −60° +2.52 ± 0.85 mm, −30° +0.32 ± 0.64,
//! 0° −1.00 ± 0.43 (−2.4 % of the radius), +30° +0.03 ± 0.93, +60° +3.44 ± 1.16. A side view of
//! the generator's apple (flattening 0.84–0.94, an oblate fruit) has its top and bottom
//! *inside* the sphere (w² coefficient −3.0 mm, h² +2.1 mm) and gives a sphere *smaller* than
//! the whole fruit's; views from above or below see the flattened, dimpled poles and give a
//! larger one. So no correction learned on the generator can produce the YCB apple's +1.6 mm
//! from its elevation (the generator says −1.0 mm there). One predictable from the residual
//! pattern was tried: gap = a + b·β_w + c·β_h fitted on the 100 side views (intercept +0.06 mm,
//! residual sd 0.13 mm) predicts +0.63 / +0.59 mm for the YCB apple's exact side views
//! (truth +1.58 / +1.63): a linear model of oblate fruits does not extrapolate to a shouldered
//! one.
//!
//! **What is done instead: revolve the side view.** A fruit roughly symmetric about a vertical
//! axis (apples and oranges hang or stand about gravity) seen from near its horizon shows every
//! latitude of its profile, each horizontal ring over nearly half its circumference, so its
//! whole surface follows from the view without a shape model: [`revolved_radius`] cuts the
//! points into horizontal bands, fits one circle per band about a common vertical axis,
//! revolves the profile (closed by flat caps at its ends) and returns the least-squares sphere
//! radius of that surface. No learned coefficients; its two settings were chosen on the
//! generator (seed 50000) and checked on other apples (seed 60000): the band height (2, 3, 4
//! and 6 mm tried; 2 mm, at 0° +0.02 ± 0.24 mm without noise, −0.36 ± 0.17 mm with 1.5 mm
//! isotropic noise, against +0.22 and −0.51 for 4 mm and −0.55 / −0.77 for 6 mm on 60 apples)
//! and the elevation up to which it is used ([`WholeFruitParams::max_elevation`], 20°: the mean
//! |error| over all 49 elevations −60°…+60° was lowest for a bound of 20–30° without noise and
//! 20–22.5° with it). Mean |estimate − whole| over all views, seed 60000: 1.223 → 1.063 mm
//! without noise, 1.237 → 1.131 mm with it; at 0° 0.89 → 0.20 mm and 0.90 → 0.35 mm. Beyond
//! about ±20° the part of the profile a view misses (the far pole) makes the flat caps cut too
//! much off (−3 mm at ±60°), so [`whole_fruit_radius`] keeps the sphere there. With noise the
//! circle fits of the nearly horizontal bands near the poles lose about 0.35 mm.
//!
//! **The YCB views** (`tests/fruit_locate.rs`, `ycb_whole_fruit_radius_vs_mesh_sphere`; up +z
//! of the mesh frame, the settings above; run once with them): every view within 1 mm of the
//! mesh's best-fit sphere, worst 0.50 mm, against 8 of 12 and worst 1.85 mm for the sphere fit;
//! the apple's side views +1.71 / +1.77 / +1.69 / +1.85 → +0.30 / +0.32 / +0.29 / +0.17 mm.
//! (The revolved profile had been looked at on the YCB views' exact surfaces with a 4 mm band
//! while the method was developed, −0.08 / +0.05 mm for the apple's side views; the 2 mm band
//! chosen on the generator is slightly worse there.)
//!
//! **Not the orchard's radius.** The synthetic orchard's truth is the apple's nominal radius,
//! half its caliper diameter, which is 1.84 mm larger than its whole surface's least-squares
//! sphere on the generator (the mean over the 100 apples above): a different quantity, which
//! `pipeline::fruit_calibration` corrects the orchard radius towards. This module serves the
//! best-fit-sphere radius (YCB's). The pipeline reports it beside the radius only when asked
//! (`FruitOptions::whole_fruit`, `pomona fruits --whole-fruit-radius`: the field
//! `whole_sphere_radius`, from the fit before the calibration); the reported radius, and so
//! the orchard table, is unchanged.

use super::sphere::Sphere;
use crate::error::{Error, Result};
use crate::vec3::{V3, basis, cross, dot, norm, normalize, scale, sub};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

/// How the points of one view depart from the sphere fitted to them, in the frame of the view:
/// the diagnosis of the module documentation (the sign of [`PatchShape::beta_vertical`] tells a
/// shouldered fruit, + , from an oblate one, −, seen from the side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchShape {
    /// Elevation of the viewpoint above the fruit's horizon (radians; + = seen from above):
    /// asin of (viewpoint − centre)·up over its length.
    pub elevation: f64,
    /// Coefficient of w² in the least-squares fit residual ≈ α + β_w w² + β_h h² (metres),
    /// w the unit direction from the centre along "up" made perpendicular to the view.
    pub beta_vertical: f64,
    /// Coefficient of h², h along the view's horizontal (side) direction (metres).
    pub beta_horizontal: f64,
    /// Mean over the points of u·(viewpoint − centre)/‖·‖, u the unit direction of a point
    /// from the centre: 1 for a point patch at the front, 0.5 for a full hemisphere.
    pub mean_cos: f64,
    /// Number of points.
    pub n: usize,
}

/// The [`PatchShape`] of `points[idx]` about `sphere`, seen from `viewpoint` with gravity's
/// `up`. `None` with fewer than 10 points, up along the view, or a singular regression.
pub fn patch_shape(
    points: &[V3],
    idx: &[usize],
    sphere: &Sphere,
    viewpoint: V3,
    up: V3,
) -> Option<PatchShape> {
    if idx.len() < 10 || idx.iter().any(|&i| i >= points.len()) {
        return None;
    }
    let to_cam = sub(viewpoint, sphere.center);
    let d = norm(to_cam);
    let nu = norm(up);
    if !(d > 1e-9 && nu > 1e-12) {
        return None;
    }
    let back = scale(to_cam, 1.0 / d);
    let up = scale(up, 1.0 / nu);
    let elevation = dot(back, up).clamp(-1.0, 1.0).asin();
    let perp = sub(up, scale(back, dot(up, back)));
    if norm(perp) < 1e-6 {
        return None;
    }
    let vert = normalize(perp);
    let side = cross(back, vert);
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    let mut cos_sum = 0.0;
    for &i in idx {
        let l = sub(points[i], sphere.center);
        let dl = norm(l);
        if dl < 1e-12 {
            continue;
        }
        let u = scale(l, 1.0 / dl);
        let res = dl - sphere.radius;
        let w = dot(u, vert);
        let h = dot(u, side);
        let x = Vector3::new(1.0, w * w, h * h);
        ata += x * x.transpose();
        atb += x * res;
        cos_sum += dot(u, back);
    }
    let sol = ata.lu().solve(&atb)?;
    Some(PatchShape {
        elevation,
        beta_vertical: sol[1],
        beta_horizontal: sol[2],
        mean_cos: cos_sum / idx.len() as f64,
        n: idx.len(),
    })
}

/// Settings of [`whole_fruit_radius`] (module documentation). The defaults were chosen on the
/// synthetic generator's apples (seed 50000), never on the YCB views.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WholeFruitParams {
    /// Height of one horizontal band of points (metres). Default 2 mm (chosen on the synthetic
    /// apples among 2, 3, 4 and 6 mm: the profile's flat caps cut the least off).
    pub band: f64,
    /// The largest |elevation| of the viewpoint above the fruit's horizon (radians) at which
    /// the revolved profile is used; steeper views keep the sphere's radius. Default 20°
    /// (module documentation: where the revolved profile stops beating the sphere on the
    /// synthetic apples).
    pub max_elevation: f64,
    /// Fewest points in a band for it to enter the profile. Default 10.
    pub min_band_points: usize,
    /// Fewest bands in the profile. Default 5.
    pub min_bands: usize,
    /// The largest relative change from the sphere's radius accepted (|r' − r| / r); beyond it
    /// the sphere's radius is kept. Default 0.1 (the revolved radius stayed within 6 % of the
    /// sphere's on every synthetic side view).
    pub max_change: f64,
}

impl Default for WholeFruitParams {
    fn default() -> Self {
        WholeFruitParams {
            band: 0.002,
            max_elevation: 20f64.to_radians(),
            min_band_points: 10,
            min_bands: 5,
            max_change: 0.1,
        }
    }
}

impl WholeFruitParams {
    /// Checks the settings: a positive band, an elevation bound in [0, π/2], at least 3 bands
    /// and 3 points a band, a positive change bound.
    pub fn validate(&self) -> Result<()> {
        let ok = self.band.is_finite()
            && self.band > 0.0
            && (0.0..=std::f64::consts::FRAC_PI_2).contains(&self.max_elevation)
            && self.min_band_points >= 3
            && self.min_bands >= 3
            && self.max_change.is_finite()
            && self.max_change > 0.0;
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidParameter(format!(
                "whole-fruit radius: band {} m, max elevation {} rad, {} points a band, {} bands, \
                 max change {}",
                self.band,
                self.max_elevation,
                self.min_band_points,
                self.min_bands,
                self.max_change
            )))
        }
    }
}

/// Where a [`WholeFruitRadius`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WholeFruitMethod {
    /// The revolved profile of a near-horizontal view.
    Revolved,
    /// The sphere's own radius: the view is too steep, the profile too short, or the revolved
    /// radius too far from the sphere's.
    Sphere,
}

/// The whole fruit's least-squares sphere radius estimated from one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WholeFruitRadius {
    /// The estimate (metres).
    pub radius: f64,
    /// How it was obtained.
    pub method: WholeFruitMethod,
    /// Elevation of the viewpoint above the fruit's horizon (radians; + = from above).
    pub elevation: f64,
    /// Bands in the profile (0 when none was built).
    pub bands: usize,
}

/// The least-squares sphere radius of the whole fruit seen in `points[idx]` (a view from
/// `viewpoint`, gravity's `up` known, `sphere` the sphere fitted to those points): for a view
/// within [`WholeFruitParams::max_elevation`] of the horizon, the radius of the surface of
/// revolution about a vertical axis that the view's horizontal bands describe
/// ([`revolved_radius`]); otherwise, or when that fails, the sphere's own radius. Errors on
/// invalid settings, an index outside `points`, or a non-finite sphere, viewpoint or up.
pub fn whole_fruit_radius(
    points: &[V3],
    idx: &[usize],
    sphere: &Sphere,
    viewpoint: V3,
    up: V3,
    params: &WholeFruitParams,
) -> Result<WholeFruitRadius> {
    params.validate()?;
    if let Some(&bad) = idx.iter().find(|&&i| i >= points.len()) {
        return Err(Error::InvalidInput(format!(
            "whole-fruit radius: point index {bad} outside the {} points",
            points.len()
        )));
    }
    let finite = |v: V3| v.iter().all(|x| x.is_finite());
    if !(sphere.is_finite() && sphere.radius > 0.0 && finite(viewpoint) && finite(up)) {
        return Err(Error::InvalidInput(
            "whole-fruit radius: non-finite sphere, viewpoint or up".into(),
        ));
    }
    let nu = norm(up);
    let to_cam = sub(viewpoint, sphere.center);
    let d = norm(to_cam);
    let keep = |elevation: f64, bands: usize| WholeFruitRadius {
        radius: sphere.radius,
        method: WholeFruitMethod::Sphere,
        elevation,
        bands,
    };
    if !(nu > 1e-12 && d > 1e-9) {
        return Err(Error::InvalidInput(
            "whole-fruit radius: up is zero or the viewpoint is at the centre".into(),
        ));
    }
    let elevation = (dot(to_cam, up) / (d * nu)).clamp(-1.0, 1.0).asin();
    if elevation.abs() > params.max_elevation {
        return Ok(keep(elevation, 0));
    }
    let Some((r, bands)) = revolved_radius(points, idx, up, params) else {
        return Ok(keep(elevation, 0));
    };
    if (r - sphere.radius).abs() > params.max_change * sphere.radius {
        return Ok(keep(elevation, bands));
    }
    Ok(WholeFruitRadius {
        radius: r,
        method: WholeFruitMethod::Revolved,
        elevation,
        bands,
    })
}

/// The least-squares sphere radius of the surface of revolution that `points[idx]` describe
/// about a vertical (`up`) axis, with the number of bands used: horizontal bands of height
/// [`WholeFruitParams::band`]; one circle per band about a common vertical axis (one linear
/// least-squares problem, x² + y² = 2x₀x + 2y₀y + c_k, so every band's arc helps to place the
/// axis); the profile (ρ_k, z̄_k) closed by flat caps at its ends and revolved; the sphere
/// centred on the axis that minimises the area-weighted squared distances to that surface.
/// `None` when fewer than [`WholeFruitParams::min_bands`] bands hold
/// [`WholeFruitParams::min_band_points`] points or a system is singular.
pub fn revolved_radius(
    points: &[V3],
    idx: &[usize],
    up: V3,
    params: &WholeFruitParams,
) -> Option<(f64, usize)> {
    let nu = norm(up);
    if idx.len() < params.min_bands * params.min_band_points
        || nu.is_nan()
        || nu <= 1e-12
        || idx.iter().any(|&i| i >= points.len())
    {
        return None;
    }
    let up = scale(up, 1.0 / nu);
    let (e1, e2) = basis(up);
    // Local coordinates about the patch's centroid (for conditioning).
    let n = idx.len() as f64;
    let mut m = [0.0; 3];
    for &i in idx {
        for k in 0..3 {
            m[k] += points[i][k] / n;
        }
    }
    let local: Vec<V3> = idx
        .iter()
        .map(|&i| {
            let q = sub(points[i], m);
            [dot(q, e1), dot(q, e2), dot(q, up)]
        })
        .collect();
    let zmin = local.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min);
    let zmax = local.iter().map(|p| p[2]).fold(f64::NEG_INFINITY, f64::max);
    if zmax.is_nan() || zmax <= zmin {
        return None;
    }
    let nb = (((zmax - zmin) / params.band).ceil() as usize).clamp(1, 10_000);
    let mut bands: Vec<Vec<usize>> = vec![Vec::new(); nb];
    for (j, p) in local.iter().enumerate() {
        let k = (((p[2] - zmin) / params.band) as usize).min(nb - 1);
        bands[k].push(j);
    }
    let kept: Vec<usize> = (0..nb)
        .filter(|&k| bands[k].len() >= params.min_band_points)
        .collect();
    if kept.len() < params.min_bands {
        return None;
    }
    let dim = 2 + kept.len();
    let mut ata = DMatrix::<f64>::zeros(dim, dim);
    let mut atb = DVector::<f64>::zeros(dim);
    for (bk, &k) in kept.iter().enumerate() {
        for &j in &bands[k] {
            let p = local[j];
            let row = [(0usize, 2.0 * p[0]), (1, 2.0 * p[1]), (2 + bk, 1.0)];
            let y = p[0] * p[0] + p[1] * p[1];
            for &(a, va) in &row {
                atb[a] += va * y;
                for &(b, vb) in &row {
                    ata[(a, b)] += va * vb;
                }
            }
        }
    }
    let sol = ata.lu().solve(&atb)?;
    let (x0, y0) = (sol[0], sol[1]);
    let mut profile: Vec<(f64, f64)> = Vec::new();
    for (bk, &k) in kept.iter().enumerate() {
        let rho2 = sol[2 + bk] + x0 * x0 + y0 * y0;
        if rho2.is_nan() || rho2 <= 0.0 {
            continue;
        }
        let z = bands[k].iter().map(|&j| local[j][2]).sum::<f64>() / bands[k].len() as f64;
        profile.push((rho2.sqrt(), z));
    }
    if profile.len() < params.min_bands {
        return None;
    }
    let (first, last) = (profile[0], profile[profile.len() - 1]);
    let mut poly = vec![(0.0, first.1)];
    poly.extend(profile.iter().copied());
    poly.push((0.0, last.1));
    // Area-weighted samples (ρ, z, weight ∝ ρ ds) of the revolved polyline.
    let mut samples: Vec<(f64, f64, f64)> = Vec::new();
    for w in poly.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let steps = ((len / 2.5e-4).ceil() as usize).clamp(1, 10_000);
        for s in 0..steps {
            let t = (s as f64 + 0.5) / steps as f64;
            let rho = a.0 + t * (b.0 - a.0);
            samples.push((rho, a.1 + t * (b.1 - a.1), rho * len / steps as f64));
        }
    }
    let wsum: f64 = samples.iter().map(|s| s.2).sum();
    if wsum.is_nan() || wsum <= 0.0 {
        return None;
    }
    // For a centre height zc the best radius is the weighted mean distance; the cost is
    // unimodal in zc over the profile's span for fruit-like profiles: golden-section search.
    let fit = |zc: f64| {
        let r = samples
            .iter()
            .map(|s| s.2 * s.0.hypot(s.1 - zc))
            .sum::<f64>()
            / wsum;
        let c = samples
            .iter()
            .map(|s| s.2 * (s.0.hypot(s.1 - zc) - r).powi(2))
            .sum::<f64>();
        (c, r)
    };
    let (mut lo, mut hi) = (zmin, zmax);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut fa, mut fb) = (fit(a).0, fit(b).0);
    for _ in 0..100 {
        if fa < fb {
            hi = b;
            b = a;
            fb = fa;
            a = hi - g * (hi - lo);
            fa = fit(a).0;
        } else {
            lo = a;
            a = b;
            fa = fb;
            b = lo + g * (hi - lo);
            fb = fit(b).0;
        }
        if hi - lo < 1e-7 {
            break;
        }
    }
    let r = fit(0.5 * (lo + hi)).1;
    r.is_finite().then_some((r, profile.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fruit::sphere::{LmParams, fit_algebraic, fit_geometric};
    use crate::synth::apple::Apple;
    use crate::vec3::add;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Area-weighted samples of `apple`'s mesh with their face normals.
    fn samples(apple: &Apple, n: usize, seed: u64) -> (Vec<V3>, Vec<V3>) {
        let (v, f) = apple.mesh(90, 180);
        let tris: Vec<[V3; 3]> = f
            .iter()
            .map(|t| [v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]])
            .collect();
        let mut cum = Vec::new();
        let mut total = 0.0;
        for t in &tris {
            total += 0.5 * norm(cross(sub(t[1], t[0]), sub(t[2], t[0])));
            cum.push(total);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut p, mut nrm) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let u0 = rng.random::<f64>() * total;
            let [a, b, c] = tris[cum.partition_point(|&x| x <= u0).min(tris.len() - 1)];
            let (u, w): (f64, f64) = (rng.random(), rng.random());
            let su = u.sqrt();
            p.push(add(
                add(scale(a, 1.0 - su), scale(b, su * (1.0 - w))),
                scale(c, su * w),
            ));
            nrm.push(normalize(cross(sub(b, a), sub(c, a))));
        }
        (p, nrm)
    }

    fn lsq(p: &[V3], idx: &[usize]) -> Sphere {
        let s = fit_algebraic(p, idx).unwrap();
        fit_geometric(p, idx, &s, &LmParams::default())
            .unwrap()
            .sphere
    }

    /// A convex apple-like fruit (the generator's flattening and taper, no cavity or calyx, so
    /// that the points facing the camera are the visible ones), stalk up.
    fn convex_apple(flatten: f64) -> Apple {
        let mut rng = ChaCha8Rng::seed_from_u64(50_123);
        let mut a = Apple::random(&mut rng, [0.0; 3], 0.085, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
        a.flatten = flatten;
        a.cavity_depth = 0.0;
        a.calyx_depth = 0.0;
        a
    }

    fn facing(p: &[V3], n: &[V3], cam: V3) -> Vec<usize> {
        (0..p.len())
            .filter(|&i| dot(n[i], sub(cam, p[i])) > 0.0)
            .collect()
    }

    /// Property: on a sphere every view's revolved radius is the sphere's radius, and the
    /// estimate keeps it whichever way it is reached.
    #[test]
    fn a_sphere_is_its_own_whole_fruit() {
        let a = convex_apple(1.0);
        let mut a = a;
        a.rib = 0.0;
        a.taper = 0.0;
        let (p, n) = samples(&a, 12_000, 1);
        let cam = [0.4, 0.0, 0.0];
        let vis = facing(&p, &n, cam);
        let s = lsq(&p, &vis);
        let (r, bands) = revolved_radius(&p, &vis, [0.0, 0.0, 1.0], &WholeFruitParams::default())
            .expect("a profile");
        assert!(bands >= 20, "{bands} bands");
        assert!((r - 0.0425).abs() < 2e-4, "revolved {r}");
        assert!((s.radius - 0.0425).abs() < 2e-4, "sphere {}", s.radius);
    }

    /// Oracle (the generator's own surface): seen from the side, a flattened fruit's visible
    /// sphere is off its whole surface's least-squares sphere, and the estimate (the revolved
    /// profile) comes much closer. Measured when written: flatten 0.86, visible sphere
    /// −1.1 mm, estimate within 0.2 mm.
    #[test]
    fn the_side_view_of_a_flattened_fruit_is_revolved() {
        let a = convex_apple(0.86);
        let (p, n) = samples(&a, 20_000, 2);
        let all: Vec<usize> = (0..p.len()).collect();
        let whole = lsq(&p, &all).radius;
        let cam = [0.0, -0.4, 0.02];
        let vis = facing(&p, &n, cam);
        let s = lsq(&p, &vis);
        let w = whole_fruit_radius(
            &p,
            &vis,
            &s,
            cam,
            [0.0, 0.0, 1.0],
            &WholeFruitParams::default(),
        )
        .unwrap();
        let (gap, err) = ((s.radius - whole) * 1e3, (w.radius - whole) * 1e3);
        eprintln!(
            "visible sphere {gap:+.2} mm, estimate {err:+.2} mm ({:?})",
            w.method
        );
        assert_eq!(w.method, WholeFruitMethod::Revolved);
        assert!(gap.abs() > 0.6, "visible sphere only {gap:+.2} mm off");
        assert!(err.abs() < 0.35, "estimate {err:+.2} mm off");
        // The same with the whole scene turned about x: up turns with it.
        let rot = |v: V3| {
            let (c, s) = (0.6f64.cos(), 0.6f64.sin());
            [v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]]
        };
        let pr: Vec<V3> = p.iter().map(|&x| rot(x)).collect();
        let sr = Sphere {
            center: rot(s.center),
            radius: s.radius,
        };
        let wr = whole_fruit_radius(
            &pr,
            &vis,
            &sr,
            rot(cam),
            rot([0.0, 0.0, 1.0]),
            &WholeFruitParams::default(),
        )
        .unwrap();
        assert!(
            (wr.radius - w.radius).abs() < 1e-4,
            "{} vs {}",
            wr.radius,
            w.radius
        );
    }

    /// A view from above (beyond `max_elevation`) keeps the sphere's radius.
    #[test]
    fn a_steep_view_keeps_the_sphere() {
        let a = convex_apple(0.88);
        let (p, n) = samples(&a, 8_000, 3);
        let cam = [0.0, 0.2, 0.35];
        let vis = facing(&p, &n, cam);
        let s = lsq(&p, &vis);
        let w = whole_fruit_radius(
            &p,
            &vis,
            &s,
            cam,
            [0.0, 0.0, 1.0],
            &WholeFruitParams::default(),
        )
        .unwrap();
        assert_eq!(w.method, WholeFruitMethod::Sphere);
        assert_eq!(w.radius, s.radius);
        assert!(w.elevation.to_degrees() > 50.0);
        // Too few points for the bands: the sphere again.
        let few: Vec<usize> = vis.iter().copied().step_by(200).collect();
        let w = whole_fruit_radius(
            &p,
            &few,
            &s,
            [0.4, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            &WholeFruitParams::default(),
        )
        .unwrap();
        assert_eq!(w.method, WholeFruitMethod::Sphere);
    }

    /// Bad settings and inputs are errors, not panics.
    #[test]
    fn rejects_bad_input() {
        let s = Sphere {
            center: [0.0; 3],
            radius: 0.04,
        };
        let p = vec![[0.04, 0.0, 0.0]; 5];
        let up = [0.0, 0.0, 1.0];
        let d = WholeFruitParams::default();
        let bad = WholeFruitParams { band: 0.0, ..d };
        assert!(whole_fruit_radius(&p, &[0, 1], &s, [1.0, 0.0, 0.0], up, &bad).is_err());
        assert!(whole_fruit_radius(&p, &[0, 9], &s, [1.0, 0.0, 0.0], up, &d).is_err());
        assert!(whole_fruit_radius(&p, &[0], &s, [0.0; 3], up, &d).is_err());
        assert!(whole_fruit_radius(&p, &[0], &s, [1.0, 0.0, 0.0], [0.0; 3], &d).is_err());
        let nan = Sphere {
            center: [f64::NAN; 3],
            radius: 0.04,
        };
        assert!(whole_fruit_radius(&p, &[0], &nan, [1.0, 0.0, 0.0], up, &d).is_err());
        let w = whole_fruit_radius(&p, &[0, 1, 2], &s, [1.0, 0.0, 0.0], up, &d).unwrap();
        assert_eq!(w.method, WholeFruitMethod::Sphere);
    }
}
