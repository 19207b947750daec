//! The typed network config: sections `model.image_backbone`, `model.point_backbone`,
//! `model.transformer`, `model.patches`, `matching` and `loss`, named after the reference's
//! `config.py` (`_C.model.*`, `_C.loss.*`). TOML on disk; unknown keys are rejected so that a typo
//! never silently falls back to a default.
//!
//! Presets: [`MatrConfig::paper_7scenes`] and [`MatrConfig::paper_rgbdv2`] are 2D3D-MATR's two
//! experiment configs (so that the official checkpoints load), [`MatrConfig::tiny`] is a few-channel
//! model on a small image for CPU training and fast tests.

use serde::{Deserialize, Serialize};

use crate::dinov2::Dinov2Config;
use crate::efficientnet::LiteNormalization;
use crate::error::{config_err, ModelError, Result};
use crate::layers::norm::group_norm_groups;

/// The whole config of the 2D3D-MATR core.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatrConfig {
    /// Network shape.
    pub model: ModelConfig,
    /// Coarse and fine matching at inference.
    pub matching: MatchingConfig,
    /// Training losses.
    pub loss: LossConfig,
}

/// `model.*`: the layers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Subtract each sample's mean over its nodes (pixels) from every feature set before the L2
    /// normalisation (coarse and fine, image and points). Not in 2D3D-MATR or GLASS (absent =
    /// off): small models' features start nearly constant per modality (the test
    /// `tiny_centred_features_remove_the_modality_mean` prints it) and sit for hundreds of steps
    /// on the circle losses' collapsed plateau. Centred, one pair is fitted ~3x faster
    /// (`scripts/overfit-centering.sh`), but the demo model trained worse with it (README).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub center_features: bool,
    /// ResNet-FPN image backbone.
    pub image_backbone: ImageBackboneConfig,
    /// KPConv-FPN point backbone.
    pub point_backbone: PointBackboneConfig,
    /// Cross-modal transformer.
    pub transformer: TransformerConfig,
    /// Image size and the patch pyramids.
    pub patches: PatchConfig,
    /// GLASS's modules (LGE, GDC, DINOv2); absent or all off = 2D3D-MATR.
    #[serde(default)]
    pub glass: GlassConfig,
}

/// `model.glass`: the modules GLASS adds to the 2D3D-MATR core. Each switch is one column of
/// the paper's ablation table (LGE, GDC, GAT, DINO; see [`MatrConfig::ablation`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GlassConfig {
    /// Local Geometry Enhancement: normals into the coarse features of both modalities.
    pub lge: LgeConfig,
    /// Graph Distribution Consistency over the fine matches.
    pub gdc: GdcConfig,
    /// DINOv2 features fused into the coarse image features.
    pub dino: DinoConfig,
    /// ImageNet-trained EfficientNet-Lite0 features fused into the coarse image features (in
    /// the slot of DINOv2, whose weights cannot be had here). Absent = off, and then not
    /// written, so the configs embedded in older checkpoints read and write as before.
    #[serde(skip_serializing_if = "EfficientNetConfig::is_off_default")]
    pub efficientnet: EfficientNetConfig,
}

/// `model.glass.lge`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LgeConfig {
    /// On or off.
    pub enabled: bool,
    /// Neighbours of the Point Normal Estimation Unit's PCA (8).
    pub normal_k: usize,
    /// The paper's adaptive k (k = 12 where the mean neighbour distance is above average).
    pub adaptive_k: bool,
    /// Hidden width of the Image Normal Prediction Head (two 1x1 convs on the coarse map).
    pub head_hidden_dim: i64,
    /// Width of the normal embedding (3 -> e -> e MLP) of both modalities.
    pub embed_dim: i64,
    /// Bottleneck width of the fusion MLP `[F, E(N)] -> f -> C`, added to `F`.
    pub fusion_dim: i64,
    /// lambda_2 of the total loss (1).
    pub loss_weight: f64,
}

impl Default for LgeConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            normal_k: 8,
            adaptive_k: false,
            head_hidden_dim: 128,
            embed_dim: 64,
            fusion_dim: 256,
            loss_weight: 1.0,
        }
    }
}

/// How L_C is reduced over the `m x m` similarity entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConsistencyReduction {
    /// `||S_I - S_P||_F^2 / m^2`: independent of the number of matches (our default).
    Mean,
    /// `||S_I - S_P||_F^2`, the paper's formula as written.
    Sum,
}

/// `model.glass.gdc`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GdcConfig {
    /// On or off.
    pub enabled: bool,
    /// LightGAT refinement of the matched features (off: L_C on the original features).
    pub gat: bool,
    /// Neighbours of the 2D and 3D k-NN graphs over the matches, the node itself included (8).
    pub k: usize,
    /// At most this many matches (the highest-scoring) enter L_C in training.
    pub max_matches: i64,
    /// lambda_3 of the total loss (0.5).
    pub loss_weight: f64,
    /// L_C is off before this epoch (10) ...
    pub warmup_start_epoch: f64,
    /// ... and ramps linearly to its full weight by this epoch (20).
    pub warmup_end_epoch: f64,
    /// Reduction of L_C.
    pub reduction: ConsistencyReduction,
}

impl Default for GdcConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            gat: true,
            k: 8,
            max_matches: 512,
            loss_weight: 0.5,
            warmup_start_epoch: 10.0,
            warmup_end_epoch: 20.0,
            reduction: ConsistencyReduction::Mean,
        }
    }
}

