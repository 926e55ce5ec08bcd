//! Declarative pipelines: a pipeline file ([`spec`]) becomes a validated [`Plan`] of
//! content-addressed cells ([`cell`]); [`run`] fans them across a rayon pool, resumes what a
//! killed run left and skips what is done; each cell's [`runner`] produces rows that [`tables`]
//! writes as hive-partitioned Parquet with provenance metadata
//! (`results/<pipeline>/experiment=.../algo=.../variant=.../section=.../seed=.../`).

pub mod cell;
pub mod cost;
pub mod experiments;
pub mod hyper;
pub mod reproduce;
pub mod run;
pub mod runner;
pub mod saved_model;
pub mod spec;
pub mod tables;

use std::path::PathBuf;

pub use cell::{Cell, CellConfig, Decision, Rerun};
pub use run::{run_plan, Outcome, RunOptions, Shard};
pub use spec::Plan;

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
    #[error("{0}")]
    Run(String),
}
