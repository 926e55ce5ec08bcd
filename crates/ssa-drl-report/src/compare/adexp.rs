//! `paper-vs-ours-adexp` (`fig:Adexp`): each additional-learner structure of mu-hat against the
//! unchanged one (learner = same) on the same seeds, "differs much" by [`SAME_TREND_PCC`]; and
//! the claim it decides: `additional-learner`.

use std::collections::BTreeMap;

use polars::prelude::*;

use super::claims::{list, ClaimRow};
use super::seeds::{per_seed, Agg, Keyed, SeedValues};
use super::{
    fmt2, is_paper_run, key, polars_err, section_cols, yes_no, Context, DOES_NOT_HOLD, HOLDS,
    NOT_RUN, STATS_NOTE, UNDECIDED,
};
use crate::load::filter_eq;
use crate::stats::pcc;
use crate::table::Table;
use crate::tables::{label, section_order};
use crate::trace::{first_episodes, per_episode};
use crate::ReportError;

/// A speed profile whose PCC with the unchanged structure's is below this "differs much"
/// (fig:Adexp gives no number; this is the paper's robustness bound for "the same trend").
pub const SAME_TREND_PCC: f64 = 0.985;

/// Per (section, algo, variant): structures compared, how many differ much, how many executed
/// mu-hat, and the differing ones.
pub(super) type AdexpSummaries = BTreeMap<Vec<String>, AdexpSummary>;

#[derive(Debug, Clone, Default)]
pub(super) struct AdexpSummary {
    compared: usize,
    differing: Vec<String>,
    mu_hat: usize,
}

/// The adexp table and, per (section, algo, variant), how many structures differ much.
pub(super) fn adexp(ctx: &Context) -> Result<Result<(Table, AdexpSummaries), String>, ReportError> {
    let f = &ctx.f;
    if f.ablation_episodes.height() == 0 {
        return Ok(Err("no episodes of the ablation experiment".into()));
    }
    if !f.ablation_episodes.schema().contains("learner") {
        return Ok(Err(
            "the ablation episodes have no learner (partition or column)".into(),
        ));
    }
    let keys = ["section", "algo", "variant", "learner"];
    let exec = filter_eq(&f.ablation_episodes, &[("phase", "execution")])?;
    let time = per_seed(&exec, &keys, "running_time_s", Agg::Mean, "adexp time")?;
    let energy = per_seed(&exec, &keys, "energy_net_kwh", Agg::Mean, "adexp energy")?;
    let mu_hat = if exec.schema().contains("deployed_policy") {
        let flag = exec
            .clone()
            .lazy()
            .with_column(
                col("deployed_policy")
                    .cast(DataType::String)
                    .eq(lit("mu-hat"))
                    .cast(DataType::Float64)
                    .alias("__mu_hat"),
            )
            .collect()
            .map_err(polars_err("adexp deployed policy"))?;
        Some(per_seed(
            &flag,
            &keys,
            "__mu_hat",
            Agg::Min,
            "adexp mu-hat",
        )?)
    } else {
        None
    };
    let first = per_episode(&f.ablation_steps, &keys);
    let first = first_episodes(&first);
    let mut t = Table::new(
        "paper-vs-ours-adexp",
        "fig:Adexp beside ours: each additional-learner structure against the unchanged one \
         (learner = same) on the same seeds",
        [
            "Section",
            "Direction",
            "Algorithm",
            "In the paper",
            "Learner",
            "Seeds",
            "Executed by",
            "Speed PCC with same (min over seeds)",
            "Time (s)",
            "Net energy (kWh)",
            "Time vs same (%)",
            "Energy vs same (%)",
            "Differs much",
        ]
        .map(String::from)
        .to_vec(),
    );
    let mut summary = AdexpSummaries::new();
    let mut ordered: Vec<&Vec<String>> = time.keys().collect();
    let learner_rank = |l: &str| {
        ctx.paper
            .ablation
            .learners
            .iter()
            .position(|x| x == l)
            .map_or(if l == "same" { 0 } else { usize::MAX }, |i| i + 1)
    };
    ordered.sort_by_key(|k| {
        (
            section_order(&k[0]),
            label(&k[1], &k[2]),
            learner_rank(&k[3]),
            k[3].clone(),
        )
    });
    for k in ordered {
        let base = key(&[k[0].as_str(), k[1].as_str(), k[2].as_str(), "same"]);
        let mut row: Vec<String> = section_cols(&k[0]).to_vec();
        row.push(label(&k[1], &k[2]));
        row.push(yes_no(is_paper_run(&ctx.paper.ablation.runs, &k[0], &k[1])));
        row.push(k[3].clone());
        let tv = &time[k];
        row.push(tv.n().to_string());
        let executed = match mu_hat.as_ref().and_then(|m| m.get(k)) {
            Some(m) => {
                let n = m.0.iter().filter(|x| **x >= 1.0).count();
                format!("mu-hat in {n} of {} seeds", m.n())
            }
            None => "—".into(),
        };
        let mu_hat_seeds = mu_hat
            .as_ref()
            .and_then(|m| m.get(k))
            .map_or(0, |m| m.0.iter().filter(|x| **x >= 1.0).count());
        row.push(executed);
        // Speed PCC with `same`, seed by seed (keys of `first` end in the seed).
        let pccs: Vec<f64> = first
            .iter()
            .filter(|(fk, _)| fk[..4] == k[..])
            .filter_map(|(fk, tr)| {
                let mut b = base.clone();
                b.push(fk[4].clone());
                let other = first.get(&b)?;
                Some(pcc(&other.v_kmh, &tr.v_kmh).unwrap_or(f64::NAN))
            })
            .collect();
        let min_pcc = pccs
            .iter()
            .map(|x| if x.is_nan() { f64::NEG_INFINITY } else { *x })
            .reduce(f64::min);
        let is_base = k[3] == "same";
        row.push(match (is_base, min_pcc) {
            (true, _) => "1 (reference)".into(),
            (false, Some(p)) if p.is_finite() => format!("{p:.4}"),
            (false, Some(_)) => "undefined".into(),
            (false, None) => "— (no same)".into(),
        });
        let ev = energy.get(k).cloned().unwrap_or_default();
        row.push(tv.fmt());
        row.push(ev.fmt());
        let rel = |v: &SeedValues, all: &Keyed| -> String {
            let (Some(m), Some(b)) = (v.mean(), all.get(&base).and_then(SeedValues::mean)) else {
                return "—".into();
            };
            fmt2(Some((m - b) / b.abs() * 100.0))
        };
        row.push(rel(tv, &time));
        row.push(rel(&ev, &energy));
        let differs = !is_base && min_pcc.is_some_and(|p| p < SAME_TREND_PCC);
        row.push(if is_base {
            "—".into()
        } else if min_pcc.is_none() {
            NOT_RUN.into()
        } else {
            yes_no(differs)
        });
        let s = summary.entry(k[..3].to_vec()).or_default();
        if !is_base && min_pcc.is_some() {
            s.compared += 1;
            s.mu_hat += usize::from(mu_hat_seeds > 0);
            if differs {
                s.differing.push(k[3].clone());
            }
        }
        t.rows.push(row);
    }
    t.notes = vec![
        STATS_NOTE.into(),
        format!(
            "Differs much: the speed profile's PCC with the unchanged structure's (same seed; \
             first execution episode) is below {SAME_TREND_PCC} (fig:Adexp gives no number; \
             this is the paper's robustness bound for the same trend)."
        ),
        "Executed by: whether mu-hat passed the deployment check and executed; where the actor \
         executes, the structure of mu-hat cannot change the execution."
            .into(),
    ];
    Ok(Ok((t, summary)))
}

