//! The paper's tables from the results: `table4` (basic simulation: time, energy, overspeed per
//! algorithm), `tablecompare` (protect times SSA-DRL vs Shield-DRL with the decline
//! (|Sh| - |SSA|) / |Sh| x 100, signed: the paper prints its absolute value), `table5` (transferability) and `cells` (every cell's status,
//! key and wall time). Aggregations are polars group-bys over the loaded frames; each function
//! returns the table, or why the results cannot give it.

use std::collections::{BTreeMap, BTreeSet};

use polars::prelude::*;

use crate::load::{f64s, filter_eq, strs};
use crate::table::Table;
use crate::{Options, Outcome, ReportError, Results, SectionRef};

/// The fixed policy whose protect counts are the transferability "noise test" (all actions 1).
pub const NOISE_ALGO: &str = "constant:1";

/// Builds and writes every table.
pub fn write_all(
    data: &Results,
    options: &Options,
) -> Result<Vec<(&'static str, Outcome)>, ReportError> {
    let built: [(&'static str, Result<Table, String>); 4] = [
        ("table4", table4(data, &options.references)?),
        ("tablecompare", tablecompare(data)?),
        ("table5", table5(data)?),
        ("cells", cells(data)?),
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

/// The paper's name of an algorithm variant: SSA-SAC, Sh-SAC, SAC; fixed policies as named.
pub fn label(algo: &str, variant: &str) -> String {
    let upper = algo.to_uppercase();
    match variant {
        "ssa" => format!("SSA-{upper}"),
        "shield" => format!("Sh-{upper}"),
        "drl" => upper,
        _ => algo.to_string(),
    }
}

/// Sort key of a section id: paper section number, then up before down.
pub fn section_order(id: &str) -> (u32, u8, String) {
    let (dir, num) = id.split_once('-').unwrap_or((id, ""));
    let n = num.parse().unwrap_or(u32::MAX);
    (n, u8::from(dir != "up"), id.to_string())
}

/// "Up"/"Down" and the section number of an id like `down-5`.
pub(crate) fn split_section(id: &str) -> (String, String) {
    match id.split_once('-') {
        Some((dir, num)) => {
            let mut d = dir.to_string();
            if let Some(first) = d.get_mut(0..1) {
                first.make_ascii_uppercase();
            }
            (num.to_string(), d)
        }
        None => (id.to_string(), String::new()),
    }
}

fn polars_err(what: &str) -> impl FnOnce(PolarsError) -> ReportError + '_ {
    move |source| ReportError::Polars {
        what: what.to_string(),
        source,
    }
}

/// Mean, sample std (ddof 1) and count of `value` per group.
fn group_stats(
    df: &DataFrame,
    keys: &[&str],
    values: &[&str],
    what: &str,
) -> Result<DataFrame, ReportError> {
    let mut aggs = vec![len().alias("n")];
    for v in values {
        let x = col(*v).cast(DataType::Float64);
        aggs.push(x.clone().mean().alias(format!("{v}_mean")));
        aggs.push(x.clone().std(1).alias(format!("{v}_std")));
        aggs.push(x.clone().sum().alias(format!("{v}_sum")));
        aggs.push(x.max().alias(format!("{v}_max")));
    }
    df.clone()
        .lazy()
        .group_by(keys.iter().map(|k| col(*k)).collect::<Vec<_>>())
        .agg(aggs)
        .collect()
        .map_err(polars_err(what))
}

/// Per-group statistics keyed by (section, algo, variant[, extra]) for lookups.
struct Stats {
    rows: BTreeMap<Vec<String>, BTreeMap<String, f64>>,
}

impl Stats {
    fn new(
        df: &DataFrame,
        keys: &[&str],
        values: &[&str],
        what: &str,
    ) -> Result<Stats, ReportError> {
        let g = group_stats(df, keys, values, what)?;
        let key_cols: Vec<Vec<String>> = keys
            .iter()
            .map(|k| strs(&g, k).unwrap_or_default())
            .collect();
        let mut names = vec!["n".to_string()];
        for v in values {
            for s in ["mean", "std", "sum", "max"] {
                names.push(format!("{v}_{s}"));
            }
        }
        let value_cols: Vec<(String, Vec<f64>)> = names
            .into_iter()
            .map(|n| {
                let vals = f64s(&g, &n).unwrap_or_default();
                (n, vals)
            })
            .collect();
        let mut rows = BTreeMap::new();
        for i in 0..g.height() {
            let key: Vec<String> = key_cols.iter().map(|c| c[i].clone()).collect();
            let vals = value_cols.iter().map(|(n, v)| (n.clone(), v[i])).collect();
            rows.insert(key, vals);
        }
        Ok(Stats { rows })
    }

    fn get(&self, key: &[&str], value: &str) -> Option<f64> {
        let key: Vec<String> = key.iter().map(|s| s.to_string()).collect();
        self.rows.get(&key)?.get(value).copied()
    }
}

fn fmt2(v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.2}"),
        _ => "—".into(),
    }
}

