//! Writes synthetic scenes in the 7-Scenes raw layout:
//!
//! ```text
//! <out>/contact-sheet.png                 a few frames with their depth, for a person
//! <out>/synth.txt                         the settings that made the data
//! <out>/<scene>/camera-intrinsics.txt     3x3 K (numpy text layout), per room with the wide
//!                                         variety
//! <out>/<scene>/TrainSplit.txt            "sequence1" lines, as 7-Scenes
//! <out>/<scene>/TestSplit.txt
//! <out>/<scene>/seq-01/camera-intrinsics.txt       the same K, so the folder reads alone
//! <out>/<scene>/seq-01/frame-000000.color.png      8-bit RGB
//! <out>/<scene>/seq-01/frame-000000.depth.png      16-bit depth in mm, 0 = invalid
//! <out>/<scene>/seq-01/frame-000000.pose.txt       4x4 camera-to-world (7-Scenes text)
//! ```
//!
//! Scenes are named `synth-000`, `synth-001`, ... Every file is written atomically.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::Mutex;

use glass_geometry::{Intrinsics, Se3};
use image::{ImageBuffer, Luma, RgbImage};
use rayon::prelude::*;

use super::contact_sheet::{contact_sheet, contact_sheet_sized};
use super::layout::{random_room, SceneDetail};
use super::noise::{SensorModel, SensorOptions};
use super::render::{render, RenderCamera};
use super::scene::Scene;
use super::trajectory::{hand_held_with, CameraModel, WalkPlan};
use super::variety::{room_intrinsics, SensorVariety, Variety};
use crate::error::{DataError, Result};
use crate::frames::FrameFolder;
use crate::io::{write_atomic, write_png_rgb};

/// What to render.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Number of scenes (rooms).
    pub scenes: u32,
    /// Frames per scene, split evenly over the sequences.
    pub frames_per_scene: u32,
    /// Sequences (separate walks) per scene; the last third of them (at least one when there
    /// are two or more) form the test split.
    pub sequences: u32,
    pub seed: u64,
    /// Image size in pixels.
    pub width: usize,
    pub height: usize,
    /// The camera of every room with the narrow variety (the wide one draws one per room).
    pub intrinsics: Intrinsics,
    pub sensor: SensorOptions,
    /// Texture and shadow-map resolution ([`SceneDetail::FULL`] unless testing).
    pub detail: SceneDetail,
    /// Render only this walk: `(scene, sequence)`, 0-based, of the dataset these settings make
    /// (the same frames as in the whole dataset: a room and its walks depend on the seed and
    /// their indices only); its split file lists just that sequence.
    pub only_walk: Option<(u32, u32)>,
    /// How the walks of a room relate: each roams from its own start (the default), or all
    /// tour the same stations of the room (held-out walks then view what training walks viewed).
    pub walks: WalkPlan,
    /// How much rooms, cameras and sensors vary ([`Variety::Narrow`]: today's renderer).
    pub variety: Variety,
    /// Rooms on the contact sheet: up to 4 show two frames each; more show one frame each
    /// (the middle of the first walk), four rooms to a row.
    pub sheet_rooms: u32,
}

impl Default for SynthConfig {
    /// 4 scenes x 300 frames (3 sequences of 100: train, val and test once prepared), 640x480,
    /// Kinect v1 intrinsics, all sensor effects on.
    fn default() -> Self {
        Self {
            scenes: 4,
            frames_per_scene: 300,
            sequences: 3,
            seed: 0,
            width: 640,
            height: 480,
            intrinsics: Intrinsics::KINECT_V1,
            sensor: SensorOptions::default(),
            detail: SceneDetail::FULL,
            only_walk: None,
            walks: WalkPlan::Roaming,
            variety: Variety::Narrow,
            sheet_rooms: 4,
        }
    }
}

/// Frame numbers have six digits in 7-Scenes names.
const MAX_FRAMES_PER_SEQUENCE: u32 = 1_000_000;