impl GdcConfig {
    /// Weight factor of L_C at (fractional) `epoch`: 0 before `warmup_start_epoch`, then a
    /// linear ramp to 1 at `warmup_end_epoch`, 1 after.
    pub fn warmup_factor(&self, epoch: f64) -> f64 {
        if epoch < self.warmup_start_epoch {
            0.0
        } else if epoch >= self.warmup_end_epoch {
            1.0
        } else {
            (epoch - self.warmup_start_epoch) / (self.warmup_end_epoch - self.warmup_start_epoch)
        }
    }
}

/// `model.glass.dino`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DinoConfig {
    /// On or off (needs RGB input).
    pub enabled: bool,
    /// The ViT (ViT-L/14 in the paper); weights come from a HF safetensors file (`--dinov2`).
    pub backbone: Dinov2Config,
    /// The image is resized to this size (multiples of the patch size) for the ViT.
    pub input_height: i64,
    /// See `input_height`.
    pub input_width: i64,
    /// Keep the ViT's weights fixed in training (true).
    pub freeze: bool,
}

impl Default for DinoConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            backbone: Dinov2Config::vit_large_14(),
            input_height: 476,
            input_width: 644,
            freeze: true,
        }
    }
}

/// `model.glass.efficientnet`: EfficientNet-Lite0's stride-8 and stride-16 maps, each through a
/// 1x1 conv onto the coarse map's width, added to the coarse image map (see
/// [`crate::model::Matr::image_stage`]). Weights: `glass train --efficientnet FILE`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EfficientNetConfig {
    /// On or off (needs RGB input).
    pub enabled: bool,
    /// Keep the encoder's weights out of the optimiser (true); false fine-tunes them (its
    /// BatchNorms stay in eval mode either way, see [`crate::efficientnet`]).
    pub freeze: bool,
    /// How the encoder's pixel values are made from the RGB image.
    pub normalization: LiteNormalization,
}

impl Default for EfficientNetConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            freeze: true,
            normalization: LiteNormalization::TfLite,
        }
    }
}

impl EfficientNetConfig {
    /// True for the default (off) section, which is left out of written configs.
    pub fn is_off_default(&self) -> bool {
        *self == Self::default()
    }
}

/// What the image backbone reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageInput {
    /// 1 channel: grey in [0, 1] (skimage `rgb2gray`) minus its per-image mean, as 2D3D-MATR's
    /// checkpoints were trained.
    Gray,
    /// 3 channels: RGB in [0, 1] normalised with the ImageNet mean and std (what GLASS's DINOv2
    /// branch expects too).
    Rgb,
}

impl ImageInput {
    /// Number of input channels.
    pub fn channels(self) -> i64 {
        match self {
            ImageInput::Gray => 1,
            ImageInput::Rgb => 3,
        }
    }
}

/// `model.image_backbone`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageBackboneConfig {
    /// Grey (2D3D-MATR) or RGB (GLASS) input.
    pub input: ImageInput,
    /// Base width `c`: encoder widths c / c / 2c / 4c (128 in the paper).
    pub init_dim: i64,
    /// Width of the full-resolution fine features (128).
    pub output_dim: i64,
    /// Dilation of the residual blocks' 3x3 convolutions (1).
    pub dilation: i64,
}

/// `model.point_backbone`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointBackboneConfig {
    /// Input feature width (1: the all-ones feature).
    pub input_dim: i64,
    /// Base width `c`: stage widths 2c / 4c / 8c / 16c (64 in the paper).
    pub init_dim: i64,
    /// Width of the fine point features (128).
    pub output_dim: i64,
    /// Number of KPConv kernel points (15).
    pub kernel_size: i64,
    /// Voxel of stage 0 in m (0.025); stage `i` radius = `base_voxel_size * kpconv_radius * 2^i`.
    pub base_voxel_size: f64,
    /// KPConv radius factor (2.5 -> 6.25 cm at stage 0).
    pub kpconv_radius: f64,
    /// KPConv influence factor (2.0 -> sigma 5 cm at stage 0).
    pub kpconv_sigma: f64,
    /// Calibrated neighbour limits of the 4 graph-pyramid stages. The reference calibrates them
    /// at run time and only logs them; we keep them in the config (and so in every checkpoint).
    /// `None` until calibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neighbour_limits: Option<Vec<usize>>,
}

impl PointBackboneConfig {
    /// KPConv radius of stage `stage` in m.
    pub fn radius_m(&self, stage: usize) -> f64 {
        self.base_voxel_size * self.kpconv_radius * 2f64.powi(stage as i32)
    }

    /// KPConv influence distance (sigma) of stage `stage` in m.
    pub fn sigma_m(&self, stage: usize) -> f64 {
        self.base_voxel_size * self.kpconv_sigma * 2f64.powi(stage as i32)
    }

    /// Width of the coarse (stage-3) point features: `16 * init_dim`.
    pub fn coarse_dim(&self) -> i64 {
        16 * self.init_dim
    }
}

/// One transformer block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AttentionBlock {
    /// Image attends to image, points to points.
    #[serde(rename = "self")]
    SelfAttention,
    /// Image attends to points, then points attend to the updated image.
    Cross,
}

/// `model.transformer`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformerConfig {
    /// Token width `d` (256).
    pub hidden_dim: i64,
    /// Width of the node features after the shared output projection (256).
    pub output_dim: i64,
    /// Attention heads (4).
    pub num_heads: i64,
    /// The blocks in order (self, cross, x3). The feed-forward width is `2 * hidden_dim`.
    pub blocks: Vec<AttentionBlock>,
    /// Add the Fourier positional embeddings to the tokens (true).
    pub use_embedding: bool,
    /// Number of Fourier frequencies `L` (10; the input itself is included).
    pub embedding_length: i64,
}

