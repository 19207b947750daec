//! Validated correspondences in the layouts the solvers need, and reprojection scoring.

use nalgebra::{Matrix3, Vector3};

use super::{CloudPoint, PnpFailure, MIN_CORRESPONDENCES};
use crate::camera::{Intrinsics, Pixel};
use crate::error::{GeometryError, Result};
use crate::se3::Se3;

/// Correspondences after validation: cloud points (m), pixels (px) and unit bearing vectors.
pub(crate) struct Correspondences {
    /// Cloud-frame points, metres.
    pub points: Vec<[f64; 3]>,
    /// Pixels (u = column, v = row).
    pub pixels: Vec<[f64; 2]>,
    /// Normalised image coordinates ((u - cx) / fx, (v - cy) / fy).
    pub normalized: Vec<[f64; 2]>,
    /// Unit viewing rays of the pixels in the camera frame.
    pub bearings: Vec<[f64; 3]>,
    pub intrinsics: Intrinsics,
}

/// `value > bound`, and false when either is NaN, so that `!exceeds(..)` rejects NaN too.
#[inline(always)]
pub(crate) fn exceeds(value: f64, bound: f64) -> bool {
    value > bound
}

fn fail(failure: PnpFailure) -> GeometryError {
    GeometryError::PnpFailed(failure)
}

impl Correspondences {
    /// Checks lengths, finiteness and degeneracy (identical or collinear points, identical
    /// pixels), then precomputes the bearings.
    pub fn new<P: CloudPoint>(
        points_cloud: &[P],
        pixels: &[Pixel],
        intrinsics: &Intrinsics,
    ) -> Result<Self> {
        let intrinsics =
            Intrinsics::new(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)?;
        if points_cloud.len() != pixels.len() {
            return Err(fail(PnpFailure::LengthMismatch {
                points: points_cloud.len(),
                pixels: pixels.len(),
            }));
        }
        let n = points_cloud.len();
        if n < MIN_CORRESPONDENCES {
            return Err(fail(PnpFailure::TooFewCorrespondences {
                count: n,
                required: MIN_CORRESPONDENCES,
            }));
        }
        let points: Vec<[f64; 3]> = points_cloud.iter().map(|p| p.xyz()).collect();
        let pixels: Vec<[f64; 2]> = pixels.iter().map(|p| [p.u, p.v]).collect();
        check_finite(&points, &pixels)?;
        check_points_span_a_plane(&points)?;
        check_pixels_distinct(&pixels)?;
        let normalized: Vec<[f64; 2]> = pixels
            .iter()
            .map(|&[u, v]| {
                [
                    (u - intrinsics.cx) / intrinsics.fx,
                    (v - intrinsics.cy) / intrinsics.fy,
                ]
            })
            .collect();
        let bearings = normalized
            .iter()
            .map(|&[x, y]| {
                let b = Vector3::new(x, y, 1.0).normalize();
                [b.x, b.y, b.z]
            })
            .collect();
        Ok(Self {
            points,
            pixels,
            normalized,
            bearings,
            intrinsics,
        })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// The correspondences in the order `order` (a permutation of 0..len).
    pub fn permuted(&self, order: &[usize]) -> Self {
        Self {
            points: order.iter().map(|&i| self.points[i]).collect(),
            pixels: order.iter().map(|&i| self.pixels[i]).collect(),
            normalized: order.iter().map(|&i| self.normalized[i]).collect(),
            bearings: order.iter().map(|&i| self.bearings[i]).collect(),
            intrinsics: self.intrinsics,
        }
    }
}

fn check_finite(points: &[[f64; 3]], pixels: &[[f64; 2]]) -> Result<()> {
    if let Some(index) = points.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(fail(PnpFailure::NonFinite {
            what: "point".into(),
            index,
        }));
    }
    if let Some(index) = pixels.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(fail(PnpFailure::NonFinite {
            what: "pixel".into(),
            index,
        }));
    }
    Ok(())
}

/// Rejects identical and collinear point sets: the second eigenvalue of the scatter matrix
/// must not vanish next to the first (relative 1e-12, i.e. a spread of 1e-6 of the extent).
fn check_points_span_a_plane(points: &[[f64; 3]]) -> Result<()> {
    let n = points.len() as f64;
    let mean = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + Vector3::from(*p))
        / n;
    let scatter = points.iter().fold(Matrix3::zeros(), |acc, p| {
        let d = Vector3::from(*p) - mean;
        acc + d * d.transpose()
    }) / n;
    let mut eigenvalues: Vec<f64> = scatter.symmetric_eigenvalues().iter().copied().collect();
    eigenvalues.sort_by(|a, b| b.total_cmp(a));
    let scale = mean.norm_squared().max(1.0);
    if eigenvalues[0] <= 1e-24 * scale {
        return Err(fail(PnpFailure::Degenerate {
            reason: "all 3D points are identical".into(),
        }));
    }
    if eigenvalues[1] <= 1e-12 * eigenvalues[0] {
        return Err(fail(PnpFailure::Degenerate {
            reason: "all 3D points lie on one line".into(),
        }));
    }
    Ok(())
}

