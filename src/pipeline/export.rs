//! `ssa-drl export`: a finished learned cell as one deployable controller file
//! ([`crate::controller::Artifact`]): the policy its execution deployed (mu-hat where the
//! deployment check chose it, else the agent's actor), the shield solved for its section, spec
//! and dx, its execution tree and its provenance.
//!
//! What the cell ran is read back from its `_cell.toml` (the canonical config) and its
//! `model.safetensors`; the line file is the one whose SHA-256 the config names (the compiled-in
//! line, `pipelines/<line_file>`, or one given with `--line`).

use std::path::{Path, PathBuf};

use serde::Deserialize;
use sha2::{Digest, Sha256};

use super::cell::{STATE_FILE, SUCCESS_FILE};
use super::saved_model::MODEL_FILE;
use super::vocabulary::hex;
use crate::controller::{Artifact, PolicyKind, Protection, Provenance};
use crate::nn::checkpoint::TensorStore;
use crate::nn::Activation;
use crate::results::write_bytes_atomic;
use crate::shield::{Shield, ShieldConfig};
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Line;
use crate::ssa::settings::{
    SsaSectionConfig, SsaSettings, TrainingSectionConfig, TrainingSettings,
};

#[derive(Debug, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct ExportError {
    pub path: PathBuf,
    pub problem: String,
}

/// `_cell.toml` as export reads it.
#[derive(Deserialize)]
struct CellState {
    key: String,
    status: String,
    results_model: u32,
    config: String,
}

/// The parts of a cell's canonical config a controller needs.
#[derive(Deserialize)]
struct CellParts {
    experiment: String,
    algo: String,
    variant: String,
    section: String,
    line_file: String,
    line_sha256: String,
    env: EnvConfig,
    #[serde(default)]
    hyper: HyperParts,
}

#[derive(Deserialize, Default)]
struct HyperParts {
    #[serde(default)]
    shield: Option<ShieldConfig>,
    #[serde(default)]
    training: Option<TrainingSettings>,
    #[serde(default)]
    ssa: Option<SsaSettings>,
}

/// The controller of the finished cell in `cell_dir`; `line` overrides where the line file is
/// looked for.
pub fn export(cell_dir: &Path, line: Option<&Path>) -> Result<Artifact, ExportError> {
    let err = |path: &Path, problem: String| ExportError {
        path: path.to_path_buf(),
        problem,
    };
    let state_path = cell_dir.join(STATE_FILE);
    let text = std::fs::read_to_string(&state_path).map_err(|e| {
        err(
            &state_path,
            format!("cannot read (not a cell folder?): {e}"),
        )
    })?;
    let state: CellState = toml::from_str(&text).map_err(|e| err(&state_path, e.to_string()))?;
    if state.status != "done" || !cell_dir.join(SUCCESS_FILE).exists() {
        return Err(err(
            &state_path,
            format!(
                "status `{}`: only a finished cell can be exported",
                state.status
            ),
        ));
    }
    let parts: CellParts =
        toml::from_str(&state.config).map_err(|e| err(&state_path, format!("config: {e}")))?;
    let protection = match (parts.experiment.as_str(), parts.variant.as_str()) {
        ("basic" | "ablation", "ssa") => Protection::Ssa,
        ("basic" | "ablation", "shield") => Protection::Shield,
        ("basic" | "ablation", v) => {
            return Err(err(
                &state_path,
                format!("variant `{v}`: only shield and ssa cells have a protection to deploy"),
            ))
        }
        (e, _) => {
            return Err(err(
                &state_path,
                format!("experiment `{e}` trains nothing: export the basic cell it deploys"),
            ))
        }
    };
    let line_text = line_text(&parts, line).map_err(|p| err(&state_path, p))?;
    let line = Line::parse(&line_text, Path::new(&parts.line_file))
        .map_err(|e| err(&state_path, e.to_string()))?;
    let section = line
        .section(&parts.section)
        .map_err(|e| err(&state_path, e.to_string()))?;
    let env = TrainEnv::new(section, line.vehicle(), &parts.env)
        .map_err(|e| err(&state_path, e.to_string()))?;
    let shield_config = parts.hyper.shield.clone().unwrap_or_default();
    let shield = Shield::new(&env, &shield_config).map_err(|e| err(&state_path, e.to_string()))?;
    let training = TrainingSectionConfig::try_from(&parts.hyper.training.unwrap_or_default())
        .map_err(|p| err(&state_path, format!("{}: {}", p.key, p.problem)))?;
    let ssa = SsaSectionConfig::try_from((&parts.hyper.ssa.unwrap_or_default(), &training))
        .map_err(|p| err(&state_path, format!("{}: {}", p.key, p.problem)))?;
    if !ssa.leaf_value.is_none() {
        return Err(err(
            &state_path,
            "ssa.tree_leaf_value: a controller file carries no DP value function to look ahead \
             with; export a cell without it"
                .to_string(),
        ));
    }
    let tree = crate::ssa::execution_search(&ssa.search);
    let model_path = cell_dir.join(MODEL_FILE);
    let (policy_kind, policy) = deployed_policy(&model_path, &parts.algo)?;
    let provenance = Provenance {
        cell_key: state.key,
        results_model: state.results_model,
        version: super::cell::CODE_VERSION.to_string(),
        commit: exporting_commit(),
        cell_config: state.config,
    };
    Ok(Artifact::new(
        line_text,
        &shield,
        shield_config,
        parts.env,
        protection,
        &tree,
        policy_kind,
        policy,
        provenance,
    ))
}

