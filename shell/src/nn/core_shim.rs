//! TODO(core): stand-ins for `dembpo_core::activation::{sigmoid, softplus, softplus_f64}` until
//! the core commits them; delete this file and call the core directly then.

pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

pub fn softplus_f64(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// TODO(core): `W2²` between diagonal Gaussians, `Σ (μa−μb)² + (σa−σb)²`.
pub fn w2_squared_diag(mean_a: &[f32], std_a: &[f32], mean_b: &[f32], std_b: &[f32]) -> f32 {
    let mut acc = 0.0;
    for i in 0..mean_a.len() {
        acc += (mean_a[i] - mean_b[i]).powi(2) + (std_a[i] - std_b[i]).powi(2);
    }
    acc
}

/// TODO(core): `ln(1 − tanh²u) = 2(ln 2 − u − softplus(−2u))`.
pub fn log_one_minus_tanh_sq(u: f32) -> f32 {
    2.0 * (core::f32::consts::LN_2 - u - softplus(-2.0 * u))
}

/// TODO(core): SAC's log-std clamp (Haarnoja et al. 2018 reference code; SB3 `LOG_STD_MIN/MAX`).
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;
