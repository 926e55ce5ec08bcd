//! Topic `optimal`: one solve of the optimal-control DP (its transition table and the
//! Lagrange-multiplier bisection) per section and rule set.

use std::hint::black_box;

use super::{measure_ns, Measurement};
use crate::sim::line::Line;

/// Topic `optimal`: one DP solve (transition table + bisection) of a section at its scheduled
/// time, per rule set, in milliseconds.
pub(super) fn optimal_topic() -> Vec<Measurement> {
    use crate::baselines::optimal::{solve, OptimalConfig, Rules};
    let line = Line::shipped();
    let mut out = Vec::new();
    for id in ["down-4", "up-3"] {
        let section = line.section(id).expect("shipped section");
        for rules in Rules::ALL {
            let config = OptimalConfig {
                rules,
                ..OptimalConfig::default()
            };
            let mut m = measure_ns(
                &format!("optimal solve ({id}, {}, scheduled time)", rules.as_str()),
                5,
                1,
                || {
                    black_box(solve(section, line.vehicle(), &config).expect("solvable"));
                },
            );
            m.unit = "ms";
            m.median /= 1e6;
            m.p99 /= 1e6;
            out.push(m);
        }
    }
    out
}
