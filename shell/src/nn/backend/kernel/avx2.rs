//! The AVX2 + FMA micro-kernel (AMD Zen 1–3, Intel Haswell and later without AVX-512): a 6×16
//! tile of C in 12 of the 16 YMM registers (two more hold the row of B, one the broadcast of
//! A), a panel of at most 8 columns on one register per row, masked loads and stores at the
//! edges, B's columns packed by 8×8 register transposes.

#![cfg(target_arch = "x86_64")]

use std::arch::x86_64::*;
use std::ops::Range;

use super::{Kernel, Problem, Tile, by_rows, dot_with_features, for_each_tile};

/// The AVX2 + FMA kernel.
#[derive(Debug)]
pub struct Avx2;

impl Kernel for Avx2 {
    const NAME: &'static str = "avx2+fma";
    const MR: usize = 6;
    const NR: usize = 16;
    // half the AVX-512 kernel's per-core rate, so half its threshold
    const PARALLEL_MACS: usize = 1 << 16;

    fn available() -> bool {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }

    unsafe fn pack_panel(pr: &Problem, p: usize) {
        // SAFETY: as this function's contract; AVX2 and FMA are available.
        unsafe {
            if pr.rsb == 1 && pr.csb != 1 {
                pack_columns(pr, p)
            } else {
                // rows contiguous: 16-float copies, which the compiler turns into two moves
                pr.pack_panel_scalar::<16>(p)
            }
        }
    }

    unsafe fn tiles(pr: &Problem, rows: Range<usize>, panels: Range<usize>) {
        // SAFETY: as this function's contract; AVX2 and FMA are available.
        unsafe { tiles(pr, rows, panels) }
    }

    dot_with_features!("avx2,fma");
}

/// [`Kernel::tiles`], compiled for AVX2 + FMA.
///
/// # Safety
/// As [`Kernel::tiles`].
#[target_feature(enable = "avx2,fma")]
unsafe fn tiles(pr: &Problem, rows: Range<usize>, panels: Range<usize>) {
    for_each_tile(pr, Avx2::NR, Avx2::MR, rows, panels, |mr, t| {
        // SAFETY: the tile lies inside the checked views (this function's contract)
        unsafe {
            if t.cols > 8 {
                by_rows!(micro::<_, 2>(pr, t), mr, [6, 5, 4, 3, 2])
            } else {
                by_rows!(micro::<_, 1>(pr, t), mr, [6, 5, 4, 3, 2])
            }
        }
    });
}

/// A mask of the first `n` (saturating at 8) lanes, for `maskload`/`maskstore`.
#[target_feature(enable = "avx2")]
#[inline]
fn lane_mask(n: usize) -> __m256i {
    let n = n.min(8) as i32;
    _mm256_cmpgt_epi32(
        _mm256_set1_epi32(n),
        _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
    )
}

/// Transposes an 8×8 block held as 8 rows: pairs interleaved, then quads, then the 128-bit
/// halves exchanged.
#[target_feature(enable = "avx2")]
#[inline]
fn transpose_8x8(r: &mut [__m256; 8]) {
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    r[0] = _mm256_permute2f128_ps::<0x20>(u0, u4);
    r[1] = _mm256_permute2f128_ps::<0x20>(u1, u5);
    r[2] = _mm256_permute2f128_ps::<0x20>(u2, u6);
    r[3] = _mm256_permute2f128_ps::<0x20>(u3, u7);
    r[4] = _mm256_permute2f128_ps::<0x31>(u0, u4);
    r[5] = _mm256_permute2f128_ps::<0x31>(u1, u5);
    r[6] = _mm256_permute2f128_ps::<0x31>(u2, u6);
    r[7] = _mm256_permute2f128_ps::<0x31>(u3, u7);
}

/// [`Kernel::pack_panel`] when B's columns are contiguous (X·Wᵀ: the rows of W): 8×8 blocks
/// are loaded along k, transposed in registers and stored as packed rows.
///
/// # Safety
/// As [`Kernel::pack_panel`], `rsb == 1`, and the CPU supports AVX2.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_columns(pr: &Problem, p: usize) {
    const NR: usize = Avx2::NR;
    let j0 = p * NR;
    let cols = NR.min(pr.n - j0);
    let dst = pr.panel(p, NR);
    let mut kk0 = 0;
    while kk0 < pr.k {
        let depth = 8.min(pr.k - kk0);
        let kmask = lane_mask(depth);
        for group in 0..NR / 8 {
            let mut block: [__m256; 8] = std::array::from_fn(|r| {
                let j = group * 8 + r;
                if j < cols {
                    // SAFETY: column j0 + j of B, elements kk0..kk0 + depth, in bounds (the
                    // masked-off lanes are not read)
                    unsafe { _mm256_maskload_ps(pr.b.add((j0 + j) * pr.csb + kk0), kmask) }
                } else {
                    _mm256_setzero_ps()
                }
            });
            transpose_8x8(&mut block);
            for (i, v) in block.iter().take(depth).enumerate() {
                // SAFETY: row kk0 + i of the packed panel, lanes group·8..group·8 + 8
                unsafe { _mm256_storeu_ps(dst.add((kk0 + i) * NR + group * 8), *v) };
            }
        }
        kk0 += depth;
    }
}

