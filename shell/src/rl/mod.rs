//! Reinforcement-learning algorithms over the environments and the NN engine: the replay buffer,
//! SAC, and (later) the model-based loop shared by MBPO, BMPO, USB-PO and DEMBPO.
//!
//! - [`replay`]: FIFO pools `D_env` / `D_model` (f32) and mixed-batch sampling at a real ratio.
//! - [`sac`]: the SAC agent — networks, optimisers, temperature, one update on a given batch.
//! - [`config`]: the run configuration (defaults ← TOML file ← `key=value` overrides).
//! - [`run_dir`]: the run folder (`config.toml`, CSV logs).
//! - [`run_lock`]: one writer per run folder (an exclusive lock while a run trains).
//! - [`tensorboard`]: the CSV logs' rows as TensorBoard event files.
//! - [`memory`]: what a configuration will allocate, checked before it does.
//! - [`checkpoint_export`]: a checkpoint's networks, exported as a finished run exports them.
//! - [`run_weights`]: `weights/latest/` with each checkpoint, `weights/best/` at each new best
//!   evaluation, and which of a run's weight folders a command reads.
//! - [`train`]: the interaction loop, evaluation and the [`train::Learner`] hook that the
//!   algorithms implement.

pub mod checkpoint_export;
pub mod config;
pub mod memory;
pub mod model_based;
pub mod replay;
pub mod run_dir;
pub mod run_lock;
pub mod run_weights;
pub mod sac;
pub mod tensorboard;
pub mod train;

pub use config::{Algo, LoopConfig, TrainConfig};
pub use replay::{Batch, Pool, ReplayBuffer, Transition, TransitionDims};
pub use run_dir::{Cell, CsvLog, RunDir};
pub use sac::{ActMode, Sac, SacConfig, UpdateStats};
pub use train::{Learner, Metrics, Summary, TrainError};
