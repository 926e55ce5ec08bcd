//! `fig:uprewardcurve`: training returns per section, moving average (window 8) per seed, then
//! mean ± std over seeds, one curve and band per algorithm variant.

use polars::prelude::DataFrame;

use super::render::{color, Band, Corner, Panel, Series};
use super::{basic_training, labelled_variants, mean_band, per_seed, section_title, Figure};
use crate::load::filter_eq;
use crate::stats::{moving_average, REWARD_WINDOW};
use crate::tables::sections;
use crate::{ReportError, Results};

/// `fig:uprewardcurve`: training returns per section, moving average (window 8) per seed, then
/// mean ± std over seeds, one curve and band per algorithm variant (SSA vs Shield vs DRL).
pub fn reward_curves(data: &Results) -> Result<Figure, ReportError> {
    let training = match basic_training(data)? {
        Ok(t) => t,
        Err(why) => return Ok(Err(why)),
    };
    let variants = labelled_variants(&training);
    let mut panels = Vec::new();
    for section in sections(&training) {
        let mut series = Vec::new();
        let mut bands = Vec::new();
        for (i, (lab, algo, variant)) in variants.iter().enumerate() {
            let cell = filter_eq(
                &training,
                &[("section", &section), ("algo", algo), ("variant", variant)],
            )?;
            let curves = smoothed_returns_per_seed(&cell);
            if curves.is_empty() {
                continue;
            }
            let (mean, lower, upper) = mean_band(&curves);
            series.push(Series {
                label: lab.clone(),
                color: color(i),
                points: mean,
                dashed: false,
                width: 2,
            });
            bands.push(Band {
                color: color(i),
                lower,
                upper,
            });
        }
        panels.push(Panel::Lines {
            title: format!("{}: reward curve", section_title(&section)),
            x_label: "Training episode".into(),
            y_label: format!("Return (moving average, window {REWARD_WINDOW})"),
            series,
            bands,
            legend: Corner::LowerRight,
        });
    }
    Ok(Ok((panels, 4)))
}

/// Per seed: returns ordered by episode, smoothed with the paper's window.
pub fn smoothed_returns_per_seed(df: &DataFrame) -> Vec<Vec<f64>> {
    per_seed(df, "return")
        .iter()
        .map(|r| moving_average(r, REWARD_WINDOW))
        .collect()
}