/// Loads the 8 lanes at `ptr` under `mask` (`full`: all of them, unmasked).
///
/// # Safety
/// The unmasked lanes at `ptr` are readable; the CPU supports AVX2.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn load(ptr: *const f32, full: bool, mask: __m256i) -> __m256 {
    // SAFETY: as this function's contract
    unsafe {
        if full {
            _mm256_loadu_ps(ptr)
        } else {
            _mm256_maskload_ps(ptr, mask)
        }
    }
}

/// Stores the lanes of `v` at `ptr` under `mask` (`full`: all 8).
///
/// # Safety
/// The unmasked lanes at `ptr` are writable; the CPU supports AVX2.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn store(ptr: *mut f32, v: __m256, full: bool, mask: __m256i) {
    // SAFETY: as this function's contract
    unsafe {
        if full {
            _mm256_storeu_ps(ptr, v)
        } else {
            _mm256_maskstore_ps(ptr, mask, v)
        }
    }
}

/// One `M × 8H` tile (`H` = 2: 16 columns, `H` = 1: a panel of at most 8): `C ← α·A·B + β·C`,
/// or `C ← A·B + bias` when `bias` is not null, storing only `cols` columns. Each element is
/// the chain of fused multiply-adds the module documentation describes.
///
/// # Safety
/// The tile's pointers are valid for `M` rows of A, `k` rows of `cols` (packed: 16) elements
/// of B, and `M × cols` of C; the CPU supports AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn micro<const M: usize, const H: usize>(pr: &Problem, t: Tile) {
    let mut acc = [[_mm256_setzero_ps(); H]; M];
    let (rsa, csa) = (t.rsa, t.csa);
    let (a, bp, cols) = (t.a, t.b, t.cols);
    let (n0, n1) = (cols.min(8), cols.saturating_sub(8).min(8));
    let (m0, m1) = (lane_mask(n0), lane_mask(n1));
    // packed panels are zero-padded to 16 columns; B read in place is not, so it is loaded
    // under the column mask (lanes past `cols` are never stored)
    let (f0, f1) = if pr.unpacked {
        (n0 == 8, n1 == 8)
    } else {
        (true, true)
    };
    // one pointer per row of A and one offset along k shared by all rows (`black_box` keeps
    // the compiler from turning them back into a chain of pointer increments)
    let a_rows: [*const f32; M] =
        std::hint::black_box(std::array::from_fn(|r| a.wrapping_add(r * rsa)));
    let mut off = 0usize;
    let mut row = bp;
    for _ in 0..pr.k {
        // SAFETY: row kk of the tile's panel of B (this function's contract)
        let b0 = unsafe { load(row, f0, m0) };
        let b1 = if H == 2 {
            // SAFETY: as above, its second 8 lanes
            unsafe { load(row.add(8), f1, m1) }
        } else {
            b0
        };
        for (acc_r, a_r) in acc.iter_mut().zip(&a_rows) {
            // SAFETY: element kk of row r of A
            let av = _mm256_set1_ps(unsafe { *a_r.add(off) });
            acc_r[0] = _mm256_fmadd_ps(av, b0, acc_r[0]);
            if H == 2 {
                acc_r[H - 1] = _mm256_fmadd_ps(av, b1, acc_r[H - 1]);
            }
        }
        off += csa;
        row = row.wrapping_add(t.bstride);
    }
    let c = t.c;
    let halves = [(0usize, n0, m0), (1, n1, m1)];
    if !t.bias.is_null() {
        // `acc + bias`, rounded once: what the unfused path (C = bias, then β = 1) computes
        for (r, acc_r) in acc.iter().enumerate() {
            let out = c.wrapping_add(r * pr.rsc);
            for &(h, n, m) in halves.iter().take(H) {
                if n != 0 {
                    // SAFETY: `n` bias values and `n` elements of row r of C, from lane 8h
                    unsafe {
                        let bv = load(t.bias.add(8 * h), n == 8, m);
                        store(out.add(8 * h), _mm256_add_ps(acc_r[h], bv), n == 8, m);
                    }
                }
            }
        }
        return;
    }
    let alpha = _mm256_set1_ps(pr.alpha);
    let beta = _mm256_set1_ps(pr.beta);
    for (r, acc_r) in acc.iter().enumerate() {
        let out = c.wrapping_add(r * pr.rsc);
        for &(h, n, m) in halves.iter().take(H) {
            if n == 0 {
                continue;
            }
            let ptr = out.wrapping_add(8 * h);
            let mut v = _mm256_mul_ps(alpha, acc_r[h]);
            if pr.beta != 0.0 {
                // β = 0 never reads C, so NaN garbage there does not propagate (BLAS semantics)
                // SAFETY: `n` elements of row r of C
                v = _mm256_fmadd_ps(beta, unsafe { load(ptr, n == 8, m) }, v);
            }
            // SAFETY: as above
            unsafe { store(ptr, v, n == 8, m) };
        }
    }
}
