//! The whole 2D3D-MATR network: typed inputs in, typed outputs out, one method per stage in
//! forward order (image backbone, point backbone, transformer, image pyramid, matching) so that
//! each can be timed or tested on its own.

use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::config::MatrConfig;
use crate::error::{input_err, Result};
use crate::fusion::{image_tokens, normalized_grid, CrossModalFusion, FusedTokens};
use crate::image_backbone::{ImageBackbone, ImageFeatures};
use crate::layers::l2_normalize;
use crate::loss::{
    coarse_loss, fine_loss, CoarseGroundTruth, FineLossInputs, FinePairs, LossOutput,
};
use crate::matching::{coarse_matching, fine_matching, CoarseMatches, FineMatches};
use crate::ops::{back_project, render};
use crate::patches::{point_patches, ImagePatches, PointPatches};
use crate::point_backbone::{PointBackbone, PointFeatures, PointPyramid};
use crate::pyramid::{image_node_features, FeaturePyramid};

/// Root names of the four modules, as in the reference's state dict.
pub const MODULE_NAMES: [&str; 4] = ["img_backbone", "pcd_backbone", "transformer", "img_pyramid"];

/// One sample's network input.
#[derive(Debug)]
pub struct MatrInput {
    /// `(1, C_in, H, W)` image (see [`crate::image_backbone::image_tensor`]).
    pub image: Tensor,
    /// The fragment's graph pyramid.
    pub pyramid: PointPyramid,
}

/// Features of every stage.
#[derive(Debug)]
pub struct MatrFeatures {
    /// Image backbone maps.
    pub image: ImageFeatures,
    /// Point backbone features.
    pub points: PointFeatures,
    /// Transformer outputs.
    pub tokens: FusedTokens,
    /// Image pyramid maps `(1, d, h_l, w_l)` per level.
    pub img_levels: Vec<Tensor>,
    /// `(Ni, d)` L2-normalised image node features (levels concatenated).
    pub img_feats_c: Tensor,
    /// `(N3, d)` L2-normalised point node features.
    pub pcd_feats_c: Tensor,
    /// `(H*W, C_f)` L2-normalised fine image features.
    pub img_feats_f: Tensor,
    /// `(N0, C_f)` L2-normalised fine point features.
    pub pcd_feats_f: Tensor,
}

/// Patches and matches of one sample.
#[derive(Debug)]
pub struct MatrMatches {
    /// Image patch pyramid.
    pub img_patches: ImagePatches,
    /// Point patches of the coarse nodes.
    pub pcd_patches: PointPatches,
    /// Matched patch pairs.
    pub coarse: CoarseMatches,
    /// Pixel-point correspondences.
    pub fine: FineMatches,
}

/// Ground truth of one training sample.
#[derive(Debug)]
pub struct TrainingTargets {
    /// Patch pairs with their overlaps.
    pub coarse: CoarseGroundTruth,
    /// The sampled pixel-point pairs (at most `loss.fine.max_correspondences`).
    pub fine_pairs: FinePairs,
    /// `(H, W)` depth in mm (float), for the back-projected pixels.
    pub depth_mm: Tensor,
    /// `(3, 3)` camera intrinsics.
    pub intrinsics: Tensor,
    /// `(4, 4)` cloud-to-camera transform.
    pub cloud_to_camera: Tensor,
}

/// Parameter counts per module.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParameterCounts {
    /// `(module, trainable parameters)` in [`MODULE_NAMES`] order.
    pub modules: Vec<(String, i64)>,
    /// All trainable parameters (buffers such as the kernel points excluded).
    pub total: i64,
    /// Parameters of the KPConv layers themselves (kernel weights and biases).
    pub kpconv: i64,
}

impl ParameterCounts {
    /// Total without the KPConv layers (the paper's 28.2 M for 2D3D-MATR).
    pub fn total_without_kpconv(&self) -> i64 {
        self.total - self.kpconv
    }
}

/// depth beyond this is invalid (m), as the reference's `back_project(depth_limit=6.0)`.
pub const DEPTH_LIMIT_M: f64 = 6.0;

/// The 2D3D-MATR network.
#[derive(Debug)]
pub struct Matr {
    config: MatrConfig,
    vs: VarStore,
    img_backbone: ImageBackbone,
    pcd_backbone: PointBackbone,
    transformer: CrossModalFusion,
    img_pyramid: FeaturePyramid,
}

