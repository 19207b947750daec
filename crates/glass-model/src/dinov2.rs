//! DINOv2 (ViT with 14 x 14 patches), the forward of Hugging Face transformers' `Dinov2Model` and
//! `Dinov2Backbone` (transformers 5.27.1, checked by `tests/transformers_parity.rs`).
//!
//! # Weight names
//!
//! Variables are named as the published hub checkpoints (`facebook/dinov2-*`, the transformers 4
//! layout) name them, so their `model.safetensors` loads with no renaming:
//! `embeddings.{cls_token, mask_token, position_embeddings}`,
//! `embeddings.patch_embeddings.projection.{weight, bias}`,
//! `encoder.layer.{i}.{norm1, norm2}.{weight, bias}`,
//! `encoder.layer.{i}.attention.attention.{query, key, value}.{weight, bias}`,
//! `encoder.layer.{i}.attention.output.dense.{weight, bias}`,
//! `encoder.layer.{i}.layer_scale{1, 2}.lambda1`,
//! `encoder.layer.{i}.mlp.{fc1, fc2}.{weight, bias}` (GELU MLP) or
//! `encoder.layer.{i}.mlp.{weights_in, weights_out}.{weight, bias}` (SwiGLU, giant), and
//! `layernorm.{weight, bias}`.
//!
//! [`Dinov2::load`] also accepts the transformers 5 state-dict layout (`attention.q_proj`,
//! `attention.o_proj`, `mlp.gate_proj` + `mlp.up_proj`, `mlp.down_proj`, ...; see
//! [`published_name_of`]) and a `dinov2.` prefix (a `Dinov2For*` checkpoint; its other keys, e.g.
//! a classifier, are ignored).

use std::collections::BTreeMap;
use std::path::Path as FsPath;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use tch::nn::{Init, Path, VarStore};
use tch::{Device, Kind, Tensor};

use crate::checkpoint::read_tensor_file;
use crate::error::{config_err, input_err, ModelError, Result};
use crate::layers::init::fan_in_uniform;

/// ImageNet mean of the RGB channels in [0, 1] (DINOv2's and Depth Anything's normalisation).
pub const IMAGENET_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation of the RGB channels in [0, 1].
pub const IMAGENET_STD: [f64; 3] = [0.229, 0.224, 0.225];

/// The MLP activation (`hidden_act` of the HF config).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HiddenAct {
    /// Exact GELU (`"gelu"`, DINOv2's).
    Gelu,
    /// Tanh-approximated GELU (`"gelu_new"`, `"gelu_pytorch_tanh"`).
    GeluTanh,
    /// SiLU (`"silu"`, `"swish"`).
    Silu,
    /// ReLU.
    Relu,
}

impl HiddenAct {
    fn from_hf(name: &str) -> Option<Self> {
        match name {
            "gelu" => Some(Self::Gelu),
            "gelu_new" | "gelu_pytorch_tanh" | "gelu_fast" => Some(Self::GeluTanh),
            "silu" | "swish" => Some(Self::Silu),
            "relu" => Some(Self::Relu),
            _ => None,
        }
    }

    fn apply(self, x: &Tensor) -> Tensor {
        match self {
            Self::Gelu => x.gelu("none"),
            Self::GeluTanh => x.gelu("tanh"),
            Self::Silu => x.silu(),
            Self::Relu => x.relu(),
        }
    }
}

/// Hyper-parameters of a DINOv2 ViT (the fields of HF `Dinov2Config` that shape the forward).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dinov2Config {
    /// Token width.
    pub hidden_size: i64,
    /// Number of transformer blocks.
    pub num_hidden_layers: i64,
    /// Attention heads per block (`hidden_size` must be a multiple).
    pub num_attention_heads: i64,
    /// MLP hidden width / `hidden_size` (the hidden width is `int(hidden_size * mlp_ratio)`).
    pub mlp_ratio: f64,
    /// MLP activation (unused with SwiGLU, which is SiLU-gated).
    pub hidden_act: HiddenAct,
    /// Epsilon of every LayerNorm.
    pub layer_norm_eps: f64,
    /// Side of the training image, pixels: the position embeddings are a
    /// `(image_size / patch_size)^2` grid, interpolated to other inputs.
    pub image_size: i64,
    /// Patch side, pixels.
    pub patch_size: i64,
    /// Input channels.
    pub num_channels: i64,
    /// Whether query, key and value have biases.
    pub qkv_bias: bool,
    /// Initial LayerScale value (only the initialisation; checkpoints carry the learnt values).
    pub layerscale_value: f64,
    /// SwiGLU MLP (ViT-g) instead of the GELU MLP.
    pub use_swiglu_ffn: bool,
    /// Whether the model has `embeddings.mask_token` (HF default true).
    pub use_mask_token: bool,
    /// Whether backbone stage outputs go through the final layernorm (HF `apply_layernorm`).
    pub apply_layernorm: bool,
}

