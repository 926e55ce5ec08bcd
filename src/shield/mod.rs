//! The post-posed Shield of section III.A (after Alshiekh et al. 2018): it sits after the agent,
//! checks every proposed action against the safety specification and replaces an unsafe one.
//!
//! - [`ltl`]: the specification's text, parser and finite-prefix semantics
//!   (`eq:safetyspecification`);
//! - [`monitor`]: the compiled deterministic safety automaton, whose states are `Q`;
//! - [`envelope`]: the winning region `W` of the safety game (monitor x train), analytic;
//! - [`game`]: the finite abstraction (grid over step x speed x `Q`) solved by greatest fixpoint,
//!   a cross-check of the envelope;
//! - [`audit`]: the adversarial audit behind `ssa-drl shield audit`.
//!
//! An action `a` is *safe* in shield state `(s, q)` iff the environment's own step
//! ([`TrainEnv::transition`], exact: overspeed anywhere on the step, the stopping point's limit
//! of 0) is not overspeed, the monitor accepts the step's labels, and the successor lies in `W`.
//! The shield never trusts the agent: it judges the real step, never the agent's claim.
//! `A'` is the grid of [`ShieldConfig::action_levels`] levels over [-1, 1] plus `a`, filtered
//! by that check. It is never empty inside `W`: `W` was computed over the same grid, and the
//! witness action of every `(k, q)` is safe from every speed in `W_k(q)` (see [`envelope`]).

#[cfg(feature = "pipeline")]
pub mod audit;
pub mod envelope;
pub mod game;
pub mod ltl;
pub mod monitor;

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::sim::env::{EnvError, EnvState, Mode, SpeedBand, Step, TrainEnv};

pub use envelope::Envelope;
pub use ltl::{Labels, LtlError, Prop, Spec, DEFAULT_SPEC};
pub use monitor::{Monitor, MonitorState};

/// Speeds (m/s) this close below the floor still count as `above_floor`: the environment clamps
/// to the floor through a square root, which may round one ulp under it.
const FLOOR_TOLERANCE_MPS: f64 = 1e-9;

/// How `lambda_S` picks the replacement `a'` from `A'` (Shield-DRL; SSA-DRL's searching tree
/// chooses on its own from [`Shield::safe_actions`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Replacement {
    /// The safe action closest to the agent's (ties: the lower one).
    #[default]
    Closest,
    /// The action `W` was computed with at this step and monitor state.
    Witness,
}

/// Shield settings as written in a pipeline (all optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShieldConfig {
    /// The safety specification, LTL text ([`DEFAULT_SPEC`]).
    pub spec: String,
    /// Levels of the action grid over [-1, 1] (>= 2; an odd count contains coasting, 0).
    pub action_levels: u32,
    pub replacement: Replacement,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        ShieldConfig {
            spec: DEFAULT_SPEC.to_string(),
            action_levels: 21,
            replacement: Replacement::Closest,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShieldError {
    #[error("shield: spec: {0}")]
    Spec(#[from] LtlError),
    #[error("shield: spec: {0}")]
    TooLarge(#[from] monitor::TooLarge),
    #[error("shield: {key}: {problem}")]
    Config { key: String, problem: String },
    #[error("shield: section {section}: no action keeps the train safe from rest under the spec (the initial state is outside W)")]
    EmptyWinningRegion { section: String },
    #[error("shield: no safe action at step {step} ({vel_mps:.3} m/s): the state is outside W")]
    NoSafeAction { step: u32, vel_mps: f64 },
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// The environment state plus the monitor state carried alongside it: the shield's `g`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShieldState {
    pub env: EnvState,
    pub q: MonitorState,
}

/// Why an action is not safe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Safe,
    /// The step itself violates clause `clause` of the spec.
    Violates {
        clause: usize,
    },
    /// The step overspeeds and the spec has no clause that says so (the static limit is enforced
    /// regardless of the spec).
    Overspeed,
    /// The step is allowed but its successor lies outside `W`: from there every continuation
    /// violates the spec (or leaves the envelope's margin).
    LeavesW,
}

impl Verdict {
    pub fn is_safe(self) -> bool {
        self == Verdict::Safe
    }

    /// The verdict's name in the interventions table: `violates`, `overspeed`, `leaves-w`, `safe`.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Violates { .. } => "violates",
            Verdict::Overspeed => "overspeed",
            Verdict::LeavesW => "leaves-w",
            Verdict::Safe => "safe",
        }
    }
}

/// One checked action: the environment's step, its labels, the successor and the verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckedStep {
    pub step: Step,
    pub labels: Labels,
    pub next: ShieldState,
    pub verdict: Verdict,
}

