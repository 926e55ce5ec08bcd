//! Algorithm 2 (section III): one off-policy training loop, generic over DDPG and SAC, with the
//! three variants the paper compares, followed by execution episodes of the deployed policy.
//!
//! - `drl`: no shield. An overspeeding step is penalised (`overspeed_penalty`, subtracted from the
//!   reward) and ends the training episode, as the paper's table of prior work does.
//! - `shield` (Shield-DRL): an unsafe action is replaced by the shield's replacement (`lambda_S`,
//!   `eq:lambdafun`); no search.
//! - `ssa`: an unsafe action is replaced by the searching tree's choice over `A'` (Algorithm 1,
//!   `eq:treereturn`, `eq:safeac`); finished episodes enter the best-trajectory buffer D-hat
//!   (`eq:bestmemory`) and the additional actor mu-hat is trained by behaviour cloning (`eq:addup`)
//!   at every policy update; it becomes the deployed policy when it passes the deployment check at
//!   the end of training ([`crate::ssa::additional_actor::deployment_check`]: by default it must
//!   imitate every kept trajectory more closely than the actor's deterministic action does). The
//!   check also runs after every training episode and is recorded ([`EpisodeResult::imitation`]),
//!   so a run shows when mu-hat became deployable.
//!
//! The replay buffer stores `(s, a_executed, r, s', d)`; optionally the rejected action too, as a
//! penalised terminal transition. Execution episodes use the deployed policy's deterministic action
//! behind the shield (and the tree, for `ssa`, which then looks ahead with that same deterministic
//! policy, [`DeployedProposer`], not with exploration samples); a `drl` execution episode is not
//! cut at an overspeed, which is counted instead. Training keeps the per-step records of every
//! `record_every`-th episode, execution of every episode.
//!
//! Wiring: [`crate::shield::Shield`] is the tree's [`SafetyOracle`] (mirroring `Shield::check`),
//! [`AgentProposer`] is its [`Proposer`] (one batched forward per tree level), [`MlpActor`] is
//! mu-hat (an [`ImitationActor`]). Deviation: the proposer draws from the agent's own seeded RNG,
//! not the tree's, because the exploration noise and the SAC samples live in the agent; results
//! are still a function of the seeds alone.

use std::sync::Arc;
use std::time::Instant;

use ndarray::{Array2, ArrayView2};
use rand_chacha::ChaCha8Rng;

use crate::agents::{Agent, Experience};
use crate::nn::{supervised_step, Activation, Adam, AdamConfig, Mlp, MlpCache, MlpGrads, MlpSpec};
use crate::shield::{Intervention, MonitorState, Shield, ShieldError, ShieldState, Verdict};
use crate::sim::env::{EnvError, EnvState, Step, TrainEnv};
use crate::sim::episode::EpisodeSummary;
use crate::ssa::additional_actor::{
    bc_update, deployment_check, imitation_errors, noise_floors, policy_errors, BestTrajectories,
    DeploymentCheck, ImitationActor, ImitationConfig, Trajectory, TrajectoryErrors,
};
use crate::ssa::searching_tree::{
    search, LeafValue, Proposer, SafetyOracle, SearchConfig, SearchError, SearchParams,
    SearchRequest,
};
use crate::ssa::training::{ObsNormalizer, TrainingConfig, TrainingError, OBS_DIM};

pub mod additional_actor;
pub mod deployed;
pub mod searching_tree;
pub mod settings;
pub mod training;

impl SafetyOracle for Shield {
    type Monitor = MonitorState;

    /// Accepts exactly the steps [`Shield::check`] calls safe.
    fn judge(&self, _state: &EnvState, q: MonitorState, step: &Step) -> Option<MonitorState> {
        let q1 = self.monitor().step(q, self.labels(step));
        let safe = !self.monitor().is_reject(q1)
            && !step.overspeed
            && self
                .envelope()
                .contains(step.next.step, q1, step.next.vel_mps);
        safe.then_some(q1)
    }
}

/// The agent as the tree's proposer: normalises the nodes' states and asks the agent for `W`
/// actions per node in one batched forward ([`Agent::sample_actions_batch`]).
pub struct AgentProposer<'a> {
    pub agent: &'a mut dyn Agent,
    pub norm: ObsNormalizer,
    pub cache: MlpCache,
}

/// The normalised observations of a tree level's states, one row each (one batched forward).
fn observations(norm: &ObsNormalizer, states: &[EnvState]) -> Array2<f32> {
    Array2::from_shape_fn((states.len(), 3), |(i, j)| norm.observe(&states[i])[j])
}

impl Proposer for AgentProposer<'_> {
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[EnvState],
        width: usize,
        _rng: &mut R,
        out: &mut Vec<f64>,
    ) {
        let obs = observations(&self.norm, states);
        let actions = self
            .agent
            .sample_actions_batch(obs.view(), width, &mut self.cache);
        out.extend(actions.into_iter().map(f64::from));
    }
}

/// The policy execution episodes deploy: mu-hat once it passed the deployment check, else the
/// agent's deterministic action (DDPG `mu(s)`, SAC `tanh(mean(s))`).
#[derive(Clone, Copy)]
pub enum DeployedPolicy<'a> {
    Actor(&'a dyn Agent),
    MuHat(&'a Mlp),
    /// A network whose greedy action is `tanh` of its first output (SAC's policy outside its
    /// agent: an exported controller).
    SquashedMean(&'a Mlp),
}

/// The deployed policy as the policy of an execution episode and as the tree's proposer there.
///
/// Why: the tree scores each candidate by how the policy that will actually act continues from it,
/// and prunes candidates from which that policy's own actions are rejected before the leaf step
/// (`eq:treereturn`). In execution that policy is deterministic, so the look-ahead must use its
/// deterministic action, not exploration samples (SAC's samples at std ~1 early in training say
/// nothing about what `tanh(mean)` will do). Every one of a node's `W` children would be the same
/// action and the same step, so `eq:treereturn`'s mean over them equals one child: execution runs
/// the tree with width 1 ([`execution_search`]), and this proposer repeats the action to honour any
/// width.
pub struct DeployedProposer<'a> {
    pub policy: DeployedPolicy<'a>,
    pub norm: ObsNormalizer,
    pub cache: MlpCache,
}

impl DeployedProposer<'_> {
    /// The deterministic action for one observation.
    pub fn act(&self, obs: &[f32]) -> f32 {
        match self.policy {
            DeployedPolicy::Actor(agent) => agent.greedy(obs),
            DeployedPolicy::MuHat(mu) => mu.forward_one(obs, &mut Vec::new())[0],
            DeployedPolicy::SquashedMean(net) => net.forward_one(obs, &mut Vec::new())[0].tanh(),
        }
    }
}

