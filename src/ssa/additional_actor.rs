//! The additional actor of section III.C: the best-trajectory buffer D-hat (`eq:bestmemory`),
//! behaviour cloning of the additional policy mu-hat on whole trajectories from it (`eq:addup`),
//! and the rule that deploys mu-hat once it imitates every kept trajectory closely enough.
//!
//! Why: the FIFO replay buffer D holds scattered transitions, and the shield keeps correcting the
//! actor forever. D-hat keeps the `N-hat` whole episodes with the highest return ("best in, worst
//! out"); their executed actions are all shielded, so a policy that imitates them learns the
//! self-protection the shield would otherwise supply, and fewer corrections are needed at execution
//! (which still runs behind the shield and the tree).
//!
//! The network is not here: [`ImitationActor`] is what an MLP (`crate::nn`) implements, with
//! any structure that shares the actor's input and output. Randomness comes only from the caller's
//! RNG.
//!
//! Choices the paper leaves open, made here: `N-hat` has no published value (default 20,
//! configurable); an episode enters a full D-hat only when its return is strictly higher than the
//! worst kept one (Algorithm 2 writes `>=`; on a tie the incumbent stays, so a plateau of equal
//! returns does not churn the buffer); a minibatch holds distinct trajectories
//! (`|B-hat| <= N-hat`); deployment needs at least `deploy_min_trajectories` kept.
//!
//! The deployment threshold. The paper deploys mu-hat when `E|a - mu-hat(s)|^2 < epsilon-hat` on
//! every kept trajectory and gives no value for `epsilon-hat`. The BC targets `a` are the executed
//! actions (`eq:addup`, kept here), and they carry the exploration that produced them (DDPG: OU
//! noise, SAC: policy samples), so no deterministic policy can bring that error to zero: each
//! trajectory has a noise floor, `E|a - a~|^2` with `a~` the noise-free action of the policy that
//! drove it ([`Trajectory::noise_free`]). Measured at the evidence budget
//! (`pipelines/evidence.toml`: up-4 and down-4, seeds 1-3, 100 episodes; README) the largest floor
//! over D-hat at the end of training is 0.09-0.14 (DDPG) and 0.18-0.25 (SAC, whose early samples
//! are wide), and the kept trajectories come from actors of different training stages, so mu-hat's
//! worst per-trajectory error stays at 0.18-0.25 and 0.26-0.31: an absolute `epsilon-hat` of 0.01
//! never deploys it, and any absolute value would be a guess tied to one agent's noise and budget.
//! Recording the noise-free action as the BC target instead was measured too (up-4 and down-4, SAC
//! and DDPG, seed 1, a two-layer-64 mu-hat trained side by side with one on the executed target):
//! its worst per-trajectory error against its own targets stays at 0.16-0.19 (the stage mixture
//! remains), and executed behind the shield and tree it crawled (488-945 s against 128-138 s for
//! the executed target): the noise-free labels of early actors are not what earned the kept
//! returns.
//!
//! The default rule ([`DeployRule::BeatsActor`]) therefore measures the threshold on the same
//! noisy targets: mu-hat is deployed when, on every kept trajectory, it imitates the executed
//! actions more closely than the actor's own deterministic action does, i.e. `epsilon-hat` per
//! trajectory is the error of the policy mu-hat would replace, which contains the same noise floor.
//! Both candidates run behind the shield (and tree) at execution, so the rule chooses which safe
//! policy needs the shield less, not whether execution is safe. It is a relative bar: the actor is
//! not trained to imitate D-hat, so at the evidence budget mu-hat first passes after 9-22 training
//! episodes (`deploy_min_trajectories` keeps it from passing on a near-empty D-hat), and the
//! check's numbers are recorded per training episode so the margin can be read. The paper's
//! absolute rule is [`DeployRule::EpsilonHat`].

use serde::{Deserialize, Serialize};

/// An actor that maps a batch of observations to actions and can be trained by regression: what
/// the additional policy mu-hat needs from a neural network.
pub trait ImitationActor {
    /// Width of one observation row.
    fn obs_dim(&self) -> usize;
    /// Appends one action per row of `obs` (row-major, `obs_dim` values per row) to `out`.
    fn act_batch(&mut self, obs: &[f32], out: &mut Vec<f32>);
    /// One gradient step at learning rate `lr` on the mean squared error between `targets` (one per
    /// row) and the actor's actions for `obs` (`eq:addup`); returns that error before the step.
    fn fit_batch(&mut self, obs: &[f32], targets: &[f32], lr: f32) -> f32;
}

/// One finished episode as D-hat keeps it: `tr = [s_t, a_t, r_t]` (`eq:bestmemory`), observations
/// as the actor sees them, the executed (shielded) actions, and the rewards; beside them the
/// noise-free action of each step, which only measures the trajectory's exploration noise floor
/// ([`noise_floors`]) and is never a BC target.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    obs_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    noise_free: Vec<f32>,
    rewards: Vec<f64>,
    return_: f64,
    /// The training episode it came from (for logs and plots).
    pub episode: u64,
}

