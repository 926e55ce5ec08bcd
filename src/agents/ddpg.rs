//! DDPG (Lillicrap et al. 2016) as section III.C uses it: a deterministic actor `mu(s)` (tanh
//! output), a critic `Q(s, a)`, target copies of both with soft updates, exploration noise
//! (`eq:OUnoise`, `eq:Ganoise`), hyperparameters of `table2`. The update is [`Ddpg::gradients`]
//! (`eq:qtarget`, `eq:ytarget` and the deterministic policy gradient) followed by the Adam steps
//! and soft updates in [`Agent::update`].
//!
//! Generic over the network backend ([`Network`]): `Ddpg` (the default, `Ddpg<Mlp>`) runs on
//! ndarray, `Ddpg<TchMlp>` on libtorch (cargo feature `tch`); both draw their initial weights
//! and every random number from the same seeded RNG, so one seed gives the same agent on both.

use ndarray::{Array1, Array2, ArrayView2, Axis};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

use super::noise::{Noise, NoiseConfig};
use super::replay::{Experience, Minibatch, ReplayBuffer};
use super::{
    check_common, check_header, critic_forward, critic_input, put_header, spec, Agent, UpdateStats,
    PAPER_HIDDEN,
};
use crate::nn::checkpoint::TensorStore;
use crate::nn::loss::mse;
use crate::nn::{Activation, AdamConfig, FlushToZero, Mlp, MlpCache, MlpGrads, Network};

/// DDPG hyperparameters; `Default` is the paper's (`table1`, `table2`).
#[derive(Debug, Clone, PartialEq)]
pub struct DdpgConfig {
    /// Hidden layer widths of actor and critic.
    pub hidden: Vec<usize>,
    pub actor_lr: f32,
    pub critic_lr: f32,
    /// Discount factor gamma.
    pub gamma: f32,
    /// Soft update factor tau.
    pub tau: f32,
    /// Minibatch |B|.
    pub batch_size: usize,
    /// FIFO replay capacity (transitions); the paper gives none, 100 000 holds 500 episodes of
    /// the longest section.
    pub replay_capacity: usize,
    pub noise: NoiseConfig,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        DdpgConfig {
            hidden: PAPER_HIDDEN.to_vec(),
            actor_lr: 1e-5,
            critic_lr: 1e-3,
            gamma: 0.99,
            tau: 1e-2,
            batch_size: 256,
            replay_capacity: 100_000,
            noise: NoiseConfig::default(),
        }
    }
}