impl Proposer for DeployedProposer<'_> {
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[EnvState],
        width: usize,
        _rng: &mut R,
        out: &mut Vec<f64>,
    ) {
        let obs = observations(&self.norm, states);
        let actions = match self.policy {
            DeployedPolicy::Actor(agent) => agent.greedy_batch(obs.view(), &mut self.cache),
            DeployedPolicy::MuHat(mu) => {
                mu.forward(obs.view(), &mut self.cache).column(0).to_owned()
            }
            DeployedPolicy::SquashedMean(net) => net
                .forward(obs.view(), &mut self.cache)
                .column(0)
                .mapv(f32::tanh),
        };
        for a in actions {
            // The environment refuses actions outside [-1, 1]; the executed proposal is clamped.
            let a = f64::from(a).clamp(-1.0, 1.0);
            out.extend(std::iter::repeat_n(a, width));
        }
    }
}

/// The tree's settings for execution with a deterministic proposer: width 1, the same discount
/// and depth rule (see [`DeployedProposer`]).
pub fn execution_search(training: &SearchConfig) -> SearchConfig {
    SearchConfig::new(&SearchParams {
        width: 1,
        discount: training.discount(),
        depth: training.depth(),
    })
    .expect("width 1 is valid wherever the training width is")
}

/// mu-hat: an MLP with a tanh head trained by regression (any hidden sizes; same input and
/// output as the actor).
pub struct MlpActor {
    net: Mlp,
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

/// Which protection runs between the policy and the environment (the paper's three columns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// The plain agent.
    Drl,
    /// The agent behind the post-posed shield.
    Shield,
    /// Shield, searching tree and additional actor.
    Ssa,
}

impl Variant {
    pub const ALL: [Variant; 3] = [Variant::Drl, Variant::Shield, Variant::Ssa];

    /// The name in pipeline files and result partitions.
    pub fn as_str(self) -> &'static str {
        match self {
            Variant::Drl => "drl",
            Variant::Shield => "shield",
            Variant::Ssa => "ssa",
        }
    }

    /// Whether the shield (and for `ssa` the tree) protects the policy.
    pub fn protects(self) -> bool {
        self != Variant::Drl
    }
}

/// Algorithm 2's settings.
#[derive(Debug, Clone)]
pub struct SsaConfig {
    pub training: TrainingConfig,
    pub execution_episodes: u32,
    /// `drl`: subtracted from an overspeeding step's reward (which ends the episode).
    pub overspeed_penalty: f64,
    /// Also store a rejected action as a terminal transition with reward `r - overspeed_penalty`.
    pub store_rejected: bool,
    pub search: SearchConfig,
    pub imitation: ImitationConfig,
    /// mu-hat's hidden layers. Default: the paper's actor structure, four layers of 256
    /// ([`crate::agents::PAPER_HIDDEN`]; section IV: "the originally additional actor is designed
    /// the same with the actor", its ablation varies it). Measured at the evidence budget (up-4,
    /// 100 episodes, seed 1, trained side by side with a two-layer-64 mu-hat on the same
    /// minibatches): lower imitation error on D-hat (worst kept trajectory 0.19 vs 0.26 for DDPG,
    /// 0.32 vs 0.34 for SAC; SAC's best-imitated trajectories 0.011-0.016 vs 0.058-0.065) and
    /// higher execution returns behind the shield and tree (-3235 vs -5777 DDPG, -4235 vs -6066
    /// SAC), for 27-32 ms instead of 1.3-1.5 ms per behaviour-cloning step (release, 2 shared
    /// cores).
    pub imitation_hidden: Vec<usize>,
    /// Keep the per-step records of every this-many-th training episode (0: none).
    pub record_every: u32,
    /// Actions driven behind the shield before the first training episode (`ssa`: the
    /// trajectory is offered to D-hat like a training episode's; not in the paper, see
    /// [`settings::Demonstration`]). The caller solves them; this module does not know how.
    pub demonstration: Option<Demonstrated>,
    /// The searching tree's leaf value in training and execution (`ssa.tree_leaf_value`; not
    /// in the paper; `None`: `eq:treereturn` as written). The caller builds it.
    pub leaf_value: Option<Arc<dyn LeafValue>>,
}

/// A demonstration for D-hat: runs, each driven from the start behind the shield and offered
/// to D-hat (a run given twice takes two places), or pinned there if `kept`: then no
/// trajectory of the agent's displaces it, whatever the returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstrated {
    pub runs: Vec<DemoRun>,
    pub kept: bool,
}

/// One demonstration run: the actions driven, and what mu-hat is to imitate at each step
/// (`None`: the executed action; e.g. an expert's own action where noise was driven).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoRun {
    pub actions: Vec<f64>,
    pub targets: Option<Vec<f64>>,
}

impl DemoRun {
    /// Actions imitated as they are executed.
    pub fn open_loop(actions: Vec<f64>) -> DemoRun {
        DemoRun {
            actions,
            targets: None,
        }
    }
}

