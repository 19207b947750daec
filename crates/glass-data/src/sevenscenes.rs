//! The raw Microsoft 7-Scenes layout (after unzipping the per-scene and per-sequence zips):
//!
//! ```text
//! <scene>/TrainSplit.txt, TestSplit.txt     lines "sequence1", "sequence2" ...
//! <scene>/seq-XX/frame-XXXXXX.color.png     (or .color.jpg) 640x480 RGB
//! <scene>/seq-XX/frame-XXXXXX.depth.png     u16 mm, 65535 (and 0) invalid
//! <scene>/seq-XX/frame-XXXXXX.pose.txt      4x4 camera-to-world
//! ```
//!
//! 7-Scenes ships no intrinsics file; its readme gives the depth camera's defaults (585, 585,
//! 320, 240) = [`Intrinsics::KINECT_V1`], used unless a `camera-intrinsics.txt` is present in
//! the sequence folder or the scene folder (or the caller passes intrinsics).

use std::path::{Path, PathBuf};

use glass_geometry::Intrinsics;

use crate::error::{DataError, Result};
use crate::frames::FrameFolder;

/// One sequence (`seq-XX`) of a scene.
#[derive(Debug, Clone)]
pub struct SevenScenesSequence {
    /// The XX of `seq-XX`.
    pub number: u32,
    /// The folder name, `seq-XX`.
    pub name: String,
    pub frames: FrameFolder,
}

/// Which official split a sequence is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OfficialSplit {
    Train,
    Test,
    /// In neither split file.
    Unlisted,
}

/// One scene folder.
#[derive(Debug, Clone)]
pub struct SevenScenesScene {
    /// The folder name (`chess`, `redkitchen` ...).
    pub name: String,
    pub dir: PathBuf,
    /// Sequence numbers of TrainSplit.txt.
    pub train_sequences: Vec<u32>,
    /// Sequence numbers of TestSplit.txt.
    pub test_sequences: Vec<u32>,
    /// Every `seq-XX` folder, ascending by number.
    pub sequences: Vec<SevenScenesSequence>,
}

impl SevenScenesScene {
    /// The official split of a sequence number.
    pub fn split_of(&self, number: u32) -> OfficialSplit {
        if self.train_sequences.contains(&number) {
            OfficialSplit::Train
        } else if self.test_sequences.contains(&number) {
            OfficialSplit::Test
        } else {
            OfficialSplit::Unlisted
        }
    }
}

/// Parses a 7-Scenes split file: one `sequenceN` per line (CRLF, blank lines and surrounding
/// whitespace allowed). Errors name the file and the line.
pub fn read_split_file(path: impl AsRef<Path>) -> Result<Vec<u32>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| DataError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut numbers = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let number = line
            .strip_prefix("sequence")
            .and_then(|d| d.trim().parse::<u32>().ok())
            .ok_or_else(|| DataError::Format {
                path: path.to_owned(),
                reason: format!("line {}: expected 'sequenceN', found '{line}'", n + 1),
            })?;
        if numbers.contains(&number) {
            return Err(DataError::Format {
                path: path.to_owned(),
                reason: format!("line {}: sequence{number} is listed twice", n + 1),
            });
        }
        numbers.push(number);
    }
    Ok(numbers)
}

