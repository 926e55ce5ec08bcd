//! The hyperparameter sections of a pipeline file, `[shield]`, `[ddpg]`, `[sac]`, `[training]`
//! and `[ssa]`, as a user writes them ([`HyperSettings`]) and as a cell carries them
//! ([`CellHyper`]: the settings for its canonical TOML and the configs validated from them once,
//! when the plan is built).
//!
//! Each section is a serde struct (`deny_unknown_fields`, every key optional, defaults = the
//! paper's `table1` / `table2` values taken from the real configs' `Default`s) that validation
//! turns into the real config types ([`DdpgConfig`], [`SacConfig`], [`ShieldConfig`] with its LTL
//! spec compiled, [`SsaConfig`]'s parts); every problem names the full key (`sac.actor_lr`,
//! `shield.spec`).
//!
//! A cell carries only the sections its algorithm and variant read: a DDPG cell has `ddpg` and
//! `training`, a shielded one also `shield` and `ssa`, a fixed policy none, so a change to the SAC
//! settings reruns only SAC cells. The carried sections are written into the cell's canonical
//! TOML (and so into its key and the Parquet provenance) as `[hyper.<section>]`. Sweeps over
//! these keys are [`super::sweep`]'s.

use serde::{Deserialize, Serialize};

use super::vocabulary::{protected, Algo, Variant};
use crate::agents::{DdpgConfig, NoiseConfig, SacConfig, Temperature};
use crate::nn::Backend;
use crate::shield::{Monitor, ShieldConfig, Spec};
use crate::ssa::additional_actor::{DeployRule, ImitationConfig, ImitationSettings};
use crate::ssa::searching_tree::{DepthRule, SearchConfig, SearchSettings};
use crate::ssa::training::TrainingConfig;
use crate::ssa::SsaConfig;

/// A problem with one key: the full dotted key and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Problem {
    pub(super) key: String,
    pub(super) problem: String,
}

pub(super) fn problem(key: &str, problem: impl Into<String>) -> Problem {
    Problem {
        key: key.to_string(),
        problem: problem.into(),
    }
}

pub(super) type Checked<T> = Result<T, Problem>;

/// An f32 default as the f64 its decimal text means (`1e-5`, not `9.99999974e-6`), so defaults
/// read in the canonical TOML as the paper writes them and round-trip to the same f32.
fn widen(x: f32) -> f64 {
    x.to_string().parse().expect("an f32 prints as a number")
}

fn positive(key: &str, x: f64) -> Checked<f64> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(problem(key, format!("{x} must be positive")))
    }
}

/// A positive learning rate that is still positive as f32.
fn learning_rate(key: &str, x: f64) -> Checked<f32> {
    let lr = x as f32;
    if x.is_finite() && lr.is_finite() && lr > 0.0 {
        Ok(lr)
    } else {
        Err(problem(
            key,
            format!("{x} must be a positive learning rate"),
        ))
    }
}

fn non_negative(key: &str, x: f64) -> Checked<f64> {
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(problem(key, format!("{x} must be finite and non-negative")))
    }
}

fn unit_interval(key: &str, x: f64) -> Checked<f64> {
    if (0.0..=1.0).contains(&x) {
        Ok(x)
    } else {
        Err(problem(key, format!("{x} must lie in [0, 1]")))
    }
}

fn count(key: &str, n: i64, at_least: i64) -> Checked<u32> {
    if n < at_least {
        return Err(problem(key, format!("{n} must be at least {at_least}")));
    }
    u32::try_from(n).map_err(|_| problem(key, format!("{n} is too large")))
}

fn layers(key: &str, sizes: &[i64]) -> Checked<Vec<usize>> {
    sizes
        .iter()
        .enumerate()
        .map(|(i, &n)| count(&format!("{key}[{i}]"), n, 1).map(|n| n as usize))
        .collect()
}

