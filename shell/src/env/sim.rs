//! A MuJoCo model and its data, stepped the way Gymnasium's `MujocoEnv` steps them.
//!
//! Gymnasium 1.4.0 `mujoco_env.py`: `do_simulation` writes the action into `data.ctrl`, calls
//! `mj_step` `frame_skip` times, then `mj_rnePostConstraint` once (so `cfrc_ext` and friends are
//! fresh for the observation); `set_state` writes qpos and qvel and calls `mj_forward`; `reset`
//! calls `mj_resetData` before the environment adds its reset noise.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::mujoco_c::{mj_version, mjVERSION_HEADER};
use mujoco_rs::wrappers::{MjData, MjModel};
use thiserror::Error;

/// Environment variable that overrides where the Gymnasium MJCF files are read from.
pub const ASSETS_ENV: &str = "DEMBPO_ASSETS_DIR";

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SimError {
    #[error(
        "MuJoCo model file {path} not found: run scripts/setup-mujoco.sh (or set {ASSETS_ENV} to a folder holding Gymnasium 1.4.0's assets)"
    )]
    ModelMissing { path: PathBuf },
    #[error("MuJoCo could not load {path}: {reason}")]
    ModelLoad { path: PathBuf, reason: String },
    #[error(
        "linked libmujoco reports version {found}, dembpo needs {expected} (3.17.0): re-run scripts/setup-mujoco.sh and rebuild"
    )]
    Version { found: i32, expected: u32 },
}

/// Checks that the libmujoco this process loaded is the one mujoco-rs was generated for, before
/// mujoco-rs would panic on the mismatch.
pub fn check_mujoco_version() -> Result<(), SimError> {
    // SAFETY: mj_version takes no arguments and only returns a constant of the loaded library.
    let found = unsafe { mj_version() };
    if found as u32 != mjVERSION_HEADER {
        return Err(SimError::Version {
            found,
            expected: mjVERSION_HEADER,
        });
    }
    Ok(())
}

/// MuJoCo's default log handler appends every warning to `MUJOCO_LOG.TXT` in the working
/// directory; dembpo keeps its warnings on the console only (stderr/stdout as MuJoCo prints them).
fn quiet_log_file() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let config = mujoco_rs::wrappers::log_config().with_logto_file(false);
        // SAFETY: runs once, before this process has created any MuJoCo model or data (every
        // model is loaded through `Sim::load`, which calls this first), so no thread is using
        // MuJoCo while the global configuration changes.
        unsafe { mujoco_rs::wrappers::set_log_config(config) };
    });
}

/// The folder holding Gymnasium's MJCF files: `$DEMBPO_ASSETS_DIR` when set, else the folder the
/// set-up script filled, as recorded at build time.
pub fn assets_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os(ASSETS_ENV) {
        return PathBuf::from(dir);
    }
    match option_env!("DEMBPO_BUILD_ASSETS_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(".deps/gymnasium/assets"),
    }
}

/// A loaded model with its data, initial state and frame skip.
pub struct Sim {
    pub model: Arc<MjModel>,
    pub data: MjData<Arc<MjModel>>,
    pub frame_skip: usize,
    /// qpos/qvel right after loading (Gymnasium's `init_qpos`, `init_qvel`).
    pub init_qpos: Vec<f64>,
    pub init_qvel: Vec<f64>,
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub nbody: usize,
}

impl Sim {
    /// Loads `xml` (a file name inside [`assets_dir`], or a path) with the given frame skip.
    pub fn load(xml: &str, frame_skip: usize) -> Result<Self, SimError> {
        let path = if Path::new(xml).is_absolute() {
            PathBuf::from(xml)
        } else {
            assets_dir().join(xml)
        };
        if !path.is_file() {
            return Err(SimError::ModelMissing { path });
        }
        check_mujoco_version()?;
        quiet_log_file();
        let model = MjModel::from_xml(&path).map_err(|e| SimError::ModelLoad {
            path: path.clone(),
            reason: format!("{e:?}"),
        })?;
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let (nq, nv, nu, nbody) = {
            let f = model.ffi();
            (
                f.nq as usize,
                f.nv as usize,
                f.nu as usize,
                f.nbody as usize,
            )
        };
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        Ok(Self {
            model,
            data,
            frame_skip,
            init_qpos,
            init_qvel,
            nq,
            nv,
            nu,
            nbody,
        })
    }

