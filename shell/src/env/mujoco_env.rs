//! What every MuJoCo environment does the same way: checks its inputs before they reach MuJoCo,
//! counts steps for the time limit, owns the reset-noise generator. The per-environment parts
//! (observation, reward, termination, reset noise) are a [`Task`].

use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::sim::Sim;
use super::{Env, EnvError, EnvSpec, RewardComponents, StepInfo, Termination};

/// Gymnasium registers every environment here with `max_episode_steps=1000`
/// (gymnasium/envs/__init__.py, the `*-v5` entries).
pub const MAX_EPISODE_STEPS: usize = 1000;

/// The reward terms and termination of one step.
pub struct Outcome {
    pub reward: f64,
    pub terminated: bool,
    pub components: RewardComponents,
}

/// The environment-specific part of a Gymnasium v5 MuJoCo environment.
pub trait Task: Send + 'static {
    const ID: &'static str;
    /// Default `xml_file` of the v5 constructor.
    const XML: &'static str;
    /// Default `frame_skip` of the v5 constructor.
    const FRAME_SKIP: usize;

    fn obs_dim(&self, sim: &Sim) -> usize;
    /// Writes the observation of the current state (`_get_obs`).
    fn observe(&self, sim: &Sim, obs: &mut [f64]);
    /// `reset_model`'s noise: writes init state + noise into qpos and qvel.
    fn reset_state(&self, sim: &Sim, noise: &mut Noise, qpos: &mut [f64], qvel: &mut [f64]);
    /// Advances the simulation by one env step (`do_simulation`) and scores it (`step`).
    fn step(&mut self, sim: &mut Sim, action: &[f64]) -> Outcome;
    fn termination(&self) -> Termination;
}

/// The reset-noise generator: numpy's `uniform(low, high)` and `standard_normal` distributions
/// (not numpy's bit stream: the same seed gives a different, equally distributed draw).
pub struct Noise(Xoshiro256PlusPlus);

impl Noise {
    fn new(seed: u64) -> Self {
        Self(Xoshiro256PlusPlus::seed_from_u64(seed))
    }
    /// U[low, high), as `numpy.random.Generator.uniform`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        let u: f64 = self.0.random();
        low + (high - low) * u
    }
    pub fn standard_normal(&mut self) -> f64 {
        self.0.sample(StandardNormal)
    }
    /// `base + U[−scale, scale)` elementwise into `out`.
    pub fn add_uniform(&mut self, base: &[f64], scale: f64, out: &mut [f64]) {
        for (o, b) in out.iter_mut().zip(base) {
            *o = b + self.uniform(-scale, scale);
        }
    }
    /// `base + scale · N(0, 1)` elementwise into `out`.
    pub fn add_normal(&mut self, base: &[f64], scale: f64, out: &mut [f64]) {
        for (o, b) in out.iter_mut().zip(base) {
            *o = b + scale * self.standard_normal();
        }
    }
}

/// Seed of the reset-noise generator before the first seeded reset.
const DEFAULT_SEED: u64 = 0;

pub struct MujocoEnv<T: Task> {
    task: T,
    sim: Sim,
    spec: EnvSpec,
    noise: Noise,
    elapsed: usize,
    time_limit: Option<usize>,
    scratch_qpos: Vec<f64>,
    scratch_qvel: Vec<f64>,
}

impl<T: Task> MujocoEnv<T> {
    pub fn new(task: T) -> Result<Self, EnvError> {
        let sim = Sim::load(T::XML, T::FRAME_SKIP)?;
        let (action_low, action_high) = sim.ctrl_range();
        let spec = EnvSpec {
            id: T::ID,
            obs_dim: task.obs_dim(&sim),
            act_dim: sim.nu,
            action_low,
            action_high,
            nq: sim.nq,
            nv: sim.nv,
            max_episode_steps: MAX_EPISODE_STEPS,
            dt: sim.dt(),
        };
        let (nq, nv) = (sim.nq, sim.nv);
        Ok(Self {
            task,
            sim,
            spec,
            noise: Noise::new(DEFAULT_SEED),
            elapsed: 0,
            time_limit: Some(MAX_EPISODE_STEPS),
            scratch_qpos: vec![0.0; nq],
            scratch_qvel: vec![0.0; nv],
        })
    }

    fn check_obs(&self, obs: &[f64]) -> Result<(), EnvError> {
        if obs.len() != self.spec.obs_dim {
            return Err(EnvError::ObsLength { env: T::ID, expected: self.spec.obs_dim, got: obs.len() });
        }
        Ok(())
    }
}

fn check_finite(what: &'static str, values: &[f64]) -> Result<(), EnvError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(EnvError::StateNotFinite { what, index, value: values[index] }),
        None => Ok(()),
    }
}

impl<T: Task> Env for MujocoEnv<T> {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f64]) -> Result<(), EnvError> {
        self.check_obs(obs)?;
        if let Some(seed) = seed {
            self.noise = Noise::new(seed);
        }
        self.sim.reset_data();
        self.task.reset_state(&self.sim, &mut self.noise, &mut self.scratch_qpos, &mut self.scratch_qvel);
        self.sim.set_state(&self.scratch_qpos, &self.scratch_qvel);
        self.elapsed = 0;
        self.task.observe(&self.sim, obs);
        Ok(())
    }

    fn step_into(&mut self, action: &[f64], obs: &mut [f64]) -> Result<StepInfo, EnvError> {
        // Validate everything before MuJoCo sees anything, so an error leaves the state untouched.
        if action.len() != self.spec.act_dim {
            return Err(EnvError::ActionLength { env: T::ID, expected: self.spec.act_dim, got: action.len() });
        }
        if let Some(index) = action.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::ActionNotFinite { index, value: action[index] });
        }
        self.check_obs(obs)?;
        let out = self.task.step(&mut self.sim, action);
        self.task.observe(&self.sim, obs);
        self.elapsed += 1;
        // TimeLimit: truncated once the step count reaches the limit, whether or not terminated.
        let truncated = self.time_limit.is_some_and(|limit| self.elapsed >= limit);
        Ok(StepInfo { reward: out.reward, terminated: out.terminated, truncated, components: out.components })
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        if qpos.len() != self.spec.nq {
            return Err(EnvError::StateLength { env: T::ID, what: "qpos", expected: self.spec.nq, got: qpos.len() });
        }
        if qvel.len() != self.spec.nv {
            return Err(EnvError::StateLength { env: T::ID, what: "qvel", expected: self.spec.nv, got: qvel.len() });
        }
        check_finite("qpos", qpos)?;
        check_finite("qvel", qvel)?;
        self.sim.set_state(qpos, qvel);
        Ok(())
    }

    fn observe_into(&self, obs: &mut [f64]) -> Result<(), EnvError> {
        self.check_obs(obs)?;
        self.task.observe(&self.sim, obs);
        Ok(())
    }

    fn set_time_limit(&mut self, max_episode_steps: Option<usize>) {
        self.time_limit = max_episode_steps;
    }

    fn termination(&self) -> Termination {
        self.task.termination()
    }
}
