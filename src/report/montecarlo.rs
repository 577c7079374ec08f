//! Monte Carlo statistics and outputs: per-run errors in, the summary (RMS, CEP, R95,
//! divergence, NEES, PCRB), the RMS curves, and the files of `vtrn montecarlo` out.

use crate::error::Result;
use crate::fsio::write_atomic;
use crate::pmf::filter::StageTimes;
use crate::report::metrics::{method_metrics, quantile, rms_curve, MethodMetrics};
use crate::report::plots::{
    self, Series, BOUND_COLOR, INS_COLOR, SENSOR_BOUND_COLOR, TRN_COLOR, VO_COLOR,
};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Steps before this time (s) are left out of the RMS (the filter's transient).
pub const RMS_SKIP_S: f64 = 10.0;
/// A run diverged when its terminal error exceeds this many TRN CEPs.
pub const DIVERGENCE_CEPS: f64 = 5.0;

/// The errors of one run.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub trn: Vec<[f64; 2]>,
    pub vision_only: Vec<[f64; 2]>,
    pub ins: Vec<[f64; 2]>,
    /// NEES of the TRN's final estimate.
    pub final_nees: f64,
    /// PCRB RMS radius per step (m), for the filter's model
    /// (`sim::flight::bound`).
    pub pcrb: Vec<f64>,
    /// PCRB RMS radius per step (m) with the sensors' own noise
    /// (`sim::flight::sensor_bound`).
    pub pcrb_sensor: Vec<f64>,
    pub vo_failures: usize,
    /// Steps with any health flag.
    pub flagged_steps: usize,
    /// Where the run's time went.
    pub profile: RunProfile,
}

/// Wall-clock time of one run's parts (s, on the thread that ran it).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RunProfile {
    /// Truth, altimeter, camera and VO, INS: the simulated sensors.
    pub simulate_s: f64,
    /// The TRN filter, per stage.
    pub stages: StageTimes,
    /// Both PCRBs.
    pub bounds_s: f64,
}

impl RunProfile {
    /// The sum over all parts (s).
    pub fn total_s(&self) -> f64 {
        let f = &self.stages;
        self.simulate_s
            + f.predict_s
            + f.update_s
            + f.estimate_s
            + f.regrid_s
            + f.fused_s
            + self.bounds_s
    }
}

/// Where the time of `results` went, as the lines `vtrn montecarlo --profile` prints:
/// the mean per run of each part in ms and its share of the total.
pub fn profile_table(results: &[RunResult]) -> String {
    let n = results.len().max(1) as f64;
    let mut sum = RunProfile::default();
    for r in results {
        sum.simulate_s += r.profile.simulate_s;
        sum.stages += r.profile.stages;
        sum.bounds_s += r.profile.bounds_s;
    }
    let total = sum.total_s().max(1e-12);
    let f = &sum.stages;
    let mut s = format!(
        "time per run (mean over {} runs, thread time): {:.2} ms\n",
        results.len(),
        1e3 * total / n
    );
    for (name, v) in [
        (
            "simulation (truth, altimeter, camera + VO, INS)",
            sum.simulate_s,
        ),
        ("filter: predict", f.predict_s),
        ("filter: update", f.update_s),
        ("filter: estimate", f.estimate_s),
        ("filter: re-grid", f.regrid_s),
        (
            "filter: predict + update + estimate (GPU, fused)",
            f.fused_s,
        ),
        ("PCRB (both bounds)", sum.bounds_s),
    ] {
        if name.ends_with("(GPU, fused)") && v == 0.0 {
            continue; // the CPU backend's stages are listed one by one
        }
        s.push_str(&format!(
            "  {name:<48} {:>9.3} ms {:>5.1} %\n",
            1e3 * v / n,
            100.0 * v / total
        ));
    }
    s
}

