//! The hyperparameter sections of a pipeline file, `[shield]`, `[ddpg]`, `[sac]`, `[training]`
//! and `[ssa]`, as a user writes them ([`HyperSettings`]), validated ([`HyperConfig`], once per
//! sweep point when the plan is built) and as a cell carries them ([`CellHyper`]: the settings
//! for its canonical TOML and its point's [`HyperConfig`]).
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
//! TOML (and so into its key and the Parquet provenance) as `[hyper.<section>]`, `[ssa]` in the
//! flat form of before its tables. Sweeps over these keys are [`super::sweep`]'s.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::vocabulary::{protected, Algo, Variant};
pub use crate::agents::settings::{DdpgSettings, NoiseKind, SacSettings};
use crate::agents::{DdpgConfig, SacConfig};
use crate::nn::Backend;
pub(super) use crate::settings::{problem, Checked, Problem};
use crate::shield::{Monitor, ShieldConfig, Spec};
use crate::ssa::settings::{SsaSectionConfig, TrainingSectionConfig};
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

/// Every section validated (the defaults where a cell reads no section): what a cell's runner
/// takes, resolved once per sweep point when the plan is built.
#[derive(Debug, Clone, PartialEq)]
pub struct HyperConfig {
    pub shield: ShieldConfig,
    pub ddpg: DdpgConfig,
    pub sac: SacConfig,
    pub training: TrainingSectionConfig,
    pub ssa: SsaSectionConfig,
}

/// Every section validated: `[training]` first, whose minibatches the agents and whose `t_up`
/// the tree take.
impl TryFrom<&HyperSettings> for HyperConfig {
    type Error = Problem;

    fn try_from(s: &HyperSettings) -> Checked<HyperConfig> {
        let training = TrainingSectionConfig::try_from(&s.training)?;
        Ok(HyperConfig {
            shield: check_shield(&s.shield)?,
            ddpg: DdpgConfig::try_from((&s.ddpg, training.minibatches()))?,
            sac: SacConfig::try_from((&s.sac, training.minibatches()))?,
            ssa: SsaSectionConfig::try_from((&s.ssa, &training))?,
            training,
        })
    }
}

impl Default for HyperConfig {
    fn default() -> Self {
        HyperConfig::try_from(&HyperSettings::default()).expect("the paper's defaults are valid")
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
    /// In the flat form of before `[ssa]`'s tables ([`SsaSettings::canonical`]), so the keys
    /// of the cells of before stay as they were.
    #[serde(
        skip_serializing_if = "Option::is_none",
        serialize_with = "serialize_canonical_ssa"
    )]
    ssa: Option<SsaSettings>,
    /// The swept partitions after `seed=`: (hive key, value), in order.
    #[serde(skip)]
    partitions: Vec<(String, String)>,
    /// Every section validated, shared by the cells of one sweep point.
    #[serde(skip)]
    config: Arc<HyperConfig>,
}

impl CellHyper {
    /// The sections a cell of `algo` in `variant` reads, as written in `settings`, and `config`,
    /// their validation (the plan's, for the cell's sweep point), with the cell's swept
    /// partitions.
    pub(super) fn new(
        settings: &HyperSettings,
        config: Arc<HyperConfig>,
        algo: Algo,
        variant: Option<Variant>,
        partitions: Vec<(String, String)>,
    ) -> CellHyper {
        let take = |s: &str| reads_section(s, algo, variant);
        CellHyper {
            shield: take("shield").then(|| settings.shield.clone()),
            ddpg: take("ddpg").then(|| settings.ddpg.clone()),
            sac: take("sac").then(|| settings.sac.clone()),
            training: take("training").then(|| settings.training.clone()),
            ssa: take("ssa").then(|| settings.ssa.clone()),
            partitions,
            config,
        }
    }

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

    /// Every section validated (the defaults where the cell reads none).
    pub fn config(&self) -> &HyperConfig {
        &self.config
    }

    /// The network backend the cell's agent trains on.
    pub fn backend(&self) -> Backend {
        self.config.training.backend
    }

    /// Algorithm 2's settings for `episodes` training episodes of `section_steps` steps each:
    /// the warm-up is capped at `warmup_max_share` of the expected training steps.
    pub fn ssa_config(
        &self,
        episodes: u32,
        execution_episodes: u32,
        section_steps: u32,
    ) -> SsaConfig {
        let (t, s) = (&self.config.training, &self.config.ssa);
        let expected_steps = u64::from(episodes) * u64::from(section_steps);
        let cap = (expected_steps as f64 * t.warmup_max_share) as u64;
        SsaConfig {
            training: TrainingConfig {
                episodes,
                warmup_steps: t.warmup_steps.min(cap),
                t_up: t.t_up,
                reward_scale: t.reward_scale,
            },
            execution_episodes,
            overspeed_penalty: t.overspeed_penalty,
            store_rejected: s.store_rejected,
            search: s.search,
            imitation: s.imitation,
            imitation_hidden: s.imitation_hidden.clone(),
            record_every: t.record_every,
            demonstration: None,
            leaf_value: None,
        }
    }
}

fn serialize_canonical_ssa<S: serde::Serializer>(
    ssa: &Option<SsaSettings>,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    ssa.as_ref()
        .map(SsaSettings::canonical)
        .serialize(serializer)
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
        let cell = CellHyper::default();
        assert_eq!(cell.config().shield, ShieldConfig::default());
        assert_eq!(cell.config().ddpg, DdpgConfig::default());
        assert_eq!(cell.config().sac, SacConfig::default());
        // The runner's warm-up: the paper's 1000 steps, capped at a tenth of the expected steps.
        let d = SsaConfig::default();
        let s = cell.ssa_config(30, 5, 100);
        assert_eq!(s.training.warmup_steps, 300);
        assert_eq!(cell.ssa_config(500, 5, 100).training.warmup_steps, 1000);
        assert_eq!(s.training.t_up, d.training.t_up);
        assert_eq!(s.training.reward_scale, d.training.reward_scale);
        assert_eq!(s.search, d.search);
        assert_eq!(s.imitation, d.imitation);
        assert_eq!(s.imitation_hidden, d.imitation_hidden);
        assert_eq!(s.overspeed_penalty, d.overspeed_penalty);
        assert_eq!(s.store_rejected, d.store_rejected);
        assert_eq!(s.record_every, d.record_every);
    }

    #[test]
    fn defaults_read_as_the_paper_writes_them() {
        let text = toml::to_string(&HyperSettings::default()).unwrap();
        assert!(text.contains("actor_lr = 0.00001"), "{text}");
        assert!(text.contains("q_lr = 0.00003"), "{text}");
        assert!(text.contains("gamma = 0.99"), "{text}");
    }
}
