//! General matrix multiply behind one small trait, so that a BLAS or a bf16/AMX kernel can be
//! slotted in later without touching the layers (DESIGN §2).
//!
//! Matrices are strided views over slices: element `(i, j)` of a view lives at
//! `i * row_stride + j * col_stride`. A transpose is a view with the strides swapped, so the
//! layers express `X·Wᵀ`, `dYᵀ·X` and `dY·W` without copying.

use std::fmt::Debug;
use std::sync::{Arc, OnceLock};

use super::error::NnError;
use super::scalar::Scalar;

/// A read-only strided matrix view.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a, T> {
    data: &'a [T],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

/// A mutable strided matrix view.
#[derive(Debug)]
pub struct MatMut<'a, T> {
    data: &'a mut [T],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

/// Index one past the last element a `rows × cols` view with these strides touches.
fn extent(rows: usize, cols: usize, row_stride: usize, col_stride: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * row_stride + (cols - 1) * col_stride + 1
    }
}

impl<'a, T> MatRef<'a, T> {
    /// A dense row-major `rows × cols` matrix over the first `rows·cols` elements of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows·cols`.
    pub fn row_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols, 1)
    }

    /// A view with explicit strides.
    ///
    /// # Panics
    /// If the view reaches past the end of `data`.
    pub fn strided(
        data: &'a [T],
        rows: usize,
        cols: usize,
        row_stride: usize,
        col_stride: usize,
    ) -> Self {
        assert!(
            extent(rows, cols, row_stride, col_stride) <= data.len(),
            "matrix view {rows}×{cols} (strides {row_stride}, {col_stride}) exceeds {} elements",
            data.len()
        );
        Self {
            data,
            rows,
            cols,
            row_stride,
            col_stride,
        }
    }

    /// The transpose, as a view of the same elements.
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn cols(&self) -> usize {
        self.cols
    }
    pub fn row_stride(&self) -> usize {
        self.row_stride
    }
    pub fn col_stride(&self) -> usize {
        self.col_stride
    }
    pub fn as_slice(&self) -> &'a [T] {
        self.data
    }
}

impl<'a, T> MatMut<'a, T> {
    /// A dense row-major `rows × cols` matrix over the first `rows·cols` elements of `data`.
    ///
    /// # Panics
    /// If `data` is shorter than `rows·cols`.
    pub fn row_major(data: &'a mut [T], rows: usize, cols: usize) -> Self {
        assert!(
            rows * cols <= data.len(),
            "matrix {rows}×{cols} exceeds {} elements",
            data.len()
        );
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }
    pub fn cols(&self) -> usize {
        self.cols
    }
    pub fn row_stride(&self) -> usize {
        self.row_stride
    }
    pub fn col_stride(&self) -> usize {
        self.col_stride
    }
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        self.data
    }
}

/// `c ← α·a·b + β·c`. Implementations must not allocate per call if they are to keep the
/// training step allocation-free (see [`MatrixMultiply`] for the one exception we accept).
pub trait Gemm<T: Scalar>: Send + Sync + Debug {
    fn gemm(&self, alpha: T, a: MatRef<'_, T>, b: MatRef<'_, T>, beta: T, c: MatMut<'_, T>);

    /// `c ← a·b + bias`, with `bias` (`c.cols()` long) added to every row: a dense layer's
    /// forward pass. The default writes `bias` into every row of `c` and accumulates the
    /// product with β = 1; a backend may instead add the bias as it stores the product, as long
    /// as it rounds alike (`bias + a·b`, rounded once).
    fn gemm_bias(&self, a: MatRef<'_, T>, b: MatRef<'_, T>, bias: &[T], c: MatMut<'_, T>) {
        fill_rows(bias, c.data, c.rows, c.cols, c.row_stride, c.col_stride);
        self.gemm(T::ONE, a, b, T::ONE, c);
    }

    /// How many shares [`Gemm::for_each_share`] runs (the backend's threads).
    fn shares(&self) -> usize {
        1
    }

    /// Runs `f(share, gemm)` for every share `0..self.shares()`, concurrently where the backend
    /// has threads of its own; each share's `gemm` is single-threaded and private to it. Callers
    /// use it to spread independent products (ensemble members, row blocks) over the threads
    /// instead of splitting every small product. Default: one share, this backend.
    fn for_each_share(&self, f: &(dyn Fn(usize, &dyn Gemm<T>) + Sync)) {
        f(0, &Borrowed(self));
    }
}

/// Writes `row` into each of the `rows` rows of a strided `rows × cols` matrix.
fn fill_rows<T: Copy>(
    row: &[T],
    data: &mut [T],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
) {
    assert_eq!(row.len(), cols, "bias length");
    for i in 0..rows {
        if col_stride == 1 {
            data[i * row_stride..i * row_stride + cols].copy_from_slice(row);
        } else {
            for (j, &x) in row.iter().enumerate() {
                data[i * row_stride + j * col_stride] = x;
            }
        }
    }
}

/// A borrowed backend as a `dyn Gemm` (for [`Gemm::for_each_share`]'s default).
struct Borrowed<'a, G: ?Sized>(&'a G);

