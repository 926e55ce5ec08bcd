//! `ssa-drl plan pipelines/X.toml`: the dry run of `run`. Lists every cell with what a run would
//! do (run or skip) and why (new, config changed, code changed, interrupted before, failed
//! before, done), and writes nothing. `--check` makes it fail unless every cell is done
//! (what a cluster's aggregate job asks).

use std::path::PathBuf;
use std::process::ExitCode;

use ssa_drl::pipeline::run::decisions;

use super::run::SelectArgs;

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// The pipeline file.
    pipeline: PathBuf,
    #[command(flatten)]
    select: SelectArgs,
    /// Exit with failure unless every selected cell is done (for an aggregate job).
    #[arg(long)]
    check: bool,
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
        skipped_failed |= shard.owns(i) && decision == ssa_drl::pipeline::Decision::SkipFailed;
        let rel = dir.strip_prefix(&results).unwrap_or(&dir);
        println!(
            "{what:<5} {why:<44} {:<12} {}",
            &cell.key[..12],
            rel.display()
        );
    }
    println!("{runs} of {} cells would run", plan.cells.len());
    let complete = runs == 0 && !skipped_failed;
    Ok(if args.check && !complete {
        eprintln!("not complete: {runs} cells would run, failed cells: {skipped_failed}");
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
