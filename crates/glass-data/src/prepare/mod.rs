//! Building the 2D3D-MATR benchmark from the raw 7-Scenes or RGB-D Scenes v2 downloads
//! (`glass prepare`). 2D3D-MATR published its metadata but never the script that made it; this
//! is that script, following the paper's description, with every choice it leaves open
//! written down here.
//!
//! The method, per raw sequence (a 7-Scenes `seq-XX`, an RGB-D v2 scene):
//! 1. **Blocks.** The frames, in order, are cut into blocks of `F = 25` consecutive frames;
//!    trailing frames that do not fill a block are dropped (counted in the manifest).
//! 2. **Fragments** ([`fusion`]). The depth of a block's frames (mm, valid up to 6 m, every
//!    `pixel_stride`-th pixel) is back-projected and concatenated in the fragment frame, the
//!    camera frame of the block's first frame, then voxelised at 2.5 cm, keeping the voxels
//!    that at least 8 full-resolution depth samples support. Written as `(N, 3)` float32
//!    `.npy` in metres.
//! 3. **Images.** One RGB image per block: the block's first frame, with its depth PNG (with
//!    `query_every` N, also every N-th frame of the block after it, for more training pairs).
//! 4. **Pairs.** Every image is tried against every fragment of the *same sequence* whose
//!    block is within `max_fragment_gap` blocks of the image's (default 10 blocks, 250
//!    frames), except the image's own block: the image's depth is part of that fragment and
//!    its `cloud_to_image` would be the identity, a degenerate pair. Pairs across sequences
//!    are not made, so that a split by sequence (7-Scenes) never pairs an image of one split
//!    with a fragment of another. The window bounds the cost to linear in the sequence
//!    length and leaves out far-apart revisits, where the dataset's poses drift most.
//! 5. **Overlap** ([`overlap`]): min(cloud side, image side) with a 3.75 cm tolerance; a pair
//!    is kept when it is >= 0.5 (7-Scenes) or >= 0.3 (RGB-D v2), the paper's thresholds.
//! 6. **cloud_to_image** = `world_to_image_camera * fragment_to_world`
//!    = `inverse(pose_image) * pose_first_frame_of_fragment` (poses camera-to-world).
//! 7. **Splits** ([`source`]): RGB-D v2 scenes 1-8 / 9-10 / 11-14; 7-Scenes official test
//!    sequences, and val = the highest-numbered train sequence of each scene that has two or
//!    more.
//!
//! Output (`<out>/`), in the layout [`crate::matr::MatrBenchmark`] reads:
//! ```text
//! metadata/{train,val,test}.pkl              (7-Scenes also {train,val,test,trainval}-full.pkl,
//!                                             the names 2D3D-MATR's 7-Scenes loader opens)
//! data/<scene>/camera-intrinsics.txt
//! data/<sequence>/color_BBB.{png,jpg}        the image of block BBB (the raw file's bytes)
//! data/<sequence>/depth_BBB.png              its raw depth PNG
//! data/<sequence>/cloud_BBB.npy              the fragment of block BBB
//! manifest.json                              settings, rules, every fragment, image and pair
//! summary.txt                                pairs per split and scene, overlap statistics
//! prepare-settings.json                      written first: what a rerun must match to resume
//! ```
//! `<sequence>` is `<scene>/seq-XX` for 7-Scenes and `<scene>` for RGB-D v2.
//!
//! Resuming and overwriting: every file is written atomically, so a file that exists is
//! complete. A rerun into a folder prepared with the same settings keeps the fragments and
//! images already there (no fusion for them) and rewrites the derived files (metadata,
//! manifest, summary). A non-empty folder prepared otherwise (or not by this tool) is refused
//! unless `force`, which rewrites every file this run produces.

pub mod fusion;
pub mod manifest;
pub mod overlap;
pub mod source;
pub mod summary;

use std::path::{Path, PathBuf};

use glass_geometry::knn::KdTree3;
use glass_geometry::{DepthDecoding, DepthMap, GeometryError, Intrinsics, Se3};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rayon::prelude::*;

