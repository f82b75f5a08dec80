//! Schedules: the bias–shift weight λ(t) of stage 2 (docs/design.md §1.3) and the rollout-horizon
//! schedule `[e0, e1, h0, h1]` (docs/design.md §1.1, MBPO's `rollout_schedule`), and BMPO's β
//! schedule `[e0, e1, β0, β1]` of its value-weighted start states.

use core::fmt;

/// λmax of the `decay` schedule (docs/design.md §1.3).
pub const LAMBDA_MAX: f64 = 0.8;
/// λmin of the `decay` schedule (docs/design.md §1.3).
pub const LAMBDA_MIN: f64 = 0.2;
/// Decay rate k per model-training round (docs/design.md §1.3).
pub const LAMBDA_K: f64 = 0.005;
/// The constant of the "equal weights" variant (docs/design.md §1.3, §1.6 `usbpo`).
pub const LAMBDA_EQUAL: f64 = 0.5;

/// A rejected schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScheduleError {
    /// `e1 < e0`.
    EpochsOutOfOrder,
    /// A horizon is 0.
    ZeroHorizon,
    /// A λ parameter is outside [0, 1] (or k < 0, or NaN).
    LambdaOutOfRange,
    /// The epoch length is 0.
    ZeroEpochLength,
    /// A β of BMPO's schedule is negative or not finite.
    BadBeta,
}

impl fmt::Display for ScheduleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::EpochsOutOfOrder => "horizon schedule needs e0 <= e1",
            Self::ZeroHorizon => "horizon must be at least 1",
            Self::LambdaOutOfRange => "lambda parameters must lie in [0, 1] and k >= 0",
            Self::ZeroEpochLength => "epoch length must be at least 1",
            Self::BadBeta => "beta must be a finite number >= 0",
        })
    }
}

impl core::error::Error for ScheduleError {}

/// The weight of the bias term in `L = λ·bias + (1 − λ)·shift` as a function of the
/// model-training round index `t = 0, 1, 2, …`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LambdaSchedule {
    /// `λ(t) = max·e^{−kt} + min·(1 − e^{−kt})` (the default: 0.8 → 0.2).
    Decay {
        /// λ at t = 0.
        max: f64,
        /// λ as t → ∞.
        min: f64,
        /// Rate per round.
        k: f64,
    },
    /// `λ(t) = c`.
    Constant(f64),
    /// The decay with the ends swapped: `λ(t) = min·e^{−kt} + max·(1 − e^{−kt})` (0.2 → 0.8).
    Inverted {
        /// λ as t → ∞.
        max: f64,
        /// λ at t = 0.
        min: f64,
        /// Rate per round.
        k: f64,
    },
    /// No stage 2 (plain MBPO).
    None,
}

impl LambdaSchedule {
    /// The default `decay` schedule with the docs/design.md §1.3 constants.
    pub const DECAY: Self = Self::Decay {
        max: LAMBDA_MAX,
        min: LAMBDA_MIN,
        k: LAMBDA_K,
    };
    /// The `inverted` schedule with the docs/design.md §1.3 constants.
    pub const INVERTED: Self = Self::Inverted {
        max: LAMBDA_MAX,
        min: LAMBDA_MIN,
        k: LAMBDA_K,
    };
    /// `constant(0.5)`, the "equal weights" variant.
    pub const EQUAL: Self = Self::Constant(LAMBDA_EQUAL);

    /// Checks the parameters (λ values in [0, 1], k ≥ 0, no NaN).
    pub fn validate(self) -> Result<Self, ScheduleError> {
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        let ok = match self {
            Self::Decay { max, min, k } | Self::Inverted { max, min, k } => {
                unit(max) && unit(min) && k >= 0.0
            }
            Self::Constant(c) => unit(c),
            Self::None => true,
        };
        if ok {
            Ok(self)
        } else {
            Err(ScheduleError::LambdaOutOfRange)
        }
    }

    /// λ(t) for model-training round `t`, or `None` for the `none` schedule.
    pub fn lambda(self, t: u32) -> Option<f64> {
        let decay = |k: f64| libm::exp(-k * f64::from(t));
        match self {
            Self::Decay { max, min, k } => {
                let d = decay(k);
                Some(max * d + min * (1.0 - d))
            }
            Self::Inverted { max, min, k } => {
                let d = decay(k);
                Some(min * d + max * (1.0 - d))
            }
            Self::Constant(c) => Some(c),
            Self::None => None,
        }
    }

    /// Whether stage 2 runs in round `t`: never for `none`, and only from the second round on
    /// (`t ≥ 1`; the first round has no M1 worth keeping, docs/design.md §1.3).
    pub fn runs_stage2(self, t: u32) -> bool {
        !matches!(self, Self::None) && t >= 1
    }
}

