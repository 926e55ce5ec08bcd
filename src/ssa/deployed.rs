//! Executing a policy trained by [`super::run`] outside the run that trained it, behind the same
//! protection as its execution episodes (the variant's shield, and the searching tree for `ssa`,
//! with the agent as the tree's proposer):
//!
//! - on another section (the transferability experiment): the agent sees the target section's
//!   normalised observations; nothing is trained;
//! - with disturbed actions (the robustness experiment): with probability `epsilon_r` the policy's
//!   action `a` becomes `a + N_r`, `N_r ~ U[-delta_r, delta_r]`, clipped to [-1, 1], before the
//!   shield sees it;
//! - with a fixed action sequence (the transferability noise test: every action 1).
//!
//! The disturbance draws from its own ChaCha8 stream seeded from the caller's RNG (one draw,
//! whatever the disturbance), so the tree's stream is the same for every `(epsilon_r, delta_r)`.

use std::cell::RefCell;

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use super::{
    execute_episodes, execution_search, DeployedPolicy, DeployedProposer, EpisodeResult, Loop,
    PhaseTimes, SsaConfig, SsaError, Variant,
};
use crate::agents::Agent;
use crate::nn::{Mlp, MlpCache};
use crate::shield::Shield;

/// What proposes the actions.
#[derive(Debug, Clone, Copy)]
pub enum Actions<'a> {
    /// The trained policy: mu-hat where given (it was deployed), else the agent's greedy action.
    Trained { mu_hat: Option<&'a Mlp> },
    /// The same action at every step (the noise test uses 1).
    Constant(f64),
}

/// The robustness experiment's action disturbance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Probability that a step's action is disturbed.
    pub epsilon_r: f64,
    /// Half-width of the uniform disturbance added to the action.
    pub delta_r: f64,
}

impl Disturbance {
    /// No disturbance: the original run.
    pub const NONE: Disturbance = Disturbance {
        epsilon_r: 0.0,
        delta_r: 0.0,
    };

    /// `a`, disturbed with probability `epsilon_r`, clipped to the action range.
    fn apply(&self, a: f64, rng: &mut ChaCha8Rng) -> f64 {
        if self.epsilon_r <= 0.0 || self.delta_r <= 0.0 {
            return a;
        }
        if unit(rng) >= self.epsilon_r {
            return a;
        }
        (a + self.delta_r * (2.0 * unit(rng) - 1.0)).clamp(-1.0, 1.0)
    }
}

/// A uniform draw in [0, 1) from the top 53 bits.
fn unit(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `episodes` execution episodes on `shield`'s section (numbered from 0) with `actions`, each
/// disturbed by `disturbance`, protected as `variant` prescribes. `rng` drives the searching
/// tree and seeds the disturbance; `stop` is polled between episodes. Returns the episodes and
/// where their wall time went.
#[allow(clippy::too_many_arguments)]
pub fn execute_policy(
    agent: &mut dyn Agent,
    shield: &Shield,
    variant: Variant,
    config: &SsaConfig,
    actions: Actions,
    disturbance: Disturbance,
    episodes: u32,
    rng: &mut ChaCha8Rng,
    stop: &dyn Fn() -> bool,
) -> Result<(Vec<EpisodeResult>, PhaseTimes), SsaError> {
    let noise = RefCell::new(ChaCha8Rng::seed_from_u64(rng.next_u64()));
    let mut lp = Loop::of(shield, variant, rng, config);
    // The tree looks ahead with the trained deterministic policy, as in the training run's own
    // execution episodes (also for the noise test, whose actions are not the policy's).
    let mut deployed = DeployedProposer {
        policy: match actions {
            Actions::Trained { mu_hat: Some(m) } => DeployedPolicy::MuHat(m),
            _ => DeployedPolicy::Actor(&*agent),
        },
        norm: lp.norm,
        cache: MlpCache::new(),
    };
    let tree = execution_search(&config.search);
    let proposal = |d: &DeployedProposer, obs: &[f32]| -> f32 {
        let a = match actions {
            Actions::Trained { .. } => f64::from(d.act(obs)),
            Actions::Constant(c) => c,
        };
        disturbance.apply(a.clamp(-1.0, 1.0), &mut noise.borrow_mut()) as f32
    };
    execute_episodes(
        &mut lp,
        &mut deployed,
        &tree,
        episodes,
        &proposal,
        stop,
        &mut |_| {},
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_disturbance_hits_about_epsilon_of_the_steps_within_delta() {
        let d = Disturbance {
            epsilon_r: 0.3,
            delta_r: 0.2,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 20_000;
        let mut hit = 0;
        for _ in 0..n {
            let b = d.apply(0.0, &mut rng);
            assert!(b.abs() <= 0.2, "{b}");
            if b != 0.0 {
                hit += 1;
            }
        }
        let share = f64::from(hit) / f64::from(n);
        assert!((share - 0.3).abs() < 0.02, "{share}");
        // Clipped to the action range, and nothing drawn without a disturbance.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let full = Disturbance {
            epsilon_r: 1.0,
            delta_r: 0.5,
        };
        assert!((0..100).all(|_| full.apply(0.9, &mut rng) <= 1.0));
        let mut a = ChaCha8Rng::seed_from_u64(3);
        let mut b = ChaCha8Rng::seed_from_u64(3);
        assert_eq!(Disturbance::NONE.apply(0.4, &mut a), 0.4);
        assert_eq!(a.next_u64(), b.next_u64());
    }
}
