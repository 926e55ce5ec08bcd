//! The analytic winning region `W`: the speed supervision envelope.
//!
//! For the distance-stepped train the safety game's state is (step index `k`, monitor state `q`,
//! entry speed `v`); position and monitor state are finite, speed is not. `W_k(q)` is represented
//! by a threshold `S_k(q)` (m/s): every `v` in `[0, S_k(q)]` is winning, with a *witness* action
//! of the shield's grid that keeps the run safe from all of them at once. The thresholds come
//! from backward induction over the steps, from the stopping point (arrive at rest) and from
//! every limit drop, i.e. backward integration of the braking curve, where the monitor decides
//! which modes are admissible (so the mandatory coasting step between traction and braking is
//! part of the induction, not a special case).
//!
//! Soundness does not rest on the train being monotone in speed (it is not: braking jumps up
//! above 100 km/h and traction is discontinuous at 57 km/h). Each grid action's resulting
//! acceleration is bounded above by a constant over the step, valid at every speed up to the
//! step's limit:
//! - braking `a < 0`: `max(a * B_min / m + track, -d_max)`, `B_min` the lowest braking force of
//!   the curve over `[0, limit]` (exact, [`crate::sim::vehicle::Vehicle::min_braking_kn`]);
//! - coasting: `track` (Davis resistance is never negative);
//! - traction: `max(a_max, track)` (the drive's limiter);
//!
//! where `track` is the step's averaged gravity and curve term. With that bound `a_up`, the exit
//! speed of the environment's step satisfies `v1^2 <= max(floor^2, v^2 + 2 a_up dx)` (the floor
//! clamp and the brake cut-back only raise it to the floor), a *monotone* function of `v`, and the
//! speed anywhere on the step is at most `max(v, v1)`. So if the bound at `v = S` meets the
//! conditions, every lower speed does too. A step must respect the lowest limit anywhere on
//! `[x, x + dx]`; the last step must arrive at rest (`v1 <= STOP_TOLERANCE_MPS`). A margin of
//! [`MARGIN_MPS`] absorbs floating-point rounding in the environment's arithmetic.
//!
//! The letter of a step is known from the action up to one proposition: whether a step but the
//! last ends at creep speed (`creep`) depends on the speed. The induction takes every possible
//! letter: an action is admissible in `q` only if the monitor accepts each, and its threshold is
//! the lowest over their successors, so the witness is safe whichever letter the step has.

use crate::sim::env::{Mode, TrainEnv, STOP_TOLERANCE_MPS};

use super::ltl::{Labels, Prop};
use super::monitor::{Monitor, MonitorState};

/// Speed margin (m/s) between the envelope and the limits it protects.
pub const MARGIN_MPS: f64 = 1e-4;

/// Arrival speed (m/s) the envelope aims for on the last step: inside the stop tolerance.
const STOP_TARGET_MPS: f64 = 0.9 * STOP_TOLERANCE_MPS;

/// `S_k(q)` for every step and monitor state, with the witness grid action.
#[derive(Debug, Clone)]
pub struct Envelope {
    n_q: usize,
    n_steps: u32,
    /// `[k * n_q + q]`; `-inf` where `W_k(q)` is empty. Row `n_steps` (after the last step) is
    /// `+inf` for every non-rejecting state.
    threshold_mps: Vec<f64>,
    /// Index into the grid of the action that realises `S_k(q)` (`u16::MAX` if none).
    witness: Vec<u16>,
}

