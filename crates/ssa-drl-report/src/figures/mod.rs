//! The paper's figures, one file per figure, each drawn as PNG and SVG under the figures folder
//! by [`render`] (plotters, DejaVu Sans embedded):
//!
//! - [`speed_profiles`] (`fig:speedprofile`): speed against the static limit (and the shield's
//!   supervision curve where the steps carry `supervision_kmh`);
//! - [`reward_curves`] (`fig:uprewardcurve`): training returns, moving average of window 8, mean
//!   ± std band over seeds;
//! - [`learning_curves`] (not in the paper): training return, running time, net energy and
//!   protect times as means of blocks of episodes (50 at the paper's budget), mean ± std band over
//!   seeds (what a run that does not converge shows first);
//! - [`protect_counts_box`], [`protect_counts`] (`fig:protectcountsbox`, `fig:protectcounts`):
//!   box plots and bars of the shield's interventions per episode, training and execution;
//! - [`time_distribution`] (`fig:time_distribution`): heatmap of get-action and state-transition
//!   times per section (needs per-step `get_action_s`, `transition_s`);
//! - [`robustness`] (`fig:robustnessv`): original vs disturbed speed / action / acceleration and
//!   their PCC against epsilon_r, delta_r;
//! - [`additional_learner`] (`fig:Adexp`): speed profiles per additional-learner structure.
//!
//! A figure is a function of the [`Results`] to a grid of panels ([`Panel`]), or the reason the
//! results cannot give it; this file holds [`draw_all`] and what the figures share to read the
//! results (variants, first episodes, the curves' mean ± std bands).

mod adexp;
mod learning_curves;
mod protect_counts;
mod render;
mod reward_curve;
mod robustness;
mod speed_profile;
mod time_distribution;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use plotters::style::RGBColor;
use polars::prelude::DataFrame;

use crate::load::{f64s, filter_eq, strs};
use crate::stats::mean_std;
use crate::tables::label;
use crate::trace::SpeedTrace;
use crate::{Outcome, ReportError, Results};

pub use adexp::additional_learner;
pub use learning_curves::{learning_block, learning_curves};
pub use protect_counts::{protect_counts, protect_counts_box};
pub use render::{save, Band, Corner, Panel, Series};
pub use reward_curve::{reward_curves, smoothed_returns_per_seed};
pub use robustness::robustness;
pub use speed_profile::speed_profiles;
pub use time_distribution::{time_distribution, time_histogram, TIME_BINS_S, TIME_BIN_LABELS};

