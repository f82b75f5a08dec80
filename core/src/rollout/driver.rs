//! The batched rollout driver: one call to [`BatchModel::step_batch`] per direction per model
//! step, over all paths that want a step in that direction.

use super::config::{RolloutError, RolloutMode};
use super::path::{Fate, PathState, StepOutcome, Verdict};
use crate::direction::Direction;
use rand_core::RngCore;

/// Outputs of one batched model step; row `k` belongs to the `k`-th input row.
#[derive(Debug)]
pub struct StepOut<'b> {
    /// `n × A`: the action of each transition (policy action forward, reverse-policy action
    /// backward).
    pub actions: &'b mut [f32],
    /// `n × S`: the predicted other end (successor forward, predecessor backward).
    pub states: &'b mut [f32],
    /// `n`: predicted rewards.
    pub rewards: &'b mut [f32],
    /// `n`: one-step errors (mean pairwise W2 between the elites' Gaussians of the other end's
    /// state, the reward left out); only written when `with_error` is true.
    pub errors: &'b mut [f32],
}

/// A model the driver can step: action selection plus one sampled dynamics step, for a whole
/// block of states at once. The shell implements it with its batched GEMM engine (one forward
/// pass over all rows); [`super::CoreRolloutModel`] with the core's fixed-size networks.
pub trait BatchModel {
    /// The model's error type.
    type Error;
    /// S.
    fn state_dim(&self) -> usize;
    /// A.
    fn action_dim(&self) -> usize;
    /// For each row of `states` (`n × S`, row-major, `n ≥ 1`): choose an action, predict the
    /// other end of the transition in `dir` with a random elite, and (if `with_error`) the
    /// one-step error. `rng` is the rollout's seeded RNG (an implementation may use its own
    /// seeded streams instead, e.g. per thread).
    fn step_batch(
        &mut self,
        dir: Direction,
        states: &[f32],
        with_error: bool,
        rng: &mut dyn RngCore,
        out: StepOut<'_>,
    ) -> Result<(), Self::Error>;
}

/// The validity predicate: forward steps return [`Verdict::Terminal`] when the environment's
/// termination function fires on the predicted successor; backward steps return
/// [`Verdict::Invalid`] when the predicted predecessor is not a valid state.
pub trait Validity {
    /// Checks `predicted` (the generated state) given the known state and the action.
    fn check(
        &mut self,
        dir: Direction,
        known: &[f32],
        action: &[f32],
        predicted: &[f32],
    ) -> Verdict;
}

impl<F: FnMut(Direction, &[f32], &[f32], &[f32]) -> Verdict> Validity for F {
    fn check(
        &mut self,
        dir: Direction,
        known: &[f32],
        action: &[f32],
        predicted: &[f32],
    ) -> Verdict {
        self(dir, known, action, predicted)
    }
}

/// Every prediction is valid.
#[derive(Clone, Copy, Debug, Default)]
pub struct AlwaysValid;

impl Validity for AlwaysValid {
    fn check(&mut self, _: Direction, _: &[f32], _: &[f32], _: &[f32]) -> Verdict {
        Verdict::Continue
    }
}

/// One kept transition as an ordinary `(s, a, r, s')` tuple (backward transitions too).
#[derive(Clone, Copy, Debug)]
pub struct Transition<'t> {
    /// Index of the start state.
    pub path: usize,
    /// Which direction produced it.
    pub direction: Direction,
    /// 0-based index along its direction (0 = adjacent to the start state).
    pub step: u32,
    /// s.
    pub state: &'t [f32],
    /// a.
    pub action: &'t [f32],
    /// r.
    pub reward: f32,
    /// s'.
    pub next_state: &'t [f32],
    /// Terminal (forward only).
    pub done: bool,
}

/// Receives kept transitions (the shell pushes them into `D_model`).
pub trait TransitionSink {
    /// One kept transition.
    fn push(&mut self, t: &Transition<'_>);
}

impl<F: FnMut(&Transition<'_>)> TransitionSink for F {
    fn push(&mut self, t: &Transition<'_>) {
        self(t)
    }
}

/// Counters of one [`run`] call, for metrics such as `rollout/backward_fraction`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RolloutStats {
    /// Kept transitions per direction (forward, backward).
    pub kept: [u64; 2],
    /// Predictions made per direction.
    pub predicted: [u64; 2],
    /// Predictions dropped per direction (invalid, over ε, or lost the adaptive-error duel).
    pub dropped: [u64; 2],
    /// Kept terminal transitions (forward).
    pub terminal: u64,
    /// Model steps (rounds of at most one batched call per direction).
    pub rounds: u32,
}

