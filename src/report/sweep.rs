//! `vtrn sweep merge`: the shards of a study's cells ([`crate::sim::sweep`]) merged
//! cell by cell ([`crate::report::merge`]) into one table, `sweep.csv`, and a plot per
//! ordered pair of axes: the TRN's RMS and the PCRB with the sensors' own noise against
//! one axis, a line per level of the other, the remaining axes at their first level.

use crate::error::{Error, Result};
use crate::report::merge::{merge, read_shard, CellInfo, Merged, ShardData};
use crate::report::montecarlo::{StepRms, Summary};
use crate::report::plots::{self, Series};
use plotters::style::RGBColor;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One merged cell: its place in the study, its merged runs and their summary.
#[derive(Debug, Clone)]
pub struct CellResult {
    pub info: CellInfo,
    pub merged: Merged,
    pub summary: Summary,
    /// RMS over the steps at or after `late_from_s` of the TRN's and the sensor
    /// PCRB's per-step RMS (m); NaN without `late_from_s`.
    pub trn_late_m: f64,
    pub pcrb_sensor_late_m: f64,
    /// Runs whose terminal TRN error exceeds `over_m` (0 without it).
    pub runs_over: usize,
}

/// The shard directories under `roots`: each root that holds a `shard.json`, else the
/// (non-hidden) directories below it that do, in path order.
pub fn find_shards(roots: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for r in roots {
        if r.join("shard.json").is_file() {
            out.push(r.clone());
            continue;
        }
        let mut subs: Vec<PathBuf> = std::fs::read_dir(r)
            .map_err(|e| Error::io(r, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.is_dir()
                    && !p
                        .file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with('.'))
            })
            .collect();
        subs.sort();
        out.extend(find_shards(&subs)?);
    }
    Ok(out)
}

/// Reads the shards under `roots` and merges them cell by cell, in cell order: refuses
/// shards without a cell, of other studies, and studies with cells missing.
pub fn merge_cells(roots: &[PathBuf]) -> Result<Vec<CellResult>> {
    let dirs = find_shards(roots)?;
    let mut by_cell: BTreeMap<usize, Vec<(PathBuf, ShardData)>> = BTreeMap::new();
    // The first shard, its study hash, cell count and build: every shard must share them.
    let mut study: Option<(PathBuf, String, usize, String)> = None;
    for d in dirs {
        let s = read_shard(&d)?;
        let Some(c) = s.header.cell.clone() else {
            return Err(Error::invalid(
                "sweep merge",
                format!(
                    "{} is a Monte Carlo shard, not a sweep cell's (use vtrn montecarlo merge)",
                    d.display()
                ),
            ));
        };
        let b = &s.header.build;
        match &study {
            Some((d0, h, n, b0)) if (h, *n, b0) != (&c.study_hash, c.cells, b) => {
                return Err(Error::invalid(
                    "sweep merge",
                    format!(
                        "shard {} is of another study or build than {}",
                        d.display(),
                        d0.display()
                    ),
                ))
            }
            None => study = Some((d.clone(), c.study_hash.clone(), c.cells, b.clone())),
            _ => {}
        }
        by_cell.entry(c.cell).or_default().push((d, s));
    }
    let Some((_, _, cells, _)) = study else {
        return Err(Error::invalid("sweep merge", "no shard directories found"));
    };
    let missing: Vec<String> = (0..cells)
        .filter(|i| !by_cell.contains_key(i))
        .map(|i| i.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(Error::invalid(
            "sweep merge",
            format!("cells {} of {cells} have no shards", missing.join(", ")),
        ));
    }
    by_cell
        .into_values()
        .map(|shards| cell_result(merge(shards)?))
        .collect()
}