impl SynthConfig {
    /// Rejects settings that cannot make a dataset.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Err(DataError::InvalidSettings { reason });
        if self.scenes == 0 {
            return bad("at least one scene is needed".into());
        }
        if self.sequences == 0 {
            return bad("at least one sequence per scene is needed".into());
        }
        if self.frames_per_scene < self.sequences {
            return bad(format!(
                "{} frames cannot fill {} sequences (need at least one frame each)",
                self.frames_per_scene, self.sequences
            ));
        }
        if self.frames_per_scene / self.sequences >= MAX_FRAMES_PER_SEQUENCE {
            return bad(format!(
                "at most {} frames per sequence",
                MAX_FRAMES_PER_SEQUENCE - 1
            ));
        }
        if let Some((scene, sequence)) = self.only_walk {
            if scene >= self.scenes || sequence >= self.sequences {
                return bad(format!(
                    "walk {} of room {} is not in {} rooms of {} walks",
                    sequence + 1,
                    scene,
                    self.scenes,
                    self.sequences
                ));
            }
        }
        if self.width < 8 || self.height < 8 || self.width > 8192 || self.height > 8192 {
            return bad(format!(
                "image size {}x{} is outside 8..=8192",
                self.width, self.height
            ));
        }
        Ok(())
    }

    /// Frames in sequence `sequence` (0-based): an even split, the first ones one longer.
    pub fn sequence_frames(&self, sequence: u32) -> u32 {
        let base = self.frames_per_scene / self.sequences;
        base + u32::from(sequence < self.frames_per_scene % self.sequences)
    }

    /// Whether sequence `sequence` (0-based) is in the test split.
    pub fn is_test_sequence(&self, sequence: u32) -> bool {
        let test = if self.sequences >= 2 {
            self.sequences.div_ceil(3)
        } else {
            0
        };
        sequence >= self.sequences - test
    }

    /// The camera of room 0 (of every room with the narrow variety).
    pub fn camera(&self) -> CameraModel {
        self.room_camera(0)
    }

    /// The camera of room `scene_index`.
    pub fn room_camera(&self, scene_index: u32) -> CameraModel {
        CameraModel {
            intrinsics: room_intrinsics(
                self.variety,
                self.intrinsics,
                self.seed,
                scene_index,
                self.width,
                self.height,
            ),
            width: self.width,
            height: self.height,
        }
    }
}

/// The folder name of scene `index`.
pub fn scene_name(index: u32) -> String {
    format!("synth-{index:03}")
}

/// The folder name of sequence `sequence` (0-based): `seq-01`, ...
pub fn sequence_name(sequence: u32) -> String {
    format!("seq-{:02}", sequence + 1)
}

/// What was written.
#[derive(Debug, Clone)]
pub struct SynthSummary {
    pub scene_dirs: Vec<PathBuf>,
    pub frames_written: u64,
    pub contact_sheet: PathBuf,
    /// Mean camera translation between consecutive frames (metres).
    pub mean_step_m: f64,
    /// Largest rotation between consecutive frames (degrees).
    pub max_turn_deg: f64,
    /// Frames whose view failed the trajectory checks (normally 0).
    pub failed_view_frames: usize,
}

/// Threads that write encoded files: `write_atomic` syncs every file to disk (several ms
/// each), which would leave the rendering threads idle if they wrote themselves.
const IO_THREADS: usize = 3;
/// Encoded frames waiting to be written (bounds the memory to a few tens of MB).
const IO_QUEUE_FRAMES: usize = 16;

/// The encoded files of one frame, waiting for an I/O thread.
struct FrameFiles {
    files: Vec<(PathBuf, Vec<u8>)>,
}

/// Renders and writes the dataset under `out`. `out` must be absent or an empty folder unless
/// `overwrite`, which writes into it (replacing files of the same name and removing stale
/// frames from the sequence folders it writes). `on_frame` is called once per frame written,
/// from any thread.
pub fn write_dataset(
    out: &Path,
    config: &SynthConfig,
    overwrite: bool,
    on_frame: &(dyn Fn() + Sync),
) -> Result<SynthSummary> {
    config.validate()?;
    check_output(out, overwrite)?;
    let (sender, receiver) = std::sync::mpsc::sync_channel::<FrameFiles>(IO_QUEUE_FRAMES);
    let receiver = Mutex::new(receiver);
    let io_error: Mutex<Option<DataError>> = Mutex::new(None);
    let rendered = std::thread::scope(|scope| {
        for _ in 0..IO_THREADS {
            scope.spawn(|| write_queued(&receiver, &io_error, on_frame));
        }
        let result = render_scenes(out, config, overwrite, &sender, &io_error);
        // Closing the queue lets the I/O threads finish; the scope waits for them.
        drop(sender);
        result
    });
    if let Some(error) = io_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(error);
    }
    let summary = rendered?;
    write_atomic(out.join("synth.txt"), settings_text(config).as_bytes())?;
    write_contact_sheet(out, config, &summary.contact_sheet)?;
    Ok(summary)
}