/// `[e0, e1, h0, h1]`: horizon h0 up to and including epoch e0, h1 from epoch e1 on, linear in
/// between, truncated to an integer — MBPO's `set_rollout_length`:
/// `y = h0` if `epoch ≤ e0`, else `h0 + min((epoch − e0)/(e1 − e0), 1)·(h1 − h0)`; `int(y)`.
/// The epoch index is `env_steps / epoch_length` (integer division, so epoch 0 covers the first
/// `epoch_length` steps; epoch length 1000 unless the preset says otherwise, docs/design.md §1.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HorizonSchedule {
    e0: u32,
    e1: u32,
    h0: u32,
    h1: u32,
}

impl HorizonSchedule {
    /// Hopper (MBPO config): `[20, 150, 1, 15]`.
    pub const HOPPER: Self = Self {
        e0: 20,
        e1: 150,
        h0: 1,
        h1: 15,
    };
    /// Walker2d: `[20, 150, 1, 1]`.
    pub const WALKER2D: Self = Self {
        e0: 20,
        e1: 150,
        h0: 1,
        h1: 1,
    };
    /// HalfCheetah: `[20, 150, 1, 1]`.
    pub const HALF_CHEETAH: Self = Self {
        e0: 20,
        e1: 150,
        h0: 1,
        h1: 1,
    };
    /// Ant: `[20, 100, 1, 25]`.
    pub const ANT: Self = Self {
        e0: 20,
        e1: 100,
        h0: 1,
        h1: 25,
    };
    /// Humanoid: `[20, 300, 1, 25]` (MBPO's humanoid config since 2020-04; `[20, 300, 1, 20]`
    /// before).
    pub const HUMANOID: Self = Self {
        e0: 20,
        e1: 300,
        h0: 1,
        h1: 25,
    };
    /// InvertedPendulum: `[1, 15, 1, 1]`.
    pub const INVERTED_PENDULUM: Self = Self {
        e0: 1,
        e1: 15,
        h0: 1,
        h1: 1,
    };

    /// `[e0, e1, h0, h1]`; needs `e0 ≤ e1` and horizons ≥ 1.
    pub fn new(e0: u32, e1: u32, h0: u32, h1: u32) -> Result<Self, ScheduleError> {
        if e1 < e0 {
            return Err(ScheduleError::EpochsOutOfOrder);
        }
        if h0 == 0 || h1 == 0 {
            return Err(ScheduleError::ZeroHorizon);
        }
        Ok(Self { e0, e1, h0, h1 })
    }

    /// `[e0, e1, h0, h1]`.
    pub fn as_array(self) -> [u32; 4] {
        [self.e0, self.e1, self.h0, self.h1]
    }

    /// The horizon at epoch `epoch`.
    pub fn horizon(self, epoch: u32) -> u32 {
        if epoch <= self.e0 {
            return self.h0;
        }
        let y = in_epoch(
            self.e0,
            self.e1,
            f64::from(self.h0),
            f64::from(self.h1),
            epoch,
        );
        // y ≥ min(h0, h1) ≥ 1 > 0, so truncation is the floor; `as` saturates.
        y as u32
    }

    /// The horizon after `env_steps` environment steps with epochs of `epoch_length` steps.
    pub fn horizon_at_step(self, env_steps: u64, epoch_length: u64) -> Result<u32, ScheduleError> {
        if epoch_length == 0 {
            return Err(ScheduleError::ZeroEpochLength);
        }
        let epoch = u32::try_from(env_steps / epoch_length).unwrap_or(u32::MAX);
        Ok(self.horizon(epoch))
    }

    /// The largest horizon the schedule ever returns (for sizing pools and buffers).
    pub fn max_horizon(self) -> u32 {
        self.h0.max(self.h1)
    }
}

/// BMPO's β for its value-weighted start states (`_set_beta` in `bmpo.py`): `[e0, e1, β0, β1]`,
/// β0 up to epoch e0, then linear to β1 at e1, β1 after — the horizon rule in floating point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BetaSchedule {
    e0: u32,
    e1: u32,
    b0: f64,
    b1: f64,
}

impl BetaSchedule {
    /// BMPO's Hopper config (`config/hopper.py`): `[20, 30, 0.004, 0.003]`.
    pub const HOPPER: Self = Self {
        e0: 20,
        e1: 30,
        b0: 0.004,
        b1: 0.003,
    };

    /// `[e0, e1, β0, β1]`; needs `e0 ≤ e1` and finite β ≥ 0.
    pub fn new(e0: u32, e1: u32, b0: f64, b1: f64) -> Result<Self, ScheduleError> {
        if e1 < e0 {
            return Err(ScheduleError::EpochsOutOfOrder);
        }
        if !(b0.is_finite() && b1.is_finite() && b0 >= 0.0 && b1 >= 0.0) {
            return Err(ScheduleError::BadBeta);
        }
        Ok(Self { e0, e1, b0, b1 })
    }

    /// `[e0, e1, β0, β1]`.
    pub fn as_array(self) -> [f64; 4] {
        [f64::from(self.e0), f64::from(self.e1), self.b0, self.b1]
    }

    /// β at epoch `epoch`.
    pub fn beta(self, epoch: u32) -> f64 {
        if epoch <= self.e0 {
            return self.b0;
        }
        in_epoch(self.e0, self.e1, self.b0, self.b1, epoch)
    }
}

