//! A cell: one resolved configuration (experiment, algorithm, variant, section, seed, budgets,
//! environment settings, line file hash), its content-addressed key, its folder in the
//! hive-partitioned results tree, and its state files next to its outputs:
//!
//! - `_cell.toml`: key, status (`running`, `done`, `failed`), crate version, results model
//!   version, times, the resolved config (canonical TOML) and, for a failure, the error;
//! - `_SUCCESS`: the key, written last, after every table is in place.
//!
//! Key = SHA-256 of the canonical TOML of the resolved config, the crate version and
//! [`RESULTS_MODEL_VERSION`]: a changed setting, a new crate version or a change to what the
//! code computes (the results model) reruns the cell, and nothing else does. A rebuild of the
//! same version does not: code that changes results must bump [`RESULTS_MODEL_VERSION`], which
//! `tests/it/golden.rs` enforces.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::error::PipelineError;
use super::sections::CellHyper;
use super::vocabulary::{
    hex, serialize_variant, variant_name, Algo, Experiment, ExperimentConfig, Variant,
};
use crate::results::write_text_atomic;
use crate::sim::env::EnvConfig;

/// The crate version that goes into every key ("code changed" when it moves).
pub const CODE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The version of the results model: what the simulator, the shield, the agents, the networks,
/// the searching tree, the additional actor and the baselines compute from a cell's config and
/// seed. Bump it with any change that alters a result column (a different number, row or
/// column in any table, wall-clock columns aside), in the same commit, together with the golden
/// hashes (`SSA_DRL_BLESS=1 cargo test --test it golden::`). It goes into every cell key, every
/// Parquet file's metadata (`ssa_drl.results_model_version`) and `_cell.toml`, so results of an
/// older model are never reused: `plan` shows them as "stale: results model changed" and `run`
/// reruns them.
pub const RESULTS_MODEL_VERSION: u32 = 2;
pub const STATE_FILE: &str = "_cell.toml";
pub const SUCCESS_FILE: &str = "_SUCCESS";

/// Everything that determines a cell's results. Field order is the canonical TOML's order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CellConfig {
    pub experiment: Experiment,
    pub algo: Algo,
    /// `None` for the algorithms that do not learn (written `none`).
    #[serde(serialize_with = "serialize_variant")]
    pub variant: Option<Variant>,
    pub section: String,
    pub seed: u64,
    /// Training episodes (0 for algorithms that do not learn).
    pub training_episodes: u32,
    pub execution_episodes: u32,
    /// The line file as the pipeline names it, and the SHA-256 of its contents.
    pub line_file: String,
    pub line_sha256: String,
    pub env: EnvConfig,
    /// The hyperparameter sections the cell reads (`[hyper.sac]`, ...; none for fixed policies).
    #[serde(skip_serializing_if = "CellHyper::is_empty")]
    pub hyper: CellHyper,
    /// The transfer / robustness / ablation settings of the cell; empty (and absent from the
    /// canonical TOML, so basic keys do not move) for the basic experiment.
    #[serde(skip_serializing_if = "ExperimentConfig::is_empty")]
    pub params: ExperimentConfig,
}

impl CellConfig {
    /// The canonical TOML text: fixed field order, every default written out.
    pub fn canonical_toml(&self) -> String {
        toml::to_string(self).expect("a cell config is plain TOML data")
    }

    /// The variant's name: `none` for algorithms that do not learn.
    pub fn variant_name(&self) -> &'static str {
        variant_name(self.variant)
    }

    /// The cell's folder relative to the pipeline's results folder (hive partitions).
    /// Experiment parameters add partitions after `seed=` ([`ExperimentConfig::partitions`]).
    pub fn partition_dir(&self) -> PathBuf {
        let mut dir = PathBuf::from(format!(
            "experiment={}/algo={}/variant={}/section={}/seed={}",
            self.experiment.as_str(),
            self.algo,
            self.variant_name(),
            self.section,
            self.seed
        ));
        // Experiment settings, then swept hyperparameters, follow the seed
        // (`.../seed=1/learner=half/sac_actor_lr=3e-05`).
        for (key, value) in self.params.partitions() {
            dir.push(format!("{key}={value}"));
        }
        for (key, value) in self.hyper.partitions() {
            dir.push(format!("{key}={value}"));
        }
        dir
    }
}

