//! Registration metrics exactly as the 2D3D-MATR evaluation computes them
//! (`experiments/*/eval.py`, `vision3d/array_ops/metrics.py`; reference-2d3dmatr.md §6), plus
//! the GLASS paper's Euler-angle RRE, and their per-scene and macro aggregation ([`report`]).
//!
//! Per pair:
//! - PIR, two labelled definitions: [`patch_inlier_ratio_gt_membership`] (eval.py: a predicted
//!   patch pair is correct when it is in the ground-truth list, i.e. both overlaps > 0; the
//!   table numbers) and [`patch_inlier_ratio_min_overlap`] (the paper's text and the training
//!   logger: min overlap > 0.3).
//! - IR: fraction of correspondences with |T_gt p - q| < 5 cm, q the back-projected pixel
//!   ([`inlier_ratio`]; invalid depth gives q = 0, an outlier, as eval.py).
//! - FMR hit: IR >= 0.1 (the code's >=; the paper writes >).
//! - RR hit: RMSE < 0.1 m, RMSE = sqrt(mean |T_gt p - T_est p|^2) over the fragment points (true
//!   RMS, [`registration_rmse_m`]).
//! - RRE: geodesic angle of R_est^T R_gt in degrees ([`relative_rotation_error_deg`]); also the
//!   GLASS paper's sum of |Euler angles| of R_gt^-1 R_est ([`relative_rotation_error_euler_sum_deg`]).
//! - RTE: |t_gt - t_est| in metres of the cloud-to-camera transforms.
//!
//! RRE and RTE are aggregated over the successful (registered) pairs only.

pub mod report;

use std::collections::HashMap;

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::camera::{DepthMap, Intrinsics, Pixel};
use crate::pnp::CloudPoint;
use crate::se3::Se3;

pub use report::{EvaluationReport, FixedPoseBaseline, SceneMetrics};

/// IR: a correspondence is an inlier when its 3D distance under the ground truth is below this.
pub const INLIER_DISTANCE_M: f64 = 0.05;
/// FMR: a pair counts when its IR is at least this.
pub const FEATURE_MATCHING_MIN_IR: f64 = 0.1;
/// RR: a pair is registered when its RMSE is below this.
pub const REGISTRATION_MAX_RMSE_M: f64 = 0.1;
/// PIR (paper definition): a patch pair is correct when its smaller overlap exceeds this.
pub const PATCH_MIN_OVERLAP: f64 = 0.3;

/// A ground-truth patch pair with its bilateral overlap ratios (image side, cloud side), as
/// `get_2d3d_node_correspondences` returns them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PatchPairOverlap {
    pub image_patch: usize,
    pub cloud_patch: usize,
    /// Fraction of the image patch's valid pixels that overlap the cloud patch.
    pub image_overlap: f64,
    /// Fraction of the cloud patch's points that overlap the image patch.
    pub cloud_overlap: f64,
}

/// PIR as eval.py computes it (the numbers of the tables): the fraction of `predicted`
/// (image patch, cloud patch) pairs present in the ground-truth list, which holds the pairs
/// with both overlaps > 0. Duplicates count as often as they appear; 0 when `predicted` is
/// empty.
pub fn patch_inlier_ratio_gt_membership(
    predicted: &[(usize, usize)],
    ground_truth: &[PatchPairOverlap],
) -> f64 {
    patch_inlier_ratio(predicted, ground_truth, |g| {
        g.image_overlap > 0.0 && g.cloud_overlap > 0.0
    })
}

/// PIR as the GLASS paper defines it (and 2D3D-MATR's validation logger computes it): the
/// fraction of `predicted` pairs whose ground-truth min(image overlap, cloud overlap) exceeds
/// `min_overlap` (use [`PATCH_MIN_OVERLAP`] = 0.3). 0 when `predicted` is empty.
pub fn patch_inlier_ratio_min_overlap(
    predicted: &[(usize, usize)],
    ground_truth: &[PatchPairOverlap],
    min_overlap: f64,
) -> f64 {
    patch_inlier_ratio(predicted, ground_truth, |g| {
        g.image_overlap.min(g.cloud_overlap) > min_overlap
    })
}

fn patch_inlier_ratio(
    predicted: &[(usize, usize)],
    ground_truth: &[PatchPairOverlap],
    correct: impl Fn(&PatchPairOverlap) -> bool,
) -> f64 {
    if predicted.is_empty() {
        return 0.0;
    }
    let positives: HashMap<(usize, usize), ()> = ground_truth
        .iter()
        .filter(|g| correct(g))
        .map(|g| ((g.image_patch, g.cloud_patch), ()))
        .collect();
    let hits = predicted
        .iter()
        .filter(|pair| positives.contains_key(pair))
        .count();
    hits as f64 / predicted.len() as f64
}

