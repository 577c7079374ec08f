//! The CPU reference backend: f64 on nalgebra storage, rayon over grid rows.
//!
//! The density is a `DMatrix<f64>` of shape `nx × ny` (column j = grid row j, so the
//! flat index is `k = j·nx + i` as in [`Grid`]). Every reduction is computed per row in
//! parallel and the per-row partial results are then combined **sequentially in row
//! order**, so results are bit-identical whatever the number of threads.

use super::{Backend, DeviceClass, DiffusionMethod, Measurement, Moments, UpdateOutcome};
use super::{AUTO_SEPARABLE_MAX_RADIUS, BORDER_CELLS, MAX_DIRECT_CELLS};
use crate::error::{Error, Result};
use crate::pmf::grid::{dem_affine, Grid};
use crate::pmf::kernel::{self, Kernel2d};
use crate::terrain::Dem;
use nalgebra::DMatrix;
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::FftPlannerScalar as FftPlanner;
use std::sync::Arc;

/// The carried mass is renormalised to 1 when it leaves this range: many decades from
/// f64's under- and overflow (1e∓308), so the extra pass is rarely taken.
const MASS_RANGE: std::ops::RangeInclusive<f64> = 1e-30..=1e30;

/// The update pass is redone shifted by the maximum log-likelihood when that maximum
/// is below this (an innovation of about 9σ): then the unshifted weights p·e^ℓ are at
/// most 4e-18·p and start to lose bits for cells of small mass; above it the first,
/// unshifted pass is kept (one pass instead of two).
const UNSHIFTED_MIN_LOG_LIKELIHOOD: f64 = -40.0;

/// Below this sum of weights relative to the carried mass the likely cells carry almost
/// no mass and the weights are near f64's subnormals (2e-308): the update is redone
/// with the exact shift max(ℓ + ln p), which cannot underflow.
const MIN_RELATIVE_UPDATE_SUM: f64 = 1e-250;

/// FFT round-off leaves about ±1e-16 × the peak in every cell; values below this
/// fraction of the peak (four decades above the round-off) are set to zero.
const FFT_ZERO_FLOOR: f64 = 1e-12;

/// The f64 CPU backend (see the module docs).
pub struct CpuBackend {
    grid: Grid,
    density: DMatrix<f64>,
    scratch: DMatrix<f64>,
    dem: Option<Arc<Dem>>,
    planner: FftPlanner<f64>,
    /// Total of `density`: the density is kept unnormalised between stages and this
    /// factor carried instead (saves a full pass per stage); renormalised when it
    /// drifts far from 1.
    mass: f64,
}

impl Default for CpuBackend {
    fn default() -> Self {
        Self::new()
    }
}

impl CpuBackend {
    /// An empty backend; call [`Backend::set_terrain`] and [`Backend::set_density`].
    pub fn new() -> Self {
        let grid = Grid::new(3, 3, 1.0, 1.0, [0.0, 0.0], 0.0).expect("valid 3×3 grid");
        CpuBackend {
            grid,
            density: DMatrix::from_element(3, 3, 1.0 / 9.0),
            scratch: DMatrix::zeros(3, 3),
            dem: None,
            planner: FftPlanner::new(),
            mass: 1.0,
        }
    }

    fn nx(&self) -> usize {
        self.grid.nx
    }

    /// Per-cell affine map into DEM grid coordinates: (col, row) of cell (i, j) is
    /// `(c0 + i·ci + j·cj, r0 + i·ri + j·rj)`.
    fn dem_affine(&self, dem: &Dem) -> [f64; 6] {
        dem_affine(&self.grid, dem)
    }

    /// Sum of the density (deterministic order).
    fn total(&self) -> f64 {
        row_sums(self.density.as_slice(), self.nx()).iter().sum()
    }

    fn scale(&mut self, f: f64) {
        let nx = self.nx();
        self.density
            .as_mut_slice()
            .par_chunks_mut(nx)
            .for_each(|row| row.iter_mut().for_each(|v| *v *= f));
    }

    /// Two 1-D passes with zero padding (x, then y), fused: the grid rows are cut into
    /// bands, one task each; a band keeps a ring of the `2·ry + 1` x-filtered rows its
    /// current output row needs (the x pass of each input row is done once per band,
    /// plus `ry` rows of overlap at each band edge), so the density is read once and
    /// the result written once instead of streaming an intermediate grid through
    /// memory twice. Each cell's sums are the same as two separate passes (x, then y in
    /// tap order). The result goes to the scratch buffer, which is then swapped in.
    /// Returns the total of the result.
    fn separable(&mut self, kx: &[f64], ky: &[f64]) -> f64 {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let ry = ky.len() / 2;
        let cap = 2 * ry + 1;
        // Bands of at least 64 rows (the x overlap stays ≤ 2·ry/64 of the x work) and
        // enough of them to keep every thread busy.
        let band_rows = ny.div_ceil(4 * rayon::current_num_threads()).max(64);
        let src = self.density.as_slice();
        let sums: Vec<Vec<f64>> = self
            .scratch
            .as_mut_slice()
            .par_chunks_mut(band_rows * nx)
            .enumerate()
            .map(|(b, band)| {
                let j0 = b * band_rows;
                let mut ring = vec![0.0; cap * nx];
                let mut pad = Vec::new();
                // Input rows x-filtered so far: those below `next`.
                let mut next = j0.saturating_sub(ry);
                let mut row_sums = Vec::with_capacity(band.len() / nx);
                let mut pairs: Vec<simd::Pair> = Vec::with_capacity(ry);
                for (jj, out) in band.chunks_mut(nx).enumerate() {
                    let j = j0 + jj;
                    let need = (j + ry + 1).min(ny);
                    while next < need {
                        let slot = next % cap;
                        simd::convolve_row(
                            &mut ring[slot * nx..(slot + 1) * nx],
                            &src[next * nx..(next + 1) * nx],
                            kx,
                            &mut pad,
                        );
                        next += 1;
                    }
                    // Grid row s sits in ring slot s % cap.
                    pairs.clear();
                    pairs.extend((1..=ry).map(|t| {
                        let lo = j.checked_sub(t).map(|s| s % cap);
                        (lo, (j + t < ny).then(|| (j + t) % cap))
                    }));
                    simd::convolve_column(out, &ring, j % cap, &pairs, ky);
                    row_sums.push(simd::sum(out));
                }
                row_sums
            })
            .collect();
        std::mem::swap(&mut self.density, &mut self.scratch);
        sums.iter().flatten().sum()
    }

