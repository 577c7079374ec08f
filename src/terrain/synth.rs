//! Synthetic fractal terrain: spectrally filtered Gaussian noise (fractional Brownian
//! motion with a low-frequency roll-off), deterministic for a given seed.
//!
//! # The model
//!
//! Heights are a stationary Gaussian random field whose amplitude spectrum is
//!
//! ```text
//! A(k) = (1 + k²/k0²)^(−(H+1)/2),     k = |(kx, ky)| in cycles per metre,  k0 = 1/λ0
//! ```
//!
//! For `k ≫ k0` this is the spectrum of 2-D fractional Brownian motion with Hurst
//! exponent `H` (power `∝ k^−(2H+2)`, profiles with `E[(h(x+d) − h(x))²] ∝ d^2H` for
//! 0 < H < 1): a small `H` gives rough, jagged relief with much short-wavelength
//! content, `H → 1` rolling relief. Below the roll-off wavenumber `k0` the spectrum
//! flattens, so wavelengths longer than the roll-off wavelength `λ0` carry no more
//! power than `λ0` itself: without it the longest wavelength the map holds would
//! dominate and every map would be one big tilt. The field is a Matérn field of
//! smoothness `H` and correlation length `λ0 / 2π`; `H` up to 2 is accepted, which
//! gives differentiable surfaces with little short-wavelength content (the `smooth`
//! preset uses H = 2).
//!
//! # The algorithm
//!
//! 1. The post grid is `rows = round(height_m / cell_m) + 1` by
//!    `cols = round(width_m / cell_m) + 1`. The FFT domain is padded on each axis
//!    of `n` posts to the next 5-smooth length (2^a·3^b·5^c) at least `n + p`,
//!    `p = max(8, min(⌈λ0/cell⌉, max(1024, n/4)))`, because the field an FFT makes
//!    is periodic over its domain: a pad of one roll-off wavelength (over which the
//!    correlation falls to a few per cent) keeps the map's east edge from continuing
//!    into its west edge. The cap bounds memory for huge maps. The map is cropped
//!    from the padded field.
//! 2. White noise: one standard normal per padded post, row-major, drawn with
//!    `rand_distr::StandardNormal` from `ChaCha8Rng::seed_from_u64(seed)`.
//! 3. Forward 2-D FFT (`rustfft`, rows then columns), multiplication by `A(k)` with
//!    signed frequencies `kx = j/(Nc·cell)`, `ky = i/(Nr·cell)`, the mean (k = 0)
//!    zeroed; inverse FFT. The filter is real and even in k, so the field is real.
//! 4. The cropped field is shifted and scaled **exactly** to the target: its sample
//!    mean becomes `base_m` and its sample standard deviation (population form, the
//!    one [`Dem::stats`] reports) becomes `std_m`, up to the f32 storage of heights.
//!
//! Everything is in metres. The mean slope a map shows depends on the post spacing
//! (finer posts resolve more of the short-wavelength content, and for `H < 1` that
//! content is steep) and on the map size (the height scaling is by the map's own
//! standard deviation, and a small map holds less of the long-wavelength relief, so
//! it is scaled up more): see the measured numbers on [`Preset`].
//!
//! # Determinism
//!
//! The same parameters, size, cell and seed give bit-identical heights on every run,
//! machine and thread count:
//! - the noise comes from one sequential ChaCha8 stream (integer arithmetic);
//! - the FFTs are planned with [`rustfft::FftPlannerScalar`], never the default
//!   planner, which picks AVX, SSE or NEON kernels at run time and so rounds
//!   differently on different CPUs; for a given length the scalar plan is fixed;
//! - row and column FFTs run in parallel, but each transform is independent and its
//!   arithmetic does not depend on the thread that runs it; all reductions (the mean
//!   and standard deviation) are sequential;
//! - the filter `A(k)` uses this module's own `ln`/`exp` built from IEEE basic
//!   operations only (+ − × ÷, correctly rounded everywhere), not the platform `powf`.
//!
//! Two inputs still come from the platform's libm: rustfft computes its twiddle
//! factors with `f64::sin`/`cos`, and `StandardNormal`'s ziggurat uses `exp`/`ln` in
//! its rare tail and wedge branches. All mainstream libms agree on these to the last
//! bit for practically every argument, and the test suite pins a fingerprint of one
//! map so that a platform (or a dependency update) that changes any bit is noticed.

