//! The outputs of one simulated flight (`vtrn run`): the method table, the flight CSV,
//! the sensor log, SVG plots of the tracks and errors, and GeoJSON tracks over
//! geographic terrain.

use crate::error::Result;
use crate::fsio::write_atomic;
use crate::pmf::filter::Estimate;
use crate::report::geojson;
use crate::report::metrics::method_metrics;
use crate::report::montecarlo::{RunResult, RMS_SKIP_S};
use crate::report::plots::{
    self, Axes, Series, YScale, BOUND_COLOR, INS_COLOR, TRN_COLOR, TRUE_COLOR, VO_COLOR,
};
use crate::sensor_log::{self, LogRow};
use crate::terrain::Dem;
use std::path::Path;

/// The files [`FlightRecord::write_outputs`] always writes (over geographic terrain
/// `tracks.geojson` too).
pub const OUTPUT_FILES: [&str; 6] = [
    "flight.csv",
    "log.csv",
    "map.svg",
    "north_error.svg",
    "east_error.svg",
    "horizontal_error.svg",
];

/// One flight as the report sees it: per-step times, the true, pure-INS and
/// vision-only tracks (map frame, m), the TRN's estimates, the run's score and its
/// sensor log. All slices have one entry per step.
#[derive(Debug, Clone, Copy)]
pub struct FlightRecord<'a> {
    pub times: &'a [f64],
    pub truth: &'a [[f64; 2]],
    pub ins: &'a [[f64; 2]],
    pub vo: &'a [[f64; 2]],
    pub estimates: &'a [Estimate],
    pub score: &'a RunResult,
    pub log: &'a [LogRow],
}

