//! The words every part of the pipeline shares: what a cell runs (experiment kind, algorithm,
//! variant) and an experiment's own parameters (transfer source, disturbance, mu-hat structure).
//! The parser, the cells, the hyperparameter sections and the runners all import this module,
//! and it imports none of them.

use std::fmt;

use serde::Serialize;

use crate::baselines::fixed::FixedPolicy;
use crate::ssa::deployed::Disturbance;
pub use crate::ssa::Variant;

/// The experiment kinds of the paper's section V.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Experiment {
    /// Training then execution on each section (Tables III-IV).
    Basic,
    /// A network trained on one section executed on another (Table V).
    Transfer,
    /// Execution under disturbed actions (epsilon_r, delta_r).
    Robustness,
    /// The additional actor's design varied.
    Ablation,
}

impl Experiment {
    pub const ALL: [Experiment; 4] = [
        Experiment::Basic,
        Experiment::Transfer,
        Experiment::Robustness,
        Experiment::Ablation,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Experiment::Basic => "basic",
            Experiment::Transfer => "transfer",
            Experiment::Robustness => "robustness",
            Experiment::Ablation => "ablation",
        }
    }

    pub fn parse(text: &str) -> Option<Experiment> {
        Experiment::ALL.into_iter().find(|e| e.as_str() == text)
    }
}

/// What chooses the actions in a cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Algo {
    Sac,
    Ddpg,
    /// The dynamic-programming minimum-energy baseline.
    Optimal,
    Fixed(FixedPolicy),
}

impl Algo {
    pub fn parse(text: &str) -> Result<Algo, String> {
        match text {
            "sac" => Ok(Algo::Sac),
            "ddpg" => Ok(Algo::Ddpg),
            "optimal" => Ok(Algo::Optimal),
            _ if text == "flat-out" || text.contains(':') => {
                text.parse::<FixedPolicy>().map(Algo::Fixed)
            }
            _ => Err(format!(
                "unknown algorithm `{text}` (known: sac, ddpg, optimal, flat-out, \
                 switching:<coast_from_m>, constant:<a>)"
            )),
        }
    }

    /// Learning algorithms train for `episodes` and come in variants.
    pub fn learns(self) -> bool {
        matches!(self, Algo::Sac | Algo::Ddpg)
    }
}

impl fmt::Display for Algo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Algo::Sac => write!(f, "sac"),
            Algo::Ddpg => write!(f, "ddpg"),
            Algo::Optimal => write!(f, "optimal"),
            Algo::Fixed(p) => write!(f, "{p}"),
        }
    }
}

impl Serialize for Algo {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

/// A cell's variant as its partition and canonical TOML name it: `none` where the algorithm
/// does not learn (nothing to wrap).
pub fn variant_name(variant: Option<Variant>) -> &'static str {
    variant.map_or("none", Variant::as_str)
}

/// Serialises a cell's variant by [`variant_name`].
pub(crate) fn serialize_variant<S: serde::Serializer>(
    variant: &Option<Variant>,
    s: S,
) -> Result<S::Ok, S::Error> {
    s.serialize_str(variant_name(*variant))
}

/// Whether a cell of `algo` in `variant` runs behind the shield.
pub fn protected(algo: Algo, variant: Option<Variant>) -> bool {
    algo.learns() && variant.is_some_and(Variant::protects)
}

/// A structure of the additional actor mu-hat relative to the basic experiment's
/// ([`crate::ssa::SsaConfig::imitation_hidden`]): the paper's six variations and the unchanged
/// one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Learner {
    Same,
    Half,
    Quarter,
    Double,
    Quadruple,
    /// The last hidden layer removed (widths unchanged).
    OneLayerLess,
    /// The last hidden layer repeated.
    OneLayerMore,
}