use crate::error::{Error, Result};
use crate::terrain::{Crs, Dem};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlannerScalar};

/// The largest map [`generate`] makes, in posts (16384²). The FFT works on a padded
/// complex f64 copy: about 16 bytes per padded post, up to ~6.7 GB at this limit.
pub const MAX_POSTS: usize = 16384 * 16384;

/// Parameters of the fBm terrain model (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FbmParams {
    /// Hurst exponent `H`, in (0, 2]: fBm proper for H < 1 (0.2–0.5 jagged, 0.8–1
    /// rolling); above 1 the surface is smooth (Matérn smoothness H, differentiable).
    pub hurst: f64,
    /// Roll-off wavelength `λ0 = 1/k0` (m), in [1, 1e7]: wavelengths longer than this
    /// carry no more amplitude than it does.
    pub rolloff_m: f64,
    /// Target standard deviation of the map's heights (m), in (0, 10 000].
    pub std_m: f64,
    /// Mean height of the map (m), in [−10 000, 10 000].
    pub base_m: f64,
}

impl FbmParams {
    /// These parameters with each `Some` replacing its field (a preset with overrides).
    pub fn with_overrides(
        self,
        hurst: Option<f64>,
        rolloff_m: Option<f64>,
        std_m: Option<f64>,
        base_m: Option<f64>,
    ) -> FbmParams {
        FbmParams {
            hurst: hurst.unwrap_or(self.hurst),
            rolloff_m: rolloff_m.unwrap_or(self.rolloff_m),
            std_m: std_m.unwrap_or(self.std_m),
            base_m: base_m.unwrap_or(self.base_m),
        }
    }

    /// Checks every parameter against its documented range.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, v: f64, range: &str| {
            Err(Error::invalid(
                format!("fBm {what}"),
                format!("{v}: must be finite and in {range}"),
            ))
        };
        if !(self.hurst > 0.0 && self.hurst <= 2.0) {
            return bad("Hurst exponent", self.hurst, "(0, 2]");
        }
        if !(self.rolloff_m >= 1.0 && self.rolloff_m <= 1e7) {
            return bad("roll-off wavelength (m)", self.rolloff_m, "[1, 1e7]");
        }
        if !(self.std_m > 0.0 && self.std_m <= 1e4) {
            return bad("height std (m)", self.std_m, "(0, 10000]");
        }
        if !(self.base_m >= -1e4 && self.base_m <= 1e4) {
            return bad("base height (m)", self.base_m, "[-10000, 10000]");
        }
        Ok(())
    }
}