impl Trajectory {
    pub fn new(obs_dim: usize, episode: u64) -> Trajectory {
        Trajectory {
            obs_dim,
            obs: Vec::new(),
            actions: Vec::new(),
            noise_free: Vec::new(),
            rewards: Vec::new(),
            return_: 0.0,
            episode,
        }
    }

    /// Appends step `t`: the observation, the executed action, the noise-free action and the
    /// reward.
    pub fn push(&mut self, obs: &[f32], action: f32, noise_free: f32, reward: f64) {
        assert_eq!(obs.len(), self.obs_dim, "observation width");
        self.obs.extend_from_slice(obs);
        self.actions.push(action);
        self.noise_free.push(noise_free);
        self.rewards.push(reward);
        self.return_ += reward;
    }

    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Row-major observations, `obs_dim` per step.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    pub fn actions(&self) -> &[f32] {
        &self.actions
    }

    /// Per step, the noise-free action of the policy that drove the episode (its deterministic
    /// action where the shield accepts it, else the executed safe action).
    pub fn noise_free(&self) -> &[f32] {
        &self.noise_free
    }

    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// The episode's return: the sum of its rewards.
    pub fn return_(&self) -> f64 {
        self.return_
    }
}

/// Default gradient steps per behaviour-cloning update (see [`ImitationParams::updates`]).
pub const UPDATES: u32 = 1;

/// What mu-hat's imitation error on a kept trajectory is compared with (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeployRule {
    /// Below the actor's deterministic action's error on the same trajectory: the threshold is
    /// measured on the same noisy targets (the default).
    BeatsActor,
    /// Below `epsilon_hat` (the paper's literal rule; its floor is the exploration noise).
    EpsilonHat,
}

impl DeployRule {
    pub const ALL: [DeployRule; 2] = [DeployRule::BeatsActor, DeployRule::EpsilonHat];

    pub fn as_str(self) -> &'static str {
        match self {
            DeployRule::BeatsActor => "beats-actor",
            DeployRule::EpsilonHat => "epsilon-hat",
        }
    }
}

/// The additional actor's parameters before [`ImitationConfig::new`] checks them. A pipeline
/// writes them as `[ssa.imitation]` (`crate::ssa::settings::ImitationSettings`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImitationParams {
    /// `N-hat`: whole trajectories D-hat keeps (no published value).
    pub capacity: u32,
    /// `|B-hat|`: trajectories per behaviour-cloning minibatch (table1: 10).
    pub batch_trajectories: u32,
    /// mu-hat's learning rate as a multiple of the actor's (section IV: five times).
    pub lr_factor: f32,
    /// `epsilon-hat` of [`DeployRule::EpsilonHat`]: mu-hat is deployed once its mean squared
    /// action error on every kept trajectory is below this (no published value; 0.01 = an RMS
    /// error of 0.1 in action units, below the exploration noise floor: see the module docs).
    pub epsilon_hat: f64,
    /// What the imitation error is compared with.
    pub deploy_rule: DeployRule,
    /// Trajectories D-hat must hold before mu-hat can be deployed.
    pub deploy_min_trajectories: u32,
    /// Gradient steps on each sampled `B-hat` (Algorithm 2: "for many updates"; no published
    /// value).
    pub updates: u32,
    /// How often mu-hat is updated: one behaviour-cloning update every this many agent updates
    /// (Algorithm 2 gives the additional network its own "if update" with no schedule; 1 = with
    /// every agent update). Its batches are whole trajectories, so on long sections these
    /// updates are most of an SSA cell's time (SSA-DDPG on up-2 at the paper's budget: 912 of
    /// 1,282 s). Fewer cost mu-hat's quality: in `tests/it/ssa_evidence.rs`'s claim test (up-4,
    /// down-4, seeds 1-6, `SSA_DRL_EVIDENCE_BC_EVERY`) every 2nd update raised SSA's summed
    /// execution protects from 11/13 to 19/22 (SAC) and 11/10 to 17/19 (DDPG), and every 12th
    /// (about once per episode) left mu-hat undeployed on 10 of 12 SAC cells; so the default
    /// stays 1.
    pub every_agent_updates: u32,
    /// Confirm a passed deployment check out of sample (the default): at the end of training,
    /// one fresh noise-free episode of mu-hat and one of the actor, both behind the shield and
    /// the tree as in execution; mu-hat stays deployed if its episode finishes, unless the
    /// actor's finishes with fewer protects at no loss of return
    /// ([`super::FreshEpisodeCheck::keeps_mu_hat`]). The check alone, the paper's, scores
    /// mu-hat on the D-hat trajectories it was trained on.
    pub fresh_episode_check: bool,
}

