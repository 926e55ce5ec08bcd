//! The integration tests, one binary (one link instead of one per file). Each module is one
//! behaviour of the tool; run one with `cargo test --test it <module>::`, e.g.
//! `cargo test --test it golden::`.

mod common;
mod pipeline_support;

mod agents_learn;
mod cli;
mod controller;
mod env_physics;
mod experiments;
mod fuzz_parsers;
mod golden;
mod gradcheck;
mod layers;
mod learned_guarantees;
mod line_validation;
mod low_speed;
mod paper_comparison;
mod pipeline_clients;
mod pipeline_run;
mod pipeline_spec;
mod publish;
mod reference_results;
mod report;
mod shield;
mod shield_configs;
mod shield_pipeline;
mod ssa_evidence;
mod tch_backend;
mod update_determinism;
