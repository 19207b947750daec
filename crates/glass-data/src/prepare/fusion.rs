//! Fragment fusion: the depth frames of a fragment back-projected and concatenated in the
//! fragment frame, then voxelised.
//!
//! Fragment frame: the camera frame of the fragment's **first** depth frame (x right, y down,
//! z forward, metres). A point `p_j` of frame `j` goes there by
//! `camera_j_to_fragment = world_to_camera_first * camera_j_to_world`.
//! Fusion is plain concatenation (no TSDF): the depth is the sensor's, with its holes and
//! noise, as 2D3D-MATR's fragments look. The voxel grid (one barycentre per occupied 2.5 cm
//! cell, Open3D's `voxel_down_sample` cells) then evens out the density of the overlapping
//! frames.
//!
//! Support: a voxel is kept when at least `min_samples` full-resolution depth samples fell in
//! it (default 8; `ceil(min_samples / pixel_stride^2)` samples when every `pixel_stride`-th
//! pixel is fused, so that the fragment does not depend on the stride). A 2.5 cm cell on a
//! surface that 25 frames see at up to 6 m receives tens to hundreds of samples; a cell with a
//! handful holds flying pixels at depth edges, sensor noise, or a surface glimpsed once at a
//! grazing angle, which no other view confirms. On the real Red Kitchen frames 0-24 this drops
//! about 23 % of the voxels, and the overlaps then agree within 0.01 between strides 1, 2
//! and 4 (without it, stride 1 gives 0.08 lower cloud-side ratios than stride 4).

use glass_geometry::voxel::{voxel_grid, CellOrder, GridAnchor};
use glass_geometry::{DepthDecoding, Intrinsics};
use rayon::prelude::*;

use super::source::RawFrame;
use crate::error::{DataError, Result};
use crate::io::read_depth_png;

/// Back-projects every `pixel_stride`-th pixel of every frame (valid depth only) into the
/// fragment frame (that of `frames[0]`) and concatenates them in frame order.
/// Returns `(N, 3)` points in metres. Frames are decoded in parallel.
pub fn fuse_points(
    frames: &[RawFrame],
    intrinsics: &Intrinsics,
    decoding: DepthDecoding,
    pixel_stride: usize,
) -> Result<Vec<[f32; 3]>> {
    let Some(first) = frames.first() else {
        return Ok(Vec::new());
    };
    let world_to_fragment = first.camera_to_world.inverse();
    let per_frame: Vec<Vec<[f32; 3]>> = frames
        .par_iter()
        .map(|frame| {
            let depth = read_depth_png(&frame.depth_path, decoding, None)?;
            let (points_camera, _) = depth.back_project(intrinsics, pixel_stride);
            let camera_to_fragment = world_to_fragment * frame.camera_to_world;
            Ok(camera_to_fragment.apply_points(&points_camera))
        })
        .collect::<Result<_>>()?;
    Ok(per_frame.concat())
}

/// The smallest number of fused samples a voxel needs when every `pixel_stride`-th pixel was
/// fused: `ceil(min_samples / pixel_stride^2)`, at least 1.
pub fn min_support(min_samples: usize, pixel_stride: usize) -> u32 {
    let per_sample = pixel_stride.max(1).saturating_mul(pixel_stride.max(1));
    min_samples
        .div_ceil(per_sample)
        .max(1)
        .min(u32::MAX as usize) as u32
}

/// Voxelises fused points: the barycentre of each occupied `voxel_m` cell (Open3D's cells)
/// that holds at least `min_points` points, in the order of each cell's first point.
pub fn voxelize(points: &[[f32; 3]], voxel_m: f32, min_points: u32) -> Result<Vec<[f32; 3]>> {
    let grid = voxel_grid(
        points,
        voxel_m,
        GridAnchor::Open3d,
        CellOrder::FirstOccurrence,
    )?;
    Ok(grid
        .centroids
        .into_iter()
        .zip(grid.counts)
        .filter(|&(_, count)| count >= min_points)
        .map(|(centroid, _)| centroid)
        .collect())
}

/// How a fragment is fused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionParams {
    pub decoding: DepthDecoding,
    /// Every `pixel_stride`-th pixel (in u and v) is fused.
    pub pixel_stride: usize,
    /// Voxel size, m.
    pub voxel_m: f32,
    /// Full-resolution depth samples a voxel needs to be kept (see the module doc).
    pub min_samples: usize,
}

/// A fused, voxelised fragment, and how many points the fusion gave before the voxel grid.
#[derive(Debug, Clone)]
pub struct Fragment {
    /// `(N, 3)` voxel barycentres, m, fragment frame.
    pub points: Vec<[f32; 3]>,
    pub fused_points: usize,
}

/// Fuses and voxelises one fragment. A fragment left without a point (no valid depth, or no
/// voxel with enough support) is an error naming its first depth file.
pub fn build_fragment(
    frames: &[RawFrame],
    intrinsics: &Intrinsics,
    params: &FusionParams,
) -> Result<Fragment> {
    let fused = fuse_points(frames, intrinsics, params.decoding, params.pixel_stride)?;
    let min_points = min_support(params.min_samples, params.pixel_stride);
    let points = if fused.is_empty() {
        Vec::new()
    } else {
        voxelize(&fused, params.voxel_m, min_points)?
    };
    if points.is_empty() {
        let path = frames
            .first()
            .map(|f| f.depth_path.clone())
            .unwrap_or_default();
        return Err(DataError::Format {
            path,
            reason: format!(
                "the fragment of {} frames starting here has no point: {} valid depth samples \
                 (0 < d <= {} m), none in a voxel with at least {min_points}",
                frames.len(),
                fused.len(),
                params.decoding.max_depth_m
            ),
        });
    }
    Ok(Fragment {
        points,
        fused_points: fused.len(),
    })
}