impl Default for ImitationParams {
    fn default() -> Self {
        ImitationParams {
            capacity: 20,
            batch_trajectories: 10,
            lr_factor: 5.0,
            epsilon_hat: 0.01,
            deploy_rule: DeployRule::BeatsActor,
            deploy_min_trajectories: 10,
            updates: UPDATES,
            every_agent_updates: 1,
            fresh_episode_check: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImitationError {
    #[error("imitation: {key}: {problem}")]
    Config { key: &'static str, problem: String },
}

/// Validated additional-actor settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImitationConfig {
    capacity: usize,
    batch_trajectories: usize,
    lr_factor: f32,
    epsilon_hat: f64,
    deploy_rule: DeployRule,
    deploy_min_trajectories: usize,
    updates: usize,
    every_agent_updates: u64,
    fresh_episode_check: bool,
}

impl ImitationConfig {
    pub fn new(s: &ImitationParams) -> Result<ImitationConfig, ImitationError> {
        let bad = |key, problem: String| Err(ImitationError::Config { key, problem });
        if s.capacity == 0 {
            return bad("capacity", "must be at least 1".into());
        }
        // Both counts are of kept trajectories: at least one, at most N-hat.
        let counts = [
            ("batch_trajectories", s.batch_trajectories),
            ("deploy_min_trajectories", s.deploy_min_trajectories),
        ];
        for (key, n) in counts {
            if n == 0 || n > s.capacity {
                return bad(
                    key,
                    format!("{n} must lie in 1..=capacity ({})", s.capacity),
                );
            }
        }
        if !(s.lr_factor.is_finite() && s.lr_factor > 0.0) {
            return bad("lr_factor", format!("{} must be positive", s.lr_factor));
        }
        if !(s.epsilon_hat.is_finite() && s.epsilon_hat > 0.0) {
            return bad("epsilon_hat", format!("{} must be positive", s.epsilon_hat));
        }
        if s.updates == 0 {
            return bad("updates", "must be at least 1".into());
        }
        if s.every_agent_updates == 0 {
            return bad("every_agent_updates", "must be at least 1".into());
        }
        Ok(ImitationConfig {
            capacity: s.capacity as usize,
            batch_trajectories: s.batch_trajectories as usize,
            lr_factor: s.lr_factor,
            epsilon_hat: s.epsilon_hat,
            deploy_rule: s.deploy_rule,
            deploy_min_trajectories: s.deploy_min_trajectories as usize,
            updates: s.updates as usize,
            every_agent_updates: u64::from(s.every_agent_updates),
            fresh_episode_check: s.fresh_episode_check,
        })
    }

    /// Gradient steps per behaviour-cloning update.
    pub fn updates(&self) -> usize {
        self.updates
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn batch_trajectories(&self) -> usize {
        self.batch_trajectories
    }

    pub fn epsilon_hat(&self) -> f64 {
        self.epsilon_hat
    }

    pub fn deploy_rule(&self) -> DeployRule {
        self.deploy_rule
    }

    pub fn deploy_min_trajectories(&self) -> usize {
        self.deploy_min_trajectories
    }

    /// Whether mu-hat is updated after the `n`-th agent update (counted from 1).
    pub fn updates_after(&self, n: u64) -> bool {
        n.is_multiple_of(self.every_agent_updates)
    }

    /// Whether a passed check is confirmed on fresh episodes (see [`ImitationParams`]).
    pub fn fresh_episode_check(&self) -> bool {
        self.fresh_episode_check
    }

    /// mu-hat's learning rate for an actor trained at `actor_lr`.
    pub fn lr(&self, actor_lr: f32) -> f32 {
        self.lr_factor * actor_lr
    }
}

impl Default for ImitationConfig {
    fn default() -> Self {
        ImitationConfig::new(&ImitationParams::default()).expect("defaults are valid")
    }
}

/// What [`BestTrajectories::offer`] did with an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Admission {
    /// Kept; `evicted` is the return of the worst trajectory it displaced, if the buffer was full.
    Kept { evicted: Option<f64> },
    /// Not better than the worst kept trajectory of a full buffer.
    Rejected,
}

/// D-hat (`eq:bestmemory`): the `N-hat` whole trajectories with the highest returns, best first.
/// Places can be pinned ([`BestTrajectories::pin`], not in the paper): a pinned trajectory
/// holds its place whatever its return, and the rest compete for the places left.
#[derive(Debug, Clone, PartialEq)]
pub struct BestTrajectories {
    capacity: usize,
    /// The `pinned` first in order of arrival, then the rest sorted by return, highest first;
    /// equal returns in order of arrival.
    kept: Vec<Trajectory>,
    pinned: usize,
}

impl BestTrajectories {
    pub fn new(config: &ImitationConfig) -> BestTrajectories {
        BestTrajectories {
            capacity: config.capacity,
            kept: Vec::with_capacity(config.capacity + 1),
            pinned: 0,
        }
    }

    /// Best in, worst out: keeps `tr` while the buffer is not full, or when its return beats the
    /// worst kept one that is not pinned (which then leaves). Empty trajectories are rejected,
    /// and so is every offer once all places are pinned.
    pub fn offer(&mut self, tr: Trajectory) -> Admission {
        if !self.has_place_for(&tr) {
            return Admission::Rejected;
        }
        let full = self.is_full();
        if full && self.worst_return().is_some_and(|w| tr.return_ <= w) {
            return Admission::Rejected;
        }
        let competing = &self.kept[self.pinned..];
        let at = self.pinned + competing.partition_point(|k| k.return_ >= tr.return_);
        self.kept.insert(at, tr);
        let evicted = full.then(|| self.kept.pop().expect("non-empty").return_);
        Admission::Kept { evicted }
    }

    /// Keeps `tr` in a place of its own for good (e.g. a demonstration that must not compete
    /// with the agent's trajectories by return): it displaces the worst competing trajectory
    /// if D-hat is full, and is rejected if it is empty or every place is pinned already.
    pub fn pin(&mut self, tr: Trajectory) -> Admission {
        if !self.has_place_for(&tr) {
            return Admission::Rejected;
        }
        let evicted = self
            .is_full()
            .then(|| self.kept.pop().expect("non-empty").return_);
        self.kept.insert(self.pinned, tr);
        self.pinned += 1;
        Admission::Kept { evicted }
    }

    /// A non-empty trajectory with a finite return, and a place not pinned for it to take.
    fn has_place_for(&self, tr: &Trajectory) -> bool {
        !tr.is_empty() && tr.return_.is_finite() && self.pinned < self.capacity
    }

    pub fn len(&self) -> usize {
        self.kept.len()
    }

    pub fn is_empty(&self) -> bool {
        self.kept.is_empty()
    }

    pub fn is_full(&self) -> bool {
        self.kept.len() == self.capacity
    }

    /// The kept trajectories: the pinned ones, then the rest, highest return first.
    pub fn trajectories(&self) -> &[Trajectory] {
        &self.kept
    }

    /// The return an offer must beat once D-hat is full: the worst competing (not pinned) one.
    pub fn worst_return(&self) -> Option<f64> {
        self.kept[self.pinned..].last().map(Trajectory::return_)
    }

    pub fn best_return(&self) -> Option<f64> {
        self.kept.iter().map(Trajectory::return_).reduce(f64::max)
    }

    /// `B-hat`: `min(n, len)` distinct kept trajectories, uniformly at random (partial
    /// Fisher-Yates), in draw order.
    pub fn sample<R: rand_core::Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<&Trajectory> {
        let mut idx: Vec<usize> = (0..self.kept.len()).collect();
        let n = n.min(idx.len());
        for i in 0..n {
            let j = i + below(rng, idx.len() - i);
            idx.swap(i, j);
        }
        idx[..n].iter().map(|&i| &self.kept[i]).collect()
    }
}

/// A uniform index in `0..n` (multiply-shift; its bias, below n / 2^64, is immaterial here).
fn below<R: rand_core::Rng + ?Sized>(rng: &mut R, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// Stacks whole trajectories into one regression batch: (observations row-major, actions).
pub fn stack(trajectories: &[&Trajectory]) -> (Vec<f32>, Vec<f32>) {
    let rows: usize = trajectories.iter().map(|t| t.len()).sum();
    let width = trajectories.first().map_or(0, |t| t.obs_dim);
    let mut obs = Vec::with_capacity(rows * width);
    let mut actions = Vec::with_capacity(rows);
    for t in trajectories {
        obs.extend_from_slice(&t.obs);
        actions.extend_from_slice(&t.actions);
    }
    (obs, actions)
}

/// One behaviour-cloning update of mu-hat (Algorithm 2's "update additional policy"): sample
/// `B-hat` of whole trajectories from D-hat, then `updates` gradient steps on `eq:addup`,
/// `(1/|B-hat|) sum (a_t - mu-hat(s_t))^2` over all their steps, at `lr_factor x actor_lr`
/// (Algorithm 2: "for many updates"). Returns the loss before the first step, or `None` while
/// D-hat is empty.
pub fn bc_update<A, R>(
    actor: &mut A,
    buffer: &BestTrajectories,
    config: &ImitationConfig,
    actor_lr: f32,
    rng: &mut R,
) -> Option<f32>
where
    A: ImitationActor + ?Sized,
    R: rand_core::Rng + ?Sized,
{
    if buffer.is_empty() {
        return None;
    }
    let batch = buffer.sample(config.batch_trajectories, rng);
    assert_eq!(actor.obs_dim(), batch[0].obs_dim, "mu-hat's input width");
    let (obs, targets) = stack(&batch);
    let lr = config.lr(actor_lr);
    let first = actor.fit_batch(&obs, &targets, lr);
    for _ in 1..config.updates {
        actor.fit_batch(&obs, &targets, lr);
    }
    Some(first)
}

/// The imitation error of each kept trajectory, `E[|a_t - mu-hat(s_t)|^2]` over its steps, in
/// D-hat's order (highest return first).
pub fn imitation_errors<A: ImitationActor + ?Sized>(
    actor: &mut A,
    buffer: &BestTrajectories,
) -> Vec<f64> {
    assert!(
        buffer
            .trajectories()
            .iter()
            .all(|t| t.obs_dim == actor.obs_dim()),
        "mu-hat's input width"
    );
    policy_errors(buffer, |obs, out| actor.act_batch(obs, out))
}

/// The same error for any policy given as a batched forward (`predict(obs rows, out)` appends
/// one action per row): e.g. the actor's deterministic action, the threshold of
/// [`DeployRule::BeatsActor`].
pub fn policy_errors(
    buffer: &BestTrajectories,
    mut predict: impl FnMut(&[f32], &mut Vec<f32>),
) -> Vec<f64> {
    let mut predicted = Vec::new();
    buffer
        .trajectories()
        .iter()
        .map(|t| {
            predicted.clear();
            predict(&t.obs, &mut predicted);
            assert_eq!(predicted.len(), t.len(), "one action per step");
            mean_squared(&predicted, &t.actions)
        })
        .collect()
}

/// Each kept trajectory's exploration noise floor, `E[|a_t - a~_t|^2]` between its executed and
/// its noise-free actions: the error of the noise-free policy that drove it.
pub fn noise_floors(buffer: &BestTrajectories) -> Vec<f64> {
    buffer
        .trajectories()
        .iter()
        .map(|t| mean_squared(&t.noise_free, &t.actions))
        .collect()
}

fn mean_squared(predicted: &[f32], targets: &[f32]) -> f64 {
    let sum: f64 = predicted
        .iter()
        .zip(targets)
        .map(|(&p, &a)| f64::from(a - p).powi(2))
        .sum();
    sum / targets.len().max(1) as f64
}

/// The per-trajectory errors the deployment check compares, in D-hat's order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrajectoryErrors {
    /// mu-hat's imitation error.
    pub mu_hat: Vec<f64>,
    /// The actor's deterministic action's error on the same executed actions.
    pub actor: Vec<f64>,
    /// The exploration noise floor ([`noise_floors`]), for reports.
    pub noise_floor: Vec<f64>,
}

/// The deployment check and the numbers behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct DeploymentCheck {
    /// Per kept trajectory, highest return first.
    pub errors: TrajectoryErrors,
    /// The largest of mu-hat's errors (`None` for an empty buffer).
    pub max_error: Option<f64>,
    /// mu-hat becomes the deployed policy.
    pub deploy: bool,
}

/// Section III.C's rule: mu-hat replaces the actor as the deployed policy when, for every kept
/// trajectory, `E[|a - mu-hat(s)|^2]` is below the threshold of `config`'s [`DeployRule`] (the
/// actor's error on that trajectory, or `epsilon-hat`), and D-hat holds at least
/// `deploy_min_trajectories` of them. Execution still runs behind the shield and the tree.
pub fn deployment_check(errors: TrajectoryErrors, config: &ImitationConfig) -> DeploymentCheck {
    let n = errors.mu_hat.len();
    assert!(
        errors.actor.len() == n && errors.noise_floor.len() == n,
        "one error of each kind per trajectory"
    );
    let max_error = errors.mu_hat.iter().copied().reduce(f64::max);
    let below = |(i, &e): (usize, &f64)| match config.deploy_rule {
        DeployRule::BeatsActor => e < errors.actor[i],
        DeployRule::EpsilonHat => e < config.epsilon_hat,
    };
    let deploy = n >= config.deploy_min_trajectories && errors.mu_hat.iter().enumerate().all(below);
    DeploymentCheck {
        errors,
        max_error,
        deploy,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    fn config(capacity: u32, batch: u32, min: u32) -> ImitationConfig {
        ImitationConfig::new(&ImitationParams {
            capacity,
            batch_trajectories: batch,
            deploy_min_trajectories: min,
            ..ImitationParams::default()
        })
        .unwrap()
    }

    /// A trajectory of `len` steps whose rewards sum to `ret`, with obs (i, 1) and action `f(obs)`.
    fn trajectory(episode: u64, ret: f64, len: usize, f: impl Fn(&[f32]) -> f32) -> Trajectory {
        let mut t = Trajectory::new(2, episode);
        for i in 0..len {
            let obs = [i as f32 / len as f32, 1.0];
            t.push(&obs, f(&obs), f(&obs), ret / len as f64);
        }
        t
    }

    /// a = w . obs (obs carries a constant 1, so the bias is w[1]), trained by gradient descent.
    struct Linear {
        w: [f32; 2],
    }

    impl ImitationActor for Linear {
        fn obs_dim(&self) -> usize {
            2
        }

        fn act_batch(&mut self, obs: &[f32], out: &mut Vec<f32>) {
            out.extend(obs.chunks(2).map(|x| self.w[0] * x[0] + self.w[1] * x[1]));
        }

        fn fit_batch(&mut self, obs: &[f32], targets: &[f32], lr: f32) -> f32 {
            let n = targets.len() as f32;
            let (mut loss, mut grad) = (0.0, [0.0f32; 2]);
            for (x, &y) in obs.chunks(2).zip(targets) {
                let e = self.w[0] * x[0] + self.w[1] * x[1] - y;
                loss += e * e / n;
                grad[0] += 2.0 * e * x[0] / n;
                grad[1] += 2.0 * e * x[1] / n;
            }
            self.w[0] -= lr * grad[0];
            self.w[1] -= lr * grad[1];
            loss
        }
    }

    #[test]
    fn best_in_worst_out() {
        let mut d = BestTrajectories::new(&config(3, 1, 1));
        let target = |_: &[f32]| 0.0;
        for (e, r) in [(0, -50.0), (1, -20.0), (2, -80.0)] {
            assert_eq!(
                d.offer(trajectory(e, r, 4, target)),
                Admission::Kept { evicted: None }
            );
        }
        assert!(d.is_full());
        assert_eq!(d.worst_return(), Some(-80.0));
        // Worse than or equal to the worst: stays out.
        assert_eq!(
            d.offer(trajectory(3, -90.0, 4, target)),
            Admission::Rejected
        );
        assert_eq!(
            d.offer(trajectory(4, -80.0, 4, target)),
            Admission::Rejected
        );
        // Better than the worst: enters, the worst leaves.
        assert_eq!(
            d.offer(trajectory(5, -30.0, 4, target)),
            Admission::Kept {
                evicted: Some(-80.0)
            }
        );
        let kept: Vec<(u64, f64)> = d
            .trajectories()
            .iter()
            .map(|t| (t.episode, t.return_()))
            .collect();
        assert_eq!(kept, [(1, -20.0), (5, -30.0), (0, -50.0)]);
        assert_eq!(d.best_return(), Some(-20.0));
        assert_eq!(
            d.offer(Trajectory::new(2, 6)),
            Admission::Rejected,
            "empty trajectories are not episodes"
        );
    }

    /// A pinned trajectory keeps its place however low its return; the others compete for
    /// the places left, and with every place pinned nothing else enters.
    #[test]
    fn pinned_trajectories_hold_their_places() {
        let mut d = BestTrajectories::new(&config(3, 1, 1));
        let target = |_: &[f32]| 0.0;
        d.offer(trajectory(0, -10.0, 4, target));
        d.offer(trajectory(1, -20.0, 4, target));
        d.offer(trajectory(2, -30.0, 4, target));
        assert_eq!(
            d.pin(trajectory(3, -500.0, 4, target)),
            Admission::Kept {
                evicted: Some(-30.0)
            }
        );
        assert_eq!(d.worst_return(), Some(-20.0));
        assert_eq!(
            d.offer(trajectory(4, -15.0, 4, target)),
            Admission::Kept {
                evicted: Some(-20.0)
            }
        );
        let kept: Vec<u64> = d.trajectories().iter().map(|t| t.episode).collect();
        assert_eq!(kept, [3, 0, 4]);
        assert_eq!(d.best_return(), Some(-10.0));
        assert_eq!(d.pin(Trajectory::new(2, 6)), Admission::Rejected);
        d.pin(trajectory(5, -600.0, 4, target));
        d.pin(trajectory(6, -700.0, 4, target));
        assert_eq!(d.pin(trajectory(7, -1.0, 4, target)), Admission::Rejected);
        assert_eq!(d.offer(trajectory(8, 0.0, 4, target)), Admission::Rejected);
        let kept: Vec<u64> = d.trajectories().iter().map(|t| t.episode).collect();
        assert_eq!(kept, [3, 5, 6]);
        assert_eq!(d.worst_return(), None);
    }

    #[test]
    fn the_buffer_keeps_the_top_returns_of_any_stream() {
        let mut d = BestTrajectories::new(&config(5, 1, 1));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut all = Vec::new();
        for e in 0..200 {
            let r = -(below(&mut rng, 10_000) as f64);
            all.push(r);
            d.offer(trajectory(e, r, 3, |_| 0.0));
        }
        all.sort_by(|a, b| b.total_cmp(a));
        let kept: Vec<f64> = d.trajectories().iter().map(Trajectory::return_).collect();
        assert_eq!(kept, all[..5]);
    }

    #[test]
    fn minibatches_are_distinct_whole_trajectories_and_seeded() {
        let mut d = BestTrajectories::new(&config(20, 10, 1));
        for e in 0..15 {
            d.offer(trajectory(e, -(e as f64), 2 + e as usize, |_| 0.0));
        }
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            d.sample(10, &mut rng)
                .iter()
                .map(|t| t.episode)
                .collect::<Vec<_>>()
        };
        let a = draw(1);
        assert_eq!(a.len(), 10);
        let mut unique = a.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), 10);
        assert_eq!(a, draw(1));
        assert_ne!(a, draw(2));
        // Fewer kept than asked: every one, once.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(d.sample(40, &mut rng).len(), 15);
        // Stacking keeps every step of every trajectory.
        let batch = d.sample(3, &mut rng);
        let (obs, actions) = stack(&batch);
        let steps: usize = batch.iter().map(|t| t.len()).sum();
        assert_eq!((obs.len(), actions.len()), (2 * steps, steps));
    }

