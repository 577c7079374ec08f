//! Diffusion kernels of the prediction step, in grid-cell units.
//!
//! The process noise `w_t ~ N(0, Q)` spreads each cell's mass over its neighbours. A
//! point-sampled Gaussian `N(iδ; 0, σ²)·δ` collapses to a delta when σ < δ and the
//! diffusion silently vanishes, so the kernel is **cell-integrated**:
//!
//! ```text
//! k_i = Φ((i + ½)/s) − Φ((i − ½)/s),    s = σ/δ (cells),  i = −R..R,  R = ⌈6 s⌉
//! ```
//!
//! renormalised to sum 1 after truncation (the mass beyond 6σ is < 2e-9). For a
//! correlated covariance the 2-D kernel integrates the Gaussian over each cell: exactly
//! along y given x (`N(x, y) = N(x; 0, s_x²)·N(y; β x, s²_{y|x})`, with
//! `β = c_xy / c_xx` and `s²_{y|x} = c_yy − c_xy²/c_xx`), and by 8-point Gauss–Legendre
//! quadrature along x in each cell.

/// Standard normal CDF Φ(x).
#[inline]
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// `exp(x)` for `x ≤ 0`, to within 2 ulp of the correctly rounded value, with
/// arithmetic that vectorises and that is the same on every machine (unlike the
/// platform's libm). Inputs above 0 are treated as 0; results below `exp(−708)`
/// (≈ 3e-308, the edge of the normal range) are flushed to 0, as is −∞.
///
/// Method: `x = k·ln 2 + r` with `k = round(x / ln 2)` (by the 1.5·2⁵² rounding trick,
/// which also yields k as an integer), `|r| ≤ ½ ln 2`, `ln 2` split in a high part with
/// trailing zero bits and a low part (Cody–Waite) so `k·ln2_hi` is exact; `e^r` by
/// its Taylor polynomial of degree 12 (remainder < 2e-16 relative); `2^k` built from
/// its exponent bits.
#[inline(always)]
#[allow(clippy::excessive_precision)] // the constants are the exact decimal expansions
pub fn exp_nonpositive(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
    const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵²

    // min/max rather than clamp, which would pass a NaN through: a NaN input is treated
    // as 0 here (result 1); callers never pass one (ℓ is finite or −∞).
    #[allow(clippy::manual_clamp)]
    let xc = x.min(0.0).max(-708.0);
    let t = xc * LOG2E + MAGIC;
    let k = t - MAGIC;
    let ki = t.to_bits().wrapping_sub(MAGIC.to_bits());
    let r = (xc - k * LN2_HI) - k * LN2_LO;
    // Taylor coefficients 1/n!, n = 12 down to 0.
    const C: [f64; 13] = [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ];
    let mut p = C[0];
    for &c in &C[1..] {
        p = p * r + c;
    }
    let scale = f64::from_bits(ki.wrapping_add(1023) << 52);
    if x < -708.0 {
        0.0
    } else {
        p * scale
    }
}

/// Truncation of kernels, in standard deviations.
pub const KERNEL_SIGMAS: f64 = 6.0;

/// Kernel half-width in cells for a standard deviation of `s` cells.
pub fn radius(s: f64) -> usize {
    if s <= 0.0 {
        0
    } else {
        (KERNEL_SIGMAS * s).ceil() as usize
    }
}

/// The cell-integrated 1-D Gaussian kernel for a standard deviation of `s` cells:
/// `2R+1` taps centred on index R, summing to 1. `s = 0` gives the identity `[1]`.
pub fn gaussian_1d(s: f64) -> Vec<f64> {
    let r = radius(s) as i64;
    if r == 0 {
        return vec![1.0];
    }
    let mut k: Vec<f64> = (-r..=r)
        .map(|i| normal_cdf((i as f64 + 0.5) / s) - normal_cdf((i as f64 - 0.5) / s))
        .collect();
    let sum: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= sum);
    k
}

