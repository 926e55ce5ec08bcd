//! The MDP of section III.E ("Algorithm Implementation"): a distance-stepped train on one section.
//!
//! State `(loc, vel, time)` (`eq:stateset`), action `a` in [-1, 1] (`eq:actionset`: a > 0 traction
//! share, a < 0 braking share), reward `eq:energy`, `eq:time`, `eq:comfort`, `eq:reward`
//! ([`crate::reward`]). Each step holds the action over `dx` metres: with the resulting
//! acceleration `acc` (constant over the step), `v_{k+1}^2 = v_k^2 + 2 acc dx` and
//! `dt = 2 dx / (v_k + v_{k+1})`.
//!
//! Modelling choices, each documented where it is made:
//! - forces and resistances are evaluated at the step's entry speed `v_k`, efficiencies at the
//!   step's mean speed (the data file's `v_mean`); only the electric share
//!   of a braking force regenerates (the friction brake blends in below 6 km/h); gradient and curve
//!   resistance are averaged exactly over `[x_k, x_k + dx]` (the step function's integral);
//! - the resulting acceleration is bounded by the vehicle's +-1.2 m/s^2 by reducing the applied
//!   motor force (the drive's acceleration limiter), so energy follows the force actually applied;
//! - the speed floor (the paper's `speed > 1`, 1 km/h) keeps `dt` finite: braking is cut back so the
//!   train does not fall below it before the last step, and if resistance alone would take it below,
//!   the speed is held at the floor and the step says so (`floor_clamped`); see "Low speeds";
//! - the last step ends at the stopping point, whose static limit is 0: the train must have
//!   stopped (arrival speed <= [`STOP_TOLERANCE_MPS`]); stopping short is allowed and the distance
//!   short is recorded, arriving faster is an overrun and counts as overspeed.
//!
//! # Low speeds
//!
//! A distance-stepped step lasts `dt = 2 dx / (v_k + v_{k+1})`, so near rest one step costs a lot
//! of time: 40 m at the floor is 145 s. How low speeds are modelled:
//! - **The floor is 1 km/h** (`speed_floor_kmh`). The paper's label set
//!   `L = {speed<1, 1<=speed<=119, speed>119}` is in km/h (119 with a 120 km/h limit); the group's
//!   own time-stepped simulator (OptBench) clamps at 1 m/s, which is `speed_floor_kmh = 3.6`.
//! - **Coasting (or braking) at the floor holds the floor.** Where resistance alone would take the
//!   train below it mid-route, the speed is held there, as OptBench's clamp does; the holding
//!   force is not modelled (no energy). A real train would stop within a metre or two; a
//!   distance-stepped episode cannot stand still mid-route, and the floor is a constraint of the
//!   spec, not of the physics. Its cost is time, which the punctuality terms see (eq. `time`).
//! - **No sub-stepping.** Forces at the step's entry speed are accurate enough at low speed: the
//!   drive's 1.2 m/s^2 limiter binds below 35 km/h at full traction and Davis resistance barely
//!   changes there. Measured with constant actions 0.05, 0.1 and 0.3 (the same policy at any
//!   `dx`: `ssa-drl simulate --policy constant:A --dx 40` and `--dx 1`) on up-3, up-4, up-7 and
//!   down-3: running time within 0.34 % and energy within 0.25 %, including steps of 27-39 s
//!   (and of 144 s at the floor on up-7, where weak traction stalls). A step bounded in time instead
//!   would end between the grid's points: it would change the paper's step count, the shield's
//!   per-step winning region and Algorithm 2's update schedule, for no accuracy gain.
//! - **The switching clauses exempt a changeover at creep speed.** The shield's spec forbids a
//!   direct traction <-> braking change: one coasting step stands for the drive's changeover
//!   interval, 1-3 s at line speed. At the floor the same step lasts 145 s, so one bad action
//!   (braking to the floor mid-route, then traction) cost a third of a run. A step that ends
//!   moving at or below `creep_speed_kmh` (10 km/h) is labelled `creep` (the train is nearly at
//!   rest, as at every departure, where the brake is released into traction), and the default
//!   spec's switching clauses do not apply after it. Below 10 km/h a forced 40 m coasting step
//!   would last 15 s or more on level track, and the direct changeover's jerk there is at most
//!   2.4 m/s^2 over a traction step of about 6 s or more (0.4 m/s^3, against the comfort
//!   threshold sigma = 3). `creep_speed_kmh = 0` (no step creeps) or the shield's strict spec
//!   (`shield::ltl::STRICT_SWITCHING_SPEC`) give the paper's clauses at every speed. The label
//!   changes no physics: the environment, the fixed policies and the optimal baseline are as
//!   before; the shield's winning region is unchanged too (the exemption only adds choices).
//!
//! The environment is a pure function `transition(&state, action) -> Step` over a precomputed
//! table of steps, so rollouts (the searching tree, the shield's checks) copy a small state.
//! It knows nothing about learning, shields or files.

