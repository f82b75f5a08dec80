//! The Gaussian head of the dynamics ensembles and the reverse policy: a network's raw output
//! `[E][B][2D]` (first D: mean, last D: raw log-variance, MBPO's layout) becomes a mean and a
//! soft-bounded log-variance
//!
//! `lv₁ = max − softplus(max − raw)`, `logvar = min + softplus(lv₁ − min)`
//!
//! (Chua et al. 2018, PETS; MBPO `bnn.py`), with `max`/`min` either learnable per member and
//! dimension (dynamics, init 0.5 / −10, docs/design.md §1.2) or fixed (reverse policy, [−10, 1], §1.4).
//! The mean is the raw output, or its tanh (reverse policy). This file adds the derivatives.

use super::error::NnError;
use super::params::{Params, TensorId};
use super::scalar::Scalar;

pub use dembpo_core::gaussian::{
    ENSEMBLE_MAX_LOGVAR_INIT, ENSEMBLE_MIN_LOGVAR_INIT, REVERSE_LOGVAR_MAX, REVERSE_LOGVAR_MIN,
};
/// MBPO's coefficient of the bound penalty `0.01·(Σ max − Σ min)` (`bnn.py`, `_compile_losses`).
pub const MBPO_BOUND_PENALTY: f64 = 0.01;

/// How the head maps the raw mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeanSquash {
    Identity,
    /// `tanh`, for a mean that must stay in the normalised action box [−1, 1].
    Tanh,
}

/// Where the log-variance bounds come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LogvarBounds {
    /// Trainable `[E][D]` tensors in the model's [`Params`].
    Learnable {
        max: TensorId,
        min: TensorId,
    },
    Fixed {
        max: f64,
        min: f64,
    },
}

/// A Gaussian head for `members` members and `dim` output dimensions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianHead {
    members: usize,
    dim: usize,
    squash: MeanSquash,
    bounds: LogvarBounds,
}

impl GaussianHead {
    /// A head whose bounds are learnable tensors appended to `params`, initialised to
    /// `init_max`/`init_min` (MBPO: [`ENSEMBLE_MAX_LOGVAR_INIT`], [`ENSEMBLE_MIN_LOGVAR_INIT`]).
    pub fn learnable<T: Scalar>(
        params: &mut Params<T>,
        dim: usize,
        squash: MeanSquash,
        init_max: f64,
        init_min: f64,
    ) -> Self {
        let max = params.add_tensor("max_logvar", dim, 0.0);
        let min = params.add_tensor("min_logvar", dim, 0.0);
        params.value_mut(max).fill(T::from_f64(init_max));
        params.value_mut(min).fill(T::from_f64(init_min));
        Self {
            members: params.members(),
            dim,
            squash,
            bounds: LogvarBounds::Learnable { max, min },
        }
    }

    /// A head with fixed bounds (reverse policy: [`REVERSE_LOGVAR_MIN`], [`REVERSE_LOGVAR_MAX`]).
    pub fn fixed(members: usize, dim: usize, squash: MeanSquash, min: f64, max: f64) -> Self {
        Self {
            members,
            dim,
            squash,
            bounds: LogvarBounds::Fixed { max, min },
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn members(&self) -> usize {
        self.members
    }
    pub fn squash(&self) -> MeanSquash {
        self.squash
    }
    pub fn bounds(&self) -> LogvarBounds {
        self.bounds
    }

    /// The bounds that apply to member `e`, from the parameters' values.
    #[inline]
    fn member_bounds<'v, T: Scalar>(&self, values: &'v [T], e: usize) -> MemberBounds<'v, T> {
        match self.bounds {
            LogvarBounds::Learnable { max, min } => MemberBounds::PerDim {
                max: &values[max.member_range(e)],
                min: &values[min.member_range(e)],
            },
            LogvarBounds::Fixed { max, min } => MemberBounds::Same {
                max: T::from_f64(max),
                min: T::from_f64(min),
            },
        }
    }

