//! The CPU's f32 FMA rate as it is right now, for `gemm_threads`'s share of peak (issue 17's
//! bar: a 256³ product on 2 threads at ≥ 70 % of the FMA peak).
//!
//! A loop of 12 independent chains of fused multiply-adds, as wide as the widest FMA the GEMM
//! kernel uses (16 lanes with AVX-512F, 8 with AVX2 + FMA), on CPU 0 alone, CPU 1 alone and
//! both at once (one thread pinned to each). Twelve chains cover the FMA latency of every CPU
//! the project runs on (4 cycles × 2 pipes needs 8). On a shared virtual machine the rate moves
//! with the host (it has read 117 and 52–93 GFLOP/s per core on the same Zen 4 guest on
//! different days), so the bench measures it in the same invocation as the products it is set
//! against, before and after them.
//!
//! Peak = cores × clock × FLOP per cycle: the probe reports the measured rate, the clock
//! `/proc/cpuinfo` gives (on a KVM guest, the host's nominal or TSC frequency, not the boost
//! clock) and the FLOP per cycle the two imply. 32 f32 FLOP per cycle is what two 256-bit FMA
//! pipes give (AMD Zen 2–4, Intel without AVX-512's second FMA unit); 64 is two 512-bit pipes.

use std::sync::{Arc, Barrier};
use std::time::Instant;

use crate::affinity::pin;

/// FMA iterations per measurement (12 chains each): ≈ 0.2–0.4 s at 100 GFLOP/s and 16 lanes.
const ITERATIONS: u64 = 150_000_000;
const CHAINS: usize = 12;

/// One reading: GFLOP/s on CPU 0, on CPU 1, and on both at once (the two threads' FLOP over the
/// wall time from their common start to the later finish).
#[derive(Clone, Copy, Debug)]
pub struct Reading {
    pub lanes: usize,
    pub cpu0: f64,
    pub cpu1: f64,
    pub both: f64,
}

/// The lanes of the widest FMA this CPU has, `None` without one (the portable kernel's CPUs).
pub fn lanes() -> Option<usize> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return Some(16);
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Some(8);
        }
    }
    None
}

/// Runs the loop on the calling thread; returns the FLOP done (2 per lane per FMA). Only called
/// with what `lanes()` returned, so never off x86-64.
fn run_chains(lanes: usize) -> f64 {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `lanes` came from `lanes()`, which checked the features each loop needs.
    unsafe {
        if lanes == 16 {
            chains_avx512(ITERATIONS)
        } else {
            chains_avx2(ITERATIONS)
        }
    }
    (ITERATIONS * CHAINS as u64 * lanes as u64 * 2) as f64
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn chains_avx512(n: u64) {
    use std::arch::x86_64::*;
    let (b, c) = (_mm512_set1_ps(1.000_000_1), _mm512_set1_ps(1e-7));
    let mut a: [__m512; CHAINS] = std::array::from_fn(|i| _mm512_set1_ps(i as f32));
    for _ in 0..n {
        for v in a.iter_mut() {
            *v = _mm512_fmadd_ps(*v, b, c);
        }
    }
    std::hint::black_box(a);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chains_avx2(n: u64) {
    use std::arch::x86_64::*;
    let (b, c) = (_mm256_set1_ps(1.000_000_1), _mm256_set1_ps(1e-7));
    let mut a: [__m256; CHAINS] = std::array::from_fn(|i| _mm256_set1_ps(i as f32));
    for _ in 0..n {
        for v in a.iter_mut() {
            *v = _mm256_fmadd_ps(*v, b, c);
        }
    }
    std::hint::black_box(a);
}

/// GFLOP/s of the loop on each of `cpus` at once, one pinned thread per CPU; `None` when a
/// thread cannot be pinned.
fn rate_on(cpus: &[usize], lanes: usize) -> Option<f64> {
    let start = Arc::new(Barrier::new(cpus.len() + 1));
    let workers: Vec<_> = cpus
        .iter()
        .map(|&cpu| {
            let start = Arc::clone(&start);
            std::thread::spawn(move || {
                let pinned = pin(cpu);
                start.wait();
                pinned.then(|| run_chains(lanes))
            })
        })
        .collect();
    start.wait();
    let t0 = Instant::now();
    let mut flop = 0.0;
    for w in workers {
        flop += w.join().ok()??;
    }
    Some(flop / t0.elapsed().as_secs_f64() / 1e9)
}

/// CPU 0, CPU 1 and both at once with FMAs `width` lanes wide (16 or 8, at most [`lanes()`]);
/// `None` where CPUs 0 and 1 cannot be pinned.
pub fn measure(width: usize) -> Option<Reading> {
    assert!(
        lanes() >= Some(width) && (width == 8 || width == 16),
        "no {width}-lane FMA here"
    );
    Some(Reading {
        lanes: width,
        cpu0: rate_on(&[0], width)?,
        cpu1: rate_on(&[1], width)?,
        both: rate_on(&[0, 1], width)?,
    })
}

/// The clock `/proc/cpuinfo` reports for the first CPU, in GHz.
pub fn clock_ghz() -> Option<f64> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("cpu MHz"))?;
    let mhz: f64 = line.split(':').nth(1)?.trim().parse().ok()?;
    Some(mhz / 1e3)
}

impl Reading {
    /// One line: the three rates and, with a clock, the FLOP per cycle they imply.
    pub fn describe(&self, clock: Option<f64>) -> String {
        // ⚠ On a VM the clock /proc/cpuinfo gives is nominal: a core that boosts shows more
        // FLOP per cycle than its pipes give, so the line also says what clock 32 would mean.
        let per_cycle = clock.map_or(String::new(), |ghz| {
            let core = self.both / 2.0;
            format!(
                "; at the {ghz:.2} GHz /proc/cpuinfo reports, {:.1} FLOP per cycle per core \
                 (at 32, two 256-bit FMA pipes, the clock would be {:.2} GHz; at 64, {:.2} GHz)",
                core / ghz,
                core / 32.0,
                core / 64.0
            )
        });
        format!(
            "{}-lane FMA loop: CPU 0 {:.1}, CPU 1 {:.1}, both at once {:.1} GFLOP/s{per_cycle}",
            self.lanes, self.cpu0, self.cpu1, self.both
        )
    }
}
