//! The reverse policy π⁻¹(a | s') of docs/design.md §1.4 (after BMPO): which action led into a state.
//! An MLP 2×256 ReLU with a Gaussian head — mean squashed by tanh into the normalised action box,
//! log-variance soft-bounded to [−10, 1] — trained by maximum likelihood on the most recent
//! 10 000 real transitions after the random warm-up, one Adam step (lr 3e-4, batch 256) per
//! environment step. Samples are drawn as BMPO draws them: the mean plus a fixed σ = 0.1 times a
//! standard normal truncated to ±2, clipped to [−1, 1] (the core's `reverse_sample_into`).
//! Backward rollouts use it to choose the action of each generated predecessor.

use std::sync::Arc;

use dembpo_core::gaussian::{REVERSE_LOGVAR_MAX, REVERSE_LOGVAR_MIN};
use dembpo_core::random::fill_truncated_standard_normal;
use dembpo_core::reverse::{REVERSE_TRUNCATION, reverse_sample_into};
use rand::{Rng, RngCore};

use super::rollout::BatchPolicy;
use crate::nn::loss::gaussian_nll_with_grad;
use crate::nn::{
    Activation, Adam, AdamConfig, Backward, GaussianHead, Gemm, MeanSquash, Mlp, MlpSpec,
    MlpWorkspace, NnError, PredictWorkspace,
};

/// Settings (docs/design.md §1.4).
#[derive(Clone, Debug, PartialEq)]
pub struct ReversePolicyConfig {
    pub hidden: Vec<usize>,
    pub lr: f64,
    pub batch: usize,
    /// Train on the last this many real transitions …
    pub recent: usize,
    /// … leaving out the first `skip` (the random warm-up, whose actions no policy chose) once
    /// at least a batch of later ones exists; until then the warm-up is all there is.
    pub skip: usize,
}

impl Default for ReversePolicyConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            lr: 3e-4,
            batch: 256,
            recent: 10_000,
            skip: 0,
        }
    }
}

#[derive(Clone)]
pub struct ReversePolicy {
    cfg: ReversePolicyConfig,
    obs_dim: usize,
    act_dim: usize,
    mlp: Mlp<f32>,
    head: GaussianHead,
    adam: Adam<f32>,
    ws: MlpWorkspace<f32>,
    x: Vec<f32>,
    y: Vec<f32>,
    mean: Vec<f32>,
    logvar: Vec<f32>,
    grad_mean: Vec<f32>,
    grad_logvar: Vec<f32>,
    grad_raw: Vec<f32>,
    /// Predict-path buffers, grown on demand and reused between calls.
    raw: Vec<f32>,
    noise: Vec<f32>,
    sample_logvar: Vec<f32>,
    predict: Option<(usize, PredictWorkspace<f32>)>,
}

impl ReversePolicy {
    pub fn new<R: Rng + ?Sized>(
        cfg: ReversePolicyConfig,
        obs_dim: usize,
        act_dim: usize,
        gemm: Arc<dyn Gemm<f32>>,
        rng: &mut R,
    ) -> Result<Self, NnError> {
        let spec = MlpSpec::plain(obs_dim, &cfg.hidden, 2 * act_dim, Activation::Relu);
        let mlp = Mlp::new(spec, gemm, rng)?;
        let head = GaussianHead::fixed(
            1,
            act_dim,
            MeanSquash::Tanh,
            f64::from(REVERSE_LOGVAR_MIN),
            f64::from(REVERSE_LOGVAR_MAX),
        );
        let adam = Adam::new(AdamConfig::with_lr(cfg.lr), mlp.params());
        let b = cfg.batch;
        Ok(Self {
            ws: mlp.workspace(b),
            x: vec![0.0; b * obs_dim],
            y: vec![0.0; b * act_dim],
            mean: vec![0.0; b * act_dim],
            logvar: vec![0.0; b * act_dim],
            grad_mean: vec![0.0; b * act_dim],
            grad_logvar: vec![0.0; b * act_dim],
            grad_raw: vec![0.0; 2 * b * act_dim],
            raw: Vec::new(),
            noise: Vec::new(),
            sample_logvar: Vec::new(),
            predict: None,
            cfg,
            obs_dim,
            act_dim,
            mlp,
            head,
            adam,
        })
    }

    pub fn config(&self) -> &ReversePolicyConfig {
        &self.cfg
    }
    pub fn mlp(&self) -> &Mlp<f32> {
        &self.mlp
    }
    pub fn head(&self) -> &GaussianHead {
        &self.head
    }