/// An I/O thread: writes queued frames until the queue closes; keeps the first error.
fn write_queued(
    receiver: &Mutex<Receiver<FrameFiles>>,
    io_error: &Mutex<Option<DataError>>,
    on_frame: &(dyn Fn() + Sync),
) {
    loop {
        let next = receiver.lock().unwrap_or_else(|p| p.into_inner()).recv();
        let Ok(frame) = next else {
            return;
        };
        let written = frame
            .files
            .iter()
            .try_for_each(|(path, bytes)| write_atomic(path, bytes));
        match written {
            Ok(()) => on_frame(),
            Err(error) => {
                let mut slot = io_error.lock().unwrap_or_else(|p| p.into_inner());
                slot.get_or_insert(error);
            }
        }
    }
}

/// Generates every scene and queues its frames; returns the motion statistics.
fn render_scenes(
    out: &Path,
    config: &SynthConfig,
    overwrite: bool,
    sender: &SyncSender<FrameFiles>,
    io_error: &Mutex<Option<DataError>>,
) -> Result<SynthSummary> {
    let mut summary = SynthSummary {
        scene_dirs: Vec::new(),
        frames_written: 0,
        contact_sheet: out.join("contact-sheet.png"),
        mean_step_m: 0.0,
        max_turn_deg: 0.0,
        failed_view_frames: 0,
    };
    let mut steps = (0.0f64, 0usize);
    for scene_index in 0..config.scenes {
        if config.only_walk.is_some_and(|(s, _)| s != scene_index) {
            continue;
        }
        let scene_dir = out.join(scene_name(scene_index));
        let scene = random_room(config.variety, config.seed, scene_index, config.detail);
        let camera = config.room_camera(scene_index);
        write_scene_files(&scene_dir, config, &camera.intrinsics)?;
        for sequence in 0..config.sequences {
            if config.only_walk.is_some_and(|(_, q)| q != sequence) {
                continue;
            }
            let job = SequenceJob {
                scene: &scene,
                scene_dir: &scene_dir,
                config,
                camera,
                scene_index,
                sequence,
            };
            let poses = job.render(overwrite, sender, io_error, &mut summary)?;
            for pair in poses.windows(2) {
                steps.0 += pair[0].translation_error_m(&pair[1]);
                steps.1 += 1;
                summary.max_turn_deg = summary
                    .max_turn_deg
                    .max(pair[0].rotation_error_deg(&pair[1]));
            }
        }
        summary.scene_dirs.push(scene_dir);
    }
    summary.mean_step_m = steps.0 / steps.1.max(1) as f64;
    Ok(summary)
}

/// `out` may be absent or an empty folder; anything else needs `overwrite`.
fn check_output(out: &Path, overwrite: bool) -> Result<()> {
    let io_err = |source| DataError::Io {
        path: out.to_owned(),
        source,
    };
    match std::fs::metadata(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(source) => Err(io_err(source)),
        Ok(meta) if !meta.is_dir() => Err(DataError::OutputNotEmpty {
            path: out.to_owned(),
        }),
        Ok(_) => {
            let empty = std::fs::read_dir(out).map_err(io_err)?.next().is_none();
            if empty || overwrite {
                Ok(())
            } else {
                Err(DataError::OutputNotEmpty {
                    path: out.to_owned(),
                })
            }
        }
    }
}

