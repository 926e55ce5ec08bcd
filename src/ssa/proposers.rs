//! The searching tree's oracle and proposers in Algorithm 2 (`alg:SSA`): the shield as the
//! tree's [`SafetyOracle`], the exploring agent as its proposer in training ([`AgentProposer`],
//! one batched forward per tree level), and the deployed policy's deterministic action in
//! execution ([`DeployedProposer`], with the tree of width 1 that it implies,
//! [`execution_search`]); Algorithm 1 (`alg:searchingtree`) looks ahead with them.

use ndarray::Array2;

use super::searching_tree::{Proposer, SafetyOracle, SearchConfig, SearchParams};
use crate::agents::Agent;
use crate::nn::{Mlp, MlpCache};
use crate::observation::ObsNormalizer;
use crate::shield::{MonitorState, Shield};
use crate::sim::env::{EnvState, Step};

impl SafetyOracle for Shield {
    type Monitor = MonitorState;

    /// Accepts exactly the steps [`Shield::check`] calls safe.
    fn judge(&self, _state: &EnvState, q: MonitorState, step: &Step) -> Option<MonitorState> {
        let q1 = self.monitor().step(q, self.labels(step));
        let safe = !self.monitor().is_reject(q1)
            && !step.overspeed
            && self
                .envelope()
                .contains(step.next.step, q1, step.next.vel_mps);
        safe.then_some(q1)
    }
}

/// The agent as the tree's proposer: normalises the nodes' states and asks the agent for `W`
/// actions per node in one batched forward ([`Agent::sample_actions_batch`]).
pub struct AgentProposer<'a> {
    pub agent: &'a mut dyn Agent,
    pub norm: ObsNormalizer,
    pub cache: MlpCache,
}

/// The normalised observations of a tree level's states, one row each (one batched forward).
fn observations(norm: &ObsNormalizer, states: &[EnvState]) -> Array2<f32> {
    Array2::from_shape_fn((states.len(), 3), |(i, j)| norm.observe(&states[i])[j])
}

impl Proposer for AgentProposer<'_> {
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[EnvState],
        width: usize,
        _rng: &mut R,
        out: &mut Vec<f64>,
    ) {
        let obs = observations(&self.norm, states);
        let actions = self
            .agent
            .sample_actions_batch(obs.view(), width, &mut self.cache);
        out.extend(actions.into_iter().map(f64::from));
    }
}

/// The policy execution episodes deploy: mu-hat once it passed the deployment check, else the
/// agent's deterministic action (DDPG `mu(s)`, SAC `tanh(mean(s))`).
#[derive(Clone, Copy)]
pub enum DeployedPolicy<'a> {
    Actor(&'a dyn Agent),
    MuHat(&'a Mlp),
    /// A network whose greedy action is `tanh` of its first output (SAC's policy outside its
    /// agent: an exported controller).
    SquashedMean(&'a Mlp),
}

/// The deployed policy as the policy of an execution episode and as the tree's proposer there.
///
/// Why: the tree scores each candidate by how the policy that will actually act continues from it,
/// and prunes candidates from which that policy's own actions are rejected before the leaf step
/// (`eq:treereturn`). In execution that policy is deterministic, so the look-ahead must use its
/// deterministic action, not exploration samples (SAC's samples at std ~1 early in training say
/// nothing about what `tanh(mean)` will do). Every one of a node's `W` children would be the same
/// action and the same step, so `eq:treereturn`'s mean over them equals one child: execution runs
/// the tree with width 1 ([`execution_search`]), and this proposer repeats the action to honour any
/// width.
pub struct DeployedProposer<'a> {
    pub policy: DeployedPolicy<'a>,
    pub norm: ObsNormalizer,
    pub cache: MlpCache,
}

impl DeployedProposer<'_> {
    /// The deterministic action for one observation.
    pub fn act(&self, obs: &[f32]) -> f32 {
        match self.policy {
            DeployedPolicy::Actor(agent) => agent.greedy(obs),
            DeployedPolicy::MuHat(mu) => mu.forward_one(obs, &mut Vec::new())[0],
            DeployedPolicy::SquashedMean(net) => net.forward_one(obs, &mut Vec::new())[0].tanh(),
        }
    }
}

impl Proposer for DeployedProposer<'_> {
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[EnvState],
        width: usize,
        _rng: &mut R,
        out: &mut Vec<f64>,
    ) {
        let obs = observations(&self.norm, states);
        let actions = match self.policy {
            DeployedPolicy::Actor(agent) => agent.greedy_batch(obs.view(), &mut self.cache),
            DeployedPolicy::MuHat(mu) => {
                mu.forward(obs.view(), &mut self.cache).column(0).to_owned()
            }
            DeployedPolicy::SquashedMean(net) => net
                .forward(obs.view(), &mut self.cache)
                .column(0)
                .mapv(f32::tanh),
        };
        for a in actions {
            // The environment refuses actions outside [-1, 1]; the executed proposal is clamped.
            let a = f64::from(a).clamp(-1.0, 1.0);
            out.extend(std::iter::repeat_n(a, width));
        }
    }
}