impl FlightRecord<'_> {
    /// The method table `vtrn run` prints: terminal error and RMS after
    /// [`RMS_SKIP_S`] of pure INS, vision only and the TRN. Lines end with `\n`.
    pub fn table(&self) -> String {
        let r = self.score;
        let mut s = format!(
            "{:<13} {:>12} {:>14}\n",
            "method", "terminal (m)", "RMS > 10 s (m)"
        );
        for (name, e) in [
            ("pure INS", &r.ins),
            ("vision only", &r.vision_only),
            ("TRN", &r.trn),
        ] {
            let m = method_metrics(
                std::slice::from_ref(e),
                self.times,
                RMS_SKIP_S,
                f64::INFINITY,
            );
            // A flight no longer than RMS_SKIP_S has no steps to take an RMS over.
            let cell = |v: f64| {
                if v.is_finite() {
                    format!("{v:.1}")
                } else {
                    "n/a".to_string()
                }
            };
            s.push_str(&format!(
                "{name:<13} {:>12} {:>14}\n",
                cell(m.cep_m),
                cell(m.rms_m)
            ));
        }
        s
    }

    /// The flight CSV: per step the truth, the three tracks, the TRN covariance, the
    /// radial errors (m), the PCRB radius (m) and the filter's flags.
    pub fn flight_csv(&self) -> String {
        let r = self.score;
        let mut csv = String::from("t,true_x,true_y,ins_x,ins_y,vo_x,vo_y,trn_x,trn_y,trn_var_x,trn_cov_xy,trn_var_y,ins_err_m,vo_err_m,trn_err_m,pcrb_m,flags\n");
        for (k, e) in self.estimates.iter().enumerate() {
            let m = &e.moments;
            let (t, i, v) = (self.truth[k], self.ins[k], self.vo[k]);
            csv.push_str(&format!(
                "{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:.3},{}\n",
                self.times[k], t[0], t[1], i[0], i[1], v[0], v[1], m.mean[0], m.mean[1], m.cov[0][0], m.cov[0][1], m.cov[1][1],
                r.ins[k][0].hypot(r.ins[k][1]), r.vision_only[k][0].hypot(r.vision_only[k][1]), r.trn[k][0].hypot(r.trn[k][1]),
                r.pcrb[k], e.flags
            ));
        }
        csv
    }

    /// Writes into the existing directory `out`: flight.csv, log.csv, map.svg (the
    /// tracks over `dem`, centred on `center`, titled with `scenario`),
    /// north_error.svg, east_error.svg, horizontal_error.svg and, over geographic terrain,
    /// tracks.geojson (WGS84). Returns the names written, in order.
    pub fn write_outputs(
        &self,
        out: &Path,
        scenario: &str,
        dem: &Dem,
        center: [f64; 2],
    ) -> Result<Vec<&'static str>> {
        let mut files = OUTPUT_FILES.to_vec();
        // CSV of the flight.
        crate::fsio::write_csv(&out.join("flight.csv"), &self.flight_csv())?;
        sensor_log::write(&out.join("log.csv"), self.log)?;
        let trn_pts: Vec<[f64; 2]> = self.estimates.iter().map(|e| e.moments.mean).collect();
        self.write_track_map(&out.join("map.svg"), scenario, dem, center, &trn_pts)?;
        self.write_error_plots(out)?;
        // GeoJSON needs latitude/longitude: only for terrain with a geographic frame.
        if let Some(frame) = dem.frame() {
            let t = |name, color, points| geojson::Track {
                name,
                color,
                points,
            };
            let v = geojson::tracks(
                frame,
                &[
                    t("true", TRUE_COLOR, self.truth),
                    t("pure INS", INS_COLOR, self.ins),
                    t("vision only", VO_COLOR, self.vo),
                    t("TRN", TRN_COLOR, &trn_pts),
                ],
            );
            write_atomic(&out.join("tracks.geojson"), v.to_string().as_bytes())?;
            files.push("tracks.geojson");
        }
        Ok(files)
    }

    /// map.svg at `path`: the tracks (the TRN's `trn_pts`) over `dem`, centred on
    /// `center`, titled with `scenario`.
    fn write_track_map(
        &self,
        path: &Path,
        scenario: &str,
        dem: &Dem,
        center: [f64; 2],
        trn_pts: &[[f64; 2]],
    ) -> Result<()> {
        let pts = |v: &[[f64; 2]]| v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
        plots::track_map(
            path,
            &format!("{scenario}: tracks over the terrain"),
            dem,
            center,
            // Pure INS wide under vision only (they run together while both drift from
            // the fix), the truth thin and dashed on top of the TRN.
            &[
                Series::solid("pure INS", INS_COLOR, pts(self.ins)).with_width(5),
                Series::solid("vision only", VO_COLOR, pts(self.vo)),
                Series::solid("TRN", TRN_COLOR, pts(trn_pts)).with_width(3),
                Series::dashed("true", TRUE_COLOR, pts(self.truth)).with_width(1),
            ],
        )
    }

    /// north_error.svg, east_error.svg and horizontal_error.svg (with the PCRB) in `out`:
    /// each method's error against time.
    fn write_error_plots(&self, out: &Path) -> Result<()> {
        let r = self.score;
        let series = |sel: &dyn Fn([f64; 2]) -> f64| {
            [
                ("pure INS", INS_COLOR, &r.ins),
                ("vision only", VO_COLOR, &r.vision_only),
                ("TRN", TRN_COLOR, &r.trn),
            ]
            .into_iter()
            .map(|(n, c, e)| {
                Series::solid(
                    n,
                    c,
                    self.times
                        .iter()
                        .zip(e.iter())
                        .map(|(&t, &v)| (t, sel(v)))
                        .collect(),
                )
            })
            .collect::<Vec<_>>()
        };
        let axes = |y, y_scale| Axes {
            x: "time (s)",
            y,
            y_scale,
        };
        let linear = YScale::Linear;
        plots::lines(
            &out.join("north_error.svg"),
            "north error",
            axes("north error (m)", linear),
            &series(&|e| e[1]),
        )?;
        plots::lines(
            &out.join("east_error.svg"),
            "east error",
            axes("east error (m)", linear),
            &series(&|e| e[0]),
        )?;
        let mut range = series(&|e| e[0].hypot(e[1]));
        range.push(Series::dashed(
            "PCRB",
            BOUND_COLOR,
            self.times
                .iter()
                .zip(&r.pcrb)
                .map(|(&t, &b)| (t, b))
                .collect(),
        ));
        // The radial (horizontal) error, on a log axis: TRN metres beside INS drift.
        plots::lines(
            &out.join("horizontal_error.svg"),
            "horizontal error (radial distance from the truth)",
            axes("horizontal error (m)", YScale::Log),
            &range,
        )
    }
}
