//! The post-transformer image feature pyramid (2D3D-MATR `image_backbone.py: FeaturePyramid`):
//! level 0 is the token map itself, each further level a stride-2 BasicBlock of the previous one,
//! and every level its own 1x1 conv (`latent_{l+1}`). Flattened row-major and concatenated, the
//! levels are the image nodes (768 + 192 + 48 = 1008 for the paper).

use tch::nn::Path;
use tch::Tensor;

use crate::error::Result;
use crate::layers::conv::{BasicBlock, Conv2d, ConvSpec};
use crate::layers::l2_normalize;

/// The image feature pyramid of `num_levels` levels at width `d`.
#[derive(Debug)]
pub struct FeaturePyramid {
    latents: Vec<Conv2d>,
    downsamples: Vec<BasicBlock>,
}

impl FeaturePyramid {
    /// Weights `latent_1 ..= latent_L`, `downsample1 ..= downsample{L-1}` under `p`
    /// (`img_pyramid` in the model).
    pub fn new(p: &Path, d_model: i64, num_levels: usize) -> Result<Self> {
        let latents = (1..=num_levels)
            .map(|l| {
                Conv2d::new(
                    &(p / format!("latent_{l}")),
                    d_model,
                    d_model,
                    ConvSpec::k(1),
                )
            })
            .collect();
        let downsamples = (1..num_levels)
            .map(|l| BasicBlock::new(&(p / format!("downsample{l}")), d_model, d_model, 2, 1))
            .collect::<Result<_>>()?;
        Ok(Self {
            latents,
            downsamples,
        })
    }

    /// `tokens (1, d, h, w)` -> one map per level, `(1, d, h / 2^l, w / 2^l)`.
    pub fn forward(&self, tokens: &Tensor) -> Vec<Tensor> {
        let mut maps = Vec::with_capacity(self.latents.len());
        let mut current = tokens.shallow_clone();
        for down in &self.downsamples {
            let next = down.forward(&current);
            maps.push(current);
            current = next;
        }
        maps.push(current);
        maps.iter()
            .zip(&self.latents)
            .map(|(x, latent)| latent.forward(x))
            .collect()
    }
}

/// The image node features: every level `(1, d, h_l, w_l)` flattened row-major to
/// `(h_l * w_l, d)`, concatenated over levels and L2-normalised -> `(sum_l h_l w_l, d)`.
pub fn image_node_features(levels: &[Tensor]) -> Tensor {
    let flat: Vec<Tensor> = levels
        .iter()
        .map(|x| {
            let d = x.size()[1];
            x.squeeze_dim(0).view([d, -1]).transpose(0, 1).contiguous()
        })
        .collect();
    l2_normalize(&Tensor::cat(&flat, 0), 1)
}
