//! `paper-vs-ours-robustness` (`fig:robustnessv`): the PCC of every disturbed execution episode's
//! speed, action and acceleration with the original (epsilon_r = 0) run of the same seed,
//! against the paper's bounds; and the claim it decides: `robustness-pcc`.

use std::collections::{BTreeMap, BTreeSet};

use super::claims::{list, ClaimRow};
use super::{
    fmt2, is_paper_run, num, section_cols, yes_no, Context, DOES_NOT_HOLD, HOLDS, NOT_RUN,
};
use crate::stats::{mean_std, pcc};
use crate::table::Table;
use crate::tables::{label, section_order};
use crate::trace::{first_episodes, per_episode, SpeedTrace, QUANTITIES};
use crate::ReportError;

/// The smallest PCC per quantity over every disturbed episode, where it was found.
#[derive(Debug, Clone)]
pub struct PccMin {
    pub value: f64,
    pub at: String,
}

/// The seeds of a disturbed cell and its episodes' PCCs per quantity.
type CellPccs = (BTreeSet<String>, [Vec<f64>; 3]);

/// Robustness summary: per quantity, the minimum PCC over all disturbed episodes.
pub(super) type RobustnessSummary = BTreeMap<&'static str, (PccMin, usize, usize)>;

/// The robustness table and, per quantity, the smallest PCC over every disturbed episode.
pub(super) fn robustness(
    ctx: &Context,
) -> Result<Result<(Table, RobustnessSummary), String>, ReportError> {
    let df = &ctx.f.robustness_steps;
    if df.height() == 0 {
        return Ok(Err("no execution steps of the robustness experiment".into()));
    }
    if !df.schema().contains("epsilon_r") || !df.schema().contains("delta_r") {
        return Ok(Err(
            "the robustness steps have no epsilon_r / delta_r".into()
        ));
    }
    // keys: section, algo, variant, epsilon_r, delta_r (+ seed, episode from `per_episode`).
    let keys = ["section", "algo", "variant", "epsilon_r", "delta_r"];
    let all = per_episode(df, &keys);
    let is_zero = |v: &str| v.parse::<f64>() == Ok(0.0);
    let originals: BTreeMap<Vec<String>, &SpeedTrace> = first_episodes(&all)
        .into_iter()
        .filter(|(k, _)| is_zero(&k[3]) && is_zero(&k[4]))
        .map(|(k, t)| {
            (
                vec![k[0].clone(), k[1].clone(), k[2].clone(), k[5].clone()],
                t,
            )
        })
        .collect();
    let bounds = &ctx.paper.robustness.pcc_above;
    // (section, algo, variant, eps, delta) -> per quantity PCCs over seeds x episodes.
    let mut cells: BTreeMap<Vec<String>, CellPccs> = BTreeMap::new();
    for (k, t) in &all {
        if is_zero(&k[3]) {
            continue;
        }
        let Some(orig) = originals.get(&vec![
            k[0].clone(),
            k[1].clone(),
            k[2].clone(),
            k[5].clone(),
        ]) else {
            continue;
        };
        let e = cells.entry(k[..5].to_vec()).or_default();
        e.0.insert(k[5].clone());
        for (i, q) in QUANTITIES.iter().enumerate() {
            e.1[i].push(pcc(orig.quantity(q), t.quantity(q)).unwrap_or(f64::NAN));
        }
    }
    if cells.is_empty() {
        return Ok(Err(
            "no robustness cell has both an original run (epsilon_r = 0) and a disturbed one"
                .into(),
        ));
    }
    let mut header: Vec<String> = [
        "Section",
        "Direction",
        "Algorithm",
        "In the paper",
        "epsilon_r",
        "delta_r",
        "Seeds",
        "Episodes",
    ]
    .map(String::from)
    .to_vec();
    for q in QUANTITIES {
        header.push(format!("PCC {q} min (paper: above {})", bounds[q]));
        header.push(format!("PCC {q} mean"));
    }
    header.push("Verdict: PCCs above the paper's bounds".into());
    let mut t = Table::new(
        "paper-vs-ours-robustness",
        "fig:robustnessv beside ours: PCC of every disturbed execution episode's speed, action \
         and acceleration with the original (epsilon_r = 0) run of the same seed",
        header,
    );
    let mut summary: RobustnessSummary = BTreeMap::new();
    let mut ordered: Vec<(&Vec<String>, _)> = cells.iter().collect();
    ordered.sort_by(|a, b| {
        let key = |k: &Vec<String>| {
            (
                section_order(&k[0]),
                label(&k[1], &k[2]),
                k[3].parse::<f64>().unwrap_or(0.0).to_bits(),
                k[4].parse::<f64>().unwrap_or(0.0).to_bits(),
            )
        };
        key(a.0).cmp(&key(b.0))
    });
    for (k, (seeds, pccs)) in ordered {
        let mut row: Vec<String> = section_cols(&k[0]).to_vec();
        row.push(label(&k[1], &k[2]));
        row.push(yes_no(is_paper_run(
            &ctx.paper.robustness.runs,
            &k[0],
            &k[1],
        )));
        row.push(num(&k[3]));
        row.push(num(&k[4]));
        row.push(seeds.len().to_string());
        row.push(pccs[0].len().to_string());
        let mut below = Vec::new();
        for (i, q) in QUANTITIES.iter().enumerate() {
            let v = &pccs[i];
            // An undefined PCC (a constant sequence) counts as the worst case.
            let min = v
                .iter()
                .map(|x| if x.is_nan() { f64::NEG_INFINITY } else { *x })
                .fold(f64::INFINITY, f64::min);
            let finite: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            row.push(if min.is_finite() {
                format!("{min:.4}")
            } else {
                "undefined".into()
            });
            row.push(fmt2(mean_std(&finite).map(|m| m.0)));
            if min <= bounds[*q] {
                below.push(format!(
                    "{q} {}",
                    if min.is_finite() {
                        format!("{min:.4}")
                    } else {
                        "undefined".into()
                    }
                ));
            }
            let at = format!(
                "{} {} eps_r {} delta_r {}",
                k[0],
                label(&k[1], &k[2]),
                num(&k[3]),
                num(&k[4])
            );
            let n_below = v.iter().filter(|x| x.is_nan() || **x <= bounds[*q]).count();
            let e = summary.entry(*q).or_insert((
                PccMin {
                    value: f64::INFINITY,
                    at: String::new(),
                },
                0,
                0,
            ));
            if min < e.0.value {
                e.0 = PccMin { value: min, at };
            }
            e.1 += v.len();
            e.2 += n_below;
        }
        row.push(if below.is_empty() {
            HOLDS.into()
        } else {
            format!("{DOES_NOT_HOLD}: {}", below.join("; "))
        });
        t.rows.push(row);
    }
    t.notes = vec![
        "Every disturbed execution episode is compared with the original run of its seed (the \
         original is deterministic: its episodes are copies); min and mean over seeds and \
         episodes."
            .into(),
        "Sequences as fig:robustnessv draws them: speed at the start and at every step's end \
         (km/h), the executed action and the acceleration per distance step; a PCC over the \
         common length."
            .into(),
    ];
    Ok(Ok((t, summary)))
}

