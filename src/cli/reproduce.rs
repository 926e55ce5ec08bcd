//! `ssa-drl reproduce-all --profile quick|paper`: the paper's section IV in one command (see
//! `ssa_drl::pipeline::reproduce`). Validates the profile's four pipelines, prints per experiment
//! the cells, how many are done and the projected cost, runs them in order into one results tree
//! (an experiment whose cells fail does not stop the others), then writes the report over the
//! whole tree, `paper-vs-ours` included, and lists what is missing.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;

use ssa_drl::pipeline::cost::{Projection, StepCosts};
use ssa_drl::pipeline::reproduce::{claim, Profile};
use ssa_drl::pipeline::run::projection;
use ssa_drl::pipeline::{run_plan, Plan, Rerun, RunOptions, Shard};

use super::run::{drain_at, jobs_or_cores, print_failures, stop_on_ctrl_c, Tally};

#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// `quick`: every experiment at a reduced budget (minutes); `paper`: the paper's budget.
    #[arg(long, value_enum)]
    profile: Profile,
    /// The results tree (default: results/reproduce-<profile>/).
    #[arg(long, value_name = "DIR")]
    results: Option<PathBuf>,
    /// Where the profile's pipeline files are.
    #[arg(long, value_name = "DIR", default_value = "pipelines")]
    pipelines: PathBuf,
    /// Worker threads, one cell each (default: the number of cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Only every n-th cell of each experiment from the i-th (as `run --shard`).
    #[arg(long, value_name = "i/n", value_parser = Shard::parse)]
    shard: Option<Shard>,
    /// Rerun cells that failed before (by default they are skipped and listed).
    #[arg(long)]
    rerun_failed: bool,
    /// Print the plan and its projected cost, run nothing.
    #[arg(long)]
    dry_run: bool,
    /// No progress bars: one log line per finished cell.
    #[arg(long)]
    quiet: bool,
    /// Start no new cell after this many minutes; the running ones finish (a chunk of a long
    /// run that loses no computed cell). The cells not started are listed; the exit is non-zero.
    #[arg(long, value_name = "MINUTES")]
    drain_after: Option<f64>,
}

pub fn run(args: ReproduceArgs) -> anyhow::Result<ExitCode> {
    let experiments = args.profile.load(&args.pipelines)?;
    let results = args
        .results
        .clone()
        .unwrap_or_else(|| PathBuf::from("results").join(format!("reproduce-{}", args.profile)));
    let shard = super::run::shard_or_env(args.shard)?;
    let rerun = Rerun {
        force: false,
        failed: args.rerun_failed,
    };
    let jobs = jobs_or_cores(args.jobs);
    let costs = StepCosts::measure(&results, "this results tree")?.or(&StepCosts::shipped());
    println!(
        "reproduce-all --profile {}: {} -> {} ({jobs} workers, shard {}/{})",
        args.profile,
        args.pipelines.display(),
        results.display(),
        shard.index,
        shard.count
    );
    print_projections(&experiments, &results, rerun, shard, &costs, jobs)?;
    if args.dry_run {
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(note) = claim(&results, args.profile)? {
        println!("note: {note}");
    }
    let drain = drain_at(args.drain_after)?;
    let stop = stop_on_ctrl_c()?;
    let opts = RunOptions {
        results: results.clone(),
        jobs,
        quiet: args.quiet,
        rerun,
        shard,
        stop: &stop,
        drain_at: drain,
    };
    let (mut missing, mut drained) = (Vec::new(), false);
    for (path, plan) in &experiments {
        if stop.load(Ordering::SeqCst) {
            missing.push(format!("{}: not started (interrupted)", plan.name));
            continue;
        }
        match run_plan(plan, &opts) {
            Ok(outcomes) => {
                let tally = Tally::of(&outcomes);
                drained |= tally.not_started > 0;
                println!("{}: {}", plan.name, tally.line(shard));
                print_failures(plan, &outcomes);
                if !tally.complete() {
                    missing.push(format!(
                        "{}: {} failed, {} failed before, {} interrupted, {} not started (drain)",
                        plan.name,
                        tally.failed,
                        tally.failed_before,
                        tally.interrupted,
                        tally.not_started
                    ));
                }
            }
            Err(e) => missing.push(format!("{}: {e}", path.display())),
        }
    }
    finish(&results, &experiments[0].1, shard, &stop, drained, missing)
}

/// The report over the whole tree (not for a shard, not after Ctrl-C or a drain), then what is
/// missing.
fn finish(
    results: &Path,
    basic: &Plan,
    shard: Shard,
    stop: &std::sync::atomic::AtomicBool,
    drained: bool,
    missing: Vec<String>,
) -> anyhow::Result<ExitCode> {
    if shard.count > 1 {
        println!(
            "note: report skipped for a shard: run `ssa-drl report {}` once every shard is done",
            results.display()
        );
    } else if drained {
        println!(
            "note: report skipped after the drain: the next run, or `ssa-drl report {}`",
            results.display()
        );
    } else if !stop.load(Ordering::SeqCst) {
        super::report::report(
            results,
            &basic.line,
            ssa_drl_report::Options::for_results(results),
        )?;
    }
    if missing.is_empty() {
        println!("reproduce-all: every experiment complete");
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!("reproduce-all: incomplete:");
    for m in &missing {
        eprintln!("  {m}");
    }
    Ok(ExitCode::FAILURE)
}

fn print_projections(
    experiments: &[(PathBuf, Plan)],
    results: &Path,
    rerun: Rerun,
    shard: Shard,
    costs: &StepCosts,
    jobs: usize,
) -> anyhow::Result<()> {
    println!(
        "{:<28} {:>6} {:>6} {:>7} {:>10} {:>10}",
        "experiment", "cells", "done", "to run", "CPU h", "wall h"
    );
    let mut total = Projection::default();
    for (_, plan) in experiments {
        let p = projection(plan, results, rerun, shard, costs, jobs)?;
        print_row(&plan.name, &p);
        if !p.unknown.is_empty() {
            println!("  note: {}", p.unknown_note());
        }
        total.cells += p.cells;
        total.done += p.done;
        total.to_run += p.to_run;
        total.cpu_s += p.cpu_s;
        // The experiments run one after another.
        total.wall_s += p.wall_s;
    }
    print_row("total", &total);
    println!("costs per step: {}", costs.measured_on);
    Ok(())
}

fn print_row(name: &str, p: &Projection) {
    println!(
        "{name:<28} {:>6} {:>6} {:>7} {:>10.2} {:>10.2}",
        p.cells,
        p.done,
        p.to_run,
        p.cpu_s / 3600.0,
        p.wall_s / 3600.0
    );
}
