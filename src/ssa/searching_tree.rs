//! The safe-action searching tree of section III.B (Algorithm 1, `eq:treereturn`, `eq:safeac`):
//! when the shield rejects the agent's action at `s_un`, every safe action `a'` of the shield's set
//! `A'` is scored by a short look-ahead under the current policy and the best one is executed.
//!
//! For each candidate `a'_m` the tree rolls out one step to its root `s_{sa,m}`; every node is then
//! expanded with `W` actions from the policy ([`Proposer`]: exploration-noise samples for DDPG,
//! policy samples for SAC). Only actions the shield accepts ([`SafetyOracle`]) become children; an
//! unsafe action is neither expanded nor replaced, so a node has `n'_ex <= W` children. The depth
//! adapts so the leaves sit at the next policy-update step (`(t + n) % t_up == 0`, the paper's
//! trick: beyond it the policy that proposes actions will have changed). Nodes whose subtree does
//! not reach that step are pruned, and each surviving node's value is `eq:treereturn`:
//! `r_ex = r_si + discount * mean(children r_ex)` (a leaf: `r_ex = r_si`); the chosen action is the
//! argmax over candidates (`eq:safeac`).
//!
//! Choices the paper leaves open, made here:
//! - The episode can end inside the tree (the stopping point, or the step cap): such a node is a
//!   leaf at whatever depth it sits and is not pruned (no later step exists to reach).
//! - A proposal the environment refuses (NaN or outside [-1, 1]) counts as unsafe: the agent is
//!   never trusted.
//! - A candidate of `A'` the oracle rejects is recorded and never chosen; if every candidate that
//!   the oracle accepts is pruned, the choice falls back to the best one-step reward among them
//!   (`SearchOutcome::fallback`; with a leaf value, below, the roots are scored as leaves), so
//!   the tree always returns an action the oracle accepted.
//! - Ties in `eq:safeac` go to the first candidate in `A'` order.
//! - Not in the paper, off by default: a leaf's value may add an estimate of the return from
//!   its state on ([`LeafValue`], `ssa.tree.leaf_value`), weighted like a child:
//!   `r_ex = r_si + discount * V(s)`, and a leaf without an estimate is pruned. Without it a
//!   root is scored by the few steps within the horizon alone, where a full brake earns its
//!   regenerated energy and the traction that wins the speed back lies beyond the leaves.
//!
//! All candidates' trees grow level by level together, so a level costs one batched proposer call
//! (one forward pass of the actor over every open node). Randomness comes only from the caller's
//! RNG, so a search is a deterministic function of its inputs and the RNG state. On request the
//! whole tree is returned ([`TreeRecord`]) so an intervention can be explained and plotted.

use std::time::Instant;

use serde::Deserialize;

use crate::sim::env::{EnvError, EnvState, Step, TrainEnv};

/// What the shield provides to the tree: a verdict on one step and the monitor's successor.
///
/// `Monitor` is whatever the shield carries beside the environment state (e.g. the LTL monitor's
/// state for the switching rule); the tree treats it as opaque and copies it along each branch.
pub trait SafetyOracle {
    type Monitor: Copy + std::fmt::Debug;

    /// `Some(successor monitor state)` if `step` (taken from `state` with the monitor in
    /// `monitor`, by the action `step.action`) is safe, `None` if the shield would reject it.
    fn judge(&self, state: &EnvState, monitor: Self::Monitor, step: &Step)
        -> Option<Self::Monitor>;
}

/// What the agent provides to the tree: `W` actions per node of one tree level, in one call.
pub trait Proposer {
    /// Appends exactly `width` actions for each of `states` to `out` (which the tree has cleared):
    /// node `i`'s actions at `out[i * width..(i + 1) * width]`. DDPG: `mu(s)` plus `width` noise
    /// draws; SAC: `width` policy samples. Randomness only from `rng` (or a seeded RNG the
    /// proposer owns), never from a global source.
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[EnvState],
        width: usize,
        rng: &mut R,
        out: &mut Vec<f64>,
    );
}

/// An estimate of the return (reward units) from a state on to the end of the episode, for
/// the leaves of the tree (`ssa.tree.leaf_value`; not in the paper). The caller builds it; this
/// module does not know how.
pub trait LeafValue: Send + Sync + std::fmt::Debug {
    /// `None` where there is no estimate: the leaf is pruned like one that cannot go on.
    fn value(&self, state: &EnvState) -> Option<f64>;
}

/// How deep each candidate's tree grows below its root.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum DepthRule {
    /// The paper's rule: leaves at the next policy-update step, `(t + n) % t_up == 0`, with `t_up`
    /// the training loop's update frequency (table1: 5). At most `t_up - 1` levels.
    NextUpdate { t_up: u64 },
    /// A fixed number of expansion levels below each root (0: one-step look-ahead).
    Fixed { levels: u32 },
}

/// The searching tree's parameters before [`SearchConfig::new`] checks them (paper defaults). A
/// pipeline writes them as `[ssa.tree]` (`crate::ssa::settings::TreeSettings`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchParams {
    /// Expansion width W: actions proposed per node.
    pub width: u32,
    /// Weight of the children's mean return in `eq:treereturn` (the paper's 0.9).
    pub discount: f64,
    pub depth: DepthRule,
}

impl Default for SearchParams {
    fn default() -> Self {
        SearchParams {
            width: 3,
            discount: 0.9,
            depth: DepthRule::NextUpdate { t_up: 5 },
        }
    }
}

