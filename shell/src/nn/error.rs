//! Errors of the NN engine.

use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
#[non_exhaustive]
pub enum NnError {
    /// The GEMM thread count is out of range, or was already fixed to another value.
    #[error("GEMM threads: asked for {requested}, but {}", match fixed {
        Some(f) => format!("the process already uses {f} (matrixmultiply fixes it at first use)"),
        None => "the backend supports 1 to 64 (matrixmultiply: 1 to 4)".to_string(),
    })]
    Threads {
        requested: usize,
        fixed: Option<usize>,
    },
    /// The GEMM kernel asked for does not run on this CPU.
    #[error("the {kernel} GEMM kernel does not run on this CPU")]
    Kernel { kernel: &'static str },
    /// `var` (`DEMBPO_GEMM_KERNEL`) names no kernel; `valid` lists the names.
    #[error("{var}={name:?} names no GEMM kernel ({valid})")]
    UnknownKernel {
        var: &'static str,
        name: String,
        valid: String,
    },
    /// A buffer or batch does not have the size the network expects.
    #[error("{what}: expected {expected} elements, got {got}")]
    Shape {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A batch is larger than the workspace was sized for.
    #[error("batch of {batch} exceeds the workspace capacity of {capacity}")]
    BatchTooLarge { batch: usize, capacity: usize },
    /// Parameters, optimizer state or a snapshot belong to a network of another layout.
    #[error("layout mismatch: {0}")]
    Layout(&'static str),
    /// The core's weight-format encoder refused the network.
    #[error("export into the core weight format failed: {0}")]
    Export(String),
}