impl Envelope {
    /// Backward induction over the steps: `S_k(q) = max_a thr(k, q, a)` over the grid actions `a`
    /// whose certified label `q` accepts.
    pub fn compute(env: &TrainEnv, monitor: &Monitor, grid: &[f64]) -> Envelope {
        let n_q = monitor.n_states();
        let n = env.n_steps();
        let mut threshold_mps = vec![f64::NEG_INFINITY; (n as usize + 1) * n_q];
        let mut witness = vec![u16::MAX; n as usize * n_q];
        for q in 0..n_q {
            if !monitor.is_reject(MonitorState(q as u16)) {
                threshold_mps[n as usize * n_q + q] = f64::INFINITY;
            }
        }
        for k in (0..n).rev() {
            let b = StepBound::of(env, k);
            for q in 0..n_q {
                let q_state = MonitorState(q as u16);
                if monitor.is_reject(q_state) {
                    continue;
                }
                let mut best = f64::NEG_INFINITY;
                let mut best_i = u16::MAX;
                for (i, &a) in grid.iter().enumerate() {
                    // The step's letter is one of `possible_labels`: admissible only if every one
                    // is accepted, and only as good as the worst successor.
                    let mut thr = f64::INFINITY;
                    for labels in b.possible_labels(env, a) {
                        let next_q = monitor.step(q_state, labels);
                        if monitor.is_reject(next_q) {
                            thr = f64::NEG_INFINITY;
                            break;
                        }
                        let s_next = threshold_mps[(k as usize + 1) * n_q + next_q.0 as usize];
                        thr = thr.min(b.entry_threshold(env, a, s_next));
                    }
                    if thr > best {
                        best = thr;
                        best_i = i as u16;
                    }
                }
                if best >= 0.0 {
                    threshold_mps[k as usize * n_q + q] = best;
                    witness[k as usize * n_q + q] = best_i;
                }
            }
        }
        Envelope {
            n_q,
            n_steps: n,
            threshold_mps,
            witness,
        }
    }

    /// The tables as stored in an exported controller: `(n_q, n_steps, thresholds, witnesses)`,
    /// `thresholds` indexed `[k * n_q + q]` over `n_steps + 1` rows, `witnesses` over `n_steps`.
    pub fn tables(&self) -> (usize, u32, &[f64], &[u16]) {
        (self.n_q, self.n_steps, &self.threshold_mps, &self.witness)
    }

    /// The envelope from stored [`Envelope::tables`], checked for shape and values (no NaN, a
    /// witness inside the grid of `grid_len` actions): the runtime of an exported controller,
    /// which does not solve the game again.
    pub fn from_tables(
        n_q: usize,
        n_steps: u32,
        threshold_mps: Vec<f64>,
        witness: Vec<u16>,
        grid_len: usize,
    ) -> Result<Envelope, String> {
        let rows = n_steps as usize;
        if threshold_mps.len() != (rows + 1) * n_q || witness.len() != rows * n_q {
            return Err(format!(
                "tables of {} thresholds and {} witnesses do not fit {n_steps} steps x {n_q} \
                 monitor states",
                threshold_mps.len(),
                witness.len()
            ));
        }
        if threshold_mps.iter().any(|t| t.is_nan()) {
            return Err("a threshold is NaN".into());
        }
        if witness
            .iter()
            .any(|&w| w != u16::MAX && usize::from(w) >= grid_len)
        {
            return Err(format!(
                "a witness lies outside the grid of {grid_len} actions"
            ));
        }
        Ok(Envelope {
            n_q,
            n_steps,
            threshold_mps,
            witness,
        })
    }

    /// `S_k(q)` (m/s); `-inf` if `W_k(q)` is empty, `+inf` after the last step.
    #[inline]
    pub fn threshold_mps(&self, k: u32, q: MonitorState) -> f64 {
        self.threshold_mps[k.min(self.n_steps) as usize * self.n_q + q.0 as usize]
    }

    /// Whether entering step `k` at `v_mps` in monitor state `q` lies in `W`.
    #[inline]
    pub fn contains(&self, k: u32, q: MonitorState, v_mps: f64) -> bool {
        v_mps <= self.threshold_mps(k, q)
    }

    /// The grid index of the action `W` was computed with at `(k, q)`.
    pub fn witness(&self, k: u32, q: MonitorState) -> Option<usize> {
        if k >= self.n_steps {
            return None;
        }
        let w = self.witness[k as usize * self.n_q + q.0 as usize];
        (w != u16::MAX).then_some(w as usize)
    }
}

