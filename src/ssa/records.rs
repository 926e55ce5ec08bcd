//! What a run of Algorithm 2 (`alg:SSA`) records: each executed step ([`StepDetail`]), each
//! intervention of the shield or the tree, each episode with its learning diagnostics and its
//! deployment check, the out-of-sample confirmation of that check, and the whole run
//! ([`SsaRun`]). The pipeline turns them into its tables.

use super::additional_actor::DeploymentCheck;
use super::phases::PhaseTimes;
use crate::nn::Mlp;
use crate::sim::env::{EnvState, Step};
use crate::sim::episode::EpisodeSummary;

/// One executed step with what the protection did and how long it took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDetail {
    pub state: EnvState,
    pub step: Step,
    /// The policy's action (with exploration during training).
    pub proposed: f64,
    pub protected: bool,
    /// Wall time of "get action" (policy + shield + tree) and of the state transition (s).
    pub get_action_s: f64,
    pub transition_s: f64,
}

/// One recorded intervention.
#[derive(Debug, Clone, PartialEq)]
pub struct InterventionDetail {
    pub step: u32,
    pub loc_m: f64,
    pub vel_mps: f64,
    pub proposed: f64,
    pub executed: f64,
    /// The shield's reason (`overspeed`, `violates`, `leaves-w`) and the clause.
    pub reason: String,
}

/// One episode of training or execution.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    pub training: bool,
    pub episode: u32,
    pub summary: EpisodeSummary,
    /// Protect count: steps whose action the shield (or tree) replaced.
    pub protects: u32,
    /// The per-step records (execution episodes, and sampled training episodes).
    pub steps: Vec<StepDetail>,
    pub interventions: Vec<InterventionDetail>,
    /// Execution: the policy that proposed the actions. Training: the policy the deployment
    /// check picks after this episode (the exploring actor acted either way).
    pub deployed: PolicyChoice,
    /// `ssa` training: the deployment check after this episode; `None` otherwise.
    pub imitation: Option<ImitationStatus>,
    /// Training: what the agent's updates did during the episode; `None` in execution.
    pub learning: Option<LearningStats>,
}

/// One training episode's learning diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningStats {
    /// Agent updates during the episode.
    pub updates: u32,
    /// Means of [`crate::agents::UpdateStats`] over the episode's updates (NaN without one).
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub value_loss: f64,
    /// The critic's `Q(s_0, a_0)` for the executed first action, before the episode's updates,
    /// and the discounted return `sum_t gamma^t r_t` that followed; both in the replay buffer's
    /// reward units (`training.reward_scale` times the reward), so they agree once the critic
    /// has learnt the return's scale.
    pub q_start: f64,
    pub discounted_return: f64,
}

impl LearningStats {
    pub(super) fn new() -> LearningStats {
        LearningStats {
            updates: 0,
            critic_loss: 0.0,
            actor_loss: 0.0,
            value_loss: 0.0,
            q_start: f64::NAN,
            discounted_return: 0.0,
        }
    }

    pub(super) fn add(&mut self, u: &crate::agents::UpdateStats) {
        self.updates += 1;
        self.critic_loss += f64::from(u.critic_loss);
        self.actor_loss += f64::from(u.actor_loss);
        self.value_loss += f64::from(u.value_loss);
    }

    /// Sums to means.
    pub(super) fn finish(mut self) -> LearningStats {
        let n = f64::from(self.updates);
        for x in [
            &mut self.critic_loss,
            &mut self.actor_loss,
            &mut self.value_loss,
        ] {
            *x = if n > 0.0 { *x / n } else { f64::NAN };
        }
        self
    }
}

/// Which policy is (or would be) deployed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyChoice {
    /// The agent's deterministic action.
    Actor,
    /// The additional actor mu-hat.
    MuHat,
}

impl PolicyChoice {
    pub fn as_str(self) -> &'static str {
        match self {
            PolicyChoice::Actor => "actor",
            PolicyChoice::MuHat => "mu-hat",
        }
    }
}

/// The deployment check after one training episode, reduced to what a table row holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImitationStatus {
    /// Trajectories in D-hat.
    pub kept: u32,
    /// The largest per-trajectory imitation error of mu-hat over D-hat.
    pub mu_hat_error: f64,
    /// The largest per-trajectory error of the actor's deterministic action over D-hat.
    pub actor_error: f64,
    /// The largest per-trajectory exploration noise floor over D-hat.
    pub noise_floor: f64,
    /// mu-hat passed the check.
    pub deployable: bool,
}

impl ImitationStatus {
    pub(super) fn new(check: &DeploymentCheck, kept: usize) -> ImitationStatus {
        let max = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
        ImitationStatus {
            kept: kept as u32,
            mu_hat_error: max(&check.errors.mu_hat),
            actor_error: max(&check.errors.actor),
            noise_floor: max(&check.errors.noise_floor),
            deployable: check.deploy,
        }
    }
}

