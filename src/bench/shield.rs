//! Topic `shield`: the post-posed shield's decisions (`eq:lambdafun`): one action's check, the
//! safe set `A'` over the action grid, and the replacement `lambda_S`.

use std::hint::black_box;

use super::{measure_ns, Measurement};
use crate::fixtures::action_stream;
use crate::shield::audit::shielded_states;
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Line;

/// Topic `shield`: one action's check, `A'` over the 21-level grid, and `lambda_S`, on the
/// states of shielded random runs.
pub(super) fn shield_topic() -> Vec<Measurement> {
    use crate::shield::{Shield, ShieldConfig};
    let line = Line::shipped();
    let mut out = Vec::new();
    for id in ["up-1", "up-3"] {
        let section = line.section(id).expect("shipped section");
        let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default())
            .expect("default config is valid");
        let shield = Shield::new(&env, &ShieldConfig::default()).expect("default shield");
        let states = shielded_states(&shield, 11);
        let actions = action_stream(13, 4096);
        let mut i = 0usize;
        out.push(measure_ns(
            &format!("shield check of one action ({id})"),
            2000,
            1000,
            || {
                let s = &states[i % states.len()];
                black_box(shield.is_safe(black_box(s), actions[i & 4095]));
                i += 1;
            },
        ));
        out.push(measure_ns(
            &format!("shield A' over 21 levels ({id})"),
            500,
            200,
            || {
                let s = &states[i % states.len()];
                black_box(shield.safe_actions(black_box(s)));
                i += 1;
            },
        ));
        out.push(measure_ns(
            &format!("shield lambda_S, random actions ({id})"),
            500,
            200,
            || {
                let s = &states[i % states.len()];
                black_box(shield.decide(black_box(s), actions[i & 4095]).ok());
                i += 1;
            },
        ));
    }
    out
}
