//! Hyperparameters in a pipeline file: the `[shield]`, `[ddpg]`, `[sac]`, `[training]` and `[ssa]`
//! override sections and the `[grid.sweep]` table that sweeps any of them (and any `[env]` key).
//!
//! Each section is a raw serde struct (`deny_unknown_fields`, every key optional, defaults = the
//! paper's `table1` / `table2` values taken from the real configs' `Default`s) that validation turns
//! into the real config types ([`DdpgConfig`], [`SacConfig`], [`ShieldConfig`] with its LTL spec
//! compiled, [`SsaConfig`]); every problem names the full key (`sac.actor_lr`, `shield.spec`).
//!
//! A cell carries only the sections its algorithm and variant read ([`CellHyper`]): a DDPG cell
//! has `ddpg` and `training`, a shielded one also `shield` and `ssa`, a fixed policy none, so a
//! change to the SAC settings reruns only SAC cells. The carried sections are written into the
//! cell's canonical TOML (and so into its key and the Parquet provenance) as `[hyper.<section>]`.
//!
//! Sweeps: `[grid.sweep]` maps a dotted key to a list of values, e.g.
//! `"sac.actor_lr" = [1e-5, 3e-5]`. The plan is the cartesian product of the grid with every swept
//! key; each swept key becomes a hive partition after `seed=` named by the key with `_` for `.`
//! (`.../seed=1/sac_actor_lr=3e-05`), keys in sorted order. Every cell gets every swept partition,
//! because DuckDB (and polars' hive scan) reject a tree whose files differ in their partitions: a
//! cell that does not read a swept key (a DDPG cell under a `sac.*` sweep, a fixed policy, a
//! `drl` cell under an `ssa.tree_width` sweep) runs once, and its partition holds the base value
//! (the override, or the default) of that key.
//!
//! Partition values: integers and booleans as written, floats as Python's `repr` writes them
//! (`3e-05`, `0.99`, `1.0`), lists of integers joined by `x` (`64x64`), names of letters, digits,
//! `.`, `_` and `-` as they are, anything else (an LTL formula) as `h` + the first 8 hex digits of
//! the SHA-256 of its TOML text, and an unset optional key as `default`. Readers see them as
//! strings.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::spec::{hex, Algo, Variant};
use super::PipelineError;
use crate::agents::{DdpgConfig, NoiseConfig, SacConfig, Temperature};
use crate::nn::Backend;
use crate::shield::{Monitor, Replacement, Shield, ShieldConfig, Spec};
use crate::sim::env::{EnvConfig, EnvError, TrainEnv};
use crate::sim::line::Line;
use crate::ssa::additional_actor::{DeployRule, ImitationConfig, ImitationSettings};
use crate::ssa::searching_tree::{DepthRule, SearchConfig, SearchSettings};
use crate::ssa::training::TrainingConfig;
use crate::ssa::SsaConfig;

/// The sections a sweep key may start with.
pub const SWEEPABLE: [&str; 6] = ["env", "shield", "ddpg", "sac", "training", "ssa"];

/// A problem with one key: the full dotted key and what is wrong.
#[derive(Debug, Clone, PartialEq)]
struct Problem {
    key: String,
    problem: String,
}

fn problem(key: &str, problem: impl Into<String>) -> Problem {
    Problem {
        key: key.to_string(),
        problem: problem.into(),
    }
}

type Checked<T> = Result<T, Problem>;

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

fn one_of<T: Copy>(key: &str, text: &str, known: &[(&str, T)]) -> Checked<T> {
    known
        .iter()
        .find(|(name, _)| *name == text)
        .map(|(_, v)| *v)
        .ok_or_else(|| {
            let names: Vec<&str> = known.iter().map(|(n, _)| *n).collect();
            problem(
                key,
                format!("unknown value `{text}` (known: {})", names.join(", ")),
            )
        })
}

/// `[shield]`: the safety specification and how `lambda_S` replaces an unsafe action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShieldSettings {
    /// LTL text over the environment's propositions, in the safety fragment.
    pub spec: String,
    /// Levels of the action grid over [-1, 1] `A'` is drawn from (2..=1001).
    pub action_levels: i64,
    /// `closest` or `witness`.
    pub replacement: String,
}