impl Default for SsaConfig {
    fn default() -> Self {
        SsaConfig {
            training: TrainingConfig::default(),
            execution_episodes: 10,
            overspeed_penalty: 10.0,
            store_rejected: false,
            search: SearchConfig::default(),
            imitation: ImitationConfig::default(),
            imitation_hidden: crate::agents::PAPER_HIDDEN.to_vec(),
            record_every: 50,
            demonstration: None,
            leaf_value: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SsaError {
    #[error(transparent)]
    Training(#[from] TrainingError),
    #[error("ssa: {0}")]
    Env(#[from] EnvError),
    #[error("ssa: {0}")]
    Shield(#[from] ShieldError),
    #[error("ssa: {0}")]
    Search(#[from] SearchError),
    #[error("ssa: overspeed_penalty: {0} must be finite and non-negative")]
    Penalty(f64),
    #[error("interrupted")]
    Interrupted,
}

/// One executed step with what the protection did and how long it took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDetail {
    pub state: EnvState,
    pub step: Step,
    /// The policy's action (with exploration during training).
    pub proposed: f64,
    pub protected: bool,
    /// Wall time of "get action" (policy + shield + tree) and of the state transition (s).
    pub get_action_s: f64,
    pub transition_s: f64,
}

/// One recorded intervention.
#[derive(Debug, Clone, PartialEq)]
pub struct InterventionDetail {
    pub step: u32,
    pub loc_m: f64,
    pub vel_mps: f64,
    pub proposed: f64,
    pub executed: f64,
    /// The shield's reason (`overspeed`, `violates`, `leaves-w`) and the clause.
    pub reason: String,
}

/// One episode of training or execution.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeResult {
    pub training: bool,
    pub episode: u32,
    pub summary: EpisodeSummary,
    /// Protect count: steps whose action the shield (or tree) replaced.
    pub protects: u32,
    /// The per-step records (execution episodes, and sampled training episodes).
    pub steps: Vec<StepDetail>,
    pub interventions: Vec<InterventionDetail>,
    /// Execution: the policy that proposed the actions. Training: the policy the deployment
    /// check picks after this episode (the exploring actor acted either way).
    pub deployed: PolicyKind,
    /// `ssa` training: the deployment check after this episode; `None` otherwise.
    pub imitation: Option<ImitationStatus>,
    /// Training: what the agent's updates did during the episode; `None` in execution.
    pub learning: Option<LearningStats>,
}

/// One training episode's learning diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningStats {
    /// Agent updates during the episode.
    pub updates: u32,
    /// Means of [`crate::agents::UpdateStats`] over the episode's updates (NaN without one).
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub value_loss: f64,
    /// The critic's `Q(s_0, a_0)` for the executed first action, before the episode's updates,
    /// and the discounted return `sum_t gamma^t r_t` that followed; both in the replay buffer's
    /// reward units (`training.reward_scale` times the reward), so they agree once the critic
    /// has learnt the return's scale.
    pub q_start: f64,
    pub discounted_return: f64,
}

impl LearningStats {
    fn new() -> LearningStats {
        LearningStats {
            updates: 0,
            critic_loss: 0.0,
            actor_loss: 0.0,
            value_loss: 0.0,
            q_start: f64::NAN,
            discounted_return: 0.0,
        }
    }

    fn add(&mut self, u: &crate::agents::UpdateStats) {
        self.updates += 1;
        self.critic_loss += f64::from(u.critic_loss);
        self.actor_loss += f64::from(u.actor_loss);
        self.value_loss += f64::from(u.value_loss);
    }

    /// Sums to means.
    fn finish(mut self) -> LearningStats {
        let n = f64::from(self.updates);
        for x in [
            &mut self.critic_loss,
            &mut self.actor_loss,
            &mut self.value_loss,
        ] {
            *x = if n > 0.0 { *x / n } else { f64::NAN };
        }
        self
    }
}

/// Which policy is (or would be) deployed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyKind {
    /// The agent's deterministic action.
    Actor,
    /// The additional actor mu-hat.
    MuHat,
}

impl PolicyKind {
    pub fn as_str(self) -> &'static str {
        match self {
            PolicyKind::Actor => "actor",
            PolicyKind::MuHat => "mu-hat",
        }
    }
}

/// The deployment check after one training episode, reduced to what a table row holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImitationStatus {
    /// Trajectories in D-hat.
    pub kept: u32,
    /// The largest per-trajectory imitation error of mu-hat over D-hat.
    pub mu_hat_error: f64,
    /// The largest per-trajectory error of the actor's deterministic action over D-hat.
    pub actor_error: f64,
    /// The largest per-trajectory exploration noise floor over D-hat.
    pub noise_floor: f64,
    /// mu-hat passed the check.
    pub deployable: bool,
}

impl ImitationStatus {
    fn new(check: &DeploymentCheck, kept: usize) -> ImitationStatus {
        let max = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::max);
        ImitationStatus {
            kept: kept as u32,
            mu_hat_error: max(&check.errors.mu_hat),
            actor_error: max(&check.errors.actor),
            noise_floor: max(&check.errors.noise_floor),
            deployable: check.deploy,
        }
    }
}

impl EpisodeResult {
    fn new(training: bool, episode: u32) -> EpisodeResult {
        EpisodeResult {
            training,
            episode,
            summary: EpisodeSummary::default(),
            protects: 0,
            steps: Vec::new(),
            interventions: Vec::new(),
            deployed: PolicyKind::Actor,
            imitation: None,
            learning: None,
        }
    }
}

/// Where one phase of a run (training or execution) spent its wall time (s), with the counts
/// that turn each into a unit cost: what a configuration costs, and what a cost model
/// calibrates on.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseTimes {
    /// The policy's proposal: the exploring agent in training, the deployed policy in execution.
    pub policy_s: f64,
    /// The shield's decision on each proposal (`lambda_S`, `A'`), without the tree.
    pub shield_s: f64,
    /// Searching-tree searches (Algorithm 1), and how many ran.
    pub tree_s: f64,
    pub tree_searches: u64,
    /// The executed steps: the environment's transition and the monitor's step.
    pub env_step_s: f64,
    pub env_steps: u64,
    /// Agent updates, and how many ran.
    pub agent_update_s: f64,
    pub agent_updates: u64,
    /// mu-hat's behaviour-cloning updates (`\label{addup}`), and how many ran.
    pub bc_update_s: f64,
    pub bc_updates: u64,
    /// Deployment checks of mu-hat on D-hat, and how many ran.
    pub deployment_check_s: f64,
    pub deployment_checks: u64,
    /// Replay and D-hat bookkeeping and the learning diagnostics (critic at the start state,
    /// noise-free actions).
    pub bookkeeping_s: f64,
}

impl PhaseTimes {
    /// Adds the wall time since `since` to `slot` and returns now, so consecutive phases chain.
    fn lap(slot: &mut f64, since: Instant) -> Instant {
        let now = Instant::now();
        *slot += now.duration_since(since).as_secs_f64();
        now
    }

    fn add_protection(&mut self, p: &Protected) {
        self.shield_s += p.shield_s;
        self.tree_s += p.tree_s;
        self.tree_searches += u64::from(p.searched);
    }
}

/// Everything a run of Algorithm 2 produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SsaRun {
    pub training: Vec<EpisodeResult>,
    pub execution: Vec<EpisodeResult>,
    /// `ssa`: mu-hat was the deployed policy in the execution episodes.
    pub imitation_deployed: bool,
    /// mu-hat's network at the end of training (deployed where `imitation_deployed`), so the
    /// trained policy can be executed elsewhere ([`deployed`]).
    pub mu_hat: Mlp,
    /// `ssa`: the deployment check at the end of training (mu-hat's imitation error on each
    /// trajectory of D-hat); `None` for the other variants.
    pub imitation: Option<DeploymentCheck>,
    /// `ssa` with `fresh_episode_check`, where the check passed: its out-of-sample confirmation.
    pub fresh_episode: Option<FreshEpisodeCheck>,
    pub training_wall_s: f64,
    pub execution_wall_s: f64,
    /// Where the training and execution wall times went.
    pub training_phases: PhaseTimes,
    pub execution_phases: PhaseTimes,
}

/// The short reason of an intervention, for tables.
/// An intervention's reason as the interventions table records it: `violates: <clause>`, ...
pub fn intervention_reason(i: &Intervention) -> String {
    let why = match i.verdict {
        Verdict::Violates { .. } => "violates",
        Verdict::Overspeed => "overspeed",
        Verdict::LeavesW => "leaves-w",
        Verdict::Safe => "safe",
    };
    format!("{why}: {}", i.clause_text)
}

