//! Scalar Gaussian-head math shared by training (the shell adds derivatives) and inference.
//!
//! * Dynamics ensembles and the reverse policy soft-bound their log-variance between a lower and
//!   an upper bound with softplus ([`soft_bound_logvar`]; Chua et al. 2018, PETS, Appendix A.1,
//!   as used by MBPO).
//! * SAC's actor hard-clamps its log-std to [[`LOG_STD_MIN`], [`LOG_STD_MAX`]] and squashes with
//!   tanh; its log-probability uses the numerically stable squash correction
//!   `log(1 − tanh(u)²) = 2 (ln 2 − u − softplus(−2u))` ([`tanh_log_det`]; the form used by
//!   OpenAI Spinning Up's SAC, `sac/core.py`), which is exact and needs no `+1e-6` fudge.

use crate::activation::{sigmoid, softplus};

/// Lower clamp of the actor's log-std: softlearning's `SCALE_DIAG_MIN_MAX = (-20, 2)`
/// (Haarnoja et al., rail-berkeley/softlearning, `softlearning/policies/gaussian_policy.py`).
pub const LOG_STD_MIN: f32 = -20.0;
/// Upper clamp of the actor's log-std (softlearning, as [`LOG_STD_MIN`]).
pub const LOG_STD_MAX: f32 = 2.0;

/// Lower soft bound of the reverse policy's log-variance (docs/design.md §1.4).
pub const REVERSE_LOGVAR_MIN: f32 = -10.0;
/// Upper soft bound of the reverse policy's log-variance (docs/design.md §1.4).
pub const REVERSE_LOGVAR_MAX: f32 = 1.0;

/// Initial value of an ensemble member's learned `max_logvar` (docs/design.md §1.2; MBPO's
/// `max_logvar` initialisation of 0.5).
pub const ENSEMBLE_MAX_LOGVAR_INIT: f32 = 0.5;
/// Initial value of an ensemble member's learned `min_logvar` (docs/design.md §1.2; MBPO: −10).
pub const ENSEMBLE_MIN_LOGVAR_INIT: f32 = -10.0;

/// `ln(2π) / 2`.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// Soft-bounds a raw log-variance between `min` and `max`:
/// `lv = max − softplus(max − raw); lv = min + softplus(lv − min)`.
///
/// The result is > `min` and ≤ `max + softplus(min − max)` (the second softplus can lift it
/// above `max` by at most that, e.g. 2.8e-5 for the ensemble's initial bounds 0.5 / −10).
#[inline(always)]
pub fn soft_bound_logvar(raw: f32, max: f32, min: f32) -> f32 {
    let lv = max - softplus(max - raw);
    min + softplus(lv - min)
}

/// The partial derivatives `(∂/∂raw, ∂/∂max, ∂/∂min)` of [`soft_bound_logvar`] (softplus' =
/// σ), for training: with `a = max − raw`, `lv = max − softplus(a)`, they are
/// `(σ(lv − min)·σ(a), σ(lv − min)·(1 − σ(a)), 1 − σ(lv − min))`. Branch-free and always
/// inlined, so that slice loops over it vectorise.
#[inline(always)]
pub fn soft_bound_logvar_grad(raw: f32, max: f32, min: f32) -> (f32, f32, f32) {
    let a = max - raw;
    let upper = max - softplus(a);
    let s_a = sigmoid(a);
    let s_b = sigmoid(upper - min);
    (s_b * s_a, s_b * (1.0 - s_a), 1.0 - s_b)
}

/// [`soft_bound_logvar`] element-wise; all slices are zipped (the shortest length wins). Always
/// inlined, so that the shell's runtime-dispatched kernel (`shell/src/nn/backend/vmath.rs`)
/// vectorises it.
#[inline(always)]
pub fn soft_bound_logvar_into(raw: &[f32], max: &[f32], min: &[f32], out: &mut [f32]) {
    for (((o, &r), &hi), &lo) in out.iter_mut().zip(raw).zip(max).zip(min) {
        *o = soft_bound_logvar(r, hi, lo);
    }
}

/// Clamps a log-std to [[`LOG_STD_MIN`], [`LOG_STD_MAX`]] (NaN stays NaN).
#[inline]
pub fn clamp_log_std(x: f32) -> f32 {
    x.clamp(LOG_STD_MIN, LOG_STD_MAX)
}

/// Standard deviation from a log-variance: `exp(lv / 2)`.
#[inline]
pub fn std_from_logvar(logvar: f32) -> f32 {
    libm::expf(0.5 * logvar)
}

