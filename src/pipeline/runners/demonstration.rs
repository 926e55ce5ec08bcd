//! The demonstration of `[ssa.demonstration]` (ours, not in the paper), on the runners' side:
//! the optimal-control baseline solved in the cell's environment into the action sequences
//! [`crate::ssa::run`] drives behind the shield and offers to (or pins in) D-hat before the first
//! episode: one profile per copy, profiles spread around the schedule, or DART runs of the DP's
//! feedback policy. `ssa` knows only the action sequences ([`crate::ssa::demonstration`]); this
//! module knows only how to solve them.

use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

use super::{CellContext, RunnerError};
use crate::agents::noise::standard_normal;
use crate::baselines::optimal::{
    Feedback, OnTimeFeedback, OnTimePrice, OptimalConfig, OptimalError, Solver, TimeLimit,
};
use crate::shield::Shield;
use crate::sim::env::EnvState;
use crate::ssa::settings::{Demonstration, DemonstrationExpert};
use crate::ssa::{DemoRun, Demonstrated};

/// `ssa.demonstration.kind = "optimal"`: the optimal-control baseline in the cell's environment, one
/// run per copy: its profile at the scheduled time (the fastest where the schedule is below it);
/// or profiles at the running times of [`spread_extra_s`] around it; or, after the first copy,
/// its feedback policy driven with noise behind `shield` ([`dart_run`], seeded by `seed`); pinned
/// in D-hat with `ssa.demonstration.kept`.
pub(super) fn demonstration(
    ctx: &CellContext,
    shield: &Shield,
    seed: u64,
) -> Result<Option<Demonstrated>, RunnerError> {
    let keys = ctx.config.hyper.config().ssa.demonstration;
    if keys.kind == Demonstration::None {
        return Ok(None);
    }
    let failed = |e: OptimalError| RunnerError::Failed(format!("ssa.demonstration: {e}"));
    let config = OptimalConfig {
        env: ctx.config.env.clone(),
        ..OptimalConfig::default()
    };
    let solver = Solver::new(ctx.section, ctx.vehicle, &config).map_err(failed)?;
    let solve = |time| match solver.solve(config.rules, time) {
        Err(OptimalError::Infeasible { .. }) => solver.solve(config.rules, TimeLimit::MinimumTime),
        solved => solved,
    };
    let copies = keys.copies as usize;
    let runs = if keys.spread_s > 0.0 {
        spread_extra_s(keys.copies, keys.spread_s)
            .into_iter()
            .map(|extra_s| {
                let solved = solve(TimeLimit::Scheduled { extra_s }).map_err(failed)?;
                Ok(DemoRun::open_loop(solved.actions))
            })
            .collect::<Result<_, RunnerError>>()?
    } else {
        let profile = solve(config.time).map_err(failed)?;
        let arrival_s = profile.running_time_s();
        let mut runs = vec![DemoRun::open_loop(profile.actions)];
        if keys.noise > 0.0 {
            let lambda = profile.lambda_kwh_per_s;
            let on_time = |price| {
                Expert::OnTime(solver.on_time_feedback(config.rules, lambda, arrival_s, price))
            };
            let expert = match keys.expert {
                DemonstrationExpert::Feedback => {
                    Expert::Feedback(solver.feedback(config.rules, lambda))
                }
                DemonstrationExpert::OnTime => on_time(OnTimePrice::Rung),
                DemonstrationExpert::OnTimeInterpolated => on_time(OnTimePrice::Interpolated),
            };
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(DEMONSTRATION_STREAM);
            while runs.len() < copies {
                runs.push(dart_run(shield, &expert, keys.noise, &mut rng)?);
            }
        }
        runs.resize(copies, runs[0].clone());
        runs
    };
    Ok(Some(Demonstrated {
        runs,
        kept: keys.kept,
    }))
}

/// The DP policy that drives and labels the DART copies (`ssa.demonstration.expert`).
pub(super) enum Expert<'a> {
    Feedback(Feedback<'a>),
    OnTime(OnTimeFeedback<'a>),
}

impl Expert<'_> {
    /// The action from `state`, if the policy has one (the state is on the DP's grid).
    fn action(&self, state: &EnvState) -> Option<f64> {
        match self {
            Expert::Feedback(f) => f.action(state),
            Expert::OnTime(f) => f.action(state),
        }
        .ok()
    }
}

/// The stream of the agent seed the demonstration's noise is drawn from (none of the agent's).
const DEMONSTRATION_STREAM: u64 = 0xDA27;

/// DART (Laskey et al., 2017): the DP's feedback policy `expert` (`ssa.demonstration.expert`)
/// driven from rest behind the shield with N(0, noise^2) added to each action (clamped to
/// [-1, 1]), each step labelled with the policy's own action at the state reached (as the
/// shield would let it through), so a clone learns what the optimum does beside its path. Where
/// the noise leaves the DP's grid (`expert` has no action), the rest of the run follows the
/// shield's replacement of the noisy action.
pub(super) fn dart_run(
    shield: &Shield,
    expert: &Expert<'_>,
    noise: f64,
    rng: &mut ChaCha8Rng,
) -> Result<DemoRun, RunnerError> {
    let failed =
        |e: crate::shield::ShieldError| RunnerError::Failed(format!("ssa.demonstration: {e}"));
    let mut s = shield.initial_state();
    let (mut actions, mut targets) = (Vec::new(), Vec::new());
    while !s.env.done {
        let expert = expert.action(&s.env);
        let noise_draw = noise * f64::from(standard_normal(rng));
        let driven = (expert.unwrap_or(0.0) + noise_draw).clamp(-1.0, 1.0);
        let decision = shield.decide(&s, driven).map_err(failed)?;
        let target = match expert {
            Some(a) => shield.decide(&s, a).map_err(failed)?.action,
            None => decision.action,
        };
        actions.push(driven);
        targets.push(target);
        s = decision.checked.next;
    }
    Ok(DemoRun {
        actions,
        targets: Some(targets),
    })
}

/// `copies` running times evenly spaced over the schedule +- `spread_s`, as seconds beyond the
/// schedule, earliest first (`ssa.demonstration.spread_s`; at least two copies).
pub(super) fn spread_extra_s(copies: u32, spread_s: f64) -> Vec<f64> {
    let last = f64::from(copies.max(2) - 1);
    (0..copies)
        .map(|i| spread_s * (2.0 * f64::from(i) / last - 1.0))
        .collect()
}