fn list_dir(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let entries = std::fs::read_dir(dir).map_err(|source| DataError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut out: Vec<(String, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .filter(|(_, p)| p.is_dir())
        .collect();
    out.sort();
    Ok(out)
}

/// The intrinsics of a sequence: an explicit override, else `camera-intrinsics.txt` of the
/// sequence, else that of the scene, else [`Intrinsics::KINECT_V1`].
fn sequence_intrinsics(
    scene_dir: &Path,
    seq_dir: &Path,
    explicit: Option<Intrinsics>,
) -> Result<Intrinsics> {
    if let Some(k) = explicit {
        return Ok(k);
    }
    for dir in [seq_dir, scene_dir] {
        let file = dir.join("camera-intrinsics.txt");
        if file.is_file() {
            return Ok(Intrinsics::read(file)?);
        }
    }
    Ok(Intrinsics::KINECT_V1)
}

/// Opens one scene folder: its split files (both required) and every `seq-XX` folder. A
/// sequence named in a split file must exist, and none may be in both.
pub fn open_scene(
    dir: impl AsRef<Path>,
    intrinsics: Option<Intrinsics>,
) -> Result<SevenScenesScene> {
    let dir = dir.as_ref().to_owned();
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let train_sequences = read_split_file(dir.join("TrainSplit.txt"))?;
    let test_sequences = read_split_file(dir.join("TestSplit.txt"))?;
    let mut sequences = Vec::new();
    for (folder, path) in list_dir(&dir)? {
        let Some(number) = folder.strip_prefix("seq-").and_then(|d| d.parse().ok()) else {
            continue;
        };
        let k = sequence_intrinsics(&dir, &path, intrinsics)?;
        sequences.push(SevenScenesSequence {
            number,
            name: folder,
            frames: FrameFolder::open(&path, Some(k))?,
        });
    }
    sequences.sort_by_key(|s| s.number);
    check_splits(&dir, &train_sequences, &test_sequences, &sequences)?;
    Ok(SevenScenesScene {
        name,
        dir,
        train_sequences,
        test_sequences,
        sequences,
    })
}

fn check_splits(
    dir: &Path,
    train: &[u32],
    test: &[u32],
    sequences: &[SevenScenesSequence],
) -> Result<()> {
    for (file, numbers) in [("TrainSplit.txt", train), ("TestSplit.txt", test)] {
        for n in numbers {
            if !sequences.iter().any(|s| s.number == *n) {
                return Err(DataError::Format {
                    path: dir.join(file),
                    reason: format!("lists sequence{n} but there is no seq-{n:02} folder"),
                });
            }
        }
    }
    if let Some(n) = train.iter().find(|n| test.contains(n)) {
        return Err(DataError::Format {
            path: dir.join("TestSplit.txt"),
            reason: format!("sequence{n} is in both TrainSplit.txt and TestSplit.txt"),
        });
    }
    Ok(())
}

/// Opens a 7-Scenes root: either one scene folder (it has `TrainSplit.txt`) or a folder of
/// scene folders (each with `TrainSplit.txt`), ascending by name.
pub fn open_root(
    root: impl AsRef<Path>,
    intrinsics: Option<Intrinsics>,
) -> Result<Vec<SevenScenesScene>> {
    let root = root.as_ref();
    if root.join("TrainSplit.txt").is_file() {
        return Ok(vec![open_scene(root, intrinsics)?]);
    }
    let scenes: Vec<SevenScenesScene> = list_dir(root)?
        .into_iter()
        .filter(|(_, p)| p.join("TrainSplit.txt").is_file())
        .map(|(_, p)| open_scene(p, intrinsics))
        .collect::<Result<_>>()?;
    if scenes.is_empty() {
        return Err(DataError::Format {
            path: root.to_owned(),
            reason: "no 7-Scenes scene here: expected <scene>/TrainSplit.txt and \
                     <scene>/seq-XX/ folders (unzip the scene and sequence zips first)"
                .into(),
        });
    }
    Ok(scenes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_files_allow_crlf_and_blank_lines_and_name_bad_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("TrainSplit.txt");
        std::fs::write(&p, "sequence1\r\n\r\n  sequence02 \r\nsequence11").unwrap();
        assert_eq!(read_split_file(&p).unwrap(), vec![1, 2, 11]);
        std::fs::write(&p, "sequence1\nseq-2\n").unwrap();
        let msg = read_split_file(&p).unwrap_err().to_string();
        assert!(
            msg.contains("TrainSplit.txt") && msg.contains("line 2") && msg.contains("seq-2"),
            "{msg}"
        );
        std::fs::write(&p, "sequence1\nsequence1\n").unwrap();
        assert!(read_split_file(&p)
            .unwrap_err()
            .to_string()
            .contains("twice"));
    }
}
