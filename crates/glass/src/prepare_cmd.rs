//! `glass prepare 7scenes|rgbdv2 --raw DIR --out DIR`: the 2D3D-MATR benchmark layout from
//! the raw downloads (method, layout and resume rules: `glass_data::prepare`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use glass_data::prepare::manifest::OutputState;
use glass_data::prepare::{prepare, DatasetKind, PrepareConfig, Progress};
use glass_data::DataError;
use glass_geometry::Intrinsics;
use indicatif::{ProgressBar, ProgressStyle};

use crate::BadInput;

/// The raw dataset to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Dataset {
    /// Microsoft 7-Scenes: <scene>/seq-XX/frame-XXXXXX.{color.png,depth.png,pose.txt} and
    /// <scene>/{Train,Test}Split.txt (unzip the scene and sequence zips first).
    #[value(name = "7scenes")]
    SevenScenes,
    /// RGB-D Scenes v2: imgs/scene_XX/NNNNN-{color,depth}.png and pc/XX.pose.
    #[value(name = "rgbdv2")]
    RgbdV2,
}

#[derive(Debug, clap::Args)]
pub struct PrepareArgs {
    /// Which raw dataset --raw holds.
    pub dataset: Dataset,
    /// The raw dataset folder (7-Scenes: a scene folder or a folder of scenes; RGB-D v2: the
    /// folder with imgs/ and pc/).
    #[arg(long)]
    pub raw: PathBuf,
    /// Output folder (created). A rerun with the same settings resumes it.
    #[arg(long)]
    pub out: PathBuf,
    /// Write into a non-empty output folder prepared otherwise, rewriting every file.
    #[arg(long)]
    pub force: bool,
    /// Consecutive depth frames fused into one fragment (one image per as many frames).
    #[arg(long, default_value_t = 25)]
    pub frames_per_fragment: usize,
    /// Voxel size of the fragments, m.
    #[arg(long, default_value_t = 0.025)]
    pub voxel_m: f32,
    /// Fuse every N-th pixel (in u and v) of each depth frame (1 = all; larger is faster).
    #[arg(long, default_value_t = 1)]
    pub pixel_stride: usize,
    /// Keep a voxel only when this many full-resolution depth samples fell in it (scaled by
    /// 1/stride^2 with --pixel-stride); drops flying pixels and one-off glimpses. 1 = keep all.
    #[arg(long, default_value_t = 8)]
    pub min_samples_per_voxel: usize,
    /// Smallest overlap of a kept pair (default: 0.5 for 7scenes, 0.3 for rgbdv2, the paper's).
    #[arg(long)]
    pub min_overlap: Option<f64>,
    /// Depth difference / 3D distance below which a point and a pixel overlap, m.
    #[arg(long, default_value_t = 0.0375)]
    pub overlap_tolerance_m: f64,
    /// Test every N-th image pixel (in u and v) on the image side of the overlap.
    #[arg(long, default_value_t = 4)]
    pub image_stride: usize,
    /// Pair an image only with fragments at most this many fragments away in its sequence.
    #[arg(long, default_value_t = 10)]
    pub max_fragment_gap: usize,
    /// Intrinsics file (3x3 matrix or "fx fy cx cy") for every sequence, instead of the
    /// dataset's (7-Scenes: 585 585 320 240; RGB-D v2: 570.3 570.3 320 240).
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Only these scenes (benchmark names, comma separated: redkitchen,chess or
    /// rgbd-scenes-v2-scene_01).
    #[arg(long, value_delimiter = ',')]
    pub scenes: Option<Vec<String>>,
    /// More query images per fragment block: every N-th frame of the block (N >= 1; default
    /// only its first frame, the paper's one image per fragment). For training sets; evaluate
    /// the paper's protocol on a benchmark prepared without it.
    #[arg(long, value_name = "N")]
    pub query_every: Option<usize>,
}

impl PrepareArgs {
    fn config(&self) -> Result<PrepareConfig> {
        let intrinsics = match &self.intrinsics {
            Some(path) => Some(Intrinsics::read(path).map_err(|e| BadInput(e.to_string()))?),
            None => None,
        };
        let defaults = PrepareConfig::default();
        Ok(PrepareConfig {
            frames_per_fragment: self.frames_per_fragment,
            voxel_m: self.voxel_m,
            pixel_stride: self.pixel_stride,
            min_samples_per_voxel: self.min_samples_per_voxel,
            min_overlap: self.min_overlap,
            overlap: glass_data::prepare::overlap::OverlapParams {
                tolerance_m: self.overlap_tolerance_m,
                image_stride: self.image_stride,
            },
            max_fragment_gap: self.max_fragment_gap,
            intrinsics,
            scenes: self.scenes.clone(),
            force: self.force,
            query_every: match self.query_every {
                Some(0) => return Err(BadInput("--query-every 0: must be >= 1".into()).into()),
                Some(n) => n,
                None => 0,
            },
            ..defaults
        })
    }

    fn kind(&self) -> DatasetKind {
        match self.dataset {
            Dataset::SevenScenes => DatasetKind::SevenScenes,
            Dataset::RgbdV2 => DatasetKind::RgbdV2,
        }
    }
}

fn progress_bar() -> ProgressBar {
    ProgressBar::new(0).with_style(
        ProgressStyle::with_template(
            "{msg:32} [{bar:40}] {pos}/{len} fragments, {elapsed} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    )
}

pub fn run(args: &PrepareArgs) -> Result<()> {
    // A missing folder is the dataset reader's to explain (which layout it expects).
    if args.raw.exists() {
        crate::require_dir("--raw", &args.raw)?;
    }
    let config = args.config()?;
    let bar = progress_bar();
    let on_progress = |event: Progress<'_>| match event {
        Progress::Planned { fragments, .. } => bar.set_length(fragments as u64),
        Progress::Fragment { sequence, .. } => {
            bar.set_message(format!("fusing {sequence}"));
            bar.inc(1);
        }
        Progress::Paired {
            sequence,
            candidates,
            kept,
        } => bar.println(format!(
            "{sequence}: {kept} of {candidates} candidate pairs kept"
        )),
    };
    let start = Instant::now();
    let report =
        prepare(args.kind(), &args.raw, &args.out, &config, &on_progress).map_err(|e| match e {
            DataError::OutputNotEmpty { .. } => {
                anyhow::Error::new(BadInput(format!("{e} (pass --force to write into it)")))
            }
            other => anyhow::Error::new(other).context(format!(
                "preparing {} from {}",
                args.kind().name(),
                args.raw.display()
            )),
        })?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let resumed = match report.state {
        OutputState::Resume => format!(
            ", {} fragments kept from the earlier run",
            report.fragments_reused
        ),
        _ => String::new(),
    };
    println!(
        "prepared {} in {seconds:.1} s: {} fragments fused{resumed}\n{}",
        args.out.display(),
        report.fragments_fused,
        report.summary.to_text().trim_end()
    );
    println!(
        "wrote {} (metadata/*.pkl, data/, manifest.json, summary.txt)",
        args.out
            .canonicalize()
            .with_context(|| format!("{} vanished", args.out.display()))?
            .display()
    );
    Ok(())
}
