//! Adam (Kingma and Ba, with PyTorch's defaults and update form) and the soft target update
//! `theta' <- tau theta + (1 - tau) theta'` of DDPG and SAC.

use super::mlp::{Mlp, MlpGrads};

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
        let coef = Coefficients {
            beta1: c.beta1,
            beta2: c.beta2,
            step_size: (c.lr as f64 / bc1) as f32,
            inv_sqrt_bc2: (1.0 / bc2.sqrt()) as f32,
            eps: c.eps,
        };
        for (((p, g), m), v) in params.zip(grads).zip(&mut self.m).zip(&mut self.v) {
            assert!(p.len() == g.len() && p.len() == m.len(), "tensor shapes");
            adam_tensor(coef, p, g, m, v);
        }
    }
}

#[derive(Clone, Copy)]
struct Coefficients {
    beta1: f32,
    beta2: f32,
    step_size: f32,
    inv_sqrt_bc2: f32,
    eps: f32,
}

fn adam_tensor(c: Coefficients, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            unsafe { adam_tensor_avx512(c, p, g, m, v) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            unsafe { adam_tensor_avx2(c, p, g, m, v) };
            return;
        }
    }
    adam_tensor_generic(c, p, g, m, v);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn adam_tensor_avx2(
    c: Coefficients,
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    adam_tensor_generic(c, p, g, m, v);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn adam_tensor_avx512(
    c: Coefficients,
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    adam_tensor_generic(c, p, g, m, v);
}

/// Element-wise, so the vector width never changes a result.
#[inline(always)]
fn adam_tensor_generic(c: Coefficients, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = c.beta1 * *m + (1.0 - c.beta1) * g;
        *v = c.beta2 * *v + (1.0 - c.beta2) * g * g;
        let denom = v.sqrt() * c.inv_sqrt_bc2 + c.eps;
        *p -= c.step_size * *m / denom;
    }
}

/// Soft (Polyak) target update, `target <- tau * online + (1 - tau) * target`.
pub fn soft_update(target: &mut Mlp, online: &Mlp, tau: f32) {
    for (t, o) in target.params_mut().zip(online.tensors()) {
        assert_eq!(t.len(), o.len(), "tensor shapes");
        soft_update_tensor(t, o, tau);
    }
}

fn soft_update_tensor(t: &mut [f32], o: &[f32], tau: f32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked above).
            unsafe { soft_update_avx512(t, o, tau) };
            return;
        }
    }
    soft_update_generic(t, o, tau);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn soft_update_avx512(t: &mut [f32], o: &[f32], tau: f32) {
    soft_update_generic(t, o, tau);
}

/// Element-wise, so the vector width never changes a result.
#[inline(always)]
fn soft_update_generic(t: &mut [f32], o: &[f32], tau: f32) {
    for (t, &o) in t.iter_mut().zip(o) {
        *t = tau * o + (1.0 - tau) * *t;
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
