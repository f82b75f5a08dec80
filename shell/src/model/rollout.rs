//! Batched model rollouts (docs/design.md §1.5): the shell's [`BatchModel`] over the GEMM engine, driven
//! by the core's rollout selection ([`dembpo_core::rollout::run`]), which alone decides which
//! direction steps, which prediction is kept and when a path ends.
//!
//! One call to [`GemmRolloutModel::step_batch`] handles every open path of one direction: the
//! policy (forward) or reverse policy (backward) picks the actions of all rows at once, each row
//! gets a random elite, rows are grouped by member into one ensemble forward pass, and the
//! member's Gaussian is sampled. When the mode needs the one-step error, every member predicts
//! every row and the error is the mean pairwise W2 between the elites' Gaussians (the core's
//! formula), in standardised target units.

use dembpo_core::Direction;
use dembpo_core::gaussian::std_from_logvar;
use dembpo_core::random::{fill_standard_normal, uniform_index};
use dembpo_core::rollout::{
    BatchModel, RolloutBuffers, RolloutMode, RolloutStats, StepOut, Transition, Verdict,
};
use dembpo_core::w2::{W2Error, mean_pairwise_w2_diag};
use rand::RngCore;
use thiserror::Error;

use super::dynamics::DynamicsModel;
use crate::env::Termination;
use crate::nn::NnError;
use crate::nn::ensemble::EnsemblePredictWorkspace;

