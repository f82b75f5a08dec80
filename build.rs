//! The root package's tests and benches link libmujoco through the shell crate, so they need the
//! same absolute rpath; the shell's build script is the one place that knows how.
include!("shell/build.rs");
