//! `[ssa]` as serde reads it ([`SsaFile`]): its tables (`[ssa.tree]`, `[ssa.imitation]`,
//! `[ssa.demonstration]`) or the flat keys it had before them (`tree_width` for `tree.width`,
//! ...), which still read so existing files keep working; and the flat form a cell's canonical
//! TOML writes, so no cell key moved when the tables came.

use serde::de::{self, IntoDeserializer, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

use super::{
    Demonstration, DemonstrationExpert, DemonstrationSettings, ImitationSettings, Spelling,
    SsaSettings, TreeDepth, TreeLeafValue, TreeSettings,
};
use crate::ssa::additional_actor::DeployRule;

/// The flat keys of `[ssa.imitation]`'s fields, which had names of their own; the tree's and the
/// demonstration's are `tree_` and `demonstration_` with the field ([`flat_key`]).
const IMITATION_FLAT: [(&str, &str); 10] = [
    ("hidden", "actor_hidden"),
    ("lr_factor", "actor_lr_factor"),
    ("capacity", "best_trajectories"),
    ("batch_trajectories", "bc_batch_trajectories"),
    ("epsilon_hat", "epsilon_hat"),
    ("deploy_rule", "deploy_rule"),
    ("deploy_min_trajectories", "deploy_min_trajectories"),
    ("updates", "bc_updates"),
    ("every_agent_updates", "bc_every_agent_updates"),
    ("fresh_episode_check", "deploy_fresh_episode"),
];

/// The flat key (without `ssa.`) of `field` of the `[ssa.<table>]` table.
pub(super) fn flat_key(table: &str, field: &str) -> String {
    match (table, field) {
        ("demonstration", "kind") => "demonstration".to_string(),
        ("imitation", _) => IMITATION_FLAT
            .iter()
            .find(|(nested, _)| *nested == field)
            .map_or(field, |(_, flat)| flat)
            .to_string(),
        _ => format!("{table}_{field}"),
    }
}

/// `[ssa]` as written, every key optional: the tables, or the flat keys of before them. It also
/// writes the canonical form ([`SsaSettings::canonical`]): the flat keys in this order, the
/// optional ones only when set, exactly the text the cell keys of before hashed. Do not reorder
/// or rename the fields: that would move every SSA cell's key.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SsaFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    tree_width: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tree_discount: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tree_depth: Option<TreeDepth>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tree_levels: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tree_leaf_value: Option<TreeLeafValue>,
    #[serde(skip_serializing_if = "Option::is_none")]
    actor_hidden: Option<Vec<i64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    actor_lr_factor: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    best_trajectories: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bc_batch_trajectories: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    epsilon_hat: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    deploy_rule: Option<DeployRule>,
    #[serde(skip_serializing_if = "Option::is_none")]
    deploy_min_trajectories: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bc_updates: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bc_every_agent_updates: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    deploy_fresh_episode: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    store_rejected: Option<bool>,
    /// The flat `demonstration = "optimal"` or the table `[ssa.demonstration]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    demonstration: Option<DemonstrationFile>,
    #[serde(skip_serializing_if = "Option::is_none")]
    demonstration_copies: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    demonstration_spread_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    demonstration_noise: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    demonstration_kept: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    demonstration_expert: Option<DemonstrationExpert>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tree: Option<TreeSettings>,
    #[serde(skip_serializing_if = "Option::is_none")]
    imitation: Option<ImitationSettings>,
}

/// `ssa.demonstration`: the kind, as the flat key wrote it, or the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
enum DemonstrationFile {
    Kind(Demonstration),
    Table(DemonstrationSettings),
}

impl<'de> Deserialize<'de> for DemonstrationFile {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Either;
        impl<'de> Visitor<'de> for Either {
            type Value = DemonstrationFile;

            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "a demonstration kind (`none`, `optimal`) or a [ssa.demonstration] table",
                )
            }

            fn visit_str<E: de::Error>(self, kind: &str) -> Result<DemonstrationFile, E> {
                Demonstration::deserialize(kind.into_deserializer()).map(DemonstrationFile::Kind)
            }

            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<DemonstrationFile, A::Error> {
                DemonstrationSettings::deserialize(de::value::MapAccessDeserializer::new(map))
                    .map(DemonstrationFile::Table)
            }
        }
        deserializer.deserialize_any(Either)
    }
}

/// Where `[ssa]` wrote `tables` of the three and which flat keys.
struct Forms {
    flat: Vec<String>,
    tables: Vec<&'static str>,
}

impl SsaFile {
    fn forms(&self) -> Forms {
        let table_demonstration = matches!(self.demonstration, Some(DemonstrationFile::Table(_)));
        let tables = [
            ("tree", self.tree.is_some()),
            ("imitation", self.imitation.is_some()),
            ("demonstration", table_demonstration),
        ];
        let written = toml::Value::try_from(self).expect("settings are plain TOML data");
        let flat = written
            .as_table()
            .map(|t| t.keys().cloned().collect::<Vec<_>>())
            .unwrap_or_default()
            .into_iter()
            .filter(|k| k != "store_rejected" && !tables.iter().any(|(t, set)| *set && k == t))
            .collect();
        Forms {
            flat,
            tables: tables
                .iter()
                .filter(|(_, set)| *set)
                .map(|(t, _)| *t)
                .collect(),
        }
    }

