//! Bilateral patch overlap (2D3D-MATR `get_2d3d_node_correspondences`, reference-2d3dmatr.md
//! §2.2), per level of the image patch pyramid.
//!
//! For an image patch `I` and a point patch `P` (both valid), in the camera frame:
//! - image side: a valid candidate pixel of `I` overlaps when its 3D-nearest point of `P` is
//!   closer than `radius_3d_m` and that point's (float) projection is closer than
//!   `radius_2d_px` to the pixel; `ratio_image` = overlapping / valid candidate pixels of `I`;
//! - point side: a point of `P` overlaps when its 3D-nearest candidate pixel of `I` has valid
//!   depth, is closer than `radius_3d_m`, and the point's projection is closer than
//!   `radius_2d_px` to it; `ratio_point` = overlapping / points of `P`.
//!
//! The pairs with both ratios > 0 are returned, levels concatenated, sorted by (image node,
//! point node) like the reference's `torch.nonzero` order.
//!
//! How it is computed (same result, far less work): a pixel can only overlap with a patch
//! that has a point within `radius_3d_m` of it, and that point is then the patch's nearest
//! unless a nearer one exists, which is also within the radius. So one radius search per
//! candidate pixel into the whole cloud (k-d tree) gives, for every point patch at once, its
//! nearest point; one scan per patch point over the candidate pixels of its pixel window (the
//! pixels that can hold a point within the radius) does the same for every image patch of
//! every level. The reference's enclosing-sphere
//! prefilter (`r_I + r_P + radius_3d_m > |c_I - c_P|`) keeps every pair that has an overlap (by
//! the triangle inequality), so skipping it changes nothing.
//!
//! Arithmetic follows the reference's float32 torch code: candidate pixels are back-projected
//! in f32 with integer rows, projections are f32, 3D distances are rounded to f32 and compared
//! with the radii rounded to f32. Candidate pixels with invalid depth sit at the camera centre
//! in the reference (z = 0) and can be a point's nearest "pixel", which then does not overlap;
//! that is reproduced.

use glass_geometry::{DepthMap, Intrinsics, Se3};
use rayon::prelude::*;

use super::patches::{ImagePatches, PointPatches};
use super::{
    back_project_f32, dist2_f32, dist_f32, pixel_window, project_hw_f32, valid_depth, CameraCloud,
    GtConfig, IntrinsicsF32,
};
use crate::error::Result;

/// Patch correspondences: `P` image patch / point patch pairs with both overlap ratios > 0.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PatchCorrespondences {
    /// `(P,)` global image node (level offsets included: 0 / 768 / 960 for 2D3D-MATR).
    pub image_nodes: Vec<u32>,
    /// `(P,)` point node (index into the coarse nodes).
    pub point_nodes: Vec<u32>,
    /// `(P,)` image-side overlap ratio in (0, 1].
    pub image_overlaps: Vec<f32>,
    /// `(P,)` point-side overlap ratio in (0, 1].
    pub point_overlaps: Vec<f32>,
    /// `(P,)` pyramid level of the image node.
    pub levels: Vec<u8>,
}

impl PatchCorrespondences {
    /// Number of pairs `P`.
    pub fn len(&self) -> usize {
        self.point_nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.point_nodes.is_empty()
    }

    /// `min(image_overlaps[i], point_overlaps[i])`.
    pub fn min_overlap(&self, i: usize) -> f32 {
        self.image_overlaps[i].min(self.point_overlaps[i])
    }

    /// Number of pairs per level with min overlap > `threshold` (0.3: the coarse positives),
    /// for levels `0..num_levels`.
    pub fn count_above_per_level(&self, threshold: f32, num_levels: usize) -> Vec<usize> {
        let mut counts = vec![0; num_levels];
        for i in 0..self.len() {
            let level = self.levels[i] as usize;
            if level < num_levels && self.min_overlap(i) > threshold {
                counts[level] += 1;
            }
        }
        counts
    }
}