use serde::{Deserialize, Serialize};

use crate::line::Section;
use crate::reference;
use crate::reward::{RewardTerms, RewardWeights, StepFacts};
use crate::units::kmh_to_mps;
use crate::vehicle::{curve_acceleration_mps2, gradient_acceleration_mps2, Vehicle};

/// Arrival speed (m/s) at the stopping point that still counts as stopped (1 cm/s).
pub const STOP_TOLERANCE_MPS: f64 = 0.01;

/// Which scheduled running time the reward's punctuality term uses.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ScheduleChoice {
    /// The published time if it is feasible for the vehicle, else the section's alternative.
    #[default]
    Auto,
    /// The published `scheduled_time_s`, even if infeasible.
    Published,
    /// The section's `alternative_scheduled_time_s`.
    Alternative,
    /// A fixed time (s).
    Fixed(f64),
}

/// Environment settings, as written in a pipeline (all optional, paper defaults).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Distance step (m); `None` = the section's default (reproduces the paper's step count).
    pub dx_m: Option<f64>,
    /// Speed floor (km/h), the paper's `speed > 1` (its label set is in km/h; OptBench's 1 m/s
    /// is 3.6 here).
    pub speed_floor_kmh: f64,
    /// Creep speed (km/h): a step ending moving at or below it is labelled `creep` (nearly at
    /// rest), which exempts the changeover after it from the default spec's switching clauses.
    /// 0 labels no step `creep` (the paper's switching clauses at every speed).
    pub creep_speed_kmh: f64,
    /// Actions with |a| <= this are coasting (no motor force). 0 = only a = 0 coasts (the paper).
    pub coast_band: f64,
    pub schedule: ScheduleChoice,
    pub reward: RewardWeights,
    /// Truncate episodes after this many steps (`None`: the section's step count).
    pub max_steps: Option<u32>,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            dx_m: None,
            speed_floor_kmh: 1.0,
            creep_speed_kmh: 10.0,
            coast_band: 0.0,
            schedule: ScheduleChoice::Auto,
            reward: RewardWeights::default(),
            max_steps: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    #[error("section {section}: {key}: {problem}")]
    Config {
        section: String,
        key: String,
        problem: String,
    },
    #[error("action {0} is not a number in [-1, 1]")]
    InvalidAction(f64),
    #[error("the episode is over: reset before stepping again")]
    EpisodeOver,
}

/// Operating mode of a step, from the sign of the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    Traction,
    Coasting,
    Braking,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Traction => "traction",
            Mode::Coasting => "coasting",
            Mode::Braking => "braking",
        }
    }
}

/// Speed relative to the static limit, over a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SpeedBand {
    /// At rest at the end of the step.
    Stopped,
    /// Moving below the speed floor.
    BelowFloor,
    /// Between the floor and the static limit everywhere on the step.
    WithinLimit,
    /// Above the static limit somewhere on the step (or arriving at the stopping point moving).
    Overspeed,
}

impl SpeedBand {
    pub fn as_str(self) -> &'static str {
        match self {
            SpeedBand::Stopped => "stopped",
            SpeedBand::BelowFloor => "below-floor",
            SpeedBand::WithinLimit => "within-limit",
            SpeedBand::Overspeed => "overspeed",
        }
    }
}

