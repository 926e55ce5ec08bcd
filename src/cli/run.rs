//! `ssa-drl run pipelines/X.toml`: runs a pipeline's cells (see `ssa_drl::pipeline`), resuming
//! what an earlier run left. Ctrl-C once: running cells stop at their next episode and nothing
//! half-written is left; twice: exit at once (every file is written atomically anyway).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use anyhow::Context;
use ssa_drl::pipeline::{run_plan, CellDecision, Outcome, Plan, Rerun, RunOptions, Shard};

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The pipeline file.
    pipeline: PathBuf,
    #[command(flatten)]
    select: SelectArgs,
    /// Worker threads, one cell each (default: the number of cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// No progress bars: one log line per finished cell.
    #[arg(long)]
    quiet: bool,
    /// Start no new cell after this many minutes; the running ones finish (a chunk of a long
    /// run that loses no computed cell). The cells not started are listed; the exit is non-zero.
    #[arg(long, value_name = "MINUTES")]
    drain_after: Option<f64>,
}

/// What `run` and `plan` share: where results are and which cells are selected.
#[derive(Debug, clap::Args)]
pub struct SelectArgs {
    /// Results folder of this pipeline (default: results/<pipeline name>/).
    #[arg(long, value_name = "DIR")]
    results: Option<PathBuf>,
    /// Rerun every cell, done or not.
    #[arg(long)]
    force: bool,
    /// Rerun cells that failed before (by default they are skipped).
    #[arg(long)]
    rerun_failed: bool,
    /// Only every n-th cell from the i-th: `i/n` (default: from SLURM_ARRAY_TASK_ID /
    /// SLURM_ARRAY_TASK_COUNT or JOB_COMPLETION_INDEX / JOB_COMPLETIONS, else all cells).
    #[arg(long, value_name = "i/n", value_parser = Shard::parse)]
    shard: Option<Shard>,
}

impl SelectArgs {
    pub fn load(
        &self,
        pipeline: &std::path::Path,
    ) -> anyhow::Result<(Plan, PathBuf, Rerun, Shard)> {
        let plan = Plan::load(pipeline)?;
        let results = self
            .results
            .clone()
            .unwrap_or_else(|| PathBuf::from("results").join(&plan.name));
        let shard = shard_or_env(self.shard)?;
        let rerun = Rerun {
            force: self.force,
            failed: self.rerun_failed,
        };
        Ok((plan, results, rerun, shard))
    }
}

pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let (plan, results, rerun, shard) = args.select.load(&args.pipeline)?;
    let stop = stop_on_ctrl_c()?;
    let opts = RunOptions {
        results: results.clone(),
        jobs: jobs_or_cores(args.jobs),
        quiet: args.quiet,
        rerun,
        shard,
        stop: &stop,
        drain_at: drain_at(args.drain_after)?,
    };
    let outcomes = run_plan(&plan, &opts)?;
    let tally = Tally::of(&outcomes);
    println!(
        "{}: {} -> {}",
        plan.name,
        tally.line(shard),
        results.display()
    );
    print_failures(&plan, &outcomes);
    if shard.count > 1 {
        println!(
            "note: report skipped for a shard: run `ssa-drl report {}` once every shard is done",
            results.display()
        );
    } else if tally.interrupted + tally.not_started == 0 && tally.done + tally.skipped > 0 {
        super::report::report(
            &results,
            &plan.line,
            ssa_drl_report::Options::for_results(&results),
        )?;
    }
    Ok(if tally.complete() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `--shard`, else the array task of a Slurm or Kubernetes job, else every cell.
pub fn shard_or_env(shard: Option<Shard>) -> anyhow::Result<Shard> {
    Ok(match shard {
        Some(s) => s,
        None => Shard::from_env(|k| std::env::var(k).ok())
            .map_err(anyhow::Error::msg)
            .context("reading the shard from the environment")?
            .unwrap_or(Shard::ALL),
    })
}

/// `--drain-after MINUTES` as an instant from now.
pub fn drain_at(minutes: Option<f64>) -> anyhow::Result<Option<std::time::Instant>> {
    let Some(m) = minutes else { return Ok(None) };
    anyhow::ensure!(
        m.is_finite() && m >= 0.0,
        "--drain-after: {m} must be a non-negative number of minutes"
    );
    Ok(Some(
        std::time::Instant::now() + std::time::Duration::from_secs_f64(m * 60.0),
    ))
}

/// `--jobs`, else the number of cores.
pub fn jobs_or_cores(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Ctrl-C once: the returned flag is set and running cells stop at their next episode; twice:
/// exit at once (every file is written atomically anyway).
pub fn stop_on_ctrl_c() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let presses = Arc::new(AtomicUsize::new(0));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if presses.fetch_add(1, Ordering::SeqCst) > 0 {
            std::process::exit(130);
        }
        eprintln!("stopping: running cells end at their next episode (Ctrl-C again to quit now)");
        flag.store(true, Ordering::SeqCst);
    })
    .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

/// Cells of one run by outcome.
#[derive(Debug, Default, Clone, Copy)]
pub struct Tally {
    pub mine: usize,
    pub done: usize,
    pub skipped: usize,
    pub failed: usize,
    pub failed_before: usize,
    pub interrupted: usize,
    pub not_started: usize,
}

impl Tally {
    pub fn of(outcomes: &[Outcome]) -> Tally {
        let count = |f: &dyn Fn(&Outcome) -> bool| outcomes.iter().filter(|o| f(o)).count();
        Tally {
            mine: count(&|o| *o != Outcome::OtherShard),
            done: count(&|o| *o == Outcome::Done),
            skipped: count(&|o| *o == Outcome::Skipped(CellDecision::SkipDone)),
            failed: count(&|o| matches!(o, Outcome::Failed(_))),
            failed_before: count(&|o| *o == Outcome::Skipped(CellDecision::SkipFailed)),
            interrupted: count(&|o| *o == Outcome::Interrupted),
            not_started: count(&|o| *o == Outcome::NotStarted),
        }
    }

    /// Every selected cell is done.
    pub fn complete(&self) -> bool {
        self.failed + self.failed_before + self.interrupted + self.not_started == 0
    }

    pub fn line(&self, shard: Shard) -> String {
        format!(
            "{} cells (shard {}/{}): {} ran, {} already done, {} failed, {} failed before \
             (skipped), {} interrupted, {} not started (drain)",
            self.mine,
            shard.index,
            shard.count,
            self.done,
            self.skipped,
            self.failed,
            self.failed_before,
            self.interrupted,
            self.not_started
        )
    }
}

/// One line per failed cell: its folder and the error.
pub fn print_failures(plan: &Plan, outcomes: &[Outcome]) {
    for (cell, outcome) in plan.cells.iter().zip(outcomes) {
        if let Outcome::Failed(e) = outcome {
            eprintln!("failed: {}: {e}", cell.config.partition_dir().display());
        }
    }
}