const REPLACEMENTS: [(&str, Replacement); 2] = [
    ("closest", Replacement::Closest),
    ("witness", Replacement::Witness),
];

impl Default for ShieldSettings {
    fn default() -> Self {
        let d = ShieldConfig::default();
        ShieldSettings {
            spec: d.spec,
            action_levels: i64::from(d.action_levels),
            replacement: name_of(&REPLACEMENTS, d.replacement),
        }
    }
}

fn name_of<T: PartialEq>(known: &[(&str, T)], value: T) -> String {
    known
        .iter()
        .find(|(_, v)| *v == value)
        .map(|(n, _)| n.to_string())
        .expect("every value is named")
}

impl ShieldSettings {
    /// Compiles the spec (parse, safety fragment, monitor) and checks the grid.
    fn resolve(&self) -> Checked<ShieldConfig> {
        let levels = count("shield.action_levels", self.action_levels, 2)?;
        if levels > 1001 {
            return Err(problem(
                "shield.action_levels",
                format!("{levels} must lie in 2..=1001"),
            ));
        }
        let replacement = one_of("shield.replacement", &self.replacement, &REPLACEMENTS)?;
        let spec = Spec::parse(&self.spec).map_err(|e| problem("shield.spec", e.to_string()))?;
        Monitor::compile(&spec).map_err(|e| problem("shield.spec", e.to_string()))?;
        Ok(ShieldConfig {
            spec: self.spec.clone(),
            action_levels: levels,
            replacement,
        })
    }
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
    pub noise: String,
    pub ou_theta: f64,
    pub ou_sigma: f64,
    pub ou_mu: f64,
    pub ou_dt: f64,
    /// lambda of the Gaussian noise (used with `noise = "gaussian"`).
    pub gaussian_lambda: f64,
}

const NOISES: [(&str, bool); 2] = [("ou", true), ("gaussian", false)];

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
            } => ("ou", (theta, sigma, mu, dt), 0.1),
            NoiseConfig::Gaussian { lambda } => ("gaussian", (0.15, 0.2, 0.0, 1.0), lambda),
        };
        DdpgSettings {
            hidden: d.hidden.iter().map(|&n| n as i64).collect(),
            actor_lr: widen(d.actor_lr),
            critic_lr: widen(d.critic_lr),
            gamma: widen(d.gamma),
            tau: widen(d.tau),
            noise: noise.to_string(),
            ou_theta: widen(theta),
            ou_sigma: widen(sigma),
            ou_mu: widen(mu),
            ou_dt: widen(dt),
            gaussian_lambda: widen(lambda),
        }
    }
}

