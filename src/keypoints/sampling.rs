//! Sampling-based keypoints (ALGORITHMS.md §4.3): PCL `UniformSampling` and Open3D
//! `farthest_point_down_sample`.
//!
//! Uniform sampling keeps, per voxel of edge `r` anchored at the origin, the input point closest
//! to the voxel centre `(ijk + 0.5)·r` (the first point wins a tie), in ascending voxel order
//! (x fastest, then y, then z) — PCL's semantics, computed in f64 (PCL's f32 voxel index may put
//! a point lying within float rounding of a voxel face into the neighbouring voxel). It is not
//! Open3D's `uniform_down_sample(k)`, which keeps every k-th index.

use crate::error::{Error, Result};

/// PCL `UniformSampling` with voxel edge `radius` (metres): the index of the point nearest each
/// occupied voxel's centre, in ascending voxel order.
pub fn uniform_sampling(positions: &[[f64; 3]], radius: f64) -> Result<Vec<usize>> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(Error::InvalidParameter(format!(
            "uniform sampling radius must be finite and > 0, got {radius}"
        )));
    }
    // (voxel key, squared distance to the centre, index), sorted by (key, d², index): the
    // first entry per key is the winner (strict < keeps the first point among equals).
    let mut keyed: Vec<([i64; 3], f64, usize)> = Vec::with_capacity(positions.len());
    for (i, p) in positions.iter().enumerate() {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let ijk = p.map(|v| (v / radius).floor() as i64);
        let d2 = (0..3)
            .map(|a| {
                let c = (ijk[a] as f64 + 0.5) * radius;
                (p[a] - c) * (p[a] - c)
            })
            .sum::<f64>();
        keyed.push(([ijk[2], ijk[1], ijk[0]], d2, i));
    }
    keyed.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut out = Vec::new();
    let mut last: Option<[i64; 3]> = None;
    for (key, _, i) in keyed {
        if last != Some(key) {
            out.push(i);
            last = Some(key);
        }
    }
    Ok(out)
}

/// Open3D `farthest_point_down_sample`: starting from `start`, repeatedly adds the point that
/// maximises the distance to the selected set (the first maximum wins a tie), until `k` points
/// (or every point) are selected. Returns indices in selection order.
pub fn farthest_point_sampling(positions: &[[f64; 3]], k: usize, start: usize) -> Vec<usize> {
    let n = positions.len();
    if n == 0 || k == 0 || start >= n {
        return Vec::new();
    }
    let k = k.min(n);
    let mut out = Vec::with_capacity(k);
    let mut dist = vec![f64::INFINITY; n];
    let mut cur = start;
    out.push(cur);
    while out.len() < k {
        let c = positions[cur];
        dist[cur] = -1.0;
        let mut best = usize::MAX;
        let mut best_d = f64::NEG_INFINITY;
        for (j, p) in positions.iter().enumerate() {
            if dist[j] < 0.0 {
                continue;
            }
            let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
            if d2 < dist[j] {
                dist[j] = d2;
            }
            if dist[j] > best_d {
                best_d = dist[j];
                best = j;
            }
        }
        if best == usize::MAX {
            break;
        }
        cur = best;
        out.push(cur);
    }
    out
}
