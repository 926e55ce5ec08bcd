//! `paper-vs-ours-table5`: the paper's `table5` (section-8 actors executed on sections 1-7, with
//! the noise test) beside ours, the transferability rule ([`FAR_LESS_RATIO`]) on both; and the
//! claims it decides: `transferability`, `noise-test`.

use std::collections::{BTreeMap, BTreeSet};

use super::claims::{list, ClaimRow};
use super::seeds::{per_seed, Agg, SeedValues};
use super::{
    fmt2, section_cols, yes_no, Context, DOES_NOT_HOLD, HOLDS, HOLDS_IN_PART, NOT_RUN, SAV,
    STATS_NOTE, UNDECIDED,
};
use crate::load::filter_eq;
use crate::paper::{PaperResults, ALGOS};
use crate::table::Table;
use crate::tables::{label, section_order, NOISE_ALGO};
use crate::ReportError;

/// "Far less than the noise test" (table5's criterion) as a ratio of protect counts: the loosest
/// ratio the paper accepted as transferable (up-7: 39 / 60 = 0.65). With it and "completes the
/// plan" = stopped within the schedule + 30 s, the rule gives the paper's own verdicts on its own
/// numbers except up-7, whose 151.16 s is over 105 + 30 s (see the unit tests).
pub const FAR_LESS_RATIO: f64 = 0.65;

/// Our transfer results of one (target, algo[, source]).
struct TransferOurs {
    seeds: usize,
    time: SeedValues,
    energy: SeedValues,
    protects: SeedValues,
    noise: Option<SeedValues>,
    steps_max: Option<f64>,
    completes: Option<(bool, usize)>,
}

impl TransferOurs {
    fn ratio(&self) -> Option<f64> {
        let noise = self.noise.as_ref()?.mean()?;
        (noise > 0.0).then(|| self.protects.mean().map(|p| p / noise))?
    }

    /// table5's criterion: completes the plan and protects far less than the noise test.
    fn transferable(&self) -> String {
        match (self.completes, self.ratio()) {
            (Some((false, _)), _) => "no: does not complete the plan".into(),
            (_, None) => format!("{UNDECIDED}: no noise-test protects to compare with"),
            (None, _) => format!("{UNDECIDED}: no schedule"),
            (Some((true, _)), Some(r)) if r <= FAR_LESS_RATIO => "yes".into(),
            (Some((true, _)), Some(_)) => "no: protects not far below the noise test".into(),
        }
    }
}

/// The paper's criterion on its own numbers ([`FAR_LESS_RATIO`], schedule = table4's time).
pub fn paper_rule_transferable(paper: &PaperResults, section: &str) -> Option<bool> {
    let r = paper.table5_row(section)?;
    let schedule = paper.table4_row(section)?.time_s;
    Some(
        r.time_s <= schedule + paper.setup.schedule_margin_s
            && r.noise_test > 0.0
            && r.protect_counts / r.noise_test <= FAR_LESS_RATIO,
    )
}

fn transfer_ours(ctx: &Context) -> Result<BTreeMap<(String, String), TransferOurs>, ReportError> {
    let f = &ctx.f;
    let has_source = f.transfer_exec.schema().contains("source_section");
    let keys: Vec<&str> = if has_source {
        vec!["section", "algo", "variant", "source_section"]
    } else {
        SAV.to_vec()
    };
    let exec = &f.transfer_exec;
    let time = per_seed(exec, &keys, "running_time_s", Agg::Mean, "table5 time")?;
    let energy = per_seed(
        exec,
        &keys,
        "energy_traction_kwh",
        Agg::Mean,
        "table5 energy",
    )?;
    let protects = per_seed(exec, &keys, "interventions", Agg::Mean, "table5 protects")?;
    let steps = per_seed(exec, &keys, "steps", Agg::Max, "table5 steps")?;
    let noise = per_seed(
        &f.transfer_noise,
        &keys,
        "interventions",
        Agg::Mean,
        "noise",
    )?;
    let constant = per_seed(exec, &SAV, "interventions", Agg::Mean, "constant noise")?;
    let mut out = BTreeMap::new();
    for (k, t) in &time {
        if k[1] == NOISE_ALGO || k[2] != "ssa" {
            continue;
        }
        let noise = noise.get(k).cloned().or_else(|| {
            constant
                .iter()
                .find(|(c, _)| c[0] == k[0] && c[1] == NOISE_ALGO)
                .map(|(_, v)| v.clone())
        });
        let source = k.get(3).cloned().unwrap_or_default();
        out.insert(
            (k[0].clone(), format!("{}|{source}", k[1])),
            TransferOurs {
                seeds: t.n(),
                time: t.clone(),
                energy: energy.get(k).cloned().unwrap_or_default(),
                protects: protects.get(k).cloned().unwrap_or_default(),
                noise,
                steps_max: steps.get(k).and_then(SeedValues::max),
                completes: ctx.completes(exec, &keys, k),
            },
        );
    }
    Ok(out)
}

