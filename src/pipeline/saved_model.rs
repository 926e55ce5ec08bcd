//! Trained models are results too: a learned cell's final agent and mu-hat, as one safetensors
//! file with its provenance in the header, so a transfer or robustness cell deploys the trained
//! source instead of training it again, and a notebook (PyTorch, numpy) can load the networks.
//!
//! The file names its *training key*: the key of the cell's training alone (the basic cell with
//! the same algorithm, variant, section, seed, budgets and settings, no execution episodes and no
//! experiment settings), which is what a deploying cell asks for. A file whose key, shapes or
//! bytes do not match is an error naming the file, never used.

use std::path::{Path, PathBuf};

use rand_core::SeedableRng;

use super::cell::{Cell, CODE_VERSION};
use crate::nn::checkpoint::TensorStore;
use crate::nn::{Mlp, MlpSpec};
use crate::observation::ObsNormalizer;
use crate::results::write_bytes_atomic;

/// A learned cell's model, next to its tables.
pub const MODEL_FILE: &str = "model.safetensors";
/// Where a source trained by a deploying cell is kept: `<results>/_models/<training key>.safetensors`.
pub const MODELS_DIR: &str = "_models";
/// The tensors of mu-hat (the agent's own tensors keep their names).
const MU_HAT: &str = "mu_hat";

/// A trained policy as a deploying cell restores it.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedModel {
    /// The seed the agent was created with (its exploration and sampling RNG).
    pub agent_seed: u64,
    /// [`crate::agents::Agent::checkpoint`] of the trained agent.
    pub agent: TensorStore,
    /// mu-hat where the deployment check deployed it.
    pub mu_hat: Option<Mlp>,
}

/// A model a cell hands to the writer, with the training it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainedModel {
    pub model: SavedModel,
    /// Key and canonical TOML of the cell of the training alone ([`training_cell`]).
    pub training_key: String,
    pub training_config: String,
    /// How the agent's observation is built from the state, for a reader outside this tool
    /// (`obs = [loc_m / length_m, vel_mps / max_limit_mps, time_s / scheduled_time_s]`).
    pub observation: ObsNormalizer,
}

impl TrainedModel {
    pub fn new(model: SavedModel, training: &Cell, observation: ObsNormalizer) -> TrainedModel {
        TrainedModel {
            model,
            training_key: training.key.clone(),
            training_config: training.config_toml.clone(),
            observation,
        }
    }

    pub fn write(&self, path: &Path) -> Result<(), ModelError> {
        self.model.write(
            path,
            Provenance {
                training_key: &self.training_key,
                training_config: &self.training_config,
                version: CODE_VERSION,
                observation: Some(self.observation),
            },
        )
    }
}

/// The cell of `config`'s training alone: no execution episodes (they do not change the training).
pub fn training_cell(config: &super::cell::CellConfig) -> Cell {
    Cell::new(super::cell::CellConfig {
        execution_episodes: 0,
        ..config.clone()
    })
}

/// Who wrote a model: provenance in the file's header.
#[derive(Debug, Clone, Copy)]
pub struct Provenance<'a> {
    pub training_key: &'a str,
    /// The canonical TOML of the training configuration.
    pub training_config: &'a str,
    pub version: &'a str,
    pub observation: Option<ObsNormalizer>,
}

#[derive(Debug, thiserror::Error)]
#[error("{file}: {problem}")]
pub struct ModelError {
    pub file: PathBuf,
    pub problem: String,
}

impl SavedModel {
    /// The file's bytes: the agent's tensors, mu-hat's under `mu_hat.`, the provenance.
    pub fn to_bytes(&self, provenance: Provenance) -> Result<Vec<u8>, String> {
        let mut store = self.agent.clone();
        let meta = [
            ("ssa_drl.training_key", provenance.training_key.to_string()),
            ("ssa_drl.training_config", provenance.training_config.into()),
            ("ssa_drl.version", provenance.version.into()),
            ("ssa_drl.agent_seed", self.agent_seed.to_string()),
            ("ssa_drl.mu_hat", self.mu_hat.is_some().to_string()),
        ];
        for (k, v) in meta {
            store.metadata.insert(k.into(), v);
        }
        if let Some(n) = provenance.observation {
            let obs = [
                ("ssa_drl.obs_length_m", n.length_m),
                ("ssa_drl.obs_max_limit_mps", n.max_limit_mps),
                ("ssa_drl.obs_scheduled_time_s", n.scheduled_time_s),
            ];
            for (k, v) in obs {
                store.metadata.insert(k.into(), v.to_string());
            }
        }
        if let Some(net) = &self.mu_hat {
            store.put_mlp(MU_HAT, net);
        }
        store.to_bytes()
    }

