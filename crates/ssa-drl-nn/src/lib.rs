//! Neural networks for the DRL agents (section III.C: four fully connected hidden layers of 256,
//! ReLU, tanh on the actor output, Adam), in pure Rust on `ndarray` with hand-written forward and
//! backward passes, so that the tool builds and runs with `cargo` alone.
//!
//! - [`mlp`]: dense layers, [`Mlp`] with configurable hidden sizes, batched forward and a
//!   batch-1 fast path, backward to parameter and input gradients, PyTorch's default
//!   initialisation from a seeded RNG.
//! - [`kernels`]: the SIMD kernels (matrix multiply by register-tiled AVX-512 or AVX2 kernels,
//!   `matrixmultiply` elsewhere, single-threaded; the batch-1 product; Adam's element-wise
//!   update) and the one CPU-feature detection that picks them.
//! - [`adam`]: the Adam optimiser and the soft (Polyak) target update.
//! - [`loss`]: mean squared error.
//! - [`checkpoint`]: safetensors files of weights and optimiser state.
//! - [`network`]: the [`Network`] trait the agents are generic over, implemented by [`Mlp`] and,
//!   with the cargo feature `tch`, by `tch_backend::TchMlp` (libtorch, CPU or CUDA).
//! - [`FlushToZero`]: a per-thread guard that flushes denormals to zero; Adam's second moments
//!   decay into the denormal range and were measured here to slow an update by an order of
//!   magnitude without it.
//!
//! Everything is f32 and deterministic, and the only global state is the CPU's features, probed
//! once: the same weights, inputs and RNG seed give bit-identical results whatever other threads
//! do. The crate knows nothing of trains or reinforcement learning.

pub mod adam;
pub mod checkpoint;
pub mod kernels;
pub mod loss;
pub mod mlp;
pub mod network;
#[cfg(feature = "tch")]
pub mod tch_backend;

pub use adam::{soft_update, Adam, AdamConfig};
pub use mlp::{Activation, Dense, Mlp, MlpCache, MlpGrads, MlpSpec};
pub use network::{Backend, Network};
#[cfg(feature = "tch")]
pub use tch_backend::{TchAdam, TchCache, TchGrads, TchMlp};

/// One supervised step: forward `x`, MSE to `target`, backward, Adam. Behaviour cloning of the
/// additional actor (MSE to the recorded actions) is this on a tanh-head [`Mlp`] of any size.
/// Returns the loss before the step.
pub fn supervised_step(
    net: &mut Mlp,
    opt: &mut Adam,
    x: ndarray::ArrayView2<f32>,
    target: ndarray::ArrayView2<f32>,
    cache: &mut MlpCache,
    grads: &mut MlpGrads,
) -> f32 {
    let _ftz = FlushToZero::new();
    let y = net.forward(x, cache);
    let (loss, d_out) = loss::mse(y, target);
    net.backward(cache, d_out.view(), Some(grads), false);
    opt.step_mlp(net, grads);
    loss
}

/// While alive, the current thread flushes denormal f32 results and inputs to zero (MXCSR FTZ and
/// DAZ on x86_64; a no-op elsewhere). Restores the previous mode on drop, so it can wrap any
/// update without leaking the mode into the caller's code.
pub struct FlushToZero {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = 0x8040; // bit 15 flush-to-zero, bit 6 denormals-are-zero

impl FlushToZero {
    #[allow(deprecated)] // _mm_getcsr/_mm_setcsr are deprecated in favour of asm, still correct
    pub fn new() -> FlushToZero {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: SSE is part of the x86_64 baseline; only the FTZ/DAZ bits change.
            let saved = unsafe { std::arch::x86_64::_mm_getcsr() };
            unsafe { std::arch::x86_64::_mm_setcsr(saved | FTZ_DAZ) };
            FlushToZero { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushToZero {}
    }
}

impl Default for FlushToZero {
    fn default() -> Self {
        FlushToZero::new()
    }
}

impl Drop for FlushToZero {
    #[allow(deprecated)]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: restores the exact MXCSR value read in `new`.
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.saved)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn supervised_steps_clone_a_target_policy() {
        use rand_chacha::ChaCha8Rng;
        use rand_core::SeedableRng;
        let spec = MlpSpec {
            input: 1,
            hidden: vec![32, 32],
            output: 1,
            output_activation: Activation::Tanh,
        };
        let mut net = Mlp::new(spec, &mut ChaCha8Rng::seed_from_u64(1));
        let mut opt = Adam::for_mlp(AdamConfig::with_lr(5e-3), &net);
        let (mut cache, mut grads) = (MlpCache::new(), net.zero_grads());
        let x = ndarray::Array2::from_shape_fn((64, 1), |(r, _)| r as f32 / 32.0 - 1.0);
        let target = x.mapv(|v| (-2.0 * v).clamp(-0.9, 0.9));
        let mut step = || {
            supervised_step(
                &mut net,
                &mut opt,
                x.view(),
                target.view(),
                &mut cache,
                &mut grads,
            )
        };
        let first = step();
        let last = (0..500).map(|_| step()).last().unwrap();
        assert!(last < 0.01 * first && last < 2e-3, "{first} -> {last}");
    }

    #[test]
    fn flush_to_zero_flushes_and_restores() {
        let tiny = std::hint::black_box(1e-38_f32);
        let half = std::hint::black_box(0.01_f32);
        assert!(tiny * half > 0.0, "denormal without the guard");
        {
            let _g = FlushToZero::new();
            #[cfg(target_arch = "x86_64")]
            assert_eq!(std::hint::black_box(tiny) * half, 0.0);
        }
        assert!(tiny * half > 0.0, "mode restored");
    }
}
