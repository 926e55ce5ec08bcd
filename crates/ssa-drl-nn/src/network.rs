//! The [`Network`] trait: what an agent needs from a multilayer perceptron, so that the same agent
//! code runs on either backend, the ndarray [`Mlp`] (always built) or libtorch's
//! `nn::tch_backend::TchMlp` (cargo feature `tch`).
//!
//! Every backend is built from an ndarray [`Mlp`] (so the initial weights always come from the
//! cell's seeded RNG, never a backend's own RNG) and exchanges batches, gradients and optimiser
//! state in the ndarray layouts: a batch is `batch x features`, gradients are [`MlpGrads`]
//! (per layer `W` then `b`), Adam state is [`Adam`]. Checkpoints therefore do not depend on the
//! backend that wrote them.

use std::borrow::Cow;
use std::fmt::Debug;

use ndarray::{Array2, ArrayView2};

use crate::adam::{soft_update, Adam, AdamConfig};
use crate::mlp::{Mlp, MlpCache, MlpGrads, MlpSpec};

/// A multilayer perceptron with batched forward and backward, Adam and soft updates.
pub trait Network: Clone + Debug + Sized {
    /// Activations of one forward pass, kept for the backward pass on the same cache.
    type Cache: Clone + Debug + Default;
    /// Parameter gradients.
    type Grads: Clone + Debug;
    /// Adam state for this network's parameters.
    type Optimizer: Clone + Debug;
    /// Where the parameters live: `()` for ndarray, a `tch::Device` for libtorch.
    type Device: Clone + Debug;

    /// This backend's copy of `mlp` (same weights, same shape) on `device`.
    fn from_mlp(mlp: &Mlp, device: &Self::Device) -> Self;
    /// The weights as an ndarray [`Mlp`] (borrowed when the backend is ndarray).
    fn to_mlp(&self) -> Cow<'_, Mlp>;
    /// Replaces the weights by those of `mlp` (same shape).
    fn load_mlp(&mut self, mlp: &Mlp);
    fn spec(&self) -> &MlpSpec;

    /// Batched forward of `x` (`batch x input`); the output (`batch x output`) stays in `cache`.
    fn forward<'c>(&self, x: ArrayView2<f32>, cache: &'c mut Self::Cache) -> ArrayView2<'c, f32>;
    /// Batched forward of a `batch x input` matrix that `fill` writes in place (a critic's
    /// `[s, a]` rows), without assembling it in a separate buffer first.
    fn forward_filled<'c>(
        &self,
        batch: usize,
        fill: impl FnOnce(&mut Array2<f32>),
        cache: &'c mut Self::Cache,
    ) -> ArrayView2<'c, f32>;
    /// Forward of one sample (a greedy action).
    fn forward_one(&self, x: &[f32]) -> Vec<f32>;
    /// Backward after a forward on the same cache, from the gradient of the loss with respect to
    /// the network output: parameter gradients into `grads` (overwritten) if given, the input
    /// gradient into the cache ([`Network::input_grad`]) if `want_input_grad`.
    fn backward(
        &self,
        cache: &mut Self::Cache,
        d_out: ArrayView2<f32>,
        grads: Option<&mut Self::Grads>,
        want_input_grad: bool,
    );
    /// The input gradient of the last `backward(.., want_input_grad = true)` on `cache`.
    fn input_grad(cache: &Self::Cache) -> ArrayView2<'_, f32>;

    /// Runs `f` with a cache of this backend for a batched forward that the agents' `Agent` trait
    /// hands an ndarray [`MlpCache`] (a searching-tree level): ndarray reuses that cache,
    /// other backends start a fresh one of their own.
    fn with_agent_cache<R>(cache: &mut MlpCache, f: impl FnOnce(&mut Self::Cache) -> R) -> R;

    /// Zero gradients of this network's shape.
    fn zero_grads(&self) -> Self::Grads;
    /// Gradients in the ndarray layout (tests, diagnostics).
    fn grads_to_mlp(&self, grads: &Self::Grads) -> MlpGrads;

    /// Zero Adam moments for this network.
    fn adam(&self, config: AdamConfig) -> Self::Optimizer;
    /// One Adam step from `grads`.
    fn adam_step(&mut self, opt: &mut Self::Optimizer, grads: &Self::Grads);
    /// The Adam state in the ndarray layout (checkpoints).
    fn adam_to_cpu(opt: &Self::Optimizer) -> Cow<'_, Adam>;
    /// Replaces the Adam state by `state` (same shapes).
    fn adam_load(opt: &mut Self::Optimizer, state: &Adam);

    /// Soft (Polyak) target update, `self <- tau * online + (1 - tau) * self`.
    fn soft_update(&mut self, online: &Self, tau: f32);
}