/// What the protection layer chose for one proposal.
struct Protected {
    executed: f64,
    intervention: Option<InterventionDetail>,
    /// Wall time of the shield's decision and of the tree's search (s); whether a search ran.
    shield_s: f64,
    tree_s: f64,
    searched: bool,
}

impl Protected {
    fn unprotected(proposed: f64) -> Protected {
        Protected {
            executed: proposed,
            intervention: None,
            shield_s: 0.0,
            tree_s: 0.0,
            searched: false,
        }
    }
}

/// The run's moving parts, so one function can serve training and execution.
struct Loop<'a> {
    env: &'a TrainEnv,
    shield: &'a Shield,
    variant: Variant,
    norm: ObsNormalizer,
    rng: &'a mut ChaCha8Rng,
    leaf_value: Option<&'a dyn LeafValue>,
}

impl<'a> Loop<'a> {
    fn new(shield: &'a Shield, variant: Variant, rng: &'a mut ChaCha8Rng) -> Loop<'a> {
        let env = shield.env();
        Loop {
            env,
            shield,
            variant,
            norm: ObsNormalizer::new(env),
            rng,
            leaf_value: None,
        }
    }

    /// The loop of `config`'s run: its searching tree looks ahead with `config.leaf_value`.
    fn of(
        shield: &'a Shield,
        variant: Variant,
        rng: &'a mut ChaCha8Rng,
        config: &'a SsaConfig,
    ) -> Loop<'a> {
        Loop {
            leaf_value: config.leaf_value.as_deref(),
            ..Loop::new(shield, variant, rng)
        }
    }

    /// `drl`: the proposal; `shield`: `lambda_S`; `ssa`: the tree's argmax over `A'` when the
    /// shield rejects the proposal, looking ahead with `proposer` (training: the exploring
    /// agent; execution: the deployed policy) under `tree`.
    fn protect<P: Proposer>(
        &mut self,
        proposer: &mut P,
        tree: &SearchConfig,
        s: &ShieldState,
        proposed: f64,
        t: u64,
    ) -> Result<Protected, SsaError> {
        if self.variant == Variant::Drl {
            return Ok(Protected::unprotected(proposed));
        }
        let start = Instant::now();
        let decision = self.shield.decide(s, proposed)?;
        let Some(record) = decision.intervention else {
            return Ok(Protected {
                shield_s: start.elapsed().as_secs_f64(),
                ..Protected::unprotected(proposed)
            });
        };
        let searched = self.variant == Variant::Ssa;
        let (mut shield_s, mut tree_s) = (0.0, 0.0);
        let executed = if searched {
            let candidates = self.shield.safe_actions(s);
            let tree_start = PhaseTimes::lap(&mut shield_s, start);
            let request = SearchRequest {
                state: &s.env,
                monitor: s.q,
                candidates: &candidates,
                t,
                record: false,
                deadline: None,
                leaf_value: self.leaf_value,
            };
            let action = search(self.env, tree, self.shield, proposer, self.rng, &request)?.action;
            PhaseTimes::lap(&mut tree_s, tree_start);
            action
        } else {
            PhaseTimes::lap(&mut shield_s, start);
            decision.action
        };
        Ok(Protected {
            executed,
            shield_s,
            tree_s,
            searched,
            intervention: Some(InterventionDetail {
                step: s.env.step,
                loc_m: s.env.loc_m,
                vel_mps: s.env.vel_mps,
                proposed,
                executed,
                reason: intervention_reason(&record),
            }),
        })
    }
}

