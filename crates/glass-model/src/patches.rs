//! Image patches (2D3D-MATR `utils.py: patchify`) and point patches (vision3d
//! `point_to_node_partition`).
//!
//! - Image level `l` cuts the `H x W` image into a `(h_l, w_l)` grid of blocks (20x20 / 40x40 /
//!   80x80 pixels for the paper) and keeps every `stride`-th pixel of each block, row-major
//!   (100 / 400 / 1600 candidates). A patch is valid when any of its candidates is valid; at
//!   inference no depth is used and every image patch is valid.
//! - Every fine point goes to its nearest coarse node; each node keeps its nearest `limit` (128)
//!   assigned points; a node is valid when it holds more than `min_node_size` (5) points.

use tch::{Device, Kind, Tensor};

use crate::config::PatchConfig;
use crate::error::{input_err, Result};
use crate::ops::pairwise_sq_distance;

/// One level of the image patch pyramid.
#[derive(Debug)]
pub struct ImagePatchLevel {
    /// `(rows, cols)` of the patch grid.
    pub grid: (i64, i64),
    /// Index of this level's first node among all image nodes (0 / 768 / 960).
    pub node_offset: i64,
    /// `(h_l * w_l, K_l)` int64 flat pixel indices `h * W + w` of each patch's candidates.
    pub pixel_indices: Tensor,
    /// `(h_l * w_l)` bool patch validity.
    pub node_masks: Tensor,
}

/// The image patch pyramid.
#[derive(Debug)]
pub struct ImagePatches {
    /// Levels, finest first.
    pub levels: Vec<ImagePatchLevel>,
    /// `(Ni)` bool validity of all image nodes, levels concatenated.
    pub node_masks: Tensor,
    /// `(Ni)` int64 level of every image node.
    pub node_levels: Tensor,
}

/// Flat pixel indices of the candidates of every patch of a `(gh, gw)` grid: row-major over
/// patches, then row-major over the kept pixels inside the patch. `(gh * gw, K)` as a flat vec.
fn patch_pixel_indices(config: &PatchConfig, gh: i64, gw: i64) -> Vec<i64> {
    let (height, width, stride) = (config.image_height, config.image_width, config.stride);
    let (bh, bw) = (height / gh, width / gw);
    let mut out = Vec::with_capacity((height / stride * (width / stride)) as usize);
    for i in 0..gh {
        for j in 0..gw {
            for r in (0..bh).step_by(stride as usize) {
                for c in (0..bw).step_by(stride as usize) {
                    out.push((i * bh + r) * width + j * bw + c);
                }
            }
        }
    }
    out
}

impl ImagePatches {
    /// The patches of a validated config's image. `valid_pixels` `(H * W)` bool (e.g. the depth
    /// mask) decides patch validity; `None` makes every patch valid (inference without depth).
    pub fn new(
        config: &PatchConfig,
        valid_pixels: Option<&Tensor>,
        device: Device,
    ) -> Result<Self> {
        let num_pixels = config.image_height * config.image_width;
        if let Some(mask) = valid_pixels {
            if mask.size() != [num_pixels] || mask.kind() != Kind::Bool {
                return Err(input_err(format!(
                    "pixel validity must be ({num_pixels}) bool, found {:?} {:?}",
                    mask.size(),
                    mask.kind()
                )));
            }
        }
        let mut levels = Vec::with_capacity(config.num_levels);
        let mut offset = 0;
        for level in 0..config.num_levels {
            let (gh, gw) = config.grid(level);
            let indices = patch_pixel_indices(config, gh, gw);
            let pixel_indices = Tensor::from_slice(&indices)
                .view([gh * gw, -1])
                .to_device(device);
            let node_masks = match valid_pixels {
                Some(mask) => mask
                    .to_device(device)
                    .index_select(0, &pixel_indices.view([-1]))
                    .view([gh * gw, -1])
                    .any_dim(1, false),
                None => Tensor::ones([gh * gw], (Kind::Bool, device)),
            };
            levels.push(ImagePatchLevel {
                grid: (gh, gw),
                node_offset: offset,
                pixel_indices,
                node_masks,
            });
            offset += gh * gw;
        }
        let node_masks = Tensor::cat(&levels.iter().map(|l| &l.node_masks).collect::<Vec<_>>(), 0);
        let node_levels = Tensor::cat(
            &levels
                .iter()
                .enumerate()
                .map(|(i, l)| Tensor::full([l.grid.0 * l.grid.1], i as i64, (Kind::Int64, device)))
                .collect::<Vec<_>>(),
            0,
        );
        Ok(Self {
            levels,
            node_masks,
            node_levels,
        })
    }
}

/// The point patches of the coarse nodes.
#[derive(Debug)]
pub struct PointPatches {
    /// `(N0)` int64: the node every fine point belongs to.
    pub point_to_node: Tensor,
    /// `(M)` int64: points assigned to each node.
    pub node_sizes: Tensor,
    /// `(M)` bool: non-empty and more than `min_node_size` points.
    pub node_masks: Tensor,
    /// `(M, K)` int64: each node's nearest assigned points, ascending distance, pad `N0`;
    /// `K = min(largest node, limit)`.
    pub knn_indices: Tensor,
    /// `(M, K)` bool: real entries of `knn_indices`.
    pub knn_masks: Tensor,
}

