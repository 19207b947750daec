//! `glass viz features`: the paper's modality figure for one benchmark pair: a joint t-SNE of
//! the image and point features as a scatter PNG (image blue, points orange) and their MMD.

use std::path::PathBuf;

use anyhow::Result;
use glass_data::io::write_png_rgb;
use glass_data::matr::MatrBenchmark;
use glass_model::checkpoint;
use image::{Rgb, RgbImage};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use crate::embedding::{mmd2_rbf, tsne, TsneOptions};
use crate::BadInput;
use glass_train::pipeline::to_cpu_vec;
use glass_train::sample::{build_sample, SampleOptions};

/// Which features to embed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FeatureLevel {
    /// The coarse node features after the transformer (what coarse matching compares).
    Coarse,
    /// The fine pixel and point features (what fine matching compares), sampled.
    Fine,
}

/// Arguments of `glass viz features`.
#[derive(Debug, clap::Args)]
pub struct FeatureArgs {
    /// A glass checkpoint.
    #[arg(long)]
    pub weights: PathBuf,
    /// A prepared benchmark.
    #[arg(long)]
    pub data: PathBuf,
    /// Its split.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Index of the pair in the split.
    #[arg(long, default_value_t = 0)]
    pub pair: usize,
    /// Coarse node features or fine features.
    #[arg(long, value_enum, default_value_t = FeatureLevel::Coarse)]
    pub features: FeatureLevel,
    /// At most this many features per modality (a seeded random subset).
    #[arg(long, default_value_t = 400)]
    pub samples: usize,
    /// The PNG to write (replaced atomically).
    #[arg(long, default_value = "glass-viz-features.png")]
    pub out: PathBuf,
    /// Seed of the subsets and of t-SNE.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

fn rows(t: &Tensor, max: usize, rng: &mut ChaCha8Rng) -> Result<Vec<Vec<f64>>> {
    let (n, d) = (t.size()[0] as usize, t.size()[1] as usize);
    let flat: Vec<f64> = to_cpu_vec(t, Kind::Double)?;
    let mut pick: Vec<usize> = if n > max {
        rand::seq::index::sample(rng, n, max).into_vec()
    } else {
        (0..n).collect()
    };
    pick.sort_unstable();
    Ok(pick
        .iter()
        .map(|&i| flat[i * d..(i + 1) * d].to_vec())
        .collect())
}

fn scatter(points: &[[f64; 2]], split: usize, size: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(size, size, Rgb([255, 255, 255]));
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let margin = 12.0;
    let scale = (size as f64 - 2.0 * margin) / (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-9);
    for (i, p) in points.iter().enumerate() {
        let colour = if i < split {
            Rgb([40, 90, 220])
        } else {
            Rgb([240, 140, 20])
        };
        let (x, y) = (
            (margin + (p[0] - lo[0]) * scale) as i64,
            (margin + (p[1] - lo[1]) * scale) as i64,
        );
        for dy in -2..=2 {
            for dx in -2..=2 {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && (u as u32) < size && (v as u32) < size {
                    img.put_pixel(u as u32, v as u32, colour);
                }
            }
        }
    }
    img
}

pub fn run(args: &FeatureArgs) -> Result<()> {
    crate::require_file("--weights", &args.weights)?;
    let model =
        checkpoint::load(&args.weights, Device::Cpu).map_err(|e| BadInput(e.to_string()))?;
    let bench = MatrBenchmark::open(&args.data).map_err(|e| BadInput(e.to_string()))?;
    let pairs = bench
        .read_split(&args.split)
        .map_err(|e| BadInput(e.to_string()))?;
    let pair = pairs.get(args.pair).ok_or_else(|| {
        BadInput(format!(
            "--pair {}: split {} has {} pairs",
            args.pair,
            args.split,
            pairs.len()
        ))
    })?;
    let input = build_sample(
        &bench,
        pair,
        model.config(),
        &SampleOptions::default(),
        args.seed,
        Device::Cpu,
    )?
    .input;
    let features = tch::no_grad(|| model.features(&input))?;
    let (img, pcd) = match args.features {
        FeatureLevel::Coarse => (&features.img_feats_c, &features.pcd_feats_c),
        FeatureLevel::Fine => (features.img_feats_f.full()?, &features.pcd_feats_f),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let img_rows = rows(img, args.samples, &mut rng)?;
    let pcd_rows = rows(pcd, args.samples, &mut rng)?;
    let mmd2 = mmd2_rbf(&img_rows, &pcd_rows, None);
    let mut all = img_rows.clone();
    all.extend(pcd_rows.iter().cloned());
    let options = TsneOptions {
        seed: args.seed,
        ..TsneOptions::default()
    };
    let embedded = tsne(&all, &options);
    write_png_rgb(&args.out, &scatter(&embedded, img_rows.len(), 800))?;
    println!(
        "{} image and {} point {:?} features of {} / {}: MMD^2 {:.4} (Gaussian kernel, median \
         bandwidth); t-SNE (image blue, points orange) in {}",
        img_rows.len(),
        pcd_rows.len(),
        args.features,
        pair.image_file,
        pair.cloud_file,
        mmd2,
        args.out.display()
    );
    Ok(())
}
