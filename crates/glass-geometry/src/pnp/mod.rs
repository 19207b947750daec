//! PnP-RANSAC: the pose of a camera from 3D-2D correspondences with outliers.
//!
//! Given points in the cloud (fragment) frame, the pixels they were matched to (u = column,
//! v = row) and the pinhole [`Intrinsics`], [`solve_pnp_ransac`] estimates `cloud_to_camera`,
//! the rigid transform that maps cloud points into the camera frame (the direction of
//! 2D3D-MATR's `cloud_to_image`).
//!
//! Two modes ([`PnpMode`]):
//! - [`PnpMode::LambdaTwist`] (default): 3-point samples solved by Lambda Twist P3P
//!   ([`p3p`]), a sequential probability ratio test (SPRT) that rejects bad hypotheses after a
//!   few points, local optimisation (EPnP + Levenberg-Marquardt on the inliers) whenever a new
//!   best hypothesis appears, and a final LM refinement. Confidence 0.999, 8 px, cap 50000.
//! - [`PnpMode::OpenCvP3p`]: what `cv2.solvePnPRansac(..., flags=SOLVEPNP_P3P)` does, the call
//!   2D3D-MATR and GLASS evaluate with: 4-point samples (P3P on three, the fourth picks the
//!   root), plain inlier counting, OpenCV's iteration update, then an EPnP refit on the
//!   RANSAC inliers ([`mod@epnp`]). Use [`PnpRansacOptions::opencv_compatible`] (confidence 0.99,
//!   8 px, 50000 iterations) to set numbers beside the paper's.
//!
//! Both are single-threaded and seeded: the same input and seed give a bit-identical pose.
//! Bad input (fewer than 4 correspondences, mismatched lengths, non-finite values, identical
//! or collinear points) and "no pose found" are typed errors ([`PnpFailure`]), never panics.

pub mod epnp;
pub mod p3p;
pub mod refine;
pub mod synthetic;

mod data;
mod ransac;

use serde::{Deserialize, Serialize};

use crate::camera::{Intrinsics, Pixel};
use crate::error::{GeometryError, Result};
use crate::se3::Se3;

pub use epnp::epnp;
pub use p3p::{lambda_twist, P3pSolutions};
pub use refine::{refine_pose_lm, LmOptions, LmOutcome};

/// The smallest number of correspondences PnP-RANSAC accepts (as 2D3D-MATR's evaluation: fewer
/// than 4 is a failed registration).
pub const MIN_CORRESPONDENCES: usize = 4;

/// A 3D point type accepted as PnP input: `[f32; 3]` or `[f64; 3]`, metres, cloud frame.
pub trait CloudPoint: Copy {
    /// The point as f64 (x, y, z).
    fn xyz(self) -> [f64; 3];
}

impl CloudPoint for [f64; 3] {
    #[inline]
    fn xyz(self) -> [f64; 3] {
        self
    }
}

impl CloudPoint for [f32; 3] {
    #[inline]
    fn xyz(self) -> [f64; 3] {
        [self[0] as f64, self[1] as f64, self[2] as f64]
    }
}

/// Which RANSAC to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PnpMode {
    /// 3-point Lambda Twist samples, SPRT, local optimisation, final LM (the fast default).
    LambdaTwist,
    /// OpenCV's `solvePnPRansac` with `SOLVEPNP_P3P`: 4-point samples, inlier counting, EPnP
    /// refit on the inliers, no LM (parity with the paper's numbers).
    OpenCvP3p,
}

/// Options of [`solve_pnp_ransac`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PnpRansacOptions {
    pub mode: PnpMode,
    /// A correspondence is an inlier when its reprojection error is at most this, in pixels.
    pub reproj_threshold_px: f64,
    /// Stop once an all-inlier sample has been drawn with this probability (0 < p < 1).
    pub confidence: f64,
    /// Hard cap on the number of samples drawn.
    pub max_iterations: usize,
    /// Seed of the sampler (ChaCha8). Same input + same seed = bit-identical result.
    pub seed: u64,
    /// [`PnpMode::LambdaTwist`] only: local optimisation (EPnP + LM on the inliers) whenever a
    /// new best hypothesis is found, and an LM refinement of the final pose.
    pub local_optimisation: bool,
    /// [`PnpMode::LambdaTwist`] only: reject bad hypotheses early with Wald's SPRT.
    pub sprt: bool,
}

impl Default for PnpRansacOptions {
    fn default() -> Self {
        Self {
            mode: PnpMode::LambdaTwist,
            reproj_threshold_px: 8.0,
            confidence: 0.999,
            max_iterations: 50_000,
            seed: 0,
            local_optimisation: true,
            sprt: true,
        }
    }
}

