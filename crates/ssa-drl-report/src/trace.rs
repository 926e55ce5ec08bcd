//! One episode's speed trace, read from the steps table: what the figures draw
//! (`fig:speedprofile`, `fig:robustnessv`, `fig:Adexp`) and what the `paper-vs-ours` robustness
//! and additional-learner tables correlate. One type for both, so a figure and the table beside
//! it read the same sequences.

use std::collections::BTreeMap;

use polars::prelude::DataFrame;

use crate::load::{f64s, strs};

/// The sequences of a trace that `fig:robustnessv` compares, by name ([`SpeedTrace::quantity`]).
pub const QUANTITIES: [&str; 3] = ["speed", "action", "acceleration"];

/// One episode's steps in step order.
#[derive(Debug, Clone, Default)]
pub struct SpeedTrace {
    /// Position (m): the first step's start, then every step's end.
    pub x_m: Vec<f64>,
    /// Speed (km/h) at the positions of `x_m`.
    pub v_kmh: Vec<f64>,
    /// The executed action of every step (-1 brake … 1 traction).
    pub action: Vec<f64>,
    /// The acceleration of every step (m/s²).
    pub accel: Vec<f64>,
    /// (start, end, static limit km/h) of every step with a positive limit.
    pub limit: Vec<(f64, f64, f64)>,
    /// The shield's supervision speed (km/h) at every step's end, where the steps record one.
    pub supervision: Option<Vec<f64>>,
}

impl SpeedTrace {
    /// The trace of all of `df`'s rows (one episode's steps); None for no rows.
    pub fn of_steps(df: &DataFrame) -> Option<SpeedTrace> {
        StepColumns::of(df).trace((0..df.height()).collect())
    }

    /// A sequence by its name in [`QUANTITIES`]: the speed at every position, or the action or
    /// the acceleration of every step.
    pub fn quantity(&self, name: &str) -> &[f64] {
        match name {
            "speed" => &self.v_kmh,
            "action" => &self.action,
            _ => &self.accel,
        }
    }

    /// [`Self::quantity`] against position (a step's value at its start).
    pub fn against_position(&self, name: &str) -> Vec<(f64, f64)> {
        let values = self.quantity(name).iter().copied();
        self.x_m.iter().copied().zip(values).collect()
    }
}

/// Every episode of `df` keyed by the values of `keys`, then seed and episode.
pub fn per_episode(df: &DataFrame, keys: &[&str]) -> BTreeMap<Vec<String>, SpeedTrace> {
    let all: Vec<&str> = keys.iter().copied().chain(["seed", "episode"]).collect();
    if df.height() == 0 || all.iter().any(|k| !df.schema().contains(k)) {
        return BTreeMap::new();
    }
    let key_columns: Vec<Vec<String>> = all
        .iter()
        .map(|k| strs(df, k).unwrap_or_default())
        .collect();
    let mut rows: BTreeMap<Vec<String>, Vec<usize>> = BTreeMap::new();
    for i in 0..df.height() {
        rows.entry(key_columns.iter().map(|c| c[i].clone()).collect())
            .or_default()
            .push(i);
    }
    let columns = StepColumns::of(df);
    rows.into_iter()
        .filter_map(|(k, idx)| Some((k, columns.trace(idx)?)))
        .collect()
}

/// Of [`per_episode`]'s traces, the lowest episode's per remaining key (keys, seed): a
/// deterministic policy's execution episodes are copies.
pub fn first_episodes(
    all: &BTreeMap<Vec<String>, SpeedTrace>,
) -> BTreeMap<Vec<String>, &SpeedTrace> {
    let mut out: BTreeMap<Vec<String>, (f64, &SpeedTrace)> = BTreeMap::new();
    for (k, t) in all {
        let (head, ep) = k.split_at(k.len() - 1);
        let ep: f64 = ep[0].parse().unwrap_or(f64::INFINITY);
        let e = out.entry(head.to_vec()).or_insert((ep, t));
        if ep < e.0 {
            *e = (ep, t);
        }
    }
    out.into_iter().map(|(k, (_, t))| (k, t)).collect()
}

/// The step columns a trace reads, extracted once per frame (an absent one is empty, read as
/// NaN).
struct StepColumns {
    step: Vec<f64>,
    x_start_m: Vec<f64>,
    x_end_m: Vec<f64>,
    v_start_mps: Vec<f64>,
    v_end_kmh: Vec<f64>,
    action: Vec<f64>,
    accel_mps2: Vec<f64>,
    limit_kmh: Vec<f64>,
    supervision_kmh: Option<Vec<f64>>,
}

impl StepColumns {
    fn of(df: &DataFrame) -> StepColumns {
        let col = |n: &str| f64s(df, n).unwrap_or_default();
        StepColumns {
            step: col("step"),
            x_start_m: col("x_start_m"),
            x_end_m: col("x_end_m"),
            v_start_mps: col("v_start_mps"),
            v_end_kmh: col("v_end_kmh"),
            action: col("action"),
            accel_mps2: col("accel_mps2"),
            limit_kmh: col("limit_kmh"),
            supervision_kmh: f64s(df, "supervision_kmh"),
        }
    }

    /// The trace of the steps at `rows` (any order: sorted by step here); None for no rows.
    fn trace(&self, mut rows: Vec<usize>) -> Option<SpeedTrace> {
        let at = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(f64::NAN);
        rows.sort_by(|&a, &b| at(&self.step, a).total_cmp(&at(&self.step, b)));
        let first = *rows.first()?;
        let pick = |v: &[f64]| -> Vec<f64> { rows.iter().map(|&i| at(v, i)).collect() };
        let (xs, xe) = (pick(&self.x_start_m), pick(&self.x_end_m));
        let mut x_m = vec![at(&self.x_start_m, first)];
        x_m.extend(&xe);
        let mut v_kmh = vec![at(&self.v_start_mps, first) * 3.6];
        v_kmh.extend(pick(&self.v_end_kmh));
        let limit = xs
            .iter()
            .zip(&xe)
            .zip(pick(&self.limit_kmh))
            .map(|((a, b), l)| (*a, *b, l))
            .filter(|(_, _, l)| *l > 0.0)
            .collect();
        let supervision = self
            .supervision_kmh
            .as_ref()
            .map(|s| pick(s))
            .filter(|s| s.iter().any(|v| v.is_finite()));
        Some(SpeedTrace {
            x_m,
            v_kmh,
            action: pick(&self.action),
            accel: pick(&self.accel_mps2),
            limit,
            supervision,
        })
    }
}
