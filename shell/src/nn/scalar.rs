//! The floating-point element type of the engine: `f32` for training, `f64` for the
//! finite-difference gradient checks. Everything numeric in `nn` is generic over [`Scalar`].
//!
//! The math that the core owns (sigmoid, softplus, the soft log-variance bound, the tanh squash
//! correction and tanh-Gaussian sample, W2²) is reached through this trait, so that the `f32`
//! path — the one that trains — calls `dembpo_core` itself. The core defines these in `f32`
//! only; the `f64` implementations below are the same formulas transcribed for the gradient
//! checks, and a test pins each of them to the core's `f32` value.

use core::fmt::Debug;
use core::iter::Sum;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// `Σ x²` accumulated in 16 independent lanes of `T` (so that it vectorises), each lane
/// folded into f64 at the end: the squared norm for gradient clipping and the weight-decay term.
pub fn sum_squares<T: Scalar>(xs: &[T]) -> f64 {
    let mut lanes = [T::ZERO; 16];
    let chunks = xs.chunks_exact(16);
    let tail = chunks.remainder();
    for c in chunks {
        for (l, x) in lanes.iter_mut().zip(c) {
            *l += *x * *x;
        }
    }
    lanes.iter().map(|l| l.to_f64()).sum::<f64>()
        + tail.iter().map(|x| x.to_f64().powi(2)).sum::<f64>()
}

/// An IEEE float the engine computes in.
pub trait Scalar:
    Copy
    + Debug
    + Default
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Sum
{
    const ZERO: Self;
    const ONE: Self;
    /// Converts from `f64` (rounding for `f32`).
    fn from_f64(x: f64) -> Self;
    /// Converts to `f64` (exact).
    fn to_f64(self) -> f64;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn sqrt(self) -> Self;
    fn tanh(self) -> Self;
    fn abs(self) -> Self;
    fn powi(self, n: i32) -> Self;
    fn max(self, other: Self) -> Self;
    fn min(self, other: Self) -> Self;
    fn is_finite(self) -> bool;
    /// Logistic sigmoid, the core's definition.
    fn sigmoid(self) -> Self;
    /// SiLU `x·σ(x)`, the core's definition.
    #[inline]
    fn silu(self) -> Self {
        self * self.sigmoid()
    }
    /// SiLU over a slice, keeping `σ(x)` in `aux` for backward (a vectorised kernel for `f32`,
    /// see [`super::backend::vmath`]).
    fn silu_train_slice(values: &mut [Self], aux: &mut [Self]) {
        for (v, s) in values.iter_mut().zip(aux.iter_mut()) {
            *s = v.sigmoid();
            *v *= *s;
        }
    }
    /// SiLU over a slice (inference).
    fn silu_slice(values: &mut [Self]) {
        values.iter_mut().for_each(|v| *v = v.silu());
    }
    /// SiLU backward over a slice: `g ← g·(σ + h·(1 − σ))`.
    fn silu_backward_slice(grad: &mut [Self], outputs: &[Self], aux: &[Self]) {
        for ((g, h), s) in grad.iter_mut().zip(outputs).zip(aux) {
            *g *= *s + *h * (Self::ONE - *s);
        }
    }
    /// Softplus `ln(1 + eˣ)`, the core's definition.
    fn softplus(self) -> Self;
    /// `ln(1 − tanh²(u))` in the overflow-free form, the core's definition (the tanh squash
    /// correction of SAC's log-probability).
    fn log_one_minus_tanh_sq(self) -> Self;
    /// `W2²` between two diagonal Gaussians given means and standard deviations, the core's
    /// closed form (NaN where the core rejects a standard deviation).
    fn w2_squared_diag(mean_a: &[Self], std_a: &[Self], mean_b: &[Self], std_b: &[Self]) -> Self;
    /// The soft-bounded log-variance `min + softplus(max − softplus(max − raw) − min)`, the
    /// core's definition.
    fn soft_bound_logvar(raw: Self, max: Self, min: Self) -> Self;
    /// `(∂/∂raw, ∂/∂max, ∂/∂min)` of [`Scalar::soft_bound_logvar`], the core's definition.
    fn soft_bound_logvar_grad(raw: Self, max: Self, min: Self) -> (Self, Self, Self);
    /// [`Scalar::soft_bound_logvar`] over zipped slices into `out` (for `f32`, the core's
    /// `soft_bound_logvar_into` compiled for the CPU's vector width).
    fn soft_bound_logvar_into_slice(raw: &[Self], max: &[Self], min: &[Self], out: &mut [Self]) {
        for (((o, &r), &hi), &lo) in out.iter_mut().zip(raw).zip(max).zip(min) {
            *o = Self::soft_bound_logvar(r, hi, lo);
        }
    }
    /// [`Scalar::soft_bound_logvar_grad`] over zipped slices (a vectorised kernel for `f32`).
    fn soft_bound_logvar_grad_slice(
        raw: &[Self],
        max: &[Self],
        min: &[Self],
        d_raw: &mut [Self],
        d_max: &mut [Self],
        d_min: &mut [Self],
    ) {
        let n = raw.len().min(max.len()).min(min.len());
        for i in 0..n {
            (d_raw[i], d_max[i], d_min[i]) = Self::soft_bound_logvar_grad(raw[i], max[i], min[i]);
        }
    }
    /// One row of a reparameterised tanh-Gaussian sample: writes `tanh(mean + e^{log_std}·eps)`
    /// into `action` and returns the log-probability, the core's definition (`log_std` already
    /// clamped).
    fn tanh_gaussian_sample_row(
        mean: &[Self],
        log_std: &[Self],
        eps: &[Self],
        action: &mut [Self],
    ) -> Self;
}