/// `[shield]` is the library's own [`ShieldConfig`] (the safety specification, the action grid
/// and how `lambda_S` replaces an unsafe action); this compiles its spec (parse, safety fragment,
/// monitor) and checks the grid, so a bad one is rejected by key when the plan is built.
fn check_shield(c: &ShieldConfig) -> Checked<ShieldConfig> {
    if !(2..=1001).contains(&c.action_levels) {
        let levels = c.action_levels;
        let problem_text = if levels < 2 {
            format!("{levels} must be at least 2")
        } else {
            format!("{levels} must lie in 2..=1001")
        };
        return Err(problem("shield.action_levels", problem_text));
    }
    let spec = Spec::parse(&c.spec).map_err(|e| problem("shield.spec", e.to_string()))?;
    Monitor::compile(&spec).map_err(|e| problem("shield.spec", e.to_string()))?;
    Ok(c.clone())
}

/// `[ddpg]`: networks, learning rates, discount, soft update and exploration noise (`eq:OUnoise`,
/// `eq:Ganoise`). Minibatch and replay size are in `[training]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpgSettings {
    /// Hidden layer widths of actor and critic.
    pub hidden: Vec<i64>,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub gamma: f64,
    pub tau: f64,
    /// `ou` (Ornstein-Uhlenbeck, `eq:OUnoise`) or `gaussian` (`eq:Ganoise`).
    pub noise: Noise,
    pub ou_theta: f64,
    pub ou_sigma: f64,
    pub ou_mu: f64,
    pub ou_dt: f64,
    /// lambda of the Gaussian noise (used with `noise = "gaussian"`).
    pub gaussian_lambda: f64,
}

/// DDPG's exploration noise process (its parameters are the section's `ou_*` and
/// `gaussian_lambda` keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Noise {
    Ou,
    Gaussian,
}

impl Default for DdpgSettings {
    fn default() -> Self {
        let d = DdpgConfig::default();
        // The OU parameters default to Lillicrap et al.'s; lambda to 0.1 (no published value).
        let (noise, (theta, sigma, mu, dt), lambda) = match d.noise {
            NoiseConfig::OrnsteinUhlenbeck {
                theta,
                sigma,
                mu,
                dt,
            } => (Noise::Ou, (theta, sigma, mu, dt), 0.1),
            NoiseConfig::Gaussian { lambda } => (Noise::Gaussian, (0.15, 0.2, 0.0, 1.0), lambda),
        };
        DdpgSettings {
            hidden: d.hidden.iter().map(|&n| n as i64).collect(),
            actor_lr: widen(d.actor_lr),
            critic_lr: widen(d.critic_lr),
            gamma: widen(d.gamma),
            tau: widen(d.tau),
            noise,
            ou_theta: widen(theta),
            ou_sigma: widen(sigma),
            ou_mu: widen(mu),
            ou_dt: widen(dt),
            gaussian_lambda: widen(lambda),
        }
    }
}

impl DdpgSettings {
    fn resolve(&self, training: &TrainingSectionConfig) -> Checked<DdpgConfig> {
        let noise = if self.noise == Noise::Ou {
            if !self.ou_mu.is_finite() {
                return Err(problem(
                    "ddpg.ou_mu",
                    format!("{} must be finite", self.ou_mu),
                ));
            }
            NoiseConfig::OrnsteinUhlenbeck {
                theta: non_negative("ddpg.ou_theta", self.ou_theta)? as f32,
                sigma: non_negative("ddpg.ou_sigma", self.ou_sigma)? as f32,
                mu: self.ou_mu as f32,
                dt: positive("ddpg.ou_dt", self.ou_dt)? as f32,
            }
        } else {
            NoiseConfig::Gaussian {
                lambda: non_negative("ddpg.gaussian_lambda", self.gaussian_lambda)? as f32,
            }
        };
        let config = DdpgConfig {
            hidden: layers("ddpg.hidden", &self.hidden)?,
            actor_lr: learning_rate("ddpg.actor_lr", self.actor_lr)?,
            critic_lr: learning_rate("ddpg.critic_lr", self.critic_lr)?,
            gamma: unit_interval("ddpg.gamma", self.gamma)? as f32,
            tau: soft_update("ddpg.tau", self.tau)?,
            batch_size: training.batch_size,
            replay_capacity: training.replay_capacity,
            noise,
        };
        // The agent's own check is the last word (it names its field).
        config.check().map_err(|p| problem("ddpg", p))?;
        Ok(config)
    }
}

