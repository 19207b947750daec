//! The pair of the 2D3D-MATR reference fixtures (`shared/data/reference/matr-small`, made by the
//! public PyTorch code) as network input and training targets, and the reference's evaluation of
//! a forward on it: the columns of `matr-small-train`'s one-pair learning curves. The parity
//! tests and `glass train --overfit-fixture` read the fixture through this module only.
//!
//! Layout of a matr-small folder (see its README): `model_state_dict.safetensors` (the weights),
//! `in_*.npy` (image, depth, intrinsics, transform, the graph pyramid), `gt_*.npy` (pixel-point
//! pairs and patch pairs with their overlaps).

use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

use crate::checkpoint::load_reference_state_dict;
use crate::config::{MatrConfig, NegativeOverlapRule};
use crate::error::{input_err, ModelError, Result};
use crate::loss::{CoarseGroundTruth, FinePairs};
use crate::model::{Matr, MatrInput, TrainingTargets, DEPTH_LIMIT_M};
use crate::ops::{apply_transform, back_project};
use crate::point_backbone::PointPyramid;

/// Fine inlier radius of the reference's `EvalFunction` (m).
pub const FINE_INLIER_RADIUS_M: f64 = 0.05;
/// The code's PIR counts a patch pair as correct above this min overlap.
pub const CODE_PIR_MIN_OVERLAP: f64 = 0.3;

/// The fixture's config: `paper-7scenes` at the reduced widths of its
/// `manifest.config_differences_from_full`, its neighbour limits, and the reference code's
/// negative rule of the coarse loss (its fixtures were made with it).
pub fn matr_small_config() -> MatrConfig {
    let mut c = MatrConfig::paper_7scenes();
    c.model.image_backbone.init_dim = 16;
    c.model.image_backbone.output_dim = 16;
    c.model.point_backbone.init_dim = 32;
    c.model.point_backbone.output_dim = 16;
    c.model.point_backbone.neighbour_limits = Some(vec![5, 11, 20, 25]);
    c.model.transformer.hidden_dim = 32;
    c.model.transformer.output_dim = 32;
    c.loss.coarse.negative_rule = NegativeOverlapRule::ReferenceCode;
    c
}

/// The fixture's weights in a model of [`matr_small_config`].
pub fn load_matr_small_model(dir: &Path, device: Device) -> Result<Matr> {
    let path = dir.join("model_state_dict.safetensors");
    load_reference_state_dict(&path, &matr_small_config(), device)
}

/// Reads `dir/name.npy` onto `device`; errors name the file.
pub fn read_npy(dir: &Path, name: &str, device: Device) -> Result<Tensor> {
    let path = dir.join(format!("{name}.npy"));
    if !path.is_file() {
        return Err(fixture_err(&path, "missing"));
    }
    Tensor::read_npy(&path)
        .map(|t| t.to_device(device))
        .map_err(|e| fixture_err(&path, e.to_string()))
}