impl Default for Dinov2Config {
    /// HF `Dinov2Config()` defaults (ViT-B/14 at 224 pixels).
    fn default() -> Self {
        Self {
            hidden_size: 768,
            num_hidden_layers: 12,
            num_attention_heads: 12,
            mlp_ratio: 4.0,
            hidden_act: HiddenAct::Gelu,
            layer_norm_eps: 1e-6,
            image_size: 224,
            patch_size: 14,
            num_channels: 3,
            qkv_bias: true,
            layerscale_value: 1.0,
            use_swiglu_ffn: false,
            use_mask_token: true,
            apply_layernorm: true,
        }
    }
}

impl Dinov2Config {
    fn published(hidden_size: i64, num_hidden_layers: i64, num_attention_heads: i64) -> Self {
        Self {
            hidden_size,
            num_hidden_layers,
            num_attention_heads,
            image_size: 518,
            ..Self::default()
        }
    }

    /// `facebook/dinov2-small`: ViT-S/14, 384 wide, 12 blocks, 6 heads (22 M parameters).
    pub fn vit_small_14() -> Self {
        Self::published(384, 12, 6)
    }

    /// `facebook/dinov2-base`: ViT-B/14, 768 wide, 12 blocks, 12 heads (86 M parameters).
    pub fn vit_base_14() -> Self {
        Self::published(768, 12, 12)
    }

    /// `facebook/dinov2-large`: ViT-L/14, 1024 wide, 24 blocks, 16 heads (300 M parameters).
    pub fn vit_large_14() -> Self {
        Self::published(1024, 24, 16)
    }

    /// `facebook/dinov2-giant`: ViT-g/14, 1536 wide, 40 blocks, 24 heads, SwiGLU MLP (1.1 B
    /// parameters).
    pub fn vit_giant_14() -> Self {
        Self {
            use_swiglu_ffn: true,
            ..Self::published(1536, 40, 24)
        }
    }

    /// A tiny random-weight config for tests: 32 wide, 2 blocks, 2 heads, 56-pixel images.
    pub fn tiny() -> Self {
        Self {
            hidden_size: 32,
            num_hidden_layers: 2,
            num_attention_heads: 2,
            image_size: 56,
            ..Self::default()
        }
    }

    /// Patches per side of the position-embedding grid.
    pub fn grid_side(&self) -> i64 {
        self.image_size / self.patch_size
    }

    /// Width of the MLP's hidden layer: `int(hidden * mlp_ratio)`, and for SwiGLU two thirds of
    /// that rounded up to a multiple of 8 (as HF `Dinov2SwiGLUFFN`).
    pub fn mlp_hidden_size(&self) -> i64 {
        let hidden = (self.hidden_size as f64 * self.mlp_ratio) as i64;
        if self.use_swiglu_ffn {
            ((hidden as f64 * 2.0 / 3.0) as i64 + 7) / 8 * 8
        } else {
            hidden
        }
    }

