//! ssa-drl: safe deep reinforcement learning for autonomous urban-rail train control, after
//! "How to ensure a safe control strategy? Towards a SRL for urban transit autonomous operation"
//! (SSA-DRL: a post-posed LTL Shield, a safe-action Searching tree and an Additional actor around
//! a DRL agent).
//!
//! The data flow follows the paper's Fig. 2: [`line`] and [`vehicle`] describe the track and the
//! train, [`env`] turns them into the distance-stepped MDP with the [`reward`] of section III.D,
//! [`episode`] drives it. [`reference`] holds what needs no learning (minimum running time,
//! schedule feasibility), [`policy`] fixed driving policies, [`results`] and [`trajectory`] the
//! Parquet outputs, [`bench`] the user-facing benchmarks. See ARCHITECTURE.md for the map.

pub mod agents;
pub mod bench;
pub mod env;
pub mod episode;
pub mod imitation;
pub mod line;
pub mod nn;
pub mod optimal;
pub mod pipeline;
pub mod policy;
pub mod reference;
pub mod results;
pub mod reward;
pub mod search;
pub mod shield;
pub mod ssa;
pub mod toml_path;
pub mod training;
pub mod trajectory;
pub mod units;
pub mod vehicle;
