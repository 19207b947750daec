//! `glass convert-checkpoint`: a 2D3D-MATR PyTorch checkpoint (.pth) -> a glass checkpoint
//! (safetensors with the config embedded). Reading the pickle needs torch: the embedded
//! `scripts/convert_checkpoint.py` runs with the torch venv's Python (see
//! `glass_model::checkpoint::torch_python`); a .safetensors state dict is read directly.

use std::path::PathBuf;

use anyhow::Result;
use glass_model::checkpoint::{convert_reference_checkpoint, torch_python};
use glass_model::MatrConfig;

use crate::BadInput;

#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// The 2D3D-MATR checkpoint: .pth / .pth.tar (state dict or {"model": state dict, ...}),
    /// or a .safetensors state dict.
    #[arg(long)]
    pub input: PathBuf,
    /// The glass checkpoint to write (.safetensors).
    #[arg(long)]
    pub output: PathBuf,
    /// The config the checkpoint was trained with: a preset (paper-7scenes, paper-rgbdv2) or a
    /// TOML file.
    #[arg(long, default_value = "paper-7scenes")]
    pub config: String,
    /// Neighbour limits of the 4 pyramid stages to store with the weights (the reference
    /// calibrates them at run time and does not save them), e.g. 38,36,36,38.
    #[arg(long, value_delimiter = ',')]
    pub neighbour_limits: Option<Vec<usize>>,
    /// The Python with torch (default: $GLASS_TORCH_PYTHON, $VIRTUAL_ENV/bin/python,
    /// ~/.cache/glass/torch-2.13.0/bin/python, python3).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Allow a full unpickle (arbitrary code!) for checkpoints that torch's weights-only loader
    /// refuses. Only for files you trust.
    #[arg(long)]
    pub unsafe_pickle: bool,
}

pub fn run(args: &ConvertArgs) -> Result<()> {
    let mut config =
        MatrConfig::from_name_or_file(&args.config).map_err(|e| BadInput(e.to_string()))?;
    if let Some(limits) = &args.neighbour_limits {
        config.model.point_backbone.neighbour_limits = Some(limits.clone());
        config.validate().map_err(|e| BadInput(e.to_string()))?;
    }
    crate::require_file("--input", &args.input)?;
    let python = args.python.clone().unwrap_or_else(torch_python);
    // The checkpoint is written atomically (checkpoint::write_tensor_file): a failed or
    // interrupted conversion leaves no half-written file.
    let counts = convert_reference_checkpoint(
        &args.input,
        &config,
        &args.output,
        &python,
        args.unsafe_pickle,
    )
    .map_err(|e| BadInput(e.to_string()))?;
    println!(
        "wrote {} ({} parameters, config {})",
        args.output.display(),
        counts.total,
        args.config
    );
    Ok(())
}
