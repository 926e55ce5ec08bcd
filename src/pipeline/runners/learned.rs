//! SAC and DDPG cells: Algorithm 2 ([`crate::ssa::run`]) on the cell's section, and the trained
//! actors that transfer and robustness cells execute.
//!
//! Transfer and robustness cells need the trained actor of a (source) section: it is trained once
//! per process and content key (the key of the basic cell that would train it, whose training it
//! reproduces exactly: same RNG seed, budgets, settings) and kept in memory as a checkpoint
//! ([`crate::agents::Agent::checkpoint`]) plus mu-hat; every cell restores a fresh agent from it,
//! so a cell's rows do not depend on which cell trained the actor or on `--jobs`. Separate
//! processes (shards) each train it once.

use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use super::{
    add_supervision, push_result, ssa_error, CellContext, CellRunner, CellTables, Phase,
    RunnerError, TimingRow,
};
use crate::agents::Agent;
use crate::nn::checkpoint::TensorStore;
use crate::nn::Mlp;
use crate::pipeline::cell::{Cell, CellConfig};
use crate::pipeline::sections::CellHyper;
use crate::pipeline::vocabulary::{Algo, Experiment, ExperimentConfig, Variant};
use crate::shield::Shield;
use crate::sim::env::TrainEnv;
use crate::ssa::deployed::{execute_policy, Actions, Disturbance};
use crate::ssa::training::OBS_DIM;
use crate::ssa::SsaConfig;

/// SAC or DDPG in the cell's variant with the cell's hyperparameters ([`CellHyper`]; the
/// paper's defaults unless the pipeline overrides them). The warm-up is
/// `training.warmup_steps` (the paper's 1000), capped at `training.warmup_max_share` (a tenth) of
/// the cell's expected training steps (`episodes x section steps`) so short budgets still learn.
/// An ablation cell's `learner` sets mu-hat's hidden layers.
pub(super) struct LearnedRunner {
    pub(super) algo: Algo,
}

/// What [`LearnedRunner::train`] leaves: the run, the trained agent and its shield.
struct Trained {
    run: crate::ssa::SsaRun,
    agent: Box<dyn Agent>,
    shield: Shield,
    variant: Variant,
    config: SsaConfig,
}

/// The cell's variant: validation gives every learning cell one.
fn variant_of(config: &CellConfig) -> Result<Variant, RunnerError> {
    config.variant.ok_or_else(|| {
        RunnerError::Failed(format!(
            "{} needs a variant (drl, shield or ssa)",
            config.algo
        ))
    })
}

impl LearnedRunner {
    fn agent(&self, hyper: &CellHyper, seed: u64) -> Result<Box<dyn Agent>, RunnerError> {
        let backend = hyper.backend();
        match self.algo {
            Algo::Ddpg => crate::agents::ddpg_on(hyper.ddpg_config(), OBS_DIM, seed, backend),
            _ => crate::agents::sac_on(hyper.sac_config(), OBS_DIM, seed, backend),
        }
        .map_err(RunnerError::Failed)
    }

    /// Algorithm 2 on the cell's section: training, then the cell's execution episodes.
    fn train(&self, ctx: &CellContext, rng: &mut ChaCha8Rng) -> Result<Trained, RunnerError> {
        let variant = variant_of(ctx.config)?;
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
        .map_err(ssa_error)?;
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
        for (phase, results, wall_time_s, phases) in [
            (
                Phase::Training,
                &run.training,
                run.training_wall_s,
                run.training_phases,
            ),
            (
                Phase::Execution,
                &run.execution,
                run.execution_wall_s,
                run.execution_phases,
            ),
        ] {
            for r in results {
                push_result(&mut tables, ctx.env, phase, r);
            }
            tables.timings.push(TimingRow {
                phase: phase.as_str(),
                episodes: results.len() as u32,
                steps: results.iter().map(|r| u64::from(r.summary.steps)).sum(),
                wall_time_s,
                phases: Some(phases),
            });
        }
        if variant.protects() {
            add_supervision(&mut tables, &shield);
        }
        Ok(tables)
    }
}

/// A trained actor, as every cell that deploys it restores it.
struct TrainedActor {
    /// The seed the agent was created with (its exploration and sampling RNG).
    agent_seed: u64,
    checkpoint: TensorStore,
    /// mu-hat where it was the deployed policy.
    mu_hat: Option<Mlp>,
    config: SsaConfig,
}

type Slot = Arc<Mutex<Option<Arc<TrainedActor>>>>;

