//! The DP's feedback policies: the greedy one-step lookahead on one price of time's value
//! function from any state ([`Feedback`]), the on-time policy on a ladder of prices that keeps to
//! an arrival time ([`OnTimeFeedback`]), and the value function itself as a cost to go
//! ([`CostToGo`]). Experts and leaf values for the learners; not in the paper.

use super::dp::FEASIBLE_BELOW;
use super::lagrange::MINIMUM_TIME_LAMBDA;
use super::{OptimalError, Rules, Solver};
use crate::sim::env::EnvState;

impl Solver {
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

#[cfg(test)]
mod tests {
    use super::super::tests::{solver, SCHEDULED};
    use super::*;
    use crate::baselines::optimal::{OptimalConfig, TimeLimit};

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
}