    /// Checks ranges and consistency.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("dinov2.hidden_size", self.hidden_size),
            ("dinov2.num_hidden_layers", self.num_hidden_layers),
            ("dinov2.num_attention_heads", self.num_attention_heads),
            ("dinov2.patch_size", self.patch_size),
            ("dinov2.num_channels", self.num_channels),
        ];
        for (field, value) in positive {
            if value < 1 {
                return Err(config_err(field, value, "must be >= 1"));
            }
        }
        if self.hidden_size % self.num_attention_heads != 0 {
            return Err(config_err(
                "dinov2.num_attention_heads",
                self.num_attention_heads,
                format!("must divide hidden_size {}", self.hidden_size),
            ));
        }
        if self.image_size < self.patch_size {
            return Err(config_err(
                "dinov2.image_size",
                self.image_size,
                format!("must be at least one patch ({})", self.patch_size),
            ));
        }
        if !self.mlp_ratio.is_finite() || self.mlp_ratio <= 0.0 || self.mlp_hidden_size() < 1 {
            return Err(config_err(
                "dinov2.mlp_ratio",
                self.mlp_ratio,
                "must be > 0",
            ));
        }
        if !self.layer_norm_eps.is_finite() || self.layer_norm_eps <= 0.0 {
            return Err(config_err(
                "dinov2.layer_norm_eps",
                self.layer_norm_eps,
                "must be > 0",
            ));
        }
        Ok(())
    }

    /// Reads a HF `config.json` of a DINOv2 model (`model_type` `"dinov2"`); fields it leaves out
    /// take HF's defaults (a hub `config.json` only lists the non-default ones).
    pub fn from_hf_json(path: &FsPath) -> Result<Self> {
        let value = read_json(path)?;
        Self::from_hf_value(&value).map_err(|reason| ModelError::ConfigFile {
            source_name: path.display().to_string(),
            reason,
        })
    }

    /// [`Self::from_hf_json`] on parsed JSON (also the `backbone_config` of Depth Anything).
    pub fn from_hf_value(v: &Value) -> std::result::Result<Self, String> {
        let d = Self::default();
        if let Some(t) = v.get("model_type").and_then(Value::as_str) {
            if t != "dinov2" {
                return Err(format!("model_type is {t:?}, not \"dinov2\""));
            }
        }
        let hidden_act = match v.get("hidden_act") {
            None => d.hidden_act,
            Some(a) => {
                let name = a.as_str().ok_or("hidden_act is not a string")?;
                HiddenAct::from_hf(name).ok_or(format!("hidden_act {name:?} is not supported"))?
            }
        };
        let config = Self {
            hidden_size: json_int(v, "hidden_size", d.hidden_size)?,
            num_hidden_layers: json_int(v, "num_hidden_layers", d.num_hidden_layers)?,
            num_attention_heads: json_int(v, "num_attention_heads", d.num_attention_heads)?,
            mlp_ratio: json_f64(v, "mlp_ratio", d.mlp_ratio)?,
            hidden_act,
            layer_norm_eps: json_f64(v, "layer_norm_eps", d.layer_norm_eps)?,
            image_size: json_square(v, "image_size", d.image_size)?,
            patch_size: json_square(v, "patch_size", d.patch_size)?,
            num_channels: json_int(v, "num_channels", d.num_channels)?,
            qkv_bias: json_bool(v, "qkv_bias", d.qkv_bias)?,
            layerscale_value: json_f64(v, "layerscale_value", d.layerscale_value)?,
            use_swiglu_ffn: json_bool(v, "use_swiglu_ffn", d.use_swiglu_ffn)?,
            use_mask_token: json_bool(v, "use_mask_token", d.use_mask_token)?,
            apply_layernorm: json_bool(v, "apply_layernorm", d.apply_layernorm)?,
        };
        config.validate().map_err(|e| e.to_string())?;
        Ok(config)
    }
}

pub(crate) fn read_json(path: &FsPath) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| ModelError::ConfigFile {
        source_name: path.display().to_string(),
        reason: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| ModelError::ConfigFile {
        source_name: path.display().to_string(),
        reason: format!("not JSON: {e}"),
    })
}

pub(crate) fn json_int(v: &Value, key: &str, default: i64) -> std::result::Result<i64, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(default),
        Some(x) => x
            .as_i64()
            .or_else(|| x.as_f64().filter(|f| f.fract() == 0.0).map(|f| f as i64))
            .ok_or(format!("{key} = {x} is not an integer")),
    }
}

pub(crate) fn json_f64(v: &Value, key: &str, default: f64) -> std::result::Result<f64, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(default),
        Some(x) => x.as_f64().ok_or(format!("{key} = {x} is not a number")),
    }
}

pub(crate) fn json_bool(v: &Value, key: &str, default: bool) -> std::result::Result<bool, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(default),
        Some(x) => x.as_bool().ok_or(format!("{key} = {x} is not a boolean")),
    }
}

/// An `int` or a square `[n, n]` (HF allows pairs for image and patch sizes).
fn json_square(v: &Value, key: &str, default: i64) -> std::result::Result<i64, String> {
    match v.get(key) {
        Some(Value::Array(a)) => {
            let sides: Vec<i64> = a.iter().filter_map(Value::as_i64).collect();
            match sides.as_slice() {
                [h, w] if h == w => Ok(*h),
                _ => Err(format!("{key} = {a:?}: only square sizes are supported")),
            }
        }
        _ => json_int(v, key, default),
    }
}

/// `(B, 3, H, W)` RGB in [0, 1] -> ImageNet-normalised `(x - mean) / std` per channel.
pub fn imagenet_normalize(rgb01: &Tensor) -> Tensor {
    let opts = (Kind::Float, rgb01.device());
    let mean = Tensor::from_slice(&IMAGENET_MEAN)
        .to_kind(opts.0)
        .to_device(opts.1);
    let std = Tensor::from_slice(&IMAGENET_STD)
        .to_kind(opts.0)
        .to_device(opts.1);
    (rgb01.to_kind(Kind::Float) - mean.view([1, 3, 1, 1])) / std.view([1, 3, 1, 1])
}

