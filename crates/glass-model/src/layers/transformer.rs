//! vision3d `TransformerLayer`: post-LN multi-head attention + feed-forward, no dropout.
//!
//! Names: `attention.attention.{q,k,v}_token_layer`, `attention.linear`, `attention.norm`,
//! `output.expand`, `output.squeeze`, `output.norm`.

use tch::nn::Path;
use tch::{Kind, Tensor};

use super::linear::Linear;
use super::norm::LayerNorm;

/// One transformer layer of width `d` with `h` heads and a `2d` ReLU feed-forward.
#[derive(Debug)]
pub struct TransformerLayer {
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    attn_out: Linear,
    attn_norm: LayerNorm,
    expand: Linear,
    squeeze: Linear,
    out_norm: LayerNorm,
    num_heads: i64,
    head_dim: i64,
}

impl TransformerLayer {
    /// `d_model` must be divisible by `num_heads` (checked by the config).
    pub fn new(p: &Path, d_model: i64, num_heads: i64) -> Self {
        let a = p / "attention";
        let mha = &a / "attention";
        let o = p / "output";
        Self {
            q_proj: Linear::new(&(&mha / "q_token_layer"), d_model, d_model),
            k_proj: Linear::new(&(&mha / "k_token_layer"), d_model, d_model),
            v_proj: Linear::new(&(&mha / "v_token_layer"), d_model, d_model),
            attn_out: Linear::new(&(&a / "linear"), d_model, d_model),
            attn_norm: LayerNorm::new(&(&a / "norm"), d_model),
            expand: Linear::new(&(&o / "expand"), d_model, 2 * d_model),
            squeeze: Linear::new(&(&o / "squeeze"), 2 * d_model, d_model),
            out_norm: LayerNorm::new(&(&o / "norm"), d_model),
            num_heads,
            head_dim: d_model / num_heads,
        }
    }

    /// `q (B, N, d)` attends to `kv (B, M, d)` (keys and values are the same tokens here) ->
    /// `(B, N, d)`. No masks: the reference passes none.
    pub fn forward(&self, q: &Tensor, kv: &Tensor) -> Tensor {
        let heads = |x: Tensor| {
            let s = x.size();
            x.view([s[0], s[1], self.num_heads, self.head_dim])
                .permute([0, 2, 1, 3])
        };
        let qh = heads(self.q_proj.forward(q)); // (B, h, N, c)
        let kh = heads(self.k_proj.forward(kv)); // (B, h, M, c)
        let vh = heads(self.v_proj.forward(kv)); // (B, h, M, c)
        let scores = Tensor::einsum("bhnc,bhmc->bhnm", &[&qh, &kh], None::<i64>)
            / (self.head_dim as f64).sqrt();
        let attention = scores.softmax(-1, Kind::Float);
        let hidden = attention.matmul(&vh); // (B, h, N, c)
        let s = hidden.size();
        let hidden =
            hidden
                .permute([0, 2, 1, 3])
                .reshape([s[0], s[2], self.num_heads * self.head_dim]);
        let x = self
            .attn_norm
            .forward(&(self.attn_out.forward(&hidden) + q));
        let ffn = self.squeeze.forward(&self.expand.forward(&x).relu());
        self.out_norm.forward(&(&x + ffn))
    }
}
