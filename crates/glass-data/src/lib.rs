//! glass-data: file formats and datasets of glass.
//!
//! [`io`] reads images, 16-bit depth PNGs and pose files with errors that name the file;
//! [`frames`] reads 7-Scenes-style frame folders (`frame-XXXXXX.{color.png|color.jpg,depth.png,pose.txt}`).
//!
//! Reading a real 7-Scenes frame (the shared Red Kitchen frames beside the repository, or under
//! `GLASS_SHARED_DIR`):
//!
//! ```
//! use glass_data::frames::FrameFolder;
//!
//! let shared = std::env::var("GLASS_SHARED_DIR")
//!     .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared").to_string());
//! let folder = FrameFolder::open(format!("{shared}/data/real/7scenes-redkitchen"), None)?;
//! let frame = folder.read_frame(folder.indices[0])?;
//! assert_eq!((frame.rgb.width(), frame.depth.width), (640, 640));
//! // Depth in metres, 0 where the sensor gave none; the pose maps camera to world.
//! assert!(frame.depth.valid_count() > 100_000);
//! println!("frame {}: camera at {:?} m", frame.index, frame.camera_to_world.apply([0.0; 3]));
//! # Ok::<(), glass_data::DataError>(())
//! ```

pub mod error;
pub mod formats;
pub mod frames;
pub mod gt;
pub mod io;
pub mod matr;
pub mod prepare;
pub mod rgbdv2;
pub mod sevenscenes;
pub mod synth;

pub use error::{DataError, Result};
