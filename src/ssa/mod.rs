//! Algorithm 2 (section III): one off-policy training loop, generic over DDPG and SAC, with the
//! three variants the paper compares, followed by execution episodes of the deployed policy.
//!
//! - `drl`: no shield. An overspeeding step is penalised (`overspeed_penalty`, subtracted from the
//!   reward) and ends the training episode, as the paper's table of prior work does.
//! - `shield` (Shield-DRL): an unsafe action is replaced by the shield's replacement (`lambda_S`,
//!   `eq:lambdafun`); no search.
//! - `ssa`: an unsafe action is replaced by the searching tree's choice over `A'` (Algorithm 1,
//!   `eq:treereturn`, `eq:safeac`); finished episodes enter the best-trajectory buffer D-hat
//!   (`eq:bestmemory`) and the additional actor mu-hat is trained by behaviour cloning (`eq:addup`)
//!   at every policy update; it becomes the deployed policy when it passes the deployment check at
//!   the end of training ([`crate::ssa::additional_actor::deployment_check`]: by default it must
//!   imitate every kept trajectory more closely than the actor's deterministic action does). The
//!   check also runs after every training episode and is recorded ([`EpisodeResult::imitation`]),
//!   so a run shows when mu-hat became deployable.
//!
//! The replay buffer stores `(s, a_executed, r, s', d)`; optionally the rejected action too, as a
//! penalised terminal transition. Execution episodes use the deployed policy's deterministic action
//! behind the shield (and the tree, for `ssa`, which then looks ahead with that same deterministic
//! policy, [`DeployedProposer`], not with exploration samples); a `drl` execution episode is not
//! cut at an overspeed, which is counted instead. Training keeps the per-step records of every
//! `record_every`-th episode, execution of every episode.
//!
//! Wiring: [`crate::shield::Shield`] is the tree's [`SafetyOracle`] (mirroring `Shield::check`),
//! [`AgentProposer`] is its [`Proposer`] (one batched forward per tree level), [`MlpActor`] is
//! mu-hat (an [`ImitationActor`]). Deviation: the proposer draws from the agent's own seeded RNG,
//! not the tree's, because the exploration noise and the SAC samples live in the agent; results
//! are still a function of the seeds alone.
//!
//! Here: the variants, the settings and the errors. Algorithm 2's loop is in `algorithm`, the
//! protection between policy and environment in `protection`, the execution episodes in
//! `execution`, the tree's proposers in `proposers`, mu-hat's network in `mu_hat`, what a run
//! records in `records` and where its wall time went in `phases`.
//!
//! [`SafetyOracle`]: searching_tree::SafetyOracle
//! [`Proposer`]: searching_tree::Proposer
//! [`ImitationActor`]: additional_actor::ImitationActor

use std::sync::Arc;

use crate::shield::ShieldError;
use crate::sim::env::EnvError;
use crate::ssa::additional_actor::ImitationConfig;
use crate::ssa::searching_tree::{LeafValue, SearchConfig, SearchError};
use crate::ssa::training::{TrainingConfig, TrainingError};

pub mod additional_actor;
mod algorithm;
pub mod demonstration;
pub mod deployed;
mod execution;
mod mu_hat;
mod phases;
mod proposers;
mod protection;
mod records;
pub mod searching_tree;
pub mod settings;
pub mod training;

pub use algorithm::run;
pub use demonstration::{DemoRun, Demonstrated, DEMONSTRATION_EPISODE};
use execution::execute_episodes;
pub use mu_hat::MlpActor;
pub use phases::PhaseTimes;
pub use proposers::{execution_search, AgentProposer, DeployedPolicy, DeployedProposer};
use protection::Loop;
pub use records::{
    EpisodeResult, FreshEpisode, FreshEpisodeCheck, ImitationStatus, InterventionDetail,
    LearningStats, PolicyChoice, SsaRun, StepDetail,
};

/// Which protection runs between the policy and the environment (the paper's three columns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// The plain agent.
    Drl,
    /// The agent behind the post-posed shield.
    Shield,
    /// Shield, searching tree and additional actor.
    Ssa,
}

impl Variant {
    pub const ALL: [Variant; 3] = [Variant::Drl, Variant::Shield, Variant::Ssa];

