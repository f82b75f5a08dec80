//! Adam with PyTorch's semantics, per-tensor coupled weight decay and optional global-norm
//! gradient clipping.
//!
//! The update follows `torch.optim.Adam` (single-tensor path, `amsgrad=False`), step `t ≥ 1`:
//! `g ← g + λ·θ` (coupled decay, `weight_decay=λ`); `m ← m + (1−β₁)(g − m)`;
//! `v ← β₂·v + (1−β₂)·g²`; `θ ← θ − (lr / (1−β₁ᵗ)) · m / (√v / √(1−β₂ᵗ) + ε)` — note ε is added
//! after the bias correction of `√v`, not inside the square root.
//!
//! Weight decay is coupled (added to the gradient), not decoupled as in AdamW: MBPO puts
//! `λ·tf.nn.l2_loss(W) = λ/2·Σ W²` into the model loss (Janner et al. 2019, code `mbpo/models/fc.py`
//! `FC.get_decays` and `bnn.py`, which adds the decays to the train loss), whose gradient is `λ·W`.
//! The coefficient of each tensor comes from its [`super::params::TensorInfo::weight_decay`].
//!
//! Clipping (off by default) scales all gradients by `max_norm / (‖g‖₂ + 1e-6)` when that is
//! below 1, before decay, as `torch.nn.utils.clip_grad_norm_` followed by `optimizer.step()`.

use std::sync::atomic::{AtomicU64, Ordering};

use super::backend::Gemm;
use super::disjoint::Disjoint;
use super::error::NnError;
use super::par::{for_each_block, for_each_block_with_lead};
use super::params::Params;
use super::scalar::{Scalar, sum_squares};

/// Adam's hyperparameters (defaults: PyTorch's `torch.optim.Adam`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Global L2 norm the gradients are clipped to, if any.
    pub max_grad_norm: Option<f64>,
}

impl AdamConfig {
    /// PyTorch defaults with learning rate `lr` (SAC 3e-4, dynamics 1e-3, stage 2 1e-4).
    pub fn with_lr(lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            max_grad_norm: None,
        }
    }

    pub fn with_max_grad_norm(mut self, max_norm: f64) -> Self {
        self.max_grad_norm = Some(max_norm);
        self
    }
}

/// The moments and step count: what a snapshot must carry to resume training exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct AdamState<T> {
    m: Vec<T>,
    v: Vec<T>,
    step: u64,
}

impl<T: Scalar> AdamState<T> {
    pub fn step(&self) -> u64 {
        self.step
    }
    pub fn len(&self) -> usize {
        self.m.len()
    }
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }
    /// Copies `other` into `self` without allocating (same length).
    pub fn copy_from(&mut self, other: &Self) -> Result<(), NnError> {
        if self.m.len() != other.m.len() {
            return Err(NnError::Layout("optimizer states of different sizes"));
        }
        self.m.copy_from_slice(&other.m);
        self.v.copy_from_slice(&other.v);
        self.step = other.step;
        Ok(())
    }
    /// First and second moments, element-aligned with the parameters (for checkpoints).
    pub fn moments(&self) -> (&[T], &[T]) {
        (&self.m, &self.v)
    }
    /// Restores moments and step count from a checkpoint (same length).
    pub fn set_moments(&mut self, m: &[T], v: &[T], step: u64) -> Result<(), NnError> {
        if m.len() != self.m.len() || v.len() != self.v.len() {
            return Err(NnError::Layout("checkpointed moments of a different size"));
        }
        self.m.copy_from_slice(m);
        self.v.copy_from_slice(v);
        self.step = step;
        Ok(())
    }
}

/// An Adam optimizer for one [`Params`] store.
#[derive(Clone, Debug)]
pub struct Adam<T> {
    config: AdamConfig,
    state: AdamState<T>,
    /// Per-element weight decay is looked up per tensor; cached as (range end, λ) pairs.
    decay: Vec<(usize, T)>,
}

