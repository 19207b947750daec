//! Parity of the ground truth with the public 2D3D-MATR code on the matr-small fixture
//! (shared/data/reference/matr-small: one synthetic 480x640 scene, 3000 fine points, 401 nodes).
//!
//! From `in_depth` (mm, f32), `in_intrinsics`, `in_transform` (cloud_to_image), `in_points_0`
//! (fine points) and `in_points_3` (nodes) we recompute:
//! - the pixel-point pairs of the dataset's `get_2d3d_correspondences_mutual`
//!   (`gt_img_corr_pixels` (h, w), `gt_pcd_corr_indices`);
//! - the patch correspondences of `get_2d3d_node_correspondences` over the 3 levels
//!   (`gt_img_node_corr_indices`, `gt_pcd_node_corr_indices`, both overlaps, levels);
//! - the patch masks and node sizes (`img_node_masks`, `pcd_node_masks`, `pcd_node_sizes`) and
//!   the point patches of the matched nodes (`matched_pcd_node_knn_indices`).
//!
//! The reference's pixel-point pairs were made with vision3d's numpy `back_project`, which
//! computes the row as `v = flat_index / width` (true division, so `v = row + column / 640`).
//! That quirk is reproduced by `RowConvention::ReferenceTrueDivision`; the test also reports how
//! many pairs the correct integer rows change. The patch ground truth is computed by the torch
//! code, whose back-projection uses integer rows.
//!
//! Results: the 1940 pixel-point pairs are identical (same list, same order) with the quirk
//! switched on; with integer rows 658 of them change (634 keep their point and move their pixel
//! by one row). The 2415 patch correspondences are identical (same pairs, same order, levels),
//! with both overlap ratios bit-equal; patch masks and node sizes are identical. The point
//! patches of the 52 matched nodes hold the same points, in the same order except one near tie
//! (node 393, explained where it is checked).

use std::collections::BTreeSet;

use glass_data::gt::{self, GtConfig, PixelPointPairs, RowConvention};
use glass_geometry::{DepthMap, Intrinsics, Se3};
use glass_testkit::{matr_small_dir, read_npy, read_points_npy};
use nalgebra::{Matrix3, Rotation3, Vector3};

struct Fixture {
    depth: DepthMap,
    intrinsics: Intrinsics,
    cloud_to_camera: Se3,
    points: Vec<[f32; 3]>,
    nodes: Vec<[f32; 3]>,
}

fn fixture() -> Fixture {
    let dir = matr_small_dir();
    let depth_mm = read_npy::<f32>(dir.join("in_depth.npy"));
    assert_eq!(depth_mm.shape(), &[1, 480, 640]);
    // z = depth / 1000 in f32, as the reference (f64 division then rounding to f32 is the same
    // correctly rounded value).
    let depth_m: Vec<f32> = depth_mm
        .iter()
        .map(|&mm| (f64::from(mm) / 1000.0) as f32)
        .collect();
    let depth = DepthMap::from_metres(640, 480, depth_m).unwrap();
    let k = read_npy::<f32>(dir.join("in_intrinsics.npy"));
    let k = |r: usize, c: usize| f64::from(k[[r, c]]);
    let intrinsics = Intrinsics::new(k(0, 0), k(1, 1), k(0, 2), k(1, 2)).unwrap();
    let t = read_npy::<f32>(dir.join("in_transform.npy"));
    let t = |r: usize, c: usize| f64::from(t[[r, c]]);
    // The f32 matrix as given (no re-orthonormalisation: parity needs the reference's numbers).
    let rotation = Matrix3::from_fn(t);
    let cloud_to_camera = Se3::new(
        Rotation3::from_matrix_unchecked(rotation),
        Vector3::new(t(0, 3), t(1, 3), t(2, 3)),
    );
    Fixture {
        depth,
        intrinsics,
        cloud_to_camera,
        points: read_points_npy(dir.join("in_points_0.npy")),
        nodes: read_points_npy(dir.join("in_points_3.npy")),
    }
}

/// The reference's squared distance: torch `pairwise_distance` in f32, x² - 2 x.y + y², with
/// the dot product as fused multiply-adds (as the BLAS kernel computes it).
fn reference_sq_dist(x: [f32; 3], y: [f32; 3]) -> f32 {
    let x2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    let y2 = y[0] * y[0] + y[1] * y[1] + y[2] * y[2];
    let xy = x[2].mul_add(y[2], x[1].mul_add(y[1], x[0] * y[0]));
    (x2 - 2.0 * xy + y2).max(0.0)
}

