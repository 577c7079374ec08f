//! The CPU backend's measurement update in the log domain: the weights p·exp(ℓ − shift)
//! in one fused pass, redone shifted when the likelihoods are small, and with the exact
//! shift max(ℓ + ln p) when the weights would underflow.

use super::rows::{row_log_likelihood, ColumnRuns};
use super::state::{row_sums, CpuBackend};
use super::vectorised;
use crate::error::{Error, Result};
use crate::pmf::backend::{validate_measurement, Measurement, UpdateOutcome};
use crate::pmf::kernel;
use nalgebra::DMatrix;
use rayon::prelude::*;

/// The update pass is redone shifted by the maximum log-likelihood when that maximum
/// is below this (an innovation of about 9σ): then the unshifted weights p·e^ℓ are at
/// most 4e-18·p and start to lose bits for cells of small mass; above it the first,
/// unshifted pass is kept (one pass instead of two).
const UNSHIFTED_MIN_LOG_LIKELIHOOD: f64 = -40.0;

/// Below this sum of weights relative to the carried mass the likely cells carry almost
/// no mass and the weights are near f64's subnormals (2e-308): the update is redone
/// with the exact shift max(ℓ + ln p), which cannot underflow.
const MIN_RELATIVE_UPDATE_SUM: f64 = 1e-250;

impl CpuBackend {
    pub(super) fn log_domain_update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
        let dem = self
            .dem
            .clone()
            .ok_or_else(|| Error::invalid("update", "no terrain set"))?;
        validate_measurement(m)?;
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
                    vectorised::weights(out, row, shift)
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
}
