//! Transfer cells (Table 5): the actor trained on the cell's source section executed on its
//! target section without further training, then the noise test (every action 1 behind the same
//! protection: shield, tree, the actor as the tree's proposer).

use rand_chacha::ChaCha8Rng;

use super::learned::{execute_trained, Execution};
use super::{CellContext, CellRunner, CellTables, Phase, RunnerError};
use crate::pipeline::vocabulary::Algo;
use crate::ssa::deployed::Disturbance;

pub(super) struct TransferRunner {
    pub(super) algo: Algo,
}

impl CellRunner for TransferRunner {
    fn run(&self, ctx: &CellContext, rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let source = ctx.config.params.source_section.as_deref().ok_or_else(|| {
            RunnerError::Failed("a transfer cell needs its source section".into())
        })?;
        let executions = [
            Execution {
                phase: Phase::Execution,
                constant: None,
                disturbance: Disturbance::NONE,
            },
            Execution {
                phase: Phase::NoiseTest,
                constant: Some(1.0),
                disturbance: Disturbance::NONE,
            },
        ];
        execute_trained(ctx, rng, self.algo, source, &executions)
    }
}
