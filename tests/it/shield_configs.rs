//! The shield's guarantee across configurations, not only the default: distance step (the
//! paper's step counts, 10 m, 100 m), action levels (5, 21, 41), both replacement rules, three
//! specifications in the safety fragment (the paper's; without the switching clauses; two steps
//! between traction and braking) and two lines (the shipped limits; every limit 10 km/h lower, a
//! tighter margin the spec language cannot state). Under every configuration and adversary:
//! no step over the static limit (the environment's flag and the audit's independent check at
//! both ends and every breakpoint), no clause violated (the executed labels through the direct
//! recursive LTL evaluator), every visited state inside `W` with `A'` non-empty, the run ends at
//! rest; and from states sampled inside `W` every action level proposed to the shield executes a
//! step under the limit, accepted by the monitor, into `W`.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use proptest::prelude::*;
use ssa_drl::shield::audit::{
    independent_labels, limit_excess_mps, Adversary, Auditor, SectionAudit, Source,
};
use ssa_drl::shield::{MonitorState, Replacement, Shield, ShieldConfig, ShieldState, DEFAULT_SPEC};
use ssa_drl::sim::env::{EnvConfig, EnvState, TrainEnv};
use ssa_drl::sim::line::{Line, Section};

const DX_M: [Option<f64>; 3] = [None, Some(10.0), Some(100.0)];
const LEVELS: [u32; 3] = [5, 21, 41];
const REPLACEMENTS: [Replacement; 2] = [Replacement::Closest, Replacement::Witness];
const SPECS: [&str; 3] = [
    DEFAULT_SPEC,
    "G(above_floor | stopped) & G(within_limit)",
    "G(above_floor | stopped) & G(within_limit) & G(traction -> X !braking) \
     & G(traction -> X X !braking) & G(braking -> X !traction) & G(braking -> X X !traction)",
];
/// 0: the shipped line; 1: every limit 10 km/h lower (at least 20 km/h).
const LINES: usize = 2;
const LOWER_BY_KMH: f64 = 10.0;

/// One configuration: indices into the tables above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct Config {
    dx: usize,
    levels: usize,
    replacement: usize,
    spec: usize,
    line: usize,
}

impl Config {
    fn all() -> Vec<Config> {
        let mut v = Vec::new();
        for dx in 0..DX_M.len() {
            for levels in 0..LEVELS.len() {
                for replacement in 0..REPLACEMENTS.len() {
                    for spec in 0..SPECS.len() {
                        for line in 0..LINES {
                            v.push(Config {
                                dx,
                                levels,
                                replacement,
                                spec,
                                line,
                            });
                        }
                    }
                }
            }
        }
        v
    }
}

fn lines() -> &'static [Line; LINES] {
    static LINES_: OnceLock<[Line; LINES]> = OnceLock::new();
    LINES_.get_or_init(|| [Line::shipped(), lowered_line()])
}

/// The shipped line with every positive speed limit lowered by [`LOWER_BY_KMH`].
fn lowered_line() -> Line {
    let shipped = include_str!("../../pipelines/lines/chengdu-line17.toml");
    let mut doc: toml::Table = toml::from_str(shipped).unwrap();
    let sections = doc["section"].as_array_mut().unwrap();
    for s in sections.iter_mut() {
        let limits = s["speed_limit_kmh"].as_array_mut().unwrap();
        for point in limits.iter_mut() {
            let pair = point.as_array_mut().unwrap();
            let v = pair[1]
                .as_float()
                .or(pair[1].as_integer().map(|i| i as f64));
            let v = v.unwrap();
            if v > 0.0 {
                pair[1] = toml::Value::Float((v - LOWER_BY_KMH).max(20.0));
            }
        }
    }
    let text = toml::to_string(&doc).unwrap();
    Line::parse(&text, std::path::Path::new("lowered-line.toml")).unwrap()
}

/// A section and its shield.
type Built = Arc<(Section, Shield)>;

/// The shield of `config` on section `section` (index into the line), built once.
fn shield(config: Config, section: usize) -> Built {
    static CACHE: OnceLock<Mutex<HashMap<(Config, usize), Built>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(s) = cache.lock().unwrap().get(&(config, section)) {
        return s.clone();
    }
    let line = &lines()[config.line];
    let sec = line.sections()[section].clone();
    let env_config = EnvConfig {
        dx_m: DX_M[config.dx],
        ..EnvConfig::default()
    };
    let env = TrainEnv::new(&sec, line.vehicle(), &env_config).unwrap();
    let shield_config = ShieldConfig {
        spec: SPECS[config.spec].to_string(),
        action_levels: LEVELS[config.levels],
        replacement: REPLACEMENTS[config.replacement],
    };
    let shield = Shield::new(&env, &shield_config)
        .unwrap_or_else(|e| panic!("{config:?} on {}: {e}", sec.id));
    let built = Arc::new((sec, shield));
    cache
        .lock()
        .unwrap()
        .insert((config, section), built.clone());
    built
}

/// Drives one episode, asserting at every visited state that it lies in `W` with a non-empty
/// `A'`, and returns the audit's counts (which must all be 0 but the informative ones).
fn episode(
    shield: &Shield,
    section: &Section,
    mut propose: impl FnMut(&ShieldState, usize) -> f64,
) -> SectionAudit {
    let mut out = SectionAudit::default();
    let mut outside = 0u64;
    Auditor::new(shield, section)
        .drive_with(
            |s, i| {
                if !shield.in_winning_region(s) || shield.safe_actions(s).is_empty() {
                    outside += 1;
                }
                Some(propose(s, i))
            },
            &mut out,
        )
        .unwrap();
    out.empty_start_sets += outside;
    out
}

