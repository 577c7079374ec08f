//! Parameter sweeps: a study file names a scenario, axes of scenario settings and the
//! runs per cell; every combination of the axes' levels is a cell, a Monte Carlo of
//! its own, which runs whole or in shards ([`crate::sim::shard`]).
//!
//! ```toml
//! name = "altimeter-prior"        # default: the file's stem
//! scenario = "../scenarios/swabia-gentle.toml"   # relative to the study file, or a
//!                                 # built-in name (paper-rough, paper-smooth)
//! runs = 200                      # per cell
//! seed = 1                        # default 1; the same seed in every cell
//! shards = 4                      # shards per cell that `--list` prints (default 1)
//! late_from_s = 60.0              # optional: the table's *_late_m columns, the RMS over
//!                                 # the steps from this time (s)
//! over_m = 60.0                   # optional: the table's runs_over_m column, the runs
//!                                 # whose terminal TRN error exceeds this (m)
//!
//! [set]                           # settings of every cell (dotted scenario keys)
//! "altimeter.bias_m" = 0.7
//!
//! [[axis]]                        # one scenario key per value …
//! key = "filter.prior.sigma_x"    # or keys = ["…", "…"]: several set to each value
//! values = [25.0, 50.0, 100.0]
//! name = "prior_sigma_m"          # the table's column (default: the key)
//!
//! [[axis]]                        # … or named levels, each with its own settings and,
//! name = "terrain"                # optionally, its own base scenario
//! levels = [
//!   { name = "preset" },
//!   { name = "swells", set = { "terrain.hurst" = 2.0, "terrain.std_m" = 15.0 } },
//!   { name = "swabia", scenario = "../scenarios/swabia-gentle.toml" },
//! ]
//! ```
//!
//! Cells are numbered in row-major order of the axes (the last axis varies fastest).
//! A cell's scenario is the base scenario's TOML with `[set]` and then each axis's
//! level applied in axis order (a later setting of a key replaces an earlier one),
//! parsed and validated as any scenario file. Unknown keys in the study are errors.

use crate::error::{Error, Result};
use crate::report::merge::{fnv1a_hex, CellInfo, ShardData};
use crate::sim::montecarlo::Plan;
use crate::sim::scenario::{Scenario, BUILTIN};
use crate::sim::shard::{run_shard, Shard};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A study file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    pub name: Option<String>,
    #[serde(default)]
    pub description: String,
    pub scenario: String,
    pub runs: usize,
    #[serde(default = "one")]
    pub seed: u64,
    #[serde(default = "one_usize")]
    pub shards: usize,
    pub late_from_s: Option<f64>,
    pub over_m: Option<f64>,
    #[serde(default)]
    pub set: toml::Table,
    #[serde(default)]
    pub axis: Vec<AxisFile>,
}

fn one() -> u64 {
    1
}
fn one_usize() -> usize {
    1
}

/// `[[axis]]` as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisFile {
    pub name: Option<String>,
    pub key: Option<String>,
    #[serde(default)]
    pub keys: Vec<String>,
    #[serde(default)]
    pub values: Vec<toml::Value>,
    #[serde(default)]
    pub levels: Vec<LevelFile>,
}

/// One named level of an axis.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LevelFile {
    pub name: String,
    pub scenario: Option<String>,
    #[serde(default)]
    pub set: toml::Table,
}

/// A resolved axis: its column name and levels.
#[derive(Debug, Clone)]
pub struct Axis {
    pub name: String,
    pub levels: Vec<LevelFile>,
}

/// A study: the file, its directory and its axes.
#[derive(Debug, Clone)]
pub struct Study {
    pub path: PathBuf,
    pub name: String,
    pub file: StudyFile,
    pub axes: Vec<Axis>,
    /// FNV-1a hash (hex) of the study's parsed content: every shard of it carries it.
    pub hash: String,
}