/// The side nearest to `side` that is a multiple of `patch` (at least one patch).
pub fn nearest_patch_multiple(side: i64, patch: i64) -> i64 {
    (((side as f64) / patch as f64).round() as i64).max(1) * patch
}

/// Resizes `(B, C, H, W)` so that both sides are the nearest multiples of `patch` (at least one
/// patch), bicubic with antialiasing (as the HF image processors' torchvision resize), e.g.
/// 480 x 640 -> 476 x 644 for `patch` 14. Returns the input unchanged when it already fits.
pub fn resize_to_patch_multiple(pixel_values: &Tensor, patch: i64) -> Tensor {
    let size = pixel_values.size();
    let (h, w) = (size[size.len() - 2], size[size.len() - 1]);
    let (nh, nw) = (
        nearest_patch_multiple(h, patch),
        nearest_patch_multiple(w, patch),
    );
    if (nh, nw) == (h, w) {
        return pixel_values.shallow_clone();
    }
    pixel_values.internal_upsample_bicubic2d_aa([nh, nw], false, None, None)
}

/// `nn.Linear` with an optional bias, weights `weight (out, in)`, `bias (out)`.
#[derive(Debug)]
pub(crate) struct Linear {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Linear {
    pub(crate) fn new(p: &Path, in_dim: i64, out_dim: i64, bias: bool) -> Self {
        Self {
            weight: fan_in_uniform(p, "weight", &[out_dim, in_dim], in_dim),
            bias: bias.then(|| fan_in_uniform(p, "bias", &[out_dim], in_dim)),
        }
    }

    /// `(*, in)` -> `(*, out)`.
    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        x.linear(&self.weight, self.bias.as_ref())
    }
}

/// `nn.LayerNorm(d, eps)` (`weight`, `bias`).
#[derive(Debug)]
struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    dim: i64,
    eps: f64,
}

impl LayerNorm {
    fn new(p: &Path, dim: i64, eps: f64) -> Self {
        Self {
            weight: p.var("weight", &[dim], Init::Const(1.0)),
            bias: p.var("bias", &[dim], Init::Const(0.0)),
            dim,
            eps,
        }
    }

    /// `(*, d)` -> same.
    fn forward(&self, x: &Tensor) -> Tensor {
        x.layer_norm(
            [self.dim],
            Some(&self.weight),
            Some(&self.bias),
            self.eps,
            true,
        )
    }
}

/// Patch, class-token and position embeddings (HF `Dinov2Embeddings`).
#[derive(Debug)]
struct Embeddings {
    cls_token: Tensor,
    /// Only loaded (masked image modelling is a training feature).
    _mask_token: Option<Tensor>,
    position_embeddings: Tensor,
    proj_weight: Tensor,
    proj_bias: Tensor,
    patch: i64,
}

impl Embeddings {
    fn new(p: &Path, c: &Dinov2Config) -> Self {
        let d = c.hidden_size;
        let num_positions = c.grid_side() * c.grid_side() + 1;
        let pe = p / "patch_embeddings" / "projection";
        let fan_in = c.num_channels * c.patch_size * c.patch_size;
        let dims = [d, c.num_channels, c.patch_size, c.patch_size];
        Self {
            cls_token: p.var("cls_token", &[1, 1, d], Init::Const(0.0)),
            _mask_token: c
                .use_mask_token
                .then(|| p.var("mask_token", &[1, d], Init::Const(0.0))),
            position_embeddings: p.var(
                "position_embeddings",
                &[1, num_positions, d],
                Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            ),
            proj_weight: fan_in_uniform(&pe, "weight", &dims, fan_in),
            proj_bias: fan_in_uniform(&pe, "bias", &[d], fan_in),
            patch: c.patch_size,
        }
    }

    /// HF `interpolate_pos_encoding`: the `(1, 1 + G*G, d)` table -> `(1, 1 + h*w, d)` for an
    /// `h x w` patch grid, the patch part resized bicubically (align_corners false, no
    /// antialiasing) to exactly `(h, w)`. As in HF, the table is used as is when the token count
    /// matches and the input is square in pixels.
    fn position_encoding(&self, h: i64, w: i64, height_px: i64, width_px: i64) -> Tensor {
        let num_positions = self.position_embeddings.size()[1] - 1;
        let d = self.position_embeddings.size()[2];
        if h * w == num_positions && height_px == width_px {
            return self.position_embeddings.shallow_clone();
        }
        let class_pos = self.position_embeddings.narrow(1, 0, 1);
        // torch_int(num_positions ** 0.5): truncation of the float root.
        let side = (num_positions as f64).sqrt() as i64;
        let patch_pos = self
            .position_embeddings
            .narrow(1, 1, num_positions)
            .reshape([1, side, side, d])
            .permute([0, 3, 1, 2])
            .upsample_bicubic2d([h, w], false, None, None)
            .permute([0, 2, 3, 1])
            .reshape([1, h * w, d]);
        Tensor::cat(&[class_pos, patch_pos], 1)
    }

