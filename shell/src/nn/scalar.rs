//! The floating-point element type of the engine: `f32` for training, `f64` for the
//! finite-difference gradient checks. Everything numeric in `nn` is generic over [`Scalar`].
//!
//! The element-wise functions that the core owns (sigmoid, SiLU, softplus) are reached through
//! this trait so that the `f32` path calls `dembpo_core` itself.

use core::fmt::Debug;
use core::iter::Sum;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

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
    /// Softplus `ln(1 + eˣ)`, the core's definition.
    fn softplus(self) -> Self;
    /// `ln(1 − tanh²(u))` in the overflow-free form, the core's definition (the tanh squash
    /// correction of SAC's log-probability).
    fn log_one_minus_tanh_sq(self) -> Self;
    /// `W2²` between two diagonal Gaussians given means and standard deviations, the core's
    /// closed form.
    fn w2_squared_diag(mean_a: &[Self], std_a: &[Self], mean_b: &[Self], std_b: &[Self]) -> Self;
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
        super::core_shim::sigmoid(self)
    }
    #[inline]
    fn softplus(self) -> Self {
        super::core_shim::softplus(self)
    }
    #[inline]
    fn log_one_minus_tanh_sq(self) -> Self {
        super::core_shim::log_one_minus_tanh_sq(self)
    }
    #[inline]
    fn w2_squared_diag(mean_a: &[Self], std_a: &[Self], mean_b: &[Self], std_b: &[Self]) -> Self {
        super::core_shim::w2_squared_diag(mean_a, std_a, mean_b, std_b)
    }
}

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
    /// The core defines its sigmoid in `f32` only; this is the same branch-split formula in
    /// `f64`, used only by the gradient checks (see `super::core_shim::sigmoid`).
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
        super::core_shim::softplus_f64(self)
    }
    /// f64 twin of the core's f32 function (gradient checks only).
    #[inline]
    fn log_one_minus_tanh_sq(self) -> Self {
        2.0 * (core::f64::consts::LN_2 - self - (-2.0 * self).softplus())
    }
    /// f64 twin of the core's f32 closed form (gradient checks only).
    fn w2_squared_diag(mean_a: &[Self], std_a: &[Self], mean_b: &[Self], std_b: &[Self]) -> Self {
        let mut acc = 0.0;
        for i in 0..mean_a.len() {
            acc += (mean_a[i] - mean_b[i]).powi(2) + (std_a[i] - std_b[i]).powi(2);
        }
        acc
    }
}