macro_rules! float_ops {
    () => {
        #[inline]
        fn exp(self) -> Self {
            self.exp()
        }
        #[inline]
        fn ln(self) -> Self {
            self.ln()
        }
        #[inline]
        fn sqrt(self) -> Self {
            self.sqrt()
        }
        #[inline]
        fn tanh(self) -> Self {
            self.tanh()
        }
        #[inline]
        fn abs(self) -> Self {
            self.abs()
        }
        #[inline]
        fn powi(self, n: i32) -> Self {
            self.powi(n)
        }
        #[inline]
        fn max(self, other: Self) -> Self {
            self.max(other)
        }
        #[inline]
        fn min(self, other: Self) -> Self {
            self.min(other)
        }
        #[inline]
        fn is_finite(self) -> bool {
            self.is_finite()
        }
    };
}

use dembpo_core::{activation as core_act, gaussian as core_gauss, w2 as core_w2};

impl Scalar for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    float_ops!();
    #[inline]
    fn sigmoid(self) -> Self {
        core_act::sigmoid(self)
    }
    #[inline]
    fn silu(self) -> Self {
        core_act::silu(self)
    }
    fn silu_train_slice(values: &mut [Self], aux: &mut [Self]) {
        super::backend::vmath::silu_train_in_place_f32(values, aux);
    }
    fn silu_slice(values: &mut [Self]) {
        super::backend::vmath::silu_in_place_f32(values);
    }
    fn silu_backward_slice(grad: &mut [Self], outputs: &[Self], aux: &[Self]) {
        super::backend::vmath::silu_backward_in_place_f32(grad, outputs, aux);
    }
    #[inline]
    fn softplus(self) -> Self {
        core_act::softplus(self)
    }
    #[inline]
    fn log_one_minus_tanh_sq(self) -> Self {
        core_gauss::tanh_log_det(self)
    }
    #[inline]
    fn w2_squared_diag(mean_a: &[Self], std_a: &[Self], mean_b: &[Self], std_b: &[Self]) -> Self {
        core_w2::w2_squared_diag(mean_a, std_a, mean_b, std_b).unwrap_or(f32::NAN)
    }
    #[inline]
    fn soft_bound_logvar(raw: Self, max: Self, min: Self) -> Self {
        core_gauss::soft_bound_logvar(raw, max, min)
    }
    #[inline]
    fn soft_bound_logvar_grad(raw: Self, max: Self, min: Self) -> (Self, Self, Self) {
        core_gauss::soft_bound_logvar_grad(raw, max, min)
    }
    fn soft_bound_logvar_into_slice(raw: &[Self], max: &[Self], min: &[Self], out: &mut [Self]) {
        super::backend::vmath::soft_bound_logvar_f32(raw, max, min, out);
    }
    fn soft_bound_logvar_grad_slice(
        raw: &[Self],
        max: &[Self],
        min: &[Self],
        d_raw: &mut [Self],
        d_max: &mut [Self],
        d_min: &mut [Self],
    ) {
        super::backend::vmath::soft_bound_logvar_grad_f32(raw, max, min, d_raw, d_max, d_min);
    }
    #[inline]
    fn tanh_gaussian_sample_row(
        mean: &[Self],
        log_std: &[Self],
        eps: &[Self],
        action: &mut [Self],
    ) -> Self {
        core_gauss::tanh_gaussian_sample_into(mean, log_std, eps, action)
    }
}

