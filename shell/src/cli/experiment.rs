//! `dembpo experiment compare|ablation|weighting`: the paper's three studies as many training
//! runs, each its own process and run folder `<out>/<variant>/seed<k>/`, at most `--jobs` at
//! once (or, with `--backend slurm`, one Slurm job array: see `slurm.rs`). A run that finished
//! has written `.complete`; running the same command again skips
//! those, resumes interrupted ones from their newest checkpoint (a run stopped by Ctrl-C writes
//! one) and starts missing ones, so an interrupted experiment picks up
//! where it stopped. At the end the learning curves and the results table are written into
//! `<out>/` (as `dembpo plot <out>` would).
//!
//! Its parts: [`plan`] (what an experiment is), [`run`] (the command), [`local`] and [`slurm`]
//! (the two backends, chosen by [`backend`]), [`status`] (`experiment status` and `collect`).

mod backend;
mod local;
mod plan;
mod run;
mod slurm;
mod status;
mod time_left;

pub use status::{ExperimentCommand, run_command};
