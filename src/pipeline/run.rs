//! Running a plan: the cells this shard owns, minus those already done, fanned across a rayon
//! pool of `jobs` threads (one thread runs one cell at a time). Each cell writes its state file
//! (`running`), its four tables (each atomically), its state (`done`) and `_SUCCESS` last, so a
//! killed run leaves every file whole and the next run resumes the unfinished cells. A stop
//! request (Ctrl-C) lets running cells end at their next episode boundary without writing
//! anything, and starts no new cell. A drain time ([`RunOptions::drain_at`]) starts no new cell
//! after it and lets the running ones finish: a chunk of a long run that loses nothing.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use rayon::prelude::*;

use super::cell::{
    decide, Cell, CellDecision, CellState, Rerun, Status, CODE_VERSION, RESULTS_MODEL_VERSION,
    SUCCESS_FILE,
};
use super::cost::{project, Projection, StepCosts};
use super::error::PipelineError;
use super::runners::{runner_for, CellContext, CellTables, RunnerError};
use super::saved_model::MODEL_FILE;
use super::spec::Plan;
use super::tables::{rfc3339_utc, write_tables, CellTimes, RunProvenance};
use crate::results::{remove_temporaries, write_text_atomic};
use crate::sim::env::TrainEnv;

/// Every `count`-th cell starting at `index` (cells in plan order).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `i/n` with `i < n`.
    pub fn parse(text: &str) -> Result<Shard, String> {
        let bad = || format!("`{text}` is not a shard `i/n` with 0 <= i < n");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        Shard::new(index, count).ok_or_else(bad)
    }

    fn new(index: usize, count: usize) -> Option<Shard> {
        (count >= 1 && index < count).then_some(Shard { index, count })
    }

    /// The shard a cluster scheduler assigned through the environment: Slurm job arrays
    /// (`SLURM_ARRAY_TASK_ID` from `SLURM_ARRAY_TASK_MIN`, of `SLURM_ARRAY_TASK_COUNT`) or
    /// Kubernetes indexed jobs (`JOB_COMPLETION_INDEX` of `JOB_COMPLETIONS`, which the job
    /// template must set to `.spec.completions`). `Ok(None)` when neither is set.
    pub fn from_env(get: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>, String> {
        let num = |name: &str| -> Result<Option<usize>, String> {
            get(name)
                .map(|v| {
                    v.trim()
                        .parse::<usize>()
                        .map_err(|_| format!("{name}={v} is not a non-negative integer"))
                })
                .transpose()
        };
        let pair = |id: &str, count: &str, min: Option<&str>| -> Result<Option<Shard>, String> {
            let Some(i) = num(id)? else { return Ok(None) };
            let n = num(count)?.ok_or_else(|| format!("{id} is set but {count} is not"))?;
            let first = match min {
                Some(m) => num(m)?.unwrap_or(0),
                None => 0,
            };
            let index = i
                .checked_sub(first)
                .ok_or_else(|| format!("{id}={i} is below the array's first index {first}"))?;
            Shard::new(index, n)
                .map(Some)
                .ok_or_else(|| format!("{id}={i} does not fit {count}={n}"))
        };
        match pair(
            "SLURM_ARRAY_TASK_ID",
            "SLURM_ARRAY_TASK_COUNT",
            Some("SLURM_ARRAY_TASK_MIN"),
        )? {
            Some(s) => Ok(Some(s)),
            None => pair("JOB_COMPLETION_INDEX", "JOB_COMPLETIONS", None),
        }
    }

    pub fn owns(self, cell_index: usize) -> bool {
        cell_index % self.count == self.index
    }
}

/// How to run a plan.
pub struct RunOptions<'a> {
    /// The pipeline's results folder (`results/<pipeline>/` by default).
    pub results: PathBuf,
    pub jobs: usize,
    pub quiet: bool,
    pub rerun: Rerun,
    pub shard: Shard,
    /// Set by the Ctrl-C handler.
    pub stop: &'a AtomicBool,
    /// No cell starts after this instant; running cells finish (`--drain-after`).
    pub drain_at: Option<Instant>,
}

impl RunOptions<'_> {
    fn draining(&self) -> bool {
        self.drain_at.is_some_and(|t| Instant::now() >= t)
    }
}

/// How one cell ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Skipped(CellDecision),
    Done,
    Failed(String),
    Interrupted,
    /// Not started: the drain time had passed (`--drain-after`); the next run starts it.
    NotStarted,
    /// Not this shard's cell.
    OtherShard,
}

/// Each cell's decision under `rerun`, in plan order, with its folder.
pub fn decisions(plan: &Plan, results: &Path, rerun: Rerun) -> Vec<(PathBuf, CellDecision)> {
    plan.cells
        .iter()
        .map(|cell| {
            let dir = results.join(cell.config.partition_dir());
            let d = decide(cell, &dir, rerun);
            (dir, d)
        })
        .collect()
}

