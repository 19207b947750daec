//! `glass info`: the network's parameter count per module and in total, for a config preset,
//! a TOML config or the config embedded in a checkpoint.

use std::path::PathBuf;

use anyhow::Result;
use glass_model::{checkpoint, Matr, MatrConfig};
use tch::Device;

use crate::BadInput;

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// A preset (paper-7scenes, paper-rgbdv2, tiny; <base>-glass for LGE + GDC without DINOv2,
    /// <base>-glass-dino for the full GLASS, <base>-m1 .. <base>-m8 for the paper's ablation
    /// rows) or a TOML config file.
    #[arg(long, default_value = "paper-7scenes")]
    pub config: String,
    /// A glass checkpoint: describe the network of its embedded config instead of --config.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Groups digits by thousands: 31054720 -> "31,054,720".
fn thousands(n: i64) -> String {
    let digits = n.abs().to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    if n < 0 {
        format!("-{out}")
    } else {
        out
    }
}

pub fn run(args: &InfoArgs) -> Result<()> {
    let (model, source) = match &args.weights {
        Some(path) => (
            {
                crate::require_file("--weights", path)?;
                checkpoint::load(path, Device::Cpu).map_err(|e| BadInput(e.to_string()))?
            },
            path.display().to_string(),
        ),
        None => {
            let config =
                MatrConfig::from_name_or_file(&args.config).map_err(|e| BadInput(e.to_string()))?;
            (
                Matr::new(&config, Device::Cpu, 0).map_err(|e| BadInput(e.to_string()))?,
                args.config.clone(),
            )
        }
    };
    let counts = model.parameter_counts();
    if args.json {
        let modules: serde_json::Map<String, serde_json::Value> = counts
            .modules
            .iter()
            .map(|(name, n)| (name.clone(), (*n).into()))
            .collect();
        let value = serde_json::json!({
            "config": source,
            "modules": modules,
            "total": counts.total,
            "total_without_kpconv": counts.total_without_kpconv(),
        });
        println!("{value}");
        return Ok(());
    }
    let c = model.config();
    let g = &model.config().model.glass;
    let modules: Vec<&str> = [
        (g.lge.enabled, "LGE"),
        (
            g.gdc.enabled,
            if g.gdc.gat {
                "GDC + LightGAT"
            } else {
                "GDC (no GAT)"
            },
        ),
        (g.dino.enabled, "DINOv2"),
        (
            g.efficientnet.enabled,
            if g.efficientnet.freeze {
                "EfficientNet-Lite0 (frozen)"
            } else {
                "EfficientNet-Lite0 (fine-tuned)"
            },
        ),
    ]
    .iter()
    .filter(|(on, _)| *on)
    .map(|(_, name)| *name)
    .collect();
    let modules = if modules.is_empty() {
        "2D3D-MATR core".to_string()
    } else {
        format!("2D3D-MATR core + {}", modules.join(" + "))
    };
    println!("glass network ({modules}), config {source}");
    println!(
        "  image {}x{} ({:?} input), image backbone width {}, point backbone width {}, transformer d = {} x {} blocks",
        c.model.patches.image_width,
        c.model.patches.image_height,
        c.model.image_backbone.input,
        c.model.image_backbone.init_dim,
        c.model.point_backbone.init_dim,
        c.model.transformer.hidden_dim,
        c.model.transformer.blocks.len()
    );
    println!("{:<34} {:>12}", "module", "parameters");
    for (name, n) in &counts.modules {
        println!("{:<34} {:>12}", name, thousands(*n));
    }
    println!("{:<34} {:>12}", "total", thousands(counts.total));
    println!(
        "{:<34} {:>12}",
        "total without the KPConv layers",
        thousands(counts.total_without_kpconv())
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn thousands_groups_digits() {
        assert_eq!(super::thousands(31_054_720), "31,054,720");
        assert_eq!(super::thousands(999), "999");
        assert_eq!(super::thousands(1000), "1,000");
    }
}
