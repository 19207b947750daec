//! The glass network on tch (libtorch), part 1: the 2D3D-MATR core.
//!
//! Forward order, one file per part:
//! [`image_backbone`] (ResNet-FPN) and [`point_backbone`] (KPConv-FPN) -> [`fusion`] (the
//! cross-modal transformer) -> [`pyramid`] (the image feature pyramid) -> [`patches`] (image and
//! point patches) -> [`matching`] (coarse mutual top-k, fine mutual top-k) -> [`loss`] (circle
//! losses). [`model::Matr`] wires them together; [`checkpoint`] saves and loads weights with their
//! config. Parameter names equal the reference PyTorch state-dict keys (see [`checkpoint`]).
//!
//! Shapes in doc comments are `(rows, cols)` for packed features and `(B, C, H, W)` for maps;
//! batch size is 1 throughout, as in the reference.
//!
//! Building a preset network (random weights, seeded) and counting what trains:
//!
//! ```
//! use glass_model::{Matr, MatrConfig};
//!
//! let config = MatrConfig::preset("demo-tiny-glass")?;
//! let model = Matr::new(&config, tch::Device::Cpu, 0)?;
//! let parameters: usize = glass_model::step::trainable(&model)
//!     .iter()
//!     .map(|(_, t)| t.numel())
//!     .sum();
//! assert!(parameters > 100_000, "{parameters}");
//! // The same seed gives the same weights; `checkpoint::save` / `checkpoint::load` keep them.
//! # Ok::<(), glass_model::ModelError>(())
//! ```

pub mod checkpoint;
pub mod config;
pub mod depth_anything;
pub mod dinov2;
pub mod efficientnet;
pub mod error;
pub mod fusion;
pub mod gdc;
pub mod image_backbone;
pub mod layers;
pub mod lge;
pub mod loss;
pub mod matching;
pub mod model;
pub mod ops;
pub mod optim;
pub mod patches;
pub mod point_backbone;
pub mod pyramid;
pub mod reference;
pub mod step;

pub use config::MatrConfig;
pub use error::{ModelError, Result};
pub use model::Matr;
