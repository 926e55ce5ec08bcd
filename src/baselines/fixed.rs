//! Fixed (non-learning) driving policies for `ssa-drl simulate` and for tests:
//!
//! - `flat-out`: full traction, held at the static limit, latest braking (the minimum-time style);
//! - `switching:<coast_from_m>`: traction until `coast_from_m`, then coasting, then braking when
//!   the braking curve is reached (the classic traction/coast/brake energy-saving profile);
//! - `constant:<a>`: the same action on every step (no protection at all).
//!
//! The first two track a [`BrakingEnvelope`] planned with 90 % of the full brake, so the coarse
//! distance steps of the environment still meet every limit with the remaining braking margin.

use std::fmt;
use std::str::FromStr;

use crate::sim::env::{EnvState, TrainEnv};
use crate::sim::line::Section;
use crate::sim::reference::BrakingEnvelope;
use crate::sim::vehicle::Vehicle;

/// Share of the full brake the fixed policies plan with.
const PLANNING_BRAKE_SHARE: f64 = 0.9;
/// How far under the envelope (m/s) the fixed policies aim, so rounding never touches a limit.
const PLANNING_MARGIN_MPS: f64 = 0.05;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FixedPolicy {
    FlatOut,
    Switching { coast_from_m: f64 },
    Constant(f64),
}

impl FromStr for FixedPolicy {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let number = |text: &str, what: &str| -> Result<f64, String> {
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("`{text}` is not a number ({what})"))
        };
        match s.split_once(':') {
            None if s == "flat-out" => Ok(FixedPolicy::FlatOut),
            Some(("switching", x)) => {
                let coast_from_m = number(x, "coasting start in m")?;
                if coast_from_m < 0.0 {
                    return Err(format!(
                        "coasting start {coast_from_m} m must not be negative"
                    ));
                }
                Ok(FixedPolicy::Switching { coast_from_m })
            }
            Some(("constant", a)) => {
                let a = number(a, "action in [-1, 1]")?;
                if !(-1.0..=1.0).contains(&a) {
                    return Err(format!("constant action {a} must lie in [-1, 1]"));
                }
                Ok(FixedPolicy::Constant(a))
            }
            _ => Err(format!(
                "unknown policy `{s}`: use flat-out, switching:<coast_from_m> or constant:<a>"
            )),
        }
    }
}

impl fmt::Display for FixedPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FixedPolicy::FlatOut => write!(f, "flat-out"),
            FixedPolicy::Switching { coast_from_m } => write!(f, "switching:{coast_from_m}"),
            FixedPolicy::Constant(a) => write!(f, "constant:{a}"),
        }
    }
}

/// A fixed policy bound to a section.
#[derive(Debug, Clone)]
pub struct FixedController {
    policy: FixedPolicy,
    envelope: BrakingEnvelope,
}

impl FixedController {
    pub fn new(policy: FixedPolicy, section: &Section, vehicle: &Vehicle) -> FixedController {
        FixedController {
            policy,
            envelope: BrakingEnvelope::new(section, vehicle, PLANNING_BRAKE_SHARE),
        }
    }

    /// The action at `state` in `env`.
    pub fn action(&self, env: &TrainEnv, state: &EnvState) -> f64 {
        let most = match self.policy {
            FixedPolicy::Constant(a) => return a,
            FixedPolicy::FlatOut => 1.0,
            FixedPolicy::Switching { coast_from_m } if state.loc_m < coast_from_m => 1.0,
            FixedPolicy::Switching { .. } => 0.0,
        };
        self.tracking_action(env, state).min(most)
    }

    /// The action whose constant acceleration over the coming step ends exactly on the envelope's
    /// tightest point, clamped to [-1, 1].
    fn tracking_action(&self, env: &TrainEnv, state: &EnvState) -> f64 {
        let (x0, dx) = env.step_span(state.step);
        let v0 = state.vel_mps;
        let allowed = self
            .envelope
            .max_accel_over(x0, dx, v0, PLANNING_MARGIN_MPS);
        let vehicle = env.vehicle();
        let resist = -vehicle.davis_resistance_mps2(v0) + env.step_track_accel_mps2(state.step);
        let motor_force_kn = (allowed - resist) * vehicle.mass_t();
        let action = if motor_force_kn >= 0.0 {
            motor_force_kn / vehicle.max_traction_kn(v0)
        } else {
            let brake = vehicle.max_braking_kn(v0);
            if brake > 0.0 {
                motor_force_kn / brake
            } else {
                -1.0
            }
        };
        action.clamp(-1.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policies_parse_and_print() {
        for text in ["flat-out", "switching:1200", "constant:-0.5"] {
            let p: FixedPolicy = text.parse().unwrap();
            assert_eq!(p.to_string(), text);
        }
    }

    #[test]
    fn bad_policies_say_why() {
        assert!("constant:2"
            .parse::<FixedPolicy>()
            .unwrap_err()
            .contains("[-1, 1]"));
        assert!("switching:x"
            .parse::<FixedPolicy>()
            .unwrap_err()
            .contains("not a number"));
        assert!("warp"
            .parse::<FixedPolicy>()
            .unwrap_err()
            .contains("unknown policy"));
    }
}
