//! Decomposition of a calibrated homography `H = R + T Nᵀ / d` into its candidates
//! `{R, T/d, N}` and selection of the physical one.
//!
//! # The decomposition (Ma, Soatto, Košecká, Sastry, *An Invitation to 3-D Vision*, §5.3.3)
//!
//! With `H` scaled so that σ₂ = 1, let `HᵀH = V diag(σ₁², 1, σ₃²) Vᵀ`, `V ∈ SO(3)` with
//! columns `v1, v2, v3`, and
//!
//! ```text
//! u1 = (√(1 − σ₃²) v1 + √(σ₁² − 1) v3) / √(σ₁² − σ₃²)
//! u2 = (√(1 − σ₃²) v1 − √(σ₁² − 1) v3) / √(σ₁² − σ₃²)
//! Uk = [v2, uk, v2 × uk],   Wk = [H v2, H uk, (H v2) × (H uk)]
//! Rk = Wk Ukᵀ,   Nk = v2 × uk,   Tk/d = (H − Rk) Nk
//! ```
//!
//! `H` is first scaled to σ₂ = 1 and, if `det H < 0`, negated: `det H = 1 + Nᵀ Rᵀ T/d`
//! is positive exactly when both cameras are on the same side of the plane (the only
//! physical case for a camera over the ground; OpenCV's `decomposeHomographyMat` does
//! the same, see OpenCV issue 4978). The four candidates are `(R1, T1/d, N1)`, `(R1, −T1/d, −N1)`, `(R2, T2/d, N2)`,
//! `(R2, −T2/d, −N2)` in that order — each candidate next to its sign twin, the order
//! OpenCV's `decomposeHomographyMat` uses too (which of the two pairs comes first may
//! differ). When σ₁ = 1 or σ₃ = 1 (`T ∥ N` or a degenerate configuration) `u1 = u2` and
//! the duplicates are dropped. When σ₁ ≈ σ₃ the motion is a pure rotation, `T/d` is 0
//! and `N` undefined: a [`VisionError::NearPureRotation`].
//!
//! # Selection
//!
//! For a point on the plane, `Nᵀ X1 = d > 0`, so positive depth in frame 1 is
//! `Nᵀ x0 > 0`; in frame 2 the plane is `(R N)ᵀ X2 = d (1 + (R N)ᵀ T/d)`, so with the
//! camera on the same side of the plane (`1 + (R N)ᵀ T/d > 0`) it is `(R N)ᵀ x1 > 0`.
//! Two candidates survive that in general; the known ground normal (the *normal hint*,
//! e.g. the map's down direction in camera-1 coordinates from the attitude) picks the
//! one whose `N` is closest to it. The wrong survivor's normal is typically ≥ 59° from
//! the ground normal at 2 km, 45° FOV.

use super::error::{VResult, VisionError};
use super::linalg::singular_values3;
use nalgebra::{Matrix3, SymmetricEigen, Vector2, Vector3};

/// One decomposition candidate of `H = R + T Nᵀ / d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographySolution {
    /// Rotation from camera 1 to camera 2 (`X2 = R X1 + T`).
    pub r: Matrix3<f64>,
    /// Translation over plane distance, `T/d` (camera-2 frame).
    pub t_over_d: Vector3<f64>,
    /// Unit plane normal in camera-1 coordinates, pointing from the camera to the plane.
    pub n: Vector3<f64>,
}

/// Below this `σ₁² − σ₃²` the homography counts as a pure rotation.
const PURE_ROTATION_GAP: f64 = 1e-10;
/// Below this `σ₃ / σ₁` the homography is too ill-conditioned to decompose: a plane
/// homography of a real motion has σ₃/σ₁ far above it (the eigen-decomposition of
/// `HᵀH` loses `(σ₁/σ₃)²` in relative precision).
const MIN_CONDITION: f64 = 1e-6;
/// The largest `‖RᵀR − I‖` (max entry) of a candidate rotation that is re-orthonormalised;
/// beyond it the decomposition is refused as numerically hopeless.
const MAX_ORTHO_ERROR: f64 = 1e-6;

/// The rotation nearest to `r` (Frobenius norm, `U Vᵀ` of its SVD with det +1), and
/// how far `r` was from orthonormal (`max |RᵀR − I|`).
fn orthonormalise(r: &Matrix3<f64>) -> (Matrix3<f64>, f64) {
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    let svd = r.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return (*r, f64::INFINITY);
    };
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    (u * d * vt, err)
}