use crate::error::{DataError, Result};
use crate::formats::npy::{read_npy_points, write_npy_points};
use crate::io::{read_depth_png, read_rgb, write_atomic};
use crate::matr::{write_metadata, MatrPair};
use manifest::{
    check_output, write_json, FragmentRecord, ImageRecord, Manifest, OutputState, PairRecord,
    SequenceRecord, Settings, MANIFEST_FILE, SETTINGS_FILE, SUMMARY_FILE,
};
use overlap::{cloud_side_ratio, image_side_ratio, OverlapParams};
use source::{RawFrame, RawSequence, Split};
use summary::Summary;

/// Which raw dataset is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DatasetKind {
    SevenScenes,
    RgbdV2,
}

impl DatasetKind {
    /// The command-line name: `7scenes` or `rgbdv2`.
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::SevenScenes => "7scenes",
            DatasetKind::RgbdV2 => "rgbdv2",
        }
    }

    /// The paper's pair threshold: 0.5 for 7-Scenes, 0.3 for RGB-D v2.
    pub fn default_min_overlap(self) -> f64 {
        match self {
            DatasetKind::SevenScenes => 0.5,
            DatasetKind::RgbdV2 => 0.3,
        }
    }
}

/// Settings of a preparation; [`Default`] is the paper's.
#[derive(Debug, Clone, PartialEq)]
pub struct PrepareConfig {
    /// Consecutive depth frames fused into one fragment (and frames per image).
    pub frames_per_fragment: usize,
    /// Voxel size of the fragments, m.
    pub voxel_m: f32,
    /// Every `pixel_stride`-th pixel (in u and v) of each depth frame is fused; 1 = all.
    pub pixel_stride: usize,
    /// Full-resolution depth samples a voxel needs to be kept ([`fusion`]); 0 or 1 = all.
    pub min_samples_per_voxel: usize,
    /// Depth decoding (mm; beyond 6 m invalid, as 2D3D-MATR's back-projection).
    pub decoding: DepthDecoding,
    /// Smallest overlap of a kept pair; `None` = the dataset's paper threshold.
    pub min_overlap: Option<f64>,
    pub overlap: OverlapParams,
    /// Largest |image block - fragment block| of a candidate pair.
    pub max_fragment_gap: usize,
    /// Intrinsics for every sequence instead of the dataset's.
    pub intrinsics: Option<Intrinsics>,
    /// Only these scenes (by benchmark scene name), when given.
    pub scenes: Option<Vec<String>>,
    /// Write into a non-empty output folder prepared otherwise, rewriting every file.
    pub force: bool,
    /// Query images every this many frames of a block (0: only the block's first frame, the
    /// paper's one image per fragment). More query images give more training pairs; the images
    /// after the first are `color_BBB_OO` (block BBB, frame OO of it).
    pub query_every: usize,
}

impl Default for PrepareConfig {
    fn default() -> Self {
        Self {
            frames_per_fragment: 25,
            voxel_m: 0.025,
            pixel_stride: 1,
            min_samples_per_voxel: 8,
            decoding: DepthDecoding::default(),
            min_overlap: None,
            overlap: OverlapParams::default(),
            max_fragment_gap: 10,
            intrinsics: None,
            scenes: None,
            force: false,
            query_every: 0,
        }
    }
}

fn invalid(name: &'static str, value: impl ToString, reason: &str) -> DataError {
    DataError::Geometry(GeometryError::InvalidParameter {
        name,
        value: value.to_string(),
        reason: reason.to_owned(),
    })
}

