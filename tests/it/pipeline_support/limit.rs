//! A shielded cell's executed steps against the section's static limit, from the steps table's
//! columns and the line data only: no shield, no environment, not the table's `overspeed` flag.
//!
//! Within a step the environment holds the acceleration constant over the distance, so `v^2` is
//! linear in distance between the step's end points `(x_start, v_start^2)` and
//! `(x_end, v_end^2)`; where it holds the speed at the floor, the true `v^2 = max(linear,
//! floor^2)` is convex and below that chord. So on each piece of constant limit the highest
//! speed is at an end of the piece: the check reads both ends of every step and every speed-limit
//! breakpoint inside it, a breakpoint against the limits on both of its sides, and the stopping
//! point (limit 0) at the section's end.

use std::collections::BTreeMap;
use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, UInt32Type};
use arrow_array::RecordBatch;
use ssa_drl::sim::line::Section;

use super::read_batches;

/// Rounding allowance (m/s) of the chord interpolation: six orders below the shield's margin.
const ROUNDING_MPS: f64 = 1e-9;

/// What [`assert_steps_under_limit`] read.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct Coverage {
    pub episodes: usize,
    pub steps: usize,
    /// Speed-limit breakpoints inside a step (each checked on the chord).
    pub breakpoints: usize,
    /// The highest speed over limit ratio met.
    pub max_ratio: f64,
}

fn col<'a>(b: &'a RecordBatch, name: &str) -> &'a arrow_array::ArrayRef {
    b.column_by_name(name)
        .unwrap_or_else(|| panic!("steps table without `{name}`"))
}

fn f64s(b: &RecordBatch, name: &str) -> Vec<f64> {
    col(b, name).as_primitive::<Float64Type>().values().to_vec()
}

fn u32s(b: &RecordBatch, name: &str) -> Vec<u32> {
    col(b, name).as_primitive::<UInt32Type>().values().to_vec()
}

fn dict_strings(b: &RecordBatch, name: &str) -> Vec<String> {
    let dict = col(b, name).as_dictionary::<Int32Type>();
    let values = dict.values().as_string::<i32>();
    dict.keys()
        .values()
        .iter()
        .map(|&k| values.value(k as usize).to_string())
        .collect()
}

/// The limit (km/h) of the piece just before `x` and the one from `x` on.
fn limits_around(section: &Section, x: f64) -> (f64, f64) {
    let mut before = f64::NAN;
    let mut from = f64::NAN;
    for (p, v) in section.speed_limit_kmh.breakpoints() {
        if p < x {
            before = v;
        }
        if p <= x {
            from = v;
        }
    }
    (before, from)
}

/// One step `(x0, v0) -> (x1, v1)`: the largest speed minus limit (m/s) at its ends and its
/// interior breakpoints; the number of interior breakpoints.
pub fn step_excess(section: &Section, x0: f64, v0: f64, x1: f64, v1: f64) -> (f64, f64, usize) {
    let kmh = |v: f64| v / 3.6;
    let v_at = |x: f64| {
        if x1 <= x0 {
            v0.max(v1)
        } else {
            let t = (x - x0) / (x1 - x0);
            (v0 * v0 + t * (v1 * v1 - v0 * v0)).max(0.0).sqrt()
        }
    };
    let mut worst = f64::NEG_INFINITY;
    let mut ratio = 0.0f64;
    let mut inside = 0;
    let mut point = |v: f64, limit_kmh: f64| {
        worst = worst.max(v - kmh(limit_kmh));
        if limit_kmh > 0.0 {
            ratio = ratio.max(v / kmh(limit_kmh));
        }
    };
    point(v0, limits_around(section, x0).1);
    for (p, _) in section.speed_limit_kmh.breakpoints() {
        if p > x0 && p < x1 {
            let (a, b) = limits_around(section, p);
            point(v_at(p), a.min(b));
            inside += 1;
        }
    }
    let (a, b) = limits_around(section, x1);
    // At the end: the piece it ends in, and the next one if it ends on a breakpoint.
    point(
        v1,
        if section.speed_limit_kmh.breakpoints().any(|(p, _)| p == x1) {
            a.min(b)
        } else {
            b
        },
    );
    (worst, ratio, inside)
}

/// One step: (step, x_start, x_end, v_start, v_end).
type Row = (u32, f64, f64, f64, f64);

/// Every recorded episode of the cell at `cell` on `section`: contiguous steps from rest at 0 to
/// rest at (or short of) the stopping point, and every step under the static limit by the chord
/// check. Panics with the step on a breach; returns what it covered.
pub fn assert_steps_under_limit(cell: &Path, section: &Section) -> Coverage {
    let batches = read_batches(&cell.join("steps.parquet"));
    let mut episodes: BTreeMap<(String, u32), Vec<Row>> = BTreeMap::new();
    for b in &batches {
        let (phase, episode, step) = (
            dict_strings(b, "phase"),
            u32s(b, "episode"),
            u32s(b, "step"),
        );
        let (x0, x1) = (f64s(b, "x_start_m"), f64s(b, "x_end_m"));
        let (v0, v1) = (f64s(b, "v_start_mps"), f64s(b, "v_end_mps"));
        for r in 0..b.num_rows() {
            episodes
                .entry((phase[r].clone(), episode[r]))
                .or_default()
                .push((step[r], x0[r], x1[r], v0[r], v1[r]));
        }
    }
    let mut cov = Coverage {
        episodes: episodes.len(),
        ..Coverage::default()
    };
    let at = |key: &(String, u32), k: u32| {
        format!("{} {} episode {} step {k}", cell.display(), key.0, key.1)
    };
    for (key, mut rows) in episodes {
        rows.sort_by_key(|r| r.0);
        let first = rows[0];
        assert_eq!(
            (first.0, first.1, first.3),
            (0, 0.0, 0.0),
            "{}: not from rest at 0",
            at(&key, 0)
        );
        for w in rows.windows(2) {
            let (a, b) = (w[0], w[1]);
            assert_eq!(b.0, a.0 + 1, "{}: a gap in the steps", at(&key, b.0));
            assert_eq!(
                (b.1, b.3),
                (a.2, a.4),
                "{}: not where the last step ended",
                at(&key, b.0)
            );
        }
        let last = rows[rows.len() - 1];
        assert!(
            last.4 == 0.0 && last.2 <= section.length_m + 1e-6,
            "{}: ends at {} m moving at {} m/s",
            at(&key, last.0),
            last.2,
            last.4
        );
        for (k, x0, x1, v0, v1) in rows.iter().copied() {
            let (excess, ratio, inside) = step_excess(section, x0, v0, x1, v1);
            assert!(
                excess <= ROUNDING_MPS,
                "{}: {x0} m at {v0} m/s -> {x1} m at {v1} m/s exceeds the static limit by {excess} m/s",
                at(&key, k)
            );
            cov.steps += 1;
            cov.breakpoints += inside;
            cov.max_ratio = cov.max_ratio.max(ratio);
        }
    }
    cov
}
