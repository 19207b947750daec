//! Inference-time matching: coarse patch pairs by mutual top-k on the L2 feature distance
//! (vision3d `SuperPointMatchingMutualTopk`), then pixel-point pairs by mutual top-k on the
//! rescaled cosine inside every matched patch pair (2D3D-MATR `model.py` step 7), deduplicated.

use tch::{Kind, Tensor};

use crate::config::{CoarseMatchingConfig, FineMatchingConfig};
use crate::layers::gather_rows;
use crate::ops::pairwise_sq_distance_unit;
use crate::patches::{ImagePatches, PointPatches};

/// vision3d `mutual_topk_select(score, k, largest, threshold, mutual)` on `(N, M)` scores:
/// entries in the top-k of their row and (mutual) / or (not mutual) of their column, optionally
/// beyond a threshold (`>` when largest, `<` otherwise). Returns `(rows, cols, scores)` in
/// row-major order. `k` is capped by the matrix sides (the reference would fail instead).
pub fn mutual_topk_select(
    score: &Tensor,
    k: i64,
    largest: bool,
    threshold: Option<f64>,
    mutual: bool,
) -> (Tensor, Tensor, Tensor) {
    let corr = topk_mask(&score.unsqueeze(0), k, largest, mutual).squeeze_dim(0);
    let corr = apply_threshold(corr, score, threshold, largest);
    let idx = corr.nonzero(); // (P, 2)
    let (rows, cols) = (idx.select(1, 0), idx.select(1, 1));
    let values = score.index(&[Some(&rows), Some(&cols)]);
    (rows, cols, values)
}

/// vision3d `batch_mutual_topk_select` on `(B, N, M)` scores, with row / column masks applied
/// AFTER the top-k (as the reference: masked entries still compete for the top-k). Returns
/// `(batch, rows, cols, scores)` in lexicographic order.
pub fn batch_mutual_topk_select(
    score: &Tensor,
    k: i64,
    row_masks: Option<&Tensor>,
    col_masks: Option<&Tensor>,
    largest: bool,
    threshold: Option<f64>,
    mutual: bool,
) -> (Tensor, Tensor, Tensor, Tensor) {
    let mut corr = topk_mask(score, k, largest, mutual);
    corr = apply_threshold(corr, score, threshold, largest);
    if let Some(rows) = row_masks {
        corr = corr.logical_and(&rows.unsqueeze(2).expand_as(score));
    }
    if let Some(cols) = col_masks {
        corr = corr.logical_and(&cols.unsqueeze(1).expand_as(score));
    }
    let idx = corr.nonzero(); // (P, 3)
    let (b, r, c) = (idx.select(1, 0), idx.select(1, 1), idx.select(1, 2));
    let values = score.index(&[Some(&b), Some(&r), Some(&c)]);
    (b, r, c, values)
}

/// `(B, N, M)` bool: in the top-k of the row and / or of the column.
fn topk_mask(score: &Tensor, k: i64, largest: bool, mutual: bool) -> Tensor {
    let size = score.size();
    let (n, m) = (size[1], size[2]);
    let zeros = score.zeros_like().to_kind(Kind::Bool);
    if n == 0 || m == 0 {
        return zeros;
    }
    let row_top = score.topk(k.min(m), 2, largest, true).1; // (B, N, k)
    let row_mask = zeros.scatter_value(2, &row_top, 1);
    let col_top = score.topk(k.min(n), 1, largest, true).1; // (B, k, M)
    let col_mask = zeros.scatter_value(1, &col_top, 1);
    if mutual {
        row_mask.logical_and(&col_mask)
    } else {
        row_mask.logical_or(&col_mask)
    }
}

fn apply_threshold(corr: Tensor, score: &Tensor, threshold: Option<f64>, largest: bool) -> Tensor {
    match threshold {
        Some(t) if largest => corr.logical_and(&score.gt(t)),
        Some(t) => corr.logical_and(&score.lt(t)),
        None => corr,
    }
}

