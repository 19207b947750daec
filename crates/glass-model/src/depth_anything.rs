//! Depth Anything v2, the forward of Hugging Face transformers' `DepthAnythingForDepthEstimation`
//! (transformers 5.27.1, checked by `tests/transformers_parity.rs`): a DINOv2 backbone
//! ([`crate::dinov2`]), the DPT-style neck (reassemble, 3x3 convs, feature fusion) and the depth
//! head.
//!
//! # Weight names
//!
//! As the published `depth-anything/Depth-Anything-V2-*-hf` `model.safetensors`:
//! `backbone.*` (the [`crate::dinov2`] names), `neck.reassemble_stage.layers.{i}.projection.*`,
//! `neck.reassemble_stage.layers.{i}.resize.*` (transposed conv for factors > 1, conv for
//! factors < 1, none for 1), `neck.convs.{i}.weight`, `neck.fusion_stage.layers.{i}.projection.*`,
//! `neck.fusion_stage.layers.{i}.residual_layer{1,2}.convolution{1,2}.*`, `head.conv{1,2,3}.*`.
//! [`DepthAnything::load`] also accepts the transformers 5 names of the backbone (see
//! [`crate::dinov2::published_name_of`]).
//!
//! # Preprocessing
//!
//! [`preprocess`] reproduces transformers' `DPTImageProcessor` (torchvision backend) with the
//! settings of the Depth-Anything-V2 hub `preprocessor_config.json`; see its docs.

use std::path::Path as FsPath;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use tch::nn::{Path, VarStore};
use tch::{Device, Kind, Tensor};

use crate::checkpoint::read_tensor_file;
use crate::dinov2::{
    json_f64, json_int, read_json, to_published_layout, Dinov2Config, Dinov2Net, IMAGENET_MEAN,
    IMAGENET_STD,
};
use crate::error::{config_err, input_err, ModelError, Result};
use crate::layers::init::fan_in_uniform;

/// What the head predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthEstimationType {
    /// Relative inverse depth (disparity-like, arbitrary scale): ReLU output (times `max_depth`,
    /// 1 in the published configs).
    Relative,
    /// Metric depth in metres: `sigmoid * max_depth`.
    Metric,
}

/// Hyper-parameters of Depth Anything (HF `DepthAnythingConfig`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthAnythingConfig {
    /// The DINOv2 backbone.
    pub backbone: Dinov2Config,
    /// Backbone stages fed to the neck (HF `backbone_config.out_indices`: stage `i` = the tokens
    /// after block `i`, 0 = the embeddings), one per neck level.
    pub out_indices: Vec<usize>,
    /// Patch side, pixels (the backbone's).
    pub patch_size: i64,
    /// Channels entering the reassemble layers (the backbone's width).
    pub reassemble_hidden_size: i64,
    /// Resampling of each level: > 1 transposed conv (integer factor), 1 identity, < 1 strided
    /// 3x3 conv (stride `1 / factor`).
    pub reassemble_factors: Vec<f64>,
    /// Channels of each level after the reassemble projection.
    pub neck_hidden_sizes: Vec<i64>,
    /// Channels of the fusion stage.
    pub fusion_hidden_size: i64,
    /// Which fused level the head reads (negative counts from the end; -1 = the finest).
    pub head_in_index: i64,
    /// Channels of the head's second conv.
    pub head_hidden_size: i64,
    /// Relative or metric output.
    pub depth_estimation_type: DepthEstimationType,
    /// Output scale (metres for metric models; 1 for the relative ones).
    pub max_depth: f64,
}

impl DepthAnythingConfig {
    fn published(
        backbone: Dinov2Config,
        out_indices: [usize; 4],
        neck_hidden_sizes: [i64; 4],
        fusion_hidden_size: i64,
    ) -> Self {
        Self {
            reassemble_hidden_size: backbone.hidden_size,
            patch_size: backbone.patch_size,
            backbone,
            out_indices: out_indices.to_vec(),
            reassemble_factors: vec![4.0, 2.0, 1.0, 0.5],
            neck_hidden_sizes: neck_hidden_sizes.to_vec(),
            fusion_hidden_size,
            head_in_index: -1,
            head_hidden_size: 32,
            depth_estimation_type: DepthEstimationType::Relative,
            max_depth: 1.0,
        }
    }

