//! Reference computations that need no learning: the minimum running time of a section
//! (full traction, held at the static limit, latest full braking) and the schedule feasibility
//! check built on it.
//!
//! The profile is integrated on a fine distance grid (default 0.5 m), independent of the
//! environment's `dx`, so it is the physics' bound rather than the discretised MDP's. The same
//! backward braking integration gives [`BrakingEnvelope`], the curve fixed policies track.

use crate::line::Section;
use crate::vehicle::{curve_acceleration_mps2, gradient_acceleration_mps2, Vehicle};

/// Grid spacing (m) of the reference integrations.
pub(crate) const DEFAULT_GRID_M: f64 = 0.5;

/// A speed profile on a uniform distance grid: `speeds_mps[i]` at `i * grid_m` (the last point is
/// the stopping point).
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedProfile {
    pub grid_m: f64,
    pub speeds_mps: Vec<f64>,
}

impl SpeedProfile {
    /// Running time (s) along the profile: sum of 2 h / (v_i + v_{i+1}).
    pub fn running_time_s(&self) -> f64 {
        self.speeds_mps
            .windows(2)
            .map(|w| {
                let h = self.grid_m;
                if w[0] + w[1] > 0.0 {
                    2.0 * h / (w[0] + w[1])
                } else {
                    0.0
                }
            })
            .sum()
    }

    /// Speed (m/s) at `x_m`, linear in v^2 between grid points (constant acceleration).
    #[inline]
    pub fn speed_at(&self, x_m: f64) -> f64 {
        let pos = (x_m / self.grid_m).max(0.0);
        let i = (pos.floor() as usize).min(self.speeds_mps.len() - 1);
        if i + 1 >= self.speeds_mps.len() {
            return self.speeds_mps[i];
        }
        let f = pos - i as f64;
        let (a, b) = (self.speeds_mps[i], self.speeds_mps[i + 1]);
        ((1.0 - f) * a * a + f * b * b).sqrt()
    }
}

/// The uniform grid over a section and the static limit each grid point must respect: the lower
/// of the limits on either side within one grid cell (so a limit drop is met on arrival).
struct Grid {
    h: f64,
    positions: Vec<f64>,
    cap_mps: Vec<f64>,
    track_accel: Vec<f64>,
}

impl Grid {
    fn new(section: &Section, requested_h: f64) -> Grid {
        let n = (section.length_m / requested_h).ceil().max(1.0) as usize;
        let h = section.length_m / n as f64;
        let positions: Vec<f64> = (0..=n).map(|i| i as f64 * h).collect();
        let cap_mps = positions
            .iter()
            .map(|&x| {
                let before = section.speed_limit_mps((x - h).max(0.0));
                let here = section.speed_limit_mps(x);
                // The stopping point's 0 applies at length_m only, not on the cell before it.
                let after = section.speed_limit_mps((x + h).min(section.length_m - 1e-9));
                before.min(here).min(after)
            })
            .collect::<Vec<_>>();
        let mut cap_mps = cap_mps;
        cap_mps[n] = 0.0;
        let track_accel = positions
            .iter()
            .map(|&x| {
                let x1 = (x + h).min(section.length_m);
                if x1 <= x {
                    return 0.0;
                }
                section
                    .gradient_permille
                    .mean_of(x, x1, gradient_acceleration_mps2)
                    + section
                        .curve_radius_m
                        .mean_of(x, x1, curve_acceleration_mps2)
            })
            .collect();
        Grid {
            h,
            positions,
            cap_mps,
            track_accel,
        }
    }
}

/// Full-traction acceleration (m/s^2) at grid cell `i`, bounded by the vehicle's limit.
fn traction_accel(vehicle: &Vehicle, track_accel: f64, v: f64) -> f64 {
    let a = vehicle.max_traction_kn(v) / vehicle.mass_t() - vehicle.davis_resistance_mps2(v)
        + track_accel;
    a.min(vehicle.max_acceleration_mps2())
}

/// Deceleration (m/s^2, positive) with `share` of the full braking force, bounded by the limit.
fn braking_decel(vehicle: &Vehicle, track_accel: f64, v: f64, share: f64) -> f64 {
    let d = share * vehicle.max_braking_kn(v) / vehicle.mass_t() + vehicle.davis_resistance_mps2(v)
        - track_accel;
    d.min(vehicle.max_deceleration_mps2())
}

/// Backward integration of the braking curve from the stopping point and from every limit drop:
/// the highest speed at each grid point from which `braking_share` of the full brake still meets
/// every limit ahead.
fn braking_curve(vehicle: &Vehicle, grid: &Grid, braking_share: f64) -> Vec<f64> {
    let n = grid.positions.len() - 1;
    let mut v = vec![0.0; n + 1];
    for i in (0..n).rev() {
        let ahead = v[i + 1];
        let d = braking_decel(vehicle, grid.track_accel[i], ahead, braking_share).max(0.0);
        v[i] = (ahead * ahead + 2.0 * d * grid.h)
            .sqrt()
            .min(grid.cap_mps[i]);
    }
    v
}

