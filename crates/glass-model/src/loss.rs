//! Training losses (2D3D-MATR `loss.py`, vision3d `circle_loss.py`).
//!
//! - Coarse: circle loss (γ = 40) on `D = sqrt(2 - 2 cos + 1e-8)` between ALL image nodes and
//!   ALL point nodes; positives have min overlap > 0.3 and are weighted by `sqrt(min overlap)`;
//!   negatives per [`NegativeOverlapRule`].
//! - Fine: circle loss (γ = 24) on the SQUARED L2 distance of the normalised fine features of at
//!   most 256 sampled ground-truth pixel-point pairs (an `M x M` matrix over the sampled pixels and
//!   the sampled points); positive = 3D < 3.75 cm and 2D < 8 px, negative = 3D > 10 cm or
//!   2D > 12 px.

use tch::{Kind, Tensor};

use crate::config::{CircleLossParams, CoarseLossConfig, FineLossConfig, NegativeOverlapRule};
use crate::error::{input_err, Result};
use crate::matching::PixelRows;
use crate::ops::{
    apply_transform, pairwise_distance_strict, pairwise_sq_distance, pairwise_sq_distance_unit,
};

/// Mean over the `true` entries of `mask`; 0 (still in the graph) when there is none, where the
/// reference's `loss[mask].mean()` gives NaN.
fn masked_mean(values: &Tensor, mask: &Tensor) -> Tensor {
    if mask.sum(Kind::Int64).int64_value(&[]) == 0 {
        return values.sum(Kind::Float) * 0.0;
    }
    values.masked_select(mask).mean(Kind::Float)
}

/// vision3d `circle_loss`. `feat_dists (N, M)`, masks `(N, M)` bool, `pos_scales (N, M)`:
/// the mean of the row and column losses over anchors that have at least one positive and one
/// negative. Weights are detached, as in the reference.
pub fn circle_loss(
    pos_masks: &Tensor,
    neg_masks: &Tensor,
    feat_dists: &Tensor,
    pos_scales: Option<&Tensor>,
    p: &CircleLossParams,
) -> Tensor {
    let has = |m: &Tensor, dim: i64| m.sum_dim_intlist(dim, false, Kind::Int64).gt(0);
    let row_masks = has(pos_masks, -1).logical_and(&has(neg_masks, -1));
    let col_masks = has(pos_masks, -2).logical_and(&has(neg_masks, -2));

    let not_pos = pos_masks.logical_not().to_kind(Kind::Float);
    let not_neg = neg_masks.logical_not().to_kind(Kind::Float);
    let pos_weights = (feat_dists - not_pos * 1e5 - p.positive_optimal).clamp_min(0.0);
    let pos_weights = match pos_scales {
        Some(scales) => pos_weights * scales,
        None => pos_weights,
    }
    .detach();
    let neg_weights = (-(feat_dists + not_neg * 1e5) + p.negative_optimal)
        .clamp_min(0.0)
        .detach();

    let pos_logits = (feat_dists - p.positive_margin) * p.log_scale * pos_weights;
    let neg_logits = (-feat_dists + p.negative_margin) * p.log_scale * neg_weights;
    let loss_row = (pos_logits.logsumexp([-1], false) + neg_logits.logsumexp([-1], false))
        .softplus()
        / p.log_scale;
    let loss_col = (pos_logits.logsumexp([-2], false) + neg_logits.logsumexp([-2], false))
        .softplus()
        / p.log_scale;
    (masked_mean(&loss_row, &row_masks) + masked_mean(&loss_col, &col_masks)) / 2.0
}

/// Ground-truth patch pairs with their bilateral overlap ratios (pairs absent here have overlap 0).
#[derive(Debug)]
pub struct CoarseGroundTruth {
    /// `(G)` int64 image node indices (level offsets included).
    pub img_nodes: Tensor,
    /// `(G)` int64 point node indices.
    pub pcd_nodes: Tensor,
    /// `(G)` float image-side overlap ratios.
    pub img_overlaps: Tensor,
    /// `(G)` float point-side overlap ratios.
    pub pcd_overlaps: Tensor,
}