impl Learner {
    pub const ALL: [Learner; 7] = [
        Learner::Same,
        Learner::Half,
        Learner::Quarter,
        Learner::Double,
        Learner::Quadruple,
        Learner::OneLayerLess,
        Learner::OneLayerMore,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Learner::Same => "same",
            Learner::Half => "half",
            Learner::Quarter => "quarter",
            Learner::Double => "double",
            Learner::Quadruple => "quadruple",
            Learner::OneLayerLess => "one-layer-less",
            Learner::OneLayerMore => "one-layer-more",
        }
    }

    pub fn parse(text: &str) -> Option<Learner> {
        Learner::ALL.into_iter().find(|l| l.as_str() == text)
    }

    /// The hidden layers of this structure given the basic ones (`base`, non-empty).
    pub fn hidden(self, base: &[usize]) -> Vec<usize> {
        let scale = |num: usize, den: usize| -> Vec<usize> {
            base.iter().map(|w| (w * num / den).max(1)).collect()
        };
        match self {
            Learner::Same => base.to_vec(),
            Learner::Half => scale(1, 2),
            Learner::Quarter => scale(1, 4),
            Learner::Double => scale(2, 1),
            Learner::Quadruple => scale(4, 1),
            // A network without hidden layers is linear: keep one.
            Learner::OneLayerLess => base[..base.len().saturating_sub(1).max(1)].to_vec(),
            Learner::OneLayerMore => {
                let mut h = base.to_vec();
                h.extend(base.last().copied());
                h
            }
        }
    }
}

impl Serialize for Learner {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

/// A cell's experiment parameters, validated (all `None` for the basic experiment). Field order
/// is the order of the extra partitions.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ExperimentConfig {
    /// Transfer: the section the deployed actor was trained on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_section: Option<String>,
    /// Robustness: probability of disturbing an action (0: the original run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epsilon_r: Option<f64>,
    /// Robustness: half-width of the uniform disturbance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delta_r: Option<f64>,
    /// Ablation: the additional actor's structure.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learner: Option<Learner>,
}

impl ExperimentConfig {
    pub fn is_empty(&self) -> bool {
        *self == ExperimentConfig::default()
    }

    /// The hive partitions these parameters add after `seed=`.
    pub fn partitions(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        if let Some(s) = &self.source_section {
            out.push(("source_section", s.clone()));
        }
        if let Some(e) = self.epsilon_r {
            out.push(("epsilon_r", e.to_string()));
        }
        if let Some(d) = self.delta_r {
            out.push(("delta_r", d.to_string()));
        }
        if let Some(l) = self.learner {
            out.push(("learner", l.as_str().to_string()));
        }
        out
    }

    /// The robustness disturbance (none outside that experiment).
    pub fn disturbance(&self) -> Disturbance {
        Disturbance {
            epsilon_r: self.epsilon_r.unwrap_or(0.0),
            delta_r: self.delta_r.unwrap_or(0.0),
        }
    }
}

/// Lower-case hex of a digest: content addresses (cell keys, line hashes, partition labels).
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learner_structures_scale_the_basic_layers() {
        let base = [64, 64];
        let cases = [
            (Learner::Same, vec![64, 64]),
            (Learner::Half, vec![32, 32]),
            (Learner::Quarter, vec![16, 16]),
            (Learner::Double, vec![128, 128]),
            (Learner::Quadruple, vec![256, 256]),
            (Learner::OneLayerLess, vec![64]),
            (Learner::OneLayerMore, vec![64, 64, 64]),
        ];
        for (l, want) in cases {
            assert_eq!(l.hidden(&base), want, "{}", l.as_str());
            assert_eq!(Learner::parse(l.as_str()), Some(l));
        }
        assert_eq!(Learner::OneLayerLess.hidden(&[8]), vec![8]);
    }

    #[test]
    fn partitions_follow_the_field_order() {
        let p = ExperimentConfig {
            epsilon_r: Some(0.3),
            delta_r: Some(0.1),
            ..ExperimentConfig::default()
        };
        assert_eq!(
            p.partitions(),
            vec![("epsilon_r", "0.3".into()), ("delta_r", "0.1".into())]
        );
        assert!(ExperimentConfig::default().is_empty());
        assert!(!p.is_empty());
    }

    #[test]
    fn names_round_trip() {
        for e in Experiment::ALL {
            assert_eq!(Experiment::parse(e.as_str()), Some(e));
        }
        assert_eq!(variant_name(None), "none");
        assert_eq!(variant_name(Some(Variant::Ssa)), "ssa");
    }
}
