//! `glass average`: the uniform weight average of several checkpoints of one network (a run's
//! last epochs, or runs from one start), written as a glass checkpoint with the first one's
//! config. Each epoch of a small-batch run sits at a different point of the noise around the
//! minimum; their mean is nearer its centre than any of them.

use std::path::{Path, PathBuf};

use anyhow::Result;
use glass_model::checkpoint::{self, average_tensors, read_tensor_file};
use glass_model::Matr;
use tch::Device;

use crate::BadInput;

#[derive(Debug, clap::Args)]
pub struct AverageArgs {
    /// The glass checkpoints to average (two or more, of the same network), e.g.
    /// runs/x/epoch-006.safetensors .. runs/x/epoch-010.safetensors.
    #[arg(required = true, num_args = 2..)]
    pub weights: Vec<PathBuf>,
    /// The checkpoint to write (atomically), with the first input's config.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace --out when it exists.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: &AverageArgs) -> Result<()> {
    for path in &args.weights {
        crate::require_file("a checkpoint", path)?;
    }
    if args.out.exists() && !args.force {
        return Err(BadInput(format!(
            "--out {}: exists (give --force to replace it)",
            args.out.display()
        ))
        .into());
    }
    let files = args
        .weights
        .iter()
        .map(|path| read_tensor_file(path).map_err(|e| BadInput(e.to_string())))
        .collect::<Result<Vec<_>, _>>()?;
    let first: &Path = &args.weights[0];
    let config =
        checkpoint::embedded_config(&files[0], first).map_err(|e| BadInput(e.to_string()))?;
    let members: Vec<(&Path, _)> = args
        .weights
        .iter()
        .map(PathBuf::as_path)
        .zip(&files)
        .collect();
    let mean = average_tensors(&members).map_err(|e| BadInput(e.to_string()))?;
    // Through the network of the config: the written file loads wherever the inputs did.
    let mut model = Matr::new(&config, Device::Cpu, 0)?;
    checkpoint::load_weights(&mut model, &mean, first).map_err(|e| BadInput(e.to_string()))?;
    checkpoint::save(&model, &args.out)?;
    println!(
        "averaged {} checkpoints ({} tensors) into {} (config of {})",
        files.len(),
        mean.len(),
        args.out.display(),
        first.display()
    );
    Ok(())
}
