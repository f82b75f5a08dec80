//! InvertedDoublePendulum-v5 (Gymnasium 1.4.0 `inverted_double_pendulum_v5.py`, default
//! constructor arguments).
//!
//! Observation (9): cart position qpos[0], sin(qpos[1..3]), cos(qpos[1..3]), qvel clipped to ±10,
//! and `qfrc_constraint[0]` clipped to ±10. With (x, y) the world x and z of the `tip` site:
//! reward = 10 · (not terminated) − (0.01 x² + (y − 2)²) − (1e-3 v1² + 5e-3 v2²), v = qvel[1..3];
//! terminated when y ≤ 1. Reset noise: U(−0.1, 0.1) on qpos, 0.1 · N(0, 1) on qvel. Frame skip 5 on
//! `inverted_double_pendulum.xml` (timestep 0.01 → dt 0.05).

use super::mujoco_env::{Noise, Outcome, Task};
use super::sim::Sim;
use super::{RewardComponents, Termination};

const HEALTHY_REWARD: f64 = 10.0;
const RESET_NOISE_SCALE: f64 = 0.1;
const CLIP: f64 = 10.0;
/// Terminated when the tip's height y ≤ 1.
const MIN_TIP_HEIGHT: f64 = 1.0;
/// Pole lengths in inverted_double_pendulum.xml: the second pole's hinge sits 0.6 above the first,
/// the `tip` site 0.6 above the second hinge; the cart slides at height 0.
const POLE_LENGTH: f64 = 0.6;

pub struct InvertedDoublePendulum;

/// Not terminated, from an observation: the tip height is
/// y = 0.6 cos θ1 + 0.6 cos(θ1 + θ2) = 0.6 c1 + 0.6 (c1 c2 − s1 s2), with obs = [x, s1, s2, c1, c2, …].
pub(super) fn healthy_obs<F: Copy + Into<f64>>(obs: &[F]) -> bool {
    if obs.len() < 5 || !obs.iter().all(|&v| v.into().is_finite()) {
        return false;
    }
    let (s1, s2, c1, c2) = (obs[1].into(), obs[2].into(), obs[3].into(), obs[4].into());
    let y = POLE_LENGTH * c1 + POLE_LENGTH * (c1 * c2 - s1 * s2);
    y > MIN_TIP_HEIGHT
}

impl Task for InvertedDoublePendulum {
    const ID: &'static str = "InvertedDoublePendulum-v5";
    const XML: &'static str = "inverted_double_pendulum.xml";
    const FRAME_SKIP: usize = 5;

    fn obs_dim(&self, sim: &Sim) -> usize {
        1 + 2 * (sim.nq - 1) + sim.nv + 1
    }

    fn observe(&self, sim: &Sim, obs: &mut [f64]) {
        let (qpos, qvel) = (sim.data.qpos(), sim.data.qvel());
        let n = qpos.len() - 1;
        obs[0] = qpos[0];
        for (i, q) in qpos[1..].iter().enumerate() {
            obs[1 + i] = q.sin();
            obs[1 + n + i] = q.cos();
        }
        for (i, v) in qvel.iter().enumerate() {
            obs[1 + 2 * n + i] = v.clamp(-CLIP, CLIP);
        }
        obs[1 + 2 * n + qvel.len()] = sim.data.qfrc_constraint()[0].clamp(-CLIP, CLIP);
    }

    fn reset_state(&self, sim: &Sim, noise: &mut Noise, qpos: &mut [f64], qvel: &mut [f64]) {
        noise.add_uniform(&sim.init_qpos, RESET_NOISE_SCALE, qpos);
        noise.add_normal(&sim.init_qvel, RESET_NOISE_SCALE, qvel);
    }

    fn step(&mut self, sim: &mut Sim, action: &[f64]) -> Outcome {
        sim.do_simulation(action);
        let tip = sim.data.site_xpos()[0];
        let (x, y) = (tip[0], tip[2]);
        let terminated = y <= MIN_TIP_HEIGHT;
        let qvel = sim.data.qvel();
        let (v1, v2) = (qvel[1], qvel[2]);
        let dist_penalty = 0.01 * x * x + (y - 2.0).powi(2);
        let vel_penalty = 1e-3 * v1 * v1 + 5e-3 * v2 * v2;
        let alive = if terminated { 0.0 } else { HEALTHY_REWARD };
        Outcome {
            reward: alive - dist_penalty - vel_penalty,
            terminated,
            components: RewardComponents {
                healthy: alive,
                other: -dist_penalty - vel_penalty,
                ..Default::default()
            },
        }
    }

    fn termination(&self) -> Termination {
        Termination::InvertedDoublePendulum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs_at(t1: f64, t2: f64) -> [f64; 9] {
        [
            0.0,
            t1.sin(),
            t2.sin(),
            t1.cos(),
            t2.cos(),
            0.0,
            0.0,
            0.0,
            0.0,
        ]
    }

    #[test]
    fn healthy_obs_boundaries() {
        assert!(healthy_obs(&obs_at(0.0, 0.0))); // upright: y = 1.2
        // y = 0.6 cos t + 0.6 cos t = 1.2 cos t; y = 1 at cos t = 1/1.2.
        let t = (1.0f64 / 1.2).acos();
        assert!(healthy_obs(&obs_at(t - 1e-9, 0.0)));
        assert!(!healthy_obs(&obs_at(t + 1e-9, 0.0)));
        assert!(!healthy_obs(&obs_at(0.0, std::f64::consts::PI)));
        let mut o = obs_at(0.0, 0.0);
        o[6] = f64::NAN;
        assert!(!healthy_obs(&o));
    }
}
