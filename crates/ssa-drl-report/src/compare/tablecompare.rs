//! `paper-vs-ours-tablecompare`: the paper's `tablecompare` (mean protect times per episode of
//! SSA-DRL and Shield-DRL, and their comparison) beside ours with a signed reduction; and the
//! claims it decides: `fewer-protects`, `max-decline`, `least-decline`,
//! `shield-above-ssa-any-algo`.

use super::claims::{list, ClaimRow};
use super::seeds::{per_seed, Agg, Keyed, SeedValues};
use super::{
    fmt2, key, section_cols, Context, Frames, DOES_NOT_HOLD, FIGURE, HOLDS, NOT_RUN, STATS_NOTE,
};
use crate::paper::{ALGOS, PHASES, SECTIONS};
use crate::stats::decline_percent;
use crate::table::Table;
use crate::tables::label;
use crate::ReportError;

/// SSA-DRL and Shield-DRL mean protect times (per-seed) for (section, algo, phase).
struct Protects {
    by: Keyed,
}

impl Protects {
    fn new(f: &Frames) -> Result<Protects, ReportError> {
        Ok(Protects {
            by: per_seed(
                &f.basic,
                &["section", "algo", "variant", "phase"],
                "interventions",
                Agg::Mean,
                "protect times",
            )?,
        })
    }

    fn get(&self, section: &str, algo: &str, variant: &str, phase: &str) -> Option<&SeedValues> {
        self.by.get(&key(&[section, algo, variant, phase]))
    }

    /// Both variants' values where both ran.
    fn pair(&self, section: &str, algo: &str, phase: &str) -> Option<(&SeedValues, &SeedValues)> {
        Some((
            self.get(section, algo, "ssa", phase)?,
            self.get(section, algo, "shield", phase)?,
        ))
    }
}

/// The signed reduction and the verdict on "SSA-DRL protects less often than Shield-DRL".
fn protect_verdict(ssa: &SeedValues, sh: &SeedValues) -> (Option<f64>, String) {
    let (s, h) = (
        ssa.mean().unwrap_or(f64::NAN),
        sh.mean().unwrap_or(f64::NAN),
    );
    let reduction = decline_percent(s, h);
    let mut verdict = if s < h {
        HOLDS.to_string()
    } else if s > h {
        format!("{DOES_NOT_HOLD}: SSA-DRL protects more")
    } else {
        format!("{DOES_NOT_HOLD}: equal protect times")
    };
    if let Some(se) = ssa.two_se(sh) {
        if (s - h).abs() <= se {
            verdict += " (within 2 standard errors)";
        }
    }
    (reduction, verdict)
}

fn phase_name(phase: &str) -> &'static str {
    if phase == "training" {
        "Train"
    } else {
        "Execution"
    }
}

