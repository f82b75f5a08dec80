//! The probabilistic dynamics ensemble (docs/design.md §1.2): an [`Mlp`] of `E` members whose last layer
//! feeds a [`GaussianHead`] with learnable log-variance bounds, trained on MBPO's Gaussian NLL
//! plus the bound penalty and per-layer coupled weight decay. Inputs and targets are whatever the
//! caller standardised (a [`super::Standardizer`] per side).
//!
//! Stage 2 (W2² objectives) uses [`GaussianEnsemble::forward_with_workspace`] and
//! [`GaussianEnsemble::backward_with_workspace`] directly with the gradients from
//! [`super::loss::w2_squared_with_grad`].

use std::sync::Arc;

use rand::Rng;

use super::activation::Activation;
use super::adam::Adam;
use super::backend::Gemm;
use super::disjoint::Disjoint;
use super::error::NnError;
use super::gaussian::{
    ENSEMBLE_MAX_LOGVAR_INIT, ENSEMBLE_MIN_LOGVAR_INIT, GaussianHead, MBPO_BOUND_PENALTY,
    MeanSquash,
};
use super::loss::gaussian_nll_with_grad;
use super::mlp::{Backward, Mlp, MlpSpec, MlpWorkspace, PredictWorkspace};
use super::params::Params;
use super::scalar::Scalar;

/// MBPO's per-layer weight decay for its 4×200 dynamics networks (`mbpo/models/constructor.py`:
/// 0.000025, 0.00005, 0.000075, 0.000075, 0.0001).
pub const MBPO_WEIGHT_DECAY: [f64; 5] = [2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4];

/// What an ensemble looks like.
#[derive(Clone, Debug, PartialEq)]
pub struct EnsembleSpec {
    pub members: usize,
    pub inputs: usize,
    pub hidden: Vec<usize>,
    /// Target dimensions D (the network has 2·D outputs).
    pub targets: usize,
    pub activation: Activation,
    /// Per layer (`hidden.len() + 1`), or empty.
    pub weight_decay: Vec<f64>,
}

impl EnsembleSpec {
    /// MBPO's dynamics ensemble: `members` × (inputs → 4×200 SiLU → 2·targets), MBPO decay.
    pub fn mbpo(members: usize, inputs: usize, targets: usize) -> Self {
        Self {
            members,
            inputs,
            hidden: vec![200; 4],
            targets,
            activation: Activation::Silu,
            weight_decay: MBPO_WEIGHT_DECAY.to_vec(),
        }
    }
}

/// The losses of one training step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NllStats {
    /// Σ_members mean Gaussian NLL (without constants).
    pub nll: f64,
    /// `0.01·(Σ max_logvar − Σ min_logvar)`.
    pub bound_penalty: f64,
    /// `Σ λ/2·‖W‖²` at the parameters before the step.
    pub weight_decay: f64,
}

impl NllStats {
    pub fn total(&self) -> f64 {
        self.nll + self.bound_penalty + self.weight_decay
    }
}

/// An ensemble of Gaussian MLPs with learnable log-variance bounds.
#[derive(Clone, Debug)]
pub struct GaussianEnsemble<T: Scalar> {
    mlp: Mlp<T>,
    head: GaussianHead,
}

impl<T: Scalar> GaussianEnsemble<T> {
    /// PyTorch-default layer initialisation; bounds at MBPO's 0.5 / −10.
    pub fn new<R: Rng + ?Sized>(
        spec: &EnsembleSpec,
        gemm: Arc<dyn Gemm<T>>,
        rng: &mut R,
    ) -> Result<Self, NnError> {
        let mlp_spec = MlpSpec {
            weight_decay: spec.weight_decay.clone(),
            ..MlpSpec::ensemble(
                spec.members,
                spec.inputs,
                &spec.hidden,
                2 * spec.targets,
                spec.activation,
            )
        };
        let mut mlp = Mlp::new(mlp_spec, gemm, rng)?;
        let head = GaussianHead::learnable(
            mlp.params_mut(),
            spec.targets,
            MeanSquash::Identity,
            f64::from(ENSEMBLE_MAX_LOGVAR_INIT),
            f64::from(ENSEMBLE_MIN_LOGVAR_INIT),
        );
        Ok(Self { mlp, head })
    }

