//! The dembpo weight format: a self-describing, checksummed, little-endian binary blob holding one
//! network (plain MLP, tanh-Gaussian actor, reverse policy or probabilistic dynamics ensemble).
//!
//! * [`format`] — the byte layout (documented there), the error enum and the shared structure
//!   rules;
//! * [`encode`] — [`encode::encoded_len`] and [`encode::encode_into`], which the shell's exporter
//!   calls (it never writes the format by hand);
//! * [`decode`] — [`decode::BlobView`], an allocation-free parse of a borrowed byte slice of any
//!   alignment (e.g. `include_bytes!` in flash), which the inference engines are built from.

pub mod decode;
pub mod encode;
pub mod format;

pub use decode::BlobView;
pub use encode::{
    ActorRef, DenseRef, EnsembleRef, MemberRef, MlpRef, NetworkRef, ReverseRef, encode_into,
    encoded_len,
};
pub use format::{FORMAT_VERSION, MAGIC, NetworkKind, WeightError};