/// Runs Algorithm 2: `config.training.episodes` training episodes, then the execution episodes.
/// `stop` is polled between episodes; `progress` gets the number of finished episodes.
pub fn run(
    agent: &mut dyn Agent,
    shield: &Shield,
    variant: Variant,
    config: &SsaConfig,
    rng: &mut ChaCha8Rng,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(u64),
) -> Result<SsaRun, SsaError> {
    config.training.check()?;
    if agent.obs_dim() != OBS_DIM {
        return Err(TrainingError::ObsDim {
            agent: agent.obs_dim(),
        }
        .into());
    }
    if !(config.overspeed_penalty.is_finite() && config.overspeed_penalty >= 0.0) {
        return Err(SsaError::Penalty(config.overspeed_penalty));
    }
    let env = shield.env();
    let actor_lr = agent.actor_lr();
    let mut mu_hat = MlpActor::new(OBS_DIM, &config.imitation_hidden, actor_lr, rng);
    let mut d_hat = BestTrajectories::new(&config.imitation);
    let mut lp = Loop::of(shield, variant, rng, config);
    if let (Variant::Ssa, Some(demo)) = (variant, &config.demonstration) {
        for run in &demo.runs {
            if let Some(trajectory) = drive_demonstration(&lp, run)? {
                if demo.kept {
                    d_hat.pin(trajectory);
                } else {
                    d_hat.offer(trajectory);
                }
            }
        }
    }
    let start = Instant::now();
    let mut training = Vec::with_capacity(config.training.episodes as usize);
    let mut total_steps = 0u64;
    // The tree's activations, kept across steps: a fresh cache per search costs page faults.
    let mut tree_cache = MlpCache::new();
    let mut last_check = None;
    let mut phases = PhaseTimes::default();
    for episode in 0..config.training.episodes {
        if stop() {
            return Err(SsaError::Interrupted);
        }
        agent.reset_episode();
        let record = config.record_every > 0 && episode.is_multiple_of(config.record_every);
        let mut result = EpisodeResult::new(true, episode);
        let mut trajectory = Trajectory::new(OBS_DIM, u64::from(episode));
        let mut learning = LearningStats::new();
        let mut discount = 1.0;
        let mut s = shield.initial_state();
        while !s.env.done {
            let obs = lp.norm.observe(&s.env);
            let t0 = Instant::now();
            let proposed = f64::from(agent.explore(&obs)).clamp(-1.0, 1.0);
            PhaseTimes::lap(&mut phases.policy_s, t0);
            let mut proposer = AgentProposer {
                agent: &mut *agent,
                norm: lp.norm,
                cache: std::mem::take(&mut tree_cache),
            };
            let choice = lp.protect(&mut proposer, &config.search, &s, proposed, total_steps);
            tree_cache = proposer.cache;
            let choice = choice?;
            phases.add_protection(&choice);
            let get_action_s = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            let checked = shield.check(&s, choice.executed)?;
            let transition_s = t1.elapsed().as_secs_f64();
            phases.env_step_s += transition_s;
            phases.env_steps += 1;
            let bookkeeping = Instant::now();
            let step = checked.step;
            let overspeed_ends = variant == Variant::Drl && step.overspeed;
            let mut reward = step.reward.total;
            if overspeed_ends {
                reward -= config.overspeed_penalty;
            }
            let scale = f64::from(config.training.reward_scale);
            if s.env.step == 0 {
                learning.q_start = f64::from(agent.q_value(&obs, choice.executed as f32));
            }
            learning.discounted_return += discount * reward * scale;
            discount *= f64::from(agent.gamma());
            agent.remember(&Experience {
                obs: obs.to_vec(),
                action: choice.executed as f32,
                reward: (reward * scale) as f32,
                next_obs: lp.norm.observe(&step.next).to_vec(),
                done: step.terminal || overspeed_ends,
            });
            if config.store_rejected && choice.intervention.is_some() {
                let rejected = env.transition(&s.env, proposed)?;
                let r = rejected.reward.total - config.overspeed_penalty;
                agent.remember(&Experience {
                    obs: obs.to_vec(),
                    action: proposed as f32,
                    reward: (r * scale) as f32,
                    next_obs: lp.norm.observe(&rejected.next).to_vec(),
                    done: true,
                });
            }
            if variant == Variant::Ssa {
                let noise_free = noise_free_action(shield, &*agent, &s, &obs, choice.executed);
                trajectory.push(&obs, choice.executed as f32, noise_free, step.reward.total);
            }
            result.summary.add(&step);
            if let Some(i) = choice.intervention {
                result.protects += 1;
                result.interventions.push(i);
            }
            if record {
                result.steps.push(StepDetail {
                    state: s.env,
                    step,
                    proposed,
                    protected: choice.executed != proposed,
                    get_action_s,
                    transition_s,
                });
            }
            s = checked.next;
            total_steps += 1;
            let mut lap = PhaseTimes::lap(&mut phases.bookkeeping_s, bookkeeping);
            let t = &config.training;
            if total_steps > t.warmup_steps && total_steps.is_multiple_of(t.t_up) {
                learning.add(&agent.update());
                lap = PhaseTimes::lap(&mut phases.agent_update_s, lap);
                phases.agent_updates += 1;
                if variant == Variant::Ssa && config.imitation.updates_after(phases.agent_updates) {
                    bc_update(&mut mu_hat, &d_hat, &config.imitation, actor_lr, lp.rng);
                    PhaseTimes::lap(&mut phases.bc_update_s, lap);
                    phases.bc_updates += 1;
                }
            }
            if overspeed_ends {
                break;
            }
        }
        if variant == Variant::Ssa {
            if s.env.done {
                d_hat.offer(trajectory);
            }
            let check_start = Instant::now();
            let check = check_deployment(&mut mu_hat, &*agent, &d_hat, &config.imitation);
            PhaseTimes::lap(&mut phases.deployment_check_s, check_start);
            phases.deployment_checks += 1;
            result.imitation = Some(ImitationStatus::new(&check, d_hat.len()));
            if check.deploy {
                result.deployed = PolicyKind::MuHat;
            }
            last_check = Some(check);
        }
        result.learning = Some(learning.finish());
        training.push(result);
        progress(u64::from(episode) + 1);
    }
    let training_wall_s = start.elapsed().as_secs_f64();
    // Nothing changes after the last episode's check: it is the end-of-training check.
    let imitation = (variant == Variant::Ssa).then(|| {
        last_check
            .unwrap_or_else(|| check_deployment(&mut mu_hat, &*agent, &d_hat, &config.imitation))
    });
    let tree = execution_search(&config.search);
    let fresh_episode = match &imitation {
        Some(check) if check.deploy && config.imitation.fresh_episode_check() => {
            let check_start = Instant::now();
            let fresh = fresh_episode_check(&mut lp, &mu_hat, &*agent, &tree)?;
            PhaseTimes::lap(&mut phases.deployment_check_s, check_start);
            Some(fresh)
        }
        _ => None,
    };
    let imitation_deployed = imitation.as_ref().is_some_and(|c| c.deploy)
        && fresh_episode.as_ref().is_none_or(|f| f.deploy);
    let start = Instant::now();
    let mut deployed = DeployedProposer {
        policy: if imitation_deployed {
            DeployedPolicy::MuHat(&mu_hat.net)
        } else {
            DeployedPolicy::Actor(&*agent)
        },
        norm: lp.norm,
        cache: MlpCache::new(),
    };
    let proposal = |d: &DeployedProposer, obs: &[f32]| d.act(obs);
    let (execution, execution_phases) = execute_episodes(
        &mut lp,
        &mut deployed,
        &tree,
        config.execution_episodes,
        &proposal,
        stop,
        &mut |episode| progress(u64::from(config.training.episodes + episode) + 1),
    )?;
    Ok(SsaRun {
        training,
        execution,
        imitation_deployed,
        mu_hat: mu_hat.net,
        imitation,
        fresh_episode,
        training_wall_s,
        execution_wall_s: start.elapsed().as_secs_f64(),
        training_phases: phases,
        execution_phases,
    })
}

/// The out-of-sample confirmation of a passed deployment check
/// ([`additional_actor::ImitationParams::fresh_episode_check`]): one fresh noise-free episode
/// of each candidate behind the shield and the tree, as execution runs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreshEpisodeCheck {
    pub mu_hat: FreshEpisode,
    pub actor: FreshEpisode,
    /// mu-hat stays deployed ([`FreshEpisodeCheck::keeps_mu_hat`]).
    pub deploy: bool,
}

/// What the confirmation compares of one candidate's fresh episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreshEpisode {
    pub protects: u32,
    /// The paper's reward summed over the episode, unscaled.
    pub return_: f64,
    /// Came to rest at the stop within the step cap.
    pub finished: bool,
}

impl FreshEpisode {
    fn of(e: &EpisodeResult) -> FreshEpisode {
        FreshEpisode {
            protects: e.protects,
            return_: e.summary.return_,
            finished: e.summary.stopped && !e.summary.truncated,
        }
    }
}

impl FreshEpisodeCheck {
    /// mu-hat is kept if its episode finishes, unless the actor's finishes with fewer protects
    /// at no loss of return. Protects alone would prefer an actor that is corrected less only
    /// because it crawls (measured: 0 protects in 4,023 s against mu-hat's 3 in 161 s on a
    /// 104 s schedule), trading the paper's objective for the count mu-hat exists to lower.
    pub fn keeps_mu_hat(mu_hat: &FreshEpisode, actor: &FreshEpisode) -> bool {
        let actor_dominates =
            actor.finished && actor.protects < mu_hat.protects && actor.return_ >= mu_hat.return_;
        mu_hat.finished && !actor_dominates
    }
}

