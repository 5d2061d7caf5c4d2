//! The commands behind the command line: each turns parsed arguments into library calls and
//! prints what a user needs to see. Errors go back to `main` with their exit code.

use crate::cli::{CalibrateArgs, Command, CompareArgs, RunArgs, SimulateArgs, SweepArgs};
use anyhow::Result;
use elocate::error::{Error, InputError, Location};
use elocate::output::{StagedFiles, experiment_csv};
use elocate::pipeline::{RunReport, RunRequest, execute_run};
use elocate::scenario::Scenario;
use elocate::{compare, sweep};

/// Runs a command; the exit code is 0 on success.
pub fn dispatch(cli: crate::cli::Cli) -> Result<i32, Error> {
    match cli.command {
        Command::Run(args) => run(args),
        Command::Simulate(args) => simulate(args),
        Command::Calibrate(args) => calibrate(args),
        Command::Sweep(args) => sweep(args),
        Command::Compare(args) => compare(args),
    }
}

/// A pool of `jobs` worker threads (at least 1, as the command line ensures), or one per core.
fn thread_pool(jobs: Option<usize>) -> Result<rayon::ThreadPool, Error> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()
        .map_err(|e| Error::CheckFailed(format!("cannot start worker threads: {e}")))
}

fn report(report: &RunReport) {
    let s = &report.summary;
    let names = &s.names;
    let state: Vec<String> = names
        .iter()
        .zip(&s.final_state)
        .zip(&s.final_sd)
        .map(|((n, v), sd)| format!("{n} = {v:.5} ± {sd:.5}"))
        .collect();
    println!(
        "{}: {} rows in {:.3} s → {}",
        report.scenario.path.display(),
        s.steps,
        s.runtime_s,
        report.out_dir.display()
    );
    println!("  final {}", state.join(", "));
    if let Some(truth) = &s.truth {
        println!(
            "  position error: final {:.2} mm, mean {:.2} mm",
            truth.position_error_final * 1e3,
            truth.position_error_mean * 1e3
        );
    }
    if let Some(ratio) = s.a_over_side {
        println!("  a/side = {ratio:.4}");
    }
    for (label, summary) in [
        ("smoothed", &report.smoothed_summary),
        ("refined", &report.refined_summary),
    ] {
        if let Some(truth) = summary.as_ref().and_then(|s| s.truth.as_ref()) {
            println!(
                "  {label} position error: final {:.3} mm, mean {:.3} mm",
                truth.position_error_final * 1e3,
                truth.position_error_mean * 1e3
            );
        }
    }
    if let Some(bound) = report.crlb_position {
        println!(
            "  Cramér–Rao bound on the final centre: {:.4} mm",
            bound * 1e3
        );
    }
    if report.hypotheses > 0 {
        println!(
            "  bank: {} hypotheses, {}",
            report.hypotheses,
            if report.ambiguous {
                "AMBIGUOUS (see the warning)"
            } else {
                "the best is clear"
            }
        );
    }
    println!(
        "  NIS mean {:.3}, projections {}, rows without currents {}, partial rows {}, missing cells {}",
        s.nis_mean,
        s.projections,
        report.missing.rows,
        report.missing.partial_rows,
        report.missing.cells
    );
    if report.repairs > 0 {
        eprintln!(
            "warning: {}: the covariance was repaired {} times",
            report.scenario.path.display(),
            report.repairs
        );
    }
    for warning in &report.warnings {
        eprintln!("warning: {}: {warning}", report.scenario.path.display());
    }
    if !report.ignored_columns.is_empty() {
        eprintln!(
            "note: ignored columns: {}",
            report.ignored_columns.join(", ")
        );
    }
}

fn run(args: RunArgs) -> Result<i32, Error> {
    let several = args.scenarios.len() > 1;
    let requests: Vec<RunRequest> = args
        .scenarios
        .iter()
        .map(|scenario| RunRequest {
            scenario: scenario.clone(),
            data: args.data.clone(),
            out: args.out.as_ref().map(|out| {
                if several {
                    out.join(elocate::scenario::stem_of(scenario))
                } else {
                    out.clone()
                }
            }),
            overrides: args.overrides.clone(),
            smooth: args.smooth,
            refine: args.refine,
            recording: !args.no_recording,
            plots: args.plots,
            progress: std::io::IsTerminal::is_terminal(&std::io::stderr()),
            in_memory_rows: None,
        })
        .collect();
    reject_shared_outputs(&requests)?;
    let results: Vec<Result<RunReport, Error>> = if several {
        let pool = thread_pool(args.jobs)?;
        pool.install(|| {
            use rayon::prelude::*;
            requests.par_iter().map(execute_run).collect()
        })
    } else {
        requests.iter().map(execute_run).collect()
    };
    let mut worst = 0;
    for result in results {
        match result {
            Ok(r) => report(&r),
            Err(e) if !several => return Err(e),
            Err(e) => {
                eprintln!("error: {e}");
                worst = worst.max(e.exit_code());
            }
        }
    }
    Ok(worst)
}

