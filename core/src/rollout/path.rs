//! The per-start-state selection rule shared by every rollout driver.

use super::config::RolloutMode;
use crate::direction::Direction;
use crate::random::{coin, uniform_inclusive};
use rand_core::RngCore;

/// The validity check of a predicted state (docs/design.md §1.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// The transition is valid and its path may continue.
    Continue,
    /// The transition is valid but ends its path: a forward step whose predicted successor is
    /// terminal. It is emitted with `done = true` and the direction closes; adaptive-split and
    /// adaptive-error keep it over a backward prediction (adaptive-error only within ε).
    Terminal,
    /// The predicted state is not a valid state (e.g. a backward step's predecessor): the
    /// prediction is dropped and the direction closes.
    Invalid,
}

/// One prediction's error and validity, as reported to [`PathState::resolve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// One-step error (adaptive-error only; ignored otherwise). Non-finite counts as > ε.
    pub error: f32,
    /// Validity of the predicted state.
    pub verdict: Verdict,
}

/// What happened to a direction's prediction this step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// No prediction was requested in this direction.
    NotRequested,
    /// Kept: emit the transition (with `done`) and advance the frontier.
    Kept {
        /// Terminal transition.
        done: bool,
    },
    /// Dropped: discard the prediction; the frontier stays.
    Dropped,
}

/// The selection state of one start state. Small and `Copy`, so a shell can keep 100 000 of
/// them in a `Vec`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathState {
    open: [bool; 2],
    remaining: [u32; 2],
    budget: u32,
    acc: [f32; 2],
    competitive: bool,
    epsilon: f32,
    kept: [u32; 2],
    /// adaptive-split: the per-step error growth of each direction, `None` once the split is set
    /// (or for the other modes).
    pending_split: Option<[f32; 2]>,
    /// adaptive-split: the steps given to each direction when the split was set.
    split: [u32; 2],
    /// adaptive-split: a branch that ends early hands its unused steps to the other.
    pooled: bool,
}

impl PathState {
    /// The initial state of one path under `mode`; adaptive-length draws k1 here.
    pub fn new<R: RngCore + ?Sized>(mode: RolloutMode, rng: &mut R) -> Self {
        let mut p = Self {
            open: [false; 2],
            remaining: [0; 2],
            budget: 0,
            acc: [0.0; 2],
            competitive: false,
            epsilon: f32::INFINITY,
            kept: [0; 2],
            pending_split: None,
            split: [0; 2],
            pooled: false,
        };
        match mode {
            RolloutMode::Forward { horizon } => {
                p.remaining = [horizon, 0];
                p.budget = horizon;
            }
            RolloutMode::Bidirectional { forward, backward } => {
                p.remaining = [forward, backward];
                p.budget = forward.saturating_add(backward);
            }
            RolloutMode::AdaptiveLength { horizon } => {
                if horizon > 0 {
                    let (dir, len) = adaptive_length_draw(horizon, rng);
                    p.remaining[dir.index()] = len;
                    p.budget = len;
                }
            }
            RolloutMode::AdaptiveSplit { horizon, growth } => {
                // Both directions predict their first step; the split is set from those
                // predictions' disagreement in `resolve`.
                p.remaining = [horizon, horizon];
                p.budget = horizon;
                p.pending_split = Some(growth);
                p.pooled = true;
            }
            RolloutMode::AdaptiveError { horizon, epsilon } => {
                p.remaining = [horizon, horizon];
                p.budget = horizon;
                p.competitive = true;
                p.epsilon = epsilon;
            }
        }
        p.open = [p.remaining[0] > 0, p.remaining[1] > 0];
        p
    }

    /// Whether this path wants a prediction in `dir` at the current step.
    #[inline]
    pub fn wants(&self, dir: Direction) -> bool {
        let d = dir.index();
        self.open[d] && self.remaining[d] > 0 && self.budget > 0
    }

    /// Whether the path wants nothing more.
    pub fn is_finished(&self) -> bool {
        !self.wants(Direction::Forward) && !self.wants(Direction::Backward)
    }

    /// Kept transitions so far in `dir`.
    pub fn kept(&self, dir: Direction) -> u32 {
        self.kept[dir.index()]
    }