/// table5 beside ours: every published row, then our targets the paper did not run.
pub(super) fn table5(ctx: &Context) -> Result<Result<Table, String>, ReportError> {
    let ours = transfer_ours(ctx)?;
    let mut t = Table::new(
        "paper-vs-ours-table5",
        "table5 beside ours: section-8 actors executed on sections 1-7 (transferability)",
        [
            "Section",
            "Direction",
            "Actor",
            "Seeds",
            "Time (s) paper",
            "Time (s) ours",
            "Real energy (kWh) paper",
            "Real energy (kWh) ours",
            "Protect counts paper",
            "Protect counts ours",
            "Noise test paper",
            "Noise test ours",
            "Protect / noise paper",
            "Protect / noise ours",
            "Maximum step paper",
            "Maximum step ours",
            "Transferable paper",
            "Rule on the paper's numbers",
            "Transferable ours",
        ]
        .map(String::from)
        .to_vec(),
    );
    let mut done = BTreeSet::new();
    let mut rows: Vec<((u32, u8, String), Vec<String>)> = Vec::new();
    for p in &ctx.paper.table5.rows {
        let ours_key = (
            p.section.clone(),
            format!("{}|{}", p.algo, p.source_section),
        );
        let fallback = (p.section.clone(), format!("{}|", p.algo));
        let found = ours
            .get(&ours_key)
            .map(|o| (ours_key.clone(), o))
            .or_else(|| ours.get(&fallback).map(|o| (fallback.clone(), o)));
        let mut row: Vec<String> = section_cols(&p.section).to_vec();
        row.push(format!("{} ({})", p.source_section, label(&p.algo, "ssa")));
        let paper_cells = [
            format!("{:.2}", p.time_s),
            format!("{:.2}", p.real_energy_kwh),
            format!("{:.0}", p.protect_counts),
            format!("{:.0}", p.noise_test),
            format!("{:.2}", p.protect_counts / p.noise_test),
            p.maximum_step.to_string(),
        ];
        match found {
            Some((k, o)) => {
                done.insert(k);
                row.push(o.seeds.to_string());
                push_interleaved(&mut row, &paper_cells, &transfer_cells(o));
                row.push(yes_no(ctx.paper.table5.transferable.contains(&p.section)));
                row.push(yes_no(
                    paper_rule_transferable(ctx.paper, &p.section).unwrap_or(false),
                ));
                row.push(o.transferable());
            }
            None => {
                row.push("0".into());
                let none = vec![NOT_RUN.to_string(); 6];
                push_interleaved(&mut row, &paper_cells, &none);
                row.push(yes_no(ctx.paper.table5.transferable.contains(&p.section)));
                row.push(yes_no(
                    paper_rule_transferable(ctx.paper, &p.section).unwrap_or(false),
                ));
                row.push(NOT_RUN.into());
            }
        }
        rows.push((
            (
                section_order(&p.section).0,
                section_order(&p.section).1,
                row[2].clone(),
            ),
            row,
        ));
    }
    for (k, o) in &ours {
        if done.contains(k) {
            continue;
        }
        let (algo, source) = k.1.split_once('|').unwrap_or((k.1.as_str(), ""));
        let mut row: Vec<String> = section_cols(&k.0).to_vec();
        row.push(if source.is_empty() {
            label(algo, "ssa")
        } else {
            format!("{source} ({})", label(algo, "ssa"))
        });
        row.push(o.seeds.to_string());
        let none = vec!["not in the paper".to_string(); 6];
        push_interleaved(&mut row, &none, &transfer_cells(o));
        row.extend(["—".into(), "—".into(), o.transferable()]);
        let order = section_order(&k.0);
        rows.push(((order.0, order.1, row[2].clone()), row));
    }
    if ours.is_empty() {
        return Ok(Err(
            "no execution episodes of the transfer experiment".into()
        ));
    }
    rows.sort_by(|a, b| a.0.cmp(&b.0));
    t.rows = rows.into_iter().map(|(_, r)| r).collect();
    t.notes = vec![
        STATS_NOTE.into(),
        format!(
            "Transferable (table5's criterion): completes the plan (every execution episode \
             stopped within the schedule + 30 s) and protect counts far less than the noise test, \
             here at most {FAR_LESS_RATIO} of it (the loosest ratio the paper accepted: up-7 39 / \
             60). The rule on the paper's own numbers (schedule = its table4 time) gives its \
             verdicts except up-7 (151.16 s > 105 + 30 s)."
        ),
        "Real energy: traction energy drawn (the paper's \"Real Energy\"); the paper's comes from \
         an unpublished simulator: not comparable."
            .into(),
    ];
    Ok(Ok(t))
}

