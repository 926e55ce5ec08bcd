//! `[training]` and `[ssa]` as a user writes them (serde, `deny_unknown_fields`, every key
//! optional, the paper's defaults from the configs' own `Default`s: `table1`) and their
//! validation (`TryFrom`) into the training loop's settings, the searching tree's
//! [`SearchConfig`], the additional actor's [`ImitationConfig`] and the demonstration's
//! [`DemonstrationConfig`]; every problem names its full key as written (`ssa.tree.width`, or
//! `ssa.tree_width` in a file that writes the flat keys of before the tables: [`flat`]).

mod flat;

use serde::{Deserialize, Serialize};

pub use self::flat::SsaFile;
use super::additional_actor::{ImitationConfig, ImitationParams};
use super::searching_tree::{DepthRule, SearchConfig, SearchParams};
use super::training::TrainingConfig;
use super::SsaConfig;
use crate::agents::settings::Minibatches;
use crate::agents::DdpgConfig;
use crate::nn::Backend;
use crate::settings::{
    count, layers, non_negative, positive, problem, unit_interval, widen, Checked, Problem,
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
            t_up: t.t_up as i64,
            reward_scale: widen(t.reward_scale),
            batch_size: a.batch_size as i64,
            replay_capacity: a.replay_capacity as i64,
            overspeed_penalty: s.overspeed_penalty,
            record_every: i64::from(s.record_every),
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

impl TryFrom<&TrainingSettings> for TrainingSectionConfig {
    type Error = Problem;

    fn try_from(s: &TrainingSettings) -> Checked<TrainingSectionConfig> {
        let warmup_steps = u64::try_from(s.warmup_steps).map_err(|_| {
            problem(
                "training.warmup_steps",
                format!("{} must not be negative", s.warmup_steps),
            )
        })?;
        Ok(TrainingSectionConfig {
            warmup_steps,
            warmup_max_share: unit_interval("training.warmup_max_share", s.warmup_max_share)?,
            t_up: u64::from(count("training.t_up", s.t_up, 1)?),
            reward_scale: positive("training.reward_scale", s.reward_scale)? as f32,
            batch_size: count("training.batch_size", s.batch_size, 1)? as usize,
            replay_capacity: count("training.replay_capacity", s.replay_capacity, 1)? as usize,
            overspeed_penalty: non_negative("training.overspeed_penalty", s.overspeed_penalty)?,
            record_every: count("training.record_every", s.record_every, 0)?,
            backend: Backend::parse(&s.backend).map_err(|e| problem("training.backend", e))?,
        })
    }
}

/// `[ssa]`: what the replay buffer learns from a rejected action, and three tables: the searching
/// tree (Algorithm 1, [`TreeSettings`]), the additional actor mu-hat and D-hat (section III.C,
/// [`ImitationSettings`]) and the demonstration that seeds D-hat ([`DemonstrationSettings`], not
/// in the paper). serde reads it through [`SsaFile`], which also takes the flat keys of before
/// the tables (`tree_width` for `tree.width`); it writes the tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SsaFile")]
pub struct SsaSettings {
    /// Also store a rejected action as a terminal transition (`shield` and `ssa` variants).
    pub store_rejected: bool,
    pub tree: TreeSettings,
    pub imitation: ImitationSettings,
    pub demonstration: DemonstrationSettings,
    /// How the file wrote `[ssa]`, so a problem names the key as written.
    #[serde(skip)]
    spelling: Spelling,
}

/// Whether `[ssa]` was written with its tables (`[ssa.tree] width`) or with the flat keys of
/// before them (`tree_width`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
enum Spelling {
    #[default]
    Nested,
    Flat,
}

/// Names the keys of one `[ssa.<table>]` as the file wrote them.
#[derive(Debug, Clone, Copy)]
struct Keys {
    table: &'static str,
    spelling: Spelling,
}

impl Keys {
    /// The full dotted key of `field`.
    fn key(self, field: &str) -> String {
        match self.spelling {
            Spelling::Nested => format!("ssa.{}.{field}", self.table),
            Spelling::Flat => format!("ssa.{}", flat::flat_key(self.table, field)),
        }
    }
}

/// `[ssa.tree]`: the searching tree (Algorithm 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TreeSettings {
    /// Expansion width W: actions proposed per node.
    pub width: i64,
    /// Weight of the children's mean return in `eq:treereturn`.
    pub discount: f64,
    /// `next-update` (leaves at the next policy update, with `training.t_up`) or `fixed`.
    pub depth: TreeDepth,
    /// Expansion levels below each root with `depth = "fixed"`.
    pub levels: i64,
    /// What a leaf of the tree adds to its reward (`none`, the default: nothing, the paper's
    /// `eq:treereturn`; `optimal`: the DP's value of the leaf's state, see [`TreeLeafValue`]).
    /// In the canonical TOML only when set, so the default leaves cell keys as they were.
    pub leaf_value: TreeLeafValue,
}

