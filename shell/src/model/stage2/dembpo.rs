//! DEMBPO's stage-2 objective (the parent's module notes): λ · bias + (1 − λ) · shift with W2²
//! in standardised target units, member i against member i, each member on its own bootstrap
//! batches; the bias `data` (to the observed target) or `disagreement` (to the other members).

use rand::Rng;

use super::{BiasEstimate, Dembpo, Objective, Rows, Scratch, Stage2Error, TermScratch};
use crate::model::dynamics::DynamicsModel;
use crate::nn::ensemble::EnsembleWorkspace;
use crate::nn::loss::{DiagGaussians, DiagGaussiansGrad, w2_squared_with_grad};

impl Rows {
    /// Member `m`'s own rows `idx[m·b..(m + 1)·b]` for every member (`idx.len() = e·b`): the
    /// inputs, and the reference Gaussians of those rows.
    #[allow(clippy::too_many_arguments)]
    fn take(
        &self,
        idx: &[usize],
        e: usize,
        d_in: usize,
        d: usize,
        x: &mut Vec<f32>,
        mean: &mut Vec<f32>,
        logvar: &mut Vec<f32>,
    ) {
        x.clear();
        mean.clear();
        logvar.clear();
        let b = idx.len() / e;
        for m in 0..e {
            for &i in &idx[m * b..(m + 1) * b] {
                x.extend_from_slice(&self.x[i * d_in..(i + 1) * d_in]);
                let r = (m * self.n + i) * d..(m * self.n + i + 1) * d;
                mean.extend_from_slice(&self.ref_mean[r.clone()]);
                logvar.extend_from_slice(&self.ref_logvar[r]);
            }
        }
    }
}

impl<R: Rng> Objective for Dembpo<'_, R> {
    fn train_step(&mut self, model: &mut DynamicsModel) -> Result<f64, Stage2Error> {
        let batch = self.idx_r.len() / model.config().members;
        let (nr, ns) = (self.real_train.n, self.shift_train.n);
        for (k, i) in self.idx_r.iter_mut().enumerate() {
            let m = k / batch;
            *i = self.boot_r[m * nr + self.rng.random_range(0..nr)];
        }
        for (k, i) in self.idx_s.iter_mut().enumerate() {
            let m = k / batch;
            *i = self.boot_s[m * ns + self.rng.random_range(0..ns)];
        }
        let (lambda, bias) = (self.lambda, self.bias);
        let (ws, scratch) = (&mut self.ws, &mut self.scratch);
        let mut loss = 0.0;
        if lambda > 0.0 {
            let (rows, idx) = (&self.real_train, &self.idx_r);
            loss += evaluate(model, rows, idx, Term::Bias, bias, lambda, ws, scratch)?;
        }
        if lambda < 1.0 {
            let (rows, idx) = (&self.shift_train, &self.idx_s);
            loss += evaluate(
                model,
                rows,
                idx,
                Term::Shift,
                bias,
                1.0 - lambda,
                ws,
                scratch,
            )?;
        }
        Ok(loss)
    }

    fn holdout(&mut self, model: &mut DynamicsModel) -> Result<(f64, f64, f64), Stage2Error> {
        let e = model.config().members;
        let b = self.holdout_term(model, Term::Bias)?;
        // The bias pass predicted every member on the real holdout rows: their MSE comes free.
        let n = e * self.real_hold.n * model.targets();
        let mse = self.hold_mse.best_k(
            &self.hold.mean[..n],
            &self.real_hold.ref_mean,
            e,
            self.n_elites,
        );
        let s = self.holdout_term(model, Term::Shift)?;
        Ok((b, s, mse))
    }

    fn objective(&self, bias: f64, shift: f64) -> f64 {
        self.lambda * bias + (1.0 - self.lambda) * shift
    }
}

impl<R> Dembpo<'_, R> {
    /// The term on its per-step holdout rows, every member on all of them, through the
    /// ensemble's inference path: no intermediates kept for a backward pass, and the same bits
    /// as the training forward pass (every product is the same chain over k, whatever the rows
    /// per call; SiLU and the head are the same functions).
    fn holdout_term(&mut self, model: &DynamicsModel, term: Term) -> Result<f64, Stage2Error> {
        let (e, d) = (model.config().members, model.targets());
        let h = &mut self.hold;
        let (rows, x) = match term {
            Term::Bias => (&self.real_hold, &h.x_real),
            Term::Shift => (&self.shift_hold, &h.x_shift),
        };
        let n = e * rows.n * d;
        let (mean, logvar) = (&mut h.mean[..n], &mut h.logvar[..n]);
        model
            .ensemble()
            .predict_with_workspace(x, &mut h.ws, mean, logvar)?;
        Ok(term_value(
            Gaussians { mean, logvar },
            Gaussians {
                mean: &rows.ref_mean,
                logvar: &rows.ref_logvar,
            },
            (term, self.bias),
            (e, rows.n, d),
            1.0,
            false,
            &mut self.scratch.term,
        ))
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Term {
    Bias,
    Shift,
}

/// Clears `v` and refills it with `n` zeros, keeping its allocation.
fn zeroed(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    v.clear();
    v.resize(n, 0.0);
    v
}

/// `scale ·` (mean over members of) the term on each member's rows `idx` of `rows`, and its
/// backward pass into the ensemble's parameter gradients (accumulating).
#[allow(clippy::too_many_arguments)]
fn evaluate(
    model: &mut DynamicsModel,
    rows: &Rows,
    idx: &[usize],
    term: Term,
    bias: BiasEstimate,
    scale: f64,
    ws: &mut EnsembleWorkspace<f32>,
    s: &mut Scratch,
) -> Result<f64, Stage2Error> {
    let (e, d_in, d) = (model.config().members, model.inputs(), model.targets());
    let b = idx.len() / e;
    rows.take(
        idx,
        e,
        d_in,
        d,
        &mut s.x,
        &mut s.ref_mean,
        &mut s.ref_logvar,
    );
    model.ensemble().forward_with_workspace(&s.x, ws)?;
    let value = term_value(
        Gaussians {
            mean: ws.mean(),
            logvar: ws.logvar(),
        },
        Gaussians {
            mean: &s.ref_mean,
            logvar: &s.ref_logvar,
        },
        (term, bias),
        (e, b, d),
        scale,
        true,
        &mut s.term,
    );
    model
        .ensemble_mut()
        .backward_with_workspace(&s.term.grad_mean, &s.term.grad_logvar, ws)?;
    Ok(value)
}

/// Means and log-variances `[E][B][D]`.
struct Gaussians<'a> {
    mean: &'a [f32],
    logvar: &'a [f32],
}

