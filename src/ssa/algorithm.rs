//! Algorithm 2 (`alg:SSA`, section III) as a loop: the training episodes of one off-policy agent
//! behind the variant's protection, D-hat and mu-hat's behaviour cloning for `ssa`, then the
//! choice of the deployed policy and its execution episodes ([`super::execution`]). [`run`]
//! reads top to bottom as the paper's algorithm; [`Trainer`] holds what lives across its
//! episodes.

use std::time::Instant;

use ndarray::ArrayView2;
use rand_chacha::ChaCha8Rng;

use super::additional_actor::{
    bc_update, deployment_check, imitation_errors, noise_floors, policy_errors, BestTrajectories,
    DeploymentCheck, Trajectory, TrajectoryErrors,
};
use super::execution::{execute_episodes, fresh_episode_check};
use super::mu_hat::MlpActor;
use super::phases::{Phase, PhaseTimes};
use super::proposers::{execution_search, AgentProposer, DeployedPolicy, DeployedProposer};
use super::protection::{Loop, Protected};
use super::records::{
    EpisodeResult, FreshEpisodeCheck, ImitationStatus, LearningStats, PolicyChoice, SsaRun,
    StepDetail,
};
use super::searching_tree::SearchConfig;
use super::training::TrainingError;
use super::{demonstration, SsaConfig, SsaError, Variant};
use crate::agents::{Agent, Experience};
use crate::nn::MlpCache;
use crate::observation::OBS_DIM;
use crate::shield::{Shield, ShieldState};

/// Runs Algorithm 2: `config.training.episodes` training episodes, then the execution episodes.
/// `stop` is polled between episodes; `progress` gets the number of finished episodes.
pub fn run(
    agent: &mut dyn Agent,
    shield: &Shield,
    variant: Variant,
    config: &SsaConfig,
    rng: &mut ChaCha8Rng,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(u64),
) -> Result<SsaRun, SsaError> {
    check_inputs(&*agent, config)?;
    // Initialise θ, φ (the agent's) and θ̂ (mu-hat); the post-posed shield FS_sh is `shield`.
    let mut trainer = Trainer::new(agent, shield, variant, config, rng);
    // Not in the paper: a demonstration in D-hat before the first episode.
    trainer.seed_d_hat()?;
    // While j <= J: repeat the steps until the environment is reset.
    let mut phases = PhaseTimes::default();
    let start = Instant::now();
    let training = trainer.train(&mut phases, stop, progress)?;
    let training_wall_s = start.elapsed().as_secs_f64();
    // Ensure the safe policy θ̂_sa: mu-hat where it passed the deployment check (and its
    // confirmation), else the actor.
    let tree = execution_search(&config.search);
    let (imitation, fresh_episode) = trainer.final_check(&tree, &mut phases)?;
    let imitation_deployed = imitation.as_ref().is_some_and(|c| c.deploy)
        && fresh_episode.as_ref().is_none_or(|f| f.deploy);
    // Then execute θ̂_sa behind the same protection (section IV's execution episodes).
    let start = Instant::now();
    let (execution, execution_phases) =
        trainer.execute(imitation_deployed, &tree, stop, progress)?;
    Ok(SsaRun {
        training,
        execution,
        imitation_deployed,
        mu_hat: trainer.mu_hat.net,
        imitation,
        fresh_episode,
        training_wall_s,
        execution_wall_s: start.elapsed().as_secs_f64(),
        training_phases: phases,
        execution_phases,
    })
}

/// What [`run`] refuses to start with: invalid training settings, an agent that does not observe
/// [`OBS_DIM`] numbers, an overspeed penalty that is not a finite non-negative number.
fn check_inputs(agent: &dyn Agent, config: &SsaConfig) -> Result<(), SsaError> {
    config.training.check()?;
    if agent.obs_dim() != OBS_DIM {
        return Err(TrainingError::ObsDim {
            agent: agent.obs_dim(),
        }
        .into());
    }
    if !(config.overspeed_penalty.is_finite() && config.overspeed_penalty >= 0.0) {
        return Err(SsaError::Penalty(config.overspeed_penalty));
    }
    Ok(())
}

