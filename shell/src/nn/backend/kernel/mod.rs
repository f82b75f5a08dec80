//! The micro-kernels behind [`super::packed::PackedGemm`]: one per instruction set, chosen at
//! run time ([`super::KernelKind::detect`]).
//!
//! Every kernel computes every element of C as the same chain of fused multiply-adds over `k`
//! in order, starting from zero, then `α·acc` (plus `β·c` as one more fused multiply-add) or
//! `acc + bias`; the one-column products are the same 16-lane dot product on every kernel. So
//! the kernels differ in speed, never in the bits they produce, and neither does the split of
//! a product over threads.
//!
//! The tiles of a product are walked in row blocks of [`ROW_BLOCK_TILES`] tiles, every panel
//! passing over one block before the next: a block of A then stays in L2 while the panels pass,
//! where a walk of all rows per panel streams the whole of A (256 KB for a 256-wide layer) from
//! L3 once per panel. An A whose rows are not contiguous (the `Xᵀ` of a weight gradient) is first
//! copied, block by block, into strips of `MR` rows laid out `[k][MR]`, so that each step along
//! k reads one cache line of A instead of one per row. Neither changes any element's chain of
//! multiply-adds.

use std::ops::Range;

pub mod avx2;
pub mod avx512;
pub mod portable;

/// A micro-kernel: its tile shape and the three loops the driver hands it.
pub trait Kernel: Send + Sync + 'static {
    /// What the CPU runs, for logs and benches.
    const NAME: &'static str;
    /// Rows of a micro-tile.
    const MR: usize;
    /// Columns of a micro-tile, and the width of a packed panel of B.
    const NR: usize;
    /// Products below this many multiply-adds run on the calling thread alone (waking a worker
    /// costs ~1–5 µs).
    const PARALLEL_MACS: usize;

    /// Whether this CPU can run the kernel.
    fn available() -> bool;

    /// Packs panel `p` of B (`k × NR`, zero-padded past `n`) at `pr.panel(p)`.
    ///
    /// # Safety
    /// [`Kernel::available`]; `pr` describes in-bounds views and its packing buffer has room
    /// for panel `p`.
    unsafe fn pack_panel(pr: &Problem, p: usize);

    /// Computes the tiles of rows `rows` × panels `panels` of C, from packed panels (or from B
    /// in place when `pr.unpacked`).
    ///
    /// # Safety
    /// As [`Kernel::pack_panel`], with those panels packed.
    unsafe fn tiles(pr: &Problem, rows: Range<usize>, panels: Range<usize>);

    /// `Σ x·y` as [`dot_lanes`] computes it.
    ///
    /// # Safety
    /// [`Kernel::available`].
    unsafe fn dot(x: &[f32], y: &[f32]) -> f32;
}

/// Raw views of one product, shared by the pool's threads.
#[derive(Clone, Copy)]
pub struct Problem {
    pub k: usize,
    pub n: usize,
    pub alpha: f32,
    pub beta: f32,
    pub a: *const f32,
    pub rsa: usize,
    pub csa: usize,
    pub b: *const f32,
    pub rsb: usize,
    pub csb: usize,
    pub c: *mut f32,
    pub rsc: usize,
    /// Packed panels of B, `k · NR` floats each (null when `unpacked`).
    pub packed: *mut f32,
    /// A row added to every row of the product instead of `β·C` (null: none; α = 1 then).
    pub bias: *const f32,
    /// B is read in place (its rows contiguous) instead of from packed panels: for products of
    /// one row-tile, where every element of B is used once and packing would only copy it.
    pub unpacked: bool,
    /// Room for one row block of A packed into strips ([`a_block_len`] floats), or null: A is
    /// read in place.
    pub apack: *mut f32,
}

/// Tiles per row block of [`for_each_tile`]: 16 tiles of 6 rows and a 256-long k make a 96 KB
/// block of A, a fifth of a Zen 3 core's L2 (measured on cold-cache 256³ products, AMD EPYC
/// Zen 3: blocks of 4, 8 and 16 tiles gave +12 %, +16 % and +17 % over one block of all rows).
pub const ROW_BLOCK_TILES: usize = 16;

/// Floats of [`Problem::apack`] for a kernel with `mr`-row tiles and depth `k`.
pub fn a_block_len(mr: usize, k: usize) -> usize {
    ROW_BLOCK_TILES * mr * k
}

// SAFETY: the pointers come from borrows that outlive the pool call; threads write disjoint
// parts of `packed` (one panel each, or a buffer of their own) and of `c` (one tile each).
unsafe impl Sync for Problem {}
// SAFETY: as above.
unsafe impl Send for Problem {}