/// tablecompare beside ours, one row per section, phase and algorithm.
pub(super) fn tablecompare(ctx: &Context) -> Result<Table, ReportError> {
    let pr = Protects::new(&ctx.f)?;
    let mut t = Table::new(
        "paper-vs-ours-tablecompare",
        "tablecompare beside ours: mean protect times per episode of SSA-DRL and Shield-DRL, the \
         paper's comparison and our signed reduction",
        [
            "Section",
            "Direction",
            "Process",
            "Algorithm",
            "Seeds",
            "SSA-DRL paper",
            "Sh-DRL paper",
            "Comparison (%) paper",
            "SSA-DRL ours",
            "Sh-DRL ours",
            "Reduction (%) ours",
            "Verdict: SSA-DRL protects less",
        ]
        .map(String::from)
        .to_vec(),
    );
    let inconsistent = &ctx.paper.notes.inconsistent_comparisons;
    for section in SECTIONS {
        for phase in PHASES {
            let p = ctx
                .paper
                .tablecompare_row(section, phase)
                .expect("checked complete");
            for algo in ALGOS {
                let pp = p.algo(algo).expect("sac and ddpg");
                let mut row: Vec<String> = section_cols(section).to_vec();
                row.push(phase_name(phase).into());
                row.push(algo.to_uppercase());
                let noted = inconsistent
                    .iter()
                    .any(|n| n.section == section && n.phase == phase && n.algo == algo);
                let comparison = if noted {
                    format!("{:.2} (sic)", pp.comparison_percent)
                } else {
                    format!("{:.2}", pp.comparison_percent)
                };
                match pr.pair(section, algo, phase) {
                    Some((ssa, sh)) => {
                        let (reduction, verdict) = protect_verdict(ssa, sh);
                        let n = if ssa.n() == sh.n() {
                            ssa.n().to_string()
                        } else {
                            format!("{}/{}", ssa.n(), sh.n())
                        };
                        row.extend([
                            n,
                            format!("{:.2}", pp.ssa),
                            format!("{:.2}", pp.shield),
                            comparison,
                            ssa.fmt(),
                            sh.fmt(),
                            fmt2(reduction),
                            verdict,
                        ]);
                    }
                    None => row.extend([
                        "0".into(),
                        format!("{:.2}", pp.ssa),
                        format!("{:.2}", pp.shield),
                        comparison,
                        pr.get(section, algo, "ssa", phase)
                            .map_or(NOT_RUN.into(), SeedValues::fmt),
                        pr.get(section, algo, "shield", phase)
                            .map_or(NOT_RUN.into(), SeedValues::fmt),
                        "—".into(),
                        NOT_RUN.into(),
                    ]),
                }
                t.rows.push(row);
            }
        }
    }
    t.notes = vec![
        STATS_NOTE.into(),
        format!(
            "The paper's comparison is {}; our reduction is (|Sh-DRL| - |SSA-DRL|) / |Sh-DRL| x \
             100, signed: negative where SSA-DRL protects more (the absolute value hides that).",
            ctx.paper.tablecompare.formula
        ),
        "(sic): a published comparison that its own row's protect times do not give (beyond \
         rounding)."
            .into(),
        "\"within 2 standard errors\": the difference of the means is at most twice its standard \
         error over seeds (not resolved by the seeds run)."
            .into(),
    ];
    Ok(t)
}

