//! The per-step trajectory table of one episode: one row per step, units in column names.
//! Schema (all non-null):
//!
//! | column | type | unit / meaning |
//! |---|---|---|
//! | `section` | dict string | section id (`up-3`) |
//! | `policy` | dict string | what chose the actions |
//! | `step` | u32 | step index from 0 |
//! | `x_start_m`, `x_end_m` | f64 | position at the step's start and end (m) |
//! | `v_start_mps`, `v_end_mps` | f64 | speed at start and end (m/s) |
//! | `v_end_kmh` | f64 | speed at the end (km/h) |
//! | `time_end_s`, `dt_s` | f64 | running time at the end, step duration (s) |
//! | `action` | f64 | action in [-1, 1] |
//! | `mode` | dict string | traction / coasting / braking |
//! | `force_kn` | f64 | applied motor force (kN, negative braking) |
//! | `accel_mps2`, `jerk_mps3` | f64 | resulting acceleration, jerk |
//! | `energy_traction_kwh`, `energy_regen_kwh` | f64 | energy drawn, fed back (kWh) |
//! | `limit_kmh` | f64 | lowest static limit over the step (km/h) |
//! | `overspeed` | bool | the static limit was exceeded on the step |
//! | `speed_band` | dict string | stopped / below-floor / within-limit / overspeed |
//! | `reward`, `reward_energy`, `reward_time`, `reward_comfort` | f64 | R_t and its cost terms |
//! | `terminal` | bool | the step reached the stopping point |

use arrow_array::RecordBatch;

use crate::results::{Columns, ResultsError};
use crate::sim::episode::Transition;
use crate::sim::units::mps_to_kmh;

/// The trajectory of one episode as a record batch.
pub fn trajectory_batch(
    section: &str,
    policy: &str,
    transitions: &[Transition],
) -> Result<RecordBatch, ResultsError> {
    let t = transitions;
    let steps = || t.iter().map(|tr| &tr.step);
    Columns::new()
        .dict("section", t.iter().map(|_| section))
        .dict("policy", t.iter().map(|_| policy))
        .u32("step", t.iter().map(|tr| tr.state.step))
        .f64("x_start_m", t.iter().map(|tr| tr.state.loc_m))
        .f64("x_end_m", steps().map(|s| s.next.loc_m))
        .f64("v_start_mps", t.iter().map(|tr| tr.state.vel_mps))
        .f64("v_end_mps", steps().map(|s| s.next.vel_mps))
        .f64("v_end_kmh", steps().map(|s| mps_to_kmh(s.next.vel_mps)))
        .f64("time_end_s", steps().map(|s| s.next.time_s))
        .f64("dt_s", steps().map(|s| s.dt_s))
        .f64("action", steps().map(|s| s.action))
        .dict("mode", steps().map(|s| s.mode.as_str()))
        .f64("force_kn", steps().map(|s| s.force_kn))
        .f64("accel_mps2", steps().map(|s| s.accel_mps2))
        .f64("jerk_mps3", steps().map(|s| s.jerk_mps3))
        .f64(
            "energy_traction_kwh",
            steps().map(|s| s.energy_traction_kwh),
        )
        .f64("energy_regen_kwh", steps().map(|s| s.energy_regen_kwh))
        .f64("limit_kmh", steps().map(|s| mps_to_kmh(s.limit_mps)))
        .bool("overspeed", steps().map(|s| s.overspeed))
        .dict("speed_band", steps().map(|s| s.speed_band.as_str()))
        .f64("reward", steps().map(|s| s.reward.total))
        .f64("reward_energy", steps().map(|s| s.reward.energy))
        .f64("reward_time", steps().map(|s| s.reward.time))
        .f64("reward_comfort", steps().map(|s| s.reward.comfort))
        .bool("terminal", steps().map(|s| s.terminal))
        .into_batch("trajectory")
}
