//! The report of a results tree, with what only this library knows: the line's reference values
//! (schedule, recorded energy, minimum running time) for table4, and the DP optimum at each
//! controller's running time (`optimality-gap`), solved in the cell's own environment. The report
//! crate (`ssa-drl-report`) reads Parquet alone and computes neither; this module feeds it and, for
//! a tree swept over several values, writes one report per combination of values.
//!
//! It writes nothing but through the report crate and prints nothing (the CLI prints the
//! [`Reports`] it returns); it knows no runner and no pipeline file.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use ssa_drl_report::{
    OptimumAt, OptimumTarget, OptimumValue, Options, Results, SectionRef, Summary,
};

use super::cell::{CellState, STATE_FILE};
use super::error::PipelineError;
use crate::baselines::optimal::{solve, OptimalConfig, OptimalError, TimeLimit};
use crate::sim::env::EnvConfig;
use crate::sim::line::{Line, LineError};
use crate::sim::reference::schedule_check;

/// Why the DP optimum of one target is missing: the report shows it in the target's place.
#[derive(Debug, thiserror::Error)]
pub enum OptimumError {
    #[error(transparent)]
    Section(#[from] LineError),
    #[error("{}: missing", file.display())]
    CellMissing { file: PathBuf },
    #[error("{}: {problem}", file.display())]
    CellUnreadable { file: PathBuf, problem: String },
    #[error("{}: config: {problem}", file.display())]
    CellConfig { file: PathBuf, problem: String },
    #[error(transparent)]
    Solve(#[from] OptimalError),
}

/// One report written: its folders and what it wrote and skipped.
#[derive(Debug)]
pub struct Written {
    pub tables_dir: PathBuf,
    pub figures_dir: PathBuf,
    pub summary: Summary,
}

/// What [`report`] did: the `[grid.sweep]` keys with several values (empty: one report), and
/// each report in key order, then value order.
#[derive(Debug)]
pub struct Reports {
    pub swept: Vec<String>,
    pub written: Vec<Written>,
}

/// Writes the report of `results`. A tree swept over several values of a `[grid.sweep]` key gets
/// one report per combination of values, under `<tables>/<key>=<value>/` and
/// `<figures>/<key>=<value>/`, so no table pools configurations.
pub fn report(results: &Path, line: &Line, mut options: Options) -> Result<Reports, PipelineError> {
    options.references = references(line);
    let data = Results::load(results)?;
    let swept: Vec<(String, Vec<String>)> = data
        .sweeps()
        .into_iter()
        .filter(|(_, values)| values.len() > 1)
        .collect();
    if swept.is_empty() {
        return Ok(Reports {
            swept: Vec::new(),
            written: vec![report_one(&data, line, options)?],
        });
    }
    // An earlier unswept report of this tree would otherwise stay beside the per-value ones.
    ssa_drl_report::remove_previous(&options.tables_dir)?;
    ssa_drl_report::remove_previous(&options.figures_dir)?;
    let mut written = Vec::new();
    for combination in combinations(&swept) {
        let folder: PathBuf = combination
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        let mut one = options.clone();
        one.tables_dir = options.tables_dir.join(&folder);
        one.figures_dir = options.figures_dir.join(&folder);
        written.push(report_one(
            &Results::load_where(results, &combination)?,
            line,
            one,
        )?);
    }
    Ok(Reports {
        swept: swept.into_iter().map(|(k, _)| k).collect(),
        written,
    })
}

fn report_one(data: &Results, line: &Line, mut options: Options) -> Result<Written, PipelineError> {
    options.optima = optima(line, &ssa_drl_report::optimum_targets(data)?);
    let summary = ssa_drl_report::report_loaded(data, &options)?;
    Ok(Written {
        tables_dir: options.tables_dir,
        figures_dir: options.figures_dir,
        summary,
    })
}

/// Every combination of one value per key, in key order then value order.
fn combinations(swept: &[(String, Vec<String>)]) -> Vec<Vec<(String, String)>> {
    swept.iter().fold(vec![Vec::new()], |acc, (key, values)| {
        acc.iter()
            .flat_map(|prefix| {
                values.iter().map(move |v| {
                    let mut c = prefix.clone();
                    c.push((key.clone(), v.clone()));
                    c
                })
            })
            .collect()
    })
}

/// The reference values of every section of `line`.
pub fn references(line: &Line) -> Vec<SectionRef> {
    line.sections()
        .iter()
        .map(|s| SectionRef {
            section: s.id.clone(),
            scheduled_time_s: s.scheduled_time_s,
            recorded_traction_kwh: s.recorded.traction_kwh,
            min_running_time_s: Some(schedule_check(s, line.vehicle()).min_running_time_s),
        })
        .collect()
}

/// The DP optimum at every running time the report asks for ([`ssa_drl_report::optimum_targets`]),
/// in the environment of the cell it names, solved in parallel. A target the DP cannot meet (or
/// whose cell or section cannot be read) carries the reason instead.
pub fn optima(line: &Line, targets: &[OptimumTarget]) -> Vec<OptimumAt> {
    targets
        .par_iter()
        .map(|t| OptimumAt {
            section: t.section.clone(),
            time_limit_s: t.time_limit_s,
            result: optimum(line, t).map_err(|e| with_causes(&e)),
        })
        .collect()
}

fn optimum(line: &Line, t: &OptimumTarget) -> Result<OptimumValue, OptimumError> {
    let section = line.section(&t.section)?;
    let config = OptimalConfig {
        env: cell_env(&t.cell_dir)?,
        time: TimeLimit::Fixed(t.time_limit_s),
        ..OptimalConfig::default()
    };
    let s = solve(section, line.vehicle(), &config)?;
    Ok(OptimumValue {
        energy_net_kwh: s.energy_net_kwh(),
        running_time_s: s.running_time_s(),
    })
}

/// The environment settings in a cell's `_cell.toml` (its resolved config's `[env]`).
pub fn cell_env(dir: &Path) -> Result<EnvConfig, OptimumError> {
    #[derive(serde::Deserialize)]
    struct EnvOnly {
        #[serde(default)]
        env: EnvConfig,
    }
    let file = dir.join(STATE_FILE);
    let state = CellState::read(dir)
        .ok_or_else(|| OptimumError::CellMissing { file: file.clone() })?
        .map_err(|problem| OptimumError::CellUnreadable {
            file: file.clone(),
            problem,
        })?;
    let config: EnvOnly = toml::from_str(&state.config).map_err(|e| OptimumError::CellConfig {
        file,
        problem: e.to_string(),
    })?;
    Ok(config.env)
}

/// An error and each of its causes, `": "`-joined (as the CLI prints errors), so a reason in the
/// report names what failed underneath too.
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combinations_take_one_value_per_key() {
        let swept = vec![
            ("a".to_string(), vec!["1".to_string(), "2".to_string()]),
            ("b".to_string(), vec!["x".to_string()]),
        ];
        let pairs = |c: &[(String, String)]| -> Vec<String> {
            c.iter().map(|(k, v)| format!("{k}={v}")).collect()
        };
        let all: Vec<Vec<String>> = combinations(&swept).iter().map(|c| pairs(c)).collect();
        assert_eq!(all, vec![vec!["a=1", "b=x"], vec!["a=2", "b=x"]]);
    }

    #[test]
    fn a_missing_cell_is_named_in_the_optimums_place() {
        let dir = std::env::temp_dir().join("ssa-drl-no-such-cell");
        let e = cell_env(&dir).unwrap_err();
        assert_eq!(
            with_causes(&e),
            format!("{}: missing", dir.join(STATE_FILE).display())
        );
    }
}
