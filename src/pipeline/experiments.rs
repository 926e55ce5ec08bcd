//! The experiment kinds besides `basic` (the paper's section V): their pipeline keys, the extra
//! partitions their cells carry, and their runners.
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
//! Transfer and robustness cells need the trained actor of a (source) section: it is trained once
//! per process and content key (the key of the basic cell that would train it, whose training it
//! reproduces exactly: same RNG seed, budgets, settings) and kept in memory as a checkpoint
//! ([`crate::agents::Agent::checkpoint`]) plus mu-hat; every cell restores a fresh agent from it,
//! so a cell's rows do not depend on which cell trained the actor or on `--jobs`. Separate
//! processes (shards) each train it once.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::cell::{Cell, CellConfig};
use super::runner::{
    push_result, runner_for, CellContext, CellRunner, CellTables, LearnedRunner, NotAvailable,
    Phase, RunnerError, TimingRow, Trained,
};
use super::spec::{Algo, Experiment, Variant};
use super::PipelineError;
use crate::nn::checkpoint::TensorStore;
use crate::nn::Mlp;
use crate::shield::Shield;
use crate::sim::env::TrainEnv;
use crate::sim::episode::Transition;
use crate::sim::line::{Direction, Line};
use crate::sim::units::mps_to_kmh;
use crate::ssa::deployed::{execute_policy, Actions, Disturbance};
use crate::ssa::{EpisodeResult, SsaConfig, SsaError};

/// `[transfer]`: where the deployed actors were trained.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTransfer {
    sources: Vec<String>,
}

/// `[robustness]`: the disturbance grid (default 0.1, 0.2, ..., 0.5 for both).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRobustness {
    epsilon_r: Option<Vec<f64>>,
    delta_r: Option<Vec<f64>>,
}

/// The paper's grid of both disturbance parameters.
const PAPER_DISTURBANCE: [f64; 5] = [0.1, 0.2, 0.3, 0.4, 0.5];

/// A structure of the additional actor mu-hat relative to the basic experiment's
/// ([`SsaConfig::imitation_hidden`]): the paper's six variations and the unchanged one.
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

    fn parse(text: &str) -> Option<Learner> {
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

/// A cell's experiment-specific settings (all `None` for the basic experiment). Field order is
/// the order of the extra partitions.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ExperimentParams {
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

impl ExperimentParams {
    pub fn is_empty(&self) -> bool {
        *self == ExperimentParams::default()
    }

    /// The hive partitions these settings add after `seed=`.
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

    fn disturbance(&self) -> Disturbance {
        Disturbance {
            epsilon_r: self.epsilon_r.unwrap_or(0.0),
            delta_r: self.delta_r.unwrap_or(0.0),
        }
    }
}

/// What the experiment-specific keys of a pipeline file say, before validation.
pub(super) struct RawKinds<'a> {
    pub experiment: Experiment,
    pub transfer: Option<&'a RawTransfer>,
    pub robustness: Option<&'a RawRobustness>,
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
    pub(super) fn for_section(&self, line: &Line, section: &str) -> Vec<ExperimentParams> {
        match self {
            Expansion::Basic => vec![ExperimentParams::default()],
            Expansion::Transfer(sources) => {
                let dir = line.section(section).map(|s| s.direction).ok();
                sources
                    .iter()
                    .filter(|(d, _)| Some(*d) == dir)
                    .map(|(_, s)| ExperimentParams {
                        source_section: Some(s.clone()),
                        ..ExperimentParams::default()
                    })
                    .collect()
            }
            Expansion::Robustness(grid) => grid
                .iter()
                .map(|&(e, d)| ExperimentParams {
                    epsilon_r: Some(e),
                    delta_r: Some(d),
                    ..ExperimentParams::default()
                })
                .collect(),
            Expansion::Ablation(learners) => learners
                .iter()
                .map(|&l| ExperimentParams {
                    learner: Some(l),
                    ..ExperimentParams::default()
                })
                .collect(),
        }
    }
}

