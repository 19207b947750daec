//! Ground truth of an image / point-cloud pair, as 2D3D-MATR computes it
//! (shared/design/reference-2d3dmatr.md §2).
//!
//! Inputs everywhere: the image's [`DepthMap`] (metres, 0 = invalid; depths beyond
//! [`GtConfig::max_depth_m`] also count as invalid), its [`Intrinsics`], the fragment's points in
//! the fragment (cloud) frame and `cloud_to_camera` (maps fragment points into the image's camera
//! frame, x_cam = R p + t; the reference's `transform` / `cloud_to_image`).
//!
//! - [`pairs`]: pixel-point pairs by mutual nearest neighbours in 3D, kept when 3D < 3.75 cm and
//!   2D < 8 px (vision3d `get_2d3d_correspondences_mutual`).
//! - [`patches`]: the image patch pyramid (24x32, 12x16, 6x8 patches of stride-2 pixels) and the
//!   point patches (point-to-node partition, at most 128 points per node).
//! - [`overlap`]: the bilateral patch overlap of every image patch / point patch pair (2D3D-MATR
//!   `get_2d3d_node_correspondences`).
//! - [`masks`]: the positive / negative / safe masks of the coarse and fine circle losses.
//! - [`augment`]: the training augmentation (small rigid perturbation + jitter), which updates
//!   `cloud_to_camera` so that the ground truth stays consistent.
//!
//! [`compute`] runs pairs, patches and overlaps in one go, sharing the camera-frame cloud and its
//! k-d tree. Pixel convention at the public boundary: `u` = column, `v` = row; fields that hold
//! the reference's `(h, w)` order say so in their name.

pub mod augment;
pub mod masks;
pub mod normal_labels;
pub mod overlap;
pub mod pairs;
pub mod patches;

use glass_geometry::knn::KdTree3;
use glass_geometry::{DepthMap, Intrinsics, Se3};

use crate::error::{DataError, Result};

pub use augment::{augment_cloud, AugmentConfig, AugmentedCloud};
pub use masks::{
    coarse_masks, fine_masks, sample_fine_pairs, CoarseMaskConfig, CoarseMasks, FineMaskConfig,
    FineMasks, NegativeRule,
};
pub use normal_labels::{
    image_normal_labels, perturb_depth, read_pseudo_depth, DepthSource, NormalLabelMethod,
    NormalLabels, PseudoDepthKind, PseudoDepthManifest,
};
pub use overlap::{patch_correspondences, PatchCorrespondences};
pub use pairs::{pixel_point_pairs, PixelPointPairs};
pub use patches::{ImagePatches, PatchGrid, PatchLevel, PointPatches};

/// How the row coordinate of a pixel is formed when the depth map is back-projected for the
/// pixel-point pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RowConvention {
    /// `v = row` (what the network's torch `back_project` and every pinhole camera do).
    #[default]
    Integer,
    /// `v = flat_index / width = row + column / width` (true division): the quirk of vision3d's
    /// numpy `back_project`, which the reference dataset uses for its pixel-point pairs. It
    /// moves every back-projected point by `column / width` pixels (< 1 px) down the image,
    /// i.e. by up to `z / fy` (≈ 3.4 mm at 2 m) in camera y. Use it to reproduce the reference's
    /// pairs exactly; it changes which points are mutual nearest neighbours (on the reference
    /// fixture 658 of 1940 pairs differ, 634 of them by one row; `tests/gt_matr_parity.rs`).
    ReferenceTrueDivision,
}

/// Settings of the ground truth. [`GtConfig::default`] is 2D3D-MATR's.
#[derive(Debug, Clone, PartialEq)]
pub struct GtConfig {
    /// A pixel and a point match when closer than this in 3D (m; 0.0375).
    pub radius_3d_m: f64,
    /// ... and closer than this in the image (px; 8).
    pub radius_2d_px: f64,
    /// Depths beyond this are invalid (m; 6).
    pub max_depth_m: f32,
    /// Row convention of the pixel-point pairs' back-projection (not of the patches: the
    /// reference's patch ground truth uses integer rows).
    pub row_convention: RowConvention,
    /// The image patch pyramid.
    pub patch_grid: PatchGrid,
    /// At most this many points per point patch (128).
    pub max_points_per_patch: usize,
    /// A point patch is valid when it holds more than this many points (5).
    pub min_node_size: usize,
}

