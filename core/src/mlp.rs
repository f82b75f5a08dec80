//! Plain MLP inference (e.g. a critic): standardised input → layers → output.

use crate::network::{InferenceError, Network};
use crate::weights::{NetworkKind, WeightError};

/// A plain MLP with at most `L` layers of width ≤ `W`, weights borrowed from a blob.
#[derive(Clone, Debug)]
pub struct Mlp<'a, const L: usize, const W: usize> {
    net: Network<'a, L, W>,
}

impl<'a, const L: usize, const W: usize> Mlp<'a, L, W> {
    /// Parses a [`NetworkKind::Mlp`] blob.
    pub fn from_blob(bytes: &'a [u8]) -> Result<Self, WeightError> {
        Ok(Self {
            net: Network::from_blob(bytes, NetworkKind::Mlp)?,
        })
    }

    /// Input dimension.
    pub fn input_dim(&self) -> usize {
        self.net.input_dim()
    }

    /// Output dimension.
    pub fn output_dim(&self) -> usize {
        self.net.output_dim()
    }

    /// `out = f(input)`; `input.len()` = input dim, `out.len()` = output dim.
    pub fn forward_into(&mut self, input: &[f32], out: &mut [f32]) -> Result<(), InferenceError> {
        self.forward_parts_into(&[input], out)
    }

    /// As [`Mlp::forward_into`] with the input given as concatenated parts, e.g. `&[s, a]`.
    pub fn forward_parts_into(
        &mut self,
        parts: &[&[f32]],
        out: &mut [f32],
    ) -> Result<(), InferenceError> {
        if out.len() != self.output_dim() {
            return Err(InferenceError::DimensionMismatch);
        }
        self.net.load_input(parts)?;
        out.copy_from_slice(self.net.run_member(0));
        Ok(())
    }
}
