//! EPnP (Lepetit, Moreno-Noguer & Fua, IJCV 2009): a non-minimal O(n) PnP solver, as OpenCV's
//! `SOLVEPNP_EPNP` (the refit `solvePnPRansac` runs on the inliers after a P3P RANSAC).
//!
//! Every cloud point is written as a barycentric combination of four control points (the
//! centroid and the principal axes). The camera-frame control points lie in the null space of
//! a 2n x 12 system; its four smallest eigenvectors are combined with weights beta found from
//! the six control-point distances (three linearised guesses, each polished by Gauss-Newton),
//! and the guess with the smallest reprojection error wins. The pose is the rigid alignment of
//! the two sets of control-point-reconstructed points.

use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, SVector, SymmetricEigen, Vector3, Vector4};

use super::data::exceeds;
use crate::camera::{Intrinsics, Pixel};
use crate::se3::{nearest_rotation, Se3};

type Matrix12 = SMatrix<f64, 12, 12>;
type Vector12 = SVector<f64, 12>;
type Matrix6x10 = SMatrix<f64, 6, 10>;
type Vector6 = SVector<f64, 6>;

/// The six control-point pairs whose distances constrain the betas.
const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// EPnP on all correspondences: `cloud_to_camera`, or `None` for fewer than 4 points,
/// non-finite input, a planar or degenerate point set (EPnP's four control points need 3D
/// spread) or a numerical failure.
pub fn epnp<P: super::CloudPoint>(
    points_cloud: &[P],
    pixels: &[Pixel],
    intrinsics: &Intrinsics,
) -> Option<Se3> {
    if points_cloud.len() != pixels.len() {
        return None;
    }
    let points: Vec<[f64; 3]> = points_cloud.iter().map(|p| p.xyz()).collect();
    let normalized: Vec<[f64; 2]> = pixels
        .iter()
        .map(|p| {
            [
                (p.u - intrinsics.cx) / intrinsics.fx,
                (p.v - intrinsics.cy) / intrinsics.fy,
            ]
        })
        .collect();
    let indices: Vec<usize> = (0..points.len()).collect();
    epnp_indexed(&points, &normalized, &indices)
}

/// EPnP on `indices` of `points` (metres) and `normalized` image coordinates
/// ((u - cx) / fx, (v - cy) / fy).
pub(crate) fn epnp_indexed(
    points: &[[f64; 3]],
    normalized: &[[f64; 2]],
    indices: &[usize],
) -> Option<Se3> {
    if indices.len() < 4 {
        return None;
    }
    let all_finite = indices.iter().all(|&i| {
        points[i]
            .iter()
            .chain(&normalized[i])
            .all(|c| c.is_finite())
    });
    if !all_finite {
        return None;
    }
    let controls_cloud = control_points(points, indices)?;
    let to_barycentric = Matrix3::from_columns(&[
        controls_cloud[1] - controls_cloud[0],
        controls_cloud[2] - controls_cloud[0],
        controls_cloud[3] - controls_cloud[0],
    ])
    .try_inverse()?;
    let alphas: Vec<Vector4<f64>> = indices
        .iter()
        .map(|&i| {
            let b = to_barycentric * (Vector3::from(points[i]) - controls_cloud[0]);
            Vector4::new(1.0 - b.x - b.y - b.z, b.x, b.y, b.z)
        })
        .collect();
    let null_space =
        smallest_eigenvectors(&measurement_normal_matrix(normalized, indices, &alphas))?;
    let (l, rho) = distance_system(&null_space, &controls_cloud);
    let problem = Problem {
        points,
        normalized,
        indices,
        alphas: &alphas,
        null_space: &null_space,
    };
    [
        betas_approx_1(&l, &rho),
        betas_approx_2(&l, &rho),
        betas_approx_3(&l, &rho),
    ]
    .into_iter()
    .flatten()
    .map(|betas| gauss_newton(&l, &rho, betas))
    .filter_map(|betas| problem.pose_and_error(&betas))
    .min_by(|a, b| a.1.total_cmp(&b.1))
    .map(|(pose, _)| pose)
}