/// A cell of a plan.
#[derive(Debug, Clone)]
pub struct Cell {
    pub config: CellConfig,
    /// The canonical TOML of `config`.
    pub config_toml: String,
    pub key: String,
}

impl Cell {
    pub fn new(config: CellConfig) -> Cell {
        let config_toml = config.canonical_toml();
        let key = cell_key(&config_toml, CODE_VERSION, RESULTS_MODEL_VERSION);
        Cell {
            config,
            config_toml,
            key,
        }
    }
}

/// SHA-256 over the canonical config, the crate version and the results model version.
pub fn cell_key(config_toml: &str, version: &str, results_model: u32) -> String {
    let mut h = Sha256::new();
    h.update(config_toml.as_bytes());
    h.update(b"\0ssa-drl ");
    h.update(version.as_bytes());
    h.update(b"\0results model ");
    h.update(results_model.to_string().as_bytes());
    hex(&h.finalize())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    Running,
    Done,
    Failed,
}

/// The contents of `_cell.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellState {
    pub key: String,
    pub status: Status,
    pub version: String,
    /// [`RESULTS_MODEL_VERSION`] of the code that ran the cell; 0 for state files written before
    /// the results model had a version.
    #[serde(default)]
    pub results_model: u32,
    pub started_at: String,
    pub finished_at: Option<String>,
    pub error: Option<String>,
    pub config: String,
}

impl CellState {
    /// `None` when there is no state file; `Some(Err)` when it cannot be read or parsed.
    pub fn read(dir: &Path) -> Option<Result<CellState, String>> {
        let path = dir.join(STATE_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => return Some(Err(e.to_string())),
        };
        Some(toml::from_str(&text).map_err(|e| e.to_string()))
    }

    pub fn write(&self, dir: &Path) -> Result<(), PipelineError> {
        let text = toml::to_string(self).expect("a cell state is plain TOML data");
        Ok(write_text_atomic(&dir.join(STATE_FILE), &text)?)
    }
}

/// Why a cell runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunReason {
    New,
    /// The state was written by an older (or newer) results model: its results are stale.
    ResultsModelChanged,
    ConfigChanged,
    CodeChanged,
    /// A run started and never finished (killed, crashed, interrupted).
    Interrupted,
    FailedBefore,
    /// The state file is unreadable.
    BadState,
    Forced,
}

/// What a run would do with a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellDecision {
    Run(RunReason),
    /// Finished with this key.
    SkipDone,
    /// Failed with this key; `--rerun-failed` retries it.
    SkipFailed,
}

impl CellDecision {
    pub fn runs(self) -> bool {
        matches!(self, CellDecision::Run(_))
    }

    /// Two words for `plan`: status and reason.
    pub fn describe(self) -> (&'static str, &'static str) {
        match self {
            CellDecision::Run(r) => (
                "run",
                match r {
                    RunReason::New => "new",
                    RunReason::ResultsModelChanged => "stale: results model changed",
                    RunReason::ConfigChanged => "config changed",
                    RunReason::CodeChanged => "code changed",
                    RunReason::Interrupted => "interrupted before (resume)",
                    RunReason::FailedBefore => "failed before",
                    RunReason::BadState => "state file unreadable",
                    RunReason::Forced => "forced",
                },
            ),
            CellDecision::SkipDone => ("skip", "done"),
            CellDecision::SkipFailed => ("skip", "failed before (--rerun-failed retries it)"),
        }
    }
}

/// Flags that change what runs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Rerun {
    pub force: bool,
    pub failed: bool,
}