    /// Rescales the density to total 1 when its carried mass has drifted out of
    /// [`MASS_RANGE`].
    fn keep_in_range(&mut self) {
        if !MASS_RANGE.contains(&self.mass) {
            let m = self.mass;
            let nx = self.nx();
            self.density
                .as_mut_slice()
                .par_chunks_mut(nx)
                .for_each(|row| row.iter_mut().for_each(|v| *v /= m));
            self.mass = 1.0;
        }
    }

    fn fft(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        // Any length ≥ n + r keeps the circular convolution free of wrap-around on the
        // grid; the next 7-smooth one keeps rustfft on its small-prime butterflies
        // (a prime length such as 211 falls to Rader's algorithm, several times slower).
        let (mx, my) = (next_smooth(nx + k.rx), next_smooth(ny + k.ry));
        let mut a = vec![Complex::new(0.0, 0.0); mx * my];
        let mut b = vec![Complex::new(0.0, 0.0); mx * my];
        let d = self.density.as_slice();
        for j in 0..ny {
            for i in 0..nx {
                a[j * mx + i].re = d[j * nx + i];
            }
        }
        for dj in -(k.ry as i64)..=k.ry as i64 {
            for di in -(k.rx as i64)..=k.rx as i64 {
                let i = di.rem_euclid(mx as i64) as usize;
                let j = dj.rem_euclid(my as i64) as usize;
                b[j * mx + i].re = k.at(di, dj);
            }
        }
        fft2d(&mut self.planner, &mut a, mx, my, false);
        fft2d(&mut self.planner, &mut b, mx, my, false);
        a.iter_mut().zip(&b).for_each(|(x, y)| *x *= y);
        fft2d(&mut self.planner, &mut a, mx, my, true);
        let norm = 1.0 / (mx * my) as f64;
        let peak = a.iter().map(|z| z.re).fold(0.0f64, f64::max) * norm;
        // FFT round-off leaves ±1e-16 × peak everywhere: zero it rather than let it act
        // as probability mass in every cell.
        let floor = FFT_ZERO_FLOOR * peak;
        let out = self.density.as_mut_slice();
        for j in 0..ny {
            for i in 0..nx {
                let v = a[j * mx + i].re * norm;
                out[j * nx + i] = if v > floor { v } else { 0.0 };
            }
        }
    }

    /// The 2-D convolution with a small (possibly correlated) kernel as a direct
    /// stencil: `out[j][i] = Σ_{dj,di} k(di, dj) · p[j−dj][i−di]` with zero padding (the
    /// same linear convolution the FFT path computes, without its round-off floor).
    /// The rows are zero-padded by `rx` on each side once; each output row then keeps a
    /// block of 16 cells in registers over all taps of one kernel row
    /// ([`simd::stencil_row`]): one load per tap and cell instead of the two loads and a
    /// store of an `axpy` per tap. Every cell sums its terms in the same order (dj, then
    /// di ascending), and a padded zero adds `w · 0 = +0`, so the result is bit-identical
    /// to the tap-by-tap sum. Cost: cells × taps multiply-adds.
    fn stencil(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let (rx, ry) = (k.rx, k.ry as i64);
        let pw = nx + 2 * rx;
        let src = self.density.as_slice();
        let mut padded = vec![0.0; pw * ny];
        padded
            .par_chunks_mut(pw)
            .zip(src.par_chunks(nx))
            .for_each(|(p, row)| p[rx..rx + nx].copy_from_slice(row));
        let taps_per_row = 2 * rx + 1;
        self.scratch
            .as_mut_slice()
            .par_chunks_mut(nx)
            .enumerate()
            .for_each(|(j, out)| {
                out.fill(0.0);
                for dj in -ry..=ry {
                    let s = j as i64 - dj;
                    if s < 0 || s >= ny as i64 {
                        continue;
                    }
                    let s = s as usize;
                    let t0 = (dj + ry) as usize * taps_per_row;
                    simd::stencil_row(
                        out,
                        &padded[s * pw..(s + 1) * pw],
                        &k.taps[t0..t0 + taps_per_row],
                    );
                }
            });
        std::mem::swap(&mut self.density, &mut self.scratch);
    }

    /// The literal O(N²) sum (`predict` refuses grids above [`MAX_DIRECT_CELLS`]).
    fn direct(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let src = self.density.as_slice();
        // The literal double sum over every (target, source) pair of eq. 11.
        self.scratch
            .as_mut_slice()
            .par_chunks_mut(nx)
            .enumerate()
            .for_each(|(j, out)| {
                for (i, o) in out.iter_mut().enumerate() {
                    let mut acc = 0.0;
                    for l in 0..ny {
                        for m in 0..nx {
                            acc += k.at(i as i64 - m as i64, j as i64 - l as i64) * src[l * nx + m];
                        }
                    }
                    *o = acc;
                }
            });
        std::mem::swap(&mut self.density, &mut self.scratch);
    }
}

/// Vectorised inner loops. Each has a portable body and, on x86-64 CPUs with AVX2, the
/// same body compiled for AVX2 and chosen at run time. Only element-wise additions and
/// multiplications are vectorised (Rust never contracts them into FMA), so both
/// versions give bit-identical results.
mod simd {
    /// Runs `body` for `i = 0, B, 2B, …` over `0..n` with `const B: usize` = 16 while
    /// 16 cells remain, then 4, then 1: the register-blocking of every kernel below
    /// (`body` calls that kernel's `block::<B>(…, i)`). A macro, since a closure cannot
    /// be generic over `B`.
    macro_rules! blocks_16_4_1 {
        ($n:expr, |$i:ident, $b:ident| $body:expr) => {{
            let n = $n;
            let mut $i = 0;
            {
                const $b: usize = 16;
                while $i + $b <= n {
                    $body;
                    $i += $b;
                }
            }
            {
                const $b: usize = 4;
                while $i + $b <= n {
                    $body;
                    $i += $b;
                }
            }
            {
                const $b: usize = 1;
                while $i < n {
                    $body;
                    $i += $b;
                }
            }
        }};
    }