/// Control points in the cloud frame: the centroid and the centroid plus each principal axis
/// scaled by the RMS spread along it. `None` when the points are (nearly) planar.
fn control_points(points: &[[f64; 3]], indices: &[usize]) -> Option<[Vector3<f64>; 4]> {
    let n = indices.len() as f64;
    let centroid = indices
        .iter()
        .fold(Vector3::zeros(), |acc, &i| acc + Vector3::from(points[i]))
        / n;
    let scatter = indices.iter().fold(Matrix3::zeros(), |acc, &i| {
        let d = Vector3::from(points[i]) - centroid;
        acc + d * d.transpose()
    }) / n;
    let eigen = SymmetricEigen::new(scatter);
    let largest = eigen.eigenvalues.max();
    if !exceeds(eigen.eigenvalues.min(), 1e-12 * largest) {
        return None;
    }
    let mut controls = [centroid; 4];
    for k in 0..3 {
        controls[k + 1] = centroid + eigen.eigenvectors.column(k) * eigen.eigenvalues[k].sqrt();
    }
    Some(controls)
}

/// M^T M for the 2n x 12 system M c = 0 in the camera-frame control points c (normalised
/// image coordinates), accumulated row by row without forming M.
fn measurement_normal_matrix(
    normalized: &[[f64; 2]],
    indices: &[usize],
    alphas: &[Vector4<f64>],
) -> Matrix12 {
    let mut mtm = Matrix12::zeros();
    for (&i, alpha) in indices.iter().zip(alphas) {
        let [x, y] = normalized[i];
        let mut row_u = Vector12::zeros();
        let mut row_v = Vector12::zeros();
        for j in 0..4 {
            row_u[3 * j] = alpha[j];
            row_u[3 * j + 2] = -alpha[j] * x;
            row_v[3 * j + 1] = alpha[j];
            row_v[3 * j + 2] = -alpha[j] * y;
        }
        mtm.syger(1.0, &row_u, &row_u, 1.0);
        mtm.syger(1.0, &row_v, &row_v, 1.0);
    }
    mtm.fill_upper_triangle_with_lower_triangle();
    mtm
}

/// The four eigenvectors of the smallest eigenvalues, smallest first.
fn smallest_eigenvectors(mtm: &Matrix12) -> Option<[Vector12; 4]> {
    let eigen = SymmetricEigen::try_new(*mtm, 1e-15, 1000)?;
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|&a, &b| eigen.eigenvalues[a].total_cmp(&eigen.eigenvalues[b]));
    Some([0, 1, 2, 3].map(|k| eigen.eigenvectors.column(order[k]).into_owned()))
}

/// The 6 x 10 system L b = rho of the control-point distances, with
/// b = (b11, b12, b22, b13, b23, b33, b14, b24, b34, b44), b_ij = beta_i beta_j.
fn distance_system(
    null_space: &[Vector12; 4],
    controls_cloud: &[Vector3<f64>; 4],
) -> (Matrix6x10, Vector6) {
    let mut l = Matrix6x10::zeros();
    let mut rho = Vector6::zeros();
    for (row, &(a, b)) in PAIRS.iter().enumerate() {
        let dv: [Vector3<f64>; 4] = null_space.map(|v| {
            Vector3::new(
                v[3 * a] - v[3 * b],
                v[3 * a + 1] - v[3 * b + 1],
                v[3 * a + 2] - v[3 * b + 2],
            )
        });
        let entries = [
            dv[0].dot(&dv[0]),
            2.0 * dv[0].dot(&dv[1]),
            dv[1].dot(&dv[1]),
            2.0 * dv[0].dot(&dv[2]),
            2.0 * dv[1].dot(&dv[2]),
            dv[2].dot(&dv[2]),
            2.0 * dv[0].dot(&dv[3]),
            2.0 * dv[1].dot(&dv[3]),
            2.0 * dv[2].dot(&dv[3]),
            dv[3].dot(&dv[3]),
        ];
        for (col, e) in entries.iter().enumerate() {
            l[(row, col)] = *e;
        }
        rho[row] = (controls_cloud[a] - controls_cloud[b]).norm_squared();
    }
    (l, rho)
}

