//! Finite-difference gradient checks on the paper's network sizes (four hidden layers of 256,
//! `agents::PAPER_HIDDEN`), for every loss the agents train with: DDPG's critic (`eq:qtarget`, `eq:ytarget`) and
//! actor (the deterministic policy gradient), SAC's V, both Q, the policy, and the learned
//! temperature's `log alpha`.
//!
//! The networks are f32, so central differences of the agents' own f32 losses would drown in
//! rounding (a 1e-3 step on a loss of ~1 in f32 leaves ~1e-4 relative error, and a larger step
//! crosses ReLU kinks). Instead this file evaluates each loss in f64 from a copy of the weights,
//! written here from the documented equations (not the crate's code), and differentiates that
//! with a step of 1e-6: truncation error O(h^2) ~ 1e-12, rounding ~ 1e-16 / 1e-6 = 1e-10, and a
//! ReLU kink within 1e-6 of a perturbed pre-activation is rare. The crate's analytic gradients
//! (f32 forward and backward) are compared with a relative tolerance of 1e-3 plus an absolute
//! 1e-4 of the largest gradient entry in the same tensor: f32's unit roundoff is 6e-8, and a
//! backward pass through five layers of 256-long dot products accumulates at most ~5 x 256 of
//! them relative to the tensor's scale.
//! Entries: per layer, 3 random weights and 2 random biases (every bias of a 1- or 2-wide head),
//! 24 per network; at least two thirds must have a non-zero gradient (a unit whose ReLU is off
//! for the whole batch of 16 has none, and its finite difference is 0 too).

use ndarray::Array1;
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use ssa_drl::agents::noise::standard_normal;
use ssa_drl::agents::sac::{LOG_STD_MAX, LOG_STD_MIN};
use ssa_drl::agents::{Ddpg, DdpgConfig, Minibatch, Sac, SacConfig, Temperature};
use ssa_drl::nn::{Activation, Mlp, MlpGrads};

const OBS: usize = 3;
const BATCH: usize = 16;
const H: f64 = 1e-6;
const GAMMA: f64 = 0.99;

/// A network's weights in f64: per layer `w` (inputs x outputs, row-major) and `b`.
#[derive(Clone)]
struct Net64 {
    layers: Vec<(usize, usize, Vec<f64>, Vec<f64>)>,
    tanh_head: bool,
}

impl Net64 {
    fn of(m: &Mlp) -> Net64 {
        assert_eq!(m.spec().hidden, vec![256; 4], "the paper's sizes");
        Net64 {
            layers: m
                .layers
                .iter()
                .map(|d| {
                    let (i, o) = d.w.dim();
                    let w = d.w.iter().map(|&x| f64::from(x)).collect();
                    let b = d.b.iter().map(|&x| f64::from(x)).collect();
                    (i, o, w, b)
                })
                .collect(),
            tanh_head: m.spec().output_activation == Activation::Tanh,
        }
    }

    /// One sample: ReLU after every hidden layer, the head's activation after the last.
    fn forward(&self, x: &[f64]) -> Vec<f64> {
        let mut a = x.to_vec();
        let last = self.layers.len() - 1;
        for (l, (i, o, w, b)) in self.layers.iter().enumerate() {
            assert_eq!(a.len(), *i);
            let mut z = b.clone();
            for (r, &x) in a.iter().enumerate() {
                let row = &w[r * o..(r + 1) * o];
                for (zj, &wj) in z.iter_mut().zip(row) {
                    *zj += x * wj;
                }
            }
            if l < last {
                z.iter_mut().for_each(|v| *v = v.max(0.0));
            } else if self.tanh_head {
                z.iter_mut().for_each(|v| *v = v.tanh());
            }
            a = z;
        }
        a
    }

    fn param(&mut self, layer: usize, bias: bool, k: usize) -> &mut f64 {
        let (_, _, w, b) = &mut self.layers[layer];
        if bias {
            &mut b[k]
        } else {
            &mut w[k]
        }
    }
}

/// The batch in f64.
struct Batch64 {
    obs: Vec<Vec<f64>>,
    action: Vec<f64>,
    reward: Vec<f64>,
    next_obs: Vec<Vec<f64>>,
    done: Vec<f64>,
}

