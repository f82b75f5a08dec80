//! W2 against independent estimates (1-D quantile formula, Monte-Carlo with sorted samples,
//! full-covariance agreement) and proptest properties.

use dembpo_core::random::fill_standard_normal;
use dembpo_core::w2::{w2_diag, w2_full, w2_squared_diag, w2_squared_full};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use proptest::prelude::*;
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// erf⁻¹ by Newton's method on libm's erf (independent of anything in the crate).
fn erfinv(y: f64) -> f64 {
    let mut x = 0.0f64;
    for _ in 0..100 {
        let f = libm::erf(x) - y;
        let d = 2.0 / core::f64::consts::PI.sqrt() * (-x * x).exp();
        let step = f / d;
        x -= step;
        if step.abs() < 1e-15 {
            break;
        }
    }
    x
}

/// Quantile function of N(μ, σ²).
fn normal_quantile(u: f64, mu: f64, sigma: f64) -> f64 {
    mu + sigma * core::f64::consts::SQRT_2 * erfinv(2.0 * u - 1.0)
}

/// W2² = ∫₀¹ (F_a⁻¹(u) − F_b⁻¹(u))² du by the midpoint rule.
fn quantile_w2_squared(ma: f64, sa: f64, mb: f64, sb: f64) -> f64 {
    let n = 20_000;
    (0..n)
        .map(|i| {
            let u = (i as f64 + 0.5) / n as f64;
            (normal_quantile(u, ma, sa) - normal_quantile(u, mb, sb)).powi(2)
        })
        .sum::<f64>()
        / n as f64
}

#[test]
fn one_dimensional_quantile_formula() {
    for &(ma, sa, mb, sb) in &[
        (0.0, 1.0, 0.0, 1.0),
        (0.3, 0.5, -1.2, 2.0),
        (5.0, 0.1, 4.0, 0.1),
    ] {
        let closed = f64::from(
            w2_squared_diag(&[ma as f32], &[sa as f32], &[mb as f32], &[sb as f32]).unwrap(),
        );
        let quad = quantile_w2_squared(ma, sa, mb, sb);
        // The midpoint rule misses a little of the tails' contribution to (σa − σb)² only.
        assert!(
            (closed - quad).abs() < 2e-3 * (1.0 + closed),
            "{closed} vs {quad}"
        );
    }
}

#[test]
fn monte_carlo_with_sorted_samples_diagonal() {
    // For diagonal Gaussians the optimal coupling is coordinate-wise, so W2² is the sum over
    // dimensions of the 1-D W2² — each estimated by matching sorted samples.
    let mu_a = [0.0f32, 1.0, -0.5];
    let sd_a = [1.0f32, 0.3, 2.0];
    let mu_b = [0.5f32, 1.0, 0.5];
    let sd_b = [1.5f32, 0.3, 0.5];
    let n = 200_000;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    let mut za = vec![0f32; n];
    let mut zb = vec![0f32; n];
    let mut est = 0.0f64;
    for d in 0..3 {
        fill_standard_normal(&mut rng, &mut za);
        fill_standard_normal(&mut rng, &mut zb);
        let mut xa: Vec<f64> = za
            .iter()
            .map(|&z| f64::from(mu_a[d] + sd_a[d] * z))
            .collect();
        let mut xb: Vec<f64> = zb
            .iter()
            .map(|&z| f64::from(mu_b[d] + sd_b[d] * z))
            .collect();
        xa.sort_by(f64::total_cmp);
        xb.sort_by(f64::total_cmp);
        est += xa
            .iter()
            .zip(&xb)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            / n as f64;
    }
    let closed = f64::from(w2_squared_diag(&mu_a, &sd_a, &mu_b, &sd_b).unwrap());
    assert!(
        (closed - est).abs() < 0.02 * closed,
        "closed {closed}, Monte-Carlo {est}"
    );
}