/// What lives across Algorithm 2's training episodes: the agent (θ, φ and the replay buffer D),
/// mu-hat (θ̂) and D-hat, the protection, and the step count t.
struct Trainer<'a> {
    agent: &'a mut dyn Agent,
    lp: Loop<'a>,
    config: &'a SsaConfig,
    mu_hat: MlpActor,
    d_hat: BestTrajectories,
    actor_lr: f32,
    /// Steps over all training episodes so far.
    total_steps: u64,
    /// The tree's activations, kept across steps: a fresh cache per search costs page faults.
    tree_cache: MlpCache,
    /// `ssa`: the deployment check after the last episode.
    last_check: Option<DeploymentCheck>,
}

/// One training episode in progress: its record, its trajectory tr_j and its diagnostics.
struct TrainingEpisode {
    result: EpisodeResult,
    /// Keep the per-step records (every `record_every`-th episode).
    keep_steps: bool,
    trajectory: Trajectory,
    learning: LearningStats,
    /// `gamma^t` of the next step.
    discount: f64,
}

impl<'a> Trainer<'a> {
    fn new(
        agent: &'a mut dyn Agent,
        shield: &'a Shield,
        variant: Variant,
        config: &'a SsaConfig,
        rng: &'a mut ChaCha8Rng,
    ) -> Trainer<'a> {
        let actor_lr = agent.actor_lr();
        let mu_hat = MlpActor::new(OBS_DIM, &config.imitation_hidden, actor_lr, rng);
        let d_hat = BestTrajectories::new(&config.imitation);
        Trainer {
            agent,
            lp: Loop::of(shield, variant, rng, config),
            config,
            mu_hat,
            d_hat,
            actor_lr,
            total_steps: 0,
            tree_cache: MlpCache::new(),
            last_check: None,
        }
    }

    /// `ssa` with a demonstration: each run, driven behind the shield, is offered to D-hat (or
    /// pinned there) before the first episode.
    fn seed_d_hat(&mut self) -> Result<(), SsaError> {
        let (Variant::Ssa, Some(demo)) = (self.lp.variant, &self.config.demonstration) else {
            return Ok(());
        };
        for run in &demo.runs {
            if let Some(trajectory) = demonstration::drive(&self.lp, run)? {
                if demo.kept {
                    self.d_hat.pin(trajectory);
                } else {
                    self.d_hat.offer(trajectory);
                }
            }
        }
        Ok(())
    }

    /// The training episodes `j = 0..J`, `stop` polled before each and `progress` told after.
    fn train(
        &mut self,
        phases: &mut PhaseTimes,
        stop: &dyn Fn() -> bool,
        progress: &mut dyn FnMut(u64),
    ) -> Result<Vec<EpisodeResult>, SsaError> {
        let episodes = self.config.training.episodes;
        let mut training = Vec::with_capacity(episodes as usize);
        for episode in 0..episodes {
            if stop() {
                return Err(SsaError::Interrupted);
            }
            training.push(self.episode(episode, phases)?);
            progress(u64::from(episode) + 1);
        }
        Ok(training)
    }

    /// One training episode: Algorithm 2's `repeat ... until the environment is reset`.
    fn episode(
        &mut self,
        episode: u32,
        phases: &mut PhaseTimes,
    ) -> Result<EpisodeResult, SsaError> {
        self.agent.reset_episode();
        let every = self.config.record_every;
        let mut ep = TrainingEpisode {
            result: EpisodeResult::new(true, episode),
            keep_steps: every > 0 && episode.is_multiple_of(every),
            trajectory: Trajectory::new(OBS_DIM, u64::from(episode)),
            learning: LearningStats::new(),
            discount: 1.0,
        };
        let mut s = self.lp.shield.initial_state();
        while !s.env.done {
            // Observe state s and get an action a by `eq:OUnoise` or `eq:Ganoise`.
            let obs = self.lp.norm.observe(&s.env);
            let get_action = Instant::now();
            let proposed = phases.time(Phase::Policy, || {
                f64::from(self.agent.explore(&obs)).clamp(-1.0, 1.0)
            });
            // FS_sh checks a: a_sa = a if it is safe, else Algorithm 1's choice.
            let choice = self.protect(&s, proposed, phases)?;
            let get_action_s = get_action.elapsed().as_secs_f64();
            // Execute a_sa and observe s', d and r.
            let (checked, detail) =
                self.lp
                    .execute(&s, proposed, choice.executed, get_action_s, phases)?;
            // D <- D ∪ (s, a, r, s', d); the step joins tr_j and the episode's records.
            let overspeed_ends = phases.time(Phase::Bookkeeping, || {
                self.remember(&mut ep, &s, &obs, choice, detail)
            })?;
            s = checked.next;
            self.total_steps += 1;
            // Update the basic networks, then mu-hat.
            self.update(&mut ep.learning, phases);
            if overspeed_ends {
                break;
            }
        }
        Ok(self.end_episode(ep, s.env.done, phases))
    }

    /// The exploring agent's proposal `proposed` from `s` through the protection, the agent
    /// looking ahead in the tree.
    fn protect(
        &mut self,
        s: &ShieldState,
        proposed: f64,
        phases: &mut PhaseTimes,
    ) -> Result<Protected, SsaError> {
        let mut proposer = AgentProposer {
            agent: &mut *self.agent,
            norm: self.lp.norm,
            cache: std::mem::take(&mut self.tree_cache),
        };
        let tree = &self.config.search;
        let choice = self
            .lp
            .protect(&mut proposer, tree, s, proposed, self.total_steps, phases);
        self.tree_cache = proposer.cache;
        choice
    }

    /// One executed step's bookkeeping: `(s, a_sa, r, s', d)` into the replay buffer D (`drl`: an
    /// overspeed is penalised and ends the episode; with `store_rejected` the rejected action
    /// too, as a penalised terminal transition), the learning diagnostics, the step into tr_j
    /// (`ssa`) and into the episode's record. Whether the episode ends here.
    fn remember(
        &mut self,
        ep: &mut TrainingEpisode,
        s: &ShieldState,
        obs: &[f32],
        choice: Protected,
        detail: StepDetail,
    ) -> Result<bool, SsaError> {
        let config = self.config;
        let step = &detail.step;
        let overspeed_ends = self.lp.variant == Variant::Drl && step.overspeed;
        let mut reward = step.reward.total;
        if overspeed_ends {
            reward -= config.overspeed_penalty;
        }
        let scale = f64::from(config.training.reward_scale);
        if s.env.step == 0 {
            ep.learning.q_start = f64::from(self.agent.q_value(obs, choice.executed as f32));
        }
        ep.learning.discounted_return += ep.discount * reward * scale;
        ep.discount *= f64::from(self.agent.gamma());
        self.agent.remember(&Experience {
            obs: obs.to_vec(),
            action: choice.executed as f32,
            reward: (reward * scale) as f32,
            next_obs: self.lp.norm.observe(&step.next).to_vec(),
            done: step.terminal || overspeed_ends,
        });
        if config.store_rejected && choice.intervention.is_some() {
            let rejected = self.lp.env.transition(&s.env, detail.proposed)?;
            let r = rejected.reward.total - config.overspeed_penalty;
            self.agent.remember(&Experience {
                obs: obs.to_vec(),
                action: detail.proposed as f32,
                reward: (r * scale) as f32,
                next_obs: self.lp.norm.observe(&rejected.next).to_vec(),
                done: true,
            });
        }
        if self.lp.variant == Variant::Ssa {
            let shield = self.lp.shield;
            let noise_free = noise_free_action(shield, &*self.agent, s, obs, choice.executed);
            let r = step.reward.total;
            ep.trajectory
                .push(obs, choice.executed as f32, noise_free, r);
        }
        ep.result
            .add_step(detail, choice.intervention, ep.keep_steps);
        Ok(overspeed_ends)
    }

    /// Algorithm 2's updates after a step: the agent's every `t_up` steps after the
    /// warm-up (`eq:ytarget`, `eq:qtarget`, the actor's gradient, the soft updates), and for
    /// `ssa` then mu-hat's behaviour cloning on D-hat (`eq:addup`) where the imitation settings
    /// ask for it after that many agent updates.
    fn update(&mut self, learning: &mut LearningStats, phases: &mut PhaseTimes) {
        let t = &self.config.training;
        if !(self.total_steps > t.warmup_steps && self.total_steps.is_multiple_of(t.t_up)) {
            return;
        }
        learning.add(&phases.time(Phase::AgentUpdate, || self.agent.update()));
        let imitation = &self.config.imitation;
        if self.lp.variant == Variant::Ssa && imitation.updates_after(phases.agent_updates) {
            let (mu_hat, d_hat, rng) = (&mut self.mu_hat, &self.d_hat, &mut *self.lp.rng);
            phases.time(Phase::BcUpdate, || {
                bc_update(mu_hat, d_hat, imitation, self.actor_lr, rng)
            });
        }
    }

    /// The end of a training episode: `ssa` offers a finished trajectory to D-hat
    /// (`eq:bestmemory`) and runs the deployment check, which the episode records.
    fn end_episode(
        &mut self,
        mut ep: TrainingEpisode,
        finished: bool,
        phases: &mut PhaseTimes,
    ) -> EpisodeResult {
        if self.lp.variant == Variant::Ssa {
            if finished {
                self.d_hat.offer(ep.trajectory);
            }
            let check = phases.time(Phase::DeploymentCheck, || self.check_deployment());
            ep.result.imitation = Some(ImitationStatus::new(&check, self.d_hat.len()));
            if check.deploy {
                ep.result.deployed = PolicyChoice::MuHat;
            }
            self.last_check = Some(check);
        }
        ep.result.learning = Some(ep.learning.finish());
        ep.result
    }

    /// `ssa`: the deployment check at the end of training (the last episode's: nothing changed
    /// since) and, where it passed and the imitation settings ask for it, its confirmation on
    /// a fresh episode of each candidate behind the execution `tree`.
    fn final_check(
        &mut self,
        tree: &SearchConfig,
        phases: &mut PhaseTimes,
    ) -> Result<(Option<DeploymentCheck>, Option<FreshEpisodeCheck>), SsaError> {
        if self.lp.variant != Variant::Ssa {
            return Ok((None, None));
        }
        let check = match self.last_check.take() {
            Some(check) => check,
            None => self.check_deployment(),
        };
        let fresh = if check.deploy && self.config.imitation.fresh_episode_check() {
            let (lp, mu_hat, agent) = (&mut self.lp, &self.mu_hat, &*self.agent);
            let fresh = phases.time(Phase::FreshEpisodeCheck, || {
                fresh_episode_check(lp, mu_hat, agent, tree)
            })?;
            Some(fresh)
        } else {
            None
        };
        Ok((Some(check), fresh))
    }

    /// The execution episodes of the deployed policy (mu-hat where `mu_hat_deployed`, else the
    /// actor's deterministic action) behind the protection and the execution `tree`; `progress`
    /// counts on from the training episodes.
    fn execute(
        &mut self,
        mu_hat_deployed: bool,
        tree: &SearchConfig,
        stop: &dyn Fn() -> bool,
        progress: &mut dyn FnMut(u64),
    ) -> Result<(Vec<EpisodeResult>, PhaseTimes), SsaError> {
        let mut deployed = DeployedProposer {
            policy: if mu_hat_deployed {
                DeployedPolicy::MuHat(&self.mu_hat.net)
            } else {
                DeployedPolicy::Actor(&*self.agent)
            },
            norm: self.lp.norm,
            cache: MlpCache::new(),
        };
        let proposal = |d: &DeployedProposer, obs: &[f32]| d.act(obs);
        let trained = self.config.training.episodes;
        execute_episodes(
            &mut self.lp,
            &mut deployed,
            tree,
            self.config.execution_episodes,
            &proposal,
            stop,
            &mut |episode| progress(u64::from(trained + episode) + 1),
        )
    }

    /// The deployment check on D-hat: mu-hat's errors against the actor's deterministic action's
    /// (one batched forward per trajectory each) and the noise floors.
    fn check_deployment(&mut self) -> DeploymentCheck {
        let (agent, d_hat) = (&*self.agent, &self.d_hat);
        let mut cache = MlpCache::new();
        let actor = policy_errors(d_hat, |obs, out| {
            let rows =
                ArrayView2::from_shape((obs.len() / 3, 3), obs).expect("row-major observations");
            out.extend(
                agent
                    .greedy_batch(rows, &mut cache)
                    .iter()
                    .map(|a| a.clamp(-1.0, 1.0)),
            );
        });
        let errors = TrajectoryErrors {
            mu_hat: imitation_errors(&mut self.mu_hat, d_hat),
            actor,
            noise_floor: noise_floors(d_hat),
        };
        deployment_check(errors, &self.config.imitation)
    }
}

