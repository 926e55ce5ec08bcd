//! Criterion guard for the searching tree at its largest (the worst case: 21 candidates,
//! width 3, depth 4 on up-4) with the cheapest proposer, so the time is the tree's own: roll-outs,
//! oracle calls, bookkeeping and `eq:treereturn`. The real actor's forward passes come on top.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use ssa_drl::fixtures::WorstCase;
use ssa_drl::ssa::searching_tree::{
    search, SearchConfig, SearchRequest, StaticLimitOracle, UniformProposer,
};

fn worst_case_tree(c: &mut Criterion) {
    let w = WorstCase::new();
    let request = SearchRequest::new(&w.state, (), &w.candidates, w.t);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    c.bench_function("search tree 21x3^4 up-4 uniform proposer", |b| {
        b.iter(|| {
            let out = search(
                &w.env,
                &SearchConfig::default(),
                &StaticLimitOracle,
                &mut UniformProposer,
                &mut rng,
                black_box(&request),
            )
            .unwrap();
            black_box(out)
        })
    });
}

criterion_group!(benches, worst_case_tree);
criterion_main!(benches);
