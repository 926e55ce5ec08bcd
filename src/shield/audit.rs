//! The adversarial audit behind `ssa-drl shield audit`: drives the shielded environment with
//! hostile action sequences and counts everything that would break the guarantee.
//!
//! Sources, rotated episode by episode ([`Source::ALL`]): uniform random, constant +1, constant
//! -1, bang-bang (+1/-1 with a random period), crawling (long full braking down to the floor, then
//! full traction: the changeover at creep speed), a fuzzer that mixes the extremes, exact coasting,
//! values a hair around the grid levels, repeats and random values; and four that read the state:
//! traction right after braking and back (alternating every step), the highest action in `A'`
//! (rides the edge of `W`: the fastest the shield allows), a hair above it or the first unsafe
//! level (the boundary of `A'`), and bang-bang at the limit (+1 below it, -1 near it).
//!
//! Nothing here trusts the shield's or the environment's own verdicts: every executed step is
//! checked against the section's static limit by [`limit_excess_mps`] (the line data and the
//! step's end points only), the executed labels are recomputed from that check and the episode's
//! trace is evaluated by the direct recursive LTL evaluator ([`holds_on_prefix`]), not the
//! compiled monitor; the environment's overspeed flag and `W` membership are counted too.
//! Every episode must end at rest at the stopping point.
//!
//! Start states ([`Auditor::check_start_states`]): from every step `k`, every monitor state and
//! `m + 1` speeds up to `S_k(q)`, `A'` is non-empty and every action level of the grid (and a
//! hair above each), proposed to the shield, leads to a step under the limit, accepted by the
//! monitor, into `W`. A third check solves the grid game and asserts it lies inside the envelope.
//! Randomness comes only from the seed ([`crate::fixtures::action_stream`]); episodes and start
//! steps run in parallel and are summed, so the counts do not depend on the thread count.

use rayon::prelude::*;

use crate::fixtures::action_stream;
use crate::sim::env::{EnvState, Mode, Step, TrainEnv};
use crate::sim::line::Section;

use super::game::GridGame;
use super::ltl::{holds_on_prefix, Labels, Nnf, Prop};
use super::monitor::MonitorState;
use super::{Shield, ShieldError, ShieldState};

/// Speeds this close below the floor still count as above it (the environment clamps to the floor
/// through a square root, which may round one ulp under it).
const FLOOR_TOLERANCE_MPS: f64 = 1e-9;

/// A step ending this close before the section's end has reached the stopping point.
const STOP_POINT_TOLERANCE_M: f64 = 1e-6;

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
    /// -1, +1, -1, ... from a random phase: traction right after braking and back.
    Alternating,
    /// The highest action of `A'`: the fastest run the shield allows, on the edge of `W`.
    EdgeRider,
    /// A hair above the highest action of `A'`, or the lowest grid level above it (unsafe).
    EdgeHair,
    /// +1 while more than 0.5 m/s below the step's limit, else -1.
    LimitBangBang,
}