impl PrepareConfig {
    /// Checks the ranges: counts >= 1, lengths finite and > 0, overlap in [0, 1].
    pub fn validate(&self) -> Result<()> {
        if self.frames_per_fragment == 0 {
            return Err(invalid(
                "frames_per_fragment",
                0,
                "a fragment needs at least one frame",
            ));
        }
        if self.pixel_stride == 0 || self.overlap.image_stride == 0 {
            return Err(invalid("pixel_stride", 0, "strides are at least 1"));
        }
        glass_geometry::voxel::check_voxel_size(self.voxel_m)?;
        let t = self.overlap.tolerance_m;
        if !(t.is_finite() && t > 0.0) {
            return Err(invalid(
                "overlap_tolerance_m",
                t,
                "must be a finite length > 0 m",
            ));
        }
        if let Some(m) = self.min_overlap {
            if !(0.0..=1.0).contains(&m) {
                return Err(invalid("min_overlap", m, "an overlap ratio is in [0, 1]"));
            }
        }
        Ok(())
    }

    fn settings(&self, kind: DatasetKind, raw: &Path) -> Settings {
        Settings {
            dataset: kind.name().to_owned(),
            // Canonical, so that a rerun from another working directory still resumes.
            raw_dir: std::fs::canonicalize(raw)
                .unwrap_or_else(|_| raw.to_owned())
                .display()
                .to_string(),
            frames_per_fragment: self.frames_per_fragment,
            // The f32's shortest decimal (0.025, not 0.02500000037): readable and exact.
            voxel_m: self
                .voxel_m
                .to_string()
                .parse()
                .unwrap_or(f64::from(self.voxel_m)),
            pixel_stride: self.pixel_stride,
            min_samples_per_voxel: self.min_samples_per_voxel,
            max_depth_m: self.decoding.max_depth_m,
            min_overlap: self.min_overlap.unwrap_or(kind.default_min_overlap()),
            overlap_tolerance_m: self.overlap.tolerance_m,
            image_stride: self.overlap.image_stride,
            max_fragment_gap: self.max_fragment_gap,
            intrinsics: self.intrinsics.map(|k| [k.fx, k.fy, k.cx, k.cy]),
            scenes: self.scenes.clone(),
            query_every: self.query_every,
        }
    }
}

/// What [`prepare`] reports as it goes.
#[derive(Debug, Clone, Copy)]
pub enum Progress<'a> {
    /// The work ahead.
    Planned { sequences: usize, fragments: usize },
    /// A fragment was fused (or, `reused`, kept from an earlier run).
    Fragment {
        sequence: &'a str,
        block: usize,
        reused: bool,
    },
    /// The pairs of a sequence were evaluated.
    Paired {
        sequence: &'a str,
        candidates: usize,
        kept: usize,
    },
}

/// What a preparation did.
#[derive(Debug, Clone)]
pub struct PrepareReport {
    pub out: PathBuf,
    pub state: OutputState,
    pub fragments_fused: usize,
    pub fragments_reused: usize,
    pub pairs: Vec<PairRecord>,
    pub summary: Summary,
}

/// Reads the raw sequences of a dataset with their splits, keeping `scenes` only when given.
pub fn load_sequences(
    kind: DatasetKind,
    raw: &Path,
    intrinsics: Option<Intrinsics>,
    scenes: Option<&[String]>,
) -> Result<Vec<RawSequence>> {
    let all = match kind {
        DatasetKind::SevenScenes => source::sevenscenes_sequences(raw, intrinsics)?,
        DatasetKind::RgbdV2 => source::rgbdv2_sequences(raw, intrinsics)?,
    };
    let Some(wanted) = scenes else {
        return Ok(all);
    };
    if let Some(missing) = wanted
        .iter()
        .find(|w| !all.iter().any(|s| &s.scene_name == *w))
    {
        let known: Vec<&str> = all.iter().map(|s| s.scene_name.as_str()).collect();
        return Err(DataError::Format {
            path: raw.to_owned(),
            reason: format!("no scene '{missing}' here (scenes: {})", known.join(", ")),
        });
    }
    Ok(all
        .into_iter()
        .filter(|s| wanted.contains(&s.scene_name))
        .collect())
}