/// The noise-free action of step `s` for D-hat's noise floor: the agent's deterministic action
/// where the shield accepts it, else the executed safe action. No RNG is drawn, so recording it
/// leaves the run unchanged.
fn noise_free_action(
    shield: &Shield,
    agent: &dyn Agent,
    s: &ShieldState,
    obs: &[f32],
    executed: f64,
) -> f32 {
    let greedy = f64::from(agent.greedy(obs)).clamp(-1.0, 1.0);
    let a = if shield.is_safe(s, greedy) {
        greedy
    } else {
        executed
    };
    a as f32
}

#[cfg(test)]
mod tests {
    use super::super::tests::{shield, small_sac};
    use super::*;
    use crate::sim::line::Line;
    use crate::ssa::additional_actor::ImitationConfig;
    use crate::ssa::training::TrainingConfig;
    use crate::ssa::{DemoRun, Demonstrated};
    use rand_core::SeedableRng;

    /// With a deterministic deployed policy and a deterministic look-ahead, every execution
    /// episode is the same episode: the tree no longer draws SAC samples in execution.
    #[test]
    fn ssa_execution_episodes_of_a_deterministic_policy_are_identical() {
        let shield = shield("up-4");
        let config = SsaConfig {
            training: TrainingConfig {
                episodes: 2,
                warmup_steps: 50,
                ..TrainingConfig::default()
            },
            execution_episodes: 3,
            imitation_hidden: vec![8],
            ..SsaConfig::default()
        };
        let mut agent = small_sac(5);
        let run = run(
            &mut agent,
            &shield,
            Variant::Ssa,
            &config,
            &mut ChaCha8Rng::seed_from_u64(5),
            &|| false,
            &mut |_| {},
        )
        .unwrap();
        // Training rows carry the learning diagnostics (the second episode runs updates: the
        // warm-up is 50 steps); execution rows do not.
        let l = run.training[1].learning.expect("training diagnostics");
        assert!(l.updates > 0 && l.critic_loss.is_finite() && l.q_start.is_finite());
        assert!(l.discounted_return < 0.0, "{l:?}");
        assert!(run.execution.iter().all(|e| e.learning.is_none()));
        let key = |e: &EpisodeResult| (e.summary, e.protects, e.interventions.clone());
        let first = key(&run.execution[0]);
        assert!(first.1 > 0, "the untrained actor is corrected in execution");
        for e in &run.execution[1..] {
            assert_eq!(key(e), first);
        }
        assert!(run.imitation.is_some());
    }

