//! Dense-layer kernel over weights stored as little-endian f32 bytes (any alignment).
//!
//! `y[o] = act(b[o] + Σ_i W[o][i] · x[i])` with W row-major `[out][in]`, computed as a dot product
//! per row, [`ROWS`] rows at a time so that each loaded chunk of `x` serves both rows.
//!
//! **Summation order** (fixed, the same for every row, every target and every blocking):
//! 1. lane k of 16 accumulators sums `W[o][i]·x[i]` over the inputs `i ≡ k (mod 16)` of the full
//!    16-float chunks, in increasing `i`;
//! 2. the 16 lanes fold to 4: `s[k] = (acc[k] + acc[k+4]) + (acc[k+8] + acc[k+12])`;
//! 3. each remaining full 4-float chunk adds `W[o][i]·x[i]` into `s[i mod 4]`;
//! 4. `((s[0] + s[1]) + s[2]) + s[3]`, then the last `in mod 4` products in order, then the bias.
//!
//! Products and sums are separate f32 operations (Rust never contracts them into FMAs), so the
//! result is bit-identical on every target. On x86-64 LLVM turns steps 1–3 into packed SSE
//! multiplies and adds (4 lanes, unaligned loads) without any reassociation: the lanes are
//! independent accumulators, not a reordered reduction.
//!
//! Codegen note: after steps 1 and 3 the accumulators pass through [`core::hint::black_box`],
//! an identity. It only stops LLVM's SLP vectoriser from grouping the loop's accumulators by the
//! shape of the fold that follows (it otherwise picks 2-wide vectors or vectors across rows,
//! which measured 2× slower); it costs a few stack stores per row.

use crate::activation::Activation;
use core::hint::black_box;

/// Lanes of the main accumulator (step 1).
const LANES: usize = 16;
/// Bytes of one main chunk of a weight row.
const CHUNK: usize = 4 * LANES;
/// Rows computed together (they share each loaded chunk of `x`).
const ROWS: usize = 2;

#[inline(always)]
fn le(b: &[u8; 4]) -> f32 {
    f32::from_le_bytes(*b)
}

/// Dot products of `R` weight rows (each `4·x.len()` little-endian f32 bytes) with `x`, in the
/// order documented in the module header. Rows shorter than that (which the blob parser rules
/// out) only lose terms; nothing panics.
#[inline(always)]
fn dot_rows<const R: usize>(rows: [&[u8]; R], x: &[f32]) -> [f32; R] {
    // Step 1: full 16-float chunks.
    let (xs, _) = x.as_chunks::<LANES>();
    let main: [&[[u8; CHUNK]]; R] = core::array::from_fn(|r| rows[r].as_chunks::<CHUNK>().0);
    let n_main = main.iter().fold(xs.len(), |n, m| n.min(m.len()));
    let mut acc = [[0.0f32; LANES]; R];
    for j in 0..n_main {
        let xc = &xs[j];
        for r in 0..R {
            let (w4, _) = main[r][j].as_chunks::<4>();
            for k in 0..LANES {
                acc[r][k] += le(&w4[k]) * xc[k];
            }
        }
    }
    let acc = black_box(acc);
    // Step 2: fold 16 lanes to 4.
    let mut s: [[f32; 4]; R] = core::array::from_fn(|r| {
        let a = &acc[r];
        core::array::from_fn(|k| (a[k] + a[k + 4]) + (a[k + 8] + a[k + 12]))
    });
    // Step 3: full 4-float chunks.
    let done = LANES * n_main;
    let x_rest = x.get(done..).unwrap_or(&[]);
    let (x4, _) = x_rest.as_chunks::<4>();
    let rest: [&[u8]; R] = core::array::from_fn(|r| rows[r].get(4 * done..).unwrap_or(&[]));
    let quads: [&[[u8; 16]]; R] = core::array::from_fn(|r| rest[r].as_chunks::<16>().0);
    let n_quad = quads.iter().fold(x4.len(), |n, q| n.min(q.len()));
    for q in 0..n_quad {
        let xc = &x4[q];
        for r in 0..R {
            let (w4, _) = quads[r][q].as_chunks::<4>();
            for k in 0..4 {
                s[r][k] += le(&w4[k]) * xc[k];
            }
        }
    }
    let s = black_box(s);
    // Step 4: horizontal sum, then the last products in order.
    let x_tail = x_rest.get(4 * n_quad..).unwrap_or(&[]);
    core::array::from_fn(|r| {
        let v = &s[r];
        let mut sum = ((v[0] + v[1]) + v[2]) + v[3];
        let tail = rest[r].get(16 * n_quad..).unwrap_or(&[]);
        for (w, &xv) in tail.as_chunks::<4>().0.iter().zip(x_tail) {
            sum += le(w) * xv;
        }
        sum
    })
}

/// Dot product of a row of little-endian f32 bytes (`4·x.len()` bytes) with `x`.
#[inline(always)]
pub(crate) fn dot_le(row: &[u8], x: &[f32]) -> f32 {
    let [d] = dot_rows([row], x);
    d
}

/// One dense layer: `weight` holds `out.len() × x.len()` f32 (LE bytes, row-major), `bias`
/// `out.len()` f32. The caller guarantees the byte lengths (checked by the blob parser); shorter
/// slices give zeros for the missing terms, never a panic.
#[inline]
pub(crate) fn dense_into(weight: &[u8], bias: &[u8], x: &[f32], out: &mut [f32], act: Activation) {
    let row_bytes = 4 * x.len();
    let (bias4, _) = bias.as_chunks::<4>();
    let row = |k: usize| {
        weight
            .get(k * row_bytes..(k + 1) * row_bytes)
            .unwrap_or(&[])
    };
    let (blocks, rest) = out.as_chunks_mut::<ROWS>();
    let mut o = 0;
    for block in blocks {
        let rows: [&[u8]; ROWS] = core::array::from_fn(|r| row(o + r));
        let d = dot_rows(rows, x);
        for r in 0..ROWS {
            block[r] = d[r] + bias4.get(o + r).map_or(0.0, le);
        }
        o += ROWS;
    }
    for slot in rest {
        *slot = dot_le(row(o), x) + bias4.get(o).map_or(0.0, le);
        o += 1;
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