fn soft_update(key: &str, tau: f64) -> Checked<f32> {
    if tau > 0.0 && tau <= 1.0 {
        Ok(tau as f32)
    } else {
        Err(problem(key, format!("{tau} must lie in (0, 1]")))
    }
}

/// `[sac]`: the original SAC's networks, learning rates and entropy temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacSettings {
    pub hidden: Vec<i64>,
    /// The policy network's learning rate.
    pub actor_lr: f64,
    /// The state-value network V's learning rate.
    pub value_lr: f64,
    /// The two soft Q networks' learning rate.
    pub q_lr: f64,
    pub gamma: f64,
    pub tau: f64,
    /// The entropy temperature (the initial one with `auto_alpha`).
    pub alpha: f64,
    /// Tune alpha towards `target_entropy` by gradient descent on `log alpha`.
    pub auto_alpha: bool,
    pub alpha_lr: f64,
    pub target_entropy: f64,
}

impl Default for SacSettings {
    fn default() -> Self {
        let d = SacConfig::default();
        let (alpha, auto_alpha, alpha_lr, target_entropy) = match d.temperature {
            Temperature::Fixed(a) => (a, false, 3e-4, -1.0),
            Temperature::Auto {
                initial,
                lr,
                target_entropy,
            } => (initial, true, lr, target_entropy),
        };
        SacSettings {
            hidden: d.hidden.iter().map(|&n| n as i64).collect(),
            actor_lr: widen(d.policy_lr),
            value_lr: widen(d.value_lr),
            q_lr: widen(d.q_lr),
            gamma: widen(d.gamma),
            tau: widen(d.tau),
            alpha: widen(alpha),
            auto_alpha,
            alpha_lr: widen(alpha_lr),
            target_entropy: widen(target_entropy),
        }
    }
}

impl SacSettings {
    fn resolve(&self, training: &TrainingSectionConfig) -> Checked<SacConfig> {
        let temperature = if self.auto_alpha {
            if !self.target_entropy.is_finite() {
                return Err(problem(
                    "sac.target_entropy",
                    format!("{} must be finite", self.target_entropy),
                ));
            }
            Temperature::Auto {
                initial: positive("sac.alpha", self.alpha)? as f32,
                lr: learning_rate("sac.alpha_lr", self.alpha_lr)?,
                target_entropy: self.target_entropy as f32,
            }
        } else {
            Temperature::Fixed(non_negative("sac.alpha", self.alpha)? as f32)
        };
        let config = SacConfig {
            hidden: layers("sac.hidden", &self.hidden)?,
            policy_lr: learning_rate("sac.actor_lr", self.actor_lr)?,
            value_lr: learning_rate("sac.value_lr", self.value_lr)?,
            q_lr: learning_rate("sac.q_lr", self.q_lr)?,
            gamma: unit_interval("sac.gamma", self.gamma)? as f32,
            tau: soft_update("sac.tau", self.tau)?,
            temperature,
            batch_size: training.batch_size,
            replay_capacity: training.replay_capacity,
        };
        config.check().map_err(|p| problem("sac", p))?;
        Ok(config)
    }
}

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
struct TrainingSectionConfig {
    warmup_steps: u64,
    warmup_max_share: f64,
    t_up: u64,
    reward_scale: f32,
    batch_size: usize,
    replay_capacity: usize,
    overspeed_penalty: f64,
    record_every: u32,
    backend: Backend,
}

impl TrainingSettings {
    fn resolve(&self) -> Checked<TrainingSectionConfig> {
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
    /// actor (mu-hat is deployed only with at most the actor's protects). Written into the
    /// canonical TOML only when set, so the default leaves existing cell keys as they were.
    #[serde(skip_serializing_if = "is_false")]
    pub deploy_fresh_episode: bool,
    /// Also store a rejected action as a terminal transition (`shield` and `ssa` variants).
    pub store_rejected: bool,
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
        }
    }
}