    /// One maximum-likelihood step on a batch drawn from the last `recent` of `n` real
    /// transitions, read through `row(i, next_obs, action)` (which fills s' and a of transition i).
    /// Returns the batch's Gaussian NLL per dimension. Allocation-free.
    pub fn train_step<R: Rng + ?Sized>(
        &mut self,
        n: usize,
        rng: &mut R,
        mut row: impl FnMut(usize, &mut [f32], &mut [f32]),
    ) -> Result<f64, NnError> {
        let (s, a, b) = (self.obs_dim, self.act_dim, self.cfg.batch);
        if n == 0 {
            return Ok(f64::NAN);
        }
        let mut first = n.saturating_sub(self.cfg.recent);
        if n >= self.cfg.skip + b {
            first = first.max(self.cfg.skip);
        }
        for k in 0..b {
            let i = rng.random_range(first..n);
            row(
                i,
                &mut self.x[k * s..(k + 1) * s],
                &mut self.y[k * a..(k + 1) * a],
            );
        }
        // the element-wise passes on the network's threads, as its products (same bits)
        let gemm = Arc::clone(self.mlp.gemm());
        self.mlp.params_mut().zero_grad_on(&*gemm);
        let raw = self.mlp.forward_with_workspace(&self.x, &mut self.ws)?;
        self.head
            .forward_into(self.mlp.params(), raw, &mut self.mean, &mut self.logvar)?;
        let nll = gaussian_nll_with_grad(
            &self.mean,
            &self.logvar,
            &self.y,
            1,
            &mut self.grad_mean,
            &mut self.grad_logvar,
            None,
        );
        self.head.backward(
            self.mlp.params_mut(),
            self.ws.output(),
            &self.grad_mean,
            &self.grad_logvar,
            &mut self.grad_raw,
        )?;
        self.mlp
            .backward_with_workspace(&self.grad_raw, &mut self.ws, Backward::PARAMS)?;
        self.adam
            .step_on_ignoring_norm(self.mlp.params_mut(), &*gemm)?;
        Ok(nll / a as f64)
    }

