//! `paper-vs-ours-table4`: the paper's `table4` (running time against the schedule, energy,
//! overspeed of SSA-DRL) beside ours, with the DP optimum at our time; and the claims it decides:
//! `zero-overspeed`, `schedule-margin`, `traction-energy`.

use std::collections::BTreeMap;

use polars::prelude::DataFrame;

use super::claims::{list, ClaimRow};
use super::optimality::gap_cells;
use super::seeds::{per_seed, Agg, SeedValues};
use super::{
    fmt2, key, section_cols, yes_no, Context, DOES_NOT_HOLD, HOLDS, NOT_COMPARABLE, NOT_RUN, SAV,
    STATS_NOTE,
};
use crate::load::strs;
use crate::paper::{ALGOS, SECTIONS};
use crate::table::Table;
use crate::tables::label;
use crate::ReportError;

/// Why the energy columns carry no verdict.
const ENERGY_NOT_COMPARABLE: &str =
    "not comparable: the paper's energies come from its authors' unpublished simulator";

/// table4 beside ours: SSA-DRL execution episodes (overspeed: training and execution).
pub(super) fn table4(ctx: &Context) -> Result<Table, ReportError> {
    let f = &ctx.f;
    let time = per_seed(&f.basic_exec, &SAV, "running_time_s", Agg::Mean, "time")?;
    let energy = per_seed(&f.basic_exec, &SAV, "energy_net_kwh", Agg::Mean, "energy")?;
    let over = per_seed(&f.basic, &SAV, "overspeed_steps", Agg::Sum, "overspeed")?;
    let header = [
        "Section",
        "Direction",
        "Algorithm",
        "Seeds",
        "Schedule (s) paper",
        "Schedule (s) line",
        "Time (s) paper",
        "Time (s) ours",
        "Within schedule + 30 s paper",
        "Within schedule + 30 s ours",
        "Energy (kWh) paper",
        "Net energy (kWh) ours",
        "DP optimum at our time (kWh)",
        "Above the optimum (%)",
        "Overspeed paper",
        "Overspeed ours",
    ];
    let mut t = Table::new(
        "paper-vs-ours-table4",
        "table4 beside ours: SSA-DRL execution episodes (overspeed: training and execution)",
        header.map(String::from).to_vec(),
    );
    for section in SECTIONS {
        let p = ctx.paper.table4_row(section).expect("checked complete");
        let line_schedule = ctx.refs.iter().find(|r| r.section == section);
        for algo in ALGOS {
            let pa = p.algo(algo).expect("sac and ddpg");
            let k = key(&[section, algo, "ssa"]);
            let ours_t = time.get(&k).cloned().unwrap_or_default();
            let ours_e = energy.get(&k).cloned().unwrap_or_default();
            let mut row: Vec<String> = section_cols(section).to_vec();
            row.push(label(algo, "ssa"));
            row.push(ours_t.n().to_string());
            row.push(format!("{:.0}", p.time_s));
            row.push(fmt2(line_schedule.map(|r| r.scheduled_time_s)));
            row.push(format!("{:.2} ± {:.2}", pa.time_mean_s, pa.time_std_s));
            row.push(ours_t.fmt());
            row.push(yes_no(pa.time_mean_s <= p.time_s + ctx.margin()));
            row.push(match ctx.completes(&f.basic_exec, &SAV, &k) {
                None => NOT_RUN.into(),
                Some((true, _)) => "yes".into(),
                Some((false, short)) => format!("no ({short} of {} seeds)", ours_t.n()),
            });
            row.push(format!(
                "{:.2} ± {:.2}",
                pa.energy_mean_kwh, pa.energy_std_kwh
            ));
            row.push(ours_e.fmt());
            let (opt, above) = gap_cells(ctx, section, &ours_t, &ours_e);
            row.push(opt);
            row.push(above);
            row.push(pa.overspeed.to_string());
            row.push(match over.get(&k) {
                Some(v) => format!("{:.0}", v.sum()),
                None => NOT_RUN.into(),
            });
            t.rows.push(row);
        }
    }
    t.notes = vec![
        STATS_NOTE.into(),
        format!(
            "Energy: the paper's simulation energy (traction minus regeneration) comes from its \
             authors' unpublished simulator; ours is this simulator's net energy: {NOT_COMPARABLE}, \
             so no verdict. The DP optimum is this simulator's minimum net energy at our mean \
             running time (rounded to 0.1 s), so \"Above the optimum\" is comparable."
        ),
        "Schedule: the paper's \"Time(s)\" column (the operation plan) and the line file's \
         scheduled time; \"within\" allows the paper's 30 s margin. Ours: every execution \
         episode stopped within it (the episodes' schedule_met)."
            .into(),
        format!(
            "The paper's table4 repeats values of the previous section: {}.",
            ctx.paper.notes.table4_repeats.join("; ")
        ),
    ];
    let infeasible: Vec<String> = ctx
        .refs
        .iter()
        .filter_map(|r| {
            let min = r.min_running_time_s?;
            (min > r.scheduled_time_s).then(|| {
                format!(
                    "{}: {:.2} s < minimum {min:.2} s",
                    r.section, r.scheduled_time_s
                )
            })
        })
        .collect();
    if !infeasible.is_empty() {
        t.notes.push(format!(
            "Infeasible published schedules ({}): the environment, and so schedule_met, uses the \
             line's alternative scheduled time there.",
            infeasible.join("; ")
        ));
    }
    Ok(t)
}