/// The patch correspondences of one pair (`points_cloud` `(N0, 3)`: the fine points the point
/// patches index, fragment frame, m).
///
/// Errors: an empty or non-finite cloud, point patches of another cloud, image patches of
/// another image size, an invalid config.
pub fn patch_correspondences(
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    points_cloud: &[[f32; 3]],
    cloud_to_camera: &Se3,
    image_patches: &ImagePatches,
    point_patches: &PointPatches,
    config: &GtConfig,
) -> Result<PatchCorrespondences> {
    config.validate()?;
    let camera = CameraCloud::new(points_cloud, cloud_to_camera)?;
    correspondences_with_cloud(
        depth,
        intrinsics,
        &camera,
        image_patches,
        point_patches,
        config,
    )
}

/// The candidate pixels (row and column multiples of the stride) as a grid of
/// `(height / stride, width / stride)`, row-major.
struct Candidates {
    stride: usize,
    cols: usize,
    rows: usize,
    /// Camera-frame back-projection (f32, as torch); z = 0 where the depth is invalid.
    points: Vec<[f32; 3]>,
    /// Grid indices of the valid candidates, ascending.
    valid: Vec<u32>,
}

impl Candidates {
    fn new(depth: &DepthMap, k: &IntrinsicsF32, stride: usize, max_depth_m: f32) -> Self {
        let (cols, rows) = (depth.width / stride, depth.height / stride);
        let mut points = vec![[0.0f32; 3]; cols * rows];
        let mut valid = Vec::new();
        for cv in 0..rows {
            for cu in 0..cols {
                let (u, v) = (cu * stride, cv * stride);
                if let Some(z) = valid_depth(depth, v * depth.width + u, max_depth_m) {
                    points[cv * cols + cu] = back_project_f32(k, u, v, z);
                    valid.push((cv * cols + cu) as u32);
                }
            }
        }
        Self {
            stride,
            cols,
            rows,
            points,
            valid,
        }
    }

    /// Pixel `[u, v]` of grid index `c`.
    #[inline]
    fn pixel(&self, c: usize) -> [usize; 2] {
        [(c % self.cols) * self.stride, (c / self.cols) * self.stride]
    }

    /// `(h, w)` of grid index `c` as f32, the reference's meshgrid pixel.
    #[inline]
    fn pixel_hw(&self, c: usize) -> [f32; 2] {
        let [u, v] = self.pixel(c);
        [v as f32, u as f32]
    }
}

/// Keeps, per group, the entry with the smallest distance (ties: lower index).
#[inline]
fn keep_nearest(best: &mut Vec<(u32, f32, u32)>, group: u32, d: f32, index: u32) {
    match best.iter_mut().find(|b| b.0 == group) {
        Some(b) => {
            if d < b.1 || (d == b.1 && index < b.2) {
                *b = (group, d, index);
            }
        }
        None => best.push((group, d, index)),
    }
}

/// Sorted `(image node << 32 | point node)` keys -> run-length counts.
fn count_keys(mut keys: Vec<u64>) -> Vec<(u64, u32)> {
    keys.par_sort_unstable();
    let mut out: Vec<(u64, u32)> = Vec::new();
    for key in keys {
        match out.last_mut() {
            Some((k, n)) if *k == key => *n += 1,
            _ => out.push((key, 1)),
        }
    }
    out
}

