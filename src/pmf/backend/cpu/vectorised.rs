//! The CPU backend's vectorised inner loops: the register-blocked convolutions, the
//! lane-ordered sums and moments, the update's weights and the log-likelihood of a run
//! of cells. Each has a portable body and, on x86-64 CPUs with AVX2, the same body
//! compiled for AVX2 and chosen at run time. Only element-wise additions and
//! multiplications are vectorised (Rust never contracts them into FMA), so both
//! versions give bit-identical results.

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
fn convolve_column_body(out: &mut [f64], rows: &[f64], centre: usize, pairs: &[Pair], k: &[f64]) {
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
fn weights_body(l: &mut [f64], p: &[f64], shift: f64) -> WeightTotals {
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
    WeightTotals {
        max_log_likelihood: mx,
        sum: fold_lanes(acc),
    }
}

/// What the update's weights pass gives over a row ([`weights`]) or a grid.
pub struct WeightTotals {
    /// The largest log-likelihood `ℓ` among cells with mass, before the shift (−∞ if
    /// none).
    pub max_log_likelihood: f64,
    /// The sum of the weights `p · exp(ℓ − shift)`.
    pub sum: f64,
}

crate::simd::avx2_dispatch! {
    /// `l[i] ← p[i] · exp(l[i] − shift)` (the update's weights; ℓ = −∞ gives 0);
    /// returns the largest `ℓ` among cells with `p > 0` (before the shift; −∞ if none)
    /// and `Σ` of the weights ([`sum`]'s lane order).
    pub fn weights(l: &mut [f64], p: &[f64], shift: f64) -> WeightTotals {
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

#[cfg(test)]
mod tests {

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
            super::convolve_row(&mut got, &row, &k, &mut Vec::new());
            assert_eq!(got, want, "convolve_row, n = {n}");
            // Along y over ny rows of length n, missing rows skipped (zero).
            let ny = 9;
            let src = values(n * ny, 7 + n as u64);
            for j in 0..ny {
                let rw = |s: usize| &src[s * n..(s + 1) * n];
                let pairs: Vec<super::Pair> = (1..=r)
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
                super::convolve_column(&mut got, &src, j, &pairs, &k);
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
            super::stencil_row(&mut got, &pad, &taps);
            assert_eq!(got, want, "stencil_row, n = {n}");
            // The plain build of every kernel gives the AVX2 build's bits.
            let both = |f: &dyn Fn() -> Vec<f64>| (f(), crate::simd::plain(f));
            let (a, b) = both(&|| {
                let mut l = values(n, 21);
                l.iter_mut().for_each(|v| *v *= -40.0);
                let w = super::weights(&mut l, &row, -3.0);
                l.extend([
                    w.max_log_likelihood,
                    w.sum,
                    super::sum(&row),
                    super::max(&row),
                ]);
                l.extend(super::row_moments(&row, 2.5, 0.7));
                let mut o = vec![0.0; n];
                super::run_log_likelihood(&mut o, &row, 100.0, 130.0, 111.0, 0.02);
                l.extend(o);
                let mut o = vec![0.0; n];
                super::convolve_row(&mut o, &row, &k, &mut Vec::new());
                l.extend(o);
                l
            });
            assert_eq!(a, b, "plain vs AVX2, n = {n}");
        }
    }
}