    /// `out[i] += Σ_t taps[t] · pad[i + 2r − t]` for `t = 0 … 2r` in that order
    /// (`pad` is the source row with `r` zeros on each side, so `t` is the offset
    /// `di = t − r`), `B` cells at a time in registers.
    #[inline(always)]
    fn stencil_block<const B: usize>(out: &mut [f64], pad: &[f64], taps: &[f64], i: usize) {
        let r2 = taps.len() - 1;
        let mut acc = [0.0; B];
        acc.copy_from_slice(&out[i..i + B]);
        for (t, &w) in taps.iter().enumerate() {
            let s = &pad[i + r2 - t..i + r2 - t + B];
            for l in 0..B {
                acc[l] += w * s[l];
            }
        }
        out[i..i + B].copy_from_slice(&acc);
    }

    #[inline(always)]
    fn stencil_row_body(out: &mut [f64], pad: &[f64], taps: &[f64]) {
        let n = out.len();
        debug_assert_eq!(pad.len(), n + taps.len() - 1);
        blocks_16_4_1!(n, |i, B| stencil_block::<B>(out, pad, taps, i));
    }

    crate::simd::avx2_dispatch! {
        /// One kernel row of the 2-D stencil (see [`stencil_block`]); `pad.len()` must be
        /// `out.len() + taps.len() − 1`.
        pub fn stencil_row(out: &mut [f64], pad: &[f64], taps: &[f64]) {
            stencil_row_body(out, pad, taps)
        }
    }

    /// `out = row ∗ k` for a symmetric kernel (`k[r−t] = k[r+t]`, as every Gaussian
    /// here): the row is zero-padded into `pad`, then `out[i] = k[r]·row[i] +
    /// Σ_t k[r+t]·(row[i−t] + row[i+t])` (terms added in `t` order), half the
    /// multiplications of the plain sum, 16 cells at a time in registers.
    #[inline(always)]
    fn convolve_body(out: &mut [f64], row: &[f64], k: &[f64], pad: &mut Vec<f64>) {
        let (n, r) = (row.len(), k.len() / 2);
        pad.clear();
        pad.resize(n + 2 * r, 0.0);
        pad[r..r + n].copy_from_slice(row);
        #[inline(always)]
        fn block<const B: usize>(out: &mut [f64], pad: &[f64], k: &[f64], i: usize) {
            let r = k.len() / 2;
            let c = &pad[r + i..r + i + B];
            let mut acc = [0.0; B];
            for l in 0..B {
                acc[l] = k[r] * c[l];
            }
            for t in 1..=r {
                let w = k[r + t];
                let lo = &pad[r + i - t..r + i - t + B];
                let hi = &pad[r + i + t..r + i + t + B];
                for l in 0..B {
                    acc[l] += w * (lo[l] + hi[l]);
                }
            }
            out[i..i + B].copy_from_slice(&acc);
        }
        blocks_16_4_1!(n, |i, B| block::<B>(out, pad, k, i));
    }

    /// One output row of the separable pass along grid y: `out[i] = k[r]·c[i] +
    /// Σ_t k[r+t]·(lo_t[i] + hi_t[i])`, where `c` is row `centre` of `rows` (rows of
    /// `out.len()` values, flat) and `(lo_t, hi_t)` the rows `pairs[t−1]` (those of grid
    /// rows `j−t` and `j+t`), terms in `t` order; a missing row (beyond the grid, `None`)
    /// is zero and its term is `k[r+t]·hi_t[i]` (or `lo_t`) alone. 16 cells at a time
    /// in registers.
    #[inline(always)]
    fn convolve_column_body(
        out: &mut [f64],
        rows: &[f64],
        centre: usize,
        pairs: &[Pair],
        k: &[f64],
    ) {
        #[inline(always)]
        fn block<const B: usize>(
            out: &mut [f64],
            rows: &[f64],
            centre: usize,
            pairs: &[Pair],
            k: &[f64],
            i: usize,
        ) {
            let (n, r) = (out.len(), k.len() / 2);
            let at = |s: usize| -> [f64; B] {
                let o = s * n + i;
                rows[o..o + B].try_into().expect("a block of B cells")
            };
            let c = at(centre);
            let mut acc = [0.0; B];
            for l in 0..B {
                acc[l] = k[r] * c[l];
            }
            for (t, pair) in pairs.iter().enumerate() {
                let w = k[r + 1 + t];
                match *pair {
                    (Some(lo), Some(hi)) => {
                        let (lo, hi) = (at(lo), at(hi));
                        for l in 0..B {
                            acc[l] += w * (lo[l] + hi[l]);
                        }
                    }
                    (Some(one), None) | (None, Some(one)) => {
                        let one = at(one);
                        for l in 0..B {
                            acc[l] += w * one[l];
                        }
                    }
                    (None, None) => {}
                }
            }
            out[i..i + B].copy_from_slice(&acc);
        }
        blocks_16_4_1!(out.len(), |i, B| block::<B>(out, rows, centre, pairs, k, i));
    }

    /// The rows (indices into the row buffer) of grid rows `j − t` and `j + t` in the
    /// pass along y (`None`: beyond the grid).
    pub type Pair = (Option<usize>, Option<usize>);

    crate::simd::avx2_dispatch! {
        /// See [`convolve_column_body`]; `pairs.len()` must be `k.len() / 2`.
        pub fn convolve_column(out: &mut [f64], rows: &[f64], centre: usize, pairs: &[Pair], k: &[f64]) {
            debug_assert_eq!(pairs.len(), k.len() / 2);
            convolve_column_body(out, rows, centre, pairs, k)
        }
    }

    /// Lanes of the deterministic sums: element `i` of a slice goes to lane `i % 16`,
    /// and the lanes are added pairwise in a fixed order ([`fold_lanes`]). The result
    /// depends only on the values (not on the machine, the thread count or whether
    /// AVX2 is used), and the 16 independent chains let the sum vectorise.
    const LANES: usize = 16;

    #[inline(always)]
    fn fold_lanes(mut a: [f64; LANES]) -> f64 {
        let mut w = LANES / 2;
        while w > 0 {
            for l in 0..w {
                a[l] += a[l + w];
            }
            w /= 2;
        }
        a[0]
    }