/// The Monte Carlo summary (`summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub runs: usize,
    pub seed: u64,
    pub backend: String,
    /// `trn`, `vision_only`, `ins`.
    pub methods: BTreeMap<String, MethodMetrics>,
    /// Mean NEES of the TRN's final estimates (2 for a consistent 2-D filter).
    pub trn_mean_nees: f64,
    /// Median NEES (robust to the heavy tail of diverged runs).
    pub trn_median_nees: f64,
    /// Mean NEES over the runs that did not diverge.
    pub trn_mean_nees_converged: f64,
    /// Runs whose final covariance was not positive definite (NEES undefined; left out
    /// of the NEES statistics).
    pub trn_nees_undefined_runs: usize,
    /// RMS over runs and steps after 10 s of the PCRB radius for the filter's model
    /// (its process noise and measurement σ): the TRN's `rms_m` limit under that model.
    pub pcrb_rms_m: f64,
    /// RMS over runs of that bound's radius at the last step (compare `cep_m`: a
    /// circular Gaussian's CEP is 0.833 times its RMS radius).
    pub pcrb_terminal_m: f64,
    /// As `pcrb_rms_m` with the sensors' own noise (the VO's reported covariance, the
    /// altimeter σ; no model-error floor, no grid): the limit for any estimator given
    /// these sensors and this map. The TRN can beat `pcrb_rms_m` when its model is
    /// conservative, not this one (save for VO error the VO does not report).
    pub pcrb_sensor_rms_m: f64,
    /// As `pcrb_terminal_m` with the sensors' own noise.
    pub pcrb_sensor_terminal_m: f64,
    /// Share of VO frame pairs that could not be solved.
    pub vo_failure_rate: f64,
    /// Mean filter steps with a health flag per run.
    pub mean_flagged_steps: f64,
    pub steps_per_run: usize,
}

/// The radial RMS errors over the runs at one step, and both PCRB radii: one row of
/// `rms.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRms {
    /// Step time (s).
    pub t_s: f64,
    /// RMS radial error of the TRN (m).
    pub trn_rms_m: f64,
    /// RMS radial error of vision-only dead reckoning (m).
    pub vision_only_rms_m: f64,
    /// RMS radial error of pure INS (m).
    pub ins_rms_m: f64,
    /// RMS over runs of the PCRB radius for the filter's model (m).
    pub pcrb_rms_m: f64,
    /// RMS over runs of the PCRB radius with the sensors' own noise (m).
    pub pcrb_sensor_rms_m: f64,
}

/// Per-step RMS curves, one [`StepRms`] per step.
pub type Curves = Vec<StepRms>;

/// The summary and RMS curves of `results` (in run order) at step times `times` (s);
/// `backend` labels the summary. Every statistic is a function of the ordered results,
/// so it does not depend on how many threads produced them.
pub fn summarize(
    scenario: &str,
    seed: u64,
    backend: &str,
    times: &[f64],
    results: &[RunResult],
) -> (Summary, Curves) {
    let runs = results.len();
    let trn: Vec<Vec<[f64; 2]>> = results.iter().map(|r| r.trn.clone()).collect();
    let vo: Vec<Vec<[f64; 2]>> = results.iter().map(|r| r.vision_only.clone()).collect();
    let ins: Vec<Vec<[f64; 2]>> = results.iter().map(|r| r.ins.clone()).collect();
    let trn_cep = quantile(
        &trn.iter()
            .filter_map(|r| r.last().map(|e| e[0].hypot(e[1])))
            .collect::<Vec<_>>(),
        0.5,
    );
    let thr = DIVERGENCE_CEPS * trn_cep;
    let mut methods = BTreeMap::new();
    methods.insert(
        "trn".to_string(),
        method_metrics(&trn, times, RMS_SKIP_S, thr),
    );
    methods.insert(
        "vision_only".to_string(),
        method_metrics(&vo, times, RMS_SKIP_S, thr),
    );
    methods.insert(
        "ins".to_string(),
        method_metrics(&ins, times, RMS_SKIP_S, thr),
    );
    let nees_v: Vec<f64> = results
        .iter()
        .map(|r| r.final_nees)
        .filter(|v| v.is_finite())
        .collect();
    let nees_ok: Vec<f64> = results
        .iter()
        .filter(|r| r.trn.last().is_some_and(|e| e[0].hypot(e[1]) <= thr))
        .map(|r| r.final_nees)
        .filter(|v| v.is_finite())
        .collect();
    let (pcrb_rms_m, pcrb_terminal_m) = bound_rms(results, times, |r| &r.pcrb);
    let (pcrb_sensor_rms_m, pcrb_sensor_terminal_m) = bound_rms(results, times, |r| &r.pcrb_sensor);
    let steps = times.len().saturating_sub(1).max(1);
    let curves = rms_curves(times, results, &trn, &vo, &ins);
    let summary = Summary {
        scenario: scenario.to_string(),
        runs,
        seed,
        backend: backend.to_string(),
        methods,
        trn_mean_nees: nees_v.iter().sum::<f64>() / nees_v.len().max(1) as f64,
        trn_median_nees: quantile(&nees_v, 0.5),
        trn_nees_undefined_runs: results.iter().filter(|r| !r.final_nees.is_finite()).count(),
        trn_mean_nees_converged: nees_ok.iter().sum::<f64>() / nees_ok.len().max(1) as f64,
        pcrb_rms_m,
        pcrb_terminal_m,
        pcrb_sensor_rms_m,
        pcrb_sensor_terminal_m,
        vo_failure_rate: results.iter().map(|r| r.vo_failures).sum::<usize>() as f64
            / (runs * steps) as f64,
        mean_flagged_steps: results.iter().map(|r| r.flagged_steps).sum::<usize>() as f64
            / runs as f64,
        steps_per_run: times.len(),
    };
    (summary, curves)
}

