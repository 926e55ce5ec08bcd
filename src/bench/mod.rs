//! `ssa-drl bench <topic>`: user-facing micro-benchmarks that print one line per measurement with
//! the median and p99 and their unit, so users can measure their own hardware. Timings are
//! distributions over many batches, never a pass/fail. Each later subsystem adds a topic.

use std::hint::black_box;
use std::time::Instant;

use crate::agents::{Agent, Ddpg, DdpgConfig, Experience, Sac, SacConfig};
use crate::fixtures::action_stream;
use crate::nn::MlpSpec;
use crate::shield::audit::shielded_states;
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Line;
use crate::ssa::training::OBS_DIM;

/// A timing distribution of one operation.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub name: String,
    pub unit: &'static str,
    pub median: f64,
    pub p99: f64,
    pub batches: usize,
    pub calls_per_batch: usize,
    /// Printed after the p99 (derived figures such as GFLOP/s); empty for most measurements.
    pub note: String,
}

impl std::fmt::Display for Measurement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} median {:.1} {} p99 {:.1} {}{} ({} batches x {} calls)",
            self.name,
            self.median,
            self.unit,
            self.p99,
            self.unit,
            self.note,
            self.batches,
            self.calls_per_batch
        )
    }
}

/// Times `batches` batches of `calls_per_batch` calls of `op` and reports the per-call time in
/// nanoseconds (median and p99 over batches). Batching keeps the clock's own cost out of
/// nanosecond-scale operations.
pub fn measure_ns(
    name: &str,
    batches: usize,
    calls_per_batch: usize,
    mut op: impl FnMut(),
) -> Measurement {
    for _ in 0..calls_per_batch.min(10_000) {
        op(); // warm caches and branch predictors
    }
    let mut per_call: Vec<f64> = (0..batches)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..calls_per_batch {
                op();
            }
            start.elapsed().as_nanos() as f64 / calls_per_batch as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    Measurement {
        name: name.to_string(),
        unit: "ns",
        median: quantile(&per_call, 0.5),
        p99: quantile(&per_call, 0.99),
        batches,
        calls_per_batch,
        note: String::new(),
    }
}

/// Nearest-rank quantile of sorted values.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// What `ssa-drl bench` measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Topic {
    /// One environment step (random actions).
    Env,
    /// One shield check, `A'` over 21 levels, `lambda_S`.
    Shield,
    /// One optimal-control DP solve.
    Optimal,
    /// One DDPG / SAC update, the batch-1 actor forward.
    Nn,
    /// Get-action latency: actor, + shield, + the largest searching tree.
    Action,
    /// An exported controller's decision time over whole episodes, with and without the tree,
    /// and how often the deadline fell back.
    Controller,
}

/// Runs one topic and returns its measurements.
pub fn run_topic(topic: Topic) -> Vec<Measurement> {
    match topic {
        Topic::Env => env_topic(),
        Topic::Optimal => optimal_topic(),
        Topic::Nn => nn_topic(),
        Topic::Shield => shield_topic(),
        Topic::Action => action_topic(),
        Topic::Controller => controller_topic(),
    }
}

/// Topic `env`: one environment step (random actions, episodes restarted as they end).
fn env_topic() -> Vec<Measurement> {
    let line = Line::shipped();
    ["up-1", "up-3"]
        .iter()
        .map(|id| {
            let section = line.section(id).expect("shipped section");
            let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default())
                .expect("default config is valid");
            let actions = action_stream(7, 4096);
            let mut state = env.initial_state();
            let mut i = 0;
            measure_ns(
                &format!("env step ({id}, random actions)"),
                2000,
                1000,
                || {
                    let step = env
                        .transition(black_box(&state), actions[i & 4095])
                        .expect("valid action");
                    i += 1;
                    state = if step.next.done {
                        env.initial_state()
                    } else {
                        step.next
                    };
                    black_box(&step);
                },
            )
        })
        .collect()
}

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

