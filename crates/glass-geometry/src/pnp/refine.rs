//! Levenberg-Marquardt refinement of a pose on its inliers: minimises the sum of squared
//! reprojection errors in pixels over the 6 pose parameters.
//!
//! The update is a left perturbation: a camera-frame point P becomes exp(omega) P + delta_t, so
//! the pose becomes (exp(omega) R, exp(omega) t + delta_t). Damping is Marquardt's (scaled by
//! the diagonal of J^T J); a step is kept only if it lowers the cost, so the result is never
//! worse than the start.

use nalgebra::{Matrix6, Rotation3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

use super::data::exceeds;
use super::CloudPoint;
use crate::camera::{Intrinsics, Pixel};
use crate::se3::Se3;

/// Squared-pixel cost charged for a point behind the camera, so that no step can win by
/// pushing points behind it (their residual is undefined there).
const BEHIND_CAMERA_COST_PX2: f64 = 1e8;

/// Stopping rules of [`refine_pose_lm`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LmOptions {
    /// Most accepted steps.
    pub max_iterations: usize,
    /// Stop when a step lowers the cost by less than this fraction of it.
    pub relative_tolerance: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            relative_tolerance: 1e-10,
        }
    }
}

/// What [`refine_pose_lm`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOutcome {
    /// The refined pose (cloud to camera).
    pub cloud_to_camera: Se3,
    /// RMS reprojection error of the initial pose over the points, pixels.
    pub initial_rms_px: f64,
    /// RMS reprojection error of the refined pose, pixels (<= `initial_rms_px`).
    pub final_rms_px: f64,
    /// Accepted steps.
    pub iterations: usize,
}

/// Refines `initial` (cloud to camera) on all the given correspondences (pass only inliers:
/// the cost is plain least squares). Points behind the camera are charged a large constant
/// cost. Non-finite input leaves the pose unchanged.
pub fn refine_pose_lm<P: CloudPoint>(
    points_cloud: &[P],
    pixels: &[Pixel],
    intrinsics: &Intrinsics,
    initial: &Se3,
    options: &LmOptions,
) -> LmOutcome {
    let n = points_cloud.len().min(pixels.len());
    let points: Vec<[f64; 3]> = points_cloud[..n].iter().map(|p| p.xyz()).collect();
    let pixels: Vec<[f64; 2]> = pixels[..n].iter().map(|p| [p.u, p.v]).collect();
    let indices: Vec<usize> = (0..n).collect();
    refine_indexed(&points, &pixels, intrinsics, &indices, initial, options)
}

/// [`refine_pose_lm`] on `indices` of `points` (metres) and `pixels` ((u, v) pixels).
pub(crate) fn refine_indexed(
    points: &[[f64; 3]],
    pixels: &[[f64; 2]],
    k: &Intrinsics,
    indices: &[usize],
    initial: &Se3,
    options: &LmOptions,
) -> LmOutcome {
    let problem = Problem {
        points,
        pixels,
        k,
        indices,
    };
    let rms = |cost: f64| (cost / indices.len().max(1) as f64).sqrt();
    let mut pose = *initial;
    let mut cost = problem.cost(&pose);
    let initial_rms_px = rms(cost);
    let mut iterations = 0;
    // Marquardt's damping is relative to the diagonal of J^T J, so it is dimensionless.
    let mut mu = 1e-3;
    while iterations < options.max_iterations && cost.is_finite() && cost > 0.0 {
        let (jtj, jtr) = problem.normal_equations(&pose);
        let Some((next, next_cost)) = damped_step(&problem, &pose, cost, &jtj, &jtr, &mut mu)
        else {
            break;
        };
        let decrease = cost - next_cost;
        pose = next;
        cost = next_cost;
        iterations += 1;
        if decrease <= options.relative_tolerance * (cost + decrease) {
            break;
        }
    }
    LmOutcome {
        cloud_to_camera: pose,
        initial_rms_px,
        final_rms_px: rms(cost),
        iterations,
    }
}

/// Tries (J^T J + mu diag(J^T J)) delta = -J^T r with growing mu until the cost drops; returns
/// the new pose and cost (and shrinks mu), or `None` when no damping helps.
fn damped_step(
    problem: &Problem,
    pose: &Se3,
    cost: f64,
    jtj: &Matrix6<f64>,
    jtr: &Vector6<f64>,
    mu: &mut f64,
) -> Option<(Se3, f64)> {
    for _ in 0..12 {
        let mut system = *jtj;
        for i in 0..6 {
            system[(i, i)] += *mu * jtj[(i, i)].max(1e-12);
        }
        let delta = system.cholesky()?.solve(&(-jtr));
        let next = apply_update(pose, &delta);
        let next_cost = problem.cost(&next);
        if next_cost < cost {
            *mu = (*mu * 0.3).max(1e-12);
            return Some((next, next_cost));
        }
        *mu *= 10.0;
    }
    None
}

/// (exp(omega) R, exp(omega) t + delta_t) for delta = (omega, delta_t).
fn apply_update(pose: &Se3, delta: &Vector6<f64>) -> Se3 {
    let rotation = Rotation3::new(Vector3::new(delta[0], delta[1], delta[2]));
    let translation = Vector3::new(delta[3], delta[4], delta[5]);
    Se3::new(
        rotation * pose.rotation,
        rotation * pose.translation + translation,
    )
}

struct Problem<'a> {
    points: &'a [[f64; 3]],
    pixels: &'a [[f64; 2]],
    k: &'a Intrinsics,
    indices: &'a [usize],
}

impl Problem<'_> {
    /// Sum of squared reprojection errors, px^2.
    fn cost(&self, pose: &Se3) -> f64 {
        self.indices
            .iter()
            .map(|&i| {
                let [x, y, z] = pose.apply(self.points[i]);
                if !exceeds(z, 0.0) {
                    return BEHIND_CAMERA_COST_PX2;
                }
                let du = self.k.fx * x / z + self.k.cx - self.pixels[i][0];
                let dv = self.k.fy * y / z + self.k.cy - self.pixels[i][1];
                du * du + dv * dv
            })
            .sum()
    }

    /// J^T J and J^T r of the pixel residuals in (omega, delta_t).
    fn normal_equations(&self, pose: &Se3) -> (Matrix6<f64>, Vector6<f64>) {
        let (fx, fy) = (self.k.fx, self.k.fy);
        let mut jtj = Matrix6::zeros();
        let mut jtr = Vector6::zeros();
        for &i in self.indices {
            let [x, y, z] = pose.apply(self.points[i]);
            if !exceeds(z, 0.0) {
                continue;
            }
            let (xz, yz, iz) = (x / z, y / z, 1.0 / z);
            let ru = fx * xz + self.k.cx - self.pixels[i][0];
            let rv = fy * yz + self.k.cy - self.pixels[i][1];
            let ju = Vector6::new(
                -fx * xz * yz,
                fx * (1.0 + xz * xz),
                -fx * yz,
                fx * iz,
                0.0,
                -fx * xz * iz,
            );
            let jv = Vector6::new(
                -fy * (1.0 + yz * yz),
                fy * xz * yz,
                fy * xz,
                0.0,
                fy * iz,
                -fy * yz * iz,
            );
            jtj.syger(1.0, &ju, &ju, 1.0);
            jtj.syger(1.0, &jv, &jv, 1.0);
            jtr += ju * ru + jv * rv;
        }
        jtj.fill_upper_triangle_with_lower_triangle();
        (jtj, jtr)
    }
}
