//! `[training]` and `[ssa]` as a user writes them (serde, `deny_unknown_fields`, every key
//! optional, the paper's defaults from the configs' own `Default`s: `table1`) and their
//! validation into the training loop's settings, the searching tree's [`SearchConfig`] and the
//! additional actor's [`ImitationConfig`]; every problem names its full key (`ssa.tree_width`).

use serde::{Deserialize, Serialize};

use super::additional_actor::{ImitationConfig, ImitationSettings};
use super::searching_tree::{DepthRule, SearchConfig, SearchSettings};
use super::training::TrainingConfig;
use super::SsaConfig;
use crate::agents::settings::Minibatches;
use crate::agents::DdpgConfig;
use crate::nn::Backend;
use crate::settings::{
    count, layers, non_negative, positive, problem, unit_interval, widen, Checked,
};
use crate::ssa::additional_actor::DeployRule;

/// `[training]`: the off-policy loop both agents share (episodes are `[budget]`'s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainingSettings {
    /// Exploration steps before the first update (table1's 1000) ...
    pub warmup_steps: i64,
    /// ... at most this share of the cell's expected training steps (episodes x section steps),
    /// so short budgets still learn; 1 = never cap below the whole budget.
    pub warmup_max_share: f64,
    /// Update frequency t_up: one update every this many environment steps (table1: 5). The
    /// searching tree's `next-update` depth rule uses it too.
    pub t_up: i64,
    /// Rewards are multiplied by this before entering the replay buffer.
    pub reward_scale: f64,
    /// Minibatch |B| of DDPG and SAC.
    pub batch_size: i64,
    /// FIFO replay capacity (transitions) of DDPG and SAC.
    pub replay_capacity: i64,
    /// `drl`: subtracted from an overspeeding step's reward (which ends the episode).
    pub overspeed_penalty: f64,
    /// Keep the per-step records of every this-many-th training episode (0: none).
    pub record_every: i64,
    /// The network backend: `ndarray` (default, always built), `tch-cpu` or `tch-cuda` (cargo
    /// feature `tch`). Written into the canonical TOML only when not the default, so choosing it
    /// gives new cell keys and leaves the default ones as they were.
    #[serde(skip_serializing_if = "is_default_backend")]
    pub backend: String,
}

fn is_one(n: &i64) -> bool {
    *n == 1
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn is_default_backend(name: &String) -> bool {
    name == Backend::Ndarray.as_str()
}

impl Default for TrainingSettings {
    fn default() -> Self {
        let t = TrainingConfig::default();
        let a = DdpgConfig::default();
        let s = SsaConfig::default();
        TrainingSettings {
            warmup_steps: t.warmup_steps as i64,
            warmup_max_share: 0.1,
            t_up: t.update_every as i64,
            reward_scale: widen(t.reward_scale),
            batch_size: a.batch_size as i64,
            replay_capacity: a.replay_capacity as i64,
            overspeed_penalty: s.overspeed_penalty,
            record_every: i64::from(s.record_training_every),
            backend: Backend::Ndarray.as_str().to_string(),
        }
    }
}

/// `[training]` validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainingSectionConfig {
    pub warmup_steps: u64,
    pub warmup_max_share: f64,
    pub t_up: u64,
    pub reward_scale: f32,
    pub batch_size: usize,
    pub replay_capacity: usize,
    pub overspeed_penalty: f64,
    pub record_every: u32,
    pub backend: Backend,
}

impl TrainingSectionConfig {
    /// What the agents take from `[training]`.
    pub fn minibatches(&self) -> Minibatches {
        Minibatches {
            batch_size: self.batch_size,
            replay_capacity: self.replay_capacity,
        }
    }
}