    /// Accumulated error in `dir` (adaptive-error).
    pub fn accumulated_error(&self, dir: Direction) -> f32 {
        self.acc[dir.index()]
    }

    /// The accumulated error of each direction that kept at least one step (adaptive-error's
    /// ε is calibrated on these).
    pub fn kept_errors(&self) -> impl Iterator<Item = f32> + '_ {
        Direction::BOTH
            .into_iter()
            .filter(|&d| self.kept(d) > 0)
            .map(|d| self.accumulated_error(d))
    }

    /// adaptive-split: the steps the split gave `dir` (0 before the split, and for other modes).
    pub fn split(&self, dir: Direction) -> u32 {
        self.split[dir.index()]
    }

    fn close(&mut self, d: usize) {
        self.open[d] = false;
        // NOTE: adaptive-split keeps its budget whole: the steps a branch can no longer take
        // go to the other branch if it is still open.
        if self.pooled && self.remaining[d] > 0 {
            let o = 1 - d;
            if self.open[o] {
                self.remaining[o] += self.remaining[d];
            }
            self.remaining[d] = 0;
        }
    }

    /// adaptive-split: sets the split from this step's predictions. A direction with no
    /// prediction, an invalid one or a non-finite error counts as infinitely uncertain. A
    /// forward prediction that ends the episode gets at least its one step. A direction given
    /// no steps drops its prediction.
    fn set_split<R: RngCore + ?Sized>(
        &mut self,
        growth: [f32; 2],
        outcomes: &[Option<StepOutcome>; 2],
        fates: &mut [Fate; 2],
        rng: &mut R,
    ) {
        let first = [0, 1].map(|d| match outcomes[d] {
            Some(o) if o.verdict != Verdict::Invalid && o.error.is_finite() => o.error,
            _ => f32::INFINITY,
        });
        let mut k = split_budget(self.budget, first, growth, rng);
        // NOTE: a forward step into a terminal state is never traded for a backward one. The
        // backward model never makes a terminal transition, and near a fall the forward
        // members disagree most, so the split would otherwise drop the episode ends MBPO's
        // pool holds and leave the critic to bootstrap past them (docs/rollout.md §1, step 5).
        let terminal = forward_ends(outcomes);
        if terminal && k[0] == 0 && k[1] > 0 {
            k = [1, k[1] - 1];
        }
        self.split = k;
        self.remaining = k;
        for d in 0..2 {
            if k[d] == 0 {
                self.open[d] = false;
                if outcomes[d].is_some() {
                    fates[d] = Fate::Dropped;
                }
            }
        }
    }

    fn keep(&mut self, d: usize, o: StepOutcome, error_counts: bool) -> Fate {
        if error_counts {
            self.acc[d] += o.error;
        }
        self.kept[d] += 1;
        self.remaining[d] -= 1;
        self.budget -= 1;
        let done = o.verdict == Verdict::Terminal;
        if done || self.remaining[d] == 0 {
            self.close(d);
        }
        Fate::Kept { done }
    }

    /// Applies the rule to this step's predictions (`outcomes[d]` is `Some` exactly for the
    /// directions for which [`PathState::wants`] was true). Returns each direction's fate.
    pub fn resolve<R: RngCore + ?Sized>(
        &mut self,
        outcomes: [Option<StepOutcome>; 2],
        rng: &mut R,
    ) -> [Fate; 2] {
        let mut fates = [Fate::NotRequested; 2];
        if let Some(growth) = self.pending_split.take() {
            self.set_split(growth, &outcomes, &mut fates, rng);
        }
        let mut cand = [None::<f32>; 2];
        for d in 0..2 {
            let Some(o) = outcomes[d] else { continue };
            if !self.wants(Direction::BOTH[d]) {
                continue;
            }
            if o.verdict == Verdict::Invalid {
                fates[d] = Fate::Dropped;
                self.close(d);
                continue;
            }
            if !self.competitive {
                fates[d] = self.keep(d, o, false);
                continue;
            }
            let total = self.acc[d] + o.error;
            // A NaN error (or accumulated error) closes the direction as well.
            if total.is_nan() || total > self.epsilon {
                fates[d] = Fate::Dropped;
                self.close(d);
            } else {
                cand[d] = Some(total);
            }
        }
        if self.competitive {
            // NOTE: as in adaptive-split, a forward step into a terminal state within ε is
            // never traded for a backward one (docs/design.md §1.5): it is kept, its direction
            // closes, and the backward prediction of this step is dropped.
            let forward_kept = cand[0].is_some() && forward_ends(&outcomes);
            let winner = match cand {
                _ if forward_kept => Some(0),
                [Some(f), Some(b)] => {
                    if f < b || (f == b && coin(rng)) {
                        Some(0)
                    } else {
                        Some(1)
                    }
                }
                [Some(_), None] => Some(0),
                [None, Some(_)] => Some(1),
                [None, None] => None,
            };
            if let Some(w) = winner {
                if let Some(o) = outcomes[w] {
                    fates[w] = self.keep(w, o, true);
                }
                if cand[1 - w].is_some() {
                    fates[1 - w] = Fate::Dropped;
                }
            }
        }
        if self.budget == 0 {
            self.open = [false; 2];
        }
        fates
    }
}