impl Matr {
    /// A freshly initialised model (PyTorch's default distributions, drawn from a ChaCha8
    /// generator seeded with `seed`: the same seed gives the same weights). Errors on an invalid
    /// config.
    pub fn new(config: &MatrConfig, device: Device, seed: u64) -> Result<Self> {
        config.validate()?;
        crate::layers::init::seed(seed);
        let vs = VarStore::new(device);
        let root = vs.root();
        let m = &config.model;
        let img_backbone = ImageBackbone::new(&(&root / MODULE_NAMES[0]), &m.image_backbone)?;
        let pcd_backbone = PointBackbone::new(&(&root / MODULE_NAMES[1]), &m.point_backbone)?;
        let transformer = CrossModalFusion::new(
            &(&root / MODULE_NAMES[2]),
            &m.transformer,
            4 * m.image_backbone.init_dim,
            m.point_backbone.coarse_dim(),
        );
        let img_pyramid = FeaturePyramid::new(
            &(&root / MODULE_NAMES[3]),
            m.transformer.output_dim,
            m.patches.num_levels,
        )?;
        Ok(Self {
            config: config.clone(),
            vs,
            img_backbone,
            pcd_backbone,
            transformer,
            img_pyramid,
        })
    }

    /// The config the model was built with.
    pub fn config(&self) -> &MatrConfig {
        &self.config
    }

    /// The weights.
    pub fn var_store(&self) -> &VarStore {
        &self.vs
    }

    /// The weights, mutably (optimisers, loading).
    pub fn var_store_mut(&mut self) -> &mut VarStore {
        &mut self.vs
    }

    /// Device of the weights.
    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// Trainable parameters per module, in total, and of the KPConv layers.
    pub fn parameter_counts(&self) -> ParameterCounts {
        let vars = self.vs.variables();
        let trainable: Vec<(&String, i64)> = vars
            .iter()
            .filter(|(_, t)| t.requires_grad())
            .map(|(n, t)| (n, t.numel() as i64))
            .collect();
        let modules = MODULE_NAMES
            .iter()
            .map(|m| {
                let prefix = format!("{m}.");
                let n = trainable
                    .iter()
                    .filter(|(name, _)| name.starts_with(&prefix))
                    .map(|(_, c)| c)
                    .sum();
                (m.to_string(), n)
            })
            .collect();
        // A KPConv layer is the module that owns a `kernel_points` buffer.
        let kpconv_prefixes: Vec<String> = vars
            .keys()
            .filter_map(|n| n.strip_suffix("kernel_points").map(str::to_string))
            .collect();
        let kpconv = trainable
            .iter()
            .filter(|(name, _)| {
                kpconv_prefixes.iter().any(|p| {
                    name.strip_prefix(p.as_str())
                        .is_some_and(|rest| !rest.contains('.'))
                })
            })
            .map(|(_, c)| c)
            .sum();
        ParameterCounts {
            modules,
            total: trainable.iter().map(|(_, c)| c).sum(),
            kpconv,
        }
    }

    /// Stage 1: the image backbone. `image (1, C_in, H, W)` of the config's size.
    pub fn image_stage(&self, image: &Tensor) -> Result<ImageFeatures> {
        let p = &self.config.model.patches;
        let s = image.size();
        if s.len() != 4 || s[2] != p.image_height || s[3] != p.image_width {
            return Err(input_err(format!(
                "image must be (1, C, {}, {}) for this config, found {s:?}",
                p.image_height, p.image_width
            )));
        }
        self.img_backbone.forward(image)
    }

    /// Stage 2: the point backbone on all-ones input features.
    pub fn point_stage(&self, pyramid: &PointPyramid) -> Result<PointFeatures> {
        let input_dim = self.config.model.point_backbone.input_dim;
        let ones = Tensor::ones([pyramid.len(0), input_dim], (Kind::Float, self.device()));
        self.pcd_backbone.forward(&ones, pyramid)
    }

    /// Stage 3: image tokens from the coarse map, point tokens from stage 3, the transformer.
    pub fn transformer_stage(
        &self,
        image: &ImageFeatures,
        points: &PointFeatures,
        pyramid: &PointPyramid,
    ) -> Result<FusedTokens> {
        let (gh, gw) = self.config.model.patches.grid(0);
        let img_tokens = image_tokens(&image.coarse, gh, gw); // (1, gh*gw, 4c)
        let img_pixels = normalized_grid(gh, gw, self.device()).unsqueeze(0); // (1, gh*gw, 2)
        self.fuse(
            &img_tokens,
            &img_pixels,
            &points.coarse.unsqueeze(0),
            &pyramid.points[3].unsqueeze(0),
        )
    }

    /// The transformer alone: `img_tokens (1, Ni, 4c)`, `img_pixels (1, Ni, 2)` (normalised grid),
    /// `pcd_tokens (1, N3, 16c)`, `pcd_points (1, N3, 3)`.
    pub fn fuse(
        &self,
        img_tokens: &Tensor,
        img_pixels: &Tensor,
        pcd_tokens: &Tensor,
        pcd_points: &Tensor,
    ) -> Result<FusedTokens> {
        self.transformer
            .forward(img_tokens, img_pixels, pcd_tokens, pcd_points)
    }

