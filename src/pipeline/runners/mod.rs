//! What a cell runs: the [`CellRunner`] interface, the rows a runner returns, and the one
//! dispatch from a cell to its runner ([`runner_for`]): by experiment kind, then algorithm.
//!
//! - [`fixed`]: fixed policies; [`optimal`]: the optimal-control DP;
//! - [`learned`]: SAC or DDPG through Algorithm 2 (basic and ablation cells: an ablation cell is a
//!   basic `ssa` cell whose `learner` sets mu-hat's layers), and the trained actors the
//!   execution-only kinds restore, held once per process by [`actor_cache`];
//! - [`transfer`], [`robustness`]: a trained actor executed on another section, or disturbed.
//!
//! A runner gets the resolved cell (config, section, vehicle, the environment built from the
//! config) and a ChaCha8 RNG owned by the cell and seeded from the cell's seed, and returns the
//! cell's tables as rows. It writes nothing: the pipeline turns the rows into Parquet
//! ([`super::tables`]). A new algorithm joins by adding a runner and one arm to [`runner_for`].

mod actor_cache;
mod demonstration;
mod fixed;
mod learned;
mod optimal;
mod robustness;
mod transfer;

use std::sync::atomic::{AtomicBool, Ordering};

use rand_chacha::ChaCha8Rng;

use super::cell::CellConfig;
use super::vocabulary::{Algo, Experiment};
use crate::shield::Shield;
use crate::sim::env::{EnvError, TrainEnv};
use crate::sim::episode::{EpisodeSummary, Transition};
use crate::sim::line::Section;
use crate::sim::units::mps_to_kmh;
use crate::sim::vehicle::Vehicle;
use crate::ssa::{EpisodeResult, PhaseTimes, SsaError};

/// Training or execution (the paper trains, then executes the trained policy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Training,
    Execution,
    /// The transferability noise test: every action 1 behind the deployed actor's protection.
    NoiseTest,
}

impl Phase {
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Training => "training",
            Phase::Execution => "execution",
            Phase::NoiseTest => "noise-test",
        }
    }
}

/// One row of the episodes table.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRow {
    pub phase: Phase,
    pub episode: u32,
    pub summary: EpisodeSummary,
    /// Protect count: steps whose action a safety layer replaced.
    pub interventions: u32,
    /// Stopped within the scheduled running time plus 30 s.
    pub schedule_met: bool,
    /// A learned cell's deployed policy and deployment check; `None` for fixed policies and the
    /// optimum.
    pub policy: Option<EpisodePolicy>,
}

/// Which policy a learned cell's episode deployed, and (`ssa` training) the deployment check
/// after it (see [`crate::ssa::EpisodeResult::deployed`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodePolicy {
    pub deployed: crate::ssa::PolicyChoice,
    pub imitation: Option<crate::ssa::ImitationStatus>,
    /// Training rows: the agent's learning diagnostics.
    pub learning: Option<crate::ssa::LearningStats>,
}

/// The steps of one recorded episode (the steps table holds execution episodes).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSteps {
    pub phase: Phase,
    pub episode: u32,
    pub transitions: Vec<Transition>,
    /// Per transition, what a learned runner adds (empty for fixed policies and the optimum:
    /// their proposed action is the executed one, no protection, times not measured).
    pub details: Vec<StepExtra>,
    /// Per transition, the shield's supervision speed at the step (km/h; empty without a
    /// shield), see [`supervision_kmh`].
    pub supervision_kmh: Vec<f64>,
}

/// A learned policy's step beyond its transition: the proposal, protection and wall times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepExtra {
    pub proposed_action: f64,
    pub protected: bool,
    pub get_action_s: f64,
    pub transition_s: f64,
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
    /// Where Algorithm 2's wall time went (`None`: fixed and optimal cells, not instrumented).
    pub phases: Option<PhaseTimes>,
}