impl Default for GtConfig {
    fn default() -> Self {
        Self {
            radius_3d_m: 0.0375,
            radius_2d_px: 8.0,
            max_depth_m: 6.0,
            row_convention: RowConvention::Integer,
            patch_grid: PatchGrid::MATR,
            max_points_per_patch: 128,
            min_node_size: 5,
        }
    }
}

impl GtConfig {
    /// Checks the numbers: radii finite and > 0, depth limit > 0, at least one point per patch.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(invalid(format!("{name} = {x} must be finite and > 0")))
            }
        };
        positive("radius_3d_m", self.radius_3d_m)?;
        positive("radius_2d_px", self.radius_2d_px)?;
        positive("max_depth_m", f64::from(self.max_depth_m))?;
        if self.max_points_per_patch == 0 {
            return Err(invalid("max_points_per_patch must be >= 1".into()));
        }
        self.patch_grid.validate()
    }
}

/// Everything the losses need for one pair.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// Pixel-point pairs (the fine loss samples them).
    pub pairs: PixelPointPairs,
    /// The image patch pyramid with its validity masks.
    pub image_patches: ImagePatches,
    /// The point patches of the coarse nodes.
    pub point_patches: PointPatches,
    /// Image patch / point patch pairs with both overlap ratios > 0 (the coarse loss).
    pub patch_pairs: PatchCorrespondences,
}

impl GroundTruth {
    /// The coarse-loss masks over all image nodes x point nodes (see [`masks`]).
    pub fn coarse_masks(&self, config: &CoarseMaskConfig) -> Result<CoarseMasks> {
        coarse_masks(
            &self.patch_pairs,
            self.image_patches.num_nodes(),
            self.point_patches.num_nodes,
            config,
        )
    }
}

/// Computes the whole ground truth of one pair.
///
/// - `points_cloud`: `(N0, 3)` fine points (stage 0 of the graph pyramid), fragment frame, m;
/// - `nodes_cloud`: `(M, 3)` coarse nodes (the coarsest stage, 20 cm voxels), fragment frame, m;
/// - `cloud_to_camera`: fragment frame -> the image's camera frame.
///
/// Errors ([`DataError::GroundTruth`]): empty or non-finite clouds, an image size the patch
/// grid does not divide, an invalid config.
pub fn compute(
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    points_cloud: &[[f32; 3]],
    nodes_cloud: &[[f32; 3]],
    cloud_to_camera: &Se3,
    config: &GtConfig,
) -> Result<GroundTruth> {
    config.validate()?;
    let image_patches = ImagePatches::new(depth, &config.patch_grid, config.max_depth_m)?;
    let point_patches = PointPatches::partition(
        points_cloud,
        nodes_cloud,
        config.max_points_per_patch,
        config.min_node_size,
    )?;
    let camera = CameraCloud::new(points_cloud, cloud_to_camera)?;
    let (pairs, patch_pairs) = rayon::join(
        || pairs::pairs_with_cloud(depth, intrinsics, &camera, config),
        || {
            overlap::correspondences_with_cloud(
                depth,
                intrinsics,
                &camera,
                &image_patches,
                &point_patches,
                config,
            )
        },
    );
    Ok(GroundTruth {
        pairs: pairs?,
        image_patches,
        point_patches,
        patch_pairs: patch_pairs?,
    })
}

/// The fragment in the camera frame with its k-d tree (shared by pairs and overlaps).
pub(crate) struct CameraCloud {
    /// `(N, 3)` camera-frame points (f32, transformed in f64).
    pub points: Vec<[f32; 3]>,
    pub tree: KdTree3,
}

