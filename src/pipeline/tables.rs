//! A cell's rows as the four Parquet tables of `results/README.md` (schema version
//! [`SCHEMA_VERSION`]) and the provenance metadata every file carries. Partition values
//! (experiment, algo, variant, section, seed) live in the folder names, not in the files.

use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use arrow_array::RecordBatch;

use super::cell::{Cell, CODE_VERSION, RESULTS_MODEL_VERSION};
use super::runners::{CellTables, EpisodeRow, StepExtra, TimingRow};
use crate::results::trajectory::trajectory_batch;
use crate::results::{write_parquet_atomic, Columns, ResultsError};
use crate::ssa::PhaseTimes;

/// Version of the tables' schemas; bump it with any change to a column.
pub const SCHEMA_VERSION: &str = "6";
pub const TABLES: [&str; 4] = ["episodes", "steps", "interventions", "timings"];

/// Facts about the run shared by every cell: code and machine.
#[derive(Debug, Clone)]
pub struct RunProvenance {
    pub pipeline: String,
    pub git_commit: String,
    pub git_dirty: String,
    pub host: String,
}

/// The commit this binary was built from (`build.rs`; `unknown` outside a git checkout).
pub const BUILD_GIT_COMMIT: &str = env!("SSA_DRL_GIT_COMMIT");
/// Whether the build's inputs (code, manifests, compiled-in data) differed from that commit:
/// `true`, `false` or `unknown`.
pub const BUILD_GIT_DIRTY: &str = env!("SSA_DRL_GIT_DIRTY");

impl RunProvenance {
    /// The commit and dirty state this binary was built from (embedded at build time, so a
    /// checkout that has moved on since does not change them) and the host name.
    pub fn collect(pipeline: &str) -> RunProvenance {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .ok()
            .or_else(|| std::env::var("HOSTNAME").ok())
            .map(|h| h.trim().to_string())
            .filter(|h| !h.is_empty())
            .unwrap_or_else(|| "unknown".into());
        RunProvenance {
            pipeline: pipeline.to_string(),
            git_commit: BUILD_GIT_COMMIT.to_string(),
            git_dirty: BUILD_GIT_DIRTY.to_string(),
            host,
        }
    }
}

/// When a cell's computation started and ended (UTC, RFC 3339).
#[derive(Debug, Clone)]
pub struct CellTimes {
    pub started_at: String,
    pub finished_at: String,
}

/// The `ssa_drl.*` metadata of one table file of `cell`.
pub fn metadata(
    table: &str,
    cell: &Cell,
    run: &RunProvenance,
    times: &CellTimes,
) -> Vec<(String, String)> {
    [
        ("schema_version", SCHEMA_VERSION.to_string()),
        ("table", table.to_string()),
        ("version", CODE_VERSION.to_string()),
        ("results_model_version", RESULTS_MODEL_VERSION.to_string()),
        ("git_commit", run.git_commit.clone()),
        ("git_dirty", run.git_dirty.clone()),
        ("pipeline", run.pipeline.clone()),
        ("cell_key", cell.key.clone()),
        ("cell_config", cell.config_toml.clone()),
        ("seed", cell.config.seed.to_string()),
        ("started_at", times.started_at.clone()),
        ("finished_at", times.finished_at.clone()),
        ("host", run.host.clone()),
    ]
    .into_iter()
    .map(|(k, v)| (format!("ssa_drl.{k}"), v))
    .collect()
}

/// Writes the four tables of a cell into `dir`, each atomically.
pub fn write_tables(
    dir: &Path,
    cell: &Cell,
    tables: &CellTables,
    run: &RunProvenance,
    times: &CellTimes,
) -> Result<(), ResultsError> {
    let batches = [
        ("episodes", episodes_batch(tables)?),
        ("steps", steps_batch(cell, tables)?),
        ("interventions", interventions_batch(tables)?),
        ("timings", timings_batch(tables)?),
    ];
    for (table, batch) in &batches {
        let path = dir.join(format!("{table}.parquet"));
        write_parquet_atomic(&path, batch, &metadata(table, cell, run, times))?;
    }
    Ok(())
}

/// `actor` / `mu-hat` for a learned cell's episode, `none` for fixed policies and the optimum.
fn deployed_policy(r: &EpisodeRow) -> &'static str {
    r.policy.map_or("none", |p| p.deployed.as_str())
}

fn nan_or<T>(i: Option<T>, f: impl Fn(&T) -> f64) -> f64 {
    i.as_ref().map_or(f64::NAN, f)
}