/// `additional-learner`: no more structures differ much than the paper found.
pub(super) fn adexp_claim(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
    let ab = &ctx.paper.ablation;
    let summary = match adexp(ctx)? {
        Ok((_, s)) => s,
        Err(_) => BTreeMap::new(),
    };
    let mut any = false;
    for (k, s) in &summary {
        any = true;
        let allowed = ab.differing.get(&k[1]).copied();
        let paper_run = ab.runs.iter().find(|r| r.algo == k[1]);
        let paper = match (allowed, paper_run) {
            (Some(n), Some(r)) => format!(
                "{} {}: {n} of {} structures differ much{}",
                r.section,
                label(&r.algo, "ssa"),
                ab.learners.len(),
                ab.differing_named
                    .get(&k[1])
                    .filter(|v| !v.is_empty())
                    .map_or(String::new(), |v| format!(" ({})", v.join("; ")))
            ),
            _ => "—".into(),
        };
        let verdict = if s.compared == 0 {
            format!("{NOT_RUN}: no structure beside learner = same")
        } else if s.mu_hat == 0 {
            format!("{UNDECIDED}: mu-hat executed in no cell (the actor did; the structure cannot matter)")
        } else {
            match allowed {
                Some(n) if s.differing.len() <= n as usize => HOLDS.into(),
                Some(n) => format!(
                    "{DOES_NOT_HOLD}: {} differ (the paper: {n})",
                    s.differing.len()
                ),
                None => UNDECIDED.into(),
            }
        };
        rows.push(ClaimRow {
            id: "additional-learner",
            scope: format!("{} {}: structures of mu-hat", k[0], label(&k[1], &k[2])),
            paper,
            ours: format!(
                "{} of {} structures differ much (speed PCC < {SAME_TREND_PCC}): {}; mu-hat \
                 executed in {} of {}",
                s.differing.len(),
                s.compared,
                list(&s.differing),
                s.mu_hat,
                s.compared
            ),
            verdict,
        });
    }
    if !any {
        rows.push(ClaimRow {
            id: "additional-learner",
            scope: "structures of mu-hat (section 4)".into(),
            paper: format!(
                "SSA-DDPG: {} of 6 differ much; SSA-SAC: {} of 6",
                ab.differing.get("ddpg").copied().unwrap_or(0),
                ab.differing.get("sac").copied().unwrap_or(0)
            ),
            ours: NOT_RUN.into(),
            verdict: NOT_RUN.into(),
        });
    }
    Ok(())
}
