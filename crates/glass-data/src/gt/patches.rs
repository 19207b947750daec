//! Image patches and point patches (reference-2d3dmatr.md §1.5).
//!
//! **Image patches.** Level `l` of the pyramid cuts the image into `(rows >> l) x (cols >> l)`
//! blocks (24x32, 12x16, 6x8 for 2D3D-MATR: 20x20, 40x40, 80x80 pixels of a 480x640 image) and
//! keeps every `stride`-th row and column of each block (100 / 400 / 1600 candidate pixels;
//! 2D3D-MATR `patchify(..., stride=2)`). Patches are numbered row-major within a level, and the
//! levels follow each other: a 2D3D-MATR image node index is `0..768` (level 0), `768..960`
//! (level 1), `960..1008` (level 2). A patch is valid when any candidate pixel has valid depth.
//!
//! Because every block starts at a multiple of the block size and the block size is a multiple
//! of the stride, the candidate pixels of every level are the same set: the pixels whose row and
//! column are multiples of the stride. Each of them belongs to exactly one patch per level.
//!
//! **Point patches** (vision3d `point_to_node_partition`): every fine point goes to its nearest
//! node; a node keeps its at most `limit` (128) nearest assigned points; it is valid when it has
//! more than `min_node_size` (5) assigned points.

use glass_geometry::knn::KdTree3;
use glass_geometry::DepthMap;
use rayon::prelude::*;

use super::{check_points, invalid, valid_depth};
use crate::error::Result;

/// The shape of the image patch pyramid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PatchGrid {
    /// Patch rows of level 0 (24).
    pub rows: usize,
    /// Patch columns of level 0 (32).
    pub cols: usize,
    /// Number of levels (3); level `l` has `rows >> l` x `cols >> l` patches.
    pub num_levels: usize,
    /// Candidate pixels are every `stride`-th row and column of a patch (2).
    pub stride: usize,
}

impl PatchGrid {
    /// 2D3D-MATR's pyramid: 24x32, 12x16, 6x8 patches, stride 2.
    pub const MATR: PatchGrid = PatchGrid {
        rows: 24,
        cols: 32,
        num_levels: 3,
        stride: 2,
    };

    /// Checks that every level has at least one patch per axis and halves exactly.
    pub fn validate(&self) -> Result<()> {
        if self.num_levels == 0 || self.num_levels > 16 || self.stride == 0 {
            return Err(invalid(format!(
                "patch grid {self:?}: needs 1 to 16 levels and a stride >= 1"
            )));
        }
        let halvings = 1usize << (self.num_levels - 1);
        if self.rows == 0
            || self.cols == 0
            || !self.rows.is_multiple_of(halvings)
            || !self.cols.is_multiple_of(halvings)
        {
            return Err(invalid(format!(
                "patch grid {}x{} cannot be halved {} times",
                self.rows,
                self.cols,
                self.num_levels - 1
            )));
        }
        Ok(())
    }

    /// The levels for an image of `width` x `height` pixels.
    ///
    /// Errors: the grid does not divide the image, or a block is not a multiple of the stride.
    pub fn levels(&self, width: usize, height: usize) -> Result<Vec<PatchLevel>> {
        self.validate()?;
        let mut levels = Vec::with_capacity(self.num_levels);
        let mut first_node = 0;
        for level in 0..self.num_levels {
            let (rows, cols) = (self.rows >> level, self.cols >> level);
            if width == 0
                || height == 0
                || !height.is_multiple_of(rows)
                || !width.is_multiple_of(cols)
            {
                return Err(invalid(format!(
                    "a {width}x{height} image cannot be cut into {cols}x{rows} patches (level {level})"
                )));
            }
            let (block_height_px, block_width_px) = (height / rows, width / cols);
            if !block_height_px.is_multiple_of(self.stride)
                || !block_width_px.is_multiple_of(self.stride)
            {
                return Err(invalid(format!(
                    "patches of {block_width_px}x{block_height_px} px (level {level}) are not a \
                     multiple of the stride {}",
                    self.stride
                )));
            }
            levels.push(PatchLevel {
                level,
                rows,
                cols,
                block_height_px,
                block_width_px,
                stride: self.stride,
                first_node,
            });
            first_node += rows * cols;
        }
        Ok(levels)
    }
}