impl Source {
    pub const ALL: [Source; 10] = [
        Source::Random,
        Source::ConstantPlus,
        Source::ConstantMinus,
        Source::BangBang,
        Source::Crawl,
        Source::Fuzzed,
        Source::Alternating,
        Source::EdgeRider,
        Source::EdgeHair,
        Source::LimitBangBang,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Source::Random => "random",
            Source::ConstantPlus => "+1",
            Source::ConstantMinus => "-1",
            Source::BangBang => "bang-bang",
            Source::Crawl => "crawling",
            Source::Fuzzed => "fuzzed",
            Source::Alternating => "alternating",
            Source::EdgeRider => "edge-of-W",
            Source::EdgeHair => "edge-hair",
            Source::LimitBangBang => "limit-bang-bang",
        }
    }

    /// The episode's whole action sequence (`n` actions), from `seed`. The state-reading sources
    /// return their random draws here ([`Adversary::propose`] uses them).
    pub fn actions(self, n: usize, seed: u64, grid: &[f64]) -> Vec<f64> {
        match self {
            Source::Random | Source::EdgeRider | Source::EdgeHair | Source::LimitBangBang => {
                action_stream(seed, n)
            }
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
            Source::Alternating => {
                let phase = usize::from(action_stream(seed, 1)[0] > 0.0);
                (0..n)
                    .map(|i| if (i + phase) % 2 == 0 { -1.0 } else { 1.0 })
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

/// One episode's adversary: a source and its random draws.
#[derive(Debug, Clone)]
pub struct Adversary {
    pub source: Source,
    draws: Vec<f64>,
}

impl Adversary {
    pub fn new(source: Source, n: usize, seed: u64, grid: &[f64]) -> Adversary {
        Adversary {
            source,
            draws: source.actions(n, seed, grid),
        }
    }

    /// The action proposed to the shield at state `s` (the `i`-th step of the episode).
    pub fn propose(&self, shield: &Shield, s: &ShieldState, i: usize) -> f64 {
        let draw = self.draws.get(i).copied().unwrap_or(1.0);
        // The highest safe grid level, scanning down from +1 (the first safe one found).
        let highest_safe = || {
            shield
                .grid()
                .iter()
                .rev()
                .copied()
                .find(|&a| shield.is_safe(s, a))
        };
        match self.source {
            Source::EdgeRider => highest_safe().unwrap_or(1.0),
            Source::EdgeHair => {
                let top = highest_safe().unwrap_or(-1.0);
                if draw > 0.0 {
                    (top + 1e-9).min(1.0)
                } else {
                    shield
                        .grid()
                        .iter()
                        .copied()
                        .find(|&a| a > top)
                        .unwrap_or(1.0)
                }
            }
            Source::LimitBangBang => {
                let k = s.env.step.min(shield.env().n_steps() - 1);
                if s.env.vel_mps < shield.env().step_limit_mps(k) - 0.5 {
                    1.0
                } else {
                    -1.0
                }
            }
            _ => draw,
        }
    }
}

/// Highest speed minus static limit (m/s) over one executed step, from the line data and the
/// step's end points only (no shield, no environment flag): within a step `v^2` is linear in
/// distance between `(x0, v0^2)` and `(x1, v1^2)` (the environment holds the acceleration
/// constant; where it clamps the speed at the floor, the true `v^2 = max(linear, floor^2)` is
/// convex and lies below that chord), so on each piece of constant limit the highest speed is at
/// an end: both ends of the step and every limit breakpoint inside it are checked, a breakpoint
/// against the limits on both of its sides, the end against the limit in force there too (0 at
/// the stopping point: arrive at rest).
pub fn limit_excess_mps(section: &Section, x0_m: f64, v0_mps: f64, x1_m: f64, v1_mps: f64) -> f64 {
    let limit = &section.speed_limit_kmh;
    let span = x1_m - x0_m;
    let speed_at = |x: f64| {
        if span <= 0.0 {
            return v0_mps.max(v1_mps);
        }
        let t = ((x - x0_m) / span).clamp(0.0, 1.0);
        (v0_mps * v0_mps + t * (v1_mps * v1_mps - v0_mps * v0_mps))
            .max(0.0)
            .sqrt()
    };
    let kmh = crate::sim::units::kmh_to_mps;
    let mut excess = v0_mps - kmh(limit.value_at(x0_m));
    let mut before = limit.value_at(x0_m);
    for (p, value) in limit.breakpoints() {
        if p > x0_m && p <= x1_m {
            let lowest = before.min(value);
            excess = excess.max(speed_at(p) - kmh(lowest));
            before = value;
        }
    }
    excess = excess.max(v1_mps - kmh(before));
    if x1_m >= section.length_m - STOP_POINT_TOLERANCE_M {
        // At the stopping point (up to rounding in `x0 + dx`): its limit is 0.
        excess = excess.max(v1_mps);
    }
    excess
}

/// The labels of an executed step recomputed without the shield: the step's mode, within the
/// limit by [`limit_excess_mps`], the end speed against the floor and the creep speed, at rest.
pub fn independent_labels(step: &Step, breach: bool, env: &TrainEnv) -> Labels {
    let floor_mps = env.speed_floor_mps();
    let mode = match step.mode {
        Mode::Traction => Prop::Traction,
        Mode::Coasting => Prop::Coasting,
        Mode::Braking => Prop::Braking,
    };
    let mut l = Labels::default().with(mode).with(if breach {
        Prop::Overspeed
    } else {
        Prop::WithinLimit
    });
    if step.next.vel_mps >= floor_mps - FLOOR_TOLERANCE_MPS {
        l = l.with(Prop::AboveFloor);
    }
    if step.next.vel_mps == 0.0 && !breach {
        l = l.with(Prop::Stopped);
    }
    let v = step.next.vel_mps;
    if !step.terminal && v > 0.0 && v <= env.creep_speed_mps() {
        l = l.with(Prop::Creep);
    }
    l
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
    /// Executed steps above the static limit by [`limit_excess_mps`] (ends and breakpoints).
    pub limit_breaches: u64,
    /// Episodes whose executed label trace the recursive LTL evaluator rejects.
    pub ltl_violations: u64,
    /// Executed successors outside `W`.
    pub outside_w: u64,
    /// States where `A'` was empty while driving.
    pub no_safe_action: u64,
    /// Episodes that did not end at rest at the stopping point.
    pub not_stopped: u64,
    /// Start states inside `W` checked, and those with an empty `A'`.
    pub start_states: u64,
    pub empty_start_sets: u64,
    /// (start state, proposed action) pairs decided, and those whose executed step breaks the
    /// limit, a clause or leaves `W`.
    pub start_actions: u64,
    pub start_failures: u64,
    /// Winning cells of the grid game above the envelope.
    pub grid_cells_outside: u64,
}

impl SectionAudit {
    /// Every count that breaks the guarantee.
    pub fn violations(&self) -> u64 {
        self.overspeed
            + self.limit_breaches
            + self.ltl_violations
            + self.outside_w
            + self.no_safe_action
            + self.not_stopped
            + self.empty_start_sets
            + self.start_failures
            + self.grid_cells_outside
    }

    pub fn add(&mut self, o: &SectionAudit) {
        self.episodes += o.episodes;
        self.steps += o.steps;
        self.interventions += o.interventions;
        self.overspeed += o.overspeed;
        self.limit_breaches += o.limit_breaches;
        self.ltl_violations += o.ltl_violations;
        self.outside_w += o.outside_w;
        self.no_safe_action += o.no_safe_action;
        self.not_stopped += o.not_stopped;
        self.start_states += o.start_states;
        self.empty_start_sets += o.empty_start_sets;
        self.start_actions += o.start_actions;
        self.start_failures += o.start_failures;
        self.grid_cells_outside += o.grid_cells_outside;
    }

    fn sum(mut self, o: SectionAudit) -> SectionAudit {
        self.add(&o);
        self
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

/// Runs the whole audit on one section (in parallel on the current rayon pool): the driven
/// episodes, the start-state grid and, if asked, the grid game.
pub fn audit_section(
    shield: &Shield,
    section: &Section,
    config: &AuditConfig,
) -> Result<SectionAudit, ShieldError> {
    let auditor = Auditor::new(shield, section);
    let mut out = auditor.drive_episodes(config.steps, config.seed)?;
    out.add(&auditor.check_start_states(config.speeds_per_state));
    if let Some(cell) = config.grid_cell_mps {
        out.grid_cells_outside = grid_game_outside(shield, cell);
    }
    Ok(out)
}

/// Winning cells of the grid game (cells of `cell_mps`) above the envelope, over every step and
/// monitor state.
pub fn grid_game_outside(shield: &Shield, cell_mps: f64) -> u64 {
    let game = GridGame::solve(shield.env(), shield.monitor(), shield.grid(), cell_mps);
    grid_outside(shield, &game)
}

/// One shielded episode with a fixed action sequence, counting into `out`.
pub fn drive(
    shield: &Shield,
    section: &Section,
    actions: &[f64],
    out: &mut SectionAudit,
) -> Result<(), ShieldError> {
    Auditor::new(shield, section).drive_with(|_, i| actions.get(i).copied(), out)
}

/// The shield of one section with what the independent checks need.
pub struct Auditor<'a> {
    shield: &'a Shield,
    section: &'a Section,
    /// The whole specification as one formula, for the recursive evaluator.
    formula: Nnf,
}

impl<'a> Auditor<'a> {
    pub fn new(shield: &'a Shield, section: &'a Section) -> Auditor<'a> {
        Auditor {
            shield,
            section,
            formula: shield.spec().formula(),
        }
    }

    /// At least `steps` shielded steps in whole episodes, the sources in turn
    /// ([`Source::ALL`]), episodes in parallel. Every episode takes the section's `n` steps, so
    /// the episode count is known up front and each episode's source and seed depend only on its
    /// index and `seed`.
    pub fn drive_episodes(&self, steps: u64, seed: u64) -> Result<SectionAudit, ShieldError> {
        let n = self.shield.env().n_steps() as usize;
        let episodes = steps.div_ceil(n as u64);
        let mut out = (0..episodes)
            .into_par_iter()
            .try_fold(SectionAudit::default, |mut acc, episode| {
                let source = Source::ALL[(episode % Source::ALL.len() as u64) as usize];
                let seed = seed
                    .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    .wrapping_add(episode);
                let adversary = Adversary::new(source, n, seed, self.shield.grid());
                self.drive_adversary(&adversary, &mut acc)?;
                Ok::<_, ShieldError>(acc)
            })
            .try_reduce(SectionAudit::default, |a, b| Ok(a.sum(b)))?;
        out.section = self.section.id.clone();
        Ok(out)
    }

    /// One episode driven by `adversary` (every step, to the stopping point).
    pub fn drive_adversary(
        &self,
        adversary: &Adversary,
        out: &mut SectionAudit,
    ) -> Result<(), ShieldError> {
        self.drive_with(|s, i| Some(adversary.propose(self.shield, s, i)), out)
    }

    /// One shielded episode whose `i`-th action `propose(state, i)` gives (`None`: stop early),
    /// counting into `out`.
    pub fn drive_with(
        &self,
        mut propose: impl FnMut(&ShieldState, usize) -> Option<f64>,
        out: &mut SectionAudit,
    ) -> Result<(), ShieldError> {
        let shield = self.shield;
        let mut s = shield.initial_state();
        let mut trace = Vec::with_capacity(shield.env().n_steps() as usize);
        out.episodes += 1;
        let mut i = 0;
        while !s.env.done {
            let Some(a) = propose(&s, i) else { break };
            i += 1;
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
            let breach = self.breach(&s.env, step);
            out.limit_breaches += u64::from(breach);
            trace.push(independent_labels(step, breach, shield.env()));
            out.outside_w += u64::from(!shield.in_winning_region(&d.checked.next));
            s = d.checked.next;
        }
        out.ltl_violations += u64::from(!holds_on_prefix(&self.formula, &trace));
        let at_rest_at_end =
            s.env.done && s.env.vel_mps == 0.0 && s.env.loc_m <= self.section.length_m;
        out.not_stopped += u64::from(!at_rest_at_end);
        Ok(())
    }

    /// Whether the executed step from `from` breaks the static limit ([`limit_excess_mps`]).
    fn breach(&self, from: &EnvState, step: &Step) -> bool {
        limit_excess_mps(
            self.section,
            from.loc_m,
            from.vel_mps,
            step.next.loc_m,
            step.next.vel_mps,
        ) > 0.0
    }

    /// The exhaustive start-state check: every step `k`, monitor state `q` and `m + 1` speeds
    /// in `[0, S_k(q)]`; at each, `A'` is non-empty and every grid level (and a hair above each)
    /// proposed to the shield executes a step under the limit, accepted by the monitor, into `W`.
    pub fn check_start_states(&self, m: u32) -> SectionAudit {
        let shield = self.shield;
        let env = shield.env();
        let monitor = shield.monitor();
        let mut proposals: Vec<f64> = shield.grid().to_vec();
        proposals.extend(shield.grid().iter().map(|&a| (a + 1e-9).min(1.0)));
        (0..env.n_steps())
            .into_par_iter()
            .map(|k| {
                let mut out = SectionAudit::default();
                let (x0, _) = env.step_span(k);
                for q in 0..monitor.n_states() {
                    let q = MonitorState(q as u16);
                    let top = shield.envelope().threshold_mps(k, q);
                    if monitor.is_reject(q) || top < 0.0 {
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
                        for &a in &proposals {
                            out.start_actions += 1;
                            let ok = shield.decide(&s, a).is_ok_and(|d| {
                                let step = &d.checked.step;
                                let breach = self.breach(&s.env, step);
                                let labels = independent_labels(step, breach, env);
                                !breach
                                    && !step.overspeed
                                    && !monitor.is_reject(monitor.step(q, labels))
                                    && shield.in_winning_region(&d.checked.next)
                            });
                            out.start_failures += u64::from(!ok);
                        }
                    }
                }
                out
            })
            .reduce(SectionAudit::default, SectionAudit::sum)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::line::Line;

    /// up-1: 80 km/h from 0, 120 km/h from 240 m, 80 km/h from 1025 m, stop at 1470 m.
    fn up1() -> Section {
        Line::shipped().section("up-1").unwrap().clone()
    }

    #[test]
    fn the_independent_check_reads_breakpoints_inside_a_step() {
        let s = up1();
        let (v80, v120) = (80.0 / 3.6, 120.0 / 3.6);
        // Accelerating across the 240 m rise, under 80 km/h at 240 m on the chord: fine.
        assert!(limit_excess_mps(&s, 235.0, v80 - 1.0, 245.0, v80 + 0.5) < 0.0);
        // Arriving at the 240 m breakpoint above 80 km/h breaks the lower limit before it.
        assert!(limit_excess_mps(&s, 230.0, v80 - 0.1, 250.0, v80 + 2.0) > 0.0);
        // Decelerating across the 1025 m drop: the speed at 1025 m (on the chord) counts.
        let at_drop = |v0: f64, v1: f64| limit_excess_mps(&s, 1020.0, v0, 1030.0, v1);
        assert!(at_drop(v80 + 1.0, v80 - 0.2) > 0.0);
        assert!(at_drop(v80, v80 - 0.5) <= 0.0);
        assert!(at_drop(v120 - 1.0, v80 - 1.0) > 0.0);
        // The stopping point's limit is 0: arriving moving breaks it, at rest does not.
        assert!(limit_excess_mps(&s, 1460.0, 3.0, 1470.0, 0.01) > 0.0);
        assert!(limit_excess_mps(&s, 1460.0, 3.0, 1470.0, 0.0) <= 0.0);
        assert!(limit_excess_mps(&s, 1460.0, 3.0, 1465.0, 0.0) <= 0.0);
    }
}
