//! Dense-layer kernel over weights stored as little-endian f32 bytes (any alignment).
//!
//! `y[o] = act(b[o] + Σ_i W[o][i] · x[i])` with W row-major `[out][in]`. The dot product runs
//! over contiguous 32-byte chunks (8 floats) into 8 independent accumulators, so LLVM emits
//! unaligned vector loads and packed multiply-adds; the remainder is summed scalar. The
//! summation order is therefore fixed: lane k accumulates inputs `i ≡ k (mod 8)` of the full
//! chunks, lanes are combined pairwise ((0+4)+(2+6))+((1+5)+(3+7)), then the tail in order.

use crate::activation::Activation;

/// Floats per chunk of the dot product.
const LANES: usize = 8;

/// Dot product of a row of little-endian f32 bytes (`4·x.len()` bytes) with `x`.
#[inline(always)]
pub(crate) fn dot_le(row: &[u8], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let rows = row.chunks_exact(4 * LANES);
    let xs = x.chunks_exact(LANES);
    let (row_tail, x_tail) = (rows.remainder(), xs.remainder());
    for (r, xc) in rows.zip(xs) {
        for k in 0..LANES {
            let w = f32::from_le_bytes([r[4 * k], r[4 * k + 1], r[4 * k + 2], r[4 * k + 3]]);
            acc[k] += w * xc[k];
        }
    }
    let mut sum = ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]));
    for (r, &xv) in row_tail.chunks_exact(4).zip(x_tail) {
        sum += f32::from_le_bytes([r[0], r[1], r[2], r[3]]) * xv;
    }
    sum
}

/// One dense layer: `weight` holds `out.len() × x.len()` f32 (LE bytes, row-major), `bias`
/// `out.len()` f32. The caller guarantees the byte lengths (checked by the blob parser).
#[inline]
pub(crate) fn dense_into(weight: &[u8], bias: &[u8], x: &[f32], out: &mut [f32], act: Activation) {
    let row_bytes = 4 * x.len();
    for ((o, row), b) in out
        .iter_mut()
        .zip(weight.chunks_exact(row_bytes))
        .zip(bias.chunks_exact(4))
    {
        *o = dot_le(row, x) + f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    act.apply_in_place(out);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn le(xs: &[f32], out: &mut [u8]) {
        for (c, x) in out.chunks_exact_mut(4).zip(xs) {
            c.copy_from_slice(&x.to_le_bytes());
        }
    }

    #[test]
    fn dot_matches_naive_for_all_tail_lengths() {
        for n in 0..40 {
            let x: [f32; 40] = core::array::from_fn(|i| (i as f32 * 0.37).sin());
            let w: [f32; 40] = core::array::from_fn(|i| (i as f32 * 0.11).cos());
            let mut bytes = [0u8; 160];
            le(&w, &mut bytes);
            let naive: f64 = (0..n).map(|i| f64::from(w[i]) * f64::from(x[i])).sum();
            let got = dot_le(&bytes[..4 * n], &x[..n]);
            assert!((f64::from(got) - naive).abs() < 1e-5, "n={n}");
        }
    }

    #[test]
    fn dense_relu_layer() {
        // W = [[1, 2], [-3, 4], [0.5, 0]], b = [0, 1, -2], x = [1, -1]
        let mut wb = [0u8; 24];
        le(&[1.0, 2.0, -3.0, 4.0, 0.5, 0.0], &mut wb);
        let mut bb = [0u8; 12];
        le(&[0.0, 1.0, -2.0], &mut bb);
        let mut out = [0.0f32; 3];
        dense_into(&wb, &bb, &[1.0, -1.0], &mut out, Activation::Relu);
        assert_eq!(out, [0.0, 0.0, 0.0]);
        dense_into(&wb, &bb, &[1.0, -1.0], &mut out, Activation::Identity);
        assert_eq!(out, [-1.0, -6.0, -1.5]);
    }
}