/// `model.patches`: image size and the patch pyramids (the reference's fixed numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchConfig {
    /// Input image height (480).
    pub image_height: i64,
    /// Input image width (640).
    pub image_width: i64,
    /// Rows of the finest image patch grid = image tokens (24).
    pub coarse_height: i64,
    /// Columns of the finest image patch grid (32).
    pub coarse_width: i64,
    /// Levels of the image patch pyramid, each half the previous (3: 24x32, 12x16, 6x8).
    pub num_levels: usize,
    /// Pixel stride inside an image patch (2: a 20x20 patch keeps 10x10 pixels).
    pub stride: i64,
    /// At most this many points per point patch (128).
    pub pcd_num_points_in_patch: i64,
    /// A point patch is valid when it holds more than this many points (5).
    pub pcd_min_node_size: i64,
}

impl PatchConfig {
    /// `(rows, cols)` of the image patch grid of level `level`.
    pub fn grid(&self, level: usize) -> (i64, i64) {
        (
            self.coarse_height >> level as i64,
            self.coarse_width >> level as i64,
        )
    }

    /// `(rows, cols)` of the image backbone's coarsest map, where LGE predicts the image normals
    /// (three stride-2 stages: H/8 x W/8; 60x80 for the paper, 12x16 at 128x96). The patch grid
    /// is resized from it and need not have its size.
    pub fn coarse_map(&self) -> (i64, i64) {
        (self.image_height / 8, self.image_width / 8)
    }

    /// Total number of image nodes over all levels (1008 for the paper).
    pub fn num_image_nodes(&self) -> i64 {
        (0..self.num_levels)
            .map(|l| {
                let (h, w) = self.grid(l);
                h * w
            })
            .sum()
    }
}

/// `matching`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatchingConfig {
    /// Patch-level matching.
    pub coarse: CoarseMatchingConfig,
    /// Pixel-point matching inside matched patches.
    pub fine: FineMatchingConfig,
    /// Pose-guided re-matching after PnP-RANSAC (absent = off, as in 2D3D-MATR and GLASS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guided: Option<GuidedMatchingConfig>,
}

/// `matching.guided`: not in 2D3D-MATR or GLASS. Fine matching pairs a pixel only with the
/// points of the patch its image patch was matched to, so a wrong patch pair (a fifth of them
/// in the demo model) gives matches pulled towards the wrong patch, all displaced the same
/// way, which PnP-RANSAC's 8 px cannot reject. After the first pose, every fragment point is
/// projected with it and paired with the most similar pixel (fine features) within
/// `radius_px` of its projection, across patch borders; PnP-RANSAC then runs on those pairs,
/// `rounds` times. Points whose best pixel another point holds more similarly, or whose
/// rescaled cosine is at most `score_threshold`, are dropped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuidedMatchingConfig {
    /// Re-matching and PnP-RANSAC rounds after the first pose (at least 1).
    pub rounds: usize,
    /// Half-width of the square window of candidate pixels around a projection, in pixels of
    /// the network image (at least 1).
    pub radius_px: i64,
    /// Keep pairs with rescaled cosine (1 + cos) / 2 > this, in [0, 1).
    pub score_threshold: f64,
}

impl Default for GuidedMatchingConfig {
    /// One round, a 9x9 window, fine matching's 0.75.
    fn default() -> Self {
        Self {
            rounds: 1,
            radius_px: 4,
            score_threshold: 0.75,
        }
    }
}

impl GuidedMatchingConfig {
    /// Checks the ranges (`MatrConfig::validate` calls it for `matching.guided`).
    pub fn validate(&self) -> Result<()> {
        positive(
            "matching.guided.rounds",
            i64::try_from(self.rounds).unwrap_or(i64::MAX),
        )?;
        positive("matching.guided.radius_px", self.radius_px)?;
        if !(0.0..1.0).contains(&self.score_threshold) {
            return Err(config_err(
                "matching.guided.score_threshold",
                self.score_threshold,
                "must be in [0, 1)",
            ));
        }
        Ok(())
    }
}

/// `matching.coarse` (the reference's `model.coarse_matching`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoarseMatchingConfig {
    /// Mutual top-k on the L2 feature distance (3 for 7-Scenes, 5 for RGB-D v2).
    pub topk: i64,
    /// Keep pairs with L2 feature distance <= this (the reference's `similarity_threshold`;
    /// 0.75 / 0.85).
    pub distance_threshold: f64,
    /// If fewer than this many pairs pass, keep this many smallest-distance mutual pairs (96).
    pub num_correspondences: i64,
}

/// `matching.fine` (hard-coded in the reference's `model.py`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FineMatchingConfig {
    /// Mutual top-k per patch pair (1 for 7-Scenes, 2 for RGB-D v2).
    pub topk: i64,
    /// Keep pairs with rescaled cosine (1 + cos) / 2 > this (0.75).
    pub score_threshold: f64,
    /// Require the pair to be in the top-k of both its row and its column (true).
    pub mutual: bool,
}

/// Which pairs the coarse loss treats as negatives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NegativeOverlapRule {
    /// The paper: a pair is negative when both overlap ratios (i.e. the max) are below the
    /// negative overlap.
    #[default]
    Paper,
    /// The reference code: `gt_node_corr_max_overlaps = output_dict["gt_node_corr_min_overlaps"]`
    /// in `loss.py`, so a pair is negative when its MIN overlap is below the negative overlap.
    ReferenceCode,
}

/// `loss`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// Coarse (patch) circle loss.
    pub coarse: CoarseLossConfig,
    /// Fine (pixel-point) circle loss.
    pub fine: FineLossConfig,
}

