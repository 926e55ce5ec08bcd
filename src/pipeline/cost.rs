//! What a plan will cost before it runs: seconds of one worker per environment step, per
//! algorithm, variant and phase, measured from finished cells' `timings.parquet`, times the steps
//! each cell still has to take. A cell's steps are exact (a distance-stepped episode of a section
//! always takes that section's `n_steps`), so the model's only estimate is the cost per step.
//!
//! One part of a step's cost is not constant: SSA's behaviour-cloning updates of mu-hat fit whole
//! trajectories of D-hat (`|B-hat|` of them per update, `eq:bestmemory`), so their cost per
//! environment step grows with the section's steps per episode. It is measured apart
//! (`bc_seconds_per_step_per_episode_step`, from the timings' `bc_update_s`) and projected times
//! the section's steps; a calibration without it folds it into the per-step figure.
//!
//! Costs come from the results tree being projected where it holds finished cells of that kind,
//! else from `pipelines/calibration/step-costs.toml` (compiled in; written by `ssa-drl plan --write-costs`
//! from a measured run, with the machine it was measured on).

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::{Array, Float64Array, UInt32Array, UInt64Array};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::{Deserialize, Serialize};

use super::cell::{partition, Cell, CellDecision, SUCCESS_FILE};
use super::spec::Plan;
use super::vocabulary::{Algo, Experiment};
use super::PipelineError;
use crate::results::strings;
use crate::sim::env::TrainEnv;

/// The shipped calibration (`pipelines/calibration/step-costs.toml`).
const SHIPPED: &str = include_str!("../../pipelines/calibration/step-costs.toml");

/// Which kind of work a cost is for: `sac/ssa/training`, `optimal/none/execution`, ...
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct CostKey {
    /// `sac`, `ddpg`, `optimal`, or the fixed policy's kind (`switching`, `constant`, ...).
    pub algo: String,
    pub variant: String,
    pub phase: String,
}

impl CostKey {
    fn new(algo: &str, variant: &str, phase: &str) -> CostKey {
        CostKey {
            // A fixed policy's parameters (`switching:800`) do not change its cost per step.
            algo: algo.split(':').next().unwrap_or(algo).to_string(),
            variant: variant.to_string(),
            phase: phase.to_string(),
        }
    }
}

/// Measured seconds per environment step (one worker), with the steps they were measured over.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StepCosts {
    /// Where the figures come from (machine, command, date).
    pub measured_on: String,
    pub costs: Vec<StepCost>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepCost {
    #[serde(flatten)]
    pub key: CostKey,
    pub seconds_per_step: f64,
    /// How many steps the figure averages (its weight when two sources are merged).
    pub steps: u64,
    /// SSA training: seconds of mu-hat's behaviour-cloning updates per environment step and per
    /// step of an episode (their batches are whole trajectories), not in `seconds_per_step`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bc_seconds_per_step_per_episode_step: Option<f64>,
}

/// Sums over finished cells of one kind: wall time, steps, and the BC part.
#[derive(Debug, Default)]
struct Sums {
    wall_s: f64,
    steps: u64,
    bc_s: f64,
    /// Steps times the steps per episode of their section (what BC time scales with).
    bc_weight: f64,
}

impl StepCosts {
    /// The compiled-in calibration.
    pub fn shipped() -> StepCosts {
        toml::from_str(SHIPPED).expect("pipelines/calibration/step-costs.toml is checked by a test")
    }

    /// Sum of wall time over sum of steps, per kind, over every finished cell under `results`
    /// (the hive partitions name the algorithm and variant; `timings.parquet` the phases).
    pub fn measure(results: &Path, measured_on: &str) -> Result<StepCosts, PipelineError> {
        let mut sums: BTreeMap<CostKey, Sums> = BTreeMap::new();
        for dir in finished_cells(results) {
            let (Some(algo), Some(variant)) = (partition(&dir, "algo"), partition(&dir, "variant"))
            else {
                continue;
            };
            for t in read_timings(&dir.join("timings.parquet"))? {
                let entry = sums
                    .entry(CostKey::new(&algo, &variant, &t.phase))
                    .or_default();
                entry.wall_s += t.wall_s;
                entry.steps += t.steps;
                if let Some(bc_s) = t.bc_s.filter(|_| t.episodes > 0) {
                    entry.bc_s += bc_s;
                    entry.bc_weight += t.steps as f64 * (t.steps as f64 / t.episodes as f64);
                }
            }
        }
        let costs = sums
            .into_iter()
            .filter(|(_, s)| s.steps > 0)
            .map(|(key, s)| {
                let bc = (s.bc_s > 0.0 && s.bc_weight > 0.0).then(|| s.bc_s / s.bc_weight);
                let bc_total = if bc.is_some() { s.bc_s } else { 0.0 };
                StepCost {
                    key,
                    seconds_per_step: (s.wall_s - bc_total) / s.steps as f64,
                    steps: s.steps,
                    bc_seconds_per_step_per_episode_step: bc,
                }
            })
            .collect();
        Ok(StepCosts {
            measured_on: measured_on.to_string(),
            costs,
        })
    }

