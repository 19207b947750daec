//! The raw RGB-D Scenes Dataset v2 layout (University of Washington; the two downloads
//! `rgbd-scenes-v2_imgs.zip` and `rgbd-scenes-v2_pc.zip` unzip into one `rgbd-scenes-v2/`):
//!
//! ```text
//! <root>/imgs/scene_XX/NNNNN-color.png   640x480 RGB
//! <root>/imgs/scene_XX/NNNNN-depth.png   u16 mm, 0 invalid
//! <root>/pc/XX.ply                       the scene's reconstructed cloud
//! <root>/pc/XX.pose                      one line per frame, in frame order
//! <root>/pc/XX.label                     per-point labels (not read)
//! ```
//!
//! The pose format, as the dataset's README describes it: each line of `XX.pose` is the pose
//! of one frame as 7 numbers `a b c d x y z`, a rotation quaternion `(a, b, c, d)` with `a`
//! the scalar (w) part, followed by the camera position `(x, y, z)` in metres; it places the
//! camera in the frame of the scene cloud `XX.ply`, i.e. it is camera-to-world. This reading
//! (scalar first, camera-to-world) is also how published converters of the dataset read it
//! (e.g. XiaoHan-Git/RGBD_Scenes_To_TUM writes `qw qx qy qz` from `a b c d`).
//! The README gives no intrinsics; the Kinect defaults of the UW RGB-D datasets,
//! (570.3, 570.3, 320, 240) = [`RGBDV2_INTRINSICS`], are used unless `<root>/camera-intrinsics.txt`
//! exists or the caller passes intrinsics.

use std::path::{Path, PathBuf};

use glass_geometry::{Intrinsics, Se3};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::error::{DataError, Result};

/// Default intrinsics of RGB-D Scenes v2 (Kinect v1 as calibrated for the UW RGB-D datasets).
pub const RGBDV2_INTRINSICS: Intrinsics = Intrinsics {
    fx: 570.3,
    fy: 570.3,
    cx: 320.0,
    cy: 240.0,
};

/// Largest accepted deviation of a pose quaternion's norm from 1 (text rounding is ~1e-6; a
/// larger deviation means the columns are not a quaternion).
const MAX_QUATERNION_NORM_ERROR: f64 = 1e-2;

/// One frame of a scene.
#[derive(Debug, Clone)]
pub struct RgbdV2Frame {
    /// The NNNNN of the file names.
    pub index: u32,
    pub color_path: PathBuf,
    pub depth_path: PathBuf,
    pub camera_to_world: Se3,
}

/// One scene (`scene_XX`).
#[derive(Debug, Clone)]
pub struct RgbdV2Scene {
    /// The XX of `scene_XX` (1-14).
    pub number: u32,
    /// The 2D3D-MATR scene name, `rgbd-scenes-v2-scene_XX`.
    pub name: String,
    pub intrinsics: Intrinsics,
    /// Frames ascending by index.
    pub frames: Vec<RgbdV2Frame>,
    /// `pc/XX.ply` when present.
    pub cloud_path: Option<PathBuf>,
}

/// Parses one pose line `a b c d x y z` (quaternion scalar first, then the camera position)
/// into camera-to-world.
pub fn parse_pose_line(line: &str) -> std::result::Result<Se3, String> {
    let numbers: Vec<f64> = line
        .split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .map_err(|_| format!("'{t}' is not a number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    let [w, x, y, z, tx, ty, tz] = numbers[..] else {
        return Err(format!(
            "expected 7 numbers (a b c d x y z), found {}",
            numbers.len()
        ));
    };
    if numbers.iter().any(|v| !v.is_finite()) {
        return Err("a number is not finite".into());
    }
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if (norm - 1.0).abs() > MAX_QUATERNION_NORM_ERROR {
        return Err(format!(
            "the quaternion ({w}, {x}, {y}, {z}) has norm {norm:.4}, not 1"
        ));
    }
    let rotation = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Ok(Se3::new(rotation, Vector3::new(tx, ty, tz)))
}

/// Reads a `.pose` file: one camera-to-world pose per non-blank line. Errors name the file
/// and the line.
pub fn read_pose_file(path: impl AsRef<Path>) -> Result<Vec<Se3>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, line)| {
            parse_pose_line(line).map_err(|reason| DataError::Format {
                path: path.to_owned(),
                reason: format!("line {}: {reason}", n + 1),
            })
        })
        .collect()
}

/// Frame numbers of `NNNNN-depth.png` files in a folder, ascending.
fn frame_indices(dir: &Path) -> Result<Vec<u32>> {
    let entries = std::fs::read_dir(dir).map_err(|source| DataError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut indices: Vec<u32> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_suffix("-depth.png")?.parse().ok()
        })
        .collect();
    indices.sort_unstable();
    Ok(indices)
}

