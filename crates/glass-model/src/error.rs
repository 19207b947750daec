//! Errors of the network crate.

use std::path::PathBuf;

/// What can go wrong building, loading or running the network.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A config value is out of its range or inconsistent with another.
    #[error("invalid config: {field} = {value}: {reason}")]
    Config {
        /// Dotted config key, e.g. `model.point_backbone.init_dim`.
        field: String,
        /// The offending value as written.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A config file or preset name could not be read or parsed.
    #[error("config {source_name}: {reason}")]
    ConfigFile {
        /// File path or preset name.
        source_name: String,
        /// The parser's message.
        reason: String,
    },
    /// A checkpoint file is unreadable or does not fit the model.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// The first problem found (e.g. the first mismatched tensor).
        reason: String,
    },
    /// An input tensor or table has the wrong shape, kind or content.
    #[error("invalid input: {0}")]
    Input(String),
    /// An error raised by libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

/// Result with [`ModelError`].
pub type Result<T> = std::result::Result<T, ModelError>;

pub(crate) fn config_err(
    field: &str,
    value: impl std::fmt::Display,
    reason: impl Into<String>,
) -> ModelError {
    ModelError::Config {
        field: field.to_string(),
        value: value.to_string(),
        reason: reason.into(),
    }
}

pub(crate) fn input_err(message: impl Into<String>) -> ModelError {
    ModelError::Input(message.into())
}
