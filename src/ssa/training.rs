//! The off-policy training loop (the basic `drl` variant of section III; Algorithm 2 without the
//! shield, searching tree and additional actor): episodes on a [`TrainEnv`], transitions into the
//! agent's replay buffer, a warm-up before learning, one update every `t_up` steps (`table1`: 5).
//!
//! Observation: the agent sees the paper's state (loc, vel, time) (eq. 17) normalised to order 1
//! by [`ObsNormalizer`]: `loc / section length`, `vel / highest static limit on the section`,
//! `time / scheduled running time`.
//!
//! Safety layers plug in through [`StepHook`]: between the policy's proposed action and
//! `env.transition` the hook chooses the executed action (the shield's correction) and sees every
//! step's record. The replay buffer stores the executed action. [`Unshielded`] executes the
//! proposal unchanged.

use crate::agents::{Agent, Experience, UpdateStats};
use crate::env::{EnvError, EnvState, Step, TrainEnv};
use crate::episode::{run_episode, Episode, EpisodeSummary};

/// Training-loop settings; `Default` is the paper's (`table1`) where it gives a value.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingConfig {
    /// Max episode J.
    pub episodes: u32,
    /// Environment steps collected (with exploration) before the first update.
    pub warmup_steps: u64,
    /// Update frequency t_up: one update every this many environment steps.
    pub update_every: u64,
    /// Rewards are multiplied by this before entering the replay buffer (1 = the paper's
    /// rewards; episode records always report unscaled returns).
    pub reward_scale: f32,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        TrainingConfig {
            episodes: 500,
            warmup_steps: 1000,
            update_every: 5,
            reward_scale: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainingError {
    #[error("training: {key}: {problem}")]
    Config { key: &'static str, problem: String },
    #[error("training: the agent observes {agent} values, the environment gives 3")]
    ObsDim { agent: usize },
    #[error("training: {0}")]
    Env(#[from] EnvError),
}

impl TrainingConfig {
    pub fn check(&self) -> Result<(), TrainingError> {
        let bad = |key, problem: String| Err(TrainingError::Config { key, problem });
        if self.episodes == 0 {
            return bad("episodes", "must be at least 1".into());
        }
        if self.update_every == 0 {
            return bad("update_every", "must be at least 1".into());
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return bad(
                "reward_scale",
                format!("{} must be positive", self.reward_scale),
            );
        }
        Ok(())
    }
}

/// Maps an [`EnvState`] to the agent's observation (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObsNormalizer {
    pub length_m: f64,
    pub max_limit_mps: f64,
    pub scheduled_time_s: f64,
}

impl ObsNormalizer {
    pub fn new(env: &TrainEnv) -> ObsNormalizer {
        let max_limit_mps = (0..env.n_steps())
            .map(|k| env.step_limit_mps(k))
            .fold(0.0, f64::max);
        ObsNormalizer {
            length_m: env.length_m(),
            max_limit_mps,
            scheduled_time_s: env.scheduled_time_s(),
        }
    }

    pub fn observe(&self, s: &EnvState) -> [f32; 3] {
        let [loc, vel, time] = s.observation();
        [
            (loc / self.length_m) as f32,
            (vel / self.max_limit_mps) as f32,
            (time / self.scheduled_time_s) as f32,
        ]
    }
}

/// What a hook decided for one proposed action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    pub executed: f64,
    /// The executed action differs from the proposal because a safety layer intervened.
    pub intervened: bool,
}

/// One training step as the hook sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    pub episode: u32,
    pub state: EnvState,
    /// The policy's action (with exploration).
    pub proposed: f64,
    pub executed: f64,
    pub intervened: bool,
    pub step: Step,
}

/// Per-episode results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRecord {
    pub episode: u32,
    /// Return, running time, energy, overspeed steps, stop, all unscaled.
    pub summary: EpisodeSummary,
    pub interventions: u32,
    /// Updates done so far (all episodes).
    pub updates: u64,
    /// The last update's losses in this episode, if any update ran.
    pub last_update: Option<UpdateStats>,
}

/// Where a safety layer plugs into the loop.
pub trait StepHook {
    /// The action to execute when the policy proposes `proposed` in `state`.
    fn choose(&mut self, _env: &TrainEnv, _state: &EnvState, proposed: f64) -> Choice {
        Choice {
            executed: proposed,
            intervened: false,
        }
    }

    /// Called after every step.
    fn on_step(&mut self, _record: &StepRecord) {}
}

/// The `drl` variant: no correction.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unshielded;

impl StepHook for Unshielded {}

/// Trains `agent` on `env` for `config.episodes` episodes; returns one record per episode.
pub fn train(
    agent: &mut dyn Agent,
    env: &TrainEnv,
    config: &TrainingConfig,
    hook: &mut dyn StepHook,
) -> Result<Vec<EpisodeRecord>, TrainingError> {
    config.check()?;
    if agent.obs_dim() != 3 {
        return Err(TrainingError::ObsDim {
            agent: agent.obs_dim(),
        });
    }
    let norm = ObsNormalizer::new(env);
    let mut records = Vec::with_capacity(config.episodes as usize);
    let (mut total_steps, mut updates) = (0u64, 0u64);
    for episode in 0..config.episodes {
        agent.reset_episode();
        let mut state = env.initial_state();
        let mut summary = EpisodeSummary::default();
        let (mut interventions, mut last_update) = (0, None);
        while !state.done {
            let obs = norm.observe(&state);
            let proposed = f64::from(agent.explore(&obs)).clamp(-1.0, 1.0);
            let choice = hook.choose(env, &state, proposed);
            let step = env.transition(&state, choice.executed)?;
            agent.remember(&Experience {
                obs: obs.to_vec(),
                action: choice.executed as f32,
                reward: step.reward.total as f32 * config.reward_scale,
                next_obs: norm.observe(&step.next).to_vec(),
                // Only reaching the stopping point ends the MDP; truncation still bootstraps.
                done: step.terminal,
            });
            hook.on_step(&StepRecord {
                episode,
                state,
                proposed,
                executed: choice.executed,
                intervened: choice.intervened,
                step,
            });
            interventions += u32::from(choice.intervened);
            summary.add(&step);
            state = step.next;
            total_steps += 1;
            if total_steps > config.warmup_steps && total_steps % config.update_every == 0 {
                last_update = Some(agent.update());
                updates += 1;
            }
        }
        records.push(EpisodeRecord {
            episode,
            summary,
            interventions,
            updates,
            last_update,
        });
    }
    Ok(records)
}

/// One episode with the agent's greedy (deterministic) actions.
pub fn evaluate(agent: &dyn Agent, env: &TrainEnv) -> Result<Episode, EnvError> {
    let norm = ObsNormalizer::new(env);
    run_episode(env, |s| {
        f64::from(agent.greedy(&norm.observe(s))).clamp(-1.0, 1.0)
    })
}