impl TrainingSettings {
    pub fn resolve(&self) -> Checked<TrainingSectionConfig> {
        let warmup_steps = u64::try_from(self.warmup_steps).map_err(|_| {
            problem(
                "training.warmup_steps",
                format!("{} must not be negative", self.warmup_steps),
            )
        })?;
        Ok(TrainingSectionConfig {
            warmup_steps,
            warmup_max_share: unit_interval("training.warmup_max_share", self.warmup_max_share)?,
            t_up: u64::from(count("training.t_up", self.t_up, 1)?),
            reward_scale: positive("training.reward_scale", self.reward_scale)? as f32,
            batch_size: count("training.batch_size", self.batch_size, 1)? as usize,
            replay_capacity: count("training.replay_capacity", self.replay_capacity, 1)? as usize,
            overspeed_penalty: non_negative("training.overspeed_penalty", self.overspeed_penalty)?,
            record_every: count("training.record_every", self.record_every, 0)?,
            backend: Backend::parse(&self.backend).map_err(|e| problem("training.backend", e))?,
        })
    }
}

/// `[ssa]`: the searching tree (Algorithm 1), the additional actor mu-hat and D-hat (section
/// III.C), and what the replay buffer learns from a rejected action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SsaSettings {
    /// Expansion width W: actions proposed per node.
    pub tree_width: i64,
    /// Weight of the children's mean return in `eq:treereturn`.
    pub tree_discount: f64,
    /// `next-update` (leaves at the next policy update, with `training.t_up`) or `fixed`.
    pub tree_depth: TreeDepth,
    /// Expansion levels below each root with `tree_depth = "fixed"`.
    pub tree_levels: i64,
    /// What a leaf of the tree adds to its reward (`none`, the default: nothing, the paper's
    /// `eq:treereturn`; `optimal`: the DP's value of the leaf's state, see [`TreeLeafValue`]).
    /// Written into the canonical TOML only when set, so the default leaves cell keys as they
    /// were.
    #[serde(skip_serializing_if = "TreeLeafValue::is_none")]
    pub tree_leaf_value: TreeLeafValue,
    /// mu-hat's hidden layers.
    pub actor_hidden: Vec<i64>,
    /// mu-hat's learning rate as a multiple of the agent's actor learning rate.
    pub actor_lr_factor: f64,
    /// N-hat: whole trajectories D-hat keeps.
    pub best_trajectories: i64,
    /// |B-hat|: trajectories per behaviour-cloning minibatch.
    pub bc_batch_trajectories: i64,
    /// epsilon-hat: with `deploy_rule = "epsilon-hat"`, mu-hat is deployed once its imitation
    /// error is below this on every kept trajectory.
    pub epsilon_hat: f64,
    /// What mu-hat's imitation error on each kept trajectory must be below to deploy it:
    /// `beats-actor` (the actor's deterministic action's error there; the default) or
    /// `epsilon-hat` (see `crate::ssa::additional_actor`).
    pub deploy_rule: DeployRule,
    /// Trajectories D-hat must hold before mu-hat can be deployed.
    pub deploy_min_trajectories: i64,
    /// Gradient steps of mu-hat on each sampled B-hat (Algorithm 2's "many updates").
    pub bc_updates: i64,
    /// One behaviour-cloning update of mu-hat every this many agent updates (1: with each).
    /// Written into the canonical TOML only when not 1, so the default leaves cell keys as
    /// they were.
    #[serde(skip_serializing_if = "is_one")]
    pub bc_every_agent_updates: i64,
    /// Confirm a passed deployment check on one fresh noise-free episode of mu-hat and of the
    /// actor (mu-hat is vetoed if its episode does not finish or the actor's finishes with fewer
    /// protects at no loss of return; default true). False keeps the paper's check alone,
    /// scored on the trajectories mu-hat was trained on.
    pub deploy_fresh_episode: bool,
    /// Also store a rejected action as a terminal transition (`shield` and `ssa` variants).
    pub store_rejected: bool,
    /// A trajectory D-hat holds before the first training episode (`none`: the paper's empty
    /// D-hat). Written into the canonical TOML only when set, so the default leaves cell keys as
    /// they were.
    #[serde(skip_serializing_if = "Demonstration::is_none")]
    pub demonstration: Demonstration,
    /// How many of D-hat's N-hat places the demonstration takes (1..=N-hat; default 1): with
    /// N-hat it is all mu-hat imitates until the agent drives a trajectory of a higher return.
    /// Written into the canonical TOML only when not 1.
    #[serde(skip_serializing_if = "is_one")]
    pub demonstration_copies: i64,
    /// With `demonstration = "optimal"` and two or more copies: the copies are the DP's profiles
    /// at running times spread evenly over the schedule +- this many seconds, so mu-hat sees what
    /// the optimum does from states beside one profile's path (0, the default: every copy is the
    /// profile at the schedule). Written into the canonical TOML only when not 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub demonstration_spread_s: f64,
    /// With `demonstration = "optimal"` and two or more copies: all copies but the first are the
    /// DP's feedback policy driven from rest with Gaussian noise of this standard deviation
    /// (action units) added to its actions, each state labelled with the policy's own action
    /// there (DART), so mu-hat sees how the optimum corrects a drift (0, the default: every copy
    /// is the open-loop profile). Written into the canonical TOML only when not 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub demonstration_noise: f64,
    /// With a demonstration: its copies hold their places in D-hat for the whole training, so no
    /// trajectory of the agent's displaces them by a higher return (false, the default: they
    /// compete like any trajectory). A DART copy's return is its noisy run's, late where the
    /// noise cost time, while its labels are the optimum's. Written into the canonical TOML
    /// only when true.
    #[serde(skip_serializing_if = "is_false")]
    pub demonstration_kept: bool,
    /// With `demonstration_noise`: the DP policy that drives and labels the DART copies
    /// (`feedback`, the default: one price of time, the schedule's, from every state; `on-time`:
    /// the price that keeps each state's clock to the schedule, so a label behind the clock wins
    /// the time back; `on-time-interpolated`: that price interpolated between the ladder's
    /// rungs). Written into the canonical TOML only when not the default.
    #[serde(skip_serializing_if = "DemonstrationExpert::is_default")]
    pub demonstration_expert: DemonstrationExpert,
}

