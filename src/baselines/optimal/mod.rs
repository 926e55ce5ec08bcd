//! The optimal-control baseline: the minimum-energy speed profile of a section, by dynamic
//! programming over (distance step, speed grid[, last mode]) on the environment itself.
//!
//! What no learned controller can beat: the least net energy (traction drawn minus regeneration
//! fed back, kWh) the physics allows for a running time `T <= T_max`, starting and stopping at
//! rest, never above a static limit. The DP uses exactly the environment's model and stepping:
//! every transition is [`crate::sim::env::TrainEnv::transition`] from a grid speed, so the optimum is a policy the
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
//!   *actual* (off-grid) state, over an action grid [`dp::REPLAY_REFINEMENT`] times finer than the
//!   table's, replayed through [`crate::sim::episode::run_episode`]; the solution carries that episode, so its energy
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
//!
//! Here: the rules, the time limit, the objective, the settings and the solution. The DP over its
//! table is in `dp`, the Lagrange-multiplier solve in `lagrange`, the feedback policies in
//! `policy`, the grid refinement study in `refinement`.

use crate::sim::env::{EnvConfig, EnvError, Mode};
use crate::sim::episode::Episode;
use crate::sim::line::Section;
use crate::sim::vehicle::Vehicle;

mod dp;
mod lagrange;
mod policy;
mod refinement;
pub use dp::{Solver, STOP_SHORT_TOLERANCE_M};
pub use policy::{CostToGo, Feedback, OnTimeFeedback, OnTimePrice};
pub use refinement::{distance_model_shift, refinement_study, Refinement, RefinementRow};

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

/// The index of `mode` among a value slot's modes (traction, coasting, braking).
#[inline]
fn mode_index(mode: Mode) -> usize {
    match mode {
        Mode::Traction => 0,
        Mode::Coasting => 1,
        Mode::Braking => 2,
    }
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

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::sim::line::Line;

    pub(super) fn solver(id: &str, config: &OptimalConfig) -> Solver {
        let line = Line::shipped();
        Solver::new(line.section(id).unwrap(), line.vehicle(), config).unwrap()
    }

    pub(super) const SCHEDULED: TimeLimit = TimeLimit::Scheduled { extra_s: 0.0 };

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
}
