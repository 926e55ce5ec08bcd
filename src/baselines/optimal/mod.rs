//! The optimal-control baseline: the minimum-energy speed profile of a section, by dynamic
//! programming over (distance step, speed grid[, last mode]) on the environment itself.
//!
//! What no learned controller can beat: the least net energy (traction drawn minus regeneration
//! fed back, kWh) the physics allows for a running time `T <= T_max`, starting and stopping at
//! rest, never above a static limit. The DP uses exactly the environment's model and stepping:
//! every transition is [`TrainEnv::transition`] from a grid speed, so the optimum is a policy the
//! environment can run, and the reported numbers are the environment's replay of it.
//!
//! - State: step `k`, speed `v` on a uniform grid; with the shield's switching rule also the mode
//!   of the previous step (no traction directly after braking or braking directly after traction,
//!   a coasting step in between). The `free` rules have no such constraint: the physics' limit.
//! - Control: actions on a uniform grid of [-1, 1] (0 included, the only coasting action). On the
//!   last step the train must stop exactly at the stopping point: the action is solved for, not
//!   taken from the grid.
//! - Time: a Lagrange multiplier `lambda` (kWh/s) prices running time; the DP minimises
//!   `E_net + lambda T` and `lambda` is bisected (geometrically) to the smallest value whose
//!   replayed time meets `T_max`. Each replay is a point of the lower convex hull of the (T, E)
//!   frontier, so energy does not increase as the allowed time grows.
//! - Successor speeds fall between grid points: the value function is interpolated linearly in
//!   v^2 (v^2 is linear in distance under constant acceleration) and an interpolation touching an
//!   infeasible grid point is infeasible (conservative near the limits).
//! - The policy is the greedy one-step lookahead on the interpolated value function from the
//!   *actual* (off-grid) state, over an action grid [`REPLAY_REFINEMENT`] times finer than the
//!   table's, replayed through [`run_episode`]; the solution carries that episode, so its energy
//!   and time are the environment's own and its safety is checked by the environment's overspeed
//!   flag. With the table's coarse actions the replayed time jumps by up to 0.2 s as lambda
//!   crosses a tie (one more coasting step, one action level), so the bisection stopped that far
//!   under the limit and a grid refinement compared optima at different times; the fine replay
//!   makes those jumps small.
//! - Where a jump is left (a tie between one step's traction and coasting: down-1 ended 0.42 s
//!   under its limit), no price of time reaches the limit; [`Solver::close_gap`] interpolates the
//!   tied step's action between the bracket's two profiles and bisects it on the replayed time,
//!   so the profile ends at its limit as a time-constrained optimum does, with less energy than
//!   the fast side of the tie (measured: every section and both rule sets within 0.020 s of its
//!   scheduled time, on the base and the refined grids).
//! - Grid refinement ([`refinement_study`]): halving the solver's grids (speed and action step)
//!   changes the optimum by less than 1 % of the traction energy on every section; halving the
//!   distance step changes the environment itself as well ([`Refinement::Distance`]).
//!
//! The transition table (cost, dt and successor of every grid speed and action) does not depend
//! on `lambda`, the rules or the time, so one [`Solver`] per section serves every solve.

use std::rc::Rc;

use crate::sim::env::{EnvConfig, EnvError, EnvState, Mode, TrainEnv};
use crate::sim::episode::{run_episode, Episode};
use crate::sim::line::Section;
use crate::sim::vehicle::Vehicle;

mod refinement;
pub use refinement::{distance_model_shift, refinement_study, Refinement, RefinementRow};

/// Value of an infeasible state: finite so interpolation arithmetic never makes NaN.
const INFEASIBLE: f64 = 1e30;
/// Anything at or above this is infeasible (an interpolation weight of >= 1e-10 on INFEASIBLE).
const FEASIBLE_BELOW: f64 = 1e20;
/// Price of time (kWh/s) for the minimum-time objective: 1 kWh is worth 1 ms, so energy only
/// breaks ties.
const MINIMUM_TIME_LAMBDA: f64 = 1e3;
/// Smallest price of time the bisection tries (kWh/s).
const LAMBDA_FLOOR: f64 = 1e-7;
/// Bisection stops when the replayed time is this close below the limit (s) ...
const TIME_TOLERANCE_S: f64 = 0.01;
/// ... or the bracket of lambda is this narrow (ratio) ...
const LAMBDA_RATIO_TOLERANCE: f64 = 1e-4;
/// ... or after this many DP passes.
const MAX_BISECTIONS: u32 = 60;
/// The greedy replay chooses among this many times finer action levels than the DP's table: the
/// value function is interpolated anyway, and a finer choice in the replay turns the jumps of the
/// replayed running time in lambda (one more coasting step, one action level) into small steps,
/// so the bisection can meet the time limit closely. Cheap: the replay is one path.
const REPLAY_REFINEMENT: u32 = 10;
/// Rounds of [`Solver::close_gap`]: each moves on to a later step where the bracket's two
/// profiles part, or interpolates the action there.
const GAP_ROUNDS: u32 = 8;
/// Bisections of the interpolation weight per round of [`Solver::close_gap`].
const GAP_BISECTIONS: u32 = 12;
/// Stopping short of the stopping point (m) that still counts as arriving.
pub const STOP_SHORT_TOLERANCE_M: f64 = 0.01;

/// Which switching rules the DP respects (not a pipeline variant: both solve the optimum).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rules {
    /// Any action after any action: the physics' limit.
    Free,
    /// The shield's specification: traction and braking only via a coasting step.
    Switching,
}

impl Rules {
    pub const ALL: [Rules; 2] = [Rules::Free, Rules::Switching];

    pub fn as_str(self) -> &'static str {
        match self {
            Rules::Free => "free",
            Rules::Switching => "switching",
        }
    }

    /// The policy name in result files.
    pub fn policy_name(self) -> &'static str {
        match self {
            Rules::Free => "optimal-free",
            Rules::Switching => "optimal-switching",
        }
    }

    /// Whether a step in mode `next` may follow a step in mode `prev`.
    #[inline]
    pub fn allows(self, prev: Mode, next: Mode) -> bool {
        match self {
            Rules::Free => true,
            Rules::Switching => !matches!(
                (prev, next),
                (Mode::Traction, Mode::Braking) | (Mode::Braking, Mode::Traction)
            ),
        }
    }

    /// Number of last-mode slots in the DP state.
    fn mode_slots(self) -> usize {
        match self {
            Rules::Free => 1,
            Rules::Switching => 3,
        }
    }

    /// The value-function slot a state whose last step was in `mode` lives in.
    #[inline]
    fn slot(self, mode: Mode) -> usize {
        match self {
            Rules::Free => 0,
            Rules::Switching => mode_index(mode),
        }
    }
}

impl std::str::FromStr for Rules {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "free" => Ok(Rules::Free),
            "switching" => Ok(Rules::Switching),
            _ => Err(format!("unknown rules `{s}`: use free or switching")),
        }
    }
}

#[inline]
fn mode_index(mode: Mode) -> usize {
    match mode {
        Mode::Traction => 0,
        Mode::Coasting => 1,
        Mode::Braking => 2,
    }
}

/// Per value slot (the last step's mode, [`Rules::slot`]), the modes ([`mode_index`]) the next
/// step may take: any under `free`; no braking right after traction nor traction right after
/// braking under `switching`.
fn next_modes(rules: Rules) -> &'static [&'static [usize]] {
    match rules {
        Rules::Free => &[&[0, 1, 2]],
        Rules::Switching => &[&[0, 1], &[0, 1, 2], &[2, 1]],
    }
}

/// `layer` (one slot of a step's values or times) at the successor speed of `entry`.
#[inline]
fn successor(layer: &[f64], entry: &Entry) -> f64 {
    let j = entry.next as usize;
    layer[j] + f64::from(entry.frac) * (layer[j + 1] - layer[j])
}

/// The running-time constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeLimit {
    /// The environment's scheduled time (its `ScheduleChoice`) plus `extra_s` seconds.
    Scheduled { extra_s: f64 },
    /// A fixed limit (s).
    Fixed(f64),
    /// No energy objective: the fastest run (energy only breaks ties).
    MinimumTime,
}