    /// `Depth-Anything-V2-Small-hf`: ViT-S/14, stages 3, 6, 9, 12, neck 48-96-192-384, fusion 64.
    pub fn small() -> Self {
        Self::published(
            Dinov2Config::vit_small_14(),
            [3, 6, 9, 12],
            [48, 96, 192, 384],
            64,
        )
    }

    /// `Depth-Anything-V2-Base-hf`: ViT-B/14, stages 3, 6, 9, 12, neck 96-192-384-768, fusion
    /// 128.
    pub fn base() -> Self {
        Self::published(
            Dinov2Config::vit_base_14(),
            [3, 6, 9, 12],
            [96, 192, 384, 768],
            128,
        )
    }

    /// `Depth-Anything-V2-Large-hf`: ViT-L/14, stages 5, 12, 18, 24, neck 256-512-1024-1024,
    /// fusion 256.
    pub fn large() -> Self {
        Self::published(
            Dinov2Config::vit_large_14(),
            [5, 12, 18, 24],
            [256, 512, 1024, 1024],
            256,
        )
    }

    /// The metric variant (`Depth-Anything-V2-Metric-{Indoor,Outdoor}-*-hf`: `max_depth_m` 20
    /// indoors, 80 outdoors).
    pub fn metric(self, max_depth_m: f64) -> Self {
        Self {
            depth_estimation_type: DepthEstimationType::Metric,
            max_depth: max_depth_m,
            ..self
        }
    }

    /// Checks ranges and consistency.
    pub fn validate(&self) -> Result<()> {
        self.backbone.validate()?;
        let levels = self.neck_hidden_sizes.len();
        if levels == 0 {
            return Err(config_err(
                "depth_anything.neck_hidden_sizes",
                "[]",
                "no level",
            ));
        }
        if self.out_indices.len() != levels || self.reassemble_factors.len() != levels {
            return Err(config_err(
                "depth_anything.out_indices",
                format!("{:?}", self.out_indices),
                format!(
                    "out_indices ({}), reassemble_factors ({}) and neck_hidden_sizes ({levels}) \
                     must have one entry per level",
                    self.out_indices.len(),
                    self.reassemble_factors.len()
                ),
            ));
        }
        let layers = self.backbone.num_hidden_layers as usize;
        if let Some(&i) = self.out_indices.iter().find(|&&i| i > layers) {
            return Err(config_err(
                "depth_anything.out_indices",
                i,
                format!("the backbone has {layers} blocks"),
            ));
        }
        if self.reassemble_hidden_size != self.backbone.hidden_size {
            return Err(config_err(
                "depth_anything.reassemble_hidden_size",
                self.reassemble_hidden_size,
                format!(
                    "must equal the backbone width {}",
                    self.backbone.hidden_size
                ),
            ));
        }
        if self.patch_size != self.backbone.patch_size {
            return Err(config_err(
                "depth_anything.patch_size",
                self.patch_size,
                format!("must equal the backbone's {}", self.backbone.patch_size),
            ));
        }
        for &f in &self.reassemble_factors {
            let ok = if f >= 1.0 {
                f.fract() == 0.0
            } else {
                f > 0.0 && (1.0 / f).fract() == 0.0
            };
            if !ok {
                return Err(config_err(
                    "depth_anything.reassemble_factors",
                    f,
                    "must be an integer >= 1 or 1 / an integer",
                ));
            }
        }
        let positive = [
            ("depth_anything.fusion_hidden_size", self.fusion_hidden_size),
            ("depth_anything.head_hidden_size", self.head_hidden_size),
        ];
        for (field, value) in positive.into_iter().chain(
            self.neck_hidden_sizes
                .iter()
                .map(|&c| ("depth_anything.neck_hidden_sizes", c)),
        ) {
            if value < 1 {
                return Err(config_err(field, value, "must be >= 1"));
            }
        }
        if self.fusion_hidden_size < 2 {
            return Err(config_err(
                "depth_anything.fusion_hidden_size",
                self.fusion_hidden_size,
                "the head halves it: must be >= 2",
            ));
        }
        let l = levels as i64;
        if self.head_in_index >= l || self.head_in_index < -l {
            return Err(config_err(
                "depth_anything.head_in_index",
                self.head_in_index,
                format!("must index one of the {levels} fused levels"),
            ));
        }
        Ok(())
    }