/// The most nodes one candidate's tree may hold below its root (`W^levels`): keeps a setting from
/// asking for an exponential search that cannot fit a control cycle.
pub const MAX_LEAVES_PER_CANDIDATE: u64 = 1 << 20;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SearchError {
    #[error("search: {key}: {problem}")]
    Config { key: &'static str, problem: String },
    #[error("search: the safe action set A' is empty")]
    NoCandidates,
    #[error("search: the oracle accepts none of the {0} candidates in A'")]
    NoSafeCandidate(usize),
    #[error("search: the proposer returned {got} actions for {nodes} nodes x width {width}")]
    ProposerContract {
        nodes: usize,
        width: usize,
        got: usize,
    },
    #[error("search: {0}")]
    Env(#[from] EnvError),
    #[error("search: the decision deadline passed before the tree was complete")]
    Deadline,
}

/// Validated searching-tree settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchConfig {
    width: usize,
    discount: f64,
    depth: DepthRule,
}

impl SearchConfig {
    /// Checks `settings`: width >= 1, discount in [0, 1], `t_up >= 1`, and at most
    /// [`MAX_LEAVES_PER_CANDIDATE`] leaves per candidate at the deepest the rule allows.
    pub fn new(settings: &SearchParams) -> Result<SearchConfig, SearchError> {
        let bad = |key, problem: String| Err(SearchError::Config { key, problem });
        if settings.width == 0 {
            return bad("width", "must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&settings.discount) {
            return bad(
                "discount",
                format!("{} must lie in [0, 1]", settings.discount),
            );
        }
        let max_levels = match settings.depth {
            DepthRule::NextUpdate { t_up: 0 } => {
                return bad("depth.next-update.t_up", "must be at least 1".into())
            }
            DepthRule::NextUpdate { t_up } => t_up - 1,
            DepthRule::Fixed { levels } => u64::from(levels),
        };
        let leaves = u32::try_from(max_levels)
            .ok()
            .and_then(|l| u64::from(settings.width).checked_pow(l));
        if leaves.is_none_or(|n| n > MAX_LEAVES_PER_CANDIDATE) {
            return bad(
                "depth",
                format!(
                    "width {} over up to {max_levels} levels exceeds {MAX_LEAVES_PER_CANDIDATE} leaves per candidate",
                    settings.width
                ),
            );
        }
        Ok(SearchConfig {
            width: settings.width as usize,
            discount: settings.discount,
            depth: settings.depth,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn discount(&self) -> f64 {
        self.discount
    }

    pub fn depth(&self) -> DepthRule {
        self.depth
    }

    /// Expansion levels below each root when the rejected action is the one taken after `t`
    /// environment steps (the roots then sit at step `t + 1`). With `NextUpdate`, the smallest
    /// `n >= 1` with `(t + n) % t_up == 0` puts the leaves at step `t + n`, `n - 1` levels below
    /// the roots (Algorithm 1: no expansion when `(t + 1) % t_up == 0`).
    pub fn levels(&self, t: u64) -> u32 {
        match self.depth {
            DepthRule::NextUpdate { t_up } => {
                let n = t_up - t % t_up; // in 1..=t_up
                (n - 1) as u32 // validated: t_up - 1 fits
            }
            DepthRule::Fixed { levels } => levels,
        }
    }
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig::new(&SearchParams::default()).expect("the paper's settings are valid")
    }
}

/// One search: the rejected state, the shield's monitor state there, `A'`, and the step counter.
#[derive(Debug, Clone, Copy)]
pub struct SearchRequest<'a, M> {
    /// `s_un`: the state whose proposed action the shield rejected.
    pub state: &'a EnvState,
    pub monitor: M,
    /// `A'`: the safe actions the shield offers at `s_un`.
    pub candidates: &'a [f64],
    /// Environment steps taken before `s_un`'s action, in the count the update schedule uses
    /// (the policy updates after the step that makes it a multiple of `t_up`).
    pub t: u64,
    /// Return the whole tree in [`SearchOutcome::tree`].
    pub record: bool,
    /// Give up with [`SearchError::Deadline`] once this instant has passed (checked before the
    /// roots and before each expansion level): a controller's bounded decision time.
    pub deadline: Option<Instant>,
    /// Added, times the discount, to the value of each leaf that does not end the episode
    /// ([`LeafValue`]; `None`: the paper's `eq:treereturn`).
    pub leaf_value: Option<&'a dyn LeafValue>,
}

impl<'a, M> SearchRequest<'a, M> {
    /// A request without a recorded tree.
    pub fn new(state: &'a EnvState, monitor: M, candidates: &'a [f64], t: u64) -> Self {
        SearchRequest {
            state,
            monitor,
            candidates,
            t,
            record: false,
            deadline: None,
            leaf_value: None,
        }
    }
}

/// Work counters of one search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SearchStats {
    /// Nodes the oracle accepted (roots included).
    pub nodes: u64,
    /// Actions rolled out and judged (accepted or not): environment transitions.
    pub evaluations: u64,
    /// Proposed actions the oracle (or the environment) rejected.
    pub rejected: u64,
    /// Rows the proposer evaluated (open nodes over all levels) and the calls it took.
    pub proposer_rows: u64,
    pub proposer_calls: u64,
    /// Accepted nodes deleted because their subtree did not reach the leaf step.
    pub pruned: u64,
}

/// One node of a recorded tree. Roots have no parent; children come after their parent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeRecord {
    pub parent: Option<u32>,
    /// Index of the candidate in `A'` whose tree this node belongs to.
    pub candidate: u32,
    /// 0 for a root.
    pub depth: u32,
    pub action: f64,
    /// `r_si`: the reward of the step into this node.
    pub reward: f64,
    /// `eq:treereturn`; `None` for a rejected or pruned node.
    pub r_ex: Option<f64>,
    /// The oracle accepted the step into this node (rejected ones are recorded, never expanded).
    pub safe: bool,
    pub pruned: bool,
    /// The episode ended at this node (a leaf at any depth).
    pub episode_end: bool,
    /// Where the step ended (a rejected step: where it would have ended; an action the
    /// environment refused: the parent's state, with a NaN reward).
    pub step: u32,
    pub loc_m: f64,
    pub vel_mps: f64,
}

/// A recorded tree: every node of every candidate, in creation order (level by level).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TreeRecord {
    pub nodes: Vec<NodeRecord>,
}

