//! Topic `nn`: one DDPG and one SAC update with the paper's networks (`eq:ytarget`,
//! `eq:qtarget` and the actor's gradient for DDPG), their FLOP counts and rate against the measured
//! FMA peak, the actor's forward passes, and the matrix products inside them.

use std::hint::black_box;

use super::peak::{fma_peak, FmaPeak};
use super::{in_us, measure_ns, quantile, rate, Measurement};
use crate::agents::{Agent, Ddpg, DdpgConfig, Experience, Sac, SacConfig};
use crate::fixtures::action_stream;
use crate::nn::MlpSpec;
use crate::observation::OBS_DIM;

/// A DDPG or SAC agent with the paper's networks and a replay buffer of `n` deterministic random
/// transitions, ready to be timed.
pub fn filled_agent(algorithm: &str, n: usize) -> Box<dyn Agent> {
    let mut agent: Box<dyn Agent> = match algorithm {
        "ddpg" => Box::new(Ddpg::new(DdpgConfig::default(), OBS_DIM, 1).expect("paper defaults")),
        _ => Box::new(Sac::new(SacConfig::default(), OBS_DIM, 1).expect("paper defaults")),
    };
    fill_replay(agent.as_mut(), n);
    agent
}

/// Stores `n` deterministic random transitions in `agent`'s replay buffer.
fn fill_replay(agent: &mut dyn Agent, n: usize) {
    let xs = action_stream(11, n * 8);
    for c in xs.chunks_exact(8) {
        let f = |x: f64| x as f32;
        agent.remember(&Experience {
            obs: vec![f(c[0]).abs(), f(c[1]).abs(), f(c[2]).abs()],
            action: f(c[3]),
            reward: f(c[4]) - 1.0,
            next_obs: vec![f(c[5]).abs(), f(c[6]).abs(), f(c[7]).abs()],
            done: c[7] > 0.95,
        });
    }
}

/// Matrix-multiply FLOPs (2 per multiply-add) of one DDPG update, the paper's networks: target
/// actor and critic forward (`eq:ytarget`); critic forward, weight gradients and input gradients
/// below the first layer (`eq:qtarget`); actor forward, critic forward and input gradients at
/// mu(s), actor weight gradients and input gradients below its first layer. Element-wise work
/// (bias, activations, Adam, soft updates) is not counted.
pub fn ddpg_update_flops(obs_dim: usize, hidden: &[usize], batch: usize) -> f64 {
    let actor = spec_macs(obs_dim, hidden, 1);
    let critic = spec_macs(obs_dim + 1, hidden, 1);
    let (a_first, c_first) = (
        first_macs(obs_dim, hidden, 1),
        first_macs(obs_dim + 1, hidden, 1),
    );
    let macs = actor + critic // targets
        + critic + critic + (critic - c_first) // critic fwd, dW, dX
        + actor + critic + critic // mu(s), Q(s, mu), dQ/dX all layers
        + actor + (actor - a_first); // actor dW, dX
    2.0 * (macs * batch) as f64
}

/// Matrix-multiply FLOPs of one SAC update: policy forward, both Q forward at a~pi, V forward and
/// backward, V' forward, both Q forward and backward on the buffer actions, both Q input
/// gradients at a~pi, policy backward (same counting as [`ddpg_update_flops`]).
pub fn sac_update_flops(obs_dim: usize, hidden: &[usize], batch: usize) -> f64 {
    let policy = spec_macs(obs_dim, hidden, 2);
    let q = spec_macs(obs_dim + 1, hidden, 1);
    let v = spec_macs(obs_dim, hidden, 1);
    let (p_first, q_first, v_first) = (
        first_macs(obs_dim, hidden, 2),
        first_macs(obs_dim + 1, hidden, 1),
        first_macs(obs_dim, hidden, 1),
    );
    let macs = policy + 2 * q // a~pi, Q_k(s, a_pi)
        + v + v + (v - v_first) // V fwd, dW, dX
        + v // V'(s')
        + 2 * (q + q + (q - q_first)) // Q_k on buffer actions
        + 2 * q // dQ_k/da at a_pi
        + policy + (policy - p_first); // policy dW, dX
    2.0 * (macs * batch) as f64
}

pub(super) fn spec_macs(input: usize, hidden: &[usize], output: usize) -> usize {
    MlpSpec {
        input,
        hidden: hidden.to_vec(),
        output,
        output_activation: crate::nn::Activation::Identity,
    }
    .macs_per_sample()
}

fn first_macs(input: usize, hidden: &[usize], output: usize) -> usize {
    input * hidden.first().copied().unwrap_or(output)
}

