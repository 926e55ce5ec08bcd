//! `ssa-drl report <results dir>`: rebuilds the paper's tables and figures from a pipeline's
//! Parquet results (`ssa_drl::pipeline::report`, which adds the line's reference values and the
//! DP optima to the `ssa-drl-report` crate's report); `run` and `reproduce-all` call it when a
//! run ends. This file parses the arguments and prints what was written.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use ssa_drl::sim::line::Line;
use ssa_drl_report::Options;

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

/// Writes the report of `results` ([`ssa_drl::pipeline::report`]) and prints what it wrote and
/// skipped.
pub fn report(results: &Path, line: &Line, options: Options) -> anyhow::Result<()> {
    let reports = ssa_drl::pipeline::report::report(results, line, options)?;
    if !reports.swept.is_empty() {
        println!(
            "note: the results sweep {}: one report per combination of values",
            reports.swept.join(", ")
        );
    }
    for one in &reports.written {
        for note in &one.summary.skipped {
            println!("note: {note}");
        }
        println!(
            "report: {} files -> {} and {}",
            one.summary.written.len(),
            one.tables_dir.display(),
            one.figures_dir.display()
        );
    }
    Ok(())
}
