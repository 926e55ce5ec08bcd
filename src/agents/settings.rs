//! `[ddpg]` and `[sac]` as a user writes them (serde, `deny_unknown_fields`, every key optional,
//! the defaults taken from the configs' own `Default`s: `table2`) and their validation into
//! [`DdpgConfig`] and [`SacConfig`] (`TryFrom`, with `[training]`'s minibatches); every problem
//! names its full key (`ddpg.tau`).

use serde::{Deserialize, Serialize};

use super::{DdpgConfig, NoiseConfig, SacConfig, Temperature};
use crate::settings::{
    layers, learning_rate, non_negative, positive, problem, soft_update, unit_interval, widen,
    Checked, Problem,
};

/// The replay settings both agents take from `[training]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Minibatches {
    pub batch_size: usize,
    pub replay_capacity: usize,
}

/// `[ddpg]`: networks, learning rates, discount, soft update and exploration noise (`eq:OUnoise`,
/// `eq:Ganoise`). Minibatch and replay size are in `[training]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpgSettings {
    /// Hidden layer widths of actor and critic.
    pub hidden: Vec<i64>,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub gamma: f64,
    pub tau: f64,
    /// `ou` (Ornstein-Uhlenbeck, `eq:OUnoise`) or `gaussian` (`eq:Ganoise`).
    pub noise: NoiseKind,
    pub ou_theta: f64,
    pub ou_sigma: f64,
    pub ou_mu: f64,
    pub ou_dt: f64,
    /// lambda of the Gaussian noise (used with `noise = "gaussian"`).
    pub gaussian_lambda: f64,
}

/// DDPG's exploration noise process (its parameters are the section's `ou_*` and
/// `gaussian_lambda` keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    Ou,
    Gaussian,
}

impl Default for DdpgSettings {
    fn default() -> Self {
        let d = DdpgConfig::default();
        // The OU parameters default to Lillicrap et al.'s; lambda to 0.1 (no published value).
        let (noise, (theta, sigma, mu, dt), lambda) = match d.noise {
            NoiseConfig::OrnsteinUhlenbeck {
                theta,
                sigma,
                mu,
                dt,
            } => (NoiseKind::Ou, (theta, sigma, mu, dt), 0.1),
            NoiseConfig::Gaussian { lambda } => {
                (NoiseKind::Gaussian, (0.15, 0.2, 0.0, 1.0), lambda)
            }
        };
        DdpgSettings {
            hidden: d.hidden.iter().map(|&n| n as i64).collect(),
            actor_lr: widen(d.actor_lr),
            critic_lr: widen(d.critic_lr),
            gamma: widen(d.gamma),
            tau: widen(d.tau),
            noise,
            ou_theta: widen(theta),
            ou_sigma: widen(sigma),
            ou_mu: widen(mu),
            ou_dt: widen(dt),
            gaussian_lambda: widen(lambda),
        }
    }
}

/// `[ddpg]` with `[training]`'s minibatches.
impl TryFrom<(&DdpgSettings, Minibatches)> for DdpgConfig {
    type Error = Problem;

    fn try_from((s, training): (&DdpgSettings, Minibatches)) -> Checked<DdpgConfig> {
        let noise = if s.noise == NoiseKind::Ou {
            if !s.ou_mu.is_finite() {
                return Err(problem("ddpg.ou_mu", format!("{} must be finite", s.ou_mu)));
            }
            NoiseConfig::OrnsteinUhlenbeck {
                theta: non_negative("ddpg.ou_theta", s.ou_theta)? as f32,
                sigma: non_negative("ddpg.ou_sigma", s.ou_sigma)? as f32,
                mu: s.ou_mu as f32,
                dt: positive("ddpg.ou_dt", s.ou_dt)? as f32,
            }
        } else {
            NoiseConfig::Gaussian {
                lambda: non_negative("ddpg.gaussian_lambda", s.gaussian_lambda)? as f32,
            }
        };
        let config = DdpgConfig {
            hidden: layers("ddpg.hidden", &s.hidden)?,
            actor_lr: learning_rate("ddpg.actor_lr", s.actor_lr)?,
            critic_lr: learning_rate("ddpg.critic_lr", s.critic_lr)?,
            gamma: unit_interval("ddpg.gamma", s.gamma)? as f32,
            tau: soft_update("ddpg.tau", s.tau)?,
            batch_size: training.batch_size,
            replay_capacity: training.replay_capacity,
            noise,
        };
        // The agent's own check is the last word (it names its field).
        config.check().map_err(|p| problem("ddpg", p))?;
        Ok(config)
    }
}

/// `[sac]`: the original SAC's networks, learning rates and entropy temperature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacSettings {
    pub hidden: Vec<i64>,
    /// The policy network's learning rate.
    pub actor_lr: f64,
    /// The state-value network V's learning rate.
    pub value_lr: f64,
    /// The two soft Q networks' learning rate.
    pub q_lr: f64,
    pub gamma: f64,
    pub tau: f64,
    /// The entropy temperature (the initial one with `auto_alpha`).
    pub alpha: f64,
    /// Tune alpha towards `target_entropy` by gradient descent on `log alpha`.
    pub auto_alpha: bool,
    pub alpha_lr: f64,
    pub target_entropy: f64,
}

impl Default for SacSettings {
    fn default() -> Self {
        let d = SacConfig::default();
        let (alpha, auto_alpha, alpha_lr, target_entropy) = match d.temperature {
            Temperature::Fixed(a) => (a, false, 3e-4, -1.0),
            Temperature::Auto {
                initial,
                lr,
                target_entropy,
            } => (initial, true, lr, target_entropy),
        };
        SacSettings {
            hidden: d.hidden.iter().map(|&n| n as i64).collect(),
            actor_lr: widen(d.actor_lr),
            value_lr: widen(d.value_lr),
            q_lr: widen(d.q_lr),
            gamma: widen(d.gamma),
            tau: widen(d.tau),
            alpha: widen(alpha),
            auto_alpha,
            alpha_lr: widen(alpha_lr),
            target_entropy: widen(target_entropy),
        }
    }
}

/// `[sac]` with `[training]`'s minibatches.
impl TryFrom<(&SacSettings, Minibatches)> for SacConfig {
    type Error = Problem;

    fn try_from((s, training): (&SacSettings, Minibatches)) -> Checked<SacConfig> {
        let temperature = if s.auto_alpha {
            if !s.target_entropy.is_finite() {
                return Err(problem(
                    "sac.target_entropy",
                    format!("{} must be finite", s.target_entropy),
                ));
            }
            Temperature::Auto {
                initial: positive("sac.alpha", s.alpha)? as f32,
                lr: learning_rate("sac.alpha_lr", s.alpha_lr)?,
                target_entropy: s.target_entropy as f32,
            }
        } else {
            Temperature::Fixed(non_negative("sac.alpha", s.alpha)? as f32)
        };
        let config = SacConfig {
            hidden: layers("sac.hidden", &s.hidden)?,
            actor_lr: learning_rate("sac.actor_lr", s.actor_lr)?,
            value_lr: learning_rate("sac.value_lr", s.value_lr)?,
            q_lr: learning_rate("sac.q_lr", s.q_lr)?,
            gamma: unit_interval("sac.gamma", s.gamma)? as f32,
            tau: soft_update("sac.tau", s.tau)?,
            temperature,
            batch_size: training.batch_size,
            replay_capacity: training.replay_capacity,
        };
        config.check().map_err(|p| problem("sac", p))?;
        Ok(config)
    }
}