    fn rows_of(&self, raw_len: usize) -> Result<usize, NnError> {
        let per_row = 2 * self.dim * self.members;
        if per_row == 0 || !raw_len.is_multiple_of(per_row) {
            return Err(NnError::Shape {
                what: "Gaussian head input",
                expected: per_row,
                got: raw_len,
            });
        }
        Ok(raw_len / per_row)
    }

    /// Writes mean and log-variance (`[E][B][D]` each) of the raw outputs `raw` (`[E][B][2D]`).
    pub fn forward_into<T: Scalar>(
        &self,
        params: &Params<T>,
        raw: &[T],
        mean: &mut [T],
        logvar: &mut [T],
    ) -> Result<(), NnError> {
        let batch = self.rows_of(raw.len())?;
        let n = self.members * batch * self.dim;
        if mean.len() != n || logvar.len() != n {
            return Err(NnError::Shape {
                what: "Gaussian head output",
                expected: n,
                got: mean.len(),
            });
        }
        let per = batch * self.dim;
        for e in 0..self.members {
            let r = e * per..(e + 1) * per;
            self.forward_member_into(
                params,
                e,
                &raw[2 * r.start..2 * r.end],
                &mut mean[r.clone()],
                &mut logvar[r],
            );
        }
        Ok(())
    }

    /// [`GaussianHead::forward_into`] for rows of member `member` only: `raw` `[rows][2D]`,
    /// `mean` and `logvar` `[rows][D]` (lengths must agree).
    pub fn forward_member_into<T: Scalar>(
        &self,
        params: &Params<T>,
        member: usize,
        raw: &[T],
        mean: &mut [T],
        logvar: &mut [T],
    ) {
        let d2 = 2 * self.dim;
        assert!(
            raw.len() == 2 * mean.len() && mean.len() == logvar.len(),
            "head member shapes"
        );
        let bounds = self.member_bounds(params.values(), member);
        for (raw_row, m_row) in raw.chunks_exact(d2).zip(mean.chunks_exact_mut(self.dim)) {
            let raw_mean = &raw_row[..self.dim];
            match self.squash {
                MeanSquash::Identity => m_row.copy_from_slice(raw_mean),
                MeanSquash::Tanh => m_row
                    .iter_mut()
                    .zip(raw_mean)
                    .for_each(|(m, &r)| *m = r.tanh()),
            }
        }
        // the bound over whole blocks of rows at once (a row's few values do not fill a vector)
        let rows = logvar.len() / self.dim.max(1);
        let Some(rep) = RepeatedBounds::new(bounds, self.dim, rows) else {
            for (raw_row, l_row) in raw.chunks_exact(d2).zip(logvar.chunks_exact_mut(self.dim)) {
                bound_row(&raw_row[self.dim..], l_row, bounds);
            }
            return;
        };
        let mut lv = [T::ZERO; BLOCK];
        for (b, out) in logvar.chunks_mut(rep.len).enumerate() {
            let n = out.len();
            gather_raw_logvars(raw, self.dim, b * rep.len / self.dim, &mut lv[..n]);
            T::soft_bound_logvar_into_slice(&lv[..n], &rep.hi[..n], &rep.lo[..n], out);
        }
    }