/// Terrain roughness presets, after the paper's two 3″ DTED maps (5 km × 5 km, one
/// smooth, one rough).
///
/// | preset | H | λ0 | std | base |
/// |---|---|---|---|---|
/// | `Smooth` | 2.0 | 10 km | 22 m | 500 m |
/// | `Rough` | 0.9 | 8 km | 220 m | 1500 m |
///
/// The height std is exact by construction. Mean slopes measured with
/// [`Dem::stats`] on square maps, seeds 1–3 (min–max over the seeds):
///
/// | map | cell 30 m | 60 m | 90 m | 100 m |
/// |---|---|---|---|---|
/// | smooth 2 km | 2.25–2.85° | 2.17–2.72° | 2.11–2.99° | 2.18–3.20° |
/// | smooth 5 km | 1.15–1.24° | 1.04–1.25° | 1.13–1.57° | 0.91–1.58° |
/// | smooth 10 km | 0.71–1.13° | 0.85–1.02° | 0.96–1.13° | 0.70–1.03° |
/// | smooth 20 km | 0.70–0.87° | 0.74–0.87° | 0.75–0.80° | 0.59–0.76° |
/// | rough 2 km | 35.3–41.9° | 34.4–45.8° | 35.7–43.9° | 24.9–33.8° |
/// | rough 5 km | 30.0–32.3° | 26.4–31.5° | 18.2–26.8° | 23.0–27.8° |
/// | rough 10 km | 25.2–31.6° | 18.7–24.5° | 21.0–24.1° | 19.7–22.0° |
/// | rough 20 km | 25.8–27.0° | 22.7–23.9° | 18.1–21.8° | 19.2–20.5° |
///
/// (Reproduce with `cargo test --release -- --ignored preset_survey --nocapture`.)
///
/// Small smooth maps are steeper than 2° and cannot be otherwise at 22 m std: even a
/// plane tilted to a std σ over a side L has slope σ·√12/L, 2.2° for 22 m over 2 km.
/// The `smooth` preset is therefore dominated by wavelengths longer than the map (a
/// Matérn field with smoothness 2, beyond the fBm range H < 1): broad swells with
/// little short-wavelength texture, the kind of terrain that starves TRN.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// Gentle rolling terrain: height std 22 m, mean slope about 1° (5 km, 90 m).
    Smooth,
    /// Mountainous terrain: height std 220 m, mean slope about 18–27° (5 km, 90 m).
    Rough,
}

impl Preset {
    /// The model parameters of the preset.
    pub fn params(self) -> FbmParams {
        match self {
            Preset::Smooth => FbmParams {
                hurst: 2.0,
                rolloff_m: 10_000.0,
                std_m: 22.0,
                base_m: 500.0,
            },
            Preset::Rough => FbmParams {
                hurst: 0.9,
                rolloff_m: 8_000.0,
                std_m: 220.0,
                base_m: 1500.0,
            },
        }
    }

    /// The preset's lower-case name ("smooth", "rough").
    pub fn name(self) -> &'static str {
        match self {
            Preset::Smooth => "smooth",
            Preset::Rough => "rough",
        }
    }
}

/// Generates preset terrain `width_m` (east) × `height_m` (north) metres with posts
/// every `cell_m` metres, from `seed`. See [`generate_with`] for the grid and the
/// errors; the DEM's `format` is `"synthetic <preset> fBm seed <seed>"`.
pub fn generate(
    preset: Preset,
    width_m: f64,
    height_m: f64,
    cell_m: f64,
    seed: u64,
) -> Result<Dem> {
    let mut dem = generate_with(&preset.params(), width_m, height_m, cell_m, seed)?;
    dem.format = format!("synthetic {} fBm seed {seed}", preset.name());
    Ok(dem)
}

/// Generates terrain from `preset` with (possibly) overridden parameters `params`: the
/// same as [`generate`] when `params == preset.params()`; otherwise the DEM's `format`
/// names the preset and the parameters, `"synthetic <preset> fBm H <H> rolloff <λ0> m
/// std <std> m seed <seed>"`.
pub fn generate_from(
    preset: Preset,
    params: &FbmParams,
    width_m: f64,
    height_m: f64,
    cell_m: f64,
    seed: u64,
) -> Result<Dem> {
    if *params == preset.params() {
        return generate(preset, width_m, height_m, cell_m, seed);
    }
    let mut dem = generate_with(params, width_m, height_m, cell_m, seed)?;
    dem.format = format!(
        "synthetic {} fBm H {} rolloff {} m std {} m seed {seed}",
        preset.name(),
        params.hurst,
        params.rolloff_m,
        params.std_m
    );
    Ok(dem)
}