/// The five numbers of a circle loss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircleLossParams {
    /// Positive margin Δp.
    pub positive_margin: f64,
    /// Negative margin Δn.
    pub negative_margin: f64,
    /// Positive optimum Op.
    pub positive_optimal: f64,
    /// Negative optimum On.
    pub negative_optimal: f64,
    /// Log-scale γ.
    pub log_scale: f64,
}

/// `loss.coarse` (the reference's `loss.coarse_loss`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoarseLossConfig {
    /// Δp (0.1).
    pub positive_margin: f64,
    /// Δn (1.4).
    pub negative_margin: f64,
    /// Op (0.1).
    pub positive_optimal: f64,
    /// On (1.4).
    pub negative_optimal: f64,
    /// γ (40).
    pub log_scale: f64,
    /// Positive when the min overlap ratio is above this (0.3).
    pub positive_overlap: f64,
    /// Negative when the overlap is below this (0.2), see `negative_rule`.
    pub negative_overlap: f64,
    /// Paper (default) or reference-code negatives.
    #[serde(default)]
    pub negative_rule: NegativeOverlapRule,
    /// Weight in the total loss (1).
    pub weight: f64,
}

impl CoarseLossConfig {
    /// The circle-loss numbers.
    pub fn circle(&self) -> CircleLossParams {
        CircleLossParams {
            positive_margin: self.positive_margin,
            negative_margin: self.negative_margin,
            positive_optimal: self.positive_optimal,
            negative_optimal: self.negative_optimal,
            log_scale: self.log_scale,
        }
    }
}

/// `loss.fine` (the reference's `loss.fine_loss`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FineLossConfig {
    /// Δp (0.1).
    pub positive_margin: f64,
    /// Δn (1.4).
    pub negative_margin: f64,
    /// Op (0.1).
    pub positive_optimal: f64,
    /// On (1.4).
    pub negative_optimal: f64,
    /// γ (24).
    pub log_scale: f64,
    /// Positive: 3D distance below this (m; 0.0375) ...
    pub positive_radius_3d: f64,
    /// ... and 2D distance below this (px; 8).
    pub positive_radius_2d: f64,
    /// Negative: 3D distance above this (m; 0.1) ...
    pub negative_radius_3d: f64,
    /// ... or 2D distance above this (px; 12).
    pub negative_radius_2d: f64,
    /// At most this many ground-truth pairs are sampled per image (256).
    pub max_correspondences: usize,
    /// Weight in the total loss (1).
    pub weight: f64,
}

impl FineLossConfig {
    /// The circle-loss numbers.
    pub fn circle(&self) -> CircleLossParams {
        CircleLossParams {
            positive_margin: self.positive_margin,
            negative_margin: self.negative_margin,
            positive_optimal: self.positive_optimal,
            negative_optimal: self.negative_optimal,
            log_scale: self.log_scale,
        }
    }
}

/// Names accepted by [`MatrConfig::preset`], besides the ablation rows
/// `<base>-m1` .. `<base>-m8` of every base preset ([`ABLATION_ROWS`]).
pub const PRESET_NAMES: [&str; 12] = [
    "paper-7scenes",
    "paper-rgbdv2",
    "tiny",
    "paper-7scenes-glass",
    "paper-rgbdv2-glass",
    "tiny-glass",
    "paper-7scenes-glass-dino",
    "paper-rgbdv2-glass-dino",
    "tiny-glass-dino",
    "demo-tiny-glass",
    "demo-tiny",
    "demo-tiny-glass-effnet",
];

/// The configs of the demo model and its ablation baseline (`configs/*.toml`, the tiny presets
/// at a 5 cm stage-0 voxel), embedded so that their preset names work anywhere.
const DEMO_CONFIGS: [(&str, &str); 3] = [
    (
        "demo-tiny-glass",
        include_str!("../../../configs/demo-tiny-glass.toml"),
    ),
    ("demo-tiny", include_str!("../../../configs/demo-tiny.toml")),
    (
        "demo-tiny-glass-effnet",
        include_str!("../../../configs/demo-tiny-glass-effnet.toml"),
    ),
];

/// The paper's ablation table (RGB-D Scenes v2): row name and switches `[lge, gdc, gat, dino]`.
pub const ABLATION_ROWS: [(&str, [bool; 4]); 8] = [
    ("m1", [false, false, false, false]),
    ("m2", [false, false, false, true]),
    ("m3", [true, false, false, true]),
    ("m4", [false, true, false, false]),
    ("m5", [false, true, true, false]),
    ("m6", [true, true, true, false]),
    ("m7", [true, true, false, false]),
    ("m8", [true, true, true, true]),
];