fn check_pixels_distinct(pixels: &[[f64; 2]]) -> Result<()> {
    let first = pixels[0];
    let spread = pixels
        .iter()
        .map(|p| (p[0] - first[0]).abs().max((p[1] - first[1]).abs()))
        .fold(0.0, f64::max);
    if spread < 1e-9 {
        return Err(fail(PnpFailure::Degenerate {
            reason: "all pixels are identical".into(),
        }));
    }
    Ok(())
}

/// The 3x4 camera matrix K [R | t], row-major, for division-free scoring: a correspondence
/// (p, u, v) has (a, b, c) = P (p, 1); its squared reprojection error is
/// ((a - u c)^2 + (b - v c)^2) / c^2 and c is its depth.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CameraMatrix {
    pub rows: [[f64; 4]; 3],
}

impl CameraMatrix {
    pub fn new(cloud_to_camera: &Se3, k: &Intrinsics) -> Self {
        let r = cloud_to_camera.rotation.matrix();
        let t = cloud_to_camera.translation;
        let mut rows = [[0.0; 4]; 3];
        for j in 0..3 {
            rows[0][j] = k.fx * r[(0, j)] + k.cx * r[(2, j)];
            rows[1][j] = k.fy * r[(1, j)] + k.cy * r[(2, j)];
            rows[2][j] = r[(2, j)];
        }
        rows[0][3] = k.fx * t.x + k.cx * t.z;
        rows[1][3] = k.fy * t.y + k.cy * t.z;
        rows[2][3] = t.z;
        Self { rows }
    }

    /// (a - u c, b - v c, c): the reprojection residual scaled by the depth c, and c.
    #[inline(always)]
    pub fn scaled_residual(&self, p: &[f64; 3], uv: &[f64; 2]) -> (f64, f64, f64) {
        let m = &self.rows;
        let a = m[0][0] * p[0] + m[0][1] * p[1] + m[0][2] * p[2] + m[0][3];
        let b = m[1][0] * p[0] + m[1][1] * p[1] + m[1][2] * p[2] + m[1][3];
        let c = m[2][0] * p[0] + m[2][1] * p[1] + m[2][2] * p[2] + m[2][3];
        (a - uv[0] * c, b - uv[1] * c, c)
    }

    /// Whether the correspondence is an inlier: in front of the camera and within
    /// `threshold_sq_px` (squared pixels).
    #[inline(always)]
    pub fn is_inlier(&self, p: &[f64; 3], uv: &[f64; 2], threshold_sq_px: f64) -> bool {
        let (du, dv, c) = self.scaled_residual(p, uv);
        c > 0.0 && du * du + dv * dv <= threshold_sq_px * c * c
    }

    /// OpenCV's test: within the threshold after perspective division, whatever the sign of
    /// the depth (`cv::projectPoints` does not check it).
    #[inline(always)]
    pub fn is_inlier_any_depth(&self, p: &[f64; 3], uv: &[f64; 2], threshold_sq_px: f64) -> bool {
        let (du, dv, c) = self.scaled_residual(p, uv);
        c != 0.0 && du * du + dv * dv <= threshold_sq_px * c * c
    }

    /// Squared reprojection error in px^2 (infinite behind the camera).
    #[inline(always)]
    pub fn error_sq_px(&self, p: &[f64; 3], uv: &[f64; 2]) -> f64 {
        let (du, dv, c) = self.scaled_residual(p, uv);
        if c > 0.0 {
            (du * du + dv * dv) / (c * c)
        } else {
            f64::INFINITY
        }
    }
}

/// Inliers of a pose over all correspondences: (indices, their summed squared error in px^2).
pub(crate) fn inliers_of(
    data: &Correspondences,
    pose: &Se3,
    threshold_sq_px: f64,
) -> (Vec<usize>, f64) {
    let camera = CameraMatrix::new(pose, &data.intrinsics);
    let mut indices = Vec::with_capacity(data.len());
    let mut sum_sq = 0.0;
    for (i, (p, uv)) in data.points.iter().zip(&data.pixels).enumerate() {
        let e = camera.error_sq_px(p, uv);
        if e <= threshold_sq_px {
            indices.push(i);
            sum_sq += e;
        }
    }
    (indices, sum_sq)
}