    /// `self`'s figure where it has one, else `fallback`'s.
    pub fn or(self, fallback: &StepCosts) -> StepCosts {
        let mine: BTreeSet<CostKey> = self.costs.iter().map(|c| c.key.clone()).collect();
        let mut costs = self.costs;
        costs.extend(
            fallback
                .costs
                .iter()
                .filter(|c| !mine.contains(&c.key))
                .cloned(),
        );
        StepCosts {
            measured_on: format!("{}; else {}", self.measured_on, fallback.measured_on),
            costs,
        }
    }

    /// Seconds of `steps` environment steps of `key` on a section of `episode_steps` steps.
    fn seconds(&self, key: &CostKey, steps: u64, episode_steps: u64) -> Option<f64> {
        let c = self.costs.iter().find(|c| &c.key == key)?;
        let bc = c.bc_seconds_per_step_per_episode_step.unwrap_or(0.0);
        Some(steps as f64 * (c.seconds_per_step + bc * episode_steps as f64))
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("step costs are plain TOML data")
    }
}

/// Cells that finished (`_SUCCESS` written last), found by walking the tree.
fn finished_cells(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.file_name().is_some_and(|n| n == SUCCESS_FILE) {
                out.push(dir.clone());
            }
        }
    }
    out.sort();
    out
}

/// One row of a cell's timings table, as far as costs need it.
struct TimingRow {
    phase: String,
    episodes: u64,
    steps: u64,
    wall_s: f64,
    /// `bc_update_s` (schema 6 on; absent in older files).
    bc_s: Option<f64>,
}

/// The rows of a cell's timings table.
fn read_timings(path: &Path) -> Result<Vec<TimingRow>, PipelineError> {
    let bad = |problem: String| PipelineError::Run(format!("{}: {problem}", path.display()));
    let file = File::open(path).map_err(|e| bad(format!("cannot open: {e}")))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| bad(format!("not a Parquet file: {e}")))?;
    let mut rows = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| bad(format!("unreadable: {e}")))?;
        let column = |name: &str| {
            batch
                .column_by_name(name)
                .ok_or_else(|| bad(format!("no column `{name}`")))
        };
        let phase = column("phase")?;
        let episodes = column("episodes")?;
        let steps = column("steps")?;
        let wall = column("wall_time_s")?;
        let (Some(phases), Some(episodes), Some(steps), Some(wall)) = (
            strings(phase.as_ref()),
            episodes.as_any().downcast_ref::<UInt32Array>(),
            steps.as_any().downcast_ref::<UInt64Array>(),
            wall.as_any().downcast_ref::<Float64Array>(),
        ) else {
            return Err(bad(
                "phase, episodes, steps or wall_time_s has an unexpected type".into(),
            ));
        };
        let bc = batch
            .column_by_name("bc_update_s")
            .and_then(|c| c.as_any().downcast_ref::<Float64Array>().cloned());
        for (i, phase) in phases.into_iter().enumerate() {
            rows.push(TimingRow {
                phase,
                episodes: u64::from(episodes.value(i)),
                steps: steps.value(i),
                wall_s: wall.value(i),
                bc_s: bc.as_ref().map(|b| b.value(i)),
            });
        }
    }
    Ok(rows)
}

/// The work a plan has left, in seconds of one worker.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Projection {
    pub cells: usize,
    pub done: usize,
    pub to_run: usize,
    /// Worker-seconds of the cells to run (each shared source trained once).
    pub cpu_s: f64,
    /// Wall seconds at `jobs` workers (longest cells first onto the least loaded worker).
    pub wall_s: f64,
    /// Kinds with no measured cost (their steps are not counted).
    pub unknown: BTreeSet<String>,
}

impl Projection {
    /// The kinds of work it has no cost for, as a note.
    pub fn unknown_note(&self) -> String {
        let kinds: Vec<&str> = self.unknown.iter().map(String::as_str).collect();
        format!(
            "no measured cost for {}: their steps are not counted",
            kinds.join(", ")
        )
    }
}

/// Projects the cells of `plan` that `decisions` would run.
pub fn project(
    plan: &Plan,
    decisions: &[CellDecision],
    owned: impl Fn(usize) -> bool,
    costs: &StepCosts,
    jobs: usize,
) -> Result<Projection, PipelineError> {
    let mut p = Projection {
        cells: (0..plan.cells.len()).filter(|&i| owned(i)).count(),
        ..Projection::default()
    };
    let mut sources = BTreeSet::new();
    let mut cell_costs = Vec::new();
    for (i, (cell, decision)) in plan.cells.iter().zip(decisions).enumerate() {
        if !owned(i) {
            continue;
        }
        if !decision.runs() {
            p.done += 1;
            continue;
        }
        p.to_run += 1;
        let mut seconds = 0.0;
        for (phase, steps, episode_steps) in cell_steps(plan, cell, &mut sources)? {
            let key = CostKey::new(
                &cell.config.algo.to_string(),
                cell.config.variant_name(),
                phase,
            );
            match costs.seconds(&key, steps, episode_steps) {
                Some(s) => seconds += s,
                None if steps > 0 => {
                    p.unknown
                        .insert(format!("{}/{}/{}", key.algo, key.variant, key.phase));
                }
                None => {}
            }
        }
        cell_costs.push(seconds);
    }
    p.cpu_s = cell_costs.iter().fold(0.0, |a, b| a + b);
    p.wall_s = longest_first_makespan(cell_costs, jobs);
    Ok(p)
}