    /// Writes the model atomically (a crash leaves the old file or none, never a partial one).
    pub fn write(&self, path: &Path, provenance: Provenance) -> Result<(), ModelError> {
        let bad = |problem: String| ModelError {
            file: path.to_path_buf(),
            problem,
        };
        let bytes = self.to_bytes(provenance).map_err(bad)?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| bad(format!("cannot create: {e}")))?;
        }
        write_bytes_atomic(path, &bytes).map_err(|e| bad(e.to_string()))
    }

    /// The model at `path` if there is one for `training_key`: `None` where the file is absent
    /// or holds another training (a basic cell of the same folder with other budgets); an
    /// unreadable file is an error.
    pub fn read_if_for(
        path: &Path,
        training_key: &str,
        mu_hat_spec: &MlpSpec,
    ) -> Result<Option<SavedModel>, ModelError> {
        if !path.exists() {
            return Ok(None);
        }
        Ok(SavedModel::load(path, training_key, mu_hat_spec)?.ok())
    }

    /// Reads the model at `path` for `training_key`; mu-hat takes the shape `mu_hat_spec`.
    pub fn read(
        path: &Path,
        training_key: &str,
        mu_hat_spec: &MlpSpec,
    ) -> Result<SavedModel, ModelError> {
        SavedModel::load(path, training_key, mu_hat_spec)?.map_err(|found| ModelError {
            file: path.to_path_buf(),
            problem: format!(
                "trained by another configuration (training key {found}, this cell needs \
                 {training_key})"
            ),
        })
    }

    /// The model at `path`; the inner error is the training key of a model of another training.
    fn load(
        path: &Path,
        training_key: &str,
        mu_hat_spec: &MlpSpec,
    ) -> Result<Result<SavedModel, String>, ModelError> {
        let bad = |problem: String| ModelError {
            file: path.to_path_buf(),
            problem,
        };
        let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        let mut store = TensorStore::from_bytes(&bytes)
            .map_err(|e| bad(format!("not a readable model (truncated?): {e}")))?;
        let found = store.meta("ssa_drl.training_key").map_err(bad)?;
        if found != training_key {
            return Ok(Err(found.to_string()));
        }
        let agent_seed = store
            .meta("ssa_drl.agent_seed")
            .map_err(bad)?
            .parse()
            .map_err(|e| bad(format!("ssa_drl.agent_seed: {e}")))?;
        let mu_hat = match store.meta("ssa_drl.mu_hat").map_err(bad)? {
            "true" => {
                // The weights overwrite the initial ones; the RNG only sizes the layers.
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
                let mut net = Mlp::new(mu_hat_spec.clone(), &mut rng);
                store
                    .load_mlp(MU_HAT, &mut net)
                    .map_err(|e| bad(format!("mu-hat: {e}")))?;
                Some(net)
            }
            "false" => None,
            other => return Err(bad(format!("ssa_drl.mu_hat: `{other}` is not true/false"))),
        };
        store.tensors.retain(|name, _| !name.starts_with("mu_hat."));
        // What remains is the agent's own checkpoint, as `Agent::checkpoint` made it.
        store.metadata.retain(|key, _| !key.starts_with("ssa_drl."));
        Ok(Ok(SavedModel {
            agent_seed,
            agent: store,
            mu_hat,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Activation;

    fn spec() -> MlpSpec {
        MlpSpec {
            input: 3,
            hidden: vec![8, 8],
            output: 1,
            output_activation: Activation::Tanh,
        }
    }

    fn model(with_mu_hat: bool) -> SavedModel {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let actor = Mlp::new(spec(), &mut rng);
        let mut agent = TensorStore::new();
        agent.put_mlp("actor", &actor);
        agent.metadata.insert("algorithm".into(), "ddpg".into());
        SavedModel {
            agent_seed: 42,
            agent,
            mu_hat: with_mu_hat.then(|| Mlp::new(spec(), &mut rng)),
        }
    }

    const PROVENANCE: Provenance = Provenance {
        training_key: "abc123",
        training_config: "section = \"up-8\"\n",
        version: "0.1.0",
        observation: Some(ObsNormalizer {
            length_m: 2000.0,
            max_limit_mps: 30.0,
            scheduled_time_s: 100.0,
        }),
    };

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ssa-drl-model-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_model_reads_back_as_written_with_and_without_mu_hat() {
        let d = dir("roundtrip");
        for with in [true, false] {
            let path = d.join(format!("{with}.safetensors"));
            let m = model(with);
            m.write(&path, PROVENANCE).unwrap();
            assert_eq!(SavedModel::read(&path, "abc123", &spec()).unwrap(), m);
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_model_of_another_training_a_truncated_file_or_other_shapes_are_errors_naming_the_file() {
        let d = dir("bad");
        let path = d.join(MODEL_FILE);
        model(true).write(&path, PROVENANCE).unwrap();
        let e = SavedModel::read(&path, "def456", &spec())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("model.safetensors") && e.contains("another configuration"),
            "{e}"
        );
        let wider = MlpSpec {
            hidden: vec![16, 8],
            ..spec()
        };
        let e = SavedModel::read(&path, "abc123", &wider)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mu-hat") && e.contains("shape"), "{e}");
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let e = SavedModel::read(&path, "abc123", &spec())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("model.safetensors") && e.contains("truncated"),
            "{e}"
        );
        let e = SavedModel::read(&d.join("absent"), "abc123", &spec())
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