    /// Reads a HF `config.json` of `DepthAnythingForDepthEstimation`; absent fields take HF's
    /// defaults (as HF does: the backbone defaults to ViT-S/14 at 518 with stages 9-12 when
    /// `backbone_config` is absent, and to its last stage when it has no `out_indices` /
    /// `out_features`).
    pub fn from_hf_json(path: &FsPath) -> Result<Self> {
        let value = read_json(path)?;
        Self::from_hf_value(&value).map_err(|reason| ModelError::ConfigFile {
            source_name: path.display().to_string(),
            reason,
        })
    }

    /// [`Self::from_hf_json`] on parsed JSON.
    pub fn from_hf_value(v: &Value) -> std::result::Result<Self, String> {
        if let Some(t) = v.get("model_type").and_then(Value::as_str) {
            if t != "depth_anything" {
                return Err(format!("model_type is {t:?}, not \"depth_anything\""));
            }
        }
        let (backbone, out_indices) = match v.get("backbone_config") {
            None | Some(Value::Null) => {
                let b = Dinov2Config {
                    hidden_size: 384,
                    num_attention_heads: 6,
                    image_size: 518,
                    ..Dinov2Config::default()
                };
                (b, vec![9, 10, 11, 12])
            }
            Some(b) => {
                let config =
                    Dinov2Config::from_hf_value(b).map_err(|e| format!("backbone_config: {e}"))?;
                let out = backbone_out_indices(b, config.num_hidden_layers as usize)?;
                (config, out)
            }
        };
        let type_name = v
            .get("depth_estimation_type")
            .and_then(Value::as_str)
            .unwrap_or("relative");
        let depth_estimation_type = match type_name {
            "relative" => DepthEstimationType::Relative,
            "metric" => DepthEstimationType::Metric,
            other => return Err(format!("depth_estimation_type {other:?} is unknown")),
        };
        let factors = match v.get("reassemble_factors") {
            None | Some(Value::Null) => vec![4.0, 2.0, 1.0, 0.5],
            Some(Value::Array(a)) => a
                .iter()
                .map(|x| {
                    x.as_f64()
                        .ok_or(format!("reassemble_factors: {x} is not a number"))
                })
                .collect::<std::result::Result<_, _>>()?,
            Some(x) => return Err(format!("reassemble_factors = {x} is not a list")),
        };
        let neck = match v.get("neck_hidden_sizes") {
            None | Some(Value::Null) => vec![48, 96, 192, 384],
            Some(Value::Array(a)) => a
                .iter()
                .map(|x| {
                    x.as_i64()
                        .ok_or(format!("neck_hidden_sizes: {x} is not an integer"))
                })
                .collect::<std::result::Result<_, _>>()?,
            Some(x) => return Err(format!("neck_hidden_sizes = {x} is not a list")),
        };
        let config = Self {
            patch_size: json_int(v, "patch_size", 14)?,
            reassemble_hidden_size: json_int(v, "reassemble_hidden_size", 384)?,
            reassemble_factors: factors,
            neck_hidden_sizes: neck,
            fusion_hidden_size: json_int(v, "fusion_hidden_size", 64)?,
            head_in_index: json_int(v, "head_in_index", -1)?,
            head_hidden_size: json_int(v, "head_hidden_size", 32)?,
            depth_estimation_type,
            max_depth: json_f64(v, "max_depth", 1.0)?,
            backbone,
            out_indices,
        };
        config.validate().map_err(|e| e.to_string())?;
        Ok(config)
    }
}