/// `[ssa]` validated.
#[derive(Debug, Clone, PartialEq)]
struct SsaSectionConfig {
    search: SearchConfig,
    imitation: ImitationConfig,
    actor_hidden: Vec<usize>,
    store_rejected: bool,
}

impl SsaSettings {
    fn resolve(&self, training: &TrainingSectionConfig) -> Checked<SsaSectionConfig> {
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
                crate::ssa::searching_tree::SearchError::Config { key: "width", .. } => {
                    "ssa.tree_width"
                }
                crate::ssa::searching_tree::SearchError::Config {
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
            let crate::ssa::additional_actor::ImitationError::Config { key, problem: p } = e;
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
        Ok(SsaSectionConfig {
            search,
            imitation,
            actor_hidden: layers("ssa.actor_hidden", &self.actor_hidden)?,
            store_rejected: self.store_rejected,
        })
    }
}

/// Every hyperparameter section of a pipeline, as written.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HyperSettings {
    pub shield: ShieldConfig,
    pub ddpg: DdpgSettings,
    pub sac: SacSettings,
    pub training: TrainingSettings,
    pub ssa: SsaSettings,
}

impl HyperSettings {
    /// Validates every section; returns the shield's config, which the per-section check needs.
    pub(super) fn check(&self) -> Checked<ShieldConfig> {
        Ok(self.resolve()?.shield)
    }

    /// Every section validated.
    fn resolve(&self) -> Checked<Resolved> {
        let training = self.training.resolve()?;
        Ok(Resolved {
            shield: check_shield(&self.shield)?,
            ddpg: self.ddpg.resolve(&training)?,
            sac: self.sac.resolve(&training)?,
            ssa: self.ssa.resolve(&training)?,
            training,
        })
    }

    /// The sections a cell of `algo` in `variant` reads, validated once here (the plan has
    /// checked them: a problem is a bug), with the cell's swept partitions.
    pub(super) fn for_cell(
        &self,
        algo: Algo,
        variant: Option<Variant>,
        partitions: Vec<(String, String)>,
    ) -> CellHyper {
        let take = |s: &str| reads_section(s, algo, variant);
        CellHyper {
            shield: take("shield").then(|| self.shield.clone()),
            ddpg: take("ddpg").then(|| self.ddpg.clone()),
            sac: take("sac").then(|| self.sac.clone()),
            training: take("training").then(|| self.training.clone()),
            ssa: take("ssa").then(|| self.ssa.clone()),
            partitions,
            resolved: self.resolve().expect("validated when the plan was built"),
        }
    }
}

/// Every section validated (the defaults where a cell reads no section).
#[derive(Debug, Clone, PartialEq)]
struct Resolved {
    shield: ShieldConfig,
    ddpg: DdpgConfig,
    sac: SacConfig,
    training: TrainingSectionConfig,
    ssa: SsaSectionConfig,
}

impl Default for Resolved {
    fn default() -> Self {
        HyperSettings::default()
            .resolve()
            .expect("the paper's defaults are valid")
    }
}

/// The hyperparameter sections one cell reads: as written (an absent section means the
/// defaults; serialised as `[hyper.sac]`, ... into the canonical TOML) and validated. Fields are
/// private: only the plan builds a non-empty one, from settings it has checked.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct CellHyper {
    #[serde(skip_serializing_if = "Option::is_none")]
    shield: Option<ShieldConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ddpg: Option<DdpgSettings>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sac: Option<SacSettings>,
    #[serde(skip_serializing_if = "Option::is_none")]
    training: Option<TrainingSettings>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ssa: Option<SsaSettings>,
    /// The swept partitions after `seed=`: (hive key, value), in order.
    #[serde(skip)]
    partitions: Vec<(String, String)>,
    #[serde(skip)]
    resolved: Resolved,
}

impl CellHyper {
    /// Whether the cell reads no hyperparameter section (fixed policies, the optimum).
    pub fn is_empty(&self) -> bool {
        self.shield.is_none()
            && self.ddpg.is_none()
            && self.sac.is_none()
            && self.training.is_none()
            && self.ssa.is_none()
    }