/// [`gaussian_1d`] truncated to at most `max_r` taps per side. When that cuts the
/// kernel (it reaches beyond a grid of `max_r + 1` points), the taps stay the exact
/// cell integrals, not renormalised, so the mass that would diffuse past the grid's
/// far edge leaves it as it should.
pub fn gaussian_1d_within(s: f64, max_r: usize) -> Vec<f64> {
    if radius(s) <= max_r {
        return gaussian_1d(s);
    }
    let r = max_r as i64;
    (-r..=r)
        .map(|i| normal_cdf((i as f64 + 0.5) / s) - normal_cdf((i as f64 - 0.5) / s))
        .collect()
}

/// A 2-D kernel, row-major `(2ry+1) × (2rx+1)`, centre at (rx, ry).
#[derive(Debug, Clone)]
pub struct Kernel2d {
    pub rx: usize,
    pub ry: usize,
    pub taps: Vec<f64>,
}

impl Kernel2d {
    /// Tap at integer offset (di, dj); 0 outside the support.
    #[inline]
    pub fn at(&self, di: i64, dj: i64) -> f64 {
        let (rx, ry) = (self.rx as i64, self.ry as i64);
        if di.abs() > rx || dj.abs() > ry {
            return 0.0;
        }
        self.taps[((dj + ry) * (2 * rx + 1) + di + rx) as usize]
    }
}

/// Whether a covariance in cell units is diagonal to working precision.
pub fn is_diagonal(c: [[f64; 2]; 2]) -> bool {
    c[0][1].abs() <= 1e-12 * (c[0][0] * c[1][1]).sqrt().max(f64::MIN_POSITIVE)
}

/// The cell-integrated 2-D Gaussian kernel of covariance `c` (cells², symmetric,
/// positive semi-definite). Diagonal covariances give the exact outer product of two
/// [`gaussian_1d`] kernels (so the separable and FFT paths agree to rounding).
pub fn gaussian_2d(c: [[f64; 2]; 2]) -> Kernel2d {
    gaussian_2d_within(c, usize::MAX, usize::MAX)
}

/// Smallest standard deviation (cells) along grid x for which the correlated kernel's
/// 8-point Gauss–Legendre quadrature across each cell is used as is: below it the
/// Gaussian is narrower than the nodes' spacing (at σ = 0.002 cells every node's weight
/// underflows to 0 and the kernel would be empty), so the quadrature runs along y, or
/// the kernel is the product of its marginals when both are narrower.
pub const MIN_QUADRATURE_SIGMA: f64 = 0.3;

/// [`gaussian_2d`] with at most `max_rx` × `max_ry` taps per side (see
/// [`gaussian_1d_within`]: a cut kernel is not renormalised). The correlated kernel
/// integrates the conditional normal of y given x exactly per cell (its CDF) and x by
/// 8-point Gauss–Legendre per cell (see [`MIN_QUADRATURE_SIGMA`] for narrow kernels).
pub fn gaussian_2d_within(c: [[f64; 2]; 2], max_rx: usize, max_ry: usize) -> Kernel2d {
    let (sx, sy) = (c[0][0].max(0.0).sqrt(), c[1][1].max(0.0).sqrt());
    if is_diagonal(c) || sx == 0.0 || sy == 0.0 {
        let kx = gaussian_1d_within(sx, max_rx);
        let ky = gaussian_1d_within(sy, max_ry);
        return outer_product(&kx, &ky);
    }
    if sx < MIN_QUADRATURE_SIGMA {
        if sy < MIN_QUADRATURE_SIGMA {
            // Narrower than a cell in both axes: the kernel is nearly a delta and the
            // correlation moves almost no mass; the product of the cell-integrated
            // marginals (exact per axis).
            return gaussian_2d_within([[c[0][0], 0.0], [0.0, c[1][1]]], max_rx, max_ry);
        }
        // The quadrature runs along grid x and needs σx of a cell or so: integrate along
        // y instead (the same formula with the axes swapped), then transpose.
        let t = gaussian_2d_within([[c[1][1], c[0][1]], [c[0][1], c[0][0]]], max_ry, max_rx);
        return transposed(&t);
    }
    correlated(c, sx, sy, max_rx, max_ry)
}