/// One level of the image patch pyramid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PatchLevel {
    /// Level number (0 = finest).
    pub level: usize,
    /// Patch rows and columns.
    pub rows: usize,
    pub cols: usize,
    /// Size of a patch in pixels (height, width).
    pub block_height_px: usize,
    pub block_width_px: usize,
    /// Candidate pixel stride.
    pub stride: usize,
    /// Global node index of this level's first patch (0 / 768 / 960 for 2D3D-MATR).
    pub first_node: usize,
}

impl PatchLevel {
    /// Number of patches of this level.
    pub fn num_nodes(&self) -> usize {
        self.rows * self.cols
    }

    /// Candidate pixels per patch (100 / 400 / 1600 for 2D3D-MATR).
    pub fn candidates_per_patch(&self) -> usize {
        (self.block_height_px / self.stride) * (self.block_width_px / self.stride)
    }

    /// Global node index of the patch holding pixel (u = column, v = row); the pixel must be
    /// inside the image.
    #[inline]
    pub fn node_of_pixel(&self, u: usize, v: usize) -> usize {
        self.first_node + (v / self.block_height_px) * self.cols + u / self.block_width_px
    }

    /// Pixel bounds `[u0, v0, u1, v1)` (columns u0..u1, rows v0..v1) of global node `node`.
    pub fn bounds_uv(&self, node: usize) -> [usize; 4] {
        let local = node - self.first_node;
        let (r, c) = (local / self.cols, local % self.cols);
        let (u0, v0) = (c * self.block_width_px, r * self.block_height_px);
        [u0, v0, u0 + self.block_width_px, v0 + self.block_height_px]
    }

    /// Flat pixel indices `v * width + u` of the candidate pixels of global node `node`, in the
    /// reference's order (row-major within the patch).
    pub fn candidate_pixels(&self, node: usize, width: usize) -> Vec<u32> {
        let [u0, v0, u1, v1] = self.bounds_uv(node);
        (v0..v1)
            .step_by(self.stride)
            .flat_map(|v| {
                (u0..u1)
                    .step_by(self.stride)
                    .map(move |u| (v * width + u) as u32)
            })
            .collect()
    }
}

/// The image patch pyramid of one depth map.
#[derive(Debug, Clone, PartialEq)]
pub struct ImagePatches {
    /// Image size in pixels.
    pub width: usize,
    pub height: usize,
    /// The levels, finest first.
    pub levels: Vec<PatchLevel>,
    /// `(num_nodes,)` patch validity: some candidate pixel has valid depth.
    pub masks: Vec<bool>,
    /// `(num_nodes,)` number of candidate pixels with valid depth.
    pub valid_counts: Vec<u32>,
    /// `(num_nodes,)` whether some candidate pixel has **invalid** depth (the reference
    /// back-projects those to the camera centre, where they can still be a nearest neighbour).
    pub has_invalid: Vec<bool>,
}

impl ImagePatches {
    /// The patches of `depth` (valid: 0 < z <= `max_depth_m`).
    ///
    /// Errors: see [`PatchGrid::levels`].
    pub fn new(depth: &DepthMap, grid: &PatchGrid, max_depth_m: f32) -> Result<Self> {
        let levels = grid.levels(depth.width, depth.height)?;
        let num_nodes: usize = levels.iter().map(PatchLevel::num_nodes).sum();
        let mut valid_counts = vec![0u32; num_nodes];
        let mut invalid_counts = vec![0u32; num_nodes];
        for v in (0..depth.height).step_by(grid.stride) {
            for u in (0..depth.width).step_by(grid.stride) {
                let valid = valid_depth(depth, v * depth.width + u, max_depth_m).is_some();
                for level in &levels {
                    let node = level.node_of_pixel(u, v);
                    if valid {
                        valid_counts[node] += 1;
                    } else {
                        invalid_counts[node] += 1;
                    }
                }
            }
        }
        Ok(Self {
            width: depth.width,
            height: depth.height,
            masks: valid_counts.iter().map(|&c| c > 0).collect(),
            has_invalid: invalid_counts.iter().map(|&c| c > 0).collect(),
            levels,
            valid_counts,
        })
    }