/// A bound's RMS radius over runs and steps at or after [`RMS_SKIP_S`] (NaN when there
/// are none), and its RMS over runs at the last step; `bound` picks the per-step radii
/// of a run.
fn bound_rms(
    results: &[RunResult],
    times: &[f64],
    bound: fn(&RunResult) -> &Vec<f64>,
) -> (f64, f64) {
    let (mut ss, mut n) = (0.0, 0usize);
    for r in results {
        for (v, &t) in bound(r).iter().zip(times) {
            if t >= RMS_SKIP_S {
                ss += v * v;
                n += 1;
            }
        }
    }
    let last = (results
        .iter()
        .filter_map(|r| bound(r).last().map(|v| v * v))
        .sum::<f64>()
        / results.len().max(1) as f64)
        .sqrt();
    (
        if n > 0 {
            (ss / n as f64).sqrt()
        } else {
            f64::NAN
        },
        last,
    )
}

/// The per-step RMS curves: the methods' radial RMS from their errors (`trn`, `vo`,
/// `ins`, one list per run) and the RMS over runs of both PCRB radii.
fn rms_curves(
    times: &[f64],
    results: &[RunResult],
    trn: &[Vec<[f64; 2]>],
    vo: &[Vec<[f64; 2]>],
    ins: &[Vec<[f64; 2]>],
) -> Curves {
    let rt = rms_curve(trn);
    let rv = rms_curve(vo);
    let ri = rms_curve(ins);
    (0..times.len())
        .map(|k| {
            let at = |b: fn(&RunResult) -> &Vec<f64>| {
                (results.iter().map(|r| b(r)[k].powi(2)).sum::<f64>() / results.len() as f64).sqrt()
            };
            StepRms {
                t_s: times[k],
                trn_rms_m: rt[k],
                vision_only_rms_m: rv[k],
                ins_rms_m: ri[k],
                pcrb_rms_m: at(|r| &r.pcrb),
                pcrb_sensor_rms_m: at(|r| &r.pcrb_sensor),
            }
        })
        .collect()
}

/// The per-step RMS curves as CSV.
pub fn curves_csv(c: &Curves) -> String {
    let mut s =
        String::from("t,trn_rms_m,vision_only_rms_m,ins_rms_m,pcrb_rms_m,pcrb_sensor_rms_m\n");
    for r in c {
        let f = |v: f64| finite_or_empty(v, 4);
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            r.t_s,
            f(r.trn_rms_m),
            f(r.vision_only_rms_m),
            f(r.ins_rms_m),
            f(r.pcrb_rms_m),
            f(r.pcrb_sensor_rms_m)
        ));
    }
    s
}

/// The per-run terminal errors as CSV (`terminal.csv`): east/north error of each method
/// at the last step (m), the TRN's final NEES and the run's VO failures.
pub fn terminal_csv(results: &[RunResult]) -> String {
    let mut term = String::from(
        "run,trn_e,trn_n,vision_only_e,vision_only_n,ins_e,ins_n,trn_nees,vo_failures\n",
    );
    for (i, r) in results.iter().enumerate() {
        let last = |v: &[[f64; 2]]| v.last().copied().unwrap_or_default();
        let (t, v, n) = (last(&r.trn), last(&r.vision_only), last(&r.ins));
        let f = |v: f64| finite_or_empty(v, 3);
        term.push_str(&format!(
            "{i},{},{},{},{},{},{},{},{}\n",
            f(t[0]),
            f(t[1]),
            f(v[0]),
            f(v[1]),
            f(n[0]),
            f(n[1]),
            finite_or_empty(r.final_nees, 4),
            r.vo_failures
        ));
    }
    term
}

/// `v` with `decimals` decimals, or an empty field ("no value") when it is not finite
/// (an undefined NEES, a bound without data): the CSVs never hold `NaN` or `inf`
/// ([`crate::fsio::write_csv`] refuses them).
fn finite_or_empty(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        String::new()
    }
}

/// The files [`write_outputs`] writes, in the order it writes them.
pub const OUTPUT_FILES: [&str; 5] = [
    "summary.json",
    "rms.csv",
    "terminal.csv",
    "rms_vs_time.svg",
    "terminal_scatter.svg",
];

