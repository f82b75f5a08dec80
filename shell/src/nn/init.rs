//! Parameter initialisation matching PyTorch's `nn.Linear` defaults.
//!
//! `nn.Linear.reset_parameters` (torch/nn/modules/linear.py) draws the weight with
//! `kaiming_uniform_(a=√5)`: gain `√(2/(1+a²)) = √(1/3)`, bound `gain·√3/√fan_in = 1/√fan_in`;
//! and the bias from `U(−1/√fan_in, 1/√fan_in)`. Both are therefore `U(−1/√in, 1/√in)`.

use rand::Rng;

use super::scalar::Scalar;

/// The half-width `1/√fan_in` of PyTorch's default `nn.Linear` initialisation.
pub fn linear_bound(fan_in: usize) -> f64 {
    if fan_in == 0 {
        0.0
    } else {
        1.0 / (fan_in as f64).sqrt()
    }
}

/// Fills `values` with draws from `U(−bound, bound)`.
pub fn fill_uniform<T: Scalar, R: Rng + ?Sized>(values: &mut [T], bound: f64, rng: &mut R) {
    for v in values {
        *v = T::from_f64(rng.random_range(-bound..=bound));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn draws_fill_the_pytorch_interval() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let mut w = vec![0.0f64; 20_000];
        let bound = linear_bound(16);
        assert_eq!(bound, 0.25);
        fill_uniform(&mut w, bound, &mut rng);
        let (lo, hi) = w
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
        assert!(lo >= -0.25 && hi <= 0.25 && lo < -0.249 && hi > 0.249);
        // variance of U(−b, b) is b²/3
        let var = w.iter().map(|x| x * x).sum::<f64>() / w.len() as f64;
        assert!((var - 0.25f64.powi(2) / 3.0).abs() < 1e-3);
    }
}
