//! `glass pseudo-depth`: Depth Anything v2 predictions for every colour image of a raw 7-Scenes
//! tree (`<scene>/seq-XX/frame-XXXXXX.color.{png,jpg}`, as `glass synth` or the real dataset),
//! the label depth of the GLASS image-normal head
//! ([`glass_data::gt::normal_labels::DepthSource::External`]).
//!
//! Output, under `--out` at each image's relative path: `frame-XXXXXX.pseudo_depth.npy`, float32
//! `(H, W)` at the image's size (the model output resized back bilinearly; relative models give
//! affine-invariant inverse depth, metric ones metres), and `pseudo_depth.json` at the root
//! (model kind, weights file name, image count). Files are written atomically; a rerun skips the
//! images whose output exists (unless `--force`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use glass_data::gt::normal_labels::{
    pseudo_depth_path, write_pseudo_depth_npy, PseudoDepthKind, PseudoDepthManifest,
    PSEUDO_DEPTH_MANIFEST,
};
use glass_data::io::read_rgb;
use glass_data::sevenscenes::open_root;
use glass_model::depth_anything::{
    preprocess, DepthAnything, DepthAnythingConfig, DepthEstimationType, ResizeRule,
};
use image::RgbImage;
use indicatif::{ProgressBar, ProgressStyle};
use tch::{Device, Kind, Tensor};

use glass_data::matr::{MatrBenchmark, SPLITS};

use crate::BadInput;

#[derive(Debug, clap::Args)]
pub struct PseudoDepthArgs {
    /// Depth Anything v2 weights (Hugging Face `model.safetensors`).
    #[arg(long)]
    pub weights: PathBuf,
    /// The model's Hugging Face `config.json` (default: `config.json` next to the weights).
    #[arg(long)]
    pub hf_config: Option<PathBuf>,
    /// A raw 7-Scenes tree (one scene folder or a folder of scene folders), or a prepared
    /// benchmark (`glass prepare` output): then the predictions mirror its `data/` folder, as
    /// `glass train --label-depth` reads them.
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder (not inside --data); created if absent.
    #[arg(long)]
    pub out: PathBuf,
    /// Where the model runs: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Recompute every image, also those whose output exists.
    #[arg(long)]
    pub force: bool,
}

fn bad(message: String) -> anyhow::Error {
    anyhow::Error::new(BadInput(message))
}

pub fn run(args: &PseudoDepthArgs) -> Result<()> {
    crate::require_dir("--data", &args.data)?;
    let (data_abs, out_abs) = (resolved(&args.data)?, resolved(&args.out)?);
    if out_abs.starts_with(&data_abs) {
        return Err(bad(format!(
            "--out {} is inside --data {}: write the predictions to a separate folder",
            args.out.display(),
            args.data.display()
        )));
    }
    crate::require_file("--weights", &args.weights)?;
    let config_path = args
        .hf_config
        .clone()
        .unwrap_or_else(|| args.weights.with_file_name("config.json"));
    if !config_path.is_file() {
        return Err(bad(format!(
            "{}: no such file (the model's Hugging Face config.json; pass --hf-config)",
            config_path.display()
        )));
    }
    let config = DepthAnythingConfig::from_hf_json(&config_path).map_err(|e| bad(e.to_string()))?;
    let device = crate::parse_device(&args.device)?;
    let model =
        DepthAnything::load(&args.weights, &config, device).map_err(|e| bad(e.to_string()))?;
    let manifest_base = PseudoDepthManifest {
        model_kind: match config.depth_estimation_type {
            DepthEstimationType::Relative => PseudoDepthKind::Relative,
            DepthEstimationType::Metric => PseudoDepthKind::Metric,
        },
        weights: args
            .weights
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        image_count: 0,
    };
    check_previous_run(&args.out, &manifest_base, args.force)?;

    let (root, images) = colour_images(&args.data)?;
    let bar = ProgressBar::new(images.len() as u64).with_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} images, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message("predicting depth");
    let start = Instant::now();
    let (mut written, mut skipped) = (0usize, 0usize);
    for relative in &images {
        let out_path = pseudo_depth_path(&args.out, relative);
        if out_path.is_file() && !args.force {
            skipped += 1;
            bar.inc(1);
            continue;
        }
        let rgb = read_rgb(root.join(relative))?;
        let depth = predict(&model, &rgb, device)
            .with_context(|| format!("Depth Anything on {}", relative.display()))?;
        write_pseudo_depth_npy(
            &out_path,
            rgb.width() as usize,
            rgb.height() as usize,
            &depth,
        )?;
        written += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    PseudoDepthManifest {
        image_count: images.len(),
        ..manifest_base
    }
    .write(&args.out)?;
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "wrote {written} pseudo-depth maps to {} ({skipped} already there, skipped) in \
         {seconds:.1} s ({:.0} ms per image)",
        args.out.display(),
        1e3 * seconds / written.max(1) as f64
    );
    Ok(())
}