    /// Stage 4: the image pyramid over the fused tokens; returns the level maps and the
    /// L2-normalised node features `(Ni, d)` and `(N3, d)`.
    pub fn pyramid_stage(&self, tokens: &FusedTokens) -> (Vec<Tensor>, Tensor, Tensor) {
        let (gh, gw) = self.config.model.patches.grid(0);
        let d = tokens.img.size()[2];
        let map = tokens.img.transpose(1, 2).contiguous().view([1, d, gh, gw]);
        let levels = self.img_pyramid.forward(&map);
        let img_feats_c = image_node_features(&levels);
        let pcd_feats_c = l2_normalize(&tokens.pcd.squeeze_dim(0), 1);
        (levels, img_feats_c, pcd_feats_c)
    }

    /// Stages 1-4 and the normalised fine features.
    pub fn features(&self, input: &MatrInput) -> Result<MatrFeatures> {
        let image = self.image_stage(&input.image)?;
        let points = self.point_stage(&input.pyramid)?;
        let tokens = self.transformer_stage(&image, &points, &input.pyramid)?;
        let (img_levels, img_feats_c, pcd_feats_c) = self.pyramid_stage(&tokens);
        let c = image.fine.size()[1];
        let img_feats_f = l2_normalize(&image.fine.squeeze_dim(0).view([c, -1]).transpose(0, 1), 1);
        let pcd_feats_f = l2_normalize(&points.fine, 1);
        Ok(MatrFeatures {
            image,
            points,
            tokens,
            img_levels,
            img_feats_c,
            pcd_feats_c,
            img_feats_f,
            pcd_feats_f,
        })
    }

    /// Stage 5: patches, coarse and fine matching. `valid_pixels (H*W)` bool marks pixels with
    /// depth; `None` (inference) makes every image patch valid.
    pub fn matching_stage(
        &self,
        features: &MatrFeatures,
        pyramid: &PointPyramid,
        valid_pixels: Option<&Tensor>,
    ) -> Result<MatrMatches> {
        let p = &self.config.model.patches;
        let img_patches = ImagePatches::new(p, valid_pixels, self.device())?;
        let pcd_patches = point_patches(
            &pyramid.points[0],
            &pyramid.points[3],
            p.pcd_num_points_in_patch,
            p.pcd_min_node_size,
        )?;
        let coarse = coarse_matching(
            &features.img_feats_c,
            &features.pcd_feats_c,
            &img_patches.node_masks,
            &pcd_patches.node_masks,
            &img_patches.node_levels,
            &self.config.matching.coarse,
        );
        let fine = fine_matching(
            &features.img_feats_f,
            &features.pcd_feats_f,
            &coarse,
            &img_patches,
            &pcd_patches,
            &self.config.matching.fine,
        );
        Ok(MatrMatches {
            img_patches,
            pcd_patches,
            coarse,
            fine,
        })
    }

    /// Inference: features then matches, without gradients.
    pub fn forward(&self, input: &MatrInput) -> Result<(MatrFeatures, MatrMatches)> {
        tch::no_grad(|| {
            let features = self.features(input)?;
            let matches = self.matching_stage(&features, &input.pyramid, None)?;
            Ok((features, matches))
        })
    }

    /// The training losses of one sample from its features.
    pub fn loss(
        &self,
        features: &MatrFeatures,
        pyramid: &PointPyramid,
        targets: &TrainingTargets,
    ) -> Result<LossOutput> {
        let lc = &self.config.loss;
        let coarse = coarse_loss(
            &features.img_feats_c,
            &features.pcd_feats_c,
            &targets.coarse,
            &lc.coarse,
        );
        let (img_points, _) = back_project(&targets.depth_mm, &targets.intrinsics, DEPTH_LIMIT_M);
        let pcd_points = &pyramid.points[0];
        let pcd_pixels = render(pcd_points, &targets.intrinsics, &targets.cloud_to_camera);
        let inputs = FineLossInputs {
            img_points: &img_points,
            img_feats: &features.img_feats_f,
            pcd_points,
            pcd_pixels: &pcd_pixels,
            pcd_feats: &features.pcd_feats_f,
            cloud_to_camera: &targets.cloud_to_camera,
            image_width: self.config.model.patches.image_width,
        };
        let (fine, fine_recall) = fine_loss(&inputs, &targets.fine_pairs, &lc.fine)?;
        let coarse = coarse * lc.coarse.weight;
        let fine = fine * lc.fine.weight;
        Ok(LossOutput {
            total: &coarse + &fine,
            coarse,
            fine,
            fine_recall,
        })
    }
}
