//! The reverse policy π⁻¹(a | s') (docs/design.md §1.4): trunk MLP (2×256 ReLU by default) → linear
//! head of 2·A outputs; mean = tanh(raw mean) and log-variance soft-bounded between the blob's
//! `min_logvar` and `max_logvar` (exported as −10 and 1, [`crate::gaussian::REVERSE_LOGVAR_MIN`]
//! / [`crate::gaussian::REVERSE_LOGVAR_MAX`]). Samples are clipped to the normalised action
//! bounds [−1, 1].

use crate::gaussian::soft_bound_logvar;
use crate::network::{InferenceError, Network};
use crate::random::fill_truncated_standard_normal;
use crate::weights::decode::f32_at;
use crate::weights::{NetworkKind, WeightError};
use rand_core::RngCore;

/// The reverse policy's sampling σ: BMPO's `backward_policy_var` = 0.01 (every config of
/// `TJU-DRL-LAB/AI-Optimizer/modelbased-rl/BMPO`), σ = 0.1.
pub const REVERSE_SAMPLE_STD: f32 = 0.1;

/// The reverse policy's noise is a standard normal truncated to ±2 (BMPO: `truncnorm(-2, 2)`).
pub const REVERSE_TRUNCATION: f32 = 2.0;

/// `action ← clip(action + REVERSE_SAMPLE_STD·z, −1, 1)` for means `action` and truncated
/// standard normals `z` (one per element): the reverse policy's sampling rule, shared by the
/// shell's batched rollouts and [`ReversePolicy::sample_into`].
pub fn reverse_sample_into(action: &mut [f32], z: &[f32]) {
    for (x, &e) in action.iter_mut().zip(z) {
        *x = (*x + REVERSE_SAMPLE_STD * e).clamp(-1.0, 1.0);
    }
}

/// The reverse policy with at most `L` layers of width ≤ `W`.
#[derive(Clone, Debug)]
pub struct ReversePolicy<'a, const L: usize, const W: usize> {
    net: Network<'a, L, W>,
    eps: [f32; W],
}

impl<'a, const L: usize, const W: usize> ReversePolicy<'a, L, W> {
    /// Parses a [`NetworkKind::ReversePolicy`] blob.
    pub fn from_blob(bytes: &'a [u8]) -> Result<Self, WeightError> {
        Ok(Self {
            net: Network::from_blob(bytes, NetworkKind::ReversePolicy)?,
            eps: [0.0; W],
        })
    }

    /// S.
    pub fn state_dim(&self) -> usize {
        usize::from(self.net.view.header().state_dim)
    }

    /// A.
    pub fn action_dim(&self) -> usize {
        usize::from(self.net.view.header().action_dim)
    }

    /// Mean (tanh-bounded) and bounded log-variance of π⁻¹(· | next_state).
    pub fn gaussian_into(
        &mut self,
        next_state: &[f32],
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<(), InferenceError> {
        let a = self.action_dim();
        if mean.len() != a || logvar.len() != a {
            return Err(InferenceError::DimensionMismatch);
        }
        self.net.load_input(&[next_state])?;
        let bounds_off = self.net.view.layout().bounds_in_member;
        let bounds = self.net.member_f32_bytes(0, bounds_off, 2 * a);
        let head = self.net.run_member(0);
        for i in 0..a {
            mean[i] = libm::tanhf(head[i]);
            logvar[i] = soft_bound_logvar(head[a + i], f32_at(bounds, i), f32_at(bounds, a + i));
        }
        Ok(())
    }

    /// A sample as BMPO draws it (`_get_before_action` with `backward_policy_var` 0.01):
    /// `clip(mean + REVERSE_SAMPLE_STD·ε, −1, 1)`, ε a standard normal truncated to
    /// ±[`REVERSE_TRUNCATION`]. The learned variance is trained but not used for sampling.
    pub fn sample_into<R: RngCore + ?Sized>(
        &mut self,
        next_state: &[f32],
        rng: &mut R,
        action: &mut [f32],
    ) -> Result<(), InferenceError> {
        let a = self.action_dim();
        let mut logvar = [0.0f32; W];
        self.gaussian_into(
            next_state,
            action,
            logvar
                .get_mut(..a)
                .ok_or(InferenceError::DimensionMismatch)?,
        )?;
        fill_truncated_standard_normal(rng, &mut self.eps[..a], REVERSE_TRUNCATION);
        reverse_sample_into(action, &self.eps[..a]);
        Ok(())
    }
}
