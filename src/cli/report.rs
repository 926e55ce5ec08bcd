//! `ssa-drl report <results dir>`: rebuilds the paper's tables and figures from a pipeline's
//! Parquet results alone (the `ssa-drl-report` crate); `run` calls it when a run ends. The line
//! file gives only the reference columns of table4 (scheduled time, recorded energy, minimum
//! running time), never results.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use ssa_drl::sim::line::Line;
use ssa_drl::sim::reference::schedule_check;
use ssa_drl_report::{Options, SectionRef};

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

/// Writes the report of `results` and prints what it wrote and skipped.
pub fn report(results: &Path, line: &Line, mut options: Options) -> anyhow::Result<()> {
    options.references = references(line);
    let summary = ssa_drl_report::report(results, &options)?;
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
