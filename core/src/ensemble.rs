//! Probabilistic dynamics ensemble inference (docs/design.md §1.2): E members, each an MLP with a
//! Gaussian head of 2·T outputs `[mean, raw log-variance]` in *standardised target units*;
//! per-member learned `max_logvar`/`min_logvar` soft bounds ([`soft_bound_logvar`]); an input
//! normaliser over `(s, a)` and a target normaliser over `[Δs, r]`.
//!
//! Units: [`Ensemble::member_gaussian_into`], [`Ensemble::all_members_into`] and
//! [`Ensemble::elite_disagreement`] work in standardised target units (where stage 2 measures
//! W2); [`Ensemble::step_into`] de-standardises (`y = mean_T + std_T·ŷ`) and returns the other
//! end of the transition `known_state + y[..S]` and the reward `y[S]` — the successor for a
//! forward model, the predecessor for a backward model.

use crate::direction::Direction;
use crate::gaussian::{soft_bound_logvar, std_from_logvar};
use crate::network::{InferenceError, Network};
use crate::random::{fill_standard_normal, uniform_index};
use crate::w2::w2_diag;
use crate::weights::decode::f32_at;
use crate::weights::{NetworkKind, WeightError};
use rand_core::RngCore;

/// The first `t` values of row `m` (empty if out of range).
fn row<const W: usize>(rows: &[[f32; W]], m: usize, t: usize) -> &[f32] {
    rows.get(m).and_then(|r| r.get(..t)).unwrap_or_default()
}

/// Which member a sampled step uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EliteChoice {
    /// A uniformly random elite (MBPO's per-sample choice).
    Random,
    /// This member index (not necessarily an elite).
    Member(usize),
}

/// An ensemble of at most `E` members with at most `L` layers of width ≤ `W` (so also
/// S + A ≤ W and 2·T ≤ W).
#[derive(Clone, Debug)]
pub struct Ensemble<'a, const L: usize, const W: usize, const E: usize> {
    net: Network<'a, L, W>,
    elites: heapless::Vec<u16, E>,
    mean: [[f32; W]; E],
    logvar: [[f32; W]; E],
    eps: [f32; W],
    /// Visit members in reverse on the next multi-member evaluation (see [`Ensemble::order`]).
    reverse_next: bool,
}

impl<'a, const L: usize, const W: usize, const E: usize> Ensemble<'a, L, W, E> {
    /// Parses a [`NetworkKind::Ensemble`] blob and checks it against the capacities.
    pub fn from_blob(bytes: &'a [u8]) -> Result<Self, WeightError> {
        const { assert!(E >= 1, "an ensemble has at least one member") };
        let net = Network::<L, W>::from_blob(bytes, NetworkKind::Ensemble)?;
        let h = *net.view.header();
        if usize::from(h.members) > E {
            return Err(WeightError::CapacityExceeded);
        }
        let mut elites = heapless::Vec::new();
        for k in 0..usize::from(h.n_elites) {
            let e = net.view.elite(k).ok_or(WeightError::InvalidElites)?;
            elites.push(e).map_err(|_| WeightError::CapacityExceeded)?;
        }
        Ok(Self {
            net,
            elites,
            mean: [[0.0; W]; E],
            logvar: [[0.0; W]; E],
            eps: [0.0; W],
            reverse_next: false,
        })
    }

    /// S.
    pub fn state_dim(&self) -> usize {
        usize::from(self.net.view.header().state_dim)
    }

    /// A.
    pub fn action_dim(&self) -> usize {
        usize::from(self.net.view.header().action_dim)
    }

    /// T = S + 1 (the target `[Δs, r]`).
    pub fn target_dim(&self) -> usize {
        usize::from(self.net.view.header().target_dim)
    }

    /// E.
    pub fn members(&self) -> usize {
        usize::from(self.net.view.header().members)
    }

    /// The elite member indices.
    pub fn elites(&self) -> &[u16] {
        &self.elites
    }

    /// Forward or backward model.
    pub fn direction(&self) -> Direction {
        if self.net.view.header().direction == 1 {
            Direction::Backward
        } else {
            Direction::Forward
        }
    }

    /// Evaluates member `m` on the already loaded input into `self.mean[m]`, `self.logvar[m]`.
    /// `m` < E and 2·T ≤ W hold by construction; the checked accesses (a no-op otherwise) keep
    /// indexing panics out of the C ABI.
    fn eval_member(&mut self, m: usize) {
        let t = self.target_dim();
        let bounds = self
            .net
            .member_f32_bytes(m, self.net.view.layout().bounds_in_member, 2 * t);
        let head = self.net.run_member(m);
        let (Some((mean, raw)), Some(mean_out), Some(logvar_out)) = (
            head.split_at_checked(t),
            self.mean.get_mut(m).and_then(|r| r.get_mut(..t)),
            self.logvar.get_mut(m).and_then(|r| r.get_mut(..t)),
        ) else {
            return;
        };
        for (o, &x) in mean_out.iter_mut().zip(mean) {
            *o = x;
        }
        for (i, (o, &r)) in logvar_out.iter_mut().zip(raw).enumerate() {
            *o = soft_bound_logvar(r, f32_at(bounds, i), f32_at(bounds, t + i));
        }
    }

