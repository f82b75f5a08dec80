//! USB-PO's published phase-2 objective (`bias = "usbpo"`, docs/design.md §1.3; the authors'
//! `union_loss` and `compute_EMD`, refs §4 and §7.5): the plain sum of a shift and a bias term,
//! both W2 (the distance, not squared) between diagonal Gaussians in raw, unstandardised target
//! units, with one member of M1 and one of M2 per batch position:
//!
//! - shift = W2({M1_{p(r)}(x_r)}_r, {M2_{q(r)}(x_r)}_r) / B
//! - bias  = Σ_e W2({M2_{q(r)}(x_r)}_r, {M2_e(x_r)}_r) / (B · (E − 1))
//!
//! W2 of a batch is the distance between the product Gaussians of its B rows, `√(Σ_r W2²_r)`:
//! their code sums the squared differences over the batch inside one square root and divides by
//! B. Its variance part (`tf.trace` of a batch × dim tensor) keeps only the entries whose row
//! index equals their dim index; here every σ term counts, as the closed form the paper states.
//! The weights are 2λ and 2(1 − λ), so the `usbpo` variant's λ = 0.5 is USB-PO's sum exactly.
//! Inputs are `batch` (s, a) pairs from `D_model` per step; early stopping uses `batch` pairs
//! drawn once with replacement from stage 1's real holdout. p and q are drawn once per call.

use dembpo_core::w2::w2_diag_with_grad;
use rand::Rng;

use super::{HoldoutMse, Inputs, Objective, Rows, Stage2Error};
use crate::model::dynamics::{AllMembersWorkspace, DynamicsModel};
use crate::nn::ensemble::EnsembleWorkspace;

/// Which member of M1 (`m1`) and of M2 (`m2`) each batch position uses.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Pairing {
    pub m1: Vec<usize>,
    pub m2: Vec<usize>,
}

/// Every member's Gaussians on B rows in raw target units: means and standard deviations,
/// `[E][B][D]` each.
pub(super) struct Raw<'a> {
    pub mean: &'a [f32],
    pub std: &'a [f32],
}

/// The gradients of `w.0 · bias + w.1 · shift` with respect to M2's raw means and σ (`[E][B][D]`).
pub(super) struct RawGrad<'a> {
    pub w: (f64, f64),
    pub mean: &'a mut [f32],
    pub std: &'a mut [f32],
}

/// Buffers of [`usbpo_terms`]: the picked rows of M2 (`q`) and of M1 (`p`), means then σ, and
/// one W2's gradients with respect to the picked M2 rows.
#[derive(Default)]
pub(super) struct TermsScratch {
    q: [Vec<f32>; 2],
    p: [Vec<f32>; 2],
    g: [Vec<f32>; 2],
}

/// USB-PO's (bias, shift) on one batch of B rows of dimension `d`, from M2's and M1's
/// Gaussians on the same rows; with `grad`, also its gradients (overwritten). Allocation-free
/// once `scratch` has grown.
pub(super) fn usbpo_terms(
    m2: Raw<'_>,
    m1: Raw<'_>,
    pairing: &Pairing,
    d: usize,
    scratch: &mut TermsScratch,
    grad: Option<RawGrad<'_>>,
) -> Result<(f64, f64), Stage2Error> {
    let b = pairing.m2.len();
    let e = m2.mean.len() / (b * d).max(1);
    let rows = |g: &Raw<'_>, members: &[usize], out: &mut [Vec<f32>; 2]| {
        for (v, o) in [g.mean, g.std].into_iter().zip(out.iter_mut()) {
            o.clear();
            for (r, &m) in members.iter().enumerate() {
                o.extend_from_slice(&v[(m * b + r) * d..(m * b + r + 1) * d]);
            }
        }
    };
    let TermsScratch { q, p, g } = scratch;
    rows(&m2, &pairing.m2, q);
    rows(&m1, &pairing.m1, p);
    let ([qm, qs], [pm, ps]) = (&*q, &*p);
    let [gm, gs] = g;
    for v in [&mut *gm, &mut *gs] {
        v.clear();
        v.resize(b * d, 0.0);
    }
    let w2 = |am: &[f32], a_s: &[f32], bm: &[f32], bs: &[f32], gm: &mut [f32], gs: &mut [f32]| {
        w2_diag_with_grad(am, a_s, bm, bs, gm, gs).map(f64::from)
    };
    let shift = w2(qm, qs, pm, ps, gm, gs)? / b as f64;
    let mut grad = grad;
    // Scatters `k ·` the gradient of the picked M2 rows into their members' places.
    let scatter = |g: &mut RawGrad<'_>, k: f32, gm: &[f32], gs: &[f32]| {
        for r in 0..b {
            let at = (pairing.m2[r] * b + r) * d;
            for j in 0..d {
                g.mean[at + j] += k * gm[r * d + j];
                g.std[at + j] += k * gs[r * d + j];
            }
        }
    };
    if let Some(g) = grad.as_mut() {
        g.mean.fill(0.0);
        g.std.fill(0.0);
        scatter(g, (g.w.1 / b as f64) as f32, gm, gs);
    }
    let per_pair = (b * (e.max(2) - 1)) as f64;
    let mut bias = 0.0;
    for m in 0..e {
        let r = m * b * d..(m + 1) * b * d;
        bias += w2(qm, qs, &m2.mean[r.clone()], &m2.std[r.clone()], gm, gs)?;
        if let Some(g) = grad.as_mut() {
            // Both sides are M2: the picked rows and member m's rows.
            let k = (g.w.0 / per_pair) as f32;
            scatter(g, k, gm, gs);
            for (i, at) in r.enumerate() {
                g.mean[at] -= k * gm[i];
                g.std[at] -= k * gs[i];
            }
        }
    }
    Ok((bias / per_pair, shift))
}

