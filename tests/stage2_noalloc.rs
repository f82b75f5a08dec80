//! No allocation inside a stage-2 step (issue 17), for every objective: a counting global
//! allocator around [`stage2_update`], which runs its Adam steps and holdout evaluations in one
//! call.
//!
//! Stage 2 sizes its buffers when a call starts and on its first step, so one call's own
//! allocations are not zero; its steps' must be. Two calls from the same models, seed and rows,
//! the one `EXTRA` Adam steps (each with its holdout evaluation) longer than the other, make the
//! same allocations up to the first one's end: the difference is what those `EXTRA` steps
//! allocated, and it must be 0. Early stopping is off (patience above the budget), and each
//! report must show every step taken, so the steps compared are real ones. One throwaway call
//! first sizes the GEMM backend's packing buffers.
//!
//! A `harness = false` test (`tests/Cargo.toml`): no libtest threads allocate meanwhile.

use std::sync::Arc;

use dembpo::model::stage2::{BiasEstimate, Stage2Config, stage2_update};
use dembpo::model::{DynamicsConfig, DynamicsModel, Transitions};
use dembpo::nn::backend::{DEFAULT_THREADS, default_f32};
use dembpo::nn::{Gemm, ReferenceGemm};
use dembpo_core::Direction;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

mod alloc_count;

/// Steps of the shorter call: the first sizes the objective's buffers.
const WARM: usize = 2;
/// Steps the longer call adds, whose allocations are counted.
const EXTRA: usize = 5;

/// `n` transitions of a small noisy linear system (3-dim state, 1-dim action).
struct Data {
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next: Vec<f32>,
}

impl Data {
    fn new(n: usize, seed: u64) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut d = Data {
            obs: vec![],
            act: vec![],
            rew: vec![],
            next: vec![],
        };
        for _ in 0..n {
            let s: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let u: f32 = rng.random_range(-1.0..1.0);
            let noise: [f32; 3] = std::array::from_fn(|_| rng.random_range(-0.05..0.05));
            d.obs.extend(s);
            d.act.push(u);
            d.rew.push(s[0] * s[1]);
            d.next.extend([
                0.8 * s[0] + 0.1 * s[1] + 0.3 * u + noise[0],
                -0.1 * s[0] + 0.9 * s[1] + noise[1],
                0.2 * s[1] + 0.7 * s[2] - 0.2 * u + noise[2],
            ]);
        }
        d
    }

    fn view(&self) -> Transitions<'_> {
        Transitions {
            obs: &self.obs,
            actions: &self.act,
            rewards: &self.rew,
            next_obs: &self.next,
            obs_dim: 3,
            act_dim: 1,
        }
    }

    /// Raw model inputs (s, a), standing in for stage 2's shift inputs.
    fn inputs(&self) -> Vec<f32> {
        (0..self.rew.len())
            .flat_map(|i| {
                self.obs[i * 3..i * 3 + 3]
                    .iter()
                    .copied()
                    .chain([self.act[i]])
            })
            .collect()
    }
}

/// (M1, M2): a model after a short stage 1 on `first`, and the same after another on `second`.
fn models(gemm: Arc<dyn Gemm<f32>>, first: &Data, second: &Data) -> (DynamicsModel, DynamicsModel) {
    let cfg = DynamicsConfig {
        hidden: vec![32, 32],
        members: 4,
        elites: 3,
        max_epochs: Some(3),
        ..DynamicsConfig::mbpo(Direction::Forward)
    };
    let mut m = DynamicsModel::new(cfg, 3, 1, gemm, 11).unwrap();
    m.train(&first.view()).unwrap();
    let m1 = m.clone();
    m.train(&second.view()).unwrap();
    (m1, m)
}

/// Allocations of one stage-2 call of `steps` Adam steps with `bias` from fresh copies of
/// `(m1, m2)`.
fn allocations(
    (m1, m2): &(DynamicsModel, DynamicsModel),
    second: &Data,
    shift: &[f32],
    bias: BiasEstimate,
    steps: usize,
) -> usize {
    let cfg = Stage2Config {
        max_steps: steps,
        batch: 128,
        patience: steps + 1,
        bias,
        holdout_rows: 128,
        guard_tolerance: f64::INFINITY,
        ..Stage2Config::default()
    };
    let lambda = if bias == BiasEstimate::Usbpo {
        0.5
    } else {
        0.8
    };
    let (m1, mut m2) = (m1.clone(), m2.clone());
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let before = alloc_count::allocations();
    let report = stage2_update(&mut m2, &m1, lambda, &second.view(), shift, &cfg, &mut rng);
    let allocs = alloc_count::allocations() - before;
    let report = report.unwrap();
    assert_eq!(
        report.steps, steps,
        "{bias:?}: stage 2 stopped early: {report:?}"
    );
    allocs
}

fn main() {
    let (first, second) = (Data::new(600, 1), Data::new(900, 2));
    let shift = first.inputs();
    let backends: [(&str, Arc<dyn Gemm<f32>>); 2] = [
        (
            "the default backend on 2 threads",
            default_f32(DEFAULT_THREADS).unwrap(),
        ),
        ("ReferenceGemm", Arc::new(ReferenceGemm)),
    ];
    let mut failed = Vec::new();
    for (backend, gemm) in backends {
        let pair = models(gemm, &first, &second);
        for bias in [
            BiasEstimate::Usbpo,
            BiasEstimate::Data,
            BiasEstimate::Disagreement,
        ] {
            allocations(&pair, &second, &shift, bias, WARM + EXTRA);
            let short = allocations(&pair, &second, &shift, bias, WARM);
            let long = allocations(&pair, &second, &shift, bias, WARM + EXTRA);
            let per_steps = long as isize - short as isize;
            eprintln!(
                "stage 2 ({bias:?}) over {backend}: {short} allocations in a call of {WARM} \
                 steps, {long} in one of {}: {per_steps} in {EXTRA} steps",
                WARM + EXTRA
            );
            if per_steps != 0 {
                failed.push(format!(
                    "{bias:?} over {backend}: {per_steps} allocations in {EXTRA} steps"
                ));
            }
        }
    }
    if !failed.is_empty() {
        eprintln!("stage2_noalloc: 0 passed, 1 failed");
        panic!("a stage-2 step allocated:\n  {}", failed.join("\n  "));
    }
    println!("stage2_noalloc: 1 passed, 0 failed");
}
