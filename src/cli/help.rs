//! What several commands' arguments share: the top-level help's notes on default
//! outputs and data paths, and a value parser for counts.

/// What every command shares: where outputs go by default, and where `data:` files are.
pub const AFTER_HELP: &str =
    "Outputs: every command that writes has a default --out under out/<command>/ \
(run: out/run, montecarlo: out/montecarlo, simulate: out/simulate/log.csv, replay: \
out/replay/est.csv, vo: out/vo/vo.csv, nav: out/nav/est.csv, homography: \
out/homography/result.json, terrain generate: out/terrain/terrain.tif, terrain render: \
out/terrain/map.png).\n\
Data: a scenario's `file = \"data:NAME\"` is looked up in $VTRN_DATA_DIR when it is set \
(and not empty), else in ../shared/data beside the working directory, then beside the \
repository the scenario file is in. Other paths on the command line are plain paths.";

/// Parses a count of at least 1 (`--runs`), with a message that says so for anything
/// else, a negative number included (clap would read `-1` as an option).
pub fn parse_count(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("`{s}`: expected a whole number, at least 1")),
    }
}