/// USB-PO's objective as stage 2's loop drives it.
struct Usbpo<'a> {
    m1: &'a DynamicsModel,
    /// (bias, shift) weights: (2λ, 2(1 − λ)).
    weights: (f64, f64),
    n_elites: usize,
    /// Raw (s, a) rows from `D_model`; step k trains on the k-th block of `batch` of them.
    inputs: &'a [f32],
    step: usize,
    batch: usize,
    hold: Rows,
    /// The holdout's standardised inputs replicated for every member, fixed for the call.
    hold_rep: Vec<f32>,
    /// M1's raw means and σ on the holdout pairs, fixed for the call.
    hold_m1: (Vec<f32>, Vec<f32>),
    pairing: Pairing,
    ws: EnsembleWorkspace<f32>,
    /// Every step's buffers, sized by the first and reused after.
    step_rows: StepRows,
    pass: PassScratch,
    hold_mse: HoldoutMse,
}

/// One training step's rows: raw, and standardised by M2 for every member; M1's raw means and
/// σ on them, with the buffers of M1's prediction.
#[derive(Default)]
struct StepRows {
    raw: Vec<f32>,
    rep: Vec<f32>,
    m1_mean: Vec<f32>,
    m1_std: Vec<f32>,
    m1_pred: AllMembersWorkspace,
}

/// Buffers of [`pass`]: M2's raw means and σ, the gradients with respect to them, and the
/// terms' own.
#[derive(Default)]
struct PassScratch {
    mean: Vec<f32>,
    std: Vec<f32>,
    grad_mean: Vec<f32>,
    grad_std: Vec<f32>,
    terms: TermsScratch,
}

impl<'a> Inputs<'a> {
    /// USB-PO's objective on `model` (M2), early-stopping on the real rows `hold` (`hold_raw`:
    /// their raw inputs).
    pub(super) fn usbpo<R: Rng>(
        &self,
        model: &DynamicsModel,
        hold: Rows,
        hold_raw: &[f32],
        rng: &mut R,
    ) -> Result<Box<dyn Objective + 'a>, Stage2Error> {
        let (e, batch) = (model.config().members, self.cfg.batch);
        let mut draw = || {
            (0..batch)
                .map(|_| rng.random_range(0..e))
                .collect::<Vec<_>>()
        };
        let m1_members = draw();
        let pairing = Pairing {
            m1: m1_members,
            m2: draw(),
        };
        let mut step_rows = StepRows::default();
        let mut hold_m1 = (Vec::new(), Vec::new());
        raw_prediction(
            self.m1,
            hold_raw,
            &mut step_rows.m1_pred,
            &mut hold_m1.0,
            &mut hold_m1.1,
        )?;
        let hold_rep = (0..e).flat_map(|_| hold.x.iter().copied()).collect();
        Ok(Box::new(Usbpo {
            m1: self.m1,
            weights: (2.0 * self.lambda, 2.0 * (1.0 - self.lambda)),
            n_elites: model.config().elites.min(e),
            inputs: self.shift_inputs,
            step: 0,
            batch,
            hold_m1,
            hold_rep,
            hold,
            pairing,
            ws: model.ensemble().workspace(batch),
            step_rows,
            pass: PassScratch::default(),
            hold_mse: HoldoutMse::default(),
        }))
    }
}