/// Camera-frame points of correspondence pixels: back-projection at the depth of the nearest
/// pixel (pixels are integer (column, row) positions in 2D3D-MATR's output). Pixels with no
/// valid depth, or outside the image, give (0, 0, 0) as in eval.py, which then counts as an
/// IR outlier.
pub fn back_project_pixels(
    pixels: &[Pixel],
    depth: &DepthMap,
    intrinsics: &Intrinsics,
) -> Vec<[f64; 3]> {
    pixels
        .iter()
        .map(|p| {
            let (u, v) = (p.u.round(), p.v.round());
            if !(u >= 0.0 && v >= 0.0) {
                return [0.0; 3];
            }
            match depth.get(u as usize, v as usize) {
                Some(d) => intrinsics.back_project(*p, d as f64),
                None => [0.0; 3],
            }
        })
        .collect()
}

/// IR: the fraction of correspondences (`points_cloud[i]`, `points_camera[i]`) with
/// |cloud_to_camera_gt(p) - q| < `max_distance_m` ([`INLIER_DISTANCE_M`] = 5 cm). 0 for no
/// correspondences; extra entries of the longer slice are ignored.
pub fn inlier_ratio<P: CloudPoint>(
    points_cloud: &[P],
    points_camera: &[[f64; 3]],
    cloud_to_camera_gt: &Se3,
    max_distance_m: f64,
) -> f64 {
    let n = points_cloud.len().min(points_camera.len());
    if n == 0 {
        return 0.0;
    }
    let max_sq = max_distance_m * max_distance_m;
    let inliers = points_cloud
        .iter()
        .zip(points_camera)
        .filter(|(p, q)| {
            let r = cloud_to_camera_gt.apply(p.xyz());
            let d = [r[0] - q[0], r[1] - q[1], r[2] - q[2]];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < max_sq
        })
        .count();
    inliers as f64 / n as f64
}

/// FMR membership of one pair: IR >= [`FEATURE_MATCHING_MIN_IR`] (the code's >=).
pub fn is_feature_match(inlier_ratio: f64) -> bool {
    inlier_ratio >= FEATURE_MATCHING_MIN_IR
}

/// RMSE in metres between the fragment points mapped by the ground truth and by the estimate:
/// sqrt(mean_i |T_gt p_i - T_est p_i|^2) (true RMS, as eval.py). NaN for no points.
pub fn registration_rmse_m<P: CloudPoint>(
    fragment_points: &[P],
    cloud_to_camera_gt: &Se3,
    cloud_to_camera_est: &Se3,
) -> f64 {
    if fragment_points.is_empty() {
        return f64::NAN;
    }
    // T_gt p - T_est p = (R_gt - R_est) p + (t_gt - t_est): one 3x3 product per point.
    let dr: Matrix3<f64> =
        cloud_to_camera_gt.rotation.matrix() - cloud_to_camera_est.rotation.matrix();
    let dt = cloud_to_camera_gt.translation - cloud_to_camera_est.translation;
    let sum_sq: f64 = fragment_points
        .iter()
        .map(|p| {
            let [x, y, z] = p.xyz();
            (0..3)
                .map(|r| {
                    let d = dr[(r, 0)] * x + dr[(r, 1)] * y + dr[(r, 2)] * z + dt[r];
                    d * d
                })
                .sum::<f64>()
        })
        .sum();
    (sum_sq / fragment_points.len() as f64).sqrt()
}

/// RRE as the code computes it: the geodesic angle arccos((tr(R_est^T R_gt) - 1) / 2), degrees.
pub fn relative_rotation_error_deg(cloud_to_camera_gt: &Se3, cloud_to_camera_est: &Se3) -> f64 {
    cloud_to_camera_est.rotation_error_deg(cloud_to_camera_gt)
}

/// RRE as the GLASS paper writes it: sum_i |r(i)| of the Euler angles r of R_gt^-1 R_est, in
/// degrees. Convention: SciPy's `Rotation.as_euler('xzy', degrees=True)` (extrinsic x, then z,
/// then y; R = Ry(c) Rz(b) Rx(a)), the one the I2P family's evaluation code uses (CorrI2P
/// `get_P_diff`, which applies it to R_est^-1 R_gt; the two agree to first order). Not a
/// metric on rotations: it depends on the axes and exceeds the geodesic angle.
pub fn relative_rotation_error_euler_sum_deg(
    cloud_to_camera_gt: &Se3,
    cloud_to_camera_est: &Se3,
) -> f64 {
    let difference = cloud_to_camera_gt.rotation.inverse() * cloud_to_camera_est.rotation;
    euler_xzy_extrinsic_deg(difference.matrix())
        .iter()
        .map(|a| a.abs())
        .sum()
}