    /// `episodes` training episodes of a small SSA-DRL (N-hat `capacity`, mu-hat one layer of 8),
    /// warm-up 50 steps, one execution episode.
    fn small_ssa(episodes: u32, capacity: u32) -> SsaConfig {
        SsaConfig {
            training: TrainingConfig {
                episodes,
                warmup_steps: 50,
                ..TrainingConfig::default()
            },
            execution_episodes: 1,
            imitation: ImitationConfig::new(&crate::ssa::additional_actor::ImitationParams {
                capacity,
                batch_trajectories: 2,
                deploy_min_trajectories: 2,
                ..Default::default()
            })
            .unwrap(),
            imitation_hidden: vec![8],
            ..SsaConfig::default()
        }
    }

    /// [`small_sac`] (seed 2) through [`run`] with the RNG seeded 2.
    fn small_sac_run(shield: &Shield, variant: Variant, config: &SsaConfig) -> SsaRun {
        let mut agent = small_sac(2);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        run(
            &mut agent,
            shield,
            variant,
            config,
            &mut rng,
            &|| false,
            &mut |_| {},
        )
        .unwrap()
    }

    /// The deployment check runs after every `ssa` training episode; the last one decides what
    /// execution deploys, and execution records it. Other variants have no check.
    #[test]
    fn every_ssa_training_episode_records_the_deployment_check() {
        let shield = shield("up-4");
        let config = small_ssa(6, 4);
        let go = |variant| small_sac_run(&shield, variant, &config);
        let ssa = go(Variant::Ssa);
        let kept: Vec<u32> = ssa
            .training
            .iter()
            .map(|e| e.imitation.expect("checked").kept)
            .collect();
        assert_eq!(
            kept,
            [1, 2, 3, 4, 4, 4],
            "every finished episode enters until N-hat"
        );
        for e in &ssa.training {
            let status = e.imitation.unwrap();
            assert_eq!(e.deployed == PolicyChoice::MuHat, status.deployable);
            assert!(status.mu_hat_error.is_finite() && status.actor_error.is_finite());
        }
        // SAC's samples differ from its deterministic action: the kept trajectories have a floor.
        assert!(ssa
            .training
            .iter()
            .all(|e| e.imitation.unwrap().noise_floor > 0.0));
        assert!(
            !ssa.training[0].imitation.unwrap().deployable,
            "one trajectory < 2"
        );
        let last = ssa.training.last().unwrap().imitation.unwrap();
        assert_eq!(last.deployable, ssa.imitation_deployed);
        let check = ssa.imitation.as_ref().unwrap();
        assert_eq!(check.errors.mu_hat.len(), 4);
        assert_eq!(check.max_error, Some(last.mu_hat_error));
        let executed = ssa.execution[0].deployed;
        assert_eq!(executed == PolicyChoice::MuHat, ssa.imitation_deployed);
        let shielded = go(Variant::Shield);
        assert!(shielded.imitation.is_none());
        assert!(shielded
            .training
            .iter()
            .chain(&shielded.execution)
            .all(|e| e.imitation.is_none() && e.deployed == PolicyChoice::Actor));
    }

