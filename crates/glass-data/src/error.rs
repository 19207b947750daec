//! The error type of glass-data: every variant names the file it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a readable image: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error(transparent)]
    Geometry(#[from] glass_geometry::GeometryError),
    #[error("{path}: exists and is not an empty folder; refusing to overwrite it")]
    OutputNotEmpty { path: PathBuf },
    #[error("invalid synthetic data settings: {reason}")]
    InvalidSettings { reason: String },
    #[error("{path}: not a pickle this reader understands (byte {offset}): {reason}")]
    Pickle {
        path: PathBuf,
        offset: usize,
        reason: String,
    },
    #[error("{path}: entry {index}: {reason}")]
    MetadataEntry {
        path: PathBuf,
        index: usize,
        reason: String,
    },
    #[error("{path}: was prepared with other settings ({reason}); pass --force to rebuild it")]
    PreparedWithOtherSettings { path: PathBuf, reason: String },
    #[error("ground truth: {reason}")]
    GroundTruth { reason: String },
    // (new variants go above this line)
}

pub type Result<T, E = DataError> = std::result::Result<T, E>;