/// An earlier run into the same folder must have used the same model, unless `--force`.
fn check_previous_run(out: &Path, expected: &PseudoDepthManifest, force: bool) -> Result<()> {
    if force || !out.join(PSEUDO_DEPTH_MANIFEST).is_file() {
        return Ok(());
    }
    let previous = PseudoDepthManifest::read(out)?;
    if (previous.model_kind, &previous.weights) != (expected.model_kind, &expected.weights) {
        return Err(glass_data::DataError::PreparedWithOtherSettings {
            path: out.join(PSEUDO_DEPTH_MANIFEST),
            reason: format!(
                "{:?} model {}, now {:?} model {}",
                previous.model_kind, previous.weights, expected.model_kind, expected.weights
            ),
        }
        .into());
    }
    Ok(())
}

/// The colour images to predict and the folder they are relative to: for a prepared benchmark
/// (`metadata/` + `data/`, from `glass prepare`), every image of its splits relative to `data/`,
/// so that `glass train --label-depth OUT` finds them; for a raw 7-Scenes tree, every colour
/// image relative to `data`, in scene / sequence / frame order.
fn colour_images(data: &Path) -> Result<(PathBuf, Vec<PathBuf>)> {
    if data.join("metadata").is_dir() {
        let bench = MatrBenchmark::open(data).map_err(|e| bad(e.to_string()))?;
        let mut images: Vec<PathBuf> = Vec::new();
        for split in SPLITS {
            if bench.metadata_path(split).is_err() {
                continue;
            }
            for pair in bench.read_split(split)? {
                images.push(PathBuf::from(pair.image_file));
            }
        }
        images.sort();
        images.dedup();
        if images.is_empty() {
            return Err(bad(format!(
                "--data {}: the benchmark has no pairs",
                data.display()
            )));
        }
        return Ok((bench.data_path(""), images));
    }
    let mut images = Vec::new();
    for scene in open_root(data, None)? {
        for sequence in &scene.sequences {
            for &index in &sequence.frames.indices {
                let path = sequence.frames.color_path(index);
                let relative = path.strip_prefix(data).with_context(|| {
                    format!("{} is not under {}", path.display(), data.display())
                })?;
                images.push(relative.to_owned());
            }
        }
    }
    if images.is_empty() {
        return Err(bad(format!("--data {}: no colour images", data.display())));
    }
    Ok((data.to_path_buf(), images))
}

/// The model's prediction for one image, resized back to its size: `H * W` values, row-major.
fn predict(model: &DepthAnything, rgb: &RgbImage, device: Device) -> Result<Vec<f32>> {
    let (w, h) = (rgb.width() as i64, rgb.height() as i64);
    tch::no_grad(|| {
        let pixels = Tensor::from_slice(rgb.as_raw()).view([h, w, 3]);
        let x = preprocess(&pixels, ResizeRule::HfKeepAspect)?.to_device(device);
        let y = model
            .forward(&x)?
            .unsqueeze(1)
            .upsample_bilinear2d([h, w], false, None, None)
            .view([h * w])
            .to_kind(Kind::Float)
            .to_device(Device::Cpu);
        Ok(Vec::<f32>::try_from(&y)?)
    })
}

/// `path` made absolute with symlinks resolved as far as it exists (the rest appended), so that
/// "is --out inside --data" compares real locations.
fn resolved(path: &Path) -> Result<PathBuf> {
    let absolute =
        std::path::absolute(path).with_context(|| format!("{}: cannot resolve", path.display()))?;
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_owned());
                existing = parent;
            }
            _ => return Ok(absolute),
        }
    }
    let mut out = existing
        .canonicalize()
        .with_context(|| format!("{}: cannot resolve", existing.display()))?;
    out.extend(rest.iter().rev());
    Ok(out)
}