/// HF `out_indices`, else `out_features` (`"stage{i}"`), else the last stage.
fn backbone_out_indices(b: &Value, layers: usize) -> std::result::Result<Vec<usize>, String> {
    if let Some(Value::Array(a)) = b.get("out_indices") {
        return a
            .iter()
            .map(|x| {
                let i = x
                    .as_i64()
                    .ok_or(format!("out_indices: {x} is not an integer"))?;
                // Negative indices count from the end of the stage list (stem + layers).
                let i = if i < 0 { i + layers as i64 + 1 } else { i };
                usize::try_from(i).map_err(|_| format!("out_indices: {x} is out of range"))
            })
            .collect();
    }
    if let Some(Value::Array(a)) = b.get("out_features") {
        return a
            .iter()
            .map(|x| {
                let name = x.as_str().unwrap_or_default();
                match name {
                    "stem" => Ok(0),
                    _ => name
                        .strip_prefix("stage")
                        .and_then(|s| s.parse().ok())
                        .ok_or(format!("out_features: {x} is not \"stage<i>\"")),
                }
            })
            .collect();
    }
    Ok(vec![layers])
}

/// A 2D convolution or transposed convolution with an optional bias, square kernel.
#[derive(Debug)]
struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    stride: i64,
    padding: i64,
    transposed: bool,
}

impl Conv {
    /// `nn.Conv2d(in, out, k, stride, padding, bias)`: `weight (out, in, k, k)`.
    fn new(
        p: &Path,
        in_dim: i64,
        out_dim: i64,
        k: i64,
        stride: i64,
        padding: i64,
        bias: bool,
    ) -> Self {
        let fan_in = in_dim * k * k;
        Self {
            weight: fan_in_uniform(p, "weight", &[out_dim, in_dim, k, k], fan_in),
            bias: bias.then(|| fan_in_uniform(p, "bias", &[out_dim], fan_in)),
            stride,
            padding,
            transposed: false,
        }
    }

    /// `nn.ConvTranspose2d(in, out, k, stride = k)`: `weight (in, out, k, k)`.
    fn transposed(p: &Path, in_dim: i64, out_dim: i64, k: i64) -> Self {
        let fan_in = out_dim * k * k;
        Self {
            weight: fan_in_uniform(p, "weight", &[in_dim, out_dim, k, k], fan_in),
            bias: Some(fan_in_uniform(p, "bias", &[out_dim], fan_in)),
            stride: k,
            padding: 0,
            transposed: true,
        }
    }

    /// `(B, in, H, W)` -> `(B, out, H', W')`.
    fn forward(&self, x: &Tensor) -> Tensor {
        let (s, pad) = ([self.stride, self.stride], [self.padding, self.padding]);
        if self.transposed {
            x.conv_transpose2d(&self.weight, self.bias.as_ref(), s, pad, [0, 0], 1, [1, 1])
        } else {
            x.conv2d(&self.weight, self.bias.as_ref(), s, pad, [1, 1], 1)
        }
    }
}

/// HF `DepthAnythingReassembleLayer`: 1x1 projection, then the resampling of the factor.
#[derive(Debug)]
struct Reassemble {
    projection: Conv,
    resize: Option<Conv>,
}

impl Reassemble {
    fn new(p: &Path, in_dim: i64, channels: i64, factor: f64) -> Self {
        let resize = if factor > 1.0 {
            Some(Conv::transposed(
                &(p / "resize"),
                channels,
                channels,
                factor as i64,
            ))
        } else if factor < 1.0 {
            let stride = (1.0 / factor) as i64;
            Some(Conv::new(
                &(p / "resize"),
                channels,
                channels,
                3,
                stride,
                1,
                true,
            ))
        } else {
            None
        };
        Self {
            projection: Conv::new(&(p / "projection"), in_dim, channels, 1, 1, 0, true),
            resize,
        }
    }

