//! Positive / negative / safe masks of the circle losses (reference-2d3dmatr.md §2.3).
//!
//! **Coarse** (image nodes x point nodes, dense, every node included as in the reference):
//! positive iff min(ratio_image, ratio_point) > 0.3, weighted by sqrt(min overlap); negative iff
//! the overlap is < 0.2, where "the overlap" is, per [`NegativeRule`], both ratios (the paper,
//! default) or the min ratio (the reference code); pairs absent from the ground truth have
//! overlap 0 and are negative. The rest is safe (ignored by the loss).
//!
//! **Fine**: at most 256 pixel-point pairs are sampled (seeded, without replacement); among the
//! sampled pixels (rows) and sampled points (columns), a cell is positive iff 3D < 3.75 cm AND
//! 2D < 8 px, negative iff 3D > 10 cm OR 2D > 12 px, else safe. 3D: back-projected pixel vs
//! camera-frame point; 2D: pixel vs the point's float projection (f32 arithmetic, as the
//! reference).

use glass_geometry::{DepthMap, Intrinsics, Se3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::overlap::PatchCorrespondences;
use super::pairs::PixelPointPairs;
use super::IntrinsicsF32;
use super::{back_project_f32, check_transform, dist2_f32, dist_f32, invalid, project_hw_f32};
use crate::error::Result;

/// Which overlap makes a coarse pair negative.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NegativeRule {
    /// Both ratios below the threshold (max < 0.2): the paper's definition.
    #[default]
    BothBelow,
    /// The min ratio below the threshold: what the reference's `CoarseMatchingLoss` does (it
    /// reads `gt_node_corr_min_overlaps` for its max overlaps too), so a pair seen well from
    /// one side only is a negative.
    MinBelow,
}

/// Thresholds of the coarse masks. [`Default`] = 2D3D-MATR's with the paper's negative rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoarseMaskConfig {
    /// Positive iff min overlap > this (0.3).
    pub positive_overlap: f32,
    /// Negative iff the overlap (per `negative_rule`) < this (0.2).
    pub negative_overlap: f32,
    pub negative_rule: NegativeRule,
}

impl Default for CoarseMaskConfig {
    fn default() -> Self {
        Self {
            positive_overlap: 0.3,
            negative_overlap: 0.2,
            negative_rule: NegativeRule::BothBelow,
        }
    }
}

/// Dense coarse masks, `(num_image_nodes, num_point_nodes)` row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct CoarseMasks {
    pub num_image_nodes: usize,
    pub num_point_nodes: usize,
    /// Positive pairs.
    pub positive: Vec<bool>,
    /// Negative pairs (positive and negative are disjoint; neither = safe).
    pub negative: Vec<bool>,
    /// sqrt(min overlap) on positives, 0 elsewhere (the reference's `pos_scales`).
    pub positive_weight: Vec<f32>,
}

impl CoarseMasks {
    /// Row-major index of (image node, point node).
    #[inline]
    pub fn index(&self, image_node: usize, point_node: usize) -> usize {
        image_node * self.num_point_nodes + point_node
    }

    /// Numbers of positive, negative and safe cells.
    pub fn counts(&self) -> (usize, usize, usize) {
        let pos = self.positive.iter().filter(|&&b| b).count();
        let neg = self.negative.iter().filter(|&&b| b).count();
        (pos, neg, self.positive.len() - pos - neg)
    }
}