/// `mean ± std`; a single episode has no std (NaN from ddof 1) and shows `mean (n=1)`.
fn fmt_mean_std(mean: Option<f64>, std: Option<f64>) -> String {
    match (mean, std) {
        (Some(m), Some(s)) if m.is_finite() && s.is_finite() => format!("{m:.2} ± {s:.2}"),
        (Some(m), _) if m.is_finite() => format!("{m:.2} (n=1)"),
        _ => "—".into(),
    }
}

/// Execution episodes of one experiment (None when there are none).
fn execution_episodes(data: &Results, experiment: &str) -> Result<Option<DataFrame>, ReportError> {
    let Some(episodes) = &data.episodes else {
        return Ok(None);
    };
    let df = filter_eq(
        episodes,
        &[("experiment", experiment), ("phase", "execution")],
    )?;
    Ok((df.height() > 0).then_some(df))
}

/// Distinct (algo, variant) pairs, sorted by label.
fn algo_variants(df: &DataFrame) -> Vec<(String, String)> {
    let algos = strs(df, "algo").unwrap_or_default();
    let variants = strs(df, "variant").unwrap_or_default();
    let set: BTreeSet<(String, String, String)> = algos
        .into_iter()
        .zip(variants)
        .map(|(a, v)| (label(&a, &v), a, v))
        .collect();
    set.into_iter().map(|(_, a, v)| (a, v)).collect()
}

/// The sections in `df`, in paper order (section number, up before down).
pub(crate) fn sections(df: &DataFrame) -> Vec<String> {
    let set: BTreeSet<String> = strs(df, "section")
        .unwrap_or_default()
        .into_iter()
        .collect();
    let mut v: Vec<String> = set.into_iter().collect();
    v.sort_by_key(|s| section_order(s));
    v
}

/// `table4`: per section and direction, simulated time and energy mean ± std over every execution
/// episode (all seeds) and overspeed counts per algorithm; the scheduled time, minimum running
/// time and recorded energy as reference columns when given, and the optimal-control baseline's
/// energy when it is in the results.
pub fn table4(data: &Results, refs: &[SectionRef]) -> Result<Result<Table, String>, ReportError> {
    let Some(df) = execution_episodes(data, "basic")? else {
        return Ok(Err("no execution episodes of the basic experiment".into()));
    };
    let stats = Stats::new(
        &df,
        &["section", "algo", "variant"],
        &["running_time_s", "energy_net_kwh", "overspeed_steps"],
        "table4",
    )?;
    let all = algo_variants(&df);
    let optimal: Vec<_> = all
        .iter()
        .filter(|(a, _)| a == "optimal")
        .cloned()
        .collect();
    let algos: Vec<_> = all
        .iter()
        .filter(|(a, _)| a != "optimal")
        .cloned()
        .collect();
    let labels: Vec<String> = algos.iter().map(|(a, v)| label(a, v)).collect();
    let has_refs = !refs.is_empty();
    let mut header = vec!["Section".to_string(), "Direction".to_string()];
    if has_refs {
        header.push("Time (s)".into());
        header.push("Minimum time (s)".into());
    }
    header.extend(labels.iter().map(|l| format!("Simulation time (s) {l}")));
    if has_refs {
        header.push("Energy (kWh)".into());
    }
    header.extend(
        labels
            .iter()
            .map(|l| format!("Simulation energy (kWh) {l}")),
    );
    if !optimal.is_empty() {
        header.push("Optimal energy (kWh)".into());
    }
    header.extend(labels.iter().map(|l| format!("Overspeed counts {l}")));
    let mut table = Table::new(
        "table4",
        "The original simulation results: execution episodes, mean ± std over episodes and seeds; \
         simulation energy is traction minus regenerated energy",
        header,
    );
    for section in sections(&df) {
        let (num, dir) = split_section(&section);
        let mut row = vec![num, dir];
        let reference = refs.iter().find(|r| r.section == section);
        let get = |(a, v): &(String, String), value: &str| {
            stats.get(&[section.as_str(), a.as_str(), v.as_str()], value)
        };
        if has_refs {
            row.push(fmt2(reference.map(|r| r.scheduled_time_s)));
            row.push(fmt2(reference.and_then(|r| r.min_running_time_s)));
        }
        for av in &algos {
            row.push(fmt_mean_std(
                get(av, "running_time_s_mean"),
                get(av, "running_time_s_std"),
            ));
        }
        if has_refs {
            row.push(fmt2(reference.and_then(|r| r.recorded_traction_kwh)));
        }
        for av in &algos {
            row.push(fmt_mean_std(
                get(av, "energy_net_kwh_mean"),
                get(av, "energy_net_kwh_std"),
            ));
        }
        if let Some(av) = optimal.first() {
            row.push(fmt2(get(av, "energy_net_kwh_mean")));
        }
        for av in &algos {
            row.push(match get(av, "overspeed_steps_sum") {
                Some(v) if v.is_finite() => format!("{v:.0}"),
                _ => "—".into(),
            });
        }
        table.rows.push(row);
    }
    Ok(Ok(table))
}