/// Nanoseconds this thread has run on a CPU (Linux `/proc/thread-self/schedstat`), if available.
/// On a shared machine this excludes the time other processes held the core.
pub fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// Times 200 single updates and reports one line with the wall-clock ms, the GFLOP/s and the
/// fraction of `peak` (GFLOP/s, measured by [`fma_peak_gflops`]), and (on Linux) the thread's
/// on-CPU ms per update, which is what the core delivered when other work shares it.
/// `flops` is computed from the layer sizes ([`ddpg_update_flops`], [`sac_update_flops`]).
fn update_measurements(
    name: &str,
    shape: &str,
    agent: &mut dyn Agent,
    flops: f64,
    peak: Option<f64>,
) -> Vec<Measurement> {
    for _ in 0..10 {
        agent.update(); // warm caches, allocations and Adam's moments
    }
    let mut cpu_ms = Vec::new();
    let t = measure_ns(name, 200, 1, || {
        let before = thread_cpu_ns();
        black_box(agent.update());
        if let (Some(a), Some(b)) = (before, thread_cpu_ns()) {
            cpu_ms.push(b.saturating_sub(a) as f64 / 1e6);
        }
    });
    let rate_note = |median_ns: f64| {
        format!(
            "{}; {:.3} GFLOP per update, {shape}",
            rate(flops, median_ns, peak),
            flops / 1e9
        )
    };
    let mut out = vec![Measurement {
        unit: "ms",
        median: t.median / 1e6,
        p99: t.p99 / 1e6,
        note: rate_note(t.median),
        ..t.clone()
    }];
    // The first call is measure_ns's warm-up; keep the timed ones.
    let timed = cpu_ms.split_off(cpu_ms.len().saturating_sub(t.batches));
    if timed.len() == t.batches {
        let mut sorted = timed;
        sorted.sort_by(f64::total_cmp);
        let (median, p99) = (quantile(&sorted, 0.5), quantile(&sorted, 0.99));
        out.push(Measurement {
            name: format!("{name} on-CPU time"),
            unit: "ms",
            median,
            p99,
            note: rate_note(median * 1e6),
            ..t
        });
    }
    out
}

/// Topic `nn`: the FMA peak probe ([`fma_peak`]), one DDPG and one SAC update (batch 256, the paper's 4x256 networks, one thread)
/// and the actor's forward pass for one observation and for a batch.
pub(super) fn nn_topic() -> Vec<Measurement> {
    let hidden = crate::agents::PAPER_HIDDEN;
    let probe = fma_peak();
    let mut out: Vec<Measurement> = probe.iter().map(FmaPeak::measurement).collect();
    let peak = probe.map(|p| p.gflops);
    let shape = "batch 256, hidden 4x256, one thread";
    let mut ddpg = filled_agent("ddpg", 10_000);
    out.extend(update_measurements(
        "ddpg update",
        shape,
        ddpg.as_mut(),
        ddpg_update_flops(OBS_DIM, &hidden, 256),
        peak,
    ));
    let mut sac = filled_agent("sac", 10_000);
    out.extend(update_measurements(
        "sac update",
        &format!("{shape}; V, V' and two Q"),
        sac.as_mut(),
        sac_update_flops(OBS_DIM, &hidden, 256),
        peak,
    ));
    let obs = [0.3_f32, 0.5, 0.2];
    let mut one = measure_ns("ddpg actor forward (batch 1, 4x256)", 2000, 20, || {
        black_box(ddpg.greedy(black_box(&obs)));
    });
    one.unit = "us";
    one.median /= 1e3;
    one.p99 /= 1e3;
    out.push(one);
    let rows =
        ndarray::Array2::from_shape_fn((256, OBS_DIM), |(r, c)| ((r * 7 + c) % 13) as f32 / 13.0);
    let mut cache = crate::nn::MlpCache::new();
    let mut level = measure_ns("ddpg actor forward (batch 256, 4x256)", 300, 5, || {
        black_box(ddpg.greedy_batch(rows.view(), &mut cache));
    });
    level.unit = "us";
    level.median /= 1e3;
    level.p99 /= 1e3;
    out.push(level);
    out.extend(layer_product_measurements(peak));
    out.extend(k_blocking_measurements(peak));
    #[cfg(feature = "tch")]
    {
        out.extend(tch_nn_measurements(tch::Device::Cpu, "tch"));
        if tch::Cuda::is_available() {
            out.extend(tch_nn_measurements(tch::Device::Cuda(0), "tch cuda"));
        }
    }
    out
}

