//! Controllers that need no learning, the yardsticks of the paper's comparisons: [`fixed`]
//! driving policies (flat-out, traction/coast/brake switching, constant) and the [`optimal`]
//! control profile by dynamic programming (minimum net energy under a running-time limit).
//!
//! They see only the simulator (`crate::sim`): no shield, no agent, no files.

pub mod fixed;
pub mod optimal;