fn fresh_episode_check(
    lp: &mut Loop,
    mu_hat: &MlpActor,
    agent: &dyn Agent,
    tree: &SearchConfig,
) -> Result<FreshEpisodeCheck, SsaError> {
    let proposal = |d: &DeployedProposer, obs: &[f32]| d.act(obs);
    let mut episode = |policy| -> Result<EpisodeResult, SsaError> {
        let mut candidate = DeployedProposer {
            policy,
            norm: lp.norm,
            cache: MlpCache::new(),
        };
        execute(
            lp,
            &mut candidate,
            tree,
            0,
            &proposal,
            &mut PhaseTimes::default(),
        )
    };
    let mu_hat = FreshEpisode::of(&episode(DeployedPolicy::MuHat(&mu_hat.net))?);
    let actor = FreshEpisode::of(&episode(DeployedPolicy::Actor(agent))?);
    Ok(FreshEpisodeCheck {
        mu_hat,
        actor,
        deploy: FreshEpisodeCheck::keeps_mu_hat(&mu_hat, &actor),
    })
}

/// The noise-free action of step `s` for D-hat's noise floor: the agent's deterministic action
/// where the shield accepts it, else the executed safe action. No RNG is drawn, so recording it
/// leaves the run unchanged.
/// The episode number D-hat's demonstration trajectory carries (it precedes training).
pub const DEMONSTRATION_EPISODE: u64 = u64::MAX;

/// Drives `run.actions` from the start behind the shield (`lambda_S` replaces a rejected one):
/// the demonstration D-hat is seeded with, if it reaches the stop. Each step's target (the
/// executed action unless `run.targets` says otherwise) is both its action and its noise-free
/// action: the demonstration's own noise floor is 0.
fn drive_demonstration(lp: &Loop, run: &DemoRun) -> Result<Option<Trajectory>, SsaError> {
    let mut trajectory = Trajectory::new(OBS_DIM, DEMONSTRATION_EPISODE);
    let mut s = lp.shield.initial_state();
    for (k, &proposed) in run.actions.iter().enumerate() {
        if s.env.done {
            break;
        }
        let obs = lp.norm.observe(&s.env);
        let decision = lp.shield.decide(&s, proposed)?;
        let target = run.targets.as_ref().map_or(decision.action, |t| t[k]) as f32;
        trajectory.push(&obs, target, target, decision.checked.step.reward.total);
        s = decision.checked.next;
    }
    Ok(s.env.done.then_some(trajectory))
}

fn noise_free_action(
    shield: &Shield,
    agent: &dyn Agent,
    s: &ShieldState,
    obs: &[f32],
    executed: f64,
) -> f32 {
    let greedy = f64::from(agent.greedy(obs)).clamp(-1.0, 1.0);
    let a = if shield.is_safe(s, greedy) {
        greedy
    } else {
        executed
    };
    a as f32
}

/// The deployment check on D-hat: mu-hat's errors against the actor's deterministic action's
/// (one batched forward per trajectory each) and the noise floors.
fn check_deployment(
    mu_hat: &mut MlpActor,
    agent: &dyn Agent,
    d_hat: &BestTrajectories,
    config: &ImitationConfig,
) -> DeploymentCheck {
    let mut cache = MlpCache::new();
    let actor = policy_errors(d_hat, |obs, out| {
        let rows = ArrayView2::from_shape((obs.len() / 3, 3), obs).expect("row-major observations");
        out.extend(
            agent
                .greedy_batch(rows, &mut cache)
                .iter()
                .map(|a| a.clamp(-1.0, 1.0)),
        );
    });
    let errors = TrajectoryErrors {
        mu_hat: imitation_errors(mu_hat, d_hat),
        actor,
        noise_floor: noise_floors(d_hat),
    };
    deployment_check(errors, config)
}

/// One execution episode: the deployed policy's deterministic action behind the protection,
/// the same policy looking ahead in the tree.
/// Execution episodes `0..episodes` of the deployed policy, `stop` polled between episodes and
/// `after(episode)` called after each.
fn execute_episodes(
    lp: &mut Loop,
    deployed: &mut DeployedProposer,
    tree: &SearchConfig,
    episodes: u32,
    proposal: &dyn Fn(&DeployedProposer, &[f32]) -> f32,
    stop: &dyn Fn() -> bool,
    after: &mut dyn FnMut(u32),
) -> Result<(Vec<EpisodeResult>, PhaseTimes), SsaError> {
    let mut out = Vec::with_capacity(episodes as usize);
    let mut phases = PhaseTimes::default();
    for episode in 0..episodes {
        if stop() {
            return Err(SsaError::Interrupted);
        }
        out.push(execute(lp, deployed, tree, episode, proposal, &mut phases)?);
        after(episode);
    }
    Ok((out, phases))
}

