//! The pipeline's one error type: every rejection names the file, and where it can the key.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: {key}: {problem}")]
    Invalid {
        file: PathBuf,
        key: String,
        problem: String,
    },
    #[error("{file}: line: {source}")]
    Line {
        file: PathBuf,
        source: crate::sim::line::LineError,
    },
    #[error(transparent)]
    Results(#[from] crate::results::ResultsError),
    /// The report crate's own rejection (it names the file).
    #[error(transparent)]
    Report(#[from] ssa_drl_report::ReportError),
    #[error("{0}")]
    Run(String),
}
