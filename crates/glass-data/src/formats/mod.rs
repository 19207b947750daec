//! File formats of user data and of the 2D3D-MATR benchmark: point clouds ([`ply`], [`npy`],
//! [`xyz`], dispatched on the extension by [`read_cloud`]) and Python pickles ([`pickle`], for
//! the benchmark metadata). Images and depth PNGs are in [`crate::io`]; intrinsics text is
//! [`glass_geometry::Intrinsics::read`].

pub mod npy;
pub mod pickle;
pub mod ply;
pub mod xyz;

use std::path::Path;

use crate::error::{DataError, Result};

/// The cloud extensions [`read_cloud`] understands.
pub const CLOUD_EXTENSIONS: &[&str] = &["ply", "npy", "xyz", "txt"];

/// Reads a point cloud (m) by its extension: `.ply` (ASCII or binary, float/double x y z),
/// `.npy` (`(N, 3)` float32/float64) or `.xyz` / `.txt` (text, x y z per line). The cloud is
/// non-empty and finite, or the call fails with an error naming the file.
pub fn read_cloud(path: impl AsRef<Path>) -> Result<Vec<[f32; 3]>> {
    let path = path.as_ref();
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match extension.as_str() {
        "ply" => ply::read_ply(path),
        "npy" => npy::read_npy_points(path),
        "xyz" | "txt" => xyz::read_xyz(path),
        _ => Err(DataError::Format {
            path: path.to_owned(),
            reason: format!(
                "unknown point cloud extension '{extension}' (expected one of: {})",
                CLOUD_EXTENSIONS.join(", ")
            ),
        }),
    }
}