    #[inline(always)]
    fn sum_body(v: &[f64]) -> f64 {
        let mut acc = [0.0; LANES];
        let mut chunks = v.chunks_exact(LANES);
        for c in &mut chunks {
            for l in 0..LANES {
                acc[l] += c[l];
            }
        }
        for (a, &x) in acc.iter_mut().zip(chunks.remainder()) {
            *a += x;
        }
        fold_lanes(acc)
    }

    crate::simd::avx2_dispatch! {
        /// `Σ v` in the lane order of [`LANES`].
        pub fn sum(v: &[f64]) -> f64 {
            sum_body(v)
        }
    }

    #[inline(always)]
    fn moments_body(row: &[f64], c: f64, dx: f64) -> [f64; 3] {
        let (mut a0, mut a1, mut a2) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
        // Cell indices as exact f64 integers (base + lane), so `u` is computed as
        // `(i − c)·dx` for every cell without integer-to-float conversions per lane.
        let off: [f64; LANES] = std::array::from_fn(|l| l as f64);
        let mut base = 0.0f64;
        let mut chunks = row.chunks_exact(LANES);
        for ch in &mut chunks {
            for l in 0..LANES {
                let u = (base + off[l] - c) * dx;
                let p = ch[l];
                let pu = p * u;
                a0[l] += p;
                a1[l] += pu;
                a2[l] += pu * u;
            }
            base += LANES as f64;
        }
        for (l, &p) in chunks.remainder().iter().enumerate() {
            let u = (base + off[l] - c) * dx;
            let pu = p * u;
            a0[l] += p;
            a1[l] += pu;
            a2[l] += pu * u;
        }
        [fold_lanes(a0), fold_lanes(a1), fold_lanes(a2)]
    }

    crate::simd::avx2_dispatch! {
        /// `[Σp, Σp·u, Σp·u²]` over a row with `u = (i − c)·dx` (lane order of [`sum`]).
        pub fn row_moments(row: &[f64], c: f64, dx: f64) -> [f64; 3] {
            moments_body(row, c, dx)
        }
    }

