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

    /// `forward(cat([map(head), tail], 1))` for a `map` linear in the rows of its input (an
    /// interpolation: each output row a fixed weighted sum of input rows) as
    /// `map(head W_h^T) + tail W_t^T + b`: the weights' head columns are applied to the rows
    /// before `map` instead of after it. Where `map` makes many rows of few (the decoder's
    /// upsampling), the product runs on the few rows, `map` moves `out` channels instead of
    /// `head`'s, and the concatenation is never built.
    /// `head (M, h)`, `tail (N, in - h)`, `map: (M, out) -> (N, out)` -> `(N, out)`.
    pub fn forward_mapped_cat(
        &self,
        head: &Tensor,
        tail: &Tensor,
        map: impl FnOnce(&Tensor) -> Tensor,
    ) -> Tensor {
        let h = head.size()[1];
        let width = self.weight.size()[1];
        let head_out = head.linear(&self.weight.narrow(1, 0, h), None::<&Tensor>);
        map(&head_out) + tail.linear(&self.weight.narrow(1, h, width - h), Some(&self.bias))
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
        self.norm_act(self.mlp.forward(x))
    }

    /// `forward(cat([map(head), tail], 1))` for a row-linear `map` (see
    /// [`Linear::forward_mapped_cat`]).
    pub fn forward_mapped_cat(
        &self,
        head: &Tensor,
        tail: &Tensor,
        map: impl FnOnce(&Tensor) -> Tensor,
    ) -> Tensor {
        self.norm_act(self.mlp.forward_mapped_cat(head, tail, map))
    }

    fn norm_act(&self, x: Tensor) -> Tensor {
        let y = self.norm.forward_packed(&x);
        if self.act {
            leaky_relu_owned(y)
        } else {
            y
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::init;
    use tch::nn::VarStore;
    use tch::{Device, Kind};

    /// The split product equals the Linear of the concatenation, through an interpolation-like
    /// row map (each output row a weighted sum of input rows).
    #[test]
    fn mapped_cat_equals_the_linear_of_the_concatenation() {
        init::seed(2);
        let vs = VarStore::new(Device::Cpu);
        let linear = Linear::new(&vs.root(), 5 + 3, 4);
        let head = Tensor::from_slice(&init::uniform(6 * 5, -1.0, 1.0)).view([6, 5]);
        let tail = Tensor::from_slice(&init::uniform(9 * 3, -1.0, 1.0)).view([9, 3]);
        let map_weights = Tensor::from_slice(&init::uniform(9 * 6, 0.0, 1.0)).view([9, 6]);
        let map = |x: &Tensor| map_weights.matmul(x);
        let want = linear.forward(&Tensor::cat(&[map(&head), tail.shallow_clone()], 1));
        let got = linear.forward_mapped_cat(&head, &tail, map);
        let err = (&got - &want).abs().max().double_value(&[]);
        assert!(err < 1e-5, "max |split - cat| = {err}");
        assert!(want.abs().sum(Kind::Float).double_value(&[]) > 1.0);
    }
}