/// The projected cost of what [`run_plan`] would do with `plan` now: the cells `shard` owns that
/// their decisions under `rerun` would run.
pub fn projection(
    plan: &Plan,
    results: &Path,
    rerun: Rerun,
    shard: Shard,
    costs: &StepCosts,
    jobs: usize,
) -> Result<Projection, PipelineError> {
    let decided: Vec<CellDecision> = decisions(plan, results, rerun)
        .into_iter()
        .map(|(_, d)| d)
        .collect();
    project(plan, &decided, |i| shard.owns(i), costs, jobs)
}

/// Runs the plan; outcomes in plan order.
pub fn run_plan(plan: &Plan, opts: &RunOptions) -> Result<Vec<Outcome>, PipelineError> {
    let provenance = RunProvenance::collect(&plan.name);
    let decided = decisions(plan, &opts.results, opts.rerun);
    let todo: Vec<usize> = (0..plan.cells.len())
        .filter(|&i| opts.shard.owns(i) && decided[i].1.runs())
        .collect();
    let progress = Progress::new(opts.quiet, todo.len() as u64);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs.max(1))
        .thread_name(|i| format!("ssa-drl-cell-{i}"))
        .build()
        .map_err(|e| PipelineError::Run(format!("starting {} worker threads: {e}", opts.jobs)))?;
    let results: Vec<(usize, Outcome)> = pool.install(|| {
        todo.par_iter()
            .with_max_len(1)
            .map(|&i| {
                let (dir, _) = &decided[i];
                let cell = &plan.cells[i];
                let outcome = if opts.stop.load(Ordering::Relaxed) {
                    Outcome::Interrupted
                } else if opts.draining() {
                    Outcome::NotStarted
                } else {
                    run_cell(
                        plan,
                        cell,
                        dir,
                        &opts.results,
                        &provenance,
                        opts.stop,
                        &progress,
                    )
                };
                progress.finished(dir, &opts.results, &outcome);
                (i, outcome)
            })
            .collect()
    });
    progress.clear();
    let mut outcomes: Vec<Outcome> = decided
        .iter()
        .enumerate()
        .map(|(i, (_, d))| {
            if opts.shard.owns(i) {
                Outcome::Skipped(*d)
            } else {
                Outcome::OtherShard
            }
        })
        .collect();
    for (i, o) in results {
        outcomes[i] = o;
    }
    Ok(outcomes)
}

fn run_cell(
    plan: &Plan,
    cell: &Cell,
    dir: &Path,
    results: &Path,
    provenance: &RunProvenance,
    stop: &AtomicBool,
    progress: &Progress,
) -> Outcome {
    let started = SystemTime::now();
    let mut state = CellState {
        key: cell.key.clone(),
        status: Status::Running,
        version: CODE_VERSION.to_string(),
        results_model: RESULTS_MODEL_VERSION,
        started_at: rfc3339_utc(started),
        finished_at: None,
        error: None,
        config: cell.config_toml.clone(),
    };
    let prepared = prepare_dir(dir).and_then(|()| state.write(dir));
    if let Err(e) = prepared {
        return Outcome::Failed(e.to_string());
    }
    let bar = progress.cell_bar(dir, plan, cell);
    let computed = compute(plan, cell, results, stop, &|n| bar.set_position(n));
    bar.finish_and_clear();
    let finished = SystemTime::now();
    state.finished_at = Some(rfc3339_utc(finished));
    let tables = match computed {
        Ok(t) => t,
        Err(RunnerError::Interrupted) => return Outcome::Interrupted,
        Err(e) => return record_failure(dir, state, e.to_string()),
    };
    let times = CellTimes {
        started_at: rfc3339_utc(started),
        finished_at: rfc3339_utc(finished),
    };
    let written = write_tables(dir, cell, &tables, provenance, &times)
        .map_err(PipelineError::from)
        .and_then(|()| match &tables.model {
            Some(m) => m
                .write(&dir.join(MODEL_FILE))
                .map_err(|e| PipelineError::Run(e.to_string())),
            None => Ok(()),
        })
        .and_then(|()| {
            state.status = Status::Done;
            state.write(dir)
        })
        .and_then(|()| {
            Ok(write_text_atomic(
                &dir.join(SUCCESS_FILE),
                &format!("{}\n", cell.key),
            )?)
        });
    match written {
        Ok(()) => Outcome::Done,
        Err(e) => record_failure(dir, state, e.to_string()),
    }
}

