//! The CPU backend's diffusion passes: two fused 1-D passes for a diagonal covariance,
//! the direct 2-D stencil for small correlated kernels, and the literal O(N²) sum (a
//! test oracle); each convolves the density with zero padding into the scratch buffer
//! and swaps it in.

use super::state::CpuBackend;
use super::vectorised;
use crate::pmf::kernel::Kernel2d;
use rayon::prelude::*;

/// Largest kernel (taps) that `auto` applies as a direct 2-D stencil rather than by
/// FFT: 17 × 17 (radius 8 cells, σ ≈ 2 cells). Below it the stencil's cells × taps
/// vectorised multiply-adds beat three padded complex FFTs of the grid on this class of
/// machine (measured: `vtrn montecarlo --profile` over paper-rough, whose VO
/// covariances give correlated kernels of radius 2–5).
pub const STENCIL_MAX_TAPS: usize = 17 * 17;

impl CpuBackend {
    /// Two 1-D passes with zero padding (x, then y), fused: the grid rows are cut into
    /// bands, one task each; a band keeps a ring of the `2·ry + 1` x-filtered rows its
    /// current output row needs (the x pass of each input row is done once per band,
    /// plus `ry` rows of overlap at each band edge), so the density is read once and
    /// the result written once instead of streaming an intermediate grid through
    /// memory twice. Each cell's sums are the same as two separate passes (x, then y in
    /// tap order). The result goes to the scratch buffer, which is then swapped in.
    /// Returns the total of the result.
    pub(super) fn separable(&mut self, kx: &[f64], ky: &[f64]) -> f64 {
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
                let mut pairs: Vec<vectorised::Pair> = Vec::with_capacity(ry);
                for (jj, out) in band.chunks_mut(nx).enumerate() {
                    let j = j0 + jj;
                    let need = (j + ry + 1).min(ny);
                    while next < need {
                        let slot = next % cap;
                        vectorised::convolve_row(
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
                    vectorised::convolve_column(out, &ring, j % cap, &pairs, ky);
                    row_sums.push(vectorised::sum(out));
                }
                row_sums
            })
            .collect();
        std::mem::swap(&mut self.density, &mut self.scratch);
        sums.iter().flatten().sum()
    }

    /// The 2-D convolution with a small (possibly correlated) kernel as a direct
    /// stencil: `out[j][i] = Σ_{dj,di} k(di, dj) · p[j−dj][i−di]` with zero padding (the
    /// same linear convolution the FFT path computes, without its round-off floor).
    /// The rows are zero-padded by `rx` on each side once (into a buffer kept between
    /// predictions of the same padded shape); each output row then keeps a
    /// block of 16 cells in registers over all taps of one kernel row
    /// ([`vectorised::stencil_row`]): one load per tap and cell instead of the two loads
    /// and a store of an `axpy` per tap. Every cell sums its terms in the same order
    /// (dj, then di ascending), and a padded zero adds `w · 0 = +0`, so the result is
    /// bit-identical to the tap-by-tap sum. Cost: cells × taps multiply-adds.
    pub(super) fn stencil(&mut self, k: &Kernel2d) {
        let (nx, ny) = (self.grid.nx, self.grid.ny);
        let (rx, ry) = (k.rx, k.ry as i64);
        let pw = nx + 2 * rx;
        if self.padded_width != pw || self.padded.len() != pw * ny {
            self.padded = vec![0.0; pw * ny];
            self.padded_width = pw;
        }
        let src = self.density.as_slice();
        let padded = &mut self.padded;
        padded
            .par_chunks_mut(pw)
            .zip(src.par_chunks(nx))
            .for_each(|(p, row)| p[rx..rx + nx].copy_from_slice(row));
        let taps_per_row = 2 * rx + 1;
        let padded = &self.padded;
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
                    vectorised::stencil_row(
                        out,
                        &padded[s * pw..(s + 1) * pw],
                        &k.taps[t0..t0 + taps_per_row],
                    );
                }
            });
        std::mem::swap(&mut self.density, &mut self.scratch);
    }

    /// The literal O(N²) sum (`predict` refuses grids above
    /// [`MAX_DIRECT_CELLS`](crate::pmf::backend::MAX_DIRECT_CELLS)).
    pub(super) fn direct(&mut self, k: &Kernel2d) {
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
