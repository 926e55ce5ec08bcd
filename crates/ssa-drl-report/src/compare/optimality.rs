//! `optimality-gap`: every controller's net energy against the DP optimum at its own mean running
//! time, and the optimum column of `paper-vs-ours-table4` ([`gap_cells`]). This crate knows no
//! simulator: [`optimum_targets`] lists the optima the report needs, the caller computes them and
//! passes them back as [`OptimumAt`] ([`crate::Options::optima`]).

use std::collections::BTreeSet;
use std::path::PathBuf;

use super::seeds::{per_seed, Agg, SeedValues};
use super::{fmt2, section_cols, Context, Frames, NOT_RUN, SAV, STATS_NOTE};
use crate::table::Table;
use crate::tables::{label, section_order};
use crate::{ReportError, Results};

/// The DP optimum at a running-time limit, as the caller computed it (this crate knows no
/// simulator): `Err` says why there is none (infeasible, no line data).
#[derive(Debug, Clone, PartialEq)]
pub struct OptimumAt {
    pub section: String,
    pub time_limit_s: f64,
    pub result: Result<OptimumValue, String>,
}

/// The energy and running time of a DP optimum.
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

/// The optimum at a controller's mean time and how far its mean net energy is above it.
pub(super) fn gap_cells(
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

pub(super) fn optimality_gap(ctx: &Context) -> Result<Result<Table, String>, ReportError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_time_limit_is_rounded_to_a_tenth_of_a_second() {
        assert_eq!(time_limit(104.149), 104.1);
        assert_eq!(time_limit(104.15000001), 104.2);
    }
}