/// What the DP minimises besides the priced running time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Objective {
    /// Net energy (kWh): the optimal-control baseline.
    #[default]
    Energy,
    /// The paper's reward (`reward`) as a cost, without the two terms that are not a function of
    /// one step's grid transition: every step's E_t (`eq:energy`) and mid-step D^T_t
    /// (`eq:time`); the last step's energy only. The terminal D^T_t depends on the running time
    /// alone, so a sweep over time limits plus that term finds where the reward has its optimum;
    /// C_t (`eq:comfort`) depends on the previous step's acceleration, which the grid does not
    /// hold (a profile's comfort cost shows in its replayed episode).
    Reward,
}

impl Objective {
    pub fn as_str(self) -> &'static str {
        match self {
            Objective::Energy => "energy",
            Objective::Reward => "reward",
        }
    }

    /// One transition's cost under this objective.
    fn step_cost(self, step: &crate::sim::env::Step) -> f64 {
        match self {
            Objective::Energy => step.energy_traction_kwh - step.energy_regen_kwh,
            Objective::Reward if step.terminal => step.reward.energy,
            Objective::Reward => step.reward.energy + step.reward.time,
        }
    }

    /// A replayed run's cost under this objective (what [`Objective::step_cost`] sums).
    fn run_cost(self, episode: &Episode) -> f64 {
        let s = &episode.summary;
        match self {
            Objective::Energy => s.energy_net_kwh(),
            Objective::Reward => s.reward_energy + s.reward_time_steps,
        }
    }
}

impl std::str::FromStr for Objective {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "energy" => Ok(Objective::Energy),
            "reward" => Ok(Objective::Reward),
            other => Err(format!("unknown objective `{other}` (energy, reward)")),
        }
    }
}

/// Grid and model settings of the DP.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimalConfig {
    pub rules: Rules,
    pub time: TimeLimit,
    pub objective: Objective,
    /// The environment the optimum must be achievable in (distance step, floor, schedule).
    pub env: EnvConfig,
    /// Speed grid spacing (m/s).
    pub speed_step_mps: f64,
    /// Non-zero action levels per sign: actions are `i / levels`, `i = -levels ..= levels`.
    pub action_levels_per_side: u32,
}

impl Default for OptimalConfig {
    fn default() -> Self {
        OptimalConfig {
            rules: Rules::Switching,
            time: TimeLimit::Scheduled { extra_s: 0.0 },
            objective: Objective::Energy,
            env: EnvConfig::default(),
            speed_step_mps: 0.05,
            action_levels_per_side: 20,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimalError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("section {section}: {key}: {problem}")]
    Config {
        section: String,
        key: String,
        problem: String,
    },
    #[error(
        "section {section}: running time {limit_s:.3} s is below the fastest the DP can run \
         ({fastest_s:.3} s)"
    )]
    Infeasible {
        section: String,
        limit_s: f64,
        fastest_s: f64,
    },
    #[error("section {section}: the DP policy has no admissible action at step {step} (v = {vel_mps:.3} m/s)")]
    Replay {
        section: String,
        step: u32,
        vel_mps: f64,
    },
}

/// An optimal profile: the action sequence and its replay in the environment.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimalSolution {
    pub section: String,
    pub rules: Rules,
    /// The running-time limit (s); `None` for the minimum-time objective.
    pub time_limit_s: Option<f64>,
    /// The price of time the bisection settled on (kWh/s; cost units per s with
    /// [`Objective::Reward`]).
    pub lambda_kwh_per_s: f64,
    /// The objective's value of the replayed run ([`Objective`]): what the solver minimised.
    pub cost: f64,
    /// One action per step; replaying them through `run_episode` gives `episode` exactly.
    pub actions: Vec<f64>,
    pub episode: Episode,
    /// The DP's own estimate of `E_net + lambda T` at departure (interpolated values).
    pub dp_objective: f64,
    /// DP passes (backward sweep + replay) the bisection used.
    pub passes: u32,
}

impl OptimalSolution {
    pub fn running_time_s(&self) -> f64 {
        self.episode.summary.running_time_s
    }

    pub fn energy_net_kwh(&self) -> f64 {
        self.episode.summary.energy_net_kwh()
    }

    pub fn energy_traction_kwh(&self) -> f64 {
        self.episode.summary.energy_traction_kwh
    }

    pub fn energy_regen_kwh(&self) -> f64 {
        self.episode.summary.energy_regen_kwh
    }
}

/// Solves one section: builds the [`Solver`] and runs `config`'s rules and time limit.
pub fn solve(
    section: &Section,
    vehicle: &Vehicle,
    config: &OptimalConfig,
) -> Result<OptimalSolution, OptimalError> {
    Solver::new(section, vehicle, config)?.solve(config.rules, config.time)
}

/// One end of the bisection's bracket: a price of time, its value function and the greedy
/// policy's replay.
struct Side {
    lambda: f64,
    values: Vec<f64>,
    run: OptimalSolution,
}

/// A profile [`Solver::close_gap`] built: the actions in `run` up to an intervention step are
/// shared with another profile, every step after it is the greedy policy of `base`.
struct Candidate<'a> {
    run: OptimalSolution,
    base: &'a Side,
}

/// One grid transition: cost ([`Objective`]: net energy in kWh by default), duration (s),
/// successor bracket on the speed grid.
#[derive(Debug, Clone, Copy)]
struct Entry {
    cost: f32,
    dt_s: f32,
    /// Interpolation weight of grid point `next + 1`, linear in v^2.
    frac: f32,
    /// Lower grid point of the successor speed; `u32::MAX` = inadmissible (overspeed, off grid).
    next: u32,
}

const NO_ENTRY: Entry = Entry {
    cost: 0.0,
    dt_s: 0.0,
    frac: 0.0,
    next: u32::MAX,
};

/// The exact stop on the last step from one grid speed.
#[derive(Debug, Clone, Copy)]
struct StopEntry {
    cost: f64,
    dt_s: f64,
    mode: Mode,
}

/// A section's DP: the environment, the grids and the lambda-independent transition table.
#[derive(Debug, Clone)]
pub struct Solver {
    env: TrainEnv,
    objective: Objective,
    speed_step_mps: f64,
    /// Grid speeds (m/s) and their squares.
    speeds_mps: Vec<f64>,
    speeds_sq: Vec<f64>,
    actions: Vec<f64>,
    action_modes: Vec<Mode>,
    /// The replay's finer action grid (`REPLAY_REFINEMENT` times the DP's, same end points).
    replay_actions: Vec<f64>,
    replay_modes: Vec<Mode>,
    /// `table[offsets[k] + i * n_actions + j]` for step `k < n - 1`, grid speed `i < rows[k]`.
    table: Vec<Entry>,
    offsets: Vec<usize>,
    /// Grid speeds at or below the step's highest limit (above them every action overspeeds).
    rows: Vec<usize>,
    /// The last step: exact stop from each grid speed, where possible.
    stops: Vec<Option<StopEntry>>,
}

