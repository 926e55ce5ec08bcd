//! `fig:speedprofile`: per section of the basic experiment, the first execution episode of every
//! algorithm variant against the static limit (and the shield's supervision curve when recorded).

use super::render::{color, Series};
use super::{
    execution_steps, first_trace, labelled_variants, limit_series, section_title, speed_panel,
    speed_series, Figure,
};
use crate::load::filter_eq;
use crate::tables::sections;
use crate::{ReportError, Results};
use plotters::style::RGBColor;

/// `fig:speedprofile`: per section of the basic experiment, the first execution episode of
/// every algorithm variant against the static limit (and the supervision curve when recorded).
pub fn speed_profiles(data: &Results) -> Result<Figure, ReportError> {
    let basic = match execution_steps(data, "basic")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    let variants = labelled_variants(&basic);
    let mut panels = Vec::new();
    for section in sections(&basic) {
        let mut series = Vec::new();
        let mut limit = None;
        let mut supervision = None;
        for (i, (lab, algo, variant)) in variants.iter().enumerate() {
            let cell = filter_eq(
                &basic,
                &[("section", &section), ("algo", algo), ("variant", variant)],
            )?;
            let Some(t) = first_trace(&cell)? else {
                continue;
            };
            if limit.is_none() {
                limit = Some(limit_series(&t));
            }
            if let (None, Some(sup)) = (&supervision, &t.supervision) {
                supervision = Some(Series {
                    label: "supervision curve".into(),
                    color: RGBColor(90, 90, 90),
                    points: t.x_m[1..]
                        .iter()
                        .copied()
                        .zip(sup.iter().copied())
                        .collect(),
                    dashed: true,
                    width: 2,
                });
            }
            series.push(speed_series(lab.clone(), color(i), &t));
        }
        series.extend(supervision);
        series.extend(limit);
        panels.push(speed_panel(
            format!("{}: speed profile", section_title(&section)),
            series,
        ));
    }
    Ok(Ok((panels, 2)))
}