fn spec_macs(input: usize, hidden: &[usize], output: usize) -> usize {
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

/// The f32 multiply-add peak of this core, measured (not looked up) by [`fma_peak`].
#[derive(Debug, Clone, PartialEq)]
pub struct FmaPeak {
    /// The best run, GFLOP/s.
    pub gflops: f64,
    /// Every run's GFLOP/s, ascending.
    pub runs: Vec<f64>,
    /// The instruction set that ran (`AVX-512F` or `AVX2+FMA`).
    pub isa: &'static str,
    /// Independent FMA chains per loop iteration.
    pub chains: usize,
}

impl FmaPeak {
    /// The probe as a bench line: the runs' median and best (the p99 of 20 runs is the best).
    pub fn measurement(&self) -> Measurement {
        Measurement {
            name: format!("FMA peak ({}, {} chains)", self.isa, self.chains),
            unit: "GFLOP/s",
            median: quantile(&self.runs, 0.5),
            p99: quantile(&self.runs, 0.99),
            batches: self.runs.len(),
            calls_per_batch: 1,
            note: format!("; the peak is the best run, {:.1} GFLOP/s", self.gflops),
        }
    }
}

/// Runs of the probe; the best counts, so a run interrupted by other work on a shared machine does
/// not lower the peak.
const PEAK_RUNS: usize = 20;
/// Chains of the AVX2 probe: at least FMA latency x FMA ports on either vendor (Zen 3: 4 x 2,
/// Haswell: 5 x 2), and with the two constants within the 16 ymm registers (16 chains spill).
const AVX2_CHAINS: usize = 12;
/// Chains of the AVX-512 probe: twice latency 4 x 2 ports (Skylake-SP to Sapphire Rapids). Not
/// more: with 24, LLVM kept 9 of the accumulators on the stack (a load and a store per FMA), and
/// the probe read 87-95 GFLOP/s on a Xeon whose updates ran at 116-126 (benches/README.md); with
/// 16 all stay in registers (check with `objdump -d` on `fma_chains_avx512`).
const AVX512_CHAINS: usize = 16;

/// The f32 multiply-add peak of this core: the best of [`PEAK_RUNS`] runs of independent chains
/// of vector FMAs in registers (AVX-512F where present, else AVX2 + FMA), each chain with its own
/// initial value so that the compiler cannot merge chains. `None` without FMA units.
pub fn fma_peak() -> Option<FmaPeak> {
    #[cfg(target_arch = "x86_64")]
    {
        let measure = |run: &dyn Fn(u64) -> f32, flops_per_iter: f64, isa, chains| {
            const ITERS: u64 = 400_000;
            let mut runs: Vec<f64> = (0..PEAK_RUNS)
                .map(|_| {
                    let start = Instant::now();
                    black_box(run(black_box(ITERS)));
                    flops_per_iter * ITERS as f64 / start.elapsed().as_nanos() as f64
                })
                .collect();
            runs.sort_by(f64::total_cmp);
            FmaPeak {
                gflops: *runs.last().expect("PEAK_RUNS > 0"),
                runs,
                isa,
                chains,
            }
        };
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            let run = |n| unsafe { fma_chains_avx512::<AVX512_CHAINS>(n) };
            let flops = (AVX512_CHAINS * 16 * 2) as f64;
            return Some(measure(&run, flops, "AVX-512F", AVX512_CHAINS));
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            let run = |n| unsafe { fma_chains_avx2::<AVX2_CHAINS>(n) };
            let flops = (AVX2_CHAINS * 8 * 2) as f64;
            return Some(measure(&run, flops, "AVX2+FMA", AVX2_CHAINS));
        }
    }
    None
}

/// [`fma_peak`]'s best run in GFLOP/s.
pub fn fma_peak_gflops() -> Option<f64> {
    fma_peak().map(|p| p.gflops)
}

/// `iters` rounds of `N` independent 16-lane chains `acc = acc x + y`, chain `i` starting at
/// `1 + i / 64` (distinct, so no two chains are the same value; `acc` converges to `y / (1 - x)`,
/// never denormal). Returns the sum of the chains so that none is dead.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_chains_avx512<const N: usize>(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let (x, y) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let mut acc: [__m512; N] = std::array::from_fn(|i| _mm512_set1_ps(1.0 + i as f32 / 64.0));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, x, y);
        }
    }
    acc.iter().map(|&a| _mm512_reduce_add_ps(a)).sum()
}

