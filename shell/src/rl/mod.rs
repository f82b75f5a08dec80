//! Reinforcement learning over the environments and the NN engine: configuration, the replay
//! pools, SAC, the learners and the interaction loop shared by every algorithm.
//!
//! Its files in layers, each importing only from the ones above it in this list:
//! 1. [`replay`] (FIFO pools `D_env` / `D_model`, mixed batches), [`run_dir`] (the run folder and
//!    its CSV logs);
//! 2. [`config`]: the whole run configuration, resolved and validated once;
//! 3. [`error`], [`stream`] (the run's random streams), [`sac`] (the SAC agent: networks,
//!    optimisers, one update on a given batch);
//! 4. [`network_files`]: trained networks as the files a run leaves;
//! 5. [`learner`]: the contract the loop asks of an algorithm, and its metrics;
//! 6. [`learners`]: random, model-free SAC, the model-based learner, and the factory;
//! 7. [`eval`], [`resume`], [`fault`], [`run_weights`]: evaluation, checkpoint metadata and
//!    `--resume`, fault injection for tests, and the weight folders a run leaves while it trains
//!    (`weights/latest/` with each checkpoint, `weights/best/` at each new best evaluation);
//! 8. [`budget`]: a finished run's budget raised, so that it trains on (`--resume --steps`);
//! 9. [`train`]: the interaction loop; [`checkpoint_export`]: a checkpoint's networks.
//!
//! Beside them, [`run_lock`] (one writer per run folder), [`provenance`] (which binary, host and
//! CPU made each stretch of a run), [`tensorboard`] (the CSV logs' rows as
//! TensorBoard event files, a sink of [`run_dir`]) and [`memory`] (what a configuration will
//! allocate, checked before it does).

pub mod budget;
pub mod checkpoint_export;
pub mod config;
pub mod error;
pub mod eval;
pub mod fault;
pub mod learner;
pub mod learners;
pub mod memory;
pub mod network_files;
pub mod observer;
pub mod provenance;
pub mod replay;
pub mod resume;
pub mod run_dir;
pub mod run_lock;
pub mod run_weights;
pub mod sac;
pub mod stream;
pub mod tensorboard;
pub mod train;

pub use config::{Algo, LoopConfig, SacConfig, TrainConfig};
pub use error::TrainError;
pub use learner::{Learner, Metrics};
pub use replay::{Batch, Pool, Transition, TransitionDims};
pub use run_dir::{Cell, CsvLog, RunDir};
pub use sac::{ActMode, Sac, UpdateStats};
pub use train::Summary;