/// Draws every figure the results allow, skipping absent kinds with a note.
pub fn draw_all(data: &Results, dir: &Path) -> Result<Vec<(&'static str, Outcome)>, ReportError> {
    let figures: [(&'static str, FigureFn); 8] = [
        ("speedprofile", speed_profiles),
        ("rewardcurve", reward_curves),
        ("learningcurves", learning_curves),
        ("protectcountsbox", protect_counts_box),
        ("protectcounts", protect_counts),
        ("time_distribution", time_distribution),
        ("robustness", robustness),
        ("adexp", additional_learner),
    ];
    figures
        .into_iter()
        .map(|(name, build)| {
            let outcome = match build(data)? {
                Ok((panels, cols)) => Outcome::Written(render::save(dir, name, &panels, cols)?),
                Err(why) => Outcome::Skipped(why),
            };
            Ok((name, outcome))
        })
        .collect()
}

/// A figure: its panels and the number of panel columns, or why the results cannot give it.
pub type Figure = Result<(Vec<Panel>, usize), String>;
type FigureFn = fn(&Results) -> Result<Figure, ReportError>;

/// "Section 3 up" for `up-3`.
fn section_title(id: &str) -> String {
    match id.split_once('-') {
        Some((dir, n)) => format!("Section {n} {dir}"),
        None => id.to_string(),
    }
}

/// Distinct values of a column (as strings), sorted.
fn distinct(df: &DataFrame, name: &str) -> Vec<String> {
    let set: BTreeSet<String> = strs(df, name).unwrap_or_default().into_iter().collect();
    set.into_iter().collect()
}

/// (label, algo, variant) of every algorithm variant in `df`, by label.
fn labelled_variants(df: &DataFrame) -> Vec<(String, String, String)> {
    let a = strs(df, "algo").unwrap_or_default();
    let v = strs(df, "variant").unwrap_or_default();
    let set: BTreeSet<(String, String, String)> = a
        .into_iter()
        .zip(v)
        .map(|(a, v)| (label(&a, &v), a, v))
        .collect();
    set.into_iter().collect()
}

/// The first execution episode of the lowest seed among `df`'s rows.
fn first_trace(df: &DataFrame) -> Result<Option<SpeedTrace>, ReportError> {
    let Some(seed) = f64s(df, "seed")
        .unwrap_or_default()
        .into_iter()
        .filter(|s| s.is_finite())
        .reduce(f64::min)
    else {
        return Ok(None);
    };
    let seed = format!("{seed:.0}");
    let ep = filter_eq(df, &[("seed", &seed), ("phase", "execution")])?;
    let first = f64s(&ep, "episode")
        .unwrap_or_default()
        .into_iter()
        .reduce(f64::min);
    let Some(first) = first else {
        return Ok(None);
    };
    let ep = filter_eq(&ep, &[("episode", &format!("{first:.0}"))])?;
    Ok(SpeedTrace::of_steps(&ep))
}

/// Static limit as a step line over [start, end] of every step.
fn limit_series(t: &SpeedTrace) -> Series {
    let points = t
        .limit
        .iter()
        .flat_map(|&(a, b, l)| [(a, l), (b, l)])
        .collect();
    Series {
        label: "static limit".into(),
        color: RGBColor(0, 0, 0),
        points,
        dashed: false,
        width: 2,
    }
}

fn speed_series(label: String, color: RGBColor, t: &SpeedTrace) -> Series {
    Series {
        label,
        color,
        points: t.against_position("speed"),
        dashed: false,
        width: 2,
    }
}

/// A panel of speed over position (the speed-profile figures), legend at the lower middle.
fn speed_panel(title: String, series: Vec<Series>) -> Panel {
    Panel::Lines {
        title,
        x_label: "Position (m)".into(),
        y_label: "Speed (km/h)".into(),
        series,
        bands: Vec::new(),
        legend: Corner::LowerMiddle,
    }
}

/// The figure, or `why` when no panel could be drawn.
fn grid(panels: Vec<Panel>, cols: usize, why: &str) -> Figure {
    if panels.is_empty() {
        Err(why.to_string())
    } else {
        Ok((panels, cols))
    }
}

/// Execution steps of one experiment, or why there are none.
fn execution_steps(
    data: &Results,
    experiment: &str,
) -> Result<Result<DataFrame, String>, ReportError> {
    let Some(steps) = &data.steps else {
        return Ok(Err("no steps table".into()));
    };
    let df = filter_eq(steps, &[("experiment", experiment), ("phase", "execution")])?;
    Ok(if df.height() == 0 {
        Err(format!("no execution steps of the {experiment} experiment"))
    } else {
        Ok(df)
    })
}

/// The basic experiment's training episodes, or why there are none.
fn basic_training(data: &Results) -> Result<Result<DataFrame, String>, ReportError> {
    let Some(episodes) = &data.episodes else {
        return Ok(Err("no episodes table".into()));
    };
    let training = filter_eq(episodes, &[("experiment", "basic"), ("phase", "training")])?;
    Ok(if training.height() == 0 {
        Err("no training episodes in the basic experiment (fixed policies only)".into())
    } else {
        Ok(training)
    })
}

/// Per seed (in seed order): `column`'s values ordered by episode.
fn per_seed(df: &DataFrame, column: &str) -> Vec<Vec<f64>> {
    let seeds = f64s(df, "seed").unwrap_or_default();
    let eps = f64s(df, "episode").unwrap_or_default();
    let values = f64s(df, column).unwrap_or_default();
    let mut by_seed: BTreeMap<i64, Vec<(f64, f64)>> = BTreeMap::new();
    for ((seed, episode), value) in seeds.iter().zip(&eps).zip(&values) {
        by_seed
            .entry(*seed as i64)
            .or_default()
            .push((*episode, *value));
    }
    by_seed
        .into_values()
        .map(|mut v| {
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v.into_iter().map(|(_, value)| value).collect()
        })
        .collect()
}

/// (x, y) points of a curve.
pub type Points = Vec<(f64, f64)>;

/// Mean curve and mean ± std band over curves (per index, over the curves that reach it).
pub fn mean_band(curves: &[Vec<f64>]) -> (Points, Points, Points) {
    let len = curves.iter().map(Vec::len).max().unwrap_or(0);
    let (mut mean, mut lower, mut upper) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..len {
        let at: Vec<f64> = curves.iter().filter_map(|c| c.get(k).copied()).collect();
        if let Some((m, s)) = mean_std(&at) {
            let x = k as f64;
            mean.push((x, m));
            lower.push((x, m - s));
            upper.push((x, m + s));
        }
    }
    (mean, lower, upper)
}