    /// Total number of patches over all levels (1008 for 2D3D-MATR).
    pub fn num_nodes(&self) -> usize {
        self.masks.len()
    }

    /// The level of global node `node`; `None` when out of range.
    pub fn level_of(&self, node: usize) -> Option<&PatchLevel> {
        self.levels
            .iter()
            .find(|l| node >= l.first_node && node < l.first_node + l.num_nodes())
    }

    /// `(n_level_nodes, candidates_per_patch)` row-major flat pixel indices of every patch of
    /// `level` (the reference's `img_node_knn_indices`); `None` for a level that does not exist.
    pub fn candidate_table(&self, level: usize) -> Option<Vec<u32>> {
        let l = self.levels.get(level)?;
        Some(
            (l.first_node..l.first_node + l.num_nodes())
                .flat_map(|node| l.candidate_pixels(node, self.width))
                .collect(),
        )
    }
}

/// The point patches of the coarse nodes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointPatches {
    /// Number of fine points `N0`; also the pad index of [`Self::indices`].
    pub num_points: usize,
    /// Number of nodes `M`.
    pub num_nodes: usize,
    /// Columns `K` of [`Self::indices`]: `min(largest node size, limit)`.
    pub width: usize,
    /// `(M, K)` row-major fine-point indices of each patch, ascending by distance to the node
    /// (ties by index), padded with `num_points`.
    pub indices: Vec<u32>,
    /// `(M,)` number of fine points assigned to each node (before the limit).
    pub sizes: Vec<u32>,
    /// `(M,)` validity: size > `min_node_size`.
    pub masks: Vec<bool>,
    /// `(N0,)` nearest node of every fine point (ties by lower node index).
    pub point_to_node: Vec<u32>,
}

impl PointPatches {
    /// Partitions `points` `(N0, 3)` among `nodes` `(M, 3)` (same frame, m).
    ///
    /// Errors: empty or non-finite points or nodes, `limit` = 0.
    pub fn partition(
        points: &[[f32; 3]],
        nodes: &[[f32; 3]],
        limit: usize,
        min_node_size: usize,
    ) -> Result<Self> {
        check_points(points, "fine points")?;
        check_points(nodes, "nodes")?;
        if limit == 0 {
            return Err(invalid("the point patch limit must be >= 1".into()));
        }
        let tree = KdTree3::new(nodes)?;
        let nearest = tree.knn_batch(points, 1)?;
        let point_to_node = nearest.indices;
        let mut members: Vec<Vec<(f64, u32)>> = vec![Vec::new(); nodes.len()];
        for (i, &node) in point_to_node.iter().enumerate() {
            let (p, c) = (points[i], nodes[node as usize]);
            let d = |a: usize| f64::from(p[a]) - f64::from(c[a]);
            members[node as usize].push((d(0) * d(0) + d(1) * d(1) + d(2) * d(2), i as u32));
        }
        let sizes: Vec<u32> = members.iter().map(|m| m.len() as u32).collect();
        let width = members.iter().map(Vec::len).max().unwrap_or(0).min(limit);
        let pad = points.len() as u32;
        let mut indices = vec![pad; nodes.len() * width];
        if width > 0 {
            indices
                .par_chunks_mut(width)
                .zip(members.par_iter_mut())
                .for_each(|(row, m)| {
                    m.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                    for (slot, &(_, i)) in row.iter_mut().zip(m.iter()) {
                        *slot = i;
                    }
                });
        }
        Ok(Self {
            num_points: points.len(),
            num_nodes: nodes.len(),
            width,
            indices,
            masks: sizes.iter().map(|&s| s as usize > min_node_size).collect(),
            sizes,
            point_to_node,
        })
    }

    /// The real (non-pad) fine-point indices of patch `node`. Panics if `node >= num_nodes`.
    pub fn patch(&self, node: usize) -> &[u32] {
        let row = &self.indices[node * self.width..(node + 1) * self.width];
        let n = (self.sizes[node] as usize).min(self.width);
        &row[..n]
    }