/// (h, w, point index) triples.
fn triples(pairs: &PixelPointPairs) -> BTreeSet<(u32, u32, u32)> {
    pairs
        .pixels_hw()
        .iter()
        .zip(&pairs.point_indices)
        .map(|(&[h, w], &j)| (h, w, j))
        .collect()
}

#[test]
fn pixel_point_pairs_equal_the_reference() {
    let f = fixture();
    let dir = matr_small_dir();
    let pixels_hw = read_npy::<i64>(dir.join("gt_img_corr_pixels.npy"));
    let indices = read_npy::<i64>(dir.join("gt_pcd_corr_indices.npy"));
    let want: Vec<(u32, u32, u32)> = (0..indices.len())
        .map(|i| {
            (
                pixels_hw[[i, 0]] as u32,
                pixels_hw[[i, 1]] as u32,
                indices[[i]] as u32,
            )
        })
        .collect();
    assert_eq!(want.len(), 1940);

    let quirk = GtConfig {
        row_convention: RowConvention::ReferenceTrueDivision,
        ..GtConfig::default()
    };
    let start = std::time::Instant::now();
    let pairs = gt::pixel_point_pairs(
        &f.depth,
        &f.intrinsics,
        &f.points,
        &f.cloud_to_camera,
        &quirk,
    )
    .unwrap();
    let seconds = start.elapsed().as_secs_f64();
    // Exactly the same list: same pairs, same order (by flat pixel index).
    let got: Vec<(u32, u32, u32)> = pairs
        .pixels_hw()
        .iter()
        .zip(&pairs.point_indices)
        .map(|(&[h, w], &j)| (h, w, j))
        .collect();
    assert_eq!(got, want);

    // The correct integer rows: how much the quirk matters.
    let integer = gt::pixel_point_pairs(
        &f.depth,
        &f.intrinsics,
        &f.points,
        &f.cloud_to_camera,
        &GtConfig::default(),
    )
    .unwrap();
    let (a, b) = (triples(&pairs), triples(&integer));
    let only_quirk: Vec<_> = a.difference(&b).copied().collect();
    let only_integer = b.difference(&a).count();
    // Of the pairs that differ, how many keep their point and move their pixel by one row
    // (the quirk moves back-projected points down by column / 640 of a pixel)?
    let integer_pixel_of: std::collections::HashMap<u32, (u32, u32)> =
        b.iter().map(|&(h, w, j)| (j, (h, w))).collect();
    let one_row_up = only_quirk
        .iter()
        .filter(|&&(h, w, j)| integer_pixel_of.get(&j) == Some(&(h + 1, w)))
        .count();
    eprintln!(
        "matr-small pixel-point pairs: {} with the reference's rows v = idx / width (equal to \
         the reference), {} with integer rows; {} pairs only with the quirk ({one_row_up} of \
         them: the same point with the pixel one row above its integer-row pixel), {only_integer} only \
         with integer rows; {seconds:.3} s",
        pairs.len(),
        integer.len(),
        only_quirk.len()
    );
    assert!(!only_quirk.is_empty(), "the quirk changes pairs");
}