/// The tree's settings for execution with a deterministic proposer: width 1, the same discount
/// and depth rule (see [`DeployedProposer`]).
pub fn execution_search(training: &SearchConfig) -> SearchConfig {
    SearchConfig::new(&SearchParams {
        width: 1,
        discount: training.discount(),
        depth: training.depth(),
    })
    .expect("width 1 is valid wherever the training width is")
}

#[cfg(test)]
mod tests {
    use super::super::tests::{shield, small_sac};
    use super::*;
    use crate::agents::{Ddpg, DdpgConfig};
    use crate::fixtures::action_stream;
    use crate::shield::audit::shielded_states;
    use crate::ssa::MlpActor;
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    #[test]
    fn the_oracle_accepts_exactly_what_check_calls_safe() {
        let shield = shield("up-3");
        let actions = action_stream(3, 64);
        for s in shielded_states(&shield, 5) {
            for &a in &actions {
                let checked = shield.check(&s, a).unwrap();
                let judged = shield.judge(&s.env, s.q, &checked.step);
                assert_eq!(judged.is_some(), checked.verdict.is_safe(), "{s:?} {a}");
                if let Some(q1) = judged {
                    assert_eq!(q1, checked.next.q);
                }
            }
        }
    }

    #[test]
    fn the_batched_proposer_matches_row_by_row_sampling() {
        let config = DdpgConfig {
            hidden: vec![8],
            ..DdpgConfig::default()
        };
        let shield = shield("up-3");
        let states: Vec<EnvState> = shielded_states(&shield, 2)
            .iter()
            .take(5)
            .map(|s| s.env)
            .collect();
        let norm = ObsNormalizer::new(shield.env());
        let mut a = Ddpg::new(config.clone(), 3, 4).unwrap();
        let mut b = Ddpg::new(config, 3, 4).unwrap();
        let mut batched = Vec::new();
        let mut p = AgentProposer {
            agent: &mut a,
            norm,
            cache: MlpCache::new(),
        };
        p.propose(&states, 3, &mut ChaCha8Rng::seed_from_u64(0), &mut batched);
        let rows: Vec<f64> = states
            .iter()
            .flat_map(|s| b.sample_actions(&norm.observe(s), 3))
            .map(f64::from)
            .collect();
        assert_eq!(batched.len(), 15);
        for (x, y) in batched.iter().zip(&rows) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    /// Execution looks ahead with the deployed policy's deterministic action (SAC: tanh(mean),
    /// not policy samples), one batched forward per level, repeated to the tree's width.
    #[test]
    fn the_deployed_proposer_is_the_deterministic_execution_policy() {
        let shield = shield("up-4");
        let norm = ObsNormalizer::new(shield.env());
        let states: Vec<EnvState> = shielded_states(&shield, 2)
            .iter()
            .take(6)
            .map(|s| s.env)
            .collect();
        let mut sac = small_sac(3);
        let mu = MlpActor::new(3, &[8], 1e-3, &mut ChaCha8Rng::seed_from_u64(4));
        let greedy: Vec<f32> = states
            .iter()
            .map(|s| sac.greedy(&norm.observe(s)))
            .collect();
        let imitated: Vec<f32> = states.iter().map(|s| mu.act(&norm.observe(s))).collect();
        for (policy, expected) in [
            (DeployedPolicy::Actor(&sac), &greedy),
            (DeployedPolicy::MuHat(&mu.net), &imitated),
        ] {
            let mut p = DeployedProposer {
                policy,
                norm,
                cache: MlpCache::new(),
            };
            for width in [1, 3] {
                let mut out = Vec::new();
                p.propose(&states, width, &mut ChaCha8Rng::seed_from_u64(0), &mut out);
                assert_eq!(out.len(), states.len() * width);
                for (i, a) in out.iter().enumerate() {
                    let want = f64::from(expected[i / width]);
                    assert!((a - want).abs() < 1e-5, "row {i}: {a} vs {want}");
                }
            }
            for (s, &want) in states.iter().zip(expected.iter()) {
                assert_eq!(p.act(&norm.observe(s)), want);
            }
        }
        // SAC's samples are not its execution action: the old proposer looked ahead with these.
        let samples = sac.sample_actions(&norm.observe(&states[0]), 3);
        assert!(samples.iter().any(|&a| (a - greedy[0]).abs() > 1e-3));
        let t = execution_search(&SearchConfig::default());
        assert_eq!(t.width(), 1);
        assert_eq!(t.discount(), SearchConfig::default().discount());
        assert_eq!(t.depth(), SearchConfig::default().depth());
    }
}