/// Creates the folder, withdraws an old `_SUCCESS` and clears temporaries of a killed writer.
fn prepare_dir(dir: &Path) -> Result<(), PipelineError> {
    std::fs::create_dir_all(dir).map_err(|source| PipelineError::Io {
        file: dir.to_path_buf(),
        source,
    })?;
    match std::fs::remove_file(dir.join(SUCCESS_FILE)) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(source) => {
            return Err(PipelineError::Io {
                file: dir.join(SUCCESS_FILE),
                source,
            })
        }
    }
    Ok(remove_temporaries(dir)?)
}

fn record_failure(dir: &Path, mut state: CellState, error: String) -> Outcome {
    state.status = Status::Failed;
    state.error = Some(error.clone());
    match state.write(dir) {
        Ok(()) => Outcome::Failed(error),
        Err(e) => Outcome::Failed(format!("{error}; then recording the failure: {e}")),
    }
}

fn compute(
    plan: &Plan,
    cell: &Cell,
    results: &Path,
    stop: &AtomicBool,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<CellTables, RunnerError> {
    let c = &cell.config;
    let section = plan
        .line
        .section(&c.section)
        .map_err(|e| RunnerError::Failed(e.to_string()))?;
    let env = TrainEnv::new(section, plan.line.vehicle(), &c.env)?;
    let runner = runner_for(c);
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
    let ctx = CellContext {
        config: c,
        section,
        vehicle: plan.line.vehicle(),
        env: &env,
        line: &plan.line,
        results,
        stop,
        progress,
    };
    runner.run(&ctx, &mut rng)
}

/// Progress bars (overall cells with ETA, one bar per running cell's episodes) on a terminal, or
/// one log line per finished cell with `--quiet`.
struct Progress {
    quiet: bool,
    multi: MultiProgress,
    overall: ProgressBar,
    log: Mutex<()>,
}

impl Progress {
    fn new(quiet: bool, cells: u64) -> Progress {
        let target = if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        };
        let multi = MultiProgress::with_draw_target(target);
        let overall = multi.add(ProgressBar::new(cells));
        overall.set_style(
            ProgressStyle::with_template(
                "cells {pos}/{len} [{bar:30}] {elapsed_precise} elapsed, ETA {eta_precise}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        overall.enable_steady_tick(Duration::from_millis(250));
        Progress {
            quiet,
            multi,
            overall,
            log: Mutex::new(()),
        }
    }

    fn cell_bar(&self, dir: &Path, plan: &Plan, cell: &Cell) -> ProgressBar {
        let total =
            u64::from(cell.config.training_episodes) + u64::from(cell.config.execution_episodes);
        let bar = self.multi.add(ProgressBar::new(total));
        bar.set_style(
            ProgressStyle::with_template("  {msg} episodes {pos}/{len}").expect("a valid template"),
        );
        let name = dir
            .components()
            .rev()
            .take(4)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<PathBuf>();
        bar.set_message(format!("{}/{}", plan.name, name.display()));
        bar
    }

    fn finished(&self, dir: &Path, results: &Path, outcome: &Outcome) {
        self.overall.inc(1);
        let what = match outcome {
            Outcome::Done => "done".to_string(),
            Outcome::Failed(e) => format!("FAILED: {e}"),
            Outcome::Interrupted => "interrupted".to_string(),
            _ => return,
        };
        let rel = dir.strip_prefix(results).unwrap_or(dir);
        let line = format!("cell {}: {what}", rel.display());
        if self.quiet {
            let _guard = self.log.lock();
            eprintln!("{line}");
        } else if !matches!(outcome, Outcome::Done) {
            self.multi.println(line).ok();
        }
    }

    fn clear(&self) {
        self.overall.finish_and_clear();
        self.multi.clear().ok();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_partition() {
        assert_eq!(Shard::parse("1/3"), Ok(Shard { index: 1, count: 3 }));
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("x").is_err());
        let s = Shard::parse("1/3").unwrap();
        let owned: Vec<usize> = (0..7).filter(|&i| s.owns(i)).collect();
        assert_eq!(owned, vec![1, 4]);
    }

    #[test]
    fn shards_come_from_slurm_or_kubernetes() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(Shard::from_env(env(&[])), Ok(None));
        assert_eq!(
            Shard::from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "5"),
                ("SLURM_ARRAY_TASK_MIN", "4"),
                ("SLURM_ARRAY_TASK_COUNT", "3")
            ])),
            Ok(Some(Shard { index: 1, count: 3 }))
        );
        assert_eq!(
            Shard::from_env(env(&[
                ("JOB_COMPLETION_INDEX", "2"),
                ("JOB_COMPLETIONS", "4")
            ])),
            Ok(Some(Shard { index: 2, count: 4 }))
        );
        assert!(Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "2")]))
            .unwrap_err()
            .contains("JOB_COMPLETIONS"));
        assert!(Shard::from_env(env(&[
            ("SLURM_ARRAY_TASK_ID", "9"),
            ("SLURM_ARRAY_TASK_COUNT", "3")
        ]))
        .is_err());
    }
}
