//! SSA-DRL against Shield-DRL and plain DRL on `up-4` and `down-4` at a test-sized budget (two
//! hidden layers of 64, 100 training episodes, mu-hat one layer of 64):
//!
//! - safety, on one seed (fast): SSA-SAC, SSA-DDPG and Shield-DRL never overspeed in training or
//!   execution, every execution finishes the trip, every intervention is recorded with a reason;
//!   plain DRL is trained without a shield and overspeeds early;
//! - the claim of `results/reference/paper/README.md` ("SSA-DRL against Shield-DRL at a test
//!   budget"), on seeds 1-6 (`--ignored`; `.ci/run` runs it): SSA's execution protect
//!   count summed over the six seeds is at most 70 % of Shield-DRL's for each section and
//!   algorithm, and every SSA execution finishes the trip. Every seed counts: no seed is picked.
//!   One execution episode per seed, since the deployed policy and the environment are
//!   deterministic (ten episodes would be ten copies). The running-time condition (within the
//!   schedule + 30 s) does not hold at this budget and is printed, not asserted: at 100
//!   episodes SSA's executions take 144-757 s against schedules of 101-104 s; at 300
//!   (`SSA_DRL_EVIDENCE_EPISODES=300`) DDPG's take 125-138 s and SAC's 126-274 s, about where
//!   the paper's reward itself has its optimum (`results/reference/long-sections/README.md`,
//!   "What the reward asks for").
//!
//! The longer comparison is `pipelines/evidence.toml`.

use rand_chacha::ChaCha8Rng;
use rand_core::SeedableRng;
use ssa_drl::agents::{Agent, Ddpg, DdpgConfig, Sac, SacConfig};
use ssa_drl::shield::{Shield, ShieldConfig};
use ssa_drl::sim::env::{EnvConfig, TrainEnv};
use ssa_drl::sim::line::Line;
use ssa_drl::ssa::additional_actor::{ImitationConfig, ImitationParams};
use ssa_drl::ssa::training::TrainingConfig;
use ssa_drl::ssa::{run, PolicyChoice, SsaConfig, SsaRun, Variant};

const HIDDEN: [usize; 2] = [64, 64];
/// The seed of the fast safety tests (the claim test uses every seed of [`CLAIM_SEEDS`]).
const SEED: u64 = 1;
const CLAIM_SEEDS: std::ops::RangeInclusive<u64> = 1..=6;
/// SSA's summed execution protects may be at most this share of Shield-DRL's.
const CLAIM_SHARE: f64 = 0.7;
/// The paper's schedule margin (section IV.B).
const SCHEDULE_MARGIN_S: f64 = 30.0;

fn agent(algo: &str, seed: u64) -> Box<dyn Agent> {
    if algo == "sac" {
        let config = SacConfig {
            hidden: HIDDEN.to_vec(),
            batch_size: 32,
            ..SacConfig::default()
        };
        Box::new(Sac::new(config, 3, seed).unwrap())
    } else {
        let config = DdpgConfig {
            hidden: HIDDEN.to_vec(),
            batch_size: 32,
            ..DdpgConfig::default()
        };
        Box::new(Ddpg::new(config, 3, seed).unwrap())
    }
}

/// A measurement knob (the budget and reward scale of a longer run by hand); unset in CI.
fn knob<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).map_or(default, |v| {
        v.parse()
            .unwrap_or_else(|_| panic!("{name}={v} is not a valid value"))
    })
}

fn train(section: &str, algo: &str, variant: Variant) -> SsaRun {
    train_seed(section, algo, variant, SEED, 2)
}

fn train_seed(section: &str, algo: &str, variant: Variant, seed: u64, execution: u32) -> SsaRun {
    let fresh = ImitationParams::default().fresh_episode_check;
    train_with(section, algo, variant, seed, execution, fresh)
}

