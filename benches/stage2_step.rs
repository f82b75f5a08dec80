//! How close a stage-2 step runs to the engine's GEMM rate (issue 17: "stage 1 and stage 2
//! should run close to the engine's GEMM rate").
//!
//! One stage-2 Adam step of DEMBPO's objective (`bias = "data"`) is, per member, a forward and
//! backward pass on `batch` real rows and `batch` shift rows, then a forward pass on the holdout
//! rows of both kinds (early stopping and the guard). The bench builds the MBPO ensemble (7 × 4 ×
//! 200) at the demo's shapes (InvertedPendulum-v5: 4 + 1 inputs) and at Hopper-v5's (11 + 3),
//! with the row counts a run has there (the demo's last round: 3 750 real transitions; the
//! caller's 2 · 2048 + 10 · 1024 shift inputs), and times `stage2_update` calls of two lengths
//! with early stopping and the guard off, so that their difference is `STEPS` whole steps and
//! nothing of the call's set-up. It prints ms per step, the step's GFLOP/s from its products'
//! multiply-adds (2 FLOP each; the backward pass counts twice the forward), and a 200-wide
//! member GEMM's rate on the same backend beside it, the ceiling the step could reach.
//!
//! `cargo bench --bench stage2_step [-- --threads N]`.

use std::sync::Arc;
use std::time::Instant;

use dembpo::model::stage2::{BiasEstimate, Stage2Config, stage2_update};
use dembpo::model::{DynamicsConfig, DynamicsModel, Transitions};
use dembpo::nn::Gemm;
use dembpo::nn::backend::{KernelKind, MatMut, MatRef, packed_f32};
use dembpo_core::Direction;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Steps between the two timed calls' lengths.
const STEPS: usize = 20;
/// Steps of the shorter call (its first sizes the objective's buffers).
const BASE: usize = 2;
/// Timed pairs of calls; the median difference is reported.
const PAIRS: usize = 5;
/// Real transitions (the demo's data at its last round).
const REAL: usize = 3_750;

/// `n` transitions of a noisy linear system with `obs` state and `act` action dimensions.
struct Data {
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next: Vec<f32>,
    dims: (usize, usize),
}