/// Writes [`OUTPUT_FILES`] into the existing directory `out`: the summary as JSON, the
/// RMS curves and terminal errors as CSV, the RMS-versus-time plot (log axis) and the TRN's
/// terminal scatter (titled with `scenario`). Each file is written atomically.
pub fn write_outputs(
    out: &Path,
    scenario: &str,
    summary: &Summary,
    curves: &Curves,
    results: &[RunResult],
) -> Result<()> {
    let runs = results.len();
    let json = serde_json::to_string_pretty(summary).expect("plain data serialises");
    write_atomic(&out.join("summary.json"), json.as_bytes())?;
    crate::fsio::write_csv(&out.join("rms.csv"), &curves_csv(curves))?;
    crate::fsio::write_csv(&out.join("terminal.csv"), &terminal_csv(results))?;
    let col = |y: fn(&StepRms) -> f64| curves.iter().map(|c| (c.t_s, y(c))).collect::<Vec<_>>();
    plots::lines(
        &out.join("rms_vs_time.svg"),
        &format!("{scenario}: radial RMS over {runs} runs"),
        plots::Axes {
            x: "time (s)",
            y: "RMS error (m)",
            y_scale: plots::YScale::Log,
        },
        &[
            Series::solid("pure INS", INS_COLOR, col(|c| c.ins_rms_m)),
            Series::solid("vision only", VO_COLOR, col(|c| c.vision_only_rms_m)),
            Series::solid("TRN", TRN_COLOR, col(|c| c.trn_rms_m)),
            Series::dashed("PCRB (filter model)", BOUND_COLOR, col(|c| c.pcrb_rms_m)),
            Series::dashed(
                "PCRB (sensor noise)",
                SENSOR_BOUND_COLOR,
                col(|c| c.pcrb_sensor_rms_m),
            ),
        ],
    )?;
    let pts: Vec<[f64; 2]> = results
        .iter()
        .filter_map(|r| r.trn.last().copied())
        .collect();
    plots::terminal_scatter(
        &out.join("terminal_scatter.svg"),
        &format!("{scenario}: TRN terminal error, {runs} runs"),
        &pts,
        summary.methods["trn"].cep_m,
    )
}

impl Summary {
    /// The summary as the table `vtrn montecarlo` prints: one row per method (RMS, CEP,
    /// R95, terminal mean, divergence), then the TRN's NEES and VO failure rate, then
    /// both PCRBs. Lines end with `\n`.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<12} {:>8} {:>8} {:>8} {:>18} {:>10}\n",
            "method", "RMS m", "CEP m", "R95 m", "terminal mean m", "diverged"
        );
        for (name, key) in [
            ("pure INS", "ins"),
            ("vision only", "vision_only"),
            ("TRN", "trn"),
        ] {
            let m = &self.methods[key];
            s.push_str(&format!(
                "{name:<12} {:>8.1} {:>8.1} {:>8.1} {:>8.1},{:>8.1} {:>9.1}%\n",
                m.rms_m,
                m.cep_m,
                m.r95_m,
                m.terminal_mean_m[0],
                m.terminal_mean_m[1],
                m.divergence_rate * 100.0
            ));
        }
        s.push_str(&format!(
            "TRN NEES mean {:.2} over converged runs (all runs: mean {:.2}, median {:.2}; 2 is consistent); VO failure rate {:.2}%\n",
            self.trn_mean_nees_converged, self.trn_mean_nees, self.trn_median_nees, self.vo_failure_rate * 100.0
        ));
        s.push_str(&format!(
            "PCRB RMS {:.1} m, at the end {:.1} m (the filter's model); with the sensors' own noise {:.1} m, at the end {:.1} m\n",
            self.pcrb_rms_m, self.pcrb_terminal_m, self.pcrb_sensor_rms_m, self.pcrb_sensor_terminal_m
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_undefined_nees_is_an_empty_field_never_nan() {
        let run = |nees: f64| RunResult {
            trn: vec![[1.0, -2.0]],
            vision_only: vec![[3.0, 4.0]],
            ins: vec![[5.0, 6.0]],
            final_nees: nees,
            pcrb: vec![1.0],
            pcrb_sensor: vec![1.0],
            vo_failures: 0,
            flagged_steps: 0,
            profile: RunProfile::default(),
        };
        let csv = terminal_csv(&[run(1.5), run(f64::NAN), run(f64::INFINITY)]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[1], "0,1.000,-2.000,3.000,4.000,5.000,6.000,1.5000,0");
        assert_eq!(lines[2], "1,1.000,-2.000,3.000,4.000,5.000,6.000,,0");
        assert_eq!(lines[3], "2,1.000,-2.000,3.000,4.000,5.000,6.000,,0");
        crate::fsio::check_csv_finite(std::path::Path::new("terminal.csv"), &csv).unwrap();
    }
}