/// The fastest profile: full traction (held at the limit) until the latest full braking.
pub(crate) fn minimum_time_profile(
    section: &Section,
    vehicle: &Vehicle,
    grid_m: f64,
) -> SpeedProfile {
    let grid = Grid::new(section, grid_m);
    let brake = braking_curve(vehicle, &grid, 1.0);
    let n = grid.positions.len() - 1;
    let mut v = vec![0.0; n + 1];
    for i in 0..n {
        let a = traction_accel(vehicle, grid.track_accel[i], v[i]);
        let reach = (v[i] * v[i] + 2.0 * a * grid.h).max(0.0).sqrt();
        v[i + 1] = reach.min(brake[i + 1]);
    }
    SpeedProfile {
        grid_m: grid.h,
        speeds_mps: v,
    }
}

/// The braking curve fixed policies plan against: static limits and every braking curve towards
/// them, with `braking_share` of the full brake (a margin below 1 leaves headroom for the
/// environment's coarser steps).
#[derive(Debug, Clone)]
pub struct BrakingEnvelope {
    pub profile: SpeedProfile,
}

impl BrakingEnvelope {
    pub fn new(section: &Section, vehicle: &Vehicle, braking_share: f64) -> BrakingEnvelope {
        let grid = Grid::new(section, DEFAULT_GRID_M);
        BrakingEnvelope {
            profile: SpeedProfile {
                grid_m: grid.h,
                speeds_mps: braking_curve(vehicle, &grid, braking_share),
            },
        }
    }

    /// Highest constant acceleration (m/s^2) over `[x0, x0 + dx]` starting at `v0` that stays at
    /// least `margin_mps` under the envelope at every grid point of the step and at its end.
    #[inline]
    pub fn max_accel_over(&self, x0_m: f64, dx_m: f64, v0_mps: f64, margin_mps: f64) -> f64 {
        let h = self.profile.grid_m;
        let speeds = &self.profile.speeds_mps;
        let first = (x0_m / h).floor() as usize + 1;
        let last = (((x0_m + dx_m) / h).floor() as usize).min(speeds.len() - 1);
        let candidates = (first..=last)
            .map(|i| (i as f64 * h - x0_m, speeds[i]))
            .chain(std::iter::once((dx_m, self.profile.speed_at(x0_m + dx_m))));
        let mut best = f64::INFINITY;
        for (s, envelope) in candidates {
            if s <= 0.0 || s > dx_m + 1e-9 {
                continue;
            }
            let cap = (envelope - margin_mps).max(0.0);
            best = best.min((cap * cap - v0_mps * v0_mps) / (2.0 * s));
        }
        best
    }
}

/// Whether a section's schedule can be run, and which time the pipeline plans with.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduleCheck {
    pub min_running_time_s: f64,
    pub scheduled_time_s: f64,
    /// scheduled - minimum (s); negative means infeasible.
    pub slack_s: f64,
    pub feasible: bool,
    /// The time the pipeline uses: the published one if feasible, else the alternative.
    pub planned_time_s: f64,
    pub uses_alternative: bool,
}

/// Minimum running time against the published schedule, falling back to the recorded alternative
/// time when the published one is below the minimum (up-7).
pub fn schedule_check(section: &Section, vehicle: &Vehicle) -> ScheduleCheck {
    let min_running_time_s =
        minimum_time_profile(section, vehicle, DEFAULT_GRID_M).running_time_s();
    let slack_s = section.scheduled_time_s - min_running_time_s;
    let feasible = slack_s >= 0.0;
    let alternative = section
        .alternative_scheduled_time_s
        .filter(|&t| !feasible && t >= min_running_time_s);
    ScheduleCheck {
        min_running_time_s,
        scheduled_time_s: section.scheduled_time_s,
        slack_s,
        feasible,
        planned_time_s: alternative.unwrap_or(section.scheduled_time_s),
        uses_alternative: alternative.is_some(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::line::Line;

    #[test]
    fn up7_published_time_is_infeasible_and_the_alternative_is_used() {
        let line = Line::shipped();
        let check = schedule_check(line.section("up-7").unwrap(), line.vehicle());
        assert!(!check.feasible, "{check:?}");
        assert!(check.uses_alternative);
        assert_eq!(check.planned_time_s, 138.319);
        assert!(check.min_running_time_s > 105.129 && check.min_running_time_s < 138.319);
    }

    #[test]
    fn minimum_time_profile_respects_limits_and_stops() {
        let line = Line::shipped();
        for section in line.sections() {
            let p = minimum_time_profile(section, line.vehicle(), DEFAULT_GRID_M);
            assert_eq!(*p.speeds_mps.last().unwrap(), 0.0);
            for (i, &v) in p.speeds_mps.iter().enumerate() {
                let x = i as f64 * p.grid_m;
                assert!(
                    v <= section.speed_limit_mps(x) + 1e-9,
                    "{} at {x}",
                    section.id
                );
            }
        }
    }

    #[test]
    fn minimum_time_converges_with_the_grid() {
        let line = Line::shipped();
        let s = line.section("up-3").unwrap();
        let coarse = minimum_time_profile(s, line.vehicle(), 0.5).running_time_s();
        let fine = minimum_time_profile(s, line.vehicle(), 0.125).running_time_s();
        assert!((coarse - fine).abs() / fine < 1e-3, "{coarse} vs {fine}");
    }
}