/// `model`'s per-member means and σ in raw target units for raw inputs `x`, into `mean` and
/// `std` (resized), through the prediction buffers `pred`.
fn raw_prediction(
    model: &DynamicsModel,
    x: &[f32],
    pred: &mut AllMembersWorkspace,
    mean: &mut Vec<f32>,
    std: &mut Vec<f32>,
) -> Result<(), Stage2Error> {
    let n = x.len() / model.inputs();
    let size = model.config().members * n * model.targets();
    mean.resize(size, 0.0);
    std.resize(size, 0.0);
    model.predict_all_members_with_workspace(x, pred, mean, std)?;
    to_raw(model, mean, std);
    Ok(())
}

/// Standardised means and log-variances of `model`, in place, into raw means and σ.
fn to_raw(model: &DynamicsModel, mean: &mut [f32], logvar_to_std: &mut [f32]) {
    let (mu, sd) = (model.target_norm().mean(), model.target_norm().std());
    let d = mu.len();
    for (k, (m, s)) in mean.iter_mut().zip(logvar_to_std.iter_mut()).enumerate() {
        *m = *m * sd[k % d] + mu[k % d];
        *s = (0.5 * *s).exp() * sd[k % d];
    }
}

/// `v` cleared and refilled with `src`, keeping its allocation.
fn copy_into(v: &mut Vec<f32>, src: &[f32]) {
    v.clear();
    v.extend_from_slice(src);
}

/// M2's Gaussians on the standardised inputs `rep` (`[E][B][in]`, every member the same rows;
/// the means stay in `ws`) and the terms against M1's raw `m1`; with `weights`, their gradients
/// backpropagated.
#[allow(clippy::too_many_arguments)]
fn pass(
    model: &mut DynamicsModel,
    ws: &mut EnsembleWorkspace<f32>,
    pairing: &Pairing,
    rep: &[f32],
    m1: (&[f32], &[f32]),
    weights: Option<(f64, f64)>,
    s: &mut PassScratch,
) -> Result<(f64, f64), Stage2Error> {
    let d = model.targets();
    model.ensemble().forward_with_workspace(rep, ws)?;
    copy_into(&mut s.mean, ws.mean());
    copy_into(&mut s.std, ws.logvar());
    to_raw(model, &mut s.mean, &mut s.std);
    let (m2, m1) = (
        Raw {
            mean: &s.mean,
            std: &s.std,
        },
        Raw {
            mean: m1.0,
            std: m1.1,
        },
    );
    let Some(w) = weights else {
        return usbpo_terms(m2, m1, pairing, d, &mut s.terms, None);
    };
    let n = s.mean.len();
    let (gm, gs) = (&mut s.grad_mean, &mut s.grad_std);
    gm.resize(n, 0.0);
    gs.resize(n, 0.0);
    let grad = RawGrad {
        w,
        mean: gm,
        std: gs,
    };
    let terms = usbpo_terms(m2, m1, pairing, d, &mut s.terms, Some(grad))?;
    // Back into the network's outputs: μ = μ̂·sd + mu, σ = e^{logvar/2}·sd.
    let sd = model.target_norm().std();
    for k in 0..n {
        gm[k] *= sd[k % d];
        gs[k] *= 0.5 * s.std[k];
    }
    model.ensemble_mut().backward_with_workspace(gm, gs, ws)?;
    Ok(terms)
}

