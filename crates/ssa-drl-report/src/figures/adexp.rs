//! `fig:Adexp`: speed profiles of the ablation experiment, one line per additional-learner
//! structure of mu-hat (`learner` partition or column; the algorithm variant where it is absent).

use super::render::color;
use super::{
    distinct, execution_steps, first_trace, labelled_variants, limit_series, section_title,
    speed_panel, speed_series, Figure,
};
use crate::load::filter_eq;
use crate::tables::sections;
use crate::{ReportError, Results};

/// `fig:Adexp`: speed profiles of the ablation experiment, one line per additional-learner
/// structure (`learner` partition or column; the algorithm variant where it is absent).
pub fn additional_learner(data: &Results) -> Result<Figure, ReportError> {
    let abl = match execution_steps(data, "ablation")? {
        Ok(df) => df,
        Err(why) => return Ok(Err(why)),
    };
    let has_learner = abl.schema().contains("learner");
    let mut panels = Vec::new();
    for section in sections(&abl) {
        for (lab, algo, variant) in labelled_variants(&abl) {
            let rows = filter_eq(
                &abl,
                &[
                    ("section", &section),
                    ("algo", &algo),
                    ("variant", &variant),
                ],
            )?;
            let learners = if has_learner {
                distinct(&rows, "learner")
            } else {
                vec![String::new()]
            };
            let mut series = Vec::new();
            let mut limit = None;
            for (i, learner) in learners.iter().enumerate() {
                let cell = if has_learner {
                    filter_eq(&rows, &[("learner", learner)])?
                } else {
                    rows.clone()
                };
                let Some(t) = first_trace(&cell)? else {
                    continue;
                };
                limit.get_or_insert_with(|| limit_series(&t));
                let name = if has_learner {
                    learner.clone()
                } else {
                    lab.clone()
                };
                series.push(speed_series(name, color(i), &t));
            }
            if series.is_empty() {
                continue;
            }
            series.extend(limit);
            panels.push(speed_panel(
                format!("{} {lab}: additional learners", section_title(&section)),
                series,
            ));
        }
    }
    Ok(Ok((panels, 2)))
}