/// The table row of one merged cell.
pub fn cell_result(merged: Merged) -> Result<CellResult> {
    let info = merged.header.cell.clone().expect("checked by merge_cells");
    let (summary, curves) = merged.summarize();
    let late = |y: fn(&StepRms) -> f64| match info.late_from_s {
        Some(t0) => {
            let v: Vec<f64> = curves
                .iter()
                .filter(|c| c.t_s >= t0)
                .map(|c| y(c).powi(2))
                .collect();
            (v.iter().sum::<f64>() / v.len().max(1) as f64).sqrt()
        }
        None => f64::NAN,
    };
    let runs_over = info.over_m.map_or(0, |m| {
        let end = |r: &crate::report::montecarlo::RunResult| {
            r.trn.last().map_or(0.0, |e| e[0].hypot(e[1]))
        };
        merged.results.iter().filter(|r| end(r) > m).count()
    });
    Ok(CellResult {
        trn_late_m: late(|c| c.trn_rms_m),
        pcrb_sensor_late_m: late(|c| c.pcrb_sensor_rms_m),
        runs_over,
        info,
        merged,
        summary,
    })
}

/// The sweep table as CSV: one row per cell with its levels and the summary's figures
/// (m unless named otherwise; 4 decimals; empty where undefined: the late figures
/// without `late_from_s`, runs_over_m without `over_m`).
pub fn table_csv(cells: &[CellResult]) -> String {
    let Some(first) = cells.first() else {
        return String::new();
    };
    let mut s = String::from("cell,");
    for a in &first.info.axes {
        s.push_str(&format!("{a},"));
    }
    s.push_str("runs,trn_rms_m,trn_cep_m,trn_r95_m,trn_diverged_pct,trn_mean_nees,trn_mean_nees_converged,pcrb_rms_m,pcrb_terminal_m,pcrb_sensor_rms_m,pcrb_sensor_terminal_m,vision_only_rms_m,ins_rms_m,vo_failure_rate,terrain_std_m,terrain_mean_slope_deg,trn_late_m,pcrb_sensor_late_m,runs_over_m\n");
    for c in cells {
        let (m, x) = (&c.summary.methods, &c.summary);
        s.push_str(&format!("{},", c.info.cell));
        for l in &c.info.labels {
            s.push_str(&format!("{l},"));
        }
        let v = [
            m["trn"].rms_m,
            m["trn"].cep_m,
            m["trn"].r95_m,
            100.0 * m["trn"].divergence_rate,
            x.trn_mean_nees,
            x.trn_mean_nees_converged,
            x.pcrb_rms_m,
            x.pcrb_terminal_m,
            x.pcrb_sensor_rms_m,
            x.pcrb_sensor_terminal_m,
            m["vision_only"].rms_m,
            m["ins"].rms_m,
            x.vo_failure_rate,
            c.info.terrain_std_m,
            c.info.terrain_mean_slope_deg,
            c.trn_late_m,
            c.pcrb_sensor_late_m,
        ];
        s.push_str(&format!("{}", x.runs));
        for f in v {
            // Undefined figures (no late_from_s; no step after 10 s) are left empty.
            match f.is_finite() {
                true => s.push_str(&format!(",{f:.4}")),
                false => s.push(','),
            }
        }
        match c.info.over_m {
            Some(_) => s.push_str(&format!(",{}\n", c.runs_over)),
            None => s.push_str(",\n"),
        }
    }
    s
}

/// Line colours of the levels of a plot's second axis.
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(127, 127, 127),
];

/// The position of level `l` (named `name`) on a plot's x axis: its value when it is a
/// number, else its index.
fn x_of(name: &str, l: usize) -> f64 {
    name.parse().unwrap_or(l as f64)
}

