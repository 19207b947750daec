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

/// LeakyReLU with slope 0.2 (vision3d's default for `"LeakyReLU"`) in one kernel each way.
/// tch's `leaky_relu` has the fixed slope 0.01, but `leaky_relu_backward(x, mask = x)` is `x`
/// where `x > 0` and `0.2 x` elsewhere, the same function bit for bit; with the mask detached,
/// autograd differentiates it through its first argument only, which is `leaky_relu_backward`
/// again: LeakyReLU's own gradient, one kernel (against four forward and five backward for
/// `relu(x) - 0.2 relu(-x)`).
pub fn leaky_relu(x: &Tensor) -> Tensor {
    x.detach().leaky_relu_backward(x, LEAKY_SLOPE, false)
}

/// [`leaky_relu`] of a tensor the caller gives up: in place when nothing records its graph
/// (inference, frozen modules), so that no second map of its size is allocated.
pub fn leaky_relu_owned(y: Tensor) -> Tensor {
    if y.requires_grad() {
        return leaky_relu(&y);
    }
    // Elementwise with the output aliasing both inputs exactly: safe in TensorIterator.
    let _ = y.leaky_relu_backward_grad_input(&y, &y, LEAKY_SLOPE, false);
    y
}

/// The negative slope of every LeakyReLU of the network.
const LEAKY_SLOPE: f64 = 0.2;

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
        assert!(leaky_relu_owned(x.copy()).equal(&want));
        assert_eq!(x.kind(), Kind::Float);
    }

    #[test]
    fn leaky_relu_gradient_is_one_or_a_fifth_and_owned_keeps_the_graph() {
        let values = [-3.5f32, -0.25, 0.5, 2.0];
        let x = Tensor::from_slice(&values).set_requires_grad(true);
        let weights = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0]);
        let y = leaky_relu_owned(&x * 1.0);
        (&y * &weights).sum(Kind::Float).backward();
        let grad = Vec::<f32>::try_from(x.grad()).unwrap();
        assert_eq!(grad, vec![0.2, 0.4, 3.0, 4.0]);
        // Without a graph the owned form works in place: the input's storage is the output's.
        let z = Tensor::from_slice(&values);
        let ptr = z.data_ptr();
        let out = leaky_relu_owned(z);
        assert_eq!(out.data_ptr(), ptr);
        assert_eq!(
            Vec::<f32>::try_from(out).unwrap(),
            vec![-0.7, -0.05, 0.5, 2.0]
        );
    }
}
