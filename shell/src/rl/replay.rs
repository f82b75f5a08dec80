//! Replay storage: FIFO pools of `(s, a, r, s', terminated)` transitions in f32, and batches
//! mixing a real pool (`D_env`, the loop's) with an imagined one (`D_model`, the model-based
//! learner's; docs/design.md §1.1) at a given real ratio.
//!
//! Actions are stored normalised to [−1, 1] (the learning stack's action space). `terminated` is
//! stored as a 0/1 float mask: 1 only when the MDP ended; a time-limit truncation is stored as 0
//! so the critic bootstraps through it (SB3's `handle_timeout_termination`).
//!
//! Sampling is uniform with replacement, as SB3's `ReplayBuffer.sample` and MBPO's
//! `SimpleReplayPool.random_batch` do. Every draw goes through the core's `uniform_index`, so a
//! seeded generator gives the same batches on every machine.

use std::ops::Range;

use dembpo_core::random::uniform_index;
use rand::RngCore;
use thiserror::Error;

/// What can go wrong when storing or sampling.
#[derive(Debug, Error, PartialEq)]
#[non_exhaustive]
pub enum ReplayError {
    #[error("{what} has {got} values, the pool stores {expected}")]
    Shape {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("cannot sample from an empty pool")]
    Empty,
    #[error("batch of {batch} exceeds its buffers' capacity of {capacity}")]
    BatchTooLarge { batch: usize, capacity: usize },
    #[error("real ratio {0} is outside [0, 1]")]
    RealRatio(f64),
}

/// Dimensions of the stored transitions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TransitionDims {
    pub obs: usize,
    pub act: usize,
}

/// One transition, borrowed. `next_obs` is the true successor, also at the end of an episode.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub reward: f32,
    pub next_obs: &'a [f32],
    /// The MDP ended here (not a time-limit truncation).
    pub terminated: bool,
}

/// A fixed-capacity FIFO ring of transitions, structure of arrays, allocated once.
#[derive(Clone, Debug)]
pub struct Pool {
    dims: TransitionDims,
    capacity: usize,
    len: usize,
    /// Where the next transition goes.
    head: usize,
    /// Sampling reads the newest `window` transitions only (the capacity unless
    /// [`Pool::set_window`] lowered it).
    window: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
}