    /// `(B, C, H, W)` -> `(B, 1 + h*w, d)`, `h = H / patch`, `w = W / patch`.
    fn forward(&self, pixel_values: &Tensor) -> Tensor {
        let size = pixel_values.size();
        let (b, height, width) = (size[0], size[2], size[3]);
        let (h, w) = (height / self.patch, width / self.patch);
        let patches = pixel_values
            .conv2d(
                &self.proj_weight,
                Some(&self.proj_bias),
                [self.patch, self.patch],
                [0, 0],
                [1, 1],
                1,
            )
            .flatten(2, 3)
            .transpose(1, 2);
        let cls = self.cls_token.expand([b, 1, -1], false);
        Tensor::cat(&[cls, patches], 1) + self.position_encoding(h, w, height, width)
    }
}

/// Multi-head self-attention (HF `Dinov2Attention`).
#[derive(Debug)]
struct Attention {
    query: Linear,
    key: Linear,
    value: Linear,
    dense: Linear,
    heads: i64,
}

impl Attention {
    fn new(p: &Path, c: &Dinov2Config) -> Self {
        let d = c.hidden_size;
        let a = p / "attention";
        Self {
            query: Linear::new(&(&a / "query"), d, d, c.qkv_bias),
            key: Linear::new(&(&a / "key"), d, d, c.qkv_bias),
            value: Linear::new(&(&a / "value"), d, d, c.qkv_bias),
            dense: Linear::new(&(p / "output" / "dense"), d, d, true),
            heads: c.num_attention_heads,
        }
    }

    /// `(B, T, d)` -> `(B, T, d)`.
    fn forward(&self, x: &Tensor) -> Tensor {
        let size = x.size();
        let (b, t, d) = (size[0], size[1], size[2]);
        let head_dim = d / self.heads;
        let split = |y: Tensor| y.view([b, t, self.heads, head_dim]).transpose(1, 2);
        let q = split(self.query.forward(x));
        let k = split(self.key.forward(x));
        let v = split(self.value.forward(x));
        let scale = (head_dim as f64).powf(-0.5);
        let out = Tensor::scaled_dot_product_attention(
            &q,
            &k,
            &v,
            None::<Tensor>,
            0.0,
            false,
            scale,
            false,
        );
        self.dense.forward(&out.transpose(1, 2).reshape([b, t, d]))
    }
}

/// The block's feed-forward part.
#[derive(Debug)]
enum Mlp {
    /// `fc2(act(fc1(x)))`.
    Plain {
        fc1: Linear,
        fc2: Linear,
        act: HiddenAct,
    },
    /// `weights_out(silu(x1) * x2)` with `(x1, x2) = weights_in(x).chunk(2)` (the published
    /// fused layout; transformers 5 splits `weights_in` into `gate_proj` = x1 and `up_proj` = x2).
    SwiGlu {
        weights_in: Linear,
        weights_out: Linear,
    },
}

impl Mlp {
    fn new(p: &Path, c: &Dinov2Config) -> Self {
        let (d, h) = (c.hidden_size, c.mlp_hidden_size());
        if c.use_swiglu_ffn {
            Self::SwiGlu {
                weights_in: Linear::new(&(p / "weights_in"), d, 2 * h, true),
                weights_out: Linear::new(&(p / "weights_out"), h, d, true),
            }
        } else {
            Self::Plain {
                fc1: Linear::new(&(p / "fc1"), d, h, true),
                fc2: Linear::new(&(p / "fc2"), h, d, true),
                act: c.hidden_act,
            }
        }
    }

    /// `(*, d)` -> `(*, d)`.
    fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            Self::Plain { fc1, fc2, act } => fc2.forward(&act.apply(&fc1.forward(x))),
            Self::SwiGlu {
                weights_in,
                weights_out,
            } => {
                let x12 = weights_in.forward(x).chunk(2, -1);
                weights_out.forward(&(x12[0].silu() * &x12[1]))
            }
        }
    }
}

