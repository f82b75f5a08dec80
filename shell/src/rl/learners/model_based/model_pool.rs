//! `D_model`, the imagined pool the model-based learner owns: the transitions of its rollouts,
//! how many of them came from backward steps (FIFO like the pool itself), and what the last
//! rounds kept (the adaptive modes' window).

use std::collections::VecDeque;

use crate::checkpoint::{CheckpointError, Persist, StateReader, StateWriter};
use crate::rl::config::ModelBasedConfig;
use crate::rl::replay::{Pool, ReplayError, Transition, TransitionDims};

/// The imagined pool and its direction bookkeeping.
pub(super) struct ModelPool {
    pool: Pool,
    directions: PoolDirections,
    kept: KeptWindow,
}

impl ModelPool {
    /// Room for `capacity` transitions of `dims`, allocated here, once.
    pub(super) fn new(dims: TransitionDims, capacity: usize) -> Self {
        Self {
            pool: Pool::new(dims, capacity),
            directions: PoolDirections::default(),
            kept: KeptWindow::default(),
        }
    }

    pub(super) fn pool(&self) -> &Pool {
        &self.pool
    }

    /// Bytes of the pool's storage.
    pub(super) fn bytes(&self) -> usize {
        Pool::bytes_for(self.pool.dims(), self.pool.capacity())
    }

    /// Lets sampling see only the newest `window` transitions ([`Pool::set_window`]).
    pub(super) fn set_window(&mut self, window: usize) {
        self.pool.set_window(window);
    }

    /// The adaptive modes' window after a round that kept `kept` transitions: what the last
    /// [`ModelBasedConfig::retained_rounds`] rounds kept.
    pub(super) fn window_after_round(&mut self, kept: u64, cfg: &ModelBasedConfig) -> usize {
        self.kept.push(kept, cfg)
    }

    /// Stores one imagined transition.
    pub(super) fn push(&mut self, t: Transition<'_>) -> Result<(), ReplayError> {
        self.pool.push(t)
    }

    /// Records that a round stored `forward` then `backward` transitions (interleaved in the
    /// pool; the FIFO bookkeeping only needs the counts), the window being `window`.
    pub(super) fn record_round(&mut self, forward: usize, backward: usize, window: usize) {
        self.directions.push(forward, false, window);
        self.directions.push(backward, true, window);
    }

    /// The fraction of the pool's transitions that came from backward steps.
    pub(super) fn backward_fraction(&self) -> f64 {
        self.directions.backward_fraction()
    }
}

/// The pool's records, the direction runs as `[count, backward]` pairs, then what the retained
/// rounds kept.
impl Persist for ModelPool {
    fn save_state(&self, w: &mut StateWriter) {
        self.pool.save_state(w);
        let runs: Vec<u64> = self
            .directions
            .runs
            .iter()
            .flat_map(|&(n, b)| [n as u64, u64::from(b)])
            .collect();
        w.u64s("direction_runs", &runs);
        let kept: Vec<u64> = self.kept.rounds.iter().copied().collect();
        w.u64s("kept_per_round", &kept);
    }

    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), CheckpointError> {
        self.pool.load_state(r)?;
        let runs = r.u64s("direction_runs")?;
        let mut dirs = PoolDirections::default();
        for pair in runs.chunks_exact(2) {
            let n = pair[0] as usize;
            dirs.runs.push_back((n, pair[1] != 0));
            dirs.total += n;
            if pair[1] != 0 {
                dirs.backward += n;
            }
        }
        self.directions = dirs;
        self.kept.rounds = r.u64s("kept_per_round")?.into_iter().collect();
        Ok(())
    }
}

/// The forward and bidirectional modes' window after a round that stored `stored` transitions
/// into a pool whose window held `held_before` before it, when MBPO sizes the pool for `nominal`
/// this round (refs §1.3). MBPO's resize copies what the old pool held into the new one, so the
/// pool holds at most what it held plus what the round stored, and never a transition the
/// smaller pool had already dropped (the ring, sized for the longest horizon, still stores those).
pub(super) fn window_after_resize(nominal: usize, held_before: usize, stored: usize) -> usize {
    nominal.min(held_before.saturating_add(stored))
}

/// The transitions kept by the last rounds that `D_model` retains: the adaptive modes' window.
#[derive(Default)]
struct KeptWindow {
    rounds: VecDeque<u64>,
}

impl KeptWindow {
    /// Records this round's kept transitions; returns the window: what the last
    /// [`ModelBasedConfig::retained_rounds`] rounds kept.
    fn push(&mut self, kept: u64, cfg: &ModelBasedConfig) -> usize {
        let keep = usize::try_from(cfg.retained_rounds().max(1)).unwrap_or(usize::MAX);
        self.rounds.push_back(kept);
        while self.rounds.len() > keep {
            self.rounds.pop_front();
        }
        usize::try_from(self.rounds.iter().sum::<u64>()).unwrap_or(usize::MAX)
    }
}