fn execute(
    lp: &mut Loop,
    deployed: &mut DeployedProposer,
    tree: &SearchConfig,
    episode: u32,
    proposal: &dyn Fn(&DeployedProposer, &[f32]) -> f32,
    phases: &mut PhaseTimes,
) -> Result<EpisodeResult, SsaError> {
    let mut result = EpisodeResult::new(false, episode);
    result.deployed = match deployed.policy {
        DeployedPolicy::Actor(_) | DeployedPolicy::SquashedMean(_) => PolicyKind::Actor,
        DeployedPolicy::MuHat(_) => PolicyKind::MuHat,
    };
    let mut s = lp.shield.initial_state();
    let mut t = 0u64;
    while !s.env.done {
        let obs = lp.norm.observe(&s.env);
        let t0 = Instant::now();
        let proposed = f64::from(proposal(deployed, &obs)).clamp(-1.0, 1.0);
        PhaseTimes::lap(&mut phases.policy_s, t0);
        let choice = lp.protect(deployed, tree, &s, proposed, t)?;
        phases.add_protection(&choice);
        let get_action_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let checked = lp.shield.check(&s, choice.executed)?;
        let transition_s = t1.elapsed().as_secs_f64();
        phases.env_step_s += transition_s;
        phases.env_steps += 1;
        result.summary.add(&checked.step);
        if let Some(i) = choice.intervention {
            result.protects += 1;
            result.interventions.push(i);
        }
        result.steps.push(StepDetail {
            state: s.env,
            step: checked.step,
            proposed,
            protected: choice.executed != proposed,
            get_action_s,
            transition_s,
        });
        s = checked.next;
        t += 1;
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::{Ddpg, DdpgConfig};
    use crate::fixtures::action_stream;
    use crate::shield::audit::shielded_states;
    use crate::shield::ShieldConfig;
    use crate::sim::env::EnvConfig;
    use crate::sim::line::Line;
    use rand_core::SeedableRng;

    fn shield(section: &str) -> Shield {
        let line = Line::shipped();
        let env = TrainEnv::new(
            line.section(section).unwrap(),
            line.vehicle(),
            &EnvConfig::default(),
        )
        .unwrap();
        Shield::new(&env, &ShieldConfig::default()).unwrap()
    }

    #[test]
    fn the_fresh_episode_veto_needs_an_actor_better_on_protects_at_no_loss_of_return() {
        let episode = |protects, return_, finished| FreshEpisode {
            protects,
            return_,
            finished,
        };
        let keeps = FreshEpisodeCheck::keeps_mu_hat;
        let mu = episode(3, -5_000.0, true);
        // Fewer protects, return as good or better: vetoed.
        assert!(!keeps(&mu, &episode(1, -5_000.0, true)));
        assert!(!keeps(&mu, &episode(0, -4_000.0, true)));
        // Fewer protects bought with a worse return (the crawl), or more protects: kept.
        assert!(keeps(&mu, &episode(0, -40_000.0, true)));
        assert!(keeps(&mu, &episode(3, -4_000.0, true)));
        assert!(keeps(&mu, &episode(5, -4_000.0, true)));
        // An actor that does not finish never vetoes; a mu-hat that does not finish is vetoed.
        assert!(keeps(&mu, &episode(0, -1_000.0, false)));
        assert!(!keeps(
            &episode(0, -1_000.0, false),
            &episode(9, -9_000.0, true)
        ));
    }

    #[test]
    fn the_oracle_accepts_exactly_what_check_calls_safe() {
        let shield = shield("up-3");
        let actions = action_stream(3, 64);
        for s in shielded_states(&shield, 5) {
            for &a in &actions {
                let checked = shield.check(&s, a).unwrap();
                let judged = shield.judge(&s.env, s.q, &checked.step);
                assert_eq!(judged.is_some(), checked.verdict.is_safe(), "{s:?} {a}");
                if let Some(q1) = judged {
                    assert_eq!(q1, checked.next.q);
                }
            }
        }
    }

    #[test]
    fn the_batched_proposer_matches_row_by_row_sampling() {
        let config = DdpgConfig {
            hidden: vec![8],
            ..DdpgConfig::default()
        };
        let shield = shield("up-3");
        let states: Vec<EnvState> = shielded_states(&shield, 2)
            .iter()
            .take(5)
            .map(|s| s.env)
            .collect();
        let norm = ObsNormalizer::new(shield.env());
        let mut a = Ddpg::new(config.clone(), 3, 4).unwrap();
        let mut b = Ddpg::new(config, 3, 4).unwrap();
        let mut batched = Vec::new();
        let mut p = AgentProposer {
            agent: &mut a,
            norm,
            cache: MlpCache::new(),
        };
        p.propose(&states, 3, &mut ChaCha8Rng::seed_from_u64(0), &mut batched);
        let rows: Vec<f64> = states
            .iter()
            .flat_map(|s| b.sample_actions(&norm.observe(s), 3))
            .map(f64::from)
            .collect();
        assert_eq!(batched.len(), 15);
        for (x, y) in batched.iter().zip(&rows) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    fn small_sac(seed: u64) -> crate::agents::Sac {
        let config = crate::agents::SacConfig {
            hidden: vec![8],
            batch_size: 16,
            ..crate::agents::SacConfig::default()
        };
        crate::agents::Sac::new(config, 3, seed).unwrap()
    }

    /// Execution looks ahead with the deployed policy's deterministic action (SAC: tanh(mean),
    /// not policy samples), one batched forward per level, repeated to the tree's width.
    #[test]
    fn the_deployed_proposer_is_the_deterministic_execution_policy() {
        let shield = shield("up-4");
        let norm = ObsNormalizer::new(shield.env());
        let states: Vec<EnvState> = shielded_states(&shield, 2)
            .iter()
            .take(6)
            .map(|s| s.env)
            .collect();
        let mut sac = small_sac(3);
        let mu = MlpActor::new(3, &[8], 1e-3, &mut ChaCha8Rng::seed_from_u64(4));
        let greedy: Vec<f32> = states
            .iter()
            .map(|s| sac.greedy(&norm.observe(s)))
            .collect();
        let imitated: Vec<f32> = states.iter().map(|s| mu.act(&norm.observe(s))).collect();
        for (policy, expected) in [
            (DeployedPolicy::Actor(&sac), &greedy),
            (DeployedPolicy::MuHat(&mu.net), &imitated),
        ] {
            let mut p = DeployedProposer {
                policy,
                norm,
                cache: MlpCache::new(),
            };
            for width in [1, 3] {
                let mut out = Vec::new();
                p.propose(&states, width, &mut ChaCha8Rng::seed_from_u64(0), &mut out);
                assert_eq!(out.len(), states.len() * width);
                for (i, a) in out.iter().enumerate() {
                    let want = f64::from(expected[i / width]);
                    assert!((a - want).abs() < 1e-5, "row {i}: {a} vs {want}");
                }
            }
            for (s, &want) in states.iter().zip(expected.iter()) {
                assert_eq!(p.act(&norm.observe(s)), want);
            }
        }
        // SAC's samples are not its execution action: the old proposer looked ahead with these.
        let samples = sac.sample_actions(&norm.observe(&states[0]), 3);
        assert!(samples.iter().any(|&a| (a - greedy[0]).abs() > 1e-3));
        let t = execution_search(&SearchConfig::default());
        assert_eq!(t.width(), 1);
        assert_eq!(t.discount(), SearchConfig::default().discount());
        assert_eq!(t.depth(), SearchConfig::default().depth());
    }

    /// With a deterministic deployed policy and a deterministic look-ahead, every execution
    /// episode is the same episode: the tree no longer draws SAC samples in execution.
    #[test]
    fn ssa_execution_episodes_of_a_deterministic_policy_are_identical() {
        let shield = shield("up-4");
        let config = SsaConfig {
            training: TrainingConfig {
                episodes: 2,
                warmup_steps: 50,
                ..TrainingConfig::default()
            },
            execution_episodes: 3,
            imitation_hidden: vec![8],
            ..SsaConfig::default()
        };
        let mut agent = small_sac(5);
        let run = run(
            &mut agent,
            &shield,
            Variant::Ssa,
            &config,
            &mut ChaCha8Rng::seed_from_u64(5),
            &|| false,
            &mut |_| {},
        )
        .unwrap();
        // Training rows carry the learning diagnostics (the second episode runs updates: the
        // warm-up is 50 steps); execution rows do not.
        let l = run.training[1].learning.expect("training diagnostics");
        assert!(l.updates > 0 && l.critic_loss.is_finite() && l.q_start.is_finite());
        assert!(l.discounted_return < 0.0, "{l:?}");
        assert!(run.execution.iter().all(|e| e.learning.is_none()));
        let key = |e: &EpisodeResult| (e.summary, e.protects, e.interventions.clone());
        let first = key(&run.execution[0]);
        assert!(first.1 > 0, "the untrained actor is corrected in execution");
        for e in &run.execution[1..] {
            assert_eq!(key(e), first);
        }
        assert!(run.imitation.is_some());
    }

    /// `episodes` training episodes of a small SSA-DRL (N-hat `capacity`, mu-hat one layer of 8),
    /// warm-up 50 steps, one execution episode.
    fn small_ssa(episodes: u32, capacity: u32) -> SsaConfig {
        SsaConfig {
            training: TrainingConfig {
                episodes,
                warmup_steps: 50,
                ..TrainingConfig::default()
            },
            execution_episodes: 1,
            imitation: ImitationConfig::new(&crate::ssa::additional_actor::ImitationParams {
                capacity,
                batch_trajectories: 2,
                deploy_min_trajectories: 2,
                ..Default::default()
            })
            .unwrap(),
            imitation_hidden: vec![8],
            ..SsaConfig::default()
        }
    }

    /// [`small_sac`] (seed 2) through [`run`] with the RNG seeded 2.
    fn small_sac_run(shield: &Shield, variant: Variant, config: &SsaConfig) -> SsaRun {
        let mut agent = small_sac(2);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        run(
            &mut agent,
            shield,
            variant,
            config,
            &mut rng,
            &|| false,
            &mut |_| {},
        )
        .unwrap()
    }

    /// The deployment check runs after every `ssa` training episode; the last one decides what
    /// execution deploys, and execution records it. Other variants have no check.
    #[test]
    fn every_ssa_training_episode_records_the_deployment_check() {
        let shield = shield("up-4");
        let config = small_ssa(6, 4);
        let go = |variant| small_sac_run(&shield, variant, &config);
        let ssa = go(Variant::Ssa);
        let kept: Vec<u32> = ssa
            .training
            .iter()
            .map(|e| e.imitation.expect("checked").kept)
            .collect();
        assert_eq!(
            kept,
            [1, 2, 3, 4, 4, 4],
            "every finished episode enters until N-hat"
        );
        for e in &ssa.training {
            let status = e.imitation.unwrap();
            assert_eq!(e.deployed == PolicyKind::MuHat, status.deployable);
            assert!(status.mu_hat_error.is_finite() && status.actor_error.is_finite());
        }
        // SAC's samples differ from its deterministic action: the kept trajectories have a floor.
        assert!(ssa
            .training
            .iter()
            .all(|e| e.imitation.unwrap().noise_floor > 0.0));
        assert!(
            !ssa.training[0].imitation.unwrap().deployable,
            "one trajectory < 2"
        );
        let last = ssa.training.last().unwrap().imitation.unwrap();
        assert_eq!(last.deployable, ssa.imitation_deployed);
        let check = ssa.imitation.as_ref().unwrap();
        assert_eq!(check.errors.mu_hat.len(), 4);
        assert_eq!(check.max_error, Some(last.mu_hat_error));
        let executed = ssa.execution[0].deployed;
        assert_eq!(executed == PolicyKind::MuHat, ssa.imitation_deployed);
        let shielded = go(Variant::Shield);
        assert!(shielded.imitation.is_none());
        assert!(shielded
            .training
            .iter()
            .chain(&shielded.execution)
            .all(|e| e.imitation.is_none() && e.deployed == PolicyKind::Actor));
    }

    /// `demonstration`: the safe DP profile, driven behind the shield, is in D-hat before the
    /// first episode (each episode's status keeps one more trajectory than without it); a
    /// sequence that stops short of the stop is not offered, and `shield` runs ignore it.
    #[test]
    fn a_demonstration_is_in_d_hat_before_the_first_episode() {
        let shield = shield("up-4");
        let line = Line::shipped();
        let profile = crate::baselines::optimal::solve(
            line.section("up-4").unwrap(),
            line.vehicle(),
            &crate::baselines::optimal::OptimalConfig::default(),
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let lp = Loop::new(&shield, Variant::Ssa, &mut rng);
        let open_loop = DemoRun::open_loop(profile.actions.clone());
        let driven = drive_demonstration(&lp, &open_loop).unwrap().unwrap();
        assert_eq!(driven.len(), profile.actions.len());
        assert_eq!(driven.actions(), driven.noise_free());
        let half = DemoRun::open_loop(profile.actions[..profile.actions.len() / 2].to_vec());
        assert!(drive_demonstration(&lp, &half).unwrap().is_none());
        // Targets other than the executed actions are what the trajectory holds.
        let labelled = DemoRun {
            targets: Some(vec![0.5; profile.actions.len()]),
            ..open_loop
        };
        let driven_labelled = drive_demonstration(&lp, &labelled).unwrap().unwrap();
        assert!(driven_labelled.actions().iter().all(|&a| a == 0.5));

        let go_in = |variant, demonstration, capacity| {
            let config = SsaConfig {
                demonstration,
                ..small_ssa(3, capacity)
            };
            small_sac_run(&shield, variant, &config)
        };
        let go = |variant, demonstration| go_in(variant, demonstration, 8);
        let kept = |run: &SsaRun| -> Vec<u32> {
            run.training
                .iter()
                .map(|e| e.imitation.unwrap().kept)
                .collect()
        };
        let demo_of = |copies, kept| {
            Some(Demonstrated {
                runs: vec![DemoRun::open_loop(profile.actions.clone()); copies],
                kept,
            })
        };
        let demo = |copies| demo_of(copies, false);
        let seeded = go(Variant::Ssa, demo(1));
        assert_eq!(kept(&seeded), [2, 3, 4]);
        assert_eq!(kept(&go(Variant::Ssa, None)), [1, 2, 3]);
        assert_eq!(kept(&go(Variant::Ssa, demo(3))), [4, 5, 6]);
        let check = seeded.imitation.as_ref().unwrap();
        assert_eq!(check.errors.mu_hat.len(), 4);
        // Pinned in every place, the demonstration is all D-hat ever holds: no trajectory of
        // the agent's (whose exploration gives it a noise floor above 0) enters.
        let pinned = go_in(Variant::Ssa, demo_of(3, true), 3);
        assert_eq!(kept(&pinned), [3, 3, 3]);
        assert!(pinned
            .training
            .iter()
            .all(|e| e.imitation.unwrap().noise_floor == 0.0));
        let shielded = go(Variant::Shield, demo(1));
        let plain = go(Variant::Shield, None);
        let key = |r: &SsaRun| -> Vec<_> { r.training.iter().map(|e| e.summary).collect() };
        assert_eq!(key(&shielded), key(&plain));
    }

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