fn transfer_cells(o: &TransferOurs) -> Vec<String> {
    vec![
        o.time.fmt(),
        o.energy.fmt(),
        o.protects.fmt(),
        o.noise.as_ref().map_or("—".into(), SeedValues::fmt),
        fmt2(o.ratio()),
        o.steps_max.map_or("—".into(), |s| format!("{s:.0}")),
    ]
}

/// paper, ours, paper, ours, ...
fn push_interleaved(row: &mut Vec<String>, paper: &[String], ours: &[String]) {
    for (p, o) in paper.iter().zip(ours) {
        row.push(p.clone());
        row.push(o.clone());
    }
}

/// `transferability` of the section-8 actors and the `noise-test` behind the shield and tree.
pub(super) fn transfer_claims(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
    let ours = transfer_ours(ctx)?;
    let paper = ctx.paper;
    for algo in ALGOS {
        let paper_rows: Vec<_> = paper
            .table5
            .rows
            .iter()
            .filter(|r| r.algo == algo)
            .collect();
        let paper_yes: Vec<String> = paper_rows
            .iter()
            .filter(|r| paper.table5.transferable.contains(&r.section))
            .map(|r| r.section.clone())
            .collect();
        // The paper's experiment: the section-8 actor of the target's direction (any source
        // where the results name none).
        let mine: Vec<(&String, &TransferOurs)> = ours
            .iter()
            .filter(|((target, a), _)| {
                let (a, source) = a.split_once('|').unwrap_or((a.as_str(), ""));
                let dir = target.split('-').next().unwrap_or("");
                a == algo && (source.is_empty() || source == format!("{dir}-8"))
            })
            .map(|((s, _), o)| (s, o))
            .collect();
        let all_sources = ours
            .keys()
            .filter(|(_, a)| a.split('|').next() == Some(algo))
            .count();
        let yes: Vec<String> = mine
            .iter()
            .filter(|(_, o)| o.transferable() == "yes")
            .map(|(s, _)| s.to_string())
            .collect();
        let checked: Vec<&String> = paper_yes
            .iter()
            .filter(|s| mine.iter().any(|(m, _)| m == s))
            .collect();
        let held = checked
            .iter()
            .filter(|s| yes.contains(&s.to_string()))
            .count();
        rows.push(ClaimRow {
            id: "transferability",
            scope: format!("{} section-8 actor on sections 1-7", label(algo, "ssa")),
            paper: format!("transferable on {}", list(&paper_yes)),
            ours: if mine.is_empty() {
                if all_sources > 0 {
                    format!("{NOT_RUN} from section 8 ({all_sources} targets from other sources)")
                } else {
                    NOT_RUN.into()
                }
            } else {
                format!(
                    "transferable on {} of {} targets run: {}",
                    yes.len(),
                    mine.len(),
                    list(&yes)
                )
            },
            verdict: if mine.is_empty() || checked.is_empty() {
                NOT_RUN.into()
            } else if held == checked.len() {
                format!("{HOLDS} on the paper's {held} transferable targets run")
            } else if held > 0 {
                format!(
                    "{HOLDS_IN_PART}: {held} of the paper's {} transferable targets run",
                    checked.len()
                )
            } else {
                format!(
                    "{DOES_NOT_HOLD} on any of the paper's {} transferable targets run",
                    checked.len()
                )
            },
        });
        // noise-test: all-1 behind the protection stops without overspeed.
        let noise = &ctx.f.transfer_noise;
        let nk = ["section", "algo"];
        let algo_noise = filter_eq(noise, &[("algo", algo)])?;
        let stopped = per_seed(&algo_noise, &nk, "stopped", Agg::Min, "noise stopped")?;
        let over = per_seed(
            &algo_noise,
            &nk,
            "overspeed_steps",
            Agg::Sum,
            "noise overspeed",
        )?;
        let n = stopped.len().max(over.len());
        let not_stopped: Vec<String> = stopped
            .iter()
            .filter(|(_, v)| v.0.iter().any(|x| *x < 1.0))
            .map(|(k, _)| k[0].clone())
            .collect();
        let overs: Vec<String> = over
            .iter()
            .filter(|(_, v)| v.sum() > 0.0)
            .map(|(k, v)| format!("{} ({:.0})", k[0], v.sum()))
            .collect();
        // Any source: the all-1 sequence does not depend on the actor it runs behind.
        let any: Vec<&TransferOurs> = ours
            .iter()
            .filter(|((_, a), _)| a.split('|').next() == Some(algo))
            .map(|(_, o)| o)
            .collect();
        let above = any
            .iter()
            .filter(|o| {
                o.noise
                    .as_ref()
                    .and_then(SeedValues::mean)
                    .unwrap_or(f64::NAN)
                    > o.protects.mean().unwrap_or(f64::NAN)
            })
            .count();
        rows.push(ClaimRow {
            id: "noise-test",
            scope: format!(
                "all-1 actions behind the {} shield and tree",
                label(algo, "ssa")
            ),
            paper: format!(
                "noise test above the actor's protect counts in {} of {} targets",
                paper_rows
                    .iter()
                    .filter(|r| r.noise_test > r.protect_counts)
                    .count(),
                paper_rows.len()
            ),
            ours: if n == 0 {
                NOT_RUN.into()
            } else {
                format!(
                    "stopped in {} of {n} targets; overspeed in: {}; noise test above the actor's \
                     protect counts in {above} of {}",
                    n - not_stopped.len(),
                    list(&overs),
                    any.len()
                )
            },
            verdict: if n == 0 {
                NOT_RUN.into()
            } else if not_stopped.is_empty() && overs.is_empty() {
                HOLDS.into()
            } else {
                format!(
                    "{DOES_NOT_HOLD}: did not stop in: {}; overspeed in: {}",
                    list(&not_stopped),
                    list(&overs)
                )
            },
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_transfer_rule_gives_the_papers_verdicts_on_its_numbers_except_up_7() {
        let p = PaperResults::shipped();
        for r in &p.table5.rows {
            let published = p.table5.transferable.contains(&r.section);
            let rule = paper_rule_transferable(p, &r.section).unwrap();
            if r.section == "up-7" {
                // 151.16 s against 105 + 30 s: over the schedule, yet the paper calls it
                // transferable (the line's alternative schedule, 138.319 s, would admit it).
                assert!(published && !rule);
                assert!(r.time_s <= 138.319 + 30.0);
            } else {
                assert_eq!(published, rule, "{}", r.section);
            }
        }
    }
}