/// Points per chunk of the node-point distance matrix (bounds its memory to `M x 16384`).
const PARTITION_CHUNK: i64 = 16384;

/// vision3d `point_to_node_partition(points, nodes, limit)` with the node validity rule of
/// 2D3D-MATR. `points (N0, 3)`, `nodes (M, 3)`. The nearest node uses the reference's
/// `|x|^2 - 2 x.y + |y|^2` distances (ties to the lower node index, as torch's `min`); the
/// per-node ordering sorts by that distance, ties by point index (the reference's `topk` leaves
/// exact ties in an unspecified order).
pub fn point_patches(
    points: &Tensor,
    nodes: &Tensor,
    limit: i64,
    min_node_size: i64,
) -> Result<PointPatches> {
    let (n, m) = (points.size()[0], nodes.size()[0]);
    if n == 0 || m == 0 || limit < 1 {
        return Err(input_err(format!(
            "point patches need points ({n}), nodes ({m}) and a positive limit ({limit})"
        )));
    }
    let device = points.device();
    // Nearest node of every point, chunked over points.
    let mut nearest = Vec::new();
    let mut sq_dist = Vec::new();
    let mut start = 0;
    while start < n {
        let len = PARTITION_CHUNK.min(n - start);
        let d = pairwise_sq_distance(nodes, &points.narrow(0, start, len)); // (M, len)
        let (values, indices) = d.min_dim(0, false);
        nearest.push(indices);
        sq_dist.push(values);
        start += len;
    }
    let point_to_node = Tensor::cat(&nearest, 0);
    let node_of: Vec<i64> = Vec::try_from(&point_to_node.to_device(Device::Cpu))?;
    let dist: Vec<f32> = Vec::try_from(&Tensor::cat(&sq_dist, 0).to_device(Device::Cpu))?;

    // Group points by node, nearest first.
    let mut members: Vec<Vec<(f32, i64)>> = vec![Vec::new(); m as usize];
    for (p, (&node, &d)) in node_of.iter().zip(&dist).enumerate() {
        members[node as usize].push((d, p as i64));
    }
    let sizes: Vec<i64> = members.iter().map(|v| v.len() as i64).collect();
    let k = sizes.iter().copied().max().unwrap_or(0).min(limit).max(1);
    let mut knn = vec![n; (m * k) as usize];
    for (node, list) in members.iter_mut().enumerate() {
        list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (slot, &(_, p)) in knn[node * k as usize..]
            .iter_mut()
            .zip(list.iter().take(k as usize))
        {
            *slot = p;
        }
    }
    let node_sizes = Tensor::from_slice(&sizes).to_device(device);
    let node_masks = node_sizes.gt(0).logical_and(&node_sizes.gt(min_node_size));
    let knn_indices = Tensor::from_slice(&knn).view([m, k]).to_device(device);
    let knn_masks = knn_indices.ne(n);
    Ok(PointPatches {
        point_to_node,
        node_sizes,
        node_masks,
        knn_indices,
        knn_masks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MatrConfig;

    #[test]
    fn paper_patches_have_the_reference_layout() {
        let config = MatrConfig::paper_7scenes().model.patches;
        let patches = ImagePatches::new(&config, None, Device::Cpu).unwrap();
        let sizes: Vec<Vec<i64>> = patches
            .levels
            .iter()
            .map(|l| l.pixel_indices.size())
            .collect();
        assert_eq!(sizes, vec![vec![768, 100], vec![192, 400], vec![48, 1600]]);
        assert_eq!(patches.node_masks.size(), vec![1008]);
        // Patch (0, 1) of level 0 starts at column 20; its second row of candidates at row 2.
        let row: Vec<i64> = Vec::try_from(patches.levels[0].pixel_indices.get(1)).unwrap();
        assert_eq!(&row[..3], &[20, 22, 24]);
        assert_eq!(row[10], 2 * 640 + 20);
    }

    #[test]
    fn partition_keeps_nearest_points_and_masks_small_nodes() {
        let points = Tensor::from_slice(&[0.0f32, 0., 0., 0.1, 0., 0., 0.05, 0., 0., 5., 0., 0.])
            .view([4, 3]);
        let nodes = Tensor::from_slice(&[0.0f32, 0., 0., 5., 0., 0., 9., 9., 9.]).view([3, 3]);
        let p = point_patches(&points, &nodes, 2, 1).unwrap();
        let knn: Vec<i64> = Vec::try_from(p.knn_indices.view([-1])).unwrap();
        assert_eq!(knn, vec![0, 2, 3, 4, 4, 4]);
        let sizes: Vec<i64> = Vec::try_from(&p.node_sizes).unwrap();
        assert_eq!(sizes, vec![3, 1, 0]);
        let masks: Vec<bool> = Vec::try_from(&p.node_masks).unwrap();
        assert_eq!(masks, vec![true, false, false]);
    }
}
