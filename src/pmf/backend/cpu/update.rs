//! The CPU backend's measurement update in the log domain: the weights p·exp(ℓ − shift)
//! in one fused pass, redone shifted when the likelihoods are small, and with the exact
//! shift max(ℓ + ln p) when the weights would underflow. With [`LikelihoodTerms`] (an
//! offset plane, an outlier component) each row's residuals are filled and turned into
//! log-likelihoods cell by cell ([`CellLikelihood`]); without, the fused row pass.

use super::rows::RowLikelihood;
use super::state::{row_sums, CpuBackend};
use super::vectorised::{self, WeightTotals};
use crate::error::{Error, Result};
use crate::pmf::altimetry::{LikelihoodTerms, Outlier};
use crate::pmf::backend::{validate_measurement, Measurement, UpdateOutcome};
use crate::pmf::grid::Grid;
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

/// The log-likelihoods of one update's rows: the plain [`RowLikelihood`], or its
/// residuals less the offset plane, through the outlier mixture
/// ([`crate::pmf::altimetry`]).
pub(super) struct CellLikelihood<'a> {
    rows: RowLikelihood<'a>,
    terms: Option<Terms>,
}

/// [`LikelihoodTerms`] on one grid: the plane `b00 + i·bi + j·bj` (m).
struct Terms {
    b00: f64,
    bi: f64,
    bj: f64,
    inv_2s2: f64,
    /// `1/√S` (1/m).
    isd: f64,
    outlier: Option<Outlier>,
}

impl<'a> CellLikelihood<'a> {
    fn new(rows: RowLikelihood<'a>, t: &LikelihoodTerms, grid: &Grid, inv_2s2: f64) -> Self {
        if t.is_plain() {
            return CellLikelihood { rows, terms: None };
        }
        let (b00, bi, bj) = t.plane.on_grid(grid);
        CellLikelihood {
            rows: rows.residuals(),
            terms: Some(Terms {
                b00,
                bi,
                bj,
                inv_2s2,
                isd: (2.0 * inv_2s2).sqrt(),
                outlier: t.outlier,
            }),
        }
    }

    /// Log-likelihoods of grid row `j` into `out` (−∞ where the DEM has no height).
    #[inline]
    fn fill(&self, j: usize, out: &mut [f64], buf: &mut Vec<f64>) {
        self.rows.fill(j, out, buf);
        let Some(t) = &self.terms else {
            return;
        };
        let row0 = t.b00 + j as f64 * t.bj;
        for (i, o) in out.iter_mut().enumerate() {
            if *o == f64::NEG_INFINITY {
                continue;
            }
            let r = *o - (row0 + i as f64 * t.bi);
            let g = -r * r * t.inv_2s2;
            *o = match &t.outlier {
                Some(x) => x.mix(g, r, t.isd),
                None => g,
            };
        }
    }
}

/// Weights in the scratch buffer, `w_k = p_k · exp(ℓ_k − shift)` up to the carried
/// mass, and their sum.
struct ShiftedWeights {
    shift: f64,
    sum: f64,
}