/// The 2-D kernel `k(di, dj) = kx[di]·ky[dj]` of two 1-D kernels.
fn outer_product(kx: &[f64], ky: &[f64]) -> Kernel2d {
    let mut taps = Vec::with_capacity(kx.len() * ky.len());
    for &b in ky {
        for &a in kx {
            taps.push(a * b);
        }
    }
    Kernel2d {
        rx: kx.len() / 2,
        ry: ky.len() / 2,
        taps,
    }
}

/// The kernel with its axes swapped: `k(di, dj) = t(dj, di)`.
fn transposed(t: &Kernel2d) -> Kernel2d {
    let (rx, ry) = (t.ry, t.rx);
    let mut taps = vec![0.0; (2 * rx + 1) * (2 * ry + 1)];
    for dj in -(ry as i64)..=ry as i64 {
        for di in -(rx as i64)..=rx as i64 {
            taps[((dj + ry as i64) as usize) * (2 * rx + 1) + (di + rx as i64) as usize] =
                t.at(dj, di);
        }
    }
    Kernel2d { rx, ry, taps }
}

/// The correlated kernel of [`gaussian_2d_within`] for `sx = √c_xx` of at least
/// [`MIN_QUADRATURE_SIGMA`] cells (`sy = √c_yy`): the conditional normal of y given x
/// integrated exactly per cell, x by 8-point Gauss–Legendre per cell; renormalised to
/// sum 1 unless cut to `max_rx` × `max_ry` taps per side.
#[allow(clippy::excessive_precision)] // Gauss–Legendre nodes to full published precision
fn correlated(c: [[f64; 2]; 2], sx: f64, sy: f64, max_rx: usize, max_ry: usize) -> Kernel2d {
    let cut = radius(sx) > max_rx || radius(sy) > max_ry;
    let (rx, ry) = (radius(sx).min(max_rx), radius(sy).min(max_ry));
    let beta = c[0][1] / c[0][0];
    let s_cond = (c[1][1] - c[0][1] * c[0][1] / c[0][0]).max(0.0).sqrt();
    // 8-point Gauss–Legendre nodes and weights on [−1, 1].
    const GL: [(f64, f64); 8] = [
        (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
        (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
        (-0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
        (-0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
        (0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
        (0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
        (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
        (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
    ];
    let nxk = 2 * rx + 1;
    let mut taps = vec![0.0; nxk * (2 * ry + 1)];
    let norm_x = 1.0 / (sx * (2.0 * std::f64::consts::PI).sqrt());
    // The CDF at the cell edges dj ± 1/2, shared by neighbouring cells (the upper edge
    // of dj is the lower edge of dj + 1, and both are the same exact float): 2·ry + 2
    // evaluations per node instead of 2·(2·ry + 1).
    let mut cdf = vec![0.0; 2 * ry + 2];
    for di in -(rx as i64)..=rx as i64 {
        for &(node, w) in &GL {
            let x = di as f64 + 0.5 * node;
            let px = norm_x * (-0.5 * (x / sx).powi(2)).exp() * 0.5 * w;
            let mu = beta * x;
            if s_cond > 0.0 {
                for (e, c) in cdf.iter_mut().enumerate() {
                    let lower = (e as i64 - ry as i64) as f64 - 0.5;
                    *c = normal_cdf((lower - mu) / s_cond);
                }
            }
            for dj in -(ry as i64)..=ry as i64 {
                let e = (dj + ry as i64) as usize;
                let py = if s_cond > 0.0 {
                    cdf[e + 1] - cdf[e]
                } else if (dj as f64 - 0.5..dj as f64 + 0.5).contains(&mu) {
                    1.0
                } else {
                    0.0
                };
                taps[e * nxk + (di + rx as i64) as usize] += px * py;
            }
        }
    }
    if !cut {
        let sum: f64 = taps.iter().sum();
        taps.iter_mut().for_each(|v| *v /= sum);
    }
    Kernel2d { rx, ry, taps }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_std_within_2_ulp() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -707.9 * i as f64 / 200_000.0 - 1e-7 * (i % 7) as f64;
            let (a, b) = (exp_nonpositive(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 4.5e-16, "worst relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(3.0), 1.0);
        assert_eq!(exp_nonpositive(-709.0), 0.0);
        assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
    }

    #[test]
    fn kernel_moments() {
        // Cell-integrated variance = s² + 1/12 (a Gaussian convolved with a unit box).
        for &s in &[1.0, 1.7, 2.5] {
            let k = gaussian_1d(s);
            let r = (k.len() / 2) as f64;
            let var: f64 = k
                .iter()
                .enumerate()
                .map(|(i, v)| v * (i as f64 - r).powi(2))
                .sum();
            assert!((var - (s * s + 1.0 / 12.0)).abs() < 1e-6, "s={s} var={var}");
        }
        assert_eq!(gaussian_1d(0.0), vec![1.0]);
    }

    #[test]
    fn narrow_correlated_kernels_keep_their_mass() {
        // A VO covariance of centimetres on 5 m cells (σ of 0.002 and 0.014 cells,
        // correlated): the quadrature across x alone would give an empty kernel.
        let c = [
            [1.14e-4 / 25.0, 4.5e-5 / 25.0],
            [4.5e-5 / 25.0, 4.9e-3 / 25.0],
        ];
        let k = gaussian_2d(c);
        let m: f64 = k.taps.iter().sum();
        assert!((m - 1.0).abs() < 1e-12 && k.at(0, 0) > 0.999, "{k:?}");
        // Narrow along x only, wide and correlated along y: the quadrature runs along y,
        // and the kernel is the transpose of the swapped one.
        let sx2: f64 = 0.05 * 0.05;
        let c = [[sx2, 0.9 * 0.05 * 2.0], [0.9 * 0.05 * 2.0, 4.0]];
        let k = gaussian_2d(c);
        let t = gaussian_2d([[c[1][1], c[0][1]], [c[0][1], c[0][0]]]);
        let (mut m, mut syy, mut sxy) = (0.0, 0.0, 0.0);
        for dj in -(k.ry as i64)..=k.ry as i64 {
            for di in -(k.rx as i64)..=k.rx as i64 {
                let w = k.at(di, dj);
                assert_eq!(w, t.at(dj, di));
                m += w;
                syy += w * (dj * dj) as f64;
                sxy += w * (di * dj) as f64;
            }
        }
        assert!((m - 1.0).abs() < 1e-12, "{m}");
        assert!((syy - (4.0 + 1.0 / 12.0)).abs() < 1e-3, "{syy}");
        // The cross term survives the narrow axis's cell integration only in part
        // (x is mostly inside one cell), but with the right sign and size.
        assert!(sxy > 0.0 && sxy < 0.09 + 1e-3, "{sxy}");
    }

    #[test]
    fn correlated_kernel_covariance() {
        let c = [[4.0, 1.5], [1.5, 2.0]];
        let k = gaussian_2d(c);
        let (mut m, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0);
        for dj in -(k.ry as i64)..=k.ry as i64 {
            for di in -(k.rx as i64)..=k.rx as i64 {
                let w = k.at(di, dj);
                m += w;
                sxx += w * (di * di) as f64;
                sxy += w * (di * dj) as f64;
                syy += w * (dj * dj) as f64;
            }
        }
        assert!((m - 1.0).abs() < 1e-12);
        // Box-integration adds 1/12 per axis, nothing to the cross term.
        assert!((sxx - (4.0 + 1.0 / 12.0)).abs() < 1e-3, "{sxx}");
        assert!((syy - (2.0 + 1.0 / 12.0)).abs() < 1e-3, "{syy}");
        assert!((sxy - 1.5).abs() < 1e-3, "{sxy}");
    }
}
