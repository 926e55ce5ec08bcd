//! Analytic checks of the distance-stepped environment against textbook kinematics, and property
//! tests that no action sequence breaks its invariants.

use crate::common;

use common::flat_line;
use proptest::prelude::*;
use ssa_drl::sim::env::{EnvConfig, EnvState, Mode, TrainEnv};
use ssa_drl::sim::episode::run_episode;
use ssa_drl::sim::line::Line;

fn flat_env(length_m: f64, limit_kmh: f64, dx_m: f64) -> TrainEnv {
    let line = flat_line(length_m, limit_kmh, dx_m);
    TrainEnv::new(&line.sections()[0], line.vehicle(), &EnvConfig::default()).unwrap()
}

#[test]
fn constant_force_on_flat_straight_track_follows_v2_equals_2ax() {
    let env = flat_env(2000.0, 199.0, 25.0);
    let u = 0.5;
    let a = u * 409.0 / 337.8;
    let mut state = env.initial_state();
    for _ in 0..20 {
        let step = env.transition(&state, u).unwrap();
        assert!((step.accel_mps2 - a).abs() < 1e-12);
        let x = step.next.loc_m;
        let v = step.next.vel_mps;
        assert!(
            (v * v - 2.0 * a * x).abs() < 1e-9 * (1.0 + v * v),
            "at {x} m"
        );
        // Time under constant acceleration from rest: x = a t^2 / 2.
        let t = (2.0 * x / a).sqrt();
        assert!((step.next.time_s - t).abs() < 1e-9, "at {x} m");
        state = step.next;
    }
}

#[test]
fn full_braking_removes_speed_squared_linearly_with_distance() {
    let env = flat_env(3000.0, 199.0, 20.0);
    let b = 379.75 / 337.8;
    let v0 = 30.0;
    let mut state = EnvState {
        step: 10,
        loc_m: 200.0,
        vel_mps: v0,
        time_s: 50.0,
        accel_mps2: 0.0,
        mode: Mode::Coasting,
        done: false,
    };
    // Braking distance v0^2 / 2b = 400.3 m: check the 20 full steps before the floor.
    for n in 1..=20 {
        let step = env.transition(&state, -1.0).unwrap();
        let expected = v0 * v0 - 2.0 * b * 20.0 * n as f64;
        assert!(
            (step.next.vel_mps.powi(2) - expected).abs() < 1e-9,
            "after {n} steps"
        );
        state = step.next;
    }
    assert!(state.vel_mps < 1.0, "{}", state.vel_mps);
}

#[test]
fn energy_is_force_times_distance_over_the_efficiency_chain() {
    let env = flat_env(2000.0, 199.0, 25.0);
    let chain = 0.9702 * 0.96 * 0.97;
    let episode = run_episode(&env, |s| if s.loc_m < 500.0 { 0.5 } else { 0.0 }).unwrap();
    let traction_m: f64 = episode
        .transitions
        .iter()
        .filter(|t| t.step.mode == Mode::Traction)
        .map(|t| t.step.distance_m)
        .sum();
    assert_eq!(traction_m, 500.0);
    let expected = 0.5 * 409.0 * traction_m / 3600.0 / (0.927 * chain);
    assert!((episode.summary.energy_traction_kwh - expected).abs() < 1e-9);
}

#[test]
fn regenerated_energy_is_braking_work_times_the_efficiency_chain() {
    let env = flat_env(3000.0, 199.0, 20.0);
    let state = EnvState {
        step: 10,
        loc_m: 200.0,
        vel_mps: 30.0,
        time_s: 50.0,
        accel_mps2: 0.0,
        mode: Mode::Coasting,
        done: false,
    };
    let step = env.transition(&state, -0.5).unwrap();
    let chain = 0.9702 * 0.96 * 0.97;
    let expected = 0.5 * 379.75 * 20.0 / 3600.0 * 0.97 * chain;
    assert!((step.energy_regen_kwh - expected).abs() < 1e-12);
    assert_eq!(step.energy_traction_kwh, 0.0);
}

