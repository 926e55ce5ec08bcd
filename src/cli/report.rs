//! `ssa-drl report <results dir>`: rebuilds the paper's tables and figures from a pipeline's
//! Parquet results alone (the `ssa-drl-report` crate); `run` calls it when a run ends. The line
//! file gives only the reference columns of table4 (scheduled time, recorded energy, minimum
//! running time), never results; the library's DP gives the optimum at each controller's running
//! time (`optimality-gap`), which the report crate cannot compute itself.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rayon::prelude::*;
use ssa_drl::baselines::optimal::{solve, OptimalConfig, TimeLimit};
use ssa_drl::pipeline::cell::CellState;
use ssa_drl::sim::env::EnvConfig;
use ssa_drl::sim::line::Line;
use ssa_drl::sim::reference::schedule_check;
use ssa_drl_report::{OptimumAt, OptimumTarget, OptimumValue, Options, Results, SectionRef};

#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// Results folder of a pipeline, e.g. results/quick.
    results: PathBuf,
    #[command(flatten)]
    line: super::LineArg,
    /// Figures folder (default: figures/<pipeline>/ for results/<pipeline>, else <results>/figures).
    #[arg(long, value_name = "DIR")]
    figures: Option<PathBuf>,
    /// Tables folder (default: <results>/tables).
    #[arg(long, value_name = "DIR")]
    tables: Option<PathBuf>,
}

pub fn run(args: ReportArgs) -> anyhow::Result<ExitCode> {
    let line = args.line.load()?;
    let mut options = Options::for_results(&args.results);
    if let Some(dir) = args.figures {
        options.figures_dir = dir;
    }
    if let Some(dir) = args.tables {
        options.tables_dir = dir;
    }
    report(&args.results, &line, options)?;
    Ok(ExitCode::SUCCESS)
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
            result: optimum(line, t).map_err(|e| format!("{e:#}")),
        })
        .collect()
}

fn optimum(line: &Line, t: &OptimumTarget) -> anyhow::Result<OptimumValue> {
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
fn cell_env(dir: &Path) -> anyhow::Result<EnvConfig> {
    #[derive(serde::Deserialize)]
    struct EnvOnly {
        #[serde(default)]
        env: EnvConfig,
    }
    let file = dir.join(ssa_drl::pipeline::cell::STATE_FILE);
    let state = CellState::read(dir)
        .ok_or_else(|| anyhow::anyhow!("{}: missing", file.display()))?
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let config: EnvOnly = toml::from_str(&state.config)
        .map_err(|e| anyhow::anyhow!("{}: config: {e}", file.display()))?;
    Ok(config.env)
}

/// Writes the report of `results` and prints what it wrote and skipped. A tree swept over several
/// values of a `[grid.sweep]` key gets one report per combination of values, under
/// `<tables>/<key>=<value>/` and `<figures>/<key>=<value>/`, so no table pools configurations.
pub fn report(results: &Path, line: &Line, mut options: Options) -> anyhow::Result<()> {
    options.references = references(line);
    let data = Results::load(results)?;
    let swept: Vec<(String, Vec<String>)> = data
        .sweeps()
        .into_iter()
        .filter(|(_, values)| values.len() > 1)
        .collect();
    if swept.is_empty() {
        return report_one(&data, line, options);
    }
    // An earlier unswept report of this tree would otherwise stay beside the per-value ones.
    ssa_drl_report::remove_previous(&options.tables_dir)?;
    ssa_drl_report::remove_previous(&options.figures_dir)?;
    let keys: Vec<&str> = swept.iter().map(|(k, _)| k.as_str()).collect();
    println!(
        "note: the results sweep {}: one report per combination of values",
        keys.join(", ")
    );
    for combination in combinations(&swept) {
        let folder: PathBuf = combination
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        let mut one = options.clone();
        one.tables_dir = options.tables_dir.join(&folder);
        one.figures_dir = options.figures_dir.join(&folder);
        report_one(&Results::load_where(results, &combination)?, line, one)?;
    }
    Ok(())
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

fn report_one(data: &Results, line: &Line, mut options: Options) -> anyhow::Result<()> {
    options.optima = optima(line, &ssa_drl_report::optimum_targets(data)?);
    let summary = ssa_drl_report::report_loaded(data, &options)?;
    for note in &summary.skipped {
        println!("note: {note}");
    }
    println!(
        "report: {} files -> {} and {}",
        summary.written.len(),
        options.tables_dir.display(),
        options.figures_dir.display()
    );
    Ok(())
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
}
