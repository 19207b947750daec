//! `glass synth`: render synthetic indoor RGB-D scenes in the 7-Scenes raw layout
//! (`<out>/<scene>/seq-XX/frame-XXXXXX.{color.png,depth.png,pose.txt}`, intrinsics, splits)
//! and a contact sheet, so that `glass prepare`, training and evaluation run on them unchanged.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use glass_data::synth::{
    scale_intrinsics, write_dataset, SensorOptions, SynthConfig, Variety, WalkPlan,
};
use glass_geometry::Intrinsics;
use indicatif::{ProgressBar, ProgressStyle};

use crate::BadInput;

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// Output folder (created; must be absent or empty unless --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of scenes (rooms).
    #[arg(long, default_value_t = 4)]
    pub scenes: u32,
    /// Frames per scene, split evenly over the sequences.
    #[arg(long, default_value_t = 300)]
    pub frames: u32,
    /// Sequences (separate walks) per scene; the last third of them (at least one when there
    /// are two or more) form TestSplit.txt. With the default 3, `glass prepare 7scenes` gives
    /// train (sequence 1), val (sequence 2, the highest-numbered training sequence) and test
    /// (sequence 3) pairs.
    #[arg(long, default_value_t = 3)]
    pub sequences: u32,
    /// Seed of every random choice: the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write into a non-empty output folder, replacing files of the same name.
    #[arg(long)]
    pub force: bool,
    /// No colour effects (exposure changes, vignetting, blur, noise).
    #[arg(long)]
    pub no_image_effects: bool,
    /// No depth noise, quantisation or holes: depth is the exact render rounded to mm.
    #[arg(long)]
    pub no_depth_noise: bool,
    /// Both --no-image-effects and --no-depth-noise.
    #[arg(long)]
    pub clean: bool,
    /// Every walk of a room tours the same few stations of it (back and forth, from a random
    /// one), so that held-out walks view what the training walks viewed, as the sequences of
    /// one 7-Scenes scene do; without it each walk roams from its own random start and two
    /// walks of a room mostly view different walls. Give walks of 500 frames or more
    /// (--frames 1500 with 3 sequences) for a walk to cover the tour.
    #[arg(long)]
    pub shared_tour: bool,
    /// How much rooms, cameras and sensors vary. `narrow` (the default) is the renderer the
    /// bundled models were trained on, byte for byte. `wide` randomises the domain: room size
    /// (3-8.5 m sides, 2.3-3.4 m high) and shape (L, chimney breast), furniture counts and
    /// kinds, 16 texture families, 1-4 lights of 2700-6500 K, ambient level; per room the
    /// intrinsics (fx = fy in 480-640 px at 640x480, principal point within 6 px of the
    /// centre); per walk the exposure, white balance, blur and motion blur, noise, depth noise
    /// and holes (docs/synthetic-data.md has the ranges).
    #[arg(long, value_enum, default_value_t = VarietyArg::Narrow)]
    pub variety: VarietyArg,
    /// Image width in pixels; intrinsics scale with width / 640 (same field of view).
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    /// Image height in pixels: cy scales with height / 480; the focal lengths follow --width
    /// (square pixels), so keep 4:3 for 640x480's field of view.
    #[arg(long, default_value_t = 480)]
    pub height: usize,
    /// Rooms on the contact sheet: up to 4 show two frames each; more show one each (the
    /// middle frame of the first walk), four to a row.
    #[arg(long, default_value_t = 4)]
    pub sheet_rooms: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VarietyArg {
    Narrow,
    Wide,
}

pub fn run(args: &SynthArgs) -> Result<()> {
    let config = SynthConfig {
        scenes: args.scenes,
        frames_per_scene: args.frames,
        sequences: args.sequences,
        seed: args.seed,
        sensor: SensorOptions {
            image_effects: !(args.no_image_effects || args.clean),
            depth_noise: !(args.no_depth_noise || args.clean),
        },
        walks: if args.shared_tour {
            WalkPlan::SharedTour
        } else {
            WalkPlan::Roaming
        },
        width: args.width,
        height: args.height,
        intrinsics: scale_intrinsics(&Intrinsics::KINECT_V1, args.width, args.height),
        variety: match args.variety {
            VarietyArg::Narrow => Variety::Narrow,
            VarietyArg::Wide => Variety::Wide,
        },
        sheet_rooms: args.sheet_rooms,
        ..SynthConfig::default()
    };
    config.validate().context("glass synth")?;
    let total = config.scenes as u64 * config.frames_per_scene as u64;
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message("rendering");
    let start = Instant::now();
    let summary =
        write_dataset(&args.out, &config, args.force, &|| bar.inc(1)).map_err(|e| match e {
            glass_data::DataError::OutputNotEmpty { .. } => {
                anyhow::Error::new(BadInput(format!("{e} (pass --force to write into it)")))
            }
            other => anyhow::Error::new(other)
                .context(format!("writing synthetic data to {}", args.out.display())),
        })?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "wrote {} frames in {} scenes to {} in {seconds:.1} s ({:.1} ms per frame)",
        summary.frames_written,
        summary.scene_dirs.len(),
        args.out.display(),
        1e3 * seconds / summary.frames_written.max(1) as f64,
    );
    println!(
        "camera motion: {:.2} cm per frame on average, at most {:.2} deg per frame",
        summary.mean_step_m * 100.0,
        summary.max_turn_deg
    );
    if summary.failed_view_frames > 0 {
        println!(
            "note: {} frames did not pass the view checks (camera close to a surface)",
            summary.failed_view_frames
        );
    }
    println!("contact sheet: {}", summary.contact_sheet.display());
    Ok(())
}