impl MatrConfig {
    /// 2D3D-MATR on 7-Scenes (the experiment folder `2d3dmatr.rgbdv2.*`, whose config loads
    /// 7-Scenes): grey input, coarse mutual top-3 with L2 threshold 0.75, fine top-1.
    pub fn paper_7scenes() -> Self {
        Self {
            model: ModelConfig {
                center_features: false,
                image_backbone: ImageBackboneConfig {
                    input: ImageInput::Gray,
                    init_dim: 128,
                    output_dim: 128,
                    dilation: 1,
                },
                point_backbone: PointBackboneConfig {
                    input_dim: 1,
                    init_dim: 64,
                    output_dim: 128,
                    kernel_size: 15,
                    base_voxel_size: 0.025,
                    kpconv_radius: 2.5,
                    kpconv_sigma: 2.0,
                    neighbour_limits: None,
                },
                transformer: TransformerConfig {
                    hidden_dim: 256,
                    output_dim: 256,
                    num_heads: 4,
                    blocks: [AttentionBlock::SelfAttention, AttentionBlock::Cross].repeat(3),
                    use_embedding: true,
                    embedding_length: 10,
                },
                patches: PatchConfig {
                    image_height: 480,
                    image_width: 640,
                    coarse_height: 24,
                    coarse_width: 32,
                    num_levels: 3,
                    stride: 2,
                    pcd_num_points_in_patch: 128,
                    pcd_min_node_size: 5,
                },
                glass: GlassConfig::default(),
            },
            matching: MatchingConfig {
                coarse: CoarseMatchingConfig {
                    topk: 3,
                    distance_threshold: 0.75,
                    num_correspondences: 96,
                },
                fine: FineMatchingConfig {
                    topk: 1,
                    score_threshold: 0.75,
                    mutual: true,
                },
                guided: None,
            },
            loss: LossConfig {
                coarse: CoarseLossConfig {
                    positive_margin: 0.1,
                    negative_margin: 1.4,
                    positive_optimal: 0.1,
                    negative_optimal: 1.4,
                    log_scale: 40.0,
                    positive_overlap: 0.3,
                    negative_overlap: 0.2,
                    negative_rule: NegativeOverlapRule::Paper,
                    weight: 1.0,
                },
                fine: FineLossConfig {
                    positive_margin: 0.1,
                    negative_margin: 1.4,
                    positive_optimal: 0.1,
                    negative_optimal: 1.4,
                    log_scale: 24.0,
                    positive_radius_3d: 0.0375,
                    positive_radius_2d: 8.0,
                    negative_radius_3d: 0.1,
                    negative_radius_2d: 12.0,
                    max_correspondences: 256,
                    weight: 1.0,
                },
            },
        }
    }

    /// 2D3D-MATR on RGB-D Scenes v2 (the folder `2d3dmatr.7scenes.*`): as
    /// [`paper_7scenes`](Self::paper_7scenes) with coarse top-5, L2 threshold 0.85, fine top-2.
    pub fn paper_rgbdv2() -> Self {
        let mut config = Self::paper_7scenes();
        config.matching.coarse.topk = 5;
        config.matching.coarse.distance_threshold = 0.85;
        config.matching.fine.topk = 2;
        config
    }

    /// A few-channel RGB model on a 96x128 image (12x16 / 6x8 / 3x4 patches of 8x8 pixels) with
    /// a 2-block transformer: for CPU training and fast tests. The point backbone keeps
    /// `init_dim = 32`, the smallest width the GroupNorm rule accepts (the bottleneck of
    /// `encoder1_2` is `init_dim / 2` and needs 16 channels).
    pub fn tiny() -> Self {
        let mut config = Self::paper_7scenes();
        let model = &mut config.model;
        model.image_backbone.input = ImageInput::Rgb;
        model.image_backbone.init_dim = 16;
        model.image_backbone.output_dim = 16;
        model.point_backbone.init_dim = 32;
        model.point_backbone.output_dim = 16;
        model.point_backbone.neighbour_limits = Some(vec![16, 16, 16, 16]);
        model.transformer.hidden_dim = 32;
        model.transformer.output_dim = 32;
        model.transformer.blocks = vec![AttentionBlock::SelfAttention, AttentionBlock::Cross];
        model.patches.image_height = 96;
        model.patches.image_width = 128;
        model.patches.coarse_height = 12;
        model.patches.coarse_width = 16;
        model.patches.pcd_num_points_in_patch = 64;
        config.matching.coarse.num_correspondences = 32;
        config
    }

    /// This config with GLASS's modules switched as given. Turning on DINOv2 also switches the
    /// image input to RGB (the ViT reads ImageNet-normalised RGB).
    pub fn with_modules(mut self, lge: bool, gdc: bool, gat: bool, dino: bool) -> Self {
        let g = &mut self.model.glass;
        g.lge.enabled = lge;
        g.gdc.enabled = gdc;
        g.gdc.gat = gat;
        g.dino.enabled = dino;
        if dino {
            self.model.image_backbone.input = ImageInput::Rgb;
        }
        self
    }

    /// This config with every GLASS module off (LGE, GDC, DINOv2 and the EfficientNet-Lite0
    /// encoder): the 2D3D-MATR core of the same widths, which the PyTorch anchor can express.
    pub fn without_glass_modules(mut self) -> Self {
        self.model.glass.efficientnet.enabled = false;
        self.with_modules(false, false, false, false)
    }

    /// Whether any GLASS module is on (see [`Self::without_glass_modules`]).
    pub fn has_glass_modules(&self) -> bool {
        let g = &self.model.glass;
        g.lge.enabled || g.gdc.enabled || g.dino.enabled || g.efficientnet.enabled
    }

    /// The ablation row `row` (`"m1"` .. `"m8"`, see [`ABLATION_ROWS`]) on top of `self`.
    pub fn ablation(self, row: &str) -> Result<Self> {
        let (_, [lge, gdc, gat, dino]) = ABLATION_ROWS
            .iter()
            .find(|(name, _)| *name == row)
            .ok_or_else(|| ModelError::ConfigFile {
                source_name: row.to_string(),
                reason: "unknown ablation row; rows are m1 .. m8".to_string(),
            })?;
        Ok(self.with_modules(*lge, *gdc, *gat, *dino))
    }

    /// GLASS's module widths for the tiny preset (the paper's are the defaults).
    fn tiny_glass_widths(mut self) -> Self {
        let g = &mut self.model.glass;
        g.lge.head_hidden_dim = 16;
        g.lge.embed_dim = 8;
        g.lge.fusion_dim = 16;
        g.gdc.max_matches = 128;
        g.dino.backbone = Dinov2Config::tiny();
        g.dino.input_height = 98;
        g.dino.input_width = 126;
        self
    }