impl Solver {
    /// Validates the grids and tabulates every (step, grid speed, action) transition.
    pub fn new(
        section: &Section,
        vehicle: &Vehicle,
        config: &OptimalConfig,
    ) -> Result<Solver, OptimalError> {
        let err = |key: &str, problem: String| OptimalError::Config {
            section: section.id.clone(),
            key: key.to_string(),
            problem,
        };
        let dv = config.speed_step_mps;
        if !(dv.is_finite() && dv > 0.0 && dv <= 1.0) {
            return Err(err(
                "speed_step_mps",
                format!("{dv} must be a speed step in (0, 1] m/s"),
            ));
        }
        let levels = config.action_levels_per_side;
        if !(1..=1000).contains(&levels) {
            return Err(err(
                "action_levels_per_side",
                format!("{levels} must lie in 1 ..= 1000"),
            ));
        }
        match config.time {
            TimeLimit::Scheduled { extra_s } if !(extra_s.is_finite() && extra_s >= 0.0) => {
                return Err(err(
                    "time",
                    format!("extra time {extra_s} s must be a non-negative number"),
                ))
            }
            TimeLimit::Fixed(t) if !(t.is_finite() && t > 0.0) => {
                return Err(err("time", format!("time limit {t} s must be positive")))
            }
            _ => {}
        }
        let env = TrainEnv::new(section, vehicle, &config.env)?;
        let n = env.n_steps() as usize;
        let caps: Vec<f64> = (0..n as u32)
            .map(|k| {
                let (x0, dx) = env.step_span(k);
                section
                    .speed_limit_kmh
                    .pieces(x0, x0 + dx)
                    .iter()
                    .map(|&(_, _, limit_kmh)| crate::sim::units::kmh_to_mps(limit_kmh))
                    .fold(0.0, f64::max)
            })
            .collect();
        let top = caps.iter().copied().fold(0.0, f64::max);
        // One point above the top limit so every admissible successor has an upper neighbour.
        let n_speeds = (top / dv).floor() as usize + 2;
        let speeds_mps: Vec<f64> = (0..n_speeds).map(|i| i as f64 * dv).collect();
        let speeds_sq = speeds_mps.iter().map(|v| v * v).collect();
        let actions: Vec<f64> = (0..=2 * levels)
            .map(|i| (i as f64 - levels as f64) / levels as f64)
            .collect();
        let action_modes = actions.iter().map(|&a| env.mode_of(a)).collect();
        let replay_levels = levels * REPLAY_REFINEMENT;
        let replay_actions: Vec<f64> = (0..=2 * replay_levels)
            .map(|i| (i as f64 - replay_levels as f64) / replay_levels as f64)
            .collect();
        let replay_modes = replay_actions.iter().map(|&a| env.mode_of(a)).collect();
        let rows: Vec<usize> = caps
            .iter()
            .map(|&cap| ((cap / dv).floor() as usize + 1).min(n_speeds))
            .collect();
        let mut solver = Solver {
            env,
            objective: config.objective,
            speed_step_mps: dv,
            speeds_mps,
            speeds_sq,
            actions,
            action_modes,
            replay_actions,
            replay_modes,
            table: Vec::new(),
            offsets: Vec::with_capacity(n),
            rows,
            stops: Vec::new(),
        };
        solver.tabulate()?;
        Ok(solver)
    }

    pub fn env(&self) -> &TrainEnv {
        &self.env
    }

    /// Fills the transition table by stepping the environment from every grid speed.
    fn tabulate(&mut self) -> Result<(), OptimalError> {
        let n = self.env.n_steps();
        let na = self.actions.len();
        let total: usize = self.rows[..n as usize - 1].iter().map(|r| r * na).sum();
        let mut table = Vec::with_capacity(total);
        for k in 0..n - 1 {
            self.offsets.push(table.len());
            for i in 0..self.rows[k as usize] {
                let state = self.grid_state(k, self.speeds_mps[i]);
                for &a in &self.actions {
                    let step = self.env.transition(&state, a)?;
                    table.push(self.entry(&step));
                }
            }
        }
        self.offsets.push(table.len());
        self.table = table;
        let last = n - 1;
        self.stops = (0..self.speeds_mps.len())
            .map(|i| {
                if i >= self.rows[last as usize] {
                    return Ok(None);
                }
                let state = self.grid_state(last, self.speeds_mps[i]);
                Ok(self.stop_step(&state)?.map(|step| StopEntry {
                    cost: self.objective.step_cost(&step),
                    dt_s: step.dt_s,
                    mode: step.mode,
                }))
            })
            .collect::<Result<_, OptimalError>>()?;
        Ok(())
    }

    /// A state at the start of step `k` with speed `v` (time and jerk history do not affect the
    /// step's physics).
    fn grid_state(&self, k: u32, vel_mps: f64) -> EnvState {
        EnvState {
            step: k,
            loc_m: self.env.step_span(k).0,
            vel_mps,
            ..self.env.initial_state()
        }
    }

    /// Where a step's successor speed falls on the grid; inadmissible if it overspeeds.
    fn entry(&self, step: &crate::sim::env::Step) -> Entry {
        if step.overspeed {
            return NO_ENTRY;
        }
        match self.bracket(step.next.vel_mps) {
            Some((next, frac)) => Entry {
                cost: self.objective.step_cost(step) as f32,
                dt_s: step.dt_s as f32,
                frac: frac as f32,
                next: next as u32,
            },
            None => NO_ENTRY,
        }
    }

    /// Lower grid index and v^2 interpolation weight of speed `v`.
    #[inline]
    fn bracket(&self, v: f64) -> Option<(usize, f64)> {
        let i = (v / self.speed_step_mps).floor() as usize;
        if i + 1 >= self.speeds_mps.len() {
            return None;
        }
        let (lo, hi) = (self.speeds_sq[i], self.speeds_sq[i + 1]);
        Some((i, ((v * v - lo) / (hi - lo)).clamp(0.0, 1.0)))
    }

    /// The action that stops the train exactly at the stopping point on the last step, stepped:
    /// constant acceleration `-v0^2 / (2 dx)` from the step's entry speed.
    fn stop_step(&self, state: &EnvState) -> Result<Option<crate::sim::env::Step>, OptimalError> {
        let k = state.step;
        let v0 = state.vel_mps;
        let (_, dx) = self.env.step_span(k);
        if v0 <= 0.0 {
            return Ok(None);
        }
        let vehicle = self.env.vehicle();
        let needed = -v0 * v0 / (2.0 * dx);
        let resist = -vehicle.davis_resistance_mps2(v0) + self.env.step_track_accel_mps2(k);
        let motor = needed - resist;
        let action = if motor < 0.0 {
            motor * vehicle.mass_t() / vehicle.max_braking_kn(v0)
        } else {
            motor * vehicle.mass_t() / vehicle.max_traction_kn(v0)
        };
        if !(-1.0..=1.0).contains(&action) {
            return Ok(None);
        }
        let step = self.env.transition(state, action)?;
        let arrived = step.terminal
            && step.next.vel_mps == 0.0
            && !step.overspeed
            && step.stop_short_m <= STOP_SHORT_TOLERANCE_M;
        Ok(arrived.then_some(step))
    }

    /// Solves `rules` under `time`: bisection on the price of time.
    pub fn solve(&self, rules: Rules, time: TimeLimit) -> Result<OptimalSolution, OptimalError> {
        let limit_s = match time {
            TimeLimit::Scheduled { extra_s } => self.env.scheduled_time_s() + extra_s,
            TimeLimit::Fixed(t) => t,
            TimeLimit::MinimumTime => {
                let mut fastest = self.side(rules, MINIMUM_TIME_LAMBDA)?.run;
                fastest.time_limit_s = None;
                return Ok(fastest);
            }
        };
        let fastest = Rc::new(self.side(rules, MINIMUM_TIME_LAMBDA)?);
        if fastest.run.running_time_s() > limit_s {
            return Err(OptimalError::Infeasible {
                section: self.env.section_id().to_string(),
                limit_s,
                fastest_s: fastest.run.running_time_s(),
            });
        }
        let slowest = Rc::new(self.side(rules, LAMBDA_FLOOR)?);
        let mut passes = 2;
        let mut best = if slowest.run.running_time_s() <= limit_s {
            slowest.run.clone()
        } else {
            // Geometric bisection: lo too slow, hi within the limit.
            let (mut lo, mut hi) = (slowest, fastest);
            // The replayed time is not monotone in lambda (greedy replays on interpolated values):
            // the cheapest side within the limit need not be the last.
            let mut best = Rc::clone(&hi);
            while passes < MAX_BISECTIONS && hi.lambda / lo.lambda > 1.0 + LAMBDA_RATIO_TOLERANCE {
                let mid = Rc::new(self.side(rules, (lo.lambda * hi.lambda).sqrt())?);
                passes += 1;
                let time_s = mid.run.running_time_s();
                if time_s <= limit_s {
                    if mid.run.cost < best.run.cost {
                        best = Rc::clone(&mid);
                    }
                    hi = mid;
                    if limit_s - time_s < TIME_TOLERANCE_S {
                        break;
                    }
                } else {
                    lo = mid;
                }
            }
            let mut solution = best.run.clone();
            if limit_s - solution.running_time_s() >= TIME_TOLERANCE_S {
                if let Some(closer) = self.close_gap(rules, limit_s, &lo, &best)? {
                    if closer.cost < solution.cost {
                        solution = closer;
                    }
                }
            }
            solution
        };
        best.time_limit_s = Some(limit_s);
        best.passes = passes;
        Ok(best)
    }

