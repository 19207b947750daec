//! `nn.Linear` (`weight (out, in)`, `bias (out)`) and vision3d's `UnaryBlockPackMode`.

use tch::nn::Path;
use tch::Tensor;

use super::init::fan_in_uniform;
use super::leaky_relu_owned;
use super::norm::GroupNorm;
use crate::error::Result;

/// `nn.Linear(in, out)` with PyTorch's default initialisation.
#[derive(Debug)]
pub struct Linear {
    weight: Tensor,
    bias: Tensor,
}

impl Linear {
    /// `weight (out, in)`, `bias (out)`.
    pub fn new(p: &Path, in_dim: i64, out_dim: i64) -> Self {
        Self {
            weight: fan_in_uniform(p, "weight", &[out_dim, in_dim], in_dim),
            bias: fan_in_uniform(p, "bias", &[out_dim], in_dim),
        }
    }

    /// `(*, in)` -> `(*, out)`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        x.linear(&self.weight, Some(&self.bias))
    }
}

/// vision3d `UnaryBlockPackMode`: Linear (`mlp`) - GroupNorm (`norm.norm`) - LeakyReLU(0.2)
/// (optional) on packed point features.
#[derive(Debug)]
pub struct UnaryBlock {
    mlp: Linear,
    norm: GroupNorm,
    act: bool,
}

impl UnaryBlock {
    /// `in -> out`; `act = false` leaves out the activation (the residual blocks' last unary).
    pub fn new(p: &Path, in_dim: i64, out_dim: i64, act: bool) -> Result<Self> {
        Ok(Self {
            mlp: Linear::new(&(p / "mlp"), in_dim, out_dim),
            norm: GroupNorm::new(&(p / "norm" / "norm"), out_dim)?,
            act,
        })
    }

    /// `(N, in)` -> `(N, out)`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.norm.forward_packed(&self.mlp.forward(x));
        if self.act {
            leaky_relu_owned(y)
        } else {
            y
        }
    }
}