/// Least-squares solution of the columns `cols` of L against rho.
fn solve_columns(l: &Matrix6x10, rho: &Vector6, cols: &[usize]) -> Option<DVector<f64>> {
    let sub = DMatrix::from_fn(6, cols.len(), |r, k| l[(r, cols[k])]);
    let rhs = DVector::from_column_slice(rho.as_slice());
    let solution = sub.svd(true, true).solve(&rhs, 1e-12).ok()?;
    solution.iter().all(|x| x.is_finite()).then_some(solution)
}

/// Guess with one dominant null vector: solve for (b11, b12, b13, b14).
fn betas_approx_1(l: &Matrix6x10, rho: &Vector6) -> Option<Vector4<f64>> {
    let b = solve_columns(l, rho, &[0, 1, 3, 6])?;
    let b11 = b[0];
    if b11 == 0.0 {
        return None;
    }
    let s = b11.abs().sqrt();
    // b11 < 0 means beta1 itself flipped sign together with the others.
    let sign = if b11 < 0.0 { -1.0 } else { 1.0 };
    Some(Vector4::new(
        s,
        sign * b[1] / s,
        sign * b[2] / s,
        sign * b[3] / s,
    ))
}

/// Guess with two null vectors: solve for (b11, b12, b22).
fn betas_approx_2(l: &Matrix6x10, rho: &Vector6) -> Option<Vector4<f64>> {
    let b = solve_columns(l, rho, &[0, 1, 2])?;
    let (beta1, beta2) = two_betas(b[0], b[1], b[2]);
    (beta1 != 0.0).then(|| Vector4::new(beta1, beta2, 0.0, 0.0))
}

/// Guess with three null vectors: solve for (b11, b12, b22, b13, b23).
fn betas_approx_3(l: &Matrix6x10, rho: &Vector6) -> Option<Vector4<f64>> {
    let b = solve_columns(l, rho, &[0, 1, 2, 3, 4])?;
    let (beta1, beta2) = two_betas(b[0], b[1], b[2]);
    (beta1 != 0.0).then(|| Vector4::new(beta1, beta2, b[3] / beta1, 0.0))
}

/// beta1, beta2 from b11, b12, b22 (signs as OpenCV: both from the same sign of b11, beta1
/// negated when b12 < 0).
fn two_betas(b11: f64, b12: f64, b22: f64) -> (f64, f64) {
    let (mut beta1, beta2) = if b11 < 0.0 {
        ((-b11).sqrt(), if b22 < 0.0 { (-b22).sqrt() } else { 0.0 })
    } else {
        (b11.sqrt(), if b22 > 0.0 { b22.sqrt() } else { 0.0 })
    };
    if b12 < 0.0 {
        beta1 = -beta1;
    }
    (beta1, beta2)
}

