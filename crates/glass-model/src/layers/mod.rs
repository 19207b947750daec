//! Building blocks shared by the backbones and the transformer. Every block stores its weights
//! under the same names as the reference's PyTorch modules, so a 2D3D-MATR state dict loads
//! unchanged (see [`crate::checkpoint`]).

pub mod conv;
pub mod embedding;
pub mod init;
pub mod kpconv;
pub mod linear;
pub mod norm;
pub mod transformer;

use tch::Tensor;

/// LeakyReLU with slope 0.2 (vision3d's default for `"LeakyReLU"`). tch's `leaky_relu` has the
/// fixed slope 0.01; `max(x, 0.2 x)` is the same function (bit for bit: both return `x` for
/// `x > 0` and `0.2 * x` otherwise).
pub fn leaky_relu(x: &Tensor) -> Tensor {
    x.maximum(&(x * 0.2))
}

/// `F.normalize(x, p=2, dim)`: `x / max(||x||, 1e-12)`.
pub fn l2_normalize(x: &Tensor, dim: i64) -> Tensor {
    let norm = x
        .norm_scalaropt_dim(2.0, [dim], true)
        .clamp_min(1e-12)
        .expand_as(x);
    x / norm
}

/// vision3d's `index_select(inputs, indices, dim=0)` for a multi-dimensional index:
/// `inputs (N, *rest)`, `indices (*idx)` -> `(*idx, *rest)`.
pub fn gather_rows(inputs: &Tensor, indices: &Tensor) -> Tensor {
    let mut shape = indices.size();
    shape.extend_from_slice(&inputs.size()[1..]);
    inputs
        .index_select(0, &indices.view([-1]))
        .view(shape.as_slice())
}
