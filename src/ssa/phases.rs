//! Where a run's wall time went ([`PhaseTimes`], a row of `timings.parquet`), and the helper that
//! times one phase of Algorithm 2 (`alg:SSA`) around the code that runs it, so the loop reads as
//! the algorithm: `phases.time(Phase::AgentUpdate, || agent.update())`.

use std::time::Instant;

/// Where one phase of a run (training or execution) spent its wall time (s), with the counts
/// that turn each into a unit cost: what a configuration costs, and what a cost model
/// calibrates on.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseTimes {
    /// The policy's proposal: the exploring agent in training, the deployed policy in execution.
    pub policy_s: f64,
    /// The shield's decision on each proposal (`lambda_S`, `A'`), without the tree.
    pub shield_s: f64,
    /// Searching-tree searches (Algorithm 1), and how many ran.
    pub tree_s: f64,
    pub tree_searches: u64,
    /// The executed steps: the environment's transition and the monitor's step.
    pub env_step_s: f64,
    pub env_steps: u64,
    /// Agent updates, and how many ran.
    pub agent_update_s: f64,
    pub agent_updates: u64,
    /// mu-hat's behaviour-cloning updates (`\label{addup}`), and how many ran.
    pub bc_update_s: f64,
    pub bc_updates: u64,
    /// Deployment checks of mu-hat on D-hat, and how many ran.
    pub deployment_check_s: f64,
    pub deployment_checks: u64,
    /// Replay and D-hat bookkeeping and the learning diagnostics (critic at the start state,
    /// noise-free actions).
    pub bookkeeping_s: f64,
}

/// A phase of a run whose wall time [`PhaseTimes`] accumulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Phase {
    /// The policy's proposal ([`PhaseTimes::policy_s`]).
    Policy,
    /// A decision of the shield ([`PhaseTimes::shield_s`]): `lambda_S`, `A'`.
    Shield,
    /// One search of the tree ([`PhaseTimes::tree_s`], counted).
    Tree,
    /// One executed step ([`PhaseTimes::env_step_s`], counted).
    EnvStep,
    /// One agent update ([`PhaseTimes::agent_update_s`], counted).
    AgentUpdate,
    /// One behaviour-cloning update of mu-hat ([`PhaseTimes::bc_update_s`], counted).
    BcUpdate,
    /// One deployment check ([`PhaseTimes::deployment_check_s`], counted).
    DeploymentCheck,
    /// The fresh-episode confirmation of a passed check: its time is the deployment checks'
    /// ([`PhaseTimes::deployment_check_s`]), it is not counted as one.
    FreshEpisodeCheck,
    /// A step's bookkeeping ([`PhaseTimes::bookkeeping_s`]).
    Bookkeeping,
}

impl PhaseTimes {
    /// Runs `f` as one `phase`: its wall time is added to the phase's, and one to the phase's
    /// count where it has one.
    pub(super) fn time<T>(&mut self, phase: Phase, f: impl FnOnce() -> T) -> T {
        self.time_s(phase, f).0
    }

    /// [`PhaseTimes::time`], also returning the wall time (s).
    pub(super) fn time_s<T>(&mut self, phase: Phase, f: impl FnOnce() -> T) -> (T, f64) {
        let start = Instant::now();
        let out = f();
        let elapsed_s = start.elapsed().as_secs_f64();
        let (total_s, count) = self.slot(phase);
        *total_s += elapsed_s;
        if let Some(count) = count {
            *count += 1;
        }
        (out, elapsed_s)
    }

    /// Where `phase`'s time goes, and its count if it has one.
    fn slot(&mut self, phase: Phase) -> (&mut f64, Option<&mut u64>) {
        match phase {
            Phase::Policy => (&mut self.policy_s, None),
            Phase::Shield => (&mut self.shield_s, None),
            Phase::Tree => (&mut self.tree_s, Some(&mut self.tree_searches)),
            Phase::EnvStep => (&mut self.env_step_s, Some(&mut self.env_steps)),
            Phase::AgentUpdate => (&mut self.agent_update_s, Some(&mut self.agent_updates)),
            Phase::BcUpdate => (&mut self.bc_update_s, Some(&mut self.bc_updates)),
            Phase::DeploymentCheck => (
                &mut self.deployment_check_s,
                Some(&mut self.deployment_checks),
            ),
            Phase::FreshEpisodeCheck => (&mut self.deployment_check_s, None),
            Phase::Bookkeeping => (&mut self.bookkeeping_s, None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timed_phase_adds_its_time_and_counts_where_the_phase_counts() {
        let mut phases = PhaseTimes::default();
        let (out, elapsed_s) = phases.time_s(Phase::AgentUpdate, || 7);
        assert_eq!(out, 7);
        assert_eq!(phases.agent_updates, 1);
        assert_eq!(phases.agent_update_s, elapsed_s);
        phases.time(Phase::DeploymentCheck, || ());
        phases.time(Phase::FreshEpisodeCheck, || ());
        assert_eq!(
            phases.deployment_checks, 1,
            "the confirmation is not a check"
        );
        phases.time(Phase::Shield, || ());
        phases.time(Phase::Shield, || ());
        let untouched = PhaseTimes {
            shield_s: phases.shield_s,
            agent_update_s: phases.agent_update_s,
            agent_updates: 1,
            deployment_check_s: phases.deployment_check_s,
            deployment_checks: 1,
            ..PhaseTimes::default()
        };
        assert_eq!(phases, untouched, "nothing else moved");
    }
}