/// Opens scene `number` of a root: its frames, matched line by line with `pc/XX.pose`.
pub fn open_scene(
    root: impl AsRef<Path>,
    number: u32,
    intrinsics: Intrinsics,
) -> Result<RgbdV2Scene> {
    let root = root.as_ref();
    let img_dir = root.join("imgs").join(format!("scene_{number:02}"));
    let pose_path = root.join("pc").join(format!("{number:02}.pose"));
    let poses = read_pose_file(&pose_path)?;
    let indices = frame_indices(&img_dir)?;
    if indices.len() != poses.len() {
        return Err(DataError::Format {
            path: pose_path,
            reason: format!(
                "holds {} poses but {} has {} frames (NNNNN-depth.png)",
                poses.len(),
                img_dir.display(),
                indices.len()
            ),
        });
    }
    let mut frames = Vec::with_capacity(indices.len());
    for (line, (&index, camera_to_world)) in indices.iter().zip(poses).enumerate() {
        // Line i is frame i: a gap in the numbering would shift every later pose.
        if index as usize != line {
            return Err(DataError::Format {
                path: img_dir.clone(),
                reason: format!(
                    "frame numbers are not 00000..{:05}: file {} is frame {index:05}, so the \
                     pose lines cannot be matched to the frames",
                    indices.len() - 1,
                    line + 1
                ),
            });
        }
        let color_path = img_dir.join(format!("{index:05}-color.png"));
        if !color_path.is_file() {
            return Err(DataError::Format {
                path: color_path,
                reason: "missing: every depth frame needs its colour frame".into(),
            });
        }
        frames.push(RgbdV2Frame {
            index,
            color_path,
            depth_path: img_dir.join(format!("{index:05}-depth.png")),
            camera_to_world,
        });
    }
    let cloud_path = root.join("pc").join(format!("{number:02}.ply"));
    Ok(RgbdV2Scene {
        number,
        name: format!("rgbd-scenes-v2-scene_{number:02}"),
        intrinsics,
        frames,
        cloud_path: cloud_path.is_file().then_some(cloud_path),
    })
}

/// The dataset folder: `root` itself when it holds `imgs/` and `pc/`, else `root/rgbd-scenes-v2`.
fn dataset_dir(root: &Path) -> Result<PathBuf> {
    for dir in [root.to_owned(), root.join("rgbd-scenes-v2")] {
        if dir.join("imgs").is_dir() && dir.join("pc").is_dir() {
            return Ok(dir);
        }
    }
    Err(DataError::Format {
        path: root.to_owned(),
        reason: "not an RGB-D Scenes v2 folder: expected imgs/scene_XX/ and pc/XX.pose \
                 (unzip rgbd-scenes-v2_imgs.zip and rgbd-scenes-v2_pc.zip into one folder)"
            .into(),
    })
}

/// Opens every `imgs/scene_XX` of a root, ascending by number. Intrinsics: `explicit`, else
/// `<root>/camera-intrinsics.txt`, else [`RGBDV2_INTRINSICS`].
pub fn open_root(root: impl AsRef<Path>, explicit: Option<Intrinsics>) -> Result<Vec<RgbdV2Scene>> {
    let dir = dataset_dir(root.as_ref())?;
    let intrinsics = match explicit {
        Some(k) => k,
        None if dir.join("camera-intrinsics.txt").is_file() => {
            Intrinsics::read(dir.join("camera-intrinsics.txt"))?
        }
        None => RGBDV2_INTRINSICS,
    };
    let imgs = dir.join("imgs");
    let entries = std::fs::read_dir(&imgs).map_err(|source| DataError::Io {
        path: imgs.clone(),
        source,
    })?;
    let mut numbers: Vec<u32> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .filter_map(|e| {
            e.file_name()
                .to_string_lossy()
                .strip_prefix("scene_")?
                .parse()
                .ok()
        })
        .collect();
    numbers.sort_unstable();
    if numbers.is_empty() {
        return Err(DataError::Format {
            path: imgs,
            reason: "no scene_XX folders".into(),
        });
    }
    numbers
        .into_iter()
        .map(|n| open_scene(&dir, n, intrinsics))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_line_is_scalar_first_camera_to_world() {
        // 90 degrees about z: w = cos 45, z = sin 45.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let pose = parse_pose_line(&format!("{h} 0 0 {h} 1 2 3")).unwrap();
        let p = pose.apply([1.0, 0.0, 0.0]);
        assert!(
            (p[0] - 1.0).abs() < 1e-12 && (p[1] - 3.0).abs() < 1e-12 && (p[2] - 3.0).abs() < 1e-12
        );
        let t = parse_pose_line("1 0 0 0\t0.5 -1e-1 2\r").unwrap();
        assert_eq!(t.apply([0.0; 3]), [0.5, -0.1, 2.0]);
    }

    #[test]
    fn bad_pose_lines_say_why() {
        assert!(parse_pose_line("1 0 0 0 1 2")
            .unwrap_err()
            .contains("found 6"));
        assert!(parse_pose_line("1 0 0 0 1 2 x")
            .unwrap_err()
            .contains("'x'"));
        assert!(parse_pose_line("2 0 0 0 1 2 3")
            .unwrap_err()
            .contains("norm 2"));
        assert!(parse_pose_line("nan 0 0 0 1 2 3")
            .unwrap_err()
            .contains("finite"));
    }
}
