//! The shield's guarantee and its parts, tested adversarially: the monitor against the direct
//! finite-prefix evaluator, property tests of shielded runs, a reduced audit, `A'` on a grid of
//! states inside `W`, and the grid game inside the analytic envelope.

use std::sync::OnceLock;

use proptest::prelude::*;
use ssa_drl::fixtures::action_stream;
use ssa_drl::shield::audit::{
    audit_section, Adversary, AuditConfig, Auditor, SectionAudit, Source,
};
use ssa_drl::shield::game::GridGame;
use ssa_drl::shield::ltl::{holds_on_prefix, Labels, Spec, N_LETTERS};
use ssa_drl::shield::{Monitor, MonitorState, Shield, ShieldConfig};
use ssa_drl::sim::env::{EnvConfig, TrainEnv};
use ssa_drl::sim::line::Line;

/// The shipped line and the default shield of each of its sections, built once.
fn shields() -> &'static (Line, Vec<Shield>) {
    static SHIELDS: OnceLock<(Line, Vec<Shield>)> = OnceLock::new();
    SHIELDS.get_or_init(|| {
        let line = Line::shipped();
        let shields = line
            .sections()
            .iter()
            .map(|s| {
                let env = TrainEnv::new(s, line.vehicle(), &EnvConfig::default()).unwrap();
                Shield::new(&env, &ShieldConfig::default()).unwrap()
            })
            .collect();
        (line, shields)
    })
}

/// Random label traces from a seeded stream: lengths 1..=16, letters over all 7 propositions.
fn random_traces(seed: u64, count: usize) -> Vec<Vec<Labels>> {
    let r = action_stream(seed, count * 17);
    let to_int = |x: f64, n: usize| (((x + 1.0) / 2.0) * n as f64) as usize % n;
    (0..count)
        .map(|t| {
            let base = t * 17;
            let len = 1 + to_int(r[base], 16);
            (0..len)
                .map(|i| Labels(to_int(r[base + 1 + i], N_LETTERS) as u8))
                .collect()
        })
        .collect()
}

fn monitor_agrees(spec_text: &str, seed: u64, count: usize) -> usize {
    let spec = Spec::parse(spec_text).unwrap();
    let monitor = Monitor::compile(&spec).unwrap();
    let formula = spec.formula();
    let mut prefixes = 0;
    for trace in random_traces(seed, count) {
        let mut q = monitor.initial();
        for n in 1..=trace.len() {
            q = monitor.step(q, trace[n - 1]);
            assert_eq!(
                !monitor.is_reject(q),
                holds_on_prefix(&formula, &trace[..n]),
                "{spec_text}: prefix {:?}",
                &trace[..n]
            );
            prefixes += 1;
        }
    }
    prefixes
}

#[test]
fn the_monitor_agrees_with_the_recursive_evaluator_on_1e5_traces() {
    let prefixes = monitor_agrees(ssa_drl::shield::DEFAULT_SPEC, 42, 100_000);
    assert!(prefixes > 500_000, "{prefixes}");
}

#[test]
fn the_monitor_agrees_on_nested_formulas() {
    for (i, spec) in [
        "G(traction -> X X !braking) & (coasting W stopped)",
        "G((braking & !stopped) -> (braking W coasting))",
        "!(traction U braking) & G(overspeed -> X X false)",
        "(above_floor R within_limit) | G(X(coasting | stopped))",
        "X G(traction -> X (coasting & X !braking))",
    ]
    .iter()
    .enumerate()
    {
        monitor_agrees(spec, 100 + i as u64, 20_000);
    }
}

#[test]
fn reduced_audit_finds_no_violation_on_any_section() {
    let (line, shields) = shields();
    let mut total = SectionAudit::default();
    for (i, (section, shield)) in line.sections().iter().zip(shields).enumerate() {
        let config = AuditConfig {
            steps: 3_000,
            seed: 7,
            speeds_per_state: 8,
            grid_cell_mps: (i % 8 == 0).then_some(0.2),
        };
        let a = audit_section(shield, section, &config).unwrap();
        assert_eq!(a.violations(), 0, "{a:?}");
        assert!(
            a.interventions > 0,
            "constant +1 must be corrected on {}",
            section.id
        );
        total.add(&a);
    }
    assert!(total.steps >= 16 * 3_000);
    assert!(total.start_states > 10_000);
}