    /// `(N0,)` the patch each fine point is kept in, `None` for a point beyond its node's
    /// limit.
    pub fn kept_in(&self) -> Vec<Option<u32>> {
        let mut kept = vec![None; self.num_points];
        for node in 0..self.num_nodes {
            for &i in self.patch(node) {
                kept[i as usize] = Some(node as u32);
            }
        }
        kept
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matr_levels_of_a_kinect_image() {
        let levels = PatchGrid::MATR.levels(640, 480).unwrap();
        let shape: Vec<_> = levels
            .iter()
            .map(|l| {
                (
                    l.rows,
                    l.cols,
                    l.block_height_px,
                    l.candidates_per_patch(),
                    l.first_node,
                )
            })
            .collect();
        assert_eq!(
            shape,
            vec![
                (24, 32, 20, 100, 0),
                (12, 16, 40, 400, 768),
                (6, 8, 80, 1600, 960)
            ]
        );
        let l1 = &levels[1];
        // Pixel (u = 45, v = 85) is in row 2, column 1 of level 1.
        assert_eq!(l1.node_of_pixel(45, 85), 768 + 2 * 16 + 1);
        assert_eq!(l1.bounds_uv(768 + 2 * 16 + 1), [40, 80, 80, 120]);
        let c = l1.candidate_pixels(768 + 2 * 16 + 1, 640);
        assert_eq!(c.len(), 400);
        assert_eq!(&c[..2], &[80 * 640 + 40, 80 * 640 + 42]);
        assert_eq!(c[20], 82 * 640 + 40);
        assert!(PatchGrid::MATR.levels(640, 470).is_err());
        assert!(PatchGrid::MATR.levels(0, 480).is_err());
        let odd = PatchGrid {
            stride: 3,
            ..PatchGrid::MATR
        };
        assert!(odd.levels(640, 480).is_err());
    }

    #[test]
    fn image_patch_masks_count_valid_candidates() {
        let mut depth = vec![0.0f32; 640 * 480];
        // Only pixel (u = 2, v = 4) and the odd pixel (u = 3, v = 4) are valid: the odd one is
        // not a candidate.
        depth[4 * 640 + 2] = 1.0;
        depth[4 * 640 + 3] = 1.0;
        let depth = DepthMap::from_metres(640, 480, depth).unwrap();
        let patches = ImagePatches::new(&depth, &PatchGrid::MATR, 6.0).unwrap();
        assert_eq!(patches.num_nodes(), 1008);
        let valid: Vec<usize> = (0..1008).filter(|&n| patches.masks[n]).collect();
        assert_eq!(valid, vec![0, 768, 960]);
        assert_eq!(patches.valid_counts[0], 1);
        assert!(patches.has_invalid[0]);
        assert_eq!(patches.level_of(959).unwrap().level, 1);
        assert!(patches.level_of(1008).is_none());
        let table = patches.candidate_table(2).unwrap();
        assert_eq!(table.len(), 48 * 1600);
        assert!(patches.candidate_table(3).is_none());
    }

    #[test]
    fn point_partition_sizes_limits_and_masks() {
        let nodes = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 5.0, 5.0]];
        let mut points = Vec::new();
        for i in 0..10 {
            points.push([0.01 * i as f32, 0.0, 0.0]); // node 0, ascending distance
        }
        for i in 0..3 {
            points.push([1.0 - 0.01 * i as f32, 0.0, 0.0]); // node 1
        }
        let p = PointPatches::partition(&points, &nodes, 4, 5).unwrap();
        assert_eq!(p.sizes, vec![10, 3, 0]);
        assert_eq!(p.masks, vec![true, false, false]);
        assert_eq!(p.width, 4);
        assert_eq!(p.patch(0), &[0, 1, 2, 3]);
        assert_eq!(p.patch(1), &[10, 11, 12]);
        assert_eq!(&p.indices[4..8], &[10, 11, 12, 13]);
        assert!(p.patch(2).is_empty());
        let kept = p.kept_in();
        assert_eq!(kept[3], Some(0));
        assert_eq!(kept[4], None);
        assert_eq!(kept[12], Some(1));
        assert!(PointPatches::partition(&points, &[], 4, 5).is_err());
        assert!(PointPatches::partition(&points, &nodes, 0, 5).is_err());
    }
}