/// Builds the benchmark of the raw dataset at `raw` into `out` (see the module doc).
pub fn prepare(
    kind: DatasetKind,
    raw: &Path,
    out: &Path,
    config: &PrepareConfig,
    progress: &(dyn Fn(Progress<'_>) + Sync),
) -> Result<PrepareReport> {
    config.validate()?;
    let sequences = load_sequences(kind, raw, config.intrinsics, config.scenes.as_deref())?;
    let settings = config.settings(kind, raw);
    // Before anything is written: a bad frame found half-way would leave a half-made folder.
    check_inputs(&sequences, config)?;
    let state = check_output(out, &settings, config.force)?;
    if out.is_dir() {
        remove_temporary_files(out)?;
    }
    write_json(&out.join(SETTINGS_FILE), &settings)?;
    write_scene_intrinsics(out, &sequences)?;
    let fragments_planned = sequences
        .iter()
        .map(|s| s.frames.len() / config.frames_per_fragment)
        .sum();
    progress(Progress::Planned {
        sequences: sequences.len(),
        fragments: fragments_planned,
    });
    let job = Job {
        out,
        config,
        min_overlap: settings.min_overlap,
        reuse: state == OutputState::Resume,
        progress,
    };
    let mut built = Built::default();
    for sequence in &sequences {
        job.sequence(sequence, &mut built)?;
    }
    let summary = Summary::new(
        built.fragments.len(),
        built.images.len(),
        built.candidates,
        &built.pairs,
    );
    write_metadata_files(out, kind, &built.pairs)?;
    write_manifest(out, kind, &settings, &built, &summary)?;
    write_atomic(out.join(SUMMARY_FILE), summary.to_text().as_bytes())?;
    Ok(PrepareReport {
        out: out.to_owned(),
        state,
        fragments_fused: built.fragments_fused,
        fragments_reused: built.fragments.len() - built.fragments_fused,
        pairs: built.pairs,
        summary,
    })
}

/// Removes the temporary files (`.tmp*`, see [`write_atomic`]) that a run killed while
/// writing left under `dir`.
fn remove_temporary_files(dir: &Path) -> Result<()> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| DataError::Io { path, source }
    };
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        if path.is_dir() {
            remove_temporary_files(&path)?;
        } else if path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with(".tmp"))
        {
            std::fs::remove_file(&path).map_err(io(&path))?;
        }
    }
    Ok(())
}

/// The width, height and colour type of an image file from its header (nothing decoded).
fn image_header(path: &Path) -> Result<(u32, u32, image::ColorType)> {
    use image::ImageDecoder;
    let io = |source| DataError::Io {
        path: path.to_owned(),
        source,
    };
    let bad = |e: image::ImageError| DataError::Image {
        path: path.to_owned(),
        reason: e.to_string(),
    };
    let decoder = image::ImageReader::open(path)
        .map_err(io)?
        .with_guessed_format()
        .map_err(io)?
        .into_decoder()
        .map_err(bad)?;
    let (w, h) = decoder.dimensions();
    Ok((w, h, decoder.color_type()))
}

/// Checks every frame that the preparation will read, before anything is written: colour and
/// depth files open as images, depth is 16-bit single-channel of the colour image's size, the
/// principal point lies in the image; the image of each block (its first frame) and its depth
/// decode in full. Files that are cut short after a valid header can still fail later, in the
/// fusion; the complete files written until then are kept and a rerun resumes them.
fn check_inputs(sequences: &[RawSequence], config: &PrepareConfig) -> Result<()> {
    let f = config.frames_per_fragment;
    let frames: Vec<(&RawSequence, usize, &RawFrame)> = sequences
        .iter()
        .flat_map(|s| {
            let used = s.frames.len() / f * f;
            s.frames[..used]
                .iter()
                .enumerate()
                .map(move |(i, fr)| (s, i, fr))
        })
        .collect();
    frames.par_iter().try_for_each(|&(seq, i, frame)| {
        let (w, h, _) = image_header(&frame.color_path)?;
        let (dw, dh, depth_type) = image_header(&frame.depth_path)?;
        if depth_type != image::ColorType::L16 {
            return Err(DataError::Format {
                path: frame.depth_path.clone(),
                reason: format!("depth must be a 16-bit single-channel PNG, found {depth_type:?}"),
            });
        }
        if (dw, dh) != (w, h) {
            return Err(DataError::Format {
                path: frame.depth_path.clone(),
                reason: format!(
                    "depth is {dw}x{dh}, expected {w}x{h} (the size of {})",
                    frame.color_path.display()
                ),
            });
        }
        let k = &seq.intrinsics;
        if !(k.cx > 0.0 && k.cx < f64::from(w) && k.cy > 0.0 && k.cy < f64::from(h)) {
            return Err(DataError::Format {
                path: frame.color_path.clone(),
                reason: format!(
                    "the principal point ({}, {}) of sequence {}'s intrinsics \
                     (camera-intrinsics.txt or --intrinsics) lies outside this {w}x{h} image",
                    k.cx,
                    k.cy,
                    seq.id()
                ),
            });
        }
        if i % f == 0 {
            let rgb = read_rgb(&frame.color_path)?;
            let size = (rgb.width() as usize, rgb.height() as usize);
            read_depth_png(&frame.depth_path, config.decoding, Some(size))?;
        }
        Ok(())
    })
}