/// What a search chose and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchOutcome {
    /// `a_sa` (`eq:safeac`).
    pub action: f64,
    /// Its index in `A'`.
    pub candidate: usize,
    /// `r_ex` of each candidate's root (`None`: rejected by the oracle or pruned).
    pub values: Vec<Option<f64>>,
    /// No candidate's tree reached the leaf step: chosen by one-step reward instead.
    pub fallback: bool,
    /// Expansion levels below the roots for this `t`.
    pub levels: u32,
    pub stats: SearchStats,
    pub tree: Option<TreeRecord>,
}

/// A node while the tree grows.
#[derive(Debug, Clone, Copy)]
struct Node<M> {
    parent: Option<u32>,
    candidate: u32,
    depth: u32,
    action: f64,
    reward: f64,
    safe: bool,
    episode_end: bool,
    state: EnvState,
    monitor: M,
}

/// Algorithm 1: scores every candidate of `A'` by its searching tree and returns the argmax.
pub fn search<O, P, R>(
    env: &TrainEnv,
    config: &SearchConfig,
    oracle: &O,
    proposer: &mut P,
    rng: &mut R,
    request: &SearchRequest<'_, O::Monitor>,
) -> Result<SearchOutcome, SearchError>
where
    O: SafetyOracle,
    P: Proposer,
    R: rand_core::Rng + ?Sized,
{
    if request.candidates.is_empty() {
        return Err(SearchError::NoCandidates);
    }
    let past_deadline = || request.deadline.is_some_and(|d| Instant::now() >= d);
    if past_deadline() {
        return Err(SearchError::Deadline);
    }
    let levels = config.levels(request.t);
    let mut stats = SearchStats::default();
    let mut nodes: Vec<Node<O::Monitor>> = Vec::new();

    // Roots: one roll-out step per a'_m from s_un (an invalid a' is an error: the shield built A').
    for (m, &a) in request.candidates.iter().enumerate() {
        let step = env.transition(request.state, a)?;
        nodes.push(judged(
            oracle,
            request.state,
            request.monitor,
            &step,
            None,
            m as u32,
            0,
        ));
        stats.evaluations += 1;
    }
    if nodes.iter().all(|n| !n.safe) {
        return Err(SearchError::NoSafeCandidate(nodes.len()));
    }

    // Expansion, one level at a time over all candidates: one batched proposer call per level.
    let mut open: Vec<u32> = expandable(&nodes, 0..nodes.len(), levels);
    let mut states = Vec::new();
    let mut proposals = Vec::new();
    while !open.is_empty() {
        if past_deadline() {
            return Err(SearchError::Deadline);
        }
        states.clear();
        states.extend(open.iter().map(|&i| nodes[i as usize].state));
        proposals.clear();
        proposer.propose(&states, config.width, rng, &mut proposals);
        stats.proposer_calls += 1;
        stats.proposer_rows += open.len() as u64;
        if proposals.len() != open.len() * config.width {
            return Err(SearchError::ProposerContract {
                nodes: open.len(),
                width: config.width,
                got: proposals.len(),
            });
        }
        let first_child = nodes.len();
        for (row, &i) in open.iter().enumerate() {
            let parent = nodes[i as usize];
            for &a in &proposals[row * config.width..(row + 1) * config.width] {
                stats.evaluations += 1;
                // A refused action (NaN, outside [-1, 1]) is unsafe like any other: not expanded.
                if let Ok(step) = env.transition(&parent.state, a) {
                    let child = judged(
                        oracle,
                        &parent.state,
                        parent.monitor,
                        &step,
                        Some(i),
                        parent.candidate,
                        parent.depth + 1,
                    );
                    nodes.push(child);
                } else {
                    nodes.push(Node {
                        parent: Some(i),
                        depth: parent.depth + 1,
                        action: a,
                        reward: f64::NAN,
                        safe: false,
                        episode_end: false,
                        ..parent
                    });
                }
            }
        }
        open = expandable(&nodes, first_child..nodes.len(), levels);
    }

    // Pruning and `eq:treereturn`, leaves first: children always follow their parent in `nodes`.
    let values = returns(&nodes, levels, config.discount, request.leaf_value);
    stats.nodes = nodes.iter().filter(|n| n.safe).count() as u64;
    stats.rejected = nodes.len() as u64 - stats.nodes;
    stats.pruned = nodes
        .iter()
        .zip(&values)
        .filter(|(n, v)| n.safe && v.is_none())
        .count() as u64;

    // `eq:safeac`: argmax over the candidates' roots; ties to the first.
    let n_roots = request.candidates.len();
    let root_values: Vec<Option<f64>> = values[..n_roots].to_vec();
    let (candidate, fallback) = match argmax(root_values.iter().copied()) {
        Some(m) => (m, false),
        None => {
            // Every tree pruned: the roots scored as leaves (a one-step look-ahead), else, where
            // the leaf value has no estimate for any, by their reward alone.
            let roots = &nodes[..n_roots];
            let as_leaves = roots.iter().map(|n| {
                n.safe
                    .then(|| leaf_return(n, config.discount, request.leaf_value))
                    .flatten()
            });
            let one_step = roots.iter().map(|n| n.safe.then_some(n.reward));
            let m = argmax(as_leaves).or_else(|| argmax(one_step));
            (m.expect("a safe root exists"), true)
        }
    };

    let tree = request.record.then(|| TreeRecord {
        nodes: nodes
            .iter()
            .zip(&values)
            .map(|(n, v)| NodeRecord {
                parent: n.parent,
                candidate: n.candidate,
                depth: n.depth,
                action: n.action,
                reward: n.reward,
                r_ex: *v,
                safe: n.safe,
                pruned: v.is_none(),
                episode_end: n.episode_end,
                step: n.state.step,
                loc_m: n.state.loc_m,
                vel_mps: n.state.vel_mps,
            })
            .collect(),
    });
    Ok(SearchOutcome {
        action: request.candidates[candidate],
        candidate,
        values: root_values,
        fallback,
        levels,
        stats,
        tree,
    })
}

