//! bf16 weight storage: a bf16 blob evaluates exactly (bit for bit) as the f32 blob whose weights
//! are the bf16-rounded values, and its error against the unrounded f32 network is stated here
//! for the Hopper preset architecture (7 members × 4×200 SiLU, 14 → 24, PyTorch-like init).
//! Run with `-- --nocapture` to see the error figures.
#![allow(clippy::needless_range_loop)]

use dembpo_core::activation::Activation;
use dembpo_core::weights::{
    DenseRef, EnsembleRef, MemberRef, NetworkRef, WeightDtype, bf16_to_f32, encode_with_into,
    encoded_len_with, f32_to_bf16,
};
use dembpo_core::{Direction, Ensemble};

const S: usize = 11;
const A: usize = 3;
const T: usize = S + 1;
const E: usize = 7;
const HIDDEN: usize = 200;
const DEPTH: usize = 4;

/// SplitMix64 → uniform in [−1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

type Layers = Vec<(Vec<f32>, Vec<f32>, Activation)>;

fn members(rng: &mut Rng) -> Vec<Layers> {
    let mut dims = vec![S + A];
    dims.extend([HIDDEN; DEPTH]);
    dims.push(2 * T);
    (0..E)
        .map(|_| {
            dims.windows(2)
                .enumerate()
                .map(|(l, w)| {
                    let k = 1.0 / (w[0] as f32).sqrt();
                    let act = if l + 2 == dims.len() {
                        Activation::Identity
                    } else {
                        Activation::Silu
                    };
                    let weight = (0..w[0] * w[1]).map(|_| rng.next() * k).collect();
                    let bias = (0..w[1]).map(|_| rng.next() * k).collect();
                    (weight, bias, act)
                })
                .collect()
        })
        .collect()
}

fn blob(nets: &[Layers], dtype: WeightDtype) -> Vec<u8> {
    let refs: Vec<Vec<DenseRef<'_>>> = nets
        .iter()
        .map(|n| {
            n.iter()
                .map(|(w, b, a)| DenseRef {
                    weight: w,
                    bias: b,
                    activation: *a,
                })
                .collect()
        })
        .collect();
    let (hi, lo) = ([0.5f32; T], [-10.0f32; T]);
    let ms: Vec<MemberRef<'_>> = refs
        .iter()
        .map(|l| MemberRef {
            layers: l,
            max_logvar: &hi,
            min_logvar: &lo,
        })
        .collect();
    let in_mean: Vec<f32> = (0..S + A).map(|i| 0.1 * i as f32).collect();
    let in_std: Vec<f32> = (0..S + A).map(|i| 1.0 + 0.05 * i as f32).collect();
    let net = NetworkRef::Ensemble(EnsembleRef {
        state_dim: S,
        action_dim: A,
        direction: Direction::Forward,
        input_mean: &in_mean,
        input_std: &in_std,
        target_mean: &[0.0; T],
        target_std: &[1.0; T],
        elites: &[0, 1, 2, 3, 4],
        members: &ms,
    });
    let mut out = vec![0u8; encoded_len_with(&net, dtype).unwrap()];
    encode_with_into(&net, dtype, &mut out).unwrap();
    out
}

type Engine<'a> = Ensemble<'a, 5, 200, 7>;

fn all_members(e: &mut Engine<'_>, s: &[f32], a: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (mut m, mut l) = (vec![0.0; E * T], vec![0.0; E * T]);
    e.all_members_into(s, a, &mut m, &mut l).unwrap();
    (m, l)
}

#[test]
fn bf16_blob_is_the_f32_network_of_the_rounded_weights() {
    let mut rng = Rng(7);
    let nets = members(&mut rng);
    let rounded: Vec<Layers> = nets
        .iter()
        .map(|n| {
            n.iter()
                .map(|(w, b, a)| {
                    let w = w.iter().map(|&x| bf16_to_f32(f32_to_bf16(x))).collect();
                    (w, b.clone(), *a)
                })
                .collect()
        })
        .collect();
    let exact = blob(&nets, WeightDtype::F32);
    let bf16 = blob(&nets, WeightDtype::Bf16);
    let reference = blob(&rounded, WeightDtype::F32);
    // W matrices halve; biases, normalisers and bounds stay f32.
    let weights = E * ((S + A) * HIDDEN + (DEPTH - 1) * HIDDEN * HIDDEN + HIDDEN * 2 * T);
    assert_eq!(exact.len() - bf16.len(), 2 * weights);
    println!(
        "Hopper ensemble blob: f32 {} bytes, bf16 {} bytes",
        exact.len(),
        bf16.len()
    );
    let mut e_exact = Engine::from_blob(&exact).unwrap();
    let mut e_bf16 = Engine::from_blob(&bf16).unwrap();
    let mut e_ref = Engine::from_blob(&reference).unwrap();
    let (mut worst_mean, mut worst_logvar, mut sum_sq, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    let mut scale = 0.0f64;
    for _ in 0..200 {
        let s: Vec<f32> = (0..S).map(|_| 2.0 * rng.next()).collect();
        let a: Vec<f32> = (0..A).map(|_| rng.next()).collect();
        let (mb, lb) = all_members(&mut e_bf16, &s, &a);
        let (mr, lr) = all_members(&mut e_ref, &s, &a);
        let (mx, lx) = all_members(&mut e_exact, &s, &a);
        for i in 0..E * T {
            assert_eq!(mb[i].to_bits(), mr[i].to_bits(), "mean {i}");
            assert_eq!(lb[i].to_bits(), lr[i].to_bits(), "logvar {i}");
            let dm = f64::from(mb[i] - mx[i]).abs();
            worst_mean = worst_mean.max(dm);
            worst_logvar = worst_logvar.max(f64::from(lb[i] - lx[i]).abs());
            sum_sq += dm * dm;
            scale = scale.max(f64::from(mx[i]).abs());
            n += 1;
        }
    }
    let rms = (sum_sq / n as f64).sqrt();
    println!(
        "bf16 vs f32 over 200 states × 7 members × 12 targets (standardised units): \
         mean max |Δ| {worst_mean:.2e}, rms {rms:.2e}; log-variance max |Δ| {worst_logvar:.2e} \
         (f32 outputs up to {scale:.2})"
    );
    // 8 significant bits per weight: the outputs move by ~1e-3, far below a model's own error.
    assert!(worst_mean < 1e-3 && worst_logvar < 1e-3);
}