/// A recorded intervention: the paper's explainable promise.
#[derive(Debug, Clone, PartialEq)]
pub struct Intervention {
    pub step: u32,
    pub loc_m: f64,
    pub vel_mps: f64,
    pub monitor_state: MonitorState,
    /// Labels the original action's step would have had.
    pub labels: Labels,
    pub original_action: f64,
    pub verdict: Verdict,
    /// The clause that would be violated: now (`Violates`) or, for `LeavesW`, the first one the
    /// envelope's backup strategy hits from the successor (`None` if it hits none: the successor
    /// was only outside the envelope's margin).
    pub clause: Option<usize>,
    pub clause_text: String,
    /// `|A'|`.
    pub n_safe: usize,
    pub chosen_action: f64,
}

impl Intervention {
    /// Why the action was replaced, as the interventions table records it: the verdict and the
    /// clause (`violates: <clause>`, ...).
    pub fn reason(&self) -> String {
        format!("{}: {}", self.verdict.as_str(), self.clause_text)
    }
}

impl fmt::Display for Intervention {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let why = match self.verdict {
            Verdict::Violates { .. } => "violates",
            Verdict::Overspeed => "overspeeds (static limit)",
            Verdict::LeavesW => "leaves W, later violating",
            Verdict::Safe => "safe",
        };
        write!(
            f,
            "step {} at {:.1} m, {:.3} m/s, q{}: a = {:.4} {} `{}` (labels {}); |A'| = {}, chose {:.4}",
            self.step,
            self.loc_m,
            self.vel_mps,
            self.monitor_state.0,
            self.original_action,
            why,
            self.clause_text,
            self.labels,
            self.n_safe,
            self.chosen_action
        )
    }
}

/// `lambda_S`'s output and the step it took.
#[derive(Debug, Clone, PartialEq)]
pub struct Shielded {
    pub action: f64,
    pub checked: CheckedStep,
    pub intervention: Option<Intervention>,
}

/// The shield for one section: environment, monitor, action grid and winning region.
#[derive(Debug, Clone)]
pub struct Shield {
    env: TrainEnv,
    spec: Spec,
    monitor: Monitor,
    grid: Vec<f64>,
    envelope: Envelope,
    replacement: Replacement,
    /// A clause mentioning the limit, named when a step overspeeds.
    limit_clause: Option<usize>,
}

impl Shield {
    /// Parses and compiles the spec, computes `W`, and checks the initial state is in it.
    pub fn new(env: &TrainEnv, config: &ShieldConfig) -> Result<Shield, ShieldError> {
        Shield::build(env, config, |monitor, grid| {
            Ok(Envelope::compute(env, monitor, grid))
        })
    }

    /// The shield with a `W` computed before (an exported controller's tables, which
    /// `envelope` validates against the compiled monitor and the grid), without solving the game.
    pub fn with_envelope(
        env: &TrainEnv,
        config: &ShieldConfig,
        envelope: impl FnOnce(&Monitor, &[f64]) -> Result<Envelope, String>,
    ) -> Result<Shield, ShieldError> {
        Shield::build(env, config, envelope)
    }

    fn build(
        env: &TrainEnv,
        config: &ShieldConfig,
        envelope: impl FnOnce(&Monitor, &[f64]) -> Result<Envelope, String>,
    ) -> Result<Shield, ShieldError> {
        if !(2..=1001).contains(&config.action_levels) {
            return Err(ShieldError::Config {
                key: "action_levels".into(),
                problem: format!("{} must lie in 2..=1001", config.action_levels),
            });
        }
        let spec = Spec::parse(&config.spec)?;
        let monitor = Monitor::compile(&spec)?;
        let grid = action_grid(config.action_levels);
        let envelope = envelope(&monitor, &grid).map_err(|problem| ShieldError::Config {
            key: "envelope".into(),
            problem,
        })?;
        let limit_clause = spec.clauses().iter().position(|c| {
            c.formula.mentions(Prop::WithinLimit) || c.formula.mentions(Prop::Overspeed)
        });
        let shield = Shield {
            env: env.clone(),
            spec,
            monitor,
            grid,
            envelope,
            replacement: config.replacement,
            limit_clause,
        };
        if !shield.in_winning_region(&shield.initial_state()) {
            return Err(ShieldError::EmptyWinningRegion {
                section: env.section_id().to_string(),
            });
        }
        Ok(shield)
    }

    pub fn env(&self) -> &TrainEnv {
        &self.env
    }

    pub fn spec(&self) -> &Spec {
        &self.spec
    }

    pub fn monitor(&self) -> &Monitor {
        &self.monitor
    }

    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// The action grid (without the agent's action).
    pub fn grid(&self) -> &[f64] {
        &self.grid
    }

    /// `q_{0,S}`: the environment at rest, the monitor in its initial state.
    pub fn initial_state(&self) -> ShieldState {
        ShieldState {
            env: self.env.initial_state(),
            q: self.monitor.initial(),
        }
    }

