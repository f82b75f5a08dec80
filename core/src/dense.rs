//! Dense-layer kernel over weights stored as little-endian f32 bytes (any alignment).
//!
//! `y[o] = act(b[o] + Σ_i W[o][i] · x[i])` with W row-major `[out][in]`. The dot product runs
//! over contiguous 32-byte chunks (8 floats) into 8 lane accumulators, four rows at a time so
//! each chunk of x is loaded once per block; LLVM emits unaligned packed loads and packed
//! multiply/adds; the remainder is summed scalar. The summation order is fixed: lane k
//! accumulates inputs `i ≡ k (mod 8)` of the full chunks, lanes are combined
//! ((0+4)+(2+6))+((1+5)+(3+7)), then the tail in order.

use crate::activation::Activation;

/// Floats per chunk of the dot product.
const LANES: usize = 8;
/// Bytes per chunk.
const CHUNK: usize = 4 * LANES;
/// Rows computed together (they share each loaded chunk of `x`).
const ROWS: usize = 4;

#[inline(always)]
fn le(b: &[u8; 4]) -> f32 {
    f32::from_le_bytes(*b)
}

#[inline(always)]
fn reduce(acc: &[f32; LANES]) -> f32 {
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]))
}

#[inline(always)]
fn fma_chunk(acc: &mut [f32; LANES], w: &[u8; CHUNK], x: &[f32; LANES]) {
    let (w4, _) = w.as_chunks::<4>();
    for k in 0..LANES {
        acc[k] += le(&w4[k]) * x[k];
    }
}

/// Dot product of a row of little-endian f32 bytes (`4·x.len()` bytes) with `x`.
#[inline(always)]
pub(crate) fn dot_le(row: &[u8], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (rows, row_tail) = row.as_chunks::<CHUNK>();
    let (xs, x_tail) = x.as_chunks::<LANES>();
    for (r, xc) in rows.iter().zip(xs) {
        fma_chunk(&mut acc, r, xc);
    }
    let mut sum = reduce(&acc);
    let (tail4, _) = row_tail.as_chunks::<4>();
    for (r, &xv) in tail4.iter().zip(x_tail) {
        sum += le(r) * xv;
    }
    sum
}

/// One dense layer: `weight` holds `out.len() × x.len()` f32 (LE bytes, row-major), `bias`
/// `out.len()` f32. The caller guarantees the byte lengths (checked by the blob parser).
/// Rows are processed [`ROWS`] at a time so that each chunk of `x` is loaded once per block;
/// every row's summation order is the one of [`dot_le`].
#[inline]
pub(crate) fn dense_into(weight: &[u8], bias: &[u8], x: &[f32], out: &mut [f32], act: Activation) {
    let n_in = x.len();
    let row_bytes = 4 * n_in;
    let (xs, x_tail) = x.as_chunks::<LANES>();
    let full = xs.len() * CHUNK;
    let (bias4, _) = bias.as_chunks::<4>();
    let mut o = 0;
    if row_bytes > 0 {
        for (block, outs) in weight
            .chunks_exact(ROWS * row_bytes)
            .zip(out.chunks_exact_mut(ROWS))
        {
            let mut acc = [[0.0f32; LANES]; ROWS];
            let rows: [&[u8]; ROWS] =
                core::array::from_fn(|r| &block[r * row_bytes..(r + 1) * row_bytes]);
            let chunks: [&[[u8; CHUNK]]; ROWS] =
                core::array::from_fn(|r| rows[r][..full].as_chunks::<CHUNK>().0);
            for (j, xc) in xs.iter().enumerate() {
                for r in 0..ROWS {
                    fma_chunk(&mut acc[r], &chunks[r][j], xc);
                }
            }
            for r in 0..ROWS {
                let mut sum = reduce(&acc[r]);
                let (tail4, _) = rows[r][full..].as_chunks::<4>();
                for (w, &xv) in tail4.iter().zip(x_tail) {
                    sum += le(w) * xv;
                }
                outs[r] = sum + bias4.get(o + r).map_or(0.0, le);
            }
            o += ROWS;
        }
    }
    for (k, slot) in out.iter_mut().enumerate().skip(o) {
        let row = weight
            .get(k * row_bytes..(k + 1) * row_bytes)
            .unwrap_or(&[]);
        *slot = dot_le(row, x) + bias4.get(k).map_or(0.0, le);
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
    fn blocked_rows_match_single_rows() {
        let w: [f32; 400] = core::array::from_fn(|i| ((i * 7919) % 101) as f32 / 50.0 - 1.0);
        let mut wb = [0u8; 1600];
        le(&w, &mut wb);
        let b: [f32; 20] = core::array::from_fn(|i| i as f32 * 0.01);
        let mut bb = [0u8; 80];
        le(&b, &mut bb);
        let x: [f32; 20] = core::array::from_fn(|i| (i as f32 * 0.3).cos());
        for n_out in 0..10 {
            for n_in in 0..20 {
                let mut out = [0.0f32; 10];
                dense_into(
                    &wb[..4 * n_in * n_out],
                    &bb[..4 * n_out],
                    &x[..n_in],
                    &mut out[..n_out],
                    Activation::Identity,
                );
                for o in 0..n_out {
                    let want = dot_le(&wb[4 * n_in * o..4 * n_in * (o + 1)], &x[..n_in]) + b[o];
                    assert_eq!(
                        out[o].to_bits(),
                        want.to_bits(),
                        "out {n_out} in {n_in} row {o}"
                    );
                }
            }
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