/// The node for `step` taken from `state`, judged by the oracle.
fn judged<O: SafetyOracle>(
    oracle: &O,
    state: &EnvState,
    monitor: O::Monitor,
    step: &Step,
    parent: Option<u32>,
    candidate: u32,
    depth: u32,
) -> Node<O::Monitor> {
    let verdict = oracle.judge(state, monitor, step);
    Node {
        parent,
        candidate,
        depth,
        action: step.action,
        reward: step.reward.total,
        safe: verdict.is_some(),
        episode_end: step.next.done,
        state: step.next,
        monitor: verdict.unwrap_or(monitor),
    }
}

/// The value of `n` as a leaf that does not end the episode: its reward, plus `discount` times
/// the leaf value of its state where one is given (`None`: the leaf value has no estimate).
/// Without a leaf value the reward alone, not `+ 0.0`: that turns -0.0 into 0.0, which
/// `total_cmp` tells apart.
fn leaf_return<M>(n: &Node<M>, discount: f64, leaf_value: Option<&dyn LeafValue>) -> Option<f64> {
    match leaf_value {
        None => Some(n.reward),
        Some(v) => v.value(&n.state).map(|beyond| n.reward + discount * beyond),
    }
}

/// Nodes among `range` that get children: accepted, episode still running, above the leaf level.
fn expandable<M>(nodes: &[Node<M>], range: std::ops::Range<usize>, levels: u32) -> Vec<u32> {
    range
        .filter(|&i| {
            let n = &nodes[i];
            n.safe && !n.episode_end && n.depth < levels
        })
        .map(|i| i as u32)
        .collect()
}

/// `eq:treereturn` for every node, with pruning: `None` for rejected nodes and for nodes above the
/// leaf level none of whose children survived. A leaf that does not end the episode adds
/// `discount * leaf_value` of its state where one is given.
fn returns<M>(
    nodes: &[Node<M>],
    levels: u32,
    discount: f64,
    leaf_value: Option<&dyn LeafValue>,
) -> Vec<Option<f64>> {
    let mut sum = vec![0.0; nodes.len()];
    let mut count = vec![0u32; nodes.len()];
    let mut values = vec![None; nodes.len()];
    for i in (0..nodes.len()).rev() {
        let n = &nodes[i];
        let value = if !n.safe {
            None
        } else if n.episode_end {
            Some(n.reward) // leaf: nothing comes after it
        } else if n.depth == levels {
            leaf_return(n, discount, leaf_value)
        } else if count[i] == 0 {
            None // pruned: no child reached the leaf step
        } else {
            Some(n.reward + discount * sum[i] / f64::from(count[i])) // branch
        };
        if let (Some(v), Some(p)) = (value, n.parent) {
            sum[p as usize] += v;
            count[p as usize] += 1;
        }
        values[i] = value;
    }
    values
}

/// Index of the first largest `Some`.
fn argmax(values: impl Iterator<Item = Option<f64>>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values.enumerate() {
        if let Some(v) = v {
            if best.is_none_or(|(_, b)| v > b) {
                best = Some((i, v));
            }
        }
    }
    best.map(|(i, _)| i)
}

/// An oracle that only checks the static speed limit of the step itself (no monitor, no look-ahead
/// region). It is NOT a shield: it exists so benchmarks and tests can grow trees without one.
#[derive(Debug, Clone, Copy, Default)]
pub struct StaticLimitOracle;

impl SafetyOracle for StaticLimitOracle {
    type Monitor = ();

    fn judge(&self, _state: &EnvState, _monitor: (), step: &Step) -> Option<()> {
        (!step.overspeed).then_some(())
    }
}

/// A proposer of `width` copies of one action per state, `f(state)`, drawing nothing: a
/// deterministic stand-in for a policy in tests.
#[cfg(test)]
pub(crate) struct PerState<F>(pub F);

