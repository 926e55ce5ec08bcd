//! The libtorch backend against the ndarray one (only with `--features tch`): for the same
//! weights, forward outputs, every layer's gradients (for the losses the agents use), the input
//! gradients, Adam and soft updates, and whole DDPG updates agree within 1e-5 (relative above 1).
#![cfg(feature = "tch")]

use ndarray::{Array1, Array2, ArrayView2};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use ssa_drl::agents::{Agent, Ddpg, DdpgConfig, Minibatch, Sac, SacConfig, Temperature};
use ssa_drl::nn::loss::mse;
use ssa_drl::nn::mlp::uniform01;
use ssa_drl::nn::{
    Activation, Adam, AdamConfig, Mlp, MlpCache, MlpGrads, MlpSpec, Network, TchGrads, TchMlp,
};
use tch::Device;

const TOL: f32 = 1e-5;

/// `|a - b| <= 1e-5`, relative for values above 1.
fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= TOL * a.abs().max(b.abs()).max(1.0)
}

fn assert_all_close<'a>(
    what: &str,
    a: impl IntoIterator<Item = &'a f32>,
    b: impl IntoIterator<Item = &'a f32>,
) {
    let (mut n, mut worst) = (0usize, 0.0_f32);
    for (x, y) in a.into_iter().zip(b) {
        assert!(close(*x, *y), "{what}[{n}]: ndarray {x} tch {y}");
        worst = worst.max((x - y).abs());
        n += 1;
    }
    assert!(n > 0, "{what}: nothing compared");
    eprintln!("{what}: {n} values, largest difference {worst:e}");
}

fn assert_grads_close(what: &str, a: &MlpGrads, b: &MlpGrads) {
    assert_eq!(a.layers.len(), b.layers.len());
    for (l, (x, y)) in a.layers.iter().zip(&b.layers).enumerate() {
        assert_eq!(x.w.dim(), y.w.dim());
        assert_all_close(&format!("{what} layer {l} dW"), &x.w, &y.w);
        assert_all_close(&format!("{what} layer {l} db"), &x.b, &y.b);
    }
}

fn assert_nets_close(what: &str, a: &Mlp, b: &TchMlp) {
    let b = b.to_mlp();
    for (l, (x, y)) in a.layers.iter().zip(&b.layers).enumerate() {
        assert_all_close(&format!("{what} layer {l} W"), &x.w, &y.w);
        assert_all_close(&format!("{what} layer {l} b"), &x.b, &y.b);
    }
}

fn uniform(rows: usize, cols: usize, seed: u64) -> Array2<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Array2::from_shape_fn((rows, cols), |_| 2.0 * uniform01(&mut rng) - 1.0)
}

fn net(input: usize, hidden: &[usize], output: usize, act: Activation, seed: u64) -> Mlp {
    let spec = MlpSpec {
        input,
        hidden: hidden.to_vec(),
        output,
        output_activation: act,
    };
    Mlp::new(spec, &mut ChaCha8Rng::seed_from_u64(seed))
}

/// Forward, then backward of `d_out` with parameter and input gradients, on both backends.
fn compare_pass(
    what: &str,
    mlp: &Mlp,
    x: ArrayView2<f32>,
    d_out: impl Fn(ArrayView2<f32>) -> Array2<f32>,
) {
    let tch = TchMlp::new(mlp, Device::Cpu);
    let mut c_nd = MlpCache::new();
    let mut c_t = <TchMlp as Network>::Cache::default();
    let y_nd = mlp.forward(x, &mut c_nd).to_owned();
    let y_t = Network::forward(&tch, x, &mut c_t).to_owned();
    assert_all_close(&format!("{what} forward"), &y_nd, &y_t);
    let d = d_out(y_nd.view());
    let mut g_nd = mlp.zero_grads();
    let mut g_t = Network::zero_grads(&tch);
    mlp.backward(&mut c_nd, d.view(), Some(&mut g_nd), true);
    Network::backward(&tch, &mut c_t, d.view(), Some(&mut g_t), true);
    assert_grads_close(what, &g_nd, &tch.grads_to_mlp(&g_t));
    assert_all_close(
        &format!("{what} input gradient"),
        c_nd.input_grad(),
        TchMlp::input_grad(&c_t),
    );
    let one = Network::forward_one(&tch, x.row(0).as_slice().expect("row"));
    assert_all_close(&format!("{what} forward_one"), y_nd.row(0), &one);
}

#[test]
fn forward_and_gradients_match_for_every_layer_type() {
    let x = uniform(64, 4, 1);
    let targets = uniform(64, 2, 2);
    // Dense only, ReLU hidden with an identity head (critics, V), ReLU hidden with a tanh head
    // (DDPG actor, additional actor); loss: MSE (`eq:qtarget`, `eq:addup`, H(5), H(7)).
    for (what, m) in [
        ("dense", net(4, &[], 2, Activation::Identity, 3)),
        (
            "relu/identity",
            net(4, &[64, 32], 2, Activation::Identity, 4),
        ),
        ("relu/tanh", net(4, &[64, 64, 32], 2, Activation::Tanh, 5)),
    ] {
        compare_pass(&format!("{what} mse"), &m, x.view(), |y| {
            mse(y, targets.view()).1
        });
    }
    // An arbitrary output gradient, as SAC's policy head receives (H(12) through the squash).
    let policy = net(4, &[64, 64], 2, Activation::Identity, 6);
    let d_head = uniform(64, 2, 7);
    compare_pass("policy head", &policy, x.view(), |_| d_head.clone());
}

