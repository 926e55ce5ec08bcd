//! The finite abstraction of the safety game, solved as in Alshiekh et al. 2018: states are
//! (step index, speed cell, monitor state); from a cell an action leads to every cell its exit
//! speeds may reach (an over-approximation from the same per-step acceleration bounds as the
//! envelope, from 0 up to the bound at the cell's top), and the winning set is the greatest
//! fixpoint of "some action keeps every successor winning". It is a cross-check: a test asserts
//! the grid's winning cells lie inside the analytic envelope `W`.

use crate::sim::env::TrainEnv;

use super::envelope::{Envelope, StepBound, MARGIN_MPS};
use super::monitor::{Monitor, MonitorState};

/// The solved grid game.
#[derive(Debug, Clone)]
pub struct GridGame {
    pub cell_mps: f64,
    pub n_cells: usize,
    n_q: usize,
    n_steps: u32,
    /// `[(k * n_q + q) * n_cells + c]`; row `n_steps` is the terminal layer.
    winning: Vec<bool>,
    /// Fixpoint iterations until nothing changed.
    pub iterations: usize,
}

impl GridGame {
    /// Solves the game over cells of `cell_mps` from 0 to the vehicle's line speed.
    pub fn solve(env: &TrainEnv, monitor: &Monitor, grid: &[f64], cell_mps: f64) -> GridGame {
        let n_q = monitor.n_states();
        let n = env.n_steps();
        let n_cells = (env.vehicle().max_line_speed_mps() / cell_mps).ceil() as usize;
        let layer = n_q * n_cells;
        // Greatest fixpoint: start from "everything not rejecting wins" and remove losers.
        let mut winning = vec![true; (n as usize + 1) * layer];
        for k in 0..=n as usize {
            for q in 0..n_q {
                if monitor.is_reject(MonitorState(q as u16)) {
                    winning[k * layer + q * n_cells..k * layer + (q + 1) * n_cells].fill(false);
                }
            }
        }
        let bounds: Vec<StepBound> = (0..n).map(|k| StepBound::of(env, k)).collect();
        let mut iterations = 0;
        loop {
            iterations += 1;
            let mut changed = false;
            for k in (0..n).rev() {
                let b = &bounds[k as usize];
                // Per (k + 1, q'): the number of leading winning cells, so "all cells up to j win"
                // is one comparison.
                let prefix: Vec<usize> = (0..n_q)
                    .map(|q| {
                        let row = &winning[(k as usize + 1) * layer + q * n_cells..][..n_cells];
                        row.iter().take_while(|&&w| w).count()
                    })
                    .collect();
                for q in 0..n_q {
                    let q_state = MonitorState(q as u16);
                    for c in 0..n_cells {
                        let idx = k as usize * layer + q * n_cells + c;
                        if !winning[idx] {
                            continue;
                        }
                        let top = (c + 1) as f64 * cell_mps;
                        let ok = grid.iter().any(|&a| {
                            let next_q =
                                b.possible_labels(env, a).map(|l| monitor.step(q_state, l));
                            next_q.iter().all(|&q1| !monitor.is_reject(q1))
                                && cell_action_safe(env, b, a, top, n_cells, cell_mps, || {
                                    next_q
                                        .iter()
                                        .map(|q1| prefix[q1.0 as usize])
                                        .min()
                                        .unwrap_or(0)
                                })
                        });
                        if !ok {
                            winning[idx] = false;
                            changed = true;
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        GridGame {
            cell_mps,
            n_cells,
            n_q,
            n_steps: n,
            winning,
            iterations,
        }
    }

    /// Whether cell `c` (speeds `[c, c + 1) * cell_mps`) wins at step `k` in state `q`.
    pub fn is_winning(&self, k: u32, q: MonitorState, c: usize) -> bool {
        self.winning[(k.min(self.n_steps) as usize * self.n_q + q.0 as usize) * self.n_cells + c]
    }

    /// Cells that win at `(k, q)` whose top speed exceeds the envelope's `S_k(q)` by more than
    /// the envelope's margins (must be none).
    pub fn cells_outside(&self, envelope: &Envelope, k: u32, q: MonitorState) -> usize {
        (0..self.n_cells)
            .filter(|&c| {
                self.is_winning(k, q, c)
                    && (c + 1) as f64 * self.cell_mps
                        > envelope.threshold_mps(k, q) + 2.0 * MARGIN_MPS
            })
            .count()
    }

    /// Winning cells at `(k, q)`.
    pub fn winning_cells(&self, k: u32, q: MonitorState) -> usize {
        (0..self.n_cells)
            .filter(|&c| self.is_winning(k, q, c))
            .count()
    }
}

/// Whether action `a` from every speed up to `top` stays within the step's limit and lands in
/// winning cells (all cells from 0 to the exit bound's cell, `leading_winning()` of them win).
fn cell_action_safe(
    env: &TrainEnv,
    b: &StepBound,
    a: f64,
    top: f64,
    n_cells: usize,
    cell_mps: f64,
    leading_winning: impl Fn() -> usize,
) -> bool {
    if top > b.limit_mps - MARGIN_MPS {
        return false;
    }
    let exit = b.exit_upper_mps(env, a, top);
    if b.last {
        // Must arrive at rest: the envelope's own last-step condition.
        return b.entry_threshold(env, a, f64::INFINITY) >= top;
    }
    if exit > b.limit_mps - MARGIN_MPS {
        return false;
    }
    let cell = (exit / cell_mps).floor() as usize;
    cell < n_cells && cell < leading_winning()
}
