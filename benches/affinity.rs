//! Pinning a thread to one CPU, for the benches that measure CPUs one by one (`core_to_core`,
//! and `gemm_threads`' FMA probe).

/// Pins the calling thread to `cpu`; false when the OS refuses (fewer CPUs, a cpuset).
pub fn pin(cpu: usize) -> bool {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}