#[test]
fn the_paper_networks_agree_on_a_full_batch() {
    // 4 x 256 hidden, batch 256: the shape every update of the paper runs.
    let critic = net(4, &[256; 4], 1, Activation::Identity, 8);
    let x = uniform(256, 4, 9);
    let y = uniform(256, 1, 10);
    compare_pass("critic 4x256 mse", &critic, x.view(), |q| {
        mse(q, y.view()).1
    });
    let actor = net(3, &[256; 4], 1, Activation::Tanh, 11);
    let s = uniform(256, 3, 12);
    let d_mu = uniform(256, 1, 13);
    compare_pass("actor 4x256", &actor, s.view(), |_| d_mu.clone());
}

#[test]
fn adam_steps_and_soft_updates_match() {
    let mlp = net(3, &[32, 32], 1, Activation::Tanh, 14);
    let mut nd = mlp.clone();
    let mut t = TchMlp::new(&mlp, Device::Cpu);
    let config = AdamConfig::with_lr(1e-2);
    let mut opt_nd = Adam::for_mlp(config, &nd);
    let mut opt_t = t.adam(config);
    for step in 0..5 {
        // The same gradients on both sides: a different batch each step.
        let x = uniform(16, 3, 100 + step);
        let mut cache = MlpCache::new();
        let y = nd.forward(x.view(), &mut cache).to_owned();
        let (_, d) = mse(y.view(), uniform(16, 1, 200 + step).view());
        let mut g = nd.zero_grads();
        nd.backward(&mut cache, d.view(), Some(&mut g), false);
        opt_nd.step_mlp(&mut nd, &g);
        t.adam_step(&mut opt_t, &TchGrads::from_mlp(&g, Device::Cpu));
    }
    assert_nets_close("after 5 Adam steps", &nd, &t);
    let state = TchMlp::adam_to_cpu(&opt_t);
    assert_eq!(state.t, opt_nd.t);
    for (k, (a, b)) in opt_nd.m.iter().zip(&state.m).enumerate() {
        assert_all_close(&format!("Adam m[{k}]"), a, b);
    }
    for (k, (a, b)) in opt_nd.v.iter().zip(&state.v).enumerate() {
        assert_all_close(&format!("Adam v[{k}]"), a, b);
    }
    // Soft update of a target towards the stepped network.
    let mut target_nd = mlp.clone();
    let mut target_t = TchMlp::new(&mlp, Device::Cpu);
    for _ in 0..3 {
        ssa_drl::nn::soft_update(&mut target_nd, &nd, 0.1);
        target_t.soft_update(&t, 0.1);
    }
    assert_nets_close("soft-updated target", &target_nd, &target_t);
}

fn transitions(agent: &mut dyn Agent, n: usize, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = || uniform01(&mut rng);
    for _ in 0..n {
        agent.remember(&ssa_drl::agents::Experience {
            obs: vec![u(), u(), u()],
            action: 2.0 * u() - 1.0,
            reward: u() - 1.0,
            next_obs: vec![u(), u(), u()],
            done: u() > 0.95,
        });
    }
}

fn random_batch(n: usize, seed: u64) -> Minibatch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = || 2.0 * uniform01(&mut rng) - 1.0;
    let mut b = Minibatch::zeros(n, 3);
    b.obs.mapv_inplace(|_| u());
    b.next_obs.mapv_inplace(|_| u());
    b.action.mapv_inplace(|_| u());
    b.reward.mapv_inplace(|_| u());
    b.done = Array1::from_shape_fn(n, |r| f32::from(u8::from(r % 17 == 0)));
    b
}

#[test]
fn ddpg_gradients_of_both_losses_match_on_the_paper_networks() {
    // `eq:qtarget` (critic MSE to the target-network value, `eq:ytarget`) and the deterministic
    // policy gradient through the critic's input gradient, every layer of both networks.
    let config = DdpgConfig::default();
    let mut nd = Ddpg::new(config.clone(), 3, 21).unwrap();
    let mut t = Ddpg::<TchMlp>::on_device(config, 3, 21, &Device::Cpu).unwrap();
    let batch = random_batch(256, 22);
    let (a, b) = (nd.gradients_on(&batch), t.gradients_on(&batch));
    assert!(close(a.critic_loss, b.critic_loss), "{a:?} {b:?}");
    assert!(close(a.actor_loss, b.actor_loss), "{a:?} {b:?}");
    assert_grads_close("ddpg critic", &a.critic, &b.critic);
    assert_grads_close("ddpg actor", &a.actor, &b.actor);
}