impl DdpgConfig {
    pub fn check(&self) -> Result<(), String> {
        check_common(
            &self.hidden,
            self.gamma,
            self.tau,
            self.batch_size,
            self.replay_capacity,
            &[("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)],
        )?;
        self.noise.check().map_err(|e| format!("noise: {e}"))
    }
}

/// The four networks.
#[derive(Debug, Clone, PartialEq)]
pub struct DdpgNets<N = Mlp> {
    pub actor: N,
    pub actor_target: N,
    pub critic: N,
    pub critic_target: N,
}

/// Buffers reused by every update (no allocation once warm).
#[derive(Debug, Clone)]
struct Work<N: Network> {
    batch: Minibatch,
    actor: N::Cache,
    actor_target: N::Cache,
    critic: N::Cache,
    critic_target: N::Cache,
    critic_at_mu: N::Cache,
    actor_grads: N::Grads,
    critic_grads: N::Grads,
}

/// A DDPG agent on the network backend `N`.
#[derive(Debug, Clone)]
pub struct Ddpg<N: Network = Mlp> {
    config: DdpgConfig,
    obs_dim: usize,
    pub nets: DdpgNets<N>,
    actor_opt: N::Optimizer,
    critic_opt: N::Optimizer,
    replay: ReplayBuffer,
    noise: Noise,
    rng: ChaCha8Rng,
    work: Work<N>,
}

/// Both DDPG losses on a minibatch and their gradients in the ndarray layout
/// ([`Ddpg::gradients_on`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DdpgGradients {
    pub critic_loss: f32,
    pub actor_loss: f32,
    pub critic: MlpGrads,
    pub actor: MlpGrads,
}

impl Ddpg<Mlp> {
    /// A fresh agent on the ndarray backend; all initial weights and every later random draw
    /// come from `seed`.
    pub fn new(config: DdpgConfig, obs_dim: usize, seed: u64) -> Result<Ddpg, String> {
        Ddpg::on_device(config, obs_dim, seed, &())
    }
}

impl<N: Network> Ddpg<N> {
    /// A fresh agent on backend `N` and `device`. The weights are drawn as ndarray [`Mlp`]s from
    /// the seeded RNG and copied to the backend, so the same seed gives the same initial agent
    /// on every backend.
    pub fn on_device(
        config: DdpgConfig,
        obs_dim: usize,
        seed: u64,
        device: &N::Device,
    ) -> Result<Ddpg<N>, String> {
        config.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let actor = Mlp::new(spec(obs_dim, &config.hidden, 1, Activation::Tanh), &mut rng);
        let critic = Mlp::new(
            spec(obs_dim + 1, &config.hidden, 1, Activation::Identity),
            &mut rng,
        );
        let (actor, critic) = (N::from_mlp(&actor, device), N::from_mlp(&critic, device));
        let work = Work {
            batch: Minibatch::zeros(config.batch_size, obs_dim),
            actor: N::Cache::default(),
            actor_target: N::Cache::default(),
            critic: N::Cache::default(),
            critic_target: N::Cache::default(),
            critic_at_mu: N::Cache::default(),
            actor_grads: actor.zero_grads(),
            critic_grads: critic.zero_grads(),
        };
        Ok(Ddpg {
            actor_opt: actor.adam(AdamConfig::with_lr(config.actor_lr)),
            critic_opt: critic.adam(AdamConfig::with_lr(config.critic_lr)),
            replay: ReplayBuffer::new(obs_dim, config.replay_capacity),
            noise: Noise::new(config.noise),
            nets: DdpgNets {
                actor_target: actor.clone(),
                critic_target: critic.clone(),
                actor,
                critic,
            },
            obs_dim,
            config,
            rng,
            work,
        })
    }

    pub fn config(&self) -> &DdpgConfig {
        &self.config
    }

    /// Gradients of both losses on `self.work.batch`, all from the current weights:
    /// the critic's into `work.critic_grads`, the actor's into `work.actor_grads`.
    /// Returns (critic loss, actor loss).
    fn gradients(&mut self) -> (f32, f32) {
        let (nets, w, gamma) = (&self.nets, &mut self.work, self.config.gamma);
        let b = &w.batch;
        let n = b.len();

        // `eq:ytarget`: y = r + gamma (1 - d) Q'(s', mu'(s')), from the target networks.
        let a_next = nets
            .actor_target
            .forward(b.next_obs.view(), &mut w.actor_target)
            .column(0)
            .to_owned();
        let q_next = nets
            .critic_target
            .forward_filled(
                n,
                |input| critic_input(input, b.next_obs.view(), a_next.view()),
                &mut w.critic_target,
            )
            .column(0)
            .to_owned();
        let y = &b.reward + &((1.0 - &b.done) * &q_next * gamma);

        // `eq:qtarget`: critic loss mean (Q(s, a) - y)^2 over the minibatch.
        let q = nets.critic.forward_filled(
            n,
            |input| critic_input(input, b.obs.view(), b.action.view()),
            &mut w.critic,
        );
        let (critic_loss, d_q) = mse(q, y.insert_axis(Axis(1)).view());
        nets.critic
            .backward(&mut w.critic, d_q.view(), Some(&mut w.critic_grads), false);

        // Deterministic policy gradient: minimise -mean Q(s, mu(s)); dQ/da from the critic's
        // input gradient, then back through the actor.
        let mu = nets
            .actor
            .forward(b.obs.view(), &mut w.actor)
            .column(0)
            .to_owned();
        let q_mu = nets.critic.forward_filled(
            n,
            |input| critic_input(input, b.obs.view(), mu.view()),
            &mut w.critic_at_mu,
        );
        let actor_loss = -q_mu.mean().unwrap_or(0.0);
        let d_out = Array2::from_elem((n, 1), -1.0 / n as f32);
        nets.critic
            .backward(&mut w.critic_at_mu, d_out.view(), None, true);
        let d_mu = N::input_grad(&w.critic_at_mu)
            .slice(ndarray::s![.., self.obs_dim..])
            .to_owned();
        nets.actor
            .backward(&mut w.actor, d_mu.view(), Some(&mut w.actor_grads), false);
        (critic_loss, actor_loss)
    }

