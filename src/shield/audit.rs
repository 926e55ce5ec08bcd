//! The adversarial audit behind `ssa-drl shield audit`: drives the shielded environment with
//! hostile action sequences and counts everything that would break the guarantee.
//!
//! Sources, rotated episode by episode: uniform random, constant +1, constant -1, bang-bang
//! (+1/-1 with a random period), crawling (long full braking down to the floor, then full
//! traction: the changeover at creep speed) and a fuzzer that mixes the extremes, exact coasting, values a
//! hair around the grid levels, repeats and random values. Every executed step is checked against
//! the environment's overspeed flag *and* independently against the section's static limit at
//! the step's end; the executed labels run through a separate monitor; the successor must stay
//! in `W`; every episode must end at rest at the stopping point. A second check starts from a
//! grid of states inside `W` (every step, monitor state and `m + 1` speeds up to `S_k(q)`) and
//! asserts `A'` is non-empty there; a third solves the grid game and asserts it lies inside the
//! envelope. Randomness comes only from the seed ([`crate::fixtures::action_stream`]).

use crate::fixtures::action_stream;
use crate::sim::env::EnvState;
use crate::sim::line::Section;

use super::game::GridGame;
use super::monitor::MonitorState;
use super::{Shield, ShieldError, ShieldState};

/// The action sequences the audit drives the shield with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Random,
    ConstantPlus,
    ConstantMinus,
    BangBang,
    /// Full braking long enough to reach the floor from line speed, then full traction for a
    /// few steps: the changeover at creep speed, again and again.
    Crawl,
    Fuzzed,
}

impl Source {
    pub const ALL: [Source; 6] = [
        Source::Random,
        Source::ConstantPlus,
        Source::ConstantMinus,
        Source::BangBang,
        Source::Crawl,
        Source::Fuzzed,
    ];

    /// The episode's whole action sequence (`n` actions), from `seed`.
    pub fn actions(self, n: usize, seed: u64, grid: &[f64]) -> Vec<f64> {
        match self {
            Source::Random => action_stream(seed, n),
            Source::ConstantPlus => vec![1.0; n],
            Source::ConstantMinus => vec![-1.0; n],
            Source::BangBang => {
                let period = 1 + ((action_stream(seed, 1)[0] + 1.0) * 4.0) as usize; // 1..=8
                (0..n)
                    .map(|i| {
                        if (i / period).is_multiple_of(2) {
                            1.0
                        } else {
                            -1.0
                        }
                    })
                    .collect()
            }
            Source::Crawl => {
                let r = action_stream(seed, 2);
                let brake = 12 + ((r[0] + 1.0) * 6.0) as usize; // 12..=24 steps
                let drive = 1 + ((r[1] + 1.0) * 2.0) as usize; // 1..=5 steps
                (0..n)
                    .map(|i| {
                        if i % (brake + drive) < drive {
                            1.0
                        } else {
                            -1.0
                        }
                    })
                    .collect()
            }
            Source::Fuzzed => fuzz(n, seed, grid),
        }
    }
}

fn fuzz(n: usize, seed: u64, grid: &[f64]) -> Vec<f64> {
    let r = action_stream(seed, 2 * n);
    let mut out: Vec<f64> = Vec::with_capacity(n);
    for i in 0..n {
        let (sel, x) = (r[2 * i], r[2 * i + 1]);
        let a = match ((sel + 1.0) * 4.0) as usize {
            0 => x.signum(),
            1 => x.signum() * 1e-12,
            2 => {
                let level = grid[((x + 1.0) / 2.0 * grid.len() as f64) as usize % grid.len()];
                (level + x * 1e-9).clamp(-1.0, 1.0)
            }
            3 => out.last().copied().unwrap_or(1.0),
            4 => 0.0,
            5 => x.signum() * (1.0 - 1e-15),
            _ => x,
        };
        out.push(a);
    }
    out
}

/// What the audit found on one section.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SectionAudit {
    pub section: String,
    pub episodes: u64,
    pub steps: u64,
    pub interventions: u64,
    /// Executed steps the environment flags as overspeed.
    pub overspeed: u64,
    /// Executed steps ending above the section's static limit at their end point.
    pub limit_breaches: u64,
    /// Executed steps an independent run of the monitor rejects.
    pub monitor_violations: u64,
    /// Executed successors outside `W`.
    pub outside_w: u64,
    /// States where `A'` was empty while driving.
    pub no_safe_action: u64,
    /// Episodes that did not end at rest at the stopping point.
    pub not_stopped: u64,
    /// Start states inside `W` checked, and those with an empty `A'`.
    pub start_states: u64,
    pub empty_start_sets: u64,
    /// Winning cells of the grid game above the envelope.
    pub grid_cells_outside: u64,
}

impl SectionAudit {
    /// Every count that breaks the guarantee.
    pub fn violations(&self) -> u64 {
        self.overspeed
            + self.limit_breaches
            + self.monitor_violations
            + self.outside_w
            + self.no_safe_action
            + self.not_stopped
            + self.empty_start_sets
            + self.grid_cells_outside
    }