impl Problem {
    /// The same product over another packing buffer (a method, so that the pool's closures
    /// capture the whole `Sync` value rather than its raw-pointer fields).
    pub fn with_packed(&self, packed: *mut f32) -> Self {
        Self { packed, ..*self }
    }

    /// The same product with A packed into `apack` (null: read in place).
    pub fn with_apack(&self, apack: *mut f32) -> Self {
        Self { apack, ..*self }
    }

    /// The packing buffer (a method, for the same reason).
    pub fn packed_buffer(&self) -> *mut f32 {
        self.packed
    }

    /// The first float of packed panel `p` of a kernel with panels `nr` wide.
    pub fn panel(&self, p: usize, nr: usize) -> *mut f32 {
        self.packed.wrapping_add(p * self.k * nr)
    }

    /// Packs panel `p` element by element, for any strides: the portable kernel's packing, and
    /// the vector kernels' for a B with neither rows nor columns contiguous.
    ///
    /// # Safety
    /// As [`Kernel::pack_panel`] for a kernel with panels `NR` wide.
    pub unsafe fn pack_panel_scalar<const NR: usize>(&self, p: usize) {
        let j0 = p * NR;
        let cols = NR.min(self.n - j0);
        let dst = self.panel(p, NR);
        for kk in 0..self.k {
            // SAFETY: row kk of the panel lies inside the packing buffer.
            let row = unsafe { std::slice::from_raw_parts_mut(dst.add(kk * NR), NR) };
            if self.csb == 1 && cols == NR {
                // a whole row as one fixed-length copy: vector moves, where a copy of `cols`
                // elements is a call to `memmove` per row (6 % of an ensemble step, perf)
                // SAFETY: elements (kk, j0..j0 + NR) of B are in bounds.
                let src = unsafe { &*self.b.add(kk * self.rsb + j0).cast::<[f32; NR]>() };
                row.copy_from_slice(src);
                continue;
            }
            if self.csb == 1 {
                // SAFETY: elements (kk, j0..j0 + cols) of B are in bounds.
                let src =
                    unsafe { std::slice::from_raw_parts(self.b.add(kk * self.rsb + j0), cols) };
                row[..cols].copy_from_slice(src);
            } else {
                for (j, slot) in row[..cols].iter_mut().enumerate() {
                    // SAFETY: element (kk, j0 + j) of B is in bounds.
                    *slot = unsafe { *self.b.add(kk * self.rsb + (j0 + j) * self.csb) };
                }
            }
            row[cols..].fill(0.0);
        }
    }

    /// Where panel `p`'s B is read from by the tiles: `(first element, row stride)`.
    pub fn panel_source(&self, p: usize, nr: usize) -> (*const f32, usize) {
        if self.unpacked {
            (self.b.wrapping_add(p * nr), self.rsb)
        } else {
            (self.panel(p, nr).cast_const(), nr)
        }
    }

    /// Panel `p`'s first bias value, or null.
    pub fn panel_bias(&self, p: usize, nr: usize) -> *const f32 {
        if self.bias.is_null() {
            self.bias
        } else {
            self.bias.wrapping_add(p * nr)
        }
    }
}

/// Where one micro-tile reads and writes.
#[derive(Clone, Copy)]
pub struct Tile {
    /// The tile's first row of A: element `(r, kk)` at `a + r·rsa + kk·csa`.
    pub a: *const f32,
    pub rsa: usize,
    pub csa: usize,
    /// Its panel of B: element `(kk, j)` at `b + kk·bstride + j` (packed: `bstride = NR`).
    pub b: *const f32,
    pub bstride: usize,
    /// Its first element of C.
    pub c: *mut f32,
    /// Its first of `cols` bias values, or null.
    pub bias: *const f32,
    pub cols: usize,
}

