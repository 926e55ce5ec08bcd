//! Exploration noise for DDPG (section III.C): Ornstein-Uhlenbeck noise, `eq:OUnoise`,
//! `mu(s) = mu(s | Theta) + eps, eps ~ N_OU`, and Gaussian noise, `eq:Ganoise`,
//! `mu(s) = mu(s) + lambda beta, beta ~ N(0, 1)`. The noisy action is clipped to [-1, 1].

use rand_core::Rng;

/// Which noise and its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NoiseConfig {
    /// `x <- x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1)` (Lillicrap et al.: theta 0.15,
    /// sigma 0.2, dt 1), reset to `mu` at each episode start.
    OrnsteinUhlenbeck {
        theta: f32,
        sigma: f32,
        mu: f32,
        dt: f32,
    },
    /// `lambda * N(0, 1)`, independent per step.
    Gaussian { lambda: f32 },
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig::OrnsteinUhlenbeck {
            theta: 0.15,
            sigma: 0.2,
            mu: 0.0,
            dt: 1.0,
        }
    }
}

impl NoiseConfig {
    pub fn check(&self) -> Result<(), String> {
        let ok = match *self {
            NoiseConfig::OrnsteinUhlenbeck {
                theta,
                sigma,
                mu,
                dt,
            } => theta.is_finite() && theta >= 0.0 && sigma >= 0.0 && mu.is_finite() && dt > 0.0,
            NoiseConfig::Gaussian { lambda } => lambda.is_finite() && lambda >= 0.0,
        };
        if ok {
            Ok(())
        } else {
            Err(format!(
                "{self:?}: parameters must be finite and non-negative (dt positive)"
            ))
        }
    }
}

/// A noise process with its state (the OU value).
#[derive(Debug, Clone, PartialEq)]
pub struct Noise {
    pub config: NoiseConfig,
    state: f32,
}

impl Noise {
    pub fn new(config: NoiseConfig) -> Noise {
        let mut n = Noise { config, state: 0.0 };
        n.reset();
        n
    }

    /// Back to the process mean (episode start).
    pub fn reset(&mut self) {
        self.state = match self.config {
            NoiseConfig::OrnsteinUhlenbeck { mu, .. } => mu,
            NoiseConfig::Gaussian { .. } => 0.0,
        };
    }

    /// The next noise value (advances the OU state).
    pub fn sample(&mut self, rng: &mut impl Rng) -> f32 {
        let x = self.peek(rng);
        if let NoiseConfig::OrnsteinUhlenbeck { .. } = self.config {
            self.state = x;
        }
        x
    }

    /// A draw of the next noise value that leaves the state alone: candidate actions for the
    /// searching tree ("W actions from the current policy").
    pub fn peek(&self, rng: &mut impl Rng) -> f32 {
        match self.config {
            NoiseConfig::OrnsteinUhlenbeck {
                theta,
                sigma,
                mu,
                dt,
            } => {
                self.state
                    + theta * (mu - self.state) * dt
                    + sigma * dt.sqrt() * standard_normal(rng)
            }
            NoiseConfig::Gaussian { lambda } => lambda * standard_normal(rng),
        }
    }
}

/// A standard normal draw (Box-Muller in f64 from 53-bit uniforms, one value per call so that
/// the number of RNG draws per sample is fixed).
pub fn standard_normal(rng: &mut impl Rng) -> f32 {
    let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64; // (0, 1]
    let u2 = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    fn moments(xs: &[f32]) -> (f64, f64) {
        let n = xs.len() as f64;
        let mean = xs.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = xs.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
        (mean, var)
    }

    #[test]
    fn standard_normal_has_unit_moments() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let xs: Vec<f32> = (0..100_000).map(|_| standard_normal(&mut rng)).collect();
        let (m, v) = moments(&xs);
        assert!(m.abs() < 0.02 && (v - 1.0).abs() < 0.02, "{m} {v}");
    }

    #[test]
    fn gaussian_noise_scales_by_lambda() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut n = Noise::new(NoiseConfig::Gaussian { lambda: 0.3 });
        let xs: Vec<f32> = (0..50_000).map(|_| n.sample(&mut rng)).collect();
        let (_, v) = moments(&xs);
        assert!((v.sqrt() - 0.3).abs() < 0.01);
    }

    #[test]
    fn ou_noise_is_autocorrelated_with_the_stationary_variance() {
        // Stationary variance of the discrete OU: sigma^2 dt / (1 - (1 - theta dt)^2).
        let (theta, sigma) = (0.15_f32, 0.2_f32);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut n = Noise::new(NoiseConfig::OrnsteinUhlenbeck {
            theta,
            sigma,
            mu: 0.0,
            dt: 1.0,
        });
        let xs: Vec<f32> = (0..200_000).map(|_| n.sample(&mut rng)).collect();
        let (_, v) = moments(&xs);
        let expected = (sigma * sigma / (1.0 - (1.0 - theta).powi(2))) as f64;
        assert!((v / expected - 1.0).abs() < 0.1, "{v} vs {expected}");
        let lag1: f64 =
            xs.windows(2).map(|w| (w[0] * w[1]) as f64).sum::<f64>() / (xs.len() - 1) as f64 / v;
        assert!((lag1 - 0.85).abs() < 0.05, "lag-1 correlation {lag1}");
        n.reset();
        assert_eq!(n.state, 0.0);
    }
}