/// The three products of one hidden layer of the agents' networks at batch 256 (256 x 256 x 256,
/// [`Kernel::detect`]'s kernel): the forward `X W` with bias and ReLU fused, the weight gradient
/// `X^T dZ` and the input gradient `dZ W^T` with the ReLU derivative fused. Against the update
/// lines they split an update's time into the kernel's and everything else's (Adam, losses,
/// narrow input and output layers).
fn layer_product_measurements(peak: Option<f64>) -> Vec<Measurement> {
    use crate::nn::kernels::{gemm, Epilogue, Kernel};
    let kernel = Kernel::detect();
    let n = 256;
    let fill = |seed: usize| {
        ndarray::Array2::from_shape_fn((n, n), |(r, c)| ((r * 7 + c * 3 + seed) % 13) as f32 - 6.0)
    };
    let (x, w, dz) = (fill(0), fill(1), fill(2));
    let bias = vec![0.5_f32; n];
    let mut out_c = ndarray::Array2::<f32>::zeros((n, n));
    let flops = 2.0 * (n * n * n) as f64;
    let products = [
        (
            "X W + bias, ReLU",
            x.view(),
            w.view(),
            Epilogue {
                bias: Some(&bias),
                relu: true,
                ..Epilogue::default()
            },
        ),
        ("X^T dZ", x.t(), dz.view(), Epilogue::default()),
        (
            "dZ W^T, ReLU derivative",
            dz.view(),
            w.t(),
            Epilogue {
                relu_grad_of: Some(x.view()),
                ..Epilogue::default()
            },
        ),
    ];
    products
        .into_iter()
        .map(|(label, a, b, epi)| {
            let name = format!("layer product {n}x{n}x{n} ({kernel:?}), {label}");
            let m = measure_ns(&name, 100, 5, || {
                gemm(a, b, &mut out_c.view_mut(), epi);
                black_box(&out_c);
            });
            let note = rate(flops, m.median, peak);
            Measurement { note, ..in_us(m) }
        })
        .collect()
}

/// mu-hat's behaviour-cloning weight gradient (`X^T dY`, 256 x rows x 256: a batch of 10 whole
/// trajectories of 54 steps, up-4, or 208, up-2) with `k` in blocks of `nn::kernels::K_BLOCK`
/// (the default) and in one block, measured alternately in the same run: the ratio is what the
/// blocking buys on this machine.
fn k_blocking_measurements(peak: Option<f64>) -> Vec<Measurement> {
    use crate::nn::kernels::{gemm_in_blocks, Epilogue, Kernel, K_BLOCK};
    let kernel = Kernel::detect();
    let mut out = Vec::new();
    for rows in [540, 2080] {
        let x = ndarray::Array2::from_shape_fn((rows, 256), |(r, c)| ((r * 7 + c) % 13) as f32);
        let dy = ndarray::Array2::from_shape_fn((rows, 256), |(r, c)| ((r + c * 3) % 11) as f32);
        let mut dw = ndarray::Array2::<f32>::zeros((256, 256));
        let flops = 2.0 * 256.0 * 256.0 * rows as f64;
        for (label, k_block) in [
            ("k in blocks of 256", K_BLOCK),
            ("k in one block", usize::MAX),
        ] {
            let name = format!("mu-hat weight gradient 256x{rows}x256 ({kernel:?}), {label}");
            let m = measure_ns(&name, 40, 5, || {
                gemm_in_blocks(
                    kernel,
                    x.t(),
                    dy.view(),
                    &mut dw.view_mut(),
                    Epilogue::default(),
                    k_block,
                );
                black_box(&dw);
            });
            let note = rate(flops, m.median, peak);
            out.push(Measurement { note, ..in_us(m) });
        }
    }
    out
}

/// The `nn` topic's DDPG lines on the libtorch backend (feature `tch`; on the CPU one thread,
/// like the ndarray lines), so that both backends are measured on the same machine.
#[cfg(feature = "tch")]
fn tch_nn_measurements(device: tch::Device, label: &str) -> Vec<Measurement> {
    use crate::nn::TchMlp;
    let hidden = crate::agents::PAPER_HIDDEN;
    let mut ddpg = Ddpg::<TchMlp>::on_device(DdpgConfig::default(), OBS_DIM, 1, &device)
        .expect("paper defaults");
    fill_replay(&mut ddpg, 10_000);
    let mut out = update_measurements(
        &format!("{label} ddpg update"),
        "batch 256, 4x256",
        &mut ddpg,
        ddpg_update_flops(OBS_DIM, &hidden, 256),
        super::peak::fma_peak_gflops(),
    );
    let obs = [0.3_f32, 0.5, 0.2];
    out.push(in_us(measure_ns(
        &format!("{label} ddpg actor forward (batch 1, 4x256)"),
        2000,
        20,
        || {
            black_box(ddpg.greedy(black_box(&obs)));
        },
    )));
    let rows =
        ndarray::Array2::from_shape_fn((256, OBS_DIM), |(r, c)| ((r * 7 + c) % 13) as f32 / 13.0);
    let mut cache = crate::nn::MlpCache::new();
    out.push(in_us(measure_ns(
        &format!("{label} ddpg actor forward (batch 256, 4x256)"),
        300,
        5,
        || {
            black_box(ddpg.greedy_batch(rows.view(), &mut cache));
        },
    )));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ddpg_update_is_about_one_gigaflop() {
        // The estimate: ~1.0 GFLOP for DDPG, ~1.6 for a twin-Q SAC (ours adds V and V').
        let d = ddpg_update_flops(3, &[256; 4], 256);
        assert!((0.95e9..1.1e9).contains(&d), "{d}");
        let s = sac_update_flops(3, &[256; 4], 256);
        assert!((1.5e9..2.0e9).contains(&s), "{s}");
    }
}