impl<T: Scalar> Adam<T> {
    pub fn new(config: AdamConfig, params: &Params<T>) -> Self {
        let n = params.len();
        let decay = params
            .tensors()
            .iter()
            .map(|t| (t.id.range().end, T::from_f64(t.weight_decay)))
            .collect();
        Self {
            config,
            state: AdamState {
                m: vec![T::ZERO; n],
                v: vec![T::ZERO; n],
                step: 0,
            },
            decay,
        }
    }

    pub fn config(&self) -> &AdamConfig {
        &self.config
    }
    pub fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }
    pub fn state(&self) -> &AdamState<T> {
        &self.state
    }
    pub fn state_mut(&mut self) -> &mut AdamState<T> {
        &mut self.state
    }

    /// One update of `params` from their gradients (which it leaves clipped but otherwise
    /// unchanged; zero them before the next backward pass). Returns the gradient norm before
    /// clipping. Allocation-free.
    pub fn step(&mut self, params: &mut Params<T>) -> Result<f64, NnError> {
        self.step_on(params, &super::backend::ReferenceGemm)
    }

    /// [`Adam::step`] with the element-wise update spread over `gemm`'s threads
    /// ([`for_each_block`]); the result is the same bit for bit.
    pub fn step_on(&mut self, params: &mut Params<T>, gemm: &dyn Gemm<T>) -> Result<f64, NnError> {
        self.step_measuring(params, gemm, true)
    }

    /// [`Adam::step_on`] for a caller that does not read the gradient norm (the ensemble's
    /// training step): without clipping the norm is then not computed at all, a pass over every
    /// gradient saved; the update is the same bit for bit.
    pub fn step_on_ignoring_norm(
        &mut self,
        params: &mut Params<T>,
        gemm: &dyn Gemm<T>,
    ) -> Result<(), NnError> {
        self.step_measuring(params, gemm, false).map(drop)
    }

    fn step_measuring(
        &mut self,
        params: &mut Params<T>,
        gemm: &dyn Gemm<T>,
        want_norm: bool,
    ) -> Result<f64, NnError> {
        if params.len() != self.state.m.len() {
            return Err(NnError::Layout(
                "optimizer built for another parameter store",
            ));
        }
        let (values, grads) = params.values_and_grads_mut();
        // without clipping the update does not need the norm: it is computed beside it (on the
        // first share, whose block of the update is smaller), the same sum in the same order
        let beside = self.config.max_grad_norm.is_none();
        let mut norm = if beside {
            f64::NAN
        } else {
            sum_squares(grads).sqrt()
        };
        if let Some(max_norm) = self.config.max_grad_norm {
            let coef = max_norm / (norm + 1e-6);
            if coef < 1.0 {
                let coef = T::from_f64(coef);
                grads.iter_mut().for_each(|g| *g *= coef);
            }
        }
        self.state.step += 1;
        let c = &self.config;
        let t = i32::try_from(self.state.step).unwrap_or(i32::MAX);
        let step_size = T::from_f64(c.lr / (1.0 - c.beta1.powi(t)));
        let bc2_sqrt = T::from_f64((1.0 - c.beta2.powi(t)).sqrt());
        let (b1c, b2, b2c) = (
            T::from_f64(1.0 - c.beta1),
            T::from_f64(c.beta2),
            T::from_f64(1.0 - c.beta2),
        );
        let eps = T::from_f64(c.eps);
        let k = AdamKernel {
            decay: T::ZERO,
            b1c,
            b2,
            b2c,
            step_size,
            bc2_sqrt,
            eps,
        };
        let grads: &[T] = grads;
        let (theta, m, v) = (
            Disjoint::new(values),
            Disjoint::new(&mut self.state.m[..]),
            Disjoint::new(&mut self.state.v[..]),
        );
        let decay = &self.decay;
        let update = |block: std::ops::Range<usize>| {
            // each tensor's part of this block, with the tensor's decay
            let mut start = 0;
            for &(end, decay) in decay {
                let range = start.max(block.start)..end.min(block.end);
                start = end;
                if range.is_empty() {
                    continue;
                }
                // SAFETY: blocks are disjoint, and so are these sub-ranges of one block.
                let (theta, m, v) = unsafe {
                    (
                        theta.range_mut(range.clone()),
                        m.range_mut(range.clone()),
                        v.range_mut(range.clone()),
                    )
                };
                AdamKernel { decay, ..k }.run(theta, &grads[range], m, v);
            }
        };
        if beside && !want_norm {
            for_each_block(gemm, grads.len(), &update);
        } else if beside {
            let norm_bits = AtomicU64::new(0);
            let lead = || norm_bits.store(sum_squares(grads).sqrt().to_bits(), Ordering::Relaxed);
            if for_each_block_with_lead(gemm, grads.len(), &lead, &update) {
                norm = f64::from_bits(norm_bits.load(Ordering::Relaxed));
            } else {
                norm = sum_squares(grads).sqrt();
                for_each_block(gemm, grads.len(), &update);
            }
        } else {
            for_each_block(gemm, grads.len(), &update);
        }
        Ok(norm)
    }
}

