//! A folder of 7-Scenes-style RGB-D frames:
//! `frame-XXXXXX.color.{png,jpg}`, `frame-XXXXXX.depth.png` (u16 mm), `frame-XXXXXX.pose.txt`
//! (4x4 camera-to-world) and `camera-intrinsics.txt` (3x3).

use std::path::{Path, PathBuf};

use glass_geometry::{DepthDecoding, DepthMap, Intrinsics, Se3};
use image::RgbImage;

use crate::error::{DataError, Result};
use crate::io::{read_depth_png, read_pose, read_rgb};

/// One RGB-D frame with its pose.
#[derive(Debug, Clone)]
pub struct Frame {
    pub index: u32,
    pub rgb: RgbImage,
    pub depth: DepthMap,
    pub camera_to_world: Se3,
}

/// A folder of frames sharing one camera.
#[derive(Debug, Clone)]
pub struct FrameFolder {
    pub dir: PathBuf,
    pub intrinsics: Intrinsics,
    /// Frame numbers present (those with a depth file), ascending.
    pub indices: Vec<u32>,
    pub decoding: DepthDecoding,
}

impl FrameFolder {
    /// Opens a folder: reads `camera-intrinsics.txt` (or uses `intrinsics` if given) and lists the
    /// frames that have a depth file.
    pub fn open(dir: impl AsRef<Path>, intrinsics: Option<Intrinsics>) -> Result<Self> {
        let dir = dir.as_ref().to_owned();
        let intrinsics = match intrinsics {
            Some(k) => k,
            None => Intrinsics::read(dir.join("camera-intrinsics.txt"))?,
        };
        let entries = std::fs::read_dir(&dir).map_err(|source| DataError::Io {
            path: dir.clone(),
            source,
        })?;
        let mut indices: Vec<u32> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                name.strip_prefix("frame-")?
                    .strip_suffix(".depth.png")?
                    .parse()
                    .ok()
            })
            .collect();
        indices.sort_unstable();
        if indices.is_empty() {
            return Err(DataError::Format {
                path: dir,
                reason: "no frame-XXXXXX.depth.png files in this folder".into(),
            });
        }
        Ok(Self {
            dir,
            intrinsics,
            indices,
            decoding: DepthDecoding::default(),
        })
    }

    /// Checks that every frame in `frames` is present; the error names the folder and the range
    /// that is there.
    pub fn check_frames(&self, frames: impl IntoIterator<Item = u32>) -> Result<()> {
        for index in frames {
            if self.indices.binary_search(&index).is_err() {
                return Err(DataError::Format {
                    path: self.dir.clone(),
                    reason: format!(
                        "frame {index} is missing (frames {}..={} present)",
                        self.indices[0],
                        self.indices[self.indices.len() - 1]
                    ),
                });
            }
        }
        Ok(())
    }

    fn path(&self, index: u32, suffix: &str) -> PathBuf {
        self.dir.join(format!("frame-{index:06}.{suffix}"))
    }

    /// The colour file of a frame (PNG preferred over JPEG).
    pub fn color_path(&self, index: u32) -> PathBuf {
        let png = self.path(index, "color.png");
        if png.exists() {
            png
        } else {
            self.path(index, "color.jpg")
        }
    }

    pub fn read_depth(&self, index: u32) -> Result<DepthMap> {
        read_depth_png(self.path(index, "depth.png"), self.decoding, None)
    }

    pub fn read_pose(&self, index: u32) -> Result<Se3> {
        read_pose(self.path(index, "pose.txt"))
    }

    /// Reads colour, depth and pose; colour and depth must have the same size.
    pub fn read_frame(&self, index: u32) -> Result<Frame> {
        let depth = self.read_depth(index)?;
        let color_path = self.color_path(index);
        let rgb = read_rgb(&color_path)?;
        if (rgb.width() as usize, rgb.height() as usize) != (depth.width, depth.height) {
            return Err(DataError::Format {
                path: self.path(index, "depth.png"),
                reason: format!(
                    "depth is {}x{}, expected {}x{} (the size of {})",
                    depth.width,
                    depth.height,
                    rgb.width(),
                    rgb.height(),
                    color_path.display()
                ),
            });
        }
        Ok(Frame {
            index,
            rgb,
            depth,
            camera_to_world: self.read_pose(index)?,
        })
    }

    /// Back-projects every `stride`-th pixel of the given frames and maps them into the world
    /// frame with their poses: the concatenated cloud (no voxelisation).
    pub fn fuse_world(&self, frames: &[u32], stride: usize) -> Result<Vec<[f32; 3]>> {
        let mut cloud = Vec::new();
        for &index in frames {
            let depth = self.read_depth(index)?;
            let camera_to_world = self.read_pose(index)?;
            let (points_camera, _) = depth.back_project(&self.intrinsics, stride);
            cloud.extend(camera_to_world.apply_points(&points_camera));
        }
        Ok(cloud)
    }
}
