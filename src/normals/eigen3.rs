//! Closed-form eigen-decomposition of a symmetric 3×3 matrix (ALGORITHMS.md §0.7).
//!
//! Follows D. Eberly, "A Robust Eigensolver for 3 × 3 Symmetric Matrices" (Geometric Tools,
//! 2014), the method Open3D's `FastEigen3x3` uses: scale the matrix by its largest absolute
//! entry, get the eigenvalues from the trigonometric solution of the characteristic cubic of
//! the shifted, normalised matrix, then compute the eigenvector of the best-separated eigenvalue
//! from cross products of rows, the middle one inside the orthogonal complement, and the last as
//! a cross product. Implemented here from the paper's mathematics.

use crate::vec3::{cross, dot};

/// Eigen-pairs of a symmetric 3×3 matrix, eigenvalues ascending (λ0 ≤ λ1 ≤ λ2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymEigen3 {
    /// Eigenvalues λ0 ≤ λ1 ≤ λ2.
    pub values: [f64; 3],
    /// Unit eigenvectors, `vectors[i]` for `values[i]`; signs are arbitrary. All zero for the
    /// zero matrix.
    pub vectors: [[f64; 3]; 3],
}

#[inline]
fn mat_vec(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [dot(a[0], v), dot(a[1], v), dot(a[2], v)]
}

/// Eigenvector of the (simple) eigenvalue `lambda`: the longest cross product of two rows of
/// A − λI, normalised; the zero vector when every cross product vanishes. Shared with the NARF
/// border stage, which needs only the smallest eigenvector.
#[inline]
pub(crate) fn eigvec_from_rows(a: &[[f64; 3]; 3], lambda: f64) -> [f64; 3] {
    let r0 = [a[0][0] - lambda, a[0][1], a[0][2]];
    let r1 = [a[0][1], a[1][1] - lambda, a[1][2]];
    let r2 = [a[0][2], a[1][2], a[2][2] - lambda];
    let c01 = cross(r0, r1);
    let c02 = cross(r0, r2);
    let c12 = cross(r1, r2);
    let (d01, d02, d12) = (dot(c01, c01), dot(c02, c02), dot(c12, c12));
    let (best, d) = if d01 >= d02 && d01 >= d12 {
        (c01, d01)
    } else if d02 >= d12 {
        (c02, d02)
    } else {
        (c12, d12)
    };
    if d > 0.0 {
        let s = 1.0 / d.sqrt();
        [best[0] * s, best[1] * s, best[2] * s]
    } else {
        [0.0; 3]
    }
}

/// A unit vector pair (u, v) completing the unit vector w to an orthonormal basis.
fn orthogonal_complement(w: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let u = if w[0].abs() > w[1].abs() {
        let inv = 1.0 / (w[0] * w[0] + w[2] * w[2]).sqrt();
        [-w[2] * inv, 0.0, w[0] * inv]
    } else {
        let inv = 1.0 / (w[1] * w[1] + w[2] * w[2]).sqrt();
        [0.0, w[2] * inv, -w[1] * inv]
    };
    (u, cross(w, u))
}

/// Eigenvector of `lambda` orthogonal to the known unit eigenvector `w`: the null vector of the
/// 2×2 restriction of A − λI to the plane ⟂ w.
fn eigvec_in_complement(a: &[[f64; 3]; 3], w: [f64; 3], lambda: f64) -> [f64; 3] {
    let (u, v) = orthogonal_complement(w);
    let au = mat_vec(a, u);
    let av = mat_vec(a, v);
    let mut m00 = dot(u, au) - lambda;
    let mut m01 = dot(u, av);
    let mut m11 = dot(v, av) - lambda;
    let (a00, a01, a11) = (m00.abs(), m01.abs(), m11.abs());
    let comb = |cu: f64, cv: f64| {
        [
            cu * u[0] - cv * v[0],
            cu * u[1] - cv * v[1],
            cu * u[2] - cv * v[2],
        ]
    };
    if a00 >= a11 {
        if a00.max(a01) > 0.0 {
            if a00 >= a01 {
                m01 /= m00;
                m00 = 1.0 / (1.0 + m01 * m01).sqrt();
                m01 *= m00;
            } else {
                m00 /= m01;
                m01 = 1.0 / (1.0 + m00 * m00).sqrt();
                m00 *= m01;
            }
            comb(m01, m00)
        } else {
            u
        }
    } else if a11.max(a01) > 0.0 {
        if a11 >= a01 {
            m01 /= m11;
            m11 = 1.0 / (1.0 + m01 * m01).sqrt();
            m01 *= m11;
        } else {
            m11 /= m01;
            m01 = 1.0 / (1.0 + m11 * m11).sqrt();
            m11 *= m01;
        }
        comb(m11, m01)
    } else {
        u
    }
}