/// Walks the tiles of `rows × panels` in the order every kernel uses — row blocks of
/// [`ROW_BLOCK_TILES`] tiles, each block's tiles panel by panel — calling `micro(mr, tile)` for
/// each (`mr` ≤ `mr_max` rows), after packing each block of A into `pr.apack` when that is not
/// null. Always inlined, so that `micro` and the packing are compiled with the target features
/// of the kernel function that calls this.
#[inline(always)]
pub fn for_each_tile(
    pr: &Problem,
    nr: usize,
    mr_max: usize,
    rows: Range<usize>,
    panels: Range<usize>,
    mut micro: impl FnMut(usize, Tile),
) {
    let block = ROW_BLOCK_TILES * mr_max;
    let mut r0 = rows.start;
    while r0 < rows.end {
        let r1 = (r0 + block).min(rows.end);
        // where the block's first tile reads A, its strides, and the step to the next tile
        let (a0, rsa, csa, step) = if pr.apack.is_null() {
            (
                pr.a.wrapping_add(r0 * pr.rsa),
                pr.rsa,
                pr.csa,
                mr_max * pr.rsa,
            )
        } else {
            // SAFETY: `apack` holds `a_block_len(mr_max, k)` floats (the field's contract) and
            // rows r0..r1 of A are in bounds
            unsafe { pack_a_block(pr, r0..r1, mr_max) };
            (pr.apack.cast_const(), 1, mr_max, mr_max * pr.k)
        };
        for p in panels.clone() {
            let j0 = p * nr;
            let (b, bstride) = pr.panel_source(p, nr);
            let (mut i, mut a) = (r0, a0);
            while i < r1 {
                let mr = mr_max.min(r1 - i);
                let tile = Tile {
                    a,
                    rsa,
                    csa,
                    b,
                    bstride,
                    c: pr.c.wrapping_add(i * pr.rsc + j0),
                    bias: pr.panel_bias(p, nr),
                    cols: nr.min(pr.n - j0),
                };
                micro(mr, tile);
                i += mr;
                a = a.wrapping_add(step);
            }
        }
        r0 = r1;
    }
}

/// Copies rows `rows` of A (at most [`ROW_BLOCK_TILES`] tiles) into `pr.apack` as strips of
/// `mr` rows, each `[k][mr]` (the last strip's missing rows are never read).
///
/// # Safety
/// `pr.apack` holds [`a_block_len`]`(mr, pr.k)` floats; rows `rows` of A are in bounds.
#[inline(always)]
unsafe fn pack_a_block(pr: &Problem, rows: Range<usize>, mr: usize) {
    let mut i = rows.start;
    let mut dst = pr.apack;
    while i < rows.end {
        let m = mr.min(rows.end - i);
        for kk in 0..pr.k {
            for r in 0..m {
                // SAFETY: element (i + r, kk) of A, and slot kk·mr + r of this strip
                unsafe { *dst.add(kk * mr + r) = *pr.a.add((i + r) * pr.rsa + kk * pr.csa) };
            }
        }
        dst = dst.wrapping_add(mr * pr.k);
        i += m;
    }
}

/// `micro::<M, H>(pr, t)` for the tile's row count `mr` (a `match` over the row counts a kernel
/// has tiles for, 1 being the last arm), so that each kernel writes its list once. Only the x86-64
/// kernels have tiles of their own.
#[cfg(target_arch = "x86_64")]
macro_rules! by_rows {
    ($micro:ident::<_, $h:literal>($pr:expr, $t:expr), $mr:expr, [$($m:literal),+]) => {
        match $mr {
            $($m => $micro::<$m, $h>($pr, $t),)+
            _ => $micro::<1, $h>($pr, $t),
        }
    };
}
#[cfg(target_arch = "x86_64")]
pub(crate) use by_rows;

/// [`Kernel::dot`] for a kernel: [`dot_lanes`] compiled with the kernel's target features (the
/// x86-64 kernels; the portable one calls [`dot_lanes`] as it is).
#[cfg(target_arch = "x86_64")]
macro_rules! dot_with_features {
    ($features:literal) => {
        unsafe fn dot(x: &[f32], y: &[f32]) -> f32 {
            #[target_feature(enable = $features)]
            fn dot(x: &[f32], y: &[f32]) -> f32 {
                super::dot_lanes(x, y)
            }
            // SAFETY: the kernel's features are available (this function's contract).
            unsafe { dot(x, y) }
        }
    };
}
#[cfg(target_arch = "x86_64")]
pub(crate) use dot_with_features;

/// `Σ x·y` in 16 lanes, then the lanes in order, then the tail: one summation order that the
/// compiler vectorises for whichever instruction set the caller enables.
#[inline(always)]
pub fn dot_lanes(x: &[f32], y: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 16];
    let (xc, yc) = (x.chunks_exact(16), y.chunks_exact(16));
    let tail: f32 = xc
        .remainder()
        .iter()
        .zip(yc.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (a, b) in xc.zip(yc) {
        for ((l, a), b) in lanes.iter_mut().zip(a).zip(b) {
            *l += a * b;
        }
    }
    lanes.iter().sum::<f32>() + tail
}
