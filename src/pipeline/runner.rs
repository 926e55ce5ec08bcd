//! What a cell runs: the [`CellRunner`] interface and the runners this build has.
//!
//! A runner gets the resolved cell (config, section, vehicle, the environment built from the
//! config) and a ChaCha8 RNG owned by the cell and seeded from the cell's seed, and returns the
//! cell's tables as rows. It writes nothing: the pipeline turns the rows into Parquet
//! ([`super::tables`]). A new algorithm joins by adding a runner and one arm to [`runner_for`];
//! the validator asks [`runner_for`] too, so an algorithm without a runner is rejected up front.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand_chacha::ChaCha8Rng;

use super::cell::CellConfig;
use super::spec::Algo;
use crate::env::{EnvError, TrainEnv};
use crate::episode::{run_episode, EpisodeSummary, Transition};
use crate::line::Section;
use crate::policy::{FixedController, FixedPolicy};
use crate::vehicle::Vehicle;

/// Training or execution (the paper trains, then executes the trained policy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Training,
    Execution,
}

impl Phase {
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Training => "training",
            Phase::Execution => "execution",
        }
    }
}

/// One row of the episodes table.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRow {
    pub phase: Phase,
    pub episode: u32,
    pub summary: EpisodeSummary,
    pub interventions: u32,
}

/// The steps of one recorded episode (the steps table holds execution episodes).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSteps {
    pub phase: Phase,
    pub episode: u32,
    pub transitions: Vec<Transition>,
}

/// One shield intervention: the agent's action was replaced, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct InterventionRow {
    pub phase: Phase,
    pub episode: u32,
    pub step: u32,
    pub loc_m: f64,
    pub vel_mps: f64,
    pub proposed_action: f64,
    pub applied_action: f64,
    pub reason: String,
}

/// Wall time of one phase of a cell.
#[derive(Debug, Clone, PartialEq)]
pub struct TimingRow {
    pub phase: &'static str,
    pub episodes: u32,
    pub steps: u64,
    pub wall_time_s: f64,
}

/// Everything a cell produces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CellTables {
    pub episodes: Vec<EpisodeRow>,
    pub steps: Vec<EpisodeSteps>,
    pub interventions: Vec<InterventionRow>,
    pub timings: Vec<TimingRow>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The run was asked to stop (Ctrl-C) before the cell finished.
    #[error("interrupted")]
    Interrupted,
    #[error("{0}")]
    Failed(String),
}

/// What a runner sees of its cell.
pub struct CellContext<'a> {
    pub config: &'a CellConfig,
    pub section: &'a Section,
    pub vehicle: &'a Vehicle,
    pub env: &'a TrainEnv,
    pub(crate) stop: &'a AtomicBool,
    pub(crate) progress: &'a (dyn Fn(u64) + Sync),
}

impl CellContext<'_> {
    /// Errors with [`RunnerError::Interrupted`] once the run is asked to stop; call it between
    /// episodes.
    pub fn check_stop(&self) -> Result<(), RunnerError> {
        if self.stop.load(Ordering::Relaxed) {
            Err(RunnerError::Interrupted)
        } else {
            Ok(())
        }
    }

    /// Reports how many episodes (training and execution) are done, for the progress bars.
    pub fn episodes_done(&self, n: u64) {
        (self.progress)(n)
    }

    /// Episodes the cell runs in all.
    pub fn total_episodes(&self) -> u64 {
        u64::from(self.config.training_episodes) + u64::from(self.config.execution_episodes)
    }
}

/// Runs one cell. Implementations must be deterministic given the context and the RNG.
pub trait CellRunner: Send + Sync {
    fn run(&self, ctx: &CellContext, rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError>;
}

/// Why an algorithm has no runner here.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{algo}` is not available in this build: {why}; available now: flat-out, switching:<coast_from_m>, constant:<a>")]
pub struct NotAvailable {
    pub algo: String,
    pub why: &'static str,
}

/// The runner for `algo`, or why there is none in this build.
pub fn runner_for(algo: Algo) -> Result<Box<dyn CellRunner>, NotAvailable> {
    let missing = |why| NotAvailable {
        algo: algo.to_string(),
        why,
    };
    match algo {
        Algo::Fixed(policy) => Ok(Box::new(FixedRunner { policy })),
        Algo::Sac => Err(missing("the SAC agent has not landed yet")),
        Algo::Ddpg => Err(missing("the DDPG agent has not landed yet")),
        Algo::Optimal => Err(missing("the optimal-control baseline has not landed yet")),
    }
}

/// A fixed policy: no training, `execution_episodes` episodes (deterministic, so identical).
struct FixedRunner {
    policy: FixedPolicy,
}

impl CellRunner for FixedRunner {
    fn run(&self, ctx: &CellContext, _rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let start = Instant::now();
        let controller = FixedController::new(self.policy, ctx.section, ctx.vehicle);
        let mut tables = CellTables::default();
        let mut steps = 0u64;
        for episode in 0..ctx.config.execution_episodes {
            ctx.check_stop()?;
            let run = run_episode(ctx.env, |s| controller.action(ctx.env, s))?;
            steps += u64::from(run.summary.steps);
            tables.episodes.push(EpisodeRow {
                phase: Phase::Execution,
                episode,
                summary: run.summary,
                interventions: 0,
            });
            tables.steps.push(EpisodeSteps {
                phase: Phase::Execution,
                episode,
                transitions: run.transitions,
            });
            ctx.episodes_done(u64::from(episode) + 1);
        }
        tables.timings.push(TimingRow {
            phase: Phase::Execution.as_str(),
            episodes: ctx.config.execution_episodes,
            steps,
            wall_time_s: start.elapsed().as_secs_f64(),
        });
        Ok(tables)
    }
}