/// Eigen-decomposition of the symmetric matrix `m` (only the upper triangle is read).
pub fn sym_eigen3(m: &[[f64; 3]; 3]) -> SymEigen3 {
    let scale = [m[0][0], m[0][1], m[0][2], m[1][1], m[1][2], m[2][2]]
        .iter()
        .fold(0.0f64, |acc, v| acc.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        let v = if scale == 0.0 { 0.0 } else { f64::NAN };
        return SymEigen3 {
            values: [v; 3],
            vectors: [[v; 3]; 3],
        };
    }
    let inv = 1.0 / scale;
    let a = [
        [m[0][0] * inv, m[0][1] * inv, m[0][2] * inv],
        [m[0][1] * inv, m[1][1] * inv, m[1][2] * inv],
        [m[0][2] * inv, m[1][2] * inv, m[2][2] * inv],
    ];
    let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    if off == 0.0 {
        // Diagonal: the axes are the eigenvectors. Order ascending; among equal diagonal
        // entries the smallest eigenvalue's axis is the last such axis (so the identity gives
        // (0, 0, 1) for λ0, as Open3D does).
        let d = [a[0][0], a[1][1], a[2][2]];
        let smallest = if d[0] < d[1] && d[0] < d[2] {
            0
        } else if d[1] < d[0] && d[1] < d[2] {
            1
        } else {
            2
        };
        let mut rest: Vec<usize> = (0..3).filter(|&i| i != smallest).collect();
        if d[rest[1]] < d[rest[0]] {
            rest.swap(0, 1);
        }
        let order = [smallest, rest[0], rest[1]];
        let axis = |i: usize| {
            let mut e = [0.0; 3];
            e[i] = 1.0;
            e
        };
        return SymEigen3 {
            values: order.map(|i| d[i] * scale),
            vectors: order.map(axis),
        };
    }
    let q = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    let b00 = a[0][0] - q;
    let b11 = a[1][1] - q;
    let b22 = a[2][2] - q;
    let p = ((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off) / 6.0).sqrt();
    // det(B) / p³ with B = A − qI.
    let c00 = b11 * b22 - a[1][2] * a[1][2];
    let c01 = a[0][1] * b22 - a[1][2] * a[0][2];
    let c02 = a[0][1] * a[1][2] - b11 * a[0][2];
    let det = (b00 * c00 - a[0][1] * c01 + a[0][2] * c02) / (p * p * p);
    let half_det = (det * 0.5).clamp(-1.0, 1.0);
    let angle = half_det.acos() / 3.0;
    const TWO_THIRDS_PI: f64 = 2.0 * std::f64::consts::PI / 3.0;
    let beta2 = angle.cos() * 2.0;
    let beta0 = (angle + TWO_THIRDS_PI).cos() * 2.0;
    let beta1 = -(beta0 + beta2);
    let mut vals = [q + p * beta0, q + p * beta1, q + p * beta2];
    // β0 ≤ β1 ≤ β2 in exact arithmetic; rounding can swap equal values by an ulp.
    vals[1] = vals[1].clamp(vals[0], vals[2]);
    let mut vecs = [[0.0; 3]; 3];
    if half_det >= 0.0 {
        // λ2 is the best separated: start there.
        vecs[2] = eigvec_from_rows(&a, vals[2]);
        vecs[1] = eigvec_in_complement(&a, vecs[2], vals[1]);
        vecs[0] = cross(vecs[1], vecs[2]);
    } else {
        vecs[0] = eigvec_from_rows(&a, vals[0]);
        vecs[1] = eigvec_in_complement(&a, vecs[0], vals[1]);
        vecs[2] = cross(vecs[0], vecs[1]);
    }
    SymEigen3 {
        values: vals.map(|v| v * scale),
        vectors: vecs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(m: [[f64; 3]; 3]) {
        let e = sym_eigen3(&m);
        assert!(e.values[0] <= e.values[1] && e.values[1] <= e.values[2]);
        let scale = m.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
        for i in 0..3 {
            let v = e.vectors[i];
            assert!((dot(v, v) - 1.0).abs() < 1e-12, "unit {v:?}");
            let av = mat_vec(&m, v);
            for a in 0..3 {
                assert!(
                    (av[a] - e.values[i] * v[a]).abs() < 1e-12 * scale,
                    "A v = λ v fails for {m:?}: {e:?}"
                );
            }
        }
    }

    #[test]
    fn eigen_pairs_satisfy_av_eq_lambda_v() {
        check([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 3.0]]);
        check([[4.0, 1.0, 2.0], [1.0, 3.0, 0.5], [2.0, 0.5, 1.0]]);
        check([[1e-6, 2e-7, 0.0], [2e-7, 5e-5, 1e-8], [0.0, 1e-8, 3e-5]]);
        check([[1.0, 0.0, 0.0], [0.0, 1.0, 1e-9], [0.0, 1e-9, 1.0]]);
        // Rank one (collinear points).
        check([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [3.0, 6.0, 9.0]]);
    }

    #[test]
    fn identity_gives_z_axis_first_like_open3d() {
        let e = sym_eigen3(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(e.vectors[0], [0.0, 0.0, 1.0]);
    }
}
