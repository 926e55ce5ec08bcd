//! Deterministic scenarios shared by the shield's audit, the tests and the benchmarks: an action
//! stream that every run reproduces, and the searching tree's largest case on the real line.
//!
//! It sits just above the simulator and knows nothing of shields, agents or the tree's types:
//! a scenario is states and actions, and each user builds its own request from it.

use crate::sim::env::{EnvConfig, EnvState, TrainEnv};
use crate::sim::line::Line;

/// A deterministic stream of actions in [-1, 1] (SplitMix64), so every run times the same work.
pub fn action_stream(seed: u64, len: usize) -> Vec<f64> {
    let mut x = seed;
    (0..len)
        .map(|_| {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        })
        .collect()
}

/// The largest triggered search of the paper's settings over the real environment: 21
/// candidates, tree width 3 and depth 4 (= t_up - 1 with the paper's t_up = 5, the default
/// `SearchConfig`), on `up-4`.
#[derive(Debug, Clone)]
pub struct WorstCase {
    pub env: TrainEnv,
    /// Mid-section (step 16 of 54, about 590 m) at about 54 km/h under the 110 km/h limit: every
    /// action keeps the next five steps within the limit, so no branch is cut short.
    pub state: EnvState,
    /// 21 actions evenly spaced over [-1, 1].
    pub candidates: Vec<f64>,
    /// A step counter with `t % 5 == 0`: four levels below the roots.
    pub t: u64,
}

impl WorstCase {
    /// Builds the scenario on the shipped line.
    pub fn new() -> WorstCase {
        let line = Line::shipped();
        let section = line.section("up-4").expect("up-4 is shipped");
        let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default())
            .expect("the default environment is valid");
        // Traction up to 15 m/s, then coast, until step 16.
        let mut state = env.initial_state();
        while state.step < 16 {
            let a = if state.vel_mps < 15.0 { 1.0 } else { 0.0 };
            state = env.transition(&state, a).expect("valid action").next;
        }
        WorstCase {
            env,
            state,
            candidates: (0..=20).map(|i| f64::from(i) / 10.0 - 1.0).collect(),
            t: 0,
        }
    }
}

impl Default for WorstCase {
    fn default() -> Self {
        WorstCase::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_stream_is_deterministic_and_in_range() {
        let a = action_stream(1, 1000);
        assert_eq!(a, action_stream(1, 1000));
        assert!(a.iter().all(|x| (-1.0..1.0).contains(x)));
    }

    #[test]
    fn the_worst_case_starts_mid_section_below_the_limit() {
        let w = WorstCase::new();
        assert_eq!(w.state.step, 16);
        assert_eq!(w.candidates.len(), 21);
        assert!(w.state.vel_mps < w.env.step_limit_mps(16));
    }
}
