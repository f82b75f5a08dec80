//! One model round: stage 1, stage 2, ε, rollouts into `D_model`, and its `model.csv` row.

use dembpo_core::Direction;
use std::time::Instant;

use dembpo_core::rollout::{
    RolloutError, RolloutMode, RolloutStats, Transition as ModelTransition,
};
use rand::{RngCore, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::ModelBasedLearner;
use super::errors::model_error;
use super::model_pool::{ModelPool, window_after_resize};
use super::policy::SacPolicy;
use super::report::{RolloutReport, RoundReport, SplitSummary, Timing};
use super::starts::model_pool_inputs;
use crate::model::growth::{RealRows, measure_growth};
use crate::model::rollout::{
    BatchPolicy, GemmRolloutModel, RolloutModelError, RoundBuffers, rollout_round,
};
use crate::model::stage2::{BiasEstimate, Stage2Config, stage2_update};
use crate::model::{DynamicsModel, Transitions};
use crate::rl::config::RolloutKind;
use crate::rl::error::{ModelError, TrainError};
use crate::rl::replay::{Pool, Transition};
use crate::rl::run_dir::Cell;

impl ModelBasedLearner {
    /// One model round at env step `step` (docs/design.md §1.1–1.5).
    pub(super) fn model_round(&mut self, step: u64, real: &Pool) -> Result<(), TrainError> {
        let t0 = Instant::now();
        let data = Transitions {
            obs: real.observations(),
            actions: real.actions(),
            rewards: real.rewards(),
            next_obs: real.next_observations(),
            obs_dim: self.spec.obs_dim,
            act_dim: self.spec.act_dim,
        };
        let t = self.round;
        let schedule = self.cfg.lambda.0;
        let stage2 = schedule.runs_stage2(t);
        // 1. M1: the ensembles as they were before this round's stage 1.
        let m1_forward = stage2.then(|| self.forward.clone());
        let m1_backward = if stage2 { self.backward.clone() } else { None };
        // 2. Stage 1 (maximum likelihood) for both directions.
        let fwd_report = self.forward.train(&data).map_err(model_error)?;
        let bwd_report = match self.backward.as_mut() {
            Some(b) => Some(b.train(&data).map_err(model_error)?),
            None => None,
        };
        // 3. Stage 2 from the second round on.
        let lambda = schedule.lambda(t);
        let stage2_cfg = Stage2Config {
            max_steps: self.cfg.stage2_steps,
            lr: self.cfg.stage2_lr,
            batch: self.cfg.stage2_batch,
            bias: self.cfg.bias,
            ..Stage2Config::default()
        };
        let shift_rows = 2 * stage2_cfg.holdout_rows + 10 * stage2_cfg.batch;
        // ⚠ USB-PO's objective trains on `batch` fresh D_model pairs per step
        // (`model_pool.random_batch`): all its steps' pairs, drawn here.
        let usbpo = self.cfg.bias == BiasEstimate::Usbpo;
        let stage2_inputs = |this: &mut Self, dir: Direction| {
            if usbpo {
                let n = stage2_cfg.max_steps * stage2_cfg.batch;
                let pool = this.model_pool.pool();
                Ok(model_pool_inputs(pool, dir, n, &mut this.model_rng))
            } else {
                this.shift_inputs(real, dir, shift_rows)
            }
        };
        let mut fwd_stage2 = None;
        let mut bwd_stage2 = None;
        if let (true, Some(lambda), Some(m1)) = (stage2, lambda, m1_forward.as_ref()) {
            let shift = stage2_inputs(self, Direction::Forward)?;
            // A child stream, so stage 2's draws never shift the other phases'.
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(self.model_rng.next_u64());
            fwd_stage2 = Some(
                stage2_update(
                    &mut self.forward,
                    m1,
                    lambda,
                    &data,
                    &shift,
                    &stage2_cfg,
                    &mut rng,
                )
                .map_err(ModelError::from)?,
            );
            if let Some(m1b) = m1_backward.as_ref() {
                let shift = stage2_inputs(self, Direction::Backward)?;
                let b = self
                    .backward
                    .as_mut()
                    .expect("backward M1 implies a backward model");
                bwd_stage2 = Some(
                    stage2_update(b, m1b, lambda, &data, &shift, &stage2_cfg, &mut rng)
                        .map_err(ModelError::from)?,
                );
            }
        }
        let t1 = Instant::now();
        self.timing.model += (t1 - t0).as_secs_f64();

        // 4. Rollouts into D_model.
        // ⚠ MBPO's epoch index starts after the random warm-up (`n_initial_exploration_steps`
        // are collected before epoch 0 in mbpo/algorithms/mbpo.py), so the horizon schedule
        // counts epochs from the end of `init_steps`, not from step 0.
        let epoch = step.saturating_sub(self.init_steps) / self.cfg.epoch_length;
        let h = self
            .horizon
            .horizon(u32::try_from(epoch).unwrap_or(u32::MAX));
        let epsilon = if self.cfg.rollout == RolloutKind::AdaptiveError {
            self.calibrate_epsilon(real, h)?
        } else {
            0.0
        };
        // Each model's open-loop error growth over H steps on segments anchored at its stage-1
        // holdout rows (deterministic: no random draws), which adaptive-split splits by.
        let rows = RealRows {
            data,
            terminated: real.terminated(),
        };
        let growth_of = |m: &DynamicsModel| measure_growth(m, &rows, m.holdout_rows(), h as usize);
        let fwd_growth = growth_of(&self.forward).map_err(model_error)?;
        let bwd_growth = match self.backward.as_ref() {
            Some(b) => Some(growth_of(b).map_err(model_error)?),
            None => None,
        };
        let growth = [fwd_growth.rate, bwd_growth.as_ref().map_or(1.0, |g| g.rate)];
        let epoch32 = u32::try_from(epoch).unwrap_or(u32::MAX);
        let hb = self.backward_horizon.horizon(epoch32);
        let mode = self.cfg.mode(h, hb, epsilon, growth);
        let n = self.cfg.rollout_batch;
        // NOTE: the pool is as large as this horizon needs (MBPO's reallocation), and both
        // window rules are applied after the rollouts, from what they stored: see below.
        let nominal = self.cfg.pool_window(h, hb)?;
        let held_before = self.model_pool.pool().window_len();
        // NOTE: BMPO draws one value-weighted start set and runs both directions from it.
        let mut starts = self.uniform_starts(real, n);
        if self.cfg.rollout == RolloutKind::Bidirectional {
            let beta = self.beta.beta(epoch32);
            starts = self.value_weighted_starts(&starts, beta)?;
        }
        let start_backward: &[f32] = match self.cfg.rollout {
            RolloutKind::Forward => &[],
            _ => &starts,
        };
        let mut counts = [0usize; 2];
        // The sink fills D_model while the rollouts borrow the rest of the learner: the pool is
        // moved out for the round and put back before anything can fail.
        let empty = ModelPool::new(self.model_pool.pool().dims(), 0);
        let mut model_pool = std::mem::replace(&mut self.model_pool, empty);
        let mut push_error = None;
        let mut sink = |tr: &ModelTransition<'_>| {
            counts[tr.direction as usize] += 1;
            if let Err(e) = model_pool.push(Transition {
                obs: tr.state,
                action: tr.action,
                reward: tr.reward,
                next_obs: tr.next_state,
                terminated: tr.done,
            }) {
                push_error.get_or_insert(e);
            }
        };
        let result = self.run_rollouts(mode, &starts, start_backward, None, &mut sink);
        self.model_pool = model_pool;
        let stats = result.map_err(|e| match e {
            RolloutError::Model(RolloutModelError::NonFinite {
                direction,
                what,
                index,
            }) => TrainError::non_finite(format!(
                "a rollout prediction of the {} dynamics model ({what} element {index})",
                format!("{direction:?}").to_lowercase()
            )),
            e => ModelError::from(e).into(),
        })?;
        if let Some(e) = push_error {
            return Err(e.into());
        }
        let stored = counts[0] + counts[1];
        let window = if self.cfg.rollout.is_adaptive() {
            // a varying number per start state: the transitions the last rounds actually kept
            self.model_pool.window_after_round(stored as u64, &self.cfg)
        } else {
            // ⚠ not simply `nominal`: a pool that grows with the horizon holds what it held plus
            // this round's, never what the smaller pool had already dropped
            window_after_resize(nominal, held_before, stored)
        };
        self.model_pool.set_window(window);
        // Interleaved per round in the pool; the FIFO bookkeeping only needs the counts.
        self.model_pool.record_round(counts[0], counts[1], window);
        let paths = self.round_buffers.paths();
        let (mean_length, mean_error) = RolloutReport::path_means(paths, mode.needs_error());
        let split = SplitSummary::of(paths);
        let rollouts = RolloutReport {
            starts: n,
            stored: counts,
            mean_length,
            mean_error,
            terminal: stats.terminal,
            clipped: self.scratch.take_clipped(),
        };
        let t2 = Instant::now();
        self.timing.rollout += (t2 - t1).as_secs_f64();

        // 5. model.csv
        let reverse_nll =
            (self.reverse_nll.1 > 0).then(|| self.reverse_nll.0 / self.reverse_nll.1 as f64);
        self.reverse_nll = (0.0, 0);
        let report = RoundReport {
            round: t,
            step,
            epoch,
            horizon: h,
            lambda: lambda.filter(|_| stage2),
            forward: fwd_report,
            backward: bwd_report,
            forward_stage2: fwd_stage2,
            backward_stage2: bwd_stage2,
            reverse_nll,
            epsilon: (self.cfg.rollout == RolloutKind::AdaptiveError).then_some(f64::from(epsilon)),
            rollouts,
            pool_size: self.model_pool.pool().window_len(),
            pool_backward_fraction: self.model_pool.backward_fraction(),
            split,
            forward_growth: fwd_growth,
            backward_growth: bwd_growth,
        };
        self.model_log.write_row(&report.cells())?;
        let since = self
            .timing
            .last_round
            .map_or(0.0, |l| l.elapsed().as_secs_f64());
        let other = (since - self.timing.model - self.timing.rollout - self.timing.policy).max(0.0);
        self.timing_log.write_row(&[
            Cell::Int(u64::from(t)),
            Cell::Int(step),
            Cell::Float(self.timing.model),
            Cell::Float(self.timing.rollout),
            Cell::Float(self.timing.policy),
            Cell::Float(other),
        ])?;
        self.timing = Timing {
            last_round: Some(Instant::now()),
            ..Timing::default()
        };
        self.round += 1;
        Ok(())
    }

    /// One rollout round through the core's rule with the SAC policy, the ensembles and the
    /// reverse policy. `own` gives the RNG and buffers to use; `None`: the rollout stream and the
    /// round buffers kept between rounds.
    pub(super) fn run_rollouts(
        &mut self,
        mode: RolloutMode,
        start_forward: &[f32],
        start_backward: &[f32],
        own: Option<(&mut Xoshiro256PlusPlus, &mut RoundBuffers)>,
        sink: &mut dyn FnMut(&ModelTransition<'_>),
    ) -> Result<RolloutStats, RolloutError<RolloutModelError>> {
        let (rng, buffers) = match own {
            Some((rng, buffers)) => (rng, buffers),
            None => (&mut self.rollout_rng, &mut self.round_buffers),
        };
        let mut policy = SacPolicy {
            sac: &self.sac,
            ws: &mut self.policy_ws,
        };
        let mut model = GemmRolloutModel {
            forward: &self.forward,
            backward: self.backward.as_ref(),
            policy: &mut policy,
            reverse_policy: self.reverse.as_mut().map(|r| r as &mut dyn BatchPolicy),
            scratch: &mut self.scratch,
        };
        rollout_round(
            mode,
            &mut model,
            self.termination,
            start_forward,
            start_backward,
            rng,
            buffers,
            sink,
        )
    }
}