fn train_with(
    section: &str,
    algo: &str,
    variant: Variant,
    seed: u64,
    execution: u32,
    fresh_episode_check: bool,
) -> SsaRun {
    let line = Line::shipped();
    let env = TrainEnv::new(
        line.section(section).unwrap(),
        line.vehicle(),
        &EnvConfig::default(),
    )
    .unwrap();
    let shield = Shield::new(&env, &ShieldConfig::default()).unwrap();
    let config = SsaConfig {
        training: TrainingConfig {
            episodes: knob("SSA_DRL_EVIDENCE_EPISODES", 100),
            warmup_steps: 100,
            reward_scale: knob(
                "SSA_DRL_EVIDENCE_REWARD_SCALE",
                TrainingConfig::default().reward_scale,
            ),
            ..TrainingConfig::default()
        },
        execution_episodes: execution,
        imitation_hidden: vec![64],
        imitation: ImitationConfig::new(&ImitationParams {
            fresh_episode_check,
            every_agent_updates: knob("SSA_DRL_EVIDENCE_BC_EVERY", 1),
            ..ImitationParams::default()
        })
        .unwrap(),
        ..SsaConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut agent = agent(algo, seed);
    run(
        agent.as_mut(),
        &shield,
        variant,
        &config,
        &mut rng,
        &|| false,
        &mut |_| {},
    )
    .unwrap()
}

fn overspeed(run: &SsaRun) -> Vec<u32> {
    run.training
        .iter()
        .chain(&run.execution)
        .map(|e| e.summary.overspeed_steps)
        .collect()
}

fn execution_protects(run: &SsaRun) -> u32 {
    run.execution.iter().map(|e| e.protects).sum()
}

/// The first training episode from which mu-hat passes every later deployment check.
fn deployable_from(run: &SsaRun) -> Option<u32> {
    let last_failure = run
        .training
        .iter()
        .rposition(|e| e.deployed != PolicyChoice::MuHat);
    let first = last_failure.map_or(0, |i| i + 1);
    run.training.get(first).map(|e| e.episode)
}

#[test]
fn ssa_and_shield_never_overspeed_and_ssa_protects_less() {
    for section in ["up-4", "down-4"] {
        for algo in ["sac", "ddpg"] {
            let mut protects = Vec::new();
            for variant in [Variant::Shield, Variant::Ssa] {
                let r = train(section, algo, variant);
                let o = overspeed(&r);
                assert!(
                    o.iter().all(|&n| n == 0),
                    "{section} {algo} {variant:?}: {o:?}"
                );
                // A protect count means something only for a trip that ends at the stop.
                assert!(
                    r.execution
                        .iter()
                        .all(|e| e.summary.stopped && !e.summary.truncated),
                    "{section} {algo} {variant:?}: an execution episode did not finish"
                );
                for e in r.training.iter().chain(&r.execution) {
                    assert_eq!(e.protects as usize, e.interventions.len());
                    assert!(e.interventions.iter().all(|i| !i.reason.is_empty()));
                }
                let per_episode: Vec<(u32, f64)> = r
                    .execution
                    .iter()
                    .map(|e| (e.protects, e.summary.running_time_s.round()))
                    .collect();
                let training: u32 = r.training.iter().map(|e| e.protects).sum();
                let deployable = match variant {
                    Variant::Ssa => {
                        format!(", mu-hat deployable from episode {:?}", deployable_from(&r))
                    }
                    _ => String::new(),
                };
                eprintln!(
                    "{section} {algo} {variant:?}: execution (protects, running time s) \
                     {per_episode:?}, training protects {training}{deployable}"
                );
                if variant == Variant::Ssa {
                    // The additional actor does its job: it passed the check and executed.
                    assert!(r.imitation_deployed, "{section} {algo}: {:?}", r.imitation);
                    assert!(r
                        .execution
                        .iter()
                        .all(|e| e.deployed == PolicyChoice::MuHat));
                    assert!(deployable_from(&r).is_some());
                } else {
                    assert!(r.imitation.is_none());
                    assert!(r
                        .execution
                        .iter()
                        .all(|e| e.deployed == PolicyChoice::Actor));
                }
                protects.push(execution_protects(&r));
            }
            eprintln!("{section} {algo}: execution protects shield, ssa {protects:?}");
        }
    }
}

#[test]
#[ignore = "the claim over six seeds: 48 trainings, minutes; .ci/run runs it"]
fn ssa_protects_at_most_70_percent_of_shield_over_six_seeds() {
    let line = Line::shipped();
    let mut failures = Vec::new();
    for section in ["up-4", "down-4"] {
        let schedule_s = line.section(section).unwrap().scheduled_time_s;
        for algo in ["sac", "ddpg"] {
            let (mut shield, mut ssa, mut on_time) = (0u32, 0u32, 0usize);
            for seed in CLAIM_SEEDS {
                let sh = train_seed(section, algo, Variant::Shield, seed, 1);
                let fresh = knob(
                    "SSA_DRL_EVIDENCE_FRESH_EPISODE",
                    ImitationParams::default().fresh_episode_check,
                );
                let ss = train_with(section, algo, Variant::Ssa, seed, 1, fresh);
                let time_s = ss.execution[0].summary.running_time_s;
                assert!(
                    ss.execution[0].summary.stopped,
                    "{section} {algo} seed {seed}"
                );
                let met = time_s <= schedule_s + SCHEDULE_MARGIN_S;
                eprintln!(
                    "{section} {algo} seed {seed}: execution protects shield {}, ssa {}; ssa \
                     running time {time_s:.1} s (schedule {schedule_s:.1} s), mu-hat deployed {}",
                    execution_protects(&sh),
                    execution_protects(&ss),
                    ss.imitation_deployed
                );
                shield += execution_protects(&sh);
                ssa += execution_protects(&ss);
                on_time += usize::from(met);
            }
            let seeds = CLAIM_SEEDS.count();
            eprintln!(
                "{section} {algo}: summed over seeds 1-{seeds}: ssa {ssa} vs shield {shield}; \
                 ssa on time on {on_time} of {seeds} seeds"
            );
            if f64::from(ssa) > CLAIM_SHARE * f64::from(shield) {
                failures.push(format!(
                    "{section} {algo}: ssa {ssa} > 70 % of shield {shield}"
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn plain_drl_is_not_protected_and_overspeeds_early() {
    let mut early_overspeed = 0;
    for section in ["up-4", "down-4"] {
        for algo in ["sac", "ddpg"] {
            let r = train(section, algo, Variant::Drl);
            assert!(r.training.iter().all(|e| e.protects == 0));
            let o = overspeed(&r);
            eprintln!("{section} {algo} drl: overspeed steps per episode {o:?}");
            early_overspeed += r.training[..4]
                .iter()
                .map(|e| e.summary.overspeed_steps)
                .sum::<u32>();
        }
    }
    // Unshielded exploration hits the limit within the first four episodes.
    assert!(early_overspeed > 0);
}

#[test]
fn a_run_is_determined_by_its_seeds() {
    let a = train("up-4", "sac", Variant::Ssa);
    let b = train("up-4", "sac", Variant::Ssa);
    let key = |r: &SsaRun| {
        r.training
            .iter()
            .chain(&r.execution)
            .map(|e| (e.summary, e.protects, e.interventions.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(key(&a), key(&b));
    assert_eq!(a.imitation_deployed, b.imitation_deployed);
}

/// The fresh-episode confirmation runs only where the check passed, vetoes mu-hat exactly when
/// its own noise-free episode does not finish or the actor's finishes with fewer protects at no
/// loss of return, and the execution it then runs is that fresh episode (both deterministic).
#[test]
fn the_fresh_episode_check_confirms_or_vetoes_mu_hat_on_its_own_episode() {
    let mut outcomes = Vec::new();
    for (section, algo) in [("up-4", "ddpg"), ("down-4", "sac")] {
        let plain = train_with(section, algo, Variant::Ssa, SEED, 1, false);
        let r = train_with(section, algo, Variant::Ssa, SEED, 1, true);
        // The confirmation comes after training: training is the same episode for episode.
        assert_eq!(plain.training.len(), r.training.len());
        for (a, b) in plain.training.iter().zip(&r.training) {
            assert_eq!((a.summary, a.protects), (b.summary, b.protects));
        }
        let passed = r.imitation.as_ref().is_some_and(|c| c.deploy);
        assert_eq!(r.fresh_episode.is_some(), passed, "{section} {algo}");
        if let Some(f) = r.fresh_episode {
            let dominated = f.actor.finished
                && f.actor.protects < f.mu_hat.protects
                && f.actor.return_ >= f.mu_hat.return_;
            assert_eq!(f.deploy, f.mu_hat.finished && !dominated);
            assert_eq!(r.imitation_deployed, f.deploy);
            let executed = &r.execution[0];
            let expected = if f.deploy { f.mu_hat } else { f.actor };
            assert_eq!(
                (executed.protects, executed.summary.return_),
                (expected.protects, expected.return_),
                "{section} {algo}: {f:?}"
            );
            outcomes.push(format!("{section} {algo}: {f:?}"));
        }
    }
    eprintln!("{outcomes:#?}");
    assert!(
        !outcomes.is_empty(),
        "the check passed on no cell: nothing was confirmed"
    );
}