    /// Back-propagates ∂L/∂mean and ∂L/∂logvar (`[E][B][D]`) to ∂L/∂raw (written into `draw`,
    /// `[E][B][2D]`) and, for learnable bounds, accumulates ∂L/∂max and ∂L/∂min into `params`.
    pub fn backward<T: Scalar>(
        &self,
        params: &mut Params<T>,
        raw: &[T],
        grad_mean: &[T],
        grad_logvar: &[T],
        draw: &mut [T],
    ) -> Result<(), NnError> {
        let batch = self.rows_of(raw.len())?;
        let n = self.members * batch * self.dim;
        if grad_mean.len() != n || grad_logvar.len() != n || draw.len() != raw.len() {
            return Err(NnError::Shape {
                what: "Gaussian head gradient",
                expected: n,
                got: grad_mean.len(),
            });
        }
        let per = batch * self.dim;
        let (values, grads) = params.values_and_grads_mut();
        let values: &[T] = values;
        for e in 0..self.members {
            let r = e * per..(e + 1) * per;
            let bound_grads = self.bound_grads_of(grads, e);
            self.backward_member(
                values,
                e,
                &raw[2 * r.start..2 * r.end],
                &grad_mean[r.clone()],
                &grad_logvar[r.clone()],
                &mut draw[2 * r.start..2 * r.end],
                bound_grads,
            );
        }
        Ok(())
    }

