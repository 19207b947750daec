//! vision3d `FourierEmbedding(L, use_pi=False, use_input=True)`.

use tch::{Kind, Tensor};

/// `e(x) = [x, sin(2^0 x), cos(2^0 x), ..., sin(2^(L-1) x), cos(2^(L-1) x)]` where each
/// `sin(2^l x)` / `cos(2^l x)` block spans all `n` input dimensions (layout per frequency:
/// `[sin over dims, cos over dims]`). `(*, n)` -> `(*, (2L + 1) n)`.
pub fn fourier_embedding(inputs: &Tensor, length: i64) -> Tensor {
    let shape = inputs.size();
    let n = *shape.last().unwrap_or(&1);
    let batch: Vec<i64> = shape[..shape.len() - 1].to_vec();
    let x = inputs.view([-1, 1, n]); // (B, 1, n)
                                     // Exact powers of two, as `2.0 ** arange(L)`.
    let factors: Vec<f32> = (0..length).map(|l| 2f32.powi(l as i32)).collect();
    let factors = Tensor::from_slice(&factors)
        .to_kind(Kind::Float)
        .to_device(inputs.device())
        .view([1, -1, 1]); // (1, L, 1)
    let thetas = factors * &x; // (B, L, n)
    let embeddings = Tensor::cat(&[thetas.sin(), thetas.cos()], -1); // (B, L, 2n)
    let mut out_shape = batch.clone();
    out_shape.push(2 * length * n);
    let embeddings = embeddings.view(out_shape.as_slice());
    Tensor::cat(&[inputs, &embeddings], -1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_the_reference() {
        let x = Tensor::from_slice(&[0.5f32, -1.0]).view([1, 2]);
        let e = fourier_embedding(&x, 2);
        assert_eq!(e.size(), vec![1, 10]);
        let v: Vec<f32> = Vec::try_from(e.view([-1])).unwrap();
        let expect = [
            0.5,
            -1.0,
            0.5f32.sin(),
            (-1f32).sin(),
            0.5f32.cos(),
            (-1f32).cos(),
            1f32.sin(),
            (-2f32).sin(),
            1f32.cos(),
            (-2f32).cos(),
        ];
        for (a, b) in v.iter().zip(expect) {
            assert!((a - b).abs() < 1e-6, "{v:?}");
        }
    }
}