/// `manifest.json`: the settings, the rules in words, and every sequence, fragment, image
/// and pair.
fn write_manifest(
    out: &Path,
    kind: DatasetKind,
    settings: &Settings,
    built: &Built,
    summary: &Summary,
) -> Result<()> {
    let manifest = Manifest {
        format: "glass-prepare/1",
        generator: format!("glass-data {}", env!("CARGO_PKG_VERSION")),
        settings,
        fragment_frame: "camera frame of the fragment's first depth frame (x right, y down, \
                         z forward), metres",
        overlap_definition: format!(
            "min(ratio_cloud, ratio_image); ratio_cloud = share of fragment points that project \
             (nearest pixel) into the image onto valid depth d with |z - d| <= {t} m; \
             ratio_image = share of valid image depth pixels (every {s}-th) with a fragment \
             point within {t} m",
            t = settings.overlap_tolerance_m,
            s = settings.image_stride
        ),
        pairing_rule: format!(
            "each image ({which} of a block of {f} frames) against the fragments of the \
             same sequence within {g} blocks, not its own block; kept when overlap >= {m}",
            which = if settings.query_every == 0 {
                "first frame".to_string()
            } else {
                format!("every {}-th frame", settings.query_every)
            },
            f = settings.frames_per_fragment,
            g = settings.max_fragment_gap,
            m = settings.min_overlap
        ),
        split_rule: match kind {
            DatasetKind::SevenScenes => {
                "official TestSplit.txt sequences = test; val = the highest-numbered \
                 TrainSplit.txt sequence of each scene with two or more; the rest = train"
            }
            DatasetKind::RgbdV2 => "scenes 1-8 train, 9-10 val, 11-14 test",
        },
        sequences: &built.sequences,
        fragments: &built.fragments,
        images: &built.images,
        pairs: &built.pairs,
        summary,
    };
    write_json(&out.join(MANIFEST_FILE), &manifest)
}

/// `data/<scene>/camera-intrinsics.txt`, one per scene: 2D3D-MATR reads one camera per scene,
/// so the sequences of a scene must agree.
fn write_scene_intrinsics(out: &Path, sequences: &[RawSequence]) -> Result<()> {
    let mut written: Vec<(&str, Intrinsics)> = Vec::new();
    for s in sequences {
        match written.iter().find(|(name, _)| *name == s.scene_name) {
            Some((_, k)) if *k == s.intrinsics => {}
            Some((_, k)) => {
                return Err(DataError::Format {
                    path: s
                        .frames
                        .first()
                        .map(|f| f.depth_path.clone())
                        .unwrap_or_default(),
                    reason: format!(
                        "sequence {} has intrinsics {:?} but another sequence of scene {} has \
                         {k:?}; 2D3D-MATR keeps one camera-intrinsics.txt per scene",
                        s.id(),
                        s.intrinsics,
                        s.scene_name
                    ),
                })
            }
            None => {
                let path = out
                    .join("data")
                    .join(&s.scene_name)
                    .join("camera-intrinsics.txt");
                write_atomic(path, intrinsics_text(&s.intrinsics).as_bytes())?;
                written.push((&s.scene_name, s.intrinsics));
            }
        }
    }
    Ok(())
}

