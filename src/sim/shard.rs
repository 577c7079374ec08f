//! Shards of a Monte Carlo: the K-th of N disjoint slices of its run indices.
//!
//! Run i of a Monte Carlo draws everything from [`run_seed`](crate::sim::flight::run_seed)`(seed, i)`
//! and nothing else, so a run gives the same result in whichever shard it is run, and
//! the shards of any split compose into the single-process Monte Carlo: [`run_shard`]
//! runs one and [`crate::report::merge`] writes and merges them. Shard K of N
//! (1 ≤ K ≤ N) holds the runs ⌊(K−1)·R/N⌋ … ⌊K·R/N⌋ − 1 of R runs (empty when N > R and
//! the slice rounds to nothing).

use crate::error::{Error, Result};
use crate::report::merge::{fnv1a_hex, ShardData, ShardHeader, SHARD_FORMAT};
use crate::sim::flight;
use crate::sim::montecarlo::{run_range, Plan};
use crate::sim::scenario::{Scenario, Terrain};
use std::ops::Range;

/// Shard `k` of `n` (1-based), parsed from `K/N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub k: usize,
    pub n: usize,
}

impl Shard {
    /// The whole Monte Carlo as one shard.
    pub const WHOLE: Shard = Shard { k: 1, n: 1 };

    /// Parses `K/N` with 1 ≤ K ≤ N; an error naming `what` (the flag) otherwise.
    pub fn parse(what: &str, s: &str) -> Result<Shard> {
        let bad = || {
            Error::invalid(
                what,
                format!("`{s}`: expected K/N with 1 ≤ K ≤ N (e.g. 3/8)"),
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }

    /// The run indices of this shard among `runs` runs.
    pub fn range(&self, runs: usize) -> Range<usize> {
        let at = |k: usize| ((k as u128 * runs as u128) / self.n as u128) as usize;
        at(self.k - 1)..at(self.k)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// The hash that identifies a resolved scenario in a shard: FNV-1a over the scenario's
/// parameters (as JSON) and its terrain's heights and geometry, so shards of one study
/// run on machines with the DEM at different paths still agree.
pub fn scenario_hash(scn: &Scenario, terrain: &Terrain) -> String {
    let mut b = serde_json::to_vec(scn).expect("plain data serialises");
    let dem = &terrain.dem;
    b.extend(dem.heights().iter().flat_map(|h| h.to_le_bytes()));
    let (g0, g1, g2, g3) = dem.native_geometry();
    for v in [g0, g1, g2, g3, terrain.center[0], terrain.center[1]] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    fnv1a_hex(&b)
}

/// The running executable's FNV-1a hash (`unknown` when it cannot be read): shards
/// from different builds are not merged, since their arithmetic may differ.
pub fn build_hash() -> String {
    static HASH: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    HASH.get_or_init(|| {
        std::env::current_exe()
            .and_then(std::fs::read)
            .map(|b| fnv1a_hex(&b))
            .unwrap_or_else(|_| "unknown".into())
    })
    .clone()
}

/// Runs `shard` of a Monte Carlo of `runs` runs of `scn` (over its `terrain`, already
/// built) with `seed` as `plan` says; `progress` is called after each finished run with
/// the number done in the shard.
pub fn run_shard(
    scn: &Scenario,
    terrain: &Terrain,
    runs: usize,
    seed: u64,
    shard: Shard,
    plan: &Plan,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<ShardData> {
    let (times, _) = flight::truth_track(scn, terrain)?;
    let range = shard.range(runs);
    let (kind, results) = run_range(scn, terrain, range.clone(), seed, plan, progress)?;
    Ok(ShardData {
        header: ShardHeader {
            format: SHARD_FORMAT.into(),
            scenario: scn.name.clone(),
            scenario_hash: scenario_hash(scn, terrain),
            seed,
            runs,
            shard: shard.to_string(),
            first: range.start,
            end: range.end,
            backend: format!("{kind:?}").to_lowercase(),
            version: env!("CARGO_PKG_VERSION").into(),
            build: build_hash(),
            steps: times.len(),
            data_bytes: 0,
            data_hash: String::new(),
            cell: None,
        },
        times,
        results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_tile_the_runs() {
        for runs in [0, 1, 5, 7, 100, 1001] {
            for n in [1, 2, 3, 7, 16] {
                let mut next = 0;
                for k in 1..=n {
                    let r = Shard { k, n }.range(runs);
                    assert_eq!(r.start, next, "runs {runs} shard {k}/{n}");
                    assert!(r.len() <= runs.div_ceil(n));
                    next = r.end;
                }
                assert_eq!(next, runs);
            }
        }
    }

    #[test]
    fn parses_k_of_n() {
        assert_eq!(
            Shard::parse("--shard", "3/8").unwrap(),
            Shard { k: 3, n: 8 }
        );
        for bad in ["0/4", "5/4", "3", "a/b", "1/0", ""] {
            let e = Shard::parse("--shard", bad).unwrap_err().to_string();
            assert!(e.contains("--shard") && e.contains("K/N"), "{bad}: {e}");
        }
    }
}
