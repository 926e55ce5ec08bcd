//! The simulator: the line and the train as the paper's distance-stepped MDP (section III.E),
//! the lowest layer of ssa-drl.
//!
//! [`line`] and [`vehicle`] parse and validate the track and the train, [`env`] turns a section
//! into the MDP with the [`reward`] of `table1`, [`episode`] drives it with any action source,
//! [`reference`] holds what needs no learning (minimum running time, schedule feasibility, the
//! braking envelope). [`units`] is the only place unit conversions live. [`toml_path`] names the
//! key of a TOML error, for the line parser here and the settings parsers above.
//!
//! Invariant: this crate knows nothing of learning, shields, pipelines or files it did not read;
//! its dependencies (serde, toml, thiserror) are all it can name.

pub mod env;
pub mod episode;
pub mod line;
pub mod reference;
pub mod reward;
pub mod toml_path;
pub mod units;
pub mod vehicle;