/// Pre-norm transformer block with LayerScale (HF `Dinov2Layer`):
/// `x += ls1 * attn(norm1(x))`, `x += ls2 * mlp(norm2(x))`.
#[derive(Debug)]
struct Block {
    norm1: LayerNorm,
    attention: Attention,
    layer_scale1: Tensor,
    norm2: LayerNorm,
    mlp: Mlp,
    layer_scale2: Tensor,
}

impl Block {
    fn new(p: &Path, c: &Dinov2Config) -> Self {
        let d = c.hidden_size;
        let ls = Init::Const(c.layerscale_value);
        Self {
            norm1: LayerNorm::new(&(p / "norm1"), d, c.layer_norm_eps),
            attention: Attention::new(&(p / "attention"), c),
            layer_scale1: (p / "layer_scale1").var("lambda1", &[d], ls),
            norm2: LayerNorm::new(&(p / "norm2"), d, c.layer_norm_eps),
            mlp: Mlp::new(&(p / "mlp"), c),
            layer_scale2: (p / "layer_scale2").var("lambda1", &[d], ls),
        }
    }

    /// `(B, T, d)` -> `(B, T, d)`.
    fn forward(&self, x: &Tensor) -> Tensor {
        let x = x + self.attention.forward(&self.norm1.forward(x)) * &self.layer_scale1;
        let y = self.mlp.forward(&self.norm2.forward(&x)) * &self.layer_scale2;
        x + y
    }
}

/// The DINOv2 modules on a [`Path`] (no weights of its own): what [`Dinov2`] and Depth
/// Anything's backbone share.
#[derive(Debug)]
pub struct Dinov2Net {
    config: Dinov2Config,
    embeddings: Embeddings,
    layers: Vec<Block>,
    layernorm: LayerNorm,
}

impl Dinov2Net {
    /// Variables under `p` named as in the module docs.
    pub fn new(p: &Path, config: &Dinov2Config) -> Result<Self> {
        config.validate()?;
        let enc = p / "encoder" / "layer";
        Ok(Self {
            config: config.clone(),
            embeddings: Embeddings::new(&(p / "embeddings"), config),
            layers: (0..config.num_hidden_layers)
                .map(|i| Block::new(&(&enc / i), config))
                .collect(),
            layernorm: LayerNorm::new(
                &(p / "layernorm"),
                config.hidden_size,
                config.layer_norm_eps,
            ),
        })
    }

    /// The config.
    pub fn config(&self) -> &Dinov2Config {
        &self.config
    }

    /// Patch grid `(h, w)` of `pixel_values (B, C, H, W)`; errors unless H and W are multiples of
    /// the patch size (HF would silently drop the remainder rows and columns).
    pub fn patch_grid(&self, pixel_values: &Tensor) -> Result<(i64, i64)> {
        let size = pixel_values.size();
        let c = &self.config;
        let &[_, channels, height, width] = size.as_slice() else {
            return Err(input_err(format!(
                "pixel_values must be (B, {}, H, W), got shape {size:?}",
                c.num_channels
            )));
        };
        if channels != c.num_channels {
            return Err(input_err(format!(
                "pixel_values has {channels} channels, the model takes {}",
                c.num_channels
            )));
        }
        if !matches!(pixel_values.kind(), Kind::Float) {
            return Err(input_err(format!(
                "pixel_values must be f32 (ImageNet-normalised), got {:?}",
                pixel_values.kind()
            )));
        }
        let p = c.patch_size;
        if height % p != 0 || width % p != 0 || height == 0 || width == 0 {
            return Err(input_err(format!(
                "pixel_values is {height} x {width} pixels: both sides must be positive multiples \
                 of the patch size {p}; resize the image first (dinov2::resize_to_patch_multiple \
                 gives {} x {}) or crop it",
                nearest_patch_multiple(height, p),
                nearest_patch_multiple(width, p)
            )));
        }
        Ok((height / p, width / p))
    }