/// Generates fBm terrain with explicit parameters.
///
/// The DEM has `rows = round(height_m/cell_m) + 1` and `cols = round(width_m/cell_m) + 1`
/// posts, CRS `Projected { epsg: None, description: "synthetic, local metres" }`,
/// its lower-left (south-west) post at map (0, 0): `x0 = 0`, `y0 = (rows − 1)·cell_m`,
/// `dx = dy = cell_m`; `vertical_datum = "synthetic"`, `format =
/// "synthetic fBm H <H> rolloff <λ0> m std <std> m seed <seed>"`.
///
/// Errors ([`Error::Invalid`]): a size or cell that is not finite and > 0, fewer than
/// 2×2 posts, more than [`MAX_POSTS`], or parameters outside their ranges.
pub fn generate_with(
    params: &FbmParams,
    width_m: f64,
    height_m: f64,
    cell_m: f64,
    seed: u64,
) -> Result<Dem> {
    params.validate()?;
    let (rows, cols) = post_grid(width_m, height_m, cell_m)?;
    let pad_len = |n: usize| {
        let cap = (n / 4).max(1024);
        let roll = (params.rolloff_m / cell_m).ceil().min(cap as f64) as usize;
        next_smooth(n + roll.max(8))
    };
    let (nr, nc) = (pad_len(rows), pad_len(cols));

    let field = fbm_field(params, nr, nc, cell_m, seed);
    let heights = crop_to_target(params, &field, rows, cols, nc)?;
    drop(field);

    let mut dem = Dem::new(
        rows,
        cols,
        heights,
        Crs::Projected {
            epsg: None,
            description: "synthetic, local metres".into(),
        },
        0.0,
        (rows - 1) as f64 * cell_m,
        cell_m,
        cell_m,
    )?;
    dem.vertical_datum = "synthetic".into();
    dem.format = format!(
        "synthetic fBm H {} rolloff {} m std {} m seed {seed}",
        params.hurst, params.rolloff_m, params.std_m
    );
    Ok(dem)
}

/// The post grid (rows, cols) of a `width_m × height_m` map with posts every `cell_m`
/// metres; sizes that are not finite and > 0, fewer than 2×2 posts or more than
/// [`MAX_POSTS`] are refused.
fn post_grid(width_m: f64, height_m: f64, cell_m: f64) -> Result<(usize, usize)> {
    for (what, v) in [
        ("width (m)", width_m),
        ("height (m)", height_m),
        ("cell (m)", cell_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::invalid(
                format!("synthetic terrain {what}"),
                format!("{v}: must be finite and > 0"),
            ));
        }
    }
    let rows_f = (height_m / cell_m).round() + 1.0;
    let cols_f = (width_m / cell_m).round() + 1.0;
    if rows_f < 2.0 || cols_f < 2.0 {
        return Err(Error::invalid(
            "synthetic terrain size",
            format!(
                "{width_m} m × {height_m} m at {cell_m} m posts gives {cols_f}×{rows_f} posts: need at least 2×2"
            ),
        ));
    }
    if rows_f * cols_f > MAX_POSTS as f64 {
        return Err(Error::invalid(
            "synthetic terrain size",
            format!(
                "{width_m} m × {height_m} m at {cell_m} m posts gives {cols_f}×{rows_f} posts: more than the limit of 16384²"
            ),
        ));
    }
    Ok((rows_f as usize, cols_f as usize))
}

