//! Topic `env`: the cost of one environment step, the unit every episode is made of.

use std::hint::black_box;

use super::{measure_ns, Measurement};
use crate::fixtures::action_stream;
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Line;

/// Topic `env`: one environment step (random actions, episodes restarted as they end).
pub(super) fn env_topic() -> Vec<Measurement> {
    let line = Line::shipped();
    ["up-1", "up-3"]
        .iter()
        .map(|id| {
            let section = line.section(id).expect("shipped section");
            let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default())
                .expect("default config is valid");
            let actions = action_stream(7, 4096);
            let mut state = env.initial_state();
            let mut i = 0;
            measure_ns(
                &format!("env step ({id}, random actions)"),
                2000,
                1000,
                || {
                    let step = env
                        .transition(black_box(&state), actions[i & 4095])
                        .expect("valid action");
                    i += 1;
                    state = if step.next.done {
                        env.initial_state()
                    } else {
                        step.next
                    };
                    black_box(&step);
                },
            )
        })
        .collect()
}