    /// One DP pass at price of time `lambda`: backward sweep, then the greedy replay.
    fn side(&self, rules: Rules, lambda: f64) -> Result<Side, OptimalError> {
        let values = self.backward(rules, lambda);
        let actions = self.rollout(rules, lambda, &values, self.env.initial_state())?;
        let dp_objective = self.departure_value(rules, &values);
        let run = self.solution(rules, lambda, actions, dp_objective)?;
        Ok(Side {
            lambda,
            values,
            run,
        })
    }

    /// The value function at departure (at rest, step 0).
    fn departure_value(&self, rules: Rules, values: &[f64]) -> f64 {
        self.value_at(
            values,
            rules.mode_slots(),
            0,
            rules.slot(Mode::Coasting),
            0.0,
        )
    }

    /// Closes the gap the Lagrangian leaves. Where the replayed time jumps as `lambda` crosses a
    /// tie (two policies with the same `E + lambda T`), the bisection ends with a bracket `lo`
    /// (too slow) .. `hi` (well under the limit) that no price of time splits, and the DP alone
    /// returns `hi` with its slack unused (down-1: 0.42 s under, 1.1 % more net energy than
    /// this finds). Measured on the bracket's two replays, the tie is one step's action (down-1:
    /// the last traction step, 0 or 0.625; down-2: 0.565 or 0.625), the profiles being
    /// otherwise the same decisions: the constrained optimum uses an action in between, which
    /// no greedy policy on either value function picks (the step's `E + lambda T` is nearly
    /// linear in the action there). Where the two profiles part in many small steps instead,
    /// a splice (the over profile's actions up to a step, `hi`'s greedy policy after it) bisected
    /// on the step narrows them to one step first. Then, keeping a profile within the limit and
    /// one over it: at the first step where they part, interpolate the action between theirs and
    /// continue with either side's greedy policy; bisect the weight on the replayed time. If the
    /// other profile's action at that step keeps the limit with this side's continuation, the
    /// tie is later: take that profile and move on. If the bisection ends at a jump (the
    /// continuation itself takes a later tie one way or the other: down-1 on the refined grids,
    /// steps 14 and 15), the two sides of the jump are the next round's pair. `None` when
    /// nothing met the limit.
    fn close_gap<'a>(
        &self,
        rules: Rules,
        limit_s: f64,
        lo: &'a Side,
        hi: &'a Side,
    ) -> Result<Option<OptimalSolution>, OptimalError> {
        let mut best: Option<OptimalSolution> = None;
        let n = lo.run.actions.len();
        // Splice: the over profile's actions before step j, then `hi`'s greedy policy from its
        // state there; j = 0 is `hi`'s profile, j = n the over profile. Bisect j on the replayed
        // time (the profiles may part in many small steps: up-3 at T + 30 s, one action level
        // of partial traction over a dozen steps).
        let mut within = Candidate {
            run: hi.run.clone(),
            base: hi,
        };
        let mut over = Candidate {
            run: lo.run.clone(),
            base: lo,
        };
        let (mut j_within, mut j_over) = (0, n);
        while j_over - j_within > 1 {
            let j = (j_within + j_over) / 2;
            let state = lo.run.episode.transitions[j].state;
            let candidate = self.follow(rules, lo.run.actions[..j].to_vec(), state, hi, hi)?;
            match keep_within(&mut best, candidate.as_ref(), limit_s) {
                Some(slack_s) if slack_s < TIME_TOLERANCE_S => return Ok(best),
                Some(_) => (j_within, within) = (j, candidate.expect("kept")),
                None => {
                    j_over = j;
                    if let Some(c) = candidate {
                        over = c;
                    }
                }
            }
        }
        // The two splices part at step j_within (or the bracket's profiles do): interpolate there.
        let mut from = j_within;
        for _ in 0..GAP_ROUNDS {
            let Some(k) = (from..n).find(|&k| within.run.actions[k] != over.run.actions[k]) else {
                break;
            };
            let (a_over, a_within) = (over.run.actions[k], within.run.actions[k]);
            let at = |weight: f64, base: &'a Side| {
                self.intervene(
                    rules,
                    &within.run,
                    k,
                    a_over + weight * (a_within - a_over),
                    base,
                    hi,
                )
            };
            // The family to bisect: weight 0 is over the limit, weight 1 within it.
            let family = if !std::ptr::eq(within.base, over.base)
                && keep_within(&mut best, at(1.0, over.base)?.as_ref(), limit_s).is_some()
            {
                over.base
            } else {
                let shared = at(0.0, within.base)?;
                if keep_within(&mut best, shared.as_ref(), limit_s).is_some() {
                    // The tie is later: this profile takes the over profile's action at step k.
                    within = shared.expect("kept");
                    from = k + 1;
                    continue;
                }
                within.base
            };
            let (mut over_end, mut within_end) = ((0.0, None), (1.0, None));
            for _ in 0..GAP_BISECTIONS {
                let w = 0.5 * (over_end.0 + within_end.0);
                let candidate = at(w, family)?;
                match keep_within(&mut best, candidate.as_ref(), limit_s) {
                    Some(slack_s) if slack_s < TIME_TOLERANCE_S => return Ok(best),
                    Some(_) => within_end = (w, candidate),
                    None => over_end = (w, candidate),
                }
            }
            // The replayed time jumps at this weight: the greedy continuation takes another
            // tie later. The two sides of the jump part again after step k.
            match (over_end.1, within_end.1) {
                (Some(o), Some(w)) => {
                    over = o;
                    within = w;
                    from = k + 1;
                }
                _ => break,
            }
        }
        Ok(best)
    }

    /// `prefix`'s actions before step `k`, `action` at step `k`, then the greedy policy of
    /// `base`; `None` if that action is not admissible there or the policy gets stuck. The
    /// solution is labelled with `label`'s price and departure value.
    fn intervene<'a>(
        &self,
        rules: Rules,
        prefix: &OptimalSolution,
        k: usize,
        action: f64,
        base: &'a Side,
        label: &Side,
    ) -> Result<Option<Candidate<'a>>, OptimalError> {
        let state = prefix.episode.transitions[k].state;
        if !rules.allows(state.mode, self.env.mode_of(action)) {
            return Ok(None);
        }
        let step = self.env.transition(&state, action)?;
        if step.overspeed {
            return Ok(None);
        }
        let mut actions = prefix.actions[..k].to_vec();
        actions.push(action);
        self.follow(rules, actions, step.next, base, label)
    }

    /// `actions`, which lead to `state`, then the greedy policy of `base` from there; `None` if
    /// the policy gets stuck. Labelled with `label`'s price and departure value.
    fn follow<'a>(
        &self,
        rules: Rules,
        mut actions: Vec<f64>,
        state: EnvState,
        base: &'a Side,
        label: &Side,
    ) -> Result<Option<Candidate<'a>>, OptimalError> {
        if !state.done {
            match self.rollout(rules, base.lambda, &base.values, state) {
                Ok(tail) => actions.extend(tail),
                Err(OptimalError::Replay { .. }) => return Ok(None),
                Err(e) => return Err(e),
            }
        }
        let dp_objective = self.departure_value(rules, &label.values);
        let run = self.solution(rules, label.lambda, actions, dp_objective)?;
        Ok(Some(Candidate { run, base }))
    }

    /// Value function `V_k(v, last mode)` of `E_net + lambda T` to go (Bellman backward sweep),
    /// laid out `[k][slot][speed]`.
    fn backward(&self, rules: Rules, lambda: f64) -> Vec<f64> {
        self.sweep(rules, lambda, false).0
    }

    /// [`Solver::backward`] and, laid out like it, the running time to go (s) of the greedy
    /// policy on the grid: each state's best action's duration plus its successor's time to go
    /// ([`INFEASIBLE`] where the value is).
    fn backward_timed(&self, rules: Rules, lambda: f64) -> (Vec<f64>, Vec<f64>) {
        self.sweep(rules, lambda, true)
    }

    /// The backward sweep of [`Solver::backward`], with the times to go if `timed` (else an
    /// empty vector): one pass, so the times follow the values' own argmin.
    fn sweep(&self, rules: Rules, lambda: f64, timed: bool) -> (Vec<f64>, Vec<f64>) {
        let n = self.env.n_steps() as usize;
        let nv = self.speeds_mps.len();
        let slots = rules.mode_slots();
        let layer = slots * nv;
        let mut values = vec![INFEASIBLE; n * layer];
        let mut times = if timed {
            vec![INFEASIBLE; n * layer]
        } else {
            Vec::new()
        };
        // Last step: the exact stop, if the previous mode allows its mode.
        let last = (n - 1) * layer;
        for (i, stop) in self.stops.iter().enumerate() {
            let Some(stop) = stop else { continue };
            let q = stop.cost + lambda * stop.dt_s;
            for prev in [Mode::Traction, Mode::Coasting, Mode::Braking] {
                if rules.allows(prev, stop.mode) {
                    let cell = last + rules.slot(prev) * nv + i;
                    values[cell] = values[cell].min(q);
                    if timed {
                        times[cell] = stop.dt_s;
                    }
                }
            }
        }
        for k in (0..n - 1).rev() {
            let (head, tail) = values.split_at_mut((k + 1) * layer);
            let next = &tail[..layer];
            let here = &mut head[k * layer..];
            let (time_head, time_tail) =
                times.split_at_mut(if timed { (k + 1) * layer } else { 0 });
            for i in 0..self.rows[k] {
                let best = self.best_per_mode(rules, lambda, next, k, i);
                for (slot, modes) in next_modes(rules).iter().enumerate() {
                    let value = modes.iter().map(|&m| best[m].0).fold(INFEASIBLE, f64::min);
                    here[slot * nv + i] = value;
                    if timed && value < FEASIBLE_BELOW {
                        let a = modes
                            .iter()
                            .map(|&m| best[m])
                            .find(|&(q, _)| q == value)
                            .expect("a feasible value is one mode's")
                            .1;
                        let entry = &self.row(k, i)[a];
                        let next_times = &time_tail[rules.slot(self.action_modes[a]) * nv..];
                        time_head[k * layer + slot * nv + i] =
                            f64::from(entry.dt_s) + successor(next_times, entry);
                    }
                }
            }
        }
        (values, times)
    }

    /// Step `k`'s row of grid speed `i` in the transition table.
    #[inline]
    fn row(&self, k: usize, i: usize) -> &[Entry] {
        let (base, na) = (self.offsets[k], self.actions.len());
        &self.table[base + i * na..base + (i + 1) * na]
    }

    /// The best grid action from grid speed `i` of step `k`, per mode of the step (indexed by
    /// [`mode_index`]): `cost + lambda dt + value to go` on `next` (step `k + 1`'s layer), and
    /// the action's index in the row (`usize::MAX` where no action of that mode is admissible).
    #[inline]
    fn best_per_mode(
        &self,
        rules: Rules,
        lambda: f64,
        next: &[f64],
        k: usize,
        i: usize,
    ) -> [(f64, usize); 3] {
        let nv = self.speeds_mps.len();
        let mut best = [(INFEASIBLE, usize::MAX); 3];
        for (a, (entry, &mode)) in self.row(k, i).iter().zip(&self.action_modes).enumerate() {
            if entry.next == u32::MAX {
                continue;
            }
            let to_go = successor(&next[rules.slot(mode) * nv..], entry);
            let q = f64::from(entry.cost) + lambda * f64::from(entry.dt_s) + to_go;
            let m = mode_index(mode);
            if q < best[m].0 {
                best[m] = (q, a);
            }
        }
        best
    }

    /// Interpolated value of speed `v` in the layer of step `k` and `slot`.
    #[inline]
    fn value_at(&self, values: &[f64], slots: usize, k: usize, slot: usize, v: f64) -> f64 {
        let nv = self.speeds_mps.len();
        let Some((j, frac)) = self.bracket(v) else {
            return INFEASIBLE;
        };
        let layer = &values[(k * slots + slot) * nv..];
        layer[j] + frac * (layer[j + 1] - layer[j])
    }

    /// The greedy policy on the value function (one-step lookahead from the actual state),
    /// driven from `start` to the stopping point: the actions it takes.
    fn rollout(
        &self,
        rules: Rules,
        lambda: f64,
        values: &[f64],
        start: EnvState,
    ) -> Result<Vec<f64>, OptimalError> {
        let steps = self.rollout_steps(rules, lambda, values, start)?;
        Ok(steps.iter().map(|s| s.action).collect())
    }

    /// [`Solver::rollout`], keeping every step.
    fn rollout_steps(
        &self,
        rules: Rules,
        lambda: f64,
        values: &[f64],
        start: EnvState,
    ) -> Result<Vec<crate::sim::env::Step>, OptimalError> {
        let mut state = start;
        let mut steps = Vec::with_capacity((self.env.n_steps() - start.step) as usize);
        while !state.done {
            let step = self.greedy_step(rules, lambda, values, &state)?;
            steps.push(step);
            state = step.next;
        }
        Ok(steps)
    }

    /// One step of the greedy policy on `values` from `state`: the exact stop on the last step,
    /// else the replay action of the least step cost plus interpolated value to go.
    fn greedy_step(
        &self,
        rules: Rules,
        lambda: f64,
        values: &[f64],
        state: &EnvState,
    ) -> Result<crate::sim::env::Step, OptimalError> {
        self.blended_greedy_step(rules, &[(1.0, lambda, values)], state)
    }

    /// [`Self::greedy_step`] on a blend of priced value functions, `(weight, lambda, values)`
    /// with weights summing to 1: each candidate step is priced by the weighted sum of its
    /// price of time and value to go (an interpolated price of time).
    fn blended_greedy_step(
        &self,
        rules: Rules,
        blend: &[(f64, f64, &[f64])],
        state: &EnvState,
    ) -> Result<crate::sim::env::Step, OptimalError> {
        let k = state.step;
        let stuck = || OptimalError::Replay {
            section: self.env.section_id().to_string(),
            step: k,
            vel_mps: state.vel_mps,
        };
        if k + 1 == self.env.n_steps() {
            return match self.stop_step(state)? {
                Some(step) if rules.allows(state.mode, step.mode) => Ok(step),
                _ => Err(stuck()),
            };
        }
        let slots = rules.mode_slots();
        let lambda: f64 = blend
            .iter()
            .map(|&(weight, lambda, _)| weight * lambda)
            .sum();
        let mut best: Option<(f64, crate::sim::env::Step)> = None;
        for (&a, &mode) in self.replay_actions.iter().zip(&self.replay_modes) {
            if !rules.allows(state.mode, mode) {
                continue;
            }
            let step = self.env.transition(state, a)?;
            if step.overspeed {
                continue;
            }
            let next_slot = rules.slot(mode);
            let to_go: f64 = blend
                .iter()
                .map(|&(weight, _, values)| {
                    weight
                        * self.value_at(values, slots, k as usize + 1, next_slot, step.next.vel_mps)
                })
                .sum();
            // The step's cost in the objective's own units, as the value function has it (one
            // function of weight 1 sums to the very bits of its own price and value).
            let q = self.objective.step_cost(&step) + lambda * step.dt_s + to_go;
            if q < FEASIBLE_BELOW && best.is_none_or(|(b, _)| q < b) {
                best = Some((q, step));
            }
        }
        Ok(best.ok_or_else(stuck)?.1)
    }

    /// The DP as a feedback controller at the price of time `lambda_kwh_per_s` (e.g. a
    /// solution's): one backward sweep, then [`Feedback::action`] from any state.
    pub fn feedback(&self, rules: Rules, lambda_kwh_per_s: f64) -> Feedback<'_> {
        Feedback {
            solver: self,
            rules,
            lambda: lambda_kwh_per_s,
            values: self.backward(rules, lambda_kwh_per_s),
        }
    }

    /// The DP as a feedback controller that keeps to arriving at `arrival_s` (s on the clock):
    /// [`OnTimeFeedback`] on a ladder of prices of time around `lambda_kwh_per_s` (e.g. the
    /// solution's for that arrival), each state priced by `price`.
    pub fn on_time_feedback(
        &self,
        rules: Rules,
        lambda_kwh_per_s: f64,
        arrival_s: f64,
        price: OnTimePrice,
    ) -> OnTimeFeedback<'_> {
        let rungs = on_time_ladder()
            .map(|factor| lambda_kwh_per_s * factor)
            .chain([MINIMUM_TIME_LAMBDA])
            .map(|lambda| {
                let (values, time_to_go_s) = self.backward_timed(rules, lambda);
                Rung {
                    lambda,
                    values,
                    time_to_go_s,
                }
            })
            .collect();
        OnTimeFeedback {
            solver: self,
            rules,
            arrival_s,
            price,
            rungs,
        }
    }

    /// Replays `actions` through `run_episode`: the solution's numbers are the environment's.
    fn solution(
        &self,
        rules: Rules,
        lambda: f64,
        actions: Vec<f64>,
        dp_objective: f64,
    ) -> Result<OptimalSolution, OptimalError> {
        let episode = run_episode(&self.env, |s| actions[s.step as usize])?;
        Ok(OptimalSolution {
            cost: self.objective.run_cost(&episode),
            section: self.env.section_id().to_string(),
            rules,
            time_limit_s: None,
            lambda_kwh_per_s: lambda,
            actions,
            episode,
            dp_objective,
            passes: 1,
        })
    }
}

