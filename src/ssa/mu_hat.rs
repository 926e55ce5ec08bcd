//! mu-hat, the additional actor of Algorithm 2 (`alg:SSA`) as a network: an MLP with a tanh head
//! that behaviour cloning (`eq:addup`) fits to D-hat's trajectories, an [`ImitationActor`].

use ndarray::ArrayView2;
use rand_chacha::ChaCha8Rng;

use super::additional_actor::ImitationActor;
use crate::nn::{supervised_step, Activation, Adam, AdamConfig, Mlp, MlpCache, MlpGrads, MlpSpec};

/// mu-hat: an MLP with a tanh head trained by regression (any hidden sizes; same input and
/// output as the actor).
pub struct MlpActor {
    pub(super) net: Mlp,
    opt: Adam,
    cache: MlpCache,
    grads: MlpGrads,
}

impl MlpActor {
    pub fn new(obs_dim: usize, hidden: &[usize], lr: f32, rng: &mut ChaCha8Rng) -> MlpActor {
        let spec = MlpSpec {
            input: obs_dim,
            hidden: hidden.to_vec(),
            output: 1,
            output_activation: Activation::Tanh,
        };
        let net = Mlp::new(spec, rng);
        let opt = Adam::for_mlp(AdamConfig::with_lr(lr), &net);
        let grads = net.zero_grads();
        MlpActor {
            net,
            opt,
            cache: MlpCache::new(),
            grads,
        }
    }

    /// The deterministic action for one observation.
    pub fn act(&self, obs: &[f32]) -> f32 {
        self.net.forward_one(obs, &mut Vec::new())[0]
    }
}

impl ImitationActor for MlpActor {
    fn obs_dim(&self) -> usize {
        self.net.spec().input
    }

    fn act_batch(&mut self, obs: &[f32], out: &mut Vec<f32>) {
        let x = ArrayView2::from_shape((obs.len() / self.obs_dim(), self.obs_dim()), obs)
            .expect("row-major observations");
        out.extend(self.net.forward(x, &mut self.cache).column(0).iter());
    }

    fn fit_batch(&mut self, obs: &[f32], targets: &[f32], lr: f32) -> f32 {
        let x = ArrayView2::from_shape((targets.len(), self.obs_dim()), obs)
            .expect("row-major observations");
        let y = ArrayView2::from_shape((targets.len(), 1), targets).expect("one target per row");
        self.opt.config.lr = lr;
        supervised_step(
            &mut self.net,
            &mut self.opt,
            x,
            y,
            &mut self.cache,
            &mut self.grads,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;

    #[test]
    fn mu_hat_learns_a_policy_by_behaviour_cloning() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut mu = MlpActor::new(3, &[32], 1e-3, &mut rng);
        let obs: Vec<f32> = (0..3 * 64).map(|i| (i % 17) as f32 / 17.0).collect();
        let targets: Vec<f32> = obs.chunks(3).map(|o| 0.5 * o[0] - 0.3 * o[1]).collect();
        let first = mu.fit_batch(&obs, &targets, 5e-3);
        let last = (0..300).map(|_| mu.fit_batch(&obs, &targets, 5e-3)).last();
        assert!(last.unwrap() < 0.05 * first, "{first} -> {last:?}");
        let mut out = Vec::new();
        mu.act_batch(&obs[..3], &mut out);
        assert!((out[0] - mu.act(&obs[..3])).abs() < 1e-5);
    }
}
