//! How far apart the machine's first two CPUs are right now: the one-way latency of a cache line
//! handed back and forth between two threads pinned to CPUs 0 and 1.
//!
//! On the project's KVM guest this moves between ≈ 25–46 ns and ≈ 165–199 ns from minute to
//! minute (AMD EPYC, 2026-12-24), as the host places the two virtual CPUs near each other or
//! far apart. What it costs depends on how much data the two threads share: Adam's update of
//! 210 696 weights that both cores have just read took 139 µs in a near placement and 760 µs in
//! a far one (51 µs when only the updating cores had read them). It is not the whole story of
//! the host's moods: 2-thread SAC updates also switch between ≈ 2.9 and ≈ 4.2 ms (SB3's between
//! ≈ 7.7 and ≈ 10.2 ms, in the same rounds) while this latency stays near (benches/RESULTS.md,
//! 2026-12-24). The side-by-side scripts print it before every round beside the round's times.
//!
//! `cargo bench --bench core_to_core` prints `core-to-core one-way latency: N ns (CPUs 0 and 1)`
//! (the median of 5 runs of 50 000 round trips, each timed from when both threads are pinned),
//! or says why it could not measure.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Instant;

mod affinity;
use affinity::pin;

const ROUND_TRIPS: u32 = 50_000;
const RUNS: usize = 5;
/// What the other thread writes once it runs pinned.
const READY: u32 = 2;

/// Seconds per round trip of one run, or `None` when a thread cannot be pinned. The waits are
/// bare loads, without `spin_loop()`: a PAUSE on each turn adds tens of ns to every hand-off and
/// hides the difference between the placements.
fn one_run() -> Option<f64> {
    let flag = Arc::new(AtomicU32::new(0));
    let other = {
        let flag = Arc::clone(&flag);
        std::thread::spawn(move || {
            if !pin(1) {
                flag.store(u32::MAX, Ordering::Release);
                return false;
            }
            flag.store(READY, Ordering::Release);
            for _ in 0..ROUND_TRIPS {
                loop {
                    match flag.load(Ordering::Acquire) {
                        1 => break,
                        u32::MAX => return false,
                        _ => {}
                    }
                }
                flag.store(0, Ordering::Release);
            }
            true
        })
    };
    if !pin(0) {
        flag.store(u32::MAX, Ordering::Release);
        let _ = other.join();
        return None;
    }
    // the clock starts once the other thread runs pinned (its start-up takes ~1 ms)
    loop {
        match flag.load(Ordering::Acquire) {
            READY => break,
            u32::MAX => {
                let _ = other.join();
                return None;
            }
            _ => std::thread::yield_now(),
        }
    }
    let start = Instant::now();
    for _ in 0..ROUND_TRIPS {
        flag.store(1, Ordering::Release);
        loop {
            match flag.load(Ordering::Acquire) {
                0 => break,
                u32::MAX => {
                    let _ = other.join();
                    return None;
                }
                _ => {}
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    other
        .join()
        .ok()?
        .then_some(seconds / f64::from(ROUND_TRIPS))
}

fn main() {
    let mut trips: Vec<f64> = Vec::with_capacity(RUNS);
    for _ in 0..RUNS {
        match one_run() {
            Some(t) => trips.push(t),
            None => {
                println!(
                    "core-to-core one-way latency: not measured (cannot pin threads to CPUs 0 and 1)"
                );
                return;
            }
        }
    }
    trips.sort_by(f64::total_cmp);
    let one_way_ns = trips[RUNS / 2] / 2.0 * 1e9;
    println!("core-to-core one-way latency: {one_way_ns:.0} ns (CPUs 0 and 1)");
}
