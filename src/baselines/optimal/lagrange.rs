//! The Lagrange-multiplier solve: the running-time limit priced by `lambda` (kWh/s), the DP
//! minimising `E_net + lambda T` and `lambda` bisected (geometrically) to the smallest price whose
//! replayed time meets the limit; where a tie leaves a jump in the replayed time, the gap closing
//! interpolates the tied step's action so the profile ends at its limit.

use std::rc::Rc;

use super::{OptimalError, OptimalSolution, Rules, Solver, TimeLimit};
use crate::sim::env::{EnvState, Mode};

/// Price of time (kWh/s) for the minimum-time objective: 1 kWh is worth 1 ms, so energy only
/// breaks ties.
pub(super) const MINIMUM_TIME_LAMBDA: f64 = 1e3;
/// Smallest price of time the bisection tries (kWh/s).
const LAMBDA_FLOOR: f64 = 1e-7;
/// Bisection stops when the replayed time is this close below the limit (s) ...
const TIME_TOLERANCE_S: f64 = 0.01;
/// ... or the bracket of lambda is this narrow (ratio) ...
const LAMBDA_RATIO_TOLERANCE: f64 = 1e-4;
/// ... or after this many DP passes.
const MAX_BISECTIONS: u32 = 60;
/// Rounds of [`Solver::close_gap`]: each moves on to a later step where the bracket's two
/// profiles part, or interpolates the action there.
const GAP_ROUNDS: u32 = 8;
/// Bisections of the interpolation weight per round of [`Solver::close_gap`].
const GAP_BISECTIONS: u32 = 12;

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

impl Solver {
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
mod tests {
    use super::super::tests::{solver, SCHEDULED};
    use super::super::OptimalConfig;
    use super::*;
    use crate::baselines::fixed::{FixedController, FixedPolicy};
    use crate::sim::episode::run_episode;
    use crate::sim::line::Line;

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
}