impl DdpgSettings {
    fn resolve(&self, training: &TrainingParams) -> Checked<DdpgConfig> {
        let ou = one_of("ddpg.noise", &self.noise, &NOISES)?;
        let noise = if ou {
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
    fn resolve(&self, training: &TrainingParams) -> Checked<SacConfig> {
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
struct TrainingParams {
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
    fn resolve(&self) -> Checked<TrainingParams> {
        let warmup_steps = u64::try_from(self.warmup_steps).map_err(|_| {
            problem(
                "training.warmup_steps",
                format!("{} must not be negative", self.warmup_steps),
            )
        })?;
        Ok(TrainingParams {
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
    pub tree_depth: String,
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
    pub deploy_rule: String,
    /// Trajectories D-hat must hold before mu-hat can be deployed.
    pub deploy_min_trajectories: i64,
    /// Gradient steps of mu-hat on each sampled B-hat (Algorithm 2's "many updates").
    pub bc_updates: i64,
    /// Also store a rejected action as a terminal transition (`shield` and `ssa` variants).
    pub store_rejected: bool,
}

const DEPTHS: [(&str, bool); 2] = [("next-update", true), ("fixed", false)];

const DEPLOY_RULES: [(&str, DeployRule); 2] = [
    ("beats-actor", DeployRule::BeatsActor),
    ("epsilon-hat", DeployRule::EpsilonHat),
];

impl Default for SsaSettings {
    fn default() -> Self {
        let s = SsaConfig::default();
        let search = SearchSettings::default();
        let im = ImitationSettings::default();
        let (depth, levels) = match search.depth {
            DepthRule::NextUpdate { t_up } => ("next-update", t_up.saturating_sub(1) as i64),
            DepthRule::Fixed { levels } => ("fixed", i64::from(levels)),
        };
        SsaSettings {
            tree_width: i64::from(search.width),
            tree_discount: search.discount,
            tree_depth: depth.to_string(),
            tree_levels: levels,
            actor_hidden: s.imitation_hidden.iter().map(|&n| n as i64).collect(),
            actor_lr_factor: widen(im.lr_factor),
            best_trajectories: i64::from(im.capacity),
            bc_batch_trajectories: i64::from(im.batch_trajectories),
            epsilon_hat: im.epsilon_hat,
            deploy_rule: im.deploy_rule.as_str().to_string(),
            deploy_min_trajectories: i64::from(im.deploy_min_trajectories),
            bc_updates: i64::from(im.updates),
            store_rejected: s.store_rejected,
        }
    }
}

/// `[ssa]` validated.
#[derive(Debug, Clone, PartialEq)]
struct SsaParams {
    search: SearchConfig,
    imitation: ImitationConfig,
    actor_hidden: Vec<usize>,
    store_rejected: bool,
}

impl SsaSettings {
    fn resolve(&self, training: &TrainingParams) -> Checked<SsaParams> {
        let next_update = one_of("ssa.tree_depth", &self.tree_depth, &DEPTHS)?;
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
            deploy_rule: one_of("ssa.deploy_rule", &self.deploy_rule, &DEPLOY_RULES)?,
            deploy_min_trajectories: count(
                "ssa.deploy_min_trajectories",
                self.deploy_min_trajectories,
                1,
            )?,
            updates: count("ssa.bc_updates", self.bc_updates, 1)?,
        };
        let imitation = ImitationConfig::new(&imitation).map_err(|e| {
            let crate::ssa::additional_actor::ImitationError::Config { key, problem: p } = e;
            let key = match key {
                "capacity" => "ssa.best_trajectories",
                "batch_trajectories" => "ssa.bc_batch_trajectories",
                "deploy_min_trajectories" => "ssa.deploy_min_trajectories",
                "lr_factor" => "ssa.actor_lr_factor",
                "updates" => "ssa.bc_updates",
                _ => "ssa.epsilon_hat",
            };
            problem(key, format!("{p} (best_trajectories is N-hat)"))
        })?;
        Ok(SsaParams {
            search,
            imitation,
            actor_hidden: layers("ssa.actor_hidden", &self.actor_hidden)?,
            store_rejected: self.store_rejected,
        })
    }
}

/// Every hyperparameter section of a pipeline, as written (the raw structs).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HyperSettings {
    pub shield: ShieldSettings,
    pub ddpg: DdpgSettings,
    pub sac: SacSettings,
    pub training: TrainingSettings,
    pub ssa: SsaSettings,
}

impl HyperSettings {
    /// Validates every section; returns the shield's config, which the per-section check needs.
    fn check(&self) -> Checked<ShieldConfig> {
        let shield = self.shield.resolve()?;
        let training = self.training.resolve()?;
        self.ddpg.resolve(&training)?;
        self.sac.resolve(&training)?;
        self.ssa.resolve(&training)?;
        Ok(shield)
    }
}

/// The hyperparameter sections one cell reads, validated by the plan (fields are private: only
/// [`HyperPlan`] builds a non-empty one). An absent section means the defaults. Serialises as the
/// raw sections (`[hyper.sac]`, ...) into the canonical TOML.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct CellHyper {
    #[serde(skip_serializing_if = "Option::is_none")]
    shield: Option<ShieldSettings>,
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
}

const VALIDATED: &str = "validated when the plan was built";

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

    fn training_params(&self) -> TrainingParams {
        self.training
            .clone()
            .unwrap_or_default()
            .resolve()
            .expect(VALIDATED)
    }

    /// The network backend the cell's agent trains on.
    pub fn backend(&self) -> Backend {
        self.training_params().backend
    }

    pub fn shield_config(&self) -> ShieldConfig {
        self.shield
            .clone()
            .unwrap_or_default()
            .resolve()
            .expect(VALIDATED)
    }

    pub fn ddpg_config(&self) -> DdpgConfig {
        let t = self.training_params();
        self.ddpg
            .clone()
            .unwrap_or_default()
            .resolve(&t)
            .expect(VALIDATED)
    }

    pub fn sac_config(&self) -> SacConfig {
        let t = self.training_params();
        self.sac
            .clone()
            .unwrap_or_default()
            .resolve(&t)
            .expect(VALIDATED)
    }

    /// Algorithm 2's settings for `episodes` training episodes of `section_steps` steps each:
    /// the warm-up is capped at `warmup_max_share` of the expected training steps.
    pub fn ssa_config(
        &self,
        episodes: u32,
        execution_episodes: u32,
        section_steps: u32,
    ) -> SsaConfig {
        let t = self.training_params();
        let s = self
            .ssa
            .clone()
            .unwrap_or_default()
            .resolve(&t)
            .expect(VALIDATED);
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
            imitation_hidden: s.actor_hidden,
            record_training_every: t.record_every,
        }
    }
}

/// Which sections a cell of `algo` in `variant` reads.
fn reads_section(section: &str, algo: Algo, variant: Variant) -> bool {
    let protected = algo.learns() && matches!(variant, Variant::Shield | Variant::Ssa);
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
fn reads_key(key: &str, algo: Algo, variant: Variant) -> bool {
    let (section, field) = key.split_once('.').unwrap_or((key, ""));
    if section == "ssa" && field != "store_rejected" {
        return algo.learns() && variant == Variant::Ssa;
    }
    reads_section(section, algo, variant)
}

/// Everything a sweep may change: the environment and the hyperparameter sections.
#[derive(Debug, Clone, PartialEq)]
struct Settings {
    env: EnvConfig,
    hyper: HyperSettings,
}

/// Why a value could not be set at a key.
enum SetError {
    Unknown(String),
    Invalid(String),
}

impl Settings {
    /// Sets the dotted `key` to `value` (checked by the section's raw struct).
    fn set(&mut self, key: &str, value: &toml::Value) -> Result<(), SetError> {
        let mut parts = key.split('.');
        let section = parts.next().unwrap_or_default();
        let path: Vec<&str> = parts.collect();
        if path.is_empty() || path.iter().any(|p| p.is_empty()) {
            return Err(SetError::Unknown(format!(
                "`{key}` is not a dotted key `<section>.<name>` (sections: {})",
                SWEEPABLE.join(", ")
            )));
        }
        match section {
            "env" => set_in(&mut self.env, &path, value),
            "shield" => set_in(&mut self.hyper.shield, &path, value),
            "ddpg" => set_in(&mut self.hyper.ddpg, &path, value),
            "sac" => set_in(&mut self.hyper.sac, &path, value),
            "training" => set_in(&mut self.hyper.training, &path, value),
            "ssa" => set_in(&mut self.hyper.ssa, &path, value),
            _ => Err(SetError::Unknown(format!(
                "unknown section `{section}` (sweepable: {})",
                SWEEPABLE.join(", ")
            ))),
        }
    }

    /// The value at a dotted key after resolution (`None`: an unset optional key).
    fn get(&self, key: &str) -> Option<toml::Value> {
        let (section, rest) = key.split_once('.')?;
        let value = match section {
            "env" => toml::Value::try_from(&self.env),
            "shield" => toml::Value::try_from(&self.hyper.shield),
            "ddpg" => toml::Value::try_from(&self.hyper.ddpg),
            "sac" => toml::Value::try_from(&self.hyper.sac),
            "training" => toml::Value::try_from(&self.hyper.training),
            "ssa" => toml::Value::try_from(&self.hyper.ssa),
            _ => return None,
        }
        .ok()?;
        rest.split('.')
            .try_fold(value, |v, p| v.as_table().and_then(|t| t.get(p)).cloned())
    }

    /// The sections `algo` in `variant` reads, with the cell's swept partitions.
    fn for_cell(
        &self,
        algo: Algo,
        variant: Variant,
        partitions: Vec<(String, String)>,
    ) -> CellHyper {
        let take = |s: &str| reads_section(s, algo, variant);
        CellHyper {
            shield: take("shield").then(|| self.hyper.shield.clone()),
            ddpg: take("ddpg").then(|| self.hyper.ddpg.clone()),
            sac: take("sac").then(|| self.hyper.sac.clone()),
            training: take("training").then(|| self.hyper.training.clone()),
            ssa: take("ssa").then(|| self.hyper.ssa.clone()),
            partitions,
        }
    }
}

/// Sets `path` in `target` through its TOML form, so the raw struct checks names and types.
fn set_in<T: Serialize + DeserializeOwned>(
    target: &mut T,
    path: &[&str],
    value: &toml::Value,
) -> Result<(), SetError> {
    let mut root = toml::Value::try_from(&*target).map_err(|e| SetError::Invalid(e.to_string()))?;
    let mut at = &mut root;
    let (last, parents) = path.split_last().expect("a non-empty path");
    for p in parents {
        let table = at
            .as_table_mut()
            .ok_or_else(|| SetError::Unknown(format!("`{p}` is not inside a table")))?;
        at = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    let table = at
        .as_table_mut()
        .ok_or_else(|| SetError::Unknown(format!("`{last}` is not inside a table")))?;
    table.insert(last.to_string(), value.clone());
    *target = root.try_into().map_err(|e: toml::de::Error| {
        let message = e.message().trim_end().to_string();
        if message.contains("unknown field") {
            SetError::Unknown(message)
        } else {
            SetError::Invalid(message)
        }
    })?;
    Ok(())
}

/// One `[grid.sweep]` entry, validated.
#[derive(Debug, Clone)]
struct Sweep {
    key: String,
    /// The hive key: `key` with `_` for `.`.
    partition: String,
    values: Vec<toml::Value>,
    /// Partition values of `values`, and of the base value (for cells that do not read the key).
    labels: Vec<String>,
    base_label: String,
}

/// The validated hyperparameters of a plan: the base settings and the sweeps over them.
#[derive(Debug, Clone)]
pub(crate) struct HyperPlan {
    base: Settings,
    sweeps: Vec<Sweep>,
}

/// A cell's environment and hyperparameters.
pub(crate) struct CellSettings {
    pub env: EnvConfig,
    pub hyper: CellHyper,
}

impl HyperPlan {
    /// Validates the overrides and the sweeps of a pipeline: every section, every swept value,
    /// every combination of swept values, and (where a cell is shielded) the shield on every
    /// section of the grid. `protects`: whether any cell runs behind the shield.
    pub(crate) fn new(
        file: &Path,
        env: &EnvConfig,
        hyper: &HyperSettings,
        sweep: &toml::Table,
        line: &Line,
        sections: &[String],
        protects: bool,
    ) -> Result<HyperPlan, PipelineError> {
        let err = |key: String, problem: String| PipelineError::Invalid {
            file: file.to_path_buf(),
            key,
            problem,
        };
        let at = |p: Problem| err(p.key, p.problem);
        let base = Settings {
            env: env.clone(),
            hyper: hyper.clone(),
        };
        let shield = base.hyper.check().map_err(at)?;
        let checker = SectionChecker {
            line,
            sections,
            protects,
        };
        checker.check(&base.env, &shield).map_err(at)?;
        let mut flat = BTreeMap::new();
        flatten_sweep("", sweep, &mut flat).map_err(|(key, p)| err(key, p))?;
        let mut sweeps = Vec::new();
        let mut hive_keys = BTreeSet::new();
        for (key, values) in &flat {
            let entry = format!("grid.sweep.\"{key}\"");
            let partition = key.replace('.', "_");
            if values.is_empty() {
                return Err(err(
                    entry,
                    "the sweep is empty: list at least one value".into(),
                ));
            }
            if !hive_keys.insert(partition.clone()) {
                return Err(err(
                    entry,
                    format!("two swept keys share the partition `{partition}`"),
                ));
            }
            let mut labels = Vec::new();
            for (i, value) in values.iter().enumerate() {
                let mut s = base.clone();
                s.set(key, value).map_err(|e| match e {
                    SetError::Unknown(p) => {
                        err(entry.clone(), format!("unknown hyperparameter: {p}"))
                    }
                    SetError::Invalid(p) => err(format!("{entry}[{i}]"), format!("{key}: {p}")),
                })?;
                let label = label(s.get(key).as_ref());
                if labels.contains(&label) {
                    return Err(err(
                        format!("{entry}[{i}]"),
                        format!("value `{label}` is listed twice"),
                    ));
                }
                labels.push(label);
            }
            sweeps.push(Sweep {
                key: key.clone(),
                partition,
                values: values.clone(),
                labels,
                base_label: label(base.get(key).as_ref()),
            });
        }
        let plan = HyperPlan { base, sweeps };
        plan.check_combinations(&checker)
            .map_err(|(key, p)| err(key, p))?;
        Ok(plan)
    }

    /// Every combination of swept values, validated like the overrides they stand for; the
    /// error names the swept value (one sweep) or the combination (several).
    fn check_combinations(&self, checker: &SectionChecker) -> Result<(), (String, String)> {
        if self.sweeps.is_empty() {
            return Ok(()); // the base was checked on its own
        }
        let mut seen = BTreeSet::new();
        for choice in self.product(|_| true) {
            let s = self.settings(&choice);
            let blame = |p: Problem| match self.sweeps.as_slice() {
                [one] => (
                    format!("grid.sweep.\"{}\"[{}]", one.key, choice[0].unwrap_or(0)),
                    format!("{}: {}", p.key, p.problem),
                ),
                _ => {
                    let combo: Vec<String> = self
                        .sweeps
                        .iter()
                        .zip(&choice)
                        .map(|(sw, c)| format!("{} = {}", sw.key, sw.labels[c.unwrap_or(0)]))
                        .collect();
                    (
                        "grid.sweep".to_string(),
                        format!(
                            "the combination {}: {}: {}",
                            combo.join(", "),
                            p.key,
                            p.problem
                        ),
                    )
                }
            };
            let shield = s.hyper.check().map_err(blame)?;
            // The shield per section is the expensive check: once per distinct (env, shield).
            if seen.insert(format!("{:?}{:?}", s.env, shield)) {
                checker.check(&s.env, &shield).map_err(blame)?;
            }
        }
        Ok(())
    }

    /// Index choices over the sweeps: every value where `applies(sweep)`, else the base (`None`).
    fn product(&self, applies: impl Fn(&Sweep) -> bool) -> Vec<Vec<Option<usize>>> {
        let mut out: Vec<Vec<Option<usize>>> = vec![Vec::new()];
        for sweep in &self.sweeps {
            let options: Vec<Option<usize>> = if applies(sweep) {
                (0..sweep.values.len()).map(Some).collect()
            } else {
                vec![None]
            };
            out = out
                .into_iter()
                .flat_map(|prefix| {
                    options.iter().map(move |o| {
                        let mut c = prefix.clone();
                        c.push(*o);
                        c
                    })
                })
                .collect();
        }
        out
    }

    fn settings(&self, choice: &[Option<usize>]) -> Settings {
        let mut s = self.base.clone();
        for (sweep, c) in self.sweeps.iter().zip(choice) {
            if let Some(i) = *c {
                if s.set(&sweep.key, &sweep.values[i]).is_err() {
                    unreachable!("{VALIDATED}");
                }
            }
        }
        s
    }

    /// The settings of every cell of (`algo`, `variant`) for one (section, seed): one per
    /// combination of the swept values the cell reads, in sweep order.
    pub(crate) fn cells_for(&self, algo: Algo, variant: Variant) -> Vec<CellSettings> {
        self.product(|sw| reads_key(&sw.key, algo, variant))
            .into_iter()
            .map(|choice| {
                let s = self.settings(&choice);
                let partitions = self
                    .sweeps
                    .iter()
                    .zip(&choice)
                    .map(|(sw, c)| {
                        let value = c.map_or(&sw.base_label, |i| &sw.labels[i]);
                        (sw.partition.clone(), value.clone())
                    })
                    .collect();
                CellSettings {
                    hyper: s.for_cell(algo, variant, partitions),
                    env: s.env,
                }
            })
            .collect()
    }
}

/// `[grid.sweep]` as (dotted key, values): `"sac.actor_lr" = [..]` and `sac.actor_lr = [..]`
/// (a nested table) both name `sac.actor_lr`.
fn flatten_sweep(
    prefix: &str,
    table: &toml::Table,
    out: &mut BTreeMap<String, Vec<toml::Value>>,
) -> Result<(), (String, String)> {
    for (name, value) in table {
        let key = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        match value {
            toml::Value::Array(values) => {
                if out.insert(key.clone(), values.clone()).is_some() {
                    return Err((format!("grid.sweep.\"{key}\""), "is swept twice".into()));
                }
            }
            toml::Value::Table(inner) => flatten_sweep(&key, inner, out)?,
            other => {
                return Err((
                    format!("grid.sweep.\"{key}\""),
                    format!("a sweep lists its values, e.g. `[1, 2]`, not `{other}`"),
                ))
            }
        }
    }
    Ok(())
}

/// Checks an environment on every section of the grid, and the shield on each where a cell is
/// shielded (a spec whose winning region excludes the start at rest fails here, not mid-run).
struct SectionChecker<'a> {
    line: &'a Line,
    sections: &'a [String],
    protects: bool,
}

impl SectionChecker<'_> {
    fn check(&self, env: &EnvConfig, shield: &ShieldConfig) -> Checked<()> {
        for id in self.sections {
            let section = self.line.section(id).expect("sections are checked first");
            let train_env =
                TrainEnv::new(section, self.line.vehicle(), env).map_err(|e| match e {
                    EnvError::Config {
                        section,
                        key,
                        problem: p,
                    } => problem(&format!("env.{key}"), format!("section {section}: {p}")),
                    other => problem("env", other.to_string()),
                })?;
            if self.protects {
                Shield::new(&train_env, shield)
                    .map_err(|e| problem("shield.spec", format!("section {id}: {e}")))?;
            }
        }
        Ok(())
    }
}

/// A partition value for a resolved setting (see the module doc).
fn label(value: Option<&toml::Value>) -> String {
    let Some(value) = value else {
        return "default".to_string();
    };
    match value {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => float_label(*x),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::String(s) if is_plain_name(s) => s.clone(),
        toml::Value::Array(items) if items.iter().all(toml::Value::is_integer) => {
            if items.is_empty() {
                "none".to_string()
            } else {
                items
                    .iter()
                    .map(|i| i.to_string())
                    .collect::<Vec<_>>()
                    .join("x")
            }
        }
        other => {
            let digest = Sha256::digest(other.to_string().as_bytes());
            format!("h{}", &hex(&digest)[..8])
        }
    }
}

fn is_plain_name(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
}

/// `x` as Python's `repr` writes it: positional for exponents -4..16, else `1e-05` style.
pub fn float_label(x: f64) -> String {
    if !x.is_finite() {
        return x.to_string();
    }
    let sci = format!("{x:e}");
    let (mantissa, exp) = sci.split_once('e').expect("`{:e}` has an exponent");
    let exp: i32 = exp.parse().expect("an integer exponent");
    if x == 0.0 || (-4..16).contains(&exp) {
        let s = x.to_string();
        if s.contains('.') {
            s
        } else {
            format!("{s}.0")
        }
    } else {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{mantissa}e{sign}{:02}", exp.abs())
    }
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

    #[test]
    fn floats_are_labelled_like_python_repr() {
        for (x, want) in [
            (3e-5, "3e-05"),
            (1e-5, "1e-05"),
            (0.99, "0.99"),
            (1.0, "1.0"),
            (0.0001, "0.0001"),
            (2.5e-7, "2.5e-07"),
            (1e16, "1e+16"),
            (123456.0, "123456.0"),
            (-0.5, "-0.5"),
            (0.0, "0.0"),
        ] {
            assert_eq!(float_label(x), want, "{x}");
        }
    }

    #[test]
    fn labels_are_path_safe() {
        let v = |s: &str| toml::Value::String(s.to_string());
        assert_eq!(label(Some(&v("witness"))), "witness");
        let spec = label(Some(&v("G(within_limit) & G(above_floor | stopped)")));
        assert!(spec.starts_with('h') && spec.len() == 9, "{spec}");
        let layers = toml::Value::Array(vec![64.into(), 32.into()]);
        assert_eq!(label(Some(&layers)), "64x32");
        assert_eq!(label(None), "default");
    }
}
