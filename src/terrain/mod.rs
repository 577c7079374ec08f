//! The terrain model: a digital elevation model ([`Dem`]) on a regular grid of posts,
//! its readers and writers ([`io`]), synthetic fractal terrain ([`synth`]), a
//! shaded-relief renderer ([`render`]) and least-squares plane fits to terrain samples
//! ([`plane`]).
//!
//! # Registration and frames
//!
//! A [`Dem`] holds **posts** (point samples), row 0 at the north edge, column 0 at the
//! west edge. Post (r, c) sits at native coordinates
//! `x = x0 + c·dx`, `y = y0 − r·dy` (dx, dy > 0). Native coordinates are degrees of
//! longitude/latitude for geographic DEMs and map units (metres) for projected ones.
//! Area-registered sources (GeoTIFF PixelIsArea, Esri `xllcorner`) are converted to
//! post centres on reading, so nothing downstream needs to know.
//!
//! The **map frame** is what the filter navigates in: x east, y north, metres. For
//! projected DEMs it is the native frame; for geographic DEMs it is the
//! [`LocalFrame`](crate::geo::LocalFrame) (by default centred on the DEM; see
//! [`Dem::with_frame`]). Both native → grid and map → native are affine, so the DEM is
//! a regular grid in the map frame too ([`Dem::map_grid`]).
//!
//! # Interpolation
//!
//! [`Dem::height_at`] is bilinear between the four posts around the point. It returns
//! NaN outside the grid (beyond the outer posts, with a slack of [`EDGE_SLACK_CELLS`]
//! so that a point on the outer post, as printed or rounded through a coordinate
//! conversion, is inside) and when any of the four posts is a void: a void poisons its
//! neighbourhood rather than being silently filled.
//!
//! # Physical ranges
//!
//! [`Dem::new`] refuses a georeference outside physics rather than computing
//! nonsense from it: post spacings outside [`SPACING_RANGE_M`] (in metres, at the
//! frame origin for geographic DEMs), projected coordinates beyond
//! ±[`MAX_PROJECTED_M`], geographic posts beyond ±90° latitude or ±360° longitude.

pub mod io;
pub mod plane;
pub mod render;
pub mod synth;

mod dem;
mod georef;

pub use dem::{Dem, DemStats, EDGE_SLACK_CELLS, MAX_PROJECTED_M, SPACING_RANGE_M};
pub use georef::{Crs, MapGrid};