    #[inline(always)]
    fn max_body(v: &[f64]) -> f64 {
        let mut m = [f64::NEG_INFINITY; LANES];
        let mut chunks = v.chunks_exact(LANES);
        for ch in &mut chunks {
            for l in 0..LANES {
                m[l] = if ch[l] > m[l] { ch[l] } else { m[l] };
            }
        }
        for (a, &x) in m.iter_mut().zip(chunks.remainder()) {
            *a = if x > *a { x } else { *a };
        }
        m.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    crate::simd::avx2_dispatch! {
        /// The largest value (−∞ for an empty slice; NaNs are skipped).
        pub fn max(v: &[f64]) -> f64 {
            max_body(v)
        }
    }

    #[inline(always)]
    fn weights_body(l: &mut [f64], p: &[f64], shift: f64) -> (f64, f64) {
        // p ≥ 0 and finite, so p · e is 0 where p is; e ∈ [0, 1].
        let mut acc = [0.0; LANES];
        let mut best = [f64::NEG_INFINITY; LANES];
        let n = l.len().min(p.len());
        let (l, p) = (&mut l[..n], &p[..n]);
        let mut lc = l.chunks_exact_mut(LANES);
        let mut pc = p.chunks_exact(LANES);
        for (lb, pb) in (&mut lc).zip(&mut pc) {
            for k in 0..LANES {
                let (lv, pv) = (lb[k], pb[k]);
                let cand = if pv > 0.0 { lv } else { f64::NEG_INFINITY };
                best[k] = if cand > best[k] { cand } else { best[k] };
                let w = pv * crate::pmf::kernel::exp_nonpositive(lv - shift);
                lb[k] = w;
                acc[k] += w;
            }
        }
        for (k, (lv, &pv)) in lc
            .into_remainder()
            .iter_mut()
            .zip(pc.remainder())
            .enumerate()
        {
            if pv > 0.0 && *lv > best[k] {
                best[k] = *lv;
            }
            let w = pv * crate::pmf::kernel::exp_nonpositive(*lv - shift);
            *lv = w;
            acc[k] += w;
        }
        let mx = best.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (mx, fold_lanes(acc))
    }

    crate::simd::avx2_dispatch! {
        /// `l[i] ← p[i] · exp(l[i] − shift)` (the update's weights; ℓ = −∞ gives 0);
        /// returns the largest `ℓ` among cells with `p > 0` (before the shift; −∞ if none)
        /// and `Σ` of the weights ([`sum`]'s lane order).
        pub fn weights(l: &mut [f64], p: &[f64], shift: f64) -> (f64, f64) {
            weights_body(l, p, shift)
        }
    }

    #[inline(always)]
    fn run_body(out: &mut [f64], fc: &[f64], b0: f64, b1: f64, y: f64, inv_2s2: f64) {
        let d = b1 - b0;
        for (o, &f) in out.iter_mut().zip(fc) {
            let z = b0 + d * f;
            *o = -(y - z) * (y - z) * inv_2s2;
        }
    }

    crate::simd::avx2_dispatch! {
        /// One run of cells between the same two blended DEM values `b0, b1` (finite):
        /// `z = b0 + (b1 − b0)·fc`, `out = −(y − z)²·inv_2s2`.
        pub fn run_log_likelihood(out: &mut [f64], fc: &[f64], b0: f64, b1: f64, y: f64, inv_2s2: f64) {
            run_body(out, fc, b0, b1, y, inv_2s2)
        }
    }

    crate::simd::avx2_dispatch! {
        /// `out = row ∗ k` (centred symmetric kernel, zero padding; `pad` is scratch).
        pub fn convolve_row(out: &mut [f64], row: &[f64], k: &[f64], pad: &mut Vec<f64>) {
            convolve_body(out, row, k, pad)
        }
    }
}

/// Largest kernel (taps) that `auto` applies as a direct 2-D stencil rather than by
/// FFT: 17 × 17 (radius 8 cells, σ ≈ 2 cells). Below it the stencil's cells × taps
/// vectorised multiply-adds beat three padded complex FFTs of the grid on this class of
/// machine (measured: `vtrn montecarlo --profile` over paper-rough, whose VO
/// covariances give correlated kernels of radius 2–5).
pub const STENCIL_MAX_TAPS: usize = 17 * 17;

/// The smallest `m ≥ n` whose prime factors are all 2, 3, 5 or 7 (a length rustfft
/// transforms with its fast small-prime butterflies). At most ~1.3·n for n ≥ 8.
pub fn next_smooth(n: usize) -> usize {
    let smooth = |mut m: usize| {
        for p in [2, 3, 5, 7] {
            while m.is_multiple_of(p) {
                m /= p;
            }
        }
        m == 1
    };
    (n.max(1)..)
        .find(|&m| smooth(m))
        .expect("7-smooth numbers are unbounded")
}

/// Per-row sums of a row-major buffer of row length `nx`, in row order.
fn row_sums(v: &[f64], nx: usize) -> Vec<f64> {
    v.par_chunks(nx).map(simd::sum).collect()
}

/// In-place 2-D FFT of a row-major `w × h` complex buffer (unnormalised inverse).
fn fft2d(planner: &mut FftPlanner<f64>, a: &mut [Complex<f64>], w: usize, h: usize, inverse: bool) {
    let (fw, fh) = if inverse {
        (planner.plan_fft_inverse(w), planner.plan_fft_inverse(h))
    } else {
        (planner.plan_fft_forward(w), planner.plan_fft_forward(h))
    };
    a.par_chunks_mut(w).for_each(|row| fw.process(row));
    // Columns: transpose, transform rows, transpose back.
    let mut t = vec![Complex::new(0.0, 0.0); w * h];
    for j in 0..h {
        for i in 0..w {
            t[i * h + j] = a[j * w + i];
        }
    }
    t.par_chunks_mut(h).for_each(|col| fh.process(col));
    for i in 0..w {
        for j in 0..h {
            a[j * w + i] = t[i * h + j];
        }
    }
}

/// How the cells of every grid row fall on DEM columns, when that is the same for all
/// rows (an unrotated grid on a DEM whose columns run along grid x: the affine map's
/// `∂col/∂j = ∂row/∂i = 0`). Built once per update: maximal runs of consecutive cells
/// in the same DEM column interval `[c0, c0+1]` (or outside the DEM), and each cell's
/// fraction `fc` in it, computed exactly as the per-cell lookup computes them.
struct ColumnRuns {
    /// `(first cell, one past the last, c0)`; `c0 = None` outside `[0, cols−1]`.
    runs: Vec<(usize, usize, Option<usize>)>,
    fc: Vec<f64>,
    /// The DEM columns `lo..=hi` a row's blended buffer spans (`None`: no cell inside).
    span: Option<(usize, usize)>,
}

impl ColumnRuns {
    fn new(dem: &Dem, aff: &[f64; 6], nx: usize) -> Option<ColumnRuns> {
        if aff[2] != 0.0 || aff[4] != 0.0 {
            return None;
        }
        let cols = dem.cols();
        let cmax = (cols - 1) as f64;
        // Row j's `cj = aff[0] + j·aff[2]` is this for every finite j.
        let cj = aff[0] + 0.0;
        let c_end = cj + (nx - 1) as f64 * aff[1];
        let (c_lo, c_hi) = (cj.min(c_end).max(0.0), cj.max(c_end).min(cmax));
        let span = (c_lo <= c_hi).then(|| {
            (
                (c_lo as usize).min(cols - 2),
                (c_hi as usize + 1).min(cols - 1),
            )
        });
        let mut runs: Vec<(usize, usize, Option<usize>)> = Vec::new();
        let mut fc = vec![0.0; nx];
        for (i, f) in fc.iter_mut().enumerate() {
            let c = cj + i as f64 * aff[1];
            let key = (c >= 0.0 && c <= cmax).then(|| {
                let c0 = (c as usize).min(cols - 2);
                *f = c - c0 as f64;
                c0
            });
            match runs.last_mut() {
                Some(last) if last.2 == key => last.1 = i + 1,
                _ => runs.push((i, i + 1, key)),
            }
        }
        Some(ColumnRuns { runs, fc, span })
    }
}

/// Log-likelihoods of one grid row j into `out` (−∞ where the DEM has no height):
/// `ℓ = −(y − z)² / 2σ²` with `z` the DEM's bilinear height under the cell.
///
/// The DEM lookup is [`Dem::bilinear`] inlined for the row, with the same support rule
/// (no height outside `[0, cols−1] × [0, rows−1]` or next to a void, the last cell
/// closed). For an unrotated grid the DEM row coordinate is constant along a grid
/// row, so the two DEM rows are blended once per DEM column (`buf`) and each cell
/// interpolates between two blended values: equal to `Dem::bilinear` up to rounding
/// (~1e-13 m). With [`ColumnRuns`] the cells of one run share those two values, so
/// the run is a vectorised `z = b0 + (b1 − b0)·fc` (the same arithmetic per cell).
#[inline]
#[allow(clippy::too_many_arguments)]
fn row_log_likelihood(
    dem: &Dem,
    aff: &[f64; 6],
    plan: Option<&ColumnRuns>,
    j: usize,
    y: f64,
    inv_2s2: f64,
    out: &mut [f64],
    buf: &mut Vec<f64>,
) {
    let h = dem.heights();
    let (cols, rows) = (dem.cols(), dem.rows());
    let (cmax, rmax) = ((cols - 1) as f64, (rows - 1) as f64);
    let cj = aff[0] + j as f64 * aff[2];
    let rj = aff[3] + j as f64 * aff[5];
    if aff[4] == 0.0 {
        let r = rj;
        if !(r >= 0.0 && r <= rmax) {
            out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            return;
        }
        let r0 = (r as usize).min(rows - 2);
        let fr = r - r0 as f64;
        let blend = |buf: &mut Vec<f64>, lo: usize, hi: usize| {
            buf.clear();
            buf.extend((lo..=hi).map(|c| {
                let (a, b) = (h[r0 * cols + c] as f64, h[(r0 + 1) * cols + c] as f64);
                a + (b - a) * fr
            }));
        };
        if let Some(plan) = plan {
            let Some((lo, hi)) = plan.span else {
                out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
                return;
            };
            blend(buf, lo, hi);
            for &(a, b, c0) in &plan.runs {
                let o = &mut out[a..b];
                let Some(c0) = c0 else {
                    o.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
                    continue;
                };
                let (b0, b1) = (buf[c0 - lo], buf[c0 + 1 - lo]);
                if b0.is_nan() || b1.is_nan() {
                    // A void among the posts: z is NaN for every cell of the run.
                    o.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
                    continue;
                }
                simd::run_log_likelihood(o, &plan.fc[a..b], b0, b1, y, inv_2s2);
            }
            return;
        }
        let c_end = cj + (out.len() - 1) as f64 * aff[1];
        let (c_lo, c_hi) = (cj.min(c_end).max(0.0), cj.max(c_end).min(cmax));
        if c_lo > c_hi || c_lo.is_nan() || c_hi.is_nan() {
            out.iter_mut().for_each(|v| *v = f64::NEG_INFINITY);
            return;
        }
        let lo = (c_lo as usize).min(cols - 2);
        let hi = (c_hi as usize + 1).min(cols - 1);
        blend(buf, lo, hi);
        for (i, o) in out.iter_mut().enumerate() {
            let c = cj + i as f64 * aff[1];
            let mut l = f64::NEG_INFINITY;
            if c >= 0.0 && c <= cmax {
                let c0 = (c as usize).min(cols - 2);
                let fc = c - c0 as f64;
                let (b0, b1) = (buf[c0 - lo], buf[c0 + 1 - lo]);
                let z = b0 + (b1 - b0) * fc;
                if !z.is_nan() {
                    l = -(y - z) * (y - z) * inv_2s2;
                }
            }
            *o = l;
        }
        return;
    }
    for (i, o) in out.iter_mut().enumerate() {
        let c = cj + i as f64 * aff[1];
        let r = rj + i as f64 * aff[4];
        let mut l = f64::NEG_INFINITY;
        // `!(a >= b)` is also true for NaN.
        if c >= 0.0 && c <= cmax && r >= 0.0 && r <= rmax {
            // Non-negative, so `as usize` is the floor.
            let c0 = (c as usize).min(cols - 2);
            let r0 = (r as usize).min(rows - 2);
            let (fc, fr) = (c - c0 as f64, r - r0 as f64);
            let k = r0 * cols + c0;
            let (h00, h01) = (h[k] as f64, h[k + 1] as f64);
            let (h10, h11) = (h[k + cols] as f64, h[k + cols + 1] as f64);
            let top = h00 + (h01 - h00) * fc;
            let bot = h10 + (h11 - h10) * fc;
            let z = top + (bot - top) * fr;
            // A void among the four posts makes z NaN.
            if !z.is_nan() {
                l = -(y - z) * (y - z) * inv_2s2;
            }
        }
        *o = l;
    }
}

impl Backend for CpuBackend {
    fn name(&self) -> String {
        format!("cpu (f64, {} threads)", rayon::current_num_threads())
    }