impl CpuBackend {
    /// [`Backend::update`](crate::pmf::Backend::update) on the CPU.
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
        let rows = CellLikelihood::new(
            RowLikelihood::new(&dem, aff, nx, y, inv_2s2),
            &self.terms,
            &self.grid,
            inv_2s2,
        );
        // ℓ ≤ 0, so exp(ℓ) cannot overflow: try without a shift and redo the pass
        // shifted by the maximum only when the likelihoods are small enough to lose
        // precision (see `UNSHIFTED_MIN_LOG_LIKELIHOOD`).
        let first = weights_pass(&rows, &self.density, &mut self.scratch, nx, 0.0);
        let (mx, mut sum) = (first.max_log_likelihood, first.sum);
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
            sum = weights_pass(&rows, &self.density, &mut self.scratch, nx, shift).sum;
        }
        if sum / self.mass < MIN_RELATIVE_UPDATE_SUM {
            // The most likely cells carry almost no mass: shift exactly by
            // m = max(ln p_k + ℓ_k) so that the sum cannot underflow.
            return Ok(match self.exact_shift_weights(&rows) {
                Some(w) => self.apply_weights(w, half_log_2pi_s2, mx),
                None => not_applied,
            });
        }
        if !(sum > 0.0 && sum.is_finite()) {
            return Ok(not_applied);
        }
        Ok(self.apply_weights(ShiftedWeights { shift, sum }, half_log_2pi_s2, mx))
    }

    /// The weights with the exact shift `m2 = max(ln p_k + ℓ_k)`, `exp(ℓ_k + ln p_k −
    /// m2)`, into the scratch buffer; `None` when no cell with mass has a finite
    /// likelihood or the sum is not positive and finite.
    fn exact_shift_weights(&mut self, rows: &CellLikelihood) -> Option<ShiftedWeights> {
        let nx = self.nx();
        let p = self.density.as_slice();
        let ll: Vec<f64> = (0..self.grid.ny)
            .into_par_iter()
            .flat_map_iter(|j| {
                let row = &p[j * nx..(j + 1) * nx];
                let mut out = vec![0.0; nx];
                let mut buf = Vec::new();
                rows.fill(j, &mut out, &mut buf);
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
            return None;
        }
        let s = self.scratch.as_mut_slice();
        s.par_iter_mut()
            .zip(&ll)
            .for_each(|(w, &l)| *w = kernel::exp_nonpositive(l - m2));
        let sum2: f64 = row_sums(s, nx).iter().sum();
        if !(sum2 > 0.0 && sum2.is_finite()) {
            return None;
        }
        Some(ShiftedWeights {
            shift: m2,
            sum: sum2,
        })
    }

    /// Swaps the weights in as the density (it is kept unnormalised, its total
    /// carried as the mass) and returns the applied update: `Σ_k p_k exp(ℓ_k)` is
    /// `exp(shift)·sum` relative to the carried mass, so
    /// log p(y | Y) = ln Σ_k (p_k / mass) · exp(ℓ_k) − ½ ln(2πσ²)
    /// = shift + ln sum − ln mass − ½ ln(2πσ²).
    fn apply_weights(
        &mut self,
        w: ShiftedWeights,
        half_log_2pi_s2: f64,
        max_log_likelihood: f64,
    ) -> UpdateOutcome {
        std::mem::swap(&mut self.density, &mut self.scratch);
        let log_evidence = w.shift + w.sum.ln() - self.mass.ln() - half_log_2pi_s2;
        self.mass = w.sum;
        self.keep_in_range();
        UpdateOutcome {
            applied: true,
            log_evidence,
            max_log_likelihood,
        }
    }
}

/// One fused pass with shift `shift`: `w_k = p_k · exp(ℓ_k − shift)` into `scratch`;
/// per row the sum and the largest ℓ over cells with mass, combined in row order.
fn weights_pass(
    rows: &CellLikelihood,
    density: &DMatrix<f64>,
    scratch: &mut DMatrix<f64>,
    nx: usize,
    shift: f64,
) -> WeightTotals {
    let p = density.as_slice();
    let per_row: Vec<WeightTotals> = scratch
        .as_mut_slice()
        .par_chunks_mut(nx)
        .enumerate()
        .map_init(Vec::new, |buf, (j, out)| {
            let row = &p[j * nx..(j + 1) * nx];
            rows.fill(j, out, buf);
            vectorised::weights(out, row, shift)
        })
        .collect();
    let mx = per_row
        .iter()
        .map(|r| r.max_log_likelihood)
        .fold(f64::NEG_INFINITY, f64::max);
    WeightTotals {
        max_log_likelihood: mx,
        sum: per_row.iter().map(|r| r.sum).sum(),
    }
}