/// Trained actors of this process by content key.
fn actors() -> &'static Mutex<HashMap<String, Slot>> {
    static ACTORS: OnceLock<Mutex<HashMap<String, Slot>>> = OnceLock::new();
    ACTORS.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The basic cell whose training an actor on `section` reproduces.
fn training_config(config: &CellConfig, section: &str) -> CellConfig {
    CellConfig {
        experiment: Experiment::Basic,
        section: section.to_string(),
        execution_episodes: 0,
        params: ExperimentConfig::default(),
        ..config.clone()
    }
}

/// The actor of the cell's algorithm and variant trained on `section`, trained here unless this
/// process already has it (a cell that needs an actor being trained waits for it).
fn trained_actor(
    ctx: &CellContext,
    algo: Algo,
    section: &str,
) -> Result<Arc<TrainedActor>, RunnerError> {
    let config = training_config(ctx.config, section);
    let key = Cell::new(config.clone()).key;
    let slot = {
        let mut map = actors().lock().unwrap_or_else(|e| e.into_inner());
        Arc::clone(map.entry(key).or_default())
    };
    let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(actor) = slot.as_ref() {
        return Ok(Arc::clone(actor));
    }
    let source = ctx
        .line
        .section(section)
        .map_err(|e| RunnerError::Failed(e.to_string()))?;
    let env = TrainEnv::new(source, ctx.vehicle, &config.env)?;
    let train_ctx = CellContext {
        config: &config,
        section: source,
        vehicle: ctx.vehicle,
        env: &env,
        line: ctx.line,
        stop: ctx.stop,
        progress: ctx.progress,
    };
    // The basic runner's RNG and its first draw, the agent's seed.
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let agent_seed = rng.clone().next_u64();
    let Trained {
        run, agent, config, ..
    } = LearnedRunner { algo }.train(&train_ctx, &mut rng)?;
    let actor = Arc::new(TrainedActor {
        agent_seed,
        checkpoint: agent.checkpoint(),
        mu_hat: run.imitation_deployed.then_some(run.mu_hat),
        config,
    });
    *slot = Some(Arc::clone(&actor));
    Ok(actor)
}

/// One execution of a trained actor: its phase, what proposes the actions, the disturbance.
pub(super) struct Execution {
    pub(super) phase: Phase,
    /// `None`: the trained policy (mu-hat where deployed, else the actor); `Some(a)`: every
    /// action `a` (the noise test).
    pub(super) constant: Option<f64>,
    pub(super) disturbance: Disturbance,
}

/// Executes the actor of `algo` trained on `source` on the cell's section, behind the cell's
/// protection, once per entry of `executions` (each `execution_episodes` episodes).
pub(super) fn execute_trained(
    ctx: &CellContext,
    rng: &mut ChaCha8Rng,
    algo: Algo,
    source: &str,
    executions: &[Execution],
) -> Result<CellTables, RunnerError> {
    let variant = variant_of(ctx.config)?;
    let actor = trained_actor(ctx, algo, source)?;
    let runner = LearnedRunner { algo };
    let mut agent = runner.agent(&ctx.config.hyper, actor.agent_seed)?;
    agent
        .restore(&actor.checkpoint)
        .map_err(RunnerError::Failed)?;
    let shield = Shield::new(ctx.env, &ctx.config.hyper.shield_config())
        .map_err(|e| RunnerError::Failed(e.to_string()))?;
    let stop = || ctx.stop.load(Ordering::Relaxed);
    let episodes = ctx.config.execution_episodes;
    let mut tables = CellTables::default();
    for execution in executions {
        let actions = match execution.constant {
            Some(a) => Actions::Constant(a),
            None => Actions::Trained {
                mu_hat: actor.mu_hat.as_ref(),
            },
        };
        let start = Instant::now();
        let (results, phases) = execute_policy(
            agent.as_mut(),
            &shield,
            variant,
            &actor.config,
            actions,
            execution.disturbance,
            episodes,
            rng,
            &stop,
        )
        .map_err(ssa_error)?;
        let wall_time_s = start.elapsed().as_secs_f64();
        for r in &results {
            push_result(&mut tables, ctx.env, execution.phase, r);
        }
        tables.timings.push(TimingRow {
            phase: execution.phase.as_str(),
            episodes,
            steps: results.iter().map(|r| u64::from(r.summary.steps)).sum(),
            wall_time_s,
            phases: Some(phases),
        });
    }
    if variant.protects() {
        add_supervision(&mut tables, &shield);
    }
    ctx.episodes_done(ctx.total_episodes());
    Ok(tables)
}