    fn base_preset(name: &str) -> Option<Self> {
        match name {
            "paper-7scenes" => Some(Self::paper_7scenes()),
            "paper-rgbdv2" => Some(Self::paper_rgbdv2()),
            "tiny" => Some(Self::tiny().tiny_glass_widths()),
            _ => None,
        }
    }

    /// A preset by name (see [`PRESET_NAMES`]): a base (`paper-7scenes`, `paper-rgbdv2`,
    /// `tiny`: 2D3D-MATR), `<base>-glass` (LGE + GDC + GAT, no DINOv2: the paper's
    /// "Ours w/o DINOv2"), `<base>-glass-dino` (all four: the paper's full model) or an
    /// ablation row `<base>-m1` .. `<base>-m8`; or the demo model's `demo-tiny-glass` and its
    /// baseline `demo-tiny`, and `demo-tiny-glass-effnet` (demo-tiny-glass with the EfficientNet-Lite0
    /// encoder; `configs/`).
    pub fn preset(name: &str) -> Result<Self> {
        let unknown = || ModelError::ConfigFile {
            source_name: name.to_string(),
            reason: format!(
                "unknown preset; known presets: {}, and <base>-m1 .. <base>-m8 for the bases \
                 paper-7scenes, paper-rgbdv2, tiny",
                PRESET_NAMES.join(", ")
            ),
        };
        if let Some(config) = Self::base_preset(name) {
            return Ok(config);
        }
        if let Some((_, text)) = DEMO_CONFIGS.iter().find(|(n, _)| *n == name) {
            return Self::from_toml_str(text);
        }
        if let Some(base) = name.strip_suffix("-glass-dino") {
            let config = Self::base_preset(base).ok_or_else(unknown)?;
            return Ok(config.with_modules(true, true, true, true));
        }
        if let Some(base) = name.strip_suffix("-glass") {
            let config = Self::base_preset(base).ok_or_else(unknown)?;
            return Ok(config.with_modules(true, true, true, false));
        }
        if let Some((base, row)) = name.rsplit_once('-') {
            if let (Some(config), true) = (Self::base_preset(base), row.starts_with('m')) {
                return config.ablation(row).map_err(|_| unknown());
            }
        }
        Err(unknown())
    }

    /// A preset name, or else a path to a TOML file.
    pub fn from_name_or_file(name_or_path: &str) -> Result<Self> {
        if let Ok(config) = Self::preset(name_or_path) {
            return Ok(config);
        }
        let path = std::path::Path::new(name_or_path);
        if !path.is_file() {
            return Err(ModelError::ConfigFile {
                source_name: name_or_path.to_string(),
                reason: format!(
                    "neither a preset ({}, <base>-m1 .. <base>-m8) nor a readable file",
                    PRESET_NAMES.join(", ")
                ),
            });
        }
        Self::from_toml_file(path)
    }