/// The environment state: the paper's `(loc, vel, time)` plus what the next step needs
/// (step index, last acceleration and mode for the jerk and switching rules).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvState {
    pub step: u32,
    pub loc_m: f64,
    pub vel_mps: f64,
    pub time_s: f64,
    pub accel_mps2: f64,
    pub mode: Mode,
    pub done: bool,
}

impl EnvState {
    /// The agent's observation, `eq:stateset`: (loc m, vel m/s, time s).
    #[inline]
    pub fn observation(&self) -> [f64; 3] {
        [self.loc_m, self.vel_mps, self.time_s]
    }
}

/// Everything one step did; `next` is the state after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub next: EnvState,
    /// The action as given.
    pub action: f64,
    pub mode: Mode,
    /// Motor force actually applied (kN): positive traction, negative braking.
    pub force_kn: f64,
    /// Resulting acceleration over the step (m/s^2).
    pub accel_mps2: f64,
    /// |a_k - a_{k-1}| / dt (m/s^3).
    pub jerk_mps3: f64,
    pub distance_m: f64,
    pub dt_s: f64,
    pub energy_traction_kwh: f64,
    pub energy_regen_kwh: f64,
    /// Lowest static limit over the step (m/s); 0 on the last step (the stopping point).
    pub limit_mps: f64,
    /// Highest (speed - static limit) over the step (m/s); positive means overspeed.
    pub limit_excess_mps: f64,
    pub overspeed: bool,
    pub speed_band: SpeedBand,
    pub reward: RewardTerms,
    /// The train reached the stopping point (stopped or overran): the episode ends.
    pub terminal: bool,
    /// The step cap ended the episode early.
    pub truncated: bool,
    /// Distance (m) between where the train stopped and the stopping point (terminal steps).
    pub stop_short_m: f64,
    /// Resistance alone would have taken the train below the speed floor; it was held there.
    pub floor_clamped: bool,
}

/// Precomputed geometry of one distance step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StepGeometry {
    x0_m: f64,
    dx_m: f64,
    /// Gravity plus curve resistance averaged over the step (m/s^2).
    track_accel_mps2: f64,
    /// Index range into `TrainEnv::limit_pieces`.
    pieces: (u32, u32),
    min_limit_mps: f64,
}

/// A piece of constant static limit inside a step: offsets from the step start (m), limit (m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
struct LimitPiece {
    from_m: f64,
    to_m: f64,
    limit_mps: f64,
}

/// A section made steppable: the vehicle, the step table and the validated settings.
#[derive(Debug, Clone)]
pub struct TrainEnv {
    section_id: String,
    vehicle: Vehicle,
    length_m: f64,
    steps: Vec<StepGeometry>,
    limit_pieces: Vec<LimitPiece>,
    floor_mps: f64,
    creep_mps: f64,
    coast_band: f64,
    scheduled_time_s: f64,
    scheduled_avg_speed_mps: f64,
    reward: RewardWeights,
    max_steps: u32,
}