fn random_batch(seed: u64) -> (Minibatch, Batch64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = || (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0;
    let mut b = Minibatch::zeros(BATCH, OBS);
    b.obs.mapv_inplace(|_| u());
    b.next_obs.mapv_inplace(|_| u());
    b.action.mapv_inplace(|_| u());
    b.reward.mapv_inplace(|_| u());
    b.done[3] = 1.0;
    b.done[11] = 1.0;
    let rows = |a: &ndarray::Array2<f32>| -> Vec<Vec<f64>> {
        a.rows()
            .into_iter()
            .map(|r| r.iter().map(|&x| f64::from(x)).collect())
            .collect()
    };
    let vec = |a: &Array1<f32>| a.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
    let b64 = Batch64 {
        obs: rows(&b.obs),
        action: vec(&b.action),
        reward: vec(&b.reward),
        next_obs: rows(&b.next_obs),
        done: vec(&b.done),
    };
    (b, b64)
}

fn with_action(obs: &[f64], a: f64) -> Vec<f64> {
    let mut x = obs.to_vec();
    x.push(a);
    x
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    v.iter().sum::<f64>() / v.len() as f64
}

/// The entries to check: per layer 3 random weights and 2 random biases (all of a small head).
fn entries(net: &Net64, rng: &mut ChaCha8Rng) -> Vec<(usize, bool, usize)> {
    let mut out = Vec::new();
    for (l, (i, o, _, _)) in net.layers.iter().enumerate() {
        for _ in 0..3 {
            out.push((l, false, rng.next_u32() as usize % (i * o)));
        }
        if *o <= 2 {
            out.extend((0..*o).map(|k| (l, true, k)));
        } else {
            for _ in 0..2 {
                out.push((l, true, rng.next_u32() as usize % o));
            }
        }
    }
    out
}

/// Central differences of `loss` at the chosen entries of `net` against the analytic `grads`;
/// returns (entries checked, entries with a non-zero gradient).
fn check(
    what: &str,
    net: &Net64,
    grads: &MlpGrads,
    rng: &mut ChaCha8Rng,
    loss: impl Fn(&Net64) -> f64,
) -> (usize, usize) {
    let mut nonzero = 0;
    let picked = entries(net, rng);
    for &(layer, bias, k) in &picked {
        let g = &grads.layers[layer];
        let tensor: Vec<f32> = if bias {
            g.b.iter().copied().collect()
        } else {
            g.w.iter().copied().collect()
        };
        let scale = tensor
            .iter()
            .fold(0.0f64, |m, &x| m.max(f64::from(x).abs()));
        let analytic = f64::from(tensor[k]);
        let mut p = net.clone();
        let x0 = *p.param(layer, bias, k);
        *p.param(layer, bias, k) = x0 + H;
        let up = loss(&p);
        *p.param(layer, bias, k) = x0 - H;
        let down = loss(&p);
        let fd = (up - down) / (2.0 * H);
        let tol = 1e-3 * fd.abs().max(analytic.abs()) + 1e-4 * scale;
        assert!(
            (fd - analytic).abs() <= tol,
            "{what}: layer {layer} {} [{k}]: finite difference {fd:e}, analytic {analytic:e} \
             (tolerance {tol:e}, tensor scale {scale:e})",
            if bias { "b" } else { "w" }
        );
        nonzero += usize::from(analytic != 0.0);
    }
    (picked.len(), nonzero)
}

#[test]
fn ddpg_critic_and_actor_gradients_match_f64_finite_differences() {
    let config = DdpgConfig {
        batch_size: BATCH,
        ..DdpgConfig::default()
    };
    let mut agent = Ddpg::new(config, OBS, 5).unwrap();
    let (batch, b) = random_batch(6);
    let g = agent.gradients_on(&batch);
    let nets = &agent.nets;
    let (actor, critic) = (Net64::of(&nets.actor), Net64::of(&nets.critic));
    let (actor_t, critic_t) = (
        Net64::of(&nets.actor_target),
        Net64::of(&nets.critic_target),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);

    // Eq. (10): y = r + gamma (1 - d) Q'(s', mu'(s')), from the target networks (held fixed).
    let y: Vec<f64> = (0..BATCH)
        .map(|r| {
            let a_next = actor_t.forward(&b.next_obs[r])[0];
            let q_next = critic_t.forward(&with_action(&b.next_obs[r], a_next))[0];
            b.reward[r] + GAMMA * (1.0 - b.done[r]) * q_next
        })
        .collect();
    // Eq. (9): mean (Q(s, a) - y)^2.
    let critic_loss = |q: &Net64| {
        mean(
            (0..BATCH).map(|r| (q.forward(&with_action(&b.obs[r], b.action[r]))[0] - y[r]).powi(2)),
        )
    };
    // The deterministic policy gradient minimises -mean Q(s, mu(s)).
    let actor_loss = |mu: &Net64| {
        -mean(
            (0..BATCH)
                .map(|r| critic.forward(&with_action(&b.obs[r], mu.forward(&b.obs[r])[0]))[0]),
        )
    };
    assert!(
        (critic_loss(&critic) - f64::from(g.critic_loss)).abs()
            < 1e-4 * critic_loss(&critic).abs().max(1.0)
    );
    assert!((actor_loss(&actor) - f64::from(g.actor_loss)).abs() < 1e-4);

    let (n1, z1) = check("ddpg critic", &critic, &g.critic, &mut rng, critic_loss);
    let (n2, z2) = check("ddpg actor", &actor, &g.actor, &mut rng, actor_loss);
    assert!(
        z1 * 3 >= n1 * 2 && z2 * 3 >= n2 * 2,
        "mostly non-zero: {z1}/{n1}, {z2}/{n2}"
    );
}

/// `(a, log pi(a|s))` of the tanh-squashed Gaussian, in f64 from the head's `(mean, log_std)`.
fn squash64(mean: f64, log_std_raw: f64, eps: f64) -> (f64, f64) {
    let log_std = log_std_raw.clamp(f64::from(LOG_STD_MIN), f64::from(LOG_STD_MAX));
    let u = mean + log_std.exp() * eps;
    let log_gauss = -0.5 * eps * eps - log_std - 0.5 * std::f64::consts::TAU.ln();
    // log(1 - tanh(u)^2), computed directly in f64 (|u| stays small at these weights).
    let log_det = (1.0 - u.tanh().powi(2)).ln();
    (u.tanh(), log_gauss - log_det)
}

#[test]
fn sac_value_q_policy_and_temperature_gradients_match_f64_finite_differences() {
    let target_entropy = -1.0f32;
    let config = SacConfig {
        batch_size: BATCH,
        // Learned, and away from the default 0.2, so alpha's path is exercised too.
        temperature: Temperature::Auto {
            initial: 0.7,
            lr: 3e-4,
            target_entropy,
        },
        ..SacConfig::default()
    };
    let mut agent = Sac::new(config, OBS, 8).unwrap();
    let (batch, b) = random_batch(9);
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let eps_f32 = Array1::from_shape_fn(BATCH, |_| standard_normal(&mut rng));
    let eps: Vec<f64> = eps_f32.iter().map(|&x| f64::from(x)).collect();
    let g = agent.gradients_on(&batch, &eps_f32);
    let alpha = f64::from(agent.alpha());
    assert!((alpha - 0.7).abs() < 1e-6);
    let nets = &agent.nets;
    let (policy, q1, q2) = (
        Net64::of(&nets.policy),
        Net64::of(&nets.q1),
        Net64::of(&nets.q2),
    );
    let (v, v_target) = (Net64::of(&nets.v), Net64::of(&nets.v_target));

    let sample = |pi: &Net64, r: usize| {
        let head = pi.forward(&b.obs[r]);
        squash64(head[0], head[1], eps[r])
    };
    let q_min = |r: usize, a: f64| {
        let x = with_action(&b.obs[r], a);
        q1.forward(&x)[0].min(q2.forward(&x)[0])
    };
    // H(5): J_V = mean (V(s) - [min Q(s, a_pi) - alpha log pi])^2, the target held fixed.
    let v_goal: Vec<f64> = (0..BATCH)
        .map(|r| {
            let (a, log_pi) = sample(&policy, r);
            q_min(r, a) - alpha * log_pi
        })
        .collect();
    let v_loss =
        |net: &Net64| mean((0..BATCH).map(|r| (net.forward(&b.obs[r])[0] - v_goal[r]).powi(2)));
    // H(7)-(8): J_Q = mean (Q(s, a) - [r + gamma (1 - d) V'(s')])^2.
    let q_hat: Vec<f64> = (0..BATCH)
        .map(|r| b.reward[r] + GAMMA * (1.0 - b.done[r]) * v_target.forward(&b.next_obs[r])[0])
        .collect();
    let q_loss = |net: &Net64| {
        mean(
            (0..BATCH)
                .map(|r| (net.forward(&with_action(&b.obs[r], b.action[r]))[0] - q_hat[r]).powi(2)),
        )
    };
    // H(12): J_pi = mean (alpha log pi(f(eps; s)|s) - min_k Q_k(s, f(eps; s))).
    let pi_loss = |pi: &Net64| {
        mean((0..BATCH).map(|r| {
            let (a, log_pi) = sample(pi, r);
            alpha * log_pi - q_min(r, a)
        }))
    };
    let stats = &g.stats;
    assert!((v_loss(&v) - f64::from(stats.value_loss)).abs() < 1e-4 * v_loss(&v).max(1.0));
    assert!(
        (pi_loss(&policy) - f64::from(stats.actor_loss)).abs()
            < 1e-3 * pi_loss(&policy).abs().max(1.0)
    );

    let counts = [
        check("sac V", &v, &g.v, &mut rng, v_loss),
        check("sac Q1", &q1, &g.q1, &mut rng, q_loss),
        check("sac Q2", &q2, &g.q2, &mut rng, q_loss),
        check("sac policy", &policy, &g.policy, &mut rng, pi_loss),
    ];
    for (n, z) in counts {
        assert!(z * 3 >= n * 2, "mostly non-zero: {z}/{n}");
    }

    // Temperature (Haarnoja et al. 2018b): J(log alpha) = -log alpha (mean log pi + H_target),
    // log pi held fixed; its derivative by central differences in log alpha.
    let mean_log_pi = mean((0..BATCH).map(|r| sample(&policy, r).1));
    let j_alpha = |log_alpha: f64| -log_alpha * (mean_log_pi + f64::from(target_entropy));
    let la = alpha.ln();
    let fd = (j_alpha(la + H) - j_alpha(la - H)) / (2.0 * H);
    let an = f64::from(g.d_log_alpha);
    assert!(an != 0.0);
    assert!(
        (fd - an).abs() <= 1e-4 * fd.abs().max(1.0),
        "log alpha: fd {fd}, analytic {an}"
    );
}
