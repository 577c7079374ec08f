//! Monte Carlo shards on disk and their exact merge.
//!
//! A shard ([`crate::sim::shard`]) is the runs `first..end` of a Monte Carlo of `runs`
//! runs. Its directory holds two files:
//!
//! - `runs.bin`: the step times (s), then per run in index order its per-step east/north
//!   errors of the TRN, vision only and pure INS (m), its per-step PCRB radii for the
//!   filter's model and with the sensors' own noise (m), its final NEES, VO failures and
//!   flagged steps; every number little-endian, f64 (counts u64). Whole per-run values
//!   are stored, not partial sums, so that the merge computes every statistic from the
//!   same ordered values a single process would: the merged outputs equal it byte for
//!   byte whatever the number of shards (floating-point sums depend on their order).
//!   Run timings ([`RunProfile`]) are not stored.
//! - `shard.json` ([`ShardHeader`]): what ran (scenario name, a hash of the resolved
//!   scenario and its terrain, seed, backend, vtrn version and a hash of the executable),
//!   which runs, and the length and FNV-1a hash of `runs.bin`.
//!
//! [`write_shard`] builds the directory under a hidden temporary name beside it and
//! renames it into place last, so a shard killed half-way leaves no directory a merge
//! accepts; [`read_shard`] refuses a `runs.bin` whose length or hash differ from the
//! header's. [`merge`] refuses shards of different studies or builds and index ranges
//! that overlap or leave runs out, naming the shard.

use crate::error::{Error, FormatKind, Location, Result};
use crate::report::montecarlo::{summarize, write_outputs, Curves, RunProfile, RunResult, Summary};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `format` of a [`ShardHeader`] this version writes and reads.
pub const SHARD_FORMAT: &str = "vtrn-montecarlo-shard/1";
/// The files of a shard directory.
pub const SHARD_FILES: [&str; 2] = ["shard.json", "runs.bin"];

/// `shard.json`: what a shard ran and how to check its data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardHeader {
    /// [`SHARD_FORMAT`].
    pub format: String,
    /// The scenario's name (titles the merged plots).
    pub scenario: String,
    /// FNV-1a hash (hex) of the resolved scenario and its terrain's heights.
    pub scenario_hash: String,
    /// The Monte Carlo seed.
    pub seed: u64,
    /// Runs of the whole Monte Carlo.
    pub runs: usize,
    /// `K/N`: the shard's place in its split (informative; the merge checks indices).
    pub shard: String,
    /// First run index of the shard.
    pub first: usize,
    /// One past its last run index.
    pub end: usize,
    /// The backend the runs were filtered on (`cpu`, `gpu`).
    pub backend: String,
    /// The vtrn version.
    pub version: String,
    /// FNV-1a hash (hex) of the executable that ran the shard.
    pub build: String,
    /// Steps per run.
    pub steps: usize,
    /// Length of `runs.bin` (bytes).
    pub data_bytes: usize,
    /// FNV-1a hash (hex) of `runs.bin`.
    pub data_hash: String,
    /// The sweep cell the shard belongs to (`vtrn sweep`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell: Option<CellInfo>,
}

/// A sweep cell's place in its study and what its table row needs besides the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellInfo {
    /// The study's name and the FNV-1a hash (hex) of its parsed file.
    pub study: String,
    pub study_hash: String,
    /// The cell's index and the study's cell count.
    pub cell: usize,
    pub cells: usize,
    /// The axes' names and this cell's level on each.
    pub axes: Vec<String>,
    pub labels: Vec<String>,
    /// The study's `late_from_s` and `over_m`.
    pub late_from_s: Option<f64>,
    pub over_m: Option<f64>,
    /// The cell's terrain: height standard deviation (m) and mean slope (°).
    pub terrain_std_m: f64,
    pub terrain_mean_slope_deg: f64,
}