/// (phase, environment steps, steps per episode) a cell takes. A transfer or robustness cell
/// trains its source
/// only if no earlier cell of this projection did (a process trains each source once).
fn cell_steps(
    plan: &Plan,
    cell: &Cell,
    trained_sources: &mut BTreeSet<String>,
) -> Result<[(&'static str, u64, u64); 2], PipelineError> {
    let c = &cell.config;
    let steps_on = |id: &str| -> Result<u64, PipelineError> {
        let section = plan
            .line
            .section(id)
            .map_err(|e| PipelineError::Run(e.to_string()))?;
        let env = TrainEnv::new(section, plan.line.vehicle(), &c.env)
            .map_err(|e| PipelineError::Run(e.to_string()))?;
        Ok(u64::from(env.n_steps()))
    };
    let learns = matches!(c.algo, Algo::Sac | Algo::Ddpg);
    let training_section = c.params.source_section.as_deref().unwrap_or(&c.section);
    let shares_source = matches!(c.experiment, Experiment::Transfer | Experiment::Robustness);
    let trains = learns
        && (!shares_source
            || trained_sources.insert(format!(
                "{}/{}/{}/{}",
                c.algo, training_section, c.seed, c.training_episodes
            )));
    let training_steps = steps_on(training_section)?;
    let training = if trains {
        u64::from(c.training_episodes) * training_steps
    } else {
        0
    };
    let execution_steps = steps_on(&c.section)?;
    let execution = u64::from(c.execution_episodes) * execution_steps;
    Ok([
        ("training", training, training_steps),
        ("execution", execution, execution_steps),
    ])
}

/// Greedy longest-processing-time schedule of `costs` onto `jobs` workers.
fn longest_first_makespan(mut costs: Vec<f64>, jobs: usize) -> f64 {
    costs.sort_by(|a, b| b.total_cmp(a));
    let mut load = vec![0.0f64; jobs.max(1)];
    for c in costs {
        let least = load
            .iter_mut()
            .min_by(|a, b| a.total_cmp(b))
            .expect("at least one worker");
        *least += c;
    }
    load.into_iter().fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_costs_parse_and_cover_the_paper_algorithms() {
        let costs = StepCosts::shipped();
        for algo in ["sac", "ddpg"] {
            for variant in ["drl", "shield", "ssa"] {
                for phase in ["training", "execution"] {
                    let c = costs.seconds(&CostKey::new(algo, variant, phase), 1, 100);
                    assert!(c.is_some_and(|s| s > 0.0), "{algo}/{variant}/{phase}");
                }
            }
        }
    }

    #[test]
    fn behaviour_cloning_costs_scale_with_the_sections_steps_per_episode() {
        let key = CostKey::new("sac", "ssa", "training");
        let costs = StepCosts {
            measured_on: String::new(),
            costs: vec![StepCost {
                key: key.clone(),
                seconds_per_step: 0.004,
                steps: 1000,
                bc_seconds_per_step_per_episode_step: Some(5e-5),
            }],
        };
        let short = costs.seconds(&key, 1000, 60).unwrap();
        let long = costs.seconds(&key, 1000, 240).unwrap();
        assert!((short - 1000.0 * (0.004 + 5e-5 * 60.0)).abs() < 1e-9);
        assert!((long - 1000.0 * (0.004 + 5e-5 * 240.0)).abs() < 1e-9);
        // A calibration without the split keeps its per-step figure whatever the section.
        let mut old = costs.clone();
        old.costs[0].bc_seconds_per_step_per_episode_step = None;
        assert_eq!(old.seconds(&key, 1000, 60), old.seconds(&key, 1000, 240));
    }

    #[test]
    fn the_schedule_puts_the_longest_cells_first() {
        assert_eq!(longest_first_makespan(vec![1.0, 1.0, 2.0], 2), 2.0);
        assert_eq!(longest_first_makespan(vec![3.0, 1.0, 1.0, 1.0], 2), 3.0);
        assert_eq!(longest_first_makespan(vec![], 4), 0.0);
        assert_eq!(longest_first_makespan(vec![1.0, 2.0], 1), 3.0);
    }

    #[test]
    fn a_fixed_policy_costs_the_same_whatever_its_parameters() {
        assert_eq!(
            CostKey::new("switching:800", "none", "execution"),
            CostKey::new("switching:1200", "none", "execution")
        );
    }
}