impl TrainEnv {
    /// Validates `config` against the section and precomputes the step table.
    pub fn new(
        section: &Section,
        vehicle: &Vehicle,
        config: &EnvConfig,
    ) -> Result<TrainEnv, EnvError> {
        let err = |key: &str, problem: String| EnvError::Config {
            section: section.id.clone(),
            key: key.to_string(),
            problem,
        };
        let dx = config.dx_m.unwrap_or(section.default_dx_m);
        if !(dx.is_finite() && dx > 0.0 && dx <= section.length_m) {
            return Err(err(
                "dx_m",
                format!(
                    "{dx} must be positive and at most the section length {} m",
                    section.length_m
                ),
            ));
        }
        // A train held at the floor must be legal everywhere on the route, or no run is safe.
        let lowest_limit_kmh = section
            .speed_limit_kmh
            .pieces(0.0, section.length_m)
            .into_iter()
            .map(|(_, _, limit)| limit)
            .fold(f64::INFINITY, f64::min);
        let floor = config.speed_floor_kmh;
        if !(floor.is_finite() && floor > 0.0 && floor < lowest_limit_kmh) {
            return Err(err(
                "speed_floor_kmh",
                format!(
                    "{floor} must be a positive speed below the section's lowest speed limit \
                     {lowest_limit_kmh} km/h"
                ),
            ));
        }
        if !(config.creep_speed_kmh.is_finite() && config.creep_speed_kmh >= 0.0) {
            return Err(err(
                "creep_speed_kmh",
                format!(
                    "{} must be a speed of at least 0 (0: no step creeps)",
                    config.creep_speed_kmh
                ),
            ));
        }
        if !(0.0..1.0).contains(&config.coast_band) {
            return Err(err(
                "coast_band",
                format!("{} must lie in [0, 1)", config.coast_band),
            ));
        }
        config
            .reward
            .check()
            .map_err(|(key, problem)| err(&format!("reward.{key}"), problem))?;
        let scheduled_time_s = resolve_schedule(section, vehicle, config.schedule)
            .map_err(|problem| err("schedule", problem))?;
        let (steps, limit_pieces) = step_table(section, dx);
        let n_steps = steps.len() as u32;
        let max_steps = match config.max_steps {
            Some(0) => return Err(err("max_steps", "must be at least 1".into())),
            Some(cap) => cap.min(n_steps),
            None => n_steps,
        };
        Ok(TrainEnv {
            section_id: section.id.clone(),
            vehicle: vehicle.clone(),
            length_m: section.length_m,
            steps,
            limit_pieces,
            floor_mps: kmh_to_mps(config.speed_floor_kmh),
            creep_mps: kmh_to_mps(config.creep_speed_kmh),
            coast_band: config.coast_band,
            scheduled_time_s,
            scheduled_avg_speed_mps: section.length_m / scheduled_time_s,
            reward: config.reward,
            max_steps,
        })
    }

    #[inline]
    pub fn section_id(&self) -> &str {
        &self.section_id
    }

    #[inline]
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    #[inline]
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Number of distance steps from departure to the stopping point.
    #[inline]
    pub fn n_steps(&self) -> u32 {
        self.steps.len() as u32
    }

    /// The scheduled running time the reward uses (s).
    #[inline]
    pub fn scheduled_time_s(&self) -> f64 {
        self.scheduled_time_s
    }

    #[inline]
    pub fn speed_floor_mps(&self) -> f64 {
        self.floor_mps
    }

    /// The creep speed (m/s): a step ending moving at or below it is nearly at rest.
    #[inline]
    pub fn creep_speed_mps(&self) -> f64 {
        self.creep_mps
    }

    /// Whether `step` ends moving at creep speed (the `creep` label): mid-route only, since the
    /// last step ends at rest or overruns.
    #[inline]
    pub fn creeps(&self, step: &Step) -> bool {
        let v = step.next.vel_mps;
        !step.terminal && v > 0.0 && v <= self.creep_mps
    }

    /// Start (m) and length (m) of step `k`.
    #[inline]
    pub fn step_span(&self, k: u32) -> (f64, f64) {
        let g = &self.steps[k as usize];
        (g.x0_m, g.dx_m)
    }

    /// Lowest static limit (m/s) over step `k`.
    #[inline]
    pub fn step_limit_mps(&self, k: u32) -> f64 {
        self.steps[k as usize].min_limit_mps
    }

    /// Gravity plus curve acceleration (m/s^2) averaged over step `k`.
    #[inline]
    pub fn step_track_accel_mps2(&self, k: u32) -> f64 {
        self.steps[k as usize].track_accel_mps2
    }

    /// At rest at the departure platform.
    #[inline]
    pub fn initial_state(&self) -> EnvState {
        EnvState {
            step: 0,
            loc_m: 0.0,
            vel_mps: 0.0,
            time_s: 0.0,
            accel_mps2: 0.0,
            mode: Mode::Coasting,
            done: false,
        }
    }

    /// Operating mode an action selects.
    #[inline]
    pub fn mode_of(&self, action: f64) -> Mode {
        if action > self.coast_band {
            Mode::Traction
        } else if action < -self.coast_band {
            Mode::Braking
        } else {
            Mode::Coasting
        }
    }

