//! Running an episode: drive a [`TrainEnv`] from its initial state with any action source and
//! keep every step plus the episode's totals (what tables and Parquet rows are made of).

use crate::sim::env::{EnvError, EnvState, Step, TrainEnv};

/// One recorded step: the state it started from and what it did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    pub state: EnvState,
    pub step: Step,
}

/// The paper's punctuality margin (section IV): a run "meets the schedule" when it stops within
/// the scheduled running time plus this.
pub const SCHEDULE_MARGIN_S: f64 = 30.0;

/// Totals over an episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeSummary {
    pub steps: u32,
    pub return_: f64,
    pub running_time_s: f64,
    pub energy_traction_kwh: f64,
    pub energy_regen_kwh: f64,
    /// Steps on which the static limit was exceeded somewhere.
    pub overspeed_steps: u32,
    /// Steps whose jerk exceeded the comfort threshold.
    pub comfort_violations: u32,
    /// The train stopped at (or short of) the stopping point.
    pub stopped: bool,
    pub stop_short_m: f64,
    pub truncated: bool,
}

impl EpisodeSummary {
    /// Stopped at the station within the scheduled time plus [`SCHEDULE_MARGIN_S`].
    pub fn schedule_met(&self, scheduled_time_s: f64) -> bool {
        self.stopped && self.running_time_s <= scheduled_time_s + SCHEDULE_MARGIN_S
    }

    /// Energy drawn minus energy fed back (kWh).
    pub fn energy_net_kwh(&self) -> f64 {
        self.energy_traction_kwh - self.energy_regen_kwh
    }

    pub fn add(&mut self, step: &Step) {
        self.steps += 1;
        self.return_ += step.reward.total;
        self.running_time_s = step.next.time_s;
        self.energy_traction_kwh += step.energy_traction_kwh;
        self.energy_regen_kwh += step.energy_regen_kwh;
        self.overspeed_steps += u32::from(step.overspeed);
        self.comfort_violations += u32::from(step.reward.comfort > 0.0);
        if step.terminal {
            self.stopped = step.next.vel_mps == 0.0;
            self.stop_short_m = step.stop_short_m;
        }
        self.truncated = step.truncated;
    }
}

/// A whole episode.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Episode {
    pub transitions: Vec<Transition>,
    pub summary: EpisodeSummary,
}

/// Steps `env` from rest until the episode ends, asking `policy` for each action.
pub fn run_episode(
    env: &TrainEnv,
    mut policy: impl FnMut(&EnvState) -> f64,
) -> Result<Episode, EnvError> {
    let mut state = env.initial_state();
    let mut episode = Episode {
        transitions: Vec::with_capacity(env.n_steps() as usize),
        summary: EpisodeSummary::default(),
    };
    while !state.done {
        let step = env.transition(&state, policy(&state))?;
        episode.summary.add(&step);
        episode.transitions.push(Transition { state, step });
        state = step.next;
    }
    Ok(episode)
}