fn episodes_batch(t: &CellTables) -> Result<RecordBatch, ResultsError> {
    let e = &t.episodes;
    let s = || e.iter().map(|r| &r.summary);
    let imitation = || e.iter().map(|r| r.policy.and_then(|p| p.imitation));
    let learning = || e.iter().map(|r| r.policy.and_then(|p| p.learning));
    Columns::new()
        .dict("phase", e.iter().map(|r| r.phase.as_str()))
        .u32("episode", e.iter().map(|r| r.episode))
        .u32("steps", s().map(|s| s.steps))
        .f64("return", s().map(|s| s.return_))
        .f64("running_time_s", s().map(|s| s.running_time_s))
        .f64("energy_traction_kwh", s().map(|s| s.energy_traction_kwh))
        .f64("energy_regen_kwh", s().map(|s| s.energy_regen_kwh))
        .f64("energy_net_kwh", s().map(|s| s.energy_net_kwh()))
        .u32("overspeed_steps", s().map(|s| s.overspeed_steps))
        .u32("comfort_violations", s().map(|s| s.comfort_violations))
        .u32("interventions", e.iter().map(|r| r.interventions))
        .bool("schedule_met", e.iter().map(|r| r.schedule_met))
        .bool("stopped", s().map(|s| s.stopped))
        .f64("stop_short_m", s().map(|s| s.stop_short_m))
        .bool("truncated", s().map(|s| s.truncated))
        .dict("deployed_policy", e.iter().map(deployed_policy))
        .u32(
            "d_hat_trajectories",
            imitation().map(|i| i.map_or(0, |i| i.kept)),
        )
        .f64(
            "imitation_error_max",
            imitation().map(|i| nan_or(i, |i| i.mu_hat_error)),
        )
        .f64(
            "actor_error_max",
            imitation().map(|i| nan_or(i, |i| i.actor_error)),
        )
        .f64(
            "noise_floor_max",
            imitation().map(|i| nan_or(i, |i| i.noise_floor)),
        )
        .f64("reward_energy", s().map(|s| s.reward_energy))
        .f64("reward_time_steps", s().map(|s| s.reward_time_steps))
        .f64("reward_time_terminal", s().map(|s| s.reward_time_terminal))
        .f64("reward_comfort", s().map(|s| s.reward_comfort))
        .u32("updates", learning().map(|l| l.map_or(0, |l| l.updates)))
        .f64(
            "critic_loss",
            learning().map(|l| nan_or(l, |l| l.critic_loss)),
        )
        .f64(
            "actor_loss",
            learning().map(|l| nan_or(l, |l| l.actor_loss)),
        )
        .f64(
            "value_loss",
            learning().map(|l| nan_or(l, |l| l.value_loss)),
        )
        .f64("q_start", learning().map(|l| nan_or(l, |l| l.q_start)))
        .f64(
            "discounted_return",
            learning().map(|l| nan_or(l, |l| l.discounted_return)),
        )
        .into_batch("episodes")
}

/// The trajectory table's step columns (without its `section` and `policy`, which are
/// partitions here), prefixed by the phase and episode of each row.
fn steps_batch(cell: &Cell, t: &CellTables) -> Result<RecordBatch, ResultsError> {
    let keys = || {
        t.steps
            .iter()
            .flat_map(|e| e.transitions.iter().map(move |_| (e.phase, e.episode)))
    };
    let transitions: Vec<_> = t.steps.iter().flat_map(|e| e.transitions.clone()).collect();
    let algo = cell.config.algo.to_string();
    let trajectory = trajectory_batch(&cell.config.section, &algo, &transitions)?;
    let step_columns: Vec<usize> = (0..trajectory.num_columns())
        .filter(|&i| {
            !matches!(
                trajectory.schema().field(i).name().as_str(),
                "section" | "policy"
            )
        })
        .collect();
    let trajectory = trajectory
        .project(&step_columns)
        .map_err(|source| ResultsError::Arrow {
            table: "steps".into(),
            source,
        })?;
    // A fixed policy's or the optimum's steps: proposed = executed, never protected, not timed.
    let extras: Vec<StepExtra> = t
        .steps
        .iter()
        .flat_map(|e| {
            let untimed = e.transitions.iter().map(|tr| StepExtra {
                proposed_action: tr.step.action,
                protected: false,
                get_action_s: f64::NAN,
                transition_s: f64::NAN,
            });
            if e.details.len() == e.transitions.len() {
                e.details.clone()
            } else {
                untimed.collect()
            }
        })
        .collect();
    // The shield's supervision curve where the runner recorded it, NaN elsewhere.
    let supervision: Vec<f64> = t
        .steps
        .iter()
        .flat_map(|e| {
            let recorded = e.supervision_kmh.len() == e.transitions.len();
            (0..e.transitions.len()).map(move |i| {
                if recorded {
                    e.supervision_kmh[i]
                } else {
                    f64::NAN
                }
            })
        })
        .collect();
    Columns::new()
        .dict("phase", keys().map(|(p, _)| p.as_str()))
        .u32("episode", keys().map(|(_, e)| e))
        .columns_of(&trajectory)
        .f64("proposed_action", extras.iter().map(|x| x.proposed_action))
        .bool("protected", extras.iter().map(|x| x.protected))
        .f64("get_action_s", extras.iter().map(|x| x.get_action_s))
        .f64("transition_s", extras.iter().map(|x| x.transition_s))
        .f64("supervision_kmh", supervision.iter().copied())
        .into_batch("steps")
}

