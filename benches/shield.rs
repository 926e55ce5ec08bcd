//! Criterion guard for the shield (the same work as `ssa-drl bench shield`).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use ssa_drl::fixtures::action_stream;
use ssa_drl::shield::audit::shielded_states;
use ssa_drl::shield::{Shield, ShieldConfig};
use ssa_drl::sim::env::{EnvConfig, TrainEnv};
use ssa_drl::sim::line::Line;

fn shield(c: &mut Criterion) {
    let line = Line::shipped();
    let section = line.section("up-3").unwrap();
    let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default()).unwrap();
    let shield = Shield::new(&env, &ShieldConfig::default()).unwrap();
    let states = shielded_states(&shield, 11);
    let actions = action_stream(13, 4096);
    let mut i = 0usize;
    c.bench_function("shield check one action up-3", |b| {
        b.iter(|| {
            i += 1;
            black_box(shield.is_safe(black_box(&states[i % states.len()]), actions[i & 4095]))
        })
    });
    c.bench_function("shield A' 21 levels up-3", |b| {
        b.iter(|| {
            i += 1;
            black_box(shield.safe_actions(black_box(&states[i % states.len()])))
        })
    });
}

criterion_group!(benches, shield);
criterion_main!(benches);
