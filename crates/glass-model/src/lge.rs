//! GLASS's Local Geometry Enhancement (paper §"Local Geometry Enhancement Module"): surface
//! normals as structure cues in the coarse features of both modalities.
//!
//! - Image side: the Image Normal Prediction Head (a shallow MLP, here two 1x1 convolutions)
//!   predicts unit normals `N_I` from the coarse map `F_I`; in training they are supervised by
//!   pseudo-normal labels `N_I'` from a depth map ([`normal_loss`]). Inference needs no depth.
//! - Point side: the Point Normal Estimation Unit is PCA over the k nearest input points
//!   (glass-geometry), evaluated at the coarse nodes ([`crate::point_backbone::PointPyramid`]
//!   carries them).
//! - Fusion: per modality, a normal embedding `E(N)` (3 -> e -> e, ReLU) and a bottleneck MLP
//!   `[F, E(N)] -> f -> C` whose output is added to `F`, before the tokens enter the transformer.
//!
//! Weight names: `lge.normal_head.{conv1,conv2}`, `lge.{img,pcd}_fusion.{embed1,embed2,down,up}`.

use tch::nn::Path;
use tch::{Kind, Tensor};

use crate::config::LgeConfig;
use crate::error::{input_err, Result};
use crate::layers::conv::{Conv2d, ConvSpec};
use crate::layers::l2_normalize;
use crate::layers::linear::Linear;

/// The Image Normal Prediction Head: `(1, C, h, w)` -> unit normals `(1, 3, h, w)`.
#[derive(Debug)]
pub struct NormalHead {
    conv1: Conv2d,
    conv2: Conv2d,
}

impl NormalHead {
    /// `in_dim` = width of the coarse map.
    pub fn new(p: &Path, in_dim: i64, hidden_dim: i64) -> Self {
        Self {
            conv1: Conv2d::new(&(p / "conv1"), in_dim, hidden_dim, ConvSpec::k(1)),
            conv2: Conv2d::new(&(p / "conv2"), hidden_dim, 3, ConvSpec::k(1)),
        }
    }

    /// `(1, C, h, w)` -> `(1, 3, h, w)`, L2-normalised over the channel.
    pub fn forward(&self, coarse: &Tensor) -> Tensor {
        l2_normalize(&self.conv2.forward(&self.conv1.forward(coarse).relu()), 1)
    }
}

/// Normal embedding and bottleneck fusion of one modality.
#[derive(Debug)]
pub struct NormalFusion {
    embed1: Linear,
    embed2: Linear,
    down: Linear,
    up: Linear,
}

impl NormalFusion {
    /// Tokens of width `dim`.
    pub fn new(p: &Path, dim: i64, config: &LgeConfig) -> Self {
        let e = config.embed_dim;
        Self {
            embed1: Linear::new(&(p / "embed1"), 3, e),
            embed2: Linear::new(&(p / "embed2"), e, e),
            down: Linear::new(&(p / "down"), dim + e, config.fusion_dim),
            up: Linear::new(&(p / "up"), config.fusion_dim, dim),
        }
    }

    /// `tokens (1, N, C)`, `normals (1, N, 3)` -> `(1, N, C)`: `F + up(relu(down([F, E(N)])))`.
    pub fn forward(&self, tokens: &Tensor, normals: &Tensor) -> Tensor {
        let embedded = self
            .embed2
            .forward(&self.embed1.forward(normals).relu())
            .relu();
        let joint = Tensor::cat(&[tokens, &embedded], 2);
        tokens + self.up.forward(&self.down.forward(&joint).relu())
    }
}

/// The LGE module.
#[derive(Debug)]
pub struct Lge {
    normal_head: NormalHead,
    img_fusion: NormalFusion,
    pcd_fusion: NormalFusion,
}

impl Lge {
    /// Weights under `p` (`lge` in the model); image tokens of width `img_dim`, point tokens
    /// of width `pcd_dim`.
    pub fn new(p: &Path, config: &LgeConfig, img_dim: i64, pcd_dim: i64) -> Self {
        Self {
            normal_head: NormalHead::new(&(p / "normal_head"), img_dim, config.head_hidden_dim),
            img_fusion: NormalFusion::new(&(p / "img_fusion"), img_dim, config),
            pcd_fusion: NormalFusion::new(&(p / "pcd_fusion"), pcd_dim, config),
        }
    }

    /// `N_I`: `(1, C, h, w)` coarse map -> `(1, 3, h, w)` unit normals.
    pub fn image_normals(&self, coarse: &Tensor) -> Tensor {
        self.normal_head.forward(coarse)
    }

    /// Image tokens `(1, Ni, C)` fused with their normals `(1, Ni, 3)`.
    pub fn fuse_image(&self, tokens: &Tensor, normals: &Tensor) -> Tensor {
        self.img_fusion.forward(tokens, normals)
    }

    /// Point tokens `(1, N3, C)` fused with the coarse-node normals `(1, N3, 3)`.
    pub fn fuse_points(&self, tokens: &Tensor, normals: &Tensor) -> Tensor {
        self.pcd_fusion.forward(tokens, normals)
    }
}