fn fixture_err(path: &Path, reason: impl Into<String>) -> ModelError {
    ModelError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The fixture pair: input and every target but the sampled fine pairs.
#[derive(Debug)]
pub struct ReferencePair {
    /// The folder it was read from.
    pub dir: PathBuf,
    /// `(1, 1, H, W)` grey image and the graph pyramid.
    pub input: MatrInput,
    /// Patch pairs with both overlaps.
    pub coarse: CoarseGroundTruth,
    /// `(G, 2)` int64 `(h, w)` of the ground-truth pixel-point pairs.
    pub gt_pixels_hw: Tensor,
    /// `(G)` int64 fine point index of every pair.
    pub gt_pcd_indices: Tensor,
    /// `(H, W)` depth in mm.
    pub depth_mm: Tensor,
    /// `(3, 3)`.
    pub intrinsics: Tensor,
    /// `(4, 4)` cloud-to-camera.
    pub cloud_to_camera: Tensor,
}

impl ReferencePair {
    /// Reads a matr-small folder.
    pub fn load(dir: &Path, device: Device) -> Result<Self> {
        let npy = |name: &str| read_npy(dir, name, device);
        let pyramid = PointPyramid::new(
            (0..4)
                .map(|i| npy(&format!("in_points_{i}")))
                .collect::<Result<_>>()?,
            (0..4)
                .map(|i| npy(&format!("in_neighbors_{i}")))
                .collect::<Result<_>>()?,
            (0..3)
                .map(|i| npy(&format!("in_subsampling_{i}")))
                .collect::<Result<_>>()?,
            (0..3)
                .map(|i| npy(&format!("in_upsampling_{i}")))
                .collect::<Result<_>>()?,
        )?;
        let image = npy("in_image")?; // (1, H, W)
        if image.dim() != 3 {
            return Err(fixture_err(
                &dir.join("in_image.npy"),
                format!("expected (1, H, W), found {:?}", image.size()),
            ));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            input: MatrInput {
                image: image.unsqueeze(1),
                pyramid,
            },
            coarse: CoarseGroundTruth {
                img_nodes: npy("gt_img_node_corr_indices")?,
                pcd_nodes: npy("gt_pcd_node_corr_indices")?,
                img_overlaps: npy("gt_img_node_corr_overlaps")?,
                pcd_overlaps: npy("gt_pcd_node_corr_overlaps")?,
            },
            gt_pixels_hw: npy("gt_img_corr_pixels")?,
            gt_pcd_indices: npy("gt_pcd_corr_indices")?,
            depth_mm: npy("in_depth")?.squeeze_dim(0),
            intrinsics: npy("in_intrinsics")?,
            cloud_to_camera: npy("in_transform")?,
        })
    }

    /// Number of ground-truth pixel-point pairs (the rows a fine-loss sample indexes).
    pub fn num_gt_pairs(&self) -> i64 {
        self.gt_pcd_indices.size()[0]
    }

    /// The training targets with the fine loss on the ground-truth pairs `rows` `(M)` int64
    /// (the reference's `np.random.choice` draw of that step).
    pub fn targets(&self, rows: &Tensor) -> Result<TrainingTargets> {
        let n = self.num_gt_pairs();
        if rows.numel() > 0 {
            let (lo, hi) = (rows.min().int64_value(&[]), rows.max().int64_value(&[]));
            if lo < 0 || hi >= n {
                return Err(input_err(format!(
                    "fine-loss row {} outside the {n} ground-truth pairs",
                    if lo < 0 { lo } else { hi }
                )));
            }
        }
        let shallow = |t: &Tensor| t.shallow_clone();
        Ok(TrainingTargets {
            coarse: CoarseGroundTruth {
                img_nodes: shallow(&self.coarse.img_nodes),
                pcd_nodes: shallow(&self.coarse.pcd_nodes),
                img_overlaps: shallow(&self.coarse.img_overlaps),
                pcd_overlaps: shallow(&self.coarse.pcd_overlaps),
            },
            fine_pairs: FinePairs::select(&self.gt_pixels_hw, &self.gt_pcd_indices, rows),
            depth_mm: shallow(&self.depth_mm),
            intrinsics: shallow(&self.intrinsics),
            cloud_to_camera: shallow(&self.cloud_to_camera),
            normal_labels: None,
        })
    }

    /// The reference's evaluation forward (eval mode, no gradient, patch masks from the depth)
    /// scored as its overfit CSVs score it.
    pub fn evaluate(&self, model: &Matr) -> Result<OnePairEval> {
        tch::no_grad(|| {
            let (img_points, valid) = back_project(&self.depth_mm, &self.intrinsics, DEPTH_LIMIT_M);
            let features = model.features(&self.input)?;
            let matches = model.matching_stage(&features, &self.input.pyramid, Some(&valid))?;
            let coarse = &matches.coarse;

            // Dense (Ni, Np) tables of the ground-truth list and its min overlap.
            let ni = features.img_feats_c.size()[0];
            let np = features.pcd_feats_c.size()[0];
            let opts = (Kind::Float, self.depth_mm.device());
            let index = [Some(&self.coarse.img_nodes), Some(&self.coarse.pcd_nodes)];
            let min_overlap = Tensor::zeros([ni, np], opts).index_put(
                &index,
                &self.coarse.img_overlaps.minimum(&self.coarse.pcd_overlaps),
                false,
            );
            let in_list = Tensor::zeros([ni, np], opts).index_put(
                &index,
                &self.coarse.img_overlaps.ones_like(),
                false,
            );
            let picked = [Some(&coarse.img_nodes), Some(&coarse.pcd_nodes)];
            let num_coarse = coarse.img_nodes.size()[0];
            let mean_or_zero = |hits: Tensor, n: i64| {
                if n == 0 {
                    0.0
                } else {
                    hits.to_kind(Kind::Double)
                        .sum(Kind::Double)
                        .double_value(&[])
                        / n as f64
                }
            };
            let pir_overlap_gt0 = mean_or_zero(in_list.index(&picked).gt(0.5), num_coarse);
            let pir_code = mean_or_zero(
                min_overlap.index(&picked).gt(CODE_PIR_MIN_OVERLAP),
                num_coarse,
            );

            // Fine inliers among the correspondences whose pixel has depth.
            let fine = &matches.fine;
            let with_depth = valid.index_select(0, &fine.img_pixels);
            let pixel_points = img_points.index_select(0, &fine.img_pixels);
            let cloud_points = apply_transform(
                &self.input.pyramid.points[0].index_select(0, &fine.pcd_points),
                &self.cloud_to_camera,
            );
            let inlier = (cloud_points - pixel_points)
                .linalg_norm(2.0, [-1i64].as_slice(), false, None::<Kind>)
                .lt(FINE_INLIER_RADIUS_M)
                .logical_and(&with_depth);
            let num_with_depth = with_depth.sum(Kind::Int64).int64_value(&[]);
            Ok(OnePairEval {
                num_coarse,
                pir_overlap_gt0,
                pir_code,
                num_fine: fine.len(),
                fine_ir: mean_or_zero(inlier, num_with_depth),
            })
        })
    }
}

/// The evaluation columns of `matr-small-train`'s overfit CSVs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnePairEval {
    /// Coarse matches (`eval_num_coarse`).
    pub num_coarse: i64,
    /// Fraction of them in the ground-truth list, both overlaps > 0 (`eval_PIR_overlap_gt0`,
    /// eval.py's PIR).
    pub pir_overlap_gt0: f64,
    /// Fraction with min overlap > 0.3 (`eval_PIR_code_overlap_gt0p3`, the code's
    /// `EvalFunction`).
    pub pir_code: f64,
    /// Fine correspondences (`eval_num_fine`).
    pub num_fine: i64,
    /// Fine inlier ratio at 5 cm among those whose pixel has depth (`eval_fine_IR_5cm`).
    pub fine_ir: f64,
}
