//! The command line (SPEC §7), declared with clap's derive API.

use clap::{Args, Parser, Subcommand};
use elocate::compare::Tolerance;
use elocate::sweep::{self, Axis, SeedRange, Shard};
use std::path::PathBuf;

/// Offline UKF reconstruction of small objects and walls from active electrolocation recordings.
#[derive(Debug, Parser)]
#[command(name = "elocate", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the filter on one or more scenarios, each into its own output folder.
    Run(RunArgs),
    /// Write an input CSV with truth columns from a scenario's [simulate] and [truth] blocks.
    Simulate(SimulateArgs),
    /// Fit per-receiver gains and noise levels to a recording without an object and write a
    /// calibrated copy of the scenario.
    Calibrate(CalibrateArgs),
    /// Run many variants of a scenario (parameter grids, seeds, CSVs) and write one row per run.
    Sweep(SweepArgs),
    /// Compare two estimates files row by row on matching t.
    Compare(CompareArgs),
}

/// `elocate run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario TOML files.
    #[arg(required = true, value_name = "SCENARIO")]
    pub scenarios: Vec<PathBuf>,
    /// Input CSV (overrides the scenario's `data`).
    #[arg(long, value_name = "CSV")]
    pub data: Option<PathBuf>,
    /// Output folder (default out/<scenario stem>/; with several scenarios, DIR/<stem>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also run the unscented RTS smoother and write smoothed.csv.
    #[arg(long)]
    pub smooth: bool,
    /// Also fit the static world (object and walls at the first row) through the dead-reckoned
    /// motion by Levenberg–Marquardt, write refined.csv, and report the Cramér–Rao bound.
    #[arg(long)]
    pub refine: bool,
    /// Do not write recording.rrd.
    #[arg(long)]
    pub no_recording: bool,
    /// Also write SVG figures.
    #[arg(long)]
    pub plots: bool,
    /// Override a scenario key by its dotted path, e.g. filter.alpha=0.5 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Parallel jobs for several scenarios (default: all cores).
    #[arg(long, value_name = "N", value_parser = parse_jobs)]
    pub jobs: Option<usize>,
}

/// `elocate simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario TOML with [simulate] and [truth].
    #[arg(value_name = "SCENARIO")]
    pub scenario: PathBuf,
    /// The CSV to write.
    #[arg(long, value_name = "CSV")]
    pub out: PathBuf,
    /// Noise seed (default: the scenario's simulate.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override a scenario key by its dotted path (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// `elocate calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Scenario TOML of the probe (a corner's walls at its filter.initial).
    #[arg(value_name = "SCENARIO")]
    pub scenario: PathBuf,
    /// The recording without an object: free water, or the walls alone.
    #[arg(long, value_name = "NO_OBJECT.csv")]
    pub data: PathBuf,
    /// The calibrated scenario to write.
    #[arg(long, value_name = "CALIBRATED.toml")]
    pub out: PathBuf,
    /// Override a scenario key by its dotted path (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// `elocate sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Scenario TOML.
    #[arg(value_name = "SCENARIO")]
    pub scenario: PathBuf,
    /// Input CSVs, each run with every variant (batch reprocessing).
    #[arg(long, value_name = "CSV", num_args = 1..)]
    pub data: Vec<PathBuf>,
    /// KEY=V1,V2,… or KEY=START:STOP:COUNT (repeatable; the cartesian product is run).
    #[arg(long, value_name = "KEY=VALUES", value_parser = sweep::parse_axis)]
    pub vary: Vec<Axis>,
    /// Seeds A..B (inclusive): simulate a fresh noisy record per seed from [simulate].
    #[arg(long, value_name = "A..B", value_parser = clap::value_parser!(SeedRange))]
    pub seeds: Option<SeedRange>,
    /// The table to write.
    /// Also refine each run's static world and add its columns and the Cramér–Rao bound.
    #[arg(long)]
    pub refine: bool,
    #[arg(long, value_name = "TABLE.csv")]
    pub out: PathBuf,
    /// Parallel jobs (default: all cores).
    #[arg(long, value_name = "N", value_parser = parse_jobs)]
    pub jobs: Option<usize>,
    /// Run only the K-th of N interleaved slices (1-based), e.g. 2/4.
    #[arg(long, value_name = "K/N", value_parser = clap::value_parser!(Shard))]
    pub shard: Option<Shard>,
    /// Fixed overrides applied to every variant (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// `elocate compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The estimates to check.
    #[arg(value_name = "ESTIMATES.csv")]
    pub estimates: PathBuf,
    /// The reference estimates.
    #[arg(value_name = "REFERENCE.csv")]
    pub reference: PathBuf,
    /// Absolute tolerance of a column, e.g. d=1e-4 (repeatable; states default to 1e-9).
    #[arg(long = "tol", value_name = "STATE=ABS", value_parser = clap::value_parser!(Tolerance))]
    pub tolerances: Vec<Tolerance>,
}

/// Parses `--jobs N`, a whole number of at least 1.
fn parse_jobs(arg: &str) -> Result<usize, String> {
    match arg.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err("--jobs must be a whole number of at least 1".into()),
    }
}
