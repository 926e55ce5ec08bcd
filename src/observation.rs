//! The agent's observation (`eq:stateset`): the paper's state (loc, vel, time) normalised to
//! order 1 by [`ObsNormalizer`]: `loc / section length`, `vel / highest static limit on the
//! section`, `time / scheduled running time`. It is the only place an [`EnvState`] becomes an
//! agent's input, so agents, networks and checkpoints stay independent of the line. It knows the
//! simulator's state and nothing of agents, the shield or training.

use crate::sim::env::{EnvState, TrainEnv};

/// The length of the agent's observation vector: (loc, vel, time).
pub const OBS_DIM: usize = 3;

/// Maps an [`EnvState`] to the agent's observation (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObsNormalizer {
    pub length_m: f64,
    pub max_limit_mps: f64,
    pub scheduled_time_s: f64,
}

impl ObsNormalizer {
    pub fn new(env: &TrainEnv) -> ObsNormalizer {
        let max_limit_mps = (0..env.n_steps())
            .map(|k| env.step_limit_mps(k))
            .fold(0.0, f64::max);
        ObsNormalizer {
            length_m: env.length_m(),
            max_limit_mps,
            scheduled_time_s: env.scheduled_time_s(),
        }
    }

    pub fn observe(&self, s: &EnvState) -> [f32; OBS_DIM] {
        let [loc, vel, time] = s.observation();
        [
            (loc / self.length_m) as f32,
            (vel / self.max_limit_mps) as f32,
            (time / self.scheduled_time_s) as f32,
        ]
    }
}