fn diag_full(mu: &[f32; 3], sd: &[f32; 3]) -> (SVector<f64, 3>, SMatrix<f64, 3, 3>) {
    let m = Vector3::new(f64::from(mu[0]), f64::from(mu[1]), f64::from(mu[2]));
    let v = Vector3::new(
        f64::from(sd[0]).powi(2),
        f64::from(sd[1]).powi(2),
        f64::from(sd[2]).powi(2),
    );
    (m, Matrix3::from_diagonal(&v))
}

fn spd(entries: [f64; 9], ridge: f64) -> SMatrix<f64, 3, 3> {
    let a = Matrix3::from_row_slice(&entries);
    a * a.transpose() + Matrix3::identity() * ridge
}

prop_compose! {
    fn gaussian3()(mu in prop::array::uniform3(-5.0f32..5.0), sd in prop::array::uniform3(0.0f32..3.0))
        -> ([f32; 3], [f32; 3]) { (mu, sd) }
}

proptest! {
    #[test]
    fn diagonal_agrees_with_full_covariance((ma, sa) in gaussian3(), (mb, sb) in gaussian3()) {
        let diag = f64::from(w2_squared_diag(&ma, &sa, &mb, &sb).unwrap());
        let (mua, ca) = diag_full(&ma, &sa);
        let (mub, cb) = diag_full(&mb, &sb);
        let full = w2_squared_full(&mua, &ca, &mub, &cb).unwrap();
        prop_assert!((diag - full).abs() < 1e-4 * (1.0 + diag), "{} vs {}", diag, full);
    }

    #[test]
    fn symmetric((ma, sa) in gaussian3(), (mb, sb) in gaussian3()) {
        prop_assert_eq!(w2_diag(&ma, &sa, &mb, &sb).unwrap(), w2_diag(&mb, &sb, &ma, &sa).unwrap());
    }

    #[test]
    fn zero_on_identical((ma, sa) in gaussian3()) {
        prop_assert_eq!(w2_diag(&ma, &sa, &ma, &sa).unwrap(), 0.0);
    }

    #[test]
    fn triangle_inequality((ma, sa) in gaussian3(), (mb, sb) in gaussian3(), (mc, sc) in gaussian3()) {
        let ab = w2_diag(&ma, &sa, &mb, &sb).unwrap();
        let bc = w2_diag(&mb, &sb, &mc, &sc).unwrap();
        let ac = w2_diag(&ma, &sa, &mc, &sc).unwrap();
        prop_assert!(ac <= ab + bc + 1e-4 * (1.0 + ac), "{} > {} + {}", ac, ab, bc);
    }

    #[test]
    fn at_least_the_mean_distance((ma, sa) in gaussian3(), (mb, sb) in gaussian3()) {
        let w = w2_diag(&ma, &sa, &mb, &sb).unwrap();
        let dmu = ma.iter().zip(&mb).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt();
        prop_assert!(w >= dmu * (1.0 - 1e-6));
    }

    #[test]
    fn full_covariance_properties(
        ea in prop::array::uniform9(-1.0f64..1.0), eb in prop::array::uniform9(-1.0f64..1.0),
        ec in prop::array::uniform9(-1.0f64..1.0),
        ma in prop::array::uniform3(-2.0f64..2.0), mb in prop::array::uniform3(-2.0f64..2.0),
        mc in prop::array::uniform3(-2.0f64..2.0),
    ) {
        let (ca, cb, cc) = (spd(ea, 0.1), spd(eb, 0.1), spd(ec, 0.1));
        let (ma, mb, mc) = (Vector3::from(ma), Vector3::from(mb), Vector3::from(mc));
        let ab = w2_full(&ma, &ca, &mb, &cb).unwrap();
        let ba = w2_full(&mb, &cb, &ma, &ca).unwrap();
        prop_assert!((ab - ba).abs() < 1e-6 * (1.0 + ab));
        prop_assert!(w2_full(&ma, &ca, &ma, &ca).unwrap() < 1e-5);
        let bc = w2_full(&mb, &cb, &mc, &cc).unwrap();
        let ac = w2_full(&ma, &ca, &mc, &cc).unwrap();
        prop_assert!(ac <= ab + bc + 1e-6);
        prop_assert!(ab >= (ma - mb).norm() - 1e-9);
    }
}
