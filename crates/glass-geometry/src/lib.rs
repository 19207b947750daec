//! glass-geometry: the classical geometry core of glass.
//!
//! Camera model and depth maps ([`camera`]), rigid transforms ([`se3`]), k-NN and radius search
//! ([`knn`], with Morton ordering in [`morton`]), point normals ([`normals`]), image normals from
//! depth ([`image_normals`]), voxel-grid subsampling ([`voxel`]) and the KPConv graph pyramid of
//! 2D3D-MATR ([`pyramid`]). No deep-learning dependency: everything here builds and tests fast.
//!
//! Conventions: metres; pixels as (u = column, v = row); points as `[f32; 3]` in clouds and
//! `[f64; 3]` in single-point maths; transforms named by direction (`cloud_to_camera`).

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
