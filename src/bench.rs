//! `ssa-drl bench <topic>`: user-facing micro-benchmarks that print one line per measurement with
//! the median and p99 and their unit, so users can measure their own hardware. Timings are
//! distributions over many batches, never a pass/fail. Each later subsystem adds a topic.

use std::hint::black_box;
use std::time::Instant;

use crate::env::{EnvConfig, TrainEnv};
use crate::line::Line;

/// A timing distribution of one operation.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub name: String,
    pub unit: &'static str,
    pub median: f64,
    pub p99: f64,
    pub batches: usize,
    pub calls_per_batch: usize,
}

impl std::fmt::Display for Measurement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} median {:.1} {} p99 {:.1} {} ({} batches x {} calls)",
            self.name,
            self.median,
            self.unit,
            self.p99,
            self.unit,
            self.batches,
            self.calls_per_batch
        )
    }
}

/// Times `batches` batches of `calls_per_batch` calls of `op` and reports the per-call time in
/// nanoseconds (median and p99 over batches). Batching keeps the clock's own cost out of
/// nanosecond-scale operations.
pub fn measure_ns(
    name: &str,
    batches: usize,
    calls_per_batch: usize,
    mut op: impl FnMut(),
) -> Measurement {
    for _ in 0..calls_per_batch.min(10_000) {
        op(); // warm caches and branch predictors
    }
    let mut per_call: Vec<f64> = (0..batches)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..calls_per_batch {
                op();
            }
            start.elapsed().as_nanos() as f64 / calls_per_batch as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    Measurement {
        name: name.to_string(),
        unit: "ns",
        median: quantile(&per_call, 0.5),
        p99: quantile(&per_call, 0.99),
        batches,
        calls_per_batch,
    }
}

/// Nearest-rank quantile of sorted values.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// The benchmark topics.
pub const TOPICS: &[&str] = &["env", "shield"];

/// Runs one topic and returns its measurements, or `None` for an unknown topic.
pub fn run_topic(topic: &str) -> Option<Vec<Measurement>> {
    match topic {
        "env" => Some(env_topic()),
        "shield" => Some(shield_topic()),
        _ => None,
    }
}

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

/// Topic `env`: one environment step (random actions, episodes restarted as they end).
fn env_topic() -> Vec<Measurement> {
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

/// States a shielded run with random actions visits on `section` (the shield's working set).
pub fn shielded_states(
    shield: &crate::shield::Shield,
    seed: u64,
) -> Vec<crate::shield::ShieldState> {
    let n = shield.env().n_steps() as usize;
    let actions = action_stream(seed, n);
    let mut s = shield.initial_state();
    let mut states = Vec::with_capacity(n);
    for &a in &actions {
        if s.env.done {
            break;
        }
        states.push(s);
        s = shield
            .decide(&s, a)
            .expect("the default shield is never stuck inside W")
            .checked
            .next;
    }
    states
}

/// Topic `shield`: one action's check, `A'` over the 21-level grid, and `lambda_S`, on the
/// states of shielded random runs.
fn shield_topic() -> Vec<Measurement> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_use_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&[3.0], 0.99), 3.0);
    }

    #[test]
    fn action_stream_is_deterministic_and_in_range() {
        let a = action_stream(1, 1000);
        assert_eq!(a, action_stream(1, 1000));
        assert!(a.iter().all(|x| (-1.0..1.0).contains(x)));
    }
}