#[test]
fn patch_correspondences_masks_and_sizes_equal_the_reference() {
    let f = fixture();
    let dir = matr_small_dir();
    let start = std::time::Instant::now();
    let truth = gt::compute(
        &f.depth,
        &f.intrinsics,
        &f.points,
        &f.nodes,
        &f.cloud_to_camera,
        &GtConfig::default(),
    )
    .unwrap();
    let seconds = start.elapsed().as_secs_f64();

    // Patch validity and node sizes.
    let img_masks = read_npy::<bool>(dir.join("img_node_masks.npy"));
    assert_eq!(
        truth.image_patches.masks,
        img_masks.iter().copied().collect::<Vec<_>>()
    );
    let pcd_masks = read_npy::<bool>(dir.join("pcd_node_masks.npy"));
    assert_eq!(
        truth.point_patches.masks,
        pcd_masks.iter().copied().collect::<Vec<_>>()
    );
    let sizes = read_npy::<i64>(dir.join("pcd_node_sizes.npy"));
    let sizes: Vec<u32> = sizes.iter().map(|&s| s as u32).collect();
    assert_eq!(truth.point_patches.sizes, sizes);

    // Point patches of the matched nodes: (52, 23) rows, nearest first, padded with N0. Same
    // points in every row; same order in all rows but one (node 393), where two points are
    // 13.7800 mm and 13.7801 mm from the node (squared distances 1.898875e-4 and 1.898906e-4
    // m², 3e-9 m² apart). We sort by exact distance; the reference sorts by its f32
    // `pairwise_distance` expansion x² - 2 x.y + y², whose rounding error (~1e-6 m² at |x| = 3 m)
    // swaps such near ties. Sorting by that expansion, with the dot product accumulated in fused
    // multiply-adds as the BLAS kernel does, reproduces all 52 rows: checked below.
    let ids = read_npy::<i64>(dir.join("matched_pcd_node_ids.npy"));
    let knn = read_npy::<i64>(dir.join("matched_pcd_node_knn_indices.npy"));
    assert_eq!(ids.len(), 52);
    assert_eq!(knn.shape()[1], truth.point_patches.width);
    let pp = &truth.point_patches;
    let mut reordered = Vec::new();
    for (r, &node) in ids.iter().enumerate() {
        let node = node as usize;
        let want: Vec<u32> = (0..knn.shape()[1]).map(|c| knn[[r, c]] as u32).collect();
        let got = &pp.indices[node * pp.width..(node + 1) * pp.width];
        let as_set = |v: &[u32]| v.iter().copied().collect::<BTreeSet<u32>>();
        assert_eq!(
            as_set(got),
            as_set(&want),
            "points of the patch of node {node}"
        );
        if got != &want[..] {
            reordered.push(node);
        }
        let c = f.nodes[node];
        let mut by_expansion: Vec<u32> = got.iter().copied().filter(|&j| j < 3000).collect();
        by_expansion.sort_by(|&a, &b| {
            reference_sq_dist(c, f.points[a as usize])
                .total_cmp(&reference_sq_dist(c, f.points[b as usize]))
        });
        assert_eq!(
            &by_expansion[..],
            &want[..by_expansion.len()],
            "node {node}"
        );
    }
    assert_eq!(reordered, vec![393]);

    // Patch correspondences: same pairs in the same order, overlaps within 1e-6.
    let img = read_npy::<i64>(dir.join("gt_img_node_corr_indices.npy"));
    let pcd = read_npy::<i64>(dir.join("gt_pcd_node_corr_indices.npy"));
    let img_ov = read_npy::<f32>(dir.join("gt_img_node_corr_overlaps.npy"));
    let pcd_ov = read_npy::<f32>(dir.join("gt_pcd_node_corr_overlaps.npy"));
    let levels = read_npy::<i64>(dir.join("gt_img_node_corr_levels.npy"));
    let c = &truth.patch_pairs;
    let want: Vec<(u32, u32, u8)> = (0..img.len())
        .map(|i| (img[[i]] as u32, pcd[[i]] as u32, levels[[i]] as u8))
        .collect();
    let got: Vec<(u32, u32, u8)> = (0..c.len())
        .map(|i| (c.image_nodes[i], c.point_nodes[i], c.levels[i]))
        .collect();
    assert_eq!(want.len(), 2415);
    assert_eq!(got, want);
    let mut max_diff = 0.0f32;
    for i in 0..c.len() {
        max_diff = max_diff
            .max((c.image_overlaps[i] - img_ov[[i]]).abs())
            .max((c.point_overlaps[i] - pcd_ov[[i]]).abs());
        assert!(
            (c.image_overlaps[i] - img_ov[[i]]).abs() <= 1e-6
                && (c.point_overlaps[i] - pcd_ov[[i]]).abs() <= 1e-6,
            "pair {i} {:?}: ours ({}, {}), reference ({}, {})",
            want[i],
            c.image_overlaps[i],
            c.point_overlaps[i],
            img_ov[[i]],
            pcd_ov[[i]]
        );
    }
    let positives = c.count_above_per_level(0.3, 3);
    eprintln!(
        "matr-small patch correspondences: {} equal to the reference (largest overlap \
         difference {max_diff:e}; per level {:?} positive at min overlap > 0.3), {} \
         pixel-point pairs; whole ground truth {seconds:.3} s",
        c.len(),
        positives,
        truth.pairs.len()
    );
}