/// MBPO's and BMPO's schedule rule past epoch `e0 < epoch`: linear from `v0` at `e0` to `v1` at
/// `e1`, `v1` after (a step at `e0` when `e0 = e1`).
fn in_epoch(e0: u32, e1: u32, v0: f64, v1: f64, epoch: u32) -> f64 {
    let dx = if e1 == e0 {
        1.0
    } else {
        (f64::from(epoch - e0) / f64::from(e1 - e0)).min(1.0)
    };
    dx * (v1 - v0) + v0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beta_follows_bmpo_s_linear_schedule() {
        let b = BetaSchedule::HOPPER;
        assert_eq!(b.beta(0), 0.004);
        assert_eq!(b.beta(20), 0.004);
        assert!((b.beta(25) - 0.0035).abs() < 1e-15);
        assert_eq!(b.beta(30), 0.003);
        assert_eq!(b.beta(500), 0.003);
        assert_eq!(
            BetaSchedule::new(3, 2, 0.1, 0.1),
            Err(ScheduleError::EpochsOutOfOrder)
        );
        assert_eq!(
            BetaSchedule::new(0, 1, -0.1, 0.1),
            Err(ScheduleError::BadBeta)
        );
    }

    #[test]
    fn decay_ends_and_middle() {
        let s = LambdaSchedule::DECAY;
        assert!((s.lambda(0).unwrap() - 0.8).abs() < 1e-15);
        // t = 100: e^{-0.5} = 0.6065306597126334 -> 0.8·0.60653 + 0.2·0.39347 = 0.563918395827580
        assert!((s.lambda(100).unwrap() - 0.563_918_395_827_580).abs() < 1e-12);
        // t = 1000: e^{-5} = 0.006737946999085467 -> 0.2 + 0.6·0.0067379 = 0.204042768199451
        assert!((s.lambda(1000).unwrap() - 0.204_042_768_199_451).abs() < 1e-12);
        assert!((s.lambda(u32::MAX).unwrap() - 0.2).abs() < 1e-12);
    }

    #[test]
    fn inverted_constant_none() {
        let s = LambdaSchedule::INVERTED;
        assert!((s.lambda(0).unwrap() - 0.2).abs() < 1e-15);
        assert!(
            (s.lambda(100).unwrap()
                - (0.2 * 0.606_530_659_712_633_4 + 0.8 * 0.393_469_340_287_366_6))
                .abs()
                < 1e-12
        );
        assert_eq!(LambdaSchedule::EQUAL.lambda(7), Some(0.5));
        assert_eq!(LambdaSchedule::None.lambda(0), None);
        assert!(!LambdaSchedule::None.runs_stage2(5));
        assert!(!LambdaSchedule::DECAY.runs_stage2(0));
        assert!(LambdaSchedule::DECAY.runs_stage2(1));
        assert_eq!(
            LambdaSchedule::Constant(1.5).validate(),
            Err(ScheduleError::LambdaOutOfRange)
        );
        assert!(LambdaSchedule::DECAY.validate().is_ok());
    }

    #[test]
    fn hopper_horizon() {
        let h = HorizonSchedule::HOPPER;
        assert_eq!(h.horizon(0), 1);
        assert_eq!(h.horizon(20), 1);
        // epoch 21: 1 + 1/130·14 = 1.1077 -> 1
        assert_eq!(h.horizon(21), 1);
        // epoch 30: 1 + 10/130·14 = 2.0769 -> 2
        assert_eq!(h.horizon(30), 2);
        // epoch 85: 1 + 65/130·14 = 8 exactly
        assert_eq!(h.horizon(85), 8);
        // epoch 149: 1 + 129/130·14 = 14.892 -> 14
        assert_eq!(h.horizon(149), 14);
        assert_eq!(h.horizon(150), 15);
        assert_eq!(h.horizon(10_000), 15);
        // 30 999 env steps at 1000 per epoch = epoch 30.
        assert_eq!(h.horizon_at_step(30_999, 1000), Ok(2));
        assert_eq!(h.horizon_at_step(1, 0), Err(ScheduleError::ZeroEpochLength));
    }

    #[test]
    fn other_presets_and_validation() {
        // Ant [20, 100, 1, 25]: epoch 60 -> 1 + 40/80·24 = 13.
        assert_eq!(HorizonSchedule::ANT.horizon(60), 13);
        assert_eq!(HorizonSchedule::INVERTED_PENDULUM.horizon(100), 1);
        assert_eq!(
            HorizonSchedule::new(5, 4, 1, 1),
            Err(ScheduleError::EpochsOutOfOrder)
        );
        assert_eq!(
            HorizonSchedule::new(1, 4, 0, 1),
            Err(ScheduleError::ZeroHorizon)
        );
        let step = HorizonSchedule::new(3, 3, 2, 9).unwrap();
        assert_eq!((step.horizon(3), step.horizon(4)), (2, 9));
        // Decreasing schedule: [0, 10, 10, 1] at epoch 5 -> 10 − 4.5 = 5.5 -> 5.
        assert_eq!(HorizonSchedule::new(0, 10, 10, 1).unwrap().horizon(5), 5);
    }
}
