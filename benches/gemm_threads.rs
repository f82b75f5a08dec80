//! What the second thread is worth on the engine's GEMM (issue 17's bar: ≥ 1.7× on a 256³
//! product), measured so that a shared host's changing speed cannot bias it: the 1-thread and the
//! 2-thread backend take turns, product by product, on the same operands, and the medians of
//! both are compared. (Criterion's separate runs of `sgemm_256` and `sgemm_256_1t` in
//! `nn_engine` are minutes apart; on a VM whose speed changes from minute to minute their ratio
//! says more about the host than about the engine.)
//!
//! `cargo bench --bench gemm_threads` (with `DEMBPO_GEMM_KERNEL=avx2+fma`, that kernel's) prints,
//! per shape and layout, the median and fastest time on 1 and 2 threads, GFLOP/s, the ratio of
//! the medians, and the 2-thread rate as a share of the two cores' FMA rate at the kernel's
//! width, which [`fma_peak`] measures before and after the products (so that the share is of the
//! host's speed in the same minutes, not of a figure from another day).

use std::time::Instant;

mod affinity;
mod fma_peak;

use dembpo::nn::backend::{KernelKind, MatMut, MatRef, packed_f32};

/// Products per backend after the warm-up.
const SAMPLES: usize = 2_000;
const WARM_UP: usize = 200;

/// (m, k, n, A transposed, B transposed, what it is in a training step).
const SHAPES: [(usize, usize, usize, bool, bool, &str); 5] = [
    (256, 256, 256, false, false, "256³, A·B"),
    (256, 256, 256, false, true, "256³, X·Wᵀ (forward)"),
    (256, 256, 256, true, false, "256³, Xᵀ·dY (weight gradient)"),
    (
        256,
        200,
        200,
        false,
        true,
        "ensemble member forward 256 × 200 → 200",
    ),
    (
        200,
        256,
        200,
        true,
        false,
        "ensemble member weight gradient",
    ),
];

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let kind = KernelKind::chosen().expect("DEMBPO_GEMM_KERNEL names a kernel this CPU runs");
    let one = packed_f32(kind, 1).expect("1-thread backend");
    let two = packed_f32(kind, 2).expect("2-thread backend");
    let load = || {
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    };
    let clock = fma_peak::clock_ghz();
    // the FMA as wide as the kernel's (the portable kernel is set against the widest there is)
    let lanes = match kind {
        KernelKind::Avx512 => Some(16),
        KernelKind::Avx2Fma => Some(8),
        KernelKind::Portable => fma_peak::lanes(),
    };
    let measure = || lanes.and_then(fma_peak::measure);
    let before = measure();
    let mut rows = Vec::new();
    let load_before = load();
    for (m, k, n, ta, tb, what) in SHAPES {
        let a: Vec<f32> = (0..m * k)
            .map(|i| ((i % 97) as f32 - 48.0) / 97.0)
            .collect();
        let b: Vec<f32> = (0..k * n)
            .map(|i| ((i % 89) as f32 - 44.0) / 89.0)
            .collect();
        let mut c = vec![0.0f32; m * n];
        let av = MatRef::row_major_or_transposed(&a, m, k, ta);
        let bv = MatRef::row_major_or_transposed(&b, k, n, tb);
        let mut times = [Vec::with_capacity(SAMPLES), Vec::with_capacity(SAMPLES)];
        for r in 0..2 * (WARM_UP + SAMPLES) {
            let (g, slot) = if r % 2 == 0 { (&one, 0) } else { (&two, 1) };
            let start = Instant::now();
            g.gemm(1.0, av, bv, 0.0, MatMut::row_major(&mut c, m, n));
            let us = start.elapsed().as_secs_f64() * 1e6;
            if r >= 2 * WARM_UP {
                times[slot].push(us);
            }
        }
        let flop = 2.0 * (m * k * n) as f64;
        let fastest: Vec<f64> = times
            .iter()
            .map(|t| t.iter().copied().fold(f64::INFINITY, f64::min))
            .collect();
        let [t1, t2] = &mut times;
        rows.push((what, flop, median(t1), fastest[0], median(t2), fastest[1]));
    }
    let after = measure();
    println!(
        "kernel {kind:?}; {SAMPLES} products per backend, taking turns; load average {load_before} before, {} after",
        load()
    );
    let peak = match (before, after) {
        (Some(b), Some(a)) => {
            println!("before the products, {}", b.describe(clock));
            println!("after the products,  {}", a.describe(clock));
            Some((b.both + a.both) / 2.0)
        }
        _ => {
            println!("no FMA rate measured (no AVX2 + FMA, or CPUs 0 and 1 cannot be pinned)");
            None
        }
    };
    println!(
        "| product | 1 thread, median (fastest) | GFLOP/s | 2 threads, median (fastest) | GFLOP/s | 2 / 1 threads | 2 threads, of the FMA rate |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for (what, flop, m1, f1, m2, f2) in rows {
        let share = peak.map_or("—".into(), |p| {
            format!("{:.0} %", 100.0 * flop / m2 / 1e3 / p)
        });
        println!(
            "| {what} | {m1:.1} µs ({f1:.1}) | {:.0} | {m2:.1} µs ({f2:.1}) | {:.0} | **{:.2}×** | {share} |",
            flop / m1 / 1e3,
            flop / m2 / 1e3,
            m1 / m2
        );
    }
    if let Some(p) = peak {
        println!(
            "(the FMA rate is the mean of the two both-at-once readings, {p:.1} GFLOP/s; the bar is ≥ 70 % on the 256³ products and ≥ 1.7× from the second thread)"
        );
    }
}
