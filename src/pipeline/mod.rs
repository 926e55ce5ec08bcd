//! Declarative pipelines: a pipeline file ([`spec`]) becomes a validated [`Plan`] of
//! content-addressed cells ([`cell`]); [`run`] fans them across a rayon pool, resumes what a
//! killed run left and skips what is done; each cell's runner ([`runners`]) produces rows that
//! [`tables`] writes as hive-partitioned Parquet with provenance metadata
//! (`results/<pipeline>/experiment=.../algo=.../variant=.../section=.../seed=.../`).
//!
//! The sub-modules form layers, lowest first; each imports only the ones before it
//! (`tests/it/layers.rs` checks it): [`error`], [`vocabulary`] (experiment kind, algorithm,
//! variant, experiment parameters), [`sections`] (the hyperparameter sections), [`sweep`]
//! (`[grid.sweep]`), [`experiments`] (the kinds' own keys), [`cell`], [`spec`] (the parser),
//! [`cost`] (what a plan still has to run, projected), [`reproduce`] (the paper's section IV as
//! profiles of pipeline files), [`saved_model`] (a learned cell's trained model), [`runners`] (one per kind, one dispatch), [`tables`], [`publish`] (a slim copy of a
//! results tree to commit), [`run`], [`report`] (the report crate fed with the line's references
//! and the DP optima, one report per swept value).
//!
//! Naming: `*Settings` is what a user writes (serde, every key optional, the paper's defaults);
//! `*Config` is the validated value a component is built from.

pub mod error;
pub mod vocabulary;

pub mod sections;
pub mod sweep;

pub mod experiments;

pub mod cell;
pub mod spec;

pub mod cost;
pub mod reproduce;
pub mod saved_model;

pub mod runners;

pub mod tables;

pub mod publish;

pub mod export;

pub mod run;

pub mod report;

pub use cell::{Cell, CellConfig, CellDecision, Rerun};
pub use error::PipelineError;
pub use run::{run_plan, Outcome, RunOptions, Shard};
pub use spec::Plan;