    pub fn mlp(&self) -> &Mlp<T> {
        &self.mlp
    }
    pub fn head(&self) -> &GaussianHead {
        &self.head
    }
    /// All trainable parameters: layers, then `max_logvar`, `min_logvar` (`[E][D]` each).
    pub fn params(&self) -> &Params<T> {
        self.mlp.params()
    }
    pub fn params_mut(&mut self) -> &mut Params<T> {
        self.mlp.params_mut()
    }
    pub fn members(&self) -> usize {
        self.mlp.members()
    }
    pub fn targets(&self) -> usize {
        self.head.dim()
    }

    pub fn workspace(&self, capacity: usize) -> EnsembleWorkspace<T> {
        let n = self.members() * capacity * self.targets();
        EnsembleWorkspace {
            mlp: self.mlp.workspace(capacity),
            mean: vec![T::ZERO; n],
            logvar: vec![T::ZERO; n],
            grad_mean: vec![T::ZERO; n],
            grad_logvar: vec![T::ZERO; n],
            grad_raw: vec![T::ZERO; 2 * n],
            member_nll: vec![0.0; self.members()],
            rows: 0,
        }
    }

    /// An inference workspace for batches of up to `capacity` rows per member (larger ones
    /// work too: inference runs in chunks of [`super::mlp::PREDICT_CHUNK_ROWS`] rows).
    pub fn predict_workspace(&self, capacity: usize) -> EnsemblePredictWorkspace<T> {
        EnsemblePredictWorkspace {
            mlp: self.mlp.predict_workspace(capacity),
        }
    }

    /// Training forward pass of `x` (`[E][B][in]`); mean and log-variance land in `ws`.
    pub fn forward_with_workspace(
        &self,
        x: &[T],
        ws: &mut EnsembleWorkspace<T>,
    ) -> Result<(), NnError> {
        let raw = self.mlp.forward_with_workspace(x, &mut ws.mlp)?;
        let n = raw.len() / 2;
        ws.rows = n;
        let (members, shares) = (self.members(), self.mlp.gemm().shares());
        if members == 1 || shares == 1 {
            return self.head.forward_into(
                self.mlp.params(),
                raw,
                &mut ws.mean[..n],
                &mut ws.logvar[..n],
            );
        }
        // the head's softplus bounds are scalar `libm` calls: spread members over the threads
        let per = n / members;
        let (mean, logvar) = (
            Disjoint::new(&mut ws.mean[..n]),
            Disjoint::new(&mut ws.logvar[..n]),
        );
        self.mlp.gemm().for_each_share(&|share, _| {
            for e in (share..members).step_by(shares) {
                let r = e * per..(e + 1) * per;
                // SAFETY: each member's range is written by one share.
                let (m, l) = unsafe { (mean.range_mut(r.clone()), logvar.range_mut(r.clone())) };
                self.head.forward_member_into(
                    self.mlp.params(),
                    e,
                    &raw[2 * r.start..2 * r.end],
                    m,
                    l,
                );
            }
        });
        Ok(())
    }