    /// Both losses and their gradients on `batch` from the current weights, without a step (the
    /// gradient half of [`Agent::update`]; tests compare backends with it).
    pub fn gradients_on(&mut self, batch: &Minibatch) -> DdpgGradients {
        self.work.batch.clone_from(batch);
        let (critic_loss, actor_loss) = self.gradients();
        DdpgGradients {
            critic_loss,
            actor_loss,
            critic: self.nets.critic.grads_to_mlp(&self.work.critic_grads),
            actor: self.nets.actor.grads_to_mlp(&self.work.actor_grads),
        }
    }

    /// Both losses on a batch from the current weights (forward only; tests and diagnostics).
    pub fn losses(&self, b: &Minibatch) -> (f32, f32) {
        let n = b.len();
        let (mut ca, mut cb) = (N::Cache::default(), N::Cache::default());
        let a_next = self
            .nets
            .actor_target
            .forward(b.next_obs.view(), &mut ca)
            .column(0)
            .to_owned();
        let q_next = critic_forward(
            &self.nets.critic_target,
            b.next_obs.view(),
            &a_next,
            &mut cb,
        );
        let y = &b.reward + &((1.0 - &b.done) * &q_next * self.config.gamma);
        let q = critic_forward(&self.nets.critic, b.obs.view(), &b.action, &mut cb);
        let critic_loss = (&q - &y).mapv(|d| d * d).sum() / n as f32;
        let mu = self
            .nets
            .actor
            .forward(b.obs.view(), &mut ca)
            .column(0)
            .to_owned();
        let q_mu = critic_forward(&self.nets.critic, b.obs.view(), &mu, &mut cb);
        (critic_loss, -q_mu.mean().unwrap_or(0.0))
    }
}

impl<N: Network> Agent for Ddpg<N> {
    fn actor_lr(&self) -> f32 {
        self.config.actor_lr
    }

    fn algorithm(&self) -> &'static str {
        "ddpg"
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn reset_episode(&mut self) {
        self.noise.reset();
    }

    fn explore(&mut self, obs: &[f32]) -> f32 {
        // `eq:OUnoise`, `eq:Ganoise`: mu(s) plus noise, clipped to the action set.
        let mu = self.greedy(obs);
        (mu + self.noise.sample(&mut self.rng)).clamp(-1.0, 1.0)
    }

    fn greedy(&self, obs: &[f32]) -> f32 {
        self.nets.actor.forward_one(obs)[0]
    }

    fn q_value(&self, obs: &[f32], action: f32) -> f32 {
        let mut x = obs.to_vec();
        x.push(action);
        self.nets.critic.forward_one(&x)[0]
    }

    fn gamma(&self) -> f32 {
        self.config.gamma
    }

    fn greedy_batch(&self, obs: ArrayView2<f32>, cache: &mut MlpCache) -> Array1<f32> {
        N::with_agent_cache(cache, |c| {
            self.nets.actor.forward(obs, c).column(0).to_owned()
        })
    }

    fn sample_actions(&mut self, obs: &[f32], w: usize) -> Vec<f32> {
        let mu = self.greedy(obs);
        (0..w)
            .map(|_| (mu + self.noise.peek(&mut self.rng)).clamp(-1.0, 1.0))
            .collect()
    }

