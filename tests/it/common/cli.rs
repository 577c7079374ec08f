//! Runs the `vtrn` binary the tests were built with, as a user would from a shell.

use super::paths::{s, vtrn_bin};
use std::path::Path;
use std::process::{Command, Output};

/// Runs `vtrn` with `args` in the test's working directory and returns what it did.
pub fn vtrn(args: &[&str]) -> Output {
    Command::new(vtrn_bin())
        .args(args)
        .output()
        .expect("run the vtrn binary")
}

/// Runs `vtrn` with `args` in the working directory `dir` (relative paths in `args`
/// resolve there).
pub fn vtrn_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(vtrn_bin())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run the vtrn binary")
}

/// Runs `vtrn replay --backend <backend> --dem <dem> --log <log> --config <cfg> --out
/// <out>`.
pub fn vtrn_replay(backend: &str, dem: &Path, log: &Path, cfg: &Path, out: &Path) -> Output {
    vtrn(&[
        "replay",
        "--backend",
        backend,
        "--dem",
        s(dem),
        "--log",
        s(log),
        "--config",
        s(cfg),
        "--out",
        s(out),
    ])
}

/// What a run wrote on stderr, as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
