//! `fig:time_distribution`: heatmaps of the get-action and state-transition times per section
//! (per-step `get_action_s`, `transition_s` of the basic experiment's execution steps).

use super::render::Panel;
use super::{execution_steps, grid, labelled_variants, Figure};
use crate::load::{f64s, filter_eq};
use crate::tables::sections;
use crate::{ReportError, Results};

/// Time bins of `fig:time_distribution` (s): log-spaced up to the 200 ms control cycle.
pub const TIME_BINS_S: [f64; 7] = [1e-6, 1e-5, 1e-4, 1e-3, 5e-3, 2e-2, 2e-1];
pub const TIME_BIN_LABELS: [&str; 8] = [
    "< 1 µs",
    "1-10 µs",
    "10-100 µs",
    "0.1-1 ms",
    "1-5 ms",
    "5-20 ms",
    "20-200 ms",
    "≥ 200 ms",
];

/// Percentage of `times` in each bin of [`TIME_BINS_S`].
pub fn time_histogram(times: &[f64]) -> Vec<f64> {
    let mut counts = vec![0usize; TIME_BIN_LABELS.len()];
    let finite: Vec<f64> = times.iter().copied().filter(|t| t.is_finite()).collect();
    for t in &finite {
        counts[TIME_BINS_S.iter().filter(|&&b| *t >= b).count()] += 1;
    }
    let n = finite.len().max(1) as f64;
    counts.into_iter().map(|c| c as f64 * 100.0 / n).collect()
}

/// `fig:time_distribution`: per algorithm variant, the distribution of get-action and
/// state-transition times per section (execution steps), as a heatmap of percentages.
pub fn time_distribution(data: &Results) -> Result<Figure, ReportError> {
    let exec = match execution_steps(data, "basic")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    let cols = ["get_action_s", "transition_s"];
    if cols.iter().any(|c| !exec.schema().contains(c)) {
        return Ok(Err(
            "the steps have no per-step get_action_s / transition_s columns".into(),
        ));
    }
    let mut panels = Vec::new();
    for (lab, algo, variant) in labelled_variants(&exec) {
        let rows = filter_eq(&exec, &[("algo", &algo), ("variant", &variant)])?;
        let sections = sections(&rows);
        for (column, what) in cols.iter().zip(["get action", "state transition"]) {
            let mut percent = Vec::new();
            for s in &sections {
                let cell = filter_eq(&rows, &[("section", s)])?;
                percent.push(time_histogram(&f64s(&cell, column).unwrap_or_default()));
            }
            if percent.iter().flatten().all(|p| *p == 0.0) {
                continue;
            }
            panels.push(Panel::Heat {
                title: format!("{lab}: {what} time (% of steps)"),
                x_label: "Section".into(),
                y_label: "Calculation time".into(),
                x_categories: sections.clone(),
                y_bins: TIME_BIN_LABELS.iter().map(|s| s.to_string()).collect(),
                percent,
            });
        }
    }
    Ok(grid(
        panels,
        2,
        "no recorded calculation times in the basic experiment's steps",
    ))
}