/// K as `numpy.savetxt` writes a 3x3 float matrix (`%.18e`, LF).
fn intrinsics_text(k: &Intrinsics) -> String {
    k.matrix()
        .iter()
        .map(|row| {
            let cells: Vec<String> = row.iter().map(|x| format!("{x:.18e}")).collect();
            cells.join(" ") + "\n"
        })
        .collect()
}

/// The metadata pickles: `{split}.pkl`, and for 7-Scenes the names 2D3D-MATR's loader opens.
fn write_metadata_files(out: &Path, kind: DatasetKind, pairs: &[PairRecord]) -> Result<()> {
    let dir = out.join("metadata");
    let of = |splits: &[Split]| -> Vec<MatrPair> {
        pairs
            .iter()
            .filter(|p| splits.contains(&p.split))
            .map(matr_pair)
            .collect()
    };
    for split in Split::ALL {
        let entries = of(&[split]);
        write_metadata(dir.join(format!("{}.pkl", split.as_str())), &entries)?;
        if kind == DatasetKind::SevenScenes {
            write_metadata(dir.join(format!("{}-full.pkl", split.as_str())), &entries)?;
        }
    }
    if kind == DatasetKind::SevenScenes {
        write_metadata(
            dir.join("trainval-full.pkl"),
            &of(&[Split::Train, Split::Val]),
        )?;
    }
    Ok(())
}

fn matr_pair(p: &PairRecord) -> MatrPair {
    MatrPair {
        scene_name: p.scene_name.clone(),
        image_file: p.image_file.clone(),
        depth_file: p.depth_file.clone(),
        cloud_file: p.cloud_file.clone(),
        overlap: p.overlap,
        cloud_to_image: se3_of_rows(&p.cloud_to_image),
    }
}

/// The rigid transform of a row-major 4x4 that came from an [`Se3`] (exact, no projection).
fn se3_of_rows(m: &[[f64; 4]; 4]) -> Se3 {
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    Se3::new(
        Rotation3::from_matrix_unchecked(r),
        Vector3::new(m[0][3], m[1][3], m[2][3]),
    )
}

fn rows_of_se3(t: &Se3) -> [[f64; 4]; 4] {
    let m = t.matrix();
    [0, 1, 2, 3].map(|i| [0, 1, 2, 3].map(|j| m[(i, j)]))
}

/// What the sequences produced so far.
#[derive(Debug, Default)]
struct Built {
    sequences: Vec<SequenceRecord>,
    fragments: Vec<FragmentRecord>,
    images: Vec<ImageRecord>,
    pairs: Vec<PairRecord>,
    candidates: usize,
    fragments_fused: usize,
}

/// One preparation's fixed inputs.
struct Job<'a> {
    out: &'a Path,
    config: &'a PrepareConfig,
    min_overlap: f64,
    reuse: bool,
    progress: &'a (dyn Fn(Progress<'_>) + Sync),
}

