//! [`BatchModel`] over the core's own networks: the forward ensemble with the tanh-Gaussian
//! actor (sampled actions), the backward ensemble with the reverse policy. Rows are evaluated
//! one at a time with the fixed-size engines (no allocation).
//!
//! Actions are passed to the ensembles in the actor's normalised space [−1, 1] (the reverse
//! policy emits the same space), i.e. the dynamics blobs must have been trained on normalised
//! actions, as all dembpo presets are.

use super::driver::{BatchModel, StepOut};
use crate::actor::TanhGaussianActor;
use crate::direction::Direction;
use crate::ensemble::{EliteChoice, Ensemble};
use crate::network::InferenceError;
use crate::reverse::ReversePolicy;
use rand_core::RngCore;

/// Borrowed core networks for rollouts; either direction may be absent (then stepping in it is
/// an error). `L`, `W`, `E` are the ensembles' capacities, `LP`, `WP` the policies'.
#[derive(Debug)]
pub struct CoreRolloutModel<
    'r,
    'a,
    const L: usize,
    const W: usize,
    const E: usize,
    const LP: usize,
    const WP: usize,
> {
    /// Forward ensemble and the actor.
    pub forward: Option<(
        &'r mut Ensemble<'a, L, W, E>,
        &'r mut TanhGaussianActor<'a, LP, WP>,
    )>,
    /// Backward ensemble and the reverse policy.
    pub backward: Option<(
        &'r mut Ensemble<'a, L, W, E>,
        &'r mut ReversePolicy<'a, LP, WP>,
    )>,
}

impl<const L: usize, const W: usize, const E: usize, const LP: usize, const WP: usize>
    CoreRolloutModel<'_, '_, L, W, E, LP, WP>
{
    fn dims(&self) -> (usize, usize) {
        match (&self.forward, &self.backward) {
            (Some((e, _)), _) | (None, Some((e, _))) => (e.state_dim(), e.action_dim()),
            (None, None) => (0, 0),
        }
    }
}

impl<const L: usize, const W: usize, const E: usize, const LP: usize, const WP: usize> BatchModel
    for CoreRolloutModel<'_, '_, L, W, E, LP, WP>
{
    type Error = InferenceError;

    fn state_dim(&self) -> usize {
        self.dims().0
    }

    fn action_dim(&self) -> usize {
        self.dims().1
    }

    fn step_batch(
        &mut self,
        dir: Direction,
        states: &[f32],
        with_error: bool,
        rng: &mut dyn RngCore,
        out: StepOut<'_>,
    ) -> Result<(), InferenceError> {
        let (s, a) = self.dims();
        if s == 0 || !states.len().is_multiple_of(s) {
            return Err(InferenceError::DimensionMismatch);
        }
        let n = states.len() / s;
        if out.actions.len() != n * a || out.states.len() != n * s || out.rewards.len() != n {
            return Err(InferenceError::DimensionMismatch);
        }
        for k in 0..n {
            let state = &states[k * s..(k + 1) * s];
            let action = &mut out.actions[k * a..(k + 1) * a];
            let other = &mut out.states[k * s..(k + 1) * s];
            let reward = &mut out.rewards[k];
            let ens = match (dir, &mut self.forward, &mut self.backward) {
                (Direction::Forward, Some((ens, actor)), _) => {
                    actor.act_sample_into(state, rng, action)?;
                    ens
                }
                (Direction::Backward, _, Some((ens, reverse))) => {
                    reverse.sample_into(state, rng, action)?;
                    ens
                }
                _ => return Err(InferenceError::DimensionMismatch),
            };
            if with_error {
                let (_, err) =
                    ens.step_with_disagreement_into(state, action, rng, other, reward)?;
                *out.errors
                    .get_mut(k)
                    .ok_or(InferenceError::DimensionMismatch)? = err;
            } else {
                ens.step_into(state, action, EliteChoice::Random, rng, other, reward)?;
            }
        }
        Ok(())
    }
}
