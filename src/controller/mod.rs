//! A deployable controller: one trained cell's deployed policy, its shield and its searching tree
//! in one self-contained file, and a runtime that decides one control step within a deadline.
//!
//! The file ([`Artifact`], a safetensors file) holds the policy's weights as tensors and, in its
//! header, the line file's text (the section's data), the environment and shield settings, the
//! shield's compiled monitor table and winning region `W` (the envelope's thresholds and witness
//! actions: the runtime never solves the game again), the searching tree's settings, the
//! observation normalisation and the cell's provenance, with a SHA-256 over everything else so a
//! truncated or edited file is refused, never used.
//!
//! [`Controller::act`] is the execution step of [`crate::ssa::run`] (the same policy forward, the
//! same `lambda_S`, the same tree with width 1), so driving the controller on its section
//! reproduces the cell's execution episode bit for bit. It adds what a train needs: a decision
//! deadline — when the tree has not finished by then, the step takes the shield's safe
//! replacement and says so — and checks of its input (a state that is not finite, past the end
//! or outside `W` is an error, a policy output that is not finite is replaced like an unsafe
//! one). Depends on `sim`, `shield`, `nn` and `ssa` only: no pipeline, no Parquet, no rayon.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand_core::SeedableRng;
use sha2::{Digest, Sha256};

use crate::nn::checkpoint::TensorStore;
use crate::nn::{Activation, Mlp, MlpCache};
use crate::observation::ObsNormalizer;
use crate::shield::{CheckedStep, Envelope, Shield, ShieldConfig, ShieldError, ShieldState};
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Line;
use crate::ssa::searching_tree::{
    search, DepthRule, SearchConfig, SearchError, SearchParams, SearchRequest,
};
use crate::ssa::{DeployedPolicy, DeployedProposer};

/// The file format's name and version, in the header's `ssa_drl.format`.
pub const FORMAT: &str = "ssa-drl-controller/1";
/// The default decision deadline: well under the paper's 200 ms control cycle.
pub const DEFAULT_DEADLINE: Duration = Duration::from_millis(10);

const POLICY: &str = "policy";
const DIGEST: &str = "ssa_drl.digest_sha256";

/// Which network is deployed and how its greedy action is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyKind {
    /// mu-hat, the additional actor (tanh head: the output is the action).
    MuHat,
    /// DDPG's actor (tanh head).
    DdpgActor,
    /// SAC's Gaussian policy: the action is `tanh(mean)`, the first output.
    SacPolicy,
}

impl PolicyKind {
    pub fn as_str(self) -> &'static str {
        match self {
            PolicyKind::MuHat => "mu-hat",
            PolicyKind::DdpgActor => "ddpg-actor",
            PolicyKind::SacPolicy => "sac-policy",
        }
    }

    fn parse(s: &str) -> Option<PolicyKind> {
        [
            PolicyKind::MuHat,
            PolicyKind::DdpgActor,
            PolicyKind::SacPolicy,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
    }

    fn output_activation(self) -> Activation {
        match self {
            PolicyKind::MuHat | PolicyKind::DdpgActor => Activation::Tanh,
            PolicyKind::SacPolicy => Activation::Identity,
        }
    }
}

/// The protection around the policy, as the cell's variant had it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protection {
    /// Shield-DRL: an unsafe action becomes the shield's replacement.
    Shield,
    /// SSA-DRL: an unsafe action becomes the searching tree's choice among `A'`.
    Ssa,
}

impl Protection {
    pub fn as_str(self) -> &'static str {
        match self {
            Protection::Shield => "shield",
            Protection::Ssa => "ssa",
        }
    }
}

/// Where a cell's controller came from.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Provenance {
    pub cell_key: String,
    pub results_model: u32,
    /// The version of the tool that exported it.
    pub version: String,
    /// The commit of the exporting checkout (`unknown` outside one).
    pub commit: String,
    /// The cell's canonical configuration (TOML).
    pub cell_config: String,
}