/// A shard: its header, the step times and the runs' results in index order.
#[derive(Debug, Clone)]
pub struct ShardData {
    pub header: ShardHeader,
    pub times: Vec<f64>,
    pub results: Vec<RunResult>,
}

/// 64-bit FNV-1a hash of `bytes` (an identity check, not a cryptographic one), as
/// 16 hex digits.
pub fn fnv1a_hex(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// `runs.bin` of `times` and `results` (see the module docs); an error when a run's
/// series are not one value per step.
pub fn encode_runs(times: &[f64], results: &[RunResult]) -> Result<Vec<u8>> {
    let steps = times.len();
    let mut b = Vec::with_capacity(8 * (steps + results.len() * (8 * steps + 3)));
    let mut put = |v: f64| b.extend_from_slice(&v.to_le_bytes());
    times.iter().for_each(|&t| put(t));
    for (i, r) in results.iter().enumerate() {
        let lens = [r.trn.len(), r.vision_only.len(), r.ins.len()];
        if lens
            .iter()
            .chain(&[r.pcrb.len(), r.pcrb_sensor.len()])
            .any(|&n| n != steps)
        {
            return Err(Error::invalid(
                "shard",
                format!("run {i} of the shard does not have one value per step ({steps})"),
            ));
        }
        for track in [&r.trn, &r.vision_only, &r.ins] {
            track.iter().flatten().for_each(|&v| put(v));
        }
        r.pcrb.iter().chain(&r.pcrb_sensor).for_each(|&v| put(v));
        put(r.final_nees);
        put(f64::from_bits(r.vo_failures as u64));
        put(f64::from_bits(r.flagged_steps as u64));
    }
    Ok(b)
}

/// Reads little-endian 8-byte values from `runs.bin`, erring with the byte offset.
struct Cursor<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn word(&mut self) -> Result<[u8; 8]> {
        let w = self.bytes.get(self.at..self.at + 8).ok_or_else(|| {
            Error::format(
                self.path,
                Location::Byte(self.at as u64),
                FormatKind::Truncated,
                "runs.bin ends inside a value",
            )
        })?;
        self.at += 8;
        Ok(w.try_into().expect("8 bytes"))
    }
    fn f64s(&mut self, n: usize) -> Result<Vec<f64>> {
        (0..n)
            .map(|_| self.word().map(f64::from_le_bytes))
            .collect()
    }
    fn pairs(&mut self, n: usize) -> Result<Vec<[f64; 2]>> {
        let v = self.f64s(2 * n)?;
        Ok(v.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
    }
    fn count(&mut self) -> Result<usize> {
        Ok(u64::from_le_bytes(self.word()?) as usize)
    }
}

/// Decodes `runs.bin` (`path` names it in errors) of `runs` runs of `steps` steps.
pub fn decode_runs(
    path: &Path,
    bytes: &[u8],
    steps: usize,
    runs: usize,
) -> Result<(Vec<f64>, Vec<RunResult>)> {
    let mut c = Cursor { path, bytes, at: 0 };
    let times = c.f64s(steps)?;
    let mut results = Vec::with_capacity(runs);
    for _ in 0..runs {
        results.push(RunResult {
            trn: c.pairs(steps)?,
            vision_only: c.pairs(steps)?,
            ins: c.pairs(steps)?,
            pcrb: c.f64s(steps)?,
            pcrb_sensor: c.f64s(steps)?,
            final_nees: f64::from_le_bytes(c.word()?),
            vo_failures: c.count()?,
            flagged_steps: c.count()?,
            profile: RunProfile::default(),
        });
    }
    if c.at != bytes.len() {
        return Err(Error::format(
            path,
            Location::Byte(c.at as u64),
            FormatKind::WrongSize,
            format!("{} bytes after the last run", bytes.len() - c.at),
        ));
    }
    Ok((times, results))
}

/// Writes `data` (whose header's `data_bytes` and `data_hash` it fills in) as the shard
/// directory `dir`, atomically: the files go into a hidden directory beside `dir`,
/// which is renamed to `dir` last. An existing `dir` is replaced only when it holds
/// nothing but shard files; anything else there is an error and is left alone.
pub fn write_shard(dir: &Path, data: &ShardData) -> Result<()> {
    let bin = encode_runs(&data.times, &data.results)?;
    let header = ShardHeader {
        data_bytes: bin.len(),
        data_hash: fnv1a_hex(&bin),
        ..data.header.clone()
    };
    let json = serde_json::to_string_pretty(&header).expect("plain data serialises") + "\n";
    let name = dir
        .file_name()
        .ok_or_else(|| Error::invalid("--out", format!("{}: no directory name", dir.display())))?;
    let parent = dir.parent().filter(|p| !p.as_os_str().is_empty());
    let parent = parent.unwrap_or(Path::new("."));
    crate::fsio::create_dir(parent)?;
    let tmp = parent.join(format!(
        ".{}.partial-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&tmp);
    let io = |p: &Path, e: std::io::Error| Error::io(p, e);
    std::fs::create_dir(&tmp).map_err(|e| io(&tmp, e))?;
    let result = (|| {
        crate::fsio::write_atomic(&tmp.join("runs.bin"), &bin)?;
        crate::fsio::write_atomic(&tmp.join("shard.json"), json.as_bytes())?;
        clear_old_shard(dir)?;
        std::fs::rename(&tmp, dir).map_err(|e| io(dir, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result
}

/// Removes `dir` when it exists and holds only [`SHARD_FILES`] (a shard being rerun);
/// an error naming it when it holds anything else.
fn clear_old_shard(dir: &Path) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let foreign = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok())
        .find(|e| !SHARD_FILES.iter().any(|f| e.file_name() == *f));
    if let Some(e) = foreign {
        return Err(Error::invalid(
            "--out",
            format!(
                "{} exists and is not a shard directory (it holds {}); choose another --out",
                dir.display(),
                e.file_name().to_string_lossy()
            ),
        ));
    }
    std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Reads the shard directory `dir`, checking its format and that `runs.bin` has the
/// header's length and hash.
pub fn read_shard(dir: &Path) -> Result<ShardData> {
    let hp = dir.join("shard.json");
    let text = std::fs::read_to_string(&hp).map_err(|e| Error::io(&hp, e))?;
    let header: ShardHeader = serde_json::from_str(&text).map_err(|e| {
        Error::format(
            &hp,
            Location::Line(e.line()),
            FormatKind::Header,
            e.to_string(),
        )
    })?;
    let bad = |kind, msg: String| Err(Error::format(&hp, Location::Whole, kind, msg));
    if header.format != SHARD_FORMAT {
        return bad(
            FormatKind::Unsupported,
            format!("format `{}`, expected `{SHARD_FORMAT}`", header.format),
        );
    }
    if header.first > header.end || header.end > header.runs {
        return bad(
            FormatKind::BadValue,
            format!(
                "runs {}..{} are not within the {} runs",
                header.first, header.end, header.runs
            ),
        );
    }
    let bp = dir.join("runs.bin");
    let bytes = crate::fsio::read_bytes(&bp)?;
    if bytes.len() != header.data_bytes || fnv1a_hex(&bytes) != header.data_hash {
        return Err(Error::format(
            &bp,
            Location::Whole,
            FormatKind::Checksum,
            format!(
                "{} bytes with hash {}, but shard.json says {} bytes with hash {}",
                bytes.len(),
                fnv1a_hex(&bytes),
                header.data_bytes,
                header.data_hash
            ),
        ));
    }
    let (times, results) = decode_runs(&bp, &bytes, header.steps, header.end - header.first)?;
    Ok(ShardData {
        header,
        times,
        results,
    })
}

/// A merged Monte Carlo: the first shard's header (the study and build they share),
/// the step times and every run's result in index order.
#[derive(Debug, Clone)]
pub struct Merged {
    pub header: ShardHeader,
    pub times: Vec<f64>,
    pub results: Vec<RunResult>,
}

/// Merges shards (each with the directory that names it in errors), in any order.
/// Refuses shards whose scenario, seed, run count, backend, version or build differ
/// from the first one's, and index ranges that overlap or leave runs out.
pub fn merge(mut shards: Vec<(PathBuf, ShardData)>) -> Result<Merged> {
    let Some((first_dir, first)) = shards.first() else {
        return Err(Error::invalid("merge", "no shard directories given"));
    };
    let (first_dir, h0, times) = (first_dir.clone(), first.header.clone(), first.times.clone());
    let h0 = &h0;
    for (dir, s) in &shards {
        let h = &s.header;
        let fields = [
            ("scenario", &h.scenario_hash, &h0.scenario_hash),
            ("backend", &h.backend, &h0.backend),
            ("vtrn version", &h.version, &h0.version),
            ("build (executable)", &h.build, &h0.build),
        ];
        let differs = fields
            .iter()
            .find(|(_, a, b)| a != b)
            .map(|(what, a, b)| format!("{what} {a}, where {} has {b}", first_dir.display()));
        let cell = |h: &ShardHeader| h.cell.as_ref().map(|c| (c.study_hash.clone(), c.cell));
        let differs = differs.or_else(|| {
            (cell(h) != cell(h0)).then(|| {
                format!(
                    "(study, cell) {:?}, where {} has {:?}",
                    cell(h),
                    first_dir.display(),
                    cell(h0)
                )
            })
        });
        let differs = differs.or_else(|| {
            let (a, b) = ((h.seed, h.runs, h.steps), (h0.seed, h0.runs, h0.steps));
            (a != b).then(|| {
                format!(
                    "(seed, runs, steps) {a:?}, where {} has {b:?}",
                    first_dir.display()
                )
            })
        });
        if let Some(d) = differs {
            return Err(Error::invalid(
                "merge",
                format!("shard {} is of another study: {d}", dir.display()),
            ));
        }
    }
    shards.sort_by_key(|(_, s)| (s.header.first, s.header.end));
    let mut next = 0;
    let mut results = Vec::with_capacity(h0.runs);
    for (dir, s) in shards {
        let (a, b) = (s.header.first, s.header.end);
        if a != next {
            let what = if a < next { "overlap" } else { "leave out" };
            return Err(Error::invalid(
                "merge",
                format!(
                    "shard {} has runs {a}..{b}: the shards {what} runs {}..{}",
                    dir.display(),
                    a.min(next),
                    a.max(next)
                ),
            ));
        }
        next = b;
        results.extend(s.results);
    }
    if next != h0.runs {
        return Err(Error::invalid(
            "merge",
            format!("runs {next}..{} are in none of the shards", h0.runs),
        ));
    }
    Ok(Merged {
        header: h0.clone(),
        times,
        results,
    })
}

/// Reads and [`merge`]s the shard directories `dirs`.
pub fn merge_dirs(dirs: &[PathBuf]) -> Result<Merged> {
    let shards = dirs
        .iter()
        .map(|d| read_shard(d).map(|s| (d.clone(), s)))
        .collect::<Result<Vec<_>>>()?;
    merge(shards)
}

impl Merged {
    /// The summary and RMS curves of the merged runs, as [`summarize`] gives them for
    /// the single-process Monte Carlo.
    pub fn summarize(&self) -> (Summary, Curves) {
        let h = &self.header;
        summarize(&h.scenario, h.seed, &h.backend, &self.times, &self.results)
    }

    /// Writes the Monte Carlo's outputs ([`OUTPUT_FILES`](crate::report::montecarlo::OUTPUT_FILES))
    /// into the existing directory `out` and returns the summary.
    pub fn write_outputs(&self, out: &Path) -> Result<Summary> {
        let (summary, curves) = self.summarize();
        write_outputs(out, &self.header.scenario, &summary, &curves, &self.results)?;
        Ok(summary)
    }
}
