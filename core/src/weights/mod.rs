//! The dembpo weight format: a self-describing, checksummed, little-endian binary blob holding one
//! network (plain MLP, tanh-Gaussian actor, reverse policy or probabilistic dynamics ensemble).
//!
//! * [`format`] — the byte layout (documented there), the error enum and the shared structure
//!   rules;
//! * [`encode`] — [`encode::encoded_len`] and [`encode::encode_into`], which the shell's exporter
//!   calls (it never writes the format by hand), and their `_with` forms that choose the
//!   [`WeightDtype`] of the W matrices (f32 or bf16);
//! * [`decode`] — [`decode::BlobView`], an allocation-free parse of a borrowed byte slice of any
//!   alignment (e.g. `include_bytes!` in flash), which the inference engines are built from.

pub mod decode;
pub mod encode;
pub mod format;

pub use decode::BlobView;
pub use encode::{
    ActorRef, DenseRef, EnsembleRef, MemberRef, MlpRef, NetworkRef, ReverseRef, encode_into,
    encode_with_into, encoded_len, encoded_len_with,
};
pub use format::{
    FORMAT_VERSION, MAGIC, MIN_FORMAT_VERSION, NetworkKind, WeightDtype, WeightError, bf16_to_f32,
    f32_to_bf16,
};