    /// One step from `state` holding `action` over the step's distance.
    #[inline]
    pub fn transition(&self, state: &EnvState, action: f64) -> Result<Step, EnvError> {
        if !(-1.0..=1.0).contains(&action) {
            return Err(EnvError::InvalidAction(action));
        }
        if state.done || state.step >= self.n_steps() {
            return Err(EnvError::EpisodeOver);
        }
        let k = state.step;
        let geometry = self.steps[k as usize];
        let is_last = k + 1 == self.n_steps();
        let v0 = state.vel_mps;
        let mode = self.mode_of(action);

        // Resulting acceleration, with the drive's +-1.2 m/s^2 limiter and the speed floor.
        let resist = -self.vehicle.davis_resistance_mps2(v0) + geometry.track_accel_mps2;
        let mut motor = match mode {
            Mode::Traction => action * self.vehicle.max_traction_kn(v0) / self.vehicle.mass_t(),
            Mode::Braking => action * self.vehicle.max_braking_kn(v0) / self.vehicle.mass_t(),
            Mode::Coasting => 0.0,
        };
        if mode == Mode::Traction && motor + resist > self.vehicle.max_acceleration_mps2() {
            motor = (self.vehicle.max_acceleration_mps2() - resist).max(0.0);
        }
        if mode == Mode::Braking && motor + resist < -self.vehicle.max_deceleration_mps2() {
            motor = (-self.vehicle.max_deceleration_mps2() - resist).min(0.0);
        }
        let dx = geometry.dx_m;
        let floor_sq = self.floor_mps * self.floor_mps;
        if !is_last && mode == Mode::Braking && v0 * v0 + 2.0 * (motor + resist) * dx < floor_sq {
            // Brake only down to the floor: the paper's speed > 1 bound, kept with real forces.
            motor = ((floor_sq - v0 * v0) / (2.0 * dx) - resist).min(0.0);
        }
        let accel = motor + resist;
        let mut v1_sq = v0 * v0 + 2.0 * accel * dx;

        let mut floor_clamped = false;
        let mut distance = dx;
        let mut stopped = false;
        if is_last {
            if v1_sq <= STOP_TOLERANCE_MPS * STOP_TOLERANCE_MPS {
                stopped = true;
                distance = if accel < 0.0 {
                    (v0 * v0 / (-2.0 * accel)).min(dx)
                } else if v0 > 0.0 {
                    dx
                } else {
                    0.0
                };
                v1_sq = 0.0;
            }
        } else if v1_sq < floor_sq {
            floor_clamped = true;
            v1_sq = floor_sq;
        }
        let v1 = v1_sq.sqrt();
        let dt = if v0 + v1 > 0.0 {
            2.0 * distance / (v0 + v1)
        } else {
            0.0
        };

        let force_kn = motor * self.vehicle.mass_t();
        // Efficiencies at the step's mean speed (the data's `v_mean`): at the entry speed a start
        // from rest would see the motor's 9 % efficiency at 0 km/h for a whole step.
        let v_mean = 0.5 * (v0 + v1);
        let (energy_traction_kwh, energy_regen_kwh) = match mode {
            Mode::Traction => (
                self.vehicle.traction_energy_kwh(force_kn, distance, v_mean),
                0.0,
            ),
            Mode::Braking => {
                // Only the electric share of the braking force regenerates.
                let electric_kn = (-force_kn).min(self.vehicle.electric_braking_kn(v0));
                (
                    0.0,
                    self.vehicle.regen_energy_kwh(electric_kn, distance, v_mean),
                )
            }
            Mode::Coasting => (0.0, 0.0),
        };
        let jerk_mps3 = if dt > 0.0 {
            (accel - state.accel_mps2).abs() / dt
        } else {
            0.0
        };

        let mut limit_excess = self.limit_excess(geometry, v0, accel, distance, floor_clamped);
        let mut limit_mps = geometry.min_limit_mps;
        if is_last {
            limit_mps = 0.0;
            if !stopped {
                // Arriving at the stopping point moving: an overrun of a limit of 0.
                limit_excess = limit_excess.max(v1);
            }
        }
        let overspeed = limit_excess > 0.0;
        let speed_band = if overspeed {
            SpeedBand::Overspeed
        } else if v1 == 0.0 {
            SpeedBand::Stopped
        } else if v1 < self.floor_mps {
            SpeedBand::BelowFloor
        } else {
            SpeedBand::WithinLimit
        };

        let time_s = state.time_s + dt;
        let truncated = !is_last && k + 1 >= self.max_steps;
        let facts = StepFacts {
            energy_traction_kwh,
            energy_regen_kwh,
            avg_speed_mps: if dt > 0.0 { distance / dt } else { 0.0 },
            jerk_mps3,
            terminal_time_s: is_last.then_some(time_s),
        };
        let reward =
            self.reward
                .evaluate(&facts, self.scheduled_time_s, self.scheduled_avg_speed_mps);
        Ok(Step {
            next: EnvState {
                step: k + 1,
                loc_m: geometry.x0_m + distance,
                vel_mps: v1,
                time_s,
                accel_mps2: accel,
                mode,
                done: is_last || truncated,
            },
            action,
            mode,
            force_kn,
            accel_mps2: accel,
            jerk_mps3,
            distance_m: distance,
            dt_s: dt,
            energy_traction_kwh,
            energy_regen_kwh,
            limit_mps,
            limit_excess_mps: limit_excess,
            overspeed,
            speed_band,
            reward,
            terminal: is_last,
            truncated,
            stop_short_m: if is_last {
                self.length_m - (geometry.x0_m + distance)
            } else {
                0.0
            },
            floor_clamped,
        })
    }