impl Pool {
    /// A pool for up to `capacity` transitions; its memory is allocated here, once.
    pub fn new(dims: TransitionDims, capacity: usize) -> Self {
        Self {
            dims,
            capacity,
            len: 0,
            head: 0,
            window: capacity,
            obs: vec![0.0; capacity * dims.obs],
            action: vec![0.0; capacity * dims.act],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * dims.obs],
            terminated: vec![0.0; capacity],
        }
    }

    /// Bytes a pool of `capacity` transitions of `dims` occupies (docs/design.md §1.1: a run prints its
    /// pool size and refuses to start when it would not fit).
    pub fn bytes_for(dims: TransitionDims, capacity: usize) -> usize {
        capacity * (2 * dims.obs + dims.act + 2) * std::mem::size_of::<f32>()
    }

    pub fn dims(&self) -> TransitionDims {
        self.dims
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Lets sampling see only the newest `window` transitions (at most the capacity). MBPO
    /// sizes its model pool for the current rollout horizon and keeps the newest samples when it
    /// resizes; this is the same without reallocating: the memory stays sized for the longest
    /// horizon, older transitions beyond the window are never drawn and are overwritten in turn.
    ///
    /// ⚠ A window that grows must grow by no more than the transitions pushed since it was last
    /// set (as MBPO's pool does: `window_after_resize`): a checkpoint keeps only the window's
    /// transitions, so one resumed from it would draw empty slots where this pool still has old
    /// transitions.
    pub fn set_window(&mut self, window: usize) {
        self.window = window.min(self.capacity);
    }

    /// Transitions sampling can draw: `min(len, window)`.
    pub fn window_len(&self) -> usize {
        self.len.min(self.window)
    }

    /// A uniform draw over the window, as a storage slot for [`Pool::get`]. When the window holds
    /// the whole pool the draw is the slot itself (so an unwindowed pool samples exactly as it
    /// always did); otherwise it counts back from the newest transition.
    pub fn sample_index<R: RngCore + ?Sized>(&self, rng: &mut R) -> usize {
        let k = uniform_index(rng, self.window_len());
        if self.window >= self.len {
            k
        } else {
            (self.head + self.capacity - self.window + k) % self.capacity
        }
    }

    /// Empties the pool (keeps its memory).
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    fn check(&self, what: &'static str, expected: usize, got: usize) -> Result<(), ReplayError> {
        if expected == got {
            Ok(())
        } else {
            Err(ReplayError::Shape {
                what,
                expected,
                got,
            })
        }
    }

    /// Appends a transition, overwriting the oldest when full. A zero-capacity pool drops it.
    pub fn push(&mut self, t: Transition<'_>) -> Result<(), ReplayError> {
        let TransitionDims { obs: o, act: a } = self.dims;
        self.check("observation", o, t.obs.len())?;
        self.check("action", a, t.action.len())?;
        self.check("next observation", o, t.next_obs.len())?;
        if self.capacity == 0 {
            return Ok(());
        }
        let i = self.head;
        self.obs[i * o..(i + 1) * o].copy_from_slice(t.obs);
        self.action[i * a..(i + 1) * a].copy_from_slice(t.action);
        self.reward[i] = t.reward;
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(t.next_obs);
        self.terminated[i] = if t.terminated { 1.0 } else { 0.0 };
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        Ok(())
    }

    /// Appends `rows` transitions given as row-major blocks (imagined rollouts arrive batched).
    pub fn push_many(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: &[f32],
        next_obs: &[f32],
        terminated: &[bool],
    ) -> Result<(), ReplayError> {
        let rows = reward.len();
        let TransitionDims { obs: o, act: a } = self.dims;
        self.check("observations", rows * o, obs.len())?;
        self.check("actions", rows * a, action.len())?;
        self.check("next observations", rows * o, next_obs.len())?;
        self.check("terminated flags", rows, terminated.len())?;
        for r in 0..rows {
            self.push(Transition {
                obs: &obs[r * o..(r + 1) * o],
                action: &action[r * a..(r + 1) * a],
                reward: reward[r],
                next_obs: &next_obs[r * o..(r + 1) * o],
                terminated: terminated[r],
            })?;
        }
        Ok(())
    }

    /// Transition `i` in storage order (`0..len`; the ring's slots, not insertion order).
    pub fn get(&self, i: usize) -> Transition<'_> {
        assert!(i < self.len, "transition {i} of {}", self.len);
        let TransitionDims { obs: o, act: a } = self.dims;
        Transition {
            obs: &self.obs[i * o..(i + 1) * o],
            action: &self.action[i * a..(i + 1) * a],
            reward: self.reward[i],
            next_obs: &self.next_obs[i * o..(i + 1) * o],
            terminated: self.terminated[i] != 0.0,
        }
    }

    /// The stored observations `[len][obs]` in storage order (for fitting normalisers and
    /// dynamics models on all of `D_env`); likewise the other fields.
    pub fn observations(&self) -> &[f32] {
        &self.obs[..self.len * self.dims.obs]
    }
    pub fn actions(&self) -> &[f32] {
        &self.action[..self.len * self.dims.act]
    }
    pub fn rewards(&self) -> &[f32] {
        &self.reward[..self.len]
    }
    pub fn next_observations(&self) -> &[f32] {
        &self.next_obs[..self.len * self.dims.obs]
    }
    /// 1 where the MDP ended, 0 elsewhere.
    pub fn terminated(&self) -> &[f32] {
        &self.terminated[..self.len]
    }

    /// A batch of `rows` uniformly drawn transitions (with replacement), as model-free SAC
    /// samples `D_env`.
    pub fn sample_batch_into<R: RngCore + ?Sized>(
        &self,
        rng: &mut R,
        rows: usize,
        batch: &mut Batch,
    ) -> Result<(), ReplayError> {
        self.sample_into(rng, rows, 0, batch)?;
        batch.set_len(rows);
        Ok(())
    }

    /// Copies `rows` uniformly drawn transitions (with replacement) into rows
    /// `start..start + rows` of `batch`.
    pub fn sample_into<R: RngCore + ?Sized>(
        &self,
        rng: &mut R,
        rows: usize,
        start: usize,
        batch: &mut Batch,
    ) -> Result<(), ReplayError> {
        if rows == 0 {
            return Ok(());
        }
        if self.len == 0 {
            return Err(ReplayError::Empty);
        }
        if start + rows > batch.capacity {
            return Err(ReplayError::BatchTooLarge {
                batch: start + rows,
                capacity: batch.capacity,
            });
        }
        let TransitionDims { obs: o, act: a } = self.dims;
        self.check("batch observation width", o, batch.dims.obs)?;
        self.check("batch action width", a, batch.dims.act)?;
        for r in start..start + rows {
            let i = self.sample_index(rng);
            batch.obs[r * o..(r + 1) * o].copy_from_slice(&self.obs[i * o..(i + 1) * o]);
            batch.action[r * a..(r + 1) * a].copy_from_slice(&self.action[i * a..(i + 1) * a]);
            batch.reward[r] = self.reward[i];
            batch.next_obs[r * o..(r + 1) * o].copy_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            batch.terminated[r] = self.terminated[i];
        }
        Ok(())
    }
}