/// The map's heights: the `rows × cols` north-west corner of the padded `field` (row
/// length `nc`), shifted and scaled to the exact target mean and standard deviation
/// of `params` (sequential sums, so the result does not depend on threads). A field
/// with no finite, positive spread is refused.
fn crop_to_target(
    params: &FbmParams,
    field: &[f64],
    rows: usize,
    cols: usize,
    nc: usize,
) -> Result<Vec<f32>> {
    // Crop, then shift and scale to the exact target mean and standard deviation.
    let n = (rows * cols) as f64;
    let mut sum = 0.0;
    for r in 0..rows {
        for &v in &field[r * nc..r * nc + cols] {
            sum += v;
        }
    }
    let mean = sum / n;
    let mut ss = 0.0;
    for r in 0..rows {
        for &v in &field[r * nc..r * nc + cols] {
            ss += (v - mean) * (v - mean);
        }
    }
    let sd = (ss / n).sqrt();
    if !(sd > 0.0 && sd.is_finite()) {
        return Err(Error::invalid(
            "synthetic terrain",
            format!("degenerate field (std {sd}) for {cols}×{rows} posts"),
        ));
    }
    let gain = params.std_m / sd;
    let mut heights = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        heights.extend(
            field[r * nc..r * nc + cols]
                .iter()
                .map(|&v| (params.base_m + (v - mean) * gain) as f32),
        );
    }
    Ok(heights)
}

/// The filtered field on the padded `nr × nc` grid, row-major, arbitrary scale.
fn fbm_field(params: &FbmParams, nr: usize, nc: usize, cell_m: f64, seed: u64) -> Vec<f64> {
    use rand::SeedableRng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut buf: Vec<Complex<f64>> = (0..nr * nc)
        .map(|_| Complex::new(StandardNormal.sample(&mut rng), 0.0))
        .collect();

    let mut planner = FftPlannerScalar::<f64>::new();
    let (row_fwd, row_inv) = (planner.plan_fft_forward(nc), planner.plan_fft_inverse(nc));
    let (col_fwd, col_inv) = (planner.plan_fft_forward(nr), planner.plan_fft_inverse(nr));

    fft_rows(&mut buf, nc, &*row_fwd);
    fft_cols(&mut buf, nr, nc, &*col_fwd);

    // A(k) = (1 + k²/k0²)^(−(H+1)/2) with k in cycles/m; k/k0 = k·λ0.
    let expo = -(params.hurst + 1.0) / 2.0;
    let signed = |i: usize, n: usize| {
        if i <= n / 2 {
            i as f64
        } else {
            i as f64 - n as f64
        }
    };
    let (fy_step, fx_step) = (
        params.rolloff_m / (nr as f64 * cell_m),
        params.rolloff_m / (nc as f64 * cell_m),
    );
    let filt_x: Vec<f64> = (0..nc).map(|j| sq(signed(j, nc) * fx_step)).collect();
    buf.par_chunks_mut(nc).enumerate().for_each(|(i, row)| {
        let ky2 = sq(signed(i, nr) * fy_step);
        for (v, &kx2) in row.iter_mut().zip(&filt_x) {
            *v *= det_pow(1.0 + kx2 + ky2, expo);
        }
    });
    buf[0] = Complex::new(0.0, 0.0);

    fft_cols(&mut buf, nr, nc, &*col_inv);
    fft_rows(&mut buf, nc, &*row_inv);
    buf.into_iter().map(|c| c.re).collect()
}

#[inline]
fn sq(x: f64) -> f64 {
    x * x
}

/// In-place FFT of every row (length `nc`) of a row-major buffer.
fn fft_rows(buf: &mut [Complex<f64>], nc: usize, fft: &dyn Fft<f64>) {
    const ROWS_PER_TASK: usize = 16;
    buf.par_chunks_mut(nc * ROWS_PER_TASK).for_each(|chunk| {
        let mut scratch = vec![Complex::new(0.0, 0.0); fft.get_inplace_scratch_len()];
        fft.process_with_scratch(chunk, &mut scratch);
    });
}