fn write_scene_files(scene_dir: &Path, config: &SynthConfig, k: &Intrinsics) -> Result<()> {
    write_atomic(
        scene_dir.join("camera-intrinsics.txt"),
        intrinsics_text(k).as_bytes(),
    )?;
    let split = |test: bool| -> String {
        (0..config.sequences)
            .filter(|&q| config.only_walk.is_none_or(|(_, only)| only == q))
            .filter(|&q| config.is_test_sequence(q) == test)
            .map(|q| format!("sequence{}\n", q + 1))
            .collect()
    };
    write_atomic(scene_dir.join("TrainSplit.txt"), split(false).as_bytes())?;
    write_atomic(scene_dir.join("TestSplit.txt"), split(true).as_bytes())
}

/// One sequence of one scene.
struct SequenceJob<'a> {
    scene: &'a Scene,
    scene_dir: &'a Path,
    config: &'a SynthConfig,
    /// This room's camera.
    camera: CameraModel,
    scene_index: u32,
    sequence: u32,
}

impl SequenceJob<'_> {
    /// Renders and encodes the frames (in parallel) and queues them for writing; returns the
    /// poses. Stops early when an I/O thread has failed.
    fn render(
        &self,
        overwrite: bool,
        sender: &SyncSender<FrameFiles>,
        io_error: &Mutex<Option<DataError>>,
        summary: &mut SynthSummary,
    ) -> Result<Vec<Se3>> {
        let config = self.config;
        let dir = self.scene_dir.join(sequence_name(self.sequence));
        if overwrite {
            remove_stale_frames(&dir)?;
        }
        let intrinsics = intrinsics_text(&self.camera.intrinsics);
        write_atomic(dir.join("camera-intrinsics.txt"), intrinsics.as_bytes())?;
        let frames = config.sequence_frames(self.sequence) as usize;
        let (seed, scene, sequence) = (config.seed, self.scene_index, self.sequence);
        let model = self.camera;
        let trajectory = hand_held_with(
            self.scene,
            model,
            frames,
            seed,
            scene,
            sequence,
            config.walks,
        );
        let variety = SensorVariety::draw(config.variety, seed, scene, sequence);
        let sensor = SensorModel::with_variety(config.sensor, seed, scene, sequence, variety);
        trajectory
            .camera_to_world
            .par_iter()
            .enumerate()
            .try_for_each(|(index, pose)| {
                if io_error.lock().map(|e| e.is_some()).unwrap_or(true) {
                    return Ok(()); // the I/O error is reported by the caller
                }
                let camera = RenderCamera {
                    intrinsics: model.intrinsics,
                    width: config.width,
                    height: config.height,
                    camera_to_world: *pose,
                };
                let (rgb, depth_mm) = sensor_frame(self.scene, &camera, &sensor, index);
                let files = encode_frame(&dir, index, &rgb, &depth_mm, config, pose)?;
                sender.send(files).map_err(|_| DataError::Write {
                    path: dir.clone(),
                    source: std::io::Error::other("the file writers stopped"),
                })
            })?;
        summary.frames_written += frames as u64;
        summary.failed_view_frames += trajectory.failed_frames;
        Ok(trajectory.camera_to_world)
    }
}

/// Renders one frame and passes it through the sensor: (colour, depth in mm row-major).
pub fn sensor_frame(
    scene: &Scene,
    camera: &RenderCamera,
    sensor: &SensorModel,
    index: usize,
) -> (RgbImage, Vec<u16>) {
    let rendered = render(scene, camera);
    let rgb = sensor.image(&rendered, index);
    let depth_mm = sensor.depth_mm(&rendered, &camera.intrinsics, index);
    (rgb, depth_mm)
}

fn frame_path(dir: &Path, index: usize, suffix: &str) -> PathBuf {
    dir.join(format!("frame-{index:06}.{suffix}"))
}

/// The three 7-Scenes files of a frame, encoded.
fn encode_frame(
    dir: &Path,
    index: usize,
    rgb: &RgbImage,
    depth_mm: &[u16],
    config: &SynthConfig,
    pose: &Se3,
) -> Result<FrameFiles> {
    let colour_path = frame_path(dir, index, "color.png");
    let mut colour = Vec::new();
    rgb.write_to(
        &mut std::io::Cursor::new(&mut colour),
        image::ImageFormat::Png,
    )
    .map_err(|e| DataError::Image {
        path: colour_path.clone(),
        reason: e.to_string(),
    })?;
    let depth_path = frame_path(dir, index, "depth.png");
    let depth = encode_depth_png(&depth_path, depth_mm, config.width, config.height)?;
    let pose_path = frame_path(dir, index, "pose.txt");
    Ok(FrameFiles {
        files: vec![
            (colour_path, colour),
            (depth_path, depth),
            (pose_path, pose_text(pose).into_bytes()),
        ],
    })
}

