//! Robustness cells (fig:robustnessv): the policy trained on the cell's own section executed with
//! each action disturbed with probability `epsilon_r` by `U[-delta_r, delta_r]` before the shield
//! (the undisturbed original is the cell with both 0).

use rand_chacha::ChaCha8Rng;

use super::learned::{execute_trained, Execution};
use super::{CellContext, CellRunner, CellTables, Phase, RunnerError};
use crate::pipeline::vocabulary::Algo;

pub(super) struct RobustnessRunner {
    pub(super) algo: Algo,
}

impl CellRunner for RobustnessRunner {
    fn run(&self, ctx: &CellContext, rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let executions = [Execution {
            phase: Phase::Execution,
            constant: None,
            disturbance: ctx.config.params.disturbance(),
        }];
        execute_trained(ctx, rng, self.algo, &ctx.config.section, &executions)
    }
}