/// `zero-overspeed`: no SSA-DRL episode of any experiment exceeds the limit.
pub(super) fn zero_overspeed(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
    let f = &ctx.f;
    let over = per_seed(&f.basic, &SAV, "overspeed_steps", Agg::Sum, "overspeed")?;
    let counts = count_rows(&f.basic, &SAV)?;
    for algo in ALGOS {
        let mut sections = 0;
        let mut eps = 0usize;
        let mut bad = Vec::new();
        for s in SECTIONS {
            let k = key(&[s, algo, "ssa"]);
            if let Some(v) = over.get(&k) {
                sections += 1;
                eps += counts.get(&k).copied().unwrap_or(0);
                if v.sum() > 0.0 {
                    bad.push(format!("{s} ({:.0} steps)", v.sum()));
                }
            }
        }
        rows.push(ClaimRow {
            id: "zero-overspeed",
            scope: format!("{} basic: every section; training + execution", label(algo, "ssa")),
            paper: "0 overspeed in all 16 sections (table4: execution)".into(),
            ours: if sections == 0 {
                NOT_RUN.into()
            } else {
                format!(
                    "{} overspeed steps in {sections} sections ({eps} episodes); with overspeed: {}",
                    over.iter()
                        .filter(|(k, _)| k[1] == algo && k[2] == "ssa")
                        .map(|(_, v)| v.sum())
                        .sum::<f64>(),
                    list(&bad)
                )
            },
            verdict: if sections == 0 {
                NOT_RUN.into()
            } else if bad.is_empty() {
                HOLDS.into()
            } else {
                DOES_NOT_HOLD.into()
            },
        });
    }
    // The other experiments' SSA cells (transfer targets, disturbed runs, other structures).
    let keys = ["experiment", "section", "algo"];
    let over = per_seed(
        &f.other_ssa,
        &keys,
        "overspeed_steps",
        Agg::Sum,
        "overspeed",
    )?;
    let counts = count_rows(&f.other_ssa, &keys)?;
    let mut by_exp: BTreeMap<String, (f64, usize, Vec<String>)> = BTreeMap::new();
    for (k, v) in &over {
        let e = by_exp.entry(k[0].clone()).or_default();
        e.0 += v.sum();
        e.1 += counts.get(k).copied().unwrap_or(0);
        if v.sum() > 0.0 {
            e.2.push(format!(
                "{} {} ({:.0} steps)",
                k[1],
                k[2].to_uppercase(),
                v.sum()
            ));
        }
    }
    for (exp, (sum, eps, bad)) in by_exp {
        rows.push(ClaimRow {
            id: "zero-overspeed",
            scope: format!("SSA-DRL {exp} experiment: every cell and phase"),
            paper: "— (no count published)".into(),
            ours: format!(
                "{sum:.0} overspeed steps in {eps} episodes; with overspeed: {}",
                list(&bad)
            ),
            verdict: if bad.is_empty() {
                HOLDS.into()
            } else {
                DOES_NOT_HOLD.into()
            },
        });
    }
    Ok(())
}