/// What seeds D-hat before training (`ssa.demonstration`); not in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Demonstration {
    /// The paper's Algorithm 2: D-hat starts empty.
    #[default]
    None,
    /// The optimal-control baseline's minimum-energy profile at the scheduled time (the fastest
    /// profile where the schedule is below it), driven behind the shield: a safe demonstration
    /// that competes with the agent's trajectories for D-hat's places by its return (unless
    /// `ssa.demonstration_kept`).
    Optimal,
}

impl Demonstration {
    pub fn is_none(&self) -> bool {
        *self == Demonstration::None
    }
}

/// The searching tree's leaf value (`ssa.tree_leaf_value`); not in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TreeLeafValue {
    /// A leaf's value is its reward (`eq:treereturn`).
    #[default]
    None,
    /// The reward's per-step terms to go, as the DP of the cell's environment prices them from
    /// the leaf's state (objective `reward`, at the price of time of its optimum at the
    /// schedule): the rest of the section beyond the tree's horizon, so a brake is charged
    /// for the traction that wins its speed back. With `tree_discount < 1` the estimate is
    /// discounted like a child.
    Optimal,
}

impl TreeLeafValue {
    pub fn is_none(&self) -> bool {
        *self == TreeLeafValue::None
    }
}

/// The DP policy of the DART copies (`ssa.demonstration_expert`); not in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DemonstrationExpert {
    /// [`crate::baselines::optimal::Feedback`] at the schedule's price of time: a state behind
    /// the clock is driven as if it were on time.
    #[default]
    Feedback,
    /// [`crate::baselines::optimal::OnTimeFeedback`] to the schedule's arrival, each state at
    /// the cheapest rung of its ladder that wins the delay back.
    OnTime,
    /// The same between that rung and the next cheaper one, interpolated so the delay is won
    /// back over the rest of the section and not at once
    /// ([`crate::baselines::optimal::OnTimePrice::Interpolated`]).
    OnTimeInterpolated,
}

impl DemonstrationExpert {
    fn is_default(&self) -> bool {
        *self == DemonstrationExpert::default()
    }
}

