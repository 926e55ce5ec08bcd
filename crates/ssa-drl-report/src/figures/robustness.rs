//! `fig:robustnessv`: original vs disturbed speed, action and acceleration of the robustness
//! experiment, and each disturbed sequence's PCC with the original against epsilon_r, one line per
//! delta_r.

use std::collections::BTreeMap;

use plotters::style::RGBColor;

use super::render::{color, Corner, Panel, Series};
use super::{
    distinct, execution_steps, first_trace, grid, labelled_variants, section_title, Figure,
};
use crate::load::filter_eq;
use crate::stats::pcc;
use crate::tables::sections;
use crate::{ReportError, Results};

/// `fig:robustnessv`: for each section and algorithm variant of the robustness experiment, the
/// original (epsilon_r = 0) and disturbed speed, action and acceleration curves, and the PCC of
/// each disturbed sequence against the original as a function of epsilon_r, one line per delta_r.
pub fn robustness(data: &Results) -> Result<Figure, ReportError> {
    let rob = match execution_steps(data, "robustness")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    if !rob.schema().contains("epsilon_r") || !rob.schema().contains("delta_r") {
        return Ok(Err(
            "the robustness steps have no epsilon_r / delta_r (partition or column)".into(),
        ));
    }
    let mut panels = Vec::new();
    for section in sections(&rob) {
        for (lab, algo, variant) in labelled_variants(&rob) {
            let rows = filter_eq(
                &rob,
                &[
                    ("section", &section),
                    ("algo", &algo),
                    ("variant", &variant),
                ],
            )?;
            // The undisturbed run: epsilon_r = 0 (however the value is spelled).
            let Some(zero) = distinct(&rows, "epsilon_r")
                .into_iter()
                .find(|e| e.parse::<f64>() == Ok(0.0))
            else {
                continue;
            };
            let Some(original) = first_trace(&filter_eq(&rows, &[("epsilon_r", &zero)])?)? else {
                continue;
            };
            let mut disturbed = Vec::new();
            for eps in distinct(&rows, "epsilon_r") {
                for delta in distinct(&rows, "delta_r") {
                    let (e, d) = (
                        eps.parse::<f64>().unwrap_or(f64::NAN),
                        delta.parse::<f64>().unwrap_or(f64::NAN),
                    );
                    if e == 0.0 {
                        continue;
                    }
                    let cell = filter_eq(&rows, &[("epsilon_r", &eps), ("delta_r", &delta)])?;
                    if let Some(t) = first_trace(&cell)? {
                        disturbed.push((e, d, t));
                    }
                }
            }
            let title = format!("{} {lab}", section_title(&section));
            let quantities = [
                ("speed", "Speed (km/h)"),
                ("action", "Action (-1 brake … 1 traction)"),
                ("acceleration", "Acceleration (m/s²)"),
            ];
            for (what, y_label) in quantities {
                let mut series = vec![Series {
                    label: "original".into(),
                    color: RGBColor(214, 39, 40),
                    points: original.against_position(what),
                    dashed: false,
                    width: 3,
                }];
                for (k, (_, _, t)) in disturbed.iter().enumerate() {
                    series.push(Series {
                        label: if k == 0 {
                            "disturbed".into()
                        } else {
                            String::new()
                        },
                        color: RGBColor(31, 119, 180),
                        points: t.against_position(what),
                        dashed: true,
                        width: 1,
                    });
                }
                panels.push(Panel::Lines {
                    title: format!("{title}: {what}"),
                    x_label: "Position (m)".into(),
                    y_label: y_label.into(),
                    series,
                    bands: Vec::new(),
                    legend: if what == "speed" {
                        Corner::LowerMiddle
                    } else {
                        Corner::LowerLeft
                    },
                });

                let mut by_delta: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
                for (e, d, t) in &disturbed {
                    if let Some(r) = pcc(original.quantity(what), t.quantity(what)) {
                        by_delta
                            .entry(format!("δr = {d:.1}"))
                            .or_default()
                            .push((*e, r));
                    }
                }
                let series = by_delta
                    .into_iter()
                    .enumerate()
                    .map(|(i, (l, mut pts))| {
                        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                        Series {
                            label: l,
                            color: color(i),
                            points: pts,
                            dashed: false,
                            width: 2,
                        }
                    })
                    .collect();
                panels.push(Panel::Lines {
                    title: format!("{title}: PCC of {what}"),
                    x_label: "εr (disturbance probability)".into(),
                    y_label: "PCC with the original".into(),
                    series,
                    bands: Vec::new(),
                    legend: Corner::LowerLeft,
                });
            }
        }
    }
    Ok(grid(
        panels,
        2,
        "no robustness cell has an original run (epsilon_r = 0)",
    ))
}
