//! The raw sequences a benchmark is built from, with their benchmark split, read from the
//! 7-Scenes or RGB-D Scenes v2 layout.
//!
//! Splits (the paper's):
//! - RGB-D Scenes v2: scenes 1-8 train, 9-10 val, 11-14 test.
//! - 7-Scenes: the official TestSplit.txt sequences are test. Validation is taken from the
//!   official train sequences, whole sequences at a time so that no validation image shares
//!   a sequence (and thus near-duplicate views) with a training fragment: in every scene with
//!   two or more train sequences, the highest-numbered one is val; a scene with a single train
//!   sequence (heads) keeps it for training. On the full dataset this puts 6 of the 26 train
//!   sequences (5500 of 26000 frames, 21 %) in val, close to the paper's 1011 / (4048 + 1011)
//!   = 20 % of train+val pairs. Sequences in neither split file are not used.

use std::path::{Path, PathBuf};

use glass_geometry::{Intrinsics, Se3};

use crate::error::{DataError, Result};
use crate::frames::FrameFolder;
use crate::{rgbdv2, sevenscenes};

/// A benchmark split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// One RGB-D frame of a raw sequence.
#[derive(Debug, Clone)]
pub struct RawFrame {
    /// The frame number in the raw file names.
    pub index: u32,
    pub color_path: PathBuf,
    /// u16 depth PNG, mm.
    pub depth_path: PathBuf,
    pub camera_to_world: Se3,
}

/// A raw sequence: consecutive frames of one camera walk.
#[derive(Debug, Clone)]
pub struct RawSequence {
    /// The benchmark scene name (`redkitchen`, `rgbd-scenes-v2-scene_01`).
    pub scene_name: String,
    /// The sequence folder (`seq-01`) for 7-Scenes; RGB-D v2 scenes are one sequence each.
    pub sequence_name: Option<String>,
    pub split: Split,
    pub intrinsics: Intrinsics,
    /// Frames ascending by index.
    pub frames: Vec<RawFrame>,
}

impl RawSequence {
    /// `scene/seq-XX` or `scene`: the sequence's id and its folder under `data/`.
    pub fn id(&self) -> String {
        match &self.sequence_name {
            Some(seq) => format!("{}/{seq}", self.scene_name),
            None => self.scene_name.clone(),
        }
    }
}

/// The frames of a 7-Scenes frame folder, with every pose read (so a bad pose file fails
/// early).
pub fn frames_of_folder(folder: &FrameFolder) -> Result<Vec<RawFrame>> {
    folder
        .indices
        .iter()
        .map(|&index| {
            Ok(RawFrame {
                index,
                color_path: folder.color_path(index),
                depth_path: folder.dir.join(format!("frame-{index:06}.depth.png")),
                camera_to_world: folder.read_pose(index)?,
            })
        })
        .collect()
}

/// The sequences of a 7-Scenes root with their benchmark splits (see the module doc).
/// Every pose file is read here, so a bad one fails before any work is done.
pub fn sevenscenes_sequences(
    root: &Path,
    intrinsics: Option<Intrinsics>,
) -> Result<Vec<RawSequence>> {
    let mut out = Vec::new();
    for scene in sevenscenes::open_root(root, intrinsics)? {
        let val_sequence = (scene.train_sequences.len() >= 2)
            .then(|| scene.train_sequences.iter().max().copied())
            .flatten();
        for seq in &scene.sequences {
            let split = match scene.split_of(seq.number) {
                sevenscenes::OfficialSplit::Train if Some(seq.number) == val_sequence => Split::Val,
                sevenscenes::OfficialSplit::Train => Split::Train,
                sevenscenes::OfficialSplit::Test => Split::Test,
                sevenscenes::OfficialSplit::Unlisted => continue,
            };
            out.push(RawSequence {
                scene_name: scene.name.clone(),
                sequence_name: Some(seq.name.clone()),
                split,
                intrinsics: seq.frames.intrinsics,
                frames: frames_of_folder(&seq.frames)?,
            });
        }
    }
    Ok(out)
}

/// The benchmark split of an RGB-D Scenes v2 scene number.
pub fn rgbdv2_split(number: u32) -> Option<Split> {
    match number {
        1..=8 => Some(Split::Train),
        9..=10 => Some(Split::Val),
        11..=14 => Some(Split::Test),
        _ => None,
    }
}

/// The scenes of an RGB-D Scenes v2 root, one sequence each, with the paper's splits.
pub fn rgbdv2_sequences(root: &Path, intrinsics: Option<Intrinsics>) -> Result<Vec<RawSequence>> {
    rgbdv2::open_root(root, intrinsics)?
        .into_iter()
        .map(|scene| {
            let split = rgbdv2_split(scene.number).ok_or_else(|| DataError::Format {
                path: root.join("imgs").join(format!("scene_{:02}", scene.number)),
                reason: "RGB-D Scenes v2 has scenes 01-14 only".into(),
            })?;
            Ok(RawSequence {
                scene_name: scene.name,
                sequence_name: None,
                split,
                intrinsics: scene.intrinsics,
                frames: scene
                    .frames
                    .into_iter()
                    .map(|f| RawFrame {
                        index: f.index,
                        color_path: f.color_path,
                        depth_path: f.depth_path,
                        camera_to_world: f.camera_to_world,
                    })
                    .collect(),
            })
        })
        .collect()
}