impl Job<'_> {
    /// Fragments, images and pairs of one sequence.
    fn sequence(&self, seq: &RawSequence, built: &mut Built) -> Result<()> {
        let id = seq.id();
        let blocks: Vec<&[RawFrame]> = seq
            .frames
            .chunks_exact(self.config.frames_per_fragment)
            .collect();
        let mut clouds = Vec::with_capacity(blocks.len());
        for (block, frames) in blocks.iter().enumerate() {
            let (record, points) = self.fragment(seq, &id, block, frames)?;
            built.fragments_fused += usize::from(record.fused_points.is_some());
            built.fragments.push(record);
            clouds.push(points);
        }
        // The query images of every block: its first frame, and with `query_every` every
        // that many frames after it.
        let step = self.config.query_every;
        let queries: Vec<(usize, usize)> = (0..blocks.len())
            .flat_map(|block| {
                let offsets: Vec<usize> = if step == 0 {
                    vec![0]
                } else {
                    (0..self.config.frames_per_fragment).step_by(step).collect()
                };
                offsets.into_iter().map(move |o| (block, o))
            })
            .collect();
        let images: Vec<ImageRecord> = queries
            .par_iter()
            .map(|&(block, offset)| self.image(&id, block, offset, &blocks[block][offset]))
            .collect::<Result<_>>()?;
        let (candidates, pairs) = self.pairs(seq, &id, &blocks, &clouds, &images)?;
        (self.progress)(Progress::Paired {
            sequence: &id,
            candidates,
            kept: pairs.len(),
        });
        built.sequences.push(SequenceRecord {
            id: id.clone(),
            scene_name: seq.scene_name.clone(),
            split: seq.split,
            frames: seq.frames.len(),
            fragments: blocks.len(),
            dropped_frames: seq.frames.len() % self.config.frames_per_fragment,
        });
        built.images.extend(images);
        built.pairs.extend(pairs);
        built.candidates += candidates;
        Ok(())
    }

    /// Fuses a block into its fragment file, or reads the file of an earlier run back.
    fn fragment(
        &self,
        seq: &RawSequence,
        id: &str,
        block: usize,
        frames: &[RawFrame],
    ) -> Result<(FragmentRecord, Vec<[f32; 3]>)> {
        let cloud_file = format!("{id}/cloud_{block:03}.npy");
        let path = self.out.join("data").join(&cloud_file);
        let reused = self.reuse && path.is_file();
        let (points, fused_points) = if reused {
            (read_npy_points(&path)?, None)
        } else {
            let c = self.config;
            let params = fusion::FusionParams {
                decoding: c.decoding,
                pixel_stride: c.pixel_stride,
                voxel_m: c.voxel_m,
                min_samples: c.min_samples_per_voxel,
            };
            let fragment = fusion::build_fragment(frames, &seq.intrinsics, &params)?;
            write_npy_points(&path, &fragment.points)?;
            (fragment.points, Some(fragment.fused_points))
        };
        (self.progress)(Progress::Fragment {
            sequence: id,
            block,
            reused,
        });
        let record = FragmentRecord {
            sequence: id.to_owned(),
            block,
            first_frame: frames[0].index,
            last_frame: frames[frames.len() - 1].index,
            cloud_file,
            points: points.len(),
            fused_points,
        };
        Ok((record, points))
    }

    /// Copies a query image of a block (its frame `offset`) and that frame's depth byte for byte,
    /// after checking that both decode and have the same size; on a resume, files already
    /// there are kept.
    fn image(
        &self,
        id: &str,
        block: usize,
        offset: usize,
        frame: &RawFrame,
    ) -> Result<ImageRecord> {
        let extension = frame
            .color_path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_else(|| "png".into());
        let name = if offset == 0 {
            format!("{block:03}")
        } else {
            format!("{block:03}_{offset:02}")
        };
        let image_file = format!("{id}/color_{name}.{extension}");
        let depth_file = format!("{id}/depth_{name}.png");
        let data = self.out.join("data");
        let copies = [
            (&frame.color_path, data.join(&image_file)),
            (&frame.depth_path, data.join(&depth_file)),
        ];
        let missing: Vec<_> = copies
            .iter()
            .filter(|(_, target)| !(self.reuse && target.is_file()))
            .collect();
        if !missing.is_empty() {
            // Both must decode (and agree in size) before either is copied.
            self.check_image(frame)?;
        }
        for (source, target) in missing {
            let bytes = std::fs::read(source).map_err(|e| DataError::Io {
                path: source.to_path_buf(),
                source: e,
            })?;
            write_atomic(target, &bytes)?;
        }
        Ok(ImageRecord {
            sequence: id.to_owned(),
            block,
            frame: frame.index,
            image_file,
            depth_file,
        })
    }

    fn check_image(&self, frame: &RawFrame) -> Result<()> {
        let rgb = read_rgb(&frame.color_path)?;
        let size = (rgb.width() as usize, rgb.height() as usize);
        read_depth_png(&frame.depth_path, self.config.decoding, Some(size)).map(|_| ())
    }

    /// Evaluates the candidate pairs of a sequence (in parallel); returns the number of
    /// candidates and the kept pairs, ordered by image block then fragment block.
    fn pairs(
        &self,
        seq: &RawSequence,
        id: &str,
        blocks: &[&[RawFrame]],
        clouds: &[Vec<[f32; 3]>],
        images: &[ImageRecord],
    ) -> Result<(usize, Vec<PairRecord>)> {
        let n = blocks.len();
        let gap = self.config.max_fragment_gap;
        // (query image, fragment block): every image against the fragments near its block.
        let candidates: Vec<(usize, usize)> = images
            .iter()
            .enumerate()
            .flat_map(|(q, image)| {
                let i = image.block;
                (0..n)
                    .filter(move |&j| j != i && i.abs_diff(j) <= gap)
                    .map(move |j| (q, j))
            })
            .collect();
        let frame_of = |image: &ImageRecord| -> &RawFrame {
            let block = blocks[image.block];
            block
                .iter()
                .find(|f| f.index == image.frame)
                .expect("an image is a frame of its block")
        };
        let depths: Vec<DepthMap> = images
            .par_iter()
            .map(|image| read_depth_png(&frame_of(image).depth_path, self.config.decoding, None))
            .collect::<Result<_>>()?;
        let trees: Vec<KdTree3> = clouds
            .par_iter()
            .map(|c| KdTree3::new(c).map_err(DataError::from))
            .collect::<Result<_>>()?;
        let kept: Vec<Option<PairRecord>> = candidates
            .par_iter()
            .map(|&(q, j)| {
                let cloud_to_image =
                    frame_of(&images[q]).camera_to_world.inverse() * blocks[j][0].camera_to_world;
                let input = PairInput {
                    seq,
                    id,
                    image: &images[q],
                    image_depth: &depths[q],
                    fragment_block: j,
                    cloud: &clouds[j],
                    tree: &trees[j],
                    cloud_to_image,
                };
                self.evaluate(&input)
            })
            .collect::<Result<_>>()?;
        Ok((candidates.len(), kept.into_iter().flatten().collect()))
    }

    /// The overlap of one candidate; `None` below the threshold. The cheap cloud side runs
    /// first: when it alone is below the threshold the minimum is too.
    fn evaluate(&self, p: &PairInput<'_>) -> Result<Option<PairRecord>> {
        let params = &self.config.overlap;
        let k = &p.seq.intrinsics;
        let ratio_cloud = cloud_side_ratio(
            p.cloud,
            p.image_depth,
            k,
            &p.cloud_to_image,
            params.tolerance_m,
        );
        if ratio_cloud < self.min_overlap {
            return Ok(None);
        }
        let ratio_image = image_side_ratio(
            p.tree,
            p.image_depth,
            k,
            &p.cloud_to_image,
            params.tolerance_m,
            params.image_stride,
        )?;
        let overlap = ratio_cloud.min(ratio_image);
        if overlap < self.min_overlap {
            return Ok(None);
        }
        Ok(Some(PairRecord {
            split: p.seq.split,
            scene_name: p.seq.scene_name.clone(),
            sequence: p.id.to_owned(),
            image_block: p.image.block,
            image_frame: p.image.frame,
            fragment_block: p.fragment_block,
            image_file: p.image.image_file.clone(),
            depth_file: p.image.depth_file.clone(),
            cloud_file: format!("{}/cloud_{:03}.npy", p.id, p.fragment_block),
            overlap,
            ratio_cloud,
            ratio_image,
            cloud_to_image: rows_of_se3(&p.cloud_to_image),
        }))
    }
}

/// Everything one candidate pair needs.
struct PairInput<'a> {
    seq: &'a RawSequence,
    id: &'a str,
    image: &'a ImageRecord,
    image_depth: &'a DepthMap,
    fragment_block: usize,
    cloud: &'a [[f32; 3]],
    tree: &'a KdTree3,
    cloud_to_image: Se3,
}