    /// Highest speed minus static limit over the travelled part of a step. Within a step v^2 is
    /// linear in distance, so on each piece of constant limit the highest speed is at an end.
    #[inline]
    fn limit_excess(
        &self,
        g: StepGeometry,
        v0: f64,
        accel: f64,
        travelled_m: f64,
        floor_clamped: bool,
    ) -> f64 {
        let v_sq_at = |s: f64| {
            if floor_clamped {
                // Decelerating to (and held at) the floor: never faster than at entry.
                v0 * v0
            } else {
                (v0 * v0 + 2.0 * accel * s).max(0.0)
            }
        };
        let (lo, hi) = g.pieces;
        let mut excess = f64::NEG_INFINITY;
        for piece in &self.limit_pieces[lo as usize..hi as usize] {
            if piece.from_m > travelled_m {
                break;
            }
            let end = piece.to_m.min(travelled_m);
            let v_max = v_sq_at(piece.from_m).max(v_sq_at(end)).sqrt();
            excess = excess.max(v_max - piece.limit_mps);
        }
        excess
    }
}

/// The scheduled time for the reward: `Auto` keeps the published time when the vehicle can make it
/// and otherwise falls back to the recorded alternative (up-7: 105.129 s -> 138.319 s).
pub(crate) fn resolve_schedule(
    section: &Section,
    vehicle: &Vehicle,
    choice: ScheduleChoice,
) -> Result<f64, String> {
    match choice {
        ScheduleChoice::Published => Ok(section.scheduled_time_s),
        ScheduleChoice::Alternative => section.alternative_scheduled_time_s.ok_or_else(|| {
            "`alternative` asked for, but the section has no alternative_scheduled_time_s".into()
        }),
        ScheduleChoice::Fixed(t) if t.is_finite() && t > 0.0 => Ok(t),
        ScheduleChoice::Fixed(t) => Err(format!("fixed time {t} must be positive")),
        ScheduleChoice::Auto => Ok(reference::schedule_check(section, vehicle).planned_time_s),
    }
}