    /// The check's inputs for mu-hat's errors against an actor with `actor` error everywhere.
    fn against(mu_hat: Vec<f64>, actor: f64) -> TrajectoryErrors {
        let n = mu_hat.len();
        TrajectoryErrors {
            mu_hat,
            actor: vec![actor; n],
            noise_floor: vec![0.0; n],
        }
    }

    fn epsilon_rule(capacity: u32, min: u32) -> ImitationConfig {
        ImitationConfig::new(&ImitationParams {
            capacity,
            batch_trajectories: min,
            deploy_min_trajectories: min,
            deploy_rule: DeployRule::EpsilonHat,
            ..ImitationParams::default()
        })
        .unwrap()
    }

    #[test]
    fn cloning_drives_the_error_below_epsilon_and_then_deploys() {
        let c = epsilon_rule(12, 10);
        let target = |x: &[f32]| 0.8 * x[0] - 0.3;
        let mut d = BestTrajectories::new(&c);
        for e in 0..12 {
            d.offer(trajectory(e, -(e as f64), 20, target));
        }
        let mut actor = Linear { w: [0.0, 0.0] };
        let before = deployment_check(against(imitation_errors(&mut actor, &d), 1.0), &c);
        assert!(!before.deploy);
        assert!(before.max_error.unwrap() > c.epsilon_hat());
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let first = bc_update(&mut actor, &d, &c, 0.1, &mut rng).unwrap();
        let mut last = first;
        for _ in 0..400 {
            last = bc_update(&mut actor, &d, &c, 0.1, &mut rng).unwrap();
        }
        assert!(last < first / 10.0, "loss {first} -> {last}");
        let after = deployment_check(against(imitation_errors(&mut actor, &d), 1.0), &c);
        assert!(after.deploy, "errors {:?}", after.errors);
        assert_eq!(after.errors.mu_hat.len(), 12);
        // The same errors with too few kept trajectories do not deploy.
        let few = deployment_check(against(after.errors.mu_hat[..9].to_vec(), 1.0), &c);
        assert!(!few.deploy);
    }