/// The DP's policy from any state, not only along its solution: the one-step lookahead on the
/// value function of one price of time, which [`Solver::solve`] replays from rest.
pub struct Feedback<'a> {
    solver: &'a Solver,
    rules: Rules,
    lambda: f64,
    values: Vec<f64>,
}

impl Feedback<'_> {
    /// The action from `state`; an error where no action keeps the run on the DP's grid
    /// (e.g. too fast to stop).
    pub fn action(&self, state: &EnvState) -> Result<f64, OptimalError> {
        let step = self
            .solver
            .greedy_step(self.rules, self.lambda, &self.values, state)?;
        Ok(step.action)
    }
}

/// The prices of time of [`OnTimeFeedback`]'s ladder, as factors of the arrival's own: a
/// quarter of it to 16 times, each sqrt(2) above the last (`2^(i/2)`, `i = -4..=8`, in exact
/// powers of two times 1 or sqrt(2)); the minimum-time price tops it.
fn on_time_ladder() -> impl Iterator<Item = f64> {
    (-4..=8).map(|i: i32| {
        let power = 2f64.powi(i.div_euclid(2));
        if i.rem_euclid(2) == 1 {
            power * std::f64::consts::SQRT_2
        } else {
            power
        }
    })
}

/// One price of time of [`OnTimeFeedback`]: its value function and its time to go.
struct Rung {
    lambda: f64,
    values: Vec<f64>,
    time_to_go_s: Vec<f64>,
}

