//! SAC as `table2` implies: the original soft actor-critic of Haarnoja et al. (2018, "Soft
//! Actor-Critic: Off-Policy Maximum Entropy Deep RL with a Stochastic Actor"), with a state-value
//! network V and its soft-updated target V', two soft Q networks (the minimum of both is used),
//! and a Gaussian policy squashed by tanh. Equation numbers `H(n)` refer to that paper.
//!
//! Policy head: the network outputs `(mean, log_std)` (log_std clamped to [-20, 2], no gradient
//! outside); with `eps ~ N(0, 1)`, `u = mean + std eps`, `a = tanh(u)` and
//! `log pi(a|s) = log N(u; mean, std) - log(1 - tanh(u)^2)` (H(21)), the last term computed as
//! `2 (log 2 - u - softplus(-2u))` to stay finite when |u| is large.
//!
//! Losses (all from the current weights; the Adam steps follow together, as in the original code):
//! - V: `J_V = mean (V(s) - [min_k Q_k(s, a~pi) - alpha log pi(a|s)])^2` (H(5));
//! - Q: `J_Q = mean (Q_k(s, a) - [r + gamma (1 - d) V'(s')])^2` (H(7), H(8));
//! - pi: `J_pi = mean (alpha log pi(f(eps; s)|s) - min_k Q_k(s, f(eps; s)))` with the
//!   reparameterised `f` (H(11), H(12));
//! - alpha (optional automatic tuning, Haarnoja et al. 2018b): `J = -log alpha (log pi + H_target)`.
//!
//! Hyperparameters of `table2`: policy 1e-5, value 1e-3, soft Q 3e-5, gamma 0.99, tau 1e-2.
//!
//! Generic over the network backend ([`Network`]) like DDPG: `Sac` is `Sac<Mlp>` (ndarray),
//! `Sac<TchMlp>` runs the networks on libtorch (cargo feature `tch`) with the same RNG streams.

use ndarray::{Array1, Array2, ArrayView2, Axis};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;

use super::noise::standard_normal;
use super::replay::{Experience, Minibatch, ReplayBuffer};
use super::{
    check_common, check_header, critic_forward, put_header, spec, Agent, UpdateStats, PAPER_HIDDEN,
};
use crate::nn::checkpoint::TensorStore;
use crate::nn::loss::mse;
use crate::nn::{Activation, Adam, AdamConfig, FlushToZero, Mlp, MlpCache, MlpGrads, Network};

pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// The entropy temperature alpha.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Temperature {
    /// A fixed alpha (the default; the paper gives none, 0.2 is the common choice).
    Fixed(f32),
    /// Tuned by gradient descent on `log alpha` towards `target_entropy` (default -1, minus the
    /// action dimension).
    Auto {
        initial: f32,
        lr: f32,
        target_entropy: f32,
    },
}

/// SAC hyperparameters; `Default` is the paper's (`table1`, `table2`).
#[derive(Debug, Clone, PartialEq)]
pub struct SacConfig {
    pub hidden: Vec<usize>,
    pub actor_lr: f32,
    /// Learning rate of the state-value network V.
    pub value_lr: f32,
    /// Learning rate of the two soft Q networks.
    pub q_lr: f32,
    pub gamma: f32,
    /// Soft update factor of V'.
    pub tau: f32,
    pub temperature: Temperature,
    pub batch_size: usize,
    pub replay_capacity: usize,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: PAPER_HIDDEN.to_vec(),
            actor_lr: 1e-5,
            value_lr: 1e-3,
            q_lr: 3e-5,
            gamma: 0.99,
            tau: 1e-2,
            temperature: Temperature::Fixed(0.2),
            batch_size: 256,
            replay_capacity: 100_000,
        }
    }
}

