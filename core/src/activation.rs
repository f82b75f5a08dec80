//! Element-wise activations and the scalar functions the shell shares with the core
//! (softplus, SiLU), so that training and deployment evaluate the same math. Sigmoid and SiLU use
//! a branch-free `exp` ([`sigmoid`]) that vectorises; softplus and tanh use `libm`.

/// Activation applied after a dense layer. The numeric code is the byte stored in the weight blob
/// (see [`crate::weights::format`]); codes are stable across format versions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Activation {
    /// `y = x`
    Identity = 0,
    /// `y = max(x, 0)`
    Relu = 1,
    /// `y = x · sigmoid(x)` (a.k.a. swish; Elfwing et al. 2018), MBPO's dynamics activation.
    Silu = 2,
    /// `y = tanh(x)`
    Tanh = 3,
}

impl Activation {
    /// The activation with blob code `code`, or `None` for an unknown code.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Identity),
            1 => Some(Self::Relu),
            2 => Some(Self::Silu),
            3 => Some(Self::Tanh),
            _ => None,
        }
    }

    /// The blob code of this activation.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// Applies the activation to one value.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Self::Identity => x,
            Self::Relu => relu(x),
            Self::Silu => silu(x),
            Self::Tanh => libm::tanhf(x),
        }
    }

    /// Applies the activation in place to every element of `xs`.
    #[inline]
    pub fn apply_in_place(self, xs: &mut [f32]) {
        match self {
            Self::Identity => {}
            Self::Relu => xs.iter_mut().for_each(|x| *x = relu(*x)),
            Self::Silu => xs.iter_mut().for_each(|x| *x = silu(*x)),
            Self::Tanh => xs.iter_mut().for_each(|x| *x = libm::tanhf(*x)),
        }
    }
}

/// `max(x, 0)` (NaN stays NaN).
#[inline]
pub fn relu(x: f32) -> f32 {
    if x > 0.0 || x.is_nan() { x } else { 0.0 }
}

/// `e^x` for `x` clamped to [−87, 88] (so `2ⁿ` stays a normal f32), ≈1 ulp: Cody–Waite
/// reduction `x = n·ln2 + r`, then the Cephes `expf` minimax polynomial on |r| ≤ ln2/2
/// (Moshier, Cephes Math Library, `expf.c`). Branch-free, so slice loops over it vectorise.
/// The shell's batched kernels (`shell/src/nn/vmath.rs`) call [`sigmoid`], so training and
/// deployment compute identical SiLU values.
#[inline(always)]
fn exp_clamped(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    // ln 2 split so that n·LN2_HI is exact (Cephes `expf.c` C1, C2)
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5·2²³: adding it rounds to the nearest integer in the mantissa
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let er = p * r * r + r + 1.0;
    // t's mantissa holds ROUND + n exactly, so n is a difference of bit patterns;
    // n ∈ [−126, 127] makes the biased exponent n + 127 lie in [1, 254]
    let n_int = t.to_bits().wrapping_sub(ROUND.to_bits());
    let scale = f32::from_bits(n_int.wrapping_add(127) << 23);
    er * scale
}

/// Below this, σ(x) < 1.7e-38 is flushed to 0, so that `silu(x) = x·σ(x)` is 0 for huge negative
/// `x` instead of `x·e^{−87}`.
const SIGMOID_ZERO_BELOW: f32 = -87.0;

/// Logistic sigmoid `1 / (1 + e^{−x})` (a few ulp from the exact value; 0 below −87, 1 for large
/// `x`, NaN for NaN). Branch-free: slices of it vectorise and mixed-sign inputs cost no
/// mispredictions. Always inlined, so the shell's runtime-dispatched slice kernels vectorise it.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    let s = 1.0 / (1.0 + exp_clamped(-x));
    if x < SIGMOID_ZERO_BELOW { 0.0 } else { s }
}

/// SiLU `x · sigmoid(x)`.
#[inline]
pub fn silu(x: f32) -> f32 {
    x * sigmoid(x)
}

/// Numerically stable softplus `ln(1 + e^x) = max(x, 0) + ln(1 + e^{−|x|})`; never overflows and
/// keeps full precision for very negative `x` (where it equals `e^x`).
#[inline]
pub fn softplus(x: f32) -> f32 {
    let m = if x > 0.0 { x } else { 0.0 };
    m + libm::log1pf(libm::expf(-libm::fabsf(x)))
}

/// [`softplus`] in f64 (used by reference paths and the tanh squash correction).
#[inline]
pub fn softplus_f64(x: f64) -> f64 {
    let m = if x > 0.0 { x } else { 0.0 };
    m + libm::log1p(libm::exp(-libm::fabs(x)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        for a in [
            Activation::Identity,
            Activation::Relu,
            Activation::Silu,
            Activation::Tanh,
        ] {
            assert_eq!(Activation::from_code(a.code()), Some(a));
        }
        assert_eq!(Activation::from_code(4), None);
    }

    #[test]
    fn softplus_is_stable_at_extremes() {
        assert_eq!(softplus(100.0), 100.0);
        assert!((softplus(0.0) - core::f32::consts::LN_2).abs() < 1e-7);
        let tiny = softplus(-50.0);
        assert!(tiny > 0.0 && (tiny - libm::expf(-50.0)).abs() / tiny < 1e-5);
        assert!(softplus(1e30).is_finite());
    }

    #[test]
    fn sigmoid_is_within_a_few_ulp_of_the_exact_value() {
        let mut worst = 0.0f64;
        // [−87, 100]; below −87 σ is flushed to 0 (checked after the loop).
        for i in -173_990..=200_000 {
            let x = i as f32 * 5e-4;
            let exact = 1.0 / (1.0 + libm::exp(-f64::from(x)));
            let got = f64::from(sigmoid(x));
            worst = worst.max((got - exact).abs() / exact);
        }
        // f32 ulp = 2^-23 ≈ 1.2e-7 relative.
        assert!(worst < 4e-7, "worst relative error {worst:e}");
        assert_eq!(sigmoid(-88.0), 0.0);
        assert_eq!(sigmoid(-1e30), 0.0);
        assert_eq!(sigmoid(100.0), 1.0);
        assert_eq!(sigmoid(f32::INFINITY), 1.0);
        assert_eq!(sigmoid(0.0), 0.5);
        assert!(sigmoid(f32::NAN).is_nan());
        assert!((sigmoid(-80.0) - libm::expf(-80.0)).abs() / libm::expf(-80.0) < 1e-5);
    }

    #[test]
    fn silu_values() {
        assert_eq!(silu(0.0), 0.0);
        assert!((silu(1.0) - 0.731_058_6).abs() < 1e-6);
        assert!(silu(-100.0).abs() < 1e-30);
        assert_eq!(silu(100.0), 100.0);
    }

    #[test]
    fn relu_and_tanh() {
        assert_eq!(Activation::Relu.apply(-1.0), 0.0);
        assert_eq!(Activation::Relu.apply(2.0), 2.0);
        assert!((Activation::Tanh.apply(0.5) - 0.462_117_16).abs() < 1e-6);
    }
}