/// The protect-times comparison: mean protect times (shield interventions) per episode in
/// training and execution, SSA-DRL vs Shield-DRL for every algorithm that has both, and the
/// reduction (|Sh| - |SSA|) / |Sh| x 100 (%), signed: negative where SSA-DRL protects more (the
/// paper's comparison |(|SSA| - |Sh|) / |Sh|| x 100 is its absolute value and hides that).
pub fn tablecompare(data: &Results) -> Result<Result<Table, String>, ReportError> {
    let Some(episodes) = &data.episodes else {
        return Ok(Err("no episodes table".into()));
    };
    let df = filter_eq(episodes, &[("experiment", "basic")])?;
    let pairs = algo_variants(&df);
    let algos: Vec<String> = pairs
        .iter()
        .filter(|(a, v)| v == "ssa" && pairs.contains(&(a.clone(), "shield".into())))
        .map(|(a, _)| a.clone())
        .collect();
    if algos.is_empty() {
        return Ok(Err(
            "no algorithm has both the ssa and the shield variant in the basic experiment".into(),
        ));
    }
    let stats = Stats::new(
        &df,
        &["section", "algo", "variant", "phase"],
        &["interventions"],
        "tablecompare",
    )?;
    let mut header = vec!["Section".into(), "Direction".into(), "Process".into()];
    for a in &algos {
        header.push(format!("{} protect times", label(a, "ssa")));
        header.push(format!("{} protect times", label(a, "shield")));
        header.push(format!("{} reduction (%)", a.to_uppercase()));
    }
    let mut table = Table::new(
        "tablecompare",
        "The protect times comparison between SSA-DRL and Shield-DRL: mean shield interventions \
         per episode; reduction = (|Sh-DRL| - |SSA-DRL|) / |Sh-DRL| x 100, signed: negative \
         where SSA-DRL protects more (the paper's comparison is its absolute value)",
        header,
    );
    for section in sections(&df) {
        let (num, dir) = split_section(&section);
        for (phase, process) in [("training", "Train"), ("execution", "Execution")] {
            let mut row = vec![num.clone(), dir.clone(), process.to_string()];
            let mut any = false;
            for a in &algos {
                let mean = |v: &str| stats.get(&[&section, a, v, phase], "interventions_mean");
                let (ssa, sh) = (mean("ssa"), mean("shield"));
                any |= ssa.is_some() || sh.is_some();
                row.push(fmt2(ssa));
                row.push(fmt2(sh));
                row.push(fmt2(
                    ssa.zip(sh)
                        .and_then(|(s, h)| crate::stats::decline_percent(s, h)),
                ));
            }
            if any {
                table.rows.push(row);
            }
        }
    }
    Ok(Ok(table))
}

/// The episodes phase of the transfer noise test (every action 1 behind the deployed actor's
/// protection), which the pipeline records in the transfer cell itself.
pub const NOISE_PHASE: &str = "noise-test";