    /// Member `member`'s slices of ∂L/∂max and ∂L/∂min in `grads` (learnable bounds only).
    fn bound_grads_of<'g, T>(
        &self,
        grads: &'g mut [T],
        member: usize,
    ) -> Option<(&'g mut [T], &'g mut [T])> {
        let (max, min) = self.bound_tensors()?;
        let (rmax, rmin) = (max.member_range(member), min.member_range(member));
        // the two tensors are disjoint ranges of one buffer
        let (lo, hi, max_first) = if rmax.start < rmin.start {
            (rmax, rmin, true)
        } else {
            (rmin, rmax, false)
        };
        let (head, tail) = grads.split_at_mut(hi.start);
        let (a, b) = (&mut head[lo], &mut tail[..hi.end - hi.start]);
        Some(if max_first { (a, b) } else { (b, a) })
    }

    /// The learnable bounds' tensors `(max, min)`, if the bounds are learnable.
    pub(crate) fn bound_tensors(&self) -> Option<(TensorId, TensorId)> {
        match self.bounds {
            LogvarBounds::Learnable { max, min } => Some((max, min)),
            LogvarBounds::Fixed { .. } => None,
        }
    }

    /// [`GaussianHead::backward`] for the rows of member `member` alone (`raw`, `draw`
    /// `[rows][2D]`; `grad_mean`, `grad_logvar` `[rows][D]`), accumulating into the member's
    /// bound gradients `(∂max, ∂min)` when the bounds are learnable; `values` are the
    /// parameters' values.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn backward_member<T: Scalar>(
        &self,
        values: &[T],
        member: usize,
        raw: &[T],
        grad_mean: &[T],
        grad_logvar: &[T],
        draw: &mut [T],
        mut bound_grads: Option<(&mut [T], &mut [T])>,
    ) {
        let (dim, d2) = (self.dim, 2 * self.dim);
        let bounds = self.member_bounds(values, member);
        let rows = grad_mean.len() / dim.max(1);
        let Some(rep) = RepeatedBounds::new(bounds, dim, rows) else {
            return self.backward_member_by_rows(
                bounds,
                raw,
                grad_mean,
                grad_logvar,
                draw,
                bound_grads,
            );
        };
        // the bound's derivatives over whole blocks of rows at once, then each row's chain rule
        // and the bound gradients' sums row after row (the order of the per-row pass)
        let mut lv = [T::ZERO; BLOCK];
        let (mut d_raw, mut d_max, mut d_min) =
            ([T::ZERO; BLOCK], [T::ZERO; BLOCK], [T::ZERO; BLOCK]);
        let block_rows = rep.len / dim;
        for first in (0..rows).step_by(block_rows) {
            let nr = block_rows.min(rows - first);
            let n = nr * dim;
            gather_raw_logvars(raw, dim, first, &mut lv[..n]);
            T::soft_bound_logvar_grad_slice(
                &lv[..n],
                &rep.hi[..n],
                &rep.lo[..n],
                &mut d_raw[..n],
                &mut d_max[..n],
                &mut d_min[..n],
            );
            for r in 0..nr {
                let row = first + r;
                let raw_mean = &raw[row * d2..row * d2 + dim];
                let (gm_row, gl_row) = (
                    &grad_mean[row * dim..(row + 1) * dim],
                    &grad_logvar[row * dim..(row + 1) * dim],
                );
                let (draw_mean, draw_lv) = draw[row * d2..(row + 1) * d2].split_at_mut(dim);
                self.mean_backward(raw_mean, gm_row, draw_mean);
                let k = r * dim..(r + 1) * dim;
                let (dr, dx, dn) = (&d_raw[k.clone()], &d_max[k.clone()], &d_min[k]);
                match (bounds, bound_grads.as_mut()) {
                    (MemberBounds::PerDim { .. }, Some((gmax, gmin))) => {
                        for j in 0..dim {
                            let g = gl_row[j];
                            draw_lv[j] = g * dr[j];
                            gmax[j] += g * dx[j];
                            gmin[j] += g * dn[j];
                        }
                    }
                    _ => {
                        for j in 0..dim {
                            draw_lv[j] = gl_row[j] * dr[j];
                        }
                    }
                }
            }
        }
    }

    /// ∂L/∂(raw mean) of one row from ∂L/∂mean.
    fn mean_backward<T: Scalar>(&self, raw_mean: &[T], grad_mean: &[T], draw_mean: &mut [T]) {
        match self.squash {
            MeanSquash::Identity => draw_mean.copy_from_slice(grad_mean),
            MeanSquash::Tanh => {
                for ((dm, &r), &g) in draw_mean.iter_mut().zip(raw_mean).zip(grad_mean) {
                    let t = r.tanh();
                    *dm = g * (T::ONE - t * t);
                }
            }
        }
    }

    /// [`GaussianHead::backward_member`] row by row, for rows longer than a block.
    fn backward_member_by_rows<T: Scalar>(
        &self,
        bounds: MemberBounds<'_, T>,
        raw: &[T],
        grad_mean: &[T],
        grad_logvar: &[T],
        draw: &mut [T],
        mut bound_grads: Option<(&mut [T], &mut [T])>,
    ) {
        let (dim, d2) = (self.dim, 2 * self.dim);
        for (((raw_row, draw_row), gm_row), gl_row) in raw
            .chunks_exact(d2)
            .zip(draw.chunks_exact_mut(d2))
            .zip(grad_mean.chunks_exact(dim))
            .zip(grad_logvar.chunks_exact(dim))
        {
            let (raw_mean, raw_lv) = raw_row.split_at(dim);
            let (draw_mean, draw_lv) = draw_row.split_at_mut(dim);
            self.mean_backward(raw_mean, gm_row, draw_mean);
            for j in 0..dim {
                let (hi, lo) = bounds.at(j);
                let (d_raw, d_max, d_min) = T::soft_bound_logvar_grad(raw_lv[j], hi, lo);
                let g = gl_row[j];
                draw_lv[j] = g * d_raw;
                if let (MemberBounds::PerDim { .. }, Some((gmax, gmin))) =
                    (bounds, bound_grads.as_mut())
                {
                    gmax[j] += g * d_max;
                    gmin[j] += g * d_min;
                }
            }
        }
    }

    /// MBPO's bound penalty `coef·(Σ max − Σ min)` (coef [`MBPO_BOUND_PENALTY`]); accumulates its
    /// gradient (`+coef`, `−coef`) into `params`. Zero for fixed bounds.
    pub fn bound_penalty_with_grad<T: Scalar>(&self, params: &mut Params<T>, coef: f64) -> f64 {
        let LogvarBounds::Learnable { max, min } = self.bounds else {
            return 0.0;
        };
        let sum = |p: &Params<T>, id| p.value(id).iter().map(|v| v.to_f64()).sum::<f64>();
        let penalty = coef * (sum(params, max) - sum(params, min));
        let c = T::from_f64(coef);
        params.grad_mut(max).iter_mut().for_each(|g| *g += c);
        params.grad_mut(min).iter_mut().for_each(|g| *g -= c);
        penalty
    }
}