impl Objective for Usbpo<'_> {
    fn train_step(&mut self, model: &mut DynamicsModel) -> Result<f64, Stage2Error> {
        let d_in = model.inputs();
        let n = self.inputs.len() / d_in;
        let rows = &mut self.step_rows;
        rows.raw.clear();
        for r in 0..self.batch {
            let i = (self.step * self.batch + r) % n;
            rows.raw
                .extend_from_slice(&self.inputs[i * d_in..(i + 1) * d_in]);
        }
        self.step += 1;
        model.standardize_replicated_into(&rows.raw, &mut rows.rep)?;
        let (mean, std) = (&mut rows.m1_mean, &mut rows.m1_std);
        raw_prediction(self.m1, &rows.raw, &mut rows.m1_pred, mean, std)?;
        let m1 = (rows.m1_mean.as_slice(), rows.m1_std.as_slice());
        let w = Some(self.weights);
        let (ws, s) = (&mut self.ws, &mut self.pass);
        let (b, s) = pass(model, ws, &self.pairing, &rows.rep, m1, w, s)?;
        Ok(self.objective(b, s))
    }

    fn holdout(&mut self, model: &mut DynamicsModel) -> Result<(f64, f64, f64), Stage2Error> {
        let m1 = (self.hold_m1.0.as_slice(), self.hold_m1.1.as_slice());
        let (ws, s) = (&mut self.ws, &mut self.pass);
        let (b, s) = pass(model, ws, &self.pairing, &self.hold_rep, m1, None, s)?;
        let (e, k) = (model.config().members, self.n_elites);
        let mse = self
            .hold_mse
            .best_k(self.ws.mean(), &self.hold.ref_mean, e, k);
        Ok((b, s, mse))
    }

    fn objective(&self, bias: f64, shift: f64) -> f64 {
        self.weights.0 * bias + self.weights.1 * shift
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn usbpo_terms_match_a_hand_computed_case() {
        // E = 2 members, B = 2 rows, D = 1. M2: member 0 predicts N(0, 1²) and N(1, 1²) on the
        // two rows, member 1 N(3, 1²) and N(1, 3²). M1: member 0 N(0, 2²), N(1, 1²); member 1
        // N(4, 1²), N(5, 1²).
        let m2 = ([0.0, 1.0, 3.0, 1.0], [1.0, 1.0, 1.0, 3.0]);
        let m1 = ([0.0, 1.0, 4.0, 5.0], [2.0, 1.0, 1.0, 1.0]);
        // Row 0 compares M1 member 1 with M2 member 0; row 1 M1 member 0 with M2 member 1.
        let pairing = Pairing {
            m1: vec![1, 0],
            m2: vec![0, 1],
        };
        let raw = |g: &([f32; 4], [f32; 4])| [g.0, g.1];
        let [m2m, m2s] = raw(&m2);
        let [m1m, m1s] = raw(&m1);
        let (gm, gs) = (&mut [0.0f32; 4], &mut [0.0f32; 4]);
        let (bias, shift) = usbpo_terms(
            Raw {
                mean: &m2m,
                std: &m2s,
            },
            Raw {
                mean: &m1m,
                std: &m1s,
            },
            &pairing,
            1,
            &mut TermsScratch::default(),
            Some(RawGrad {
                w: (1.0, 1.0),
                mean: gm,
                std: gs,
            }),
        )
        .unwrap();
        // Shift: row 0 N(0, 1) vs N(4, 1): 16; row 1 N(1, 3) vs N(1, 1): 4 → √20 / 2.
        assert!((shift - 20f64.sqrt() / 2.0).abs() < 1e-6, "{shift}");
        // Bias: picked M2 rows N(0, 1), N(1, 3). To member 0's rows N(0, 1), N(1, 1): √(0 + 4);
        // to member 1's N(3, 1), N(1, 3): √(9 + 0). (2 + 3) / (B · (E − 1)) = 5 / 2.
        assert!((bias - 2.5).abs() < 1e-6, "{bias}");
        // Gradients of bias + shift w.r.t. M2, by hand: the shift term moves the picked rows
        // (member 0 row 0: ∂μ = (0 − 4)/√20 / 2; member 1 row 1: ∂σ = (3 − 1)/√20 / 2). The
        // bias pulls member 1 row 1's σ (picked, 3) against member 0 row 1's σ (1): ±(2/2)/2,
        // and member 0 row 0's μ (picked, 0) against member 1 row 0's μ (3): ±(−3/3)/2.
        let s20 = 20f32.sqrt();
        let want_m = [-4.0 / s20 / 2.0 - 0.5, 0.0, 0.5, 0.0];
        let want_s = [0.0, -0.5, 0.0, 2.0 / s20 / 2.0 + 0.5];
        for k in 0..4 {
            assert!((gm[k] - want_m[k]).abs() < 1e-6, "∂μ {gm:?} vs {want_m:?}");
            assert!((gs[k] - want_s[k]).abs() < 1e-6, "∂σ {gs:?} vs {want_s:?}");
        }
    }
}