    /// `(B, d, h, w)` -> `(B, channels, h * factor, w * factor)` (for factor 1/2: `ceil(h / 2)`).
    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.projection.forward(x);
        match &self.resize {
            Some(r) => r.forward(&y),
            None => y,
        }
    }
}

/// HF `DepthAnythingPreActResidualLayer`: `x + conv2(relu(conv1(relu(x))))`, 3x3 convs.
#[derive(Debug)]
struct PreActResidual {
    convolution1: Conv,
    convolution2: Conv,
}

impl PreActResidual {
    fn new(p: &Path, c: i64) -> Self {
        Self {
            convolution1: Conv::new(&(p / "convolution1"), c, c, 3, 1, 1, true),
            convolution2: Conv::new(&(p / "convolution2"), c, c, 3, 1, 1, true),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.convolution1.forward(&x.relu());
        x + self.convolution2.forward(&y.relu())
    }
}

/// HF `DepthAnythingFeatureFusionLayer`.
#[derive(Debug)]
struct FusionLayer {
    projection: Conv,
    residual_layer1: PreActResidual,
    residual_layer2: PreActResidual,
}

impl FusionLayer {
    fn new(p: &Path, c: i64) -> Self {
        Self {
            projection: Conv::new(&(p / "projection"), c, c, 1, 1, 0, true),
            residual_layer1: PreActResidual::new(&(p / "residual_layer1"), c),
            residual_layer2: PreActResidual::new(&(p / "residual_layer2"), c),
        }
    }

    /// `x (B, c, h, w)` (+ `residual_layer1(level)`, the level resized bilinearly to `(h, w)`
    /// when it differs) -> `residual_layer2` -> bilinear (align_corners true) to `size`, or to
    /// `(2h, 2w)` without one -> 1x1 projection.
    fn forward(&self, x: &Tensor, level: Option<&Tensor>, size: Option<[i64; 2]>) -> Tensor {
        let mut x = x.shallow_clone();
        if let Some(level) = level {
            let hw = &x.size()[2..];
            let level = if level.size() != x.size() {
                level.upsample_bilinear2d(hw, false, None, None)
            } else {
                level.shallow_clone()
            };
            x += self.residual_layer1.forward(&level);
        }
        let x = self.residual_layer2.forward(&x);
        let hw = &x.size()[2..];
        let size = size.unwrap_or([2 * hw[0], 2 * hw[1]]);
        self.projection
            .forward(&x.upsample_bilinear2d(size, true, None, None))
    }
}

/// HF `DepthAnythingDepthEstimationHead`.
#[derive(Debug)]
struct Head {
    conv1: Conv,
    conv2: Conv,
    conv3: Conv,
    kind: DepthEstimationType,
    max_depth: f64,
}

impl Head {
    fn new(p: &Path, c: &DepthAnythingConfig) -> Self {
        let f = c.fusion_hidden_size;
        Self {
            conv1: Conv::new(&(p / "conv1"), f, f / 2, 3, 1, 1, true),
            conv2: Conv::new(&(p / "conv2"), f / 2, c.head_hidden_size, 3, 1, 1, true),
            conv3: Conv::new(&(p / "conv3"), c.head_hidden_size, 1, 1, 1, 0, true),
            kind: c.depth_estimation_type,
            max_depth: c.max_depth,
        }
    }