impl Default for TreeSettings {
    fn default() -> Self {
        let search = SearchParams::default();
        let (depth, levels) = match search.depth {
            DepthRule::NextUpdate { t_up } => {
                (TreeDepth::NextUpdate, t_up.saturating_sub(1) as i64)
            }
            DepthRule::Fixed { levels } => (TreeDepth::Fixed, i64::from(levels)),
        };
        TreeSettings {
            width: i64::from(search.width),
            discount: search.discount,
            depth,
            levels,
            leaf_value: TreeLeafValue::None,
        }
    }
}

/// `[ssa.imitation]`: the additional actor mu-hat and D-hat, the trajectories it imitates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImitationSettings {
    /// mu-hat's hidden layers.
    pub hidden: Vec<i64>,
    /// mu-hat's learning rate as a multiple of the agent's actor learning rate.
    pub lr_factor: f64,
    /// N-hat: whole trajectories D-hat keeps.
    pub capacity: i64,
    /// |B-hat|: trajectories per behaviour-cloning minibatch.
    pub batch_trajectories: i64,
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
    pub updates: i64,
    /// One behaviour-cloning update of mu-hat every this many agent updates (1: with each).
    /// In the canonical TOML only when not 1, so the default leaves cell keys as they were.
    pub every_agent_updates: i64,
    /// Confirm a passed deployment check on one fresh noise-free episode of mu-hat and of the
    /// actor (mu-hat is vetoed if its episode does not finish or the actor's finishes with fewer
    /// protects at no loss of return; default true). False keeps the paper's check alone,
    /// scored on the trajectories mu-hat was trained on.
    pub fresh_episode_check: bool,
}

impl Default for ImitationSettings {
    fn default() -> Self {
        let im = ImitationParams::default();
        ImitationSettings {
            hidden: SsaConfig::default()
                .imitation_hidden
                .iter()
                .map(|&n| n as i64)
                .collect(),
            lr_factor: widen(im.lr_factor),
            capacity: i64::from(im.capacity),
            batch_trajectories: i64::from(im.batch_trajectories),
            epsilon_hat: im.epsilon_hat,
            deploy_rule: im.deploy_rule,
            deploy_min_trajectories: i64::from(im.deploy_min_trajectories),
            updates: i64::from(im.updates),
            every_agent_updates: i64::from(im.every_agent_updates),
            fresh_episode_check: im.fresh_episode_check,
        }
    }
}

/// `[ssa.demonstration]`: trajectories D-hat holds before the first training episode; not in
/// the paper. Each key is in the canonical TOML only when not its default, so the default
/// leaves cell keys as they were.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemonstrationSettings {
    /// What seeds D-hat (`none`: the paper's empty D-hat).
    pub kind: Demonstration,
    /// How many of D-hat's N-hat places the demonstration takes (1..=N-hat; default 1): with
    /// N-hat it is all mu-hat imitates until the agent drives a trajectory of a higher return.
    pub copies: i64,
    /// With `kind = "optimal"` and two or more copies: the copies are the DP's profiles at
    /// running times spread evenly over the schedule +- this many seconds, so mu-hat sees what
    /// the optimum does from states beside one profile's path (0, the default: every copy is the
    /// profile at the schedule).
    pub spread_s: f64,
    /// With `kind = "optimal"` and two or more copies: all copies but the first are the DP's
    /// feedback policy driven from rest with Gaussian noise of this standard deviation (action
    /// units) added to its actions, each state labelled with the policy's own action there
    /// (DART), so mu-hat sees how the optimum corrects a drift (0, the default: every copy is
    /// the open-loop profile).
    pub noise: f64,
    /// The copies hold their places in D-hat for the whole training, so no trajectory of the
    /// agent's displaces them by a higher return (false, the default: they compete like any
    /// trajectory). A DART copy's return is its noisy run's, late where the noise cost time,
    /// while its labels are the optimum's.
    pub kept: bool,
    /// With `noise`: the DP policy that drives and labels the DART copies (`feedback`, the
    /// default: one price of time, the schedule's, from every state; `on-time`: the price that
    /// keeps each state's clock to the schedule, so a label behind the clock wins the time back;
    /// `on-time-interpolated`: that price interpolated between the ladder's rungs).
    pub expert: DemonstrationExpert,
}