impl SacConfig {
    pub fn check(&self) -> Result<(), String> {
        check_common(
            &self.hidden,
            self.gamma,
            self.tau,
            self.batch_size,
            self.replay_capacity,
            &[
                ("actor_lr", self.actor_lr),
                ("value_lr", self.value_lr),
                ("q_lr", self.q_lr),
            ],
        )?;
        match self.temperature {
            Temperature::Fixed(a) if a.is_finite() && a >= 0.0 => Ok(()),
            Temperature::Auto {
                initial,
                lr,
                target_entropy,
            } if initial > 0.0 && lr > 0.0 && target_entropy.is_finite() => Ok(()),
            t => Err(format!(
                "temperature: {t:?}: alpha must be non-negative (initial and lr positive)"
            )),
        }
    }
}

/// The five networks.
#[derive(Debug, Clone, PartialEq)]
pub struct SacNets<N = Mlp> {
    /// Outputs (mean, log_std) of the pre-squash Gaussian.
    pub policy: N,
    pub q1: N,
    pub q2: N,
    pub v: N,
    pub v_target: N,
}

#[derive(Debug, Clone)]
struct Work<N: Network> {
    batch: Minibatch,
    /// The reparameterisation noise of the policy samples, one per row.
    eps: Array1<f32>,
    policy: N::Cache,
    q1: N::Cache,
    q2: N::Cache,
    q1_pi: N::Cache,
    q2_pi: N::Cache,
    v: N::Cache,
    v_target: N::Cache,
    policy_grads: N::Grads,
    q1_grads: N::Grads,
    q2_grads: N::Grads,
    v_grads: N::Grads,
}

/// A SAC agent on the network backend `N`.
#[derive(Debug, Clone)]
pub struct Sac<N: Network = Mlp> {
    config: SacConfig,
    obs_dim: usize,
    pub nets: SacNets<N>,
    policy_opt: N::Optimizer,
    q1_opt: N::Optimizer,
    q2_opt: N::Optimizer,
    v_opt: N::Optimizer,
    /// The scalar temperature stays on the host.
    log_alpha: f32,
    alpha_opt: Adam,
    replay: ReplayBuffer,
    rng: ChaCha8Rng,
    work: Work<N>,
}

/// SAC's losses and the gradients of its four trained networks in the ndarray layout
/// ([`Sac::gradients_on`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SacGradients {
    pub stats: UpdateStats,
    pub policy: MlpGrads,
    pub q1: MlpGrads,
    pub q2: MlpGrads,
    pub v: MlpGrads,
    /// Gradient of the temperature loss with respect to `log alpha` (0 for a fixed alpha).
    pub d_log_alpha: f32,
}

/// One squashed-Gaussian sample: the action, its log-probability and whether log_std was clamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Squashed {
    pub action: f32,
    pub log_prob: f32,
    pub std: f32,
    pub clamped: bool,
}

/// `a = tanh(mean + std eps)` and `log pi(a|s)` with the tanh correction (H(21)).
pub fn squash(mean: f32, log_std_raw: f32, eps: f32) -> Squashed {
    let log_std = log_std_raw.clamp(LOG_STD_MIN, LOG_STD_MAX);
    let std = log_std.exp();
    let u = mean + std * eps;
    let softplus = |x: f32| x.max(0.0) + (-x.abs()).exp().ln_1p();
    let log_gauss = -0.5 * eps * eps - log_std - 0.5 * (std::f32::consts::TAU).ln();
    let log_det = 2.0 * (std::f32::consts::LN_2 - u - softplus(-2.0 * u));
    Squashed {
        action: u.tanh(),
        log_prob: log_gauss - log_det,
        std,
        clamped: log_std != log_std_raw,
    }
}