/// `table5`, transferability: per target section, the deployed actor's running time, traction
/// ("real") energy and protect times (means over execution episodes), the noise test (mean
/// protect times of the all-1 action sequence: the cell's `noise-test` episodes, else a
/// `constant:1` cell of the same section) and the most distance steps an episode took there.
pub fn table5(data: &Results) -> Result<Result<Table, String>, ReportError> {
    let Some(df) = execution_episodes(data, "transfer")? else {
        return Ok(Err(
            "no execution episodes of the transfer experiment".into()
        ));
    };
    let mut keys = vec!["section", "algo", "variant"];
    let has_source = df.schema().contains("source_section");
    if has_source {
        keys.push("source_section");
    }
    let noise_phase = match &data.episodes {
        Some(e) => filter_eq(e, &[("experiment", "transfer"), ("phase", NOISE_PHASE)])?,
        None => df.clear(),
    };
    let noise_stats = Stats::new(
        &noise_phase,
        &keys,
        &["interventions", "steps"],
        "table5 noise test",
    )?;
    let stats = Stats::new(
        &df,
        &keys,
        &[
            "running_time_s",
            "energy_traction_kwh",
            "interventions",
            "steps",
        ],
        "table5",
    )?;
    let mut table = Table::new(
        "table5",
        "The results of the transferability experiment: means over execution episodes; noise test \
         = protect times of the all-1 action sequence",
        [
            "Section",
            "Direction",
            "Actor",
            "Time (s)",
            "Real energy (kWh)",
            "Protect counts",
            "Noise test",
            "Maximum step",
        ]
        .map(String::from)
        .to_vec(),
    );
    let section_max_steps = |section: &str| {
        stats
            .rows
            .iter()
            .chain(&noise_stats.rows)
            .filter(|(k, _)| k[0] == section)
            .filter_map(|(_, v)| v.get("steps_max").copied())
            .fold(f64::NAN, f64::max)
    };
    for (key, values) in &stats.rows {
        let (section, algo, variant) = (&key[0], &key[1], &key[2]);
        if algo == NOISE_ALGO {
            continue;
        }
        let (num, dir) = split_section(section);
        let actor = match key.get(3) {
            Some(src) => format!("{src} ({})", label(algo, variant)),
            None => label(algo, variant),
        };
        let noise = noise_stats
            .rows
            .get(key)
            .or_else(|| {
                stats
                    .rows
                    .iter()
                    .find(|(k, _)| &k[0] == section && k[1] == NOISE_ALGO)
                    .map(|(_, v)| v)
            })
            .and_then(|v| v.get("interventions_mean").copied());
        table.rows.push(vec![
            num,
            dir,
            actor,
            fmt2(values.get("running_time_s_mean").copied()),
            fmt2(values.get("energy_traction_kwh_mean").copied()),
            fmt2(values.get("interventions_mean").copied()),
            fmt2(noise),
            format!("{:.0}", section_max_steps(section)),
        ]);
    }
    table.rows.sort_by_key(|r| {
        let id = format!("{}-{}", r[1].to_lowercase(), r[0]);
        (section_order(&id), r[2].clone())
    });
    if table.rows.is_empty() {
        return Ok(Err(format!(
            "the transfer experiment holds only the noise test ({NOISE_ALGO})"
        )));
    }
    Ok(Ok(table))
}

/// Every cell: its partitions, status, key (first 12 hex digits) and the wall time of its phases
/// (sum of `timings.wall_time_s`; differs between runs).
pub fn cells(data: &Results) -> Result<Result<Table, String>, ReportError> {
    if data.cells.is_empty() {
        return Ok(Err("no cell state files (`_cell.toml`)".into()));
    }
    let mut keys: Vec<String> = Vec::new();
    for c in &data.cells {
        for (k, _) in &c.partitions {
            if !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    let wall = wall_times(data, &keys);
    let mut header = keys.clone();
    header.extend(["status", "key", "wall time (s)"].map(String::from));
    let mut table = Table::new(
        "cells",
        "Every cell of the results: status, key and measured wall time",
        header,
    );
    for c in &data.cells {
        let id: Vec<String> = keys.iter().map(|k| norm(c.get(k).unwrap_or(""))).collect();
        let mut row = id.clone();
        row.push(c.status.clone());
        row.push(c.key.chars().take(12).collect());
        row.push(match wall.get(&id) {
            Some(t) => format!("{t:.3}"),
            None => "—".into(),
        });
        table.rows.push(row);
    }
    Ok(Ok(table))
}

/// Sum of `wall_time_s` per cell (keyed by its partition values in `keys` order).
fn wall_times(data: &Results, keys: &[String]) -> BTreeMap<Vec<String>, f64> {
    let mut out = BTreeMap::new();
    let Some(t) = &data.timings else {
        return out;
    };
    let cols: Vec<Vec<String>> = keys
        .iter()
        .map(|k| strs(t, k).unwrap_or_else(|| vec![String::new(); t.height()]))
        .collect();
    let wall = f64s(t, "wall_time_s").unwrap_or_default();
    for (i, w) in wall.iter().enumerate() {
        let id: Vec<String> = cols.iter().map(|c| norm(&c[i])).collect();
        *out.entry(id).or_insert(0.0) += w;
    }
    out
}

/// A partition value as a comparable string: numbers in one spelling (`0` and `0.0` agree).
fn norm(value: &str) -> String {
    value
        .parse::<f64>()
        .map(|v| v.to_string())
        .unwrap_or_else(|_| value.to_string())
}