#[cfg(test)]
impl<F: FnMut(&EnvState) -> f64> Proposer for PerState<F> {
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[EnvState],
        width: usize,
        _rng: &mut R,
        out: &mut Vec<f64>,
    ) {
        for s in states {
            let a = (self.0)(s);
            out.extend(std::iter::repeat_n(a, width));
        }
    }
}

/// A proposer that ignores the state and draws actions uniformly in [-1, 1) from the caller's RNG:
/// the cheapest stand-in for an actor, for timing the tree itself.
#[derive(Debug, Clone, Copy, Default)]
pub struct UniformProposer;

impl Proposer for UniformProposer {
    fn propose<R: rand_core::Rng + ?Sized>(
        &mut self,
        states: &[EnvState],
        width: usize,
        rng: &mut R,
        out: &mut Vec<f64>,
    ) {
        out.extend((0..states.len() * width).map(|_| uniform_action(rng)));
    }
}

/// A uniform action in [-1, 1) from 53 random bits.
pub fn uniform_action<R: rand_core::Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::WorstCase;
    use crate::sim::env::{EnvConfig, Mode};
    use crate::sim::line::Line;
    use rand_chacha::ChaCha8Rng;
    use rand_core::SeedableRng;

    fn up4() -> TrainEnv {
        let line = Line::shipped();
        TrainEnv::new(
            line.section("up-4").unwrap(),
            line.vehicle(),
            &EnvConfig::default(),
        )
        .unwrap()
    }

    /// Drives `env` to step `k` with traction up to `v_mps`, then coasting.
    fn state_at(env: &TrainEnv, k: u32, v_mps: f64) -> EnvState {
        let mut s = env.initial_state();
        while s.step < k {
            let a = if s.vel_mps < v_mps { 1.0 } else { 0.0 };
            s = env.transition(&s, a).unwrap().next;
        }
        s
    }

    fn config(width: u32, depth: DepthRule) -> SearchConfig {
        SearchConfig::new(&SearchParams {
            width,
            discount: 0.9,
            depth,
        })
        .unwrap()
    }

    /// A test shield: no overspeed, next speed below a flat envelope, and the paper's switching
    /// rule (no traction straight after braking, no braking straight after traction) with the last
    /// mode as the monitor state.
    struct EnvelopeOracle {
        max_vel_mps: f64,
    }

    impl SafetyOracle for EnvelopeOracle {
        type Monitor = Mode;

        fn judge(&self, _s: &EnvState, last: Mode, step: &Step) -> Option<Mode> {
            let switch = matches!(
                (last, step.mode),
                (Mode::Traction, Mode::Braking) | (Mode::Braking, Mode::Traction)
            );
            let ok = !step.overspeed && step.next.vel_mps < self.max_vel_mps && !switch;
            ok.then_some(step.mode)
        }
    }

    /// Proposes the same actions for every node.
    struct Fixed(Vec<f64>);

    impl Proposer for Fixed {
        fn propose<R: rand_core::Rng + ?Sized>(
            &mut self,
            states: &[EnvState],
            width: usize,
            _rng: &mut R,
            out: &mut Vec<f64>,
        ) {
            for _ in states {
                out.extend(self.0.iter().cycle().take(width));
            }
        }
    }

    fn request<'a, M>(s: &'a EnvState, m: M, a: &'a [f64], t: u64) -> SearchRequest<'a, M> {
        SearchRequest {
            state: s,
            monitor: m,
            candidates: a,
            t,
            record: true,
            deadline: None,
            leaf_value: None,
        }
    }

    fn rng() -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(11)
    }

    #[test]
    fn depth_adapts_to_the_next_update_step() {
        let c = config(3, DepthRule::NextUpdate { t_up: 5 });
        let levels: Vec<u32> = (0..11).map(|t| c.levels(t)).collect();
        // Roots at t + 1; leaves at the next multiple of 5.
        assert_eq!(levels, [4, 3, 2, 1, 0, 4, 3, 2, 1, 0, 4]);
        assert_eq!(config(3, DepthRule::NextUpdate { t_up: 1 }).levels(7), 0);
        assert_eq!(config(3, DepthRule::Fixed { levels: 2 }).levels(7), 2);
        // Every leaf of an unpruned tree sits at step t + n with (t + n) % t_up == 0.
        let env = up4();
        let s = state_at(&env, 16, 15.0);
        for t in [0u64, 2, 4, 13] {
            let out = search(
                &env,
                &c,
                &StaticLimitOracle,
                &mut Fixed(vec![0.0]),
                &mut rng(),
                &request(&s, (), &[0.0], t),
            )
            .unwrap();
            let tree = out.tree.unwrap();
            let max_depth = tree.nodes.iter().map(|n| n.depth).max().unwrap();
            assert_eq!(max_depth, out.levels);
            assert_eq!((t + 1 + u64::from(max_depth)) % 5, 0, "t = {t}");
            assert_eq!(out.stats.proposer_calls, u64::from(out.levels));
        }
    }

    #[test]
    fn bad_settings_name_their_key() {
        let ok = SearchParams::default();
        let cases = [
            (SearchParams { width: 0, ..ok }, "width"),
            (
                SearchParams {
                    discount: 1.5,
                    ..ok
                },
                "discount",
            ),
            (
                SearchParams {
                    discount: f64::NAN,
                    ..ok
                },
                "discount",
            ),
            (
                SearchParams {
                    depth: DepthRule::NextUpdate { t_up: 0 },
                    ..ok
                },
                "depth.next-update.t_up",
            ),
            (
                SearchParams {
                    width: 10,
                    depth: DepthRule::Fixed { levels: 7 },
                    ..ok
                },
                "depth",
            ),
        ];
        for (settings, key) in cases {
            match SearchConfig::new(&settings) {
                Err(SearchError::Config { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: expected a config error, got {other:?}"),
            }
        }
        let parsed: SearchParams =
            toml::from_str("width = 2\ndiscount = 0.5\ndepth = { fixed = { levels = 3 } }")
                .unwrap();
        assert_eq!(parsed.depth, DepthRule::Fixed { levels: 3 });
        assert!(toml::from_str::<SearchParams>("widht = 2").is_err());
    }

    #[test]
    fn treereturn_on_a_tiny_tree_by_hand() {
        let env = up4();
        let s = state_at(&env, 10, 12.0);
        let c = config(2, DepthRule::Fixed { levels: 2 });
        let out = search(
            &env,
            &c,
            &StaticLimitOracle,
            &mut Fixed(vec![0.3, -0.2]),
            &mut rng(),
            &request(&s, (), &[0.5], 0),
        )
        .unwrap();
        // By hand: root, its two children, their two children each.
        let r = |s: &EnvState, a: f64| env.transition(s, a).unwrap();
        let root = r(&s, 0.5);
        let value_of = |child: Step| {
            let leaves = [r(&child.next, 0.3), r(&child.next, -0.2)];
            child.reward.total + 0.9 * (leaves[0].reward.total + leaves[1].reward.total) / 2.0
        };
        let children = [r(&root.next, 0.3), r(&root.next, -0.2)];
        let expected =
            root.reward.total + 0.9 * (value_of(children[0]) + value_of(children[1])) / 2.0;
        assert!((out.values[0].unwrap() - expected).abs() < 1e-9);
        let tree = out.tree.unwrap();
        assert_eq!(tree.nodes.len(), 1 + 2 + 4);
        assert_eq!(tree.nodes[1].parent, Some(0));
        assert_eq!(tree.nodes[3].parent, Some(1));
        assert_eq!(tree.nodes[6].parent, Some(2));
        assert!((tree.nodes[1].r_ex.unwrap() - value_of(children[0])).abs() < 1e-9);
        // Leaves: r_ex = r_si.
        assert_eq!(tree.nodes[6].r_ex, Some(tree.nodes[6].reward));
        assert_eq!(out.stats.evaluations, 7);
        assert_eq!(out.stats.proposer_calls, 2);
        assert_eq!(out.stats.proposer_rows, 3);
    }

    #[test]
    fn branches_that_cannot_reach_the_leaf_step_are_pruned() {
        let env = up4();
        let s = state_at(&env, 16, 15.0);
        let oracle = EnvelopeOracle { max_vel_mps: 30.0 };
        // Proposals are traction: after a braking root every child breaks the switching rule.
        let out = search(
            &env,
            &config(2, DepthRule::Fixed { levels: 1 }),
            &oracle,
            &mut Fixed(vec![0.4, 0.8]),
            &mut rng(),
            &request(&s, Mode::Coasting, &[-0.6, 0.0], 0),
        )
        .unwrap();
        assert_eq!(out.values[0], None);
        assert!(out.values[1].is_some());
        assert_eq!((out.candidate, out.action, out.fallback), (1, 0.0, false));
        let tree = out.tree.unwrap();
        assert!(tree.nodes[0].safe && tree.nodes[0].pruned);
        let children_of_braking: Vec<_> =
            tree.nodes.iter().filter(|n| n.parent == Some(0)).collect();
        assert_eq!(children_of_braking.len(), 2);
        assert!(children_of_braking
            .iter()
            .all(|n| !n.safe && n.r_ex.is_none()));
        assert_eq!((out.stats.rejected, out.stats.pruned), (2, 1));
    }

    #[test]
    fn when_every_tree_is_pruned_the_best_one_step_reward_is_chosen() {
        let env = up4();
        let s = state_at(&env, 16, 15.0);
        let oracle = EnvelopeOracle { max_vel_mps: 30.0 };
        let candidates = [-0.6, -0.3];
        let out = search(
            &env,
            &config(1, DepthRule::Fixed { levels: 1 }),
            &oracle,
            &mut Fixed(vec![1.0]),
            &mut rng(),
            &request(&s, Mode::Coasting, &candidates, 0),
        )
        .unwrap();
        assert!(out.fallback);
        assert_eq!(out.values, [None, None]);
        let one_step: Vec<f64> = candidates
            .iter()
            .map(|&a| env.transition(&s, a).unwrap().reward.total)
            .collect();
        let best = if one_step[1] > one_step[0] { 1 } else { 0 };
        assert_eq!(out.candidate, best);
    }

    #[test]
    fn the_choice_is_the_argmax_of_the_candidates_returns() {
        let env = up4();
        let s = state_at(&env, 16, 15.0);
        let candidates: Vec<f64> = (0..=10).map(|i| f64::from(i) / 5.0 - 1.0).collect();
        // One-step look-ahead: r_ex is the step's reward.
        let out = search(
            &env,
            &config(3, DepthRule::Fixed { levels: 0 }),
            &StaticLimitOracle,
            &mut UniformProposer,
            &mut rng(),
            &request(&s, (), &candidates, 0),
        )
        .unwrap();
        let rewards: Vec<f64> = candidates
            .iter()
            .map(|&a| env.transition(&s, a).unwrap().reward.total)
            .collect();
        let best = (0..rewards.len())
            .max_by(|&i, &j| rewards[i].total_cmp(&rewards[j]).then(j.cmp(&i)))
            .unwrap();
        assert_eq!(out.candidate, best);
        assert_eq!(out.stats.proposer_calls, 0);
        // Deeper trees: still the argmax of the reported values.
        let out = search(
            &env,
            &SearchConfig::default(),
            &StaticLimitOracle,
            &mut UniformProposer,
            &mut rng(),
            &request(&s, (), &candidates, 0),
        )
        .unwrap();
        let chosen = out.values[out.candidate].unwrap();
        assert!(out.values.iter().flatten().all(|&v| v <= chosen));
        assert!(out.values[..out.candidate]
            .iter()
            .flatten()
            .all(|&v| v < chosen));
    }

    /// A leaf value that pays for speed (a stand-in for the rest of the section).
    #[derive(Debug)]
    struct PaysForSpeed {
        per_mps: f64,
    }

    impl LeafValue for PaysForSpeed {
        fn value(&self, state: &EnvState) -> Option<f64> {
            Some(self.per_mps * state.vel_mps)
        }
    }

    /// Knows nothing beyond any leaf.
    #[derive(Debug)]
    struct NoEstimate;

    impl LeafValue for NoEstimate {
        fn value(&self, _state: &EnvState) -> Option<f64> {
            None
        }
    }

    /// `ssa.tree.leaf_value`: a leaf adds `discount * V(s)` to its reward, so a value of the
    /// rest of the section can overturn the horizon's choice (here the best one-step reward,
    /// the strongest brake: its regeneration); a leaf without an estimate is pruned, and with
    /// every leaf pruned the choice falls back to the one-step reward.
    #[test]
    fn a_leaf_value_adds_the_rest_of_the_section_to_the_leaves() {
        // Without the mid-step time term, as in `pipelines/beyond.toml`.
        let line = Line::shipped();
        let no_step_speed = EnvConfig {
            reward: crate::sim::reward::RewardWeights {
                step_speed: 0.0,
                ..Default::default()
            },
            ..EnvConfig::default()
        };
        let env = TrainEnv::new(
            line.section("up-4").unwrap(),
            line.vehicle(),
            &no_step_speed,
        )
        .unwrap();
        let s = state_at(&env, 16, 15.0);
        let candidates = [-1.0, -0.5, 0.0];
        let run = |c: &SearchConfig, leaf_value: Option<&dyn LeafValue>| {
            let req = SearchRequest {
                leaf_value,
                ..request(&s, (), &candidates, 0)
            };
            search(
                &env,
                c,
                &StaticLimitOracle,
                &mut Fixed(vec![0.0]),
                &mut rng(),
                &req,
            )
            .unwrap()
        };
        let one_step = config(1, DepthRule::Fixed { levels: 0 });
        let paper = run(&one_step, None);
        assert_eq!(paper.action, -1.0);
        let speed = PaysForSpeed { per_mps: 1e3 };
        let valued = run(&one_step, Some(&speed));
        assert_eq!(valued.action, 0.0);
        // The root's value: its reward plus the discounted value of the state it reaches.
        let coast = env.transition(&s, 0.0).unwrap();
        let expected = coast.reward.total + 0.9 * (1e3 * coast.next.vel_mps);
        assert_eq!(valued.values[2], Some(expected));
        // Deeper: the leaves two levels down carry it.
        let two = config(1, DepthRule::Fixed { levels: 2 });
        assert_eq!(run(&two, None).action, -1.0);
        assert_eq!(run(&two, Some(&speed)).action, 0.0);
        let blind = run(&two, Some(&NoEstimate));
        assert!(blind.fallback);
        assert_eq!(blind.action, paper.action);
        assert_eq!(blind.stats.pruned, blind.stats.nodes);
    }

    #[test]
    fn unsafe_actions_are_never_expanded_and_never_chosen() {
        let env = up4();
        let oracle = EnvelopeOracle { max_vel_mps: 17.0 };
        let mut pruned = 0;
        for (k, seed) in [(6u32, 1u64), (16, 2), (30, 3)] {
            let s = state_at(&env, k, 16.0);
            let candidates: Vec<f64> = (0..=20).map(|i| f64::from(i) / 10.0 - 1.0).collect();
            let candidates: Vec<f64> = candidates
                .into_iter()
                .filter(|&a| {
                    oracle
                        .judge(&s, Mode::Coasting, &env.transition(&s, a).unwrap())
                        .is_some()
                })
                .collect();
            let out = search(
                &env,
                &SearchConfig::default(),
                &oracle,
                &mut UniformProposer,
                &mut ChaCha8Rng::seed_from_u64(seed),
                &request(&s, Mode::Coasting, &candidates, 0),
            )
            .unwrap();
            let tree = out.tree.unwrap();
            assert!(out.stats.rejected > 0, "step {k}: the envelope should bite");
            for n in &tree.nodes {
                if let Some(p) = n.parent {
                    let parent = &tree.nodes[p as usize];
                    assert!(parent.safe, "a child of a rejected node");
                    assert_eq!(n.depth, parent.depth + 1);
                    assert_eq!(n.candidate, parent.candidate);
                }
                if n.safe {
                    assert!(n.vel_mps < 17.0);
                }
            }
            assert!(tree.nodes[out.candidate].safe);
            assert_eq!(out.action, candidates[out.candidate]);
            assert_treereturn_holds(&tree, out.levels, 0.9);
            pruned += out.stats.pruned;
        }
        assert!(pruned > 0, "the cases should exercise pruning");
    }

    /// Recomputes `eq:treereturn` and the pruning rule from a recorded tree.
    fn assert_treereturn_holds(tree: &TreeRecord, levels: u32, discount: f64) {
        for (i, n) in tree.nodes.iter().enumerate() {
            let kids: Vec<f64> = tree
                .nodes
                .iter()
                .filter(|c| c.parent == Some(i as u32))
                .filter_map(|c| c.r_ex)
                .collect();
            let expected = if !n.safe {
                None
            } else if n.episode_end || n.depth == levels {
                Some(n.reward)
            } else if kids.is_empty() {
                None
            } else {
                Some(n.reward + discount * kids.iter().sum::<f64>() / kids.len() as f64)
            };
            match (n.r_ex, expected) {
                (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "node {i}: {a} vs {b}"),
                (a, b) => assert_eq!(a, b, "node {i}"),
            }
            assert_eq!(n.pruned, n.r_ex.is_none());
        }
    }

    #[test]
    fn the_episode_end_inside_the_tree_is_a_leaf() {
        let env = up4();
        let last = env.n_steps() - 1;
        // One step before the stopping point, crawling: braking stops the train there.
        let mut s = state_at(&env, last - 1, 8.0);
        while s.step < last {
            s = env.transition(&s, -1.0).unwrap().next;
        }
        let out = search(
            &env,
            &SearchConfig::default(),
            &StaticLimitOracle,
            &mut UniformProposer,
            &mut rng(),
            &request(&s, (), &[-1.0, -0.5], 0),
        )
        .unwrap();
        assert_eq!(out.levels, 4);
        assert_eq!(out.stats.proposer_calls, 0);
        let tree = out.tree.unwrap();
        for root in &tree.nodes {
            assert!(root.episode_end);
        }
        // An overrun is overspeed at the stopping point: only safe roots have a value.
        for (m, root) in tree.nodes.iter().enumerate() {
            assert_eq!(out.values[m], root.safe.then_some(root.reward));
        }
    }

    #[test]
    fn a_search_is_determined_by_its_seed() {
        let env = up4();
        let s = state_at(&env, 16, 15.0);
        let candidates = [-0.5, 0.0, 0.5];
        let run = |seed| {
            search(
                &env,
                &SearchConfig::default(),
                &StaticLimitOracle,
                &mut UniformProposer,
                &mut ChaCha8Rng::seed_from_u64(seed),
                &request(&s, (), &candidates, 0),
            )
            .unwrap()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5).tree, run(6).tree);
    }

    #[test]
    fn contract_violations_are_errors() {
        let env = up4();
        let s = state_at(&env, 16, 15.0);
        let c = SearchConfig::default();
        let go = |p: &mut Fixed, a: &[f64]| {
            search(
                &env,
                &c,
                &StaticLimitOracle,
                p,
                &mut rng(),
                &request(&s, (), a, 0),
            )
        };
        assert_eq!(
            go(&mut Fixed(vec![0.0]), &[]),
            Err(SearchError::NoCandidates)
        );
        struct Short;
        impl Proposer for Short {
            fn propose<R: rand_core::Rng + ?Sized>(
                &mut self,
                _: &[EnvState],
                _: usize,
                _: &mut R,
                out: &mut Vec<f64>,
            ) {
                out.push(0.0);
            }
        }
        assert!(matches!(
            search(
                &env,
                &c,
                &StaticLimitOracle,
                &mut Short,
                &mut rng(),
                &request(&s, (), &[0.0], 0)
            ),
            Err(SearchError::ProposerContract {
                nodes: 1,
                width: 3,
                got: 1
            })
        ));
        let strict = EnvelopeOracle { max_vel_mps: 0.5 };
        assert!(matches!(
            search(
                &env,
                &c,
                &strict,
                &mut Fixed(vec![0.0]),
                &mut rng(),
                &request(&s, Mode::Coasting, &[0.0, 0.1], 0)
            ),
            Err(SearchError::NoSafeCandidate(2))
        ));
        // Invalid proposals are unsafe, not errors.
        let out = go(&mut Fixed(vec![f64::NAN, 2.0, 0.0]), &[0.0]).unwrap();
        assert_eq!(out.stats.rejected, 2 + 2 + 2 + 2);
        assert!(out.values[0].is_some());
    }

    #[test]
    fn the_worst_case_grows_full_trees() {
        let w = WorstCase::new();
        assert_eq!(w.candidates.len(), 21);
        assert_eq!(*w.candidates.last().unwrap(), 1.0);
        let out = search(
            &w.env,
            &SearchConfig::default(),
            &StaticLimitOracle,
            &mut UniformProposer,
            &mut rng(),
            &SearchRequest::new(&w.state, (), &w.candidates, w.t),
        )
        .unwrap();
        assert_eq!(out.levels, 4);
        assert_eq!(out.stats.rejected, 0);
        assert_eq!(out.stats.nodes, 21 * (1 + 3 + 9 + 27 + 81));
        assert_eq!(out.stats.proposer_calls, 4);
        assert_eq!(out.stats.proposer_rows, 21 * (1 + 3 + 9 + 27));
    }
}