/// Matched patch pairs.
#[derive(Debug)]
pub struct CoarseMatches {
    /// `(P)` int64 image node indices (all levels, level offsets included).
    pub img_nodes: Tensor,
    /// `(P)` int64 point node indices.
    pub pcd_nodes: Tensor,
    /// `(P)` float L2 feature distances `sqrt(2 - 2 cos + 1e-8)`.
    pub distances: Tensor,
    /// `(P)` int64 pyramid level of every image node.
    pub img_levels: Tensor,
}

/// Coarse matching on the L2-normalised node features of the valid nodes:
/// `D = sqrt(2 - 2 F_img F_pcd^T + 1e-8)`, mutual top-k smallest, keep `D <= threshold`; when
/// fewer than `min(num_correspondences, #candidates)` pass, keep the `num_correspondences`
/// smallest-distance mutual candidates instead (then ordered by distance, as `topk` returns
/// them). `img_feats (Ni, C)`, `pcd_feats (Np, C)`, masks `(Ni)`, `(Np)` bool, `img_levels (Ni)`.
pub fn coarse_matching(
    img_feats: &Tensor,
    pcd_feats: &Tensor,
    img_masks: &Tensor,
    pcd_masks: &Tensor,
    img_levels: &Tensor,
    config: &CoarseMatchingConfig,
) -> CoarseMatches {
    let img_valid = img_masks.nonzero().squeeze_dim(1);
    let pcd_valid = pcd_masks.nonzero().squeeze_dim(1);
    let src = img_feats.index_select(0, &img_valid);
    let tgt = pcd_feats.index_select(0, &pcd_valid);
    let score = (pairwise_sq_distance_unit(&src, &tgt) + 1e-8).sqrt();
    let (mut rows, mut cols, mut scores) =
        mutual_topk_select(&score, config.topk, false, None, true);

    let num = config.num_correspondences.min(scores.numel() as i64);
    let keep = scores.le(config.distance_threshold);
    if keep.sum(Kind::Int64).int64_value(&[]) < num {
        // Not enough good pairs: fall back to the best `num` mutual candidates.
        let (values, order) = scores.topk(num, 0, false, true);
        rows = rows.index_select(0, &order);
        cols = cols.index_select(0, &order);
        scores = values;
    } else {
        rows = rows.masked_select(&keep);
        cols = cols.masked_select(&keep);
        scores = scores.masked_select(&keep);
    }
    let img_nodes = img_valid.index_select(0, &rows);
    let pcd_nodes = pcd_valid.index_select(0, &cols);
    CoarseMatches {
        img_levels: img_levels.index_select(0, &img_nodes),
        img_nodes,
        pcd_nodes,
        distances: scores,
    }
}

/// Pixel-point correspondences.
#[derive(Debug)]
pub struct FineMatches {
    /// `(C)` int64 flat pixel indices `h * W + w`, ascending (deduplication sorts them).
    pub img_pixels: Tensor,
    /// `(C)` int64 fine point indices.
    pub pcd_points: Tensor,
    /// `(C)` float cosine of the two L2-normalised fine features.
    pub scores: Tensor,
}

impl FineMatches {
    /// Number of correspondences.
    pub fn len(&self) -> i64 {
        self.img_pixels.size()[0]
    }

    /// True when there is none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `(C, 2)` int64 `(h, w)` of every matched pixel for an image `width` wide.
    pub fn pixels_hw(&self, width: i64) -> Tensor {
        Tensor::stack(
            &[
                self.img_pixels.divide_scalar_mode(width, "floor"),
                self.img_pixels.remainder(width),
            ],
            1,
        )
    }
}

/// Pixel features by pixel index: a `(H*W, C)` table, or features computed where they are
/// read ([`crate::model::FineImageFeatures`]).
pub trait PixelRows: std::fmt::Debug {
    /// `pixels (*idx)` int64 -> `(*idx, C)`.
    fn rows(&self, pixels: &Tensor) -> Tensor;
}

impl PixelRows for Tensor {
    fn rows(&self, pixels: &Tensor) -> Tensor {
        gather_rows(self, pixels)
    }
}