impl CameraCloud {
    pub(crate) fn new(points_cloud: &[[f32; 3]], cloud_to_camera: &Se3) -> Result<Self> {
        check_points(points_cloud, "fine points")?;
        check_transform(cloud_to_camera)?;
        let points = cloud_to_camera.apply_points(points_cloud);
        let tree = KdTree3::new(&points)?;
        Ok(Self { points, tree })
    }
}

pub(crate) fn invalid(reason: String) -> DataError {
    DataError::GroundTruth { reason }
}

/// Non-empty, finite points.
pub(crate) fn check_points(points: &[[f32; 3]], what: &str) -> Result<()> {
    if points.is_empty() {
        return Err(invalid(format!("the {what} are empty")));
    }
    if points.len() >= u32::MAX as usize {
        return Err(invalid(format!(
            "{} {what}: at most u32::MAX - 1 points are supported",
            points.len()
        )));
    }
    if let Some(i) = points.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(invalid(format!(
            "{what} {i} is not finite: {:?}",
            points[i]
        )));
    }
    Ok(())
}

pub(crate) fn check_transform(t: &Se3) -> Result<()> {
    let finite = t.rotation.matrix().iter().all(|x| x.is_finite())
        && t.translation.iter().all(|x| x.is_finite());
    if finite {
        Ok(())
    } else {
        Err(invalid("cloud_to_camera has non-finite entries".into()))
    }
}

/// Depth of pixel `i` (row-major) if valid: > 0 and <= `max_depth_m` (the reference sets
/// z > limit to 0, then keeps z > 0).
#[inline]
pub(crate) fn valid_depth(depth: &DepthMap, i: usize, max_depth_m: f32) -> Option<f32> {
    let z = depth.depth_m[i];
    (z > 0.0 && z <= max_depth_m).then_some(z)
}

/// The reference's torch back-projection in f32: `x = (u - cx) * z / fx`, `y = (v - cy) * z / fy`
/// with integer `u`, `v`, every operation rounded to f32 as torch does.
#[inline]
pub(crate) fn back_project_f32(k: &IntrinsicsF32, u: usize, v: usize, z: f32) -> [f32; 3] {
    [
        (u as f32 - k.cx) * z / k.fx,
        (v as f32 - k.cy) * z / k.fy,
        z,
    ]
}

/// The reference's torch `render(..., rounding=False)` in f32: `(h, w)` =
/// `(fy y / max(z, 1e-8) + cy, fx x / max(z, 1e-8) + cx)`.
#[inline]
pub(crate) fn project_hw_f32(k: &IntrinsicsF32, p: [f32; 3]) -> [f32; 2] {
    let z = p[2].max(1e-8);
    [k.fy * p[1] / z + k.cy, k.fx * p[0] / z + k.cx]
}

