//! `glass`: image-to-point-cloud registration (GLASS) from the command line.
//!
//! Exit codes: 0 success, 1 failure (the work ran but did not succeed), 2 bad input
//! (a file or argument that cannot be used; the message names it), 3 a pose that is not
//! reliable (`glass register --fail-unreliable`).

mod average_cmd;
mod bench;
mod calibrate_cmd;
mod convert_cmd;
mod demo;
mod demo_register;
mod embedding;
mod eval_cmd;
mod info_cmd;
mod pictures;
mod prepare_cmd;
mod pseudo_depth_cmd;
mod register_cmd;
mod synth_cmd;
mod train_cmd;
mod viz_cmd;
mod viz_features;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "glass", version, about = "GLASS image-to-point-cloud registration", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the demo on the embedded default data and write pictures.
    Demo(demo::DemoArgs),
    /// Render synthetic RGB-D scenes in the 7-Scenes raw layout.
    Synth(synth_cmd::SynthArgs),
    /// Build the 2D3D-MATR benchmark layout from raw 7-Scenes or RGB-D Scenes v2 downloads.
    Prepare(prepare_cmd::PrepareArgs),
    /// Depth Anything v2 pseudo-depth of every colour image of a raw 7-Scenes tree.
    PseudoDepth(pseudo_depth_cmd::PseudoDepthArgs),
    /// Train the network on a prepared benchmark (writes checkpoints, log.csv; --resume).
    Train(train_cmd::TrainArgs),
    /// Evaluate weights on a prepared benchmark split: the paper's per-scene tables.
    Eval(eval_cmd::EvalArgs),
    /// Register your own image to your own point cloud: the pose, inliers and pictures.
    Register(register_cmd::RegisterArgs),
    /// Draw pictures: ground truth, matches, projections.
    Viz(viz_cmd::VizArgs),
    /// Parameter counts of the network per module and in total.
    Info(info_cmd::InfoArgs),
    /// Convert a 2D3D-MATR PyTorch checkpoint (.pth) into a glass checkpoint.
    ConvertCheckpoint(convert_cmd::ConvertArgs),
    /// Fit the success probability of a registration on evaluated pairs (eval --pairs-csv) and
    /// store it with the weights.
    Calibrate(calibrate_cmd::CalibrateArgs),
    /// Average the weights of several checkpoints of one network (e.g. a run's last epochs).
    Average(average_cmd::AverageArgs),
    /// Time a pipeline stage next to its anchor (Open3D, OpenCV) in the same run.
    Bench {
        #[command(subcommand)]
        stage: BenchStage,
    },
}

#[derive(Debug, Subcommand)]
enum BenchStage {
    /// k-NN, normals, voxel grid and graph pyramid (anchor: Open3D).
    Geometry(bench::BenchOptions),
    /// PnP-RANSAC on synthetic correspondences (anchor: OpenCV).
    Pnp(bench::BenchOptions),
    /// The synthetic-data renderer: ms per 640x480 RGB-D frame (no anchor).
    Synth(bench::BenchOptions),
    /// The network's forward per stage and in total, with peak memory (PyTorch figures recorded).
    Model(bench::model::ModelBenchArgs),
    /// Preparing one benchmark pair on the real frames: fusion, voxel grid, overlap, ground truth.
    Data(bench::BenchOptions),
    /// One training step in its parts (sample, forward stages, loss, backward, optimiser),
    /// beside the PyTorch reference's step on the same input.
    Train(bench::train::TrainBenchArgs),
}

/// The libtorch device of a `--device` argument: `cpu`, `cuda` (the first GPU) or `cuda:N`;
/// bad input when it is malformed or not present on this machine.
pub(crate) fn parse_device(name: &str) -> anyhow::Result<tch::Device> {
    let device = match name {
        "cpu" => tch::Device::Cpu,
        "cuda" => tch::Device::Cuda(0),
        other => match other.strip_prefix("cuda:").and_then(|i| i.parse().ok()) {
            Some(i) => tch::Device::Cuda(i),
            None => {
                return Err(
                    BadInput(format!("--device {other}: expected cpu, cuda or cuda:N")).into(),
                )
            }
        },
    };
    if let tch::Device::Cuda(i) = device {
        if !tch::Cuda::is_available() || i >= tch::Cuda::device_count() as usize {
            return Err(BadInput(format!("--device {name}: no such CUDA device here")).into());
        }
    }
    Ok(device)
}