/// Euler angles [a, b, c] (degrees) with R = Ry(c) Rz(b) Rx(a), b in [-90, 90]: SciPy's
/// `as_euler('xzy')`. In gimbal lock (|b| = 90) the third angle is set to 0, as SciPy does.
pub fn euler_xzy_extrinsic_deg(r: &Matrix3<f64>) -> [f64; 3] {
    // R = Ry(c) Rz(b) Rx(a) has R10 = sin b, R11 = cos b cos a, R12 = -cos b sin a,
    // R00 = cos c cos b, R20 = -sin c cos b.
    let sin_b = r[(1, 0)].clamp(-1.0, 1.0);
    let b = sin_b.asin();
    if (1.0 - sin_b.abs()) < 1e-12 {
        // cos b = 0: with c = 0, R = Rz(b) Rx(a) and a = atan2(R21, R22).
        let a = r[(2, 1)].atan2(r[(2, 2)]);
        return [a.to_degrees(), b.to_degrees(), 0.0];
    }
    let a = (-r[(1, 2)]).atan2(r[(1, 1)]);
    let c = (-r[(2, 0)]).atan2(r[(0, 0)]);
    [a.to_degrees(), b.to_degrees(), c.to_degrees()]
}

/// RTE: |t_gt - t_est| in metres of the cloud-to-camera transforms.
pub fn relative_translation_error_m(cloud_to_camera_gt: &Se3, cloud_to_camera_est: &Se3) -> f64 {
    cloud_to_camera_est.translation_error_m(cloud_to_camera_gt)
}

/// Both PIR definitions of one pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PatchInlierRatios {
    /// eval.py: membership of the ground-truth list (both overlaps > 0).
    pub gt_membership: f64,
    /// GLASS paper / validation logger: min overlap > 0.3.
    pub min_overlap_0p3: f64,
}

impl PatchInlierRatios {
    pub fn compute(predicted: &[(usize, usize)], ground_truth: &[PatchPairOverlap]) -> Self {
        Self {
            gt_membership: patch_inlier_ratio_gt_membership(predicted, ground_truth),
            min_overlap_0p3: patch_inlier_ratio_min_overlap(
                predicted,
                ground_truth,
                PATCH_MIN_OVERLAP,
            ),
        }
    }
}

/// The registration errors of one pair with an estimated pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RegistrationErrors {
    /// RMSE over the fragment points, metres.
    pub rmse_m: f64,
    /// Geodesic RRE, degrees.
    pub rre_deg: f64,
    /// GLASS paper RRE (sum of |Euler xzy angles|), degrees.
    pub rre_euler_sum_deg: f64,
    /// RTE, metres.
    pub rte_m: f64,
}

impl RegistrationErrors {
    pub fn compute<P: CloudPoint>(
        fragment_points: &[P],
        cloud_to_camera_gt: &Se3,
        cloud_to_camera_est: &Se3,
    ) -> Self {
        Self {
            rmse_m: registration_rmse_m(fragment_points, cloud_to_camera_gt, cloud_to_camera_est),
            rre_deg: relative_rotation_error_deg(cloud_to_camera_gt, cloud_to_camera_est),
            rre_euler_sum_deg: relative_rotation_error_euler_sum_deg(
                cloud_to_camera_gt,
                cloud_to_camera_est,
            ),
            rte_m: relative_translation_error_m(cloud_to_camera_gt, cloud_to_camera_est),
        }
    }

    /// RR membership: RMSE < [`REGISTRATION_MAX_RMSE_M`].
    pub fn is_registered(&self) -> bool {
        self.rmse_m < REGISTRATION_MAX_RMSE_M
    }
}

/// Everything measured on one image-cloud pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairMetrics {
    pub scene: String,
    /// `None` when the pair has no patch-level data (PIR is then left out of the means).
    pub pir: Option<PatchInlierRatios>,
    /// IR in [0, 1].
    pub inlier_ratio: f64,
    /// `None` when no pose was estimated (fewer than 4 correspondences, PnP failure): the pair
    /// is not registered.
    pub registration: Option<RegistrationErrors>,
}

impl PairMetrics {
    pub fn feature_matched(&self) -> bool {
        is_feature_match(self.inlier_ratio)
    }

    pub fn registered(&self) -> bool {
        self.registration.is_some_and(|r| r.is_registered())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn euler_round_trip() {
        let (a, b, c) = (0.3f64, -0.7f64, 1.1f64);
        let r = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), c)
            * Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), b)
            * Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), a);
        let e = euler_xzy_extrinsic_deg(r.matrix());
        for (got, want) in e.iter().zip([a, b, c]) {
            assert!((got - want.to_degrees()).abs() < 1e-9, "{e:?}");
        }
    }
}
