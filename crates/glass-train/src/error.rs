//! Errors of the engine.

use std::path::{Path, PathBuf};

use glass_data::DataError;
use glass_geometry::GeometryError;
use glass_model::ModelError;

/// What can go wrong between the files and the network.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The user's input cannot be used (a file, an argument, a config): the message names it.
    #[error("{0}")]
    BadInput(String),
    /// Training or registration ran but failed (a non-finite loss, no pose).
    #[error("{0}")]
    Failed(String),
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// An error of the network crate.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An error of the data crate (file formats, ground truth).
    #[error(transparent)]
    Data(#[from] DataError),
    /// An error of the geometry crate.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// An error of libtorch.
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    /// Another error, with what was being done.
    #[error("{context}: {source}")]
    Context {
        /// What was being done (e.g. which sample was being built).
        context: String,
        /// The error.
        source: Box<TrainError>,
    },
}

impl TrainError {
    /// True when the cause is the user's input (exit code 2 of the CLI): an explicit
    /// [`TrainError::BadInput`] or a typed input error of the data and geometry crates.
    pub fn is_bad_input(&self) -> bool {
        match self {
            TrainError::BadInput(_) | TrainError::Data(_) | TrainError::Geometry(_) => true,
            TrainError::Context { source, .. } => source.is_bad_input(),
            _ => false,
        }
    }
}

/// Result with [`TrainError`].
pub type Result<T> = std::result::Result<T, TrainError>;

/// A [`TrainError::BadInput`].
pub fn bad(message: impl Into<String>) -> TrainError {
    TrainError::BadInput(message.into())
}

/// A [`TrainError::Io`] of `path`.
pub fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Adds what was being done to an error.
pub trait ResultExt<T> {
    /// Wraps the error in a [`TrainError::Context`] with `context()`.
    fn with_context<C: Into<String>>(self, context: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<TrainError>> ResultExt<T> for std::result::Result<T, E> {
    fn with_context<C: Into<String>>(self, context: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| TrainError::Context {
            context: context().into(),
            source: Box::new(e.into()),
        })
    }
}
