//! The experiment kinds besides `basic` (the paper's section V): their pipeline keys and the
//! extra partitions their cells carry (their runners are [`super::runners`]'s).
//!
//! - `transfer` (Table 5): an actor trained on a source section (`[transfer] sources`, one per
//!   direction, e.g. `up-8`) is executed without further training on every target section of
//!   `grid.sections` with the same direction, behind the variant's protection, followed by the
//!   noise test (every action 1 behind the same protection: shield, tree, the actor as the tree's
//!   proposer). One cell per (target, source): `.../section=<target>/seed=<s>/source_section=<src>`.
//! - `robustness` (fig:robustnessv): the trained policy executed on its own section with each
//!   action disturbed with probability `epsilon_r` by `U[-delta_r, delta_r]` before the shield;
//!   one cell per `(epsilon_r, delta_r)` of `[robustness]` plus the undisturbed original
//!   (`epsilon_r = 0`, `delta_r = 0`): `.../seed=<s>/epsilon_r=<e>/delta_r=<d>`.
//! - `ablation` (fig:Adexp): the basic experiment (training and execution, `ssa` variant) with
//!   the additional actor's hidden layers varied (`grid.learners`): `.../seed=<s>/learner=<l>`.
//!

use serde::Deserialize;

use super::error::PipelineError;
use super::vocabulary::{Algo, Experiment, ExperimentConfig, Learner, Variant};
use crate::sim::line::{Direction, Line};

/// `[transfer]`: where the deployed actors were trained.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TransferSettings {
    sources: Vec<String>,
}

/// `[robustness]`: the disturbance grid (default 0.1, 0.2, ..., 0.5 for both).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RobustnessSettings {
    epsilon_r: Option<Vec<f64>>,
    delta_r: Option<Vec<f64>>,
}

/// The paper's grid of both disturbance parameters.
const PAPER_DISTURBANCE: [f64; 5] = [0.1, 0.2, 0.3, 0.4, 0.5];

/// What the experiment-specific keys of a pipeline file say, before validation.
pub(super) struct KindSettings<'a> {
    pub experiment: Experiment,
    pub transfer: Option<&'a TransferSettings>,
    pub robustness: Option<&'a RobustnessSettings>,
    pub learners: Option<&'a [String]>,
}

/// The validated experiment settings: per target section, the settings of its cells.
#[derive(Debug, Clone)]
pub(super) enum Expansion {
    Basic,
    /// Sources by direction.
    Transfer(Vec<(Direction, String)>),
    /// `(epsilon_r, delta_r)`, the original first.
    Robustness(Vec<(f64, f64)>),
    Ablation(Vec<Learner>),
}

impl Expansion {
    /// The settings of the cells of `section` (one empty setting for the basic experiment).
    pub(super) fn for_section(&self, line: &Line, section: &str) -> Vec<ExperimentConfig> {
        match self {
            Expansion::Basic => vec![ExperimentConfig::default()],
            Expansion::Transfer(sources) => {
                let dir = line.section(section).map(|s| s.direction).ok();
                sources
                    .iter()
                    .filter(|(d, _)| Some(*d) == dir)
                    .map(|(_, s)| ExperimentConfig {
                        source_section: Some(s.clone()),
                        ..ExperimentConfig::default()
                    })
                    .collect()
            }
            Expansion::Robustness(grid) => grid
                .iter()
                .map(|&(e, d)| ExperimentConfig {
                    epsilon_r: Some(e),
                    delta_r: Some(d),
                    ..ExperimentConfig::default()
                })
                .collect(),
            Expansion::Ablation(learners) => learners
                .iter()
                .map(|&l| ExperimentConfig {
                    learner: Some(l),
                    ..ExperimentConfig::default()
                })
                .collect(),
        }
    }
}

/// Validates the experiment-specific keys against the grid. `err(key, problem)` builds the
/// error that names the pipeline file.
pub(super) fn validate(
    raw: &KindSettings,
    line: &Line,
    sections: &[String],
    algos: &[Algo],
    variants: &[Variant],
    err: &dyn Fn(String, String) -> PipelineError,
) -> Result<Expansion, PipelineError> {
    let kind = raw.experiment;
    let only = |key: &str, wanted: Experiment| -> Result<(), PipelineError> {
        if kind != wanted {
            return Err(err(
                key.into(),
                format!(
                    "only for `experiment = \"{}\"` (this pipeline is `{}`)",
                    wanted.as_str(),
                    kind.as_str()
                ),
            ));
        }
        Ok(())
    };
    if raw.transfer.is_some() {
        only("transfer", Experiment::Transfer)?;
    }
    if raw.robustness.is_some() {
        only("robustness", Experiment::Robustness)?;
    }
    if raw.learners.is_some() {
        only("grid.learners", Experiment::Ablation)?;
    }
    if kind == Experiment::Basic {
        return Ok(Expansion::Basic);
    }
    for (i, algo) in algos.iter().enumerate() {
        if !algo.learns() {
            return Err(err(
                format!("grid.algos[{i}]"),
                format!(
                    "`{algo}` does not learn: the {} experiment executes a trained actor \
                     (sac or ddpg)",
                    kind.as_str()
                ),
            ));
        }
    }
    match kind {
        Experiment::Basic => Ok(Expansion::Basic),
        Experiment::Transfer => transfer(raw.transfer, line, sections, err),
        Experiment::Robustness => robustness(raw.robustness, err),
        Experiment::Ablation => ablation(raw.learners, variants, err),
    }
}

