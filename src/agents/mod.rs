//! The DRL agents of section III.C: DDPG ([`ddpg`]) and SAC ([`sac`]) with the paper's networks
//! (four hidden layers of 256, ReLU, tanh actor output, Adam) and hyperparameters (`table2`), plus
//! the FIFO replay buffer ([`replay`]) and DDPG's exploration noise ([`noise`], `eq:OUnoise`,
//! `eq:Ganoise`).
//!
//! Agents see a normalised observation vector of `obs_dim` f32s and emit one action in [-1, 1]
//! (`eq:actionset`). They know nothing about trains: [`crate::observation::ObsNormalizer`] turns
//! an `EnvState` into the observation and [`crate::ssa::run`] runs the off-policy loop. Every agent
//! owns its seeded `ChaCha8Rng`, so the same seed gives bit-identical weights after N updates
//! whatever other threads do.
//!
//! The [`Agent`] trait is what training, the searching tree and the additional actor build on:
//! exploration and greedy actions, a batched greedy forward (a tree level at once), W candidate
//! actions from the current policy, remembering transitions, one update, checkpoints.

pub mod ddpg;
pub mod noise;
pub mod replay;
pub mod sac;
pub mod settings;

use ndarray::{Array1, ArrayView2};

pub use ddpg::{Ddpg, DdpgConfig, DdpgGradients};
pub use noise::{Noise, NoiseConfig};
pub use replay::{Experience, Minibatch, ReplayBuffer};
pub use sac::{Sac, SacConfig, SacGradients, Temperature};

use crate::nn::checkpoint::TensorStore;
use crate::nn::{Activation, Backend, MlpCache, MlpSpec};

/// The paper's hidden layers: four fully connected layers of 256.
pub const PAPER_HIDDEN: [usize; 4] = [256; 4];

/// `$agent` (`Ddpg` or `Sac`) boxed on `$backend`, from the same seeded initial weights.
macro_rules! boxed_on {
    ($agent:ident, $config:expr, $obs_dim:expr, $seed:expr, $backend:expr) => {
        Ok(match $backend {
            Backend::Ndarray => Box::new($agent::new($config, $obs_dim, $seed)?),
            #[cfg(feature = "tch")]
            b @ (Backend::TchCpu | Backend::TchCuda) => Box::new(
                $agent::<crate::nn::TchMlp>::on_device($config, $obs_dim, $seed, &tch_device(b))?,
            ),
            #[cfg(not(feature = "tch"))]
            other => return Err(format!("backend `{}` is not in this build", other.as_str())),
        })
    };
}

/// A fresh DDPG agent on `backend`, initialised from `seed` (the same weights on every backend).
pub fn ddpg_on(
    config: DdpgConfig,
    obs_dim: usize,
    seed: u64,
    backend: Backend,
) -> Result<Box<dyn Agent>, String> {
    boxed_on!(Ddpg, config, obs_dim, seed, backend)
}

/// A fresh SAC agent on `backend`, initialised from `seed` (the same weights on every backend).
pub fn sac_on(
    config: SacConfig,
    obs_dim: usize,
    seed: u64,
    backend: Backend,
) -> Result<Box<dyn Agent>, String> {
    boxed_on!(Sac, config, obs_dim, seed, backend)
}

#[cfg(feature = "tch")]
fn tch_device(backend: Backend) -> tch::Device {
    match backend {
        Backend::TchCuda => tch::Device::Cuda(0),
        _ => tch::Device::Cpu,
    }
}

/// Losses and temperature of one update, for logs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// DDPG: the critic's loss (`eq:qtarget`); SAC: the mean of the two soft-Q losses.
    pub critic_loss: f32,
    /// DDPG: -mean Q(s, mu(s)); SAC: mean(alpha log pi - min Q).
    pub actor_loss: f32,
    /// SAC's state-value loss (0 for DDPG).
    pub value_loss: f32,
    /// SAC's entropy temperature (0 for DDPG).
    pub alpha: f32,
}

