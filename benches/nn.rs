//! Criterion guards for the networks (the same work as `ssa-drl bench nn`): one DDPG and one SAC
//! update with the paper's 4x256 networks and batch 256, and the actor's batch-1 forward.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use ssa_drl::bench::filled_agent;

fn updates(c: &mut Criterion) {
    let mut group = c.benchmark_group("nn");
    group.sample_size(20);
    for algorithm in ["ddpg", "sac"] {
        let mut agent = filled_agent(algorithm, 10_000);
        group.bench_function(format!("{algorithm} update batch 256 4x256"), |b| {
            b.iter(|| black_box(agent.update()))
        });
    }
    group.finish();
    let agent = filled_agent("ddpg", 1);
    let obs = [0.3_f32, 0.5, 0.2];
    c.bench_function("ddpg actor forward batch 1 4x256", |b| {
        b.iter(|| black_box(agent.greedy(black_box(&obs))))
    });
}

criterion_group!(benches, updates);
criterion_main!(benches);
