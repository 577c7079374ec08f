//! The filter driver's part of `[altimeter]` ([`crate::pmf::altimetry`]): per step it
//! predicts the offset, hands the backend the step's [`LikelihoodTerms`] and the
//! measurement with `S = σ² + P`, corrects the update's outcome by `ln(1 − ε)`, and
//! fits the offset to the posterior after the update. Absent (`None` in the filter)
//! for a default `[altimeter]`, so that the filter is then today's.

use crate::error::Result;
use crate::pmf::altimetry::{offset_moments, LikelihoodTerms, OffsetState, Outlier};
use crate::pmf::backend::{Backend, Measurement, Moments, UpdateOutcome};
use crate::pmf::config::AltimeterConfig;
use crate::terrain::Dem;

/// The offset's estimate at one step: marginal mean and σ at the position mean (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetEstimate {
    pub mean_m: f64,
    pub sigma_m: f64,
}

/// The `[altimeter]` state of one filter.
#[derive(Debug, Clone)]
pub struct AltimeterState {
    cfg: AltimeterConfig,
    /// The offset, when it is estimated.
    offset: Option<OffsetState>,
    /// Time and position covariance of the last step's posterior (for the prediction).
    last: Option<(f64, [[f64; 2]; 2])>,
    /// The measurement σ without the offset (m).
    sigma: f64,
    /// The outlier component of the step's update (it depends on `S`).
    outlier: Option<Outlier>,
}

impl AltimeterState {
    /// `None` for the default configuration (no state: today's filter).
    pub fn new(cfg: &AltimeterConfig, sigma: f64) -> Option<AltimeterState> {
        (!cfg.is_default()).then(|| AltimeterState {
            cfg: cfg.clone(),
            offset: cfg
                .estimates_offset()
                .then(|| OffsetState::new(cfg.offset_sigma)),
            last: None,
            sigma,
            outlier: None,
        })
    }

    /// The residual variance `S = σ² + P` (m²).
    fn s(&self) -> f64 {
        self.sigma * self.sigma + self.offset.map_or(0.0, |o| o.var)
    }

    /// Predicts the offset over the step to time `t` (odometry `shift`, process noise
    /// `q`), when there was a step before.
    pub fn predict(&mut self, t: f64, shift: [f64; 2], q: [[f64; 2]; 2]) {
        let (Some(o), Some((t0, cov))) = (&mut self.offset, self.last) else {
            return;
        };
        let dt = (t - t0).max(0.0);
        let w = self.cfg.offset_walk;
        o.predict(shift, q, cov, w * w * dt);
    }

    /// The step's measurement of terrain height `y` (σ widened by the offset's `P`),
    /// with its terms set on `backend`.
    pub fn measurement(&mut self, y: f64, backend: &mut impl Backend) -> Result<Measurement> {
        let s = self.s();
        let eps = self.cfg.outlier_probability;
        self.outlier = (eps > 0.0)
            .then(|| Outlier::new(eps, self.cfg.outlier_range, self.cfg.outlier_one_sided, s));
        let terms = LikelihoodTerms {
            plane: self.offset.map(|o| o.plane).unwrap_or_default(),
            outlier: self.outlier,
        };
        backend.set_likelihood(&terms)?;
        Ok(Measurement {
            terrain_height_m: y,
            sigma_m: s.sqrt(),
        })
    }

    /// `out` with the cell-independent [`Outlier::log_inlier`] added to the evidence
    /// and the largest log-likelihood.
    pub fn correct(&self, mut out: UpdateOutcome) -> UpdateOutcome {
        if let Some(o) = &self.outlier {
            out.log_evidence += o.log_inlier;
            out.max_log_likelihood += o.log_inlier;
        }
        out
    }

    /// A re-acquisition reset the density: the offset forgets its dependence on the
    /// position (`mean`, `cov` the moments before the reset).
    pub fn reacquired(&mut self, mean: [f64; 2], cov: [[f64; 2]; 2]) {
        if let Some(o) = &mut self.offset {
            o.marginalise(mean, cov);
        }
    }

    /// After the step: fits the offset to the posterior on `backend` when reading `y`
    /// was applied, records the moments `m` for the next prediction, and returns the
    /// offset's estimate.
    pub fn after_step(
        &mut self,
        t: f64,
        m: &Moments,
        y: Option<f64>,
        dem: &Dem,
        backend: &mut impl Backend,
    ) -> Result<Option<OffsetEstimate>> {
        let s = self.s();
        if let (Some(o), Some(y)) = (&mut self.offset, y) {
            let g = *backend.grid();
            let d = backend.read_density()?;
            let om = offset_moments(&g, &d, dem, y, s, o, self.outlier.as_ref());
            o.update(&om, g.center);
        }
        self.last = Some((t, m.cov));
        Ok(self.offset.map(|o| {
            let (mean_m, sigma_m) = o.marginal(m.mean, m.cov);
            OffsetEstimate { mean_m, sigma_m }
        }))
    }
}
