//! The hyperparameter sections of a pipeline file, `[shield]`, `[ddpg]`, `[sac]`, `[training]`
//! and `[ssa]`, as a user writes them ([`HyperSettings`]) and as a cell carries them
//! ([`CellHyper`]: the settings for its canonical TOML and the configs validated from them once,
//! when the plan is built).
//!
//! Each section is the library's own settings type, beside the config it validates into:
//! [`ShieldConfig`] (its LTL spec compiled here), `agents::settings` ([`DdpgSettings`],
//! [`SacSettings`]) and `ssa::settings` ([`TrainingSettings`], [`SsaSettings`]): serde structs
//! (`deny_unknown_fields`, every key optional, defaults = the paper's `table1` / `table2` values
//! from the configs' `Default`s); every problem names the full key (`sac.actor_lr`,
//! `shield.spec`). This module composes them: `[training]` first, since the agents take their
//! minibatch and replay sizes from it and the tree its `t_up`.
//!
//! A cell carries only the sections its algorithm and variant read: a DDPG cell has `ddpg` and
//! `training`, a shielded one also `shield` and `ssa`, a fixed policy none, so a change to the SAC
//! settings reruns only SAC cells. The carried sections are written into the cell's canonical
//! TOML (and so into its key and the Parquet provenance) as `[hyper.<section>]`. Sweeps over
//! these keys are [`super::sweep`]'s.

use serde::{Deserialize, Serialize};

use super::vocabulary::{protected, Algo, Variant};
pub use crate::agents::settings::{DdpgSettings, Noise, SacSettings};
use crate::agents::{DdpgConfig, SacConfig};
use crate::nn::Backend;
pub(super) use crate::settings::{problem, Checked, Problem};
use crate::shield::{Monitor, ShieldConfig, Spec};
use crate::ssa::settings::{
    Demonstration, DemonstrationExpert, SsaSectionConfig, TrainingSectionConfig, TreeLeafValue,
};
pub use crate::ssa::settings::{SsaSettings, TrainingSettings, TreeDepth};
use crate::ssa::training::TrainingConfig;
use crate::ssa::SsaConfig;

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
            ddpg: self.ddpg.resolve(training.minibatches())?,
            sac: self.sac.resolve(training.minibatches())?,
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
            demonstration: None,
            leaf_value: None,
        }
    }

    /// `ssa.tree_leaf_value`: what the runner builds for [`SsaConfig::leaf_value`].
    pub fn tree_leaf_value(&self) -> TreeLeafValue {
        self.resolved.ssa.tree_leaf_value
    }

    /// `ssa.demonstration*`: what the runner solves for [`SsaConfig::demonstration`].
    pub fn demonstration(&self) -> DemonstrationKeys {
        let s = &self.resolved.ssa;
        DemonstrationKeys {
            kind: s.demonstration,
            copies: s.demonstration_copies,
            spread_s: s.demonstration_spread_s,
            noise: s.demonstration_noise,
            kept: s.demonstration_kept,
            expert: s.demonstration_expert,
        }
    }
}

/// The validated `ssa.demonstration*` keys: the kind, how many of D-hat's places it takes, over
/// how many seconds around the schedule the copies' running times spread, the DART noise of the
/// copies after the first (action units) and the DP policy that labels them, and whether they
/// hold their places in D-hat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemonstrationKeys {
    pub kind: Demonstration,
    pub copies: u32,
    pub spread_s: f64,
    pub noise: f64,
    pub kept: bool,
    pub expert: DemonstrationExpert,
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