/// Decides from the state next to `dir` whether `cell` runs.
pub fn decide(cell: &Cell, dir: &Path, rerun: Rerun) -> CellDecision {
    let decision = match CellState::read(dir) {
        None => CellDecision::Run(RunReason::New),
        Some(Err(_)) => CellDecision::Run(RunReason::BadState),
        Some(Ok(state)) if state.key != cell.key => {
            if state.results_model != RESULTS_MODEL_VERSION {
                CellDecision::Run(RunReason::ResultsModelChanged)
            } else if state.config != cell.config_toml {
                CellDecision::Run(RunReason::ConfigChanged)
            } else {
                CellDecision::Run(RunReason::CodeChanged)
            }
        }
        Some(Ok(state)) => match state.status {
            Status::Done if success_key(dir).as_deref() == Some(cell.key.as_str()) => {
                CellDecision::SkipDone
            }
            Status::Done | Status::Running => CellDecision::Run(RunReason::Interrupted),
            Status::Failed if rerun.failed => CellDecision::Run(RunReason::FailedBefore),
            Status::Failed => CellDecision::SkipFailed,
        },
    };
    if rerun.force {
        CellDecision::Run(RunReason::Forced)
    } else {
        decision
    }
}

/// The value of hive partition `key=` in a cell folder's path (absolute or relative).
pub(super) fn partition(dir: &Path, key: &str) -> Option<String> {
    let prefix = format!("{key}=");
    dir.components().find_map(|c| {
        c.as_os_str()
            .to_str()
            .and_then(|s| s.strip_prefix(&prefix))
            .map(str::to_string)
    })
}

fn success_key(dir: &Path) -> Option<String> {
    std::fs::read_to_string(dir.join(SUCCESS_FILE))
        .ok()
        .map(|s| s.trim().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::fixed::FixedPolicy;

    fn config() -> CellConfig {
        CellConfig {
            experiment: Experiment::Basic,
            algo: Algo::Fixed(FixedPolicy::FlatOut),
            variant: None,
            section: "up-3".into(),
            seed: 1,
            training_episodes: 0,
            execution_episodes: 2,
            line_file: "lines/x.toml".into(),
            line_sha256: "ab".into(),
            env: EnvConfig::default(),
            hyper: CellHyper::default(),
            params: ExperimentConfig::default(),
        }
    }

    #[test]
    fn canonical_toml_writes_every_setting_and_round_trips_the_env() {
        let text = config().canonical_toml();
        assert!(text.contains("algo = \"flat-out\""), "{text}");
        assert!(text.contains("variant = \"none\""), "{text}");
        assert!(text.contains("speed_floor_kmh = 1.0"), "{text}");
        assert!(text.contains("traction_energy = 3.0"), "{text}");
        #[derive(Deserialize)]
        struct Back {
            env: EnvConfig,
        }
        let back: Back = toml::from_str(&text).unwrap();
        assert_eq!(back.env, EnvConfig::default());
    }

    #[test]
    fn every_env_setting_survives_the_canonical_toml() {
        let mut c = config();
        c.env.dx_m = Some(20.0);
        c.env.max_steps = Some(50);
        c.env.schedule = crate::sim::env::ScheduleChoice::Fixed(120.5);
        #[derive(Deserialize)]
        struct Back {
            env: EnvConfig,
        }
        let back: Back = toml::from_str(&c.canonical_toml()).unwrap();
        assert_eq!(back.env, c.env);
    }

    #[test]
    fn the_key_moves_with_config_version_and_results_model_only() {
        let a = Cell::new(config());
        assert_eq!(a.key, Cell::new(config()).key);
        let mut c = config();
        c.env.reward.comfort_penalty = 11.0;
        assert_ne!(a.key, Cell::new(c).key);
        assert_ne!(
            a.key,
            cell_key(&a.config_toml, "9.9.9", RESULTS_MODEL_VERSION)
        );
        assert_ne!(
            a.key,
            cell_key(&a.config_toml, CODE_VERSION, RESULTS_MODEL_VERSION + 1)
        );
        assert_eq!(a.key.len(), 64);
    }

    #[test]
    fn partitions_are_hive_style() {
        assert_eq!(
            config().partition_dir(),
            PathBuf::from("experiment=basic/algo=flat-out/variant=none/section=up-3/seed=1")
        );
        let mut c = config();
        c.params.epsilon_r = Some(0.1);
        c.params.delta_r = Some(0.5);
        assert!(c
            .partition_dir()
            .ends_with("seed=1/epsilon_r=0.1/delta_r=0.5"));
        assert!(!config().canonical_toml().contains("params"));
        assert!(
            c.canonical_toml().contains("[params]"),
            "{}",
            c.canonical_toml()
        );
    }
}