#[test]
fn arriving_at_the_stopping_point_moving_is_an_overrun() {
    let env = flat_env(200.0, 80.0, 50.0);
    let episode = run_episode(&env, |_| 0.3).unwrap();
    let last = episode.transitions.last().unwrap().step;
    assert!(last.terminal && last.overspeed && last.next.vel_mps > 0.0);
    assert!(!episode.summary.stopped);
}

#[test]
fn exceeding_a_limit_inside_a_step_is_overspeed() {
    // The limit drops from 100 to 30 km/h at 1010 m, inside the step [1000, 1050].
    let text = common::IDEAL_VEHICLE;
    let line = Line::parse(
        &format!(
            "default_dx_m = 50.0\n{text}\n[[section]]\nid = \"up-1\"\npaper_section = 1\ndirection = \"up\"\nfrom = \"A\"\nto = \"B\"\nlength_m = 2000\nscheduled_time_s = 200.0\nspeed_limit_kmh = [[0, 100], [1010, 30], [2000, 0]]\ngradient_permille = [[0, 0]]\ncurve_radius_m = [[0, 0]]\n"
        ),
        std::path::Path::new("drop.toml"),
    )
    .unwrap();
    let env = TrainEnv::new(&line.sections()[0], line.vehicle(), &EnvConfig::default()).unwrap();
    // Enter at 12 m/s braking fully: 5.6 m/s at 1050 m (under 30 km/h = 8.33 m/s), but 11.0 m/s
    // at 1010 m, where the lower limit starts.
    let state = EnvState {
        step: 20,
        loc_m: 1000.0,
        vel_mps: 12.0,
        time_s: 100.0,
        accel_mps2: 0.0,
        mode: Mode::Coasting,
        done: false,
    };
    let step = env.transition(&state, -1.0).unwrap();
    assert!(step.next.vel_mps < 30.0 / 3.6, "ends under the new limit");
    assert!(step.overspeed, "but passes 1010 m above it");
    assert!((step.limit_mps - 30.0 / 3.6).abs() < 1e-12);
}

fn shipped_env(index: usize, dx: Option<f64>) -> TrainEnv {
    let line = Line::shipped();
    let section = &line.sections()[index % line.sections().len()];
    let config = EnvConfig {
        dx_m: dx,
        ..EnvConfig::default()
    };
    TrainEnv::new(section, line.vehicle(), &config).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// No action sequence produces NaN, a negative speed, time running backwards, or an episode
    /// longer than the section's step count.
    #[test]
    fn any_action_sequence_keeps_the_state_physical(
        section in 0usize..16,
        dx in prop::option::of(5.0f64..80.0),
        actions in prop::collection::vec(-1.0f64..=1.0, 1..400),
    ) {
        let env = shipped_env(section, dx);
        let mut state = env.initial_state();
        let mut i = 0;
        while !state.done {
            let step = env.transition(&state, actions[i % actions.len()]).unwrap();
            i += 1;
            let n = step.next;
            for value in [n.loc_m, n.vel_mps, n.time_s, step.dt_s, step.reward.total, step.energy_traction_kwh, step.energy_regen_kwh, step.jerk_mps3] {
                prop_assert!(value.is_finite(), "non-finite value at step {}", state.step);
            }
            prop_assert!(n.vel_mps >= 0.0);
            prop_assert!(n.time_s >= state.time_s);
            prop_assert!(n.loc_m >= state.loc_m && n.loc_m <= env.length_m() + 1e-9);
            prop_assert!(step.energy_traction_kwh >= 0.0 && step.energy_regen_kwh >= 0.0);
            prop_assert!(step.accel_mps2.abs() <= 1.2 + 1e-12);
            if n.vel_mps > 0.0 && !step.terminal {
                prop_assert!(n.time_s > state.time_s, "time must advance while moving");
                prop_assert!(n.vel_mps >= env.speed_floor_mps() - 1e-12);
            }
            prop_assert!(i as u32 <= env.n_steps());
            state = n;
        }
        prop_assert_eq!(i as u32, env.n_steps());
    }
}