/// A sampled batch, row-major, with buffers sized once for `capacity` rows.
#[derive(Clone, Debug)]
pub struct Batch {
    dims: TransitionDims,
    capacity: usize,
    len: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// 1 where the MDP ended (no bootstrap), 0 elsewhere, truncations included.
    pub terminated: Vec<f32>,
}

impl Batch {
    pub fn new(dims: TransitionDims, capacity: usize) -> Self {
        Self {
            dims,
            capacity,
            len: capacity,
            obs: vec![0.0; capacity * dims.obs],
            action: vec![0.0; capacity * dims.act],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * dims.obs],
            terminated: vec![0.0; capacity],
        }
    }
    pub fn dims(&self) -> TransitionDims {
        self.dims
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    /// Rows in use (the last sample's size).
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn set_len(&mut self, len: usize) {
        assert!(len <= self.capacity, "batch of {len} > {}", self.capacity);
        self.len = len;
    }
    pub fn observations(&self) -> &[f32] {
        &self.obs[..self.len * self.dims.obs]
    }
    pub fn actions(&self) -> &[f32] {
        &self.action[..self.len * self.dims.act]
    }
    pub fn rewards(&self) -> &[f32] {
        &self.reward[..self.len]
    }
    pub fn next_observations(&self) -> &[f32] {
        &self.next_obs[..self.len * self.dims.obs]
    }
    pub fn terminated(&self) -> &[f32] {
        &self.terminated[..self.len]
    }
}

/// Real rows of a batch of `batch` at `real_ratio` beside the imagined pool `model`:
/// `⌊batch · real_ratio⌋`, as MBPO's `env_batch_size = int(batch_size * real_ratio)`
/// (mbpo/algorithms/mbpo.py, `_train_policy`); all rows are real while `model` is empty.
pub fn real_rows(model: &Pool, batch: usize, real_ratio: f64) -> usize {
    if model.is_empty() {
        batch
    } else {
        ((batch as f64 * real_ratio) as usize).min(batch)
    }
}

/// Fills `out` with `rows` transitions: [`real_rows`] from `real` (`D_env`) first, the rest
/// from `model` (`D_model`).
pub fn sample_mixed_into<R: RngCore + ?Sized>(
    real: &Pool,
    model: &Pool,
    rng: &mut R,
    rows: usize,
    real_ratio: f64,
    out: &mut Batch,
) -> Result<(), ReplayError> {
    if !(0.0..=1.0).contains(&real_ratio) {
        return Err(ReplayError::RealRatio(real_ratio));
    }
    if rows > out.capacity {
        return Err(ReplayError::BatchTooLarge {
            batch: rows,
            capacity: out.capacity,
        });
    }
    let n_real = real_rows(model, rows, real_ratio);
    real.sample_into(rng, n_real, 0, out)?;
    model.sample_into(rng, rows - n_real, n_real, out)?;
    out.set_len(rows);
    Ok(())
}

