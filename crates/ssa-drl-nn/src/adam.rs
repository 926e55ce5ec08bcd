//! Adam (Kingma and Ba, with PyTorch's defaults and update form) and the soft target update
//! `theta' <- tau theta + (1 - tau) theta'` of DDPG and SAC.

use crate::kernels::{self, AdamCoefficients};
use crate::mlp::{Mlp, MlpGrads};

/// Adam settings; `Default` is PyTorch's (betas 0.9, 0.999, eps 1e-8) with a learning rate of 1e-3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

impl AdamConfig {
    pub fn with_lr(lr: f32) -> AdamConfig {
        AdamConfig {
            lr,
            ..AdamConfig::default()
        }
    }
}

/// Adam state for a list of parameter tensors: first and second moments and the step count.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub config: AdamConfig,
    /// Steps taken so far (the bias corrections use it).
    pub t: u64,
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

impl Adam {
    /// Zero moments for tensors of the given lengths.
    pub fn new(config: AdamConfig, sizes: &[usize]) -> Adam {
        Adam {
            config,
            t: 0,
            m: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            v: sizes.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }

    /// Zero moments for every tensor of `net`.
    pub fn for_mlp(config: AdamConfig, net: &Mlp) -> Adam {
        let sizes: Vec<usize> = net.tensors().map(<[f32]>::len).collect();
        Adam::new(config, &sizes)
    }

    /// One step on a network from its gradients.
    pub fn step_mlp(&mut self, net: &mut Mlp, grads: &MlpGrads) {
        self.step(net.params_mut(), grads.tensors());
    }

    /// One step on a list of tensors (in the order the state was built with).
    pub fn step<'p, 'g>(
        &mut self,
        params: impl Iterator<Item = &'p mut [f32]>,
        grads: impl Iterator<Item = &'g [f32]>,
    ) {
        self.t += 1;
        let c = self.config;
        let bc1 = 1.0 - (c.beta1 as f64).powi(self.t as i32);
        let bc2 = 1.0 - (c.beta2 as f64).powi(self.t as i32);
        let coef = AdamCoefficients {
            beta1: c.beta1,
            beta2: c.beta2,
            step_size: (c.lr as f64 / bc1) as f32,
            inv_sqrt_bc2: (1.0 / bc2.sqrt()) as f32,
            eps: c.eps,
        };
        for (((p, g), m), v) in params.zip(grads).zip(&mut self.m).zip(&mut self.v) {
            assert!(p.len() == g.len() && p.len() == m.len(), "tensor shapes");
            kernels::adam_update(coef, p, g, m, v);
        }
    }
}

/// Soft (Polyak) target update, `target <- tau * online + (1 - tau) * target`.
pub fn soft_update(target: &mut Mlp, online: &Mlp, tau: f32) {
    for (t, o) in target.params_mut().zip(online.tensors()) {
        assert_eq!(t.len(), o.len(), "tensor shapes");
        kernels::soft_update(t, o, tau);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_the_learning_rate() {
        // With bias correction, step 1 is lr * g / (|g| + eps): a sign step of size lr.
        let mut adam = Adam::new(AdamConfig::with_lr(0.1), &[3]);
        let mut p = [1.0_f32, 1.0, 1.0];
        let g = [2.0_f32, -0.5, 0.0];
        adam.step(std::iter::once(&mut p[..]), std::iter::once(&g[..]));
        assert!((p[0] - 0.9).abs() < 1e-6);
        assert!((p[1] - 1.1).abs() < 1e-6);
        assert_eq!(p[2], 1.0);
        assert_eq!(adam.t, 1);
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut adam = Adam::new(AdamConfig::with_lr(0.05), &[2]);
        let mut p = [3.0_f32, -2.0];
        for _ in 0..2000 {
            let g: Vec<f32> = p.iter().map(|x| 2.0 * (x - 0.5)).collect();
            adam.step(std::iter::once(&mut p[..]), std::iter::once(&g[..]));
        }
        assert!(p.iter().all(|x| (x - 0.5).abs() < 1e-2), "{p:?}");
    }
}
