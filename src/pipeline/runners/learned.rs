//! SAC and DDPG cells: Algorithm 2 ([`crate::ssa::run`]) on the cell's section, and the trained
//! actors that transfer and robustness cells execute.
//!
//! Every learned cell writes its trained agent and mu-hat ([`crate::pipeline::saved_model`]).
//! Transfer and robustness cells need the trained actor of a (source) section, keyed by its
//! training (the key of the basic cell that trains it, without execution episodes: same RNG seed,
//! budgets, settings). They deploy, in this order, the one this process already holds, the basic
//! cell's saved model, the one a deploying cell trained and kept under `_models/`, or train it
//! here (once per process, [`super::actor_cache`]) and keep it there; every cell restores a fresh
//! agent from it, so a cell's rows do not depend on where the actor came from or on `--jobs`.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use super::actor_cache::{self, training_config, TrainedActor};
use super::demonstration::demonstration;
use super::{
    add_supervision, push_result, ssa_error, CellContext, CellRunner, CellTables, Phase,
    RunnerError, TimingRow,
};
use crate::agents::Agent;
use crate::baselines::optimal::{
    CostToGo, Objective, OptimalConfig, OptimalError, Solver, TimeLimit,
};
use crate::nn::{Activation, MlpSpec};
use crate::observation::{ObsNormalizer, OBS_DIM};
use crate::pipeline::cell::{Cell, CellConfig};
use crate::pipeline::saved_model::{
    training_cell, SavedModel, TrainedModel, MODELS_DIR, MODEL_FILE,
};
use crate::pipeline::sections::CellHyper;
use crate::pipeline::vocabulary::{Algo, Variant};
use crate::shield::Shield;
use crate::sim::env::{EnvState, TrainEnv};
use crate::ssa::deployed::{execute_policy, Actions, Disturbance};
use crate::ssa::searching_tree::LeafValue;
use crate::ssa::settings::TreeLeafValue;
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
    agent_seed: u64,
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

/// Algorithm 2's settings for the cell (an ablation cell's `learner` sets mu-hat's layers).
fn ssa_config(ctx: &CellContext) -> SsaConfig {
    let episodes = ctx.config.training_episodes.max(1);
    let mut config =
        ctx.config
            .hyper
            .ssa_config(episodes, ctx.config.execution_episodes, ctx.env.n_steps());
    if let Some(learner) = ctx.config.params.learner {
        config.imitation_hidden = learner.hidden(&config.imitation_hidden);
    }
    config
}

/// `ssa.tree.leaf_value = "optimal"` for an `ssa` cell: the DP of the cell's environment with
/// the reward's per-step terms as its objective, at the price of time of its optimum at the
/// schedule (the fastest run's where the schedule is below it); `None` otherwise.
fn leaf_value(
    ctx: &CellContext,
    variant: Variant,
) -> Result<Option<Arc<dyn LeafValue>>, RunnerError> {
    if variant != Variant::Ssa || ctx.config.hyper.config().ssa.leaf_value == TreeLeafValue::None {
        return Ok(None);
    }
    let failed = |e: OptimalError| RunnerError::Failed(format!("ssa.tree.leaf_value: {e}"));
    let config = OptimalConfig {
        env: ctx.config.env.clone(),
        objective: Objective::Reward,
        ..OptimalConfig::default()
    };
    let solver = Solver::new(ctx.section, ctx.vehicle, &config).map_err(failed)?;
    let solved = match solver.solve(config.rules, config.time) {
        Err(OptimalError::Infeasible { .. }) => solver.solve(config.rules, TimeLimit::MinimumTime),
        solved => solved,
    }
    .map_err(failed)?;
    let cost = CostToGo::new(solver, config.rules, solved.lambda_kwh_per_s);
    Ok(Some(Arc::new(RewardToGo(cost))))
}

/// The reward to go of [`leaf_value`]: the DP's cost to go, negated.
#[derive(Debug)]
struct RewardToGo(CostToGo);

