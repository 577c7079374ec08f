//! Small linear-algebra helpers of the vision modules: the skew-symmetric (cross-product)
//! matrix and the singular values of a 3 × 3 matrix.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// The skew-symmetric matrix `v̂` with `v̂ w = v × w`.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Singular values of a 3 × 3 matrix, descending (from the eigenvalues of `MᵀM`).
pub fn singular_values3(m: &Matrix3<f64>) -> [f64; 3] {
    let e = SymmetricEigen::new(m.transpose() * m).eigenvalues;
    let mut s = [
        e[0].max(0.0).sqrt(),
        e[1].max(0.0).sqrt(),
        e[2].max(0.0).sqrt(),
    ];
    s.sort_by(|a, b| b.partial_cmp(a).unwrap_or(std::cmp::Ordering::Equal));
    s
}