/// `f64` transcriptions of the core's `f32` definitions, for the gradient checks only.
impl Scalar for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
    float_ops!();
    #[inline]
    fn sigmoid(self) -> Self {
        if self >= 0.0 {
            1.0 / (1.0 + (-self).exp())
        } else {
            let e = self.exp();
            e / (1.0 + e)
        }
    }
    #[inline]
    fn softplus(self) -> Self {
        core_act::softplus_f64(self)
    }
    #[inline]
    fn log_one_minus_tanh_sq(self) -> Self {
        2.0 * (core::f64::consts::LN_2 - self - Scalar::softplus(-2.0 * self))
    }
    fn w2_squared_diag(mean_a: &[Self], std_a: &[Self], mean_b: &[Self], std_b: &[Self]) -> Self {
        let mut acc = 0.0;
        for i in 0..mean_a.len() {
            acc += (mean_a[i] - mean_b[i]).powi(2) + (std_a[i] - std_b[i]).powi(2);
        }
        acc
    }
    #[inline]
    fn soft_bound_logvar(raw: Self, max: Self, min: Self) -> Self {
        let upper = max - Scalar::softplus(max - raw);
        min + Scalar::softplus(upper - min)
    }
    #[inline]
    fn soft_bound_logvar_grad(raw: Self, max: Self, min: Self) -> (Self, Self, Self) {
        let a = max - raw;
        let upper = max - Scalar::softplus(a);
        let (s_a, s_b) = (a.sigmoid(), (upper - min).sigmoid());
        (s_b * s_a, s_b * (1.0 - s_a), 1.0 - s_b)
    }
    fn tanh_gaussian_sample_row(
        mean: &[Self],
        log_std: &[Self],
        eps: &[Self],
        action: &mut [Self],
    ) -> Self {
        let half_ln_2pi = 0.5 * (2.0 * core::f64::consts::PI).ln();
        let mut logp = 0.0;
        for (((a, &m), &ls), &e) in action.iter_mut().zip(mean).zip(log_std).zip(eps) {
            let u = m + ls.exp() * e;
            *a = u.tanh();
            logp += -0.5 * e * e - ls - half_ln_2pi - u.log_one_minus_tanh_sq();
        }
        logp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The f64 transcriptions agree with the core's f32 definitions to f32 precision.
    #[test]
    fn f64_twins_match_the_core() {
        let close = |a: f32, b: f64, what: &str| {
            let tol = 1e-6 * (1.0 + b.abs());
            assert!(
                (f64::from(a) - b).abs() <= tol,
                "{what}: core {a} vs f64 {b}"
            );
        };
        for i in -40..=40 {
            let x = f64::from(i) * 0.61 + 0.013;
            let xf = x as f32;
            close(xf.sigmoid(), f64::from(xf).sigmoid(), "sigmoid");
            close(xf.softplus(), f64::from(xf).softplus(), "softplus");
            close(
                xf.log_one_minus_tanh_sq(),
                f64::from(xf).log_one_minus_tanh_sq(),
                "tanh_log_det",
            );
            close(
                f32::soft_bound_logvar(xf, 0.5, -10.0),
                f64::soft_bound_logvar(f64::from(xf), 0.5, -10.0),
                "soft_bound_logvar",
            );
            let g32 = f32::soft_bound_logvar_grad(xf, 0.5, -10.0);
            let g64 = f64::soft_bound_logvar_grad(f64::from(xf), 0.5, -10.0);
            close(g32.0, g64.0, "∂bound/∂raw");
            close(g32.1, g64.1, "∂bound/∂max");
            close(g32.2, g64.2, "∂bound/∂min");
        }
        let (m, ls, e) = ([0.3f32, -1.2], [-0.5f32, 0.7], [0.9f32, -0.4]);
        let mut a32 = [0.0f32; 2];
        let lp32 = f32::tanh_gaussian_sample_row(&m, &ls, &e, &mut a32);
        let up = |v: [f32; 2]| v.map(f64::from);
        let mut a64 = [0.0f64; 2];
        let lp64 = f64::tanh_gaussian_sample_row(&up(m), &up(ls), &up(e), &mut a64);
        close(lp32, lp64, "tanh-Gaussian log-prob");
        close(a32[1], a64[1], "tanh-Gaussian action");
        let w32 = f32::w2_squared_diag(&m, &[0.5, 1.0], &ls, &[2.0, 0.1]);
        let w64 = f64::w2_squared_diag(&up(m), &[0.5, 1.0], &up(ls), &[2.0, 0.1]);
        close(w32, w64, "w2²");
    }
}