/// Rows per ensemble forward pass: bounds the activations' memory (7 members × 16 384 rows ×
/// 200 floats ≈ 92 MB per layer) whatever the number of start states.
const CHUNK_ROWS: usize = 16_384;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RolloutModelError {
    #[error("the {0:?} rollout needs a {1}, and none was given")]
    Missing(Direction, &'static str),
    #[error("policy: {0}")]
    Policy(#[source] NnError),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error("W2 disagreement: {0}")]
    W2(#[from] W2Error),
    /// A model predicted NaN or infinity: the run must stop rather than fill the pool with it.
    #[error("the {direction:?} dynamics model predicted a non-finite {what} (element {index})")]
    NonFinite {
        direction: Direction,
        what: &'static str,
        index: usize,
    },
}

/// Chooses actions for a batch of states (normalised actions in [−1, 1]).
pub trait BatchPolicy {
    /// `states` is `n × S`; writes `n × A` sampled actions.
    fn sample_actions_into(
        &mut self,
        states: &[f32],
        rng: &mut dyn RngCore,
        actions: &mut [f32],
    ) -> Result<(), NnError>;
}

/// Reusable buffers of [`GemmRolloutModel`], grown on demand and kept across rounds.
#[derive(Default)]
pub struct RolloutScratch {
    inputs: Vec<f32>,
    grouped: Vec<f32>,
    mean: Vec<f32>,
    logvar: Vec<f32>,
    members: Vec<u32>,
    slot: Vec<u32>,
    noise: Vec<f32>,
    elite_means: Vec<f32>,
    elite_stds: Vec<f32>,
    counts: Vec<u32>,
    /// The ensemble's inference buffers and the rows per member they were sized for.
    predict: Option<(usize, EnsemblePredictWorkspace<f32>)>,
    /// Predicted values outside the model's sane range, clipped to it, since the last
    /// [`Self::take_clipped`].
    clipped: u64,
}

impl RolloutScratch {
    /// Predicted values clipped since the last call, and resets the count.
    pub fn take_clipped(&mut self) -> u64 {
        std::mem::take(&mut self.clipped)
    }
}

fn grow(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if v.len() < n {
        v.resize(n, 0.0);
    }
    &mut v[..n]
}

/// The shell's batched model: forward (and optionally backward) dynamics with their policies.
pub struct GemmRolloutModel<'a> {
    pub forward: &'a DynamicsModel,
    pub backward: Option<&'a DynamicsModel>,
    pub policy: &'a mut dyn BatchPolicy,
    pub reverse_policy: Option<&'a mut dyn BatchPolicy>,
    pub scratch: &'a mut RolloutScratch,
}

impl BatchModel for GemmRolloutModel<'_> {
    type Error = RolloutModelError;

    fn state_dim(&self) -> usize {
        self.forward.obs_dim()
    }

    fn action_dim(&self) -> usize {
        self.forward.act_dim()
    }

    fn step_batch(
        &mut self,
        dir: Direction,
        states: &[f32],
        with_error: bool,
        rng: &mut dyn RngCore,
        out: StepOut<'_>,
    ) -> Result<(), Self::Error> {
        let (model, policy) = match dir {
            Direction::Forward => (self.forward, &mut *self.policy),
            Direction::Backward => (
                self.backward
                    .ok_or(RolloutModelError::Missing(dir, "backward model"))?,
                self.reverse_policy
                    .as_deref_mut()
                    .ok_or(RolloutModelError::Missing(dir, "reverse policy"))?,
            ),
        };
        let (s, a) = (model.obs_dim(), model.act_dim());
        let n = states.len() / s;
        policy
            .sample_actions_into(states, rng, out.actions)
            .map_err(RolloutModelError::Policy)?;
        for start in (0..n).step_by(CHUNK_ROWS) {
            let rows = CHUNK_ROWS.min(n - start);
            let chunk = StepOut {
                actions: &mut out.actions[start * a..(start + rows) * a],
                states: &mut out.states[start * s..(start + rows) * s],
                rewards: &mut out.rewards[start..start + rows],
                errors: &mut out.errors[start..start + rows],
            };
            step_chunk(
                model,
                &states[start * s..(start + rows) * s],
                with_error,
                rng,
                self.scratch,
                chunk,
            )?;
        }
        Ok(())
    }
}

/// One chunk of rows: standardise inputs, predict with a random elite per row (every member when
/// the error is needed), sample, de-standardise.
fn step_chunk(
    model: &DynamicsModel,
    states: &[f32],
    with_error: bool,
    rng: &mut dyn RngCore,
    sc: &mut RolloutScratch,
    out: StepOut<'_>,
) -> Result<(), RolloutModelError> {
    let (s, a, d_in, d) = (
        model.obs_dim(),
        model.act_dim(),
        model.inputs(),
        model.targets(),
    );
    let e = model.config().members;
    let n = states.len() / s;
    let elites = model.elites();

    // Standardised inputs (s, a) per row.
    let (mu, sd) = (model.input_norm().mean(), model.input_norm().std());
    let inputs = grow(&mut sc.inputs, n * d_in);
    for i in 0..n {
        let row = &mut inputs[i * d_in..(i + 1) * d_in];
        row[..s].copy_from_slice(&states[i * s..(i + 1) * s]);
        row[s..].copy_from_slice(&out.actions[i * a..(i + 1) * a]);
        for ((x, m), v) in row.iter_mut().zip(mu).zip(sd) {
            *x = (*x - m) / v;
        }
    }

    // A random elite per row.
    sc.members.clear();
    sc.members
        .extend((0..n).map(|_| elites[uniform_index(rng, elites.len())] as u32));

    // Predict: every member on every row (for the error), or each row on its own member only.
    let (rows_per_member, grouped) = if with_error {
        let x = grow(&mut sc.grouped, e * n * d_in);
        for m in 0..e {
            x[m * n * d_in..(m + 1) * n * d_in].copy_from_slice(&inputs[..n * d_in]);
        }
        (n, false)
    } else {
        sc.counts.clear();
        sc.counts.resize(e, 0);
        sc.slot.clear();
        for &m in &sc.members {
            sc.slot.push(sc.counts[m as usize]);
            sc.counts[m as usize] += 1;
        }
        let b = sc.counts.iter().copied().max().unwrap_or(0) as usize;
        let x = grow(&mut sc.grouped, e * b * d_in);
        x.fill(0.0);
        for i in 0..n {
            let (m, k) = (sc.members[i] as usize, sc.slot[i] as usize);
            x[(m * b + k) * d_in..(m * b + k + 1) * d_in]
                .copy_from_slice(&inputs[i * d_in..(i + 1) * d_in]);
        }
        (b, true)
    };
    let total = e * rows_per_member * d;
    // Inference buffers are sized once for the largest block seen and reused across model steps
    // and rounds (they grow only when a round needs more rows per member).
    if sc
        .predict
        .as_ref()
        .is_none_or(|(cap, _)| *cap < rows_per_member)
    {
        sc.predict = Some((
            rows_per_member,
            model.ensemble().predict_workspace(rows_per_member),
        ));
    }
    let (_, ws) = sc.predict.as_mut().expect("set just above");
    let (mean, logvar) = (grow(&mut sc.mean, total), grow(&mut sc.logvar, total));
    model.ensemble().predict_with_workspace(
        &sc.grouped[..e * rows_per_member * d_in],
        ws,
        mean,
        logvar,
    )?;

    // Sample the chosen member's Gaussian, de-standardise, and add the delta to the known state.
    // NOTE: a prediction that is not finite stops the run (a broken model must not fill the
    // pool); one outside the model's sane range is clipped to it and counted (model.csv
    // `rollout/clipped`).
    let noise = grow(&mut sc.noise, n * d);
    fill_standard_normal(rng, noise);
    let (t_mu, t_sd) = (model.target_norm().mean(), model.target_norm().std());
    let (low, high) = model.sane_range();
    for i in 0..n {
        let m = sc.members[i] as usize;
        let r = if grouped { sc.slot[i] as usize } else { i };
        let base = (m * rows_per_member + r) * d;
        for k in 0..d {
            let z = mean[base + k] + std_from_logvar(logvar[base + k]) * noise[i * d + k];
            let delta = z * t_sd[k] + t_mu[k];
            let known = if k < s { states[i * s + k] } else { 0.0 };
            let mut v = known + delta;
            if !v.is_finite() {
                return Err(RolloutModelError::NonFinite {
                    direction: model.config().direction,
                    what: if k < s { "state" } else { "reward" },
                    index: k,
                });
            }
            if v < low[k] || v > high[k] {
                sc.clipped += 1;
                v = v.clamp(low[k], high[k]);
            }
            if k < s {
                out.states[i * s + k] = v;
            } else {
                out.rewards[i] = v;
            }
        }
    }

    // One-step error: mean pairwise W2 between the elites' Gaussians of each row, over the
    // state outputs only.
    // NOTE: the reward is left out. It is not fed back, so its error does not compound, and
    // the growth each direction is scored with is measured on states (`growth.rs`;
    // docs/rollout.md §1, step 2).
    if with_error {
        let (em, es) = (
            grow(&mut sc.elite_means, elites.len() * s),
            grow(&mut sc.elite_stds, elites.len() * s),
        );
        for i in 0..n {
            for (j, &m) in elites.iter().enumerate() {
                let base = (m * n + i) * d;
                em[j * s..(j + 1) * s].copy_from_slice(&mean[base..base + s]);
                for k in 0..s {
                    es[j * s + k] = std_from_logvar(logvar[base + k]);
                }
            }
            out.errors[i] = mean_pairwise_w2_diag(em, es, s)?;
        }
    }
    Ok(())
}

/// The validity rule of an environment for the core's driver: a forward step ends its path when
/// the predicted successor is terminal; a backward step is dropped when the generated predecessor
/// is not a valid state.
pub fn env_validity(
    termination: Termination,
) -> impl FnMut(Direction, &[f32], &[f32], &[f32]) -> Verdict {
    move |dir, known, action, predicted| match dir {
        Direction::Forward if termination.is_terminal(known, action, predicted) => {
            Verdict::Terminal
        }
        Direction::Backward if !termination.is_valid_predecessor(predicted) => Verdict::Invalid,
        _ => Verdict::Continue,
    }
}

/// Storage for one rollout round over `n` start states, reused between rounds.
#[derive(Default)]
pub struct RoundBuffers {
    paths: Vec<dembpo_core::rollout::PathState>,
    floats: Vec<f32>,
    index: Vec<u32>,
}

impl RoundBuffers {
    /// The paths of the last round, with their kept lengths and accumulated errors.
    pub fn paths(&self) -> &[dembpo_core::rollout::PathState] {
        &self.paths
    }
}

/// Runs one rollout round: `mode` from the given start states (`n × S` each; pass the same rows
/// twice for the adaptive modes), kept transitions to `sink`.
#[allow(clippy::too_many_arguments)]
pub fn rollout_round(
    mode: RolloutMode,
    model: &mut GemmRolloutModel<'_>,
    termination: Termination,
    start_forward: &[f32],
    start_backward: &[f32],
    rng: &mut dyn RngCore,
    buffers: &mut RoundBuffers,
    sink: &mut dyn FnMut(&Transition<'_>),
) -> Result<RolloutStats, dembpo_core::rollout::RolloutError<RolloutModelError>> {
    let (s, a) = (model.state_dim(), model.action_dim());
    let n = start_forward.len().max(start_backward.len()) / s.max(1);
    buffers.paths.clear();
    buffers
        .paths
        .extend((0..n).map(|_| dembpo_core::rollout::PathState::new(mode, rng)));
    buffers.floats.resize(RolloutBuffers::f32_len(n, s, a), 0.0);
    buffers.index.resize(RolloutBuffers::index_len(n), 0);
    let mut rb = RolloutBuffers::new(
        s,
        a,
        &mut buffers.paths,
        &mut buffers.floats,
        &mut buffers.index,
    )?;
    let mut validity = env_validity(termination);
    let mut sink = |t: &Transition<'_>| sink(t);
    dembpo_core::rollout::run(
        mode,
        model,
        &mut validity,
        &mut sink,
        rng,
        start_forward,
        start_backward,
        &mut rb,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{DynamicsConfig, Transitions};
    use crate::nn::Gemm;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;
    use std::sync::Arc;

    /// Uniform actions in [−1, 1].
    struct Uniform(usize);
    impl BatchPolicy for Uniform {
        fn sample_actions_into(
            &mut self,
            _: &[f32],
            rng: &mut dyn RngCore,
            actions: &mut [f32],
        ) -> Result<(), NnError> {
            for a in actions.iter_mut() {
                *a = (dembpo_core::random::uniform01(rng) * 2.0 - 1.0) as f32;
            }
            let _ = self.0;
            Ok(())
        }
    }

    fn gemm() -> Arc<dyn Gemm<f32>> {
        crate::nn::backend::default_f32(crate::nn::backend::DEFAULT_THREADS).unwrap()
    }

    fn small(dir: Direction) -> DynamicsConfig {
        DynamicsConfig {
            hidden: vec![64, 64],
            members: 4,
            elites: 3,
            ..DynamicsConfig::mbpo(dir)
        }
    }

    /// Pendulum-shaped states (4 dims): the angle obs[1] grows by 0.05 + 0.02·a per step, other
    /// coordinates decay; reward 1. Noise σ = 0.002.
    fn drifting(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let (mut o, mut a, mut r, mut x) = (vec![], vec![], vec![], vec![]);
        for _ in 0..n {
            let s: [f32; 4] = [
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
            ];
            let u: f32 = rng.random_range(-1.0..1.0);
            let mut noise =
                || 0.002 * (rng.random_range(-1.0f32..1.0) + rng.random_range(-1.0f32..1.0));
            let next = [
                0.9 * s[0] + noise(),
                s[1] + 0.05 + 0.02 * u + noise(),
                0.9 * s[2] + noise(),
                0.9 * s[3] + noise(),
            ];
            o.extend(s);
            a.push(u);
            r.push(1.0);
            x.extend(next);
        }
        (o, a, r, x)
    }

    /// A forward model trained on 3000 transitions of [`drifting`] made with `seed`.
    fn drifting_model(seed: u64) -> DynamicsModel {
        let (o, a, r, x) = drifting(3000, seed);
        let data = Transitions {
            obs: &o,
            actions: &a,
            rewards: &r,
            next_obs: &x,
            obs_dim: 4,
            act_dim: 1,
        };
        let mut fwd = DynamicsModel::new(small(Direction::Forward), 4, 1, gemm(), 3).unwrap();
        fwd.train(&data).unwrap();
        fwd
    }

    #[test]
    fn predictions_out_of_range_are_clipped_and_non_finite_ones_stop_the_round() {
        let mut fwd = drifting_model(2);
        let (low, high) = (fwd.sane_range().0.to_vec(), fwd.sane_range().1.to_vec());
        // start states far outside anything the model saw: their successors leave the range
        let starts: Vec<f32> = (0..64).flat_map(|_| [1e4f32, -1e4, 0.0, 0.0]).collect();
        let round = |model: &DynamicsModel, scratch: &mut RolloutScratch, seen: &mut Vec<f32>| {
            let mut policy = Uniform(1);
            let mut m = GemmRolloutModel {
                forward: model,
                backward: None,
                policy: &mut policy,
                reverse_policy: None,
                scratch,
            };
            let mut sink = |t: &Transition<'_>| {
                seen.extend_from_slice(t.next_state);
                seen.push(t.reward);
            };
            rollout_round(
                RolloutMode::Forward { horizon: 1 },
                &mut m,
                Termination::Never,
                &starts,
                &[],
                &mut Xoshiro256PlusPlus::seed_from_u64(1),
                &mut RoundBuffers::default(),
                &mut sink,
            )
        };
        let mut scratch = RolloutScratch::default();
        let mut seen = Vec::new();
        round(&fwd, &mut scratch, &mut seen).unwrap();
        assert!(
            scratch.take_clipped() >= 128,
            "both far-out dimensions of 64 rows"
        );
        assert_eq!(scratch.take_clipped(), 0, "the count resets");
        for row in seen.chunks_exact(5) {
            for (k, v) in row.iter().enumerate() {
                assert!(
                    low[k] <= *v && *v <= high[k],
                    "{v} outside [{}, {}]",
                    low[k],
                    high[k]
                );
            }
        }
        // a model whose weights went NaN: the round fails and names it
        fwd.ensemble_mut().params_mut().values_mut().fill(f32::NAN);
        let err = round(&fwd, &mut scratch, &mut Vec::new()).unwrap_err();
        assert!(
            matches!(
                err,
                dembpo_core::rollout::RolloutError::Model(RolloutModelError::NonFinite {
                    direction: Direction::Forward,
                    ..
                })
            ),
            "{err:?}"
        );
    }

    #[test]
    fn terminal_imagined_states_end_their_rollouts() {
        let fwd = drifting_model(1);
        let mut policy = Uniform(1);
        let mut scratch = RolloutScratch::default();
        let mut model = GemmRolloutModel {
            forward: &fwd,
            backward: None,
            policy: &mut policy,
            reverse_policy: None,
            scratch: &mut scratch,
        };
        // 200 start states at angle 0: the pendulum rule (|angle| > 0.2 is terminal) must fire
        // around step 4 (0.05 per step), well before the horizon of 12.
        let starts: Vec<f32> = (0..200)
            .flat_map(|i| [0.01 * (i % 7) as f32, 0.0, 0.0, 0.0])
            .collect();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let mut per_path: Vec<Vec<(u32, bool, f32)>> = vec![Vec::new(); 200];
        let mut sink =
            |t: &Transition<'_>| per_path[t.path].push((t.step, t.done, t.next_state[1]));
        let stats = rollout_round(
            RolloutMode::Forward { horizon: 12 },
            &mut model,
            Termination::InvertedPendulum,
            &starts,
            &[],
            &mut rng,
            &mut RoundBuffers::default(),
            &mut sink,
        )
        .unwrap();
        assert_eq!(
            stats.terminal, 200,
            "every path ends on a terminal state: {stats:?}"
        );
        for (p, steps) in per_path.iter().enumerate() {
            let last = steps.last().unwrap();
            assert!(last.1, "path {p} ends with done");
            assert!(
                last.2.abs() > 0.2,
                "path {p}: the terminal state is past the bound"
            );
            assert!(
                steps[..steps.len() - 1]
                    .iter()
                    .all(|s| !s.1 && s.2.abs() <= 0.2),
                "path {p}: nothing after termination"
            );
            assert!(
                (3..=6).contains(&steps.len()),
                "path {p}: {} steps",
                steps.len()
            );
            assert!(steps.iter().enumerate().all(|(i, s)| s.0 as usize == i));
        }
    }

    /// s' = A s + B a + N(0, 0.05²), 3 states, 1 action.
    fn linear(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let (mut o, mut a, mut r, mut x) = (vec![], vec![], vec![], vec![]);
        for _ in 0..n {
            let s: [f32; 3] = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let u: f32 = rng.random_range(-1.0..1.0);
            let next = step_linear(&s, u);
            let mut noise = [0.0f32; 3];
            fill_standard_normal(&mut rng, &mut noise);
            o.extend(s);
            a.push(u);
            r.push(s[0]);
            x.extend(next.iter().zip(noise).map(|(v, z)| v + 0.05 * z));
        }
        (o, a, r, x)
    }

    fn step_linear(s: &[f32], u: f32) -> [f32; 3] {
        [
            0.8 * s[0] + 0.1 * s[1] + 0.3 * u,
            -0.1 * s[0] + 0.9 * s[1],
            0.2 * s[1] + 0.7 * s[2] - 0.2 * u,
        ]
    }

    /// Forward and backward models trained on `n` transitions of [`linear`].
    fn trained_models(n: usize, seed: u64) -> (DynamicsModel, DynamicsModel) {
        let (o, a, r, x) = linear(n, seed);
        let data = Transitions {
            obs: &o,
            actions: &a,
            rewards: &r,
            next_obs: &x,
            obs_dim: 3,
            act_dim: 1,
        };
        let mut fwd = DynamicsModel::new(small(Direction::Forward), 3, 1, gemm(), 1).unwrap();
        let mut bwd = DynamicsModel::new(small(Direction::Backward), 3, 1, gemm(), 2).unwrap();
        fwd.train(&data).unwrap();
        bwd.train(&data).unwrap();
        (fwd, bwd)
    }

    /// Both models with uniform policies, for bidirectional rollouts.
    struct Bidirectional {
        fwd: DynamicsModel,
        bwd: DynamicsModel,
        policy: Uniform,
        reverse: Uniform,
        scratch: RolloutScratch,
    }

    impl Bidirectional {
        fn new((fwd, bwd): (DynamicsModel, DynamicsModel)) -> Self {
            Self {
                fwd,
                bwd,
                policy: Uniform(1),
                reverse: Uniform(2),
                scratch: RolloutScratch::default(),
            }
        }
        fn model(&mut self) -> GemmRolloutModel<'_> {
            GemmRolloutModel {
                forward: &self.fwd,
                backward: Some(&self.bwd),
                policy: &mut self.policy,
                reverse_policy: Some(&mut self.reverse),
                scratch: &mut self.scratch,
            }
        }
    }

    #[test]
    fn backward_rollouts_produce_true_predecessors_within_the_noise() {
        let mut parts = Bidirectional::new(trained_models(4000, 2));
        let mut model = parts.model();
        let n = 500;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
        let starts: Vec<f32> = (0..n * 3).map(|_| rng.random_range(-0.5f32..0.5)).collect();
        let mut errors = Vec::new();
        let mut dirs = [0usize; 2];
        let mut sink = |t: &Transition<'_>| {
            dirs[t.direction as usize] += 1;
            if t.direction == Direction::Backward {
                // The generated predecessor t.state, pushed through the true dynamics with the
                // reverse policy's action, must land on t.next_state (the known state) up to the
                // noise the model learned.
                let truth = step_linear(t.state, t.action[0]);
                for (v, w) in truth.iter().zip(t.next_state) {
                    errors.push(f64::from(v - w));
                }
            }
        };
        let stats = rollout_round(
            RolloutMode::Bidirectional {
                forward: 1,
                backward: 1,
            },
            &mut model,
            Termination::Never,
            &starts,
            &starts,
            &mut rng,
            &mut RoundBuffers::default(),
            &mut sink,
        )
        .unwrap();
        assert_eq!(dirs, [n, n], "{stats:?}");
        let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        // A sampled predecessor differs from the true one by the (propagated) noise: with
        // σ = 0.05 per coordinate the residual stays on that scale, far below the states' spread.
        eprintln!("backward predecessor rmse {rmse}");
        assert!(rmse < 0.08, "rmse {rmse}");
        assert!(rmse > 0.01, "rmse {rmse}: the sample should carry noise");
    }

    #[test]
    fn adaptive_error_uses_the_ensemble_disagreement() {
        let mut parts = Bidirectional::new(trained_models(2000, 4));
        let mut model = parts.model();
        let starts: Vec<f32> = (0..300 * 3)
            .map(|i| ((i * 37 % 100) as f32 / 100.0) - 0.5)
            .collect();
        let mut run = |epsilon: f32| {
            let mut kept = 0u64;
            let mut sink = |_: &Transition<'_>| kept += 1;
            let stats = rollout_round(
                RolloutMode::AdaptiveError {
                    horizon: 6,
                    epsilon,
                },
                &mut model,
                Termination::Never,
                &starts,
                &starts,
                &mut Xoshiro256PlusPlus::seed_from_u64(1),
                &mut RoundBuffers::default(),
                &mut sink,
            )
            .unwrap();
            (kept, stats)
        };
        let (all, stats) = run(f32::INFINITY);
        assert_eq!(all, 300 * 6, "no ε: every path keeps H steps ({stats:?})");
        let (none, _) = run(0.0);
        assert_eq!(
            none, 0,
            "ε = 0: every positive one-step disagreement closes the path"
        );
    }
}
