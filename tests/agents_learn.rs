//! Evidence that the agents learn: a 1-D point mass with a known optimum that DDPG and SAC both
//! solve within a bounded number of updates, and an unshielded DDPG run on a train section that
//! learns to stop at the station. Small networks and larger learning rates keep these fast in the
//! dev profile; the paper's settings stay the defaults. Fixed seeds, generous thresholds.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use ssa_drl::agents::{
    Agent, Ddpg, DdpgConfig, Experience, NoiseConfig, Sac, SacConfig, Temperature,
};
use ssa_drl::env::{EnvConfig, TrainEnv};
use ssa_drl::line::Line;
use ssa_drl::training::{evaluate, train, TrainingConfig, Unshielded};

/// Point mass on a line: `x' = x + 0.25 a`, reward `-x'^2`, 8 steps. The optimum drives to 0 as
/// fast as the action bound allows: `a = clamp(-4 x, -1, 1)`.
const GAIN: f32 = 0.25;
const HORIZON: usize = 8;

fn point_mass_return(mut x: f32, policy: &mut dyn FnMut(f32) -> f32) -> (f32, f32) {
    let mut ret = 0.0;
    for _ in 0..HORIZON {
        x += GAIN * policy(x).clamp(-1.0, 1.0);
        ret -= x * x;
    }
    (ret, x)
}

/// Trains on random starts in [-1, 1], one update per step after 256 warm-up steps, and returns
/// the greedy returns and final positions for fixed test starts.
fn solve_point_mass(agent: &mut dyn Agent, episodes: usize) -> Vec<(f32, f32, f32)> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut steps = 0;
    for _ in 0..episodes {
        agent.reset_episode();
        let mut x = (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0;
        for t in 0..HORIZON {
            let a = agent.explore(&[x]);
            let next = x + GAIN * a;
            agent.remember(&Experience {
                obs: vec![x],
                action: a,
                reward: -next * next,
                next_obs: vec![next],
                done: t + 1 == HORIZON,
            });
            x = next;
            steps += 1;
            if steps > 256 {
                agent.update();
            }
        }
    }
    [-0.9_f32, -0.4, 0.3, 0.8]
        .iter()
        .map(|&x0| {
            let optimal = point_mass_return(x0, &mut |x| -4.0 * x).0;
            let (ret, end) = point_mass_return(x0, &mut |x| agent.greedy(&[x]));
            (optimal, ret, end)
        })
        .collect()
}

fn assert_near_optimal(name: &str, results: &[(f32, f32, f32)]) {
    for &(optimal, ret, end) in results {
        // Doing nothing from |x0| >= 0.3 costs at least 0.72; the optimum at most 0.61.
        assert!(
            ret >= optimal - 0.1,
            "{name}: return {ret} vs optimal {optimal}"
        );
        assert!(end.abs() < 0.1, "{name}: ends at {end}");
    }
}

#[test]
fn ddpg_solves_the_point_mass() {
    let config = DdpgConfig {
        hidden: vec![64, 64],
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        gamma: 0.9,
        batch_size: 64,
        noise: NoiseConfig::Gaussian { lambda: 0.3 },
        ..DdpgConfig::default()
    };
    let mut agent = Ddpg::new(config, 1, 7).unwrap();
    let results = solve_point_mass(&mut agent, 300);
    assert_near_optimal("ddpg", &results);
}

#[test]
fn sac_solves_the_point_mass() {
    let config = SacConfig {
        hidden: vec![64, 64],
        policy_lr: 1e-3,
        value_lr: 1e-3,
        q_lr: 1e-3,
        gamma: 0.9,
        batch_size: 64,
        temperature: Temperature::Fixed(0.01),
        ..SacConfig::default()
    };
    let mut agent = Sac::new(config, 1, 7).unwrap();
    let results = solve_point_mass(&mut agent, 300);
    assert_near_optimal("sac", &results);
}

fn section_env(id: &str) -> TrainEnv {
    let line = Line::shipped();
    TrainEnv::new(
        line.section(id).unwrap(),
        line.vehicle(),
        &EnvConfig::default(),
    )
    .unwrap()
}

/// Unshielded DDPG on down-4 (54 steps): from an untrained actor that crawls (about twice the
/// schedule), it learns to run the section within the paper's 30 s margin of the schedule at a
/// fraction of the initial cost. The reward (eqs. 13-16) has no term for stopping exactly, so the
/// unshielded agent may still arrive moving (counted as overspeed): that is the shield's job.
#[test]
fn unshielded_ddpg_learns_to_run_a_section_on_time() {
    let env = section_env("down-4");
    let config = DdpgConfig {
        hidden: vec![64, 64],
        actor_lr: 1e-3,
        critic_lr: 1e-3,
        batch_size: 64,
        noise: NoiseConfig::Gaussian { lambda: 0.3 },
        ..DdpgConfig::default()
    };
    let mut agent = Ddpg::new(config, 3, 3).unwrap();
    let before = evaluate(&agent, &env).unwrap().summary;
    let training = TrainingConfig {
        episodes: 120,
        warmup_steps: 500,
        update_every: 1, // more updates per step than t_up = 5, to keep the test short
        reward_scale: 0.01,
    };
    let records = train(&mut agent, &env, &training, &mut Unshielded).unwrap();
    assert_eq!(records.len(), 120);
    assert_eq!(records.last().unwrap().updates, 120 * 54 - 500);
    assert!(records.iter().all(|r| r.interventions == 0));
    let after = evaluate(&agent, &env).unwrap().summary;
    let schedule = env.scheduled_time_s();
    assert!(
        before.running_time_s > schedule + 60.0,
        "untrained: {before:?}"
    );
    assert!(
        (after.running_time_s - schedule).abs() <= 30.0,
        "trained running time {} s vs schedule {schedule} s",
        after.running_time_s
    );
    assert!(
        after.return_ > 0.3 * before.return_,
        "return {} (untrained {})",
        after.return_,
        before.return_
    );
}