impl EpisodeResult {
    pub(super) fn new(training: bool, episode: u32) -> EpisodeResult {
        EpisodeResult {
            training,
            episode,
            summary: EpisodeSummary::default(),
            protects: 0,
            steps: Vec::new(),
            interventions: Vec::new(),
            deployed: PolicyChoice::Actor,
            imitation: None,
            learning: None,
        }
    }

    /// Adds one executed step: to the summary, to the protect count and the interventions where
    /// the protection replaced the action, and to the per-step records if `keep`.
    pub(super) fn add_step(
        &mut self,
        detail: StepDetail,
        intervention: Option<InterventionDetail>,
        keep: bool,
    ) {
        self.summary.add(&detail.step);
        if let Some(i) = intervention {
            self.protects += 1;
            self.interventions.push(i);
        }
        if keep {
            self.steps.push(detail);
        }
    }
}

/// Everything a run of Algorithm 2 produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SsaRun {
    pub training: Vec<EpisodeResult>,
    pub execution: Vec<EpisodeResult>,
    /// `ssa`: mu-hat was the deployed policy in the execution episodes.
    pub imitation_deployed: bool,
    /// mu-hat's network at the end of training (deployed where `imitation_deployed`), so the
    /// trained policy can be executed elsewhere ([`super::deployed`]).
    pub mu_hat: Mlp,
    /// `ssa`: the deployment check at the end of training (mu-hat's imitation error on each
    /// trajectory of D-hat); `None` for the other variants.
    pub imitation: Option<DeploymentCheck>,
    /// `ssa` with `fresh_episode_check`, where the check passed: its out-of-sample confirmation.
    pub fresh_episode: Option<FreshEpisodeCheck>,
    pub training_wall_s: f64,
    pub execution_wall_s: f64,
    /// Where the training and execution wall times went.
    pub training_phases: PhaseTimes,
    pub execution_phases: PhaseTimes,
}

/// The out-of-sample confirmation of a passed deployment check
/// ([`super::additional_actor::ImitationParams::fresh_episode_check`]): one fresh noise-free episode
/// of each candidate behind the shield and the tree, as execution runs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreshEpisodeCheck {
    pub mu_hat: FreshEpisode,
    pub actor: FreshEpisode,
    /// mu-hat stays deployed ([`FreshEpisodeCheck::keeps_mu_hat`]).
    pub deploy: bool,
}

/// What the confirmation compares of one candidate's fresh episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreshEpisode {
    pub protects: u32,
    /// The paper's reward summed over the episode, unscaled.
    pub return_: f64,
    /// Came to rest at the stop within the step cap.
    pub finished: bool,
}

impl FreshEpisode {
    pub(super) fn of(e: &EpisodeResult) -> FreshEpisode {
        FreshEpisode {
            protects: e.protects,
            return_: e.summary.return_,
            finished: e.summary.stopped && !e.summary.truncated,
        }
    }
}

impl FreshEpisodeCheck {
    /// mu-hat is kept if its episode finishes, unless the actor's finishes with fewer protects
    /// at no loss of return. Protects alone would prefer an actor that is corrected less only
    /// because it crawls (measured: 0 protects in 4,023 s against mu-hat's 3 in 161 s on a
    /// 104 s schedule), trading the paper's objective for the count mu-hat exists to lower.
    pub fn keeps_mu_hat(mu_hat: &FreshEpisode, actor: &FreshEpisode) -> bool {
        let actor_dominates =
            actor.finished && actor.protects < mu_hat.protects && actor.return_ >= mu_hat.return_;
        mu_hat.finished && !actor_dominates
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fresh_episode_veto_needs_an_actor_better_on_protects_at_no_loss_of_return() {
        let episode = |protects, return_, finished| FreshEpisode {
            protects,
            return_,
            finished,
        };
        let keeps = FreshEpisodeCheck::keeps_mu_hat;
        let mu = episode(3, -5_000.0, true);
        // Fewer protects, return as good or better: vetoed.
        assert!(!keeps(&mu, &episode(1, -5_000.0, true)));
        assert!(!keeps(&mu, &episode(0, -4_000.0, true)));
        // Fewer protects bought with a worse return (the crawl), or more protects: kept.
        assert!(keeps(&mu, &episode(0, -40_000.0, true)));
        assert!(keeps(&mu, &episode(3, -4_000.0, true)));
        assert!(keeps(&mu, &episode(5, -4_000.0, true)));
        // An actor that does not finish never vetoes; a mu-hat that does not finish is vetoed.
        assert!(keeps(&mu, &episode(0, -1_000.0, false)));
        assert!(!keeps(
            &episode(0, -1_000.0, false),
            &episode(9, -9_000.0, true)
        ));
    }
}