#[test]
fn whole_ddpg_updates_match_and_checkpoints_cross_backends() {
    let config = DdpgConfig {
        hidden: vec![64, 64],
        batch_size: 32,
        ..DdpgConfig::default()
    };
    let mut nd = Ddpg::new(config.clone(), 3, 31).unwrap();
    let mut t = Ddpg::<TchMlp>::on_device(config.clone(), 3, 31, &Device::Cpu).unwrap();
    transitions(&mut nd, 200, 32);
    transitions(&mut t, 200, 32);
    for _ in 0..5 {
        let (a, b) = (nd.update(), t.update());
        assert!(close(a.critic_loss, b.critic_loss), "{a:?} {b:?}");
        assert!(close(a.actor_loss, b.actor_loss), "{a:?} {b:?}");
    }
    assert_nets_close("actor", &nd.nets.actor, &t.nets.actor);
    assert_nets_close("critic", &nd.nets.critic, &t.nets.critic);
    assert_nets_close("actor target", &nd.nets.actor_target, &t.nets.actor_target);
    assert_nets_close(
        "critic target",
        &nd.nets.critic_target,
        &t.nets.critic_target,
    );
    // Same exploration draws: the RNG streams never touch libtorch.
    let obs = [0.2_f32, 0.4, 0.6];
    assert!(close(nd.greedy(&obs), t.greedy(&obs)));
    let mut cache = MlpCache::new();
    let rows = uniform(5, 3, 33);
    assert_all_close(
        "sample_actions_batch",
        &nd.sample_actions_batch(rows.view(), 3, &mut cache),
        &t.sample_actions_batch(rows.view(), 3, &mut cache),
    );
    // A checkpoint written by the tch agent restores into an ndarray agent and back.
    let store = t.checkpoint();
    let mut back = Ddpg::new(config.clone(), 3, 99).unwrap();
    back.restore(&store).unwrap();
    assert_eq!(back.nets.actor, t.nets.actor.to_mlp().into_owned());
    assert_eq!(
        back.nets.critic_target,
        t.nets.critic_target.to_mlp().into_owned()
    );
    let mut t2 = Ddpg::<TchMlp>::on_device(config, 3, 98, &Device::Cpu).unwrap();
    t2.restore(&back.checkpoint()).unwrap();
    assert_eq!(t2.nets.critic.to_mlp(), back.nets.critic.to_mlp());
    assert_eq!(
        t2.checkpoint().to_bytes().unwrap(),
        store.to_bytes().unwrap()
    );
}

#[test]
fn sac_gradients_of_all_four_losses_match_on_the_paper_networks() {
    // H(5) (V), H(7)-(8) (both soft Q), H(12) (policy through min Q, the tanh-Gaussian head
    // and the log-probability correction), every layer.
    let config = SacConfig {
        temperature: Temperature::Fixed(0.2),
        ..SacConfig::default()
    };
    let mut nd = Sac::new(config.clone(), 3, 41).unwrap();
    let mut t = Sac::<TchMlp>::on_device(config, 3, 41, &Device::Cpu).unwrap();
    let batch = random_batch(256, 42);
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let eps = Array1::from_shape_fn(256, |_| ssa_drl::agents::noise::standard_normal(&mut rng));
    let (a, b) = (nd.gradients_on(&batch, &eps), t.gradients_on(&batch, &eps));
    for (what, x, y) in [
        ("critic", a.stats.critic_loss, b.stats.critic_loss),
        ("actor", a.stats.actor_loss, b.stats.actor_loss),
        ("value", a.stats.value_loss, b.stats.value_loss),
    ] {
        assert!(close(x, y), "{what} loss: ndarray {x} tch {y}");
    }
    assert_grads_close("sac v", &a.v, &b.v);
    assert_grads_close("sac q1", &a.q1, &b.q1);
    assert_grads_close("sac q2", &a.q2, &b.q2);
    assert_grads_close("sac policy", &a.policy, &b.policy);
}

#[test]
fn whole_sac_updates_match() {
    let config = SacConfig {
        hidden: vec![64, 64],
        batch_size: 32,
        ..SacConfig::default()
    };
    let mut nd = Sac::new(config.clone(), 3, 51).unwrap();
    let mut t = Sac::<TchMlp>::on_device(config, 3, 51, &Device::Cpu).unwrap();
    transitions(&mut nd, 200, 52);
    transitions(&mut t, 200, 52);
    for _ in 0..5 {
        let (a, b) = (nd.update(), t.update());
        assert!(close(a.critic_loss, b.critic_loss), "{a:?} {b:?}");
        assert!(close(a.value_loss, b.value_loss), "{a:?} {b:?}");
    }
    assert_nets_close("policy", &nd.nets.policy, &t.nets.policy);
    assert_nets_close("q1", &nd.nets.q1, &t.nets.q1);
    assert_nets_close("v target", &nd.nets.v_target, &t.nets.v_target);
    let obs = [0.2_f32, 0.4, 0.6];
    assert!(close(nd.explore(&obs), t.explore(&obs)));
}