impl Study {
    /// Reads and checks a study file.
    pub fn load(path: &Path) -> Result<Study> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let file: StudyFile = crate::toml_input::parse_toml(&text, path)?;
        let bad = |msg: String| {
            Err(Error::invalid(
                "study",
                format!("{}: {msg}", path.display()),
            ))
        };
        if file.runs == 0 || file.shards == 0 {
            return bad("runs and shards must be at least 1".into());
        }
        let mut axes = Vec::new();
        for (i, a) in file.axis.iter().enumerate() {
            let keys: Vec<String> = a.key.iter().cloned().chain(a.keys.clone()).collect();
            let levels = match (a.values.is_empty(), a.levels.is_empty(), keys.is_empty()) {
                (false, true, false) => a
                    .values
                    .iter()
                    .map(|v| LevelFile {
                        name: v.to_string().trim_matches('"').to_string(),
                        scenario: None,
                        set: keys.iter().map(|k| (k.clone(), v.clone())).collect(),
                    })
                    .collect(),
                (true, false, true) => a.levels.clone(),
                _ => {
                    return bad(format!(
                        "axis {} needs either key/keys with values, or levels",
                        i + 1
                    ))
                }
            };
            let name = a.name.clone().or_else(|| keys.first().cloned());
            let name = name.ok_or_else(|| {
                Error::invalid(
                    "study",
                    format!("{}: axis {} needs a name", path.display(), i + 1),
                )
            })?;
            // Names and levels are cells of the sweep's CSV table.
            let plain = |s: &str| !s.is_empty() && !s.contains([',', '"', '\n', '\r']);
            let names = std::iter::once(&name).chain(levels.iter().map(|l| &l.name));
            if let Some(l) = names.into_iter().find(|s| !plain(s)) {
                return bad(format!(
                    "axis {}: `{l}` is not a plain name (no commas, quotes or line breaks)",
                    i + 1
                ));
            }
            axes.push(Axis { name, levels });
        }
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        let name = file.name.clone().or(stem).unwrap_or_else(|| "study".into());
        let hash = fnv1a_hex(&serde_json::to_vec(&file).expect("plain data serialises"));
        Ok(Study {
            path: path.to_path_buf(),
            name,
            file,
            axes,
            hash,
        })
    }

    /// The study with `runs` runs per cell instead of the file's (the hash follows).
    pub fn with_runs(mut self, runs: usize) -> Result<Study> {
        if runs == 0 {
            return Err(Error::invalid("--runs", "must be at least 1"));
        }
        self.file.runs = runs;
        self.hash = fnv1a_hex(&serde_json::to_vec(&self.file).expect("plain data serialises"));
        Ok(self)
    }

    /// The number of cells: the product of the axes' level counts.
    pub fn cells(&self) -> usize {
        self.axes.iter().map(|a| a.levels.len()).product()
    }

    /// The level index on each axis of cell `i` (row-major, the last axis fastest).
    pub fn levels_of(&self, i: usize) -> Vec<usize> {
        let mut rest = i;
        let mut out = vec![0; self.axes.len()];
        for (k, a) in self.axes.iter().enumerate().rev() {
            out[k] = rest % a.levels.len();
            rest /= a.levels.len();
        }
        out
    }

    /// The level names of cell `i`, one per axis.
    pub fn labels(&self, i: usize) -> Vec<String> {
        let lv = self.levels_of(i);
        self.axes
            .iter()
            .zip(lv)
            .map(|(a, l)| a.levels[l].name.clone())
            .collect()
    }

    /// Cell `i` (an error naming the study when out of range) as a scenario.
    pub fn scenario(&self, i: usize) -> Result<Scenario> {
        if i >= self.cells() {
            return Err(Error::invalid(
                "--cell",
                format!(
                    "{}: cell {i} of {} cells",
                    self.path.display(),
                    self.cells()
                ),
            ));
        }
        let lv = self.levels_of(i);
        let levels: Vec<&LevelFile> = self
            .axes
            .iter()
            .zip(&lv)
            .map(|(a, &l)| &a.levels[l])
            .collect();
        let base = levels
            .iter()
            .rev()
            .find_map(|l| l.scenario.clone())
            .unwrap_or_else(|| self.file.scenario.clone());
        let (text, at) = self.base_text(&base)?;
        let mut t: toml::Table = crate::toml_input::parse_toml(&text, &at)?;
        apply(&mut t, &self.file.set);
        for l in &levels {
            apply(&mut t, &l.set);
        }
        let name = t
            .get("name")
            .and_then(|v| v.as_str())
            .unwrap_or("scenario")
            .to_string();
        let label = format!("{name} [{}]", self.labels(i).join(", "));
        t.insert("name".into(), toml::Value::String(label));
        let out = toml::to_string(&t).map_err(|e| Error::invalid("study", e.to_string()))?;
        Scenario::parse(&out, &at).map_err(|e| {
            Error::invalid(
                "study",
                format!(
                    "{}: cell {i} ({}): {e}",
                    self.path.display(),
                    self.labels(i).join(", ")
                ),
            )
        })
    }

    /// The TOML of the base scenario `s` and the path its relative files resolve
    /// against: a file relative to the study's directory, else a built-in name.
    fn base_text(&self, s: &str) -> Result<(String, PathBuf)> {
        let dir = self.path.parent().unwrap_or(Path::new("."));
        let p = dir.join(s);
        if p.is_file() {
            let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
            return Ok((text, p));
        }
        match BUILTIN.iter().find(|(n, _)| *n == s) {
            Some((_, text)) => Ok((
                text.to_string(),
                PathBuf::from(format!("scenarios/{s}.toml")),
            )),
            None => Err(Error::invalid(
                "study",
                format!(
                    "{}: scenario `{s}` is neither a file ({}) nor a built-in scenario",
                    self.path.display(),
                    p.display()
                ),
            )),
        }
    }

    /// The command that runs shard `k` of `n` of cell `i` into `out/cell-I/shard-K`
    /// (with `--runs` when the study's runs were overridden: `runs_flag`).
    pub fn shard_command(
        &self,
        i: usize,
        k: usize,
        n: usize,
        out: &Path,
        runs_flag: bool,
    ) -> String {
        let runs = if runs_flag {
            format!(" --runs {}", self.file.runs)
        } else {
            String::new()
        };
        format!(
            "vtrn sweep {}{runs} --cell {i} --shard {k}/{n} --out {}",
            self.path.display(),
            shard_dir(out, i, k).display()
        )
    }
}