/// The protect-time claims: `fewer-protects`, `max-decline`, `least-decline`,
/// `shield-above-ssa-any-algo`.
pub(super) fn protect_claims(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
    let pr = Protects::new(&ctx.f)?;
    let paper = ctx.paper;
    // fewer-protects, per algorithm and phase.
    for algo in ALGOS {
        for phase in PHASES {
            let mut run = 0;
            let mut worse = Vec::new();
            let published: Vec<f64> = SECTIONS
                .iter()
                .filter_map(|s| paper.tablecompare_row(s, phase))
                .filter_map(|r| r.algo(algo))
                .map(|p| p.comparison_percent)
                .collect();
            for s in SECTIONS {
                if let Some((ssa, sh)) = pr.pair(s, algo, phase) {
                    run += 1;
                    let (reduction, verdict) = protect_verdict(ssa, sh);
                    if verdict.starts_with(DOES_NOT_HOLD) {
                        worse.push(format!("{s} ({} %)", fmt2(reduction)));
                    }
                }
            }
            rows.push(ClaimRow {
                id: "fewer-protects",
                scope: format!(
                    "{} vs {}: {phase}",
                    label(algo, "ssa"),
                    label(algo, "shield")
                ),
                paper: format!(
                    "comparison positive in {} of 16 sections (min {:.2} %)",
                    published.iter().filter(|p| **p > 0.0).count(),
                    published.iter().copied().fold(f64::INFINITY, f64::min)
                ),
                ours: if run == 0 {
                    NOT_RUN.into()
                } else {
                    format!(
                        "SSA-DRL below Sh-DRL in {} of {run} sections; not in: {}",
                        run - worse.len(),
                        list(&worse)
                    )
                },
                verdict: if run == 0 {
                    NOT_RUN.into()
                } else if worse.is_empty() {
                    HOLDS.into()
                } else {
                    format!("{DOES_NOT_HOLD} in {} of {run} sections", worse.len())
                },
            });
        }
    }
    // max-decline and least-decline: figures per phase.
    let max_c = paper.claim("max-decline");
    for phase in PHASES {
        let mut ours: Vec<(f64, String)> = Vec::new();
        for s in SECTIONS {
            for algo in ALGOS {
                if let Some((ssa, sh)) = pr.pair(s, algo, phase) {
                    if let Some(r) = decline_percent(
                        ssa.mean().unwrap_or(f64::NAN),
                        sh.mean().unwrap_or(f64::NAN),
                    ) {
                        ours.push((r, format!("{s} {}", algo.to_uppercase())));
                    }
                }
            }
        }
        let best = ours
            .iter()
            .cloned()
            .reduce(|a, b| if b.0 > a.0 { b } else { a });
        let worst = ours
            .iter()
            .cloned()
            .reduce(|a, b| if b.0 < a.0 { b } else { a });
        rows.push(ClaimRow {
            id: "max-decline",
            scope: format!("largest reduction: {phase}"),
            paper: format!(
                "{:.2} %",
                max_c.values.get(phase).copied().unwrap_or(f64::NAN)
            ),
            ours: best.map_or(NOT_RUN.into(), |(r, at)| format!("{r:.2} % ({at})")),
            verdict: if ours.is_empty() {
                NOT_RUN.into()
            } else {
                FIGURE.into()
            },
        });
        let least = paper.claim("least-decline");
        let exceptions: Vec<String> = least
            .exceptions
            .iter()
            .filter(|e| e.phase == phase)
            .map(|e| {
                let smallest = ALGOS
                    .iter()
                    .filter_map(|a| paper.tablecompare_row(&e.section, phase)?.algo(a))
                    .map(|p| p.comparison_percent)
                    .fold(f64::INFINITY, f64::min);
                format!("{} ({smallest:.2} %)", e.section)
            })
            .collect();
        rows.push(ClaimRow {
            id: "least-decline",
            scope: format!("smallest reduction: {phase}"),
            paper: format!("the exception: {}", list(&exceptions)),
            ours: worst.map_or(NOT_RUN.into(), |(r, at)| format!("{r:.2} % ({at})")),
            verdict: if ours.is_empty() {
                NOT_RUN.into()
            } else {
                FIGURE.into()
            },
        });
    }
    // shield-above-ssa-any-algo: max over algorithms of SSA-DRL below min of Sh-DRL.
    let mut run = 0;
    let mut exceptions = Vec::new();
    for s in SECTIONS {
        for phase in PHASES {
            let pairs: Vec<_> = ALGOS.iter().filter_map(|a| pr.pair(s, a, phase)).collect();
            if pairs.len() < ALGOS.len() {
                continue;
            }
            run += 1;
            let ssa_max = pairs
                .iter()
                .filter_map(|p| p.0.mean())
                .fold(f64::NEG_INFINITY, f64::max);
            let sh_min = pairs
                .iter()
                .filter_map(|p| p.1.mean())
                .fold(f64::INFINITY, f64::min);
            if ssa_max >= sh_min {
                exceptions.push(format!("{s} {phase} (SSA {ssa_max:.2} vs Sh {sh_min:.2})"));
            }
        }
    }
    let paper_exc: Vec<String> = paper
        .claim("shield-above-ssa-any-algo")
        .exceptions
        .iter()
        .map(|e| format!("{} {}", e.section, e.phase))
        .collect();
    rows.push(ClaimRow {
        id: "shield-above-ssa-any-algo",
        scope: "max(SSA-SAC; SSA-DDPG) below min(Sh-SAC; Sh-DDPG) per section and phase".into(),
        paper: format!(
            "all but one: the text names {}; {}",
            list(&paper_exc),
            paper.notes.shield_above_exception
        ),
        ours: if run == 0 {
            NOT_RUN.into()
        } else {
            format!(
                "{} of {run}; exceptions: {}",
                run - exceptions.len(),
                list(&exceptions)
            )
        },
        verdict: match (run, exceptions.len()) {
            (0, _) => NOT_RUN.into(),
            (_, 0) => HOLDS.into(),
            (_, 1) => format!("{HOLDS}: one exception as the paper allows"),
            (_, n) => format!("{DOES_NOT_HOLD}: {n} exceptions"),
        },
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_protect_verdict_is_signed_and_says_when_the_seeds_do_not_resolve_it() {
        let (r, verdict) =
            protect_verdict(&SeedValues(vec![12.0, 14.0]), &SeedValues(vec![10.0, 10.0]));
        assert_eq!(r, Some(-30.0));
        assert!(verdict.starts_with(DOES_NOT_HOLD), "{verdict}");
        assert!(!verdict.contains("standard errors"), "{verdict}");
        let (_, close) =
            protect_verdict(&SeedValues(vec![9.0, 11.0]), &SeedValues(vec![10.0, 12.0]));
        assert_eq!(close, "holds (within 2 standard errors)");
    }
}