/// Gradient of `alpha log pi - Q(a)` with respect to (mean, log_std) for one sample, given
/// `dq_da`: `d log pi / du = 2a`, `du/dmean = 1`, `du/dlog_std = std eps`, `da/du = 1 - a^2`,
/// and `log pi` has the explicit `-log_std` term.
pub fn squash_grad(s: &Squashed, eps: f32, alpha: f32, dq_da: f32) -> (f32, f32) {
    let a = s.action;
    let dl_du = alpha * 2.0 * a - dq_da * (1.0 - a * a);
    let d_mean = dl_du;
    let d_log_std = if s.clamped {
        0.0
    } else {
        dl_du * s.std * eps - alpha
    };
    (d_mean, d_log_std)
}

impl Sac<Mlp> {
    /// A fresh agent on the ndarray backend; all initial weights and every later random draw
    /// come from `seed`.
    pub fn new(config: SacConfig, obs_dim: usize, seed: u64) -> Result<Sac, String> {
        Sac::on_device(config, obs_dim, seed, &())
    }
}

impl<N: Network> Sac<N> {
    /// A fresh agent on backend `N` and `device`, with the weights drawn as ndarray [`Mlp`]s
    /// from the seeded RNG (the same initial agent on every backend).
    pub fn on_device(
        config: SacConfig,
        obs_dim: usize,
        seed: u64,
        device: &N::Device,
    ) -> Result<Sac<N>, String> {
        config.check()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let h = &config.hidden;
        let policy = Mlp::new(spec(obs_dim, h, 2, Activation::Identity), &mut rng);
        let q1 = Mlp::new(spec(obs_dim + 1, h, 1, Activation::Identity), &mut rng);
        let q2 = Mlp::new(spec(obs_dim + 1, h, 1, Activation::Identity), &mut rng);
        let v = Mlp::new(spec(obs_dim, h, 1, Activation::Identity), &mut rng);
        let [policy, q1, q2, v] = [policy, q1, q2, v].map(|m| N::from_mlp(&m, device));
        let (alpha0, alpha_lr) = match config.temperature {
            Temperature::Fixed(a) => (a, 1e-3),
            Temperature::Auto { initial, lr, .. } => (initial, lr),
        };
        let n = config.batch_size;
        let work = Work {
            batch: Minibatch::zeros(n, obs_dim),
            eps: Array1::zeros(n),
            policy: N::Cache::default(),
            q1: N::Cache::default(),
            q2: N::Cache::default(),
            q1_pi: N::Cache::default(),
            q2_pi: N::Cache::default(),
            v: N::Cache::default(),
            v_target: N::Cache::default(),
            policy_grads: policy.zero_grads(),
            q1_grads: q1.zero_grads(),
            q2_grads: q2.zero_grads(),
            v_grads: v.zero_grads(),
        };
        Ok(Sac {
            policy_opt: policy.adam(AdamConfig::with_lr(config.actor_lr)),
            q1_opt: q1.adam(AdamConfig::with_lr(config.q_lr)),
            q2_opt: q2.adam(AdamConfig::with_lr(config.q_lr)),
            v_opt: v.adam(AdamConfig::with_lr(config.value_lr)),
            log_alpha: alpha0.max(f32::MIN_POSITIVE).ln(),
            alpha_opt: Adam::new(AdamConfig::with_lr(alpha_lr), &[1]),
            replay: ReplayBuffer::new(obs_dim, config.replay_capacity),
            nets: SacNets {
                v_target: v.clone(),
                policy,
                q1,
                q2,
                v,
            },
            obs_dim,
            config,
            rng,
            work,
        })
    }

    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// The current temperature.
    pub fn alpha(&self) -> f32 {
        match self.config.temperature {
            Temperature::Fixed(a) => a,
            Temperature::Auto { .. } => self.log_alpha.exp(),
        }
    }

