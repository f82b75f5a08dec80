//! Rollout modes and the driver's error type.

use core::fmt;

/// The rollout modes of docs/design.md §1.5 and docs/rollout.md.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RolloutMode {
    /// MBPO: one forward path of length `horizon`.
    Forward {
        /// H.
        horizon: u32,
    },
    /// BMPO: a forward path of length `forward` and a backward path of length `backward`, both
    /// kept.
    Bidirectional {
        /// H_f.
        forward: u32,
        /// H_b.
        backward: u32,
    },
    /// DEMBPO's approximation: per start state draw `k1 ~ U{1..=max(H−1, 1)}`,
    /// `k2 = max(H − k1, 1)`; keep only the shorter path, of length `min(k1, k2)`, forward if
    /// `k1 < k2` (k1 is the forward length), backward if `k2 < k1`, a fair coin on ties.
    AdaptiveLength {
        /// H.
        horizon: u32,
    },
    /// DEMBPO's budget split (docs/rollout.md): per start state one budget of `horizon` steps,
    /// split into a forward branch of `k1` and a backward branch of `k2 = horizon − k1`, both
    /// kept. The split is set after the first prediction in each direction, by
    /// [`super::path::split_budget`]: each of the `horizon` steps goes, one at a time, to the
    /// direction whose next step has the smaller expected error `e_d(s)·growth_d^j` (`e_d(s)` the
    /// elites' disagreement on that first prediction, `j` the steps the direction already has).
    /// A branch that ends early (terminal successor, invalid predecessor) hands its unused
    /// steps to the other branch while that one is still open.
    AdaptiveSplit {
        /// H = k1 + k2.
        horizon: u32,
        /// Per-step growth of each model's open-loop error `[forward, backward]`, ≥ 1.
        growth: [f32; 2],
    },
    /// DEMBPO's direct estimate: grow both directions one step at a time up to `horizon` kept
    /// steps in total; each step the open direction whose accumulated error including that step
    /// is smaller keeps its step (a fair coin on ties), the other prediction is dropped; a
    /// direction closes when its accumulated error would exceed `epsilon` or its validity check
    /// fails.
    AdaptiveError {
        /// H (total kept steps over both directions).
        horizon: u32,
        /// ε (same units as the model's one-step error: mean pairwise W2, standardised).
        epsilon: f32,
    },
}

impl RolloutMode {
    /// Whether the mode needs the one-step error of each prediction.
    pub fn needs_error(self) -> bool {
        matches!(self, Self::AdaptiveError { .. })
    }

    /// Whether the mode needs the one-step error of the predictions of model step `round`
    /// (0-based): every step for adaptive-error, the first for adaptive-split (its split).
    pub fn needs_error_in_round(self, round: u32) -> bool {
        match self {
            Self::AdaptiveError { .. } => true,
            Self::AdaptiveSplit { .. } => round == 0,
            _ => false,
        }
    }

    /// Whether the mode can step in the forward direction.
    pub fn uses_forward(self) -> bool {
        match self {
            Self::Bidirectional { forward, .. } => forward > 0,
            Self::Forward { horizon }
            | Self::AdaptiveLength { horizon }
            | Self::AdaptiveSplit { horizon, .. }
            | Self::AdaptiveError { horizon, .. } => horizon > 0,
        }
    }

    /// Whether the mode can step in the backward direction.
    pub fn uses_backward(self) -> bool {
        match self {
            Self::Forward { .. } => false,
            Self::Bidirectional { backward, .. } => backward > 0,
            Self::AdaptiveLength { horizon }
            | Self::AdaptiveSplit { horizon, .. }
            | Self::AdaptiveError { horizon, .. } => horizon > 0,
        }
    }

    /// Most transitions one start state can produce (for sizing pools).
    pub fn max_transitions(self) -> u32 {
        match self {
            Self::Forward { horizon }
            | Self::AdaptiveLength { horizon }
            | Self::AdaptiveSplit { horizon, .. }
            | Self::AdaptiveError { horizon, .. } => horizon,
            Self::Bidirectional { forward, backward } => forward.saturating_add(backward),
        }
    }
}

/// Why a rollout could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum RolloutError<E> {
    /// The model failed.
    Model(E),
    /// A buffer or start-state slice has the wrong length.
    BufferSize,
    /// The model reported a wrong number of outputs or dims.
    ModelShape,
    /// ε is NaN or negative.
    InvalidEpsilon,
    /// An adaptive-split growth rate is NaN, infinite or below 1.
    InvalidGrowth,
}

impl<E: fmt::Display> fmt::Display for RolloutError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Model(e) => write!(f, "model step failed: {e}"),
            Self::BufferSize => f.write_str("rollout buffer or start states have the wrong length"),
            Self::ModelShape => f.write_str("model dimensions do not match the rollout buffers"),
            Self::InvalidEpsilon => f.write_str("epsilon must be a non-negative number"),
            Self::InvalidGrowth => f.write_str("error growth rates must be finite and at least 1"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> core::error::Error for RolloutError<E> {}