    /// Backward from ∂L/∂mean and ∂L/∂logvar (`[E][B][D]`) of the last forward pass:
    /// accumulates parameter gradients (layers and bounds).
    pub fn backward_with_workspace(
        &mut self,
        grad_mean: &[T],
        grad_logvar: &[T],
        ws: &mut EnsembleWorkspace<T>,
    ) -> Result<(), NnError> {
        let n = ws.rows;
        let EnsembleWorkspace {
            mlp: mws, grad_raw, ..
        } = ws;
        let (members, gemm) = (self.members(), Arc::clone(self.mlp.gemm()));
        let shares = gemm.shares();
        if members == 1 || shares == 1 || grad_mean.len() != n || grad_logvar.len() != n {
            self.head.backward(
                self.mlp.params_mut(),
                mws.output(),
                grad_mean,
                grad_logvar,
                &mut grad_raw[..2 * n],
            )?;
        } else {
            // members spread over the threads, as in the forward pass; each member's rows and
            // bound gradients are its own
            let per = n / members;
            let raw = mws.output();
            let head = &self.head;
            let bounds = head.bound_tensors();
            let (values, grads) = self.mlp.params_mut().values_and_grads_mut();
            let values: &[T] = values;
            let (grads, draw) = (Disjoint::new(grads), Disjoint::new(&mut grad_raw[..2 * n]));
            gemm.for_each_share(&|share, _| {
                for e in (share..members).step_by(shares) {
                    let r = e * per..(e + 1) * per;
                    // SAFETY: each member's rows of ∂raw and its own stripes of the bound
                    // tensors' gradients are touched by this share alone.
                    let (d, bound_grads) = unsafe {
                        (
                            draw.range_mut(2 * r.start..2 * r.end),
                            bounds.map(|(max, min)| {
                                (
                                    grads.range_mut(max.member_range(e)),
                                    grads.range_mut(min.member_range(e)),
                                )
                            }),
                        )
                    };
                    head.backward_member(
                        values,
                        e,
                        &raw[2 * r.start..2 * r.end],
                        &grad_mean[r.clone()],
                        &grad_logvar[r],
                        d,
                        bound_grads,
                    );
                }
            });
        }
        self.mlp
            .backward_with_workspace(&grad_raw[..2 * n], mws, Backward::PARAMS)
    }

    /// One MBPO training step on the batch `x` (`[E][B][in]`), targets `y` (`[E][B][D]`):
    /// zero gradients, forward, NLL + bound penalty, backward, Adam (whose coupled decay applies
    /// the per-layer weight decay). Allocation-free.
    pub fn nll_step_with_workspace(
        &mut self,
        x: &[T],
        y: &[T],
        ws: &mut EnsembleWorkspace<T>,
        adam: &mut Adam<T>,
    ) -> Result<NllStats, NnError> {
        let gemm = Arc::clone(self.mlp.gemm());
        self.params_mut().zero_grad_on(&*gemm);
        self.forward_with_workspace(x, ws)?;
        let n = ws.rows;
        if y.len() != n {
            return Err(NnError::Shape {
                what: "ensemble targets",
                expected: n,
                got: y.len(),
            });
        }
        let nll = gaussian_nll_with_grad(
            &ws.mean[..n],
            &ws.logvar[..n],
            y,
            self.members(),
            &mut ws.grad_mean[..n],
            &mut ws.grad_logvar[..n],
            Some(&mut ws.member_nll),
        );
        let bound_penalty = self
            .head
            .bound_penalty_with_grad(self.mlp.params_mut(), MBPO_BOUND_PENALTY);
        let weight_decay = self.params().weight_decay_loss();
        let (gm, gl) = (
            std::mem::take(&mut ws.grad_mean),
            std::mem::take(&mut ws.grad_logvar),
        );
        let result = self.backward_with_workspace(&gm[..n], &gl[..n], ws);
        ws.grad_mean = gm;
        ws.grad_logvar = gl;
        result?;
        adam.step_on_ignoring_norm(self.params_mut(), &*gemm)?;
        Ok(NllStats {
            nll,
            bound_penalty,
            weight_decay,
        })
    }

    /// Inference: mean and log-variance (`[E][B][D]` each) of `x` (`[E][B][in]`), member by
    /// member in cache-sized chunks of rows spread over the backend's threads. Allocation-free.
    pub fn predict_with_workspace(
        &self,
        x: &[T],
        ws: &mut EnsemblePredictWorkspace<T>,
        mean: &mut [T],
        logvar: &mut [T],
    ) -> Result<(), NnError> {
        let (members, inputs, d) = (self.members(), self.mlp.inputs(), self.targets());
        let per_row = members * inputs;
        if !x.len().is_multiple_of(per_row) {
            return Err(NnError::Shape {
                what: "input batch",
                expected: per_row,
                got: x.len(),
            });
        }
        let batch = x.len() / per_row;
        let n = members * batch * d;
        if mean.len() != n || logvar.len() != n {
            return Err(NnError::Shape {
                what: "ensemble prediction",
                expected: n,
                got: mean.len(),
            });
        }
        let (mean, logvar) = (Disjoint::new(mean), Disjoint::new(logvar));
        self.mlp
            .for_each_chunk(batch, &mut ws.mlp, &|e, rows, bufs, gemm| {
                let xr = &x[(e * batch + rows.start) * inputs..(e * batch + rows.end) * inputs];
                let o = (e * batch + rows.start) * d..(e * batch + rows.end) * d;
                // SAFETY: each (member, rows) chunk is visited once, so output ranges are disjoint.
                let (m, l) = unsafe { (mean.range_mut(o.clone()), logvar.range_mut(o)) };
                let raw = self.mlp.predict_rows_to_scratch(e, xr, bufs, gemm);
                self.head
                    .forward_member_into(self.mlp.params(), e, raw, m, l);
            })
    }
}

