//! Low speeds (issue 21): the speed floor, the creep label and the switching clauses near rest.
//!
//! The scenario of the issue: Shield-SAC on up-3 braked at step 131 from 12 km/h to the floor
//! in mid-route (limit 140 km/h) and asked for traction; `G(braking -> X !traction)` forced a
//! coasting step at the floor, 40 m at 1 km/h, 145 s. With the creep exemption (the default) the
//! changeover is direct; with `creep_speed_kmh = 0` or the strict spec it is the old behaviour.

use ssa_drl::shield::ltl::STRICT_SWITCHING_SPEC;
use ssa_drl::shield::{Shield, ShieldConfig, ShieldState, Verdict};
use ssa_drl::sim::env::{EnvConfig, EnvState, Mode, TrainEnv};
use ssa_drl::sim::line::Line;
use ssa_drl::sim::units::kmh_to_mps;

fn shield_with(section: &str, env: &EnvConfig, spec: Option<&str>) -> Shield {
    let line = Line::shipped();
    let env = TrainEnv::new(line.section(section).unwrap(), line.vehicle(), env).unwrap();
    let mut config = ShieldConfig::default();
    if let Some(spec) = spec {
        config.spec = spec.to_string();
    }
    Shield::new(&env, &config).unwrap()
}

/// Mid-route on up-3 at `kmh`, after a coasting step, the monitor in its initial state.
fn cruising(shield: &Shield, step: u32, kmh: f64) -> ShieldState {
    let (x0, _) = shield.env().step_span(step);
    ShieldState {
        env: EnvState {
            step,
            loc_m: x0,
            vel_mps: kmh_to_mps(kmh),
            time_s: 200.0,
            accel_mps2: 0.0,
            mode: Mode::Coasting,
            done: false,
        },
        q: shield.initial_state().q,
    }
}

/// Brakes fully from `kmh` at step 131, then asks for traction 0.6: (braking step, decision).
fn brake_then_traction(
    shield: &Shield,
    kmh: f64,
) -> (ssa_drl::sim::env::Step, ssa_drl::shield::Shielded) {
    let s = cruising(shield, 131, kmh);
    let braked = shield.decide(&s, -1.0).unwrap();
    assert!(
        braked.intervention.is_none(),
        "braking at {kmh} km/h is safe"
    );
    let step = braked.checked.step;
    (step, shield.decide(&braked.checked.next, 0.6).unwrap())
}

#[test]
fn braking_to_the_floor_then_traction_is_a_direct_changeover() {
    let shield = shield_with("up-3", &EnvConfig::default(), None);
    let (braked, d) = brake_then_traction(&shield, 12.0);
    let floor = shield.env().speed_floor_mps();
    assert!(
        (braked.next.vel_mps - floor).abs() < 1e-9,
        "cut back to the floor"
    );
    assert!(shield
        .labels(&braked)
        .contains(ssa_drl::shield::Prop::Creep));
    assert!(d.intervention.is_none(), "{:?}", d.intervention);
    assert_eq!(d.checked.step.mode, Mode::Traction);
    // 40 m of traction 0.6 from 1 km/h (uphill there): about 10 s, not 145 s.
    assert!(d.checked.step.dt_s < 15.0, "{}", d.checked.step.dt_s);
    assert!(shield.in_winning_region(&d.checked.next));
}

#[test]
fn without_the_exemption_the_floor_step_lasts_dx_over_the_floor() {
    for (env, spec) in [
        (
            EnvConfig {
                creep_speed_kmh: 0.0,
                ..EnvConfig::default()
            },
            None,
        ),
        (EnvConfig::default(), Some(STRICT_SWITCHING_SPEC)),
    ] {
        let shield = shield_with("up-3", &env, spec);
        let (_, d) = brake_then_traction(&shield, 12.0);
        let iv = d
            .intervention
            .expect("traction right after braking is replaced");
        assert!(matches!(iv.verdict, Verdict::Violates { .. }));
        assert!(iv.clause_text.contains("braking"), "{}", iv.clause_text);
        let step = d.checked.step;
        assert_ne!(step.mode, Mode::Traction);
        let (_, dx) = shield.env().step_span(131 + 1);
        let at_floor = dx / shield.env().speed_floor_mps();
        assert!(step.dt_s > 0.95 * at_floor, "{} vs {at_floor}", step.dt_s);
    }
}

#[test]
fn at_line_speed_the_switching_clauses_still_apply() {
    let shield = shield_with("up-3", &EnvConfig::default(), None);
    for kmh in [40.0, 60.0, 100.0] {
        let (braked, d) = brake_then_traction(&shield, kmh);
        assert!(braked.next.vel_mps > shield.env().creep_speed_mps());
        let iv = d
            .intervention
            .expect("traction right after braking is replaced");
        assert_eq!(iv.clause_text, "G(braking & !creep -> X !traction)");
        assert_eq!(d.checked.step.mode, Mode::Coasting);
    }
    // Braking right after traction: replaced too.
    for kmh in [30.0, 50.0, 70.0] {
        let s = cruising(&shield, 40, kmh);
        let t = shield.decide(&s, 0.5).unwrap();
        assert!(t.intervention.is_none() && t.checked.step.mode == Mode::Traction);
        let b = shield.decide(&t.checked.next, -0.5).unwrap();
        let iv = b
            .intervention
            .expect("braking right after traction is replaced");
        assert_eq!(
            iv.clause_text, "G(traction & !creep -> X !braking)",
            "{kmh} km/h"
        );
    }
}

/// The exemption only adds choices at creep speed: `W` (every `S_k(q)`, as a sorted set per step)
/// is the strict spec's.
#[test]
fn the_creep_exemption_leaves_the_winning_region_unchanged() {
    for section in ["up-3", "down-2", "up-7"] {
        let default = shield_with(section, &EnvConfig::default(), None);
        let strict = shield_with(section, &EnvConfig::default(), Some(STRICT_SWITCHING_SPEC));
        let thresholds = |sh: &Shield, k: u32| {
            let mut v: Vec<u64> = (0..sh.monitor().n_states())
                .map(|q| {
                    sh.envelope()
                        .threshold_mps(k, ssa_drl::shield::MonitorState(q as u16))
                })
                .filter(|t| t.is_finite() && *t >= 0.0)
                .map(f64::to_bits)
                .collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        for k in 0..default.env().n_steps() {
            assert_eq!(
                thresholds(&default, k),
                thresholds(&strict, k),
                "{section} step {k}"
            );
        }
    }
}

#[test]
fn creep_is_a_mid_route_label() {
    let line = Line::shipped();
    let env = TrainEnv::new(
        line.section("up-4").unwrap(),
        line.vehicle(),
        &EnvConfig::default(),
    )
    .unwrap();
    let mut s = env.initial_state();
    // Full traction from rest ends the first step well above 10 km/h: no creep.
    let first = env.transition(&s, 1.0).unwrap();
    assert!(!env.creeps(&first));
    // A gentle start ends it below: creep.
    let gentle = env.transition(&s, 0.02).unwrap();
    assert!(
        gentle.next.vel_mps <= env.creep_speed_mps(),
        "{}",
        gentle.next.vel_mps
    );
    assert!(env.creeps(&gentle));
    // The terminal step stops: at rest is not creeping.
    while !s.done {
        let a = if s.step + 1 == env.n_steps() {
            -1.0
        } else {
            0.3
        };
        let step = env.transition(&s, a).unwrap();
        if step.terminal {
            assert!(!env.creeps(&step));
        }
        s = step.next;
    }
}