    /// `demonstration`: the safe DP profile, driven behind the shield, is in D-hat before the
    /// first episode (each episode's status keeps one more trajectory than without it); a
    /// sequence that stops short of the stop is not offered, and `shield` runs ignore it.
    #[test]
    fn a_demonstration_is_in_d_hat_before_the_first_episode() {
        let shield = shield("up-4");
        let line = Line::shipped();
        let profile = crate::baselines::optimal::solve(
            line.section("up-4").unwrap(),
            line.vehicle(),
            &crate::baselines::optimal::OptimalConfig::default(),
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let lp = Loop::new(&shield, Variant::Ssa, &mut rng);
        let open_loop = DemoRun::open_loop(profile.actions.clone());
        let driven = demonstration::drive(&lp, &open_loop).unwrap().unwrap();
        assert_eq!(driven.len(), profile.actions.len());
        assert_eq!(driven.actions(), driven.noise_free());
        let half = DemoRun::open_loop(profile.actions[..profile.actions.len() / 2].to_vec());
        assert!(demonstration::drive(&lp, &half).unwrap().is_none());
        // Targets other than the executed actions are what the trajectory holds.
        let labelled = DemoRun {
            targets: Some(vec![0.5; profile.actions.len()]),
            ..open_loop
        };
        let driven_labelled = demonstration::drive(&lp, &labelled).unwrap().unwrap();
        assert!(driven_labelled.actions().iter().all(|&a| a == 0.5));

        let go_in = |variant, demonstration, capacity| {
            let config = SsaConfig {
                demonstration,
                ..small_ssa(3, capacity)
            };
            small_sac_run(&shield, variant, &config)
        };
        let go = |variant, demonstration| go_in(variant, demonstration, 8);
        let kept = |run: &SsaRun| -> Vec<u32> {
            run.training
                .iter()
                .map(|e| e.imitation.unwrap().kept)
                .collect()
        };
        let demo_of = |copies, kept| {
            Some(Demonstrated {
                runs: vec![DemoRun::open_loop(profile.actions.clone()); copies],
                kept,
            })
        };
        let demo = |copies| demo_of(copies, false);
        let seeded = go(Variant::Ssa, demo(1));
        assert_eq!(kept(&seeded), [2, 3, 4]);
        assert_eq!(kept(&go(Variant::Ssa, None)), [1, 2, 3]);
        assert_eq!(kept(&go(Variant::Ssa, demo(3))), [4, 5, 6]);
        let check = seeded.imitation.as_ref().unwrap();
        assert_eq!(check.errors.mu_hat.len(), 4);
        // Pinned in every place, the demonstration is all D-hat ever holds: no trajectory of
        // the agent's (whose exploration gives it a noise floor above 0) enters.
        let pinned = go_in(Variant::Ssa, demo_of(3, true), 3);
        assert_eq!(kept(&pinned), [3, 3, 3]);
        assert!(pinned
            .training
            .iter()
            .all(|e| e.imitation.unwrap().noise_floor == 0.0));
        let shielded = go(Variant::Shield, demo(1));
        let plain = go(Variant::Shield, None);
        let key = |r: &SsaRun| -> Vec<_> { r.training.iter().map(|e| e.summary).collect() };
        assert_eq!(key(&shielded), key(&plain));
    }
}