/// One tensor's element-wise Adam update, with its constants.
#[derive(Clone, Copy)]
struct AdamKernel<T> {
    decay: T,
    b1c: T,
    b2: T,
    b2c: T,
    step_size: T,
    bc2_sqrt: T,
    eps: T,
}

impl<T: Scalar> AdamKernel<T> {
    #[inline(always)]
    fn body(self, theta: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
        for (((p, g), m), v) in theta.iter_mut().zip(g).zip(m).zip(v) {
            let g = *g + self.decay * *p;
            *m += self.b1c * (g - *m);
            *v = self.b2 * *v + self.b2c * g * g;
            *p -= self.step_size * *m / (v.sqrt() / self.bc2_sqrt + self.eps);
        }
    }

    /// [`AdamKernel::body`] compiled for AVX-512 or AVX2 when the CPU has it (the crate targets
    /// baseline x86-64, whose SSE2 code is 4-wide; the update is ~9% of an ensemble step there).
    /// Its operations are IEEE-exact (no fused multiply-add is formed), so every path gives the
    /// same bits.
    fn run(self, theta: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F (checked just above).
            return unsafe { self.run_avx512(theta, g, m, v) };
        } else if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.run_avx2(theta, g, m, v) };
        }
        self.body(theta, g, m, v)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn run_avx512(self, theta: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
        self.body(theta, g, m, v)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_avx2(self, theta: &mut [T], g: &[T], m: &mut [T], v: &mut [T]) {
        self.body(theta, g, m, v)
    }
}