/// `scale ·` (mean over members of) the term on predictions `m2` against the reference `r`;
/// with `grad`, ∂/∂mean and ∂/∂logvar of it land in `s.grad_mean` and `s.grad_logvar`.
fn term_value(
    m2: Gaussians<'_>,
    r: Gaussians<'_>,
    (term, bias): (Term, BiasEstimate),
    (e, b, d): (usize, usize, usize),
    scale: f64,
    grad: bool,
    s: &mut TermScratch,
) -> f64 {
    let n = m2.mean.len();
    if term == Term::Bias && bias == BiasEstimate::Disagreement {
        let (gm, gl) = (zeroed(&mut s.grad_mean, n), zeroed(&mut s.grad_logvar, n));
        return disagreement(m2.mean, m2.logvar, e, b, d, scale, gm, gl, &mut s.pair);
    }
    // Bias ("data"): the reference is N(y, σ̂²); shift: M1's Gaussian. Mean over E·B rows =
    // mean over members of each member's mean over its rows.
    let grads = if grad {
        let (gm, gl) = (zeroed(&mut s.grad_mean, n), zeroed(&mut s.grad_logvar, n));
        Some(DiagGaussiansGrad {
            mean: gm,
            logvar: gl,
        })
    } else {
        None
    };
    w2_squared_with_grad(
        DiagGaussians {
            mean: m2.mean,
            logvar: m2.logvar,
        },
        DiagGaussians {
            mean: r.mean,
            logvar: r.logvar,
        },
        d,
        scale,
        zeroed(&mut s.sa, n),
        zeroed(&mut s.sb, n),
        grads,
        None,
    )
}

/// USB-PO's disagreement bias: `scale ·` mean over members i of the mean over j ≠ i of
/// W2²(M2_i, M2_j), on the same rows; gradients flow to both sides of every pair.
#[allow(clippy::too_many_arguments)]
fn disagreement(
    mean: &[f32],
    logvar: &[f32],
    e: usize,
    b: usize,
    d: usize,
    scale: f64,
    gm: &mut [f32],
    gl: &mut [f32],
    pair: &mut [Vec<f32>; 6],
) -> f64 {
    gm.fill(0.0);
    gl.fill(0.0);
    if e < 2 {
        return 0.0;
    }
    let block = b * d;
    let [sa, sb, ga_m, ga_l, gb_m, gb_l] = pair;
    let (sa, sb) = (zeroed(sa, block), zeroed(sb, block));
    let (ga_m, ga_l, gb_m, gb_l) = (
        zeroed(ga_m, block),
        zeroed(ga_l, block),
        zeroed(gb_m, block),
        zeroed(gb_l, block),
    );
    // Each ordered pair (i, j) weighs 1 / (E · (E − 1)).
    let pair_scale = scale / (e * (e - 1)) as f64;
    let mut total = 0.0;
    for i in 0..e {
        for j in 0..e {
            if i == j {
                continue;
            }
            let (ri, rj) = (i * block..(i + 1) * block, j * block..(j + 1) * block);
            total += w2_squared_with_grad(
                DiagGaussians {
                    mean: &mean[ri.clone()],
                    logvar: &logvar[ri.clone()],
                },
                DiagGaussians {
                    mean: &mean[rj.clone()],
                    logvar: &logvar[rj.clone()],
                },
                d,
                pair_scale,
                sa,
                sb,
                Some(DiagGaussiansGrad {
                    mean: ga_m,
                    logvar: ga_l,
                }),
                Some(DiagGaussiansGrad {
                    mean: gb_m,
                    logvar: gb_l,
                }),
            );
            for k in 0..block {
                gm[ri.start + k] += ga_m[k];
                gl[ri.start + k] += ga_l[k];
                gm[rj.start + k] += gb_m[k];
                gl[rj.start + k] += gb_l[k];
            }
        }
    }
    total
}