    /// Gradients of J_V, J_Q (both) and J_pi on `work.batch` with noise `work.eps`, all from the
    /// current weights. Returns the stats and the gradient of the temperature loss w.r.t. log alpha.
    fn gradients(&mut self) -> (UpdateStats, f32) {
        let (gamma, alpha) = (self.config.gamma, self.alpha());
        let (nets, w) = (&self.nets, &mut self.work);
        let b = &w.batch;
        let n = b.len();
        let d = self.obs_dim;

        // Policy samples a ~ pi(.|s) by reparameterisation (H(11)), with log pi (H(21)).
        let head = nets.policy.forward(b.obs.view(), &mut w.policy);
        let samples: Vec<Squashed> = (0..n)
            .map(|r| squash(head[[r, 0]], head[[r, 1]], w.eps[r]))
            .collect();
        let a_pi = Array1::from_iter(samples.iter().map(|s| s.action));
        let log_pi = Array1::from_iter(samples.iter().map(|s| s.log_prob));

        // min_k Q_k(s, a_pi), kept with their caches for the policy gradient below.
        let q1_pi = critic_forward(&nets.q1, b.obs.view(), &a_pi, &mut w.q1_pi);
        let q2_pi = critic_forward(&nets.q2, b.obs.view(), &a_pi, &mut w.q2_pi);
        let q_min = ndarray::Zip::from(&q1_pi)
            .and(&q2_pi)
            .map_collect(|&a, &b| a.min(b));

        // H(5): J_V = mean (V(s) - [min Q(s, a_pi) - alpha log pi])^2.
        let v_target_values = &q_min - &(&log_pi * alpha);
        let v = nets.v.forward(b.obs.view(), &mut w.v);
        let (value_loss, d_v) = mse(v, v_target_values.insert_axis(Axis(1)).view());
        nets.v
            .backward(&mut w.v, d_v.view(), Some(&mut w.v_grads), false);

        // H(7)-(8): J_Q = mean (Q_k(s, a) - [r + gamma (1 - d) V'(s')])^2, k = 1, 2.
        let v_next = nets
            .v_target
            .forward(b.next_obs.view(), &mut w.v_target)
            .column(0)
            .to_owned();
        let q_hat = (&b.reward + &((1.0 - &b.done) * &v_next * gamma)).insert_axis(Axis(1));
        let mut critic_loss = 0.0;
        for (net, cache, grads) in [
            (&nets.q1, &mut w.q1, &mut w.q1_grads),
            (&nets.q2, &mut w.q2, &mut w.q2_grads),
        ] {
            let q = critic_forward(net, b.obs.view(), &b.action, cache);
            let (loss, d_q) = mse(q.insert_axis(Axis(1)).view(), q_hat.view());
            net.backward(cache, d_q.view(), Some(grads), false);
            critic_loss += 0.5 * loss;
        }

        // H(12): J_pi = mean (alpha log pi - min Q(s, a_pi)); dQ/da through whichever Q is the
        // minimum for each row, then the tanh-Gaussian head, then the policy network.
        let actor_loss = (&log_pi * alpha - &q_min).mean().unwrap_or(0.0);
        let mut dq_da = Array1::<f32>::zeros(n);
        for (k, (net, cache)) in [(&nets.q1, &mut w.q1_pi), (&nets.q2, &mut w.q2_pi)]
            .into_iter()
            .enumerate()
        {
            let is_min = |r: usize| {
                if k == 0 {
                    q1_pi[r] <= q2_pi[r]
                } else {
                    q1_pi[r] > q2_pi[r]
                }
            };
            let d_out = Array2::from_shape_fn((n, 1), |(r, _)| f32::from(u8::from(is_min(r))));
            net.backward(cache, d_out.view(), None, true);
            dq_da += &N::input_grad(cache).column(d);
        }
        let mut d_head = Array2::<f32>::zeros((n, 2));
        for (r, s) in samples.iter().enumerate() {
            let (dm, ds) = squash_grad(s, w.eps[r], alpha, dq_da[r]);
            d_head[[r, 0]] = dm / n as f32;
            d_head[[r, 1]] = ds / n as f32;
        }
        nets.policy.backward(
            &mut w.policy,
            d_head.view(),
            Some(&mut w.policy_grads),
            false,
        );

        // Temperature: d/dlog_alpha of -log_alpha (log pi + H_target), averaged.
        let d_log_alpha = match self.config.temperature {
            Temperature::Auto { target_entropy, .. } => {
                -(log_pi.mean().unwrap_or(0.0) + target_entropy)
            }
            Temperature::Fixed(_) => 0.0,
        };
        let stats = UpdateStats {
            critic_loss,
            actor_loss,
            value_loss,
            alpha,
        };
        (stats, d_log_alpha)
    }