/// Where `--list` puts shard `k` of cell `i` under `out`.
pub fn shard_dir(out: &Path, i: usize, k: usize) -> PathBuf {
    out.join(format!("cell-{i}")).join(format!("shard-{k}"))
}

/// Sets the dotted keys of `set` in `t`, creating tables on the way; a table value is
/// merged into the table there, anything else replaces what was there.
pub fn apply(t: &mut toml::Table, set: &toml::Table) {
    for (k, v) in set {
        let mut parts: Vec<&str> = k.split('.').collect();
        let last = parts.pop().expect("split gives one part");
        let mut at = &mut *t;
        for p in parts {
            let e = at
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !e.is_table() {
                *e = toml::Value::Table(toml::Table::new());
            }
            at = e.as_table_mut().expect("a table");
        }
        match (at.get_mut(last), v) {
            (Some(toml::Value::Table(old)), toml::Value::Table(new)) => apply(old, new),
            _ => {
                at.insert(last.to_string(), v.clone());
            }
        }
    }
}

/// Runs shard `shard` of cell `i` of `study` as `plan` says; the shard carries the cell
/// ([`CellInfo`]) for `vtrn sweep merge`.
pub fn run_cell(
    study: &Study,
    i: usize,
    shard: Shard,
    plan: &Plan,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<ShardData> {
    let scn = study.scenario(i)?;
    let terrain = scn.terrain()?;
    let f = &study.file;
    let mut data = run_shard(&scn, &terrain, f.runs, f.seed, shard, plan, progress)?;
    let stats = terrain.dem.stats();
    data.header.cell = Some(CellInfo {
        study: study.name.clone(),
        study_hash: study.hash.clone(),
        cell: i,
        cells: study.cells(),
        axes: study.axes.iter().map(|a| a.name.clone()).collect(),
        labels: study.labels(i),
        late_from_s: f.late_from_s,
        over_m: f.over_m,
        terrain_std_m: stats.std_m,
        terrain_mean_slope_deg: stats.mean_slope_deg,
    });
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn study(dir: &Path, text: &str) -> Result<Study> {
        std::fs::create_dir_all(dir).unwrap();
        let p = dir.join("s.toml");
        std::fs::write(&p, text).unwrap();
        Study::load(&p)
    }

    #[test]
    fn cells_are_row_major_and_settings_apply_in_order() {
        let dir = std::env::temp_dir().join(format!("vtrn-sweep-{}", std::process::id()));
        let s = study(
            &dir,
            "scenario = \"paper-rough\"\nruns = 3\n[set]\n\"altimeter.bias_m\" = 0.5\n\
             [[axis]]\nkeys = [\"altimeter.sigma_m\", \"filter.noise.altimeter_sigma\"]\n\
             values = [1.0, 2.0]\n[[axis]]\nname = \"g\"\nlevels = [{ name = \"a\" }, \
             { name = \"b\", set = { \"filter.grid\" = { spacing = 7.0 } } }, \
             { name = \"c\", set = { \"altimeter.sigma_m\" = 9.0 } }]\n",
        )
        .unwrap();
        assert_eq!(s.cells(), 6);
        assert_eq!(s.labels(4), ["2.0", "b"]);
        assert_eq!(s.levels_of(5), [1, 2]);
        let c4 = s.scenario(4).unwrap();
        assert_eq!((c4.altimeter.sigma_m, c4.altimeter.bias_m), (2.0, 0.5));
        assert_eq!(c4.filter.grid.spacing, 7.0);
        // A later axis's setting of a key replaces an earlier one's.
        assert_eq!(s.scenario(5).unwrap().altimeter.sigma_m, 9.0);
        assert!(s
            .scenario(6)
            .unwrap_err()
            .to_string()
            .contains("cell 6 of 6"));
        // An unknown scenario key is an error naming the study and the cell.
        let bad = study(
            &dir,
            "scenario = \"paper-rough\"\nruns = 3\n[[axis]]\nkey = \"altimeter.sigma\"\nvalues = [1.0]\n",
        )
        .unwrap();
        let e = bad.scenario(0).unwrap_err().to_string();
        assert!(
            e.contains("s.toml") && e.contains("cell 0") && e.contains("sigma"),
            "{e}"
        );
        let e = study(
            &dir,
            "scenario = \"paper-rough\"\nruns = 3\n[[axis]]\nname = \"x\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("axis 1"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
