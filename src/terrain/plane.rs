//! The least-squares plane through terrain samples (heights at horizontal offsets).

/// Least-squares plane `z = z₀ + g_a·a + g_b·b` through `(a, b, z)` samples: returns
/// `(z₀, (g_a, g_b))`, solving the 3×3 normal equations (a level plane at the mean
/// when they are singular; NaN for fewer than 3 samples).
pub(crate) fn fit_plane(samples: &[(f64, f64, f64)]) -> (f64, (f64, f64)) {
    if samples.len() < 3 {
        return (f64::NAN, (0.0, 0.0));
    }
    let n = samples.len() as f64;
    let (sa, sb, sz) = samples
        .iter()
        .fold((0.0, 0.0, 0.0), |(a, b, z), p| (a + p.0, b + p.1, z + p.2));
    let (ma, mb, mz) = (sa / n, sb / n, sz / n);
    // Centred sums: [saa sab; sab sbb]·g = [saz; sbz], z₀ = mz − g·(ma, mb).
    let (mut saa, mut sab, mut sbb, mut saz, mut sbz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(a, b, z) in samples {
        let (a, b, z) = (a - ma, b - mb, z - mz);
        saa += a * a;
        sab += a * b;
        sbb += b * b;
        saz += a * z;
        sbz += b * z;
    }
    let det = saa * sbb - sab * sab;
    if det.is_nan() || det <= 1e-12 * (saa * sbb).max(1e-300) {
        return (mz, (0.0, 0.0));
    }
    let ga = (sbb * saz - sab * sbz) / det;
    let gb = (saa * sbz - sab * saz) / det;
    (mz - ga * ma - gb * mb, (ga, gb))
}