    pub fn add(&mut self, o: &SectionAudit) {
        self.episodes += o.episodes;
        self.steps += o.steps;
        self.interventions += o.interventions;
        self.overspeed += o.overspeed;
        self.limit_breaches += o.limit_breaches;
        self.monitor_violations += o.monitor_violations;
        self.outside_w += o.outside_w;
        self.no_safe_action += o.no_safe_action;
        self.not_stopped += o.not_stopped;
        self.start_states += o.start_states;
        self.empty_start_sets += o.empty_start_sets;
        self.grid_cells_outside += o.grid_cells_outside;
    }
}

/// Audit settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AuditConfig {
    /// Shielded steps to drive on this section (whole episodes: the last one finishes).
    pub steps: u64,
    pub seed: u64,
    /// Speeds per (step, monitor state) in the start-state check (`m + 1` incl. 0 and `S_k(q)`).
    pub speeds_per_state: u32,
    /// Cell size (m/s) of the grid game; `None` skips it.
    pub grid_cell_mps: Option<f64>,
}

/// Runs the whole audit on one section.
pub fn audit_section(
    shield: &Shield,
    section: &Section,
    config: &AuditConfig,
) -> Result<SectionAudit, ShieldError> {
    let mut out = SectionAudit {
        section: section.id.clone(),
        ..SectionAudit::default()
    };
    let n = shield.env().n_steps() as usize;
    let mut episode = 0u64;
    while out.steps < config.steps {
        let source = Source::ALL[(episode % Source::ALL.len() as u64) as usize];
        let seed = config
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(episode);
        let actions = source.actions(n, seed, shield.grid());
        drive(shield, section, &actions, &mut out)?;
        episode += 1;
    }
    check_start_states(shield, config.speeds_per_state, &mut out);
    if let Some(cell) = config.grid_cell_mps {
        let game = GridGame::solve(shield.env(), shield.monitor(), shield.grid(), cell);
        out.grid_cells_outside = grid_outside(shield, &game);
    }
    Ok(out)
}

/// One shielded episode with a fixed action sequence, counting into `out`.
pub fn drive(
    shield: &Shield,
    section: &Section,
    actions: &[f64],
    out: &mut SectionAudit,
) -> Result<(), ShieldError> {
    let monitor = shield.monitor();
    let mut s = shield.initial_state();
    let mut independent_q = monitor.initial();
    out.episodes += 1;
    for &a in actions {
        if s.env.done {
            break;
        }
        let d = match shield.decide(&s, a) {
            Ok(d) => d,
            Err(ShieldError::NoSafeAction { .. }) => {
                out.no_safe_action += 1;
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        out.steps += 1;
        out.interventions += u64::from(d.intervention.is_some());
        let step = &d.checked.step;
        out.overspeed += u64::from(step.overspeed);
        let limit_here = section.speed_limit_mps(step.next.loc_m);
        out.limit_breaches += u64::from(step.next.vel_mps > limit_here);
        independent_q = monitor.step(independent_q, shield.labels(step));
        out.monitor_violations += u64::from(monitor.is_reject(independent_q));
        out.outside_w += u64::from(!shield.in_winning_region(&d.checked.next));
        s = d.checked.next;
    }
    let at_rest_at_end = s.env.done && s.env.vel_mps == 0.0 && s.env.loc_m <= section.length_m;
    out.not_stopped += u64::from(!at_rest_at_end);
    Ok(())
}

/// `A'` is non-empty at every state of a grid inside `W`.
fn check_start_states(shield: &Shield, m: u32, out: &mut SectionAudit) {
    let env = shield.env();
    let monitor = shield.monitor();
    for k in 0..env.n_steps() {
        let (x0, _) = env.step_span(k);
        for q in 0..monitor.n_states() {
            let q = MonitorState(q as u16);
            if monitor.is_reject(q) {
                continue;
            }
            let top = shield.envelope().threshold_mps(k, q);
            if top < 0.0 {
                continue;
            }
            for i in 0..=m {
                // i / m <= 1 first, so v never rounds above S_k(q).
                let v = top * (f64::from(i) / f64::from(m.max(1)));
                let s = ShieldState {
                    env: EnvState {
                        step: k,
                        loc_m: x0,
                        vel_mps: v,
                        time_s: 0.0,
                        accel_mps2: 0.0,
                        mode: env.initial_state().mode,
                        done: false,
                    },
                    q,
                };
                out.start_states += 1;
                out.empty_start_sets += u64::from(shield.safe_actions(&s).is_empty());
            }
        }
    }
}

/// Winning grid cells above the envelope (beyond its margin).
fn grid_outside(shield: &Shield, game: &GridGame) -> u64 {
    let monitor = shield.monitor();
    let mut outside = 0;
    for k in 0..shield.env().n_steps() {
        for q in 0..monitor.n_states() {
            outside += game.cells_outside(shield.envelope(), k, MonitorState(q as u16)) as u64;
        }
    }
    outside
}
/// States a shielded run with random actions visits on `section` (the shield's working set).
pub fn shielded_states(shield: &Shield, seed: u64) -> Vec<ShieldState> {
    let n = shield.env().n_steps() as usize;
    let actions = action_stream(seed, n);
    let mut s = shield.initial_state();
    let mut states = Vec::with_capacity(n);
    for &a in &actions {
        if s.env.done {
            break;
        }
        states.push(s);
        s = shield
            .decide(&s, a)
            .expect("the default shield is never stuck inside W")
            .checked
            .next;
    }
    states
}