impl Pool {
    /// The slots sampling can still reach when the window is smaller than the filled part: the
    /// newest `window_len()` transitions, as at most two runs of slots (the second when they
    /// wrap past the end of the ring). `None` when every stored transition is in the window.
    fn live_runs(&self) -> Option<(usize, [Range<usize>; 2])> {
        let w = self.window_len();
        if w >= self.len {
            return None;
        }
        let from = (self.head + self.capacity - w) % self.capacity;
        let first_end = (from + w).min(self.capacity);
        Some((from, [from..first_end, 0..w - (first_end - from)]))
    }

    /// The five fields of slots `run` as records named `<field><suffix>`.
    fn save_rows(&self, w: &mut crate::checkpoint::StateWriter, suffix: &str, run: Range<usize>) {
        let (o, a) = (self.dims.obs, self.dims.act);
        w.f32s(
            &format!("obs{suffix}"),
            &self.obs[run.start * o..run.end * o],
        );
        w.f32s(
            &format!("action{suffix}"),
            &self.action[run.start * a..run.end * a],
        );
        w.f32s(&format!("reward{suffix}"), &self.reward[run.clone()]);
        w.f32s(
            &format!("next_obs{suffix}"),
            &self.next_obs[run.start * o..run.end * o],
        );
        w.f32s(&format!("terminated{suffix}"), &self.terminated[run]);
    }

    /// The counterpart of [`Pool::save_rows`].
    fn load_rows(
        &mut self,
        r: &mut crate::checkpoint::StateReader<'_>,
        suffix: &str,
        run: Range<usize>,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        let (o, a) = (self.dims.obs, self.dims.act);
        r.f32s_into(
            &format!("obs{suffix}"),
            &mut self.obs[run.start * o..run.end * o],
        )?;
        r.f32s_into(
            &format!("action{suffix}"),
            &mut self.action[run.start * a..run.end * a],
        )?;
        r.f32s_into(&format!("reward{suffix}"), &mut self.reward[run.clone()])?;
        r.f32s_into(
            &format!("next_obs{suffix}"),
            &mut self.next_obs[run.start * o..run.end * o],
        )?;
        r.f32s_into(&format!("terminated{suffix}"), &mut self.terminated[run])
    }
}