/// Everything a cell produces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CellTables {
    pub episodes: Vec<EpisodeRow>,
    pub steps: Vec<EpisodeSteps>,
    pub interventions: Vec<InterventionRow>,
    pub timings: Vec<TimingRow>,
    /// A learned cell's trained agent and mu-hat, written next to the tables.
    pub model: Option<crate::pipeline::saved_model::TrainedModel>,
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
    /// The whole line (experiments that use other sections than the cell's, e.g. a transfer
    /// source).
    pub line: &'a crate::sim::line::Line,
    /// The results tree (where a deploying cell finds a trained source).
    pub results: &'a std::path::Path,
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

/// The runner of a cell: the algorithm's for basic and ablation cells, the deployed-actor
/// runners for transfer and robustness cells (which validation admits for learning algorithms
/// only).
pub fn runner_for(config: &CellConfig) -> Box<dyn CellRunner> {
    let algo = config.algo;
    match (config.experiment, algo) {
        (Experiment::Transfer, _) => Box::new(transfer::TransferRunner { algo }),
        (Experiment::Robustness, _) => Box::new(robustness::RobustnessRunner { algo }),
        (Experiment::Basic | Experiment::Ablation, Algo::Fixed(policy)) => {
            Box::new(fixed::FixedRunner { policy })
        }
        (Experiment::Basic | Experiment::Ablation, Algo::Optimal) => {
            Box::new(optimal::OptimalRunner)
        }
        (Experiment::Basic | Experiment::Ablation, Algo::Sac | Algo::Ddpg) => {
            Box::new(learned::LearnedRunner { algo })
        }
    }
}

/// An Algorithm 2 error as a runner's: a stop request stays one.
fn ssa_error(e: SsaError) -> RunnerError {
    match e {
        SsaError::Interrupted => RunnerError::Interrupted,
        e => RunnerError::Failed(e.to_string()),
    }
}

/// One episode's rows: the episode, its recorded steps, its interventions.
fn push_result(tables: &mut CellTables, env: &TrainEnv, phase: Phase, r: &EpisodeResult) {
    tables.episodes.push(EpisodeRow {
        phase,
        episode: r.episode,
        summary: r.summary,
        interventions: r.protects,
        schedule_met: r.summary.schedule_met(env.scheduled_time_s()),
        policy: Some(EpisodePolicy {
            deployed: r.deployed,
            imitation: r.imitation,
            learning: r.learning,
        }),
    });
    if !r.steps.is_empty() {
        tables.steps.push(EpisodeSteps {
            phase,
            episode: r.episode,
            transitions: r
                .steps
                .iter()
                .map(|d| Transition {
                    state: d.state,
                    step: d.step,
                })
                .collect(),
            details: r
                .steps
                .iter()
                .map(|d| StepExtra {
                    proposed_action: d.proposed,
                    protected: d.protected,
                    get_action_s: d.get_action_s,
                    transition_s: d.transition_s,
                })
                .collect(),
            supervision_kmh: Vec::new(),
        });
    }
    tables
        .interventions
        .extend(r.interventions.iter().map(|i| InterventionRow {
            phase,
            episode: r.episode,
            step: i.step,
            loc_m: i.loc_m,
            vel_mps: i.vel_mps,
            proposed_action: i.proposed,
            applied_action: i.executed,
            reason: i.reason.clone(),
        }));
}

/// The shield's supervision curve along an episode: for each step, the speed bound `S_k(q)` of
/// the winning region `W` where the step ends (its next step index and monitor state), in km/h;
/// NaN where `W` gives no finite bound (after the last step, or an empty `W`). The monitor state
/// is replayed from the episode's first step with the shield's own labels.
pub fn supervision_kmh(shield: &Shield, transitions: &[Transition]) -> Vec<f64> {
    let mut q = shield.initial_state().q;
    transitions
        .iter()
        .map(|t| {
            q = shield.monitor().step(q, shield.labels(&t.step));
            let s = shield.envelope().threshold_mps(t.step.next.step, q);
            if s.is_finite() {
                mps_to_kmh(s)
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// Fills the supervision curve of every recorded episode that starts at step 0.
pub fn add_supervision(tables: &mut CellTables, shield: &Shield) {
    for e in &mut tables.steps {
        if e.transitions.first().is_some_and(|t| t.state.step == 0) {
            e.supervision_kmh = supervision_kmh(shield, &e.transitions);
        }
    }
}
