//! Vectorisable slice kernels for the core's element-wise functions.
//!
//! The per-value math is the core's (`dembpo_core::activation::sigmoid`: a branch-free clamped
//! `exp`, so training and deployment compute identical SiLU values; the soft log-variance bound
//! and its derivatives); these kernels only arrange it into slice loops that the compiler turns
//! into AVX-512/AVX2 code, selected at run time.

use dembpo_core::activation::sigmoid;
use dembpo_core::gaussian::{soft_bound_logvar_grad, soft_bound_logvar_into};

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

#[inline(always)]
fn soft_bound_body(raw: &[f32], max: &[f32], min: &[f32], out: &mut [f32]) {
    soft_bound_logvar_into(raw, max, min, out);
}

#[inline(always)]
fn soft_bound_grad_body(
    raw: &[f32],
    max: &[f32],
    min: &[f32],
    d_raw: &mut [f32],
    d_max: &mut [f32],
    d_min: &mut [f32],
) {
    let n = raw.len().min(max.len()).min(min.len());
    let (d_raw, d_max, d_min) = (&mut d_raw[..n], &mut d_max[..n], &mut d_min[..n]);
    for i in 0..n {
        (d_raw[i], d_max[i], d_min[i]) = soft_bound_logvar_grad(raw[i], max[i], min[i]);
    }
}

dispatch!(silu_train_in_place_f32, silu_train_body, (values: &mut [f32], aux: &mut [f32]));
dispatch!(silu_in_place_f32, silu_body, (values: &mut [f32]));
dispatch!(
    silu_backward_in_place_f32,
    silu_backward_body,
    (grad: &mut [f32], outputs: &[f32], aux: &[f32])
);
dispatch!(
    soft_bound_logvar_f32,
    soft_bound_body,
    (raw: &[f32], max: &[f32], min: &[f32], out: &mut [f32])
);
dispatch!(
    soft_bound_logvar_grad_f32,
    soft_bound_grad_body,
    (
        raw: &[f32],
        max: &[f32],
        min: &[f32],
        d_raw: &mut [f32],
        d_max: &mut [f32],
        d_min: &mut [f32]
    )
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

    /// The vectorised bound and its derivatives give the core's scalar values bit for bit
    /// (over lengths that leave every kind of remainder).
    #[test]
    fn soft_bound_kernels_equal_the_core_bit_for_bit() {
        for n in [0, 1, 5, 15, 16, 17, 240, 1001] {
            let raw: Vec<f32> = (0..n)
                .map(|i| ((i as f32) * 0.37).sin() * 14.0 - 3.0)
                .collect();
            let max: Vec<f32> = (0..n).map(|i| 0.5 - 0.01 * (i % 7) as f32).collect();
            let min: Vec<f32> = (0..n).map(|i| -10.0 + 0.02 * (i % 5) as f32).collect();
            let mut v = vec![0.0; n];
            soft_bound_logvar_f32(&raw, &max, &min, &mut v);
            let (mut a, mut b, mut c) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            soft_bound_logvar_grad_f32(&raw, &max, &min, &mut a, &mut b, &mut c);
            for i in 0..n {
                let want = dembpo_core::gaussian::soft_bound_logvar(raw[i], max[i], min[i]);
                assert_eq!(v[i].to_bits(), want.to_bits(), "bound at {i} of {n}");
                let (g0, g1, g2) = soft_bound_logvar_grad(raw[i], max[i], min[i]);
                assert_eq!(
                    [a[i], b[i], c[i]].map(f32::to_bits),
                    [g0, g1, g2].map(f32::to_bits),
                    "derivatives at {i} of {n}"
                );
            }
        }
    }
}