/// The filled part of the ring and its write position. When the window is smaller than the
/// filled part, only the transitions in it are written (with the slot they start at): the rest
/// can never be drawn again, since a window only grows by transitions stored after it was set
/// (MBPO's reallocation, `window_after_resize`; the adaptive modes' retained rounds), and
/// sampling maps a draw to a slot the same way whatever the other slots hold. On Hopper at
/// horizon 1 that is 400 000 of the ring's 6 million transitions.
impl crate::checkpoint::Persist for Pool {
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        let n = self.len;
        w.usize("capacity", self.capacity);
        w.usize("len", n);
        w.usize("head", self.head);
        w.usize("window", self.window);
        let Some((from, runs)) = self.live_runs() else {
            self.save_rows(w, "", 0..n);
            return;
        };
        w.usize("live_from", from);
        for (k, run) in runs.into_iter().enumerate() {
            self.save_rows(w, &format!("_{k}"), run);
        }
    }
    fn load_state(
        &mut self,
        r: &mut crate::checkpoint::StateReader<'_>,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        use crate::checkpoint::CheckpointError;
        let capacity = r.usize("capacity")?;
        let (len, head) = (r.usize("len")?, r.usize("head")?);
        let window = r.usize("window")?;
        if window > capacity {
            return Err(CheckpointError::Invalid {
                name: "window".into(),
                reason: format!("{window} exceeds the capacity {capacity}"),
            });
        }
        if len > capacity || head >= capacity.max(1) || (len < capacity && head != len) {
            return Err(CheckpointError::Invalid {
                name: "len/head".into(),
                reason: format!(
                    "{len} transitions with the next at {head} in a ring of {capacity}"
                ),
            });
        }
        // A smaller saved ring is a run whose budget was raised (`rl::budget`): its capacity was
        // its budget, so it never wrapped and its slots are in storage order, as this larger
        // ring's are at the same step. Anything else must be the same ring.
        let grows = capacity < self.capacity && head == len % capacity.max(1);
        if capacity != self.capacity && !grows {
            return Err(CheckpointError::Length {
                name: "capacity".into(),
                expected: self.capacity,
                got: capacity,
            });
        }
        self.window = if window == capacity {
            self.capacity
        } else {
            window
        };
        self.len = len;
        self.head = if grows { len } else { head };
        if !r.next_is("live_from") {
            // every stored transition (also what checkpoints before the live-only layout hold)
            return self.load_rows(r, "", 0..len);
        }
        let from = r.usize("live_from")?;
        let Some((expected, runs)) = self.live_runs() else {
            return Err(CheckpointError::Invalid {
                name: "live_from".into(),
                reason: format!("a window of {window} holds all {len} transitions"),
            });
        };
        if from != expected {
            return Err(CheckpointError::Invalid {
                name: "live_from".into(),
                reason: format!("the window starts at slot {expected}, not {from}"),
            });
        }
        for (k, run) in runs.into_iter().enumerate() {
            self.load_rows(r, &format!("_{k}"), run)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    const DIMS: TransitionDims = TransitionDims { obs: 2, act: 1 };

    fn push(pool: &mut Pool, k: f32, terminated: bool) {
        pool.push(Transition {
            obs: &[k, -k],
            action: &[k / 10.0],
            reward: k,
            next_obs: &[k + 1.0, -k - 1.0],
            terminated,
        })
        .unwrap();
    }

    #[test]
    fn a_window_samples_only_the_newest_transitions() {
        let dims = TransitionDims { obs: 2, act: 1 };
        let mut pool = Pool::new(dims, 10);
        for k in 0..14 {
            push(&mut pool, k as f32, false);
        }
        // full ring of 4..=13, next slot 4; a window of 3 sees 11, 12, 13 only
        pool.set_window(3);
        assert_eq!(pool.window_len(), 3);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..300 {
            let t = pool.get(pool.sample_index(&mut rng));
            seen.insert(t.reward as i32);
        }
        assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![11, 12, 13]);
        // a window as large as the pool draws exactly as an unwindowed pool
        pool.set_window(100);
        let (mut a, mut b) = (
            Xoshiro256PlusPlus::seed_from_u64(9),
            Xoshiro256PlusPlus::seed_from_u64(9),
        );
        for _ in 0..50 {
            assert_eq!(pool.sample_index(&mut a), uniform_index(&mut b, 10));
        }
    }

    #[test]
    fn the_ring_keeps_the_newest_transitions() {
        let mut pool = Pool::new(DIMS, 3);
        for k in 0..5 {
            push(&mut pool, k as f32, k == 4);
        }
        assert_eq!(pool.len(), 3);
        let mut rewards = pool.rewards().to_vec();
        rewards.sort_by(f32::total_cmp);
        assert_eq!(rewards, vec![2.0, 3.0, 4.0]);
        // slot 1 holds transition 4, the terminal one
        let t = pool.get(1);
        assert_eq!(
            (t.obs, t.next_obs, t.terminated),
            (&[4.0, -4.0][..], &[5.0, -5.0][..], true)
        );
        assert!(!pool.get(0).terminated);
        assert_eq!(Pool::bytes_for(DIMS, 10), 10 * 7 * 4);
    }

    #[test]
    fn shapes_are_checked_and_zero_capacity_drops() {
        let mut pool = Pool::new(DIMS, 0);
        push(&mut pool, 1.0, false);
        assert!(pool.is_empty());
        let err = pool
            .push(Transition {
                obs: &[0.0],
                action: &[0.0],
                reward: 0.0,
                next_obs: &[0.0, 0.0],
                terminated: false,
            })
            .unwrap_err();
        assert!(matches!(
            err,
            ReplayError::Shape {
                what: "observation",
                ..
            }
        ));
        let mut batch = Batch::new(DIMS, 4);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        assert_eq!(
            pool.sample_into(&mut rng, 1, 0, &mut batch),
            Err(ReplayError::Empty)
        );
    }

    #[test]
    fn mixed_batches_take_the_real_share_first() {
        let (mut real, mut model) = (Pool::new(DIMS, 100), Pool::new(DIMS, 100));
        for k in 0..50 {
            push(&mut real, k as f32, false);
        }
        let mut batch = Batch::new(DIMS, 256);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        // no imagined data yet: every row is real
        sample_mixed_into(&real, &model, &mut rng, 256, 0.05, &mut batch).unwrap();
        assert!(batch.rewards().iter().all(|r| (0.0..50.0).contains(r)));
        for k in 0..20 {
            push(&mut model, 1000.0 + k as f32, true);
        }
        sample_mixed_into(&real, &model, &mut rng, 256, 0.05, &mut batch).unwrap();
        // ⌊256 · 0.05⌋ = 12 real rows, as MBPO
        assert_eq!(real_rows(&model, 256, 0.05), 12);
        let real_count = batch.rewards().iter().filter(|r| **r < 1000.0).count();
        assert_eq!(real_count, 12);
        assert!(batch.rewards()[..12].iter().all(|r| *r < 1000.0));
        assert!(batch.terminated()[12..].iter().all(|d| *d == 1.0));
        // each sampled row is a consistent transition
        for r in 0..256 {
            let o = &batch.observations()[2 * r..2 * r + 2];
            assert_eq!(o[0], -o[1]);
            assert_eq!(batch.rewards()[r], o[0]);
            assert_eq!(batch.next_observations()[2 * r], o[0] + 1.0);
        }
        assert_eq!(
            sample_mixed_into(&real, &model, &mut rng, 8, 1.5, &mut batch),
            Err(ReplayError::RealRatio(1.5))
        );
    }

    #[test]
    fn sampling_is_uniform_and_seeded() {
        let mut pool = Pool::new(DIMS, 10);
        for k in 0..10 {
            push(&mut pool, k as f32, false);
        }
        let mut batch = Batch::new(DIMS, 10_000);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        pool.sample_into(&mut rng, 10_000, 0, &mut batch).unwrap();
        let mut counts = [0usize; 10];
        for r in batch.rewards() {
            counts[*r as usize] += 1;
        }
        assert!(counts.iter().all(|c| (850..1150).contains(c)), "{counts:?}");
        let mut again = Batch::new(DIMS, 10_000);
        pool.sample_into(
            &mut Xoshiro256PlusPlus::seed_from_u64(9),
            10_000,
            0,
            &mut again,
        )
        .unwrap();
        assert_eq!(batch.reward, again.reward);
    }

    /// A pool whose window is smaller than its filled part writes only the window, and the
    /// restored pool draws the same transitions as the original, draw for draw, before and after
    /// more pushes and windows that grow by what was pushed (wrapping or not); a checkpoint of
    /// the full layout, as earlier versions wrote it, still loads.
    #[test]
    fn a_checkpoint_keeps_the_window_only_and_samples_the_same() {
        use crate::checkpoint::{Persist, StateReader, StateWriter};
        let dims = TransitionDims { obs: 2, act: 1 };
        let saved = |p: &Pool| {
            let mut w = StateWriter::new();
            p.save_state(&mut w);
            w.into_payload()
        };
        let restored = |bytes: &[u8]| {
            let mut q = Pool::new(dims, 10);
            let mut r = StateReader::new(bytes);
            q.load_state(&mut r).unwrap();
            r.finish().unwrap();
            q
        };
        let same_draws = |p: &Pool, q: &Pool, seed: u64| {
            let (mut a, mut b) = (
                Xoshiro256PlusPlus::seed_from_u64(seed),
                Xoshiro256PlusPlus::seed_from_u64(seed),
            );
            for _ in 0..200 {
                let (x, y) = (p.get(p.sample_index(&mut a)), q.get(q.sample_index(&mut b)));
                assert_eq!((x.obs, x.action, x.reward), (y.obs, y.action, y.reward));
                assert_eq!((x.next_obs, x.terminated), (y.next_obs, y.terminated));
            }
        };
        // pushes of 17 (wrapped: the window's 4 run over slots 3..=6) and 23 (slots 9, 0, 1, 2)
        for pushed in [17, 23] {
            let mut pool = Pool::new(dims, 10);
            for k in 0..pushed {
                push(&mut pool, k as f32, k % 5 == 0);
            }
            pool.set_window(4);
            let live = saved(&pool);
            pool.set_window(10);
            let full = saved(&pool);
            pool.set_window(4);
            assert!(live.len() < full.len(), "{} vs {}", live.len(), full.len());
            let mut back = restored(&live);
            assert_eq!((back.len(), back.window_len()), (10, 4));
            same_draws(&pool, &back, 1);
            // the full layout (what a window covering the pool, or an earlier version, writes)
            let mut old = restored(&full);
            old.set_window(4);
            same_draws(&pool, &old, 2);
            // three more transitions, and the window grows by them
            for k in 100..103 {
                push(&mut pool, k as f32, false);
                push(&mut back, k as f32, false);
            }
            pool.set_window(7);
            back.set_window(7);
            same_draws(&pool, &back, 3);
            assert_eq!(saved(&pool), saved(&back), "the two pools checkpoint alike");
        }
        // at scale the window is what the checkpoint holds: 100 of 1 000 transitions
        let mut big = Pool::new(dims, 1000);
        for k in 0..1500 {
            push(&mut big, k as f32, false);
        }
        let whole = saved(&big).len();
        big.set_window(100);
        let part = saved(&big).len();
        assert!(part * 8 < whole, "{part} vs {whole} bytes");
        // a live-only checkpoint whose start slot does not match its window is refused
        let mut pool = Pool::new(dims, 10);
        for k in 0..17 {
            push(&mut pool, k as f32, false);
        }
        pool.set_window(4);
        let mut w = StateWriter::new();
        w.usize("capacity", 10);
        w.usize("len", 10);
        w.usize("head", 7);
        w.usize("window", 4);
        w.usize("live_from", 2);
        let bytes = w.into_payload();
        let mut q = Pool::new(dims, 10);
        let e = q.load_state(&mut StateReader::new(&bytes)).unwrap_err();
        assert!(e.to_string().contains("starts at slot 3, not 2"), "{e}");
    }

    /// A run whose budget is raised resumes its `D_env`, sized for the old budget, into a ring
    /// sized for the new one: filled to the brim or not, it then holds and draws what a ring of
    /// the larger size would after the same pushes. A ring that wrapped cannot grow.
    #[test]
    fn a_checkpoint_of_an_unwrapped_ring_loads_into_a_larger_one() {
        use crate::checkpoint::{Persist, StateReader, StateWriter};
        let dims = TransitionDims { obs: 2, act: 1 };
        let fill = |p: &mut Pool, ks: std::ops::Range<u32>| {
            for k in ks {
                let obs = [k as f32, 0.5];
                let next = [k as f32 + 1.0, 0.5];
                p.push(Transition {
                    obs: &obs,
                    action: &[0.1],
                    reward: k as f32,
                    next_obs: &next,
                    terminated: k % 7 == 0,
                })
                .unwrap();
            }
        };
        for (small, pushed) in [(6, 6), (6, 4)] {
            let mut old = Pool::new(dims, small);
            fill(&mut old, 0..pushed);
            let mut w = StateWriter::new();
            old.save_state(&mut w);
            let bytes = w.into_payload();
            let mut grown = Pool::new(dims, 10);
            let mut r = StateReader::new(&bytes);
            grown.load_state(&mut r).unwrap();
            r.finish().unwrap();
            let mut direct = Pool::new(dims, 10);
            fill(&mut direct, 0..pushed);
            fill(&mut grown, pushed..pushed + 3);
            fill(&mut direct, pushed..pushed + 3);
            assert_eq!(
                (grown.len(), grown.window_len()),
                (pushed as usize + 3, pushed as usize + 3)
            );
            assert_eq!(grown.rewards(), direct.rewards());
            assert_eq!(grown.observations(), direct.observations());
            let (mut a, mut b) = (
                Xoshiro256PlusPlus::seed_from_u64(4),
                Xoshiro256PlusPlus::seed_from_u64(4),
            );
            for _ in 0..100 {
                assert_eq!(grown.sample_index(&mut a), direct.sample_index(&mut b));
            }
        }
        let mut wrapped = Pool::new(dims, 6);
        fill(&mut wrapped, 0..8);
        let mut w = StateWriter::new();
        wrapped.save_state(&mut w);
        let bytes = w.into_payload();
        let e = Pool::new(dims, 10)
            .load_state(&mut StateReader::new(&bytes))
            .unwrap_err();
        assert!(e.to_string().contains("capacity"), "{e}");
    }
}