/// Splits the section into steps of `dx` (the last one shorter if `dx` does not divide the
/// length) and precomputes each step's averaged track acceleration and its limit pieces.
fn step_table(section: &Section, dx: f64) -> (Vec<StepGeometry>, Vec<LimitPiece>) {
    let n = (section.length_m / dx - 1e-9).ceil().max(1.0) as usize;
    let mut steps = Vec::with_capacity(n);
    let mut pieces = Vec::new();
    for k in 0..n {
        let x0 = k as f64 * dx;
        let x1 = if k + 1 == n {
            section.length_m
        } else {
            (x0 + dx).min(section.length_m)
        };
        let track_accel = section
            .gradient_permille
            .mean_of(x0, x1, gradient_acceleration_mps2)
            + section
                .curve_radius_m
                .mean_of(x0, x1, curve_acceleration_mps2);
        let lo = pieces.len() as u32;
        let mut min_limit = f64::INFINITY;
        for (a, b, limit_kmh) in section.speed_limit_kmh.pieces(x0, x1) {
            let limit_mps = kmh_to_mps(limit_kmh);
            min_limit = min_limit.min(limit_mps);
            pieces.push(LimitPiece {
                from_m: a - x0,
                to_m: b - x0,
                limit_mps,
            });
        }
        steps.push(StepGeometry {
            x0_m: x0,
            dx_m: x1 - x0,
            track_accel_mps2: track_accel,
            pieces: (lo, pieces.len() as u32),
            min_limit_mps: min_limit,
        });
    }
    (steps, pieces)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::line::Line;

    fn env(id: &str) -> TrainEnv {
        let line = Line::shipped();
        TrainEnv::new(
            line.section(id).unwrap(),
            line.vehicle(),
            &EnvConfig::default(),
        )
        .unwrap()
    }

    /// Rollouts (the searching tree, the shield's checks) copy states by value; ARCHITECTURE.md
    /// quotes this size, so a new field shows up here first.
    #[test]
    fn a_state_is_forty_bytes() {
        assert_eq!(std::mem::size_of::<EnvState>(), 40);
    }

    #[test]
    fn step_counts_follow_the_paper() {
        assert_eq!(env("up-1").n_steps(), 146);
        assert_eq!(env("up-3").n_steps(), 165);
        assert_eq!(env("down-4").n_steps(), 54);
        assert_eq!(env("up-8").n_steps(), 107);
    }

    #[test]
    fn invalid_actions_are_rejected_not_clipped() {
        let e = env("up-1");
        let s = e.initial_state();
        for bad in [f64::NAN, 1.0001, -1.5, f64::INFINITY] {
            assert!(matches!(
                e.transition(&s, bad),
                Err(EnvError::InvalidAction(_))
            ));
        }
    }

    #[test]
    fn stepping_past_the_end_is_an_error() {
        let e = env("up-4");
        let mut s = e.initial_state();
        s.done = true;
        assert_eq!(e.transition(&s, 0.0), Err(EnvError::EpisodeOver));
    }

    #[test]
    fn traction_from_rest_is_limited_to_the_vehicle_acceleration() {
        let e = env("up-5");
        let step = e.transition(&e.initial_state(), 1.0).unwrap();
        assert!(step.accel_mps2 <= 1.2 + 1e-12);
        assert_eq!(step.mode, Mode::Traction);
        assert!(step.energy_traction_kwh > 0.0 && step.energy_regen_kwh == 0.0);
    }

    #[test]
    fn auto_schedule_replaces_the_infeasible_up7_time() {
        assert_eq!(env("up-7").scheduled_time_s(), 138.319);
        assert_eq!(env("up-6").scheduled_time_s(), 105.129);
    }

    #[test]
    fn bad_settings_name_their_key() {
        let line = Line::shipped();
        let s = line.section("up-1").unwrap();
        let cases = [
            (
                EnvConfig {
                    dx_m: Some(-1.0),
                    ..EnvConfig::default()
                },
                "dx_m",
            ),
            (
                EnvConfig {
                    speed_floor_kmh: 0.0,
                    ..EnvConfig::default()
                },
                "speed_floor_kmh",
            ),
            (
                EnvConfig {
                    speed_floor_kmh: 1e300,
                    ..EnvConfig::default()
                },
                "speed_floor_kmh",
            ),
            (
                EnvConfig {
                    creep_speed_kmh: -1.0,
                    ..EnvConfig::default()
                },
                "creep_speed_kmh",
            ),
            (
                EnvConfig {
                    coast_band: 1.0,
                    ..EnvConfig::default()
                },
                "coast_band",
            ),
            (
                EnvConfig {
                    schedule: ScheduleChoice::Alternative,
                    ..EnvConfig::default()
                },
                "schedule",
            ),
            (
                EnvConfig {
                    max_steps: Some(0),
                    ..EnvConfig::default()
                },
                "max_steps",
            ),
        ];
        for (config, key) in cases {
            match TrainEnv::new(s, line.vehicle(), &config) {
                Err(EnvError::Config { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: expected a config error, got {other:?}"),
            }
        }
    }
}