    /// Mean and log-variance of π⁻¹(· | s') for rows of `next_obs` (`n × S` → `n × A` each).
    pub fn predict_into(
        &mut self,
        next_obs: &[f32],
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<(), NnError> {
        let n = next_obs.len() / self.obs_dim.max(1);
        if self.predict.as_ref().is_none_or(|(cap, _)| *cap < n) {
            self.predict = Some((n, self.mlp.predict_workspace(n)));
        }
        let (_, ws) = self.predict.as_mut().expect("set just above");
        self.raw.resize(2 * n * self.act_dim, 0.0);
        self.mlp
            .predict_with_workspace(next_obs, ws, &mut self.raw)?;
        self.head
            .forward_into(self.mlp.params(), &self.raw, mean, logvar)
    }
}

impl BatchPolicy for ReversePolicy {
    fn sample_actions_into(
        &mut self,
        states: &[f32],
        rng: &mut dyn RngCore,
        actions: &mut [f32],
    ) -> Result<(), NnError> {
        // The log-variances (unused: BMPO samples with a fixed σ) go into a buffer kept between
        // calls (taken out while predict_into borrows self).
        let mut logvar = std::mem::take(&mut self.sample_logvar);
        logvar.resize(actions.len(), 0.0);
        if let Err(e) = self.predict_into(states, actions, &mut logvar) {
            self.sample_logvar = logvar;
            return Err(e);
        }
        self.sample_logvar = logvar;
        self.noise.resize(actions.len(), 0.0);
        fill_truncated_standard_normal(rng, &mut self.noise, REVERSE_TRUNCATION);
        reverse_sample_into(actions, &self.noise);
        Ok(())
    }
}

/// Weights and Adam state (its head's bounds are fixed).
impl crate::checkpoint::Persist for ReversePolicy {
    fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        self.mlp.params().save_state(w);
        self.adam.save_state(w);
    }
    fn load_state(
        &mut self,
        r: &mut crate::checkpoint::StateReader<'_>,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        self.mlp.params_mut().load_state(r)?;
        self.adam.load_state(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dembpo_core::gaussian::std_from_logvar;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    #[test]
    fn recovers_a_known_action_distribution() {
        // a | s' ~ N(0.5·tanh(s'_0) − 0.3·s'_1, 0.1²): the reverse policy must learn the mean
        // and the spread.
        let (s, a) = (2usize, 1usize);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let n = 20_000;
        let mut next = vec![0.0f32; n * s];
        let mut act = vec![0.0f32; n * a];
        let truth = |x: &[f32]| 0.5 * x[0].tanh() - 0.3 * x[1];
        for i in 0..n {
            next[i * s] = rng.random_range(-2.0..2.0);
            next[i * s + 1] = rng.random_range(-1.0..1.0);
            act[i] = truth(&next[i * s..i * s + 2])
                + 0.1 * dembpo_core::random::standard_normal(&mut rng);
        }
        let gemm: Arc<dyn Gemm<f32>> =
            crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let cfg = ReversePolicyConfig {
            hidden: vec![64, 64],
            lr: 1e-3,
            recent: n,
            ..Default::default()
        };
        let mut pi = ReversePolicy::new(cfg, s, a, gemm, &mut rng).unwrap();
        let mut last = 0.0;
        for _ in 0..3000 {
            last = pi
                .train_step(n, &mut rng, |i, x, y| {
                    x.copy_from_slice(&next[i * s..(i + 1) * s]);
                    y.copy_from_slice(&act[i * a..(i + 1) * a]);
                })
                .unwrap();
        }
        assert!(last < -1.5, "NLL per dim {last}");
        let probe: Vec<f32> = vec![-1.5, 0.5, 0.0, 0.0, 1.0, -0.8, 2.0, 1.0];
        let (mut mean, mut logvar) = (vec![0.0; 4], vec![0.0; 4]);
        pi.predict_into(&probe, &mut mean, &mut logvar).unwrap();
        for k in 0..4 {
            let want = truth(&probe[2 * k..2 * k + 2]);
            assert!(
                (mean[k] - want).abs() < 0.05,
                "probe {k}: mean {} vs {want}",
                mean[k]
            );
            let sigma = std_from_logvar(logvar[k]);
            assert!((sigma - 0.1).abs() < 0.03, "probe {k}: σ {sigma}");
        }
        // Samples stay inside the action box.
        let mut out = vec![0.0; 4];
        pi.sample_actions_into(
            &[9.0, -9.0, 9.0, -9.0, 0.0, 0.0, 1.0, 1.0],
            &mut rng,
            &mut out,
        )
        .unwrap();
        assert!(out.iter().all(|v| (-1.0..=1.0).contains(v)));
    }

    #[test]
    fn samples_are_the_mean_plus_bmpo_s_truncated_fixed_noise() {
        let gemm: Arc<dyn Gemm<f32>> =
            crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let cfg = ReversePolicyConfig {
            hidden: vec![16],
            ..Default::default()
        };
        let mut pi = ReversePolicy::new(cfg, 2, 1, gemm, &mut rng).unwrap();
        let n = 4000;
        let states: Vec<f32> = (0..n).flat_map(|_| [0.3f32, -0.2]).collect();
        let (mut mean, mut logvar) = (vec![0.0; n], vec![0.0; n]);
        pi.predict_into(&states, &mut mean, &mut logvar).unwrap();
        let mut a = vec![0.0; n];
        pi.sample_actions_into(&states, &mut rng, &mut a).unwrap();
        let dev: Vec<f64> = a.iter().zip(&mean).map(|(x, m)| f64::from(x - m)).collect();
        // |a − μ| ≤ 2σ = 0.2 (μ is well inside the box, so no clipping), whatever the learned σ.
        assert!(
            dev.iter().all(|d| d.abs() <= 0.2 + 1e-6),
            "{:?}",
            dev.iter().fold(0.0f64, |m, d| m.max(d.abs()))
        );
        let sd = (dev.iter().map(|d| d * d).sum::<f64>() / n as f64).sqrt();
        // σ·sqrt(var of N(0,1) truncated to ±2) = 0.1 · 0.8796.
        assert!((sd - 0.08796).abs() < 0.004, "{sd}");
        assert!(
            std_from_logvar(logvar[0]) > 0.3,
            "the untrained learned σ is wide, and unused"
        );
    }

    #[test]
    fn training_skips_the_warm_up_once_later_rows_exist() {
        let gemm: Arc<dyn Gemm<f32>> =
            crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        let cfg = ReversePolicyConfig {
            hidden: vec![16],
            batch: 8,
            skip: 100,
            ..Default::default()
        };
        let mut pi = ReversePolicy::new(cfg, 1, 1, gemm, &mut rng).unwrap();
        let mut seen = Vec::new();
        for n in [50, 107, 108, 300] {
            seen.clear();
            pi.train_step(n, &mut rng, |i, x, y| {
                seen.push(i);
                x[0] = 0.0;
                y[0] = 0.0;
            })
            .unwrap();
            let lowest = *seen.iter().min().unwrap();
            // Fewer than a batch past the warm-up (n < 108): the warm-up is all there is.
            assert_eq!(lowest >= 100, n >= 108, "n = {n}: rows {seen:?}");
        }
    }
}
