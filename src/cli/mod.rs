//! The `vtrn` command line: one module per subcommand. `main.rs` only calls [`main`].
//!
//! Raw arguments are parsed by clap, validated and resolved into library calls; errors
//! come back as [`crate::Error`] and are printed as one line, `error: …`, with exit
//! code 1 (2 for usage errors, from clap).

pub mod bench;
pub mod devices;
pub mod help;
pub mod homography;
pub mod montecarlo;
pub mod nav;
pub mod nav_mavlink;
pub mod nav_online;
pub mod progress;
pub mod replay;
pub mod run;
pub mod simulate;
pub mod sweep;
pub mod terrain;
pub mod vo;

use crate::pmf::backend::{self, Backend, BackendKind};
use clap::{Parser, Subcommand};
pub use help::parse_count;
use std::process::ExitCode;

/// Vision-based terrain-referenced navigation for UAVs without GPS.
///
/// vtrn fuses homography visual odometry from a downward camera, a radar altimeter
/// and a stored elevation map (DTED, SRTM HGT, GeoTIFF, Esri ASCII) in a grid
/// point-mass filter that runs on the GPU (wgpu) or the CPU.
#[derive(Debug, Parser)]
#[command(name = "vtrn", version, about, long_about = None, propagate_version = true, after_help = help::AFTER_HELP)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect, sample, generate and render elevation models.
    #[command(subcommand)]
    Terrain(terrain::TerrainCommand),
    /// Time one filter step on an N×N grid (CPU or GPU).
    ///
    /// On the CPU backend each stage is printed beside this machine's memory bound: a
    /// STREAM-like probe (copy, scale and read over arrays of max(4 × last-level cache,
    /// 64 MiB), the cache size from /sys, on the step's threads, best of 5) measures the
    /// bandwidth in the same run, and each stage's bytes are the reads plus writes of the
    /// density and scratch buffers per pass (update 16 B per cell, separable predict 24,
    /// estimate 8; src/bench/bound.rs); the ratio is the time over the bound. Grids whose
    /// buffers fit in the cache can beat the DRAM bound (ratio < 1). `--scenario` times the
    /// step as that scenario's Monte Carlo runs it.
    Bench(bench::BenchArgs),
    /// Run the point-mass filter over a recorded sensor log.
    Replay(replay::ReplayArgs),
    /// Fly one simulated flight (default: the built-in paper-rough scenario).
    Run(run::RunArgs),
    /// Write the sensor log of one simulated flight (replayable with `vtrn replay`).
    Simulate(simulate::SimulateArgs),
    /// Many seeded flights in parallel: RMS, CEP, R95, divergence, NEES, PCRB, plots.
    Montecarlo(montecarlo::MonteCarloCli),
    /// Parameter sweeps: a study file's cells (a Monte Carlo each), listed, run whole or
    /// in shards on any machine, and merged into one table and plots.
    Sweep(sweep::SweepCli),
    /// Estimate and decompose homographies of point correspondences (JSON in, JSON out).
    #[command(long_about = homography::LONG_HELP)]
    Homography(homography::HomographyArgs),
    /// List the GPU adapters (name, backend, type, driver, key limits).
    Devices(devices::DevicesArgs),
    /// Visual odometry over a directory of camera frames (camera file, optional poses).
    #[command(long_about = vo::LONG_HELP)]
    Vo(vo::VoArgs),
    /// Navigate from camera frames, telemetry (altimeter, altitude, attitude) and a DEM:
    /// one navigator, positions out.
    #[command(long_about = nav::LONG_HELP)]
    Nav(Box<nav::NavArgs>),
}

/// `--backend` and `--adapter`, shared by every command that runs the filter.
#[derive(Debug, Clone, clap::Args)]
pub struct BackendArgs {
    /// Compute backend of the filter. `auto` takes a hardware GPU when one exists and
    /// otherwise the CPU, with one warning line after the command's output; `gpu`
    /// fails with an error when there is no adapter.
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: Option<BackendChoice>,
    /// GPU adapter to use: its index as `vtrn devices` lists it (identical GPUs share a
    /// name), or a case-insensitive substring of its name. Several Monte Carlo jobs
    /// share the one device. A wait for the GPU longer than `VTRN_GPU_TIMEOUT_S`
    /// seconds (default 120) is an error naming a hung or lost device.
    #[arg(long)]
    pub adapter: Option<String>,
}