/// Writes `artifact` to `path` atomically.
pub fn write(artifact: &Artifact, path: &Path) -> Result<(), ExportError> {
    let err = |problem: String| ExportError {
        path: path.to_path_buf(),
        problem,
    };
    let bytes = artifact.to_bytes().map_err(err)?;
    write_bytes_atomic(path, &bytes).map_err(|e| err(e.to_string()))
}

/// The line file the cell ran on, found by its SHA-256.
fn line_text(parts: &CellParts, given: Option<&Path>) -> Result<String, String> {
    let sha = |t: &str| hex(&Sha256::digest(t.as_bytes()));
    if let Some(path) = given {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read the line file {}: {e}", path.display()))?;
        if sha(&text) != parts.line_sha256 {
            return Err(format!(
                "the line file {} is not the one the cell ran on (SHA-256 {}, the cell's {})",
                path.display(),
                sha(&text),
                parts.line_sha256
            ));
        }
        return Ok(text);
    }
    if sha(Line::shipped_text()) == parts.line_sha256 {
        return Ok(Line::shipped_text().to_string());
    }
    let beside = Path::new("pipelines").join(&parts.line_file);
    match std::fs::read_to_string(&beside) {
        Ok(text) if sha(&text) == parts.line_sha256 => Ok(text),
        _ => Err(format!(
            "the cell ran on line file `{}` (SHA-256 {}), which is neither the compiled-in line \
             nor {}: pass it with --line",
            parts.line_file,
            parts.line_sha256,
            beside.display()
        )),
    }
}

/// The policy the cell's execution deployed: mu-hat where the model holds it, else the actor.
fn deployed_policy(path: &Path, algo: &str) -> Result<(PolicyKind, crate::nn::Mlp), ExportError> {
    let err = |problem: String| ExportError {
        path: path.to_path_buf(),
        problem,
    };
    let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let store = TensorStore::from_bytes(&bytes)
        .map_err(|e| err(format!("not a readable model (truncated?): {e}")))?;
    let (kind, prefix) = match (store.meta("ssa_drl.mu_hat").map_err(err)?, algo) {
        ("true", _) => (PolicyKind::MuHat, "mu_hat"),
        ("false", "ddpg") => (PolicyKind::DdpgActor, "actor"),
        ("false", "sac") => (PolicyKind::SacPolicy, "policy"),
        (m, a) => return Err(err(format!("mu_hat = `{m}` with algorithm `{a}`"))),
    };
    let activation = match kind {
        PolicyKind::SacPolicy => Activation::Identity,
        _ => Activation::Tanh,
    };
    let net = store
        .mlp_by_shapes(prefix, activation)
        .map_err(|e| err(format!("{prefix}: {e}")))?;
    Ok((kind, net))
}

/// The commit of the checkout the export runs in, for the provenance (`unknown` outside one).
fn exporting_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}