/// FIFO bookkeeping of how many transitions in `D_model` came from backward steps.
#[derive(Default)]
struct PoolDirections {
    runs: VecDeque<(usize, bool)>,
    total: usize,
    backward: usize,
}

impl PoolDirections {
    fn push(&mut self, count: usize, backward: bool, capacity: usize) {
        if count == 0 {
            return;
        }
        self.runs.push_back((count, backward));
        self.total += count;
        if backward {
            self.backward += count;
        }
        while self.total > capacity {
            let excess = self.total - capacity;
            let front = self.runs.front_mut().expect("total > 0 means a run");
            let take = excess.min(front.0);
            front.0 -= take;
            self.total -= take;
            if front.1 {
                self.backward -= take;
            }
            if front.0 == 0 {
                self.runs.pop_front();
            }
        }
    }

    fn backward_fraction(&self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.backward as f64 / self.total as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_adaptive_window_is_what_the_retained_rounds_kept() {
        // Hopper: 1 retained epoch of 1000 steps, a round every 250 steps → 4 rounds.
        let cfg = ModelBasedConfig::default();
        let mut w = KeptWindow::default();
        assert_eq!(w.push(490_000, &cfg), 490_000);
        assert_eq!(w.push(500_000, &cfg), 990_000);
        assert_eq!(w.push(480_000, &cfg), 1_470_000);
        assert_eq!(w.push(495_000, &cfg), 1_965_000);
        // The fifth round pushes the first out.
        assert_eq!(w.push(100_000, &cfg), 1_575_000);
        // MBPO's fixed window at H = 5 would hold 4 × 100 000 × 5 = 2 000 000 whatever was kept.
        assert_eq!(cfg.pool_window(5, 5).unwrap(), 2_000_000);
        let longer = ModelBasedConfig {
            retain_epochs: 2,
            ..cfg
        };
        let mut w = KeptWindow::default();
        for _ in 0..8 {
            w.push(10, &longer);
        }
        assert_eq!(w.push(10, &longer), 80);
    }

    /// The ring and its window hold what MBPO's reallocated pool holds, round after round,
    /// while the nominal size grows and shrinks: MBPO's pool as a FIFO of the newest transitions
    /// whose resize keeps what fits (dembpo keeps age order where MBPO's copy goes in storage
    /// order, docs/design.md §1.1).
    #[test]
    fn the_window_follows_mbpo_s_reallocated_pool() {
        use rand::{Rng, SeedableRng};
        let dims = TransitionDims { obs: 1, act: 1 };
        let largest = 40;
        let mut ours = ModelPool::new(dims, largest);
        let mut mbpo: VecDeque<u32> = VecDeque::new();
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
        let mut next_id = 0u32;
        for round in 0..400 {
            // the horizon mostly grows; now and then it falls back
            let nominal = 4 * rng.random_range(1..=largest / 4);
            let stored = rng.random_range(0..=nominal);
            // MBPO: reallocate (keep the newest that fit), then the round's rollouts
            while mbpo.len() > nominal {
                mbpo.pop_front();
            }
            let ids: Vec<u32> = (0..stored as u32).map(|k| next_id + k).collect();
            for &id in &ids {
                mbpo.push_back(id);
                if mbpo.len() > nominal {
                    mbpo.pop_front();
                }
            }
            // dembpo: the rollouts into the ring, then the window
            let held_before = ours.pool().window_len();
            for &id in &ids {
                let x = [0.0f32];
                ours.push(Transition {
                    obs: &x,
                    action: &x,
                    reward: id as f32,
                    next_obs: &x,
                    terminated: false,
                })
                .unwrap();
            }
            next_id += stored as u32;
            let window = window_after_resize(nominal, held_before, stored);
            ours.set_window(window);
            assert_eq!(ours.pool().window_len(), mbpo.len(), "round {round}");
            // every visible transition, by drawing far more often than there are
            let mut seen = std::collections::BTreeSet::new();
            for _ in 0..if mbpo.is_empty() { 0 } else { 60 * largest } {
                let i = ours.pool().sample_index(&mut rng);
                seen.insert(ours.pool().get(i).reward as u32);
            }
            let want: std::collections::BTreeSet<u32> = mbpo.iter().copied().collect();
            assert_eq!(
                seen, want,
                "round {round}: nominal {nominal}, stored {stored}"
            );
        }
    }

    #[test]
    fn pool_directions_evict_oldest_first() {
        let mut p = PoolDirections::default();
        p.push(6, false, 10);
        p.push(4, true, 10);
        assert_eq!(p.backward_fraction(), 0.4);
        p.push(5, true, 10); // evicts 5 forward
        assert_eq!((p.total, p.backward), (10, 9));
        p.push(10, false, 10);
        assert_eq!(p.backward_fraction(), 0.0);
    }
}