    /// The swept partitions (hive key, value) that follow `seed=` in the cell's folder.
    pub fn partitions(&self) -> &[(String, String)] {
        &self.partitions
    }

    /// The network backend the cell's agent trains on.
    pub fn backend(&self) -> Backend {
        self.resolved.training.backend
    }

    pub fn shield_config(&self) -> ShieldConfig {
        self.resolved.shield.clone()
    }

    pub fn ddpg_config(&self) -> DdpgConfig {
        self.resolved.ddpg.clone()
    }

    pub fn sac_config(&self) -> SacConfig {
        self.resolved.sac.clone()
    }

    /// Algorithm 2's settings for `episodes` training episodes of `section_steps` steps each:
    /// the warm-up is capped at `warmup_max_share` of the expected training steps.
    pub fn ssa_config(
        &self,
        episodes: u32,
        execution_episodes: u32,
        section_steps: u32,
    ) -> SsaConfig {
        let (t, s) = (&self.resolved.training, &self.resolved.ssa);
        let expected_steps = u64::from(episodes) * u64::from(section_steps);
        let cap = (expected_steps as f64 * t.warmup_max_share) as u64;
        SsaConfig {
            training: TrainingConfig {
                episodes,
                warmup_steps: t.warmup_steps.min(cap),
                update_every: t.t_up,
                reward_scale: t.reward_scale,
            },
            execution_episodes,
            overspeed_penalty: t.overspeed_penalty,
            store_rejected: s.store_rejected,
            search: s.search,
            imitation: s.imitation,
            imitation_hidden: s.actor_hidden.clone(),
            record_training_every: t.record_every,
        }
    }
}

/// Which sections a cell of `algo` in `variant` reads.
fn reads_section(section: &str, algo: Algo, variant: Option<Variant>) -> bool {
    let protected = protected(algo, variant);
    match section {
        "env" => true,
        "ddpg" => algo == Algo::Ddpg,
        "sac" => algo == Algo::Sac,
        "training" => algo.learns(),
        "shield" | "ssa" => protected,
        _ => false,
    }
}

/// Whether a cell reads the dotted `key` (finer than its sections: a `shield` cell carries
/// `[ssa]` for `store_rejected` but builds no tree).
pub(super) fn reads_key(key: &str, algo: Algo, variant: Option<Variant>) -> bool {
    let (section, field) = key.split_once('.').unwrap_or((key, ""));
    if section == "ssa" && field != "store_rejected" {
        return algo.learns() && variant == Some(Variant::Ssa);
    }
    reads_section(section, algo, variant)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_resolve_to_the_real_defaults() {
        assert_eq!(
            HyperSettings::default().check(),
            Ok(ShieldConfig::default())
        );
        let cell = CellHyper::default();
        assert_eq!(cell.shield_config(), ShieldConfig::default());
        assert_eq!(cell.ddpg_config(), DdpgConfig::default());
        assert_eq!(cell.sac_config(), SacConfig::default());
        // The runner's warm-up: the paper's 1000 steps, capped at a tenth of the expected steps.
        let d = SsaConfig::default();
        let s = cell.ssa_config(30, 5, 100);
        assert_eq!(s.training.warmup_steps, 300);
        assert_eq!(cell.ssa_config(500, 5, 100).training.warmup_steps, 1000);
        assert_eq!(s.training.update_every, d.training.update_every);
        assert_eq!(s.training.reward_scale, d.training.reward_scale);
        assert_eq!(s.search, d.search);
        assert_eq!(s.imitation, d.imitation);
        assert_eq!(s.imitation_hidden, d.imitation_hidden);
        assert_eq!(s.overspeed_penalty, d.overspeed_penalty);
        assert_eq!(s.store_rejected, d.store_rejected);
        assert_eq!(s.record_training_every, d.record_training_every);
    }

    #[test]
    fn defaults_read_as_the_paper_writes_them() {
        let text = toml::to_string(&HyperSettings::default()).unwrap();
        assert!(text.contains("actor_lr = 0.00001"), "{text}");
        assert!(text.contains("q_lr = 0.00003"), "{text}");
        assert!(text.contains("gamma = 0.99"), "{text}");
    }
}