impl Default for DemonstrationSettings {
    fn default() -> Self {
        DemonstrationSettings {
            kind: Demonstration::None,
            copies: 1,
            spread_s: 0.0,
            noise: 0.0,
            kept: false,
            expert: DemonstrationExpert::Feedback,
        }
    }
}

/// What seeds D-hat before training (`ssa.demonstration.kind`); not in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Demonstration {
    /// The paper's Algorithm 2: D-hat starts empty.
    #[default]
    None,
    /// The optimal-control baseline's minimum-energy profile at the scheduled time (the fastest
    /// profile where the schedule is below it), driven behind the shield: a safe demonstration
    /// that competes with the agent's trajectories for D-hat's places by its return (unless
    /// `ssa.demonstration.kept`).
    Optimal,
}

impl Demonstration {
    pub fn is_none(&self) -> bool {
        *self == Demonstration::None
    }
}

/// The searching tree's leaf value (`ssa.tree.leaf_value`); not in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TreeLeafValue {
    /// A leaf's value is its reward (`eq:treereturn`).
    #[default]
    None,
    /// The reward's per-step terms to go, as the DP of the cell's environment prices them from
    /// the leaf's state (objective `reward`, at the price of time of its optimum at the
    /// schedule): the rest of the section beyond the tree's horizon, so a brake is charged
    /// for the traction that wins its speed back. With `ssa.tree.discount < 1` the estimate is
    /// discounted like a child.
    Optimal,
}

impl TreeLeafValue {
    pub fn is_none(&self) -> bool {
        *self == TreeLeafValue::None
    }
}

/// The DP policy of the DART copies (`ssa.demonstration.expert`); not in the paper.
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
    pub fn is_default(&self) -> bool {
        *self == DemonstrationExpert::default()
    }
}

/// How deep the searching tree expands ([`DepthRule`] without its numbers, which are
/// `training.t_up` and `ssa.tree.levels`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TreeDepth {
    NextUpdate,
    Fixed,
}

impl Default for SsaSettings {
    fn default() -> Self {
        SsaSettings {
            store_rejected: SsaConfig::default().store_rejected,
            tree: TreeSettings::default(),
            imitation: ImitationSettings::default(),
            demonstration: DemonstrationSettings::default(),
            spelling: Spelling::Nested,
        }
    }
}

/// `[ssa]` validated.
#[derive(Debug, Clone, PartialEq)]
pub struct SsaSectionConfig {
    pub search: SearchConfig,
    pub leaf_value: TreeLeafValue,
    pub imitation: ImitationConfig,
    pub imitation_hidden: Vec<usize>,
    pub store_rejected: bool,
    pub demonstration: DemonstrationConfig,
}

/// `[ssa.demonstration]` validated: the kind, how many of D-hat's places it takes, over how many
/// seconds around the schedule the copies' running times spread, the DART noise of the copies
/// after the first (action units) and the DP policy that labels them, and whether they hold
/// their places in D-hat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemonstrationConfig {
    pub kind: Demonstration,
    pub copies: u32,
    pub spread_s: f64,
    pub noise: f64,
    pub kept: bool,
    pub expert: DemonstrationExpert,
}

impl TreeSettings {
    fn resolve(&self, keys: Keys, t_up: u64) -> Checked<SearchConfig> {
        let next_update = self.depth == TreeDepth::NextUpdate;
        let depth = if next_update {
            DepthRule::NextUpdate { t_up }
        } else {
            DepthRule::Fixed {
                levels: count(&keys.key("levels"), self.levels, 0)?,
            }
        };
        let params = SearchParams {
            width: count(&keys.key("width"), self.width, 1)?,
            discount: unit_interval(&keys.key("discount"), self.discount)?,
            depth,
        };
        // Width and discount are checked above: what is left is the size of the tree, set by
        // the width with the paper's depth rule and by the levels with a fixed one.
        SearchConfig::new(&params).map_err(|e| {
            let field = if next_update { "width" } else { "levels" };
            problem(&keys.key(field), e.to_string())
        })
    }
}

impl ImitationSettings {
    fn resolve(&self, keys: Keys) -> Checked<ImitationConfig> {
        let key = |field: &str| keys.key(field);
        let params = ImitationParams {
            capacity: count(&key("capacity"), self.capacity, 1)?,
            batch_trajectories: count(&key("batch_trajectories"), self.batch_trajectories, 1)?,
            lr_factor: positive(&key("lr_factor"), self.lr_factor)? as f32,
            epsilon_hat: positive(&key("epsilon_hat"), self.epsilon_hat)?,
            deploy_rule: self.deploy_rule,
            deploy_min_trajectories: count(
                &key("deploy_min_trajectories"),
                self.deploy_min_trajectories,
                1,
            )?,
            updates: count(&key("updates"), self.updates, 1)?,
            every_agent_updates: count(&key("every_agent_updates"), self.every_agent_updates, 1)?,
            fresh_episode_check: self.fresh_episode_check,
        };
        // The library names its fields as this table does.
        ImitationConfig::new(&params).map_err(|e| {
            let super::additional_actor::ImitationError::Config {
                key: field,
                problem: p,
            } = e;
            problem(
                &key(field),
                format!("{p} (capacity: {}, N-hat)", key("capacity")),
            )
        })
    }
}