    /// Executed actions that carry exploration noise: even the exact noise-free policy has an
    /// error equal to the noise variance, so an absolute epsilon-hat below it never deploys, while
    /// the actor-relative rule deploys the policy that imitates better than the actor.
    #[test]
    fn the_noise_floor_blocks_an_absolute_epsilon_but_not_the_actor_relative_rule() {
        let f = |x: &[f32]| 0.8 * x[0] - 0.3;
        let noise = |t: usize| if t.is_multiple_of(2) { 0.3 } else { -0.3 };
        let mut beats = config(12, 10, 10);
        let mut d = BestTrajectories::new(&beats);
        for e in 0..12 {
            let mut t = Trajectory::new(2, e);
            for i in 0..20 {
                let obs = [i as f32 / 20.0, 1.0];
                t.push(&obs, f(&obs) + noise(i), f(&obs), -(e as f64));
            }
            d.offer(t);
        }
        let floors = noise_floors(&d);
        assert!(
            floors.iter().all(|&x| (x - 0.09).abs() < 1e-6),
            "{floors:?}"
        );
        // mu-hat = the noise-free policy; the actor is off by 0.2 everywhere.
        let mut exact = Linear { w: [0.8, -0.3] };
        let mu_hat = imitation_errors(&mut exact, &d);
        let actor = policy_errors(&d, |obs, out| {
            out.extend(obs.chunks(2).map(|x| f(x) + 0.2));
        });
        for (m, a) in mu_hat.iter().zip(&actor) {
            assert!(
                (m - 0.09).abs() < 1e-6 && (a - 0.13).abs() < 1e-6,
                "{m} {a}"
            );
        }
        let errors = TrajectoryErrors {
            mu_hat,
            actor,
            noise_floor: floors,
        };
        assert!(deployment_check(errors.clone(), &beats).deploy);
        assert!(!deployment_check(errors.clone(), &epsilon_rule(12, 10)).deploy);
        // One trajectory on which the actor imitates better keeps the actor.
        let mut worse = errors;
        worse.actor[3] = 0.05;
        assert!(!deployment_check(worse, &beats).deploy);
        beats.deploy_min_trajectories = 13;
        assert!(!deployment_check(against(vec![0.0; 12], 1.0), &beats).deploy);
    }

