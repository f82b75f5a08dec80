//! Host package for dembpo's cross-crate tests (`tests/`) and benches (`benches/`).
//! It has no code of its own; see `core/` (dembpo-core) and `shell/` (dembpo).