    /// All SAC gradients on `batch` with reparameterisation noise `eps`, from the current
    /// weights, without a step (the gradient half of [`Agent::update`]; tests compare backends
    /// with it).
    pub fn gradients_on(&mut self, batch: &Minibatch, eps: &Array1<f32>) -> SacGradients {
        self.work.batch.clone_from(batch);
        self.work.eps.clone_from(eps);
        let (stats, d_log_alpha) = self.gradients();
        let (n, w) = (&self.nets, &self.work);
        SacGradients {
            stats,
            d_log_alpha,
            policy: n.policy.grads_to_mlp(&w.policy_grads),
            q1: n.q1.grads_to_mlp(&w.q1_grads),
            q2: n.q2.grads_to_mlp(&w.q2_grads),
            v: n.v.grads_to_mlp(&w.v_grads),
        }
    }

    /// (J_V, J_Q1, J_Q2, J_pi) on a batch with noise `eps`, forward only (tests, diagnostics).
    pub fn losses(&self, b: &Minibatch, eps: &Array1<f32>) -> (f32, f32, f32, f32) {
        let n = b.len() as f32;
        let alpha = self.alpha();
        let mut c = N::Cache::default();
        let head = self.nets.policy.forward(b.obs.view(), &mut c).to_owned();
        let s: Vec<Squashed> = (0..b.len())
            .map(|r| squash(head[[r, 0]], head[[r, 1]], eps[r]))
            .collect();
        let a_pi = Array1::from_iter(s.iter().map(|s| s.action));
        let log_pi = Array1::from_iter(s.iter().map(|s| s.log_prob));
        let q1 = critic_forward(&self.nets.q1, b.obs.view(), &a_pi, &mut c);
        let q2 = critic_forward(&self.nets.q2, b.obs.view(), &a_pi, &mut c);
        let q_min = ndarray::Zip::from(&q1)
            .and(&q2)
            .map_collect(|&a, &b| a.min(b));
        let v = self
            .nets
            .v
            .forward(b.obs.view(), &mut c)
            .column(0)
            .to_owned();
        let j_v = (&v - &(&q_min - &(&log_pi * alpha))).mapv(|x| x * x).sum() / n;
        let v_next = self
            .nets
            .v_target
            .forward(b.next_obs.view(), &mut c)
            .column(0)
            .to_owned();
        let q_hat = &b.reward + &((1.0 - &b.done) * &v_next * self.config.gamma);
        let j_q = |net: &N, c: &mut N::Cache| {
            (&critic_forward(net, b.obs.view(), &b.action, c) - &q_hat)
                .mapv(|x| x * x)
                .sum()
                / n
        };
        let (j_q1, j_q2) = (j_q(&self.nets.q1, &mut c), j_q(&self.nets.q2, &mut c));
        let j_pi = (&log_pi * alpha - &q_min).sum() / n;
        (j_v, j_q1, j_q2, j_pi)
    }

    fn draw_eps(&mut self) {
        for e in self.work.eps.iter_mut() {
            *e = standard_normal(&mut self.rng);
        }
    }

    fn head(&self, obs: &[f32]) -> (f32, f32) {
        let out = self.nets.policy.forward_one(obs);
        (out[0], out[1])
    }
}

impl<N: Network> Agent for Sac<N> {
    fn actor_lr(&self) -> f32 {
        self.config.actor_lr
    }

