//! No allocation inside a training step (issues 4 and 14): a counting global allocator around
//! the engine's steps, after the workspaces and packing buffers were sized by one warm-up step.
//!
//! - Over an allocation-free GEMM ([`ReferenceGemm`]) the steps allocate nothing at all: the
//!   engine's own code (layers, heads, losses, Adam, inference) is allocation-free.
//! - Over the packed backend with every kernel this CPU runs (AVX-512, AVX2 + FMA, portable),
//!   on 1 and on 2 threads, neither; the kernel the CPU selects by default is named first.
//!
//! `DEMBPO_NOALLOC_PROBE=1` adds one allocation to every critic step, to show that the test
//! fails when a step allocates. A `harness = false` test (root `Cargo.toml`): no libtest
//! threads allocate meanwhile.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use dembpo::nn::backend::{DEFAULT_THREADS, KernelKind, packed_f32};
use dembpo::nn::ensemble::{EnsembleSpec, GaussianEnsemble};
use dembpo::nn::init::fill_uniform;
use dembpo::nn::loss::mse_with_grad;
use dembpo::nn::tanh_gaussian::{
    TanhGaussianWorkspace, backward_with_workspace, sample_with_workspace,
};
use dembpo::nn::{
    Activation, Adam, AdamConfig, Backward, Gemm, MatMut, MatRef, Mlp, MlpSpec, ReferenceGemm,
};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

mod alloc_count;
use alloc_count::allocations;

/// A GEMM wrapper counting calls, to bound the backend's own allocations.
#[derive(Debug)]
struct CountingGemm(Arc<dyn Gemm<f32>>, AtomicUsize);

impl Gemm<f32> for CountingGemm {
    fn gemm(
        &self,
        alpha: f32,
        a: MatRef<'_, f32>,
        b: MatRef<'_, f32>,
        beta: f32,
        c: MatMut<'_, f32>,
    ) {
        self.1.fetch_add(1, Ordering::SeqCst);
        self.0.gemm(alpha, a, b, beta, c);
    }

    // the backend's threads, so that the member-parallel passes run (their per-share products
    // are not counted as calls, only their allocations)
    fn shares(&self) -> usize {
        self.0.shares()
    }

    fn for_each_share(&self, f: &(dyn Fn(usize, &dyn Gemm<f32>) + Sync)) {
        self.1.fetch_add(1, Ordering::SeqCst);
        self.0.for_each_share(f);
    }
}

/// (allocations, GEMM calls) of running `f` `reps` times.
fn count(gemm: &CountingGemm, reps: usize, mut f: impl FnMut()) -> (usize, usize) {
    let (a0, g0) = (allocations(), gemm.1.load(Ordering::SeqCst));
    for _ in 0..reps {
        f();
    }
    (allocations() - a0, gemm.1.load(Ordering::SeqCst) - g0)
}