impl PnpRansacOptions {
    /// The paper's call: `cv2.solvePnPRansac(points, pixels, K, zeros(4), iterationsCount=50000,
    /// reprojectionError=8.0, flags=SOLVEPNP_P3P)` with OpenCV's default confidence 0.99.
    pub fn opencv_compatible() -> Self {
        Self {
            mode: PnpMode::OpenCvP3p,
            reproj_threshold_px: 8.0,
            confidence: 0.99,
            max_iterations: 50_000,
            seed: 0,
            local_optimisation: false,
            sprt: false,
        }
    }

    /// The same options with another seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    fn validate(&self) -> Result<()> {
        let invalid = |name: &'static str, value: String, reason: &str| {
            Err(GeometryError::InvalidParameter {
                name,
                value,
                reason: reason.to_owned(),
            })
        };
        if !(self.reproj_threshold_px.is_finite() && self.reproj_threshold_px > 0.0) {
            return invalid(
                "reproj_threshold_px",
                self.reproj_threshold_px.to_string(),
                "must be a positive number of pixels",
            );
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return invalid(
                "confidence",
                self.confidence.to_string(),
                "must lie strictly between 0 and 1",
            );
        }
        if self.max_iterations == 0 {
            return invalid("max_iterations", "0".into(), "must be at least 1");
        }
        Ok(())
    }
}

/// The result of a successful [`solve_pnp_ransac`].
#[derive(Debug, Clone, PartialEq)]
pub struct PnpSolution {
    /// Maps cloud-frame points into the camera frame (x right, y down, z forward).
    pub cloud_to_camera: Se3,
    /// One flag per correspondence: reprojection error <= the threshold (and, in
    /// [`PnpMode::LambdaTwist`], in front of the camera) under the returned pose. In
    /// [`PnpMode::OpenCvP3p`] this is the RANSAC consensus set the EPnP refit used, as OpenCV
    /// returns it.
    pub inlier_mask: Vec<bool>,
    /// Number of `true` entries of `inlier_mask`.
    pub inlier_count: usize,
    /// Samples drawn (RANSAC iterations).
    pub iterations: usize,
    /// `inlier_count / n`: the fraction of correspondences the pose explains.
    pub inlier_ratio: f64,
    /// RANSAC success probability: assuming `inlier_ratio` is the true inlier ratio w, the
    /// probability that at least one of the `iterations` samples was all-inlier (and, with
    /// SPRT, survived the test): `1 - (1 - eta w^s)^iterations`, s = 3 (Lambda Twist) or 4
    /// (OpenCV mode), eta = 1 - 1/A the SPRT acceptance of a good model (1 without SPRT).
    /// Reaches the requested confidence unless the iteration cap was hit. A caller deciding
    /// whether to trust a pose should threshold `inlier_count` (or `inlier_ratio`) first and
    /// this second; e.g. `inlier_count >= 20 && confidence >= 0.99`.
    pub confidence: f64,
    /// Root mean square reprojection error over the inliers, pixels.
    pub rms_reprojection_error_px: f64,
}

/// Why PnP-RANSAC returned no pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize, Deserialize)]
pub enum PnpFailure {
    /// Fewer correspondences than [`MIN_CORRESPONDENCES`].
    #[error("{count} correspondences, at least {required} are needed")]
    TooFewCorrespondences { count: usize, required: usize },
    /// Points and pixels have different lengths.
    #[error("{points} points but {pixels} pixels")]
    LengthMismatch { points: usize, pixels: usize },
    /// A point or a pixel has a NaN or infinite coordinate.
    #[error("{what} {index} is not finite")]
    NonFinite { what: String, index: usize },
    /// The 3D points (or the pixels) do not determine a pose: all identical or all on a line.
    #[error("degenerate correspondences: {reason}")]
    Degenerate { reason: String },
    /// No hypothesis was supported by at least [`MIN_CORRESPONDENCES`] correspondences in
    /// front of the camera (e.g. every hypothesis puts the points behind the camera, or the
    /// matches are all outliers).
    #[error("no consensus: the best of {hypotheses} hypotheses has {best_inliers} inliers")]
    NoConsensus {
        best_inliers: usize,
        hypotheses: usize,
    },
}

/// Estimates `cloud_to_camera` from `points_cloud[i]` <-> `pixels[i]` (u = column, v = row) by
/// RANSAC. See the module documentation for the two modes.
///
/// Errors: [`GeometryError::InvalidParameter`] for bad options, [`GeometryError::PnpFailed`]
/// for bad correspondences or when no pose is found.
pub fn solve_pnp_ransac<P: CloudPoint>(
    points_cloud: &[P],
    pixels: &[Pixel],
    intrinsics: &Intrinsics,
    options: &PnpRansacOptions,
) -> Result<PnpSolution> {
    options.validate()?;
    let data = data::Correspondences::new(points_cloud, pixels, intrinsics)?;
    let outcome = match options.mode {
        PnpMode::LambdaTwist => ransac::run_lambda_twist(&data, options),
        PnpMode::OpenCvP3p => ransac::run_opencv_p3p(&data, options),
    }?;
    Ok(outcome)
}