pub(crate) fn correspondences_with_cloud(
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    camera: &CameraCloud,
    image_patches: &ImagePatches,
    point_patches: &PointPatches,
    config: &GtConfig,
) -> Result<PatchCorrespondences> {
    if (image_patches.width, image_patches.height) != (depth.width, depth.height) {
        return Err(super::invalid(format!(
            "image patches of a {}x{} image for a {}x{} depth map",
            image_patches.width, image_patches.height, depth.width, depth.height
        )));
    }
    if point_patches.num_points != camera.points.len() {
        return Err(super::invalid(format!(
            "point patches of {} points for a cloud of {}",
            point_patches.num_points,
            camera.points.len()
        )));
    }
    let Some(stride) = image_patches.levels.first().map(|l| l.stride) else {
        return Err(super::invalid("image patches without levels".into()));
    };
    let k = IntrinsicsF32::new(intrinsics);
    let cand = Candidates::new(depth, &k, stride, config.max_depth_m);
    if cand.valid.is_empty() {
        return Ok(PatchCorrespondences::default());
    }
    let r3 = config.radius_3d_m as f32;
    let r2 = config.radius_2d_px as f32;
    // Search a hair wider than the radius; the exact test is on the recomputed distance.
    let search_m = r3 * (1.0 + 1e-4) + 1e-6;
    let kept = point_patches.kept_in();
    let point_hw: Vec<[f32; 2]> = camera
        .points
        .par_iter()
        .map(|&p| project_hw_f32(&k, p))
        .collect();
    let levels = &image_patches.levels;

    // Image side: (image node, point node) keys, one per overlapping candidate pixel and level.
    let image_keys: Vec<u64> = cand
        .valid
        .par_iter()
        .with_min_len(256)
        .fold(Vec::new, |mut keys, &c| {
            let c = c as usize;
            let p = cand.points[c];
            let mut best: Vec<(u32, f32, u32)> = Vec::new();
            for n in camera.tree.within_sorted(p, search_m, None) {
                if let Some(node) = kept[n.index as usize] {
                    let d = dist_f32(p, camera.points[n.index as usize]);
                    keep_nearest(&mut best, node, d, n.index);
                }
            }
            let [u, v] = cand.pixel(c);
            for &(node, d, j) in &best {
                if point_patches.masks[node as usize]
                    && d < r3
                    && dist2_f32(cand.pixel_hw(c), point_hw[j as usize]) < r2
                {
                    for level in levels {
                        let image_node = level.node_of_pixel(u, v) as u64;
                        keys.push(image_node << 32 | u64::from(node));
                    }
                }
            }
            keys
        })
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        });

    // Point side: keys, one per overlapping patch point and image patch. Only candidates
    // within r3 can be an overlapping nearest pixel, and they lie in the point's pixel window.
    let k64 = *intrinsics;
    let point_keys: Vec<u64> = (0..camera.points.len())
        .into_par_iter()
        .with_min_len(64)
        .fold(
            || (Vec::new(), vec![Vec::new(); levels.len()]),
            |(mut keys, mut best), j| {
                let Some(node) = kept[j] else {
                    return (keys, best);
                };
                if !point_patches.masks[node as usize] {
                    return (keys, best);
                }
                let q = camera.points[j];
                let qd = [f64::from(q[0]), f64::from(q[1]), f64::from(q[2])];
                let Some([u_lo, u_hi, v_lo, v_hi]) =
                    pixel_window(qd, &k64, f64::from(r3), depth.width, depth.height, 1.0)
                else {
                    return (keys, best);
                };
                best.iter_mut().for_each(Vec::clear);
                let (cu_lo, cv_lo) = (u_lo.div_ceil(stride), v_lo.div_ceil(stride));
                let (cu_hi, cv_hi) = (
                    (u_hi / stride).min(cand.cols - 1),
                    (v_hi / stride).min(cand.rows - 1),
                );
                for cv in cv_lo..=cv_hi {
                    for cu in cu_lo..=cu_hi {
                        let c = cv * cand.cols + cu;
                        let p = cand.points[c];
                        if p[2] == 0.0 {
                            continue;
                        }
                        let d = dist_f32(q, p);
                        if d >= r3 {
                            continue;
                        }
                        let (u, v) = (cu * stride, cv * stride);
                        for (level, b) in levels.iter().zip(best.iter_mut()) {
                            keep_nearest(b, level.node_of_pixel(u, v) as u32, d, c as u32);
                        }
                    }
                }
                let to_centre = dist_f32(q, [0.0; 3]);
                for b in &best {
                    for &(image_node, d, c) in b {
                        let nearest_is_invalid =
                            image_patches.has_invalid[image_node as usize] && to_centre < d;
                        if !nearest_is_invalid
                            && dist2_f32(point_hw[j], cand.pixel_hw(c as usize)) < r2
                        {
                            keys.push(u64::from(image_node) << 32 | u64::from(node));
                        }
                    }
                }
                (keys, best)
            },
        )
        .map(|(keys, _)| keys)
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        });

    let (image_counts, point_counts) =
        rayon::join(|| count_keys(image_keys), || count_keys(point_keys));
    // Merge the two sorted count lists: keep the keys present in both.
    let mut out = PatchCorrespondences::default();
    let (mut a, mut b) = (0, 0);
    while a < image_counts.len() && b < point_counts.len() {
        let (ka, ca) = image_counts[a];
        let (kb, cb) = point_counts[b];
        if ka < kb {
            a += 1;
        } else if kb < ka {
            b += 1;
        } else {
            let (image_node, node) = ((ka >> 32) as usize, (ka & 0xffff_ffff) as usize);
            let patch_len = point_patches.patch(node).len();
            let level = image_patches
                .level_of(image_node)
                .map_or(0, |l| l.level as u8);
            out.image_nodes.push(image_node as u32);
            out.point_nodes.push(node as u32);
            out.image_overlaps
                .push(ca as f32 / image_patches.valid_counts[image_node] as f32);
            out.point_overlaps.push(cb as f32 / patch_len as f32);
            out.levels.push(level);
            a += 1;
            b += 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gt::{compute, GtConfig};
    use glass_geometry::Intrinsics;
    use nalgebra::{Rotation3, Vector3};

    /// A fronto-parallel wall at 2 m filling a 640x480 image, sampled as a cloud at the
    /// back-projection of every 4th pixel, with nodes on a 20 cm grid.
    fn wall() -> (DepthMap, Intrinsics, Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let k = Intrinsics::KINECT_V1;
        let depth = DepthMap::from_metres(640, 480, vec![2.0; 640 * 480]).unwrap();
        let mut points = Vec::new();
        for v in (1..480).step_by(4) {
            for u in (1..640).step_by(4) {
                let p = k.back_project(
                    glass_geometry::Pixel {
                        u: u as f64,
                        v: v as f64,
                    },
                    2.0,
                );
                points.push([p[0] as f32, p[1] as f32, p[2] as f32]);
            }
        }
        let mut nodes = Vec::new();
        for iy in -4..=4 {
            for ix in -6..=6 {
                nodes.push([ix as f32 * 0.2 + 0.1, iy as f32 * 0.2 + 0.1, 2.0]);
            }
        }
        (depth, k, points, nodes)
    }

    #[test]
    fn wall_seen_head_on_overlaps_where_patches_meet() {
        let (depth, k, points, nodes) = wall();
        let gt = compute(
            &depth,
            &k,
            &points,
            &nodes,
            &Se3::identity(),
            &GtConfig::default(),
        )
        .unwrap();
        assert!(!gt.patch_pairs.is_empty());
        let pp = &gt.patch_pairs;
        for i in 0..pp.len() {
            let image_node = pp.image_nodes[i] as usize;
            let level = gt.image_patches.level_of(image_node).unwrap();
            assert_eq!(level.level as u8, pp.levels[i]);
            // Every pair is geometrically plausible: the point patch's centroid projects
            // near the image patch (a 128-point patch on a 4 px grid is a disk of ~26 px
            // radius, and 3.75 cm is 11 px at 2 m).
            let patch = gt.point_patches.patch(pp.point_nodes[i] as usize);
            let mut c = [0.0f64; 3];
            for &j in patch {
                for a in 0..3 {
                    c[a] += f64::from(points[j as usize][a]) / patch.len() as f64;
                }
            }
            let px = k.project(c, 0.1).unwrap();
            let [u0, v0, u1, v1] = level.bounds_uv(image_node);
            let slack = 40.0;
            assert!(
                px.u > u0 as f64 - slack
                    && px.u < u1 as f64 + slack
                    && px.v > v0 as f64 - slack
                    && px.v < v1 as f64 + slack,
                "pair {i}: centroid at {px:?}, patch {:?}",
                [u0, v0, u1, v1]
            );
            assert!(pp.image_overlaps[i] > 0.0 && pp.image_overlaps[i] <= 1.0);
            assert!(pp.point_overlaps[i] > 0.0 && pp.point_overlaps[i] <= 1.0);
        }
        // Sorted by (image node, point node), levels ascending.
        let keys: Vec<(u32, u32)> = pp
            .image_nodes
            .iter()
            .copied()
            .zip(pp.point_nodes.iter().copied())
            .collect();
        assert!(keys.windows(2).all(|w| w[0] < w[1]));
        // A node patch inside the view fully covered by the wall is seen completely: the
        // point side of its best level-2 image patch (80 px = 27 cm at 2 m) is large.
        let best_l2 = (0..pp.len())
            .filter(|&i| pp.levels[i] == 2)
            .map(|i| pp.point_overlaps[i])
            .fold(0.0f32, f32::max);
        assert!(best_l2 > 0.5, "{best_l2}");
    }

    #[test]
    fn wall_behind_its_depth_does_not_overlap() {
        let (depth, k, points, nodes) = wall();
        // Pushed 10 cm back: every point is > 3.75 cm from every pixel.
        let back = Se3::new(Rotation3::identity(), Vector3::new(0.0, 0.0, 0.1));
        let gt = compute(&depth, &k, &points, &nodes, &back, &GtConfig::default()).unwrap();
        assert!(gt.patch_pairs.is_empty());
        assert!(gt.pairs.is_empty());
    }

    #[test]
    fn overlap_ratios_match_a_brute_force_reference() {
        // A slanted wall with holes in the depth under a small rotation, on a 320x240 image
        // with 12x16 / 6x8 / 3x4 patches (the same 20 / 40 / 80 px blocks as 2D3D-MATR):
        // compare against the reference's algorithm, pair by pair (enclosing-sphere
        // prefilter, then nearest neighbours by brute force).
        let k = Intrinsics::new(292.5, 292.5, 160.0, 120.0).unwrap();
        let (w, h) = (320usize, 240usize);
        let mut depth = DepthMap::from_metres(w, h, vec![0.0; w * h]).unwrap();
        for v in 0..h {
            for u in 0..w {
                if (u / 25 + v / 35) % 5 != 0 {
                    depth.depth_m[v * w + u] = 2.0 + 0.0008 * u as f32;
                }
            }
        }
        let mut points = Vec::new();
        for v in (1..h).step_by(2) {
            for u in (1..w).step_by(2) {
                let z = 2.0 + 0.0008 * u as f64 + 0.01 * ((u * 7 + v * 3) % 5) as f64;
                let p = k.back_project(
                    glass_geometry::Pixel {
                        u: u as f64,
                        v: v as f64,
                    },
                    z,
                );
                points.push([p[0] as f32, p[1] as f32, p[2] as f32]);
            }
        }
        let nodes = glass_geometry::voxel::voxel_downsample(
            &points,
            0.2,
            glass_geometry::voxel::GridAnchor::FloorOfMin,
            glass_geometry::voxel::CellOrder::Lexicographic,
        )
        .unwrap();
        // The cloud frame is the camera frame moved by a small rigid motion.
        let camera_to_cloud = Se3::from_axis_angle(
            Vector3::new(0.0, 0.05, 0.02),
            Vector3::new(-0.05, 0.0, 0.03),
        );
        let points_cloud = camera_to_cloud.apply_points(&points);
        let nodes_cloud = camera_to_cloud.apply_points(&nodes);
        let t = camera_to_cloud.inverse();
        let config = GtConfig {
            patch_grid: crate::gt::PatchGrid {
                rows: 12,
                cols: 16,
                num_levels: 3,
                stride: 2,
            },
            ..GtConfig::default()
        };
        let gt = compute(&depth, &k, &points_cloud, &nodes_cloud, &t, &config).unwrap();
        let kf = IntrinsicsF32::new(&k);
        let cam = t.apply_points(&points_cloud);
        let r3 = config.radius_3d_m as f32;
        let r2 = config.radius_2d_px as f32;
        // Masked mean and enclosing radius, as the reference (mean = sum / (count + 1e-6)).
        let sphere = |pts: &[[f32; 3]]| {
            let mut c = [0.0f32; 3];
            for p in pts {
                for a in 0..3 {
                    c[a] += p[a];
                }
            }
            let c = c.map(|x| x / (pts.len() as f32 + 1e-6));
            let r = pts.iter().map(|&p| dist_f32(p, c)).fold(0.0f32, f32::max);
            (c, r)
        };
        let point_spheres: Vec<([f32; 3], f32)> = (0..nodes_cloud.len())
            .map(|node| {
                let pts: Vec<[f32; 3]> = gt
                    .point_patches
                    .patch(node)
                    .iter()
                    .map(|&j| cam[j as usize])
                    .collect();
                sphere(&pts)
            })
            .collect();
        let nearest = |q: [f32; 3], pts: &mut dyn Iterator<Item = (usize, [f32; 3])>| {
            pts.map(|(i, p)| (dist_f32(q, p), i))
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                .unwrap()
        };
        let mut want = Vec::new();
        let mut candidates = 0;
        for level in &gt.image_patches.levels {
            for image_node in level.first_node..level.first_node + level.num_nodes() {
                if !gt.image_patches.masks[image_node] {
                    continue;
                }
                // (hw, point (camera centre when invalid), valid)
                let pix: Vec<([f32; 2], [f32; 3], bool)> = level
                    .candidate_pixels(image_node, w)
                    .iter()
                    .map(|&f| {
                        let (u, v) = (f as usize % w, f as usize / w);
                        let hw = [v as f32, u as f32];
                        match valid_depth(&depth, f as usize, 6.0) {
                            Some(z) => (hw, back_project_f32(&kf, u, v, z), true),
                            None => (hw, [0.0; 3], false),
                        }
                    })
                    .collect();
                let valid_pts: Vec<[f32; 3]> = pix.iter().filter(|x| x.2).map(|x| x.1).collect();
                let (ci, ri) = sphere(&valid_pts);
                for (node, &(cp, rp)) in point_spheres.iter().enumerate() {
                    if !gt.point_patches.masks[node] || ri + rp + r3 - dist_f32(ci, cp) <= 0.0 {
                        continue;
                    }
                    candidates += 1;
                    let patch = gt.point_patches.patch(node);
                    let mut img_hits = 0;
                    for &(hw, p, ok) in &pix {
                        if !ok {
                            continue;
                        }
                        let (d, j) =
                            nearest(p, &mut patch.iter().map(|&j| (j as usize, cam[j as usize])));
                        if d < r3 && dist2_f32(hw, project_hw_f32(&kf, cam[j])) < r2 {
                            img_hits += 1;
                        }
                    }
                    let mut pt_hits = 0;
                    for &j in patch {
                        let q = cam[j as usize];
                        let (d, c) = nearest(q, &mut pix.iter().map(|x| x.1).enumerate());
                        if pix[c].2 && d < r3 && dist2_f32(project_hw_f32(&kf, q), pix[c].0) < r2 {
                            pt_hits += 1;
                        }
                    }
                    if img_hits > 0 && pt_hits > 0 {
                        want.push((
                            image_node as u32,
                            node as u32,
                            img_hits as f32 / valid_pts.len() as f32,
                            pt_hits as f32 / patch.len() as f32,
                        ));
                    }
                }
            }
        }
        let pp = &gt.patch_pairs;
        let got: Vec<(u32, u32, f32, f32)> = (0..pp.len())
            .map(|i| {
                (
                    pp.image_nodes[i],
                    pp.point_nodes[i],
                    pp.image_overlaps[i],
                    pp.point_overlaps[i],
                )
            })
            .collect();
        assert!(
            want.len() > 100 && candidates > want.len(),
            "{} of {candidates}",
            want.len()
        );
        assert_eq!(got, want);
    }
}