/// How [`OnTimeFeedback`] prices a state's time left.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnTimePrice {
    /// The cheapest rung whose time to go fits: a delay is bought back at the next rung's
    /// price, so the train overshoots to the rung's time to go and arrives early.
    Rung,
    /// Between that rung and the next cheaper one, interpolated (value functions and prices
    /// alike) so the time to go equals the time left: the delay spread over the rest of the
    /// section at the price that just wins it back.
    Interpolated,
}

/// The DP's policy that keeps to an arrival time from any state: the policy of the price of
/// time on a ladder whose running time to go (on the DP's grid) fits in the time left to the
/// arrival ([`OnTimePrice`]); the fastest where none does. A train behind its clock buys time
/// back with energy, one ahead of it spends the slack on saving energy, where [`Feedback`] of
/// one price drives every state as if it were on time.
pub struct OnTimeFeedback<'a> {
    solver: &'a Solver,
    rules: Rules,
    arrival_s: f64,
    price: OnTimePrice,
    /// Ascending in the price of time (so descending in the time to go).
    rungs: Vec<Rung>,
}

impl OnTimeFeedback<'_> {
    /// The action from `state`; an error where no action keeps the run on the DP's grid.
    pub fn action(&self, state: &EnvState) -> Result<f64, OptimalError> {
        let blend: Vec<(f64, f64, &[f64])> = self
            .weights(state)
            .into_iter()
            .map(|(weight, r)| (weight, r.lambda, r.values.as_slice()))
            .collect();
        let step = self.solver.blended_greedy_step(self.rules, &blend, state)?;
        Ok(step.action)
    }

    /// The rungs that price `state`, with their weights: the cheapest rung whose time to go
    /// fits in the time left (else the last), and with [`OnTimePrice::Interpolated`] the next
    /// cheaper one, weighted so the interpolated time to go is the time left.
    fn weights(&self, state: &EnvState) -> Vec<(f64, &Rung)> {
        let left_s = self.arrival_s - state.time_s;
        let to_go_s = |r: &Rung| {
            self.solver.value_at(
                &r.time_to_go_s,
                self.rules.mode_slots(),
                state.step as usize,
                self.rules.slot(state.mode),
                state.vel_mps,
            )
        };
        let Some(k) = self.rungs.iter().position(|r| to_go_s(r) <= left_s) else {
            let last = self.rungs.last().expect("the ladder is never empty");
            return vec![(1.0, last)];
        };
        let fitting = &self.rungs[k];
        if self.price == OnTimePrice::Rung || k == 0 {
            return vec![(1.0, fitting)];
        }
        let cheaper = &self.rungs[k - 1];
        let (slow_s, fast_s) = (to_go_s(cheaper), to_go_s(fitting));
        if slow_s >= FEASIBLE_BELOW {
            return vec![(1.0, fitting)];
        }
        // slow_s > left_s >= fast_s, so the weight lies in (0, 1]; a weight too small to keep
        // an infeasible value infeasible (see FEASIBLE_BELOW) drops its rung.
        let weight = ((slow_s - left_s) / (slow_s - fast_s)).clamp(0.0, 1.0);
        if weight > 1.0 - 1e-9 {
            return vec![(1.0, fitting)];
        }
        if weight < 1e-9 {
            return vec![(1.0, cheaper)];
        }
        vec![(weight, fitting), (1.0 - weight, cheaper)]
    }
}

/// The DP's value function at one price of time, owning its solver: from any state, the cost
/// to go to the stop (the objective's units, plus the price times the running time to go) of
/// the DP's policy there. What [`Feedback`] looks one step ahead on, as a number.
pub struct CostToGo {
    solver: Solver,
    rules: Rules,
    lambda: f64,
    values: Vec<f64>,
}

impl CostToGo {
    /// One backward sweep of `solver` under `rules` at `lambda` (objective units per s).
    pub fn new(solver: Solver, rules: Rules, lambda: f64) -> CostToGo {
        let values = solver.backward(rules, lambda);
        CostToGo {
            solver,
            rules,
            lambda,
            values,
        }
    }

    /// The cost to go from `state`; `None` where the DP has no way on from it on its grid
    /// (e.g. too fast to stop, or off the speed grid) or the episode is over.
    pub fn at(&self, state: &EnvState) -> Option<f64> {
        if state.done || state.step >= self.solver.env.n_steps() {
            return None;
        }
        let cost = self.solver.value_at(
            &self.values,
            self.rules.mode_slots(),
            state.step as usize,
            self.rules.slot(state.mode),
            state.vel_mps,
        );
        (cost < FEASIBLE_BELOW).then_some(cost)
    }

    pub fn lambda(&self) -> f64 {
        self.lambda
    }
}

impl std::fmt::Debug for CostToGo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CostToGo")
            .field("section", &self.solver.env.section_id())
            .field("objective", &self.solver.objective)
            .field("rules", &self.rules)
            .field("lambda", &self.lambda)
            .finish_non_exhaustive()
    }
}

