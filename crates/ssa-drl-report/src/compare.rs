//! `paper-vs-ours`: the paper's published numbers ([`crate::paper`]) beside ours, and each of its
//! claims beside a verdict computed from our results with the numbers that decide it.
//!
//! - `paper-vs-ours`: one row per claim (and scope): what the paper says, our deciding numbers,
//!   the verdict (`holds`, `does not hold`, `holds in part`, `not run`, `not comparable`,
//!   `undecided`, or `a figure` for a number that states nothing to check).
//! - `paper-vs-ours-table4`, `-tablecompare`, `-table5`: every published number of those tables
//!   beside ours; `-robustness`: the PCCs behind fig:robustnessv against the paper's bounds;
//!   `-adexp`: each additional-learner structure against the unchanged one (fig:Adexp).
//! - `optimality-gap`: every controller's net energy against the DP optimum at its own running
//!   time (the optima come from the caller: [`optimum_targets`] says which to compute).
//!
//! Statistics: each seed's episodes are averaged first (the execution episodes of a
//! deterministic policy on the deterministic environment are identical copies), then mean ± std
//! (ddof 1) over seeds; the number of seeds is a column. A claim whose experiment is absent from
//! the results says `not run`, never a verdict.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use polars::prelude::*;

use crate::load::{f64s, filter_eq, strs};
use crate::paper::{PaperResults, Run, ALGOS, PHASES, SECTIONS};
use crate::stats::{decline_percent, mean_std, pcc};
use crate::table::Table;
use crate::tables::{label, section_order, split_section, NOISE_ALGO, NOISE_PHASE};
use crate::{Options, Outcome, ReportError, Results, SectionRef};

pub const HOLDS: &str = "holds";
pub const HOLDS_IN_PART: &str = "holds in part";
pub const DOES_NOT_HOLD: &str = "does not hold";
pub const NOT_RUN: &str = "not run";
pub const NOT_COMPARABLE: &str = "not comparable";
pub const UNDECIDED: &str = "undecided";
pub const FIGURE: &str = "a figure: no verdict";

/// "Far less than the noise test" (table5's criterion) as a ratio of protect counts: the loosest
/// ratio the paper accepted as transferable (up-7: 39 / 60 = 0.65). With it and "completes the
/// plan" = stopped within the schedule + 30 s, the rule gives the paper's own verdicts on its own
/// numbers except up-7, whose 151.16 s is over 105 + 30 s (see the unit tests).
pub const FAR_LESS_RATIO: f64 = 0.65;

/// A speed profile whose PCC with the unchanged structure's is below this "differs much"
/// (fig:Adexp gives no number; this is the paper's robustness bound for "the same trend").
pub const SAME_TREND_PCC: f64 = 0.985;

/// Why the energy columns carry no verdict.
const ENERGY_NOT_COMPARABLE: &str =
    "not comparable: the paper's energies come from its authors' unpublished simulator";

const STATS_NOTE: &str = "Ours: each seed's episodes are averaged first (execution episodes of a \
     deterministic policy on the deterministic environment are identical copies), then mean ± \
     std (ddof 1) over seeds; Seeds = how many; a single seed shows its value alone.";

/// The DP optimum at a running-time limit, as the caller computed it (this crate knows no
/// simulator): `Err` says why there is none (infeasible, no line data).
#[derive(Debug, Clone, PartialEq)]
pub struct OptimumAt {
    pub section: String,
    pub time_limit_s: f64,
    pub result: Result<OptimumValue, String>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimumValue {
    pub energy_net_kwh: f64,
    pub running_time_s: f64,
}

/// An optimum the report wants: a section at a running-time limit (a controller's mean execution
/// running time over seeds, rounded to 0.1 s), and one cell folder whose `_cell.toml` holds the
/// environment settings the optimum must be computed in.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimumTarget {
    pub section: String,
    pub time_limit_s: f64,
    pub cell_dir: PathBuf,
}

/// A running time as a DP limit: rounded to 0.1 s (one solve per distinct section and limit).
pub fn time_limit(mean_s: f64) -> f64 {
    (mean_s * 10.0).round() / 10.0
}

