//! The execution episodes that follow Algorithm 2 (`alg:SSA`): the deployed policy's
//! deterministic action behind the protection, the same policy looking ahead in the tree
//! (Algorithm 1, `alg:searchingtree`), nothing trained; and the out-of-sample confirmation of a
//! passed deployment check, one such episode per candidate policy.

use std::time::Instant;

use super::mu_hat::MlpActor;
use super::phases::{Phase, PhaseTimes};
use super::proposers::{DeployedPolicy, DeployedProposer};
use super::protection::Loop;
use super::records::{EpisodeResult, FreshEpisode, FreshEpisodeCheck, PolicyChoice};
use super::searching_tree::SearchConfig;
use super::SsaError;
use crate::agents::Agent;
use crate::nn::MlpCache;

/// Execution episodes `0..episodes` of the deployed policy, `stop` polled between episodes and
/// `after(episode)` called after each.
pub(super) fn execute_episodes(
    lp: &mut Loop,
    deployed: &mut DeployedProposer,
    tree: &SearchConfig,
    episodes: u32,
    proposal: &dyn Fn(&DeployedProposer, &[f32]) -> f32,
    stop: &dyn Fn() -> bool,
    after: &mut dyn FnMut(u32),
) -> Result<(Vec<EpisodeResult>, PhaseTimes), SsaError> {
    let mut out = Vec::with_capacity(episodes as usize);
    let mut phases = PhaseTimes::default();
    for episode in 0..episodes {
        if stop() {
            return Err(SsaError::Interrupted);
        }
        out.push(execute(lp, deployed, tree, episode, proposal, &mut phases)?);
        after(episode);
    }
    Ok((out, phases))
}

/// One execution episode: the deployed policy's deterministic action behind the protection,
/// the same policy looking ahead in the tree.
fn execute(
    lp: &mut Loop,
    deployed: &mut DeployedProposer,
    tree: &SearchConfig,
    episode: u32,
    proposal: &dyn Fn(&DeployedProposer, &[f32]) -> f32,
    phases: &mut PhaseTimes,
) -> Result<EpisodeResult, SsaError> {
    let mut result = EpisodeResult::new(false, episode);
    result.deployed = match deployed.policy {
        DeployedPolicy::Actor(_) | DeployedPolicy::SquashedMean(_) => PolicyChoice::Actor,
        DeployedPolicy::MuHat(_) => PolicyChoice::MuHat,
    };
    let mut s = lp.shield.initial_state();
    let mut t = 0u64;
    while !s.env.done {
        let obs = lp.norm.observe(&s.env);
        let get_action = Instant::now();
        let proposed = phases.time(Phase::Policy, || {
            f64::from(proposal(deployed, &obs)).clamp(-1.0, 1.0)
        });
        let choice = lp.protect(deployed, tree, &s, proposed, t, phases)?;
        let get_action_s = get_action.elapsed().as_secs_f64();
        let (checked, detail) = lp.execute(&s, proposed, choice.executed, get_action_s, phases)?;
        result.add_step(detail, choice.intervention, true);
        s = checked.next;
        t += 1;
    }
    Ok(result)
}

/// The out-of-sample confirmation of a passed deployment check: one fresh execution episode of
/// mu-hat and one of the actor's deterministic action ([`FreshEpisodeCheck::keeps_mu_hat`]).
pub(super) fn fresh_episode_check(
    lp: &mut Loop,
    mu_hat: &MlpActor,
    agent: &dyn Agent,
    tree: &SearchConfig,
) -> Result<FreshEpisodeCheck, SsaError> {
    let proposal = |d: &DeployedProposer, obs: &[f32]| d.act(obs);
    let mut episode = |policy| -> Result<EpisodeResult, SsaError> {
        let mut candidate = DeployedProposer {
            policy,
            norm: lp.norm,
            cache: MlpCache::new(),
        };
        execute(
            lp,
            &mut candidate,
            tree,
            0,
            &proposal,
            &mut PhaseTimes::default(),
        )
    };
    let mu_hat = FreshEpisode::of(&episode(DeployedPolicy::MuHat(&mu_hat.net))?);
    let actor = FreshEpisode::of(&episode(DeployedPolicy::Actor(agent))?);
    Ok(FreshEpisodeCheck {
        mu_hat,
        actor,
        deploy: FreshEpisodeCheck::keeps_mu_hat(&mu_hat, &actor),
    })
}
