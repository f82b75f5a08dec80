//! Single-state latency of the core's inference engines, Hopper preset (issue 3 bars on this
//! machine: ensemble step with all 7 members ≤ 150 µs, actor call ≤ 15 µs).
//! `cargo bench --bench core_inference`

#[path = "../tests/core_common/mod.rs"]
mod core_common;

use core_common::*;
use criterion::{Criterion, black_box, criterion_group, criterion_main};
use dembpo_core::EliteChoice;
use dembpo_core::weights::WeightDtype;
use rand::SeedableRng;

/// On-CPU nanoseconds of the current thread (`CLOCK_THREAD_CPUTIME_ID`, exact at every read,
/// unlike /proc's schedstat, which advances at scheduler ticks), so the per-call cost can be read
/// even when other jobs share the 2 cores (criterion's wall times then include time the thread
/// spent waiting for a core).
fn thread_cpu_ns() -> Option<u64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_THREAD_CPUTIME_ID is always supported on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (rc == 0).then(|| ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
}

/// Criterion's `iter_custom` body: `iters` runs of `f` timed in thread CPU time.
fn cpu_time(iters: u64, mut f: impl FnMut()) -> std::time::Duration {
    let start = thread_cpu_ns().unwrap_or(0);
    for _ in 0..iters {
        f();
    }
    std::time::Duration::from_nanos(thread_cpu_ns().unwrap_or(0).saturating_sub(start))
}

/// Median over 7 rounds of on-CPU µs per call of `f`.
fn cpu_us_per_call(mut f: impl FnMut(), calls: u32) -> Option<f64> {
    let mut v = Vec::new();
    for _ in 0..7 {
        let t0 = thread_cpu_ns()?;
        for _ in 0..calls {
            f();
        }
        v.push((thread_cpu_ns()? - t0) as f64 / 1e3 / f64::from(calls));
    }
    v.sort_by(f64::total_cmp);
    Some(v[3])
}

fn bench(c: &mut Criterion) {
    let ens_blob = hopper_ensemble_blob(1);
    let ens_bf16_blob = hopper_ensemble_blob_with(1, WeightDtype::Bf16);
    let actor_blob = hopper_actor_blob(2);
    let mut ens = Box::new(HopperEnsemble::from_blob(&ens_blob).unwrap());
    let mut ens_bf16 = Box::new(HopperEnsemble::from_blob(&ens_bf16_blob).unwrap());
    let mut actor = Box::new(HopperActor::from_blob(&actor_blob).unwrap());
    let s: [f32; HOPPER_S] = core::array::from_fn(|i| 0.1 * i as f32 - 0.5);
    let a = [0.2f32, -0.3, 0.4];
    let t = HOPPER_S + 1;
    let mut means = vec![0.0f32; MEMBERS * t];
    let mut logvars = vec![0.0f32; MEMBERS * t];
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(0);

    if let (Some(e), Some(eb), Some(p)) = (
        cpu_us_per_call(
            || {
                ens.all_members_into(black_box(&s), &a, &mut means, &mut logvars)
                    .unwrap()
            },
            500,
        ),
        cpu_us_per_call(
            || {
                ens_bf16
                    .all_members_into(black_box(&s), &a, &mut means, &mut logvars)
                    .unwrap()
            },
            500,
        ),
        cpu_us_per_call(
            || {
                let mut act = [0.0f32; HOPPER_A];
                actor
                    .act_deterministic_into(black_box(&s), &mut act)
                    .unwrap();
                black_box(act);
            },
            5000,
        ),
    ) {
        println!(
            "on-CPU time per call (median of 7): ensemble all 7 members {e:.1} µs f32, {eb:.1} µs bf16 (bar 150), actor {p:.2} µs (bar 15)"
        );
    }
    c.bench_function("core/ensemble_all_7_members (Hopper 14->4x200->24)", |b| {
        b.iter(|| {
            ens.all_members_into(black_box(&s), black_box(&a), &mut means, &mut logvars)
                .unwrap();
            black_box(&means);
        })
    });
    c.bench_function("core/ensemble_all_7_members_bf16 (Hopper)", |b| {
        b.iter(|| {
            ens_bf16
                .all_members_into(black_box(&s), black_box(&a), &mut means, &mut logvars)
                .unwrap();
            black_box(&means);
        })
    });
    // The two bar workloads again, timed in thread CPU time (not inflated by waiting for a core).
    c.bench_function(
        "core/ensemble_all_7_members_cpu (f32, thread CPU time)",
        |b| {
            b.iter_custom(|iters| {
                cpu_time(iters, || {
                    ens.all_members_into(black_box(&s), black_box(&a), &mut means, &mut logvars)
                        .unwrap();
                    black_box(&means);
                })
            })
        },
    );
    c.bench_function(
        "core/ensemble_all_7_members_bf16_cpu (thread CPU time)",
        |b| {
            b.iter_custom(|iters| {
                cpu_time(iters, || {
                    ens_bf16
                        .all_members_into(black_box(&s), black_box(&a), &mut means, &mut logvars)
                        .unwrap();
                    black_box(&means);
                })
            })
        },
    );
    c.bench_function("core/ensemble_step_one_elite (Hopper)", |b| {
        let (mut next, mut r) = ([0.0f32; HOPPER_S], 0.0f32);
        b.iter(|| {
            ens.step_into(
                black_box(&s),
                black_box(&a),
                EliteChoice::Random,
                &mut rng,
                &mut next,
                &mut r,
            )
            .unwrap();
            black_box(&next);
        })
    });
    c.bench_function("core/ensemble_step_with_disagreement (5 elites)", |b| {
        let (mut next, mut r) = ([0.0f32; HOPPER_S], 0.0f32);
        b.iter(|| {
            black_box(
                ens.step_with_disagreement_into(black_box(&s), &a, &mut rng, &mut next, &mut r)
                    .unwrap(),
            );
        })
    });
    c.bench_function("core/actor_deterministic (Hopper 11->256->256->6)", |b| {
        let mut act = [0.0f32; HOPPER_A];
        b.iter(|| {
            actor
                .act_deterministic_into(black_box(&s), &mut act)
                .unwrap();
            black_box(&act);
        })
    });
    c.bench_function("core/actor_deterministic_cpu (thread CPU time)", |b| {
        let mut act = [0.0f32; HOPPER_A];
        b.iter_custom(|iters| {
            cpu_time(iters, || {
                actor
                    .act_deterministic_into(black_box(&s), &mut act)
                    .unwrap();
                black_box(&act);
            })
        })
    });
    c.bench_function("core/actor_sample (Hopper)", |b| {
        let mut act = [0.0f32; HOPPER_A];
        b.iter(|| {
            black_box(
                actor
                    .act_sample_into(black_box(&s), &mut rng, &mut act)
                    .unwrap(),
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