    /// Records what each gradient step was asked to fit.
    #[derive(Default)]
    struct Counting {
        calls: Vec<(Vec<f32>, Vec<f32>, f32)>,
    }

    impl ImitationActor for Counting {
        fn obs_dim(&self) -> usize {
            2
        }

        fn act_batch(&mut self, obs: &[f32], out: &mut Vec<f32>) {
            out.extend(obs.chunks(2).map(|_| 0.0));
        }

        fn fit_batch(&mut self, obs: &[f32], targets: &[f32], lr: f32) -> f32 {
            self.calls.push((obs.to_vec(), targets.to_vec(), lr));
            self.calls.len() as f32
        }
    }

    /// Algorithm 2 samples `B-hat` once and then runs "many updates" on it: `updates` gradient
    /// steps on the same whole trajectories, each at `lr_factor x actor_lr`.
    #[test]
    fn one_bc_update_is_many_gradient_steps_on_one_minibatch() {
        let c = ImitationConfig::new(&ImitationParams {
            capacity: 6,
            batch_trajectories: 3,
            deploy_min_trajectories: 1,
            updates: 7,
            ..ImitationParams::default()
        })
        .unwrap();
        let mut d = BestTrajectories::new(&c);
        for e in 0..6 {
            d.offer(trajectory(e, -(e as f64), 3 + e as usize, |x| x[0]));
        }
        let mut actor = Counting::default();
        let first = bc_update(&mut actor, &d, &c, 1e-3, &mut ChaCha8Rng::seed_from_u64(2));
        assert_eq!(first, Some(1.0), "the loss before the first step");
        assert_eq!(actor.calls.len(), 7);
        let (obs, targets, lr) = &actor.calls[0];
        assert!((lr - 5e-3).abs() < 1e-9);
        assert_eq!(targets.len(), obs.len() / 2);
        assert!(actor.calls.iter().all(|call| call == &actor.calls[0]));
        assert_eq!(ImitationConfig::default().updates(), UPDATES as usize);
    }