/// Writes `rms_vs_<A>[_by_<B>].svg` into `out` for every ordered pair of axes (A, B)
/// (one plot per axis when the study has one) and returns the file names.
pub fn write_plots(out: &Path, cells: &[CellResult]) -> Result<Vec<String>> {
    let Some(first) = cells.first() else {
        return Ok(Vec::new());
    };
    let axes = &first.info.axes;
    let levels: Vec<Vec<String>> = (0..axes.len())
        .map(|k| {
            let mut v: Vec<String> = Vec::new();
            for c in cells {
                if !v.contains(&c.info.labels[k]) {
                    v.push(c.info.labels[k].clone());
                }
            }
            v
        })
        .collect();
    let mut files = Vec::new();
    for a in 0..axes.len() {
        let others: Vec<Option<usize>> = (0..axes.len()).filter(|&b| b != a).map(Some).collect();
        for b in if others.is_empty() {
            vec![None]
        } else {
            others
        } {
            let file = match b {
                Some(b) => format!("rms_vs_{}_by_{}.svg", safe(&axes[a]), safe(&axes[b])),
                None => format!("rms_vs_{}.svg", safe(&axes[a])),
            };
            plot_pair(&out.join(&file), &first.info.study, cells, &levels, a, b)?;
            files.push(file);
        }
    }
    Ok(files)
}

/// A file-name-safe form of an axis name.
fn safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// One plot: TRN RMS (solid) and sensor PCRB (dashed) against axis `a`, a pair of
/// lines per level of axis `b`, every other axis at its first level.
fn plot_pair(
    path: &Path,
    study: &str,
    cells: &[CellResult],
    levels: &[Vec<String>],
    a: usize,
    b: Option<usize>,
) -> Result<()> {
    let axes = &cells[0].info.axes;
    let fixed = |c: &CellResult| {
        (0..axes.len()).all(|k| k == a || Some(k) == b || c.info.labels[k] == levels[k][0])
    };
    let groups: Vec<Option<&String>> = match b {
        Some(b) => levels[b].iter().map(Some).collect(),
        None => vec![None],
    };
    let mut names = Vec::new();
    let mut points = Vec::new();
    for g in &groups {
        let sel: Vec<&CellResult> = cells
            .iter()
            .filter(|c| fixed(c) && b.zip(*g).is_none_or(|(b, g)| &c.info.labels[b] == g))
            .collect();
        let xy = |y: fn(&CellResult) -> f64| -> Vec<(f64, f64)> {
            let mut v: Vec<(f64, f64)> = sel
                .iter()
                .map(|c| {
                    let l = levels[a]
                        .iter()
                        .position(|n| n == &c.info.labels[a])
                        .unwrap_or(0);
                    (x_of(&c.info.labels[a], l), y(c))
                })
                .collect();
            v.sort_by(|p, q| p.0.total_cmp(&q.0));
            v
        };
        let tag = b
            .zip(*g)
            .map(|(b, g)| format!(", {} = {g}", axes[b]))
            .unwrap_or_default();
        names.push((format!("TRN RMS{tag}"), format!("sensor PCRB{tag}")));
        points.push((
            xy(|c| c.summary.methods["trn"].rms_m),
            xy(|c| c.summary.pcrb_sensor_rms_m),
        ));
    }
    let mut series = Vec::new();
    for (i, ((n1, n2), (p1, p2))) in names.iter().zip(points).enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        series.push(Series::solid(n1, color, p1));
        series.push(Series::dashed(n2, color, p2));
    }
    let numeric = levels[a].iter().all(|n| n.parse::<f64>().is_ok());
    let x_label = if numeric {
        axes[a].clone()
    } else {
        format!("{} (level: {})", axes[a], levels[a].join(", "))
    };
    plots::lines(
        path,
        &format!("{study}: TRN RMS and sensor PCRB"),
        plots::Axes {
            x: &x_label,
            y: "RMS error (m)",
            y_scale: plots::YScale::Log,
        },
        &series,
    )
}

/// Writes `sweep.csv`, the plots, and each cell's Monte Carlo outputs under
/// `out/cells/cell-I/`; returns the plot file names.
pub fn write_sweep(out: &Path, cells: &[CellResult]) -> Result<Vec<String>> {
    crate::fsio::create_dir(out)?;
    crate::fsio::write_csv(&out.join("sweep.csv"), &table_csv(cells))?;
    for c in cells {
        let d = out.join("cells").join(format!("cell-{}", c.info.cell));
        crate::fsio::create_dir(&d)?;
        c.merged.write_outputs(&d)?;
    }
    write_plots(out, cells)
}