    fn kind(&self) -> DeviceClass {
        DeviceClass::Cpu
    }

    fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()> {
        self.dem = Some(dem);
        Ok(())
    }

    fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()> {
        super::validate_density(&grid, density)?;
        self.grid = grid;
        self.density = DMatrix::from_column_slice(grid.nx, grid.ny, density);
        self.scratch = DMatrix::zeros(grid.nx, grid.ny);
        let s = self.total();
        if !(s > 0.0 && s.is_finite()) {
            return Err(Error::invalid("density", "total mass must be > 0"));
        }
        self.scale(1.0 / s);
        self.mass = 1.0;
        Ok(())
    }

    fn grid(&self) -> &Grid {
        &self.grid
    }

    fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
        let dem = self
            .dem
            .clone()
            .ok_or_else(|| Error::invalid("update", "no terrain set"))?;
        super::validate_measurement(m)?;
        let nx = self.nx();
        let aff = self.dem_affine(&dem);
        let inv_2s2 = 0.5 / (m.sigma_m * m.sigma_m);
        let y = m.terrain_height_m;
        let half_log_2pi_s2 = 0.5 * (2.0 * std::f64::consts::PI * m.sigma_m * m.sigma_m).ln();
        // One fused pass with shift `shift`: w_k = p_k · exp(ℓ_k − shift) into the
        // scratch buffer; per row the sum and the largest ℓ over cells with mass.
        let plan = ColumnRuns::new(&dem, &aff, nx);
        let pass = |density: &DMatrix<f64>, scratch: &mut DMatrix<f64>, shift: f64| -> (f64, f64) {
            let p = density.as_slice();
            let rows: Vec<(f64, f64)> = scratch
                .as_mut_slice()
                .par_chunks_mut(nx)
                .enumerate()
                .map_init(Vec::new, |buf, (j, out)| {
                    let row = &p[j * nx..(j + 1) * nx];
                    row_log_likelihood(&dem, &aff, plan.as_ref(), j, y, inv_2s2, out, buf);
                    simd::weights(out, row, shift)
                })
                .collect();
            let mx = rows.iter().map(|r| r.0).fold(f64::NEG_INFINITY, f64::max);
            (mx, rows.iter().map(|r| r.1).sum())
        };
        // ℓ ≤ 0, so exp(ℓ) cannot overflow: try without a shift and redo the pass
        // shifted by the maximum only when the likelihoods are small enough to lose
        // precision (see `UNSHIFTED_MIN_LOG_LIKELIHOOD`).
        let (mx, mut sum) = pass(&self.density, &mut self.scratch, 0.0);
        let not_applied = UpdateOutcome {
            applied: false,
            log_evidence: f64::NEG_INFINITY,
            max_log_likelihood: mx,
        };
        if !mx.is_finite() {
            return Ok(not_applied);
        }
        let mut shift = 0.0;
        if mx < UNSHIFTED_MIN_LOG_LIKELIHOOD {
            shift = mx;
            sum = pass(&self.density, &mut self.scratch, shift).1;
        }
        if sum / self.mass < MIN_RELATIVE_UPDATE_SUM {
            // The most likely cells carry almost no mass: shift exactly by
            // m = max(ln p_k + ℓ_k) so that the sum cannot underflow.
            let p = self.density.as_slice();
            let ll: Vec<f64> = (0..self.grid.ny)
                .into_par_iter()
                .flat_map_iter(|j| {
                    let row = &p[j * nx..(j + 1) * nx];
                    let mut out = vec![0.0; nx];
                    let mut buf = Vec::new();
                    row_log_likelihood(
                        &dem,
                        &aff,
                        plan.as_ref(),
                        j,
                        y,
                        inv_2s2,
                        &mut out,
                        &mut buf,
                    );
                    out.into_iter()
                        .zip(row)
                        .map(|(l, &pv)| {
                            if pv > 0.0 {
                                l + pv.ln()
                            } else {
                                f64::NEG_INFINITY
                            }
                        })
                        .collect::<Vec<_>>()
                })
                .collect();
            let m2 = ll.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !m2.is_finite() {
                return Ok(not_applied);
            }
            let s = self.scratch.as_mut_slice();
            s.par_iter_mut()
                .zip(&ll)
                .for_each(|(w, &l)| *w = kernel::exp_nonpositive(l - m2));
            let sum2: f64 = row_sums(s, nx).iter().sum();
            if !(sum2 > 0.0 && sum2.is_finite()) {
                return Ok(not_applied);
            }
            // Σ p ℓ-weights = exp(m2)·sum2, relative to the carried mass.
            std::mem::swap(&mut self.density, &mut self.scratch);
            let log_evidence = m2 + sum2.ln() - self.mass.ln() - half_log_2pi_s2;
            self.mass = sum2;
            self.keep_in_range();
            return Ok(UpdateOutcome {
                applied: true,
                log_evidence,
                max_log_likelihood: mx,
            });
        }
        if !(sum > 0.0 && sum.is_finite()) {
            return Ok(not_applied);
        }
        std::mem::swap(&mut self.density, &mut self.scratch);
        // log p(y | Y) = ln Σ_k (p_k / mass) · exp(ℓ_k) − ½ ln(2πσ²).
        let log_evidence = shift + sum.ln() - self.mass.ln() - half_log_2pi_s2;
        self.mass = sum;
        self.keep_in_range();
        Ok(UpdateOutcome {
            applied: true,
            log_evidence,
            max_log_likelihood: mx,
        })
    }

