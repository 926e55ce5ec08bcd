//! Topic `controller`: an exported controller's decision time over whole episodes behind the
//! tree and behind the shield alone, and how often its deadline fell back.

use super::{quantile, Measurement};
use crate::agents::{Agent, Sac, SacConfig};
use crate::observation::OBS_DIM;
use crate::sim::env::{EnvConfig, TrainEnv};
use crate::sim::line::Line;

/// Topic `controller`: [`crate::controller::Controller::act`] per decision over 20 whole episodes
/// on up-4 with the paper's SAC policy network (4 x 256) made to propose nearly full traction on
/// every step (its last bias at 3: `tanh(3) = 0.995`), so the shield rejects it before every
/// limit drop and the stop and the tree runs there; behind the tree (SSA-DRL) and behind the
/// shield alone (Shield-DRL), at the default 10 ms deadline. Prints median, p99 and max per
/// decision and the count of protected steps and deadline fallbacks.
pub(super) fn controller_topic() -> Vec<Measurement> {
    use crate::controller::{Artifact, ChosenBy, Controller, PolicyKind, Protection, Provenance};
    use crate::nn::checkpoint::TensorStore;
    use crate::shield::{Shield, ShieldConfig};
    let _ftz = crate::nn::FlushToZero::new();
    let line = Line::shipped();
    let section = line.section("up-4").expect("shipped section");
    let env = TrainEnv::new(section, line.vehicle(), &EnvConfig::default()).expect("defaults");
    let shield_config = ShieldConfig::default();
    let shield = Shield::new(&env, &shield_config).expect("default shield");
    let agent = Sac::new(SacConfig::default(), OBS_DIM, 1).expect("default SAC");
    let mut policy = TensorStore::from_bytes(&agent.checkpoint().to_bytes().expect("bytes"))
        .expect("own bytes")
        .mlp_by_shapes("policy", crate::nn::Activation::Identity)
        .expect("SAC's policy");
    policy.layers.last_mut().expect("layers").b[0] = 3.0;
    let tree = crate::ssa::execution_search(&crate::ssa::searching_tree::SearchConfig::default());
    [Protection::Ssa, Protection::Shield]
        .into_iter()
        .map(|protection| {
            let artifact = Artifact::new(
                Line::shipped_text().to_string(),
                &shield,
                shield_config.clone(),
                EnvConfig::default(),
                protection,
                &tree,
                PolicyKind::SacPolicy,
                policy.clone(),
                Provenance::default(),
            );
            let mut controller = Controller::new(artifact).expect("a consistent artifact");
            let mut us = Vec::new();
            let (mut protected, mut fallbacks) = (0, 0);
            for _ in 0..20 {
                for step in controller.drive().expect("a safe episode") {
                    us.push(step.decision.elapsed.as_secs_f64() * 1e6);
                    protected += usize::from(step.decision.chosen_by != ChosenBy::Policy);
                    fallbacks += usize::from(step.decision.chosen_by == ChosenBy::DeadlineFallback);
                }
            }
            us.sort_by(f64::total_cmp);
            let decisions = us.len();
            Measurement {
                name: format!("controller decision ({}, up-4)", protection.as_str()),
                unit: "us",
                median: quantile(&us, 0.5),
                p99: quantile(&us, 0.99),
                batches: decisions,
                calls_per_batch: 1,
                note: format!(
                    ", max {:.1} us; {protected} of {decisions} decisions protected, {fallbacks} \
                     deadline fallbacks (10 ms)",
                    us[decisions - 1]
                ),
            }
        })
        .collect()
}