    /// Member `m`'s last evaluated mean and log-variance (length T).
    fn evaluated(&self, m: usize) -> (&[f32], &[f32]) {
        let t = self.target_dim();
        (row(&self.mean, m, t), row(&self.logvar, m, t))
    }

    /// The `k`-th of `n` members to visit in this multi-member evaluation: alternately forward
    /// and backward ("serpentine"), so that the members evaluated last in one call, whose
    /// weights are still in the cache (the Hopper ensemble's f32 weights are ~3.6 MB, more than
    /// the 2 MiB L2 of the machine in benches/RESULTS.md), are the first ones of the next call.
    /// Each member's result is independent of the order, so outputs are bit-identical.
    fn order(reverse: bool, n: usize, k: usize) -> usize {
        if reverse { n - 1 - k } else { k }
    }

    fn load(&mut self, state: &[f32], action: &[f32]) -> Result<(), InferenceError> {
        if state.len() != self.state_dim() {
            return Err(InferenceError::DimensionMismatch);
        }
        self.net.load_input(&[state, action])
    }

    /// Member `m`'s Gaussian (standardised target units): `mean`, `logvar` of length T.
    pub fn member_gaussian_into(
        &mut self,
        m: usize,
        state: &[f32],
        action: &[f32],
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<(), InferenceError> {
        let t = self.target_dim();
        if m >= self.members() {
            return Err(InferenceError::MemberOutOfRange);
        }
        if mean.len() != t || logvar.len() != t {
            return Err(InferenceError::DimensionMismatch);
        }
        self.load(state, action)?;
        self.eval_member(m);
        let (m_row, lv_row) = self.evaluated(m);
        for (o, &x) in mean.iter_mut().zip(m_row) {
            *o = x;
        }
        for (o, &x) in logvar.iter_mut().zip(lv_row) {
            *o = x;
        }
        Ok(())
    }

    /// All members' Gaussians (standardised units) as `E × T` row-major `means`, `logvars`.
    pub fn all_members_into(
        &mut self,
        state: &[f32],
        action: &[f32],
        means: &mut [f32],
        logvars: &mut [f32],
    ) -> Result<(), InferenceError> {
        let (t, e) = (self.target_dim(), self.members());
        if means.len() != e * t || logvars.len() != e * t {
            return Err(InferenceError::DimensionMismatch);
        }
        self.load(state, action)?;
        let reverse = self.reverse_next;
        self.reverse_next = !reverse;
        for k in 0..e {
            let m = Self::order(reverse, e, k);
            self.eval_member(m);
            means[m * t..(m + 1) * t].copy_from_slice(&self.mean[m][..t]);
            logvars[m * t..(m + 1) * t].copy_from_slice(&self.logvar[m][..t]);
        }
        Ok(())
    }

    /// Mean pairwise W2 between the elites' Gaussians of the next state at `(state, action)`
    /// (the first S targets; the reward's error does not compound), in standardised target
    /// units — the one-step error of the adaptive rollouts (docs/design.md §1.5,
    /// docs/rollout.md §1).
    pub fn elite_disagreement(
        &mut self,
        state: &[f32],
        action: &[f32],
    ) -> Result<f32, InferenceError> {
        self.load(state, action)?;
        self.eval_elites();
        Ok(self.disagreement_of_evaluated_elites())
    }

    fn eval_elites(&mut self) {
        let n = self.elites.len();
        let reverse = self.reverse_next;
        self.reverse_next = !reverse;
        for k in 0..n {
            let m = usize::from(self.elites[Self::order(reverse, n, k)]);
            self.eval_member(m);
        }
    }

    fn disagreement_of_evaluated_elites(&self) -> f32 {
        let t = self.state_dim();
        let n = self.elites.len();
        if n < 2 {
            return 0.0;
        }
        let mut sum = 0.0f32;
        let mut sd_i = [0.0f32; W];
        let mut sd_j = [0.0f32; W];
        for a in 0..n {
            let i = usize::from(self.elites[a]);
            for (s, &lv) in sd_i[..t].iter_mut().zip(&self.logvar[i][..t]) {
                *s = std_from_logvar(lv);
            }
            for b in a + 1..n {
                let j = usize::from(self.elites[b]);
                for (s, &lv) in sd_j[..t].iter_mut().zip(&self.logvar[j][..t]) {
                    *s = std_from_logvar(lv);
                }
                // Lengths are equal and stds ≥ 0 by construction; NaN only from NaN inputs.
                sum += w2_diag(
                    &self.mean[i][..t],
                    &sd_i[..t],
                    &self.mean[j][..t],
                    &sd_j[..t],
                )
                .unwrap_or(f32::NAN);
            }
        }
        sum / (n * (n - 1) / 2) as f32
    }

    /// Target de-standardisation: `mean = mean_T + std_T·mean_std`,
    /// `logvar = logvar_std + 2 ln std_T` (all length T).
    pub fn destandardise_into(
        &self,
        mean_std: &[f32],
        logvar_std: &[f32],
        mean: &mut [f32],
        logvar: &mut [f32],
    ) -> Result<(), InferenceError> {
        let t = self.target_dim();
        if [mean_std.len(), logvar_std.len(), mean.len(), logvar.len()] != [t; 4] {
            return Err(InferenceError::DimensionMismatch);
        }
        let norm = self
            .net
            .view
            .f32_bytes(self.net.view.layout().extra_off, 2 * t);
        for (i, (m, &ms)) in mean.iter_mut().zip(mean_std).enumerate() {
            *m = f32_at(norm, i) + f32_at(norm, t + i) * ms;
        }
        for (i, (lv, &ls)) in logvar.iter_mut().zip(logvar_std).enumerate() {
            *lv = ls + 2.0 * libm::logf(f32_at(norm, t + i));
        }
        Ok(())
    }

    fn choose<R: RngCore + ?Sized>(
        &self,
        choice: EliteChoice,
        rng: &mut R,
    ) -> Result<usize, InferenceError> {
        match choice {
            EliteChoice::Member(m) if m < self.members() => Ok(m),
            EliteChoice::Member(_) => Err(InferenceError::MemberOutOfRange),
            EliteChoice::Random => {
                let k = uniform_index(rng, self.elites.len());
                self.elites
                    .get(k)
                    .map(|&e| usize::from(e))
                    .ok_or(InferenceError::MemberOutOfRange)
            }
        }
    }

    /// Samples member `m`'s (already evaluated) Gaussian and writes the de-standardised step.
    fn sample_step<R: RngCore + ?Sized>(
        &mut self,
        m: usize,
        state: &[f32],
        rng: &mut R,
        other_state: &mut [f32],
        reward: &mut f32,
    ) {
        let (s, t) = (self.state_dim(), self.target_dim());
        let norm = self
            .net
            .view
            .f32_bytes(self.net.view.layout().extra_off, 2 * t);
        let eps = self.eps.get_mut(..t).unwrap_or_default();
        fill_standard_normal(rng, eps);
        let (mean, logvar) = self.evaluated(m);
        let y = |i: usize| {
            let y_std = mean.get(i).copied().unwrap_or(0.0)
                + std_from_logvar(logvar.get(i).copied().unwrap_or(0.0))
                    * self.eps.get(i).copied().unwrap_or(0.0);
            f32_at(norm, i) + f32_at(norm, t + i) * y_std
        };
        // T = S + 1: the first S outputs are the state change, the last one the reward; the
        // callers checked `state` and `other_state` against S.
        for (i, (o, &x)) in other_state.iter_mut().zip(state).enumerate().take(s) {
            *o = x + y(i);
        }
        *reward = y(s);
    }

    /// One sampled model step: evaluates the chosen member at `(state, action)`, samples its
    /// Gaussian, de-standardises and writes `other_state = state + Δ` (successor for a forward
    /// model, predecessor for a backward one) and `reward`. Returns the member used.
    pub fn step_into<R: RngCore + ?Sized>(
        &mut self,
        state: &[f32],
        action: &[f32],
        choice: EliteChoice,
        rng: &mut R,
        other_state: &mut [f32],
        reward: &mut f32,
    ) -> Result<usize, InferenceError> {
        if other_state.len() != self.state_dim() {
            return Err(InferenceError::DimensionMismatch);
        }
        let m = self.choose(choice, rng)?;
        self.load(state, action)?;
        self.eval_member(m);
        self.sample_step(m, state, rng, other_state, reward);
        Ok(m)
    }

    /// As [`Ensemble::step_into`] with a random elite, also returning the elites' mean pairwise
    /// W2 at `(state, action)` (evaluates every elite once). Returns `(member, disagreement)`.
    pub fn step_with_disagreement_into<R: RngCore + ?Sized>(
        &mut self,
        state: &[f32],
        action: &[f32],
        rng: &mut R,
        other_state: &mut [f32],
        reward: &mut f32,
    ) -> Result<(usize, f32), InferenceError> {
        if other_state.len() != self.state_dim() {
            return Err(InferenceError::DimensionMismatch);
        }
        self.load(state, action)?;
        self.eval_elites();
        let err = self.disagreement_of_evaluated_elites();
        let m = self.choose(EliteChoice::Random, rng)?;
        self.sample_step(m, state, rng, other_state, reward);
        Ok((m, err))
    }
}