#[test]
fn safe_actions_are_never_empty_on_a_fine_grid_inside_w() {
    let (_, shields) = shields();
    for shield in [&shields[0], &shields[11]] {
        let env = shield.env();
        let mut checked = 0;
        for k in 0..env.n_steps() {
            for q in 0..shield.monitor().n_states() {
                let q = MonitorState(q as u16);
                let top = shield.envelope().threshold_mps(k, q);
                if shield.monitor().is_reject(q) || top < 0.0 {
                    continue;
                }
                for i in 0..=200 {
                    let mut s = shield.initial_state();
                    s.env.step = k;
                    s.env.loc_m = env.step_span(k).0;
                    s.env.vel_mps = top * (f64::from(i) / 200.0);
                    s.q = q;
                    assert!(shield.in_winning_region(&s));
                    let safe = shield.safe_actions(&s);
                    assert!(
                        !safe.is_empty(),
                        "{} step {k} q{} v {}",
                        env.section_id(),
                        q.0,
                        s.env.vel_mps
                    );
                    // The witness W was computed with is among them (the construction's proof).
                    let w = shield.envelope().witness(k, q).unwrap();
                    assert!(safe.contains(&shield.grid()[w]));
                    checked += 1;
                }
            }
        }
        assert!(checked >= env.n_steps() as usize * 3 * 201, "{checked}");
    }
}

#[test]
fn the_grid_game_lies_inside_the_envelope() {
    let (_, shields) = shields();
    for shield in [&shields[0], &shields[12]] {
        let game = GridGame::solve(shield.env(), shield.monitor(), shield.grid(), 0.1);
        let mut winning = 0;
        for k in 0..shield.env().n_steps() {
            for q in 0..shield.monitor().n_states() {
                let q = MonitorState(q as u16);
                assert_eq!(game.cells_outside(shield.envelope(), k, q), 0);
                winning += game.winning_cells(k, q);
            }
        }
        // Not vacuous: the abstraction wins from rest and from most of the envelope.
        assert!(game.is_winning(0, shield.monitor().initial(), 0));
        assert!(winning > 1000, "{winning}");
        assert!(game.iterations >= 2);
    }
}

#[test]
fn the_envelope_follows_the_braking_curve_before_a_limit_drop() {
    let (line, shields) = shields();
    // up-1: 120 km/h from 240 m, 80 km/h from 1025 m.
    let section = line.section("up-1").unwrap();
    let i = line
        .sections()
        .iter()
        .position(|s| s.id == section.id)
        .unwrap();
    let shield = &shields[i];
    let env = shield.env();
    let q = shield.monitor().initial();
    let at = |x: f64| {
        let k = (0..env.n_steps())
            .rfind(|&k| env.step_span(k).0 <= x)
            .unwrap();
        shield.envelope().threshold_mps(k, q)
    };
    let limit_80 = 80.0 / 3.6;
    let limit_120 = 120.0 / 3.6;
    assert!(
        at(600.0) > limit_120 - 0.01,
        "cruise at the limit: {}",
        at(600.0)
    );
    assert!(
        at(1000.0) < limit_120 - 1.0,
        "braking towards 80 km/h: {}",
        at(1000.0)
    );
    assert!(at(1000.0) > limit_80, "{}", at(1000.0));
    assert!(at(1460.0) < 5.0, "stopping: {}", at(1460.0));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn shielded_runs_respect_the_limit_and_stop_before_the_end(
        section in 0usize..16,
        actions in prop::collection::vec(-1.0f64..=1.0, 170),
        source in 0usize..=Source::ALL.len(),
        seed in any::<u64>(),
    ) {
        let (line, shields) = shields();
        let shield = &shields[section];
        let sec = &line.sections()[section];
        let n = shield.env().n_steps() as usize;
        // The last index: proptest's own action vector; the others: the audit's adversaries.
        let adversary = Source::ALL
            .get(source)
            .map(|&src| Adversary::new(src, n, seed, shield.grid()));
        let mut s = shield.initial_state();
        let mut i = 0;
        while !s.env.done && i < actions.len() {
            let a = match &adversary {
                Some(adv) => adv.propose(shield, &s, i),
                None => actions[i],
            };
            i += 1;
            let d = shield.decide(&s, a).unwrap();
            let step = d.checked.step;
            prop_assert!(!step.overspeed);
            prop_assert!(step.next.vel_mps <= sec.speed_limit_mps(step.next.loc_m));
            prop_assert!(step.next.loc_m <= sec.length_m);
            s = d.checked.next;
        }
        // Drive to the end with the agent holding its last action, then it must be at rest.
        let hold = if adversary.is_some() { 1.0 } else { *actions.last().unwrap() };
        while !s.env.done {
            s = shield.decide(&s, hold).unwrap().checked.next;
        }
        prop_assert_eq!(s.env.vel_mps, 0.0);
        prop_assert!(s.env.loc_m <= sec.length_m);
        let mut audit = SectionAudit::default();
        match &adversary {
            Some(adv) => Auditor::new(shield, sec).drive_adversary(adv, &mut audit).unwrap(),
            None => Auditor::new(shield, sec)
                .drive_with(|_, i| Some(actions.get(i).copied().unwrap_or(hold)), &mut audit)
                .unwrap(),
        }
        prop_assert_eq!(audit.violations(), 0, "{:?}", audit);
    }
}
