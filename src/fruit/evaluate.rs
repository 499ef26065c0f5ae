//! Scoring located fruits against ground-truth apples (the synthetic benchmark of issue 7), with
//! the matching rule of ALGORITHMS.md §10.4: a ground-truth apple is found when a fitted centre
//! lies within r_gt/2 of its centre. Pairs are matched one to one, nearest first.

use super::sphere::Sphere;

/// How one ground-truth apple fared.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppleMatch {
    /// Index of the fitted sphere matched to it, if any.
    pub fruit: Option<usize>,
    /// ‖ĉ − c‖ of the match (NaN when unmatched).
    pub position_error: f64,
    /// r̂ − r of the match, signed (NaN when unmatched).
    pub radius_error: f64,
}

/// Matches `fitted` spheres to `truth` spheres one to one: a pair qualifies when the centres are
/// closer than r_gt/2; qualifying pairs are taken greedily, nearest first (ties by truth, then
/// fitted index). Returns one entry per truth sphere and the number of unmatched fitted spheres
/// (false positives).
pub fn match_spheres(fitted: &[Sphere], truth: &[Sphere]) -> (Vec<AppleMatch>, usize) {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (t, a) in truth.iter().enumerate() {
        for (f, s) in fitted.iter().enumerate() {
            let d = a.center_distance(s);
            if d < 0.5 * a.radius {
                pairs.push((d, t, f));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = vec![
        AppleMatch {
            fruit: None,
            position_error: f64::NAN,
            radius_error: f64::NAN,
        };
        truth.len()
    ];
    let mut used = vec![false; fitted.len()];
    for (d, t, f) in pairs {
        if out[t].fruit.is_some() || used[f] {
            continue;
        }
        used[f] = true;
        out[t] = AppleMatch {
            fruit: Some(f),
            position_error: d,
            radius_error: fitted[f].radius - truth[t].radius,
        };
    }
    let false_positives = used.iter().filter(|&&u| !u).count();
    (out, false_positives)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_pairs_win_and_extras_are_false_positives() {
        let t = [
            Sphere {
                center: [0.0, 0.0, 1.0],
                radius: 0.04,
            },
            Sphere {
                center: [0.2, 0.0, 1.0],
                radius: 0.04,
            },
        ];
        let f = [
            Sphere {
                center: [0.005, 0.0, 1.0],
                radius: 0.041,
            },
            Sphere {
                center: [0.001, 0.0, 1.0],
                radius: 0.039,
            },
            Sphere {
                center: [0.5, 0.0, 1.0],
                radius: 0.04,
            },
        ];
        let (m, fp) = match_spheres(&f, &t);
        assert_eq!(m[0].fruit, Some(1));
        assert!((m[0].position_error - 0.001).abs() < 1e-12);
        assert!((m[0].radius_error + 0.001).abs() < 1e-12);
        assert_eq!(m[1].fruit, None);
        assert_eq!(fp, 2);
    }
}