/// Everything an exported controller holds, before it is written or after it is read.
#[derive(Debug, Clone)]
pub struct Artifact {
    /// The line file's text and the section driven.
    pub line_toml: String,
    pub section: String,
    pub env: EnvConfig,
    pub shield: ShieldConfig,
    pub protection: Protection,
    /// The execution tree's discount and depth rule (its width is 1: the policy is deterministic).
    pub tree_discount: f64,
    pub tree_depth: DepthRule,
    pub policy_kind: PolicyKind,
    pub policy: Mlp,
    pub provenance: Provenance,
    /// `W` and the monitor as solved at export, with the observation normalisation.
    envelope: Envelope,
    monitor_table: Vec<u16>,
    observation: ObsNormalizer,
}

#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The file is unreadable, edited, truncated, or inconsistent with itself.
    #[error("{file}: {problem}")]
    File { file: PathBuf, problem: String },
    /// A state the controller cannot decide for.
    #[error("controller: state: {0}")]
    State(String),
    #[error("controller: {0}")]
    Shield(#[from] ShieldError),
    #[error("controller: {0}")]
    Search(SearchError),
}

/// How one step's action was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChosenBy {
    /// The policy's action was safe.
    Policy,
    /// The shield replaced it (Shield-DRL, or a policy output that is not finite).
    Shield,
    /// The searching tree chose among the safe actions.
    Tree,
    /// The tree missed the deadline: the shield's replacement was taken instead.
    DeadlineFallback,
}

impl ChosenBy {
    pub fn as_str(self) -> &'static str {
        match self {
            ChosenBy::Policy => "policy",
            ChosenBy::Shield => "shield",
            ChosenBy::Tree => "tree",
            ChosenBy::DeadlineFallback => "deadline-fallback",
        }
    }
}

/// One control step's decision.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The policy's action, clamped to [-1, 1] (NaN if the policy gave no number).
    pub proposed: f64,
    /// The action to execute: always one the shield accepts.
    pub executed: f64,
    pub chosen_by: ChosenBy,
    /// Why the policy's action was replaced (`violates: <clause>`, ...), as the study records it.
    pub reason: Option<String>,
    /// Wall time of the decision.
    pub elapsed: Duration,
}

/// One step of a driven episode.
#[derive(Debug, Clone, PartialEq)]
pub struct DrivenStep {
    pub state: ShieldState,
    pub decision: Decision,
    pub checked: CheckedStep,
}

/// The runtime: load once, then [`Controller::act`] per control cycle.
pub struct Controller {
    artifact: Artifact,
    shield: Shield,
    norm: ObsNormalizer,
    tree: SearchConfig,
    deadline: Duration,
    cache: MlpCache,
}