    fn predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<f64> {
        let c = super::noise_in_cells(&self.grid, shift, q)?;
        let diagonal = kernel::is_diagonal(c);
        let (sx, sy) = (c[0][0].sqrt(), c[1][1].sqrt());
        // Refuse before touching the state, so a failed call changes nothing.
        if method == DiffusionMethod::Separable && !diagonal {
            return Err(Error::invalid(
                "diffusion method `separable`",
                "the process noise is correlated in grid axes; use `fft` or `auto`",
            ));
        }
        if method == DiffusionMethod::Direct && self.grid.len() > MAX_DIRECT_CELLS {
            return Err(Error::invalid(
                "diffusion method `direct`",
                format!(
                    "the O(N²) oracle accepts at most {MAX_DIRECT_CELLS} cells, the grid has {}",
                    self.grid.len()
                ),
            ));
        }
        self.grid = self.grid.translated(shift);
        let before = self.mass;
        if c[0][0] == 0.0 && c[1][1] == 0.0 {
            return Ok(0.0); // zero noise: the translation alone, exactly
        }
        // Taps beyond the grid's extent never land on it (zero padding).
        let (mrx, mry) = (self.grid.nx - 1, self.grid.ny - 1);
        let separable = diagonal
            && kernel::radius(sx).min(mrx) <= AUTO_SEPARABLE_MAX_RADIUS
            && kernel::radius(sy).min(mry) <= AUTO_SEPARABLE_MAX_RADIUS;
        if method == DiffusionMethod::Separable || (method == DiffusionMethod::Auto && separable) {
            self.separable(
                &kernel::gaussian_1d_within(sx, mrx),
                &kernel::gaussian_1d_within(sy, mry),
            );
        } else if method == DiffusionMethod::Direct {
            self.direct(&kernel::gaussian_2d_within(c, mrx, mry));
        } else {
            let k = kernel::gaussian_2d_within(c, mrx, mry);
            if method == DiffusionMethod::Auto && k.taps.len() <= STENCIL_MAX_TAPS {
                self.stencil(&k);
            } else {
                self.fft(&k);
            }
        }
        let after = self.total();
        if !(after > 0.0 && after.is_finite()) {
            return Err(Error::Numerical {
                stage: "predict".into(),
                why: "all probability mass left the grid".into(),
            });
        }
        self.mass = after;
        self.keep_in_range();
        Ok(((before - after) / before).max(0.0))
    }

    fn estimate(&mut self) -> Result<Moments> {
        let g = self.grid;
        let (nx, ny) = (g.nx, g.ny);
        let d = self.density.as_slice();
        // Per row: [s0, su, sv, suu, suv, svv, border, max, argmax]
        let rows: Vec<[f64; 9]> = d
            .par_chunks(nx)
            .enumerate()
            .map(|(j, row)| {
                // The row's offset v is constant: Σp·v = v·Σp and so on, so three lane
                // sums (Σp, Σp·u, Σp·u²) give the five moments of the row.
                let (_, v) = g.offset(0, j);
                let edge_row = j < BORDER_CELLS || j + BORDER_CELLS >= ny;
                let [s0, su, suu] = simd::row_moments(row, ((nx - 1) / 2) as f64, g.dx);
                let border = if edge_row || nx <= 2 * BORDER_CELLS {
                    s0
                } else {
                    simd::sum(&row[..BORDER_CELLS]) + simd::sum(&row[nx - BORDER_CELLS..])
                };
                // The first cell holding the row's largest value (densities are ≥ 0).
                let mx = simd::max(row);
                let arg = row.iter().position(|&p| p == mx).unwrap_or(0);
                [
                    s0,
                    su,
                    v * s0,
                    suu,
                    v * su,
                    v * v * s0,
                    border,
                    mx,
                    arg as f64,
                ]
            })
            .collect();
        let mut s = [0.0; 7];
        let (mut best, mut best_k) = (f64::NEG_INFINITY, (0usize, 0usize));
        for (j, a) in rows.iter().enumerate() {
            for q in 0..7 {
                s[q] += a[q];
            }
            if a[7] > best {
                best = a[7];
                best_k = (a[8] as usize, j);
            }
        }
        let m = s[0];
        if !(m > 0.0 && m.is_finite()) {
            return Err(Error::Numerical {
                stage: "estimate".into(),
                why: format!("density mass is {m}"),
            });
        }
        let (mu, mv) = (s[1] / m, s[2] / m);
        let c = [
            [s[3] / m - mu * mu, s[4] / m - mu * mv],
            [s[4] / m - mu * mv, s[5] / m - mv * mv],
        ];
        Ok(Moments {
            mean: g.offset_to_map(mu, mv),
            cov: g.cov_to_map(c),
            mode: g.cell_to_map(best_k.0, best_k.1),
            border_mass: s[6] / m,
            mass: m,
        })
    }