    /// Seconds per env step: `opt.timestep × frame_skip`.
    pub fn dt(&self) -> f64 {
        self.model.ffi().opt.timestep * self.frame_skip as f64
    }

    /// Action bounds from `actuator_ctrlrange`. Gymnasium casts them to float32 for its Box; the
    /// values in these models (±1, ±3, ±0.4) are exact in f32, so f64 is the same number.
    pub fn ctrl_range(&self) -> (Vec<f64>, Vec<f64>) {
        let r = self.model.actuator_ctrlrange();
        (
            r.iter().map(|x| x[0]).collect(),
            r.iter().map(|x| x[1]).collect(),
        )
    }

    /// `mj_resetData`.
    pub fn reset_data(&mut self) {
        self.data.reset();
    }

    /// Gymnasium's `set_state`: qpos, qvel, then `mj_forward`. Lengths are checked by the caller.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// What a checkpoint keeps of the simulation, so that the next steps repeat bit for bit:
    /// MuJoCo's integration state (`mj_getState` with `mjSTATE_INTEGRATION`: time, qpos, qvel,
    /// act, the solver's warm start, ctrl, …), plus the derived body positions `xpos` and
    /// `xipos` as the last step left them. Those two are read *before* the next `mj_step` (Ant's
    /// and Humanoid's x velocity); recomputing them with `mj_forward` would give the positions
    /// at the new qpos, while the uninterrupted run has them from the last substep's forward
    /// pass, so they are saved rather than recomputed.
    pub fn save_state(&self, w: &mut crate::checkpoint::StateWriter) {
        let spec = mujoco_rs::mujoco_c::mjtState::mjSTATE_INTEGRATION as u32;
        w.f64s("mj_state", &self.data.state(spec));
        w.f64s("xpos", self.data.xpos().as_flattened());
        w.f64s("xipos", self.data.xipos().as_flattened());
    }

    /// Restores [`Self::save_state`]'s record.
    pub fn load_state(
        &mut self,
        r: &mut crate::checkpoint::StateReader<'_>,
    ) -> Result<(), crate::checkpoint::CheckpointError> {
        let spec = mujoco_rs::mujoco_c::mjtState::mjSTATE_INTEGRATION as u32;
        let mut state = vec![0.0; self.model.state_size(spec)];
        r.f64s_into("mj_state", &mut state)?;
        if let Some(i) = state.iter().position(|v| !v.is_finite()) {
            return Err(crate::checkpoint::CheckpointError::Invalid {
                name: "mj_state".into(),
                reason: format!("element {i} is {}", state[i]),
            });
        }
        self.data.set_state(&state, spec).map_err(|e| {
            crate::checkpoint::CheckpointError::Invalid {
                name: "mj_state".into(),
                reason: format!("{e:?}"),
            }
        })?;
        r.f64s_into("xpos", self.data.xpos_mut().as_flattened_mut())?;
        r.f64s_into("xipos", self.data.xipos_mut().as_flattened_mut())
    }

    /// Gymnasium's `do_simulation`: ctrl ← action, `mj_step` × frame_skip, `mj_rnePostConstraint`.
    /// The action's length and finiteness are checked by the caller.
    pub fn do_simulation(&mut self, action: &[f64]) {
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loaded library passes the check, and a mismatch would say what to do. (A test cannot
    /// load a second libmujoco into the process, so the refusal is checked through its message.)
    #[test]
    fn the_version_check_passes_here_and_explains_a_mismatch() {
        check_mujoco_version().unwrap();
        let e = SimError::Version {
            found: 3_016_000,
            expected: mjVERSION_HEADER,
        };
        assert_eq!(
            e.to_string(),
            "linked libmujoco reports version 3016000, dembpo needs 3017000 (3.17.0): re-run \
             scripts/setup-mujoco.sh and rebuild"
        );
    }
}
