//! `ssa-drl bench <topic>`: user-facing micro-benchmarks that print one line per measurement with
//! the median and p99 and their unit, so users can measure their own hardware. Timings are
//! distributions over many batches, never a pass/fail. Each later subsystem adds a topic.
//!
//! Here: the measurement, its timing and the topics; one file per topic family (`env`, `shield`,
//! `optimal`, `nn` with the FMA peak probe in `peak`, `action`, `controller`).

use std::time::Instant;

mod action;
mod controller;
mod env;
mod nn;
mod optimal;
mod peak;
mod shield;

pub use nn::{ddpg_update_flops, filled_agent, sac_update_flops, thread_cpu_ns};
pub use peak::{fma_peak, fma_peak_gflops, FmaPeak};

/// A timing distribution of one operation.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub name: String,
    pub unit: &'static str,
    pub median: f64,
    pub p99: f64,
    pub batches: usize,
    pub calls_per_batch: usize,
    /// Printed after the p99 (derived figures such as GFLOP/s); empty for most measurements.
    pub note: String,
}

impl std::fmt::Display for Measurement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} median {:.1} {} p99 {:.1} {}{} ({} batches x {} calls)",
            self.name,
            self.median,
            self.unit,
            self.p99,
            self.unit,
            self.note,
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
        note: String::new(),
    }
}

/// Nearest-rank quantile of sorted values.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// What `ssa-drl bench` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Topic {
    /// One environment step (random actions).
    Env,
    /// One shield check, `A'` over 21 levels, `lambda_S`.
    Shield,
    /// One optimal-control DP solve.
    Optimal,
    /// One DDPG / SAC update, the batch-1 actor forward.
    Nn,
    /// Get-action latency: actor, + shield, + the largest searching tree.
    Action,
    /// An exported controller's decision time over whole episodes, with and without the tree,
    /// and how often the deadline fell back.
    Controller,
}

/// Runs one topic and returns its measurements.
pub fn run_topic(topic: Topic) -> Vec<Measurement> {
    match topic {
        Topic::Env => env::env_topic(),
        Topic::Optimal => optimal::optimal_topic(),
        Topic::Nn => nn::nn_topic(),
        Topic::Shield => shield::shield_topic(),
        Topic::Action => action::action_topic(),
        Topic::Controller => controller::controller_topic(),
    }
}

/// `", X GFLOP/s (Y % of the measured P GFLOP/s FMA peak)"` for `flops` done in `ns`.
pub(super) fn rate(flops: f64, ns: f64, peak: Option<f64>) -> String {
    let gflops = flops / ns;
    let of_peak = peak.map_or(String::new(), |p| {
        format!(
            " ({:.1} % of the measured {p:.1} GFLOP/s FMA peak)",
            100.0 * gflops / p
        )
    });
    format!(", {gflops:.1} GFLOP/s{of_peak}")
}

/// A measurement in nanoseconds re-expressed in microseconds.
pub(super) fn in_us(m: Measurement) -> Measurement {
    Measurement {
        unit: "us",
        median: m.median / 1e3,
        p99: m.p99 / 1e3,
        ..m
    }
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
}