    /// The name in pipeline files and result partitions.
    pub fn as_str(self) -> &'static str {
        match self {
            Variant::Drl => "drl",
            Variant::Shield => "shield",
            Variant::Ssa => "ssa",
        }
    }

    /// Whether the shield (and for `ssa` the tree) protects the policy.
    pub fn protects(self) -> bool {
        self != Variant::Drl
    }
}

/// Algorithm 2's settings.
#[derive(Debug, Clone)]
pub struct SsaConfig {
    pub training: TrainingConfig,
    pub execution_episodes: u32,
    /// `drl`: subtracted from an overspeeding step's reward (which ends the episode).
    pub overspeed_penalty: f64,
    /// Also store a rejected action as a terminal transition with reward `r - overspeed_penalty`.
    pub store_rejected: bool,
    pub search: SearchConfig,
    pub imitation: ImitationConfig,
    /// mu-hat's hidden layers. Default: the paper's actor structure, four layers of 256
    /// ([`crate::agents::PAPER_HIDDEN`]; section IV: "the originally additional actor is designed
    /// the same with the actor", its ablation varies it). Measured at the evidence budget (up-4,
    /// 100 episodes, seed 1, trained side by side with a two-layer-64 mu-hat on the same
    /// minibatches): lower imitation error on D-hat (worst kept trajectory 0.19 vs 0.26 for DDPG,
    /// 0.32 vs 0.34 for SAC; SAC's best-imitated trajectories 0.011-0.016 vs 0.058-0.065) and
    /// higher execution returns behind the shield and tree (-3235 vs -5777 DDPG, -4235 vs -6066
    /// SAC), for 27-32 ms instead of 1.3-1.5 ms per behaviour-cloning step (release, 2 shared
    /// cores).
    pub imitation_hidden: Vec<usize>,
    /// Keep the per-step records of every this-many-th training episode (0: none).
    pub record_every: u32,
    /// Actions driven behind the shield before the first training episode (`ssa`: the
    /// trajectory is offered to D-hat like a training episode's; not in the paper, see
    /// [`settings::Demonstration`]). The caller solves them; this module does not know how.
    pub demonstration: Option<Demonstrated>,
    /// The searching tree's leaf value in training and execution (`ssa.tree_leaf_value`; not
    /// in the paper; `None`: `eq:treereturn` as written). The caller builds it.
    pub leaf_value: Option<Arc<dyn LeafValue>>,
}

impl Default for SsaConfig {
    fn default() -> Self {
        SsaConfig {
            training: TrainingConfig::default(),
            execution_episodes: 10,
            overspeed_penalty: 10.0,
            store_rejected: false,
            search: SearchConfig::default(),
            imitation: ImitationConfig::default(),
            imitation_hidden: crate::agents::PAPER_HIDDEN.to_vec(),
            record_every: 50,
            demonstration: None,
            leaf_value: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SsaError {
    #[error(transparent)]
    Training(#[from] TrainingError),
    #[error("ssa: {0}")]
    Env(#[from] EnvError),
    #[error("ssa: {0}")]
    Shield(#[from] ShieldError),
    #[error("ssa: {0}")]
    Search(#[from] SearchError),
    #[error("ssa: overspeed_penalty: {0} must be finite and non-negative")]
    Penalty(f64),
    #[error("interrupted")]
    Interrupted,
}

#[cfg(test)]
mod tests {
    use crate::shield::{Shield, ShieldConfig};
    use crate::sim::env::{EnvConfig, TrainEnv};
    use crate::sim::line::Line;

    /// The shield of `section` with the default settings.
    pub(super) fn shield(section: &str) -> Shield {
        let line = Line::shipped();
        let env = TrainEnv::new(
            line.section(section).unwrap(),
            line.vehicle(),
            &EnvConfig::default(),
        )
        .unwrap();
        Shield::new(&env, &ShieldConfig::default()).unwrap()
    }

    /// A small SAC (one hidden layer of 8, batches of 16) seeded `seed`.
    pub(super) fn small_sac(seed: u64) -> crate::agents::Sac {
        let config = crate::agents::SacConfig {
            hidden: vec![8],
            batch_size: 16,
            ..crate::agents::SacConfig::default()
        };
        crate::agents::Sac::new(config, 3, seed).unwrap()
    }
}