/// Buffers of one training step.
#[derive(Clone, Debug)]
pub struct EnsembleWorkspace<T> {
    mlp: MlpWorkspace<T>,
    mean: Vec<T>,
    logvar: Vec<T>,
    grad_mean: Vec<T>,
    grad_logvar: Vec<T>,
    grad_raw: Vec<T>,
    member_nll: Vec<f64>,
    rows: usize,
}

impl<T> EnsembleWorkspace<T> {
    /// Means `[E][B][D]` of the last forward pass.
    pub fn mean(&self) -> &[T] {
        &self.mean[..self.rows]
    }
    /// Log-variances `[E][B][D]` of the last forward pass.
    pub fn logvar(&self) -> &[T] {
        &self.logvar[..self.rows]
    }
    /// Each member's NLL in the last [`GaussianEnsemble::nll_step_with_workspace`].
    pub fn member_nll(&self) -> &[f64] {
        &self.member_nll
    }
}

/// Buffers of inference.
#[derive(Clone, Debug)]
pub struct EnsemblePredictWorkspace<T> {
    mlp: PredictWorkspace<T>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::adam::AdamConfig;
    use crate::nn::backend::ReferenceGemm;
    use crate::nn::gradcheck::assert_grad_close;
    use crate::nn::init::fill_uniform;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn small() -> (GaussianEnsemble<f64>, Vec<f64>, Vec<f64>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let spec = EnsembleSpec {
            members: 3,
            inputs: 4,
            hidden: vec![6, 5],
            targets: 2,
            activation: Activation::Silu,
            weight_decay: vec![0.1, 0.2, 0.3],
        };
        let mut ens = GaussianEnsemble::new(&spec, Arc::new(ReferenceGemm), &mut rng).unwrap();
        // pull the bounds in so that the softplus bounding is active on both sides
        let head = *ens.head();
        if let crate::nn::gaussian::LogvarBounds::Learnable { max, min } = head.bounds() {
            ens.params_mut().value_mut(max).fill(0.2);
            ens.params_mut().value_mut(min).fill(-0.3);
        }
        let mut x = vec![0.0; 3 * 5 * 4];
        fill_uniform(&mut x, 2.0, &mut rng);
        let mut y = vec![0.0; 3 * 5 * 2];
        fill_uniform(&mut y, 1.0, &mut rng);
        (ens, x, y)
    }

    /// The whole loss (NLL + bound penalty + weight decay) against finite differences of every
    /// parameter, including the learnable bounds.
    #[test]
    fn full_loss_gradient_matches_finite_differences() {
        let (mut ens, x, y) = small();
        let loss_at = |e: &GaussianEnsemble<f64>| {
            let mut e = e.clone();
            let mut ws = e.workspace(5);
            e.forward_with_workspace(&x, &mut ws).unwrap();
            let n = ws.mean().len();
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            let nll = gaussian_nll_with_grad(ws.mean(), ws.logvar(), &y, 3, &mut a, &mut b, None);
            let head = *e.head();
            nll + head.bound_penalty_with_grad(e.params_mut(), MBPO_BOUND_PENALTY)
                + e.params().weight_decay_loss()
        };
        // an lr-0 Adam step leaves the parameters and exposes the raw gradients
        let mut ws = ens.workspace(5);
        let mut adam = Adam::new(AdamConfig::with_lr(0.0), ens.params());
        let stats = ens
            .nll_step_with_workspace(&x, &y, &mut ws, &mut adam)
            .unwrap();
        assert!((stats.total() - loss_at(&ens)).abs() < 1e-12);
        // Adam adds the coupled decay to the gradient, as the loss's λ/2·‖W‖² term requires
        let mut grads = ens.params().grads().to_vec();
        for t in ens.params().tensors() {
            for i in t.id.range() {
                grads[i] += t.weight_decay * ens.params().values()[i];
            }
        }
        let theta = ens.params().values().to_vec();
        let mut probe = ens.clone();
        assert_grad_close("ensemble ∂θ", &theta, &grads, |t| {
            probe.params_mut().values_mut().copy_from_slice(t);
            loss_at(&probe)
        });
    }

