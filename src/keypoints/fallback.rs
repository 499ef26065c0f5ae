//! The keypoint fallback of ALGORITHMS.md §4.4: small smooth segments (apples especially) can
//! give no NARF keypoint, yet every segment needs descriptors.
//!
//! A set with fewer than K_min points is completed by the point closest to the centroid (the
//! first such point on a tie), then by farthest-point sampling from the points already chosen,
//! until K_min points (or the whole segment) are chosen. The caller marks the segment
//! `fallback = true` so the effect can be measured.

/// Completes `chosen` (indices into `positions`) to `k_min` points; returns the chosen indices
/// first, then the added ones in the order they were added. Points already chosen are never
/// added twice.
pub fn fill(positions: &[[f64; 3]], chosen: &[usize], k_min: usize) -> Vec<usize> {
    let n = positions.len();
    let mut out: Vec<usize> = chosen.to_vec();
    if n == 0 || out.len() >= k_min {
        return out;
    }
    let mut taken = vec![false; n];
    for &i in &out {
        taken[i] = true;
    }
    // Centroid point.
    let mut c = [0.0; 3];
    for p in positions {
        for a in 0..3 {
            c[a] += p[a];
        }
    }
    c = c.map(|v| v / n as f64);
    let d2 = |p: &[f64; 3], q: &[f64; 3]| {
        (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)
    };
    let mut best = None;
    let mut best_d = f64::INFINITY;
    for (i, p) in positions.iter().enumerate() {
        let d = d2(p, &c);
        if d < best_d {
            best_d = d;
            best = Some(i);
        }
    }
    if let Some(b) = best
        && !taken[b]
    {
        taken[b] = true;
        out.push(b);
    }
    // Farthest points from the chosen set.
    let mut dist = vec![f64::INFINITY; n];
    for &s in &out {
        for (j, p) in positions.iter().enumerate() {
            dist[j] = dist[j].min(d2(p, &positions[s]));
        }
    }
    while out.len() < k_min.min(n) {
        let mut far = None;
        let mut far_d = f64::NEG_INFINITY;
        for j in 0..n {
            if !taken[j] && dist[j] > far_d {
                far_d = dist[j];
                far = Some(j);
            }
        }
        let Some(f) = far else { break };
        taken[f] = true;
        out.push(f);
        for (j, p) in positions.iter().enumerate() {
            dist[j] = dist[j].min(d2(p, &positions[f]));
        }
    }
    out
}
