//! The simulator: the line and the train as the paper's distance-stepped MDP (section III.E).
//!
//! [`line`] and [`vehicle`] parse and validate the track and the train, [`env`] turns a section
//! into the MDP with the [`reward`] of `table1`, [`episode`] drives it with any action source,
//! [`reference`] holds what needs no learning (minimum running time, schedule feasibility, the
//! braking envelope). [`units`] is the only place unit conversions live.
//!
//! Invariant: this layer knows nothing of learning, shields, pipelines or files it did not read:
//! nothing under `sim/` imports another module of the crate (`tests/layers.rs` checks it).

pub mod env;
pub mod episode;
pub mod line;
pub mod reference;
pub mod reward;
pub mod units;
pub mod vehicle;