impl Data {
    fn new(n: usize, (obs, act): (usize, usize), seed: u64) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut d = Data {
            obs: vec![],
            act: vec![],
            rew: vec![],
            next: vec![],
            dims: (obs, act),
        };
        for _ in 0..n {
            let s: Vec<f32> = (0..obs).map(|_| rng.random_range(-1.0..1.0)).collect();
            let u: Vec<f32> = (0..act).map(|_| rng.random_range(-1.0..1.0)).collect();
            for j in 0..obs {
                let drive = u[j % act] * 0.3 + s[(j + 1) % obs] * 0.1;
                d.next
                    .push(0.8 * s[j] + drive + rng.random_range(-0.05..0.05));
            }
            d.rew.push(s[0] * s[1 % obs] - 0.1 * u[0] * u[0]);
            d.obs.extend(s);
            d.act.extend(u);
        }
        d
    }

    fn view(&self) -> Transitions<'_> {
        Transitions {
            obs: &self.obs,
            actions: &self.act,
            rewards: &self.rew,
            next_obs: &self.next,
            obs_dim: self.dims.0,
            act_dim: self.dims.1,
        }
    }

    /// Raw model inputs (s, a), `n` of them cycling over the transitions.
    fn inputs(&self, n: usize) -> Vec<f32> {
        let (o, a) = self.dims;
        (0..n)
            .flat_map(|k| {
                let i = k % self.rew.len();
                self.obs[i * o..(i + 1) * o]
                    .iter()
                    .chain(&self.act[i * a..(i + 1) * a])
                    .copied()
                    .collect::<Vec<_>>()
            })
            .collect()
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Multiply-adds of one row through every layer of one member.
fn macs_per_row(d_in: usize, hidden: &[usize], d_out: usize) -> usize {
    let mut widths = vec![d_in];
    widths.extend_from_slice(hidden);
    widths.push(d_out);
    widths.windows(2).map(|w| w[0] * w[1]).sum()
}

/// Median seconds of a 1024 × 200 → 200 member product (X·Wᵀ) on `gemm`.
fn member_gemm_seconds(gemm: &dyn Gemm<f32>) -> (f64, f64) {
    let (m, k, n) = (1024, 200, 200);
    let a: Vec<f32> = (0..m * k).map(|i| ((i % 97) as f32) * 0.01).collect();
    let b: Vec<f32> = (0..n * k).map(|i| ((i % 89) as f32) * 0.01).collect();
    let mut c = vec![0.0f32; m * n];
    let mut times = Vec::new();
    for it in 0..600 {
        let t = Instant::now();
        gemm.gemm(
            1.0,
            MatRef::row_major_or_transposed(&a, m, k, false),
            MatRef::row_major_or_transposed(&b, k, n, true),
            0.0,
            MatMut::row_major(&mut c, m, n),
        );
        if it >= 100 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let s = median(&mut times);
    (s, 2.0 * (m * k * n) as f64 / s / 1e9)
}

fn main() {
    let threads = std::env::args()
        .skip_while(|a| a != "--threads")
        .nth(1)
        .map(|t| t.parse::<usize>().expect("--threads N"))
        .unwrap_or(2);
    let kind = KernelKind::detect();
    let gemm = packed_f32(kind, threads).expect("backend");
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "kernel {}, {threads} thread(s); load average {}",
        kind.name(),
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    let (gemm_s, gemm_rate) = member_gemm_seconds(&*gemm);
    println!(
        "member product 1024 × 200 → 200 (X·Wᵀ): {:.1} µs, {gemm_rate:.0} GFLOP/s",
        gemm_s * 1e6
    );
    println!("| shapes | ms per step | GFLOP/s | share of the member product's rate |");
    println!("|---|---:|---:|---:|");
    for (name, dims) in [
        ("InvertedPendulum-v5 (4 + 1 → 5)", (4, 1)),
        ("Hopper-v5 (11 + 3 → 12)", (11, 3)),
    ] {
        let (first, second) = (Data::new(REAL, dims, 1), Data::new(REAL, dims, 2));
        let base = DynamicsConfig::mbpo(Direction::Forward);
        let cfg = DynamicsConfig {
            max_epochs: Some(2),
            ..base.clone()
        };
        let mut m = DynamicsModel::new(cfg, dims.0, dims.1, Arc::clone(&gemm), 11).expect("model");
        m.train(&first.view()).expect("stage 1");
        let m1 = m.clone();
        m.train(&second.view()).expect("stage 1");
        let stage2 = Stage2Config::default();
        let shift = first.inputs(2 * stage2.holdout_rows + 10 * stage2.batch);
        let call = |steps: usize| -> f64 {
            let cfg = Stage2Config {
                max_steps: steps,
                patience: steps + 1,
                bias: BiasEstimate::Data,
                guard_tolerance: f64::INFINITY,
                ..stage2.clone()
            };
            let mut m2 = m.clone();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
            let t = Instant::now();
            let report = stage2_update(&mut m2, &m1, 0.8, &second.view(), &shift, &cfg, &mut rng)
                .expect("stage 2");
            let s = t.elapsed().as_secs_f64();
            assert_eq!(report.steps, steps, "stage 2 stopped early");
            s
        };
        call(BASE);
        let mut per_step: Vec<f64> = (0..PAIRS)
            .map(|_| (call(BASE + STEPS) - call(BASE)) / STEPS as f64)
            .collect();
        let s = median(&mut per_step);
        // rows per step: the train batches of both kinds (forward + backward = 3 forwards) and
        // the holdout rows of both kinds (forward only)
        let d_in = dims.0 + dims.1;
        let macs = macs_per_row(d_in, &base.hidden, 2 * (dims.0 + 1));
        let real_hold = stage2.holdout_rows.min(m.holdout_rows().len());
        let shift_hold = stage2.holdout_rows.min(shift.len() / d_in / 5);
        let rows = 3 * 2 * stage2.batch + real_hold + shift_hold;
        let flop = 2.0 * (base.members * rows * macs) as f64;
        let rate = flop / s / 1e9;
        println!(
            "| {name}, {REAL} real rows ({real_hold} held out per step), {shift_hold} shift rows held out | {:.1} | {rate:.0} | {:.0} % |",
            s * 1e3,
            100.0 * rate / gemm_rate
        );
    }
}