    /// The token sequences after the embeddings (index 0) and after block `i` (index `i`, HF
    /// backbone stage `i`) for each index in `indices`, in that order, `(B, 1 + h*w, d)` each;
    /// passed through the final layernorm when `apply_layernorm` (as `Dinov2Backbone` does with
    /// `config.apply_layernorm`). Blocks after the largest index are not run.
    pub fn hidden_states(
        &self,
        pixel_values: &Tensor,
        indices: &[usize],
        apply_layernorm: bool,
    ) -> Result<Vec<Tensor>> {
        self.patch_grid(pixel_values)?;
        let n = self.layers.len();
        if let Some(&bad) = indices.iter().find(|&&i| i > n) {
            return Err(input_err(format!(
                "hidden state {bad} asked, the model has {n} blocks (indices 0..={n})"
            )));
        }
        let last = indices.iter().copied().max().unwrap_or(0);
        let mut states = Vec::with_capacity(last + 1);
        let mut x = self.embeddings.forward(pixel_values);
        states.push(x.shallow_clone());
        for block in &self.layers[..last] {
            x = block.forward(&x);
            states.push(x.shallow_clone());
        }
        Ok(indices
            .iter()
            .map(|&i| {
                if apply_layernorm {
                    self.layernorm.forward(&states[i])
                } else {
                    states[i].shallow_clone()
                }
            })
            .collect())
    }

    /// HF `Dinov2Model` `last_hidden_state`: `(B, 3, H, W)` f32, ImageNet-normalised, H and W
    /// multiples of 14 -> `(B, 1 + N, d)` (class token first, then the `N = H/14 * W/14` patch
    /// tokens row by row), after the final layernorm.
    pub fn forward(&self, pixel_values: &Tensor) -> Result<Tensor> {
        let n = self.layers.len();
        Ok(self.hidden_states(pixel_values, &[n], true)?.remove(0))
    }

    /// The normalised patch tokens of [`Self::forward`] without the class token as a map
    /// `(B, d, H/14, W/14)`.
    pub fn patch_feature_map(&self, pixel_values: &Tensor) -> Result<Tensor> {
        let (h, w) = self.patch_grid(pixel_values)?;
        let tokens = self.forward(pixel_values)?;
        Ok(tokens_to_map(&tokens, h, w))
    }
}

/// `(B, 1 + h*w, d)` tokens -> `(B, d, h, w)` map of the patch tokens (the class token dropped).
pub fn tokens_to_map(tokens: &Tensor, h: i64, w: i64) -> Tensor {
    let size = tokens.size();
    let (b, d) = (size[0], size[2]);
    tokens
        .narrow(1, 1, h * w)
        .reshape([b, h, w, d])
        .permute([0, 3, 1, 2])
        .contiguous()
}

/// A DINOv2 ViT with its own weights (HF `Dinov2Model`).
#[derive(Debug)]
pub struct Dinov2 {
    vs: VarStore,
    net: Dinov2Net,
}

impl Dinov2 {
    /// Randomly initialised (the weights are meant to be loaded).
    pub fn new(config: &Dinov2Config, device: Device) -> Result<Self> {
        let vs = VarStore::new(device);
        let net = Dinov2Net::new(&vs.root(), config)?;
        Ok(Self { vs, net })
    }

    /// Loads a HF `model.safetensors` of a `Dinov2Model` (published or transformers 5 layout, an
    /// optional `dinov2.` prefix; see the module docs). Every weight of `config` must be in the
    /// file with its shape, and the file must hold no other weight; errors name the file and the
    /// first offending key.
    pub fn load(path: &FsPath, config: &Dinov2Config, device: Device) -> Result<Self> {
        let mut model = Self::new(config, device)?;
        let tensors = read_hf_weights(path)?;
        load_strict(&mut model.vs, &tensors, path)?;
        Ok(model)
    }

    /// The config.
    pub fn config(&self) -> &Dinov2Config {
        self.net.config()
    }

    /// The weights (frozen after [`Self::load`]; `var_store_mut().unfreeze()` to fine-tune).
    pub fn var_store(&self) -> &VarStore {
        &self.vs
    }

    /// The weights, mutably.
    pub fn var_store_mut(&mut self) -> &mut VarStore {
        &mut self.vs
    }

    /// The modules.
    pub fn net(&self) -> &Dinov2Net {
        &self.net
    }

    /// See [`Dinov2Net::forward`].
    pub fn forward(&self, pixel_values: &Tensor) -> Result<Tensor> {
        self.net.forward(pixel_values)
    }

    /// See [`Dinov2Net::hidden_states`].
    pub fn hidden_states(
        &self,
        pixel_values: &Tensor,
        indices: &[usize],
        apply_layernorm: bool,
    ) -> Result<Vec<Tensor>> {
        self.net
            .hidden_states(pixel_values, indices, apply_layernorm)
    }

    /// See [`Dinov2Net::patch_feature_map`].
    pub fn patch_feature_map(&self, pixel_values: &Tensor) -> Result<Tensor> {
        self.net.patch_feature_map(pixel_values)
    }
}

