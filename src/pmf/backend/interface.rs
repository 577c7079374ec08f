//! The [`Backend`] trait (the stage contract of the module docs), its forwarding impls
//! for `&mut B` and `Box<dyn Backend>`, and [`mass_outside_of`], the f64 reduction its
//! default `mass_outside` uses.

use super::stages::{DeviceClass, DiffusionMethod, Measurement, Moments, Prediction};
use super::stages::{StepOutcome, UpdateOutcome};
use crate::error::{Error, Result};
use crate::pmf::altimetry::LikelihoodTerms;
use crate::pmf::grid::Grid;
use crate::terrain::Dem;
use std::sync::Arc;

/// A point-mass filter compute backend (the stage contract is in the
/// [`backend`](crate::pmf::backend) module docs).
pub trait Backend: Send {
    /// Human-readable name, e.g. `cpu (f64, 2 threads)` or the GPU adapter's name.
    fn name(&self) -> String;
    /// What it computes on (typed; [`Backend::name`] is for people).
    fn kind(&self) -> DeviceClass;
    /// Sets the terrain (the DEM in its map frame). Called once per flight.
    fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()>;
    /// Replaces the grid and the density (cell masses, `grid.len()` values ≥ 0).
    fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()>;
    /// The current grid.
    fn grid(&self) -> &Grid;
    /// Measurement update (log domain, max shift, normalised).
    fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome>;
    /// Sets what the following updates subtract from each cell's residual (the offset
    /// plane) and mix into its likelihood (the outlier component), see
    /// [`crate::pmf::altimetry`]; the default [`LikelihoodTerms`] is the plain update.
    /// The default method accepts only the plain terms.
    fn set_likelihood(&mut self, terms: &LikelihoodTerms) -> Result<()> {
        if terms.is_plain() {
            Ok(())
        } else {
            Err(Error::invalid(
                "altimeter",
                format!("the {} backend has no offset or outlier terms", self.name()),
            ))
        }
    }
    /// Prediction: translate by `shift` (m, map frame), diffuse by `q` (m², map frame).
    /// Returns the mass lost over the border before renormalisation.
    fn predict(
        &mut self,
        shift: [f64; 2],
        q: [[f64; 2]; 2],
        method: DiffusionMethod,
    ) -> Result<f64>;
    /// Moments of the current density.
    fn estimate(&mut self) -> Result<Moments>;
    /// Resamples the density onto `grid`.
    fn regrid(&mut self, grid: Grid) -> Result<()>;
    /// The density as cell masses in flat-index order (tests and plots only).
    fn read_density(&mut self) -> Result<Vec<f64>>;

    /// Whether [`Backend::run_step`] is cheaper than the three stage calls (one round
    /// trip instead of two or three), so that the filter driver should use it. Default
    /// false: the CPU's stages cost nothing extra apart, and are timed one by one.
    fn prefers_fused_step(&self) -> bool {
        false
    }

    /// One filter step's stages in order: `predict` (when given), `update` (when
    /// given), then `estimate`; the same results as calling the three methods, which
    /// is what the default does. A backend whose stages cost a round trip each (the
    /// GPU) runs them as one submission with one read-back.
    fn run_step(
        &mut self,
        prediction: Option<&Prediction>,
        measurement: Option<&Measurement>,
    ) -> Result<StepOutcome> {
        let lost = match prediction {
            Some(p) => Some(self.predict(p.shift, p.q, p.method)?),
            None => None,
        };
        let update = match measurement {
            Some(m) => Some(self.update(m)?),
            None => None,
        };
        Ok(StepOutcome {
            lost,
            update,
            moments: self.estimate()?,
        })
    }

    /// Share of the density's mass in cells whose centres lie outside ±`half_x` ×
    /// ±`half_y` (m) along the axes of `keep` around its centre, with half a cell
    /// (of the current grid) of slack: what a re-grid to that extent would drop. The
    /// default reads the density ([`mass_outside_of`]); the GPU reduces it on the
    /// device and reads back two floats.
    fn mass_outside(&mut self, keep: &Grid, half_x: f64, half_y: f64) -> Result<f64> {
        let g = *self.grid();
        let d = self.read_density()?;
        Ok(mass_outside_of(&g, &d, keep, half_x, half_y))
    }
}

/// [`Backend::mass_outside`] of density `d` on grid `g` (in f64): `out / total` with
/// `out` the mass of the cells whose centre's offset `(u, w)` from `keep`'s centre
/// along its axes has `|u| > half_x + ½ g.dx` or `|w| > half_y + ½ g.dy`; 0 for an
/// empty density.
pub fn mass_outside_of(g: &Grid, d: &[f64], keep: &Grid, half_x: f64, half_y: f64) -> f64 {
    let (sx, sy) = (half_x + 0.5 * g.dx, half_y + 0.5 * g.dy);
    let (mut total, mut out) = (0.0, 0.0);
    for (k, &v) in d.iter().enumerate() {
        total += v;
        let p = g.cell_to_map(k % g.nx, k / g.nx);
        let (u, w) = keep.map_to_offset(p[0], p[1]);
        if u.abs() > sx || w.abs() > sy {
            out += v;
        }
    }
    if total > 0.0 {
        out / total
    } else {
        0.0
    }
}

/// Forwards every [`Backend`] method through one dereference (`**self`).
macro_rules! forward_backend {
    () => {
        fn name(&self) -> String {
            (**self).name()
        }
        fn kind(&self) -> DeviceClass {
            (**self).kind()
        }
        fn set_terrain(&mut self, dem: Arc<Dem>) -> Result<()> {
            (**self).set_terrain(dem)
        }
        fn set_density(&mut self, grid: Grid, density: &[f64]) -> Result<()> {
            (**self).set_density(grid, density)
        }
        fn grid(&self) -> &Grid {
            (**self).grid()
        }
        fn update(&mut self, m: &Measurement) -> Result<UpdateOutcome> {
            (**self).update(m)
        }
        fn set_likelihood(&mut self, terms: &LikelihoodTerms) -> Result<()> {
            (**self).set_likelihood(terms)
        }
        fn predict(
            &mut self,
            shift: [f64; 2],
            q: [[f64; 2]; 2],
            method: DiffusionMethod,
        ) -> Result<f64> {
            (**self).predict(shift, q, method)
        }
        fn estimate(&mut self) -> Result<Moments> {
            (**self).estimate()
        }
        fn regrid(&mut self, grid: Grid) -> Result<()> {
            (**self).regrid(grid)
        }
        fn read_density(&mut self) -> Result<Vec<f64>> {
            (**self).read_density()
        }
        fn prefers_fused_step(&self) -> bool {
            (**self).prefers_fused_step()
        }
        fn run_step(
            &mut self,
            prediction: Option<&Prediction>,
            measurement: Option<&Measurement>,
        ) -> Result<StepOutcome> {
            (**self).run_step(prediction, measurement)
        }
        fn mass_outside(&mut self, keep: &Grid, half_x: f64, half_y: f64) -> Result<f64> {
            (**self).mass_outside(keep, half_x, half_y)
        }
    };
}

pub(super) use forward_backend;

/// A backend borrowed mutably is a backend (lets tests keep ownership).
impl<B: Backend + ?Sized> Backend for &mut B {
    forward_backend!();
}

/// A boxed backend (what [`select()`](super::select()) holds) is a backend.
impl Backend for Box<dyn Backend> {
    forward_backend!();
}
