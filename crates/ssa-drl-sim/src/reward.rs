//! The reward of section III.E: R_t = -E_t - D^T_t - C_t (`eq:energy`, `eq:time`, `eq:comfort`,
//! `eq:reward`), weights from the paper's main-parameters table (`table1`).
//!
//! - E_t (`eq:energy`), energy, in weighted kWh: alpha_tr * E_tr while tracting; while braking the
//!   regenerated energy enters negatively, alpha_re * (-E_re), so regeneration is rewarded.
//! - D^T_t (`eq:time`), punctuality: at the terminal step alpha_T * |T_total - T_sch| (s); at every
//!   other step alpha'_T * |v_t - v_bar| (m/s), where v_t = dx / dt is the step's average speed
//!   and v_bar = length / T_sch the average speed the schedule asks for.
//! - C_t (`eq:comfort`), comfort: kappa when the jerk |a_t - a_{t-1}| / dt (m/s^3) exceeds sigma.

use serde::{Deserialize, Serialize};

/// Weights of `eq:energy`, `eq:time`, `eq:comfort`, `eq:reward`; defaults are `table1` of the
/// paper.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// alpha_{E^tr}: per kWh of traction energy drawn.
    pub traction_energy: f64,
    /// alpha_{E^re}: per kWh of regenerated energy fed back (enters with a negative sign).
    pub regen_energy: f64,
    /// alpha_{D^T}: per second of terminal deviation from the schedule.
    pub terminal_time: f64,
    /// alpha'_{D^T}: per m/s of a step's average speed away from the scheduled average speed.
    pub step_speed: f64,
    /// kappa: penalty for an uncomfortable step.
    pub comfort_penalty: f64,
    /// sigma: jerk threshold (m/s^3) above which a step is uncomfortable.
    pub comfort_jerk_threshold_mps3: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        RewardWeights {
            traction_energy: 3.0,
            regen_energy: 3.0,
            terminal_time: 15.0,
            step_speed: 25.0,
            comfort_penalty: 10.0,
            comfort_jerk_threshold_mps3: 3.0,
        }
    }
}

/// The three terms of a step's reward (each a cost, >= 0 except the energy term while braking)
/// and their total R_t = -E_t - D^T_t - C_t.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    pub energy: f64,
    pub time: f64,
    pub comfort: f64,
    pub total: f64,
}

/// What a step contributes to the reward.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepFacts {
    pub energy_traction_kwh: f64,
    pub energy_regen_kwh: f64,
    pub avg_speed_mps: f64,
    pub jerk_mps3: f64,
    /// `Some(total running time)` at the terminal step.
    pub terminal_time_s: Option<f64>,
}

impl RewardWeights {
    /// `eq:energy`, `eq:time`, `eq:comfort`, `eq:reward` for one step; `scheduled_time_s` and
    /// `scheduled_avg_speed_mps` come from the section's schedule.
    pub(crate) fn evaluate(
        &self,
        facts: &StepFacts,
        scheduled_time_s: f64,
        scheduled_avg_speed_mps: f64,
    ) -> RewardTerms {
        let energy = self.traction_energy * facts.energy_traction_kwh
            - self.regen_energy * facts.energy_regen_kwh;
        let time = match facts.terminal_time_s {
            Some(total) => self.terminal_time * (total - scheduled_time_s).abs(),
            None => self.step_speed * (facts.avg_speed_mps - scheduled_avg_speed_mps).abs(),
        };
        let comfort = if facts.jerk_mps3 > self.comfort_jerk_threshold_mps3 {
            self.comfort_penalty
        } else {
            0.0
        };
        RewardTerms {
            energy,
            time,
            comfort,
            total: -energy - time - comfort,
        }
    }

    /// Every weight finite and non-negative; the error names the key.
    pub fn check(&self) -> Result<(), (String, String)> {
        for (key, value) in [
            ("traction_energy", self.traction_energy),
            ("regen_energy", self.regen_energy),
            ("terminal_time", self.terminal_time),
            ("step_speed", self.step_speed),
            ("comfort_penalty", self.comfort_penalty),
            (
                "comfort_jerk_threshold_mps3",
                self.comfort_jerk_threshold_mps3,
            ),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err((
                    key.to_string(),
                    format!("{value} must be a finite non-negative number"),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts() -> StepFacts {
        StepFacts {
            energy_traction_kwh: 0.0,
            energy_regen_kwh: 0.0,
            avg_speed_mps: 20.0,
            jerk_mps3: 0.0,
            terminal_time_s: None,
        }
    }

    #[test]
    fn traction_costs_and_regeneration_pays() {
        let w = RewardWeights::default();
        let tract = w.evaluate(
            &StepFacts {
                energy_traction_kwh: 2.0,
                ..facts()
            },
            100.0,
            20.0,
        );
        assert_eq!(tract.energy, 6.0);
        assert_eq!(tract.total, -6.0);
        let brake = w.evaluate(
            &StepFacts {
                energy_regen_kwh: 1.0,
                ..facts()
            },
            100.0,
            20.0,
        );
        assert_eq!(brake.energy, -3.0);
        assert_eq!(brake.total, 3.0);
    }

    #[test]
    fn time_term_switches_at_the_terminal_step() {
        let w = RewardWeights::default();
        let mid = w.evaluate(&facts(), 100.0, 18.0);
        assert_eq!(mid.time, 25.0 * 2.0);
        let end = w.evaluate(
            &StepFacts {
                terminal_time_s: Some(110.0),
                ..facts()
            },
            100.0,
            18.0,
        );
        assert_eq!(end.time, 15.0 * 10.0);
    }

    #[test]
    fn comfort_penalty_above_the_jerk_threshold_only() {
        let w = RewardWeights::default();
        let calm = w.evaluate(
            &StepFacts {
                jerk_mps3: 2.9,
                ..facts()
            },
            100.0,
            20.0,
        );
        assert_eq!(calm.comfort, 0.0);
        let jerky = w.evaluate(
            &StepFacts {
                jerk_mps3: 3.1,
                ..facts()
            },
            100.0,
            20.0,
        );
        assert_eq!(jerky.comfort, 10.0);
    }

    #[test]
    fn negative_or_nan_weights_are_rejected() {
        let bad = RewardWeights {
            step_speed: -1.0,
            ..RewardWeights::default()
        };
        assert_eq!(bad.check().unwrap_err().0, "step_speed");
        let nan = RewardWeights {
            comfort_penalty: f64::NAN,
            ..RewardWeights::default()
        };
        assert_eq!(nan.check().unwrap_err().0, "comfort_penalty");
    }
}
