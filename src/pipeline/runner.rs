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
use super::hyper::CellHyper;
use super::spec::{Algo, Variant};
use crate::agents::Agent;
use crate::baselines::fixed::{FixedController, FixedPolicy};
use crate::baselines::optimal::{solve, OptimalConfig};
use crate::shield::Shield;
use crate::sim::env::{EnvError, TrainEnv};
use crate::sim::episode::{run_episode, EpisodeSummary, Transition};
use crate::sim::line::Section;
use crate::sim::vehicle::Vehicle;
use crate::ssa::training::OBS_DIM;
use crate::ssa::{EpisodeResult, PhaseTimes, SsaConfig, SsaError};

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
    pub deployed: crate::ssa::PolicyKind,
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
    /// shield), see [`super::experiments::supervision_kmh`].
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
    match algo {
        Algo::Fixed(policy) => Ok(Box::new(FixedRunner { policy })),
        Algo::Sac | Algo::Ddpg => Ok(Box::new(LearnedRunner { algo })),
        Algo::Optimal => Ok(Box::new(OptimalRunner)),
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
                schedule_met: run.summary.schedule_met(ctx.env.scheduled_time_s()),
                policy: None,
            });
            tables.steps.push(EpisodeSteps {
                phase: Phase::Execution,
                episode,
                transitions: run.transitions,
                details: Vec::new(),
                supervision_kmh: Vec::new(),
            });
            ctx.episodes_done(u64::from(episode) + 1);
        }
        tables.timings.push(TimingRow {
            phase: Phase::Execution.as_str(),
            episodes: ctx.config.execution_episodes,
            steps,
            wall_time_s: start.elapsed().as_secs_f64(),
            phases: None,
        });
        Ok(tables)
    }
}

/// The optimal-control baseline: one deterministic DP solve under the scheduled running time,
/// replayed as every execution episode (identical; the steps table keeps the first).
struct OptimalRunner;

impl CellRunner for OptimalRunner {
    fn run(&self, ctx: &CellContext, _rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let start = Instant::now();
        let config = OptimalConfig {
            env: ctx.config.env.clone(),
            ..OptimalConfig::default()
        };
        let solution = solve(ctx.section, ctx.vehicle, &config)
            .map_err(|e| RunnerError::Failed(e.to_string()))?;
        let summary = solution.episode.summary;
        let mut tables = CellTables::default();
        for episode in 0..ctx.config.execution_episodes {
            tables.episodes.push(EpisodeRow {
                phase: Phase::Execution,
                episode,
                summary,
                interventions: 0,
                schedule_met: summary.schedule_met(ctx.env.scheduled_time_s()),
                policy: None,
            });
        }
        if ctx.config.execution_episodes > 0 {
            tables.steps.push(EpisodeSteps {
                phase: Phase::Execution,
                episode: 0,
                transitions: solution.episode.transitions,
                details: Vec::new(),
                supervision_kmh: Vec::new(),
            });
        }
        ctx.episodes_done(u64::from(ctx.config.execution_episodes));
        tables.timings.push(TimingRow {
            phase: Phase::Execution.as_str(),
            episodes: ctx.config.execution_episodes,
            steps: u64::from(summary.steps),
            wall_time_s: start.elapsed().as_secs_f64(),
            phases: None,
        });
        Ok(tables)
    }
}

/// SAC or DDPG in the cell's variant: Algorithm 2 ([`crate::ssa::run`]) with the cell's
/// hyperparameters ([`super::hyper::CellHyper`]; the paper's defaults unless the pipeline
/// overrides them). The warm-up is `training.warmup_steps` (the paper's 1000), capped at
/// `training.warmup_max_share` (a tenth) of the cell's expected training steps
/// (`episodes x section steps`) so short budgets still learn. An ablation cell's `learner` sets
/// mu-hat's hidden layers.
pub(crate) struct LearnedRunner {
    pub(crate) algo: Algo,
}

/// What [`LearnedRunner::train`] leaves: the run, the trained agent and its shield.
pub(crate) struct Trained {
    pub(crate) run: crate::ssa::SsaRun,
    pub(crate) agent: Box<dyn Agent>,
    pub(crate) shield: Shield,
    pub(crate) variant: crate::ssa::Variant,
    pub(crate) config: SsaConfig,
}

