//! The pipeline file: serde settings structs (`deny_unknown_fields`) validated into a [`Plan`] of
//! cells. A cell is one (experiment, algorithm, variant, section, seed) with its budgets and the
//! resolved environment settings. Every rejection names the file, the key and the problem.
//!
//! ```toml
//! name = "quick"                        # optional; default: the file stem
//! experiment = "basic"                  # basic | transfer | robustness | ablation
//! line = "lines/chengdu-line17.toml"    # relative to this file
//! [grid]
//! sections = ["up-1", "down-3"]
//! algos = ["flat-out", "switching:1200"] # sac | ddpg | optimal | flat-out | switching:<m> | constant:<a>
//! variants = ["drl", "shield", "ssa"]    # only with sac / ddpg
//! seeds = [1, 2]
//! [budget]
//! episodes = 500                         # training episodes (learning algorithms)
//! execution_episodes = 10
//! [budget.per_algo.ddpg]
//! episodes = 400
//! [env]                                  # any env::EnvConfig setting, e.g. dx_m, reward.*
//! [shield]                               # hyperparameter overrides (all optional; super::sections)
//! spec = "G(above_floor | stopped) & G(within_limit)"   # LTL, safety fragment
//! [sac]
//! actor_lr = 3e-5                        # also [ddpg], [training], [ssa]
//! [ssa.tree]                             # [ssa]'s tables: tree, imitation, demonstration
//! width = 2                              # or, flat as before them, `[ssa] tree_width = 2`
//! [grid.sweep]                           # dotted key -> values; cartesian product with the grid
//! "ssa.tree.width" = [2, 3]              # -> .../seed=1/ssa_tree_width=2/
//! ```
//!
//! The hyperparameter sections are validated by [`super::sections`] (a bad LTL spec is an error
//! at `shield.spec` with its column), the sweeps by [`super::sweep`] (an unknown swept key is one
//! at `grid.sweep."<key>"`), and each cell carries the sections its algorithm and variant read.
//! The other experiment kinds ([`super::experiments`]) need learning algorithms and add:
//!
//! ```toml
//! [transfer]                             # experiment = "transfer": grid.sections are targets
//! sources = ["up-8", "down-8"]           # trained actors; a target gets those of its direction
//! [robustness]                           # experiment = "robustness" (defaults: the paper's)
//! epsilon_r = [0.1, 0.2, 0.3, 0.4, 0.5]  # probability of disturbing an action, in (0, 1]
//! delta_r = [0.1, 0.2, 0.3, 0.4, 0.5]    # half-width of the disturbance, in (0, 2]
//! [grid]                                 # experiment = "ablation" (variants = ["ssa"] only)
//! learners = ["same", "half", "quarter", "double", "quadruple", "one-layer-less", "one-layer-more"]
//! ```
//!
//! Their cells carry extra partitions after `seed=`: `source_section=`, `epsilon_r=` and
//! `delta_r=` (the undisturbed original is `epsilon_r=0/delta_r=0`), `learner=`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Deserialize;
use sha2::{Digest, Sha256};