/// [`fma_chains_avx512`] with 8-lane AVX2 vectors.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_chains_avx2<const N: usize>(iters: u64) -> f32 {
    use std::arch::x86_64::*;
    let (x, y) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let mut acc: [__m256; N] = std::array::from_fn(|i| _mm256_set1_ps(1.0 + i as f32 / 64.0));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm256_fmadd_ps(*a, x, y);
        }
    }
    let mut lanes = [0.0_f32; 8];
    acc.iter()
        .map(|&a| {
            _mm256_storeu_ps(lanes.as_mut_ptr(), a);
            lanes.iter().sum::<f32>()
        })
        .sum()
}

/// `", X GFLOP/s (Y % of the measured P GFLOP/s FMA peak)"` for `flops` done in `ns`.
fn rate(flops: f64, ns: f64, peak: Option<f64>) -> String {
    let gflops = flops / ns;
    let of_peak = peak.map_or(String::new(), |p| {
        format!(
            " ({:.1} % of the measured {p:.1} GFLOP/s FMA peak)",
            100.0 * gflops / p
        )
    });
    format!(", {gflops:.1} GFLOP/s{of_peak}")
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
fn nn_topic() -> Vec<Measurement> {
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
    use crate::nn::gemm::{gemm, Epilogue, Kernel};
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
/// trajectories of 54 steps, up-4, or 208, up-2) with `k` in blocks of `nn::gemm::K_BLOCK`
/// (the default) and in one block, measured alternately in the same run: the ratio is what the
/// blocking buys on this machine.
fn k_blocking_measurements(peak: Option<f64>) -> Vec<Measurement> {
    use crate::nn::gemm::{gemm_in_blocks, Epilogue, Kernel, K_BLOCK};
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
        fma_peak_gflops(),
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

/// Topic `optimal`: one DP solve (transition table + bisection) of a section at its scheduled
/// time, per rule set, in milliseconds.
fn optimal_topic() -> Vec<Measurement> {
    use crate::baselines::optimal::{solve, OptimalConfig, Rules};
    let line = Line::shipped();
    let mut out = Vec::new();
    for id in ["down-4", "up-3"] {
        let section = line.section(id).expect("shipped section");
        for rules in Rules::ALL {
            let config = OptimalConfig {
                rules,
                ..OptimalConfig::default()
            };
            let mut m = measure_ns(
                &format!("optimal solve ({id}, {}, scheduled time)", rules.as_str()),
                5,
                1,
                || {
                    black_box(solve(section, line.vehicle(), &config).expect("solvable"));
                },
            );
            m.unit = "ms";
            m.median /= 1e6;
            m.p99 /= 1e6;
            out.push(m);
        }
    }
    out
}

/// Topic `shield`: one action's check, `A'` over the 21-level grid, and `lambda_S`, on the
/// states of shielded random runs.
fn shield_topic() -> Vec<Measurement> {
    use crate::shield::{Shield, ShieldConfig};
    let line = Line::shipped();
    let mut out = Vec::new();
    for id in ["up-1", "up-3"] {
        let section = line.section(id).expect("shipped section");
        let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default())
            .expect("default config is valid");
        let shield = Shield::new(&env, &ShieldConfig::default()).expect("default shield");
        let states = shielded_states(&shield, 11);
        let actions = action_stream(13, 4096);
        let mut i = 0usize;
        out.push(measure_ns(
            &format!("shield check of one action ({id})"),
            2000,
            1000,
            || {
                let s = &states[i % states.len()];
                black_box(shield.is_safe(black_box(s), actions[i & 4095]));
                i += 1;
            },
        ));
        out.push(measure_ns(
            &format!("shield A' over 21 levels ({id})"),
            500,
            200,
            || {
                let s = &states[i % states.len()];
                black_box(shield.safe_actions(black_box(s)));
                i += 1;
            },
        ));
        out.push(measure_ns(
            &format!("shield lambda_S, random actions ({id})"),
            500,
            200,
            || {
                let s = &states[i % states.len()];
                black_box(shield.decide(black_box(s), actions[i & 4095]).ok());
                i += 1;
            },
        ));
    }
    out
}

/// A measurement in nanoseconds re-expressed in microseconds.
fn in_us(m: Measurement) -> Measurement {
    Measurement {
        unit: "us",
        median: m.median / 1e3,
        p99: m.p99 / 1e3,
        ..m
    }
}

/// Topic `action`: the FMA peak probe ([`fma_peak`]), then get-action latency with the paper's SAC actor (4 x 256, untrained: the cost
/// does not depend on the weights) on `up-4`: the actor alone, the actor behind the shield
/// (`lambda_S` on the greedy action), and a triggered searching tree at its largest (21
/// candidates, width 3, depth 4 = t_up - 1; [`crate::fixtures::WorstCase`]) with the real actor as
/// proposer, once with the static-limit oracle (every branch grows: 21 x (1 + 3 + ... + 81)
/// nodes) and once with the shield as oracle (its switching rule cuts branches).
fn action_topic() -> Vec<Measurement> {
    use crate::fixtures::WorstCase;
    use crate::shield::{Shield, ShieldConfig};
    use crate::ssa::training::ObsNormalizer;
    let _ftz = crate::nn::FlushToZero::new();
    let case = WorstCase::new();
    let shield = Shield::new(&case.env, &ShieldConfig::default()).expect("default shield");
    let norm = ObsNormalizer::new(&case.env);
    let mut agent = Sac::new(SacConfig::default(), OBS_DIM, 1).expect("default SAC");
    let states = shielded_states(&shield, 11);
    let probe = fma_peak();
    let mut out: Vec<Measurement> = probe.iter().map(FmaPeak::measurement).collect();
    let peak = probe.map(|p| p.gflops);
    let mut i = 0usize;
    out.push(in_us(measure_ns(
        "get action: actor only",
        2000,
        100,
        || {
            let s = &states[i % states.len()];
            black_box(agent.greedy(&norm.observe(&s.env)));
            i += 1;
        },
    )));
    out.push(in_us(measure_ns(
        "get action: actor + shield",
        2000,
        100,
        || {
            let s = &states[i % states.len()];
            let a = f64::from(agent.greedy(&norm.observe(&s.env)));
            black_box(shield.decide(black_box(s), a).ok());
            i += 1;
        },
    )));
    out.extend(tree_measurements(&mut agent, &norm, &shield, peak));
    out
}

/// A proposer that times its inner proposer's calls and records each call's row count.
struct TimedProposer<P> {
    inner: P,
    ns: u128,
    rows: Vec<usize>,
}

impl<P: crate::ssa::searching_tree::Proposer> crate::ssa::searching_tree::Proposer
    for TimedProposer<P>
{
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[crate::sim::env::EnvState],
        width: usize,
        rng: &mut R,
        out: &mut Vec<f64>,
    ) {
        let start = Instant::now();
        self.inner.propose(states, width, rng, out);
        self.ns += start.elapsed().as_nanos();
        self.rows.push(states.len());
    }
}

/// The `action` topic's tree lines: a triggered searching tree at its largest with the static-limit
/// oracle (every branch grows) and with the shield as oracle, each followed by the share of its
/// proposer calls; then the tree's batched forward passes alone (the same row counts, one call
/// each), in GFLOP/s and as a fraction of the measured FMA peak.
fn tree_measurements(
    agent: &mut Sac,
    norm: &crate::ssa::training::ObsNormalizer,
    shield: &crate::shield::Shield,
    peak: Option<f64>,
) -> Vec<Measurement> {
    use crate::fixtures::WorstCase;
    use crate::shield::ShieldState;
    use crate::ssa::searching_tree::{search, SearchConfig, SearchRequest, StaticLimitOracle};
    use crate::ssa::AgentProposer;
    use rand_core::SeedableRng;
    let case = WorstCase::new();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let start = ShieldState {
        env: case.state,
        q: shield.monitor().initial(),
    };
    let mut cache = crate::nn::MlpCache::new();
    let mut out = Vec::new();
    let mut level_rows = Vec::new();
    for (shielded, name) in [
        (
            false,
            "get action: actor + shield + tree (21 x 3^4, static-limit oracle)",
        ),
        (
            true,
            "get action: actor + shield + tree (21 x 3^4, shield oracle)",
        ),
    ] {
        let (mut nodes, mut proposer_ms) = (0, Vec::new());
        let mut m = in_us(measure_ns(name, 100, 1, || {
            let a = f64::from(agent.greedy(&norm.observe(&case.state)));
            black_box(shield.decide(&start, a).ok());
            let mut proposer = TimedProposer {
                inner: AgentProposer {
                    agent: &mut *agent,
                    norm: *norm,
                    cache: std::mem::take(&mut cache),
                },
                ns: 0,
                rows: Vec::new(),
            };
            let outcome = if shielded {
                let request = SearchRequest::new(&case.state, start.q, &case.candidates, case.t);
                search(
                    &case.env,
                    &SearchConfig::default(),
                    shield,
                    &mut proposer,
                    &mut rng,
                    &request,
                )
            } else {
                let request = SearchRequest::new(&case.state, (), &case.candidates, case.t);
                search(
                    &case.env,
                    &SearchConfig::default(),
                    &StaticLimitOracle,
                    &mut proposer,
                    &mut rng,
                    &request,
                )
            };
            nodes = outcome.expect("the worst case has candidates").stats.nodes;
            proposer_ms.push(proposer.ns as f64 / 1e6);
            if !shielded {
                level_rows = proposer.rows;
            }
            cache = proposer.inner.cache;
        }));
        m.name = format!("{name}, {nodes} nodes");
        let timed = proposer_ms.split_off(proposer_ms.len() - m.batches);
        out.push(m);
        out.push(share_of_proposer(name, timed));
    }
    let obs = norm.observe(&case.state);
    out.push(level_forwards(agent, &obs, &level_rows, peak));
    out
}

/// The proposer's share of each timed tree (observations, the batched forwards, sampling), in ms.
fn share_of_proposer(name: &str, mut ms: Vec<f64>) -> Measurement {
    ms.sort_by(f64::total_cmp);
    Measurement {
        name: format!("{name}: its proposer calls"),
        unit: "ms",
        median: quantile(&ms, 0.5),
        p99: quantile(&ms, 0.99),
        batches: ms.len(),
        calls_per_batch: 1,
        note: String::new(),
    }
}

/// The full tree's forward passes alone: one batched policy forward per level with the level's
/// row count (`rows`, recorded from the static-limit tree), timed together; the rows are `obs`
/// (the tree's root observation) slightly perturbed.
fn level_forwards(agent: &Sac, obs: &[f32], rows: &[usize], peak: Option<f64>) -> Measurement {
    let batches: Vec<ndarray::Array2<f32>> = rows
        .iter()
        .map(|&n| ndarray::Array2::from_shape_fn((n, OBS_DIM), |(r, c)| obs[c] + r as f32 * 1e-3))
        .collect();
    let mut cache = crate::nn::MlpCache::new();
    let mut m = measure_ns("tree forward passes alone", 100, 1, || {
        for b in &batches {
            black_box(agent.greedy_batch(b.view(), &mut cache));
        }
    });
    let total: usize = rows.iter().sum();
    let flops = 2.0 * (spec_macs(OBS_DIM, &crate::agents::PAPER_HIDDEN, 2) * total) as f64;
    let shapes: Vec<String> = rows.iter().map(usize::to_string).collect();
    m.name = format!("{} ({} rows)", m.name, shapes.join(" + "));
    m.note = format!("{}; {:.3} GFLOP", rate(flops, m.median, peak), flops / 1e9);
    in_us(m)
}

/// Topic `controller`: [`crate::controller::Controller::act`] per decision over 20 whole episodes
/// on up-4 with the paper's SAC policy network (4 x 256) made to propose nearly full traction on
/// every step (its last bias at 3: `tanh(3) = 0.995`), so the shield rejects it before every
/// limit drop and the stop and the tree runs there; behind the tree (SSA-DRL) and behind the
/// shield alone (Shield-DRL), at the default 10 ms deadline. Prints median, p99 and max per
/// decision and the count of protected steps and deadline fallbacks.
fn controller_topic() -> Vec<Measurement> {
    use crate::controller::{Artifact, ChosenBy, Controller, PolicyKind, Protection, Provenance};
    use crate::nn::checkpoint::TensorStore;
    use crate::shield::{Shield, ShieldConfig};
    let _ftz = crate::nn::FlushToZero::new();
    let line = Line::shipped();
    let section = line.section("up-4").expect("shipped section");
    let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default()).expect("defaults");
    let shield_config = ShieldConfig::default();
    let shield = Shield::new(&env, &shield_config).expect("default shield");
    let agent = Sac::new(SacConfig::default(), OBS_DIM, 1).expect("default SAC");
    let mut policy = TensorStore::from_bytes(&agent.checkpoint().to_bytes().expect("bytes"))
        .expect("own bytes")
        .mlp_by_shapes("policy", crate::nn::Activation::Identity)
        .expect("SAC's policy");
    policy.layers.last_mut().expect("layers").b[0] = 3.0;
    let tree = crate::ssa::execution_search(&crate::ssa::searching_tree::SearchConfig::default());
    [Protection::Ssa, Protection::Shield]
        .into_iter()
        .map(|protection| {
            let artifact = Artifact::new(
                Line::shipped_text().to_string(),
                &shield,
                shield_config.clone(),
                EnvConfig::default(),
                protection,
                &tree,
                PolicyKind::SacPolicy,
                policy.clone(),
                Provenance::default(),
            );
            let mut controller = Controller::new(artifact).expect("a consistent artifact");
            let mut us = Vec::new();
            let (mut protected, mut fallbacks) = (0, 0);
            for _ in 0..20 {
                for step in controller.drive().expect("a safe episode") {
                    us.push(step.decision.elapsed.as_secs_f64() * 1e6);
                    protected += usize::from(step.decision.chosen_by != ChosenBy::Policy);
                    fallbacks += usize::from(step.decision.chosen_by == ChosenBy::DeadlineFallback);
                }
            }
            us.sort_by(f64::total_cmp);
            let decisions = us.len();
            Measurement {
                name: format!("controller decision ({}, up-4)", protection.as_str()),
                unit: "us",
                median: quantile(&us, 0.5),
                p99: quantile(&us, 0.99),
                batches: decisions,
                calls_per_batch: 1,
                note: format!(
                    ", max {:.1} us; {protected} of {decisions} decisions protected, {fallbacks} \
                     deadline fallbacks (10 ms)",
                    us[decisions - 1]
                ),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_use_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&[3.0], 0.99), 3.0);
    }

    #[test]
    fn ddpg_update_is_about_one_gigaflop() {
        // The estimate: ~1.0 GFLOP for DDPG, ~1.6 for a twin-Q SAC (ours adds V and V').
        let d = ddpg_update_flops(3, &[256; 4], 256);
        assert!((0.95e9..1.1e9).contains(&d), "{d}");
        let s = sac_update_flops(3, &[256; 4], 256);
        assert!((1.5e9..2.0e9).contains(&s), "{s}");
    }

    /// The probe computes what it claims: `iters` steps of `acc x + y` on every chain.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fma_probe_chains_are_independent_recurrences() {
        let chain = |i: usize, iters: u64| {
            (0..iters).fold(1.0 + i as f32 / 64.0, |a, _| a.mul_add(0.999_999, 1e-7))
        };
        let want = |n: usize, lanes: f32| (0..n).map(|i| lanes * chain(i, 50)).sum::<f32>();
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: AVX2 and FMA checked above.
            let got = unsafe { fma_chains_avx2::<AVX2_CHAINS>(50) };
            assert!((got - want(AVX2_CHAINS, 8.0)).abs() < 1e-3, "{got}");
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: AVX-512F checked above.
            let got = unsafe { fma_chains_avx512::<AVX512_CHAINS>(50) };
            assert!((got - want(AVX512_CHAINS, 16.0)).abs() < 1e-3, "{got}");
        }
    }

    #[test]
    fn fma_peak_line_names_the_isa_and_reports_the_best_run() {
        let p = FmaPeak {
            gflops: 90.0,
            runs: (71..=90).map(f64::from).collect(),
            isa: "AVX2+FMA",
            chains: 12,
        };
        let line = p.measurement().to_string();
        assert!(
            line.starts_with("FMA peak (AVX2+FMA, 12 chains) median 80.0 GFLOP/s p99 90.0 GFLOP/s"),
            "{line}"
        );
        assert!(line.contains("best run, 90.0 GFLOP/s"), "{line}");
    }
}
