//! The NN engine's compute backend, kept apart from the layers: the GEMM trait and its matrix
//! views, the packed `f32` GEMM and its per-CPU micro-kernels, the thread pool they run on, and
//! the vectorised element-wise math.
//!
//! - [`gemm`]: the [`Gemm`] trait, [`MatRef`]/[`MatMut`] views, [`ReferenceGemm`].
//! - [`packed`]: [`PackedGemm`], the training backend, over one [`kernel`] per instruction set
//!   ([`KernelKind`]: AVX-512, AVX2 + FMA, portable), chosen at run time by [`default_f32`]
//!   (or by name, through [`KERNEL_VAR`]).
//!   Every kernel gives the same bits; none allocates per call.
//! - [`matrixmultiply`]: the `f64` backend of the gradient checks.
//! - [`pool`]: the persistent thread pool; [`vmath`]: SiLU slice kernels.

use std::sync::Arc;

pub mod gemm;
pub mod kernel;
pub mod matrixmultiply;
pub mod packed;
pub mod pool;
pub mod vmath;

pub use gemm::{Gemm, MatMut, MatRef, ReferenceGemm};
pub use matrixmultiply::MatrixMultiply;
pub use packed::PackedGemm;

use super::error::NnError;
use kernel::{Kernel, portable::Portable};
#[cfg(target_arch = "x86_64")]
use kernel::{avx2::Avx2, avx512::Avx512};

/// Default GEMM thread count: the project's machine has 2 cores.
pub const DEFAULT_THREADS: usize = 2;

/// Most GEMM threads a backend takes.
pub const MAX_THREADS: usize = 64;

/// The micro-kernels, fastest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelKind {
    /// AVX-512F (Intel Skylake-SP and later, AMD Zen 4 and later).
    Avx512,
    /// AVX2 + FMA (AMD Zen 1–3, Intel Haswell and later).
    Avx2Fma,
    /// Plain Rust, for every other CPU.
    Portable,
}

impl KernelKind {
    /// Every kind, fastest first.
    pub const ALL: [KernelKind; 3] = [Self::Avx512, Self::Avx2Fma, Self::Portable];

    /// The fastest kind this CPU runs.
    pub fn detect() -> Self {
        Self::ALL
            .into_iter()
            .find(|k| k.available())
            .unwrap_or(Self::Portable)
    }

    /// Whether this CPU runs the kind.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => Avx512::available(),
            #[cfg(target_arch = "x86_64")]
            Self::Avx2Fma => Avx2::available(),
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx512 | Self::Avx2Fma => false,
            Self::Portable => Portable::available(),
        }
    }

    /// The name logs and benches print.
    pub fn name(self) -> &'static str {
        match self {
            Self::Avx512 => "avx512",
            Self::Avx2Fma => "avx2+fma",
            Self::Portable => Portable::NAME,
        }
    }

    /// The kind [`KernelKind::name`] calls `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The kind runs use: the one [`KERNEL_VAR`] names, else the fastest this CPU runs. Since
    /// every kernel gives the same bits, the choice is not part of a run's configuration; it is
    /// there to check that claim and to time the kernels against each other.
    pub fn chosen() -> Result<Self, NnError> {
        let Some(name) = std::env::var_os(KERNEL_VAR) else {
            return Ok(Self::detect());
        };
        let name = name.to_string_lossy();
        let kind = Self::from_name(&name).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|k| k.name()).collect();
            let (last, rest) = names.split_last().expect("at least one kernel");
            NnError::UnknownKernel {
                var: KERNEL_VAR,
                name: name.into_owned(),
                valid: format!("{} or {last}", rest.join(", ")),
            }
        })?;
        if kind.available() {
            Ok(kind)
        } else {
            Err(NnError::Kernel {
                kernel: kind.name(),
            })
        }
    }
}

/// The environment variable that picks the GEMM kernel by name (`avx512`, `avx2+fma`,
/// `portable`) instead of the fastest one ([`KernelKind::chosen`]).
pub const KERNEL_VAR: &str = "DEMBPO_GEMM_KERNEL";

/// The packed `f32` backend over kernel `kind` on `threads` threads, or an error when the count
/// is out of range or this CPU cannot run `kind`.
pub fn packed_f32(kind: KernelKind, threads: usize) -> Result<Arc<dyn Gemm<f32>>, NnError> {
    if !(1..=MAX_THREADS).contains(&threads) {
        return Err(NnError::Threads {
            requested: threads,
            fixed: None,
        });
    }
    let unavailable = || NnError::Kernel {
        kernel: kind.name(),
    };
    Ok(match kind {
        #[cfg(target_arch = "x86_64")]
        KernelKind::Avx512 => Arc::new(PackedGemm::<Avx512>::new(threads).ok_or_else(unavailable)?),
        #[cfg(target_arch = "x86_64")]
        KernelKind::Avx2Fma => Arc::new(PackedGemm::<Avx2>::new(threads).ok_or_else(unavailable)?),
        #[cfg(not(target_arch = "x86_64"))]
        KernelKind::Avx512 | KernelKind::Avx2Fma => return Err(unavailable()),
        KernelKind::Portable => {
            Arc::new(PackedGemm::<Portable>::new(threads).ok_or_else(unavailable)?)
        }
    })
}

/// The engine's default `f32` backend on `threads` threads: the packed GEMM over the fastest
/// kernel this CPU runs, or the one [`KERNEL_VAR`] names ([`KernelKind::chosen`]).
pub fn default_f32(threads: usize) -> Result<Arc<dyn Gemm<f32>>, NnError> {
    packed_f32(KernelKind::chosen()?, threads)
}