/// One member's log-variance bounds: a value per dimension (learnable) or one pair for all.
#[derive(Clone, Copy)]
enum MemberBounds<'v, T> {
    PerDim { max: &'v [T], min: &'v [T] },
    Same { max: T, min: T },
}

impl<T: Scalar> MemberBounds<'_, T> {
    /// `(max, min)` of dimension `j`.
    fn at(self, j: usize) -> (T, T) {
        match self {
            Self::PerDim { max, min } => (max[j], min[j]),
            Self::Same { max, min } => (max, min),
        }
    }
}

/// The soft bound of one row of raw log-variances into `l_row`.
fn bound_row<T: Scalar>(raw_lv: &[T], l_row: &mut [T], bounds: MemberBounds<'_, T>) {
    for (j, (l, &r)) in l_row.iter_mut().zip(raw_lv).enumerate() {
        let (hi, lo) = bounds.at(j);
        *l = T::soft_bound_logvar(r, hi, lo);
    }
}

/// The raw log-variances (each row's last `dim` of `2·dim` values) of the rows from `first`
/// on, packed row after row into `dst` (whole rows).
fn gather_raw_logvars<T: Scalar>(raw: &[T], dim: usize, first: usize, dst: &mut [T]) {
    for (r, d) in dst.chunks_exact_mut(dim).enumerate() {
        let row = (first + r) * 2 * dim;
        d.copy_from_slice(&raw[row + dim..row + 2 * dim]);
    }
}

/// Elements in a block of the head's vectorised bound passes (whole rows).
const BLOCK: usize = 1024;

/// A member's bounds repeated row after row over a block of log-variances `[rows][D]`, so that
/// the bound runs as one slice kernel over many rows (a row's D values, 5 for the pendulum and
/// 12 for Hopper, do not fill a vector).
struct RepeatedBounds<T> {
    hi: [T; BLOCK],
    lo: [T; BLOCK],
    /// Elements of a full block: whole rows, a multiple of 16 rows where 16 fit.
    len: usize,
}

impl<T: Scalar> RepeatedBounds<T> {
    /// The bounds over as many of `rows` rows of `dim` values as a block holds; `None` when a
    /// row does not fit in one.
    fn new(bounds: MemberBounds<'_, T>, dim: usize, rows: usize) -> Option<Self> {
        if dim == 0 || dim > BLOCK {
            return None;
        }
        let per_block = if 16 * dim <= BLOCK {
            16 * (BLOCK / (16 * dim))
        } else {
            BLOCK / dim
        };
        let len = per_block.min(rows.max(1)) * dim;
        let mut rep = Self {
            hi: [T::ZERO; BLOCK],
            lo: [T::ZERO; BLOCK],
            len,
        };
        for k in 0..len {
            (rep.hi[k], rep.lo[k]) = bounds.at(k % dim);
        }
        Some(rep)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::gradcheck::assert_grad_close;

    fn raw_batch(n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| ((i as f64) * 1.3).sin() * 12.0 - 3.0)
            .collect()
    }

    fn check(head: GaussianHead, params: Params<f64>) {
        check_rows(head, params, 4);
    }