impl DemonstrationSettings {
    fn resolve(&self, keys: Keys, capacity: (&str, u32)) -> Checked<DemonstrationConfig> {
        let copies = self.copies(keys, capacity)?;
        Ok(DemonstrationConfig {
            kind: self.kind,
            copies,
            spread_s: self.option(keys, "spread_s", self.spread_s, copies)?,
            noise: self.noise(keys, copies)?,
            kept: self.kept(keys)?,
            expert: self.expert(keys)?,
        })
    }

    /// `capacity`: N-hat, and its key.
    fn copies(&self, keys: Keys, (n_hat_key, n_hat): (&str, u32)) -> Checked<u32> {
        let key = keys.key("copies");
        let copies = count(&key, self.copies, 1)?;
        if copies > n_hat {
            return Err(problem(
                &key,
                format!("{copies} is more than D-hat holds ({n_hat_key} = {n_hat})"),
            ));
        }
        Ok(copies)
    }

    /// A key that shapes the demonstration's copies (`0`: off): it needs `kind = "optimal"` and
    /// at least two copies to act on.
    fn option(&self, keys: Keys, field: &str, value: f64, copies: u32) -> Checked<f64> {
        let key = keys.key(field);
        let value = non_negative(&key, value)?;
        self.needs_demonstration(keys, &key, value > 0.0)?;
        if value > 0.0 && copies < 2 {
            return Err(problem(
                &key,
                format!(
                    "acts on the demonstration's copies: needs {} >= 2",
                    keys.key("copies")
                ),
            ));
        }
        Ok(value)
    }

    fn noise(&self, keys: Keys, copies: u32) -> Checked<f64> {
        let noise = self.option(keys, "noise", self.noise, copies)?;
        if noise > 0.0 && self.spread_s > 0.0 {
            let spread = keys.key("spread_s");
            return Err(problem(
                &keys.key("noise"),
                format!("and {spread}: choose one"),
            ));
        }
        Ok(noise)
    }

    fn kept(&self, keys: Keys) -> Checked<bool> {
        self.needs_demonstration(keys, &keys.key("kept"), self.kept)?;
        Ok(self.kept)
    }

    /// An expert other than the default labels DART copies: it needs `noise`.
    fn expert(&self, keys: Keys) -> Checked<DemonstrationExpert> {
        if !self.expert.is_default() && self.noise == 0.0 {
            return Err(problem(
                &keys.key("expert"),
                format!("drives the DART copies: needs {} > 0", keys.key("noise")),
            ));
        }
        Ok(self.expert)
    }

    /// A key that is set (`set`) acts on the demonstration, so it needs one.
    fn needs_demonstration(&self, keys: Keys, key: &str, set: bool) -> Checked<()> {
        if set && self.kind.is_none() {
            let kind = keys.key("kind");
            return Err(problem(key, format!("needs {kind} = \"optimal\"")));
        }
        Ok(())
    }
}

/// `[ssa]` with `[training]`'s `t_up` (the `next-update` depth rule's).
impl TryFrom<(&SsaSettings, &TrainingSectionConfig)> for SsaSectionConfig {
    type Error = Problem;

    fn try_from(
        (s, training): (&SsaSettings, &TrainingSectionConfig),
    ) -> Checked<SsaSectionConfig> {
        let keys = |table| Keys {
            table,
            spelling: s.spelling,
        };
        let search = s.tree.resolve(keys("tree"), training.t_up)?;
        let imitation = s.imitation.resolve(keys("imitation"))?;
        let n_hat = u32::try_from(imitation.capacity()).expect("N-hat was checked as a u32");
        let imitation_hidden = layers(&keys("imitation").key("hidden"), &s.imitation.hidden)?;
        let capacity = (keys("imitation").key("capacity"), n_hat);
        Ok(SsaSectionConfig {
            search,
            leaf_value: s.tree.leaf_value,
            imitation,
            imitation_hidden,
            store_rejected: s.store_rejected,
            demonstration: s
                .demonstration
                .resolve(keys("demonstration"), (&capacity.0, capacity.1))?,
        })
    }
}
