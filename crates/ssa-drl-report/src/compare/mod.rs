//! `paper-vs-ours`: the paper's published numbers ([`crate::paper`]) beside ours, and each of its
//! claims beside a verdict computed from our results with the numbers that decide it. One file
//! per table, each with the claims that table decides:
//!
//! - [`table4`] (`table4`): time, schedule, energy against the DP optimum, overspeed; the claims
//!   `zero-overspeed`, `schedule-margin`, `traction-energy`;
//! - [`tablecompare`] (`tablecompare`): protect times of SSA-DRL and Shield-DRL; the claims
//!   `fewer-protects`, `max-decline`, `least-decline`, `shield-above-ssa-any-algo`;
//! - [`table5`] (`table5`): transferability of the section-8 actors; `transferability`,
//!   `noise-test`;
//! - [`robustness`] (`fig:robustnessv`): the PCCs against the paper's bounds; `robustness-pcc`;
//! - [`adexp`] (`fig:Adexp`): each additional-learner structure against the unchanged one;
//!   `additional-learner`;
//! - [`claims`]: the `paper-vs-ours` table, one row per claim (and scope): what the paper says,
//!   our deciding numbers, the verdict (`holds`, `does not hold`, `holds in part`, `not run`,
//!   `not comparable`, `undecided`, or `a figure` for a number that states nothing to check);
//! - [`optimality`]: `optimality-gap`, every controller's net energy against the DP optimum at its
//!   own running time (the optima come from the caller: [`optimum_targets`] says which to compute).
//!
//! This file holds what they share: the verdict words, the frames read from the results
//! (`Frames`), the `Context` every table is a function of, and the entry point [`write_all`].
//!
//! Statistics ([`seeds`]): each seed's episodes are averaged first (the execution episodes of a
//! deterministic policy on the deterministic environment are identical copies), then mean ± std
//! (ddof 1) over seeds; the number of seeds is a column. A claim whose experiment is absent from
//! the results says `not run`, never a verdict.

mod adexp;
mod claims;
mod optimality;
mod robustness;
mod seeds;
mod table4;
mod table5;
mod tablecompare;

use polars::prelude::*;

use crate::load::filter_eq;
use crate::paper::{PaperResults, Run};
use crate::table::Table;
use crate::tables::{split_section, NOISE_PHASE};
use crate::{Options, Outcome, ReportError, Results, SectionRef};
use seeds::{per_seed, Agg};

pub use adexp::SAME_TREND_PCC;
pub use optimality::{optimum_targets, time_limit, OptimumAt, OptimumTarget, OptimumValue};
pub use robustness::PccMin;
pub use seeds::SeedValues;
pub use table5::{paper_rule_transferable, FAR_LESS_RATIO};

pub const HOLDS: &str = "holds";
pub const HOLDS_IN_PART: &str = "holds in part";
pub const DOES_NOT_HOLD: &str = "does not hold";
pub const NOT_RUN: &str = "not run";
pub const NOT_COMPARABLE: &str = "not comparable";
pub const UNDECIDED: &str = "undecided";
pub const FIGURE: &str = "a figure: no verdict";

/// The note under every table with seed statistics.
const STATS_NOTE: &str = "Ours: each seed's episodes are averaged first (execution episodes of a \
     deterministic policy on the deterministic environment are identical copies), then mean ± \
     std (ddof 1) over seeds; Seeds = how many; a single seed shows its value alone.";

/// Wraps a polars error with what was being computed.
fn polars_err(what: &str) -> impl FnOnce(PolarsError) -> ReportError + '_ {
    move |source| ReportError::Polars {
        what: what.to_string(),
        source,
    }
}

/// A map key from string slices.
fn key(parts: &[&str]) -> Vec<String> {
    parts.iter().map(|s| s.to_string()).collect()
}

/// Two decimals, or "—" for none or a non-finite value.
fn fmt2(v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.2}"),
        _ => "—".into(),
    }
}

fn yes_no(b: bool) -> String {
    if b { "yes" } else { "no" }.into()
}

/// The Section and Direction columns of a section id.
fn section_cols(section: &str) -> [String; 2] {
    let (num, dir) = split_section(section);
    [num, dir]
}

/// The frames the comparisons read, filtered once from the results.
struct Frames {
    /// Basic episodes, every phase.
    basic: DataFrame,
    basic_exec: DataFrame,
    transfer_exec: DataFrame,
    transfer_noise: DataFrame,
    /// SSA episodes of the other experiments (every phase).
    other_ssa: DataFrame,
    robustness_steps: DataFrame,
    ablation_episodes: DataFrame,
    ablation_steps: DataFrame,
}