/// The coarse masks of the patch correspondences over all `num_image_nodes` x
/// `num_point_nodes` pairs.
///
/// Errors: a correspondence outside the node ranges, or thresholds that are not finite or
/// make positives and negatives overlap (negative > positive).
pub fn coarse_masks(
    patch_pairs: &PatchCorrespondences,
    num_image_nodes: usize,
    num_point_nodes: usize,
    config: &CoarseMaskConfig,
) -> Result<CoarseMasks> {
    let (pos_t, neg_t) = (config.positive_overlap, config.negative_overlap);
    if !(pos_t.is_finite() && neg_t.is_finite() && neg_t <= pos_t) {
        return Err(invalid(format!(
            "coarse mask thresholds: positive {pos_t}, negative {neg_t} (need finite, negative <= positive)"
        )));
    }
    let n = num_image_nodes * num_point_nodes;
    let mut masks = CoarseMasks {
        num_image_nodes,
        num_point_nodes,
        positive: vec![false; n],
        negative: vec![true; n],
        positive_weight: vec![0.0; n],
    };
    for i in 0..patch_pairs.len() {
        let (a, b) = (
            patch_pairs.image_nodes[i] as usize,
            patch_pairs.point_nodes[i] as usize,
        );
        if a >= num_image_nodes || b >= num_point_nodes {
            return Err(invalid(format!(
                "patch pair {i} ({a}, {b}) is outside {num_image_nodes} x {num_point_nodes} nodes"
            )));
        }
        let (ri, rp) = (patch_pairs.image_overlaps[i], patch_pairs.point_overlaps[i]);
        let min = ri.min(rp);
        let cell = masks.index(a, b);
        let overlap_for_negative = match config.negative_rule {
            NegativeRule::BothBelow => ri.max(rp),
            NegativeRule::MinBelow => min,
        };
        masks.negative[cell] = overlap_for_negative < neg_t;
        if min > pos_t {
            masks.positive[cell] = true;
            masks.negative[cell] = false;
            masks.positive_weight[cell] = min.sqrt();
        }
    }
    Ok(masks)
}

/// Thresholds of the fine masks. [`Default`] = 2D3D-MATR's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FineMaskConfig {
    /// Positive iff 3D < this (m; 0.0375) ...
    pub positive_radius_3d_m: f32,
    /// ... and 2D < this (px; 8).
    pub positive_radius_2d_px: f32,
    /// Negative iff 3D > this (m; 0.1) ...
    pub negative_radius_3d_m: f32,
    /// ... or 2D > this (px; 12).
    pub negative_radius_2d_px: f32,
    /// At most this many pairs are sampled (256).
    pub max_pairs: usize,
    /// Depths beyond this are invalid (m; 6).
    pub max_depth_m: f32,
}

impl Default for FineMaskConfig {
    fn default() -> Self {
        Self {
            positive_radius_3d_m: 0.0375,
            positive_radius_2d_px: 8.0,
            negative_radius_3d_m: 0.1,
            negative_radius_2d_px: 12.0,
            max_pairs: 256,
            max_depth_m: 6.0,
        }
    }
}

