//! Running an episode: drive a [`TrainEnv`] from its initial state with any action source and
//! keep every step plus the episode's totals (what tables and Parquet rows are made of).

use crate::env::{EnvError, EnvState, Step, TrainEnv};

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
    /// The reward's cost terms summed over the episode: `return = -(reward_energy +
    /// reward_time_steps + reward_time_terminal + reward_comfort)` (`eq:energy`, `eq:time`,
    /// `eq:comfort`, `eq:reward`: E_t, the mid-step and the terminal D^T_t, C_t).
    pub reward_energy: f64,
    pub reward_time_steps: f64,
    pub reward_time_terminal: f64,
    pub reward_comfort: f64,
}

impl EpisodeSummary {
    /// Stopped at the station within the scheduled time plus [`SCHEDULE_MARGIN_S`].
    #[inline]
    pub fn schedule_met(&self, scheduled_time_s: f64) -> bool {
        self.stopped && self.running_time_s <= scheduled_time_s + SCHEDULE_MARGIN_S
    }

    /// Energy drawn minus energy fed back (kWh).
    #[inline]
    pub fn energy_net_kwh(&self) -> f64 {
        self.energy_traction_kwh - self.energy_regen_kwh
    }

    #[inline]
    pub fn add(&mut self, step: &Step) {
        self.steps += 1;
        self.return_ += step.reward.total;
        self.running_time_s = step.next.time_s;
        self.energy_traction_kwh += step.energy_traction_kwh;
        self.energy_regen_kwh += step.energy_regen_kwh;
        self.overspeed_steps += u32::from(step.overspeed);
        self.comfort_violations += u32::from(step.reward.comfort > 0.0);
        self.reward_energy += step.reward.energy;
        if step.terminal {
            self.reward_time_terminal += step.reward.time;
        } else {
            self.reward_time_steps += step.reward.time;
        }
        self.reward_comfort += step.reward.comfort;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::EnvConfig;
    use crate::line::Line;

    #[test]
    fn the_reward_terms_add_up_to_the_return() {
        let line = Line::shipped();
        for id in ["up-3", "down-4"] {
            let env = TrainEnv::new(
                line.section(id).unwrap(),
                line.vehicle(),
                &EnvConfig::default(),
            )
            .unwrap();
            let e = run_episode(&env, |s| if s.step % 7 == 3 { -0.5 } else { 0.4 }).unwrap();
            let s = e.summary;
            let terms =
                s.reward_energy + s.reward_time_steps + s.reward_time_terminal + s.reward_comfort;
            assert!(
                (s.return_ + terms).abs() < 1e-9 * s.return_.abs(),
                "{id}: {s:?}"
            );
            assert!(s.reward_time_steps > 0.0 && s.reward_time_terminal >= 0.0);
        }
    }
}