    fn regrid(&mut self, grid: Grid) -> Result<()> {
        let old = self.grid;
        let src = self.density.as_slice();
        let (onx, ony) = (old.nx as i64, old.ny as i64);
        let at = |i: i64, j: i64| -> f64 {
            if i < 0 || j < 0 || i >= onx || j >= ony {
                0.0
            } else {
                src[(j * onx + i) as usize]
            }
        };
        let mut out = vec![0.0; grid.len()];
        out.par_chunks_mut(grid.nx)
            .enumerate()
            .for_each(|(j, row)| {
                for (i, o) in row.iter_mut().enumerate() {
                    let p = grid.cell_to_map(i, j);
                    let (fi, fj) = old.map_to_cell(p[0], p[1]);
                    if !(fi > -1.0 && fj > -1.0 && fi < onx as f64 && fj < ony as f64) {
                        *o = 0.0;
                        continue;
                    }
                    let (i0, j0) = (fi.floor() as i64, fj.floor() as i64);
                    let (a, b) = (fi - i0 as f64, fj - j0 as f64);
                    let v = (1.0 - a) * (1.0 - b) * at(i0, j0)
                        + a * (1.0 - b) * at(i0 + 1, j0)
                        + (1.0 - a) * b * at(i0, j0 + 1)
                        + a * b * at(i0 + 1, j0 + 1);
                    *o = v.max(0.0);
                }
            });
        let total: f64 = row_sums(&out, grid.nx).iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::Numerical {
                stage: "regrid".into(),
                why: "the new grid does not overlap the density's support".into(),
            });
        }
        self.set_density(grid, &out)
    }

    fn read_density(&mut self) -> Result<Vec<f64>> {
        let m = self.mass;
        Ok(self.density.as_slice().iter().map(|v| v / m).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::simd;

    /// A seeded pseudo-random row of non-negative values (a portable LCG).
    fn values(n: usize, seed: u64) -> Vec<f64> {
        let mut z = seed;
        (0..n)
            .map(|_| {
                z = z
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (z >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect()
    }

    /// The register-blocked loops give bit for bit what one `axpy` per tap gives (each
    /// cell adds the same terms in the same order), for lengths around the block size.
    #[test]
    fn blocked_convolutions_equal_the_tap_by_tap_sums() {
        let k: Vec<f64> = {
            let h = values(6, 3);
            // symmetric, 11 taps
            (0..11).map(|t: usize| h[t.abs_diff(5)]).collect()
        };
        let r = k.len() / 2;
        for n in [1, 3, 15, 16, 17, 33, 70] {
            let row = values(n, n as u64);
            // Along x: out[i] = k[r] row[i] + Σ_t k[r+t] (row[i−t] + row[i+t]).
            let mut pad = vec![0.0; n + 2 * r];
            pad[r..r + n].copy_from_slice(&row);
            let mut want: Vec<f64> = row.iter().map(|v| k[r] * v).collect();
            for t in 1..=r {
                for i in 0..n {
                    want[i] += k[r + t] * (pad[r + i - t] + pad[r + i + t]);
                }
            }
            let mut got = vec![0.0; n];
            simd::convolve_row(&mut got, &row, &k, &mut Vec::new());
            assert_eq!(got, want, "convolve_row, n = {n}");
            // Along y over ny rows of length n, missing rows skipped (zero).
            let ny = 9;
            let src = values(n * ny, 7 + n as u64);
            for j in 0..ny {
                let rw = |s: usize| &src[s * n..(s + 1) * n];
                let pairs: Vec<simd::Pair> = (1..=r)
                    .map(|t| (j.checked_sub(t), (j + t < ny).then_some(j + t)))
                    .collect();
                let mut want: Vec<f64> = rw(j).iter().map(|v| k[r] * v).collect();
                for t in 1..=r {
                    for (i, w) in want.iter_mut().enumerate() {
                        match (j.checked_sub(t), j + t < ny) {
                            (Some(a), true) => *w += k[r + t] * (rw(a)[i] + rw(j + t)[i]),
                            (Some(a), false) => *w += k[r + t] * rw(a)[i],
                            (None, true) => *w += k[r + t] * rw(j + t)[i],
                            (None, false) => {}
                        }
                    }
                }
                let mut got = vec![0.0; n];
                simd::convolve_column(&mut got, &src, j, &pairs, &k);
                assert_eq!(got, want, "convolve_column, n = {n}, j = {j}");
            }
            // The 2-D stencil's kernel row: out[i] += Σ_di w(di) row[i − di], in di order,
            // skipping the terms outside the row.
            let taps = values(2 * r + 1, 11);
            let mut want = values(n, 5);
            let mut got = want.clone();
            for (t, &w) in taps.iter().enumerate() {
                let di = t as i64 - r as i64;
                for (i, o) in want.iter_mut().enumerate() {
                    let s = i as i64 - di;
                    if s >= 0 && (s as usize) < n {
                        *o += w * row[s as usize];
                    }
                }
            }
            simd::stencil_row(&mut got, &pad, &taps);
            assert_eq!(got, want, "stencil_row, n = {n}");
            // The plain build of every kernel gives the AVX2 build's bits.
            let both = |f: &dyn Fn() -> Vec<f64>| (f(), crate::simd::plain(f));
            let (a, b) = both(&|| {
                let mut l = values(n, 21);
                l.iter_mut().for_each(|v| *v *= -40.0);
                let (mx, sum) = simd::weights(&mut l, &row, -3.0);
                l.extend([mx, sum, simd::sum(&row), simd::max(&row)]);
                l.extend(simd::row_moments(&row, 2.5, 0.7));
                let mut o = vec![0.0; n];
                simd::run_log_likelihood(&mut o, &row, 100.0, 130.0, 111.0, 0.02);
                l.extend(o);
                let mut o = vec![0.0; n];
                simd::convolve_row(&mut o, &row, &k, &mut Vec::new());
                l.extend(o);
                l
            });
            assert_eq!(a, b, "plain vs AVX2, n = {n}");
        }
    }
}
