//! ssa-drl: safe deep reinforcement learning for autonomous urban-rail train control, after
//! "How to ensure a safe control strategy? Towards a SRL for urban transit autonomous operation"
//! (SSA-DRL: a post-posed LTL Shield, a safe-action Searching tree and an Additional actor around
//! a DRL agent).
//!
//! The modules follow the paper's framework figure (`fig:framework`), lowest layer first. The two
//! lowest layers are crates of the workspace, re-exported here, so the compiler keeps them apart:
//! - [`sim`] (`ssa-drl-sim`): the line, the train and the distance-stepped MDP (section III.E),
//!   with [`toml_path`] (which key a TOML error is about, for the line and settings parsers);
//! - [`nn`] (`ssa-drl-nn`): the networks and their SIMD kernels (knows nothing of trains or RL).
//!
//! The modules of this crate import only the crates above and the modules before them in this list
//! (`tests/it/layers.rs` checks it):
//! - [`settings`]: a settings problem named by its dotted key, and the checks of written values;
//! - [`fixtures`]: deterministic action streams and the searching tree's largest case, shared
//!   by audits, tests and benchmarks;
//! - [`observation`]: the agent's observation of the state (`eq:stateset`), the one place an
//!   environment state becomes an agent's input;
//! - [`shield`]: the post-posed LTL shield (section III.A);
//! - [`baselines`]: fixed policies and the optimal-control DP;
//! - [`agents`]: DDPG and SAC (sections II.C and III.C, `table2`);
//! - [`ssa`]: Algorithm 2, with the searching tree (Algorithm 1) and the additional actor;
//! - [`controller`]: one trained cell's policy, shield and tree as a deployable runtime;
//! - [`results`]: the Parquet tables and the only writer of result files;
//! - [`pipeline`]: declarative experiments fanned across rayon workers;
//! - [`bench`]: the user-facing benchmarks.
//!
//! See ARCHITECTURE.md for the map and the invariants.

pub use ssa_drl_nn as nn;
pub use ssa_drl_sim as sim;
pub use ssa_drl_sim::toml_path;

pub mod settings;

pub mod fixtures;

pub mod observation;

pub mod shield;

pub mod agents;
pub mod baselines;

pub mod ssa;

pub mod controller;

#[cfg(feature = "pipeline")]
pub mod results;

#[cfg(feature = "pipeline")]
pub mod pipeline;

#[cfg(feature = "pipeline")]
pub mod bench;