impl BackendArgs {
    /// The backend asked for, or the command's `default`.
    pub fn kind(&self, default: BackendKind) -> BackendKind {
        self.backend.map_or(default, BackendKind::from)
    }

    /// The backend asked for, or `auto`.
    pub fn kind_or_auto(&self) -> BackendKind {
        self.kind(BackendKind::Auto)
    }

    /// Builds the backend asked for (or the command's `default`), with the warning of an
    /// `auto` that fell back to the CPU ([`backend::select()`]) [`defer`]red.
    pub fn select_backend(&self, default: BackendKind) -> crate::Result<Box<dyn Backend>> {
        let chosen = backend::select(self.kind(default), self.adapter.as_deref())?;
        defer(chosen.warning.as_slice());
        Ok(chosen.backend)
    }

    /// What the backend asked for (or `auto`) comes to here, with the warning of an
    /// `auto` that falls back to the CPU ([`backend::resolve`]) [`defer`]red: for
    /// commands that build their backends later, one per run.
    pub fn resolve_backend(&self) -> crate::Result<BackendKind> {
        let resolved = backend::resolve(self.kind_or_auto(), self.adapter.as_deref())?;
        defer(resolved.warning.as_slice());
        Ok(resolved.kind)
    }
}

/// The values of `--backend`: [`BackendKind`] as the command line spells and explains
/// it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// A hardware GPU adapter when one exists, else the CPU with one warning line (a
    /// software adapter such as lavapipe is slower than the CPU backend).
    Auto,
    /// The f64 CPU reference backend.
    Cpu,
    /// The wgpu backend; an error when no adapter exists.
    Gpu,
}

impl From<BackendChoice> for BackendKind {
    fn from(c: BackendChoice) -> BackendKind {
        match c {
            BackendChoice::Auto => BackendKind::Auto,
            BackendChoice::Cpu => BackendKind::Cpu,
            BackendChoice::Gpu => BackendKind::Gpu,
        }
    }
}

pub use progress::say;

/// Prints each warning as one `warning: …` line on stderr.
pub fn warn_all(warnings: &[String]) {
    for w in warnings {
        eprintln!("warning: {w}");
    }
}

/// Warnings held back until the command has succeeded (see [`defer`]).
static DEFERRED: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());

/// Holds `warnings` back, to be printed after the command's output when it succeeds
/// and dropped when it fails: a warning that only matters for a result (`auto` took
/// the CPU backend) must not turn a one-line error into two lines.
pub fn defer(warnings: &[String]) {
    DEFERRED
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .extend_from_slice(warnings);
}

/// Parses the process arguments, runs the command and maps the result to an exit code:
/// 0 on success, 1 on an error (printed as one line), 2 on a usage error (from clap).
/// A closed pipe on stdout (`vtrn terrain sample … | head -1`) ends the process quietly,
/// as it does any Unix filter, rather than with a panic.
pub fn main() -> ExitCode {
    quiet_on_closed_pipe();
    crate::pmf::backend::gpu::adapters::private_runtime_dir();
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => {
            let deferred = std::mem::take(&mut *DEFERRED.lock().unwrap_or_else(|e| e.into_inner()));
            warn_all(&deferred);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// Runs a parsed command.
pub fn dispatch(cli: Cli) -> crate::Result<()> {
    match cli.command {
        Command::Terrain(c) => terrain::execute(c),
        Command::Bench(a) => bench::execute(a),
        Command::Replay(a) => replay::execute(a),
        Command::Run(a) => run::execute(a),
        Command::Simulate(a) => simulate::execute(a),
        Command::Montecarlo(a) => montecarlo::execute_cli(a),
        Command::Sweep(a) => sweep::execute(a),
        Command::Homography(a) => homography::execute(a),
        Command::Devices(a) => devices::execute(a),
        Command::Vo(a) => vo::execute(a),
        Command::Nav(a) if a.online.follow => nav_online::execute(*a),
        Command::Nav(a) => nav::execute(*a),
    }
}

/// The error and its sources on one line, separated by `: `.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(inner) = src {
        let t = inner.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        src = inner.source();
    }
    s
}

/// Restores the default action of SIGPIPE (Rust ignores it, so a write to a closed pipe
/// would become a panic in `println!`): the process ends silently when the reader of its
/// stdout goes away.
fn quiet_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: called once at start-up, before any other thread exists; `signal` with
    // SIG_DFL installs no handler code.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