/// The pairs the fine loss uses: all `num_pairs` rows in order when there are at most
/// `max_pairs`, else `max_pairs` distinct rows drawn uniformly without replacement from a
/// ChaCha8 stream seeded with `seed` (the same seed gives the same rows).
pub fn sample_fine_pairs(num_pairs: usize, max_pairs: usize, seed: u64) -> Vec<usize> {
    if num_pairs <= max_pairs {
        return (0..num_pairs).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rand::seq::index::sample(&mut rng, num_pairs, max_pairs).into_vec()
}

/// Fine masks over `M` sampled pairs, `(M, M)` row-major: row = the pixel of sampled pair `r`,
/// column = the point of sampled pair `c`.
#[derive(Debug, Clone, PartialEq)]
pub struct FineMasks {
    /// `(M,)` rows of the pair list that were used.
    pub selected: Vec<usize>,
    /// `(M,)` their pixels `[u, v]`.
    pub pixels_uv: Vec<[u32; 2]>,
    /// `(M,)` their points (fine-point indices).
    pub point_indices: Vec<u32>,
    /// `(M, M)` positives.
    pub positive: Vec<bool>,
    /// `(M, M)` negatives (disjoint from positives; neither = safe).
    pub negative: Vec<bool>,
}

impl FineMasks {
    /// Number of sampled pairs `M`.
    pub fn len(&self) -> usize {
        self.selected.len()
    }

    pub fn is_empty(&self) -> bool {
        self.selected.is_empty()
    }
}

/// The fine masks of the sampled pairs `selected` (rows of `pairs`, e.g. from
/// [`sample_fine_pairs`]); `points_cloud` `(N0, 3)` in the fragment frame.
///
/// Errors: a selected row or a point index out of range, a pixel outside the depth map or
/// without valid depth, a non-finite transform.
pub fn fine_masks(
    pairs: &PixelPointPairs,
    selected: &[usize],
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    points_cloud: &[[f32; 3]],
    cloud_to_camera: &Se3,
    config: &FineMaskConfig,
) -> Result<FineMasks> {
    check_transform(cloud_to_camera)?;
    let k = IntrinsicsF32::new(intrinsics);
    let m = selected.len();
    let mut pixels_uv = Vec::with_capacity(m);
    let mut point_indices = Vec::with_capacity(m);
    let mut pixel_points = Vec::with_capacity(m);
    let mut pixel_hw = Vec::with_capacity(m);
    let mut cloud_points = Vec::with_capacity(m);
    for &row in selected {
        if row >= pairs.len() {
            return Err(invalid(format!(
                "selected pair {row} of {} pairs",
                pairs.len()
            )));
        }
        let [u, v] = pairs.pixels_uv[row];
        let (u, v) = (u as usize, v as usize);
        let j = pairs.point_indices[row];
        let z = depth
            .get(u, v)
            .filter(|&z| z <= config.max_depth_m)
            .ok_or_else(|| invalid(format!("pair {row}: pixel ({u}, {v}) has no valid depth")))?;
        let p = *points_cloud.get(j as usize).ok_or_else(|| {
            invalid(format!(
                "pair {row}: point {j} of {} points",
                points_cloud.len()
            ))
        })?;
        pixels_uv.push([u as u32, v as u32]);
        point_indices.push(j);
        pixel_points.push(back_project_f32(&k, u, v, z));
        pixel_hw.push([v as f32, u as f32]);
        cloud_points.push(p);
    }
    let camera_points = cloud_to_camera.apply_points(&cloud_points);
    let point_hw: Vec<[f32; 2]> = camera_points
        .iter()
        .map(|&p| project_hw_f32(&k, p))
        .collect();
    let mut positive = vec![false; m * m];
    let mut negative = vec![false; m * m];
    for r in 0..m {
        for c in 0..m {
            let d3 = dist_f32(pixel_points[r], camera_points[c]);
            let d2 = dist2_f32(pixel_hw[r], point_hw[c]);
            positive[r * m + c] =
                d3 < config.positive_radius_3d_m && d2 < config.positive_radius_2d_px;
            negative[r * m + c] =
                d3 > config.negative_radius_3d_m || d2 > config.negative_radius_2d_px;
        }
    }
    Ok(FineMasks {
        selected: selected.to_vec(),
        pixels_uv,
        point_indices,
        positive,
        negative,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn patch_pairs(entries: &[(u32, u32, f32, f32)]) -> PatchCorrespondences {
        PatchCorrespondences {
            image_nodes: entries.iter().map(|e| e.0).collect(),
            point_nodes: entries.iter().map(|e| e.1).collect(),
            image_overlaps: entries.iter().map(|e| e.2).collect(),
            point_overlaps: entries.iter().map(|e| e.3).collect(),
            levels: vec![0; entries.len()],
        }
    }

    #[test]
    fn coarse_thresholds_and_rules() {
        let pp = patch_pairs(&[
            (0, 0, 0.5, 0.31), // positive, weight sqrt(0.31)
            (0, 1, 0.3, 0.9),  // min = 0.3 is not > 0.3: safe under both rules
            (1, 0, 0.1, 0.5),  // paper: safe (max 0.5); reference code: negative (min 0.1)
            (1, 1, 0.19, 0.1), // negative under both
            (2, 1, 0.2, 0.25), // min 0.2 is not < 0.2: safe under both
        ]);
        let paper = coarse_masks(&pp, 3, 3, &CoarseMaskConfig::default()).unwrap();
        let code = coarse_masks(
            &pp,
            3,
            3,
            &CoarseMaskConfig {
                negative_rule: NegativeRule::MinBelow,
                ..CoarseMaskConfig::default()
            },
        )
        .unwrap();
        let cell = |m: &CoarseMasks, a, b| {
            let i = m.index(a, b);
            (m.positive[i], m.negative[i])
        };
        for m in [&paper, &code] {
            assert_eq!(cell(m, 0, 0), (true, false));
            assert!((m.positive_weight[m.index(0, 0)] - 0.31f32.sqrt()).abs() < 1e-7);
            assert_eq!(cell(m, 0, 1), (false, false));
            assert_eq!(cell(m, 1, 1), (false, true));
            assert_eq!(cell(m, 2, 1), (false, false));
            // Absent pairs are negatives.
            assert_eq!(cell(m, 2, 2), (false, true));
            assert_eq!(m.positive_weight[m.index(0, 1)], 0.0);
        }
        assert_eq!(cell(&paper, 1, 0), (false, false));
        assert_eq!(cell(&code, 1, 0), (false, true));
        assert_eq!(paper.counts(), (1, 5, 3));
        assert_eq!(code.counts(), (1, 6, 2));
        assert!(coarse_masks(&pp, 2, 3, &CoarseMaskConfig::default()).is_err());
        let crossed = CoarseMaskConfig {
            negative_overlap: 0.5,
            ..CoarseMaskConfig::default()
        };
        assert!(coarse_masks(&pp, 3, 3, &crossed).is_err());
    }

    #[test]
    fn fine_sampling_is_seeded_and_without_replacement() {
        assert_eq!(sample_fine_pairs(5, 256, 1), vec![0, 1, 2, 3, 4]);
        let a = sample_fine_pairs(1940, 256, 7);
        assert_eq!(a, sample_fine_pairs(1940, 256, 7));
        assert_ne!(a, sample_fine_pairs(1940, 256, 8));
        let mut s = a.clone();
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 256);
        assert!(s.iter().all(|&i| i < 1940));
    }

    #[test]
    fn fine_thresholds_in_3d_and_2d() {
        // A wall at 2 m; pairs whose points sit on the wall at known offsets from pixel (100, 100).
        let k = Intrinsics::KINECT_V1;
        let depth = DepthMap::from_metres(640, 480, vec![2.0; 640 * 480]).unwrap();
        let at = |u: f64, v: f64, z: f64| {
            let p = k.back_project(glass_geometry::Pixel { u, v }, z);
            [p[0] as f32, p[1] as f32, p[2] as f32]
        };
        // Pixel columns 100, 105, 110, 150 on row 100, each paired with the point under it.
        let pixels = [[100u32, 100u32], [105, 100], [110, 100], [150, 100]];
        let points = vec![
            at(100.0, 100.0, 2.0),
            at(105.0, 100.0, 2.0),
            at(110.0, 100.0, 2.0),
            at(150.0, 100.0, 2.0),
        ];
        let pairs = PixelPointPairs {
            pixels_uv: pixels.to_vec(),
            point_indices: vec![0, 1, 2, 3],
        };
        let m = fine_masks(
            &pairs,
            &[0, 1, 2, 3],
            &depth,
            &k,
            &points,
            &Se3::identity(),
            &FineMaskConfig::default(),
        )
        .unwrap();
        // 1 px = 3.42 mm at 2 m. Pixel 100 vs point 105: 5 px, 17 mm -> positive; vs point 110:
        // 10 px -> neither (not < 8, not > 12); vs point 150: 50 px, 17 cm -> negative.
        let cell = |r: usize, c: usize| (m.positive[r * 4 + c], m.negative[r * 4 + c]);
        assert_eq!(cell(0, 0), (true, false));
        assert_eq!(cell(0, 1), (true, false));
        assert_eq!(cell(0, 2), (false, false));
        assert_eq!(cell(0, 3), (false, true));
        assert_eq!(cell(3, 3), (true, false));
        // A point 5 cm behind its pixel: 2D 0 px but 3D 5 cm -> neither; 11 cm -> negative.
        let far = vec![at(100.0, 100.0, 2.05), at(100.0, 100.0, 2.11)];
        let pairs = PixelPointPairs {
            pixels_uv: vec![[100, 100], [100, 100]],
            point_indices: vec![0, 1],
        };
        let m = fine_masks(
            &pairs,
            &[0, 1],
            &depth,
            &k,
            &far,
            &Se3::identity(),
            &FineMaskConfig::default(),
        )
        .unwrap();
        assert_eq!((m.positive[0], m.negative[0]), (false, false));
        assert_eq!((m.positive[1], m.negative[1]), (false, true));
        assert!(fine_masks(
            &pairs,
            &[2],
            &depth,
            &k,
            &far,
            &Se3::identity(),
            &FineMaskConfig::default()
        )
        .is_err());
    }
}