impl LearnedRunner {
    pub(crate) fn agent(
        &self,
        hyper: &CellHyper,
        seed: u64,
    ) -> Result<Box<dyn Agent>, RunnerError> {
        let backend = hyper.backend();
        match self.algo {
            Algo::Ddpg => crate::agents::ddpg_on(hyper.ddpg_config(), OBS_DIM, seed, backend),
            _ => crate::agents::sac_on(hyper.sac_config(), OBS_DIM, seed, backend),
        }
        .map_err(RunnerError::Failed)
    }
}

impl LearnedRunner {
    /// Algorithm 2 on the cell's section: training, then the cell's execution episodes.
    pub(crate) fn train(
        &self,
        ctx: &CellContext,
        rng: &mut ChaCha8Rng,
    ) -> Result<Trained, RunnerError> {
        use rand_core::Rng;
        let variant = match ctx.config.variant {
            Variant::Drl => crate::ssa::Variant::Drl,
            Variant::Shield => crate::ssa::Variant::Shield,
            Variant::Ssa => crate::ssa::Variant::Ssa,
            Variant::None => {
                return Err(RunnerError::Failed(format!(
                    "{} needs a variant (drl, shield or ssa)",
                    self.algo
                )))
            }
        };
        let hyper = &ctx.config.hyper;
        let mut agent = self.agent(hyper, rng.next_u64())?;
        // A `drl` cell carries no `[shield]`: it steps through the default shield, whose
        // verdicts it ignores.
        let shield = Shield::new(ctx.env, &hyper.shield_config())
            .map_err(|e| RunnerError::Failed(e.to_string()))?;
        let episodes = ctx.config.training_episodes.max(1);
        let mut config =
            hyper.ssa_config(episodes, ctx.config.execution_episodes, ctx.env.n_steps());
        if let Some(learner) = ctx.config.params.learner {
            config.imitation_hidden = learner.hidden(&config.imitation_hidden);
        }
        let stop = || ctx.stop.load(Ordering::Relaxed);
        let mut progress = |n| ctx.episodes_done(n);
        let run = crate::ssa::run(
            agent.as_mut(),
            &shield,
            variant,
            &config,
            rng,
            &stop,
            &mut progress,
        )
        .map_err(|e| match e {
            SsaError::Interrupted => RunnerError::Interrupted,
            e => RunnerError::Failed(e.to_string()),
        })?;
        Ok(Trained {
            run,
            agent,
            shield,
            variant,
            config,
        })
    }
}

impl CellRunner for LearnedRunner {
    fn run(&self, ctx: &CellContext, rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let Trained {
            run,
            shield,
            variant,
            ..
        } = self.train(ctx, rng)?;
        let mut tables = CellTables::default();
        for (phase, results) in [
            (Phase::Training, &run.training),
            (Phase::Execution, &run.execution),
        ] {
            for r in results.iter() {
                push_result(&mut tables, ctx.env, phase, r);
            }
        }
        let steps = |rs: &[EpisodeResult]| rs.iter().map(|r| u64::from(r.summary.steps)).sum();
        tables.timings.push(TimingRow {
            phase: Phase::Training.as_str(),
            episodes: run.training.len() as u32,
            steps: steps(&run.training),
            wall_time_s: run.training_wall_s,
            phases: Some(run.training_phases),
        });
        tables.timings.push(TimingRow {
            phase: Phase::Execution.as_str(),
            episodes: run.execution.len() as u32,
            steps: steps(&run.execution),
            wall_time_s: run.execution_wall_s,
            phases: Some(run.execution_phases),
        });
        if variant != crate::ssa::Variant::Drl {
            super::experiments::add_supervision(&mut tables, &shield);
        }
        Ok(tables)
    }
}

/// One episode's rows: the episode, its recorded steps, its interventions.
pub(crate) fn push_result(
    tables: &mut CellTables,
    env: &TrainEnv,
    phase: Phase,
    r: &EpisodeResult,
) {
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