/// A clap value parser: a finite pixel distance above zero.
pub(crate) fn positive_px(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(px) if px.is_finite() && px > 0.0 => Ok(px),
        _ => Err(format!("{text}: expected a pixel distance above 0, e.g. 8")),
    }
}

/// `path`, given as `flag`, must be an existing file: bad input naming both otherwise.
pub(crate) fn require_file(flag: &str, path: &std::path::Path) -> anyhow::Result<()> {
    if path.is_file() {
        return Ok(());
    }
    let what = if path.is_dir() {
        "a folder, not a file"
    } else {
        "no such file"
    };
    Err(BadInput(format!("{flag} {}: {what}", path.display())).into())
}

/// `path`, given as `flag`, must be an existing folder: bad input naming both otherwise.
pub(crate) fn require_dir(flag: &str, path: &std::path::Path) -> anyhow::Result<()> {
    if path.is_dir() {
        return Ok(());
    }
    let what = if path.exists() {
        "a file, not a folder"
    } else {
        "no such folder"
    };
    Err(BadInput(format!("{flag} {}: {what}", path.display())).into())
}

/// Reads a colour image given as `flag` (bad input naming it when it does not decode).
pub(crate) fn read_image(flag: &str, path: &std::path::Path) -> anyhow::Result<image::RgbImage> {
    require_file(flag, path)?;
    glass_data::io::read_rgb(path).map_err(|e| BadInput(format!("{flag} {e}")).into())
}

/// An error that is the user's input's fault (exit code 2) rather than a failure (exit code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// A pose was found but is not reliable, and the user asked for a failure then (exit code 3).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Unreliable(pub String);

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Synth(args) => synth_cmd::run(&args),
        Command::Info(args) => info_cmd::run(&args),
        Command::ConvertCheckpoint(args) => convert_cmd::run(&args),
        Command::Average(args) => average_cmd::run(&args),
        Command::Calibrate(args) => calibrate_cmd::run(&args),
        Command::Viz(args) => viz_cmd::run(&args),
        Command::Train(args) => train_cmd::run(&args),
        Command::Eval(args) => eval_cmd::run(&args),
        Command::Register(args) => register_cmd::run(&args),
        Command::Prepare(args) => prepare_cmd::run(&args),
        Command::PseudoDepth(args) => pseudo_depth_cmd::run(&args),
        Command::Bench { stage } => match stage {
            BenchStage::Geometry(opts) => bench::geometry::run(&opts),
            BenchStage::Pnp(opts) => bench::pnp::run(&opts),
            BenchStage::Synth(opts) => bench::synth::run(&opts),
            BenchStage::Model(args) => bench::model::run(&args),
            BenchStage::Data(opts) => bench::data::run(&opts),
            BenchStage::Train(args) => bench::train::run(&args),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", one_line(&chain_text(&err)));
            if err.chain().any(|cause| cause.is::<Unreliable>()) {
                ExitCode::from(3)
            } else if is_bad_input(&err) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

/// The causes of an error joined with ": " (as `{:#}`), leaving out a cause whose text the
/// message already holds (an I/O error that its wrapper quotes).
fn chain_text(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

/// An error message on one line: multi-line messages of libraries (a TOML parser's source
/// excerpt) have their lines trimmed and joined.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(|l| l.trim().trim_start_matches('|').trim())
        .filter(|l| !l.is_empty() && !l.chars().all(|c| c == '^' || c == ' '))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Bad input: an explicit [`BadInput`], or a typed input error of the libraries.
fn is_bad_input(err: &anyhow::Error) -> bool {
    err.chain().any(|cause| {
        cause.is::<BadInput>()
            || cause.is::<glass_geometry::GeometryError>()
            || cause.is::<glass_data::DataError>()
            || cause
                .downcast_ref::<glass_train::TrainError>()
                .is_some_and(glass_train::TrainError::is_bad_input)
    })
}