/// Caller-provided storage for [`run`] over `n` paths with state dim S and action dim A.
#[derive(Debug)]
pub struct RolloutBuffers<'b> {
    n: usize,
    s: usize,
    a: usize,
    paths: &'b mut [PathState],
    rows: [&'b mut [u32]; 2],
    frontier: [&'b mut [f32]; 2],
    query: [&'b mut [f32]; 2],
    states: [&'b mut [f32]; 2],
    actions: [&'b mut [f32]; 2],
    rewards: [&'b mut [f32]; 2],
    errors: [&'b mut [f32]; 2],
}

impl<'b> RolloutBuffers<'b> {
    /// f32s needed for `n` paths: `2·(3·n·S + n·A + 2·n)`.
    pub const fn f32_len(n: usize, s: usize, a: usize) -> usize {
        2 * (3 * n * s + n * a + 2 * n)
    }

    /// u32s needed for `n` paths: `2·n`.
    pub const fn index_len(n: usize) -> usize {
        2 * n
    }

    /// Splits the storage; `paths.len()` = n, `floats.len()` ≥ [`Self::f32_len`],
    /// `index.len()` ≥ [`Self::index_len`].
    pub fn new<E>(
        s: usize,
        a: usize,
        paths: &'b mut [PathState],
        floats: &'b mut [f32],
        index: &'b mut [u32],
    ) -> Result<Self, RolloutError<E>> {
        let n = paths.len();
        if floats.len() < Self::f32_len(n, s, a)
            || index.len() < Self::index_len(n)
            || u32::try_from(n).is_err()
        {
            return Err(RolloutError::BufferSize);
        }
        let (r0, rest) = index.split_at_mut(n);
        let (r1, _) = rest.split_at_mut(n);
        let take = |len: usize, buf: &mut &'b mut [f32]| -> &'b mut [f32] {
            let (head, tail) = core::mem::take(buf).split_at_mut(len);
            *buf = tail;
            head
        };
        let mut f = floats;
        let frontier = [take(n * s, &mut f), take(n * s, &mut f)];
        let query = [take(n * s, &mut f), take(n * s, &mut f)];
        let states = [take(n * s, &mut f), take(n * s, &mut f)];
        let actions = [take(n * a, &mut f), take(n * a, &mut f)];
        let rewards = [take(n, &mut f), take(n, &mut f)];
        let errors = [take(n, &mut f), take(n, &mut f)];
        Ok(Self {
            n,
            s,
            a,
            paths,
            rows: [r0, r1],
            frontier,
            query,
            states,
            actions,
            rewards,
            errors,
        })
    }

    /// The path states after a run (e.g. to read kept counts per start state).
    pub fn paths(&self) -> &[PathState] {
        self.paths
    }
}

/// Runs `mode` from `n` start states. `start_forward` / `start_backward` are `n × S`
/// (row-major); a direction the mode never steps in may be given as an empty slice. For the
/// adaptive modes, pass the same start states twice (one start state grows both ways); for
/// `bidirectional`, BMPO's value-weighted start states go in `start_backward`.
///
/// Kept transitions go to `sink` in the order: round by round, forward before backward within
/// a path, paths in index order.
#[allow(clippy::too_many_arguments)]
pub fn run<M: BatchModel, V: Validity, K: TransitionSink>(
    mode: RolloutMode,
    model: &mut M,
    validity: &mut V,
    sink: &mut K,
    rng: &mut dyn RngCore,
    start_forward: &[f32],
    start_backward: &[f32],
    buffers: &mut RolloutBuffers<'_>,
) -> Result<RolloutStats, RolloutError<M::Error>> {
    let (n, s, a) = (buffers.n, buffers.s, buffers.a);
    if model.state_dim() != s || model.action_dim() != a {
        return Err(RolloutError::ModelShape);
    }
    if let RolloutMode::AdaptiveError { epsilon, .. } = mode
        && (epsilon.is_nan() || epsilon < 0.0)
    {
        return Err(RolloutError::InvalidEpsilon);
    }
    if let RolloutMode::AdaptiveSplit { growth, .. } = mode
        && growth.iter().any(|g| !g.is_finite() || *g < 1.0)
    {
        return Err(RolloutError::InvalidGrowth);
    }
    let uses = [mode.uses_forward(), mode.uses_backward()];
    for (d, start) in [start_forward, start_backward].into_iter().enumerate() {
        if start.len() == n * s {
            buffers.frontier[d].copy_from_slice(start);
        } else if !start.is_empty() || uses[d] {
            return Err(RolloutError::BufferSize);
        }
    }
    for p in buffers.paths.iter_mut() {
        *p = PathState::new(mode, rng);
    }
    let mut stats = RolloutStats::default();
    loop {
        // Gather the open paths of each direction into contiguous blocks.
        let mut count = [0usize; 2];
        for d in Direction::BOTH {
            let di = d.index();
            let mut k = 0;
            for (i, p) in buffers.paths.iter().enumerate() {
                if p.wants(d) {
                    buffers.rows[di][k] = i as u32;
                    buffers.query[di][k * s..(k + 1) * s]
                        .copy_from_slice(&buffers.frontier[di][i * s..(i + 1) * s]);
                    k += 1;
                }
            }
            count[di] = k;
        }
        if count == [0, 0] {
            break;
        }
        let with_error = mode.needs_error_in_round(stats.rounds);
        stats.rounds += 1;
        for d in Direction::BOTH {
            let (di, k) = (d.index(), count[d.index()]);
            if k == 0 {
                continue;
            }
            stats.predicted[di] += k as u64;
            let out = StepOut {
                actions: &mut buffers.actions[di][..k * a],
                states: &mut buffers.states[di][..k * s],
                rewards: &mut buffers.rewards[di][..k],
                errors: &mut buffers.errors[di][..k],
            };
            model
                .step_batch(d, &buffers.query[di][..k * s], with_error, rng, out)
                .map_err(RolloutError::Model)?;
        }
        // Apply the rule path by path (rows are in path order in both blocks).
        let mut cursor = [0usize; 2];
        for i in 0..n {
            let mut outcomes = [None; 2];
            for d in Direction::BOTH {
                let di = d.index();
                let c = cursor[di];
                if c < count[di] && buffers.rows[di][c] as usize == i {
                    let verdict = validity.check(
                        d,
                        &buffers.frontier[di][i * s..(i + 1) * s],
                        &buffers.actions[di][c * a..(c + 1) * a],
                        &buffers.states[di][c * s..(c + 1) * s],
                    );
                    let error = if with_error {
                        buffers.errors[di][c]
                    } else {
                        0.0
                    };
                    outcomes[di] = Some((c, StepOutcome { error, verdict }));
                    cursor[di] += 1;
                }
            }
            if outcomes == [None, None] {
                continue;
            }
            let step_index = [
                buffers.paths[i].kept(Direction::Forward),
                buffers.paths[i].kept(Direction::Backward),
            ];
            let fates =
                buffers.paths[i].resolve([outcomes[0].map(|o| o.1), outcomes[1].map(|o| o.1)], rng);
            for d in Direction::BOTH {
                let di = d.index();
                let Some((c, _)) = outcomes[di] else { continue };
                match fates[di] {
                    Fate::Kept { done } => {
                        stats.kept[di] += 1;
                        stats.terminal += u64::from(done);
                        let known = &buffers.frontier[di][i * s..(i + 1) * s];
                        let pred = &buffers.states[di][c * s..(c + 1) * s];
                        let (state, next_state) = match d {
                            Direction::Forward => (known, pred),
                            Direction::Backward => (pred, known),
                        };
                        sink.push(&Transition {
                            path: i,
                            direction: d,
                            step: step_index[di],
                            state,
                            action: &buffers.actions[di][c * a..(c + 1) * a],
                            reward: buffers.rewards[di][c],
                            next_state,
                            done,
                        });
                        buffers.frontier[di][i * s..(i + 1) * s]
                            .copy_from_slice(&buffers.states[di][c * s..(c + 1) * s]);
                    }
                    Fate::Dropped | Fate::NotRequested => stats.dropped[di] += 1,
                }
            }
        }
    }
    Ok(stats)
}