impl<G: ?Sized> Debug for Borrowed<'_, G> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Borrowed")
    }
}

impl<T: Scalar, G: Gemm<T> + ?Sized> Gemm<T> for Borrowed<'_, G> {
    fn gemm(&self, alpha: T, a: MatRef<'_, T>, b: MatRef<'_, T>, beta: T, c: MatMut<'_, T>) {
        self.0.gemm(alpha, a, b, beta, c);
    }

    fn gemm_bias(&self, a: MatRef<'_, T>, b: MatRef<'_, T>, bias: &[T], c: MatMut<'_, T>) {
        self.0.gemm_bias(a, b, bias, c);
    }

    fn for_each_share(&self, f: &(dyn Fn(usize, &dyn Gemm<T>) + Sync)) {
        f(0, self);
    }
}

/// Checks that `a·b` fits `c`; the views already checked their own bounds.
fn check_shapes<T>(a: &MatRef<'_, T>, b: &MatRef<'_, T>, c: &MatMut<'_, T>) {
    assert!(
        a.rows == c.rows && a.cols == b.rows && b.cols == c.cols,
        "gemm shapes: ({}×{})·({}×{}) into {}×{}",
        a.rows,
        a.cols,
        b.rows,
        b.cols,
        c.rows,
        c.cols
    );
}

/// The number of threads `matrixmultiply` was configured with, fixed at first use.
static MATMUL_THREADS: OnceLock<usize> = OnceLock::new();

/// Default GEMM thread count: the project's machine has 2 cores (DESIGN §3, "2 threads").
pub const DEFAULT_THREADS: usize = 2;

/// The `matrixmultiply` backend (sgemm/dgemm, AVX-512/FMA micro-kernels, `threading` feature).
///
/// `matrixmultiply` reads its thread count from `MATMUL_NUM_THREADS` once, when its pool is
/// first built (matrixmultiply 0.3.11, `threading.rs`), so the count is a process-wide setting:
/// the first [`MatrixMultiply::new`] fixes it and later calls must ask for the same count.
///
/// It also allocates its packing buffer on every call (`gemm.rs`, `make_packing_buffer`), so a
/// training step over this backend allocates about once per GEMM call; the engine's own code
/// and the default backend ([`default_f32`]) do not (`tests/nn_noalloc.rs`). This backend
/// serves `f64` (the gradient checks) and what the AVX-512 kernel does not cover.
#[derive(Clone, Copy, Debug)]
pub struct MatrixMultiply {
    threads: usize,
}

impl MatrixMultiply {
    /// A backend running each product on up to `threads` threads (1–4, matrixmultiply's range).
    pub fn new(threads: usize) -> Result<Self, NnError> {
        if !(1..=4).contains(&threads) {
            return Err(NnError::Threads {
                requested: threads,
                fixed: None,
            });
        }
        let fixed = *MATMUL_THREADS.get_or_init(|| {
            if std::env::var_os("MATMUL_NUM_THREADS").is_none() {
                // SAFETY: this runs once, before matrixmultiply's lazily built pool reads the
                // variable; the engine sets no other environment variables. Callers that read
                // the environment concurrently from other threads at start-up must construct
                // the backend first (the CLI does so before spawning anything).
                unsafe { std::env::set_var("MATMUL_NUM_THREADS", threads.to_string()) };
                threads
            } else {
                std::env::var("MATMUL_NUM_THREADS")
                    .ok()
                    .and_then(|s| s.parse::<usize>().ok())
                    .map_or(1, |n| n.clamp(1, 4))
            }
        });
        if fixed != threads {
            return Err(NnError::Threads {
                requested: threads,
                fixed: Some(fixed),
            });
        }
        Ok(Self { threads })
    }

    /// The thread count products run on.
    pub fn threads(&self) -> usize {
        self.threads
    }
}

fn isize_of(x: usize) -> isize {
    isize::try_from(x).expect("stride fits isize")
}

impl Gemm<f32> for MatrixMultiply {
    fn gemm(
        &self,
        alpha: f32,
        a: MatRef<'_, f32>,
        b: MatRef<'_, f32>,
        beta: f32,
        c: MatMut<'_, f32>,
    ) {
        check_shapes(&a, &b, &c);
        let (m, k, n) = (a.rows, a.cols, b.cols);
        // SAFETY: the views were bounds-checked on construction and the shapes agree, so every
        // element matrixmultiply touches lies inside the borrowed slices; `c` is borrowed
        // mutably and cannot alias `a` or `b`.
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                alpha,
                a.data.as_ptr(),
                isize_of(a.row_stride),
                isize_of(a.col_stride),
                b.data.as_ptr(),
                isize_of(b.row_stride),
                isize_of(b.col_stride),
                beta,
                c.data.as_mut_ptr(),
                isize_of(c.row_stride),
                isize_of(c.col_stride),
            );
        }
    }
}