    /// `(B, f, *)` -> `(B, H, W)`, `(H, W)` = `size_px`.
    fn forward(&self, x: &Tensor, size_px: [i64; 2]) -> Tensor {
        let y = self
            .conv1
            .forward(x)
            .upsample_bilinear2d(size_px, true, None, None);
        let y = self.conv3.forward(&self.conv2.forward(&y).relu());
        let y = match self.kind {
            DepthEstimationType::Relative => y.relu(),
            DepthEstimationType::Metric => y.sigmoid(),
        };
        (y * self.max_depth).squeeze_dim(1)
    }
}

/// Depth Anything (HF `DepthAnythingForDepthEstimation`) with its weights.
#[derive(Debug)]
pub struct DepthAnything {
    config: DepthAnythingConfig,
    vs: VarStore,
    backbone: Dinov2Net,
    reassemble: Vec<Reassemble>,
    convs: Vec<Conv>,
    fusion: Vec<FusionLayer>,
    head: Head,
}

impl DepthAnything {
    /// Randomly initialised (the weights are meant to be loaded).
    pub fn new(config: &DepthAnythingConfig, device: Device) -> Result<Self> {
        config.validate()?;
        let vs = VarStore::new(device);
        let root = vs.root();
        let backbone = Dinov2Net::new(&(&root / "backbone"), &config.backbone)?;
        let neck = &root / "neck";
        let reassemble_p = &neck / "reassemble_stage" / "layers";
        let reassemble = config
            .neck_hidden_sizes
            .iter()
            .zip(&config.reassemble_factors)
            .enumerate()
            .map(|(i, (&c, &f))| {
                Reassemble::new(&(&reassemble_p / i), config.reassemble_hidden_size, c, f)
            })
            .collect();
        let convs_p = &neck / "convs";
        let convs = config
            .neck_hidden_sizes
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                Conv::new(
                    &(&convs_p / i),
                    c,
                    config.fusion_hidden_size,
                    3,
                    1,
                    1,
                    false,
                )
            })
            .collect();
        let fusion_p = &neck / "fusion_stage" / "layers";
        let fusion = (0..config.neck_hidden_sizes.len())
            .map(|i| FusionLayer::new(&(&fusion_p / i), config.fusion_hidden_size))
            .collect();
        let head = Head::new(&(&root / "head"), config);
        Ok(Self {
            config: config.clone(),
            vs,
            backbone,
            reassemble,
            convs,
            fusion,
            head,
        })
    }

    /// Loads a HF `model.safetensors` of `DepthAnythingForDepthEstimation` (strict: every weight
    /// of `config` with its shape and no other; errors name the file and the first offending
    /// key). The weights are frozen (inference).
    pub fn load(path: &FsPath, config: &DepthAnythingConfig, device: Device) -> Result<Self> {
        let mut model = Self::new(config, device)?;
        let file = read_tensor_file(path)?;
        let tensors = to_published_layout(file.tensors, path)?;
        crate::dinov2::load_strict(&mut model.vs, &tensors, path)?;
        Ok(model)
    }

    /// The config.
    pub fn config(&self) -> &DepthAnythingConfig {
        &self.config
    }

    /// The weights.
    pub fn var_store(&self) -> &VarStore {
        &self.vs
    }

    /// The weights, mutably.
    pub fn var_store_mut(&mut self) -> &mut VarStore {
        &mut self.vs
    }

    /// The DINOv2 backbone.
    pub fn backbone(&self) -> &Dinov2Net {
        &self.backbone
    }

    /// The backbone's stage outputs (HF `backbone(pixel_values).feature_maps` with
    /// `reshape_hidden_states` false): the tokens `(B, 1 + N, d)` of each of `out_indices`,
    /// through the final layernorm when `backbone.apply_layernorm`.
    pub fn backbone_stages(&self, pixel_values: &Tensor) -> Result<Vec<Tensor>> {
        self.backbone.hidden_states(
            pixel_values,
            &self.config.out_indices,
            self.config.backbone.apply_layernorm,
        )
    }

    /// `predicted_depth`: `(B, 3, H, W)` f32, ImageNet-normalised, H and W multiples of 14 (see
    /// [`preprocess`]) -> `(B, H, W)` (relative inverse depth, or metres for metric models).
    pub fn forward(&self, pixel_values: &Tensor) -> Result<Tensor> {
        let (h, w) = self.backbone.patch_grid(pixel_values)?;
        let stages = self.backbone_stages(pixel_values)?;
        // Neck: tokens -> maps -> reassemble -> 3x3 conv to the fusion width.
        let features: Vec<Tensor> = stages
            .iter()
            .zip(&self.reassemble)
            .zip(&self.convs)
            .map(|((s, r), conv)| conv.forward(&r.forward(&crate::dinov2::tokens_to_map(s, h, w))))
            .collect();
        // Fusion from the coarsest level; each output is resized to the next level's size, the
        // last one doubled.
        let reversed: Vec<&Tensor> = features.iter().rev().collect();
        let mut fused: Vec<Tensor> = Vec::with_capacity(reversed.len());
        for (i, (level, layer)) in reversed.iter().zip(&self.fusion).enumerate() {
            let size = reversed.get(i + 1).map(|next| {
                let s = next.size();
                [s[2], s[3]]
            });
            let out = match fused.last() {
                None => layer.forward(level, None, size),
                Some(prev) => layer.forward(prev, Some(level), size),
            };
            fused.push(out);
        }
        let n = fused.len() as i64;
        let index = self.config.head_in_index.rem_euclid(n) as usize;
        let p = self.config.patch_size;
        Ok(self.head.forward(&fused[index], [h * p, w * p]))
    }
}