/// The coarse loss. `img_feats (Ni, C)`, `pcd_feats (Np, C)` L2-normalised node features.
pub fn coarse_loss(
    img_feats: &Tensor,
    pcd_feats: &Tensor,
    gt: &CoarseGroundTruth,
    config: &CoarseLossConfig,
) -> Tensor {
    let feat_dists = (pairwise_sq_distance_unit(img_feats, pcd_feats) + 1e-8).sqrt();
    let index = [Some(&gt.img_nodes), Some(&gt.pcd_nodes)];
    let scatter = |values: &Tensor| {
        feat_dists
            .zeros_like()
            .index_put(&index, &values.to_kind(Kind::Float), false)
    };
    let min_overlaps = scatter(&gt.img_overlaps.minimum(&gt.pcd_overlaps));
    let pos_masks = min_overlaps.gt(config.positive_overlap);
    let pos_scales = (&min_overlaps * pos_masks.to_kind(Kind::Float)).sqrt();
    // The paper's negatives: both overlaps below the threshold, i.e. the max. The reference code
    // reads the min overlap here (`gt_node_corr_max_overlaps = gt_node_corr_min_overlaps` in
    // loss.py), which also makes pairs with one large overlap negatives; `ReferenceCode` keeps it.
    let neg_overlaps = match config.negative_rule {
        NegativeOverlapRule::Paper => scatter(&gt.img_overlaps.maximum(&gt.pcd_overlaps)),
        NegativeOverlapRule::ReferenceCode => min_overlaps.shallow_clone(),
    };
    let neg_masks = neg_overlaps.lt(config.negative_overlap);
    circle_loss(
        &pos_masks,
        &neg_masks,
        &feat_dists,
        Some(&pos_scales),
        &config.circle(),
    )
}

/// Everything the fine loss reads from one sample.
#[derive(Debug)]
pub struct FineLossInputs<'a> {
    /// `(H*W, 3)` back-projected pixels in the camera frame (m; 0 where depth is invalid).
    pub img_points: &'a Tensor,
    /// The L2-normalised fine image features by pixel index (a `(H*W, C)` table or
    /// [`crate::model::FineImageFeatures`]).
    pub img_feats: &'a dyn PixelRows,
    /// `(N0, 3)` fine points in the fragment frame.
    pub pcd_points: &'a Tensor,
    /// `(N0, 2)` float `(h, w)` projection of the fine points with the ground-truth transform.
    pub pcd_pixels: &'a Tensor,
    /// `(N0, C)` L2-normalised fine point features.
    pub pcd_feats: &'a Tensor,
    /// `(4, 4)` ground-truth cloud-to-camera transform.
    pub cloud_to_camera: &'a Tensor,
    /// Image width (for flat pixel indices).
    pub image_width: i64,
}

/// Sampled ground-truth pixel-point pairs.
#[derive(Debug)]
pub struct FinePairs {
    /// `(M, 2)` int64 `(h, w)` pixels.
    pub pixels_hw: Tensor,
    /// `(M)` int64 fine point indices.
    pub pcd_indices: Tensor,
}

impl FinePairs {
    /// The pairs `rows` of a full ground-truth list (e.g. [`sample_pair_rows`]'s choice).
    pub fn select(pixels_hw: &Tensor, pcd_indices: &Tensor, rows: &Tensor) -> Self {
        Self {
            pixels_hw: pixels_hw.index_select(0, rows),
            pcd_indices: pcd_indices.index_select(0, rows),
        }
    }
}

/// The reference's choice of the fine pairs: all of them when at most `max` exist, else `max`
/// distinct rows drawn with a ChaCha8 generator seeded by `seed` (the reference draws with numpy's
/// global generator, so the rows differ from its own; their distribution does not).
/// `(min(num, max))` int64.
pub fn sample_pair_rows(num: usize, max: usize, seed: u64, device: tch::Device) -> Tensor {
    use rand::SeedableRng;
    let rows: Vec<i64> = if num <= max {
        (0..num as i64).collect()
    } else {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        rand::seq::index::sample(&mut rng, num, max)
            .into_iter()
            .map(|i| i as i64)
            .collect()
    };
    Tensor::from_slice(&rows).to_device(device)
}