    fn check_rows(head: GaussianHead, mut params: Params<f64>, b: usize) {
        let (e, d) = (head.members(), head.dim());
        let raw = raw_batch(e * b * 2 * d);
        let cm: Vec<f64> = (0..e * b * d).map(|i| (i as f64 * 0.3).cos()).collect();
        let cl: Vec<f64> = (0..e * b * d).map(|i| (i as f64 * 0.9).sin()).collect();
        let loss = |p: &Params<f64>, raw: &[f64]| {
            let (mut m, mut l) = (vec![0.0; e * b * d], vec![0.0; e * b * d]);
            head.forward_into(p, raw, &mut m, &mut l).unwrap();
            m.iter().zip(&cm).map(|(a, b)| a * b).sum::<f64>()
                + l.iter().zip(&cl).map(|(a, b)| a * b).sum::<f64>()
        };
        let mut draw = vec![0.0; raw.len()];
        head.backward(&mut params, &raw, &cm, &cl, &mut draw)
            .unwrap();
        assert_grad_close("head ∂raw", &raw, &draw, |r| loss(&params, r));
        if !params.is_empty() {
            let theta = params.values().to_vec();
            let grads = params.grads().to_vec();
            let mut probe = params.clone();
            assert_grad_close("head ∂bounds", &theta, &grads, |t| {
                probe.values_mut().copy_from_slice(t);
                loss(&probe, &raw)
            });
        }
    }

    #[test]
    fn learnable_bounds_gradients() {
        let mut params = Params::<f64>::new(3);
        let head = GaussianHead::learnable(&mut params, 2, MeanSquash::Identity, 0.5, -10.0);
        // spread the bounds so both softplus branches are exercised
        for (i, v) in params.values_mut().iter_mut().enumerate() {
            *v += (i as f64 * 0.37).sin();
        }
        check(head, params);
    }

    #[test]
    fn fixed_bounds_and_tanh_mean_gradients() {
        check(
            GaussianHead::fixed(1, 3, MeanSquash::Tanh, -10.0, 1.0),
            Params::new(1),
        );
    }

    /// Rows wider than a block of the vectorised passes take the row-by-row path.
    #[test]
    fn rows_wider_than_a_block_have_the_same_gradients() {
        let mut params = Params::<f64>::new(1);
        let head =
            GaussianHead::learnable(&mut params, BLOCK + 3, MeanSquash::Identity, 0.5, -10.0);
        for (i, v) in params.values_mut().iter_mut().enumerate() {
            *v += (i as f64 * 0.37).sin();
        }
        check_rows(head, params, 1);
        check_rows(
            GaussianHead::fixed(1, BLOCK + 1, MeanSquash::Tanh, -10.0, 1.0),
            Params::new(1),
            1,
        );
    }

    /// Batches of more rows than a block fill, and a last block that is part full.
    #[test]
    fn batches_over_several_blocks_have_the_same_gradients() {
        let mut params = Params::<f64>::new(2);
        let head = GaussianHead::learnable(&mut params, 5, MeanSquash::Identity, 0.5, -10.0);
        for (i, v) in params.values_mut().iter_mut().enumerate() {
            *v += (i as f64 * 0.37).sin();
        }
        // 16 · ⌊1024 / 80⌋ = 192 rows of 5 per block: 2 full blocks and 17 rows
        check_rows(head, params, 2 * 192 + 17);
    }

    #[test]
    fn logvar_stays_inside_the_bounds() {
        for raw in [-1e3, -20.0, -10.0, 0.0, 0.5, 3.0, 1e3] {
            // soft bounds: above min always, above max only by softplus(max − min) − (max − min)
            let lv = f64::soft_bound_logvar(raw, 0.5, -10.0);
            assert!((-10.0..0.5 + 3e-5).contains(&lv), "{raw} → {lv}");
        }
    }

    #[test]
    fn penalty_gradient_is_plus_minus_coef() {
        let mut params = Params::<f64>::new(2);
        let head = GaussianHead::learnable(&mut params, 3, MeanSquash::Identity, 0.5, -10.0);
        let p = head.bound_penalty_with_grad(&mut params, MBPO_BOUND_PENALTY);
        assert!((p - 0.01 * (6.0 * 0.5 + 60.0)).abs() < 1e-12);
        assert!(params.grads()[..6].iter().all(|g| *g == 0.01));
        assert!(params.grads()[6..].iter().all(|g| *g == -0.01));
    }
}