/// Five Gauss-Newton steps on the six distance equations in the four betas.
fn gauss_newton(l: &Matrix6x10, rho: &Vector6, mut betas: Vector4<f64>) -> Vector4<f64> {
    for _ in 0..5 {
        let mut jacobian = SMatrix::<f64, 6, 4>::zeros();
        let mut residual = Vector6::zeros();
        let b = betas;
        let products = [
            b[0] * b[0],
            b[0] * b[1],
            b[1] * b[1],
            b[0] * b[2],
            b[1] * b[2],
            b[2] * b[2],
            b[0] * b[3],
            b[1] * b[3],
            b[2] * b[3],
            b[3] * b[3],
        ];
        for r in 0..6 {
            let li = |c: usize| l[(r, c)];
            jacobian[(r, 0)] = 2.0 * li(0) * b[0] + li(1) * b[1] + li(3) * b[2] + li(6) * b[3];
            jacobian[(r, 1)] = li(1) * b[0] + 2.0 * li(2) * b[1] + li(4) * b[2] + li(7) * b[3];
            jacobian[(r, 2)] = li(3) * b[0] + li(4) * b[1] + 2.0 * li(5) * b[2] + li(8) * b[3];
            jacobian[(r, 3)] = li(6) * b[0] + li(7) * b[1] + li(8) * b[2] + 2.0 * li(9) * b[3];
            let predicted: f64 = (0..10).map(|c| li(c) * products[c]).sum();
            residual[r] = rho[r] - predicted;
        }
        let Ok(step) = jacobian.svd(true, true).solve(&residual, 1e-14) else {
            break;
        };
        if step.iter().any(|x| !x.is_finite()) {
            break;
        }
        betas += step;
    }
    betas
}

/// The data shared by the pose recovery of every beta guess.
struct Problem<'a> {
    points: &'a [[f64; 3]],
    normalized: &'a [[f64; 2]],
    indices: &'a [usize],
    alphas: &'a [Vector4<f64>],
    null_space: &'a [Vector12; 4],
}

impl Problem<'_> {
    /// The pose for one set of betas and its mean reprojection error (normalised units).
    fn pose_and_error(&self, betas: &Vector4<f64>) -> Option<(Se3, f64)> {
        if betas.iter().any(|b| !b.is_finite()) {
            return None;
        }
        let controls: Vector12 = (0..4).map(|k| self.null_space[k] * betas[k]).sum();
        let mut points_camera: Vec<Vector3<f64>> = self
            .alphas
            .iter()
            .map(|a| {
                (0..4).fold(Vector3::zeros(), |acc, j| {
                    acc + Vector3::new(controls[3 * j], controls[3 * j + 1], controls[3 * j + 2])
                        * a[j]
                })
            })
            .collect();
        // The null-space solution is defined up to sign: put the points in front of the camera.
        let mean_z: f64 = points_camera.iter().map(|p| p.z).sum::<f64>();
        if mean_z < 0.0 {
            for p in &mut points_camera {
                *p = -*p;
            }
        }
        let pose = rigid_alignment(self.points, self.indices, &points_camera)?;
        let mut error = 0.0;
        for &i in self.indices {
            let [px, py, pz] = pose.apply(self.points[i]);
            if !exceeds(pz, 0.0) {
                // Behind the camera: a large penalty so such a guess never wins.
                error += 1e3;
                continue;
            }
            let [x, y] = self.normalized[i];
            error += ((px / pz - x).powi(2) + (py / pz - y).powi(2)).sqrt();
        }
        let error = error / self.indices.len() as f64;
        error.is_finite().then_some((pose, error))
    }
}

/// The rigid transform (Kabsch) that best maps `points[indices]` onto `points_camera`.
fn rigid_alignment(
    points: &[[f64; 3]],
    indices: &[usize],
    points_camera: &[Vector3<f64>],
) -> Option<Se3> {
    let n = indices.len() as f64;
    let centroid_cloud = indices
        .iter()
        .fold(Vector3::zeros(), |acc, &i| acc + Vector3::from(points[i]))
        / n;
    let centroid_camera = points_camera
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p)
        / n;
    let cross = indices
        .iter()
        .zip(points_camera)
        .fold(Matrix3::zeros(), |acc, (&i, pc)| {
            acc + (pc - centroid_camera) * (Vector3::from(points[i]) - centroid_cloud).transpose()
        });
    if cross.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let rotation = nearest_rotation(&cross);
    let translation = centroid_camera - rotation * centroid_cloud;
    Some(Se3::new(rotation, translation))
}