/// The output folder of a request as an absolute, lexically normalised path.
fn output_folder(request: &RunRequest) -> std::path::PathBuf {
    let folder = request
        .out
        .clone()
        .unwrap_or_else(|| elocate::pipeline::default_out_dir(&request.scenario));
    let absolute = std::env::current_dir().map_or(folder.clone(), |cwd| cwd.join(&folder));
    let mut normal = std::path::PathBuf::new();
    for part in absolute.components() {
        match part {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                normal.pop();
            }
            other => normal.push(other),
        }
    }
    normal
}

/// Refuses, before anything runs, a set of runs two of which would write into one folder.
fn reject_shared_outputs(requests: &[RunRequest]) -> Result<(), Error> {
    for (j, b) in requests.iter().enumerate() {
        for a in &requests[..j] {
            let folder = output_folder(a);
            if folder == output_folder(b) {
                let how = if a.scenario == b.scenario {
                    "name each scenario once".to_string()
                } else {
                    "run them one at a time with their own --out, or rename one of the files so that their stems differ".to_string()
                };
                return Err(InputError::at(
                    Location::Argument(b.scenario.display().to_string()),
                    format!(
                        "{} and {} would both write into {}: {how}",
                        a.scenario.display(),
                        b.scenario.display(),
                        folder.display()
                    ),
                )
                .into());
            }
        }
    }
    Ok(())
}

fn simulate(args: SimulateArgs) -> Result<i32, Error> {
    let scenario = Scenario::load(&args.scenario, &args.overrides)?;
    let experiment = elocate::simulate::simulate(&scenario, args.seed)?;
    let mut staged = StagedFiles::new();
    staged.write(
        &args.out,
        experiment_csv(&experiment, scenario.state_names()).as_bytes(),
    )?;
    staged.commit()?;
    println!(
        "{}: {} rows → {}",
        args.scenario.display(),
        experiment.rows(),
        args.out.display()
    );
    Ok(0)
}

fn calibrate(args: CalibrateArgs) -> Result<i32, Error> {
    let scenario = Scenario::load(&args.scenario, &args.overrides)?;
    let experiment = elocate::experiment::read_experiment(&args.data, scenario.receivers(), &[])?;
    let calibration = elocate::calibrate::calibrate(&scenario, &experiment)?;
    let text = std::fs::read_to_string(&args.scenario).map_err(|source| InputError::Read {
        path: args.scenario.clone(),
        source,
    })?;
    let calibrated = elocate::calibrate::calibrated_scenario(&scenario, &text, &calibration)?;
    // The written file must be a valid scenario of its own.
    Scenario::parse(&args.out, calibrated.clone(), &[])?;
    let mut staged = StagedFiles::new();
    staged.write(&args.out, calibrated.as_bytes())?;
    staged.commit()?;
    println!(
        "{}: {} rows without an object → {}",
        args.data.display(),
        calibration.rows,
        args.out.display()
    );
    for a in 0..calibration.gains.len() {
        println!(
            "  i{}: gain {:.6} ± {:.6}, noise σ {:.4e} A, residual variance / white {:.3}",
            a + 1,
            calibration.gains[a],
            calibration.gain_se[a],
            calibration.noise_sd[a],
            calibration.structure[a]
        );
    }
    Ok(0)
}

fn sweep(args: SweepArgs) -> Result<i32, Error> {
    let mut plan = sweep::SweepPlan::new(
        &args.scenario,
        &args.vary,
        args.seeds,
        &args.data,
        &args.overrides,
        args.shard,
    )?;
    plan.refine = args.refine;
    let pool = thread_pool(args.jobs)?;
    let table = pool
        .install(|| sweep::execute(&plan, std::io::IsTerminal::is_terminal(&std::io::stderr())));
    let mut staged = StagedFiles::new();
    staged.write(&args.out, table.to_csv()?.as_bytes())?;
    staged.commit()?;
    let failed = table.failures();
    println!(
        "{}: {} runs ({} failed) → {}",
        args.scenario.display(),
        table.rows.len(),
        failed,
        args.out.display()
    );
    if failed > 0 {
        eprintln!("warning: {failed} run(s) failed; their rows carry the error");
    }
    Ok(0)
}

fn compare(args: CompareArgs) -> Result<i32, Error> {
    let outcome = compare::compare_files(&args.estimates, &args.reference, &args.tolerances)?;
    print!("{}", outcome.report());
    if outcome.passed() {
        Ok(0)
    } else {
        Err(Error::CheckFailed(format!(
            "{} column(s) out of tolerance",
            outcome.failures().count()
        )))
    }
}