/// From `count` states sampled inside `W` (step, monitor state, speed up to `S_k(q)`), every
/// grid level and a hair above each, proposed to the shield: the executed step is under the
/// limit (independent check and the environment's flag), accepted by the monitor, into `W`.
/// Returns the number of (state, action) pairs decided.
fn start_states_hold(
    shield: &Shield,
    section: &Section,
    draws: &[f64],
) -> Result<u64, TestCaseError> {
    let env = shield.env();
    let monitor = shield.monitor();
    let mut decided = 0;
    for d in draws.chunks_exact(3) {
        let k = ((d[0] * f64::from(env.n_steps())) as u32).min(env.n_steps() - 1);
        let q =
            MonitorState(((d[1] * monitor.n_states() as f64) as usize % monitor.n_states()) as u16);
        let top = shield.envelope().threshold_mps(k, q);
        if monitor.is_reject(q) || top < 0.0 {
            continue;
        }
        // Both ends of [0, S_k(q)] are drawn often: the top is where W is tight.
        let frac = if d[2] < 0.2 {
            1.0
        } else if d[2] < 0.3 {
            0.0
        } else {
            d[2]
        };
        let v = top * frac;
        let s = ShieldState {
            env: EnvState {
                step: k,
                loc_m: env.step_span(k).0,
                vel_mps: v,
                ..env.initial_state()
            },
            q,
        };
        prop_assert!(shield.in_winning_region(&s));
        prop_assert!(
            !shield.safe_actions(&s).is_empty(),
            "A' empty at k {k} q{} v {v}",
            q.0
        );
        for &level in shield.grid() {
            for a in [level, (level + 1e-9).min(1.0)] {
                let dec = shield.decide(&s, a).unwrap();
                let step = &dec.checked.step;
                let excess =
                    limit_excess_mps(section, s.env.loc_m, v, step.next.loc_m, step.next.vel_mps);
                let labels = independent_labels(step, excess > 0.0, env);
                prop_assert!(
                    excess <= 0.0 && !step.overspeed,
                    "k {k} q{} v {v} a {a}: {excess}",
                    q.0
                );
                prop_assert!(
                    !monitor.is_reject(monitor.step(q, labels)),
                    "k {k} q{} v {v} a {a}",
                    q.0
                );
                prop_assert!(
                    shield.in_winning_region(&dec.checked.next),
                    "k {k} q{} v {v} a {a}",
                    q.0
                );
                decided += 1;
            }
        }
    }
    Ok(decided)
}

fn assert_clean(a: &SectionAudit, what: &str) {
    assert_eq!(a.violations(), 0, "{what}: {a:?}");
}

/// Every configuration (108) on two sections each, rotating through all 16, under every audit
/// source: the deterministic sweep that guarantees no configuration is left out.
#[test]
fn every_configuration_holds_under_every_adversary() {
    let configs = Config::all();
    assert_eq!(configs.len(), 108);
    for (i, &config) in configs.iter().enumerate() {
        let mut interventions = 0;
        for section in [(2 * i) % 16, (2 * i + 1) % 16] {
            let built = shield(config, section);
            let (sec, shield) = (&built.0, &built.1);
            let n = shield.env().n_steps() as usize;
            for (j, &source) in Source::ALL.iter().enumerate() {
                let adversary = Adversary::new(source, n, (i * 31 + j) as u64, shield.grid());
                let a = episode(shield, sec, |s, i| adversary.propose(shield, s, i));
                assert_clean(&a, &format!("{config:?} {} {}", sec.id, source.name()));
                interventions += a.interventions;
            }
        }
        // Not vacuous: the adversaries were corrected under every configuration.
        assert!(interventions > 0, "{config:?}");
    }
}

fn action() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0f64..=1.0,
        1 => Just(1.0),
        1 => Just(-1.0),
        1 => Just(0.0),
        1 => -1e-9f64..1e-9,
    ]
}

proptest! {
    // 256 cases by default (~1 s of shielded driving in the dev profile); PROPTEST_CASES raises it.
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(256),
        ..ProptestConfig::default()
    })]

    /// A random configuration, section and adversary (one of the audit's nine sources or an
    /// arbitrary action sequence mixing the extremes, exact coasting and hairs around 0), plus
    /// four start states sampled inside `W` with every action level decided from each.
    #[test]
    fn random_configurations_hold(
        dx in 0..DX_M.len(),
        levels in 0..LEVELS.len(),
        replacement in 0..REPLACEMENTS.len(),
        spec in 0..SPECS.len(),
        line in 0..LINES,
        section in 0usize..16,
        source in 0..=Source::ALL.len(),
        seed in any::<u64>(),
        actions in prop::collection::vec(action(), 1..400),
        starts in prop::collection::vec(0.0f64..1.0, 12),
    ) {
        let config = Config { dx, levels, replacement, spec, line };
        let built = shield(config, section);
        let (sec, shield) = (&built.0, &built.1);
        let n = shield.env().n_steps() as usize;
        let a = match Source::ALL.get(source) {
            Some(&src) => {
                let adversary = Adversary::new(src, n, seed, shield.grid());
                episode(shield, sec, |s, i| adversary.propose(shield, s, i))
            }
            None => episode(shield, sec, |_, i| actions[i % actions.len()]),
        };
        prop_assert_eq!(a.violations(), 0, "{:?} {}: {:?}", config, sec.id, a);
        start_states_hold(shield, sec, &starts)?;
    }
}