use super::cell::{Cell, CellConfig};
use super::error::PipelineError;
use super::experiments::{self, KindSettings, RobustnessSettings, TransferSettings};
use super::sections::{DdpgSettings, HyperSettings, SacSettings, SsaSettings, TrainingSettings};
use super::sweep::{HyperPlan, PlanGrid};
use super::vocabulary::{hex, Algo, Experiment, Variant};
use crate::shield::ShieldConfig;
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Line;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PipelineSettings {
    name: Option<String>,
    #[allow(dead_code)] // free text for readers of the file
    description: Option<String>,
    experiment: String,
    line: String,
    grid: GridSettings,
    budget: BudgetSettings,
    #[serde(default)]
    env: EnvConfig,
    #[serde(default)]
    shield: ShieldConfig,
    #[serde(default)]
    ddpg: DdpgSettings,
    #[serde(default)]
    sac: SacSettings,
    #[serde(default)]
    training: TrainingSettings,
    #[serde(default)]
    ssa: SsaSettings,
    /// `experiment = "transfer"`: the source sections ([`super::experiments`]).
    transfer: Option<TransferSettings>,
    /// `experiment = "robustness"`: the disturbance grid.
    robustness: Option<RobustnessSettings>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridSettings {
    sections: Vec<String>,
    algos: Vec<String>,
    variants: Option<Vec<String>>,
    seeds: Vec<i64>,
    /// Dotted hyperparameter key -> the values to sweep ([`super::sweep`]).
    #[serde(default)]
    sweep: toml::Table,
    /// `experiment = "ablation"`: the additional actor's structures.
    learners: Option<Vec<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BudgetSettings {
    episodes: Option<i64>,
    execution_episodes: i64,
    #[serde(default)]
    per_algo: BTreeMap<String, AlgoBudgetSettings>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AlgoBudgetSettings {
    episodes: Option<i64>,
    execution_episodes: Option<i64>,
}

/// A validated pipeline: its name, the line and the cells in a fixed order.
#[derive(Debug, Clone)]
pub struct Plan {
    pub name: String,
    pub file: PathBuf,
    pub line: Arc<Line>,
    pub cells: Vec<Cell>,
}

impl Plan {
    /// Reads and validates a pipeline file.
    pub fn load(path: &Path) -> Result<Plan, PipelineError> {
        let text = std::fs::read_to_string(path).map_err(|source| PipelineError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Plan::parse(&text, path)
    }

    /// Parses and validates pipeline text; `file` names it in errors and anchors the line path.
    pub fn parse(text: &str, file: &Path) -> Result<Plan, PipelineError> {
        // Named by its key where it has one (a multi-line array's element does not show it).
        let raw: PipelineSettings =
            toml::from_str(text).map_err(|e| match crate::toml_path::locate(text, &e) {
                Some(at) => PipelineError::Invalid {
                    file: file.to_path_buf(),
                    key: at.path.to_string(),
                    problem: at.problem,
                },
                None => PipelineError::Parse {
                    file: file.to_path_buf(),
                    message: crate::toml_path::unlocated_message(&e),
                },
            })?;
        let document: toml::Table = text.parse().expect("the text parsed as TOML above");
        Validator { file }.plan(raw, &document)
    }
}

struct Validator<'a> {
    file: &'a Path,
}

/// Budgets after the per-algorithm overrides.
struct BudgetConfig {
    training: u32,
    execution: u32,
}

impl Validator<'_> {
    fn err(&self, key: impl Into<String>, problem: impl Into<String>) -> PipelineError {
        PipelineError::Invalid {
            file: self.file.to_path_buf(),
            key: key.into(),
            problem: problem.into(),
        }
    }

    fn plan(&self, raw: PipelineSettings, document: &toml::Table) -> Result<Plan, PipelineError> {
        let name = self.name(raw.name.as_deref())?;
        let experiment = Experiment::parse(&raw.experiment).ok_or_else(|| {
            self.err(
                "experiment",
                format!(
                    "unknown experiment kind `{}` (known: basic, transfer, robustness, ablation)",
                    raw.experiment
                ),
            )
        })?;
        let (line, line_sha256) = self.line(&raw.line)?;
        let sections = self.sections(&raw.grid.sections, &line)?;
        let algos = self.algos(&raw.grid.algos)?;
        let variants = self.variants(raw.grid.variants.as_deref(), &algos)?;
        let seeds = self.seeds(&raw.grid.seeds)?;
        let budgets = self.budgets(&raw.budget, &algos)?;
        for id in &sections {
            let section = line.section(id).expect("checked above");
            TrainEnv::new(section, line.vehicle(), &raw.env).map_err(|e| match e {
                crate::sim::env::EnvError::Config {
                    section,
                    key,
                    problem,
                } => self.err(
                    format!("env.{key}"),
                    format!("section {section}: {problem}"),
                ),
                other => self.err("env", other.to_string()),
            })?;
        }
        let hyper = self.hyper(&raw, document, &line, &sections, &algos, &variants)?;
        let kinds = KindSettings {
            experiment,
            transfer: raw.transfer.as_ref(),
            robustness: raw.robustness.as_ref(),
            learners: raw.grid.learners.as_deref(),
        };
        let expansion = experiments::validate(
            &kinds,
            &line,
            &sections,
            &algos,
            &variants,
            &|key, problem| self.err(key, problem),
        )?;
        let mut cells = Vec::new();
        for (algo, budget) in algos.iter().zip(&budgets) {
            let algo_variants: Vec<Option<Variant>> = if algo.learns() {
                variants.iter().copied().map(Some).collect()
            } else {
                vec![None]
            };
            for &variant in &algo_variants {
                for section in &sections {
                    for (&seed, params) in seeds.iter().flat_map(|s| {
                        expansion
                            .for_section(&line, section)
                            .into_iter()
                            .map(move |p| (s, p))
                    }) {
                        // One cell per combination of the swept values this cell reads.
                        for swept in hyper.cells_for(*algo, variant) {
                            cells.push(Cell::new(CellConfig {
                                experiment,
                                algo: *algo,
                                variant,
                                section: section.clone(),
                                seed,
                                training_episodes: budget.training,
                                execution_episodes: budget.execution,
                                line_file: raw.line.clone(),
                                line_sha256: line_sha256.clone(),
                                env: swept.env,
                                hyper: swept.hyper,
                                params: params.clone(),
                            }));
                        }
                    }
                }
            }
        }
        Ok(Plan {
            name,
            file: self.file.to_path_buf(),
            line: Arc::new(line),
            cells,
        })
    }

    /// The hyperparameter overrides and sweeps ([`HyperPlan`]); `document` is the file's TOML,
    /// whose sections the swept values go into.
    fn hyper(
        &self,
        raw: &PipelineSettings,
        document: &toml::Table,
        line: &Line,
        sections: &[String],
        algos: &[Algo],
        variants: &[Variant],
    ) -> Result<HyperPlan, PipelineError> {
        let settings = HyperSettings {
            shield: raw.shield.clone(),
            ddpg: raw.ddpg.clone(),
            sac: raw.sac.clone(),
            training: raw.training.clone(),
            ssa: raw.ssa.clone(),
        };
        let cells: Vec<(Algo, Option<Variant>)> = algos
            .iter()
            .flat_map(|&a| -> Vec<(Algo, Option<Variant>)> {
                if a.learns() {
                    variants.iter().map(|&v| (a, Some(v))).collect()
                } else {
                    vec![(a, None)]
                }
            })
            .collect();
        let grid = PlanGrid {
            file: self.file,
            line,
            sections,
            cells: &cells,
        };
        HyperPlan::new(&grid, document, &raw.env, &settings, &raw.grid.sweep)
    }

    fn name(&self, name: Option<&str>) -> Result<String, PipelineError> {
        let name = match name {
            Some(n) => n.to_string(),
            None => self
                .file
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
        };
        let ok = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok {
            return Err(self.err(
                "name",
                format!("`{name}` must be a non-empty name of letters, digits, `-` and `_` (it names the results folder)"),
            ));
        }
        Ok(name)
    }

    fn line(&self, path: &str) -> Result<(Line, String), PipelineError> {
        let base = self.file.parent().unwrap_or(Path::new(""));
        let full = base.join(path);
        let text = std::fs::read_to_string(&full).map_err(|e| {
            self.err(
                "line",
                format!("cannot read the line file {}: {e}", full.display()),
            )
        })?;
        let line = Line::parse(&text, &full).map_err(|source| PipelineError::Line {
            file: self.file.to_path_buf(),
            source,
        })?;
        let sha = Sha256::digest(text.as_bytes());
        Ok((line, hex(&sha)))
    }

    fn sections(&self, ids: &[String], line: &Line) -> Result<Vec<String>, PipelineError> {
        if ids.is_empty() {
            return Err(self.err(
                "grid.sections",
                "the grid is empty: list at least one section",
            ));
        }
        let mut seen = BTreeSet::new();
        for (i, id) in ids.iter().enumerate() {
            let key = format!("grid.sections[{i}]");
            if line.section(id).is_err() {
                let known: Vec<&str> = line.sections().iter().map(|s| s.id.as_str()).collect();
                return Err(self.err(
                    key,
                    format!("unknown section `{id}` (known: {})", known.join(", ")),
                ));
            }
            if !seen.insert(id) {
                return Err(self.err(key, format!("section `{id}` is listed twice")));
            }
        }
        Ok(ids.to_vec())
    }

    fn algos(&self, names: &[String]) -> Result<Vec<Algo>, PipelineError> {
        if names.is_empty() {
            return Err(self.err(
                "grid.algos",
                "the grid is empty: list at least one algorithm",
            ));
        }
        let mut seen = BTreeSet::new();
        let mut algos = Vec::new();
        for (i, name) in names.iter().enumerate() {
            let key = format!("grid.algos[{i}]");
            let algo = Algo::parse(name).map_err(|p| self.err(&key, p))?;
            if !seen.insert(algo.to_string()) {
                return Err(self.err(key, format!("algorithm `{name}` is listed twice")));
            }
            algos.push(algo);
        }
        Ok(algos)
    }

    fn variants(
        &self,
        names: Option<&[String]>,
        algos: &[Algo],
    ) -> Result<Vec<Variant>, PipelineError> {
        let learns = algos.iter().any(|a| a.learns());
        let Some(names) = names else {
            if learns {
                return Err(self.err(
                    "grid.variants",
                    "missing: sac and ddpg need variants (drl, shield, ssa)",
                ));
            }
            return Ok(Vec::new());
        };
        if !learns {
            return Err(self.err(
                "grid.variants",
                "only the learning algorithms (sac, ddpg) have variants; remove the key or add one",
            ));
        }
        if names.is_empty() {
            return Err(self.err(
                "grid.variants",
                "the grid is empty: list at least one variant",
            ));
        }
        let mut variants = Vec::new();
        for (i, name) in names.iter().enumerate() {
            let key = format!("grid.variants[{i}]");
            let v = Variant::ALL
                .into_iter()
                .find(|v| v.as_str() == name)
                .ok_or_else(|| {
                    self.err(
                        &key,
                        format!("unknown variant `{name}` (known: drl, shield, ssa)"),
                    )
                })?;
            if variants.contains(&v) {
                return Err(self.err(key, format!("variant `{name}` is listed twice")));
            }
            variants.push(v);
        }
        Ok(variants)
    }

    fn seeds(&self, seeds: &[i64]) -> Result<Vec<u64>, PipelineError> {
        if seeds.is_empty() {
            return Err(self.err("grid.seeds", "the grid is empty: list at least one seed"));
        }
        let mut out: Vec<u64> = Vec::new();
        for (i, &s) in seeds.iter().enumerate() {
            let key = format!("grid.seeds[{i}]");
            let seed = u64::try_from(s)
                .map_err(|_| self.err(&key, format!("seed {s} must not be negative")))?;
            if out.contains(&seed) {
                return Err(self.err(key, format!("seed {s} is listed twice")));
            }
            out.push(seed);
        }
        Ok(out)
    }

    fn count(&self, key: &str, value: i64, at_least: i64) -> Result<u32, PipelineError> {
        if value < at_least {
            return Err(self.err(
                key,
                format!("{value} must be at least {at_least} (a number of episodes)"),
            ));
        }
        u32::try_from(value).map_err(|_| self.err(key, format!("{value} is too large")))
    }

    fn budgets(
        &self,
        raw: &BudgetSettings,
        algos: &[Algo],
    ) -> Result<Vec<BudgetConfig>, PipelineError> {
        let execution = self.count("budget.execution_episodes", raw.execution_episodes, 1)?;
        let training = raw
            .episodes
            .map(|e| self.count("budget.episodes", e, 1))
            .transpose()?;
        let names: Vec<String> = algos.iter().map(|a| a.to_string()).collect();
        for (name, over) in &raw.per_algo {
            let prefix = format!("budget.per_algo.{name}");
            let Some(algo) = algos.iter().find(|a| a.to_string() == *name) else {
                return Err(self.err(
                    prefix,
                    format!("`{name}` is not in grid.algos ({})", names.join(", ")),
                ));
            };
            if over.episodes.is_some() && !algo.learns() {
                return Err(self.err(
                    format!("{prefix}.episodes"),
                    format!("`{name}` does not train: only sac and ddpg take training episodes"),
                ));
            }
        }
        algos
            .iter()
            .map(|algo| {
                let name = algo.to_string();
                let over = raw.per_algo.get(&name);
                let prefix = format!("budget.per_algo.{name}");
                let execution = match over.and_then(|o| o.execution_episodes) {
                    Some(e) => self.count(&format!("{prefix}.execution_episodes"), e, 1)?,
                    None => execution,
                };
                let training = if algo.learns() {
                    match over.and_then(|o| o.episodes) {
                        Some(e) => self.count(&format!("{prefix}.episodes"), e, 1)?,
                        None => training.ok_or_else(|| {
                            self.err(
                                "budget.episodes",
                                format!("missing: `{name}` trains and needs a number of training episodes"),
                            )
                        })?,
                    }
                } else {
                    0
                };
                Ok(BudgetConfig {
                    training,
                    execution,
                })
            })
            .collect()
    }
}