    fn algorithm(&self) -> &'static str {
        "sac"
    }

    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    fn reset_episode(&mut self) {}

    fn explore(&mut self, obs: &[f32]) -> f32 {
        let (mean, log_std) = self.head(obs);
        squash(mean, log_std, standard_normal(&mut self.rng)).action
    }

    fn greedy(&self, obs: &[f32]) -> f32 {
        self.head(obs).0.tanh()
    }

    fn q_value(&self, obs: &[f32], action: f32) -> f32 {
        let mut x = obs.to_vec();
        x.push(action);
        let q1 = self.nets.q1.forward_one(&x)[0];
        q1.min(self.nets.q2.forward_one(&x)[0])
    }

    fn gamma(&self) -> f32 {
        self.config.gamma
    }

    fn greedy_batch(&self, obs: ArrayView2<f32>, cache: &mut MlpCache) -> Array1<f32> {
        N::with_agent_cache(cache, |c| {
            self.nets.policy.forward(obs, c).column(0).mapv(f32::tanh)
        })
    }

    fn sample_actions(&mut self, obs: &[f32], w: usize) -> Vec<f32> {
        let (mean, log_std) = self.head(obs);
        (0..w)
            .map(|_| squash(mean, log_std, standard_normal(&mut self.rng)).action)
            .collect()
    }

    fn sample_actions_batch(
        &mut self,
        obs: ArrayView2<f32>,
        w: usize,
        cache: &mut MlpCache,
    ) -> Vec<f32> {
        let head = N::with_agent_cache(cache, |c| self.nets.policy.forward(obs, c).to_owned());
        let mut out = Vec::with_capacity(head.nrows() * w);
        for row in head.rows() {
            let (mean, log_std) = (row[0], row[1]);
            out.extend(
                (0..w).map(|_| squash(mean, log_std, standard_normal(&mut self.rng)).action),
            );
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
        self.draw_eps();
        let (stats, d_log_alpha) = self.gradients();
        let (n, w) = (&mut self.nets, &self.work);
        n.v.adam_step(&mut self.v_opt, &w.v_grads);
        n.q1.adam_step(&mut self.q1_opt, &w.q1_grads);
        n.q2.adam_step(&mut self.q2_opt, &w.q2_grads);
        n.policy.adam_step(&mut self.policy_opt, &w.policy_grads);
        if let Temperature::Auto { .. } = self.config.temperature {
            let mut p = [self.log_alpha];
            self.alpha_opt.step(
                std::iter::once(&mut p[..]),
                std::iter::once(&[d_log_alpha][..]),
            );
            self.log_alpha = p[0];
        }
        // V' <- tau V + (1 - tau) V'.
        n.v_target.soft_update(&n.v, self.config.tau);
        stats
    }

    fn checkpoint(&self) -> TensorStore {
        let mut s = TensorStore::new();
        let n = &self.nets;
        for (name, net) in [
            ("policy", &n.policy),
            ("q1", &n.q1),
            ("q2", &n.q2),
            ("v", &n.v),
            ("v_target", &n.v_target),
        ] {
            s.put_mlp(name, &net.to_mlp());
        }
        for (name, opt) in [
            ("policy", &self.policy_opt),
            ("q1", &self.q1_opt),
            ("q2", &self.q2_opt),
            ("v", &self.v_opt),
        ] {
            s.put_adam(name, &N::adam_to_cpu(opt));
        }
        s.put_adam("log_alpha", &self.alpha_opt);
        s.put("log_alpha".into(), vec![1], &[self.log_alpha]);
        put_header(&mut s, "sac", self.obs_dim, &self.config);
        s
    }

    fn restore(&mut self, s: &TensorStore) -> Result<(), String> {
        check_header(s, "sac", self.obs_dim)?;
        // Load everything into ndarray copies first, so a bad file changes nothing.
        let n = &self.nets;
        let mut nets =
            [&n.policy, &n.q1, &n.q2, &n.v, &n.v_target].map(|m| m.to_mlp().into_owned());
        let mut opts = [&self.policy_opt, &self.q1_opt, &self.q2_opt, &self.v_opt]
            .map(|o| N::adam_to_cpu(o).into_owned());
        for (name, net) in ["policy", "q1", "q2", "v", "v_target"]
            .iter()
            .zip(&mut nets)
        {
            s.load_mlp(name, net)?;
        }
        for (name, opt) in ["policy", "q1", "q2", "v"].iter().zip(&mut opts) {
            s.load_adam(name, opt)?;
        }
        let mut alpha_opt = self.alpha_opt.clone();
        s.load_adam("log_alpha", &mut alpha_opt)?;
        let log_alpha = s.get("log_alpha", &[1])?[0];
        let n = &mut self.nets;
        for (net, loaded) in [
            &mut n.policy,
            &mut n.q1,
            &mut n.q2,
            &mut n.v,
            &mut n.v_target,
        ]
        .into_iter()
        .zip(&nets)
        {
            net.load_mlp(loaded);
        }
        for (opt, loaded) in [
            &mut self.policy_opt,
            &mut self.q1_opt,
            &mut self.q2_opt,
            &mut self.v_opt,
        ]
        .into_iter()
        .zip(&opts)
        {
            N::adam_load(opt, loaded);
        }
        (self.alpha_opt, self.log_alpha) = (alpha_opt, log_alpha);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::mlp::uniform01;

    fn small() -> SacConfig {
        SacConfig {
            hidden: vec![16, 16],
            batch_size: 8,
            temperature: Temperature::Fixed(0.3),
            ..SacConfig::default()
        }
    }

    fn random_batch(n: usize, d: usize, seed: u64) -> (Minibatch, Array1<f32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut b = Minibatch::zeros(n, d);
        b.obs.mapv_inplace(|_| 2.0 * uniform01(&mut rng) - 1.0);
        b.next_obs.mapv_inplace(|_| 2.0 * uniform01(&mut rng) - 1.0);
        b.action.mapv_inplace(|_| 2.0 * uniform01(&mut rng) - 1.0);
        b.reward.mapv_inplace(|_| 2.0 * uniform01(&mut rng) - 1.0);
        b.done[1] = 1.0;
        let eps = Array1::from_shape_fn(n, |_| standard_normal(&mut rng));
        (b, eps)
    }

    #[test]
    fn log_prob_matches_the_change_of_variables_formula() {
        for (m, ls, e) in [
            (0.3_f32, -0.5_f32, 0.7_f32),
            (-2.0, 0.5, 1.5),
            (1.0, -1.0, -0.8),
        ] {
            let s = squash(m, ls, e);
            let std = ls.exp();
            let u = m + std * e;
            let gauss = -0.5 * e * e - ls - 0.5 * std::f32::consts::TAU.ln();
            let naive = gauss - (1.0 - u.tanh().powi(2) + 1e-12).ln();
            assert!(
                (s.log_prob - naive).abs() < 2e-3 * naive.abs().max(1.0),
                "{s:?} vs {naive}"
            );
        }
        // Stays finite where the naive form would take log(0).
        assert!(squash(30.0, 0.0, 0.0).log_prob.is_finite());
    }

    #[test]
    fn squash_gradient_matches_finite_differences() {
        let q = |a: f32| 3.0 * a - a * a;
        let dq = |a: f32| 3.0 - 2.0 * a;
        let alpha = 0.4;
        let loss = |m: f32, ls: f32, e: f32| {
            let s = squash(m, ls, e);
            alpha * s.log_prob - q(s.action)
        };
        for (m, ls, e) in [
            (0.3_f32, -0.5_f32, 0.7_f32),
            (-1.0, 0.2, -1.1),
            (0.1, -1.5, 0.3),
        ] {
            let s = squash(m, ls, e);
            let (dm, ds) = squash_grad(&s, e, alpha, dq(s.action));
            let h = 1e-3;
            let fd_m = (loss(m + h, ls, e) - loss(m - h, ls, e)) / (2.0 * h);
            let fd_s = (loss(m, ls + h, e) - loss(m, ls - h, e)) / (2.0 * h);
            assert!((fd_m - dm).abs() < 1e-2, "mean: fd {fd_m} analytic {dm}");
            assert!((fd_s - ds).abs() < 1e-2, "log_std: fd {fd_s} analytic {ds}");
        }
    }

    /// The analytic gradients of J_V, J_Q1, J_Q2 and J_pi (through the Q networks, the tanh head
    /// and the policy) against central differences of [`Sac::losses`].
    #[test]
    fn all_sac_gradients_match_finite_differences() {
        let mut agent = Sac::new(small(), 3, 1).unwrap();
        let (batch, eps) = random_batch(8, 3, 2);
        agent.work.batch = batch.clone();
        agent.work.eps = eps.clone();
        agent.gradients();
        let h = 1e-2_f32;
        let tol = |a: f32, b: f32| (a - b).abs() <= 3e-3 + 3e-2 * a.abs().max(b.abs());
        type Pick = fn(&mut SacNets) -> &mut Mlp;
        let cases: [(&str, Pick, usize); 4] = [
            ("v", |n| &mut n.v, 0),
            ("q1", |n| &mut n.q1, 1),
            ("q2", |n| &mut n.q2, 2),
            ("policy", |n| &mut n.policy, 3),
        ];
        for (name, pick, which_loss) in cases {
            let grads = match name {
                "v" => &agent.work.v_grads,
                "q1" => &agent.work.q1_grads,
                "q2" => &agent.work.q2_grads,
                _ => &agent.work.policy_grads,
            };
            for (layer, k) in [(0usize, 1usize), (1, 7), (2, 0)] {
                let mut p = agent.clone();
                let orig = pick(&mut p.nets).layers[layer].w.as_slice().unwrap()[k];
                let mut eval = |x: f32| {
                    pick(&mut p.nets).layers[layer].w.as_slice_mut().unwrap()[k] = x;
                    let l = p.losses(&batch, &eps);
                    [l.0, l.1, l.2, l.3][which_loss]
                };
                let fd = (eval(orig + h) - eval(orig - h)) / (2.0 * h);
                let an = grads.layers[layer].w.as_slice().unwrap()[k];
                assert!(
                    tol(fd, an),
                    "{name} layer {layer} w[{k}]: fd {fd} analytic {an}"
                );
            }
        }
    }

    #[test]
    fn same_seed_bit_identical_and_checkpoint_round_trip() {
        let run = |seed| {
            let mut a = Sac::new(
                SacConfig {
                    temperature: Temperature::Auto {
                        initial: 0.5,
                        lr: 1e-2,
                        target_entropy: -1.0,
                    },
                    ..small()
                },
                3,
                seed,
            )
            .unwrap();
            let (b, _) = random_batch(30, 3, 9);
            for r in 0..30 {
                a.remember(&b.experience(r));
            }
            for _ in 0..15 {
                a.update();
            }
            a
        };
        let (a, b) = (run(4), run(4));
        assert_eq!(a.nets, b.nets);
        assert_eq!(a.log_alpha, b.log_alpha);
        assert_ne!(a.log_alpha, 0.5f32.ln(), "alpha was tuned");
        assert_ne!(a.nets, run(5).nets);
        let bytes = a.checkpoint().to_bytes().unwrap();
        let mut fresh = Sac::new(a.config.clone(), 3, 77).unwrap();
        fresh
            .restore(&TensorStore::from_bytes(&bytes).unwrap())
            .unwrap();
        assert_eq!(fresh.nets, a.nets);
        assert_eq!(fresh.log_alpha, a.log_alpha);
        assert_eq!(fresh.v_opt, a.v_opt);
        assert_eq!(fresh.alpha_opt, a.alpha_opt);
    }
}