/// Moments and step count (the learning rate and decay come from the configuration).
impl crate::checkpoint::Persist for Adam<f32> {
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        w.f32s("adam_m", &self.state.m);
        w.f32s("adam_v", &self.state.v);
        w.u64("adam_step", self.state.step);
    }
    fn load_state(
        &mut self,
        r: &mut crate::checkpoint::StateReader<'_>,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        r.f32s_into("adam_m", &mut self.state.m)?;
        r.f32s_into("adam_v", &mut self.state.v)?;
        self.state.step = r.u64("adam_step")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hand-computed first steps: with bias correction, step 1 moves every parameter by
    /// lr·sign(g) (up to ε), whatever |g|.
    #[test]
    fn first_step_moves_by_lr() {
        let mut p = Params::<f64>::new(1);
        let w = p.add_tensor("w", 3, 0.0);
        p.value_mut(w).copy_from_slice(&[1.0, 2.0, 3.0]);
        p.grad_mut(w).copy_from_slice(&[0.5, -10.0, 1e-3]);
        let mut adam = Adam::new(AdamConfig::with_lr(0.1), &p);
        adam.step(&mut p).unwrap();
        let got = p.value(w);
        for (g, want) in got.iter().zip([0.9, 2.1, 2.9]) {
            assert!((g - want).abs() < 1e-5, "{got:?}");
        }
        // step 2 with the same gradient again moves by lr (m̂ = g, v̂ = g²)
        adam.step(&mut p).unwrap();
        assert!((p.value(w)[0] - 0.8).abs() < 1e-6);
        assert_eq!(adam.state().step(), 2);
    }

    #[test]
    fn coupled_decay_enters_the_gradient() {
        let mut p = Params::<f64>::new(1);
        let w = p.add_tensor("w", 1, 0.5);
        p.value_mut(w)[0] = 2.0;
        // g = 0 + 0.5·2 = 1 > 0 → the first step moves down by lr
        let mut adam = Adam::new(AdamConfig::with_lr(0.01), &p);
        adam.step(&mut p).unwrap();
        assert!((p.value(w)[0] - 1.99).abs() < 1e-7);
    }

    #[test]
    fn clipping_scales_to_the_max_norm() {
        let mut p = Params::<f64>::new(1);
        let w = p.add_tensor("w", 2, 0.0);
        p.grad_mut(w).copy_from_slice(&[3.0, 4.0]);
        let mut adam = Adam::new(AdamConfig::with_lr(0.0).with_max_grad_norm(1.0), &p);
        let norm = adam.step(&mut p).unwrap();
        assert_eq!(norm, 5.0);
        let g = p.grad(w);
        assert!((g[0] - 0.6).abs() < 1e-6 && (g[1] - 0.8).abs() < 1e-6);
    }

    /// Skipping the norm leaves the update's bits alone, with and without clipping, on one
    /// thread and on the pool.
    #[test]
    fn ignoring_the_norm_gives_the_same_update() {
        let pool = crate::nn::backend::default_f32(2).unwrap();
        let reference = crate::nn::backend::ReferenceGemm;
        for clip in [None, Some(0.5)] {
            let mut p = Params::<f32>::new(1);
            let w = p.add_tensor("w", 40_000, 1e-4);
            let mut q = p.clone();
            let cfg = AdamConfig {
                max_grad_norm: clip,
                ..AdamConfig::with_lr(1e-3)
            };
            let (mut a, mut b) = (Adam::new(cfg, &p), Adam::new(cfg, &q));
            for step in 0..3 {
                let g: Vec<f32> = (0..40_000)
                    .map(|i| ((i * (step + 3)) as f32).sin())
                    .collect();
                p.grad_mut(w).copy_from_slice(&g);
                q.grad_mut(w).copy_from_slice(&g);
                let gemm: &dyn Gemm<f32> = if step == 1 { &*pool } else { &reference };
                let norm = a.step_on(&mut p, gemm).unwrap();
                assert!(norm > 0.0);
                b.step_on_ignoring_norm(&mut q, gemm).unwrap();
                assert_eq!(p.values(), q.values(), "clip {clip:?}, step {step}");
            }
        }
    }

    /// Snapshot (parameters + optimizer state) and restore resume training exactly.
    #[test]
    fn restoring_a_snapshot_resumes_the_same_trajectory() {
        let mut p = Params::<f64>::new(1);
        let w = p.add_tensor("w", 4, 0.1);
        p.value_mut(w).copy_from_slice(&[0.5, -1.0, 2.0, 0.25]);
        let mut adam = Adam::new(AdamConfig::with_lr(0.05).with_max_grad_norm(1.0), &p);
        // gradient of Σ (w − 1)³/3 + w: depends on w, so trajectories diverge if state is lost
        let step = |p: &mut Params<f64>, adam: &mut Adam<f64>| {
            let g: Vec<f64> = p.value(w).iter().map(|x| (x - 1.0).powi(2) + 1.0).collect();
            p.grad_mut(w).copy_from_slice(&g);
            adam.step(p).unwrap();
        };
        for _ in 0..3 {
            step(&mut p, &mut adam);
        }
        let (snap_p, snap_a) = (p.clone(), adam.state().clone());
        for _ in 0..4 {
            step(&mut p, &mut adam);
        }
        let want = p.values().to_vec();
        p.copy_values_from(&snap_p).unwrap();
        adam.state_mut().copy_from(&snap_a).unwrap();
        for _ in 0..4 {
            step(&mut p, &mut adam);
        }
        assert_eq!(p.values(), &want[..]);
        // and through the checkpoint accessors
        let (m, v) = snap_a.moments();
        let mut fresh = Adam::new(AdamConfig::with_lr(0.05).with_max_grad_norm(1.0), &p);
        fresh.state_mut().set_moments(m, v, snap_a.step()).unwrap();
        assert_eq!(fresh.state(), &snap_a);
    }
}