/// In-place FFT of every column (length `nr`) of a row-major `nr × nc` buffer: blocks
/// of columns are gathered into contiguous rows, transformed and scattered back.
fn fft_cols(buf: &mut [Complex<f64>], nr: usize, nc: usize, fft: &dyn Fft<f64>) {
    const BLOCK: usize = 256;
    let mut tmp = vec![Complex::new(0.0, 0.0); nr * BLOCK.min(nc)];
    for c0 in (0..nc).step_by(BLOCK) {
        let w = BLOCK.min(nc - c0);
        let tmp = &mut tmp[..nr * w];
        for r in 0..nr {
            let src = &buf[r * nc + c0..r * nc + c0 + w];
            for (k, &v) in src.iter().enumerate() {
                tmp[k * nr + r] = v;
            }
        }
        fft_rows(tmp, nr, fft);
        for r in 0..nr {
            let dst = &mut buf[r * nc + c0..r * nc + c0 + w];
            for (k, d) in dst.iter_mut().enumerate() {
                *d = tmp[k * nr + r];
            }
        }
    }
}

/// The smallest 5-smooth number (2^a·3^b·5^c) ≥ n: lengths rustfft transforms fast.
fn next_smooth(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut k = m;
        for p in [2, 3, 5] {
            while k.is_multiple_of(p) {
                k /= p;
            }
        }
        if k == 1 {
            return m;
        }
        m += 1;
    }
}

/// `x^y` for x ≥ 1 (normal, finite) from IEEE basic operations only, so that it is
/// bit-identical on every platform (relative error ~1e-15).
fn det_pow(x: f64, y: f64) -> f64 {
    det_exp(y * det_ln(x))
}

/// Natural logarithm of a positive normal finite `x`, basic operations only:
/// `x = m·2^e` with m in (√½, √2], `ln m = 2·atanh(s)`, `s = (m−1)/(m+1)`, |s| < 0.172,
/// by its series to s²³ (truncation < 1e-19).
fn det_ln(x: f64) -> f64 {
    debug_assert!(x.is_normal() && x > 0.0);
    let bits = x.to_bits();
    let mut e = ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52));
    if m > std::f64::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let mut p = 1.0 / 23.0;
    for j in (0..11).rev() {
        p = p * s2 + 1.0 / (2 * j + 1) as f64;
    }
    e as f64 * std::f64::consts::LN_2 + 2.0 * s * p
}

/// `e^y` for y ≤ 700, basic operations only: `y = n·ln 2 + r`, |r| ≤ 0.35, Taylor to
/// r¹⁷ (truncation < 1e-22), times 2^n built from its bits. 0 below −700.
fn det_exp(y: f64) -> f64 {
    debug_assert!(y <= 700.0);
    if y.is_nan() || y < -700.0 {
        return 0.0;
    }
    let n = (y / std::f64::consts::LN_2).round();
    let r = y - n * std::f64::consts::LN_2;
    let mut p = 1.0;
    for k in (1..=17).rev() {
        p = 1.0 + p * r / k as f64;
    }
    p * f64::from_bits(((n as i64 + 1023) as u64) << 52)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn det_math_matches_libm() {
        for &x in &[1.0, 1.0000001, 1.5, 2.0, 3.7, 10.0, 1e3, 1e6, 1e12, 4.2e15] {
            let l = det_ln(x);
            assert!(
                (l - x.ln()).abs() <= 4e-16 * x.ln().abs().max(1.0),
                "ln {x}: {l}"
            );
            for &y in &[-0.5, -0.95, -1.0, -0.6] {
                let p = det_pow(x, y);
                let want = x.powf(y);
                assert!(((p - want) / want).abs() < 1e-13, "{x}^{y}: {p} vs {want}");
            }
        }
        assert_eq!(det_exp(0.0), 1.0);
        assert!(((det_exp(-20.0) - (-20.0f64).exp()) / (-20.0f64).exp()).abs() < 1e-14);
        assert_eq!(det_exp(-800.0), 0.0);
    }

    #[test]
    fn smooth_sizes() {
        assert_eq!(next_smooth(1), 1);
        assert_eq!(next_smooth(7), 8);
        assert_eq!(next_smooth(121), 125);
        assert_eq!(next_smooth(1025), 1080);
    }
}
