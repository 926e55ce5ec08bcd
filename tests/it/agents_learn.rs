//! Evidence that the agents learn: a 1-D point mass with a known optimum that DDPG and SAC both
//! solve within a bounded number of updates. Small networks and larger learning rates keep these
//! fast in the dev profile; the paper's settings stay the defaults. Fixed seeds, generous
//! thresholds. Learning on the train sections, through Algorithm 2 itself, is
//! `tests/it/ssa_evidence.rs`.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use ssa_drl::agents::{
    Agent, Ddpg, DdpgConfig, Experience, NoiseConfig, Sac, SacConfig, Temperature,
};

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
        actor_lr: 1e-3,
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