/// Normals of an `(1, 3, h, w)` map resized to `(grid_h, grid_w)` (bilinear, align_corners, as
/// the image tokens) and renormalised, flattened row-major -> `(1, grid_h * grid_w, 3)`.
pub fn normal_tokens(normals: &Tensor, grid_h: i64, grid_w: i64) -> Tensor {
    let resized = crate::fusion::image_tokens(normals, grid_h, grid_w);
    l2_normalize(&resized, 2)
}

/// `L_N = 1 - mean over valid pixels of N_I . N_I'`: `predicted (1, 3, h, w)` unit normals,
/// `labels (h * w, 3)` unit normals, `valid (h * w)` bool. 0 for identical normals, 2 for
/// opposite ones; 0 (with a gradient path) when no pixel is valid.
pub fn normal_loss(predicted: &Tensor, labels: &Tensor, valid: &Tensor) -> Result<Tensor> {
    let s = predicted.size();
    if s.len() != 4 || s[0] != 1 || s[1] != 3 {
        return Err(input_err(format!(
            "predicted normals must be (1, 3, h, w), found {s:?}"
        )));
    }
    let n = s[2] * s[3];
    if labels.size() != [n, 3] || valid.size() != [n] {
        return Err(input_err(format!(
            "normal labels must be ({n}, 3) with a ({n}) validity mask for a {}x{} map, found \
             {:?} and {:?}",
            s[2],
            s[3],
            labels.size(),
            valid.size()
        )));
    }
    let flat = predicted.squeeze_dim(0).view([3, n]).transpose(0, 1); // (n, 3)
    let dots = (flat * labels.to_kind(Kind::Float)).sum_dim_intlist(1, false, Kind::Float);
    let mask = valid.to_kind(Kind::Float);
    let count = mask.sum(Kind::Float);
    if count.double_value(&[]) == 0.0 {
        return Ok(dots.sum(Kind::Float) * 0.0);
    }
    Ok(1.0 - (dots * &mask).sum(Kind::Float) / count)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn unit_map(n: [f32; 3], h: i64, w: i64) -> Tensor {
        Tensor::from_slice(&n)
            .view([1, 3, 1, 1])
            .expand([1, 3, h, w], false)
            .contiguous()
    }

    #[test]
    fn normal_loss_is_zero_for_identical_and_two_for_opposite_normals() {
        let n = [0.6f32, 0.0, 0.8];
        let pred = unit_map(n, 2, 3);
        let labels = Tensor::from_slice(&n).view([1, 3]).expand([6, 3], false);
        let valid = Tensor::ones([6], (Kind::Bool, Device::Cpu));
        let same = normal_loss(&pred, &labels, &valid)
            .unwrap()
            .double_value(&[]);
        assert!(same.abs() < 1e-6, "{same}");
        let opposite = normal_loss(&pred, &(-&labels), &valid)
            .unwrap()
            .double_value(&[]);
        assert!((opposite - 2.0).abs() < 1e-6, "{opposite}");
        // Invalid pixels do not count: one opposite label, masked out.
        let mut mixed = Vec::new();
        for i in 0..6 {
            let sign = if i == 2 { -1.0 } else { 1.0 };
            mixed.extend(n.iter().map(|c| c * sign));
        }
        let mixed = Tensor::from_slice(&mixed).view([6, 3]);
        let mask = Tensor::from_slice(&[true, true, false, true, true, true]);
        let masked = normal_loss(&pred, &mixed, &mask).unwrap().double_value(&[]);
        assert!(masked.abs() < 1e-6, "{masked}");
        let none = Tensor::zeros([6], (Kind::Bool, Device::Cpu));
        assert_eq!(
            normal_loss(&pred, &mixed, &none).unwrap().double_value(&[]),
            0.0
        );
        assert!(normal_loss(&pred, &labels.narrow(0, 0, 5), &valid).is_err());
    }

    #[test]
    fn head_predicts_unit_normals_and_fusion_keeps_shapes() {
        crate::layers::init::seed(3);
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let config = LgeConfig::default();
        let lge = Lge::new(&(vs.root() / "lge"), &config, 16, 32);
        let coarse = Tensor::randn([1, 16, 6, 8], (Kind::Float, Device::Cpu));
        let normals = lge.image_normals(&coarse);
        assert_eq!(normals.size(), [1, 3, 6, 8]);
        let norms = normals.norm_scalaropt_dim(2.0, [1], false);
        assert!((norms - 1.0).abs().max().double_value(&[]) < 1e-5);
        let tokens = normal_tokens(&normals, 3, 4);
        assert_eq!(tokens.size(), [1, 12, 3]);
        let img = Tensor::randn([1, 12, 16], (Kind::Float, Device::Cpu));
        assert_eq!(lge.fuse_image(&img, &tokens).size(), [1, 12, 16]);
        let pcd = Tensor::randn([1, 5, 32], (Kind::Float, Device::Cpu));
        let pn = l2_normalize(&Tensor::randn([1, 5, 3], (Kind::Float, Device::Cpu)), 2);
        assert_eq!(lge.fuse_points(&pcd, &pn).size(), [1, 5, 32]);
    }
}