/// Intrinsics rounded to f32 (the reference casts them to float32 for the network).
#[derive(Debug, Clone, Copy)]
pub(crate) struct IntrinsicsF32 {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl IntrinsicsF32 {
    pub(crate) fn new(k: &Intrinsics) -> Self {
        Self {
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
        }
    }
}

/// Euclidean distance of two f32 points, computed in f64 and rounded to f32 (an exact f32
/// k-NN's distance).
#[inline]
pub(crate) fn dist_f32(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = |i: usize| f64::from(a[i]) - f64::from(b[i]);
    (d(0) * d(0) + d(1) * d(1) + d(2) * d(2)).sqrt() as f32
}

/// 2D distance in f32, as `torch.linalg.norm` of a float32 difference.
#[inline]
pub(crate) fn dist2_f32(a: [f32; 2], b: [f32; 2]) -> f32 {
    let (dh, dw) = (a[0] - b[0], a[1] - b[1]);
    (dh * dh + dw * dw).sqrt()
}

/// Inclusive pixel ranges `[u_lo, u_hi, v_lo, v_hi]`, clipped to the image, holding the
/// projection of every point within `radius_m` of the camera-frame point `q` (m), widened by
/// `margin_px`; `None` when no such pixel exists (the window misses the image, or `q` is too
/// far behind the camera for a point in front of it to be that close).
///
/// For `|p - q| <= r` and `z_p >= z_q - r > 0`: `u_p - u_q = fx (dx - a dz) / z_p` with
/// `a = x_q / z_q`, and `|dx - a dz| <= r sqrt(1 + a^2)`, so the column moves by at most
/// `fx r sqrt(1 + a^2) / (z_q - r)` (rows likewise). When `z_q <= r` the whole image is
/// returned.
pub(crate) fn pixel_window(
    q: [f64; 3],
    k: &Intrinsics,
    radius_m: f64,
    width: usize,
    height: usize,
    margin_px: f64,
) -> Option<[usize; 4]> {
    let [x, y, z] = q;
    if z + radius_m <= 0.0 || width == 0 || height == 0 {
        return None;
    }
    if z - radius_m <= 0.0 {
        return Some([0, width - 1, 0, height - 1]);
    }
    let range = |centre: f64, half: f64, len: usize| -> Option<(usize, usize)> {
        let lo = (centre - half - margin_px).floor().max(0.0);
        let hi = (centre + half + margin_px).ceil().min(len as f64 - 1.0);
        (lo <= hi).then_some((lo as usize, hi as usize))
    };
    let (a, b) = (x / z, y / z);
    let near = z - radius_m;
    let (u_lo, u_hi) = range(
        k.fx * a + k.cx,
        k.fx * radius_m * (1.0 + a * a).sqrt() / near,
        width,
    )?;
    let (v_lo, v_hi) = range(
        k.fy * b + k.cy,
        k.fy * radius_m * (1.0 + b * b).sqrt() / near,
        height,
    )?;
    Some([u_lo, u_hi, v_lo, v_hi])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_validation_rejects_bad_numbers() {
        assert!(GtConfig::default().validate().is_ok());
        let bad = GtConfig {
            radius_3d_m: f64::NAN,
            ..GtConfig::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("radius_3d_m"));
        let bad = GtConfig {
            max_points_per_patch: 0,
            ..GtConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn pixel_window_holds_every_close_point() {
        let k = Intrinsics::KINECT_V1;
        let r = 0.0375;
        let q = [0.4, -0.3, 1.3];
        let [u_lo, u_hi, v_lo, v_hi] = pixel_window(q, &k, r, 640, 480, 0.0).unwrap();
        // Points on the sphere of radius r around q project inside the window.
        for i in 0..2000 {
            let (t, p) = (i as f64 * 0.7, i as f64 * 1.3);
            let d = [t.sin() * p.cos(), t.sin() * p.sin(), t.cos()];
            let s = [q[0] + r * d[0], q[1] + r * d[1], q[2] + r * d[2]];
            let px = k.project(s, 0.0).unwrap();
            assert!(px.u >= u_lo as f64 && px.u <= u_hi as f64, "{px:?}");
            assert!(px.v >= v_lo as f64 && px.v <= v_hi as f64, "{px:?}");
        }
        assert!(u_hi - u_lo < 60 && v_hi - v_lo < 60);
        assert_eq!(
            pixel_window([0.0, 0.0, 0.01], &k, r, 640, 480, 0.0),
            Some([0, 639, 0, 479])
        );
        assert_eq!(pixel_window([0.0, 0.0, -1.0], &k, r, 640, 480, 0.0), None);
        assert_eq!(pixel_window([10.0, 0.0, 1.0], &k, r, 640, 480, 0.0), None);
    }

    #[test]
    fn rejects_empty_and_non_finite_clouds() {
        let t = Se3::identity();
        assert!(CameraCloud::new(&[], &t).is_err());
        let msg = CameraCloud::new(&[[0.0, f32::NAN, 1.0]], &t)
            .err()
            .unwrap()
            .to_string();
        assert!(msg.contains("not finite"), "{msg}");
    }
}