fn random(n: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<f32> {
    let mut v = vec![0.0; n];
    fill_uniform(&mut v, 1.0, rng);
    v
}

/// SAC-like and MBPO-like steps over `gemm`; returns (allocations, GEMM calls) of each.
fn steps(gemm: Arc<CountingGemm>) -> Vec<(&'static str, usize, usize)> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    let backend: Arc<dyn Gemm<f32>> = gemm.clone();
    let (s, a, batch) = (11, 3, 32);
    let mut out = Vec::new();
    let probe = probe();

    // critic step with input gradients (the actor loss's path) + Adam
    let mut critic = Mlp::new(
        MlpSpec::plain(s + a, &[64, 64], 1, Activation::Relu),
        backend.clone(),
        &mut rng,
    )
    .unwrap();
    let mut cws = critic.workspace(batch);
    let mut cadam = Adam::new(
        AdamConfig::with_lr(3e-4).with_max_grad_norm(10.0),
        critic.params(),
    );
    let (x, target) = (random(batch * (s + a), &mut rng), random(batch, &mut rng));
    let mut grad = vec![0.0; batch];
    let mut target_critic = critic.params().clone();
    let mut critic_step = || {
        critic.params_mut().zero_grad();
        let q = critic.forward_with_workspace(&x, &mut cws).unwrap();
        mse_with_grad(q, &target, 0.5, &mut grad);
        critic
            .backward_with_workspace(&grad, &mut cws, Backward::BOTH)
            .unwrap();
        cadam.step(critic.params_mut()).unwrap();
        if probe {
            std::hint::black_box(vec![0u8; 64]);
        }
        target_critic
            .polyak_update_from(critic.params(), 5e-3)
            .unwrap();
    };
    critic_step();
    let (allocs, calls) = count(&gemm, 10, &mut critic_step);
    out.push(("critic step", allocs, calls));

    // actor step through the tanh-Gaussian head
    let mut actor = Mlp::new(
        MlpSpec::plain(s, &[64, 64], 2 * a, Activation::Relu),
        backend.clone(),
        &mut rng,
    )
    .unwrap();
    let mut aws = actor.workspace(batch);
    let mut tg = TanhGaussianWorkspace::new(a, batch);
    let mut aadam = Adam::new(AdamConfig::with_lr(3e-4), actor.params());
    let (obs, noise) = (random(batch * s, &mut rng), random(batch * a, &mut rng));
    let (ga, gl) = (vec![0.1; batch * a], vec![1.0 / batch as f32; batch]);
    let mut graw = vec![0.0; batch * 2 * a];
    let mut actor_step = || {
        actor.params_mut().zero_grad();
        let raw = actor.forward_with_workspace(&obs, &mut aws).unwrap();
        sample_with_workspace(raw, &noise, &mut tg).unwrap();
        backward_with_workspace(&tg, &ga, &gl, &mut graw).unwrap();
        actor
            .backward_with_workspace(&graw, &mut aws, Backward::PARAMS)
            .unwrap();
        aadam.step(actor.params_mut()).unwrap();
    };
    actor_step();
    let (allocs, calls) = count(&gemm, 10, &mut actor_step);
    out.push(("actor step", allocs, calls));

    // dynamics ensemble NLL step and inference
    let mut ens =
        GaussianEnsemble::new(&EnsembleSpec::mbpo(7, s + a, s + 1), backend, &mut rng).unwrap();
    let mut ews = ens.workspace(batch);
    let mut eadam = Adam::new(AdamConfig::with_lr(1e-3), ens.params());
    let ex = random(7 * batch * (s + a), &mut rng);
    let ey = random(7 * batch * (s + 1), &mut rng);
    let mut ens_step = || {
        ens.nll_step_with_workspace(&ex, &ey, &mut ews, &mut eadam)
            .unwrap();
    };
    ens_step();
    let (allocs, calls) = count(&gemm, 5, &mut ens_step);
    out.push(("ensemble step", allocs, calls));

    let mut pws = ens.predict_workspace(batch);
    let (mut mean, mut logvar) = (
        vec![0.0; 7 * batch * (s + 1)],
        vec![0.0; 7 * batch * (s + 1)],
    );
    let mut predict = || {
        ens.predict_with_workspace(&ex, &mut pws, &mut mean, &mut logvar)
            .unwrap()
    };
    predict();
    let (allocs, calls) = count(&gemm, 5, &mut predict);
    out.push(("ensemble inference", allocs, calls));
    out
}

/// Whether the probe that allocates inside the critic step is on.
fn probe() -> bool {
    std::env::var_os("DEMBPO_NOALLOC_PROBE").is_some_and(|v| v == "1")
}

fn main() {
    let mut failed = Vec::new();
    let mut check = |backend: &str, steps: Vec<(&'static str, usize, usize)>| {
        for (what, allocs, calls) in steps {
            eprintln!(
                "{what} over {backend}: {allocs} allocations, {calls} GEMM calls or share dispatches"
            );
            assert!(calls > 0, "{what} made no GEMM call");
            if allocs != 0 {
                failed.push(format!("{what} over {backend}: {allocs} allocations"));
            }
        }
    };
    let selected = KernelKind::detect();
    eprintln!(
        "this CPU selects the {} kernel; it also runs: {:?}",
        selected.name(),
        KernelKind::ALL
            .into_iter()
            .filter(|k| k.available() && *k != selected)
            .map(KernelKind::name)
            .collect::<Vec<_>>()
    );
    check(
        "ReferenceGemm",
        steps(Arc::new(CountingGemm(
            Arc::new(ReferenceGemm),
            AtomicUsize::new(0),
        ))),
    );
    let kinds = std::iter::once(selected).chain(
        KernelKind::ALL
            .into_iter()
            .filter(|k| k.available() && *k != selected),
    );
    let mut backends = 0;
    for kind in kinds {
        for threads in [DEFAULT_THREADS, 1] {
            let gemm = packed_f32(kind, threads).unwrap();
            let name = format!("the {} kernel on {threads} thread(s)", kind.name());
            check(
                &name,
                steps(Arc::new(CountingGemm(gemm, AtomicUsize::new(0)))),
            );
            backends += 1;
        }
    }
    assert!(backends >= 2, "the portable kernel at least");
    if !failed.is_empty() {
        eprintln!("nn_noalloc: 0 passed, 1 failed");
        panic!("a training step allocated:\n  {}", failed.join("\n  "));
    }
    println!("nn_noalloc: 1 passed, 0 failed");
}
