//! The records of a preparation: its settings (which decide whether a rerun may resume), and
//! the JSON manifest of every fragment, image and pair.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::source::Split;
use super::summary::Summary;
use crate::error::{DataError, Result};
use crate::io::write_atomic;

/// The settings file, written first: a rerun with equal settings resumes.
pub const SETTINGS_FILE: &str = "prepare-settings.json";
/// The manifest, written last.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The human-readable summary, written last.
pub const SUMMARY_FILE: &str = "summary.txt";

/// Everything that decides the content of the output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// `7scenes` or `rgbdv2`.
    pub dataset: String,
    /// The raw dataset folder (canonical path).
    pub raw_dir: String,
    pub frames_per_fragment: usize,
    /// The voxel size (an f32 in the pipeline) as its shortest decimal, m.
    pub voxel_m: f64,
    pub pixel_stride: usize,
    pub min_samples_per_voxel: usize,
    pub max_depth_m: f64,
    pub min_overlap: f64,
    pub overlap_tolerance_m: f64,
    pub image_stride: usize,
    pub max_fragment_gap: usize,
    /// fx fy cx cy when given on the command line.
    pub intrinsics: Option<[f64; 4]>,
    /// Only these scenes, when given.
    pub scenes: Option<Vec<String>>,
    /// Frames between query images of a block (0: its first frame only, the paper's).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub query_every: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// How an output folder is to be treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputState {
    /// Absent or empty: everything is written.
    Fresh,
    /// Prepared before with the same settings: complete fragments and images are kept.
    Resume,
    /// Not empty, and `--force` was given: everything is rewritten.
    Overwrite,
}

/// Decides what to do with `out`: refuses a non-empty folder that was not prepared with the
/// same settings, unless `force`.
pub fn check_output(out: &Path, settings: &Settings, force: bool) -> Result<OutputState> {
    let empty = match std::fs::read_dir(out) {
        // Temporary files of atomic writes that a killed run left do not count.
        Ok(mut entries) => {
            entries.all(|e| e.is_ok_and(|e| e.file_name().to_string_lossy().starts_with(".tmp")))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => true,
        Err(source) => {
            return Err(DataError::Io {
                path: out.to_owned(),
                source,
            })
        }
    };
    if empty {
        return Ok(OutputState::Fresh);
    }
    if force {
        return Ok(OutputState::Overwrite);
    }
    let settings_path = out.join(SETTINGS_FILE);
    let Ok(text) = std::fs::read_to_string(&settings_path) else {
        return Err(DataError::OutputNotEmpty {
            path: out.to_owned(),
        });
    };
    match serde_json::from_str::<Settings>(&text) {
        Ok(previous) if previous == *settings => Ok(OutputState::Resume),
        Ok(previous) => Err(DataError::PreparedWithOtherSettings {
            path: out.to_owned(),
            reason: differences(&previous, settings),
        }),
        Err(e) => Err(DataError::PreparedWithOtherSettings {
            path: out.to_owned(),
            reason: format!("{SETTINGS_FILE} is unreadable: {e}"),
        }),
    }
}

/// The settings that differ, as "name: old -> new".
fn differences(old: &Settings, new: &Settings) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(old), serde_json::to_value(new))
    else {
        return "settings differ".into();
    };
    let diffs: Vec<String> = a
        .iter()
        .filter(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| {
            format!(
                "{k}: {v} -> {}",
                b.get(k).unwrap_or(&serde_json::Value::Null)
            )
        })
        .collect();
    diffs.join(", ")
}

/// Writes a serialisable value as pretty JSON, atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| DataError::Format {
        path: path.to_owned(),
        reason: format!("cannot encode JSON: {e}"),
    })?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// One raw sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceRecord {
    /// `scene/seq-XX` or `scene`.
    pub id: String,
    pub scene_name: String,
    pub split: Split,
    pub frames: usize,
    pub fragments: usize,
    /// Trailing frames that do not fill a whole fragment.
    pub dropped_frames: usize,
}

/// One fragment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FragmentRecord {
    pub sequence: String,
    /// Fragment number within the sequence (its frames are `block * F ..`).
    pub block: usize,
    /// Raw frame numbers of its first and last depth frame.
    pub first_frame: u32,
    pub last_frame: u32,
    /// Relative to `data/`.
    pub cloud_file: String,
    pub points: usize,
    /// Points before the voxel grid; `None` when the fragment was kept from an earlier run.
    /// Not in the manifest: a preparation resumed after a crash writes the manifest of an
    /// uninterrupted one, byte for byte.
    #[serde(skip)]
    pub fused_points: Option<usize>,
}

/// One image (the first frame of each fragment's block of frames).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageRecord {
    pub sequence: String,
    pub block: usize,
    /// Raw frame number.
    pub frame: u32,
    pub image_file: String,
    pub depth_file: String,
}

/// One kept image-fragment pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairRecord {
    pub split: Split,
    pub scene_name: String,
    pub sequence: String,
    pub image_block: usize,
    pub image_frame: u32,
    pub fragment_block: usize,
    pub image_file: String,
    pub depth_file: String,
    pub cloud_file: String,
    /// min(ratio_cloud, ratio_image).
    pub overlap: f64,
    pub ratio_cloud: f64,
    pub ratio_image: f64,
    /// Fragment frame -> image camera frame, row-major 4x4.
    pub cloud_to_image: [[f64; 4]; 4],
}

/// The manifest: how the benchmark was made and what is in it.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest<'a> {
    pub format: &'static str,
    pub generator: String,
    pub settings: &'a Settings,
    pub fragment_frame: &'static str,
    pub overlap_definition: String,
    pub pairing_rule: String,
    pub split_rule: &'static str,
    pub sequences: &'a [SequenceRecord],
    pub fragments: &'a [FragmentRecord],
    pub images: &'a [ImageRecord],
    pub pairs: &'a [PairRecord],
    pub summary: &'a Summary,
}
