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
/// fixed slope 0.01; `relu(x) - 0.2 relu(-x)` is the same function bit for bit (`x` for `x > 0`,
/// `0.2 x` otherwise) and 2-3x cheaper forward and backward than `max(x, 0.2 x)`, whose
/// backward masks the gradient twice.
pub fn leaky_relu(x: &Tensor) -> Tensor {
    x.relu() - x.neg().relu() * 0.2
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

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    #[test]
    fn leaky_relu_is_max_of_x_and_its_fifth_bit_for_bit() {
        tch::manual_seed(4);
        let edge = Tensor::from_slice(&[-3.5f32, -1e-30, -0.0, 0.0, 1e-30, 0.7, 12.0, -0.1]);
        let x = Tensor::cat(
            &[edge, Tensor::randn([1000], (Kind::Float, tch::Device::Cpu))],
            0,
        );
        let want = x.maximum(&(&x * 0.2));
        assert!(leaky_relu(&x).equal(&want));
        assert_eq!(x.kind(), Kind::Float);
    }
}