/// `h` checked (finite, σ₂ > 0, σ₃/σ₁ ≥ 1e-6), scaled to σ₂ = 1 and signed to
/// `det H = 1 + Nᵀ Rᵀ T/d > 0`: both cameras on the same side of the plane (as OpenCV
/// does, see OpenCV issue 4978).
fn normalise(h: &Matrix3<f64>) -> VResult<Matrix3<f64>> {
    if h.iter().any(|v| !v.is_finite()) {
        return Err(VisionError::NonFinite {
            what: "H".into(),
            index: h.iter().position(|v| !v.is_finite()).unwrap_or(0),
        });
    }
    let s = singular_values3(h);
    if !(s[1] > 0.0) {
        return Err(VisionError::Degenerate {
            why: format!("σ₂(H) = {}", s[1]),
        });
    }
    if !(s[2] / s[0] >= MIN_CONDITION) {
        return Err(VisionError::Degenerate {
            why: format!(
                "H is too ill-conditioned to decompose (σ₃/σ₁ = {:e} < {MIN_CONDITION:e})",
                s[2] / s[0]
            ),
        });
    }
    Ok(if h.determinant() < 0.0 {
        -h / s[1]
    } else {
        h / s[1]
    })
}

/// The eigen-decomposition `HᵀH = V diag(σ₁², 1, σ₃²) Vᵀ` of a normalised `h`: `σ₁²`,
/// `σ₃²` and the columns `v1, v2, v3` of `V ∈ SO(3)`.
fn eigen_frame(h: &Matrix3<f64>) -> (f64, f64, [Vector3<f64>; 3]) {
    let eig = SymmetricEigen::new(h.transpose() * h);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| {
        eig.eigenvalues[j]
            .partial_cmp(&eig.eigenvalues[i])
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let l1 = eig.eigenvalues[order[0]];
    let l3 = eig.eigenvalues[order[2]];
    let mut v1: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
    let v2: Vector3<f64> = eig.eigenvectors.column(order[1]).into_owned();
    let v3: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
    // V = [v1 v2 v3] ∈ SO(3).
    if v1.cross(&v2).dot(&v3) < 0.0 {
        v1 = -v1;
    }
    let v3 = v1.cross(&v2).normalize();
    (l1, l3, [v1, v2, v3])
}

/// The candidate `(R, T/d, N)` of the normalised `h` for the unit vector `u` (`u1` or
/// `u2` of the module docs), `hv2 = H v2`; errors when its rotation is off orthonormal
/// by more than 1e-6.
fn candidate(
    h: &Matrix3<f64>,
    v2: &Vector3<f64>,
    hv2: &Vector3<f64>,
    u: &Vector3<f64>,
) -> VResult<HomographySolution> {
    let hu = h * u;
    let uu = Matrix3::from_columns(&[*v2, *u, v2.cross(u)]);
    let ww = Matrix3::from_columns(&[*hv2, hu, hv2.cross(&hu)]);
    let (r, ortho_error) = orthonormalise(&(ww * uu.transpose()));
    if !(ortho_error <= MAX_ORTHO_ERROR) {
        return Err(VisionError::Degenerate {
            why: format!(
                "the decomposition's rotation is off orthonormal by {ortho_error:e} (> {MAX_ORTHO_ERROR:e}): H is numerically hopeless"
            ),
        });
    }
    let n = v2.cross(u);
    let t = (h - r) * n;
    Ok(HomographySolution { r, t_over_d: t, n })
}

/// Appends `cand` unless a candidate equal to it within 1e-10 per entry is there.
fn push_unique(out: &mut Vec<HomographySolution>, cand: HomographySolution) {
    let dup = out.iter().any(|o| {
        (o.r - cand.r).abs().max() < 1e-10
            && (o.t_over_d - cand.t_over_d).abs().max() < 1e-10
            && (o.n - cand.n).abs().max() < 1e-10
    });
    if !dup {
        out.push(cand);
    }
}

/// All candidates `{R, T/d, N}` of a calibrated homography of any scale and sign (it is
/// normalised to σ₂ = 1, `det H > 0`, see the module docs); each satisfies
/// `R + (T/d) Nᵀ = H` for that normalised `H`, with `R` re-orthonormalised (the nearest
/// rotation). Errors on non-finite entries, σ₂ = 0, σ₃/σ₁ below 1e-6 (hopelessly
/// ill-conditioned), a candidate rotation off orthonormal by more than 1e-6 before
/// re-orthonormalisation, and a (numerically) pure rotation.
pub fn decompose(h: &Matrix3<f64>) -> VResult<Vec<HomographySolution>> {
    let h = normalise(h)?;
    let (l1, l3, [v1, v2, v3]) = eigen_frame(&h);
    let gap = l1 - l3;
    if !(gap > PURE_ROTATION_GAP) {
        return Err(VisionError::NearPureRotation {
            t_over_d: 0.5 * gap.max(0.0),
            min: 0.5 * PURE_ROTATION_GAP,
        });
    }
    let a = (1.0 - l3).max(0.0).sqrt();
    let b = (l1 - 1.0).max(0.0).sqrt();
    let c = gap.sqrt();
    let hv2 = h * v2;
    let mut out: Vec<HomographySolution> = Vec::with_capacity(4);
    for sign in [1.0, -1.0] {
        let u = (a * v1 + sign * b * v3) / c;
        let sol = candidate(&h, &v2, &hv2, &u)?;
        push_unique(&mut out, sol);
        push_unique(
            &mut out,
            HomographySolution {
                r: sol.r,
                t_over_d: -sol.t_over_d,
                n: -sol.n,
            },
        );
    }
    Ok(out)
}

/// OpenCV's `filterHomographyDecompByVisibleRefpoints`: the indices of the candidates
/// (given by their rotations and normals) for which every point (every point with
/// `mask[i]` true, when a mask is given) has `Nᵀ x0 > 0` and `(R N)ᵀ x1 > 0` — the
/// points lie in front of both cameras. `x0`, `x1` are calibrated coordinates.
pub fn filter_visible(
    rotations: &[Matrix3<f64>],
    normals: &[Vector3<f64>],
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    mask: Option<&[bool]>,
) -> Vec<usize> {
    (0..rotations.len().min(normals.len()))
        .filter(|&k| {
            let n = normals[k];
            let n2 = rotations[k] * n;
            x0.iter().zip(x1).enumerate().all(|(i, (a, b))| {
                if mask.is_some_and(|m| !m.get(i).copied().unwrap_or(false)) {
                    return true;
                }
                n.dot(&Vector3::new(a.x, a.y, 1.0)) > 0.0
                    && n2.dot(&Vector3::new(b.x, b.y, 1.0)) > 0.0
            })
        })
        .collect()
}

/// How many points a candidate puts in front of both cameras (0 when camera 2 is on the
/// other side of the plane).
pub fn positive_depth_count(
    sol: &HomographySolution,
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
) -> usize {
    let n2 = sol.r * sol.n;
    if !(1.0 + n2.dot(&sol.t_over_d) > 0.0) {
        return 0;
    }
    x0.iter()
        .zip(x1)
        .filter(|(a, b)| {
            sol.n.dot(&Vector3::new(a.x, a.y, 1.0)) > 0.0
                && n2.dot(&Vector3::new(b.x, b.y, 1.0)) > 0.0
        })
        .count()
}

/// Picks the physical candidate: those that put every point in front of both cameras
/// survive (if none does, those with the most such points, provided that is at least
/// 90 % of them); among the survivors, the one whose normal is closest to `normal_hint`
/// (camera-1 coordinates, any length; default: the optical axis `(0, 0, 1)`, right for a
/// nadir camera). Errors when no candidate has positive depth.
pub fn select_solution(
    solutions: &[HomographySolution],
    x0: &[Vector2<f64>],
    x1: &[Vector2<f64>],
    normal_hint: Option<&Vector3<f64>>,
) -> VResult<usize> {
    if solutions.is_empty() {
        return Err(VisionError::NoValidSolution {
            why: "no candidates".into(),
        });
    }
    let counts: Vec<usize> = solutions
        .iter()
        .map(|s| positive_depth_count(s, x0, x1))
        .collect();
    let best = *counts.iter().max().unwrap_or(&0);
    let n = x0.len();
    if best == 0 || (best < n && 10 * best < 9 * n) {
        return Err(VisionError::NoValidSolution {
            why: format!("best candidate has {best} of {n} points in front of both cameras"),
        });
    }
    let hint = match normal_hint {
        Some(h) if h.iter().all(|v| v.is_finite()) && h.norm() > 0.0 => h.normalize(),
        Some(_) => {
            return Err(VisionError::param(
                "normal hint",
                "must be finite and non-zero",
            ))
        }
        None => Vector3::z(),
    };
    let idx = (0..solutions.len())
        .filter(|&k| counts[k] == best)
        .max_by(|&i, &j| {
            solutions[i]
                .n
                .dot(&hint)
                .partial_cmp(&solutions[j].n.dot(&hint))
                .unwrap_or(std::cmp::Ordering::Equal)
        })
        .expect("at least one candidate has the best count");
    Ok(idx)
}
