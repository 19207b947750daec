//! glass-geometry: the classical geometry core of glass.
//!
//! Camera model and depth maps ([`camera`]), rigid transforms ([`se3`]), k-NN and radius search
//! ([`knn`], with Morton ordering in [`morton`]), point normals ([`normals`]), image normals from
//! depth ([`image_normals`]), voxel-grid subsampling ([`voxel`]) and the KPConv graph pyramid of
//! 2D3D-MATR ([`pyramid`]). No deep-learning dependency: everything here builds and tests fast.
//!
//! Conventions: metres; pixels as (u = column, v = row); points as `[f32; 3]` in clouds and
//! `[f64; 3]` in single-point maths; transforms named by direction (`cloud_to_camera`).
//!
//! A voxel grid and normals, as the network's input clouds get them:
//!
//! ```
//! use glass_geometry::normals::{estimate_normals, NormalsConfig};
//! use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};
//!
//! // A 1 m x 1 m floor sampled every centimetre, at z = 0 (metres).
//! let floor: Vec<[f32; 3]> = (0..100)
//!     .flat_map(|i| (0..100).map(move |j| [i as f32 * 0.01, j as f32 * 0.01, 0.0]))
//!     .collect();
//! let voxels = voxel_downsample(&floor, 0.05, GridAnchor::Open3d, CellOrder::FirstOccurrence)?;
//! // About 20 x 20 cells of 5 cm (a row more where a sample falls on a cell border).
//! assert!((400..=441).contains(&voxels.len()), "{}", voxels.len());
//! // GLASS's setting: adaptive k, every normal oriented towards a viewpoint above the floor.
//! let normals = estimate_normals(&voxels, &NormalsConfig::glass([0.5, 0.5, 1.0]))?;
//! assert!(normals.normals.iter().all(|n| n[2] > 0.99));
//! # Ok::<(), glass_geometry::GeometryError>(())
//! ```

pub mod camera;
pub mod error;
pub mod image_normals;
pub mod knn;
pub mod metrics;
pub mod morton;
pub mod normals;
pub mod pnp;
pub mod pyramid;
pub mod se3;
pub mod voxel;

pub use camera::{DepthDecoding, DepthMap, Intrinsics, Pixel};
pub use error::{GeometryError, Result};
pub use se3::Se3;