/// Keeps `candidate` in `best` if it meets the limit at a lower cost; its slack (s) if it meets
/// the limit.
fn keep_within(
    best: &mut Option<OptimalSolution>,
    candidate: Option<&Candidate>,
    limit_s: f64,
) -> Option<f64> {
    let run = &candidate?.run;
    let slack_s = limit_s - run.running_time_s();
    if slack_s < 0.0 {
        return None;
    }
    if best.as_ref().is_none_or(|b| run.cost < b.cost) {
        *best = Some(run.clone());
    }
    Some(slack_s)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::baselines::fixed::{FixedController, FixedPolicy};
    use crate::sim::line::Line;
    use crate::sim::reference;

    fn solver(id: &str, config: &OptimalConfig) -> Solver {
        let line = Line::shipped();
        Solver::new(line.section(id).unwrap(), line.vehicle(), config).unwrap()
    }

    const SCHEDULED: TimeLimit = TimeLimit::Scheduled { extra_s: 0.0 };

    /// What a clone of the profile lacks: from a state beside the path (up-1, where the final
    /// braking begins, 2 m/s slow) the feedback policy still stops exactly, without crawling
    /// at the speed floor, within a few seconds of the profile's own remaining time; from rest
    /// it drives a safe run to the stop near the schedule.
    #[test]
    fn the_feedback_policy_recovers_a_slowed_train() {
        let config = OptimalConfig::default();
        let solver = solver("up-1", &config);
        let solution = solver.solve(config.rules, SCHEDULED).unwrap();
        let feedback = solver.feedback(config.rules, solution.lambda_kwh_per_s);
        let drive = |mut state: EnvState| {
            let mut steps = Vec::new();
            while !state.done {
                let action = feedback.action(&state).unwrap();
                let step = solver.env().transition(&state, action).unwrap();
                steps.push(step);
                state = step.next;
            }
            steps
        };
        let from_rest = drive(solver.env().initial_state());
        assert!(from_rest.iter().all(|s| !s.overspeed));
        let arrival = from_rest.last().unwrap().next.time_s;
        assert!(
            (arrival - solution.running_time_s()).abs() < 2.0,
            "{arrival}"
        );

        let transitions = &solution.episode.transitions;
        let braking = transitions.len() * 95 / 100;
        let on_path = transitions[braking].state;
        let slowed = EnvState {
            vel_mps: on_path.vel_mps - 2.0,
            ..on_path
        };
        let recovered = drive(slowed);
        let last = recovered.last().unwrap();
        assert!(last.next.done && last.next.vel_mps == 0.0);
        assert!(recovered.iter().all(|s| !s.overspeed && s.dt_s < 5.0));
        let profile_left = solution.running_time_s() - on_path.time_s;
        let left = last.next.time_s - slowed.time_s;
        assert!(
            left < profile_left + 5.0,
            "{left} s against {profile_left} s"
        );
    }

    /// The on-time feedback keeps the clock where one price of time does not: from rest on
    /// time it drives the optimum's run (within 1 s and 1.5 % of its energy); on a train that
    /// starts behind its clock by half the section's slack (schedule minus minimum running
    /// time) it arrives within 1 s of the arrival, where the fixed price arrives the whole delay
    /// late; on one as far ahead of its clock it spends the lead on energy, within 1 s of the
    /// arrival too. Never an overspeed; on an uphill and a downhill section, at either price
    /// (measured: the ladder's rung 0.1-0.5 s early in every case, the interpolated price
    /// 0.08-0.11 s early at 0-1.0 % less energy; delays 4.7 s and 9.7 s).
    #[test]
    fn the_on_time_feedback_wins_back_a_late_start() {
        let config = OptimalConfig::default();
        for id in ["up-4", "down-2"] {
            let solver = solver(id, &config);
            let solution = solver.solve(config.rules, SCHEDULED).unwrap();
            let fastest = solver.solve(config.rules, TimeLimit::MinimumTime).unwrap();
            let (arrival_s, lambda) = (solution.running_time_s(), solution.lambda_kwh_per_s);
            let fixed = solver.feedback(config.rules, lambda);
            let delay_s = (arrival_s - fastest.running_time_s()) / 2.0;
            let drive = |clock_s: f64, policy: &dyn Fn(&EnvState) -> f64| {
                let mut state = EnvState {
                    time_s: clock_s,
                    ..solver.env().initial_state()
                };
                let mut energy_kwh = 0.0;
                while !state.done {
                    let step = solver.env().transition(&state, policy(&state)).unwrap();
                    assert!(!step.overspeed, "{id}: overspeed at {} m", state.loc_m);
                    energy_kwh += step.energy_traction_kwh - step.energy_regen_kwh;
                    state = step.next;
                }
                (state.time_s - arrival_s, energy_kwh)
            };
            let fixed_policy = |s: &EnvState| fixed.action(s).unwrap();
            let (fixed_late_s, _) = drive(delay_s, &fixed_policy);
            assert!(fixed_late_s > delay_s - 1.0, "{id}: {fixed_late_s} s");
            let (fixed_early_late_s, fixed_early_kwh) = drive(-delay_s, &fixed_policy);
            assert!(
                fixed_early_late_s < 1.0 - delay_s,
                "{id}: {fixed_early_late_s} s"
            );
            let optimum_kwh = solution.energy_net_kwh();
            for price in [OnTimePrice::Rung, OnTimePrice::Interpolated] {
                let on_time = solver.on_time_feedback(config.rules, lambda, arrival_s, price);
                let on_time_policy = |s: &EnvState| on_time.action(s).unwrap();
                let (on_time_late_s, on_time_kwh) = drive(0.0, &on_time_policy);
                assert!(
                    on_time_late_s.abs() < 1.0,
                    "{id} {price:?}: {on_time_late_s} s"
                );
                assert!(
                    on_time_kwh < optimum_kwh * 1.015,
                    "{id} {price:?}: {on_time_kwh} kWh against {optimum_kwh}"
                );
                let (won_back_late_s, won_back_kwh) = drive(delay_s, &on_time_policy);
                assert!(
                    won_back_late_s.abs() < 1.0,
                    "{id} {price:?}: {won_back_late_s} s late after a {delay_s} s delay"
                );
                let (lead_late_s, lead_kwh) = drive(-delay_s, &on_time_policy);
                assert!(lead_late_s.abs() < 1.0, "{id} {price:?}: {lead_late_s} s");
                assert!(lead_kwh < fixed_early_kwh, "{id} {price:?}: {lead_kwh} kWh");
                eprintln!(
                    "{id} {price:?}: on time {on_time_late_s:+.2} s {on_time_kwh:.2} kWh \
                     (optimum {optimum_kwh:.2}); {delay_s:.1} s behind {won_back_late_s:+.2} s \
                     {won_back_kwh:.2} kWh; ahead {lead_late_s:+.2} s {lead_kwh:.2} kWh"
                );
            }
        }
    }

    /// How close below the limit the bisection with the fine replay lands (s).
    pub(super) const TIGHT_TIME_S: f64 = 0.05;

    /// The reward objective minimises what it says: at the same time limit its profile's reward
    /// cost is at most the minimum-energy profile's, and without a binding limit it arrives
    /// where the reward prefers, after the schedule (`eq:time`'s mid-step term).
    #[test]
    fn the_reward_objective_beats_the_energy_profiles_on_the_reward() {
        let energy = solver("up-4", &OptimalConfig::default());
        let reward = solver(
            "up-4",
            &OptimalConfig {
                objective: Objective::Reward,
                ..OptimalConfig::default()
            },
        );
        let schedule_s = energy.env().scheduled_time_s();
        for extra_s in [0.0, 15.0, 60.0] {
            let limit = TimeLimit::Scheduled { extra_s };
            let (e, r) = (
                energy.solve(Rules::Switching, limit).unwrap(),
                reward.solve(Rules::Switching, limit).unwrap(),
            );
            let reward_cost = Objective::Reward.run_cost(&e.episode);
            assert!(
                r.cost <= reward_cost + 1e-6,
                "+{extra_s} s: {} vs {reward_cost}",
                r.cost
            );
            assert!(r.running_time_s() <= schedule_s + extra_s + TIGHT_TIME_S);
            assert_eq!(r.episode.summary.overspeed_steps, 0);
            assert!(r.episode.summary.stopped);
        }
        let free = reward
            .solve(Rules::Switching, TimeLimit::Scheduled { extra_s: 100.0 })
            .unwrap();
        let late_s = free.running_time_s() - schedule_s;
        assert!(
            (5.0..60.0).contains(&late_s),
            "the reward's own optimum: {late_s:.1} s late"
        );
    }

    /// An objective that is a multiple of net energy (the reward without its time term, energy
    /// weights 3) finds the minimum-energy profile: the DP and its greedy replay price each step
    /// in the objective's own units. (The replay once priced steps in kWh whatever the objective
    /// and, under this reward, arrived 94.7 s into up-4 on 34.8 kWh where the crawl costs less.)
    #[test]
    fn a_reward_that_is_a_multiple_of_energy_finds_the_minimum_energy_profile() {
        let energy = solver("up-4", &OptimalConfig::default());
        let mut config = OptimalConfig {
            objective: Objective::Reward,
            ..OptimalConfig::default()
        };
        config.env.reward.step_speed = 0.0;
        let reward = solver("up-4", &config);
        for limit in [
            TimeLimit::Scheduled { extra_s: 15.0 },
            TimeLimit::Fixed(10_000.0),
        ] {
            let (e, r) = (
                energy.solve(Rules::Switching, limit).unwrap(),
                reward.solve(Rules::Switching, limit).unwrap(),
            );
            let (ee, re) = (e.energy_net_kwh(), r.energy_net_kwh());
            assert!(
                (re - ee).abs() <= 0.005 * ee.abs().max(1.0),
                "{limit:?}: {re} kWh in {} s vs {ee} kWh in {} s",
                r.running_time_s(),
                e.running_time_s()
            );
            // The DP's own estimate agrees with the replay in the objective's units.
            let replayed = r.cost + r.lambda_kwh_per_s * r.running_time_s();
            assert!(
                (r.dp_objective - replayed).abs() / replayed.abs().max(1.0) < 0.01,
                "{limit:?}: {} vs {replayed}",
                r.dp_objective
            );
        }
    }

    #[test]
    fn replaying_the_actions_reproduces_a_safe_stopping_run() {
        let s = solver("down-4", &OptimalConfig::default());
        for rules in Rules::ALL {
            let sol = s.solve(rules, SCHEDULED).unwrap();
            let replay = run_episode(s.env(), |st| sol.actions[st.step as usize]).unwrap();
            assert_eq!(replay, sol.episode, "{rules:?}");
            let sum = &sol.episode.summary;
            assert_eq!(sum.overspeed_steps, 0);
            assert!(
                sum.stopped && sum.stop_short_m <= STOP_SHORT_TOLERANCE_M,
                "{sum:?}"
            );
            assert!(sum.running_time_s <= sol.time_limit_s.unwrap());
            assert_eq!(sol.actions.len(), s.env().n_steps() as usize);
            // The DP's interpolated estimate agrees with the environment's replay.
            let replayed = sol.energy_net_kwh() + sol.lambda_kwh_per_s * sol.running_time_s();
            assert!(
                (sol.dp_objective - replayed).abs() / replayed < 0.01,
                "{} vs {replayed}",
                sol.dp_objective
            );
        }
    }

    #[test]
    fn switching_variant_never_switches_directly_between_traction_and_braking() {
        let s = solver("up-5", &OptimalConfig::default());
        let sol = s.solve(Rules::Switching, SCHEDULED).unwrap();
        let modes: Vec<Mode> = sol
            .episode
            .transitions
            .iter()
            .map(|t| t.step.mode)
            .collect();
        for pair in modes.windows(2) {
            assert!(Rules::Switching.allows(pair[0], pair[1]), "{pair:?}");
        }
        assert!(modes.contains(&Mode::Traction) && modes.contains(&Mode::Braking));
    }

    #[test]
    fn minimum_time_matches_the_reference_within_one_percent() {
        let line = Line::shipped();
        for section in line.sections() {
            let s = Solver::new(section, line.vehicle(), &OptimalConfig::default()).unwrap();
            let reference = reference::schedule_check(section, line.vehicle()).min_running_time_s;
            for rules in Rules::ALL {
                let fastest = s.solve(rules, TimeLimit::MinimumTime).unwrap();
                assert_eq!(fastest.episode.summary.overspeed_steps, 0);
                let t = fastest.running_time_s();
                assert!(
                    (t - reference).abs() / reference < 0.01,
                    "{} {rules:?}: {t} s vs reference {reference} s",
                    section.id
                );
            }
        }
    }

    #[test]
    fn energy_does_not_increase_as_the_allowed_time_grows() {
        let s = solver("down-4", &OptimalConfig::default());
        for rules in Rules::ALL {
            let energies: Vec<f64> = [0.0, 5.0, 10.0, 20.0, 30.0, 60.0]
                .iter()
                .map(|&extra_s| {
                    s.solve(rules, TimeLimit::Scheduled { extra_s })
                        .unwrap()
                        .energy_net_kwh()
                })
                .collect();
            for w in energies.windows(2) {
                assert!(w[1] <= w[0], "{rules:?}: {energies:?}");
            }
            assert!(energies[5] < energies[0], "{energies:?}");
        }
    }

    /// The bisection alone left down-1 0.42 s under its limit (a tie between one step of 0.625
    /// traction and coasting): the gap closing puts it at the limit, with less energy than the
    /// fast side of the tie.
    #[test]
    fn the_running_time_sits_at_the_limit_across_a_tie() {
        let s = solver("down-1", &OptimalConfig::default());
        for rules in Rules::ALL {
            let sol = s.solve(rules, SCHEDULED).unwrap();
            let slack_s = sol.time_limit_s.unwrap() - sol.running_time_s();
            assert!(
                (0.0..TIME_TOLERANCE_S).contains(&slack_s),
                "{rules:?}: {slack_s} s"
            );
            let fast_side = s.side(rules, sol.lambda_kwh_per_s).unwrap().run;
            assert!(
                sol.energy_net_kwh() < fast_side.energy_net_kwh(),
                "{rules:?}: {} vs {} kWh at {} s",
                sol.energy_net_kwh(),
                fast_side.energy_net_kwh(),
                fast_side.running_time_s()
            );
        }
    }

    #[test]
    fn the_optimum_beats_the_flat_out_policy_at_its_own_time() {
        let line = Line::shipped();
        let section = line.section("up-4").unwrap();
        let s = solver("up-4", &OptimalConfig::default());
        let controller = FixedController::new(FixedPolicy::FlatOut, section, line.vehicle());
        let flat = run_episode(s.env(), |st| controller.action(s.env(), st)).unwrap();
        let t = flat.summary.running_time_s;
        let sol = s.solve(Rules::Free, TimeLimit::Fixed(t)).unwrap();
        assert!(sol.running_time_s() <= t);
        assert!(
            sol.energy_net_kwh() <= flat.summary.energy_net_kwh(),
            "{} vs {}",
            sol.energy_net_kwh(),
            flat.summary.energy_net_kwh()
        );
    }

    #[test]
    fn a_time_below_the_fastest_run_is_an_error() {
        let s = solver("down-4", &OptimalConfig::default());
        match s.solve(Rules::Free, TimeLimit::Fixed(50.0)) {
            Err(OptimalError::Infeasible { fastest_s, .. }) => assert!(fastest_s > 50.0),
            other => panic!("expected infeasible, got {other:?}"),
        }
    }

    #[test]
    fn bad_settings_name_their_key() {
        let line = Line::shipped();
        let section = line.section("up-1").unwrap();
        let cases = [
            (
                OptimalConfig {
                    speed_step_mps: 0.0,
                    ..OptimalConfig::default()
                },
                "speed_step_mps",
            ),
            (
                OptimalConfig {
                    action_levels_per_side: 0,
                    ..OptimalConfig::default()
                },
                "action_levels_per_side",
            ),
            (
                OptimalConfig {
                    time: TimeLimit::Fixed(-1.0),
                    ..OptimalConfig::default()
                },
                "time",
            ),
            (
                OptimalConfig {
                    time: TimeLimit::Scheduled { extra_s: f64::NAN },
                    ..OptimalConfig::default()
                },
                "time",
            ),
        ];
        for (config, key) in cases {
            match Solver::new(section, line.vehicle(), &config) {
                Err(OptimalError::Config { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: expected a config error, got {other:?}"),
            }
        }
    }
}
