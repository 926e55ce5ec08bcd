//! The demonstration (ours, not in the paper; `[ssa.demonstration]`): action sequences driven
//! from the start behind the shield before the first training episode, each trajectory that
//! reaches the stop offered to D-hat (or pinned there, `kept`). Where the sequences come from
//! (the optimal-control baseline) is the caller's business: `pipeline::runners::demonstration`.

use super::additional_actor::Trajectory;
use super::protection::Loop;
use super::SsaError;
use crate::observation::OBS_DIM;

/// A demonstration for D-hat: runs, each driven from the start behind the shield and offered
/// to D-hat (a run given twice takes two places), or pinned there if `kept`: then no
/// trajectory of the agent's displaces it, whatever the returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstrated {
    pub runs: Vec<DemoRun>,
    pub kept: bool,
}

/// One demonstration run: the actions driven, and what mu-hat is to imitate at each step
/// (`None`: the executed action; e.g. an expert's own action where noise was driven).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoRun {
    pub actions: Vec<f64>,
    pub targets: Option<Vec<f64>>,
}

impl DemoRun {
    /// Actions imitated as they are executed.
    pub fn open_loop(actions: Vec<f64>) -> DemoRun {
        DemoRun {
            actions,
            targets: None,
        }
    }
}

/// The episode number D-hat's demonstration trajectory carries (it precedes training).
pub const DEMONSTRATION_EPISODE: u64 = u64::MAX;

/// Drives `run.actions` from the start behind the shield (`lambda_S` replaces a rejected one):
/// the demonstration D-hat is seeded with, if it reaches the stop. Each step's target (the
/// executed action unless `run.targets` says otherwise) is both its action and its noise-free
/// action: the demonstration's own noise floor is 0.
pub(super) fn drive(lp: &Loop, run: &DemoRun) -> Result<Option<Trajectory>, SsaError> {
    let mut trajectory = Trajectory::new(OBS_DIM, DEMONSTRATION_EPISODE);
    let mut s = lp.shield.initial_state();
    for (k, &proposed) in run.actions.iter().enumerate() {
        if s.env.done {
            break;
        }
        let obs = lp.norm.observe(&s.env);
        let decision = lp.shield.decide(&s, proposed)?;
        let target = run.targets.as_ref().map_or(decision.action, |t| t[k]) as f32;
        trajectory.push(&obs, target, target, decision.checked.step.reward.total);
        s = decision.checked.next;
    }
    Ok(s.env.done.then_some(trajectory))
}