/// The weights of a HF DINOv2 `model.safetensors` under their published names (see the module
/// docs): a `dinov2.` prefix stripped (other keys of such a file dropped), transformers 5 names
/// renamed.
pub fn read_hf_weights(path: &FsPath) -> Result<BTreeMap<String, Tensor>> {
    let mut tensors = read_tensor_file(path)?.tensors;
    if tensors.keys().any(|k| k.starts_with("dinov2.")) {
        tensors = tensors
            .into_iter()
            .filter_map(|(k, t)| k.strip_prefix("dinov2.").map(|s| (s.to_string(), t)))
            .collect();
    }
    to_published_layout(tensors, path)
}

/// The published (transformers 4) name of a transformers 5 DINOv2 key, the reverse of the
/// "Dinov2Model" renames in transformers' `conversion_mapping.py`; other keys are returned
/// unchanged. (`mlp.gate_proj` / `mlp.up_proj` are merged by [`to_published_layout`].)
pub fn published_name_of(key: &str) -> String {
    const RENAMES: [(&str, &str); 5] = [
        (".attention.q_proj.", ".attention.attention.query."),
        (".attention.k_proj.", ".attention.attention.key."),
        (".attention.v_proj.", ".attention.attention.value."),
        (".attention.o_proj.", ".attention.output.dense."),
        (".mlp.down_proj.", ".mlp.weights_out."),
    ];
    let mut name = key.to_string();
    for (new, old) in RENAMES {
        name = name.replace(new, old);
    }
    name
}

/// Renames transformers 5 keys to the published layout and merges each SwiGLU
/// `mlp.gate_proj.*` with its `mlp.up_proj.*` into `mlp.weights_in.*` = `cat([gate, up], 0)`.
pub(crate) fn to_published_layout(
    tensors: BTreeMap<String, Tensor>,
    path: &FsPath,
) -> Result<BTreeMap<String, Tensor>> {
    let mut out = BTreeMap::new();
    for (key, t) in &tensors {
        if key.contains(".mlp.up_proj.") {
            let gate = key.replace(".mlp.up_proj.", ".mlp.gate_proj.");
            if !tensors.contains_key(&gate) {
                return Err(ModelError::Checkpoint {
                    path: path.to_path_buf(),
                    reason: format!("tensor {key} has no {gate} to merge with"),
                });
            }
            continue;
        }
        if key.contains(".mlp.gate_proj.") {
            let up_key = key.replace(".mlp.gate_proj.", ".mlp.up_proj.");
            let Some(up) = tensors.get(&up_key) else {
                return Err(ModelError::Checkpoint {
                    path: path.to_path_buf(),
                    reason: format!("tensor {key} has no {up_key} to merge with"),
                });
            };
            let merged = Tensor::f_cat(&[t, up], 0).map_err(|e| ModelError::Checkpoint {
                path: path.to_path_buf(),
                reason: format!("tensors {key} and {up_key} do not stack: {e}"),
            })?;
            out.insert(key.replace(".mlp.gate_proj.", ".mlp.weights_in."), merged);
            continue;
        }
        out.insert(published_name_of(key), t.shallow_clone());
    }
    Ok(out)
}

/// Copies `tensors` into `vs` after checking that names and shapes match exactly, both ways
/// (the rule of [`crate::checkpoint::load_weights`], for any var store), then freezes `vs`
/// (inference: no autograd graph is kept).
pub(crate) fn load_strict(
    vs: &mut VarStore,
    tensors: &BTreeMap<String, Tensor>,
    path: &FsPath,
) -> Result<()> {
    let err = |reason: String| ModelError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    let mut vars: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, var) in &vars {
        let Some(src) = tensors.get(name) else {
            return Err(err(format!(
                "tensor {name} (shape {:?}) is missing: a file of another model, or a config with \
                 more blocks or other options than the file's config.json?",
                var.size()
            )));
        };
        if src.size() != var.size() {
            return Err(err(format!(
                "tensor {name}: the config needs shape {:?}, the file has {:?} (does the config \
                 match the file's config.json?)",
                var.size(),
                src.size()
            )));
        }
    }
    let names: std::collections::BTreeSet<&str> = vars.iter().map(|(n, _)| n.as_str()).collect();
    if let Some(extra) = tensors.keys().find(|k| !names.contains(k.as_str())) {
        return Err(err(format!(
            "tensor {extra} is not a weight of this model (another architecture, or a config \
             with fewer blocks or other options than the file's config.json?)"
        )));
    }
    let device = vs.device();
    tch::no_grad(|| -> Result<()> {
        for (name, mut var) in vars {
            let src = tensors[&name].to_device(device).to_kind(var.kind());
            var.f_copy_(&src)?;
        }
        Ok(())
    })?;
    vs.freeze();
    Ok(())
}
