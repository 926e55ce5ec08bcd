//! Criterion guard for the environment step (the same work as `ssa-drl bench env`).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use ssa_drl::fixtures::action_stream;
use ssa_drl::sim::env::{EnvConfig, TrainEnv};
use ssa_drl::sim::line::Line;

fn env_step(c: &mut Criterion) {
    let line = Line::shipped();
    let section = line.section("up-3").unwrap();
    let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default()).unwrap();
    let actions = action_stream(7, 4096);
    let mut state = env.initial_state();
    let mut i = 0usize;
    c.bench_function("env step up-3 random actions", |b| {
        b.iter(|| {
            let step = env
                .transition(black_box(&state), actions[i & 4095])
                .unwrap();
            i += 1;
            state = if step.next.done {
                env.initial_state()
            } else {
                step.next
            };
            black_box(step)
        })
    });
}

criterion_group!(benches, env_step);
criterion_main!(benches);
