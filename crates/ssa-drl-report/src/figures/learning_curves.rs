//! Learning curves (not a figure of the paper): per section, training return, running time, net
//! energy and protect times as means of blocks of episodes, mean ± std band over seeds: what a
//! run that does not converge shows first.

use super::render::{color, Band, Corner, Panel, Series};
use super::{
    basic_training, labelled_variants, mean_band, per_seed, section_title, Figure, Points,
};
use crate::load::{f64s, filter_eq};
use crate::tables::sections;
use crate::{ReportError, Results};

/// Episodes per point of [`learning_curves`]: a tenth of the longest training, at most 50 (the
/// paper's budget of 500 episodes gives blocks of 50).
pub fn learning_block(training_episodes: usize) -> usize {
    training_episodes.div_ceil(10).clamp(1, 50)
}

/// The quantities of [`learning_curves`]: column of `episodes.parquet` and axis label.
const LEARNING_QUANTITIES: [(&str, &str); 4] = [
    ("return", "Return"),
    ("running_time_s", "Running time (s)"),
    ("energy_net_kwh", "Net energy (kWh)"),
    ("interventions", "Protect times"),
];

/// Training curves per section (a row of panels each): return, running time, net energy and
/// protect times, each the mean of a block of [`learning_block`] episodes per seed, then mean ±
/// std over seeds, plotted at the block's middle episode; one curve per algorithm variant.
pub fn learning_curves(data: &Results) -> Result<Figure, ReportError> {
    let training = match basic_training(data)? {
        Ok(t) => t,
        Err(why) => return Ok(Err(why)),
    };
    let variants = labelled_variants(&training);
    let longest = f64s(&training, "episode")
        .unwrap_or_default()
        .into_iter()
        .fold(0.0, f64::max);
    let block = learning_block(longest as usize + 1);
    let mut panels = Vec::new();
    for section in sections(&training) {
        let cells = variants
            .iter()
            .map(|(_, algo, variant)| {
                filter_eq(
                    &training,
                    &[("section", &section), ("algo", algo), ("variant", variant)],
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        for (column, axis) in LEARNING_QUANTITIES {
            let mut series = Vec::new();
            let mut bands = Vec::new();
            for (i, ((lab, _, _), cell)) in variants.iter().zip(&cells).enumerate() {
                let curves: Vec<Vec<f64>> = per_seed(cell, column)
                    .iter()
                    .map(|v| block_means(v, block))
                    .collect();
                if curves.iter().all(Vec::is_empty) {
                    continue;
                }
                let at_block_middle = |points: Points| -> Points {
                    points
                        .into_iter()
                        .map(|(k, y)| ((k + 0.5) * block as f64, y))
                        .collect()
                };
                let (mean, lower, upper) = mean_band(&curves);
                series.push(Series {
                    label: lab.clone(),
                    color: color(i),
                    points: at_block_middle(mean),
                    dashed: false,
                    width: 2,
                });
                bands.push(Band {
                    color: color(i),
                    lower: at_block_middle(lower),
                    upper: at_block_middle(upper),
                });
            }
            panels.push(Panel::Lines {
                title: format!("{}: {axis}", section_title(&section)),
                x_label: format!("Training episode (means of {block})"),
                y_label: axis.into(),
                series,
                bands,
                legend: Corner::UpperRight,
            });
        }
    }
    Ok(Ok((panels, LEARNING_QUANTITIES.len())))
}

/// Means of consecutive blocks of `block` values (the last block may be shorter).
fn block_means(values: &[f64], block: usize) -> Vec<f64> {
    values
        .chunks(block)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect()
}