    /// Whether `s` lies in the winning region (entry speed at or below `S_k(q)`).
    pub fn in_winning_region(&self, s: &ShieldState) -> bool {
        !self.monitor.is_reject(s.q) && self.envelope.contains(s.env.step, s.q, s.env.vel_mps)
    }

    /// The environment's labels of a step (the observer function `f`).
    pub fn labels(&self, step: &Step) -> Labels {
        let mode = match step.mode {
            Mode::Traction => Prop::Traction,
            Mode::Coasting => Prop::Coasting,
            Mode::Braking => Prop::Braking,
        };
        let mut l = Labels::default().with(mode).with(if step.overspeed {
            Prop::Overspeed
        } else {
            Prop::WithinLimit
        });
        if step.next.vel_mps >= self.env.speed_floor_mps() - FLOOR_TOLERANCE_MPS {
            l = l.with(Prop::AboveFloor);
        }
        if step.speed_band == SpeedBand::Stopped {
            l = l.with(Prop::Stopped);
        }
        if self.env.creeps(step) {
            l = l.with(Prop::Creep);
        }
        l
    }

    /// Checks one action: the environment's step, the monitor, and `W`.
    #[inline]
    pub fn check(&self, s: &ShieldState, a: f64) -> Result<CheckedStep, EnvError> {
        let step = self.env.transition(&s.env, a)?;
        let labels = self.labels(&step);
        let q = self.monitor.step(s.q, labels);
        let next = ShieldState { env: step.next, q };
        let verdict = if self.monitor.is_reject(q) {
            let clause = self.monitor.violated_clauses(s.q, labels);
            Verdict::Violates {
                clause: clause.first().copied().unwrap_or(0),
            }
        } else if step.overspeed {
            Verdict::Overspeed
        } else if !self.envelope.contains(step.next.step, q, step.next.vel_mps) {
            Verdict::LeavesW
        } else {
            Verdict::Safe
        };
        Ok(CheckedStep {
            step,
            labels,
            next,
            verdict,
        })
    }

    /// Whether `a` is safe in `s` (an invalid action or a finished episode is not).
    #[inline]
    pub fn is_safe(&self, s: &ShieldState, a: f64) -> bool {
        self.check(s, a).is_ok_and(|c| c.verdict.is_safe())
    }

    /// `A'` without the agent's action: the safe actions of the grid, in ascending order.
    pub fn safe_actions(&self, s: &ShieldState) -> Vec<f64> {
        self.grid
            .iter()
            .copied()
            .filter(|&a| self.is_safe(s, a))
            .collect()
    }

    /// `A'` = the safe actions among the grid and `a` itself, ascending, without duplicates.
    pub fn safe_actions_with(&self, s: &ShieldState, a: f64) -> Vec<f64> {
        let mut set = self.safe_actions(s);
        if !self.grid.contains(&a) && self.is_safe(s, a) {
            let i = set.partition_point(|&x| x < a);
            set.insert(i, a);
        }
        set
    }

    /// `lambda_S(g, l, a)` (`eq:lambdafun`): `a` if its successor is in `W`, else a safe `a'` from
    /// `A'`; the chosen step (`delta_S`: its `next` is the shielded successor) is returned with the
    /// intervention record, if any.
    pub fn decide(&self, s: &ShieldState, a: f64) -> Result<Shielded, ShieldError> {
        let checked = self.check(s, a)?;
        if checked.verdict.is_safe() {
            return Ok(Shielded {
                action: a,
                checked,
                intervention: None,
            });
        }
        let safe = self.safe_actions(s);
        let chosen = self
            .replacement_for(s, a, &safe)
            .ok_or(ShieldError::NoSafeAction {
                step: s.env.step,
                vel_mps: s.env.vel_mps,
            })?;
        let replacement = self.check(s, chosen)?;
        let clause = match checked.verdict {
            Verdict::Violates { clause } => Some(clause),
            Verdict::Overspeed => self.limit_clause,
            _ => self.doomed_clause(&checked.next),
        };
        let clause_text = match clause {
            Some(c) => self.monitor.clause_text(c).to_string(),
            None if checked.verdict == Verdict::Overspeed => "static speed limit".to_string(),
            None => "envelope margin".to_string(),
        };
        let intervention = Intervention {
            step: s.env.step,
            loc_m: s.env.loc_m,
            vel_mps: s.env.vel_mps,
            monitor_state: s.q,
            labels: checked.labels,
            original_action: a,
            verdict: checked.verdict,
            clause,
            clause_text,
            n_safe: safe.len(),
            chosen_action: chosen,
        };
        Ok(Shielded {
            action: chosen,
            checked: replacement,
            intervention: Some(intervention),
        })
    }