/// Fine loss and the reference's fine "recall" (rows with a positive whose nearest feature is a
/// positive). Errors when a pair's pixel lies outside the image.
pub fn fine_loss(
    inputs: &FineLossInputs,
    pairs: &FinePairs,
    config: &FineLossConfig,
) -> Result<(Tensor, Tensor)> {
    let num_pixels = inputs.img_points.size()[0];
    let flat = pairs.pixels_hw.select(1, 0) * inputs.image_width + pairs.pixels_hw.select(1, 1);
    if flat.numel() > 0 {
        let (lo, hi) = (flat.min().int64_value(&[]), flat.max().int64_value(&[]));
        if lo < 0 || hi >= num_pixels {
            return Err(input_err(format!(
                "fine ground-truth pixel index {} outside the {num_pixels}-pixel image",
                if lo < 0 { lo } else { hi }
            )));
        }
    }
    let pcd_cam = apply_transform(inputs.pcd_points, inputs.cloud_to_camera);
    let img_points = inputs.img_points.index_select(0, &flat);
    let img_pixels = pairs.pixels_hw.to_kind(Kind::Float);
    let img_feats = inputs.img_feats.rows(&flat);
    let pcd_points = pcd_cam.index_select(0, &pairs.pcd_indices);
    let pcd_pixels = inputs.pcd_pixels.index_select(0, &pairs.pcd_indices);
    let pcd_feats = inputs.pcd_feats.index_select(0, &pairs.pcd_indices);

    let dist3d = pairwise_distance_strict(&img_points, &pcd_points);
    let dist2d = pairwise_distance_strict(&img_pixels, &pcd_pixels);
    let pos_masks = dist3d
        .lt(config.positive_radius_3d)
        .logical_and(&dist2d.lt(config.positive_radius_2d));
    let neg_masks = dist3d
        .gt(config.negative_radius_3d)
        .logical_or(&dist2d.gt(config.negative_radius_2d));
    // Squared distances (pairwise_distance's default), unlike the coarse loss.
    let feat_dists = pairwise_sq_distance(&img_feats, &pcd_feats);
    let loss = circle_loss(&pos_masks, &neg_masks, &feat_dists, None, &config.circle());
    let recall = tch::no_grad(|| fine_recall(&pos_masks, &feat_dists));
    Ok((loss, recall))
}

/// Fraction of rows with a positive whose nearest column (in feature distance) is positive.
fn fine_recall(pos_masks: &Tensor, feat_dists: &Tensor) -> Tensor {
    let gt = pos_masks.to_kind(Kind::Float);
    let num_gt = gt
        .sum_dim_intlist(-1, false, None)
        .gt(0.0)
        .to_kind(Kind::Float)
        .sum(Kind::Float)
        + 1e-12;
    if feat_dists.size()[1] == 0 {
        return num_gt.zeros_like();
    }
    let nearest = feat_dists.argmin(-1, true);
    let hit = gt.gather(1, &nearest, false);
    hit.sum(Kind::Float) / num_gt
}

/// The losses of one sample.
#[derive(Debug)]
pub struct LossOutput {
    /// `coarse + fine + normal + consistency` (scalar): lambda_1 L_match + lambda_2 L_N +
    /// lambda_3 L_C, each term below already weighted.
    pub total: Tensor,
    /// Weighted coarse loss (scalar).
    pub coarse: Tensor,
    /// Weighted fine loss (scalar).
    pub fine: Tensor,
    /// Weighted normal loss L_N of GLASS's LGE (scalar; 0 when LGE is off).
    pub normal: Tensor,
    /// Weighted (and warm-up scaled) consistency loss L_C of GLASS's GDC (scalar; 0 when GDC is
    /// off or still warming up).
    pub consistency: Tensor,
    /// Fine recall (scalar, no gradient).
    pub fine_recall: Tensor,
}
