//! `ssa-drl plan pipelines/X.toml`: the dry run of `run`. Lists every cell with what a run would
//! do (run or skip) and why (new, config changed, code changed, interrupted before, failed
//! before, done) and the projected cost of the cells to run (`ssa_drl::pipeline::cost`), and
//! writes nothing. `--check` makes it fail unless every cell is done (what a cluster's aggregate
//! job asks); `--write-costs FILE` writes the costs per step measured in the results folder (the
//! calibration `pipelines/calibration/step-costs.toml` ships).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use ssa_drl::pipeline::cost::StepCosts;
use ssa_drl::pipeline::run::decisions;

use super::run::{jobs_or_cores, SelectArgs};

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// The pipeline file.
    pipeline: PathBuf,
    #[command(flatten)]
    select: SelectArgs,
    /// Exit with failure unless every selected cell is done (for an aggregate job).
    #[arg(long)]
    check: bool,
    /// Workers the wall-time projection assumes (default: the number of cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Write the costs per environment step measured from the finished cells of the results
    /// folder to FILE (TOML), tagged with WHERE (machine, command, date).
    #[arg(long, value_names = ["FILE", "WHERE"], num_args = 2)]
    write_costs: Option<Vec<String>>,
}

pub fn run(args: PlanArgs) -> anyhow::Result<ExitCode> {
    let (plan, results, rerun, shard) = args.select.load(&args.pipeline)?;
    println!(
        "{}: {} cells in {} (shard {}/{})",
        plan.name,
        plan.cells.len(),
        results.display(),
        shard.index,
        shard.count
    );
    println!("{:<5} {:<44} {:<12} cell", "what", "why", "key");
    let mut runs = 0;
    let mut skipped_failed = false;
    for (i, (cell, (dir, decision))) in plan
        .cells
        .iter()
        .zip(decisions(&plan, &results, rerun))
        .enumerate()
    {
        let (what, why) = if shard.owns(i) {
            decision.describe()
        } else {
            ("-", "other shard")
        };
        runs += usize::from(what == "run");
        skipped_failed |= shard.owns(i) && decision == ssa_drl::pipeline::CellDecision::SkipFailed;
        let rel = dir.strip_prefix(&results).unwrap_or(&dir);
        println!(
            "{what:<5} {why:<44} {:<12} {}",
            &cell.key[..12],
            rel.display()
        );
    }
    println!("{runs} of {} cells would run", plan.cells.len());
    let jobs = jobs_or_cores(args.jobs);
    let measured = StepCosts::measure(&results, "this results folder")?;
    if let Some([file, measured_on]) = args.write_costs.as_deref() {
        let costs = StepCosts {
            measured_on: measured_on.clone(),
            ..measured.clone()
        };
        std::fs::write(file, costs.to_toml()).with_context(|| format!("writing {file}"))?;
        println!("costs per step of {} kinds -> {file}", costs.costs.len());
    }
    let costs = measured.or(&StepCosts::shipped());
    let p = ssa_drl::pipeline::run::projection(&plan, &results, rerun, shard, &costs, jobs)?;
    println!(
        "projected: {:.2} CPU h, {:.2} h wall at {jobs} workers (costs per step: {})",
        p.cpu_s / 3600.0,
        p.wall_s / 3600.0,
        costs.measured_on
    );
    if !p.unknown.is_empty() {
        println!("note: {}", p.unknown_note());
    }
    let complete = runs == 0 && !skipped_failed;
    Ok(if args.check && !complete {
        eprintln!("not complete: {runs} cells would run, failed cells: {skipped_failed}");
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