    fn replacement_for(&self, s: &ShieldState, a: f64, safe: &[f64]) -> Option<f64> {
        if self.replacement == Replacement::Witness {
            if let Some(i) = self.envelope.witness(s.env.step, s.q) {
                let w = self.grid[i];
                if safe.contains(&w) {
                    return Some(w);
                }
            }
        }
        // Ascending order: `min_by` keeps the first of equals, the lower action.
        safe.iter()
            .copied()
            .min_by(|x, y| (x - a).abs().total_cmp(&(y - a).abs()))
    }

    /// From a successor outside `W`, follows the envelope's backup strategy (the witness action,
    /// else full braking, else coasting) and names the first clause it violates.
    fn doomed_clause(&self, from: &ShieldState) -> Option<usize> {
        let mut s = *from;
        while !s.env.done && s.env.step < self.env.n_steps() {
            let wit = self.envelope.witness(s.env.step, s.q).map(|i| self.grid[i]);
            let candidates = wit.into_iter().chain([-1.0, 0.0]);
            let mut advanced = None;
            for a in candidates {
                let c = self.check(&s, a).ok()?;
                match c.verdict {
                    Verdict::Violates { .. } => continue,
                    Verdict::Overspeed => return self.limit_clause,
                    _ => {
                        advanced = Some(c.next);
                        break;
                    }
                }
            }
            match advanced {
                Some(next) => s = next,
                None => {
                    // Every backup action violates a clause now: name the full brake's.
                    let c = self.check(&s, -1.0).ok()?;
                    return match c.verdict {
                        Verdict::Violates { clause } => Some(clause),
                        _ => None,
                    };
                }
            }
        }
        None
    }
}

/// `levels` actions evenly spaced over [-1, 1], both ends exact (an odd count holds 0 exactly).
pub fn action_grid(levels: u32) -> Vec<f64> {
    let n = levels.max(2);
    (0..n)
        .map(|i| {
            if i == n - 1 {
                1.0
            } else {
                -1.0 + 2.0 * f64::from(i) / f64::from(n - 1)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::env::EnvConfig;
    use crate::sim::line::Line;

    fn shield(id: &str) -> Shield {
        let line = Line::shipped();
        let env = TrainEnv::new(
            line.section(id).unwrap(),
            line.vehicle(),
            &EnvConfig::default(),
        )
        .unwrap();
        Shield::new(&env, &ShieldConfig::default()).unwrap()
    }

    #[test]
    fn the_grid_has_exact_ends_and_zero() {
        let g = action_grid(21);
        assert_eq!(g.len(), 21);
        assert_eq!((g[0], g[10], g[20]), (-1.0, 0.0, 1.0));
        assert!(g.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn traction_then_braking_is_replaced_and_explained() {
        let sh = shield("up-1");
        let s = sh.initial_state();
        let d = sh.decide(&s, 1.0).unwrap();
        assert!(d.intervention.is_none());
        let d2 = sh.decide(&d.checked.next, -1.0).unwrap();
        let iv = d2.intervention.expect("traction -> braking is not allowed");
        assert_eq!(iv.verdict, Verdict::Violates { clause: 2 });
        assert_eq!(iv.clause_text, "G(traction & !creep -> X !braking)");
        assert!(iv.n_safe > 0);
        assert!(
            d2.action >= 0.0,
            "closest safe action to -1 is coasting: {}",
            d2.action
        );
        assert_eq!(d2.action, 0.0);
    }

    #[test]
    fn full_traction_is_replaced_before_the_first_limit_drop() {
        let sh = shield("up-1");
        let mut s = sh.initial_state();
        let mut interventions = Vec::new();
        while !s.env.done {
            let d = sh.decide(&s, 1.0).unwrap();
            assert!(!d.checked.step.overspeed);
            interventions.extend(d.intervention);
            s = d.checked.next;
        }
        assert!(s.env.vel_mps == 0.0, "stopped at the stopping point");
        assert!(!interventions.is_empty());
        assert!(interventions
            .iter()
            .all(|iv| iv.clause_text == "G(within_limit)" || iv.clause_text.contains("traction")));
    }

    #[test]
    fn bad_config_names_the_key() {
        let line = Line::shipped();
        let env = TrainEnv::new(
            line.section("up-2").unwrap(),
            line.vehicle(),
            &EnvConfig::default(),
        )
        .unwrap();
        let e = Shield::new(
            &env,
            &ShieldConfig {
                action_levels: 1,
                ..ShieldConfig::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("action_levels"), "{e}");
        let e = Shield::new(
            &env,
            &ShieldConfig {
                spec: "G(within_limit) & G(speed_ok)".into(),
                ..ShieldConfig::default()
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("column 21"), "{e}");
        let e = Shield::new(
            &env,
            &ShieldConfig {
                spec: "G(within_limit) & G(traction)".into(),
                ..ShieldConfig::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, ShieldError::EmptyWinningRegion { .. }), "{e}");
    }
}
