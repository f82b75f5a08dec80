//! The portable micro-kernel: plain Rust over arrays, for CPUs with neither AVX-512 nor
//! AVX2 + FMA (aarch64, old x86). `f32::mul_add` is a single instruction where the target has
//! fused multiply-add (aarch64 always) and a correctly rounded library call where it does not,
//! so this kernel is correct everywhere and produces the vector kernels' bits; it is tuned for
//! nothing beyond letting the compiler vectorise the 16-wide rows (on x86-64 with FMA it is
//! compiled with FMA enabled, which changes its speed and not its results).

use std::ops::Range;

use super::{Kernel, Problem, Tile, dot_lanes, for_each_tile};

/// The portable kernel.
#[derive(Debug)]
pub struct Portable;

impl Kernel for Portable {
    const NAME: &'static str = "portable";
    const MR: usize = 4;
    const NR: usize = 16;
    const PARALLEL_MACS: usize = 1 << 16;

    fn available() -> bool {
        true
    }

    unsafe fn pack_panel(pr: &Problem, p: usize) {
        // SAFETY: as this function's contract
        unsafe { pr.pack_panel_scalar::<16>(p) }
    }

    unsafe fn tiles(pr: &Problem, rows: Range<usize>, panels: Range<usize>) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("fma") {
            /// The same loops with `mul_add` as one instruction instead of a library call.
            #[target_feature(enable = "fma")]
            unsafe fn tiles_fma(pr: &Problem, rows: Range<usize>, panels: Range<usize>) {
                // SAFETY: as the caller's contract
                unsafe { tiles(pr, rows, panels) }
            }
            // SAFETY: FMA was detected just above; the rest is this function's contract.
            return unsafe { tiles_fma(pr, rows, panels) };
        }
        // SAFETY: as this function's contract
        unsafe { tiles(pr, rows, panels) }
    }

    unsafe fn dot(x: &[f32], y: &[f32]) -> f32 {
        dot_lanes(x, y)
    }
}

/// [`Kernel::tiles`] of this kernel.
///
/// # Safety
/// As [`Kernel::tiles`].
#[inline(always)]
unsafe fn tiles(pr: &Problem, rows: Range<usize>, panels: Range<usize>) {
    for_each_tile(
        pr,
        Portable::NR,
        Portable::MR,
        rows,
        panels,
        #[inline(always)]
        |mr, t| {
            // SAFETY: the tile lies inside the checked views (this function's contract)
            unsafe {
                match mr {
                    4 => micro::<4>(pr, t),
                    3 => micro::<3>(pr, t),
                    2 => micro::<2>(pr, t),
                    _ => micro::<1>(pr, t),
                }
            }
        },
    );
}

/// One `M × 16` tile, storing `cols` columns.
///
/// # Safety
/// As the vector kernels' `micro`: the tile's pointers are valid for `M` rows of A, `k` rows
/// of `cols` (packed: 16) elements of B, and `M × cols` of C.
#[inline(always)]
unsafe fn micro<const M: usize>(pr: &Problem, t: Tile) {
    const NR: usize = Portable::NR;
    let mut acc = [[0.0f32; NR]; M];
    // B read in place has only `cols` readable columns; packed panels are zero-padded
    let width = if pr.unpacked { t.cols } else { NR };
    for kk in 0..pr.k {
        // SAFETY: row kk of the tile's panel of B, `width` elements
        let b = unsafe { std::slice::from_raw_parts(t.b.add(kk * t.bstride), width) };
        for (r, acc_r) in acc.iter_mut().enumerate() {
            // SAFETY: element kk of row r of A
            let a = unsafe { *t.a.add(r * t.rsa + kk * t.csa) };
            for (x, &bj) in acc_r.iter_mut().zip(b) {
                *x = a.mul_add(bj, *x);
            }
        }
    }
    for (r, acc_r) in acc.iter().enumerate() {
        // SAFETY: `cols` elements of row r of C
        let out = unsafe { std::slice::from_raw_parts_mut(t.c.add(r * pr.rsc), t.cols) };
        if t.bias.is_null() {
            for (o, &x) in out.iter_mut().zip(acc_r) {
                let v = pr.alpha * x;
                // β = 0 never reads C (BLAS semantics)
                *o = if pr.beta != 0.0 {
                    pr.beta.mul_add(*o, v)
                } else {
                    v
                };
            }
        } else {
            // SAFETY: `cols` bias values
            let bias = unsafe { std::slice::from_raw_parts(t.bias, t.cols) };
            for ((o, &x), &b) in out.iter_mut().zip(acc_r).zip(bias) {
                *o = x + b;
            }
        }
    }
}