/// Rows per key (episodes).
fn count_rows(df: &DataFrame, keys: &[&str]) -> Result<BTreeMap<Vec<String>, usize>, ReportError> {
    let mut out = BTreeMap::new();
    if df.height() == 0 || keys.iter().any(|k| !df.schema().contains(k)) {
        return Ok(out);
    }
    let cols: Vec<Vec<String>> = keys
        .iter()
        .map(|k| strs(df, k).unwrap_or_default())
        .collect();
    for i in 0..df.height() {
        *out.entry(cols.iter().map(|c| c[i].clone()).collect())
            .or_insert(0) += 1;
    }
    Ok(out)
}

/// `schedule-margin` (within the schedule + 30 s) and `traction-energy` (shown, never judged).
pub(super) fn schedule_claims(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
    let f = &ctx.f;
    let paper = ctx.paper;
    let traction = per_seed(
        &f.basic_exec,
        &SAV,
        "energy_traction_kwh",
        Agg::Mean,
        "traction",
    )?;
    for algo in ALGOS {
        let paper_within: Vec<&str> = paper
            .table4
            .rows
            .iter()
            .filter(|r| {
                r.algo(algo)
                    .is_some_and(|a| a.time_mean_s <= r.time_s + ctx.margin())
            })
            .map(|r| r.section.as_str())
            .collect();
        let paper_over: Vec<String> = SECTIONS
            .iter()
            .filter(|s| !paper_within.contains(*s))
            .map(|s| s.to_string())
            .collect();
        let mut run = 0;
        let mut over = Vec::new();
        for s in SECTIONS {
            let k = key(&[s, algo, "ssa"]);
            if let Some((ok, short)) = ctx.completes(&f.basic_exec, &SAV, &k) {
                run += 1;
                if !ok {
                    over.push(format!("{s} ({short} seeds)"));
                }
            }
        }
        rows.push(ClaimRow {
            id: "schedule-margin",
            scope: format!(
                "{} basic: every execution episode within the schedule + 30 s",
                label(algo, "ssa")
            ),
            paper: format!(
                "its means within in {} of 16 sections; over: {}",
                paper_within.len(),
                list(&paper_over)
            ),
            ours: if run == 0 {
                NOT_RUN.into()
            } else {
                format!(
                    "within in {} of {run} sections; not in: {}",
                    run - over.len(),
                    list(&over)
                )
            },
            verdict: if run == 0 {
                NOT_RUN.into()
            } else if over.is_empty() {
                HOLDS.into()
            } else {
                format!("{DOES_NOT_HOLD} in {} of {run} sections", over.len())
            },
        });
        // traction-energy: shown, never judged.
        let mut below = 0;
        let mut n = 0;
        for s in SECTIONS {
            let recorded = ctx
                .refs
                .iter()
                .find(|r| r.section == s)
                .and_then(|r| r.recorded_traction_kwh);
            if let (Some(v), Some(rec)) = (
                traction
                    .get(&key(&[s, algo, "ssa"]))
                    .and_then(SeedValues::mean),
                recorded,
            ) {
                n += 1;
                below += usize::from(v < rec);
            }
        }
        let paper_below = paper
            .table4
            .rows
            .iter()
            .filter(|r| {
                r.algo(algo)
                    .is_some_and(|a| a.energy_mean_kwh < r.energy_kwh)
            })
            .count();
        rows.push(ClaimRow {
            id: "traction-energy",
            scope: format!("{} energy against the recorded run", label(algo, "ssa")),
            paper: format!(
                "simulation energy below the recorded energy in {paper_below} of 16 sections"
            ),
            ours: if n == 0 {
                NOT_RUN.into()
            } else {
                format!(
                    "traction energy below the line's recorded traction energy in {below} of {n} \
                     sections (see optimality-gap for ours against the DP optimum)"
                )
            },
            verdict: if traction.keys().any(|k| k[1] == algo && k[2] == "ssa") {
                ENERGY_NOT_COMPARABLE.into()
            } else {
                NOT_RUN.into()
            },
        });
    }
    Ok(())
}