/// A 16-bit greyscale PNG of `width x height` millimetre values.
pub fn encode_depth_png(
    path: &Path,
    depth_mm: &[u16],
    width: usize,
    height: usize,
) -> Result<Vec<u8>> {
    let image_err = |reason: String| DataError::Image {
        path: path.to_owned(),
        reason,
    };
    let image: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(width as u32, height as u32, depth_mm.to_vec()).ok_or_else(|| {
            image_err(format!(
                "{} depth values do not fill {width}x{height}",
                depth_mm.len()
            ))
        })?;
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| image_err(e.to_string()))?;
    Ok(bytes)
}

/// Deletes `frame-*` files of an earlier run so the folder holds only the new sequence.
fn remove_stale_frames(dir: &Path) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(DataError::Io {
                path: dir.to_owned(),
                source,
            })
        }
    };
    for entry in entries.filter_map(|e| e.ok()) {
        let name = entry.file_name().to_string_lossy().into_owned();
        let is_frame = name.starts_with("frame-")
            && [".color.png", ".color.jpg", ".depth.png", ".pose.txt"]
                .iter()
                .any(|s| name.ends_with(s));
        if is_frame {
            std::fs::remove_file(entry.path()).map_err(|source| DataError::Write {
                path: entry.path(),
                source,
            })?;
        }
    }
    Ok(())
}

/// `x` as C's `%.<precision>e` with at least `exp_digits` exponent digits (Rust's `{:e}`
/// writes `1e2`; 7-Scenes files were written by MSVC: `1.0000000e+002`).
fn c_exp(x: f64, precision: usize, exp_digits: usize) -> String {
    let s = format!("{x:.precision$e}");
    let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
    let exponent: i32 = exponent.parse().unwrap_or(0);
    let sign = if exponent < 0 { '-' } else { '+' };
    format!("{mantissa}e{sign}{:0exp_digits$}", exponent.abs())
}

/// A 4x4 pose in the 7-Scenes text layout: `%15.7e` fields, each followed by a tab, CRLF.
pub fn pose_text(camera_to_world: &Se3) -> String {
    let m = camera_to_world.matrix();
    let mut text = String::new();
    for r in 0..4 {
        for c in 0..4 {
            text.push_str(&format!("{:>15}\t", c_exp(m[(r, c)], 7, 3)));
        }
        text.push_str("\r\n");
    }
    text
}

/// The 3x3 intrinsics matrix as numpy's `savetxt` writes it (`%.18e`, spaces, LF).
pub fn intrinsics_text(k: &Intrinsics) -> String {
    k.matrix()
        .iter()
        .map(|row| {
            row.iter()
                .map(|&x| c_exp(x, 18, 2))
                .collect::<Vec<_>>()
                .join(" ")
                + "\n"
        })
        .collect()
}

fn settings_text(config: &SynthConfig) -> String {
    format!(
        "generator: glass synth (glass-data {})\nseed: {}\nscenes: {}\nframes_per_scene: {}\nsequences: {}\nsize: {}x{}\nintrinsics: {} {} {} {}\nimage_effects: {}\ndepth_noise: {}\n",
        env!("CARGO_PKG_VERSION"),
        config.seed,
        config.scenes,
        config.frames_per_scene,
        config.sequences,
        config.width,
        config.height,
        config.intrinsics.fx,
        config.intrinsics.fy,
        config.intrinsics.cx,
        config.intrinsics.cy,
        config.sensor.image_effects,
        config.sensor.depth_noise,
    ) + &config
        .only_walk
        .map(|(scene, seq)| format!("only: {} {}\n", scene_name(scene), sequence_name(seq)))
        .unwrap_or_default()
        // Only the wide variety says so: narrow settings files stay as they were.
        + match config.variety {
            Variety::Narrow => "",
            Variety::Wide => "variety: wide (intrinsics: per room, in each camera-intrinsics.txt)\n",
        }
}