/// Side of the square target of the Depth-Anything-V2 hub image processors, pixels.
pub const PREPROCESS_TARGET: i64 = 518;

/// How [`preprocess`] picks the output size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResizeRule {
    /// transformers' `DPTImageProcessor` with `keep_aspect_ratio` (what the hub models use):
    /// the one scale (height's or width's) closer to 1, then each side rounded to the nearest
    /// multiple (Python `round`, half to even).
    HfKeepAspect,
    /// The original Depth-Anything-V2 repository's `Resize(resize_method="lower_bound")`: the
    /// larger scale, so both sides reach the target, each side rounded to the nearest multiple
    /// but at least the target (`ceil` when rounding falls below it).
    LowerBound,
}

/// Output `(height, width)` of [`preprocess`] for an `h x w` image, a `target_h x target_w`
/// target and sides that are multiples of `multiple` (14).
pub fn preprocess_size(
    h: i64,
    w: i64,
    target_h: i64,
    target_w: i64,
    multiple: i64,
    rule: ResizeRule,
) -> (i64, i64) {
    let mut scale_h = target_h as f64 / h as f64;
    let mut scale_w = target_w as f64 / w as f64;
    let m = multiple as f64;
    // `constrain_to_multiple_of` of both implementations (Python and numpy round half to even).
    let constrain = |val: f64, min_val: i64| {
        let x = (val / m).round_ties_even() as i64 * multiple;
        if x < min_val {
            (val / m).ceil() as i64 * multiple
        } else {
            x
        }
    };
    match rule {
        ResizeRule::HfKeepAspect => {
            if (1.0 - scale_w).abs() < (1.0 - scale_h).abs() {
                scale_h = scale_w;
            } else {
                scale_w = scale_h;
            }
            (
                constrain(scale_h * h as f64, 0),
                constrain(scale_w * w as f64, 0),
            )
        }
        ResizeRule::LowerBound => {
            if scale_w > scale_h {
                scale_h = scale_w;
            } else {
                scale_w = scale_h;
            }
            (
                constrain(scale_h * h as f64, target_h),
                constrain(scale_w * w as f64, target_w),
            )
        }
    }
}

/// [`preprocess_to`] with the hub target 518 x 518.
pub fn preprocess(rgb: &Tensor, rule: ResizeRule) -> Result<Tensor> {
    preprocess_to(rgb, PREPROCESS_TARGET, PREPROCESS_TARGET, rule)
}