// ---------------------------------------------------------------------------------------------
// Per-seed statistics.

/// One value per seed (in seed order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SeedValues(pub Vec<f64>);

impl SeedValues {
    pub fn n(&self) -> usize {
        self.0.len()
    }

    pub fn mean(&self) -> Option<f64> {
        mean_std(&self.0).map(|(m, _)| m)
    }

    /// Sample std over seeds; None for fewer than two.
    pub fn std(&self) -> Option<f64> {
        (self.n() >= 2).then(|| mean_std(&self.0).map(|(_, s)| s))?
    }

    pub fn max(&self) -> Option<f64> {
        self.0.iter().copied().reduce(f64::max)
    }

    pub fn min(&self) -> Option<f64> {
        self.0.iter().copied().reduce(f64::min)
    }

    pub fn sum(&self) -> f64 {
        self.0.iter().sum()
    }

    /// `mean ± std` over seeds, the value alone for one seed, `not run` for none.
    pub fn fmt(&self) -> String {
        match (self.mean(), self.std()) {
            (Some(m), Some(s)) => format!("{m:.2} ± {s:.2}"),
            (Some(m), None) => format!("{m:.2}"),
            _ => NOT_RUN.into(),
        }
    }

    /// Two standard errors of the difference of two means (None below two seeds on a side).
    fn two_se(&self, other: &SeedValues) -> Option<f64> {
        let (s1, s2) = (self.std()?, other.std()?);
        Some(2.0 * (s1 * s1 / self.n() as f64 + s2 * s2 / other.n() as f64).sqrt())
    }
}

type Keyed = BTreeMap<Vec<String>, SeedValues>;

#[derive(Debug, Clone, Copy)]
enum Agg {
    Mean,
    Sum,
    Min,
    Max,
}

fn polars_err(what: &str) -> impl FnOnce(PolarsError) -> ReportError + '_ {
    move |source| ReportError::Polars {
        what: what.to_string(),
        source,
    }
}

/// `agg` of `value` per (keys, seed), then the seeds' values per key (seed order).
fn per_seed(
    df: &DataFrame,
    keys: &[&str],
    value: &str,
    agg: Agg,
    what: &str,
) -> Result<Keyed, ReportError> {
    let schema = df.schema();
    if df.height() == 0
        || !schema.contains(value)
        || !schema.contains("seed")
        || keys.iter().any(|k| !schema.contains(k))
    {
        return Ok(Keyed::new());
    }
    let x = col(value).cast(DataType::Float64);
    let e = match agg {
        Agg::Mean => x.mean(),
        Agg::Sum => x.sum(),
        Agg::Min => x.min(),
        Agg::Max => x.max(),
    };
    let mut by: Vec<Expr> = keys.iter().map(|k| col(*k)).collect();
    by.push(col("seed"));
    let g = df
        .clone()
        .lazy()
        .group_by(by)
        .agg([e.alias("__v")])
        .collect()
        .map_err(polars_err(what))?;
    let key_cols: Vec<Vec<String>> = keys
        .iter()
        .map(|k| strs(&g, k).unwrap_or_default())
        .collect();
    let seeds = f64s(&g, "seed").unwrap_or_default();
    let values = f64s(&g, "__v").unwrap_or_default();
    let mut by_seed: BTreeMap<Vec<String>, Vec<(f64, f64)>> = BTreeMap::new();
    for i in 0..g.height() {
        let key = key_cols.iter().map(|c| c[i].clone()).collect();
        by_seed.entry(key).or_default().push((seeds[i], values[i]));
    }
    Ok(by_seed
        .into_iter()
        .map(|(k, mut v)| {
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            (k, SeedValues(v.into_iter().map(|(_, x)| x).collect()))
        })
        .collect())
}

fn key(parts: &[&str]) -> Vec<String> {
    parts.iter().map(|s| s.to_string()).collect()
}

fn fmt2(v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.2}"),
        _ => "—".into(),
    }
}

fn yes_no(b: bool) -> String {
    if b { "yes" } else { "no" }.into()
}

