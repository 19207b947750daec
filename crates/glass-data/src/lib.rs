//! glass-data: file formats and datasets of glass.
//!
//! [`io`] reads images, 16-bit depth PNGs and pose files with errors that name the file;
//! [`frames`] reads 7-Scenes-style frame folders (`frame-XXXXXX.{color.png|color.jpg,depth.png,pose.txt}`).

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