/// An RGB u8 image `(H, W, 3)` -> `pixel_values (1, 3, H', W')` f32, as transformers'
/// `DPTImageProcessor` does with the Depth-Anything-V2 hub settings (`keep_aspect_ratio`,
/// `ensure_multiple_of` 14, bicubic, ImageNet mean / std) on its torchvision backend:
/// 1. `(H', W')` = [`preprocess_size`] (`multiple` 14; [`ResizeRule::HfKeepAspect`] is the hub
///    processor's rule);
/// 2. bicubic resize with antialiasing of the u8 image (`F.interpolate(mode="bicubic",
///    antialias=True)` on u8, align_corners false: what torchvision's `resize` runs for a u8
///    tensor), giving u8 levels; none when the size is unchanged;
/// 3. `/ 255`, then `(x - mean) / std` with the ImageNet statistics.
///
/// Both rules resample the same way (the original repository's OpenCV `INTER_CUBIC` without
/// antialiasing is not reproduced).
pub fn preprocess_to(
    rgb: &Tensor,
    target_h: i64,
    target_w: i64,
    rule: ResizeRule,
) -> Result<Tensor> {
    let size = rgb.size();
    let &[h, w, 3] = size.as_slice() else {
        return Err(input_err(format!(
            "the image must be (H, W, 3) RGB, got shape {size:?}"
        )));
    };
    if rgb.kind() != Kind::Uint8 {
        return Err(input_err(format!(
            "the image must be u8, got {:?}",
            rgb.kind()
        )));
    }
    if h == 0 || w == 0 || target_h < 1 || target_w < 1 {
        return Err(input_err(format!(
            "empty image ({h} x {w}) or target ({target_h} x {target_w})"
        )));
    }
    let (nh, nw) = preprocess_size(h, w, target_h, target_w, 14, rule);
    let x = rgb.permute([2, 0, 1]).unsqueeze(0);
    let x = if (nh, nw) == (h, w) {
        x
    } else {
        // libtorch's u8 kernel, as torchvision runs it on u8 images: fixed-point weights, so it
        // differs by a level here and there from resizing floats and rounding.
        x.internal_upsample_bicubic2d_aa([nh, nw], false, None, None)
    }
    .to_kind(Kind::Float);
    let device = rgb.device();
    let mean = Tensor::from_slice(&IMAGENET_MEAN)
        .to_kind(Kind::Float)
        .to_device(device)
        .view([1, 3, 1, 1]);
    let std = Tensor::from_slice(&IMAGENET_STD)
        .to_kind(Kind::Float)
        .to_device(device)
        .view([1, 3, 1, 1]);
    Ok((x / 255.0 - mean) / std)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_rules() {
        // Upscaling a 300 x 400 image to 518: HF keeps the scale closer to 1 (the width's,
        // 518 / 400: 388.5 -> 392), lower_bound the larger one (the height reaches 518).
        assert_eq!(
            preprocess_size(300, 400, 518, 518, 14, ResizeRule::HfKeepAspect),
            (392, 518)
        );
        assert_eq!(
            preprocess_size(300, 400, 518, 518, 14, ResizeRule::LowerBound),
            (518, 686)
        );
        // Downscaling: both take the larger scale (the one closer to 1).
        assert_eq!(
            preprocess_size(960, 1280, 518, 518, 14, ResizeRule::HfKeepAspect),
            (518, 686)
        );
        // Rounding below the target falls back to ceil: 518 / 14 = 37 exactly stays.
        assert_eq!(
            preprocess_size(518, 518, 518, 518, 14, ResizeRule::LowerBound),
            (518, 518)
        );
    }

    #[test]
    fn config_serde_round_trip() {
        let c = DepthAnythingConfig::large().metric(80.0);
        let text = serde_json::to_string(&c).unwrap();
        let back: DepthAnythingConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn presets_validate() {
        for c in [
            DepthAnythingConfig::small(),
            DepthAnythingConfig::base(),
            DepthAnythingConfig::large(),
            DepthAnythingConfig::small().metric(20.0),
        ] {
            c.validate().unwrap();
        }
    }
}
