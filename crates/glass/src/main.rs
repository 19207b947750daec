//! `glass`: image-to-point-cloud registration (GLASS) from the command line.
//!
//! Exit codes: 0 success, 1 failure (the work ran but did not succeed), 2 bad input
//! (a file or argument that cannot be used; the message names it).

mod bench;
mod demo;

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
}

/// An error that is the user's input's fault (exit code 2) rather than a failure (exit code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Bench { stage } => match stage {
            BenchStage::Geometry(opts) => bench::geometry::run(&opts),
            BenchStage::Pnp(opts) => bench::pnp::run(&opts),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            if is_bad_input(&err) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

/// Bad input: an explicit [`BadInput`], or a typed input error of the libraries.
fn is_bad_input(err: &anyhow::Error) -> bool {
    err.chain().any(|cause| {
        cause.is::<BadInput>()
            || cause.is::<glass_geometry::GeometryError>()
            || cause.is::<glass_data::DataError>()
    })
}
