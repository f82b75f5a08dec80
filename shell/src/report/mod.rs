//! What a researcher looks at after training: learning curves over seeds (PNG), a Markdown table
//! of final and area-under-curve returns with the statistics of `stats` (bootstrap intervals,
//! IQM, returns at chosen steps, steps to chosen returns), and per-round model diagnostics (λ,
//! bias and shift W2, rollout directions) from `model.csv`; published curves drawn and quoted
//! beside them; and, at chosen steps, every seed's return and area side by side.

pub mod csv_table;
pub mod curves;
pub mod equal_steps;
pub mod legend;
pub mod model_figures;
pub mod plot;
pub mod published;
pub mod runs;
pub mod stats;
pub mod strip_plot;

use thiserror::Error;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ReportError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {what}")]
    Format { path: String, what: String },
    #[error("no runs found under {0} (a run folder holds eval.csv)")]
    NoRuns(String),
    #[error("no font for the plots: {0} (unset DEMBPO_FONT to use the embedded one)")]
    NoFont(String),
    #[error("plotting failed: {0}")]
    Plot(String),
}