fn interventions_batch(t: &CellTables) -> Result<RecordBatch, ResultsError> {
    let i = &t.interventions;
    Columns::new()
        .dict("phase", i.iter().map(|r| r.phase.as_str()))
        .u32("episode", i.iter().map(|r| r.episode))
        .u32("step", i.iter().map(|r| r.step))
        .f64("loc_m", i.iter().map(|r| r.loc_m))
        .f64("vel_mps", i.iter().map(|r| r.vel_mps))
        .f64("proposed_action", i.iter().map(|r| r.proposed_action))
        .f64("applied_action", i.iter().map(|r| r.applied_action))
        .dict("reason", i.iter().map(|r| r.reason.as_str()))
        .into_batch("interventions")
}

fn timings_batch(t: &CellTables) -> Result<RecordBatch, ResultsError> {
    let r = &t.timings;
    Columns::new()
        .dict("phase", r.iter().map(|r| r.phase))
        .u32("episodes", r.iter().map(|r| r.episodes))
        .u64("steps", r.iter().map(|r| r.steps))
        .f64("wall_time_s", r.iter().map(|r| r.wall_time_s))
        .f64(
            "steps_per_s",
            r.iter().map(|r| {
                if r.wall_time_s > 0.0 {
                    r.steps as f64 / r.wall_time_s
                } else {
                    0.0
                }
            }),
        )
        .f64("policy_s", phase_s(r, |p| p.policy_s))
        .f64("shield_s", phase_s(r, |p| p.shield_s))
        .f64("tree_s", phase_s(r, |p| p.tree_s))
        .u64("tree_searches", phase_n(r, |p| p.tree_searches))
        .f64("env_step_s", phase_s(r, |p| p.env_step_s))
        .f64("agent_update_s", phase_s(r, |p| p.agent_update_s))
        .u64("agent_updates", phase_n(r, |p| p.agent_updates))
        .f64("bc_update_s", phase_s(r, |p| p.bc_update_s))
        .u64("bc_updates", phase_n(r, |p| p.bc_updates))
        .f64("deployment_check_s", phase_s(r, |p| p.deployment_check_s))
        .u64("deployment_checks", phase_n(r, |p| p.deployment_checks))
        .f64("bookkeeping_s", phase_s(r, |p| p.bookkeeping_s))
        .into_batch("timings")
}

/// One phase's seconds per row; NaN where the runner is not instrumented (fixed, optimal).
fn phase_s<'a>(
    rows: &'a [TimingRow],
    f: impl Fn(&PhaseTimes) -> f64 + 'a,
) -> impl Iterator<Item = f64> + 'a {
    rows.iter()
        .map(move |r| r.phases.as_ref().map_or(f64::NAN, &f))
}

/// One phase's count per row; 0 where the runner is not instrumented.
fn phase_n<'a>(
    rows: &'a [TimingRow],
    f: impl Fn(&PhaseTimes) -> u64 + 'a,
) -> impl Iterator<Item = u64> + 'a {
    rows.iter().map(move |r| r.phases.as_ref().map_or(0, &f))
}

/// `time` as `YYYY-MM-DDTHH:MM:SS.mmmZ` (UTC).
pub fn rfc3339_utc(time: SystemTime) -> String {
    let since = time.duration_since(UNIX_EPOCH).unwrap_or_default();
    let secs = since.as_secs();
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        since.subsec_millis()
    )
}

/// Days since 1970-01-01 to (year, month, day), Howard Hinnant's `civil_from_days`.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn utc_timestamps_are_rfc3339() {
        assert_eq!(rfc3339_utc(UNIX_EPOCH), "1970-01-01T00:00:00.000Z");
        let t = UNIX_EPOCH + Duration::from_millis(1_796_000_000_123);
        assert_eq!(rfc3339_utc(t), "2026-11-30T00:53:20.123Z");
        let leap = UNIX_EPOCH + Duration::from_secs(951_782_400); // 2000-02-29
        assert_eq!(rfc3339_utc(leap), "2000-02-29T00:00:00.000Z");
    }
}