/// How deep the searching tree expands ([`DepthRule`] without its numbers, which are
/// `training.t_up` and `ssa.tree_levels`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TreeDepth {
    NextUpdate,
    Fixed,
}

impl Default for SsaSettings {
    fn default() -> Self {
        let s = SsaConfig::default();
        let search = SearchSettings::default();
        let im = ImitationSettings::default();
        let (depth, levels) = match search.depth {
            DepthRule::NextUpdate { t_up } => {
                (TreeDepth::NextUpdate, t_up.saturating_sub(1) as i64)
            }
            DepthRule::Fixed { levels } => (TreeDepth::Fixed, i64::from(levels)),
        };
        SsaSettings {
            tree_width: i64::from(search.width),
            tree_discount: search.discount,
            tree_depth: depth,
            tree_levels: levels,
            tree_leaf_value: TreeLeafValue::None,
            actor_hidden: s.imitation_hidden.iter().map(|&n| n as i64).collect(),
            actor_lr_factor: widen(im.lr_factor),
            best_trajectories: i64::from(im.capacity),
            bc_batch_trajectories: i64::from(im.batch_trajectories),
            epsilon_hat: im.epsilon_hat,
            deploy_rule: im.deploy_rule,
            deploy_min_trajectories: i64::from(im.deploy_min_trajectories),
            bc_updates: i64::from(im.updates),
            bc_every_agent_updates: i64::from(im.every_agent_updates),
            deploy_fresh_episode: im.fresh_episode_check,
            store_rejected: s.store_rejected,
            demonstration: Demonstration::None,
            demonstration_copies: 1,
            demonstration_spread_s: 0.0,
            demonstration_noise: 0.0,
            demonstration_kept: false,
            demonstration_expert: DemonstrationExpert::Feedback,
        }
    }
}

/// `[ssa]` validated.
#[derive(Debug, Clone, PartialEq)]
pub struct SsaSectionConfig {
    pub search: SearchConfig,
    pub tree_leaf_value: TreeLeafValue,
    pub imitation: ImitationConfig,
    pub actor_hidden: Vec<usize>,
    pub store_rejected: bool,
    pub demonstration: Demonstration,
    pub demonstration_copies: u32,
    pub demonstration_spread_s: f64,
    pub demonstration_noise: f64,
    pub demonstration_kept: bool,
    pub demonstration_expert: DemonstrationExpert,
}

impl SsaSettings {
    fn demonstration_copies(&self, n_hat: u32) -> Checked<u32> {
        let key = "ssa.demonstration_copies";
        let copies = count(key, self.demonstration_copies, 1)?;
        if copies > n_hat {
            return Err(problem(
                key,
                format!("{copies} is more than D-hat holds (ssa.best_trajectories = {n_hat})"),
            ));
        }
        Ok(copies)
    }

    /// A key that shapes the demonstration's copies (`0`: off): it needs `demonstration =
    /// "optimal"` and at least two copies to act on.
    fn demonstration_option(&self, key: &str, value: f64, copies: u32) -> Checked<f64> {
        let value = non_negative(key, value)?;
        self.needs_demonstration(key, value > 0.0)?;
        if value > 0.0 && copies < 2 {
            return Err(problem(
                key,
                "acts on the demonstration's copies: needs ssa.demonstration_copies >= 2",
            ));
        }
        Ok(value)
    }

    fn demonstration_noise(&self, copies: u32) -> Checked<f64> {
        let key = "ssa.demonstration_noise";
        let noise = self.demonstration_option(key, self.demonstration_noise, copies)?;
        if noise > 0.0 && self.demonstration_spread_s > 0.0 {
            return Err(problem(key, "and ssa.demonstration_spread_s: choose one"));
        }
        Ok(noise)
    }

    fn demonstration_kept(&self) -> Checked<bool> {
        let kept = self.demonstration_kept;
        self.needs_demonstration("ssa.demonstration_kept", kept)?;
        Ok(kept)
    }

