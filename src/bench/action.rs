//! Topic `action`: get-action latency of the paper's SAC actor alone, behind the shield, and
//! behind the searching tree at its largest (Algorithm 1, `alg:searchingtree`), with the share of
//! the tree's time its proposer's batched forward passes take.

use std::hint::black_box;
use std::time::Instant;

use super::nn::spec_macs;
use super::peak::{fma_peak, FmaPeak};
use super::{in_us, measure_ns, quantile, rate, Measurement};
use crate::agents::{Agent, Sac, SacConfig};
use crate::observation::OBS_DIM;
use crate::shield::audit::shielded_states;

/// Topic `action`: the FMA peak probe ([`fma_peak`]), then get-action latency with the paper's SAC actor (4 x 256, untrained: the cost
/// does not depend on the weights) on `up-4`: the actor alone, the actor behind the shield
/// (`lambda_S` on the greedy action), and a triggered searching tree at its largest (21
/// candidates, width 3, depth 4 = t_up - 1; [`crate::fixtures::WorstCase`]) with the real actor as
/// proposer, once with the static-limit oracle (every branch grows: 21 x (1 + 3 + ... + 81)
/// nodes) and once with the shield as oracle (its switching rule cuts branches).
pub(super) fn action_topic() -> Vec<Measurement> {
    use crate::fixtures::WorstCase;
    use crate::observation::ObsNormalizer;
    use crate::shield::{Shield, ShieldConfig};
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
    norm: &crate::observation::ObsNormalizer,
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