impl Gemm<f64> for MatrixMultiply {
    fn gemm(
        &self,
        alpha: f64,
        a: MatRef<'_, f64>,
        b: MatRef<'_, f64>,
        beta: f64,
        c: MatMut<'_, f64>,
    ) {
        check_shapes(&a, &b, &c);
        let (m, k, n) = (a.rows, a.cols, b.cols);
        // SAFETY: as in the f32 implementation.
        unsafe {
            matrixmultiply::dgemm(
                m,
                k,
                n,
                alpha,
                a.data.as_ptr(),
                isize_of(a.row_stride),
                isize_of(a.col_stride),
                b.data.as_ptr(),
                isize_of(b.row_stride),
                isize_of(b.col_stride),
                beta,
                c.data.as_mut_ptr(),
                isize_of(c.row_stride),
                isize_of(c.col_stride),
            );
        }
    }
}

/// The engine's default `f32` backend on `threads` threads: the allocation-free AVX-512 kernel
/// ([`super::gemm_avx512::Avx512Gemm`]), which hands what it does not cover (no AVX-512, a
/// column-strided C) to [`MatrixMultiply`].
pub fn default_f32(threads: usize) -> Result<Arc<dyn Gemm<f32>>, NnError> {
    let fallback = MatrixMultiply::new(threads)?;
    Ok(Arc::new(super::gemm_avx512::Avx512Gemm::new(
        threads, fallback,
    )))
}

/// A plain triple loop: the reference the fast backends are tested against, and an
/// allocation-free backend for the no-allocation test.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReferenceGemm;

impl<T: Scalar> Gemm<T> for ReferenceGemm {
    fn gemm(&self, alpha: T, a: MatRef<'_, T>, b: MatRef<'_, T>, beta: T, c: MatMut<'_, T>) {
        check_shapes(&a, &b, &c);
        for i in 0..c.rows {
            for j in 0..c.cols {
                let mut acc = T::ZERO;
                for p in 0..a.cols {
                    acc += a.data[i * a.row_stride + p * a.col_stride]
                        * b.data[p * b.row_stride + j * b.col_stride];
                }
                let slot = &mut c.data[i * c.row_stride + j * c.col_stride];
                // β = 0 overwrites (so NaN garbage in c is not propagated), as BLAS does.
                *slot = if beta == T::ZERO {
                    alpha * acc
                } else {
                    alpha * acc + beta * *slot
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn random(n: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<f64> {
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    #[test]
    fn matrixmultiply_matches_reference_for_all_transposes() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mm = MatrixMultiply::new(DEFAULT_THREADS).unwrap();
        let (m, k, n) = (37, 19, 23);
        let a = random(m * k, &mut rng);
        let b = random(k * n, &mut rng);
        let c0 = random(m * n, &mut rng);
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            let av = if ta {
                MatRef::row_major(&a, k, m).t()
            } else {
                MatRef::row_major(&a, m, k)
            };
            let bv = if tb {
                MatRef::row_major(&b, n, k).t()
            } else {
                MatRef::row_major(&b, k, n)
            };
            let mut want = c0.clone();
            ReferenceGemm.gemm(0.5, av, bv, 1.0, MatMut::row_major(&mut want, m, n));
            let mut got = c0.clone();
            mm.gemm(0.5, av, bv, 1.0, MatMut::row_major(&mut got, m, n));
            let mut got32: Vec<f32> = c0.iter().map(|&x| x as f32).collect();
            let a32: Vec<f32> = a.iter().map(|&x| x as f32).collect();
            let b32: Vec<f32> = b.iter().map(|&x| x as f32).collect();
            let av32 = if ta {
                MatRef::row_major(&a32, k, m).t()
            } else {
                MatRef::row_major(&a32, m, k)
            };
            let bv32 = if tb {
                MatRef::row_major(&b32, n, k).t()
            } else {
                MatRef::row_major(&b32, k, n)
            };
            mm.gemm(0.5, av32, bv32, 1.0, MatMut::row_major(&mut got32, m, n));
            for ((w, g), g32) in want.iter().zip(&got).zip(&got32) {
                assert!((w - g).abs() < 1e-12);
                assert!((w - f64::from(*g32)).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn backend_rejects_a_second_thread_count() {
        let fixed = MatrixMultiply::new(DEFAULT_THREADS).map(|m| m.threads());
        if let Ok(fixed) = fixed {
            let other = if fixed == 1 { 2 } else { 1 };
            assert!(matches!(
                MatrixMultiply::new(other),
                Err(NnError::Threads { fixed: Some(f), .. }) if f == fixed
            ));
        }
        assert!(MatrixMultiply::new(0).is_err());
    }

    #[test]
    #[should_panic(expected = "exceeds")]
    fn views_are_bounds_checked() {
        let data = [0.0f32; 5];
        let _ = MatRef::row_major(&data, 2, 3);
    }
}