/// Log-density of `N(mean, exp(log_std)²)` at `x` (one dimension).
#[inline]
pub fn normal_log_pdf(x: f32, mean: f32, log_std: f32) -> f32 {
    let z = (x - mean) * libm::expf(-log_std);
    -0.5 * z * z - log_std - HALF_LN_2PI
}

/// `log(1 − tanh(u)²)` in the stable form `2 (ln 2 − u − softplus(−2u))`.
#[inline]
pub fn tanh_log_det(u: f32) -> f32 {
    2.0 * (core::f32::consts::LN_2 - u - softplus(-2.0 * u))
}

/// Log-probability of the squashed action `a = tanh(u)` under the tanh-Gaussian with
/// pre-squash `mean`, `log_std` (already clamped):
/// `Σ_i [log N(u_i; mean_i, σ_i) − log(1 − tanh(u_i)²)]`. Slices are zipped.
pub fn tanh_gaussian_log_prob(u: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    u.iter()
        .zip(mean)
        .zip(log_std)
        .map(|((&u, &m), &ls)| normal_log_pdf(u, m, ls) - tanh_log_det(u))
        .sum()
}

/// Reparameterised tanh-Gaussian sample: with `u = mean + exp(log_std)·eps`, writes
/// `action[i] = tanh(u_i)` and returns the log-probability of the action (as
/// [`tanh_gaussian_log_prob`], using `(u − mean)/σ = eps`). Slices are zipped.
pub fn tanh_gaussian_sample_into(
    mean: &[f32],
    log_std: &[f32],
    eps: &[f32],
    action: &mut [f32],
) -> f32 {
    let mut logp = 0.0;
    for (((a, &m), &ls), &e) in action.iter_mut().zip(mean).zip(log_std).zip(eps) {
        let u = m + libm::expf(ls) * e;
        *a = libm::tanhf(u);
        logp += -0.5 * e * e - ls - HALF_LN_2PI - tanh_log_det(u);
    }
    logp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn soft_bound_stays_inside_and_is_near_identity_in_the_middle() {
        for raw in [-1e6f32, -50.0, -10.0, -3.0, 0.0, 0.4, 3.0, 1e6] {
            let lv = soft_bound_logvar(raw, 0.5, -10.0);
            // The composition is a soft bound: it can exceed `max` by softplus(min − max)
            // (e^{−10.5} ≈ 2.8e-5 here), never more.
            assert!((-10.0..=0.5 + 3e-5).contains(&lv), "{raw} -> {lv}");
        }
        assert!((soft_bound_logvar(-4.0, 0.5, -10.0) - -4.0).abs() < 0.02);
        // Reference value: computed with numpy in f64 (max=1, min=-10, raw=0.3).
        let sp = |x: f64| (1.0 + x.exp()).ln();
        let lv = 1.0 - sp(1.0 - 0.3);
        let want = -10.0 + sp(lv + 10.0);
        assert!((f64::from(soft_bound_logvar(0.3, 1.0, -10.0)) - want).abs() < 1e-6);
    }

    #[test]
    fn clamp_log_std_bounds() {
        assert_eq!(clamp_log_std(-30.0), LOG_STD_MIN);
        assert_eq!(clamp_log_std(5.0), LOG_STD_MAX);
        assert_eq!(clamp_log_std(0.3), 0.3);
    }

    #[test]
    fn stable_squash_matches_naive_form() {
        for u in [-3.0f32, -1.0, -0.1, 0.0, 0.5, 2.0] {
            let t = libm::tanh(f64::from(u));
            let naive = (1.0 - t * t).ln();
            assert!((f64::from(tanh_log_det(u)) - naive).abs() < 1e-5, "{u}");
        }
        // Stays finite where the naive form hits log(0).
        assert!(tanh_log_det(50.0).is_finite());
    }

    #[test]
    fn sample_log_prob_agrees_with_density() {
        let mean = [0.3f32, -0.7];
        let log_std = [-0.5f32, 0.2];
        let eps = [0.8f32, -1.1];
        let mut a = [0.0f32; 2];
        let lp = tanh_gaussian_sample_into(&mean, &log_std, &eps, &mut a);
        let u: [f32; 2] = core::array::from_fn(|i| mean[i] + libm::expf(log_std[i]) * eps[i]);
        assert!((lp - tanh_gaussian_log_prob(&u, &mean, &log_std)).abs() < 1e-5);
        assert!((a[0] - libm::tanhf(u[0])).abs() < 1e-7);
    }
}