/// `robustness-pcc`: every disturbed episode's PCCs above the paper's bounds.
pub(super) fn robustness_claim(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
    let bounds = &ctx.paper.robustness.pcc_above;
    let runs: Vec<String> = ctx
        .paper
        .robustness
        .runs
        .iter()
        .map(|r| format!("{} {}", r.section, label(&r.algo, "ssa")))
        .collect();
    let summary = match robustness(ctx)? {
        Ok((_, s)) => Some(s),
        Err(_) => None,
    };
    for q in QUANTITIES {
        let (ours, verdict) = match summary.as_ref().and_then(|s| s.get(q)) {
            None => (NOT_RUN.to_string(), NOT_RUN.to_string()),
            Some((min, n, below)) => (
                format!(
                    "min {} ({}) over {n} disturbed episodes; {below} at or below the bound",
                    if min.value.is_finite() {
                        format!("{:.4}", min.value)
                    } else {
                        "undefined".into()
                    },
                    min.at
                ),
                if *below == 0 {
                    HOLDS.into()
                } else {
                    format!("{DOES_NOT_HOLD} in {below} of {n} episodes")
                },
            ),
        };
        rows.push(ClaimRow {
            id: "robustness-pcc",
            scope: format!("PCC of the {q} sequence: every robustness cell"),
            paper: format!("above {} ({})", bounds[q], list(&runs)),
            ours,
            verdict,
        });
    }
    Ok(())
}