    /// An expert other than the default labels DART copies: it needs `demonstration_noise`.
    fn demonstration_expert(&self) -> Checked<DemonstrationExpert> {
        let expert = self.demonstration_expert;
        if !expert.is_default() && self.demonstration_noise == 0.0 {
            return Err(problem(
                "ssa.demonstration_expert",
                "drives the DART copies: needs ssa.demonstration_noise > 0",
            ));
        }
        Ok(expert)
    }

    /// A key that is set (`set`) acts on the demonstration, so it needs one.
    fn needs_demonstration(&self, key: &str, set: bool) -> Checked<()> {
        if set && self.demonstration.is_none() {
            return Err(problem(key, "needs ssa.demonstration = \"optimal\""));
        }
        Ok(())
    }

    pub fn resolve(&self, training: &TrainingSectionConfig) -> Checked<SsaSectionConfig> {
        let next_update = self.tree_depth == TreeDepth::NextUpdate;
        let depth = if next_update {
            DepthRule::NextUpdate {
                t_up: training.t_up,
            }
        } else {
            DepthRule::Fixed {
                levels: count("ssa.tree_levels", self.tree_levels, 0)?,
            }
        };
        let search = SearchSettings {
            width: count("ssa.tree_width", self.tree_width, 1)?,
            discount: unit_interval("ssa.tree_discount", self.tree_discount)?,
            depth,
        };
        let search = SearchConfig::new(&search).map_err(|e| {
            let key = match e {
                super::searching_tree::SearchError::Config { key: "width", .. } => "ssa.tree_width",
                super::searching_tree::SearchError::Config {
                    key: "discount", ..
                } => "ssa.tree_discount",
                _ if next_update => "ssa.tree_width",
                _ => "ssa.tree_levels",
            };
            problem(key, e.to_string())
        })?;
        let n_hat = count("ssa.best_trajectories", self.best_trajectories, 1)?;
        let imitation = ImitationSettings {
            capacity: n_hat,
            batch_trajectories: count("ssa.bc_batch_trajectories", self.bc_batch_trajectories, 1)?,
            lr_factor: positive("ssa.actor_lr_factor", self.actor_lr_factor)? as f32,
            epsilon_hat: positive("ssa.epsilon_hat", self.epsilon_hat)?,
            deploy_rule: self.deploy_rule,
            deploy_min_trajectories: count(
                "ssa.deploy_min_trajectories",
                self.deploy_min_trajectories,
                1,
            )?,
            updates: count("ssa.bc_updates", self.bc_updates, 1)?,
            every_agent_updates: count(
                "ssa.bc_every_agent_updates",
                self.bc_every_agent_updates,
                1,
            )?,
            fresh_episode_check: self.deploy_fresh_episode,
        };
        let imitation = ImitationConfig::new(&imitation).map_err(|e| {
            let super::additional_actor::ImitationError::Config { key, problem: p } = e;
            let key = match key {
                "capacity" => "ssa.best_trajectories",
                "batch_trajectories" => "ssa.bc_batch_trajectories",
                "deploy_min_trajectories" => "ssa.deploy_min_trajectories",
                "lr_factor" => "ssa.actor_lr_factor",
                "updates" => "ssa.bc_updates",
                "every_agent_updates" => "ssa.bc_every_agent_updates",
                _ => "ssa.epsilon_hat",
            };
            problem(key, format!("{p} (best_trajectories is N-hat)"))
        })?;
        let demonstration_copies = self.demonstration_copies(n_hat)?;
        Ok(SsaSectionConfig {
            search,
            tree_leaf_value: self.tree_leaf_value,
            imitation,
            actor_hidden: layers("ssa.actor_hidden", &self.actor_hidden)?,
            store_rejected: self.store_rejected,
            demonstration: self.demonstration,
            demonstration_copies,
            demonstration_spread_s: self.demonstration_option(
                "ssa.demonstration_spread_s",
                self.demonstration_spread_s,
                demonstration_copies,
            )?,
            demonstration_noise: self.demonstration_noise(demonstration_copies)?,
            demonstration_kept: self.demonstration_kept()?,
            demonstration_expert: self.demonstration_expert()?,
        })
    }
}
