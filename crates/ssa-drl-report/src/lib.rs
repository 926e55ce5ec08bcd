//! The paper's tables and figures, rebuilt from a pipeline's Parquet results alone (no
//! recomputation): polars reads the hive-partitioned tree, plotters draws PNG and SVG with a font
//! embedded in the binary, so a report renders the same on any server.
//!
//! This crate deliberately knows nothing about the simulator: its only input is the results
//! tree documented in the main crate's `results/README.md` (plus optional per-section reference
//! values a caller may pass, e.g. the scheduled time), so editing the simulator never recompiles
//! polars code. Every table and figure is a function of the loaded [`Results`]; kinds of
//! experiment absent from the results are skipped with a one-line note, not an error.
//!
//! The paper's published numbers ([`paper`], a data file compiled in) stand beside ours in the
//! `paper-vs-ours` tables ([`compare`]), each claim with a verdict from our results.

pub mod compare;
pub mod figures;
pub mod inspect;
mod load;
pub mod paper;
pub mod stats;
pub mod table;
pub mod tables;
mod trace;

use std::path::{Path, PathBuf};

pub use compare::{optimum_targets, OptimumAt, OptimumTarget, OptimumValue};
pub use load::{CellRow, Results};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{file}: {action}: {source}")]
    Io {
        file: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    #[error("{file}: reading Parquet: {source}")]
    Parquet {
        file: PathBuf,
        source: polars::error::PolarsError,
    },
    #[error("{what}: {source}")]
    Polars {
        what: String,
        source: polars::error::PolarsError,
    },
    #[error("{file}: drawing: {message}")]
    Draw { file: PathBuf, message: String },
    #[error("{dir}: no results here (no `_cell.toml` or Parquet file under it)")]
    Empty { dir: PathBuf },
}

/// Values of a section that are not results (they come from the line file): shown as reference
/// columns of `table4` when the caller provides them.
#[derive(Debug, Clone, PartialEq)]
pub struct SectionRef {
    pub section: String,
    /// Published scheduled running time (s).
    pub scheduled_time_s: f64,
    /// Traction energy of the real recorded run (kWh), where published.
    pub recorded_traction_kwh: Option<f64>,
    /// Minimum running time of the physics (s): full traction, limit, latest braking.
    pub min_running_time_s: Option<f64>,
}

/// Where a report goes and what it may add to the results.
#[derive(Debug, Clone)]
pub struct Options {
    /// Markdown, LaTeX and CSV tables (usually `results/<pipeline>/tables/`).
    pub tables_dir: PathBuf,
    /// PNG and SVG figures (usually `figures/<pipeline>/`).
    pub figures_dir: PathBuf,
    pub references: Vec<SectionRef>,
    /// DP optima at the controllers' running times ([`optimum_targets`] says which), computed
    /// by the caller: the `optimality-gap` table and table4's gap column need them.
    pub optima: Vec<OptimumAt>,
}

impl Options {
    /// The default layout for a results folder: tables in its `tables/`; figures in
    /// `figures/<pipeline>/` beside the `results/` folder for the usual `results/<pipeline>`,
    /// else in the results folder's own `figures/` (so a report never writes outside a custom
    /// `--results DIR` except there).
    pub fn for_results(results: &Path) -> Options {
        let name = results
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "results".into());
        let parent = results.parent();
        let figures_dir = match parent {
            Some(p) if p.file_name().is_some_and(|n| n == "results") => p
                .parent()
                .unwrap_or(Path::new("."))
                .join("figures")
                .join(&name),
            _ => results.join("figures"),
        };
        Options {
            tables_dir: results.join("tables"),
            figures_dir,
            references: Vec::new(),
            optima: Vec::new(),
        }
    }
}

/// What a report wrote, and what it skipped (one line each, with the reason).
#[derive(Debug, Default)]
pub struct Summary {
    pub written: Vec<PathBuf>,
    pub skipped: Vec<String>,
}

/// One artefact's outcome: the files it wrote, or why it was skipped.
pub enum Outcome {
    Written(Vec<PathBuf>),
    Skipped(String),
}

/// Loads `results` and writes every table and figure the data allows.
pub fn report(results: &Path, options: &Options) -> Result<Summary, ReportError> {
    report_loaded(&Results::load(results)?, options)
}

/// The list of files a report wrote into a folder, so the next report there can remove those it
/// no longer writes (a figure now skipped, the unswept report of a run that is now swept).
pub const MANIFEST: &str = "_report.txt";

/// Removes the files an earlier report listed in `dir`'s [`MANIFEST`], and the manifest.
pub fn remove_previous(dir: &Path) -> Result<(), ReportError> {
    let manifest = dir.join(MANIFEST);
    let Ok(text) = std::fs::read_to_string(&manifest) else {
        return Ok(());
    };
    for name in text.lines().filter(|l| !l.is_empty() && !l.contains("..")) {
        remove_file_if_present(&dir.join(name))?;
    }
    remove_file_if_present(&manifest)
}

fn remove_file_if_present(path: &Path) -> Result<(), ReportError> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(ReportError::Io {
            file: path.to_path_buf(),
            action: "removing a file of an earlier report",
            source: e,
        }),
        _ => Ok(()),
    }
}

/// Writes each folder's [`MANIFEST`]: the names of the files of `written` directly in it.
fn write_manifests(dirs: &[&Path], written: &[PathBuf]) -> Result<(), ReportError> {
    let mut seen = Vec::new();
    for &dir in dirs {
        if seen.contains(&dir) {
            continue;
        }
        seen.push(dir);
        let mut names: Vec<String> = written
            .iter()
            .filter(|f| f.parent() == Some(dir))
            .filter_map(|f| f.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        names.sort();
        if names.is_empty() {
            // Nothing written there (every artefact of that folder skipped): nothing to list.
            continue;
        }
        let manifest = dir.join(MANIFEST);
        std::fs::write(&manifest, names.join("\n") + "\n").map_err(|source| ReportError::Io {
            file: manifest.clone(),
            action: "writing the report's file list",
            source,
        })?;
    }
    Ok(())
}

/// [`report`] of results already loaded (a caller that first asked for [`optimum_targets`]).
pub fn report_loaded(data: &Results, options: &Options) -> Result<Summary, ReportError> {
    table::remove_leftovers(&options.tables_dir)?;
    table::remove_leftovers(&options.figures_dir)?;
    remove_previous(&options.tables_dir)?;
    remove_previous(&options.figures_dir)?;
    let mut summary = Summary::default();
    let mut record = |name: &str, outcome: Outcome| match outcome {
        Outcome::Written(files) => summary.written.extend(files),
        Outcome::Skipped(why) => summary.skipped.push(format!("{name}: skipped: {why}")),
    };
    for (name, outcome) in tables::write_all(data, options)? {
        record(name, outcome);
    }
    for (name, outcome) in compare::write_all(data, options)? {
        record(name, outcome);
    }
    for (name, outcome) in figures::draw_all(data, &options.figures_dir)? {
        record(name, outcome);
    }
    write_manifests(
        &[&options.tables_dir, &options.figures_dir],
        &summary.written,
    )?;
    Ok(summary)
}
