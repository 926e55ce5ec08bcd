//! Fixed policies (flat-out, switching, constant): no training, no RNG.

use std::time::Instant;

use rand_chacha::ChaCha8Rng;

use super::{
    CellContext, CellRunner, CellTables, EpisodeRow, EpisodeSteps, Phase, RunnerError, TimingRow,
};
use crate::baselines::fixed::{FixedController, FixedPolicy};
use crate::sim::episode::run_episode;

/// A fixed policy: no training, `execution_episodes` episodes (deterministic, so identical).
pub(super) struct FixedRunner {
    pub(super) policy: FixedPolicy,
}

impl CellRunner for FixedRunner {
    fn run(&self, ctx: &CellContext, _rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let start = Instant::now();
        let controller = FixedController::new(self.policy, ctx.section, ctx.vehicle);
        let mut tables = CellTables::default();
        let mut steps = 0u64;
        for episode in 0..ctx.config.execution_episodes {
            ctx.check_stop()?;
            let run = run_episode(ctx.env, |s| controller.action(ctx.env, s))?;
            steps += u64::from(run.summary.steps);
            tables.episodes.push(EpisodeRow {
                phase: Phase::Execution,
                episode,
                summary: run.summary,
                interventions: 0,
                schedule_met: run.summary.schedule_met(ctx.env.scheduled_time_s()),
                policy: None,
            });
            tables.steps.push(EpisodeSteps {
                phase: Phase::Execution,
                episode,
                transitions: run.transitions,
                details: Vec::new(),
                supervision_kmh: Vec::new(),
            });
            ctx.episodes_done(u64::from(episode) + 1);
        }
        tables.timings.push(TimingRow {
            phase: Phase::Execution.as_str(),
            episodes: ctx.config.execution_episodes,
            steps,
            wall_time_s: start.elapsed().as_secs_f64(),
            phases: None,
        });
        Ok(tables)
    }
}