    #[test]
    fn the_error_is_per_trajectory_mean_squared_action_error() {
        let c = config(2, 1, 1);
        let mut d = BestTrajectories::new(&c);
        d.offer(trajectory(0, -1.0, 4, |_| 0.5));
        d.offer(trajectory(1, -2.0, 2, |_| -1.0));
        let mut zero = Linear { w: [0.0, 0.0] };
        assert_eq!(imitation_errors(&mut zero, &d), [0.25, 1.0]);
        assert_eq!(
            policy_errors(&d, |obs, out| out.extend(obs.chunks(2).map(|_| 0.5))),
            [0.0, 2.25]
        );
        assert_eq!(noise_floors(&d), [0.0, 0.0]);
        let check = deployment_check(against(vec![0.25, 1.0], 2.0), &c);
        assert_eq!(check.max_error, Some(1.0));
        assert!(check.deploy);
        let empty = BestTrajectories::new(&c);
        assert_eq!(
            bc_update(
                &mut zero,
                &empty,
                &c,
                0.1,
                &mut ChaCha8Rng::seed_from_u64(0)
            ),
            None
        );
        assert!(!deployment_check(TrajectoryErrors::default(), &c).deploy);
    }

    #[test]
    fn bad_settings_name_their_key() {
        let ok = ImitationParams::default();
        let cases = [
            (ImitationParams { capacity: 0, ..ok }, "capacity"),
            (
                ImitationParams {
                    batch_trajectories: 21,
                    ..ok
                },
                "batch_trajectories",
            ),
            (
                ImitationParams {
                    lr_factor: 0.0,
                    ..ok
                },
                "lr_factor",
            ),
            (
                ImitationParams {
                    epsilon_hat: f64::NAN,
                    ..ok
                },
                "epsilon_hat",
            ),
            (
                ImitationParams {
                    deploy_min_trajectories: 0,
                    ..ok
                },
                "deploy_min_trajectories",
            ),
            (ImitationParams { updates: 0, ..ok }, "updates"),
        ];
        for (s, key) in cases {
            match ImitationConfig::new(&s) {
                Err(ImitationError::Config { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: expected a config error, got {other:?}"),
            }
        }
        assert!((ImitationConfig::default().lr(1e-5) - 5e-5).abs() < 1e-12);
        assert!(toml::from_str::<ImitationParams>("capacity = 30\nepsilon_hat = 0.02").is_ok());
        let rule: ImitationParams = toml::from_str("deploy_rule = \"epsilon-hat\"").unwrap();
        assert_eq!(rule.deploy_rule, DeployRule::EpsilonHat);
        assert_eq!(
            ImitationParams::default().deploy_rule,
            DeployRule::BeatsActor
        );
        assert!(DeployRule::ALL.iter().all(|r| {
            let text = format!("deploy_rule = \"{}\"", r.as_str());
            toml::from_str::<ImitationParams>(&text)
                .unwrap()
                .deploy_rule
                == *r
        }));
        assert!(toml::from_str::<ImitationParams>("capacty = 30").is_err());
    }
}
