//! The cross-modal transformer (2D3D-MATR `fusion_module.py: CrossModalFusionModule`).
//!
//! Image tokens are the coarse image map resized to the patch grid (24x32) and flattened
//! row-major; point tokens are the coarsest stage's features. Both are projected to width `d`,
//! get a Fourier positional embedding (normalised grid coordinates in [0, 1] for pixels,
//! mean-centred coordinates for points), pass the blocks and a shared output projection. Each
//! block's weights serve both modalities: `self` updates image from image and points from points;
//! `cross` updates the image from the points first, then the points from the UPDATED image (the
//! reference's order).

use tch::nn::Path;
use tch::{Kind, Tensor};

use crate::config::{AttentionBlock, TransformerConfig};
use crate::error::{input_err, Result};
use crate::image_backbone::resize_bilinear;
use crate::layers::embedding::fourier_embedding;
use crate::layers::linear::Linear;
use crate::layers::transformer::TransformerLayer;

/// The transformer's outputs (after the shared `out_proj`, not normalised).
#[derive(Debug)]
pub struct FusedTokens {
    /// `(1, Ni, out)` image tokens.
    pub img: Tensor,
    /// `(1, Np, out)` point tokens.
    pub pcd: Tensor,
}

/// Image tokens of a coarse map: `(1, C, h, w)` resized (bilinear, align_corners) to
/// `(grid_h, grid_w)` and flattened row-major -> `(1, grid_h * grid_w, C)`.
pub fn image_tokens(coarse_map: &Tensor, grid_h: i64, grid_w: i64) -> Tensor {
    let c = coarse_map.size()[1];
    resize_bilinear(coarse_map, grid_h, grid_w)
        .squeeze_dim(0)
        .view([c, grid_h * grid_w])
        .transpose(0, 1)
        .unsqueeze(0)
}

/// vision3d `create_meshgrid(h, w, normalized=True, flatten=True)`: `(h * w, 2)` rows `(y, x)`
/// from `linspace(0, 1, h) x linspace(0, 1, w)`, row-major.
pub fn normalized_grid(h: i64, w: i64, device: tch::Device) -> Tensor {
    let ys = Tensor::linspace(0.0, 1.0, h, (Kind::Float, device));
    let xs = Tensor::linspace(0.0, 1.0, w, (Kind::Float, device));
    Tensor::cartesian_prod(&[ys, xs])
}

/// The cross-modal fusion transformer.
#[derive(Debug)]
pub struct CrossModalFusion {
    img_emb_proj: Option<Linear>,
    pcd_emb_proj: Option<Linear>,
    img_in_proj: Linear,
    pcd_in_proj: Linear,
    out_proj: Linear,
    layers: Vec<TransformerLayer>,
    blocks: Vec<AttentionBlock>,
    embedding_length: i64,
}

impl CrossModalFusion {
    /// Weights under `p` (`transformer` in the model); image tokens of width `img_input_dim`,
    /// point tokens of width `pcd_input_dim`.
    pub fn new(
        p: &Path,
        config: &TransformerConfig,
        img_input_dim: i64,
        pcd_input_dim: i64,
    ) -> Self {
        let d = config.hidden_dim;
        let l = config.embedding_length;
        let (img_emb_proj, pcd_emb_proj) = if config.use_embedding {
            (
                Some(Linear::new(&(p / "img_emb_proj"), 4 * l + 2, d)),
                Some(Linear::new(&(p / "pcd_emb_proj"), 6 * l + 3, d)),
            )
        } else {
            (None, None)
        };
        let layers_path = p / "transformer";
        let layers = (0..config.blocks.len())
            .map(|i| TransformerLayer::new(&(&layers_path / i), d, config.num_heads))
            .collect();
        Self {
            img_emb_proj,
            pcd_emb_proj,
            img_in_proj: Linear::new(&(p / "img_in_proj"), img_input_dim, d),
            pcd_in_proj: Linear::new(&(p / "pcd_in_proj"), pcd_input_dim, d),
            out_proj: Linear::new(&(p / "out_proj"), d, config.output_dim),
            layers,
            blocks: config.blocks.clone(),
            embedding_length: l,
        }
    }

    /// `img_feats (1, Ni, Ci)`, `img_pixels (1, Ni, 2)`, `pcd_feats (1, Np, Cp)`,
    /// `pcd_points (1, Np, 3)` -> tokens `(1, Ni, out)`, `(1, Np, out)`.
    pub fn forward(
        &self,
        img_feats: &Tensor,
        img_pixels: &Tensor,
        pcd_feats: &Tensor,
        pcd_points: &Tensor,
    ) -> Result<FusedTokens> {
        for (name, t, last) in [("img_pixels", img_pixels, 2), ("pcd_points", pcd_points, 3)] {
            let s = t.size();
            if s.len() != 3 || s[0] != 1 || s[2] != last {
                return Err(input_err(format!(
                    "{name} must be (1, N, {last}), found {s:?}"
                )));
            }
        }
        let img_tokens = self.img_in_proj.forward(img_feats); // (1, Ni, d)
        let pcd_tokens = self.pcd_in_proj.forward(pcd_feats); // (1, Np, d)
        let (mut img, mut pcd) = match (&self.img_emb_proj, &self.pcd_emb_proj) {
            (Some(img_emb), Some(pcd_emb)) => {
                let centred = pcd_points - pcd_points.mean_dim(1, true, Kind::Float);
                let l = self.embedding_length;
                (
                    img_tokens + img_emb.forward(&fourier_embedding(img_pixels, l)),
                    pcd_tokens + pcd_emb.forward(&fourier_embedding(&centred, l)),
                )
            }
            _ => (img_tokens, pcd_tokens),
        };
        for (layer, block) in self.layers.iter().zip(&self.blocks) {
            match block {
                AttentionBlock::SelfAttention => {
                    img = layer.forward(&img, &img);
                    pcd = layer.forward(&pcd, &pcd);
                }
                AttentionBlock::Cross => {
                    img = layer.forward(&img, &pcd);
                    pcd = layer.forward(&pcd, &img);
                }
            }
        }
        Ok(FusedTokens {
            img: self.out_proj.forward(&img),
            pcd: self.out_proj.forward(&pcd),
        })
    }
}