    fn tree(&self) -> TreeSettings {
        if let Some(tree) = &self.tree {
            return tree.clone();
        }
        let d = TreeSettings::default();
        TreeSettings {
            width: self.tree_width.unwrap_or(d.width),
            discount: self.tree_discount.unwrap_or(d.discount),
            depth: self.tree_depth.unwrap_or(d.depth),
            levels: self.tree_levels.unwrap_or(d.levels),
            leaf_value: self.tree_leaf_value.unwrap_or(d.leaf_value),
        }
    }

    fn imitation(&self) -> ImitationSettings {
        if let Some(imitation) = &self.imitation {
            return imitation.clone();
        }
        let d = ImitationSettings::default();
        ImitationSettings {
            hidden: self.actor_hidden.clone().unwrap_or(d.hidden),
            lr_factor: self.actor_lr_factor.unwrap_or(d.lr_factor),
            capacity: self.best_trajectories.unwrap_or(d.capacity),
            batch_trajectories: self.bc_batch_trajectories.unwrap_or(d.batch_trajectories),
            epsilon_hat: self.epsilon_hat.unwrap_or(d.epsilon_hat),
            deploy_rule: self.deploy_rule.unwrap_or(d.deploy_rule),
            deploy_min_trajectories: self
                .deploy_min_trajectories
                .unwrap_or(d.deploy_min_trajectories),
            updates: self.bc_updates.unwrap_or(d.updates),
            every_agent_updates: self.bc_every_agent_updates.unwrap_or(d.every_agent_updates),
            fresh_episode_check: self.deploy_fresh_episode.unwrap_or(d.fresh_episode_check),
        }
    }

    fn demonstration(&self) -> DemonstrationSettings {
        let d = DemonstrationSettings::default();
        let kind = match &self.demonstration {
            Some(DemonstrationFile::Table(table)) => return table.clone(),
            Some(DemonstrationFile::Kind(kind)) => *kind,
            None => d.kind,
        };
        DemonstrationSettings {
            kind,
            copies: self.demonstration_copies.unwrap_or(d.copies),
            spread_s: self.demonstration_spread_s.unwrap_or(d.spread_s),
            noise: self.demonstration_noise.unwrap_or(d.noise),
            kept: self.demonstration_kept.unwrap_or(d.kept),
            expert: self.demonstration_expert.unwrap_or(d.expert),
        }
    }
}

/// One form per file: a flat key beside a table would leave two names for one value.
impl TryFrom<SsaFile> for SsaSettings {
    type Error = String;

    fn try_from(file: SsaFile) -> Result<SsaSettings, String> {
        let forms = file.forms();
        if let (Some(flat), Some(table)) = (forms.flat.first(), forms.tables.first()) {
            return Err(format!(
                "ssa.{flat} is a flat key and [ssa.{table}] a table: write [ssa] in one form, \
                 its tables (`[ssa.tree] width = 3`) or the flat keys of before (`tree_width = 3`)"
            ));
        }
        Ok(SsaSettings {
            store_rejected: file
                .store_rejected
                .unwrap_or(SsaSettings::default().store_rejected),
            tree: file.tree(),
            imitation: file.imitation(),
            demonstration: file.demonstration(),
            spelling: if forms.flat.is_empty() {
                Spelling::Nested
            } else {
                Spelling::Flat
            },
        })
    }
}

/// `Some(value)` where the canonical form writes it (`write`), else `None`.
fn written<T>(write: bool, value: T) -> Option<T> {
    write.then_some(value)
}

impl SsaSettings {
    /// The canonical form the cell key hashes: the flat keys of before the tables, the optional
    /// ones (not in the paper) only when they are not their defaults, so their keys stayed as
    /// they were when they came.
    pub fn canonical(&self) -> SsaFile {
        let (t, i, d) = (&self.tree, &self.imitation, &self.demonstration);
        SsaFile {
            tree_width: Some(t.width),
            tree_discount: Some(t.discount),
            tree_depth: Some(t.depth),
            tree_levels: Some(t.levels),
            tree_leaf_value: written(!t.leaf_value.is_none(), t.leaf_value),
            actor_hidden: Some(i.hidden.clone()),
            actor_lr_factor: Some(i.lr_factor),
            best_trajectories: Some(i.capacity),
            bc_batch_trajectories: Some(i.batch_trajectories),
            epsilon_hat: Some(i.epsilon_hat),
            deploy_rule: Some(i.deploy_rule),
            deploy_min_trajectories: Some(i.deploy_min_trajectories),
            bc_updates: Some(i.updates),
            bc_every_agent_updates: written(i.every_agent_updates != 1, i.every_agent_updates),
            deploy_fresh_episode: Some(i.fresh_episode_check),
            store_rejected: Some(self.store_rejected),
            demonstration: written(!d.kind.is_none(), DemonstrationFile::Kind(d.kind)),
            demonstration_copies: written(d.copies != 1, d.copies),
            demonstration_spread_s: written(d.spread_s != 0.0, d.spread_s),
            demonstration_noise: written(d.noise != 0.0, d.noise),
            demonstration_kept: written(d.kept, d.kept),
            demonstration_expert: written(!d.expert.is_default(), d.expert),
            tree: None,
            imitation: None,
        }
    }
}
