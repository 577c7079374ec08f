//! The CPU backend's FFT convolution (any kernel, zero-padded to 7-smooth lengths so
//! that it is free of wrap-around and rustfft stays on its fast butterflies) and the
//! 2-D transform it uses.

use super::state::CpuBackend;
use crate::pmf::kernel::Kernel2d;
use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::FftPlannerScalar as FftPlanner;

/// FFT round-off leaves about ±1e-16 × the peak in every cell; values below this
/// fraction of the peak (four decades above the round-off) are set to zero.
const FFT_ZERO_FLOOR: f64 = 1e-12;

impl CpuBackend {
    pub(super) fn fft(&mut self, k: &Kernel2d) {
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
}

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
