//! `libdembpo_capi.a`: dembpo-core's C ABI (see `include/dembpo.h`) as a freestanding static
//! library — `#![no_std]`, no allocator, `panic = "abort"`.
#![no_std]

pub use dembpo_core::capi;

/// The core never panics on input data; a panic here is a bug. With no std there is nothing to
/// unwind into or report to, so the handler parks the CPU.
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}
