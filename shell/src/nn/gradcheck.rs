//! Finite-difference gradient checks (tests only), in f64.

/// Central-difference step: balances truncation error O(h²) against rounding O(ε/h) in f64.
const STEP: f64 = 1e-6;
/// Gradients below this magnitude are compared absolutely (the rounding floor of the difference
/// quotient for O(1) losses is ~1e-10, far below it).
const FLOOR: f64 = 1e-4;
/// The acceptance bound of issue 4.
pub const MAX_REL_ERR: f64 = 1e-4;

/// Relative error between an analytic and a numeric derivative, with an absolute floor.
pub fn rel_err(analytic: f64, numeric: f64) -> f64 {
    (analytic - numeric).abs() / analytic.abs().max(numeric.abs()).max(FLOOR)
}

/// Compares `analytic` to the central difference of `loss` at `x`, element by element, and
/// returns the worst relative error.
pub fn max_grad_err(x: &[f64], analytic: &[f64], mut loss: impl FnMut(&[f64]) -> f64) -> f64 {
    assert_eq!(x.len(), analytic.len());
    let mut probe = x.to_vec();
    let mut worst = 0.0f64;
    for i in 0..x.len() {
        probe[i] = x[i] + STEP;
        let up = loss(&probe);
        probe[i] = x[i] - STEP;
        let down = loss(&probe);
        probe[i] = x[i];
        let numeric = (up - down) / (2.0 * STEP);
        worst = worst.max(rel_err(analytic[i], numeric));
    }
    worst
}

/// Panics with `what` if the worst relative error exceeds [`MAX_REL_ERR`].
pub fn assert_grad_close(what: &str, x: &[f64], analytic: &[f64], loss: impl FnMut(&[f64]) -> f64) {
    let err = max_grad_err(x, analytic, loss);
    assert!(
        err <= MAX_REL_ERR,
        "{what}: gradient relative error {err:e} > {MAX_REL_ERR:e}"
    );
}