/// Reads a few written frames back (through [`FrameFolder`], as any reader would) and writes
/// the contact sheet: up to 4 scenes, two frames each (the first sequence's first frame and
/// the middle of the last sequence).
fn write_contact_sheet(out: &Path, config: &SynthConfig, path: &Path) -> Result<()> {
    let mut frames = Vec::new();
    if config.sheet_rooms > 4 && config.only_walk.is_none() {
        for scene_index in 0..config.scenes.min(config.sheet_rooms) {
            let dir = out.join(scene_name(scene_index)).join(sequence_name(0));
            let frame = FrameFolder::open(&dir, None)?.read_frame(config.sequence_frames(0) / 2)?;
            frames.push((frame.rgb, frame.depth));
        }
        return write_png_rgb(path, &contact_sheet_sized(&frames, 4, 0.5, 5.0, 160));
    }
    // The first and the middle frame of a room's first and last walk; of one walk alone, its
    // first and middle frame.
    let rooms: Vec<(u32, [u32; 2])> = match config.only_walk {
        Some((scene, sequence)) => vec![(scene, [sequence, sequence])],
        None => (0..config.scenes.min(4))
            .map(|s| (s, [0, config.sequences - 1]))
            .collect(),
    };
    for (scene_index, [first, last]) in rooms {
        let picks = [(first, 0), (last, config.sequence_frames(last) / 2)];
        for (sequence, index) in picks {
            let dir = out
                .join(scene_name(scene_index))
                .join(sequence_name(sequence));
            let frame = FrameFolder::open(&dir, None)?.read_frame(index)?;
            frames.push((frame.rgb, frame.depth));
        }
    }
    write_png_rgb(path, &contact_sheet(&frames, 2, 0.5, 5.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_text_has_the_7scenes_layout_and_reads_back() {
        let pose = Se3::from_axis_angle(
            nalgebra::Vector3::new(0.1, -0.2, 0.3),
            nalgebra::Vector3::new(1.0837e-2, -2.5, 3.25),
        );
        let text = pose_text(&pose);
        let first = text.lines().next().unwrap();
        assert!(first.ends_with('\t') && text.ends_with("\r\n"), "{text:?}");
        assert_eq!(first.split('\t').next().unwrap().len(), 15);
        assert!(text.contains("1.0837000e-002"), "{text}");
        let back = Se3::parse_matrix_text(&text).unwrap();
        assert!(back.rotation_error_deg(&pose) < 1e-5 && back.translation_error_m(&pose) < 1e-7);
    }

    #[test]
    fn intrinsics_text_reads_back() {
        let text = intrinsics_text(&Intrinsics::KINECT_V1);
        assert!(
            text.starts_with("5.850000000000000000e+02 0.000000000000000000e+00 3.2"),
            "{text}"
        );
        assert_eq!(Intrinsics::parse(&text).unwrap(), Intrinsics::KINECT_V1);
    }

    #[test]
    fn splits_and_sequence_lengths() {
        let config = SynthConfig {
            frames_per_scene: 301,
            sequences: 3,
            ..SynthConfig::default()
        };
        assert_eq!(
            (0..3)
                .map(|q| config.sequence_frames(q))
                .collect::<Vec<_>>(),
            vec![101, 100, 100]
        );
        assert_eq!(
            (0..3)
                .map(|q| config.is_test_sequence(q))
                .collect::<Vec<_>>(),
            vec![false, false, true]
        );
        let one = SynthConfig {
            sequences: 1,
            ..SynthConfig::default()
        };
        assert!(!one.is_test_sequence(0));
    }

    #[test]
    fn bad_settings_are_rejected() {
        let bad = |c: SynthConfig| c.validate().unwrap_err().to_string();
        assert!(bad(SynthConfig {
            scenes: 0,
            ..Default::default()
        })
        .contains("scene"));
        assert!(bad(SynthConfig {
            frames_per_scene: 1,
            sequences: 2,
            ..Default::default()
        })
        .contains("1 frames"));
        assert!(bad(SynthConfig {
            width: 2,
            ..Default::default()
        })
        .contains("2x480"));
    }
}
