//! The optimal-control baseline ([`crate::baselines::optimal`]) as a cell.

use std::time::Instant;

use rand_chacha::ChaCha8Rng;

use super::{
    CellContext, CellRunner, CellTables, EpisodeRow, EpisodeSteps, Phase, RunnerError, TimingRow,
};
use crate::baselines::optimal::{solve, OptimalConfig};

/// The optimal-control baseline: one deterministic DP solve under the scheduled running time,
/// replayed as every execution episode (identical; the steps table keeps the first).
pub(super) struct OptimalRunner;

impl CellRunner for OptimalRunner {
    fn run(&self, ctx: &CellContext, _rng: &mut ChaCha8Rng) -> Result<CellTables, RunnerError> {
        let start = Instant::now();
        let config = OptimalConfig {
            env: ctx.config.env.clone(),
            ..OptimalConfig::default()
        };
        let solution = solve(ctx.section, ctx.vehicle, &config)
            .map_err(|e| RunnerError::Failed(e.to_string()))?;
        let summary = solution.episode.summary;
        let mut tables = CellTables::default();
        for episode in 0..ctx.config.execution_episodes {
            tables.episodes.push(EpisodeRow {
                phase: Phase::Execution,
                episode,
                summary,
                interventions: 0,
                schedule_met: summary.schedule_met(ctx.env.scheduled_time_s()),
                policy: None,
            });
        }
        if ctx.config.execution_episodes > 0 {
            tables.steps.push(EpisodeSteps {
                phase: Phase::Execution,
                episode: 0,
                transitions: solution.episode.transitions,
                details: Vec::new(),
                supervision_kmh: Vec::new(),
            });
        }
        ctx.episodes_done(u64::from(ctx.config.execution_episodes));
        tables.timings.push(TimingRow {
            phase: Phase::Execution.as_str(),
            episodes: ctx.config.execution_episodes,
            steps: u64::from(summary.steps),
            wall_time_s: start.elapsed().as_secs_f64(),
            phases: None,
        });
        Ok(tables)
    }
}
