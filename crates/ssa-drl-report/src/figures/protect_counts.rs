//! `fig:protectcountsbox` and `fig:protectcounts`: the shield's interventions per episode
//! (protect times) of Shield-DRL and SSA-DRL per section, direction and phase, as box plots and as
//! bars of the means.

use std::collections::BTreeSet;

use super::render::{color, Panel};
use super::{grid, labelled_variants, Figure};
use crate::load::{f64s, filter_eq};
use crate::tables::sections;
use crate::{ReportError, Results};

/// Protect times (interventions per episode) of the shield and ssa variants, per algorithm,
/// direction and phase: the panels of `fig:protectcountsbox` (box plots) or `fig:protectcounts`
/// (bars of the means).
fn protect_panels(data: &Results, bars: bool) -> Result<Figure, ReportError> {
    let Some(episodes) = &data.episodes else {
        return Ok(Err("no episodes table".into()));
    };
    let basic = filter_eq(episodes, &[("experiment", "basic")])?;
    let variants: Vec<_> = labelled_variants(&basic)
        .into_iter()
        .filter(|(_, _, v)| v == "ssa" || v == "shield")
        .collect();
    if variants.is_empty() {
        return Ok(Err(
            "no shield or ssa variant in the basic experiment".into()
        ));
    }
    let algos: BTreeSet<String> = variants.iter().map(|(_, a, _)| a.clone()).collect();
    let mut panels = Vec::new();
    for algo in &algos {
        let groups: Vec<(String, String)> = variants
            .iter()
            .filter(|(_, a, _)| a == algo)
            .map(|(l, _, v)| (l.clone(), v.clone()))
            .collect();
        for (phase, process) in [("training", "training"), ("execution", "execution")] {
            for dir in ["up", "down"] {
                let rows = filter_eq(&basic, &[("algo", algo), ("phase", phase)])?;
                let sections: Vec<String> = sections(&rows)
                    .into_iter()
                    .filter(|s| s.starts_with(&format!("{dir}-")))
                    .collect();
                if sections.is_empty() {
                    continue;
                }
                let mut values = Vec::new();
                for s in &sections {
                    let mut per_group = Vec::new();
                    for (_, v) in &groups {
                        let cell = filter_eq(&rows, &[("section", s), ("variant", v)])?;
                        per_group.push(f64s(&cell, "interventions").unwrap_or_default());
                    }
                    values.push(per_group);
                }
                panels.push(Panel::Groups {
                    title: format!("{}: {dir} direction ({process})", algo.to_uppercase()),
                    x_label: "Section".into(),
                    y_label: if bars {
                        "Mean protect times per episode".into()
                    } else {
                        "Protect times per episode".into()
                    },
                    categories: sections
                        .iter()
                        .map(|s| s.split_once('-').map_or(s.clone(), |(_, n)| n.to_string()))
                        .collect(),
                    groups: groups
                        .iter()
                        .enumerate()
                        .map(|(i, (l, _))| (l.clone(), color(i)))
                        .collect(),
                    values,
                    bars,
                });
            }
        }
    }
    Ok(grid(panels, 4, "no episodes of the shield or ssa variants"))
}

/// `fig:protectcountsbox`: distributions of protect times per section (box: quartiles, line:
/// median, whiskers: min and max).
pub fn protect_counts_box(data: &Results) -> Result<Figure, ReportError> {
    protect_panels(data, false)
}

/// `fig:protectcounts`: mean protect times per section, SSA-DRL vs Shield-DRL.
pub fn protect_counts(data: &Results) -> Result<Figure, ReportError> {
    protect_panels(data, true)
}
