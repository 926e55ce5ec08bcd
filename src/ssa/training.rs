//! Algorithm 2's training-loop settings (the agent's observation is [`crate::observation`]).

use crate::observation::OBS_DIM;
use crate::sim::env::EnvError;

/// Training-loop settings; `Default` is the paper's (`table1`) where it gives a value.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingConfig {
    /// Max episode J.
    pub episodes: u32,
    /// Environment steps collected (with exploration) before the first update.
    pub warmup_steps: u64,
    /// Update frequency t_up: one update every this many environment steps.
    pub t_up: u64,
    /// Rewards are multiplied by this before entering the replay buffer (1 = the paper's
    /// rewards; episode records always report unscaled returns).
    pub reward_scale: f32,
}

/// The default of [`TrainingConfig::reward_scale`]. The paper gives the reward's terms but not
/// their units; at scale 1 an episode's discounted return on a long section is about -10^4, far
/// from the critic's initial outputs. 0.01 won the comparison over the six long
/// section-directions by a rule fixed before its results existed (higher execution return on 9
/// of 12 section/algorithm pairs, as many within the schedule + 30 s):
/// `pipelines/long-sections.toml`, `results/reference/long-sections/README.md`.
pub const DEFAULT_REWARD_SCALE: f32 = 0.01;

impl Default for TrainingConfig {
    fn default() -> Self {
        TrainingConfig {
            episodes: 500,
            warmup_steps: 1000,
            t_up: 5,
            reward_scale: DEFAULT_REWARD_SCALE,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainingError {
    #[error("training: {key}: {problem}")]
    Config { key: &'static str, problem: String },
    #[error("training: the agent observes {agent} values, the environment gives {OBS_DIM}")]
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
        if self.t_up == 0 {
            return bad("t_up", "must be at least 1".into());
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
