//! The protection between the policy and the environment in Algorithm 2 (`alg:SSA`): "FS_sh
//! checks action a; if a is safe, a_sa = a, else choose a safe action a_sa by Algorithm 1"
//! (`alg:searchingtree`), per variant: nothing for `drl`, the shield's replacement `lambda_S`
//! (`eq:lambdafun`) for `shield`, the tree's argmax over `A'` (`eq:safeac`) for `ssa`. One
//! [`Loop`] serves the training and the execution episodes.

use rand_chacha::ChaCha8Rng;

use super::phases::{Phase, PhaseTimes};
use super::records::{InterventionDetail, StepDetail};
use super::searching_tree::{search, LeafValue, Proposer, SearchConfig, SearchRequest};
use super::{SsaConfig, SsaError, Variant};
use crate::observation::ObsNormalizer;
use crate::shield::{CheckedStep, Shield, ShieldState};
use crate::sim::env::TrainEnv;

/// What the protection layer chose for one proposal.
pub(super) struct Protected {
    pub(super) executed: f64,
    pub(super) intervention: Option<InterventionDetail>,
}

impl Protected {
    fn unprotected(proposed: f64) -> Protected {
        Protected {
            executed: proposed,
            intervention: None,
        }
    }
}

/// The run's moving parts, so one function can serve training and execution.
pub(super) struct Loop<'a> {
    pub(super) env: &'a TrainEnv,
    pub(super) shield: &'a Shield,
    pub(super) variant: Variant,
    pub(super) norm: ObsNormalizer,
    pub(super) rng: &'a mut ChaCha8Rng,
    leaf_value: Option<&'a dyn LeafValue>,
}

impl<'a> Loop<'a> {
    /// Executes the protected action from `s` ("execute a_sa, observe s', d and r") and records
    /// the step: the same in training and execution episodes.
    pub(super) fn execute(
        &self,
        s: &ShieldState,
        proposed: f64,
        executed: f64,
        get_action_s: f64,
        phases: &mut PhaseTimes,
    ) -> Result<(CheckedStep, StepDetail), SsaError> {
        let (checked, transition_s) =
            phases.time_s(Phase::EnvStep, || self.shield.check(s, executed));
        let checked = checked?;
        let detail = StepDetail {
            state: s.env,
            step: checked.step,
            proposed,
            protected: executed != proposed,
            get_action_s,
            transition_s,
        };
        Ok((checked, detail))
    }

    pub(super) fn new(shield: &'a Shield, variant: Variant, rng: &'a mut ChaCha8Rng) -> Loop<'a> {
        let env = shield.env();
        Loop {
            env,
            shield,
            variant,
            norm: ObsNormalizer::new(env),
            rng,
            leaf_value: None,
        }
    }

    /// The loop of `config`'s run: its searching tree looks ahead with `config.leaf_value`.
    pub(super) fn of(
        shield: &'a Shield,
        variant: Variant,
        rng: &'a mut ChaCha8Rng,
        config: &'a SsaConfig,
    ) -> Loop<'a> {
        Loop {
            leaf_value: config.leaf_value.as_deref(),
            ..Loop::new(shield, variant, rng)
        }
    }

    /// `drl`: the proposal; `shield`: `lambda_S`; `ssa`: the tree's argmax over `A'` when the
    /// shield rejects the proposal, looking ahead with `proposer` (training: the exploring
    /// agent; execution: the deployed policy) under `tree`. The shield's and the tree's wall
    /// times go to `phases`.
    pub(super) fn protect<P: Proposer>(
        &mut self,
        proposer: &mut P,
        tree: &SearchConfig,
        s: &ShieldState,
        proposed: f64,
        t: u64,
        phases: &mut PhaseTimes,
    ) -> Result<Protected, SsaError> {
        if self.variant == Variant::Drl {
            return Ok(Protected::unprotected(proposed));
        }
        let decision = phases.time(Phase::Shield, || self.shield.decide(s, proposed))?;
        let Some(record) = decision.intervention else {
            return Ok(Protected::unprotected(proposed));
        };
        let executed = if self.variant == Variant::Ssa {
            let candidates = phases.time(Phase::Shield, || self.shield.safe_actions(s));
            let request = SearchRequest {
                state: &s.env,
                monitor: s.q,
                candidates: &candidates,
                t,
                record: false,
                deadline: None,
                leaf_value: self.leaf_value,
            };
            let (env, shield, rng) = (self.env, self.shield, &mut *self.rng);
            let outcome = phases.time(Phase::Tree, || {
                search(env, tree, shield, proposer, rng, &request)
            })?;
            outcome.action
        } else {
            decision.action
        };
        Ok(Protected {
            executed,
            intervention: Some(InterventionDetail {
                step: s.env.step,
                loc_m: s.env.loc_m,
                vel_mps: s.env.vel_mps,
                proposed,
                executed,
                reason: record.reason(),
            }),
        })
    }
}
