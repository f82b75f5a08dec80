//! Element-wise activations and the scalar functions the shell shares with the core
//! (softplus, SiLU), so that training and deployment evaluate the same math. Sigmoid, SiLU and
//! softplus use a branch-free `exp` (and softplus a branch-free `log1p`) that vectorise; tanh uses
//! `libm`.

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

/// `ln(1 + y)` for `y ∈ [0, 1]`, ≈1 ulp, branch-free. `u = 1 + y` is split as `2^e·m` with
/// `m ∈ [√½, √2)`, `ln m` comes from the Cephes `logf` minimax polynomial in `f = m − 1` (Moshier,
/// Cephes Math Library, `logf.c`), and the part of `y` that rounding `1 + y` lost,
/// `(y − (u − 1)) / u`, is added back (exact for `y` below 2⁻²⁴, where `u = 1`).
#[inline(always)]
fn log1p_unit(y: f32) -> f32 {
    // ln 2 split so that e·LN2_HI is exact (Cephes `logf.c`)
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let u = 1.0 + y;
    let bits = u.to_bits();
    // u ∈ [1, 2]: biased exponent 127 or 128, m ∈ [1, 2)
    let e = (bits >> 23) as f32 - 127.0;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let high = m > core::f32::consts::SQRT_2;
    let (m, e) = if high { (0.5 * m, e + 1.0) } else { (m, e) };
    let f = m - 1.0;
    let z = f * f;
    let mut p = 7.037_683_6e-2_f32;
    p = p * f - 1.151_461e-1;
    p = p * f + 1.167_699_9e-1;
    p = p * f - 1.242_014_1e-1;
    p = p * f + 1.424_932_3e-1;
    p = p * f - 1.666_805_8e-1;
    p = p * f + 2.000_071_5e-1;
    p = p * f - 2.499_999_4e-1;
    p = p * f + 3.333_333e-1;
    let r = p * f * z + e * LN2_LO - 0.5 * z;
    let ln_u = f + r + e * LN2_HI;
    // u − 1 is exact (Sterbenz), so is y − (u − 1)
    ln_u + (y - (u - 1.0)) / u
}

/// Numerically stable softplus `ln(1 + e^x) = max(x, 0) + ln(1 + e^{−|x|})`; never overflows and
/// keeps full precision for very negative `x` (where it equals `e^x`, down to `e^{−87}`: below
/// that it returns `e^{−87}` ≈ 1.6e-38). Branch-free (the clamped `exp` above and
/// [`log1p_unit`]), so slice loops over it vectorise and mixed signs cost no mispredictions.
#[inline(always)]
pub fn softplus(x: f32) -> f32 {
    let m = if x > 0.0 { x } else { 0.0 };
    m + log1p_unit(exp_clamped(-x.abs()))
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
    fn softplus_is_within_a_few_ulp_of_the_exact_value() {
        let mut worst = 0.0f64;
        for i in -170_000..=170_000 {
            let x = i as f32 * 5e-4;
            let exact = softplus_f64(f64::from(x));
            let got = f64::from(softplus(x));
            worst = worst.max((got - exact).abs() / exact);
        }
        // f32 ulp = 2^-23 ≈ 1.2e-7 relative.
        assert!(worst < 2.5e-7, "worst relative error {worst:e}");
        // both sides of the split at √2, and the rounding of 1 + y for tiny y
        for x in [-0.881_373_6f32, -0.881_373_5, -16.0, -17.0, -30.0, -86.0] {
            let exact = softplus_f64(f64::from(x));
            let got = f64::from(softplus(x));
            assert!(
                (got - exact).abs() / exact < 3.6e-7,
                "{x}: {got} vs {exact}"
            );
        }
        assert!(softplus(f32::NAN).is_nan());
        assert_eq!(softplus(f32::INFINITY), f32::INFINITY);
        assert!(softplus(f32::NEG_INFINITY) < 2e-38);
        assert_eq!(softplus(20.0), 20.0);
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