    /// Reads and validates a TOML file.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::ConfigFile {
            source_name: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            ModelError::ConfigFile { reason, .. } => ModelError::ConfigFile {
                source_name: path.display().to_string(),
                reason,
            },
            other => other,
        })
    }

    /// Parses and validates TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let config: Self = toml::from_str(text).map_err(|e| ModelError::ConfigFile {
            source_name: "<toml>".to_string(),
            reason: e.to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// The config as TOML text.
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers, strings and lists cannot fail.
        toml::to_string_pretty(self).expect("config serialises to TOML")
    }

    /// Checks every range and the ties between sections (e.g. image size vs. patch grid).
    pub fn validate(&self) -> Result<()> {
        self.validate_glass()?;
        let m = &self.model;
        let ib = &m.image_backbone;
        positive("model.image_backbone.init_dim", ib.init_dim)?;
        positive("model.image_backbone.output_dim", ib.output_dim)?;
        positive("model.image_backbone.dilation", ib.dilation)?;
        // Every normalised width of the image backbone is c, 2c or 4c.
        for (factor, what) in [(1, "c"), (2, "2c"), (4, "4c")] {
            group_norm_groups(ib.init_dim * factor).map_err(|reason| {
                config_err(
                    "model.image_backbone.init_dim",
                    ib.init_dim,
                    format!("width {what} = {}: {reason}", ib.init_dim * factor),
                )
            })?;
        }
        let pb = &m.point_backbone;
        positive("model.point_backbone.input_dim", pb.input_dim)?;
        positive("model.point_backbone.output_dim", pb.output_dim)?;
        positive("model.point_backbone.kernel_size", pb.kernel_size)?;
        positive("model.point_backbone.init_dim", pb.init_dim)?;
        // Normalised widths: init (encoder1_1), the bottlenecks out/4 = init/2 .. 4*init, the
        // stage outputs 2*init .. 16*init.
        for width in [
            pb.init_dim,
            pb.init_dim / 2,
            pb.init_dim * 2,
            pb.init_dim * 4,
        ] {
            group_norm_groups(width).map_err(|reason| {
                config_err(
                    "model.point_backbone.init_dim",
                    pb.init_dim,
                    format!("normalised width {width}: {reason}"),
                )
            })?;
        }
        if pb.init_dim % 2 != 0 {
            return Err(config_err(
                "model.point_backbone.init_dim",
                pb.init_dim,
                "must be even (the first residual bottleneck is init_dim / 2)",
            ));
        }
        for (name, v) in [
            ("base_voxel_size", pb.base_voxel_size),
            ("kpconv_radius", pb.kpconv_radius),
            ("kpconv_sigma", pb.kpconv_sigma),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(
                    &format!("model.point_backbone.{name}"),
                    v,
                    "must be positive and finite",
                ));
            }
        }
        if let Some(limits) = &pb.neighbour_limits {
            if limits.len() != 4 || limits.contains(&0) {
                return Err(config_err(
                    "model.point_backbone.neighbour_limits",
                    format!("{limits:?}"),
                    "needs 4 limits (one per stage), each >= 1",
                ));
            }
        }
        let t = &m.transformer;
        positive("model.transformer.hidden_dim", t.hidden_dim)?;
        positive("model.transformer.output_dim", t.output_dim)?;
        positive("model.transformer.num_heads", t.num_heads)?;
        positive("model.transformer.embedding_length", t.embedding_length)?;
        if t.hidden_dim % t.num_heads != 0 {
            return Err(config_err(
                "model.transformer.num_heads",
                t.num_heads,
                format!("must divide hidden_dim = {}", t.hidden_dim),
            ));
        }
        // The post-transformer image pyramid normalises output_dim channels.
        group_norm_groups(t.output_dim)
            .map_err(|reason| config_err("model.transformer.output_dim", t.output_dim, reason))?;
        self.validate_patches()?;
        let c = &self.matching.coarse;
        positive("matching.coarse.topk", c.topk)?;
        positive("matching.coarse.num_correspondences", c.num_correspondences)?;
        positive("matching.fine.topk", self.matching.fine.topk)?;
        if let Some(g) = &self.matching.guided {
            g.validate()?;
        }
        if self.loss.fine.max_correspondences == 0 {
            return Err(config_err(
                "loss.fine.max_correspondences",
                0,
                "must be at least 1",
            ));
        }
        if !(self.loss.coarse.log_scale > 0.0 && self.loss.fine.log_scale > 0.0) {
            return Err(config_err(
                "loss.*.log_scale",
                format!(
                    "{} / {}",
                    self.loss.coarse.log_scale, self.loss.fine.log_scale
                ),
                "must be positive",
            ));
        }
        Ok(())
    }

    fn validate_glass(&self) -> Result<()> {
        let g = &self.model.glass;
        positive("model.glass.lge.head_hidden_dim", g.lge.head_hidden_dim)?;
        positive("model.glass.lge.embed_dim", g.lge.embed_dim)?;
        positive("model.glass.lge.fusion_dim", g.lge.fusion_dim)?;
        if g.lge.normal_k < 3 {
            return Err(config_err(
                "model.glass.lge.normal_k",
                g.lge.normal_k,
                "a PCA normal needs at least 3 neighbours",
            ));
        }
        if g.gdc.k == 0 {
            return Err(config_err("model.glass.gdc.k", 0, "must be at least 1"));
        }
        if g.gdc.max_matches < 2 {
            return Err(config_err(
                "model.glass.gdc.max_matches",
                g.gdc.max_matches,
                "L_C needs at least 2 matches",
            ));
        }
        for (name, v) in [
            ("lge.loss_weight", g.lge.loss_weight),
            ("gdc.loss_weight", g.gdc.loss_weight),
            ("gdc.warmup_start_epoch", g.gdc.warmup_start_epoch),
            ("gdc.warmup_end_epoch", g.gdc.warmup_end_epoch),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(config_err(
                    &format!("model.glass.{name}"),
                    v,
                    "must be finite and >= 0",
                ));
            }
        }
        if g.gdc.warmup_end_epoch < g.gdc.warmup_start_epoch {
            return Err(config_err(
                "model.glass.gdc.warmup_end_epoch",
                g.gdc.warmup_end_epoch,
                format!(
                    "must not be before warmup_start_epoch = {}",
                    g.gdc.warmup_start_epoch
                ),
            ));
        }
        if g.efficientnet.enabled && self.model.image_backbone.input != ImageInput::Rgb {
            return Err(config_err(
                "model.glass.efficientnet.enabled",
                true,
                "EfficientNet-Lite0 reads RGB: set model.image_backbone.input = \"rgb\"",
            ));
        }
        if g.dino.enabled {
            if self.model.image_backbone.input != ImageInput::Rgb {
                return Err(config_err(
                    "model.glass.dino.enabled",
                    true,
                    "DINOv2 reads RGB: set model.image_backbone.input = \"rgb\"",
                ));
            }
            g.dino.backbone.validate()?;
            let patch = g.dino.backbone.patch_size;
            for (name, v) in [
                ("input_height", g.dino.input_height),
                ("input_width", g.dino.input_width),
            ] {
                if v <= 0 || v % patch != 0 {
                    return Err(config_err(
                        &format!("model.glass.dino.{name}"),
                        v,
                        format!("must be a positive multiple of the patch size {patch}"),
                    ));
                }
            }
        }
        Ok(())
    }

    fn validate_patches(&self) -> Result<()> {
        let p = &self.model.patches;
        positive("model.patches.image_height", p.image_height)?;
        positive("model.patches.image_width", p.image_width)?;
        positive("model.patches.coarse_height", p.coarse_height)?;
        positive("model.patches.coarse_width", p.coarse_width)?;
        positive("model.patches.stride", p.stride)?;
        positive(
            "model.patches.pcd_num_points_in_patch",
            p.pcd_num_points_in_patch,
        )?;
        if p.num_levels == 0 {
            return Err(config_err(
                "model.patches.num_levels",
                0,
                "needs at least one level",
            ));
        }
        if p.num_levels > MAX_LEVELS {
            return Err(config_err(
                "model.patches.num_levels",
                p.num_levels,
                format!("must be at most {MAX_LEVELS}"),
            ));
        }
        // The backbone halves the image three times; the coarse grid is then halved per level.
        if p.image_height % 8 != 0 || p.image_width % 8 != 0 {
            return Err(config_err(
                "model.patches.image_height/width",
                format!("{}x{}", p.image_height, p.image_width),
                "must be multiples of 8 (three stride-2 stages)",
            ));
        }
        let div = 1i64 << (p.num_levels - 1);
        if p.coarse_height % div != 0 || p.coarse_width % div != 0 {
            return Err(config_err(
                "model.patches.coarse_height/width",
                format!("{}x{}", p.coarse_height, p.coarse_width),
                format!("must be divisible by 2^(num_levels-1) = {div}"),
            ));
        }
        for level in 0..p.num_levels {
            let (gh, gw) = p.grid(level);
            let ok = p.image_height % gh == 0
                && p.image_width % gw == 0
                && (p.image_height / gh) % p.stride == 0
                && (p.image_width / gw) % p.stride == 0;
            if !ok {
                return Err(config_err(
                    "model.patches",
                    format!("{}x{} image, {gh}x{gw} grid", p.image_height, p.image_width),
                    format!(
                        "level {level}: the image must split into whole patches whose sides are multiples of stride {}",
                        p.stride
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The largest size (width, count, pixels) a config may give: far above any real network, and
/// small enough that the products `validate` forms of two sizes cannot overflow.
const MAX_SIZE: i64 = 1 << 24;

/// Most patch levels (`2^(num_levels - 1)` must fit the coarse grid, an i64).
const MAX_LEVELS: usize = 24;

fn positive(field: &str, v: i64) -> Result<()> {
    if v <= 0 {
        return Err(config_err(field, v, "must be at least 1"));
    }
    if v > MAX_SIZE {
        return Err(config_err(field, v, format!("must be at most {MAX_SIZE}")));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_sizes_are_errors_not_overflows() {
        // init_dim = 2^62 used to overflow `init_dim * 4` ("attempt to multiply with overflow"),
        // num_levels = 65 the shift `1 << (num_levels - 1)`.
        let tiny = MatrConfig::tiny().to_toml_string();
        let big = tiny.replacen("init_dim = 16", "init_dim = 4611686018427387904", 1);
        assert_ne!(big, tiny);
        let msg = MatrConfig::from_toml_str(&big).unwrap_err().to_string();
        assert!(msg.contains("init_dim") && msg.contains("at most"), "{msg}");
        let levels = tiny.replacen("num_levels = 3", "num_levels = 65", 1);
        assert_ne!(levels, tiny);
        let msg = MatrConfig::from_toml_str(&levels).unwrap_err().to_string();
        assert!(
            msg.contains("num_levels") && msg.contains("at most"),
            "{msg}"
        );
    }

    #[test]
    fn presets_validate_and_round_trip_through_toml() {
        for name in PRESET_NAMES {
            let config = MatrConfig::preset(name).unwrap();
            config.validate().unwrap();
            let text = config.to_toml_string();
            assert_eq!(MatrConfig::from_toml_str(&text).unwrap(), config, "{name}");
        }
    }

    #[test]
    fn guided_matching_is_absent_unless_set_validates_and_round_trips() {
        let text = MatrConfig::tiny().to_toml_string();
        assert!(!text.contains("guided"), "absent when off");
        let mut config = MatrConfig::tiny();
        config.matching.guided = Some(GuidedMatchingConfig {
            rounds: 2,
            radius_px: 4,
            score_threshold: 0.75,
        });
        config.validate().unwrap();
        let text = config.to_toml_string();
        assert!(text.contains("[matching.guided]"), "{text}");
        assert_eq!(MatrConfig::from_toml_str(&text).unwrap(), config);
        for (from, to, field) in [
            ("rounds = 2", "rounds = 0", "matching.guided.rounds"),
            (
                "radius_px = 4",
                "radius_px = 0",
                "matching.guided.radius_px",
            ),
            (
                "score_threshold = 0.75\n\n[loss",
                "score_threshold = 1.0\n\n[loss",
                "matching.guided.score_threshold",
            ),
        ] {
            let bad = text.replacen(from, to, 1);
            assert_ne!(bad, text, "{from}");
            let msg = MatrConfig::from_toml_str(&bad).unwrap_err().to_string();
            assert!(msg.contains(field), "{msg}");
        }
    }

    #[test]
    fn center_features_is_off_unless_set_and_round_trips() {
        let text = MatrConfig::tiny().to_toml_string();
        assert!(!text.contains("center_features"), "absent when off");
        let mut config = MatrConfig::tiny();
        config.model.center_features = true;
        let text = config.to_toml_string();
        assert!(text.contains("center_features = true"), "{text}");
        assert_eq!(MatrConfig::from_toml_str(&text).unwrap(), config);
    }

    #[test]
    fn the_configs_in_the_repository_load_and_validate() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let config = MatrConfig::from_toml_file(&path).unwrap();
                config.validate().unwrap();
                seen += 1;
            }
        }
        assert!(seen >= 2, "{seen} configs in {}", dir.display());
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let mut text = MatrConfig::tiny().to_toml_string();
        text = text.replace("[model.patches]", "[model.patches]\nstrid = 3");
        let err = MatrConfig::from_toml_str(&text).unwrap_err().to_string();
        assert!(err.contains("strid"), "{err}");
    }

    #[test]
    fn illegal_widths_are_rejected() {
        let mut config = MatrConfig::tiny();
        config.model.point_backbone.init_dim = 16;
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("point_backbone.init_dim"), "{err}");
        let mut config = MatrConfig::tiny();
        config.model.patches.image_height = 100;
        assert!(config.validate().is_err());
    }
}