/// The ndarray backend: the trait is a thin layer over [`Mlp`]'s own methods.
impl Network for Mlp {
    type Cache = MlpCache;
    type Grads = MlpGrads;
    type Optimizer = Adam;
    type Device = ();

    fn from_mlp(mlp: &Mlp, _device: &()) -> Mlp {
        mlp.clone()
    }

    fn to_mlp(&self) -> Cow<'_, Mlp> {
        Cow::Borrowed(self)
    }

    fn load_mlp(&mut self, mlp: &Mlp) {
        assert_eq!(self.spec(), mlp.spec(), "network shapes");
        self.clone_from(mlp);
    }

    fn spec(&self) -> &MlpSpec {
        Mlp::spec(self)
    }

    fn forward<'c>(&self, x: ArrayView2<f32>, cache: &'c mut MlpCache) -> ArrayView2<'c, f32> {
        Mlp::forward(self, x, cache)
    }

    fn forward_filled<'c>(
        &self,
        batch: usize,
        fill: impl FnOnce(&mut Array2<f32>),
        cache: &'c mut MlpCache,
    ) -> ArrayView2<'c, f32> {
        fill(cache.input_mut(Mlp::spec(self), batch));
        self.forward_prepared(cache);
        cache.output()
    }

    fn forward_one(&self, x: &[f32]) -> Vec<f32> {
        Mlp::forward_one(self, x, &mut Vec::new())
    }

    fn backward(
        &self,
        cache: &mut MlpCache,
        d_out: ArrayView2<f32>,
        grads: Option<&mut MlpGrads>,
        want_input_grad: bool,
    ) {
        Mlp::backward(self, cache, d_out, grads, want_input_grad);
    }

    fn input_grad(cache: &MlpCache) -> ArrayView2<'_, f32> {
        cache.input_grad()
    }

    fn with_agent_cache<R>(cache: &mut MlpCache, f: impl FnOnce(&mut MlpCache) -> R) -> R {
        f(cache)
    }

    fn zero_grads(&self) -> MlpGrads {
        Mlp::zero_grads(self)
    }

    fn grads_to_mlp(&self, grads: &MlpGrads) -> MlpGrads {
        grads.clone()
    }

    fn adam(&self, config: AdamConfig) -> Adam {
        Adam::for_mlp(config, self)
    }

    fn adam_step(&mut self, opt: &mut Adam, grads: &MlpGrads) {
        opt.step_mlp(self, grads);
    }

    fn adam_to_cpu(opt: &Adam) -> Cow<'_, Adam> {
        Cow::Borrowed(opt)
    }

    fn adam_load(opt: &mut Adam, state: &Adam) {
        opt.clone_from(state);
    }

    fn soft_update(&mut self, online: &Mlp, tau: f32) {
        soft_update(self, online, tau);
    }
}

/// Which [`Network`] implementation trains an agent: a pipeline's `training.backend`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// [`Mlp`]: pure Rust on ndarray, always built.
    #[default]
    Ndarray,
    /// `tch_backend::TchMlp` on libtorch's CPU, one thread per worker (cargo feature `tch`).
    TchCpu,
    /// `tch_backend::TchMlp` on the first CUDA device (cargo feature `tch`, a CUDA libtorch).
    TchCuda,
}

impl Backend {
    pub const ALL: [Backend; 3] = [Backend::Ndarray, Backend::TchCpu, Backend::TchCuda];

    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Ndarray => "ndarray",
            Backend::TchCpu => "tch-cpu",
            Backend::TchCuda => "tch-cuda",
        }
    }

    /// The backend named `name`, if this build and machine can run it (else why not).
    pub fn parse(name: &str) -> Result<Backend, String> {
        let Some(backend) = Backend::ALL.into_iter().find(|b| b.as_str() == name) else {
            let names: Vec<&str> = Backend::ALL.iter().map(|b| b.as_str()).collect();
            return Err(format!(
                "unknown backend `{name}` (one of: {})",
                names.join(", ")
            ));
        };
        backend.available().map(|()| backend)
    }

    fn available(self) -> Result<(), String> {
        if self == Backend::Ndarray {
            return Ok(());
        }
        #[cfg(feature = "tch")]
        {
            if self == Backend::TchCuda && !tch::Cuda::is_available() {
                return Err("`tch-cuda`: libtorch finds no CUDA device on this machine".into());
            }
            Ok(())
        }
        #[cfg(not(feature = "tch"))]
        Err(format!(
            "`{}` needs a build with the cargo feature `tch` (see README: libtorch backend); \
             this build has only `ndarray`",
            self.as_str()
        ))
    }
}
