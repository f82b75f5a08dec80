//! What can be wrong with a configuration.

use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
#[non_exhaustive]
pub enum ConfigError {
    #[error("cannot read config file {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("{0}")]
    Parse(String),
    #[error("--set {0}: expected key=value, e.g. train.init_steps=1000")]
    SetSyntax(String),
    #[error("--set {key}: '{part}' is a value, not a table")]
    SetPath { key: String, part: String },
    /// An algorithm name that is none of `valid`.
    #[error("{}", unknown_algo_message(name, valid))]
    UnknownAlgo {
        name: String,
        valid: Vec<&'static str>,
    },
    #[error("{0}")]
    Invalid(String),
}

fn unknown_algo_message(name: &str, valid: &[&str]) -> String {
    let suggestion = crate::util::suggest(name, valid)
        .map(|s| format!(" (did you mean '{s}'?)"))
        .unwrap_or_default();
    format!(
        "unknown algorithm '{name}'{suggestion}; valid: {}",
        valid.join(", ")
    )
}

/// The one rule for every list of layer widths: at least one, none zero.
pub(super) fn check_widths(name: &str, widths: &[usize], example: &str) -> Result<(), ConfigError> {
    if widths.is_empty() || widths.contains(&0) {
        return Err(ConfigError::Invalid(format!(
            "{name} must list positive widths, e.g. {example}"
        )));
    }
    Ok(())
}

/// The one rule for every learning rate: positive and finite.
pub(super) fn check_learning_rate(name: &str, lr: f64) -> Result<(), ConfigError> {
    if !(lr > 0.0 && lr.is_finite()) {
        return Err(ConfigError::Invalid(format!(
            "{name} = {lr} must be a positive learning rate"
        )));
    }
    Ok(())
}