fn transfer(
    raw: Option<&TransferSettings>,
    line: &Line,
    targets: &[String],
    err: &dyn Fn(String, String) -> PipelineError,
) -> Result<Expansion, PipelineError> {
    let Some(raw) = raw else {
        return Err(err(
            "transfer.sources".into(),
            "missing: a transfer experiment names the sections its actors are trained on \
             (`[transfer] sources = [\"up-8\", \"down-8\"]`)"
                .into(),
        ));
    };
    if raw.sources.is_empty() {
        return Err(err(
            "transfer.sources".into(),
            "empty: list at least one source section".into(),
        ));
    }
    let mut sources = Vec::new();
    for (i, id) in raw.sources.iter().enumerate() {
        let key = format!("transfer.sources[{i}]");
        let Ok(section) = line.section(id) else {
            let known: Vec<&str> = line.sections().iter().map(|s| s.id.as_str()).collect();
            return Err(err(
                key,
                format!("unknown section `{id}` (known: {})", known.join(", ")),
            ));
        };
        if sources.iter().any(|(_, s)| s == id) {
            return Err(err(key, format!("section `{id}` is listed twice")));
        }
        if targets.contains(id) {
            return Err(err(
                key,
                format!("`{id}` is also a target in grid.sections: an actor is transferred to other sections"),
            ));
        }
        sources.push((section.direction, id.clone()));
    }
    for (i, target) in targets.iter().enumerate() {
        let direction = line.section(target).expect("checked before").direction;
        if !sources.iter().any(|(d, _)| *d == direction) {
            return Err(err(
                format!("grid.sections[{i}]"),
                format!(
                    "no source of the {} direction in transfer.sources for target `{target}`",
                    direction.as_str()
                ),
            ));
        }
    }
    Ok(Expansion::Transfer(sources))
}

fn robustness(
    raw: Option<&RobustnessSettings>,
    err: &dyn Fn(String, String) -> PipelineError,
) -> Result<Expansion, PipelineError> {
    let list = |key: &str,
                values: Option<&Vec<f64>>,
                max: f64,
                meaning: &str|
     -> Result<Vec<f64>, PipelineError> {
        let values = values
            .cloned()
            .unwrap_or_else(|| PAPER_DISTURBANCE.to_vec());
        if values.is_empty() {
            return Err(err(key.into(), "empty: list at least one value".into()));
        }
        for (i, &v) in values.iter().enumerate() {
            let key = format!("{key}[{i}]");
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(err(
                    key,
                    format!(
                        "{v} must be in (0, {max}] ({meaning}; the undisturbed original run is \
                         always included)"
                    ),
                ));
            }
            if values[..i].contains(&v) {
                return Err(err(key, format!("{v} is listed twice")));
            }
        }
        Ok(values)
    };
    let eps = list(
        "robustness.epsilon_r",
        raw.and_then(|r| r.epsilon_r.as_ref()),
        1.0,
        "a probability",
    )?;
    let delta = list(
        "robustness.delta_r",
        raw.and_then(|r| r.delta_r.as_ref()),
        2.0,
        "half-width of the disturbance of an action in [-1, 1]",
    )?;
    let mut grid = vec![(0.0, 0.0)];
    for &e in &eps {
        for &d in &delta {
            grid.push((e, d));
        }
    }
    Ok(Expansion::Robustness(grid))
}

fn ablation(
    raw: Option<&[String]>,
    variants: &[Variant],
    err: &dyn Fn(String, String) -> PipelineError,
) -> Result<Expansion, PipelineError> {
    if variants != [Variant::Ssa] {
        return Err(err(
            "grid.variants".into(),
            "the ablation experiment varies the additional actor, which only the `ssa` variant \
             has: use variants = [\"ssa\"]"
                .into(),
        ));
    }
    let Some(names) = raw else {
        return Ok(Expansion::Ablation(Learner::ALL.to_vec()));
    };
    if names.is_empty() {
        return Err(err(
            "grid.learners".into(),
            "the grid is empty: list at least one learner structure".into(),
        ));
    }
    let mut learners = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let key = format!("grid.learners[{i}]");
        let known: Vec<&str> = Learner::ALL.iter().map(|l| l.as_str()).collect();
        let l = Learner::parse(name).ok_or_else(|| {
            err(
                key.clone(),
                format!(
                    "unknown learner structure `{name}` (known: {})",
                    known.join(", ")
                ),
            )
        })?;
        if learners.contains(&l) {
            return Err(err(key, format!("learner `{name}` is listed twice")));
        }
        learners.push(l);
    }
    Ok(Expansion::Ablation(learners))
}