fn section_cols(section: &str) -> [String; 2] {
    let (num, dir) = split_section(section);
    [num, dir]
}

// ---------------------------------------------------------------------------------------------
// The frames the comparisons read.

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

// ---------------------------------------------------------------------------------------------
// Entry points.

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
        ("paper-vs-ours", Ok(claims(&ctx)?)),
        ("paper-vs-ours-table4", Ok(table4(&ctx)?)),
        ("paper-vs-ours-tablecompare", Ok(tablecompare(&ctx)?)),
        ("paper-vs-ours-table5", table5(&ctx)?),
        ("paper-vs-ours-robustness", robustness(&ctx)?.map(|r| r.0)),
        ("paper-vs-ours-adexp", adexp(&ctx)?.map(|r| r.0)),
        ("optimality-gap", optimality_gap(&ctx)?),
    ];
    built
        .into_iter()
        .map(|(name, table)| {
            Ok((
                name,
                match table {
                    Ok(t) => Outcome::Written(t.write(&options.tables_dir)?),
                    Err(why) => Outcome::Skipped(why),
                },
            ))
        })
        .collect()
}

/// The optima the report needs: for every controller of the basic experiment's execution
/// episodes (except `optimal` itself) whose episodes all stopped, its section at its mean
/// running time over seeds ([`time_limit`]), once per distinct (section, limit).
pub fn optimum_targets(data: &Results) -> Result<Vec<OptimumTarget>, ReportError> {
    let f = Frames::new(data)?;
    let times = per_seed(&f.basic_exec, &SAV, "running_time_s", Agg::Mean, "times")?;
    let stopped = per_seed(&f.basic_exec, &SAV, "stopped", Agg::Min, "stopped")?;
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for (k, v) in &times {
        let all_stopped = stopped.get(k).is_none_or(|s| s.0.iter().all(|x| *x >= 1.0));
        let Some(mean) = v.mean().filter(|m| m.is_finite()) else {
            continue;
        };
        if k[1] == "optimal" || !all_stopped {
            continue;
        }
        let limit = time_limit(mean);
        if !seen.insert((k[0].clone(), limit.to_bits())) {
            continue;
        }
        let Some(cell) = data.cells.iter().find(|c| {
            c.get("experiment") == Some("basic")
                && c.get("section") == Some(k[0].as_str())
                && c.get("algo") == Some(k[1].as_str())
                && c.get("variant") == Some(k[2].as_str())
        }) else {
            continue;
        };
        let dir = cell
            .partitions
            .iter()
            .fold(data.root.clone(), |d, (k, v)| d.join(format!("{k}={v}")));
        out.push(OptimumTarget {
            section: k[0].clone(),
            time_limit_s: limit,
            cell_dir: dir,
        });
    }
    out.sort_by(|a, b| {
        (section_order(&a.section), a.time_limit_s.to_bits())
            .cmp(&(section_order(&b.section), b.time_limit_s.to_bits()))
    });
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// paper-vs-ours-table4 and the optimality gap.

fn table4(ctx: &Context) -> Result<Table, ReportError> {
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

/// The optimum at a controller's mean time and how far its mean net energy is above it.
fn gap_cells(
    ctx: &Context,
    section: &str,
    time: &SeedValues,
    energy: &SeedValues,
) -> (String, String) {
    let (Some(t), Some(e)) = (time.mean(), energy.mean()) else {
        return (NOT_RUN.into(), NOT_RUN.into());
    };
    match ctx.optimum(section, t).map(|o| &o.result) {
        Some(Ok(o)) => (
            format!("{:.2}", o.energy_net_kwh),
            fmt2(Some(
                (e - o.energy_net_kwh) / o.energy_net_kwh.abs() * 100.0,
            )),
        ),
        Some(Err(why)) => (format!("none: {}", why.replace(',', ";")), "—".into()),
        None => ("—".into(), "—".into()),
    }
}

fn optimality_gap(ctx: &Context) -> Result<Result<Table, String>, ReportError> {
    if ctx.optima.is_empty() {
        return Ok(Err(
            "no DP optima given (`ssa-drl report` computes them; the report crate alone cannot)"
                .into(),
        ));
    }
    let f = &ctx.f;
    let time = per_seed(&f.basic_exec, &SAV, "running_time_s", Agg::Mean, "time")?;
    let energy = per_seed(&f.basic_exec, &SAV, "energy_net_kwh", Agg::Mean, "energy")?;
    let stopped = per_seed(&f.basic_exec, &SAV, "stopped", Agg::Min, "stopped")?;
    let mut t = Table::new(
        "optimality-gap",
        "How far from optimal: each controller's net energy against the DP optimum at its own \
         mean running time (basic experiment, execution episodes)",
        [
            "Section",
            "Direction",
            "Controller",
            "Seeds",
            "Running time (s)",
            "Net energy (kWh)",
            "DP limit (s)",
            "DP optimum (kWh)",
            "DP running time (s)",
            "Above the optimum (kWh)",
            "Above the optimum (%)",
        ]
        .map(String::from)
        .to_vec(),
    );
    let mut keys: Vec<&Vec<String>> = time.keys().filter(|k| k[1] != "optimal").collect();
    keys.sort_by_key(|k| (section_order(&k[0]), label(&k[1], &k[2])));
    for k in keys {
        let (tv, ev) = (&time[k], energy.get(k).cloned().unwrap_or_default());
        let mut row: Vec<String> = section_cols(&k[0]).to_vec();
        row.push(label(&k[1], &k[2]));
        row.push(tv.n().to_string());
        row.push(tv.fmt());
        row.push(ev.fmt());
        let limit = tv.mean().map(time_limit);
        row.push(fmt2(limit));
        let found = tv.mean().and_then(|m| ctx.optimum(&k[0], m));
        match (found.map(|o| &o.result), ev.mean()) {
            (Some(Ok(o)), Some(e)) => {
                row.push(format!("{:.2}", o.energy_net_kwh));
                row.push(format!("{:.2}", o.running_time_s));
                row.push(format!("{:.2}", e - o.energy_net_kwh));
                row.push(fmt2(Some(
                    (e - o.energy_net_kwh) / o.energy_net_kwh.abs() * 100.0,
                )));
            }
            (Some(Err(why)), _) => {
                row.push(format!("none: {}", why.replace(',', ";")));
                row.extend(["—", "—", "—"].map(String::from));
            }
            _ => {
                let stopped = stopped.get(k).is_none_or(|s| s.0.iter().all(|x| *x >= 1.0));
                row.push(if stopped {
                    "not computed".into()
                } else {
                    "not computed: did not stop in every episode".into()
                });
                row.extend(["—", "—", "—"].map(String::from));
            }
        }
        t.rows.push(row);
    }
    t.notes = vec![
        STATS_NOTE.into(),
        "DP optimum: `ssa_drl::optimal::solve` (switching variant: no traction directly after \
         braking or back) in the cell's own environment settings, minimum net energy with a \
         running time at most the controller's mean running time over seeds rounded to 0.1 s; \
         one solve per distinct (section; limit). The `optimal` cells themselves are the optimum \
         at the schedule (table4)."
            .into(),
    ];
    Ok(Ok(t))
}

// ---------------------------------------------------------------------------------------------
// paper-vs-ours-tablecompare.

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

fn tablecompare(ctx: &Context) -> Result<Table, ReportError> {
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

// ---------------------------------------------------------------------------------------------
// paper-vs-ours-table5.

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

fn table5(ctx: &Context) -> Result<Result<Table, String>, ReportError> {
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

// ---------------------------------------------------------------------------------------------
// Traces for the PCCs.

/// One episode's sequences as fig:robustnessv draws them: speed at every position (start and
/// each step's end, km/h), the executed action and the acceleration of every step.
#[derive(Debug, Clone, Default)]
struct Trace {
    speed: Vec<f64>,
    action: Vec<f64>,
    accel: Vec<f64>,
}

impl Trace {
    fn quantity(&self, q: &str) -> &[f64] {
        match q {
            "speed" => &self.speed,
            "action" => &self.action,
            _ => &self.accel,
        }
    }
}

const QUANTITIES: [&str; 3] = ["speed", "action", "acceleration"];

/// Every episode of `df` keyed by `keys` + seed + episode, its steps in step order.
fn traces(df: &DataFrame, keys: &[&str]) -> BTreeMap<Vec<String>, Trace> {
    let mut out = BTreeMap::new();
    let all: Vec<&str> = keys.iter().copied().chain(["seed", "episode"]).collect();
    if df.height() == 0 || all.iter().any(|k| !df.schema().contains(k)) {
        return out;
    }
    let cols: Vec<Vec<String>> = all
        .iter()
        .map(|k| strs(df, k).unwrap_or_default())
        .collect();
    let get = |n: &str| f64s(df, n).unwrap_or_else(|| vec![f64::NAN; df.height()]);
    let (step, vs, ve, action, accel) = (
        get("step"),
        get("v_start_mps"),
        get("v_end_kmh"),
        get("action"),
        get("accel_mps2"),
    );
    let mut rows: BTreeMap<Vec<String>, Vec<usize>> = BTreeMap::new();
    for i in 0..df.height() {
        rows.entry(cols.iter().map(|c| c[i].clone()).collect())
            .or_default()
            .push(i);
    }
    for (k, mut idx) in rows {
        idx.sort_by(|&a, &b| step[a].total_cmp(&step[b]));
        let mut speed = vec![vs[idx[0]] * 3.6];
        speed.extend(idx.iter().map(|&i| ve[i]));
        out.insert(
            k,
            Trace {
                speed,
                action: idx.iter().map(|&i| action[i]).collect(),
                accel: idx.iter().map(|&i| accel[i]).collect(),
            },
        );
    }
    out
}

/// The lowest episode index's trace per (keys, seed) (a deterministic policy's copies agree).
fn first_traces(all: &BTreeMap<Vec<String>, Trace>) -> BTreeMap<Vec<String>, &Trace> {
    let mut out: BTreeMap<Vec<String>, (f64, &Trace)> = BTreeMap::new();
    for (k, t) in all {
        let (head, ep) = k.split_at(k.len() - 1);
        let ep: f64 = ep[0].parse().unwrap_or(f64::INFINITY);
        let e = out.entry(head.to_vec()).or_insert((ep, t));
        if ep < e.0 {
            *e = (ep, t);
        }
    }
    out.into_iter().map(|(k, (_, t))| (k, t)).collect()
}

fn is_paper_run(runs: &[Run], section: &str, algo: &str) -> bool {
    runs.iter().any(|r| r.section == section && r.algo == algo)
}

/// A partition value as a number for display (`0.1`), or itself.
fn num(v: &str) -> String {
    v.parse::<f64>()
        .map(|x| format!("{x}"))
        .unwrap_or_else(|_| v.to_string())
}

// ---------------------------------------------------------------------------------------------
// paper-vs-ours-robustness.

/// The smallest PCC per quantity over every disturbed episode, where it was found.
#[derive(Debug, Clone)]
pub struct PccMin {
    pub value: f64,
    pub at: String,
}

/// The seeds of a disturbed cell and its episodes' PCCs per quantity.
type CellPccs = (BTreeSet<String>, [Vec<f64>; 3]);

/// Robustness summary: per quantity, the minimum PCC over all disturbed episodes.
type RobustnessSummary = BTreeMap<&'static str, (PccMin, usize, usize)>;

fn robustness(ctx: &Context) -> Result<Result<(Table, RobustnessSummary), String>, ReportError> {
    let df = &ctx.f.robustness_steps;
    if df.height() == 0 {
        return Ok(Err("no execution steps of the robustness experiment".into()));
    }
    if !df.schema().contains("epsilon_r") || !df.schema().contains("delta_r") {
        return Ok(Err(
            "the robustness steps have no epsilon_r / delta_r".into()
        ));
    }
    // keys: section, algo, variant, epsilon_r, delta_r (+ seed, episode from `traces`).
    let keys = ["section", "algo", "variant", "epsilon_r", "delta_r"];
    let all = traces(df, &keys);
    let is_zero = |v: &str| v.parse::<f64>() == Ok(0.0);
    let originals: BTreeMap<Vec<String>, &Trace> = first_traces(&all)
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

// ---------------------------------------------------------------------------------------------
// paper-vs-ours-adexp.

/// Per (section, algo, variant): structures compared, how many differ much, how many executed
/// mu-hat, and the differing ones.
type AdexpSummaries = BTreeMap<Vec<String>, AdexpSummary>;

#[derive(Debug, Clone, Default)]
struct AdexpSummary {
    compared: usize,
    differing: Vec<String>,
    mu_hat: usize,
}

fn adexp(ctx: &Context) -> Result<Result<(Table, AdexpSummaries), String>, ReportError> {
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
    let first = traces(&f.ablation_steps, &keys);
    let first = first_traces(&first);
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
                Some(pcc(&other.speed, &tr.speed).unwrap_or(f64::NAN))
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

// ---------------------------------------------------------------------------------------------
// The claims.

/// One verdict row.
struct ClaimRow {
    id: &'static str,
    scope: String,
    paper: String,
    ours: String,
    verdict: String,
}

fn claims(ctx: &Context) -> Result<Table, ReportError> {
    let mut rows = Vec::new();
    zero_overspeed(ctx, &mut rows)?;
    protect_claims(ctx, &mut rows)?;
    schedule_claims(ctx, &mut rows)?;
    transfer_claims(ctx, &mut rows)?;
    robustness_claim(ctx, &mut rows)?;
    adexp_claim(ctx, &mut rows)?;
    let mut t = Table::new(
        "paper-vs-ours",
        "The paper's claims beside verdicts from our results, with the numbers that decide them",
        ["Claim", "Label", "Scope", "Paper", "Ours", "Verdict"]
            .map(String::from)
            .to_vec(),
    );
    for r in rows {
        let c = ctx.paper.claim(r.id);
        t.rows.push(vec![
            r.id.to_string(),
            c.label.clone(),
            r.scope,
            r.paper,
            r.ours,
            r.verdict,
        ]);
    }
    t.notes.push(STATS_NOTE.into());
    for c in &ctx.paper.claims {
        let quote = c.quote.replace("$\\%$", "%");
        t.notes.push(format!("{} ({}): \"{quote}\"", c.id, c.label));
    }
    // CSV cells stay comma-free (the report's readers split on commas).
    for row in &mut t.rows {
        for cell in row {
            *cell = cell.replace(',', ";");
        }
    }
    Ok(t)
}

/// "none" for an empty list, else the items joined.
fn list(items: &[String]) -> String {
    if items.is_empty() {
        "none".into()
    } else {
        items.join("; ")
    }
}

fn zero_overspeed(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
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

fn protect_claims(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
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

fn schedule_claims(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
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

fn transfer_claims(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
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

fn robustness_claim(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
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

fn adexp_claim(ctx: &Context, rows: &mut Vec<ClaimRow>) -> Result<(), ReportError> {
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

    #[test]
    fn seed_values_format_and_spread() {
        let v = SeedValues(vec![1.0, 3.0]);
        assert_eq!(v.fmt(), "2.00 ± 1.41");
        assert_eq!(SeedValues(vec![2.5]).fmt(), "2.50");
        assert_eq!(SeedValues(vec![]).fmt(), NOT_RUN);
        assert_eq!(SeedValues(vec![2.5]).std(), None);
        let (r, verdict) =
            protect_verdict(&SeedValues(vec![12.0, 14.0]), &SeedValues(vec![10.0, 10.0]));
        assert_eq!(r, Some(-30.0));
        assert!(verdict.starts_with(DOES_NOT_HOLD), "{verdict}");
        assert!(!verdict.contains("standard errors"), "{verdict}");
        let (_, close) =
            protect_verdict(&SeedValues(vec![9.0, 11.0]), &SeedValues(vec![10.0, 12.0]));
        assert_eq!(close, "holds (within 2 standard errors)");
        assert_eq!(time_limit(104.149), 104.1);
        assert_eq!(time_limit(104.15000001), 104.2);
    }
}