/// Fine matching inside every coarse pair, level by level: scores `0.5 (1 + f_pix . f_pt)`
/// between the patch's pixel candidates (all used) and its points (pads masked after the
/// top-k, with zero features), mutual top-k, score > threshold; the union over levels is
/// deduplicated by `torch.unique(img * N0 + pcd)`. `img_feats (H*W, C)` and `pcd_feats (N0, C)`
/// are L2-normalised.
pub fn fine_matching(
    img_feats: &impl PixelRows,
    pcd_feats: &Tensor,
    coarse: &CoarseMatches,
    img_patches: &ImagePatches,
    pcd_patches: &PointPatches,
    config: &FineMatchingConfig,
) -> FineMatches {
    let device = pcd_feats.device();
    let num_points = pcd_feats.size()[0];
    let padded_pcd = Tensor::cat(&[pcd_feats, &pcd_feats.narrow(0, 0, 1).zeros_like()], 0);
    let mut all_img = Vec::new();
    let mut all_pcd = Vec::new();
    for (level, patches) in img_patches.levels.iter().enumerate() {
        let on_level = coarse.img_levels.eq(level as i64);
        if on_level.sum(Kind::Int64).int64_value(&[]) == 0 {
            continue;
        }
        let img_nodes = coarse.img_nodes.masked_select(&on_level) - patches.node_offset;
        let pcd_nodes = coarse.pcd_nodes.masked_select(&on_level);
        let img_idx = patches.pixel_indices.index_select(0, &img_nodes); // (P, Ki)
        let img_f = img_feats.rows(&img_idx); // (P, Ki, C)
        let pcd_idx = pcd_patches.knn_indices.index_select(0, &pcd_nodes); // (P, Kc)
        let pcd_mask = pcd_patches.knn_masks.index_select(0, &pcd_nodes);
        let pcd_f = gather_rows(&padded_pcd, &pcd_idx); // (P, Kc, C)
        let similarity = (img_f.matmul(&pcd_f.transpose(-1, -2)) + 1.0) * 0.5;
        let row_masks = img_idx.ones_like().to_kind(Kind::Bool);
        let (b, r, c, _) = batch_mutual_topk_select(
            &similarity,
            config.topk,
            Some(&row_masks),
            Some(&pcd_mask),
            true,
            Some(config.score_threshold),
            config.mutual,
        );
        all_img.push(img_idx.index(&[Some(&b), Some(&r)]));
        all_pcd.push(pcd_idx.index(&[Some(&b), Some(&c)]));
    }
    if all_img.is_empty() {
        let empty = Tensor::zeros([0], (Kind::Int64, device));
        return FineMatches {
            img_pixels: empty.shallow_clone(),
            pcd_points: empty,
            scores: Tensor::zeros([0], (Kind::Float, device)),
        };
    }
    let keys = Tensor::cat(&all_img, 0) * num_points + Tensor::cat(&all_pcd, 0);
    let (unique, _, _) = keys.internal_unique2(true, false, false);
    let img_pixels = unique.divide_scalar_mode(num_points, "floor");
    let pcd_points = unique.remainder(num_points);
    let scores = (img_feats.rows(&img_pixels) * pcd_feats.index_select(0, &pcd_points))
        .sum_dim_intlist(1, false, None);
    FineMatches {
        img_pixels,
        pcd_points,
        scores,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn t2(v: &[f32], n: i64) -> Tensor {
        Tensor::from_slice(v).view([n, -1])
    }

    #[test]
    fn mutual_top1_keeps_only_mutual_maxima() {
        // Row 0 prefers col 0, col 0 prefers row 1: not mutual. Row 1 <-> col 0 is mutual.
        let s = t2(&[0.8, 0.1, 0.9, 0.2, 0.3, 0.7], 3);
        let (r, c, v) = mutual_topk_select(&s, 1, true, None, true);
        assert_eq!(Vec::<i64>::try_from(&r).unwrap(), vec![1, 2]);
        assert_eq!(Vec::<i64>::try_from(&c).unwrap(), vec![0, 1]);
        assert_eq!(Vec::<f32>::try_from(&v).unwrap(), vec![0.9, 0.7]);
        // With a threshold above 0.8 only (1, 0) survives.
        let (r, _, _) = mutual_topk_select(&s, 1, true, Some(0.8), true);
        assert_eq!(Vec::<i64>::try_from(&r).unwrap(), vec![1]);
        // Smallest instead of largest: row minima (0,1) (1,1) (2,0), column minima (2,0) (0,1).
        let (r, c, _) = mutual_topk_select(&s, 1, false, None, true);
        assert_eq!(Vec::<i64>::try_from(&r).unwrap(), vec![0, 2]);
        assert_eq!(Vec::<i64>::try_from(&c).unwrap(), vec![1, 0]);
    }

    #[test]
    fn top2_and_union() {
        let s = t2(&[0.9, 0.8, 0.1, 0.7, 0.6, 0.5], 2);
        // Row tops (k=2): row0 {0,1}, row1 {0,1}; column tops over 2 rows keep everything.
        let (r, c, _) = mutual_topk_select(&s, 2, true, None, true);
        assert_eq!(Vec::<i64>::try_from(&r).unwrap(), vec![0, 0, 1, 1]);
        assert_eq!(Vec::<i64>::try_from(&c).unwrap(), vec![0, 1, 0, 1]);
        let (r, _, _) = mutual_topk_select(&s, 1, true, None, false);
        // Union of row maxima {(0,0),(1,0)} and column maxima {(0,0),(0,1),(1,2)}.
        assert_eq!(Vec::<i64>::try_from(&r).unwrap(), vec![0, 0, 1, 1]);
    }

    #[test]
    fn batch_masks_apply_after_topk() {
        // The masked column 1 wins row 0's top-1, so row 0 gets no pair at all.
        let s = t2(&[0.9, 0.95, 0.2, 0.1], 2).unsqueeze(0);
        let cols = Tensor::from_slice(&[true, false]).view([1, 2]);
        let (b, r, c, _) = batch_mutual_topk_select(&s, 1, None, Some(&cols), true, None, true);
        assert_eq!(b.numel(), 0, "{r:?} {c:?}");
    }

    #[test]
    fn coarse_fallback_keeps_the_best_candidates_in_distance_order() {
        // Unit features: image nodes e0, e1, (0.8, 0.6); point nodes e1, e0.
        let img = t2(&[1.0, 0.0, 0.0, 1.0, 0.8, 0.6], 3);
        let pcd = t2(&[0.0, 1.0, 1.0, 0.0], 2);
        let all = |n: i64| Tensor::ones([n], (Kind::Bool, Device::Cpu));
        let levels = Tensor::zeros([3], (Kind::Int64, Device::Cpu));
        let config = CoarseMatchingConfig {
            topk: 1,
            distance_threshold: 0.5,
            num_correspondences: 8,
        };
        let m = coarse_matching(&img, &pcd, &all(3), &all(2), &levels, &config);
        // Mutual pairs (0, 1) and (1, 0), both at distance ~0: the threshold passes both, but 2 <
        // min(8, 2) is false, so they are kept in row-major order.
        assert_eq!(Vec::<i64>::try_from(&m.img_nodes).unwrap(), vec![0, 1]);
        assert_eq!(Vec::<i64>::try_from(&m.pcd_nodes).unwrap(), vec![1, 0]);
        // A threshold nobody passes triggers the fallback, sorted by distance.
        let strict = CoarseMatchingConfig {
            distance_threshold: -1.0,
            ..config
        };
        let m = coarse_matching(&img, &pcd, &all(3), &all(2), &levels, &strict);
        assert_eq!(m.img_nodes.numel(), 2);
        // Masking image node 0 removes its pair; node 2 now wins point node 1, but at distance
        // 0.63 > 0.5, so only one pair passes and the fallback keeps both, nearest first.
        let masks = Tensor::from_slice(&[false, true, true]);
        let m = coarse_matching(&img, &pcd, &masks, &all(2), &levels, &config);
        assert_eq!(Vec::<i64>::try_from(&m.img_nodes).unwrap(), vec![1, 2]);
        assert_eq!(Vec::<i64>::try_from(&m.pcd_nodes).unwrap(), vec![0, 1]);
    }
}