/// Whether this step's forward prediction ends the episode: the step adaptive-split and
/// adaptive-error never trade for a backward one.
fn forward_ends(outcomes: &[Option<StepOutcome>; 2]) -> bool {
    matches!(outcomes[0], Some(o) if o.verdict == Verdict::Terminal)
}

/// The adaptive-length draw: `k1 ~ U{1..=max(H−1, 1)}`, `k2 = max(H − k1, 1)`; returns the
/// direction and length of the shorter path (forward = k1; ties by a fair coin).
pub fn adaptive_length_draw<R: RngCore + ?Sized>(horizon: u32, rng: &mut R) -> (Direction, u32) {
    let h = horizon.max(1);
    let k1 = uniform_inclusive(rng, 1, (h - 1).max(1) as usize) as u32;
    let k2 = h.saturating_sub(k1).max(1);
    if k1 < k2 {
        (Direction::Forward, k1)
    } else if k2 < k1 {
        (Direction::Backward, k2)
    } else if coin(rng) {
        (Direction::Forward, k1)
    } else {
        (Direction::Backward, k2)
    }
}

/// adaptive-split's rule: hands out `horizon` steps one at a time, each to the direction whose
/// next step has the smaller expected error — `first_error[d]·growth[d]^j` for a direction that
/// has `j` steps so far (ties by a fair coin). This minimises the summed expected error of the
/// kept transitions under `k1 + k2 = horizon` when each direction's error grows geometrically.
/// Returns `[k1, k2]`. At `horizon = 1` it picks the direction of lower first error.
pub fn split_budget<R: RngCore + ?Sized>(
    horizon: u32,
    first_error: [f32; 2],
    growth: [f32; 2],
    rng: &mut R,
) -> [u32; 2] {
    let mut k = [0u32; 2];
    let mut next = first_error.map(|e| if e.is_nan() { f32::INFINITY } else { e });
    for _ in 0..horizon {
        let d = if next[0] < next[1] {
            0
        } else if next[1] < next[0] {
            1
        } else {
            usize::from(!coin(rng))
        };
        k[d] += 1;
        next[d] *= growth[d];
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    const OK: Option<StepOutcome> = Some(StepOutcome {
        error: 0.0,
        verdict: Verdict::Continue,
    });

    #[test]
    fn forward_runs_its_horizon_and_stops_on_terminal() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let mut p = PathState::new(RolloutMode::Forward { horizon: 3 }, &mut rng);
        assert!(p.wants(Direction::Forward) && !p.wants(Direction::Backward));
        assert_eq!(
            p.resolve([OK, None], &mut rng),
            [Fate::Kept { done: false }, Fate::NotRequested]
        );
        let term = Some(StepOutcome {
            error: 0.0,
            verdict: Verdict::Terminal,
        });
        assert_eq!(
            p.resolve([term, None], &mut rng)[0],
            Fate::Kept { done: true }
        );
        assert!(p.is_finished());
        assert_eq!(p.kept(Direction::Forward), 2);
    }

    #[test]
    fn horizon_one_adaptive_length_is_one_step_in_a_random_direction() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let mut fwd = 0;
        for _ in 0..1000 {
            let (d, len) = adaptive_length_draw(1, &mut rng);
            assert_eq!(len, 1);
            fwd += usize::from(d == Direction::Forward);
        }
        assert!((430..570).contains(&fwd), "{fwd}");
    }

    #[test]
    fn zero_horizon_is_finished() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        for mode in [
            RolloutMode::Forward { horizon: 0 },
            RolloutMode::AdaptiveLength { horizon: 0 },
            RolloutMode::AdaptiveError {
                horizon: 0,
                epsilon: 1.0,
            },
            RolloutMode::Bidirectional {
                forward: 0,
                backward: 0,
            },
        ] {
            assert!(PathState::new(mode, &mut rng).is_finished());
        }
    }

    #[test]
    fn split_budget_hands_each_step_to_the_smaller_expected_error() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        // Hand-computed: next errors f 0.1, b 0.13 with growth 1.5 each:
        // f (0.1) → b (0.13) → f (0.15) → b (0.195) → f (0.225): k = [3, 2].
        assert_eq!(split_budget(5, [0.1, 0.13], [1.5, 1.5], &mut rng), [3, 2]);
        // No growth: the lower error takes the whole budget.
        assert_eq!(split_budget(5, [0.1, 0.2], [1.0, 1.0], &mut rng), [5, 0]);
        // A fast-growing forward error: one forward step, then backward
        // (0.1001 · 1.2^3 = 0.173 < 0.3, 0.1001 · 1.2^4 = 0.208 < 0.3).
        assert_eq!(split_budget(5, [0.1, 0.1001], [3.0, 1.2], &mut rng), [1, 4]);
        // H = 1: the direction of lower disagreement.
        assert_eq!(split_budget(1, [0.2, 0.1], [2.0, 2.0], &mut rng), [0, 1]);
        assert_eq!(split_budget(1, [0.1, 0.2], [2.0, 2.0], &mut rng), [1, 0]);
        // NaN or infinite: the other direction.
        assert_eq!(
            split_budget(4, [f32::NAN, 0.5], [2.0, 2.0], &mut rng),
            [0, 4]
        );
        assert_eq!(
            split_budget(3, [0.5, f32::INFINITY], [2.0, 2.0], &mut rng),
            [3, 0]
        );
        assert_eq!(split_budget(0, [0.1, 0.1], [1.0, 1.0], &mut rng), [0, 0]);
        // Equal errors and growth: the budget halves (the first step's tie by a coin).
        for _ in 0..20 {
            let k = split_budget(6, [0.1, 0.1], [2.0, 2.0], &mut rng);
            assert_eq!(k, [3, 3]);
        }
    }

    #[test]
    fn adaptive_split_keeps_the_whole_budget_and_hands_over_unused_steps() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mode = RolloutMode::AdaptiveSplit {
            horizon: 5,
            growth: [1.5, 1.5],
        };
        let ok = |e: f32| {
            Some(StepOutcome {
                error: e,
                verdict: Verdict::Continue,
            })
        };
        let mut p = PathState::new(mode, &mut rng);
        assert!(p.wants(Direction::Forward) && p.wants(Direction::Backward));
        // First step: split [3, 2], both predictions kept.
        let f = p.resolve([ok(0.1), ok(0.13)], &mut rng);
        assert_eq!(f, [Fate::Kept { done: false }; 2]);
        assert_eq!(
            (p.split(Direction::Forward), p.split(Direction::Backward)),
            (3, 2)
        );
        // Second: the forward successor is terminal: its one unused step goes backward.
        let term = Some(StepOutcome {
            error: 0.0,
            verdict: Verdict::Terminal,
        });
        assert_eq!(
            p.resolve([term, OK], &mut rng),
            [Fate::Kept { done: true }, Fate::Kept { done: false }]
        );
        assert!(!p.wants(Direction::Forward) && p.wants(Direction::Backward));
        assert_eq!(
            p.resolve([None, OK], &mut rng)[1],
            Fate::Kept { done: false }
        );
        assert!(p.is_finished());
        assert_eq!(p.kept(Direction::Forward) + p.kept(Direction::Backward), 5);

        // A split that gives one direction nothing drops that direction's first prediction.
        let mut q = PathState::new(mode, &mut rng);
        let f = q.resolve([ok(0.1), ok(10.0)], &mut rng);
        assert_eq!(f, [Fate::Kept { done: false }, Fate::Dropped]);
        assert_eq!(q.split(Direction::Forward), 5);
        // An invalid first predecessor counts as infinitely uncertain.
        let mut r = PathState::new(mode, &mut rng);
        let invalid = Some(StepOutcome {
            error: 0.0,
            verdict: Verdict::Invalid,
        });
        assert_eq!(
            r.resolve([ok(1.0), invalid], &mut rng),
            [Fate::Kept { done: false }, Fate::Dropped]
        );
        assert_eq!(r.split(Direction::Forward), 5);
    }

    #[test]
    fn adaptive_split_never_drops_a_terminal_forward_step() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        let outcome = |error: f32, verdict| Some(StepOutcome { error, verdict });
        // The forward members disagree far more, which alone would send every step backward.
        let (term, back) = (
            outcome(50.0, Verdict::Terminal),
            outcome(0.1, Verdict::Continue),
        );
        // H = 1: the terminal forward step is the one kept.
        let one = RolloutMode::AdaptiveSplit {
            horizon: 1,
            growth: [1.5, 1.5],
        };
        let mut p = PathState::new(one, &mut rng);
        assert_eq!(
            p.resolve([term, back], &mut rng),
            [Fate::Kept { done: true }, Fate::Dropped]
        );
        assert!(p.is_finished());
        assert_eq!(
            (p.split(Direction::Forward), p.split(Direction::Backward)),
            (1, 0)
        );
        // H = 4: one forward step, which ends the branch; the backward branch keeps the rest.
        let four = RolloutMode::AdaptiveSplit {
            horizon: 4,
            growth: [1.5, 1.5],
        };
        let mut q = PathState::new(four, &mut rng);
        assert_eq!(
            q.resolve([term, back], &mut rng),
            [Fate::Kept { done: true }, Fate::Kept { done: false }]
        );
        assert_eq!(
            (q.split(Direction::Forward), q.split(Direction::Backward)),
            (1, 3)
        );
        for _ in 0..2 {
            assert_eq!(
                q.resolve([None, back], &mut rng)[1],
                Fate::Kept { done: false }
            );
        }
        assert!(q.is_finished());
        assert_eq!(q.kept(Direction::Forward) + q.kept(Direction::Backward), 4);
        // The same errors without the terminal verdict: every step goes backward.
        let mut r = PathState::new(one, &mut rng);
        assert_eq!(
            r.resolve([outcome(50.0, Verdict::Continue), back], &mut rng),
            [Fate::Dropped, Fate::Kept { done: false }]
        );
    }

    #[test]
    fn adaptive_error_never_drops_a_terminal_forward_step_within_epsilon() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let outcome = |error: f32, verdict| Some(StepOutcome { error, verdict });
        let mode = RolloutMode::AdaptiveError {
            horizon: 3,
            epsilon: 10.0,
        };
        let back = outcome(0.1, Verdict::Continue);
        // Backward's accumulated error is lower, which alone would keep its step; the forward
        // prediction ends the episode, so it is the one kept, and backward goes on alone.
        let mut p = PathState::new(mode, &mut rng);
        assert_eq!(
            p.resolve([outcome(5.0, Verdict::Terminal), back], &mut rng),
            [Fate::Kept { done: true }, Fate::Dropped]
        );
        assert!(!p.wants(Direction::Forward));
        assert!(p.wants(Direction::Backward));
        assert_eq!(
            p.resolve([None, back], &mut rng)[1],
            Fate::Kept { done: false }
        );
        assert_eq!(
            p.resolve([None, back], &mut rng)[1],
            Fate::Kept { done: false }
        );
        assert!(p.is_finished());
        // Beyond ε the terminal step closes its direction unkept, as any other would.
        let mut q = PathState::new(mode, &mut rng);
        assert_eq!(
            q.resolve([outcome(11.0, Verdict::Terminal), back], &mut rng),
            [Fate::Dropped, Fate::Kept { done: false }]
        );
        assert!(!q.wants(Direction::Forward));
        // Without the terminal verdict the lower error wins.
        let mut r = PathState::new(mode, &mut rng);
        assert_eq!(
            r.resolve([outcome(5.0, Verdict::Continue), back], &mut rng),
            [Fate::Dropped, Fate::Kept { done: false }]
        );
    }
}