impl Frames {
    fn new(data: &Results) -> Result<Frames, ReportError> {
        let empty = DataFrame::empty();
        let ep = data.episodes.as_ref().unwrap_or(&empty);
        let st = data.steps.as_ref().unwrap_or(&empty);
        let basic = filter_eq(ep, &[("experiment", "basic")])?;
        let other_ssa = if ep.schema().contains("experiment") && ep.schema().contains("variant") {
            ep.clone()
                .lazy()
                .filter(
                    col("experiment")
                        .cast(DataType::String)
                        .neq(lit("basic"))
                        .and(col("variant").cast(DataType::String).eq(lit("ssa"))),
                )
                .collect()
                .map_err(polars_err("the other experiments' SSA episodes"))?
        } else {
            ep.clear()
        };
        Ok(Frames {
            basic_exec: filter_eq(&basic, &[("phase", "execution")])?,
            basic,
            transfer_exec: filter_eq(ep, &[("experiment", "transfer"), ("phase", "execution")])?,
            transfer_noise: filter_eq(ep, &[("experiment", "transfer"), ("phase", NOISE_PHASE)])?,
            other_ssa,
            robustness_steps: filter_eq(
                st,
                &[("experiment", "robustness"), ("phase", "execution")],
            )?,
            ablation_episodes: filter_eq(ep, &[("experiment", "ablation")])?,
            ablation_steps: filter_eq(st, &[("experiment", "ablation"), ("phase", "execution")])?,
        })
    }
}

/// Everything the tables and the claims share: the paper, the frames, the line's references
/// and the caller's optima.
struct Context<'a> {
    paper: &'a PaperResults,
    f: Frames,
    refs: &'a [SectionRef],
    optima: &'a [OptimumAt],
}

/// The keys of one controller: section, algorithm, variant.
const SAV: [&str; 3] = ["section", "algo", "variant"];

impl Context<'_> {
    /// The scheduled time of a section: the line's where given, else the paper's table4.
    fn schedule(&self, section: &str) -> Option<f64> {
        self.refs
            .iter()
            .find(|r| r.section == section)
            .map(|r| r.scheduled_time_s)
            .or_else(|| self.paper.table4_row(section).map(|r| r.time_s))
    }

    fn margin(&self) -> f64 {
        self.paper.setup.schedule_margin_s
    }

    /// Whether every execution episode of `df`'s `key` completed the plan (stopped within the
    /// schedule + 30 s): the episodes' own `schedule_met` where recorded, else the running time
    /// against [`Self::schedule`]. With how many seeds fell short.
    fn completes(&self, df: &DataFrame, keys: &[&str], key: &[String]) -> Option<(bool, usize)> {
        let met = per_seed(df, keys, "schedule_met", Agg::Min, "schedule_met").ok()?;
        if let Some(v) = met.get(key) {
            let short = v.0.iter().filter(|x| **x < 1.0).count();
            return Some((short == 0, short));
        }
        let times = per_seed(df, keys, "running_time_s", Agg::Max, "running time").ok()?;
        let limit = self.schedule(&key[0])? + self.margin();
        let v = times.get(key)?;
        let short = v.0.iter().filter(|t| **t > limit).count();
        Some((short == 0, short))
    }

    fn optimum(&self, section: &str, mean_time_s: f64) -> Option<&OptimumAt> {
        let limit = time_limit(mean_time_s);
        self.optima
            .iter()
            .find(|o| o.section == section && o.time_limit_s == limit)
    }
}

/// Builds and writes every `paper-vs-ours` table and the optimality gap.
pub fn write_all(
    data: &Results,
    options: &Options,
) -> Result<Vec<(&'static str, Outcome)>, ReportError> {
    let ctx = Context {
        paper: PaperResults::shipped(),
        f: Frames::new(data)?,
        refs: &options.references,
        optima: &options.optima,
    };
    let built: [(&'static str, Result<Table, String>); 7] = [
        ("paper-vs-ours", Ok(claims::claims(&ctx)?)),
        ("paper-vs-ours-table4", Ok(table4::table4(&ctx)?)),
        (
            "paper-vs-ours-tablecompare",
            Ok(tablecompare::tablecompare(&ctx)?),
        ),
        ("paper-vs-ours-table5", table5::table5(&ctx)?),
        (
            "paper-vs-ours-robustness",
            robustness::robustness(&ctx)?.map(|r| r.0),
        ),
        ("paper-vs-ours-adexp", adexp::adexp(&ctx)?.map(|r| r.0)),
        ("optimality-gap", optimality::optimality_gap(&ctx)?),
    ];
    crate::tables::write_built(built, options)
}

/// Whether the paper ran (section, algo) in an experiment of `runs`.
fn is_paper_run(runs: &[Run], section: &str, algo: &str) -> bool {
    runs.iter().any(|r| r.section == section && r.algo == algo)
}

/// A partition value as a number for display (`0.1`), or itself.
fn num(v: &str) -> String {
    v.parse::<f64>()
        .map(|x| format!("{x}"))
        .unwrap_or_else(|_| v.to_string())
}