    fn sample_actions_batch(
        &mut self,
        obs: ArrayView2<f32>,
        w: usize,
        cache: &mut MlpCache,
    ) -> Vec<f32> {
        let mu = N::with_agent_cache(cache, |c| {
            self.nets.actor.forward(obs, c).column(0).to_owned()
        });
        let mut out = Vec::with_capacity(mu.len() * w);
        for m in mu {
            out.extend((0..w).map(|_| (m + self.noise.peek(&mut self.rng)).clamp(-1.0, 1.0)));
        }
        out
    }

    fn remember(&mut self, e: &Experience) {
        self.replay.push(e);
    }

    fn replay_len(&self) -> usize {
        self.replay.len()
    }

    fn update(&mut self) -> UpdateStats {
        let _ftz = FlushToZero::new();
        self.replay.sample_into(&mut self.rng, &mut self.work.batch);
        let (critic_loss, actor_loss) = self.gradients();
        let (nets, w, tau) = (&mut self.nets, &self.work, self.config.tau);
        nets.critic.adam_step(&mut self.critic_opt, &w.critic_grads);
        nets.actor.adam_step(&mut self.actor_opt, &w.actor_grads);
        // theta' <- tau theta + (1 - tau) theta' for both targets.
        nets.critic_target.soft_update(&nets.critic, tau);
        nets.actor_target.soft_update(&nets.actor, tau);
        UpdateStats {
            critic_loss,
            actor_loss,
            ..UpdateStats::default()
        }
    }

    fn checkpoint(&self) -> TensorStore {
        let mut s = TensorStore::new();
        let n = &self.nets;
        s.put_mlp("actor", &n.actor.to_mlp());
        s.put_mlp("actor_target", &n.actor_target.to_mlp());
        s.put_mlp("critic", &n.critic.to_mlp());
        s.put_mlp("critic_target", &n.critic_target.to_mlp());
        s.put_adam("actor", &N::adam_to_cpu(&self.actor_opt));
        s.put_adam("critic", &N::adam_to_cpu(&self.critic_opt));
        put_header(&mut s, "ddpg", self.obs_dim, &self.config);
        s
    }