/// The per-step quantities the bounds need.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepBound {
    pub last: bool,
    pub dx_m: f64,
    pub limit_mps: f64,
    pub track_mps2: f64,
    pub min_braking_mps2: f64,
    pub floor_mps: f64,
    pub max_accel_mps2: f64,
    pub max_decel_mps2: f64,
}

impl StepBound {
    pub(crate) fn of(env: &TrainEnv, k: u32) -> StepBound {
        let vehicle = env.vehicle();
        let limit_mps = env.step_limit_mps(k);
        StepBound {
            last: k + 1 == env.n_steps(),
            dx_m: env.step_span(k).1,
            limit_mps,
            track_mps2: env.step_track_accel_mps2(k),
            min_braking_mps2: vehicle.min_braking_kn(limit_mps) / vehicle.mass_t(),
            floor_mps: env.speed_floor_mps(),
            max_accel_mps2: vehicle.max_acceleration_mps2(),
            max_decel_mps2: vehicle.max_deceleration_mps2(),
        }
    }

    /// Upper bound on the resulting acceleration of action `a` at any speed in `[0, limit]`.
    pub(crate) fn accel_upper_mps2(&self, env: &TrainEnv, a: f64) -> f64 {
        match env.mode_of(a) {
            Mode::Braking => {
                (a * self.min_braking_mps2 + self.track_mps2).max(-self.max_decel_mps2)
            }
            Mode::Coasting => self.track_mps2,
            Mode::Traction => self.max_accel_mps2.max(self.track_mps2),
        }
    }

    /// The labels action `a`'s step may have from any speed the envelope admits: its mode,
    /// within the limit, above the floor (every step but the last ends at or above it), at rest
    /// after the last. Whether a step but the last ends at creep speed depends on the speed, so
    /// both letters are possible there (the same letter twice where it cannot creep).
    pub(crate) fn possible_labels(&self, env: &TrainEnv, a: f64) -> [Labels; 2] {
        let mode = match env.mode_of(a) {
            Mode::Traction => Prop::Traction,
            Mode::Coasting => Prop::Coasting,
            Mode::Braking => Prop::Braking,
        };
        let end = if self.last {
            Prop::Stopped
        } else {
            Prop::AboveFloor
        };
        let l = Labels::default()
            .with(mode)
            .with(Prop::WithinLimit)
            .with(end);
        if !self.last && env.creep_speed_mps() > 0.0 {
            [l, l.with(Prop::Creep)]
        } else {
            [l, l]
        }
    }

    /// Highest entry speed (m/s) from which action `a` keeps the step within its limit and ends
    /// at or below `s_next` (or at rest, on the last step); `-inf` if none.
    pub(crate) fn entry_threshold(&self, env: &TrainEnv, a: f64, s_next: f64) -> f64 {
        let a_up = self.accel_upper_mps2(env, a);
        let room = if self.last {
            STOP_TARGET_MPS * STOP_TARGET_MPS - 2.0 * a_up * self.dx_m
        } else {
            let exit = s_next.min(self.limit_mps) - MARGIN_MPS;
            if exit < self.floor_mps {
                return f64::NEG_INFINITY;
            }
            exit * exit - 2.0 * a_up * self.dx_m
        };
        if room < 0.0 {
            return f64::NEG_INFINITY;
        }
        let thr = room.sqrt().min(self.limit_mps) - MARGIN_MPS;
        if thr < 0.0 {
            f64::NEG_INFINITY
        } else {
            thr
        }
    }

    /// Upper bound on the exit speed (m/s) of action `a` from entry speed `v` (not the last step).
    pub(crate) fn exit_upper_mps(&self, env: &TrainEnv, a: f64, v: f64) -> f64 {
        let a_up = self.accel_upper_mps2(env, a);
        let floor_sq = if self.last {
            0.0
        } else {
            self.floor_mps * self.floor_mps
        };
        (v * v + 2.0 * a_up * self.dx_m).max(floor_sq).sqrt()
    }
}
