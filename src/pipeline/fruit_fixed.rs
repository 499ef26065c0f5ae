//! Fixed-radius sphere proposals for the recall pass's small-apple step (issue 7 item 5).
//!
//! An apple seen through leaves often returns a sliver of 15–40 points. On so few noisy points
//! RANSAC's four-point samples, even with the radius held near the scan's typical radius r̃,
//! give spheres 0.6–1.5 r off the apple, and the line-of-sight test rejects them (see
//! [`super::fruit_points`], step 5): the cluster gets no candidate at all. When the radius is
//! known, the centre is the only unknown and three parameters are well determined by a patch
//! of a few dozen points: [`fit_fixed_radius`] fits the centre of a sphere of radius r̃ by
//! Gauss–Newton from a start r̃ behind the points' centroid along the viewing ray (the visible
//! surface of a fruit faces the sensor), keeping the centre behind the surface.
//!
//! The recall pass ([`super::fruit_points::SmallParams::fixed_radius`]) uses it on the
//! small-apple step's clusters that RANSAC gave no sphere: the sphere must keep the step's
//! inlier minimum within its threshold and pass the same line-of-sight test as every other
//! sphere, is then refined like every other candidate (the noise-model sphere and spheroid,
//! [`crate::fruit::refine_candidates`]) and judged with the small-apple step's evidence rules.

use crate::fruit::Sphere;

/// The centre of a sphere of radius `r` fitted to `points[idx]` seen from `viewpoint`
/// (Gauss–Newton on Σ(‖p − c‖ − r)², at most `iterations` steps, from a start `r` behind the
/// centroid along the ray through it). `None` when there are fewer than 4 points, the normal
/// equations are singular, or the fitted centre is not farther from the viewpoint than the
/// points' centroid (a sphere bulging away from the sensor).
pub fn fit_fixed_radius(
    points: &[[f64; 3]],
    idx: &[usize],
    viewpoint: [f64; 3],
    r: f64,
    iterations: usize,
) -> Option<Sphere> {
    if idx.len() < 4 || !(r.is_finite() && r > 0.0) {
        return None;
    }
    let n = idx.len() as f64;
    let mut m = nalgebra::Vector3::zeros();
    for &i in idx {
        m += nalgebra::Vector3::from(*points.get(i)?);
    }
    m /= n;
    let v = nalgebra::Vector3::from(viewpoint);
    let ray = (m - v).try_normalize(1e-12)?;
    let mut c = m + ray * r;
    for _ in 0..iterations {
        let mut jtj = nalgebra::Matrix3::zeros();
        let mut jte = nalgebra::Vector3::zeros();
        for &i in idx {
            let d = nalgebra::Vector3::from(points[i]) - c;
            let len = d.norm();
            if len <= 1e-12 {
                continue;
            }
            let j = -d / len;
            let e = len - r;
            jtj += j * j.transpose();
            jte += j * e;
        }
        let step = jtj.lu().solve(&(-jte))?;
        c += step;
        if !c.iter().all(|x| x.is_finite()) {
            return None;
        }
        if step.norm() < 1e-7 {
            break;
        }
    }
    if (c - v).norm() <= (m - v).norm() {
        return None;
    }
    Some(Sphere {
        center: [c.x, c.y, c.z],
        radius: r,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sliver near the rim of a sphere (the points between 50° and 75° from the ray on one
    /// side): the fixed-radius fit finds the centre, where a start straight behind the
    /// centroid is 25 mm off.
    #[test]
    fn finds_the_centre_of_a_sliver_at_the_rim() {
        let (c, r) = ([0.05, 0.0, 1.5], 0.043);
        let mut pts = Vec::new();
        for i in 0..8 {
            for j in 0..6 {
                let theta = (50.0 + 25.0 * i as f64 / 7.0f64).to_radians();
                let phi = (-20.0 + 40.0 * j as f64 / 5.0f64).to_radians();
                pts.push([
                    c[0] + r * theta.sin() * phi.cos(),
                    c[1] + r * theta.sin() * phi.sin(),
                    c[2] - r * theta.cos(),
                ]);
            }
        }
        let idx: Vec<usize> = (0..pts.len()).collect();
        let s = fit_fixed_radius(&pts, &idx, [0.0; 3], r, 30).unwrap();
        let truth = Sphere {
            center: c,
            radius: r,
        };
        assert!(s.center_distance(&truth) < 1e-4, "{s:?}");
        assert!(fit_fixed_radius(&pts, &idx[..3], [0.0; 3], r, 30).is_none());
        assert!(fit_fixed_radius(&pts, &idx, [0.0; 3], f64::NAN, 30).is_none());
    }
}
