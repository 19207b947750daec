//! The one error type of glass-geometry.
//!
//! Every variant says what was wrong in words a user can act on; variants that come from a
//! file carry its path. Add a variant here rather than inventing a module-local error type.

use std::path::PathBuf;

/// Errors of the geometry core. Bad input is an error, never a panic.
#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    /// A cloud that must hold points holds none.
    #[error("{what}: the point cloud is empty")]
    EmptyCloud { what: &'static str },

    /// A point has a NaN or infinite coordinate.
    #[error("{what}: point {index} is not finite ({x}, {y}, {z})")]
    NonFinitePoint {
        what: &'static str,
        index: usize,
        x: f64,
        y: f64,
        z: f64,
    },

    /// A k-NN query asked for more neighbours than the cloud holds.
    #[error("{what}: k = {k} neighbours requested but the cloud holds only {available} points")]
    KTooLarge {
        what: &'static str,
        k: usize,
        available: usize,
    },

    /// A parameter is out of its valid range (k = 0, negative radius, zero voxel size ...).
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        reason: String,
    },

    /// Camera intrinsics that cannot be used (zero or non-finite focal length, ...).
    #[error("invalid camera intrinsics: {reason}")]
    InvalidIntrinsics { reason: String },

    /// A text file (intrinsics, pose) could not be parsed.
    #[error("{path}: {reason}")]
    ParseFile { path: PathBuf, reason: String },

    /// A file could not be read at all.
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// An image-like buffer has the wrong size.
    #[error("{what}: expected {expected_width}x{expected_height}, got {width}x{height}")]
    SizeMismatch {
        what: String,
        expected_width: usize,
        expected_height: usize,
        width: usize,
        height: usize,
    },

    /// A matrix that should be a rigid transform is not one (bad determinant, non-finite, ...).
    #[error("not a rigid transform: {reason}")]
    NotRigid { reason: String },
    /// PnP-RANSAC found no pose, or its correspondences cannot give one (see [`crate::pnp::PnpFailure`]).
    #[error("PnP-RANSAC failed: {0}")]
    PnpFailed(#[from] crate::pnp::PnpFailure),
    // (new variants go above this line)
}

/// Result alias of glass-geometry.
pub type Result<T, E = GeometryError> = std::result::Result<T, E>;

/// Checks that a cloud is non-empty and finite; `what` names the cloud in the error.
pub fn check_cloud(points: &[[f32; 3]], what: &'static str) -> Result<()> {
    if points.is_empty() {
        return Err(GeometryError::EmptyCloud { what });
    }
    if let Some((index, p)) = points
        .iter()
        .enumerate()
        .find(|(_, p)| !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()))
    {
        return Err(GeometryError::NonFinitePoint {
            what,
            index,
            x: p[0] as f64,
            y: p[1] as f64,
            z: p[2] as f64,
        });
    }
    Ok(())
}