impl Artifact {
    /// The artifact of a trained policy on `line_toml`'s section, with `shield` solved there.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        line_toml: String,
        shield: &Shield,
        shield_config: ShieldConfig,
        env: EnvConfig,
        protection: Protection,
        tree: &SearchConfig,
        policy_kind: PolicyKind,
        policy: Mlp,
        provenance: Provenance,
    ) -> Artifact {
        Artifact {
            line_toml,
            section: shield.env().section_id().to_string(),
            env,
            shield: shield_config,
            protection,
            tree_discount: tree.discount(),
            tree_depth: tree.depth(),
            policy_kind,
            policy,
            provenance,
            envelope: shield.envelope().clone(),
            monitor_table: shield.monitor().table().to_vec(),
            observation: ObsNormalizer::new(shield.env()),
        }
    }

    /// The file's bytes, its digest in the header.
    pub fn to_bytes(&self) -> Result<Vec<u8>, String> {
        let mut store = self.store()?;
        let digest = digest_of(&store)?;
        store.metadata.insert(DIGEST.into(), digest);
        store.to_bytes()
    }

    fn store(&self) -> Result<TensorStore, String> {
        let mut s = TensorStore::new();
        s.put_mlp(POLICY, &self.policy);
        let (n_q, n_steps, thresholds, witness) = self.envelope.tables();
        let p = &self.provenance;
        let meta: Vec<(&str, String)> = vec![
            ("ssa_drl.format", FORMAT.into()),
            ("ssa_drl.line_toml", self.line_toml.clone()),
            ("ssa_drl.section", self.section.clone()),
            ("ssa_drl.env", toml_text(&self.env)?),
            ("ssa_drl.shield", toml_text(&self.shield)?),
            ("ssa_drl.protection", self.protection.as_str().into()),
            ("ssa_drl.tree_discount", self.tree_discount.to_string()),
            ("ssa_drl.tree_depth", depth_text(self.tree_depth)),
            ("ssa_drl.policy", self.policy_kind.as_str().into()),
            ("ssa_drl.envelope_monitor_states", n_q.to_string()),
            ("ssa_drl.envelope_steps", n_steps.to_string()),
            ("ssa_drl.envelope_threshold_mps", join(thresholds)),
            ("ssa_drl.envelope_witness", join(witness)),
            ("ssa_drl.monitor_table", join(&self.monitor_table)),
            (
                "ssa_drl.obs_length_m",
                self.observation.length_m.to_string(),
            ),
            (
                "ssa_drl.obs_max_limit_mps",
                self.observation.max_limit_mps.to_string(),
            ),
            (
                "ssa_drl.obs_scheduled_time_s",
                self.observation.scheduled_time_s.to_string(),
            ),
            ("ssa_drl.cell_key", p.cell_key.clone()),
            ("ssa_drl.results_model", p.results_model.to_string()),
            ("ssa_drl.version", p.version.clone()),
            ("ssa_drl.commit", p.commit.clone()),
            ("ssa_drl.cell_config", p.cell_config.clone()),
        ];
        for (k, v) in meta {
            s.metadata.insert(k.into(), v);
        }
        Ok(s)
    }

    /// Reads and checks a file written by [`Artifact::write`].
    pub fn read(path: &Path) -> Result<Artifact, ControllerError> {
        let bad = |problem: String| ControllerError::File {
            file: path.to_path_buf(),
            problem,
        };
        let bytes = std::fs::read(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        Artifact::from_bytes(&bytes).map_err(bad)
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Artifact, String> {
        let mut store = TensorStore::from_bytes(bytes)
            .map_err(|e| format!("not a readable controller file (truncated?): {e}"))?;
        let format = store.meta("ssa_drl.format")?;
        if format != FORMAT {
            return Err(format!(
                "ssa_drl.format: `{format}` is not `{FORMAT}` (not an exported controller, or \
                 another version)"
            ));
        }
        let stored = store
            .metadata
            .remove(DIGEST)
            .ok_or_else(|| format!("metadata `{DIGEST}` missing"))?;
        if digest_of(&store)? != stored {
            return Err(format!(
                "{DIGEST}: the contents do not match their digest (the file was edited or \
                 damaged)"
            ));
        }
        let meta = |k: &str| store.meta(k).map(str::to_string);
        let parse = |k: &str| meta_number::<f64>(&store, k);
        let policy_kind = PolicyKind::parse(&meta("ssa_drl.policy")?)
            .ok_or("metadata `ssa_drl.policy`: not mu-hat, ddpg-actor or sac-policy")?;
        let policy = store.mlp_by_shapes(POLICY, policy_kind.output_activation())?;
        let protection = match meta("ssa_drl.protection")?.as_str() {
            "shield" => Protection::Shield,
            "ssa" => Protection::Ssa,
            other => return Err(format!("metadata `ssa_drl.protection`: `{other}`")),
        };
        let n_q = meta_number(&store, "ssa_drl.envelope_monitor_states")?;
        let n_steps = meta_number(&store, "ssa_drl.envelope_steps")?;
        let envelope = (
            n_q,
            n_steps,
            split(
                &meta("ssa_drl.envelope_threshold_mps")?,
                "envelope_threshold_mps",
            )?,
            split(&meta("ssa_drl.envelope_witness")?, "envelope_witness")?,
        );
        let monitor_table = split(&meta("ssa_drl.monitor_table")?, "monitor_table")?;
        let provenance = Provenance {
            cell_key: meta("ssa_drl.cell_key")?,
            results_model: meta_number(&store, "ssa_drl.results_model")?,
            version: meta("ssa_drl.version")?,
            commit: meta("ssa_drl.commit")?,
            cell_config: meta("ssa_drl.cell_config")?,
        };
        let from_toml = |k: &str| -> Result<toml::Table, String> {
            toml::from_str(&meta(k)?).map_err(|e| format!("metadata `{k}`: {e}"))
        };
        let env: EnvConfig = from_toml("ssa_drl.env")?
            .try_into()
            .map_err(|e| format!("metadata `ssa_drl.env`: {e}"))?;
        let shield: ShieldConfig = from_toml("ssa_drl.shield")?
            .try_into()
            .map_err(|e| format!("metadata `ssa_drl.shield`: {e}"))?;
        // The grid is the shield's: witnesses are checked against it when the shield is built.
        let grid_len = shield.action_levels as usize;
        let envelope =
            Envelope::from_tables(envelope.0, envelope.1, envelope.2, envelope.3, grid_len)
                .map_err(|e| format!("envelope: {e}"))?;
        Ok(Artifact {
            line_toml: meta("ssa_drl.line_toml")?,
            section: meta("ssa_drl.section")?,
            env,
            shield,
            protection,
            tree_discount: parse("ssa_drl.tree_discount")?,
            tree_depth: parse_depth(&meta("ssa_drl.tree_depth")?)?,
            policy_kind,
            policy,
            provenance,
            envelope,
            monitor_table,
            observation: ObsNormalizer {
                length_m: parse("ssa_drl.obs_length_m")?,
                max_limit_mps: parse("ssa_drl.obs_max_limit_mps")?,
                scheduled_time_s: parse("ssa_drl.obs_scheduled_time_s")?,
            },
        })
    }
}

/// TOML text of a settings value, for the header.
fn toml_text(value: &impl serde::Serialize) -> Result<String, String> {
    toml::to_string(value).map_err(|e| e.to_string())
}

/// A number in the header under `key`.
fn meta_number<T: std::str::FromStr>(store: &TensorStore, key: &str) -> Result<T, String>
where
    T::Err: std::fmt::Display,
{
    store
        .meta(key)?
        .parse()
        .map_err(|e| format!("metadata `{key}`: {e}"))
}

fn digest_of(store: &TensorStore) -> Result<String, String> {
    let bytes = store.to_bytes()?;
    Ok(Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Numbers as text that reads back to the same bits (`inf` and `-inf` included).
fn join<T: ToString>(values: &[T]) -> String {
    values
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

fn split<T: std::str::FromStr>(text: &str, key: &str) -> Result<Vec<T>, String> {
    if text.is_empty() {
        return Ok(Vec::new());
    }
    text.split(',')
        .map(|v| {
            v.parse()
                .map_err(|_| format!("metadata `ssa_drl.{key}`: `{v}` is not a number"))
        })
        .collect()
}

fn depth_text(depth: DepthRule) -> String {
    match depth {
        DepthRule::NextUpdate { t_up } => format!("next-update:{t_up}"),
        DepthRule::Fixed { levels } => format!("fixed:{levels}"),
    }
}

fn parse_depth(text: &str) -> Result<DepthRule, String> {
    let bad = || format!("metadata `ssa_drl.tree_depth`: `{text}`");
    let (rule, n) = text.split_once(':').ok_or_else(bad)?;
    match rule {
        "next-update" => Ok(DepthRule::NextUpdate {
            t_up: n.parse().map_err(|_| bad())?,
        }),
        "fixed" => Ok(DepthRule::Fixed {
            levels: n.parse().map_err(|_| bad())?,
        }),
        _ => Err(bad()),
    }
}

impl Controller {
    /// Loads an exported controller with the [`DEFAULT_DEADLINE`].
    pub fn load(path: &Path) -> Result<Controller, ControllerError> {
        let artifact = Artifact::read(path)?;
        Controller::new(artifact).map_err(|problem| ControllerError::File {
            file: path.to_path_buf(),
            problem,
        })
    }

    /// The runtime of `artifact`: the section from its line text, the shield from its stored
    /// `W` (checked against the monitor its spec compiles to and the observation normalisation
    /// against the section), the tree from its settings.
    pub fn new(artifact: Artifact) -> Result<Controller, String> {
        let line = Line::parse(&artifact.line_toml, Path::new("<controller line>"))
            .map_err(|e| format!("line: {e}"))?;
        let section = line
            .section(&artifact.section)
            .map_err(|e| format!("line: {e}"))?;
        let env = TrainEnv::new(section, line.vehicle(), &artifact.env)
            .map_err(|e| format!("env: {e}"))?;
        // The stored W was checked against its grid when read; here against the section and spec.
        let shield = Shield::with_envelope(&env, &artifact.shield, |monitor, _grid| {
            if monitor.table() != artifact.monitor_table.as_slice() {
                return Err("the monitor table does not match the spec's".into());
            }
            let (n_q, n_steps, _, _) = artifact.envelope.tables();
            if n_q != monitor.n_states() || n_steps != env.n_steps() {
                return Err(format!(
                    "W has {n_steps} steps x {n_q} monitor states, the section and spec need {} \
                     x {}",
                    env.n_steps(),
                    monitor.n_states()
                ));
            }
            Ok(artifact.envelope.clone())
        })
        .map_err(|e| e.to_string())?;
        let norm = ObsNormalizer::new(&env);
        if norm != artifact.observation {
            return Err(format!(
                "the observation normalisation {:?} is not the section's {norm:?}",
                artifact.observation
            ));
        }
        let spec = artifact.policy.spec();
        if spec.input != crate::observation::OBS_DIM
            || spec.output != expected_outputs(artifact.policy_kind)
        {
            return Err(format!(
                "policy: {} inputs and {} outputs, a {} needs {} and {}",
                spec.input,
                spec.output,
                artifact.policy_kind.as_str(),
                crate::observation::OBS_DIM,
                expected_outputs(artifact.policy_kind)
            ));
        }
        let tree = SearchConfig::new(&SearchParams {
            width: 1,
            discount: artifact.tree_discount,
            depth: artifact.tree_depth,
        })
        .map_err(|e| e.to_string())?;
        Ok(Controller {
            artifact,
            shield,
            norm,
            tree,
            deadline: DEFAULT_DEADLINE,
            cache: MlpCache::new(),
        })
    }

    pub fn with_deadline(mut self, deadline: Duration) -> Controller {
        self.deadline = deadline;
        self
    }

    pub fn artifact(&self) -> &Artifact {
        &self.artifact
    }

    pub fn shield(&self) -> &Shield {
        &self.shield
    }

    /// The state at the start of the section, at rest, nothing read by the monitor.
    pub fn initial_state(&self) -> ShieldState {
        self.shield.initial_state()
    }

    /// The action for state `s`: the policy's if the shield accepts it, else the tree's choice
    /// (SSA) or the shield's replacement (Shield-DRL, a missed deadline, a non-finite output).
    pub fn act(&mut self, s: &ShieldState) -> Result<Decision, ControllerError> {
        let start = Instant::now();
        self.check_state(s)?;
        let obs = self.norm.observe(&s.env);
        let policy = match self.artifact.policy_kind {
            PolicyKind::MuHat | PolicyKind::DdpgActor => {
                DeployedPolicy::MuHat(&self.artifact.policy)
            }
            PolicyKind::SacPolicy => DeployedPolicy::SquashedMean(&self.artifact.policy),
        };
        let mut proposer = DeployedProposer {
            policy,
            norm: self.norm,
            cache: std::mem::take(&mut self.cache),
        };
        let proposed = f64::from(proposer.act(&obs)).clamp(-1.0, 1.0);
        let decision = if proposed.is_finite() {
            let protection = self.artifact.protection;
            let deadline = start + self.deadline;
            self.protect(&mut proposer, s, proposed, protection, deadline)
        } else {
            // Judged as coasting would be: the shield's replacement for it, never the number.
            self.shield
                .decide(s, 0.0)
                .map_err(ControllerError::from)
                .map(|d| {
                    (
                        d.action,
                        ChosenBy::Shield,
                        Some("policy output is not a finite number".to_string()),
                    )
                })
        };
        self.cache = proposer.cache;
        let (executed, chosen_by, reason) = decision?;
        Ok(Decision {
            proposed,
            executed,
            chosen_by,
            reason,
            elapsed: start.elapsed(),
        })
    }

    fn protect(
        &self,
        proposer: &mut DeployedProposer,
        s: &ShieldState,
        proposed: f64,
        protection: Protection,
        deadline: Instant,
    ) -> Result<(f64, ChosenBy, Option<String>), ControllerError> {
        let shield = &self.shield;
        let decision = shield.decide(s, proposed)?;
        let Some(record) = decision.intervention else {
            return Ok((proposed, ChosenBy::Policy, None));
        };
        let reason = Some(record.reason());
        if protection == Protection::Shield {
            return Ok((decision.action, ChosenBy::Shield, reason));
        }
        let candidates = shield.safe_actions(s);
        let request = SearchRequest {
            deadline: Some(deadline),
            ..SearchRequest::new(&s.env, s.q, &candidates, u64::from(s.env.step))
        };
        // The deployed proposer draws nothing: any RNG gives the same tree.
        let mut rng = rand_chacha::ChaCha8Rng::from_seed([0; 32]);
        match search(
            shield.env(),
            &self.tree,
            shield,
            proposer,
            &mut rng,
            &request,
        ) {
            Ok(outcome) => Ok((outcome.action, ChosenBy::Tree, reason)),
            Err(SearchError::Deadline) => Ok((decision.action, ChosenBy::DeadlineFallback, reason)),
            Err(e) => Err(ControllerError::Search(e)),
        }
    }

    /// Refuses a state that is not one of the section's: not finite, past the stop, at another
    /// position than its step's, or with a monitor state the spec does not have.
    fn check_state(&self, s: &ShieldState) -> Result<(), ControllerError> {
        let e = &s.env;
        let env = self.shield.env();
        let bad = |what: String| Err(ControllerError::State(what));
        if e.done || e.step >= env.n_steps() {
            return bad(format!(
                "step {} is past the section's {} steps (the train has stopped)",
                e.step,
                env.n_steps()
            ));
        }
        if !(e.loc_m.is_finite() && e.vel_mps.is_finite() && e.time_s.is_finite()) {
            return bad(format!(
                "position {} m, speed {} m/s, time {} s must be finite",
                e.loc_m, e.vel_mps, e.time_s
            ));
        }
        if e.vel_mps < 0.0 || e.time_s < 0.0 {
            return bad(format!(
                "speed {} m/s and time {} s must not be negative",
                e.vel_mps, e.time_s
            ));
        }
        if s.q.0 as usize >= self.shield.monitor().n_states() {
            return bad(format!(
                "monitor state q{} is not one of the spec's {}",
                s.q.0,
                self.shield.monitor().n_states()
            ));
        }
        Ok(())
    }

    /// The simulator's step for `decision` (what [`Controller::drive`] executes).
    pub fn step(
        &self,
        s: &ShieldState,
        decision: &Decision,
    ) -> Result<CheckedStep, ControllerError> {
        self.shield
            .check(s, decision.executed)
            .map_err(|e| ControllerError::Shield(e.into()))
    }

    /// One whole episode in the simulator from the section's start.
    pub fn drive(&mut self) -> Result<Vec<DrivenStep>, ControllerError> {
        let mut s = self.initial_state();
        let mut steps = Vec::new();
        while !s.env.done {
            let decision = self.act(&s)?;
            let checked = self.step(&s, &decision)?;
            let next = checked.next;
            steps.push(DrivenStep {
                state: s,
                decision,
                checked,
            });
            s = next;
        }
        Ok(steps)
    }
}

fn expected_outputs(kind: PolicyKind) -> usize {
    match kind {
        PolicyKind::MuHat | PolicyKind::DdpgActor => 1,
        PolicyKind::SacPolicy => 2,
    }
}
