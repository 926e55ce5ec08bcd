//! The trained actors this process holds, by training: transfer and robustness cells deploy an
//! actor trained on a (source) section, many cells deploy the same one (a source on every target
//! and seed, a section under every disturbance), and training it once per process instead of once
//! per cell is most of their cost. A cell that asks for an actor another cell is training waits
//! for it rather than training it twice.
//!
//! Why a cached actor is the one a retraining would give, bit for bit: it is keyed by the content
//! key of the basic cell that trains it ([`training_config`]), and that training is a function of
//! the config alone (the cell's RNG seeded from its seed, whose first draw is the agent's seed;
//! the same rows at any `--jobs`). What it holds is what a saved model holds (the agent's seed, its
//! checkpoint, mu-hat), never a live agent: each deploying cell creates a fresh agent from the
//! seed and restores the checkpoint, so no cell sees another's updates or exploration state and a
//! cell's rows do not depend on which cell filled the slot.
//!
//! It knows neither files nor training: where an actor comes from on a miss (the basic cell's
//! saved model, `_models/`, or training it) is the caller's (`learned`). It keeps every actor until
//! the process ends, shares them across results trees (the key covers the whole training), and
//! does not keep failures: a slot whose training failed stays empty and the next cell tries again.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use super::RunnerError;
use crate::nn::checkpoint::TensorStore;
use crate::nn::Mlp;
use crate::pipeline::cell::CellConfig;
use crate::pipeline::vocabulary::{Experiment, ExperimentConfig};
use crate::ssa::SsaConfig;

/// A trained actor, as every cell that deploys it restores it.
pub(super) struct TrainedActor {
    /// The seed the agent was created with (its exploration and sampling RNG).
    pub(super) agent_seed: u64,
    pub(super) checkpoint: TensorStore,
    /// mu-hat where it was the deployed policy.
    pub(super) mu_hat: Option<Mlp>,
    /// Algorithm 2's settings of the training (a deploying cell executes with its tree settings).
    pub(super) config: SsaConfig,
}

/// One training's actor: empty until the first cell that asks has it, locked while it is made.
type Slot = Arc<Mutex<Option<Arc<TrainedActor>>>>;

/// Trained actors of this process by content key.
fn actors() -> &'static Mutex<HashMap<String, Slot>> {
    static ACTORS: OnceLock<Mutex<HashMap<String, Slot>>> = OnceLock::new();
    ACTORS.get_or_init(|| Mutex::new(HashMap::new()))
}

/// The basic cell whose training an actor on `section` reproduces: the deploying cell's config
/// as a basic cell of `section` without execution episodes. Its key is the cache's key.
pub(super) fn training_config(config: &CellConfig, section: &str) -> CellConfig {
    CellConfig {
        experiment: Experiment::Basic,
        section: section.to_string(),
        execution_episodes: 0,
        params: ExperimentConfig::default(),
        ..config.clone()
    }
}

/// The actor of the training whose content key is `key`: the one this process holds, else the
/// one `make` gives, kept for the next cell (`make` runs at most once at a time per key; a cell
/// asking meanwhile waits for it).
pub(super) fn get_or_make(
    key: &str,
    make: impl FnOnce() -> Result<TrainedActor, RunnerError>,
) -> Result<Arc<TrainedActor>, RunnerError> {
    let slot = {
        let mut map = actors().lock().unwrap_or_else(|e| e.into_inner());
        Arc::clone(map.entry(key.to_string()).or_default())
    };
    let mut slot = slot.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(actor) = slot.as_ref() {
        return Ok(Arc::clone(actor));
    }
    let actor = Arc::new(make()?);
    *slot = Some(Arc::clone(&actor));
    Ok(actor)
}