/// A DRL agent with a scalar action in [-1, 1].
pub trait Agent {
    /// `"ddpg"` or `"sac"`.
    fn algorithm(&self) -> &'static str;
    /// The actor's (policy's) learning rate; the additional actor learns at a multiple of it.
    fn actor_lr(&self) -> f32;
    fn obs_dim(&self) -> usize;
    /// Start of an episode (resets OU noise).
    fn reset_episode(&mut self);
    /// The exploration action: DDPG `mu(s)` plus noise (`eq:OUnoise`, `eq:Ganoise`), SAC a policy
    /// sample.
    fn explore(&mut self, obs: &[f32]) -> f32;
    /// The deterministic action: DDPG `mu(s)`, SAC `tanh(mean(s))`.
    fn greedy(&self, obs: &[f32]) -> f32;
    /// Greedy actions for every row of `obs` in one batched forward (a searching-tree level).
    fn greedy_batch(&self, obs: ArrayView2<f32>, cache: &mut MlpCache) -> Array1<f32>;
    /// `w` candidate actions for `obs` from the current policy: DDPG `mu(s)` plus `w` draws of the
    /// next exploration noise (the noise state does not advance), SAC `w` policy samples.
    fn sample_actions(&mut self, obs: &[f32], w: usize) -> Vec<f32>;
    /// [`Agent::sample_actions`] for every row of `obs` (one searching-tree level) with one
    /// batched forward: row `i`'s `w` actions at `[i * w..(i + 1) * w]`, the random draws in the
    /// same order as calling `sample_actions` row by row.
    fn sample_actions_batch(
        &mut self,
        obs: ArrayView2<f32>,
        w: usize,
        cache: &mut MlpCache,
    ) -> Vec<f32> {
        let _ = cache;
        obs.rows()
            .into_iter()
            .flat_map(|row| self.sample_actions(&row.to_vec(), w))
            .collect()
    }
    /// The critic's estimate of `Q(obs, action)` (SAC: the minimum of its two soft Q networks),
    /// in the replay buffer's (scaled) reward units: learning diagnostics.
    fn q_value(&self, obs: &[f32], action: f32) -> f32;
    /// The discount factor gamma.
    fn gamma(&self) -> f32;
    /// Stores a transition in the replay buffer.
    fn remember(&mut self, e: &Experience);
    fn replay_len(&self) -> usize;
    /// One gradient update on a minibatch from the replay buffer (the buffer must not be empty).
    fn update(&mut self) -> UpdateStats;
    /// All weights and optimiser state, with the hyperparameters as metadata.
    fn checkpoint(&self) -> TensorStore;
    /// Restores a [`Agent::checkpoint`] of an agent with the same network shapes.
    fn restore(&mut self, store: &TensorStore) -> Result<(), String>;
}

/// The actor/critic shape for `hidden`, `input` wide, with `output` outputs.
pub(crate) fn spec(input: usize, hidden: &[usize], output: usize, act: Activation) -> MlpSpec {
    MlpSpec {
        input,
        hidden: hidden.to_vec(),
        output,
        output_activation: act,
    }
}

/// Checks shared hyperparameters; `Err` names the key.
pub(crate) fn check_common(
    hidden: &[usize],
    gamma: f32,
    tau: f32,
    batch_size: usize,
    replay_capacity: usize,
    lrs: &[(&str, f32)],
) -> Result<(), String> {
    if hidden.contains(&0) {
        return Err(format!(
            "hidden: {hidden:?}: every layer needs at least one unit"
        ));
    }
    if !(0.0..=1.0).contains(&gamma) {
        return Err(format!("gamma: {gamma} must lie in [0, 1]"));
    }
    if !(tau > 0.0 && tau <= 1.0) {
        return Err(format!("tau: {tau} must lie in (0, 1]"));
    }
    if batch_size == 0 || replay_capacity == 0 {
        return Err("batch_size and replay_capacity must be positive".into());
    }
    for (key, lr) in lrs {
        if !(lr.is_finite() && *lr > 0.0) {
            return Err(format!("{key}: {lr} must be a positive learning rate"));
        }
    }
    Ok(())
}

/// Writes `[obs, action]` rows into a critic's input buffer.
pub(crate) fn critic_input(
    dst: &mut ndarray::Array2<f32>,
    obs: ArrayView2<f32>,
    action: ndarray::ArrayView1<f32>,
) {
    let d = obs.ncols();
    dst.slice_mut(ndarray::s![.., ..d]).assign(&obs);
    dst.column_mut(d).assign(&action);
}

/// Q(s, a) of a critic for a batch: one column of outputs.
pub(crate) fn critic_forward<N: crate::nn::Network>(
    critic: &N,
    obs: ArrayView2<f32>,
    action: &Array1<f32>,
    cache: &mut N::Cache,
) -> Array1<f32> {
    critic
        .forward_filled(
            obs.nrows(),
            |input| critic_input(input, obs, action.view()),
            cache,
        )
        .column(0)
        .to_owned()
}

/// Checkpoint header: `format`, `algorithm`, `obs_dim` and the hyperparameters (`config`, as
/// Rust `Debug` text, for humans).
pub(crate) fn put_header(
    s: &mut TensorStore,
    algorithm: &str,
    obs_dim: usize,
    config: &impl std::fmt::Debug,
) {
    for (k, v) in [
        ("format", "ssa-drl-agent-1".to_string()),
        ("algorithm", algorithm.to_string()),
        ("obs_dim", obs_dim.to_string()),
        ("config", format!("{config:?}")),
    ] {
        s.metadata.insert(k.into(), v);
    }
}

/// Checks that a checkpoint holds `algorithm` with `obs_dim` observations.
pub(crate) fn check_header(s: &TensorStore, algorithm: &str, obs_dim: usize) -> Result<(), String> {
    let found = s.meta("algorithm")?;
    if found != algorithm {
        return Err(format!("checkpoint is {found}, not {algorithm}"));
    }
    if s.meta("obs_dim")? != obs_dim.to_string() {
        return Err(format!(
            "checkpoint observes {} values, the agent {obs_dim}",
            s.meta("obs_dim")?
        ));
    }
    Ok(())
}
