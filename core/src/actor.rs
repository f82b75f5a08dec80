//! SAC's tanh-Gaussian actor: trunk MLP → linear head `[mean, log_std]` (2·A outputs);
//! `log_std` clamped to [[`LOG_STD_MIN`], [`LOG_STD_MAX`]]; deterministic action `tanh(mean)`,
//! sampled action `tanh(mean + σ·ε)`. Actions live in the normalised space [−1, 1];
//! [`TanhGaussianActor::to_env_units_into`] applies the blob's `env = offset + scale·a`.

use crate::gaussian::{LOG_STD_MAX, LOG_STD_MIN, clamp_log_std, tanh_gaussian_sample_into};
use crate::network::{InferenceError, Network};
use crate::random::fill_standard_normal;
use crate::weights::decode::f32_at;
use crate::weights::{NetworkKind, WeightError};
use rand_core::RngCore;

/// The actor with at most `L` layers of width ≤ `W` (the action dim A ≤ W/2).
#[derive(Clone, Debug)]
pub struct TanhGaussianActor<'a, const L: usize, const W: usize> {
    net: Network<'a, L, W>,
    eps: [f32; W],
}

impl<'a, const L: usize, const W: usize> TanhGaussianActor<'a, L, W> {
    /// Parses a [`NetworkKind::TanhGaussianActor`] blob.
    pub fn from_blob(bytes: &'a [u8]) -> Result<Self, WeightError> {
        Ok(Self {
            net: Network::from_blob(bytes, NetworkKind::TanhGaussianActor)?,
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

    /// The pre-squash mean and the clamped log-std for observation `obs`.
    pub fn mean_log_std_into(
        &mut self,
        obs: &[f32],
        mean: &mut [f32],
        log_std: &mut [f32],
    ) -> Result<(), InferenceError> {
        let a = self.action_dim();
        if mean.len() != a || log_std.len() != a {
            return Err(InferenceError::DimensionMismatch);
        }
        self.net.load_input(&[obs])?;
        let head = self.net.run_member(0);
        mean.copy_from_slice(&head[..a]);
        for (l, &h) in log_std.iter_mut().zip(&head[a..2 * a]) {
            *l = clamp_log_std(h);
        }
        Ok(())
    }

    /// Deterministic (evaluation) action `tanh(mean)` in [−1, 1].
    pub fn act_deterministic_into(
        &mut self,
        obs: &[f32],
        action: &mut [f32],
    ) -> Result<(), InferenceError> {
        let a = self.action_dim();
        if action.len() != a {
            return Err(InferenceError::DimensionMismatch);
        }
        self.net.load_input(&[obs])?;
        let head = self.net.run_member(0);
        for (o, &m) in action.iter_mut().zip(&head[..a]) {
            *o = libm::tanhf(m);
        }
        Ok(())
    }

    /// Sampled action `tanh(mean + σ·ε)` in [−1, 1] with ε from Box–Muller on `rng`; returns
    /// the action's log-probability (with the tanh squash correction).
    pub fn act_sample_into<R: RngCore + ?Sized>(
        &mut self,
        obs: &[f32],
        rng: &mut R,
        action: &mut [f32],
    ) -> Result<f32, InferenceError> {
        let a = self.action_dim();
        if action.len() != a {
            return Err(InferenceError::DimensionMismatch);
        }
        self.net.load_input(&[obs])?;
        fill_standard_normal(rng, &mut self.eps[..a]);
        let head = self.net.run_member(0);
        let (mean, raw_ls) = head[..2 * a].split_at(a);
        let mut log_std = [0.0f32; W];
        for (l, &h) in log_std.iter_mut().zip(raw_ls) {
            *l = clamp_log_std(h);
        }
        Ok(tanh_gaussian_sample_into(
            mean,
            &log_std[..a],
            &self.eps[..a],
            action,
        ))
    }

    /// `env[i] = offset[i] + scale[i]·action[i]`.
    pub fn to_env_units_into(&self, action: &[f32], env: &mut [f32]) -> Result<(), InferenceError> {
        let a = self.action_dim();
        if action.len() != a || env.len() != a {
            return Err(InferenceError::DimensionMismatch);
        }
        let affine = self
            .net
            .view
            .f32_bytes(self.net.view.layout().extra_off, 2 * a);
        for (i, (e, &x)) in env.iter_mut().zip(action).enumerate() {
            *e = f32_at(affine, a + i) + f32_at(affine, i) * x;
        }
        Ok(())
    }

    /// The log-std clamp range.
    pub const LOG_STD_RANGE: (f32, f32) = (LOG_STD_MIN, LOG_STD_MAX);
}
