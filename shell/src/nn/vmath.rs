//! Vectorisable slice kernels for the core's element-wise functions.
//!
//! The core defines sigmoid and SiLU per scalar with `libm::expf` (`dembpo_core::activation`);
//! evaluated element by element that costs ~10 ns per value, which alone is more than PyTorch's
//! whole ensemble step (measured: 41% of a 36 ms E=7 step, 95% of the 100 000-state forward;
//! `benches/RESULTS.md`). These kernels evaluate the *same functions* — `σ(x) = 1/(1 + e^{−x})`,
//! `silu(x) = x·σ(x)` — with a branch-free `exp` that the compiler turns into AVX-512/AVX2 code,
//! selected at run time. They agree with the core's scalar functions to a few ulp (tested below);
//! the core can adopt them verbatim (`no_std`, no dependencies) to serve its own batched
//! inference, after which this file goes.

/// `e^x` for `x` clamped to [−87, 88] (so `2ⁿ` stays a normal f32), ≈1 ulp: Cody–Waite
/// reduction `x = n·ln2 + r`, then the Cephes `expf` minimax polynomial on |r| ≤ ln2/2
/// (Moshier, Cephes Math Library, `expf.c`).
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
    // t's mantissa holds ROUND + n exactly, so the integer n is a difference of bit patterns
    // (an integer subtraction that vectorises, unlike a saturating float→int cast);
    // n ∈ [−126, 127] makes the biased exponent n + 127 lie in [1, 254]
    let n_int = t.to_bits().wrapping_sub(ROUND.to_bits());
    let scale = f32::from_bits(n_int.wrapping_add(127) << 23);
    er * scale
}

/// Below this, σ(x) < 1.7e-38 is flushed to 0 (as the core's `e^x/(1 + e^x)` underflows), so
/// that `silu(x) = x·σ(x)` stays 0 for huge negative `x` instead of `x·e^{−88}`.
const SIGMOID_ZERO_BELOW: f32 = -87.0;

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    let s = 1.0 / (1.0 + exp_clamped(-x));
    if x < SIGMOID_ZERO_BELOW { 0.0 } else { s }
}

macro_rules! dispatch {
    ($name:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        pub fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx512f") {
                    #[target_feature(enable = "avx512f")]
                    fn avx512($($arg: $ty),*) {
                        $body($($arg),*)
                    }
                    // SAFETY: the CPU supports AVX-512F (checked just above).
                    return unsafe { avx512($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    #[target_feature(enable = "avx2,fma")]
                    fn avx2($($arg: $ty),*) {
                        $body($($arg),*)
                    }
                    // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}

#[inline(always)]
fn silu_train_body(values: &mut [f32], aux: &mut [f32]) {
    for (v, s) in values.iter_mut().zip(aux.iter_mut()) {
        *s = sigmoid(*v);
        *v *= *s;
    }
}

#[inline(always)]
fn silu_body(values: &mut [f32]) {
    for v in values.iter_mut() {
        *v *= sigmoid(*v);
    }
}

#[inline(always)]
fn silu_backward_body(grad: &mut [f32], outputs: &[f32], aux: &[f32]) {
    for ((g, h), s) in grad.iter_mut().zip(outputs).zip(aux) {
        *g *= *s + *h * (1.0 - *s);
    }
}

dispatch!(silu_train_in_place_f32, silu_train_body, (values: &mut [f32], aux: &mut [f32]));
dispatch!(silu_in_place_f32, silu_body, (values: &mut [f32]));
dispatch!(
    silu_backward_in_place_f32,
    silu_backward_body,
    (grad: &mut [f32], outputs: &[f32], aux: &[f32])
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_and_silu_match_the_core() {
        let mut worst_rel = 0.0f64;
        let mut xs: Vec<f32> = (-200_000..=200_000).map(|i| i as f32 * 5e-4).collect();
        xs.extend([-1e30, -104.0, -88.5, -87.0, 87.0, 88.5, 1e30, 0.0, -0.0]);
        let mut silu = xs.clone();
        let mut s = vec![0.0; xs.len()];
        silu_train_in_place_f32(&mut silu, &mut s);
        let mut silu2 = xs.clone();
        silu_in_place_f32(&mut silu2);
        for ((x, s), (y, y2)) in xs.iter().zip(&s).zip(silu.iter().zip(&silu2)) {
            let want_s = dembpo_core::activation::sigmoid(*x);
            let want_y = dembpo_core::activation::silu(*x);
            assert_eq!(y, y2);
            // relative where the value is a normal float, absolute below (e^{−87} ≈ 1.6e-38)
            let rel = |got: f32, want: f32| {
                f64::from((got - want).abs()) / f64::from(want.abs()).max(1e-30)
            };
            if want_s.abs() > 1e-36 {
                worst_rel = worst_rel.max(rel(*s, want_s));
            } else {
                assert!(s.abs() < 1e-36);
            }
            if want_y.abs() > 1e-30 {
                worst_rel = worst_rel.max(rel(*y, want_y));
            } else {
                assert!(y.abs() < 1e-30, "silu({x}) = {y}");
            }
        }
        assert!(worst_rel < 1e-6, "worst relative error {worst_rel:e}");
    }
}
