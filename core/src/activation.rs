//! Element-wise activations and the scalar functions the shell shares with the core
//! (softplus, SiLU), so that training and deployment evaluate the same math.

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

/// Logistic sigmoid `1 / (1 + e^{−x})`, evaluated without overflow for large |x|:
/// with `e = e^{−|x|}`, `1 / (1 + e)` for `x ≥ 0` and `e / (1 + e)` below. Both sides share `e`,
/// so the sign only selects the numerator (no data-dependent branch, which mispredicts on the
/// mixed-sign pre-activations of a hidden layer).
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    let e = libm::expf(-libm::fabsf(x));
    let num = if x >= 0.0 { 1.0 } else { e };
    num / (1.0 + e)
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
    fn sigmoid_matches_the_two_sided_formula_bit_for_bit() {
        let two_sided = |x: f32| {
            if x >= 0.0 {
                1.0 / (1.0 + libm::expf(-x))
            } else {
                let e = libm::expf(x);
                e / (1.0 + e)
            }
        };
        let specials = [
            0.0,
            -0.0,
            1e-30,
            -1e-30,
            88.0,
            -88.0,
            104.0,
            -104.0,
            f32::INFINITY,
        ];
        for x in specials
            .into_iter()
            .chain((0..20_000).map(|i| (i as f32 - 10_000.0) * 0.013))
        {
            assert_eq!(sigmoid(x).to_bits(), two_sided(x).to_bits(), "x = {x}");
            assert_eq!(sigmoid(-x).to_bits(), two_sided(-x).to_bits(), "x = {}", -x);
        }
        assert!(sigmoid(f32::NAN).is_nan());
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