impl LeafValue for RewardToGo {
    fn value(&self, state: &EnvState) -> Option<f64> {
        self.0.at(state).map(|cost| -cost)
    }
}

/// mu-hat's shape under `config` (what [`crate::ssa::MlpActor`] builds).
fn mu_hat_spec(config: &SsaConfig) -> MlpSpec {
    MlpSpec {
        input: OBS_DIM,
        hidden: config.imitation_hidden.clone(),
        output: 1,
        output_activation: Activation::Tanh,
    }
}

impl LearnedRunner {
    fn agent(&self, hyper: &CellHyper, seed: u64) -> Result<Box<dyn Agent>, RunnerError> {
        let backend = hyper.backend();
        match self.algo {
            Algo::Ddpg => {
                crate::agents::ddpg_on(hyper.config().ddpg.clone(), OBS_DIM, seed, backend)
            }
            _ => crate::agents::sac_on(hyper.config().sac.clone(), OBS_DIM, seed, backend),
        }
        .map_err(RunnerError::Failed)
    }

    /// Algorithm 2 on the cell's section: training, then the cell's execution episodes.
    fn train(&self, ctx: &CellContext, rng: &mut ChaCha8Rng) -> Result<Trained, RunnerError> {
        let variant = variant_of(ctx.config)?;
        let hyper = &ctx.config.hyper;
        let agent_seed = rng.next_u64();
        let mut agent = self.agent(hyper, agent_seed)?;
        // A `drl` cell carries no `[shield]`: it steps through the default shield, whose
        // verdicts it ignores.
        let shield = Shield::new(ctx.env, &hyper.config().shield)
            .map_err(|e| RunnerError::Failed(e.to_string()))?;
        let mut config = ssa_config(ctx);
        if variant == Variant::Ssa {
            config.demonstration = demonstration(ctx, &shield, agent_seed)?;
        }
        config.leaf_value = leaf_value(ctx, variant)?;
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
            agent_seed,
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
            agent,
            agent_seed,
            shield,
            variant,
            ..
        } = self.train(ctx, rng)?;
        let mut tables = CellTables {
            model: Some(TrainedModel::new(
                SavedModel {
                    agent_seed,
                    agent: agent.checkpoint(),
                    mu_hat: run.imitation_deployed.then(|| run.mu_hat.clone()),
                },
                &training_cell(ctx.config),
                ObsNormalizer::new(ctx.env),
            )),
            ..CellTables::default()
        };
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

/// The actor of the cell's algorithm and variant trained on `section`: the one this process
/// holds ([`actor_cache`]), else the source's saved model, else trained here.
fn trained_actor(
    ctx: &CellContext,
    algo: Algo,
    section: &str,
) -> Result<Arc<TrainedActor>, RunnerError> {
    let config = training_config(ctx.config, section);
    let training = Cell::new(config.clone());
    let key = training.key.clone();
    actor_cache::get_or_make(&key, || {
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
            results: ctx.results,
            stop: ctx.stop,
            progress: ctx.progress,
        };
        match saved_source(ctx.results, &training, &ssa_config(&train_ctx))? {
            Some(actor) => Ok(actor),
            None => train_source(&train_ctx, algo, training),
        }
    })
}

/// Where a trained source may already be: the model of the basic cell that trains it, else the
/// one a deploying cell trained before.
fn source_model_paths(results: &Path, training: &Cell) -> [PathBuf; 2] {
    [
        results
            .join(training.config.partition_dir())
            .join(MODEL_FILE),
        results
            .join(MODELS_DIR)
            .join(format!("{}.safetensors", training.key)),
    ]
}

