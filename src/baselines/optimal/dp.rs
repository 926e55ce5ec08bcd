//! The DP over its table: the lambda-independent transition table of a section (every grid
//! speed and grid action stepped through [`TrainEnv::transition`]), the Bellman backward sweep
//! of `E_net + lambda T` to go over (step, speed[, last mode]), and the greedy one-step
//! lookahead on the interpolated value function that replays a price of time as a profile
//! (the optimal-control baseline; not in the paper, which compares against prior work).

use super::{
    mode_index, Objective, OptimalConfig, OptimalError, OptimalSolution, Rules, TimeLimit,
};
use crate::sim::env::{EnvState, Mode, TrainEnv};
use crate::sim::episode::run_episode;
use crate::sim::line::Section;
use crate::sim::vehicle::Vehicle;

/// Value of an infeasible state: finite so interpolation arithmetic never makes NaN.
const INFEASIBLE: f64 = 1e30;
/// Anything at or above this is infeasible (an interpolation weight of >= 1e-10 on INFEASIBLE).
pub(super) const FEASIBLE_BELOW: f64 = 1e20;
/// The greedy replay chooses among this many times finer action levels than the DP's table: the
/// value function is interpolated anyway, and a finer choice in the replay turns the jumps of the
/// replayed running time in lambda (one more coasting step, one action level) into small steps,
/// so the bisection can meet the time limit closely. Cheap: the replay is one path.
const REPLAY_REFINEMENT: u32 = 10;
/// Stopping short of the stopping point (m) that still counts as arriving.
pub const STOP_SHORT_TOLERANCE_M: f64 = 0.01;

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
    pub(super) env: TrainEnv,
    pub(super) objective: Objective,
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

    /// Value function `V_k(v, last mode)` of `E_net + lambda T` to go (Bellman backward sweep),
    /// laid out `[k][slot][speed]`.
    pub(super) fn backward(&self, rules: Rules, lambda: f64) -> Vec<f64> {
        self.sweep(rules, lambda, false).0
    }

    /// [`Solver::backward`] and, laid out like it, the running time to go (s) of the greedy
    /// policy on the grid: each state's best action's duration plus its successor's time to go
    /// ([`INFEASIBLE`] where the value is).
    pub(super) fn backward_timed(&self, rules: Rules, lambda: f64) -> (Vec<f64>, Vec<f64>) {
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
    pub(super) fn value_at(
        &self,
        values: &[f64],
        slots: usize,
        k: usize,
        slot: usize,
        v: f64,
    ) -> f64 {
        let nv = self.speeds_mps.len();
        let Some((j, frac)) = self.bracket(v) else {
            return INFEASIBLE;
        };
        let layer = &values[(k * slots + slot) * nv..];
        layer[j] + frac * (layer[j + 1] - layer[j])
    }

    /// The greedy policy on the value function (one-step lookahead from the actual state),
    /// driven from `start` to the stopping point: the actions it takes.
    pub(super) fn rollout(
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
    pub(super) fn greedy_step(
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
    pub(super) fn blended_greedy_step(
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

    /// Replays `actions` through `run_episode`: the solution's numbers are the environment's.
    pub(super) fn solution(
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

#[cfg(test)]
mod tests {
    use super::super::tests::{solver, SCHEDULED};
    use super::*;
    use crate::sim::line::Line;
    use crate::sim::reference;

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
