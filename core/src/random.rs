//! Random draws used by inference and rollout selection, from any [`rand_core::RngCore`]
//! (the project seeds a `rand_xoshiro::Xoshiro256PlusPlus` for every random choice).
//!
//! * Uniform floats use the top 53 bits of one `next_u64` (the standard double construction,
//!   e.g. Vigna's notes on xoshiro: `(x >> 11) * 2^-53`).
//! * Uniform indices use Lemire's multiply-and-reject method (D. Lemire, "Fast Random Integer
//!   Generation in an Interval", ACM TOMACS 2019), so they are exactly uniform.
//! * Standard normals use the Box–Muller transform (Box & Muller 1958) in f64 through libm:
//!   `z0 = √(−2 ln u1) cos(2π u2)`, `z1 = √(−2 ln u1) sin(2π u2)` with `u1 ∈ (0, 1]`,
//!   `u2 ∈ [0, 1)`. [`standard_normal`] returns `z0` only (two `next_u64` per value);
//!   [`fill_standard_normal`] uses both values of each pair.

use rand_core::RngCore;

/// 2^-53.
const TWO_POW_M53: f64 = 1.0 / (1u64 << 53) as f64;

/// Uniform in `[0, 1)`.
#[inline]
pub fn uniform01<R: RngCore + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * TWO_POW_M53
}

/// Uniform in `(0, 1]` (safe to take the logarithm of).
#[inline]
pub fn uniform_open01<R: RngCore + ?Sized>(rng: &mut R) -> f64 {
    ((rng.next_u64() >> 11) + 1) as f64 * TWO_POW_M53
}

/// Uniform integer in `0..n`; returns 0 when `n == 0`.
#[inline]
pub fn uniform_index<R: RngCore + ?Sized>(rng: &mut R, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    let n = n as u64;
    let mut m = u128::from(rng.next_u64()) * u128::from(n);
    let mut low = m as u64;
    if low < n {
        let threshold = n.wrapping_neg() % n;
        while low < threshold {
            m = u128::from(rng.next_u64()) * u128::from(n);
            low = m as u64;
        }
    }
    (m >> 64) as usize
}

/// Uniform integer in `lo..=hi` (`lo` when `hi < lo`).
#[inline]
pub fn uniform_inclusive<R: RngCore + ?Sized>(rng: &mut R, lo: usize, hi: usize) -> usize {
    if hi <= lo {
        return lo;
    }
    lo + uniform_index(rng, hi - lo + 1)
}

/// A fair coin.
#[inline]
pub fn coin<R: RngCore + ?Sized>(rng: &mut R) -> bool {
    rng.next_u64() >> 63 == 1
}

fn box_muller<R: RngCore + ?Sized>(rng: &mut R) -> (f64, f64) {
    let u1 = uniform_open01(rng);
    let u2 = uniform01(rng);
    let r = libm::sqrt(-2.0 * libm::log(u1));
    let theta = 2.0 * core::f64::consts::PI * u2;
    (r * libm::cos(theta), r * libm::sin(theta))
}

/// One standard normal draw (Box–Muller cosine branch).
#[inline]
pub fn standard_normal<R: RngCore + ?Sized>(rng: &mut R) -> f32 {
    box_muller(rng).0 as f32
}

/// Fills `out` with independent standard normals, two per Box–Muller pair.
pub fn fill_standard_normal<R: RngCore + ?Sized>(rng: &mut R, out: &mut [f32]) {
    let mut chunks = out.chunks_exact_mut(2);
    for pair in &mut chunks {
        let (a, b) = box_muller(rng);
        pair[0] = a as f32;
        pair[1] = b as f32;
    }
    if let [last] = chunks.into_remainder() {
        *last = standard_normal(rng);
    }
}

/// One standard normal draw truncated to `[−bound, bound]`, by rejection (scipy's `truncnorm`
/// distribution; at `bound = 2` 95.4 % of draws are accepted). `bound` must be positive.
pub fn truncated_standard_normal<R: RngCore + ?Sized>(rng: &mut R, bound: f32) -> f32 {
    loop {
        let z = standard_normal(rng);
        if z.abs() <= bound {
            return z;
        }
    }
}

/// Fills `out` with independent standard normals truncated to `[−bound, bound]`.
pub fn fill_truncated_standard_normal<R: RngCore + ?Sized>(
    rng: &mut R,
    out: &mut [f32],
    bound: f32,
) {
    for x in out {
        *x = truncated_standard_normal(rng, bound);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn uniform_index_is_in_range_and_roughly_uniform() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut counts = [0u32; 7];
        for _ in 0..70_000 {
            counts[uniform_index(&mut rng, 7)] += 1;
        }
        for c in counts {
            assert!((9_500..10_500).contains(&c), "{counts:?}");
        }
        assert_eq!(uniform_index(&mut rng, 0), 0);
        assert_eq!(uniform_index(&mut rng, 1), 0);
        assert_eq!(uniform_inclusive(&mut rng, 3, 3), 3);
    }

    #[test]
    fn normal_moments() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let mut buf = [0f32; 20_001];
        fill_standard_normal(&mut rng, &mut buf);
        let n = buf.len() as f64;
        let mean = buf.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = buf
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.04, "{var}");
        assert!(buf.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn seeded_draws_are_reproducible() {
        let mut a = Xoshiro256PlusPlus::seed_from_u64(7);
        let mut b = Xoshiro256PlusPlus::seed_from_u64(7);
        for _ in 0..10 {
            assert_eq!(
                standard_normal(&mut a).to_bits(),
                standard_normal(&mut b).to_bits()
            );
        }
    }

    #[test]
    fn truncated_normals_stay_inside_and_keep_their_spread() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let mut z = [0.0f32; 20_000];
        fill_truncated_standard_normal(&mut rng, &mut z, 2.0);
        assert!(z.iter().all(|x| x.abs() <= 2.0));
        let n = z.len() as f64;
        let mean = z.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let var = z.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / n - mean * mean;
        // The variance of N(0, 1) truncated to ±2 is 1 − 4φ(2)/(2Φ(2) − 1) = 0.7737.
        assert!(mean.abs() < 0.02, "{mean}");
        assert!((var - 0.7737).abs() < 0.02, "{var}");
        assert!(z.iter().any(|x| x.abs() > 1.9), "the tails reach the bound");
    }
}