/// The source's saved model where one exists for `training`; a file that does not match (other
/// shapes, truncated) fails the cell, naming the file.
fn saved_source(
    results: &Path,
    training: &Cell,
    config: &SsaConfig,
) -> Result<Option<TrainedActor>, RunnerError> {
    let spec = mu_hat_spec(config);
    let [basic, trained_here] = source_model_paths(results, training);
    let found = match SavedModel::read_if_for(&basic, &training.key, &spec) {
        Ok(Some(m)) => Some(m),
        Ok(None) if trained_here.exists() => {
            Some(SavedModel::read(&trained_here, &training.key, &spec))
                .transpose()
                .map_err(|e| RunnerError::Failed(e.to_string()))?
        }
        Ok(None) => None,
        Err(e) => return Err(RunnerError::Failed(e.to_string())),
    };
    Ok(found.map(|m| TrainedActor {
        agent_seed: m.agent_seed,
        checkpoint: m.agent,
        mu_hat: m.mu_hat,
        config: config.clone(),
    }))
}

/// Trains the source as its basic cell would and keeps its model under `_models/`, so no other
/// process or later run trains it again.
fn train_source(
    train_ctx: &CellContext,
    algo: Algo,
    training: Cell,
) -> Result<TrainedActor, RunnerError> {
    // The basic runner's RNG, whose first draw is the agent's seed.
    let mut rng = ChaCha8Rng::seed_from_u64(train_ctx.config.seed);
    let Trained {
        run,
        agent,
        agent_seed,
        config,
        ..
    } = LearnedRunner { algo }.train(train_ctx, &mut rng)?;
    let model = TrainedModel::new(
        SavedModel {
            agent_seed,
            agent: agent.checkpoint(),
            mu_hat: run.imitation_deployed.then_some(run.mu_hat),
        },
        &training,
        ObsNormalizer::new(train_ctx.env),
    );
    let [_, path] = source_model_paths(train_ctx.results, &training);
    model
        .write(&path)
        .map_err(|e| RunnerError::Failed(e.to_string()))?;
    Ok(TrainedActor {
        agent_seed,
        checkpoint: model.model.agent,
        mu_hat: model.model.mu_hat,
        config,
    })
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
    let shield = Shield::new(ctx.env, &ctx.config.hyper.config().shield)
        .map_err(|e| RunnerError::Failed(e.to_string()))?;
    let stop = || ctx.stop.load(Ordering::Relaxed);
    let episodes = ctx.config.execution_episodes;
    // The tree's leaf value is the deploying cell's section's, not the source's.
    let config = SsaConfig {
        leaf_value: leaf_value(ctx, variant)?,
        ..actor.config.clone()
    };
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
            &config,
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

#[cfg(test)]
mod tests {
    use super::super::demonstration::{dart_run, spread_extra_s, Expert};
    use super::*;
    use crate::baselines::optimal::OnTimePrice;
    use crate::sim::line::Line;

    #[test]
    fn a_spread_demonstration_is_even_and_centred_on_the_schedule() {
        assert_eq!(spread_extra_s(5, 4.0), [-4.0, -2.0, 0.0, 2.0, 4.0]);
        let twenty = spread_extra_s(20, 5.0);
        assert_eq!((twenty[0], twenty[19]), (-5.0, 5.0));
        assert!(twenty
            .windows(2)
            .all(|w| (w[1] - w[0] - 10.0 / 19.0).abs() < 1e-12));
    }

    /// DART runs reach the stop behind the shield, drive noisy actions, are labelled with the
    /// feedback policy's own, and are a function of the seed; without noise they are that policy.
    #[test]
    fn a_dart_run_drives_noise_and_keeps_the_feedback_policys_labels() {
        let line = Line::shipped();
        let section = line.section("up-4").unwrap();
        let config = OptimalConfig::default();
        let solver = Solver::new(section, line.vehicle(), &config).unwrap();
        let profile = solver.solve(config.rules, config.time).unwrap();
        let feedback = Expert::Feedback(solver.feedback(config.rules, profile.lambda_kwh_per_s));
        let env = crate::sim::env::TrainEnv::new(section, line.vehicle(), &config.env).unwrap();
        let shield = Shield::new(&env, &crate::shield::ShieldConfig::default()).unwrap();
        let run = |noise, seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            dart_run(&shield, &feedback, noise, &mut rng).unwrap()
        };
        let noisy = run(0.05, 1);
        let targets = noisy.targets.as_ref().unwrap();
        assert_eq!(noisy.actions.len(), env.n_steps() as usize);
        let moved = noisy
            .actions
            .iter()
            .zip(targets)
            .filter(|(a, t)| a != t)
            .count();
        assert!(moved > noisy.actions.len() / 2, "{moved}");
        assert_eq!(run(0.05, 1), noisy);
        assert_ne!(run(0.05, 2), noisy);
        // Without noise the labels are the executed actions: the policy's, or the shield's
        // replacement where it rejects one (the DP knows the limits, not the braking curve).
        let clean = run(0.0, 1);
        let mut s = shield.initial_state();
        let executed: Vec<f64> = clean
            .actions
            .iter()
            .map(|&a| {
                let decision = shield.decide(&s, a).unwrap();
                s = decision.checked.next;
                decision.action
            })
            .collect();
        assert_eq!(Some(&executed), clean.targets.as_ref());
    }

    /// `tree_leaf_value = "optimal"`, on the state where `kept-sections/`'s down-6 seed 1 lost
    /// its energy (2.45 times the optimum): its execution's first ten actions (steps.parquet)
    /// bring it to 378 m at 19.40 m/s, 0.04 m/s under the 70 km/h limit on the down-gradient,
    /// where the shield rejects its clone's coasting. The paper's tree (execution width 1,
    /// discount 0.9, leaves at the next update; the DP's feedback policy proposing in place of
    /// the clone) brakes at 0.9 or more there (that run, with its clone, at 1.0): the brake's
    /// regeneration is the best reward at the root, and the traction that wins the speed back
    /// comes later, discounted. With the DP's reward to go at the leaves, or without the
    /// discount, the tree brakes only as much as the limit needs, and keeps the speed.
    #[test]
    fn the_dp_leaf_value_charges_a_brake_for_the_speed_it_loses() {
        use crate::ssa::searching_tree::{
            search, DepthRule, PerState, SearchConfig, SearchParams, SearchRequest,
        };
        let line = Line::shipped();
        let section = line.section("down-6").unwrap();
        let env_config = crate::sim::env::EnvConfig {
            coast_band: 0.01,
            reward: crate::sim::reward::RewardWeights {
                step_speed: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        let env = TrainEnv::new(section, line.vehicle(), &env_config).unwrap();
        let shield = Shield::new(&env, &crate::shield::ShieldConfig::default()).unwrap();
        let mut s = shield.initial_state();
        for a in [
            1.0,
            1.0,
            0.9999993443489075,
            0.9858754277229309,
            0.05061698332428932,
            0.022709473967552185,
            0.013332182541489601,
            0.001227899338118732,
            -0.007288156542927027,
            -0.012616432271897793,
        ] {
            let decision = shield.decide(&s, a).unwrap();
            assert!(decision.intervention.is_none());
            s = decision.checked.next;
        }
        assert_eq!((s.env.step, (s.env.vel_mps * 100.0).round()), (10, 1940.0));
        assert!(shield.decide(&s, 0.0).unwrap().intervention.is_some());

        let energy = OptimalConfig {
            env: env_config.clone(),
            ..OptimalConfig::default()
        };
        let solver = Solver::new(section, line.vehicle(), &energy).unwrap();
        let profile = solver.solve(energy.rules, energy.time).unwrap();
        let feedback = solver.feedback(energy.rules, profile.lambda_kwh_per_s);
        let mut expert: Policy = PerState(Box::new(|s| feedback.action(s).unwrap_or(0.0)));
        let reward = OptimalConfig {
            objective: Objective::Reward,
            ..energy.clone()
        };
        let reward_solver = Solver::new(section, line.vehicle(), &reward).unwrap();
        let lambda = reward_solver
            .solve(reward.rules, reward.time)
            .unwrap()
            .lambda_kwh_per_s;
        let to_go = RewardToGo(CostToGo::new(reward_solver, reward.rules, lambda));

        let candidates = shield.safe_actions(&s);
        type Policy<'a> = PerState<Box<dyn FnMut(&EnvState) -> f64 + 'a>>;
        let choose = |discount, leaf_value: Option<&dyn LeafValue>, proposer: &mut Policy| {
            let tree = SearchConfig::new(&SearchParams {
                width: 1,
                discount,
                depth: DepthRule::NextUpdate { t_up: 5 },
            })
            .unwrap();
            let request = SearchRequest {
                leaf_value,
                ..SearchRequest::new(&s.env, s.q, &candidates, 10)
            };
            let mut rng = ChaCha8Rng::seed_from_u64(0);
            search(&env, &tree, &shield, proposer, &mut rng, &request)
                .unwrap()
                .action
        };
        let paper = choose(0.9, None, &mut expert);
        assert!(paper <= -0.9, "{paper} of {candidates:?}");
        let next = |a| env.transition(&s.env, a).unwrap().next.vel_mps;
        let to_go: Option<&dyn LeafValue> = Some(&to_go);
        // Measured: -0.1 each, the mildest brake the limit allows. With the DP as the proposer
        // either change alone is enough: the children's traction that wins the speed back is
        // within the horizon, and only the discount hid it.
        for (discount, leaf_value) in [(1.0, to_go), (0.9, to_go), (1.0, None)] {
            let valued = choose(discount, leaf_value, &mut expert);
            assert!(valued > -0.5, "{discount}: {valued} of {candidates:?}");
            assert!(next(valued) > next(paper) + 1.0);
        }
        // A proposer whose every child the shield rejects (that run's clone proposed traction
        // right after the brake, which the switching clause forbids) prunes every tree: the
        // paper's fallback is the best one-step reward, full braking, whatever the discount;
        // with the leaf value the roots are scored as leaves.
        let mut traction: Policy = PerState(Box::new(|_| 0.8));
        assert_eq!(choose(1.0, None, &mut traction), -1.0);
        let valued = choose(1.0, to_go, &mut traction);
        assert!(valued > -0.5, "{valued} of {candidates:?}");
    }

    /// What `demonstration_expert = "on-time"` does, and what it costs: with the screens' noise
    /// (0.1) the fixed price's DART copies arrive late (each noisy step that cost time stays
    /// lost), the on-time expert's within 2 s of the profile's arrival, closer on average; but
    /// its copies buy the time back with energy, more than the fixed price's copies spend, on the
    /// tenth screen's sections (ten seeds each; measured: down-2 fixed +2.7 to +10.3 s late at
    /// 25.1 kWh net, on-time -1.4 to +0.2 s at 28.1; down-7 -4.8 against -3.1 kWh, the
    /// profile -5.8; the screen's clones inherit it). `on-time-interpolated` spends less than
    /// `on-time` on each section and arrives within 2 s too, but keeps most of its premium over
    /// the fixed price (measured, means of ten: down-2 -0.12 s at 27.5 kWh, down-7 -0.27 s at
    /// -3.6): that premium is the price of the lost time itself, not the ladder's overshoot.
    #[test]
    fn on_time_dart_copies_keep_to_the_schedule_at_a_price() {
        let line = Line::shipped();
        let config = OptimalConfig::default();
        for id in ["down-2", "down-5", "down-6", "down-7", "up-4"] {
            let section = line.section(id).unwrap();
            let solver = Solver::new(section, line.vehicle(), &config).unwrap();
            let profile = solver.solve(config.rules, config.time).unwrap();
            let (lambda, arrival_s) = (profile.lambda_kwh_per_s, profile.running_time_s());
            let env = TrainEnv::new(section, line.vehicle(), &config.env).unwrap();
            let shield = Shield::new(&env, &crate::shield::ShieldConfig::default()).unwrap();
            // (s late, kWh net) of each seed's copy, driven behind the shield.
            let copies = |expert: &Expert<'_>| -> Vec<(f64, f64)> {
                (1..=10)
                    .map(|seed| {
                        let mut rng = ChaCha8Rng::seed_from_u64(seed);
                        let run = dart_run(&shield, expert, 0.1, &mut rng).unwrap();
                        let (mut s, mut kwh) = (shield.initial_state(), 0.0);
                        for &a in &run.actions {
                            let checked = shield.decide(&s, a).unwrap().checked;
                            kwh += checked.step.energy_traction_kwh - checked.step.energy_regen_kwh;
                            s = checked.next;
                        }
                        assert!(s.env.done);
                        (s.env.time_s - arrival_s, kwh)
                    })
                    .collect()
            };
            let fixed = copies(&Expert::Feedback(solver.feedback(config.rules, lambda)));
            let on_time_at = |price| {
                copies(&Expert::OnTime(solver.on_time_feedback(
                    config.rules,
                    lambda,
                    arrival_s,
                    price,
                )))
            };
            let on_time = on_time_at(OnTimePrice::Rung);
            let interpolated = on_time_at(OnTimePrice::Interpolated);
            let mean = |v: &[(f64, f64)], of: fn(&(f64, f64)) -> f64| {
                v.iter().map(of).sum::<f64>() / v.len() as f64
            };
            let (abs_late_s, net_kwh) = (|c: &(f64, f64)| c.0.abs(), |c: &(f64, f64)| c.1);
            assert!(on_time.iter().all(|c| c.0.abs() < 2.0), "{id}: {on_time:?}");
            assert!(
                mean(&on_time, abs_late_s) < mean(&fixed, abs_late_s),
                "{id}: {fixed:?}"
            );
            assert!(
                mean(&on_time, net_kwh) > mean(&fixed, net_kwh),
                "{id}: on time {on_time:?}, fixed {fixed:?}"
            );
            // The interpolated price wins the same time back for less: the ladder's rung
            // overshoots to its own time to go.
            assert!(
                interpolated.iter().all(|c| c.0.abs() < 2.0),
                "{id}: {interpolated:?}"
            );
            assert!(
                mean(&interpolated, net_kwh) < mean(&on_time, net_kwh),
                "{id}: interpolated {interpolated:?}, on time {on_time:?}"
            );
            eprintln!(
                "{id}: late (s) / net (kWh), mean of 10: fixed {:+.2} / {:.2}, on-time {:+.2} / \
                 {:.2}, interpolated {:+.2} / {:.2}",
                mean(&fixed, |c| c.0),
                mean(&fixed, net_kwh),
                mean(&on_time, |c| c.0),
                mean(&on_time, net_kwh),
                mean(&interpolated, |c| c.0),
                mean(&interpolated, net_kwh),
            );
        }
    }

    /// What the spread is for: the DP's profiles at its running times arrive at distinct times,
    /// so mu-hat is shown more than one path (up-4: 9.5 s of slack before the schedule).
    #[test]
    fn spread_profiles_arrive_at_distinct_times_in_order() {
        let line = Line::shipped();
        let config = OptimalConfig::default();
        let solver = Solver::new(line.section("up-4").unwrap(), line.vehicle(), &config).unwrap();
        let times: Vec<f64> = spread_extra_s(3, 4.0)
            .into_iter()
            .map(|extra_s| {
                let solved = solver.solve(config.rules, TimeLimit::Scheduled { extra_s });
                solved.unwrap().episode.summary.running_time_s
            })
            .collect();
        assert!(times.windows(2).all(|w| w[1] > w[0] + 2.0), "{times:?}");
    }
}