    #[test]
    fn training_reduces_the_loss_and_inference_agrees() {
        let (mut ens, x, y) = small();
        let mut ws = ens.workspace(5);
        let mut adam = Adam::new(AdamConfig::with_lr(1e-2), ens.params());
        let first = ens
            .nll_step_with_workspace(&x, &y, &mut ws, &mut adam)
            .unwrap()
            .nll;
        let mut last = first;
        for _ in 0..200 {
            last = ens
                .nll_step_with_workspace(&x, &y, &mut ws, &mut adam)
                .unwrap()
                .nll;
        }
        assert!(last < first - 1.0, "{first} → {last}");
        ens.forward_with_workspace(&x, &mut ws).unwrap();
        let mut pws = ens.predict_workspace(5);
        let (mut m, mut l) = (vec![0.0; 30], vec![0.0; 30]);
        ens.predict_with_workspace(&x, &mut pws, &mut m, &mut l)
            .unwrap();
        assert_eq!(m, ws.mean());
        assert_eq!(l, ws.logvar());
    }

    #[test]
    fn threaded_chunked_inference_matches_the_training_pass() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let gemm = crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let ens =
            GaussianEnsemble::<f32>::new(&EnsembleSpec::mbpo(3, 5, 4), gemm, &mut rng).unwrap();
        let batch = 1100;
        let mut x = vec![0.0f32; 3 * batch * 5];
        fill_uniform(&mut x, 2.0, &mut rng);
        let mut ws = ens.workspace(batch);
        ens.forward_with_workspace(&x, &mut ws).unwrap();
        let mut pws = ens.predict_workspace(100);
        let (mut m, mut l) = (vec![0.0; 3 * batch * 4], vec![0.0; 3 * batch * 4]);
        ens.predict_with_workspace(&x, &mut pws, &mut m, &mut l)
            .unwrap();
        for (a, b) in m.iter().zip(ws.mean()).chain(l.iter().zip(ws.logvar())) {
            assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }

    #[test]
    fn member_parallel_steps_match_the_sequential_ones() {
        let spec = EnsembleSpec::mbpo(7, 14, 12);
        let run = |gemm: Arc<dyn Gemm<f32>>| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(21);
            let mut ens = GaussianEnsemble::<f32>::new(&spec, gemm, &mut rng).unwrap();
            let mut x = vec![0.0f32; 7 * 64 * 14];
            let mut y = vec![0.0f32; 7 * 64 * 12];
            fill_uniform(&mut x, 2.0, &mut rng);
            fill_uniform(&mut y, 1.0, &mut rng);
            let mut ws = ens.workspace(64);
            let mut adam = Adam::new(AdamConfig::with_lr(1e-3), ens.params());
            for _ in 0..3 {
                ens.nll_step_with_workspace(&x, &y, &mut ws, &mut adam)
                    .unwrap();
            }
            ens.params().values().to_vec()
        };
        let threads = crate::nn::backend::DEFAULT_THREADS;
        let parallel = run(crate::nn::backend::default_f32(threads).unwrap());
        let sequential = run(Arc::new(crate::nn::ReferenceGemm));
        for (a, b) in parallel.iter().zip(&sequential) {
            assert!((a - b).abs() <= 1e-5, "{a} vs {b}");
        }
    }
}
