//! HalfCheetah-v5 (Gymnasium 1.4.0 `half_cheetah_v5.py`, default constructor arguments).
//!
//! Observation (17): qpos[1..] then qvel (no clipping). Reward: 1 · x velocity − 0.1 · ‖action‖².
//! Never terminates. Reset noise: U(−0.1, 0.1) on qpos, 0.1 · N(0, 1) on qvel. Frame skip 5 on
//! `half_cheetah.xml` (timestep 0.01 → dt 0.05).

use super::Termination;
use super::mujoco_env::{Noise, Outcome, Task, ctrl_cost, locomotion_outcome, observe_qpos_qvel};
use super::sim::Sim;

const FORWARD_REWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 0.1;
const RESET_NOISE_SCALE: f64 = 0.1;

pub struct HalfCheetah;

impl Task for HalfCheetah {
    const ID: &'static str = "HalfCheetah-v5";
    const XML: &'static str = "half_cheetah.xml";
    const FRAME_SKIP: usize = 5;

    fn obs_dim(&self, sim: &Sim) -> usize {
        sim.nq - 1 + sim.nv
    }

    fn observe(&self, sim: &Sim, obs: &mut [f64]) {
        observe_qpos_qvel(sim, obs, 1, None);
    }

    fn reset_state(&self, sim: &Sim, noise: &mut Noise, qpos: &mut [f64], qvel: &mut [f64]) {
        noise.add_uniform(&sim.init_qpos, RESET_NOISE_SCALE, qpos);
        noise.add_normal(&sim.init_qvel, RESET_NOISE_SCALE, qvel);
    }

    fn step(&mut self, sim: &mut Sim, action: &[f64]) -> Outcome {
        let x_before = sim.data.qpos()[0];
        sim.do_simulation(action);
        let x_velocity = (sim.data.qpos()[0] - x_before) / sim.dt();
        let forward = FORWARD_REWARD_WEIGHT * x_velocity;
        locomotion_outcome(
            forward,
            x_velocity,
            None,
            ctrl_cost(CTRL_COST_WEIGHT, action),
            0.0,
        )
    }

    fn termination(&self) -> Termination {
        Termination::Never
    }
}