    fn restore(&mut self, s: &TensorStore) -> Result<(), String> {
        check_header(s, "ddpg", self.obs_dim)?;
        // Load everything into ndarray copies first, so a bad file changes nothing.
        let n = &self.nets;
        let mut nets = DdpgNets {
            actor: n.actor.to_mlp().into_owned(),
            actor_target: n.actor_target.to_mlp().into_owned(),
            critic: n.critic.to_mlp().into_owned(),
            critic_target: n.critic_target.to_mlp().into_owned(),
        };
        let mut a = N::adam_to_cpu(&self.actor_opt).into_owned();
        let mut c = N::adam_to_cpu(&self.critic_opt).into_owned();
        s.load_mlp("actor", &mut nets.actor)?;
        s.load_mlp("actor_target", &mut nets.actor_target)?;
        s.load_mlp("critic", &mut nets.critic)?;
        s.load_mlp("critic_target", &mut nets.critic_target)?;
        s.load_adam("actor", &mut a)?;
        s.load_adam("critic", &mut c)?;
        self.nets.actor.load_mlp(&nets.actor);
        self.nets.actor_target.load_mlp(&nets.actor_target);
        self.nets.critic.load_mlp(&nets.critic);
        self.nets.critic_target.load_mlp(&nets.critic_target);
        N::adam_load(&mut self.actor_opt, &a);
        N::adam_load(&mut self.critic_opt, &c);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::mlp::uniform01;

    pub(crate) fn small() -> DdpgConfig {
        DdpgConfig {
            hidden: vec![16, 16],
            batch_size: 8,
            ..DdpgConfig::default()
        }
    }

    fn random_batch(n: usize, d: usize, seed: u64) -> Minibatch {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut u = || 2.0 * uniform01(&mut rng) - 1.0;
        let mut b = Minibatch::zeros(n, d);
        b.obs.mapv_inplace(|_| u());
        b.next_obs.mapv_inplace(|_| u());
        b.action.mapv_inplace(|_| u());
        b.reward.mapv_inplace(|_| u());
        b.done[0] = 1.0;
        b
    }

    /// Both analytic gradients against central differences of [`Ddpg::losses`].
    #[test]
    fn critic_and_actor_gradients_match_finite_differences() {
        let mut agent = Ddpg::new(small(), 3, 1).unwrap();
        let batch = random_batch(8, 3, 2);
        agent.work.batch = batch.clone();
        agent.gradients();
        let h = 1e-2_f32;
        let tol = |a: f32, b: f32| (a - b).abs() <= 2e-3 + 3e-2 * a.abs().max(b.abs());
        for (which, idx) in [(0usize, 0usize), (1, 3), (2, 17)] {
            for critic in [true, false] {
                let mut p = agent.clone();
                let net = if critic {
                    &mut p.nets.critic
                } else {
                    &mut p.nets.actor
                };
                let t = &mut net.layers[which].w.as_slice_mut().unwrap()[idx % 16];
                let orig = *t;
                *t = orig + h;
                let up = p.losses(&batch);
                let net = if critic {
                    &mut p.nets.critic
                } else {
                    &mut p.nets.actor
                };
                net.layers[which].w.as_slice_mut().unwrap()[idx % 16] = orig - h;
                let down = p.losses(&batch);
                let (fd, an) = if critic {
                    (
                        (up.0 - down.0) / (2.0 * h),
                        agent.work.critic_grads.layers[which].w.as_slice().unwrap()[idx % 16],
                    )
                } else {
                    (
                        (up.1 - down.1) / (2.0 * h),
                        agent.work.actor_grads.layers[which].w.as_slice().unwrap()[idx % 16],
                    )
                };
                assert!(
                    tol(fd, an),
                    "critic {critic} layer {which}: fd {fd} analytic {an}"
                );
            }
        }
    }

    #[test]
    fn same_seed_gives_bit_identical_weights() {
        let run = |seed| {
            let mut a = Ddpg::new(small(), 3, seed).unwrap();
            let b = random_batch(40, 3, 9);
            for r in 0..40 {
                a.remember(&b.experience(r));
            }
            for _ in 0..20 {
                a.update();
            }
            a.nets
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn checkpoint_round_trips_through_its_bytes() {
        let mut a = Ddpg::new(small(), 3, 1).unwrap();
        let b = random_batch(8, 3, 4);
        for r in 0..8 {
            a.remember(&b.experience(r));
        }
        a.update();
        let bytes = a.checkpoint().to_bytes().unwrap();
        let mut fresh = Ddpg::new(small(), 3, 99).unwrap();
        fresh
            .restore(&TensorStore::from_bytes(&bytes).unwrap())
            .unwrap();
        assert_eq!(fresh.nets, a.nets);
        assert_eq!(fresh.actor_opt, a.actor_opt);
        assert_eq!(fresh.critic_opt, a.critic_opt);
    }

    #[test]
    fn bad_hyperparameters_are_rejected_by_key() {
        for (c, key) in [
            (
                DdpgConfig {
                    gamma: 1.5,
                    ..small()
                },
                "gamma",
            ),
            (
                DdpgConfig {
                    tau: 0.0,
                    ..small()
                },
                "tau",
            ),
            (
                DdpgConfig {
                    actor_lr: -1.0,
                    ..small()
                },
                "actor_lr",
            ),
            (
                DdpgConfig {
                    hidden: vec![0],
                    ..small()
                },
                "hidden",
            ),
        ] {
            let e = Ddpg::new(c, 3, 0).unwrap_err();
            assert!(e.starts_with(key), "{e}");
        }
    }
}