/// Validates the experiment-specific keys against the grid. `err(key, problem)` builds the
/// error that names the pipeline file.
pub(super) fn validate(
    raw: &RawKinds,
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
    raw: Option<&RawTransfer>,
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
    raw: Option<&RawRobustness>,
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

/// The runner of a cell: the algorithm's for basic and ablation cells, the deployed-actor
/// runners for transfer and robustness cells.
pub fn runner_for_cell(config: &CellConfig) -> Result<Box<dyn CellRunner>, NotAvailable> {
    let algo = config.algo;
    match config.experiment {
        Experiment::Basic | Experiment::Ablation => runner_for(algo),
        Experiment::Transfer | Experiment::Robustness if algo.learns() => {
            Ok(Box::new(DeployedRunner { algo }))
        }
        Experiment::Transfer | Experiment::Robustness => Err(NotAvailable {
            algo: algo.to_string(),
            why: "transfer and robustness cells execute a trained actor (sac or ddpg)",
        }),
    }
}

fn ssa_variant(v: Variant) -> Result<crate::ssa::Variant, RunnerError> {
    match v {
        Variant::Drl => Ok(crate::ssa::Variant::Drl),
        Variant::Shield => Ok(crate::ssa::Variant::Shield),
        Variant::Ssa => Ok(crate::ssa::Variant::Ssa),
        Variant::None => Err(RunnerError::Failed(
            "a deployed actor needs a variant (drl, shield or ssa)".into(),
        )),
    }
}

/// A trained actor, as every cell that deploys it restores it.
struct TrainedActor {
    /// The seed the agent was created with (its exploration and sampling RNG).
    agent_seed: u64,
    checkpoint: TensorStore,
    /// mu-hat where it was the deployed policy.
    mu_hat: Option<Mlp>,
    config: SsaConfig,
}

type Slot = Arc<Mutex<Option<Arc<TrainedActor>>>>;

/// Trained actors of this process by content key.
fn actors() -> &'static Mutex<HashMap<String, Slot>> {
    static ACTORS: OnceLock<Mutex<HashMap<String, Slot>>> = OnceLock::new();
    ACTORS.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The basic cell whose training an actor on `section` reproduces.
fn training_config(config: &CellConfig, section: &str) -> CellConfig {
    CellConfig {
        experiment: Experiment::Basic,
        section: section.to_string(),
        execution_episodes: 0,
        params: ExperimentParams::default(),
        ..config.clone()
    }
}

/// The actor of the cell's algorithm and variant trained on `section`, trained here unless this
/// process already has it (a cell that needs an actor being trained waits for it).
fn trained_actor(
    ctx: &CellContext,
    algo: Algo,
    section: &str,
) -> Result<Arc<TrainedActor>, RunnerError> {
    let config = training_config(ctx.config, section);
    let key = Cell::new(config.clone()).key;
    let slot = {
        let mut map = actors().lock().unwrap_or_else(|e| e.into_inner());
        Arc::clone(map.entry(key).or_default())
    };
    let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(actor) = slot.as_ref() {
        return Ok(Arc::clone(actor));
    }
    let source = ctx
        .line
        .section(section)
        .map_err(|e| RunnerError::Failed(e.to_string()))?;
    let env = TrainEnv::new(source, ctx.vehicle, &config.env)?;
    let train_ctx = CellContext {
        config: &config,
        section: source,
        vehicle: ctx.vehicle,
        env: &env,
        line: ctx.line,
        stop: ctx.stop,
        progress: ctx.progress,
    };
    // The basic runner's RNG and its first draw, the agent's seed.
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let agent_seed = rng.clone().next_u64();
    let runner = LearnedRunner { algo };
    let Trained {
        run, agent, config, ..
    } = runner.train(&train_ctx, &mut rng)?;
    let actor = Arc::new(TrainedActor {
        agent_seed,
        checkpoint: agent.checkpoint(),
        mu_hat: run.imitation_deployed.then_some(run.mu_hat),
        config,
    });
    *slot = Some(Arc::clone(&actor));
    Ok(actor)
}

/// Transfer and robustness cells: a trained actor executed on the cell's section, undisturbed
/// or disturbed, plus the noise test for transfer.
struct DeployedRunner {
    algo: Algo,
}

impl CellRunner for DeployedRunner {
    fn run(&self, ctx: &CellContext, rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let params = &ctx.config.params;
        let transfer = ctx.config.experiment == Experiment::Transfer;
        let source = match (&params.source_section, transfer) {
            (Some(s), true) => s.clone(),
            (None, true) => {
                return Err(RunnerError::Failed(
                    "a transfer cell needs its source section".into(),
                ))
            }
            _ => ctx.config.section.clone(),
        };
        let variant = ssa_variant(ctx.config.variant)?;
        let actor = trained_actor(ctx, self.algo, &source)?;
        let mut agent =
            LearnedRunner { algo: self.algo }.agent(&ctx.config.hyper, actor.agent_seed)?;
        agent
            .restore(&actor.checkpoint)
            .map_err(RunnerError::Failed)?;
        let shield = Shield::new(ctx.env, &ctx.config.hyper.shield_config())
            .map_err(|e| RunnerError::Failed(e.to_string()))?;
        let stop = || ctx.stop.load(std::sync::atomic::Ordering::Relaxed);
        let episodes = ctx.config.execution_episodes;
        let mut runs: Vec<(Phase, Actions, Disturbance)> = vec![(
            Phase::Execution,
            Actions::Trained {
                mu_hat: actor.mu_hat.as_ref(),
            },
            params.disturbance(),
        )];
        if transfer {
            runs.push((Phase::NoiseTest, Actions::Constant(1.0), Disturbance::NONE));
        }
        let mut tables = CellTables::default();
        for (phase, actions, disturbance) in runs {
            let start = Instant::now();
            let (results, phases) = execute_policy(
                agent.as_mut(),
                &shield,
                variant,
                &actor.config,
                actions,
                disturbance,
                episodes,
                rng,
                &stop,
            )
            .map_err(|e| match e {
                SsaError::Interrupted => RunnerError::Interrupted,
                e => RunnerError::Failed(e.to_string()),
            })?;
            let wall_time_s = start.elapsed().as_secs_f64();
            for r in &results {
                push_result(&mut tables, ctx.env, phase, r);
            }
            tables.timings.push(TimingRow {
                phase: phase.as_str(),
                episodes,
                steps: results
                    .iter()
                    .map(|r: &EpisodeResult| u64::from(r.summary.steps))
                    .sum(),
                wall_time_s,
                phases: Some(phases),
            });
        }
        if variant != crate::ssa::Variant::Drl {
            add_supervision(&mut tables, &shield);
        }
        ctx.episodes_done(ctx.total_episodes());
        Ok(tables)
    }
}

/// The shield's supervision curve along an episode: for each step, the speed bound `S_k(q)` of
/// the winning region `W` where the step ends (its next step index and monitor state), in km/h;
/// NaN where `W` gives no finite bound (after the last step, or an empty `W`). The monitor state
/// is replayed from the episode's first step with the shield's own labels.
pub fn supervision_kmh(shield: &Shield, transitions: &[Transition]) -> Vec<f64> {
    let mut q = shield.initial_state().q;
    transitions
        .iter()
        .map(|t| {
            q = shield.monitor().step(q, shield.labels(&t.step));
            let s = shield.envelope().threshold_mps(t.step.next.step, q);
            if s.is_finite() {
                mps_to_kmh(s)
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// Fills the supervision curve of every recorded episode that starts at step 0.
pub fn add_supervision(tables: &mut CellTables, shield: &Shield) {
    for e in &mut tables.steps {
        if e.transitions.first().is_some_and(|t| t.state.step == 0) {
            e.supervision_kmh = supervision_kmh(shield, &e.transitions);
        }
    }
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
        let p = ExperimentParams {
            epsilon_r: Some(0.3),
            delta_r: Some(0.1),
            ..ExperimentParams::default()
        };
        assert_eq!(
            p.partitions(),
            vec![("epsilon_r", "0.3".into()), ("delta_r", "0.1".into())]
        );
        assert!(ExperimentParams::default().is_empty());
        assert!(!p.is_empty());
    }
}
