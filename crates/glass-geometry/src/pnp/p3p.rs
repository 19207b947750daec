//! Lambda Twist P3P (Persson & Nordberg, ECCV 2018): the up to four poses that map three cloud
//! points onto three viewing rays.
//!
//! Unknowns are the depths lambda_i along the unit rays y_i: lambda_i y_i = R x_i + t. Rigidity
//! gives three quadrics lambda_i^2 + lambda_j^2 - 2 b_ij lambda_i lambda_j = a_ij
//! (a_ij = |x_i - x_j|^2, b_ij = y_i . y_j). Two homogeneous combinations D1, D2 of them vanish
//! on the solution, and so does every D1 + gamma D2; the gamma that makes it singular (a root
//! of a cubic) turns it into a pair of planes through the origin. Each plane fixes one depth as
//! a linear combination of the other two, which leaves a quadratic in their ratio. The depths
//! are then polished by Gauss-Newton on the three quadrics and the pose follows from two edge
//! vectors and their cross product.

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::data::exceeds;
use crate::se3::Se3;

/// Up to four P3P poses (`cloud_to_camera`), without heap allocation.
#[derive(Debug, Clone, Copy, Default)]
pub struct P3pSolutions {
    poses: [Se3; 4],
    len: usize,
}

impl P3pSolutions {
    /// The poses found (0 to 4).
    pub fn as_slice(&self) -> &[Se3] {
        &self.poses[..self.len]
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn push(&mut self, pose: Se3) {
        if self.len < 4 {
            self.poses[self.len] = pose;
            self.len += 1;
        }
    }
}

/// Solves P3P: every `cloud_to_camera` with `lambda_i * bearings[i] = R points_cloud[i] + t`
/// for positive depths lambda_i. `bearings` are unit viewing rays in the camera frame (x right,
/// y down, z forward); `points_cloud` are metres. Collinear or coincident points and
/// non-finite input give no solution.
pub fn lambda_twist(bearings: &[[f64; 3]; 3], points_cloud: &[[f64; 3]; 3]) -> P3pSolutions {
    let y = bearings.map(Vector3::from);
    let x = points_cloud.map(Vector3::from);
    let mut out = P3pSolutions::default();
    let d12 = x[0] - x[1];
    let d13 = x[0] - x[2];
    let normal = d12.cross(&d13);
    let (a12, a13, a23) = (
        d12.norm_squared(),
        d13.norm_squared(),
        (x[1] - x[2]).norm_squared(),
    );
    // Collinear (or coincident) points: the triangle has no area, the pose is not determined.
    if !exceeds(normal.norm_squared(), 1e-20 * a12 * a13) {
        return out;
    }
    let Some(edges_inverse) = Matrix3::from_columns(&[d12, d13, normal]).try_inverse() else {
        return out;
    };
    let q = Quadrics {
        a12,
        a13,
        a23,
        b12: y[0].dot(&y[1]),
        b13: y[0].dot(&y[2]),
        b23: y[1].dot(&y[2]),
    };
    let Some((e1, e2, s)) = degenerate_conic(&q) else {
        return out;
    };
    for sign in [1.0, -1.0] {
        let plane = e1 - sign * s * e2;
        for lambda in depths_on_plane(&q, &plane).iter().flatten() {
            let lambda = q.refine(*lambda);
            if let Some(pose) = pose_from_depths(&lambda, &y, &x[0], &edges_inverse) {
                out.push(pose);
            }
        }
        if s == 0.0 {
            break; // both planes coincide
        }
    }
    out
}

/// The P3P constraint data: squared cloud distances a_ij and ray cosines b_ij.
#[derive(Debug, Clone, Copy)]
struct Quadrics {
    a12: f64,
    a13: f64,
    a23: f64,
    b12: f64,
    b13: f64,
    b23: f64,
}

impl Quadrics {
    /// D1 = a23 M12 - a12 M23 and D2 = a23 M13 - a13 M23, where lambda^T M_ij lambda =
    /// lambda_i^2 + lambda_j^2 - 2 b_ij lambda_i lambda_j.
    fn homogeneous_pair(&self) -> (Matrix3<f64>, Matrix3<f64>) {
        let Quadrics {
            a12,
            a13,
            a23,
            b12,
            b13,
            b23,
        } = *self;
        let d1 = Matrix3::new(
            a23,
            -a23 * b12,
            0.0,
            -a23 * b12,
            a23 - a12,
            a12 * b23,
            0.0,
            a12 * b23,
            -a12,
        );
        let d2 = Matrix3::new(
            a23,
            0.0,
            -a23 * b13,
            0.0,
            -a13,
            a13 * b23,
            -a23 * b13,
            a13 * b23,
            a23 - a13,
        );
        (d1, d2)
    }

    /// Residuals of the three rigidity equations.
    fn residuals(&self, l: &[f64; 3]) -> [f64; 3] {
        [
            l[0] * l[0] + l[1] * l[1] - 2.0 * self.b12 * l[0] * l[1] - self.a12,
            l[0] * l[0] + l[2] * l[2] - 2.0 * self.b13 * l[0] * l[2] - self.a13,
            l[1] * l[1] + l[2] * l[2] - 2.0 * self.b23 * l[1] * l[2] - self.a23,
        ]
    }

    /// A few Gauss-Newton steps on the rigidity equations; keeps the input if a step would
    /// not reduce the residual (it is already at rounding level, or the Jacobian is singular).
    fn refine(&self, mut lambda: [f64; 3]) -> [f64; 3] {
        let mut r = self.residuals(&lambda);
        let scale = self.a12.max(self.a13).max(self.a23);
        for _ in 0..5 {
            let norm = r[0].abs() + r[1].abs() + r[2].abs();
            if norm <= 1e-15 * scale {
                break;
            }
            let [l1, l2, l3] = lambda;
            let j = Matrix3::new(
                l1 - self.b12 * l2,
                l2 - self.b12 * l1,
                0.0,
                l1 - self.b13 * l3,
                0.0,
                l3 - self.b13 * l1,
                0.0,
                l2 - self.b23 * l3,
                l3 - self.b23 * l2,
            ) * 2.0;
            let Some(j_inv) = j.try_inverse() else { break };
            let step = j_inv * Vector3::new(r[0], r[1], r[2]);
            let next = [l1 - step.x, l2 - step.y, l3 - step.z];
            let r_next = self.residuals(&next);
            if r_next[0].abs() + r_next[1].abs() + r_next[2].abs() >= norm {
                break;
            }
            lambda = next;
            r = r_next;
        }
        lambda
    }
}

/// Finds gamma with det(D1 + gamma D2) = 0 such that D0 = D1 + gamma D2 is an indefinite
/// rank-2 matrix, and returns its eigenvectors e1, e2 (eigenvalues sigma1, sigma2 with
/// |sigma1| >= |sigma2|) and s = sqrt(-sigma2 / sigma1): lambda^T D0 lambda = 0 is then the
/// pair of planes (e1 -+ s e2) . lambda = 0.
fn degenerate_conic(q: &Quadrics) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    let (d1, d2) = q.homogeneous_pair();
    // det(D1 + g D2) = c3 g^3 + c2 g^2 + c1 g + c0, with the cofactor (adjugate) expansion.
    let c3 = d2.determinant();
    let c2 = d1.component_mul(&cofactors(&d2)).sum();
    let c1 = d2.component_mul(&cofactors(&d1)).sum();
    let c0 = d1.determinant();
    // Solve in gamma, or in mu = 1/gamma (D0 = mu D1 + D2) when the cubic's leading term is
    // the smaller one, so that neither form divides by a vanishing coefficient.
    let use_gamma = c3.abs() >= c0.abs();
    let roots = if use_gamma {
        real_cubic_roots(c3, c2, c1, c0)
    } else {
        real_cubic_roots(c0, c1, c2, c3)
    };
    for root in roots.iter().flatten() {
        let d0 = if use_gamma {
            d1 + d2 * *root
        } else {
            d1 * *root + d2
        };
        if let Some(split) = split_rank_two(&d0) {
            return Some(split);
        }
    }
    None
}

/// The cofactor matrix (transpose of the adjugate) of a 3x3 matrix.
fn cofactors(m: &Matrix3<f64>) -> Matrix3<f64> {
    let c0 = m.column(1).cross(&m.column(2));
    let c1 = m.column(2).cross(&m.column(0));
    let c2 = m.column(0).cross(&m.column(1));
    Matrix3::from_columns(&[c0, c1, c2])
}

/// Real roots of c3 x^3 + c2 x^2 + c1 x + c0, largest first, each polished by Newton steps.
fn real_cubic_roots(c3: f64, c2: f64, c1: f64, c0: f64) -> [Option<f64>; 3] {
    if !exceeds(c3.abs(), 0.0) || !c3.is_finite() {
        return [None; 3];
    }
    let (b, c, d) = (c2 / c3, c1 / c3, c0 / c3);
    // Depressed cubic x = z - b/3: z^3 + p z + r = 0.
    let p = c - b * b / 3.0;
    let r = 2.0 * b * b * b / 27.0 - b * c / 3.0 + d;
    let shift = -b / 3.0;
    let discriminant = r * r / 4.0 + p * p * p / 27.0;
    let mut roots = [None; 3];
    if discriminant > 0.0 {
        let sq = discriminant.sqrt();
        roots[0] = Some((-r / 2.0 + sq).cbrt() + (-r / 2.0 - sq).cbrt() + shift);
    } else if p < 0.0 {
        let m = 2.0 * (-p / 3.0).sqrt();
        let theta = ((3.0 * r / (p * m)).clamp(-1.0, 1.0)).acos() / 3.0;
        for (k, root) in roots.iter_mut().enumerate() {
            let angle = theta - 2.0 * std::f64::consts::PI * k as f64 / 3.0;
            *root = Some(m * angle.cos() + shift);
        }
    } else {
        roots[0] = Some(shift); // triple root
    }
    for root in roots.iter_mut().flatten() {
        for _ in 0..2 {
            let f = ((*root + b) * *root + c) * *root + d;
            let df = (3.0 * *root + 2.0 * b) * *root + c;
            if df != 0.0 && f.is_finite() {
                *root -= f / df;
            }
        }
    }
    roots
}

/// Eigen-split of a symmetric 3x3 matrix known to have a zero eigenvalue (see
/// [`degenerate_conic`]); `None` when its two other eigenvalues have the same sign.
fn split_rank_two(d0: &Matrix3<f64>) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    // The characteristic polynomial is sigma (sigma^2 - trace sigma + m2), m2 the sum of the
    // principal 2x2 minors.
    let trace = d0.trace();
    let m2 = d0[(0, 0)] * d0[(1, 1)] - d0[(0, 1)] * d0[(1, 0)] + d0[(0, 0)] * d0[(2, 2)]
        - d0[(0, 2)] * d0[(2, 0)]
        + d0[(1, 1)] * d0[(2, 2)]
        - d0[(1, 2)] * d0[(2, 1)];
    let half = trace / 2.0;
    let disc = (half * half - m2).max(0.0).sqrt();
    let (mut sigma1, mut sigma2) = (half + disc, half - disc);
    if sigma1.abs() < sigma2.abs() {
        std::mem::swap(&mut sigma1, &mut sigma2);
    }
    if !exceeds(sigma1.abs(), 0.0) {
        return None;
    }
    let ratio = -sigma2 / sigma1;
    if ratio < -1e-12 {
        return None;
    }
    let e1 = eigenvector(d0, sigma1)?;
    let e2 = eigenvector(d0, sigma2)?;
    Some((e1, e2, ratio.max(0.0).sqrt()))
}

/// A unit eigenvector of the symmetric `m` for eigenvalue `sigma`: the longest cross product
/// of two rows of (m - sigma I), which is orthogonal to its row space.
fn eigenvector(m: &Matrix3<f64>, sigma: f64) -> Option<Vector3<f64>> {
    let shifted = m - Matrix3::identity() * sigma;
    let rows = [
        shifted.row(0).transpose(),
        shifted.row(1).transpose(),
        shifted.row(2).transpose(),
    ];
    let candidates = [
        rows[0].cross(&rows[1]),
        rows[0].cross(&rows[2]),
        rows[1].cross(&rows[2]),
    ];
    let best = candidates
        .iter()
        .max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    let norm = best.norm();
    (norm > 0.0 && norm.is_finite()).then(|| best / norm)
}

/// The positive depth triples on the plane `plane . lambda = 0` that satisfy the rigidity
/// equations (up to two).
fn depths_on_plane(q: &Quadrics, plane: &Vector3<f64>) -> [Option<[f64; 3]>; 2] {
    let mut out = [None; 2];
    // Eliminate the depth with the larger plane coefficient (the other choice divides by ~0).
    if plane.x.abs() >= plane.y.abs() {
        if plane.x == 0.0 {
            return out;
        }
        // lambda1 = w0 lambda2 + w1 lambda3, tau = lambda3 / lambda2, from
        // a13 (eq 12) - a12 (eq 13) = 0.
        let (w0, w1) = (-plane.y / plane.x, -plane.z / plane.x);
        let da = q.a13 - q.a12;
        let a = da * w1 * w1 + 2.0 * q.a12 * q.b13 * w1 - q.a12;
        let b = 2.0 * da * w0 * w1 - 2.0 * q.a13 * q.b12 * w1 + 2.0 * q.a12 * q.b13 * w0;
        let c = da * w0 * w0 - 2.0 * q.a13 * q.b12 * w0 + q.a13;
        for (slot, tau) in out.iter_mut().zip(positive_quadratic_roots(a, b, c)) {
            *slot = tau.and_then(|tau| {
                let l2 = (q.a23 / (tau * (tau - 2.0 * q.b23) + 1.0)).sqrt();
                let l3 = tau * l2;
                let l1 = w0 * l2 + w1 * l3;
                (l1 > 0.0 && l2.is_finite()).then_some([l1, l2, l3])
            });
        }
    } else {
        // lambda2 = w0 lambda1 + w1 lambda3, tau = lambda3 / lambda1, from
        // a23 (eq 13) - a13 (eq 23) = 0.
        let (w0, w1) = (-plane.x / plane.y, -plane.z / plane.y);
        let a = q.a23 - q.a13 - q.a13 * w1 * w1 + 2.0 * q.a13 * q.b23 * w1;
        let b = -2.0 * q.a23 * q.b13 + 2.0 * q.a13 * q.b23 * w0 - 2.0 * q.a13 * w0 * w1;
        let c = q.a23 - q.a13 * w0 * w0;
        for (slot, tau) in out.iter_mut().zip(positive_quadratic_roots(a, b, c)) {
            *slot = tau.and_then(|tau| {
                let l1 = (q.a13 / (tau * (tau - 2.0 * q.b13) + 1.0)).sqrt();
                let l3 = tau * l1;
                let l2 = w0 * l1 + w1 * l3;
                (l2 > 0.0 && l1.is_finite()).then_some([l1, l2, l3])
            });
        }
    }
    out
}

/// The positive real roots of a x^2 + b x + c (a double root once), by the cancellation-free
/// formula. Slightly negative discriminants (rounding) count as a double root.
fn positive_quadratic_roots(a: f64, b: f64, c: f64) -> [Option<f64>; 2] {
    let positive = |x: f64| (x > 0.0 && x.is_finite()).then_some(x);
    let scale = a.abs().max(b.abs()).max(c.abs());
    if !exceeds(scale, 0.0) {
        return [None, None];
    }
    if a.abs() <= 1e-14 * scale {
        return [if b != 0.0 { positive(-c / b) } else { None }, None];
    }
    let disc = b * b - 4.0 * a * c;
    if disc < -1e-12 * (b * b + (4.0 * a * c).abs()) {
        return [None, None];
    }
    let sq = disc.max(0.0).sqrt();
    let qq = -0.5 * (b + b.signum() * sq);
    if qq == 0.0 {
        return [positive(0.0), None];
    }
    let (r1, r2) = (qq / a, c / qq);
    if sq == 0.0 {
        return [positive(r1), None];
    }
    [positive(r1), positive(r2)]
}

/// R and t from the depths: the camera-frame edges (l1 y1 - l2 y2, l1 y1 - l3 y3, their cross
/// product) equal R times the cloud-frame ones.
fn pose_from_depths(
    lambda: &[f64; 3],
    y: &[Vector3<f64>; 3],
    x0: &Vector3<f64>,
    edges_inverse: &Matrix3<f64>,
) -> Option<Se3> {
    if !(lambda.iter().all(|l| *l > 0.0 && l.is_finite())) {
        return None;
    }
    let p0 = y[0] * lambda[0];
    let v1 = p0 - y[1] * lambda[1];
    let v2 = p0 - y[2] * lambda[2];
    let r = Matrix3::from_columns(&[v1, v2, v1.cross(&v2)]) * edges_inverse;
    if r.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let t = p0 - r * x0;
    Some(Se3::new(Rotation3::from_matrix_unchecked(r), t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_roots_are_roots() {
        // (x - 1)(x + 2)(x - 3) = x^3 - 2x^2 - 5x + 6
        let roots = real_cubic_roots(1.0, -2.0, -5.0, 6.0);
        let mut found: Vec<f64> = roots.iter().flatten().copied().collect();
        found.sort_by(f64::total_cmp);
        assert_eq!(found.len(), 3);
        for (r, e) in found.iter().zip([-2.0, 1.0, 3.0]) {
            assert!((r - e).abs() < 1e-12, "{found:?}");
        }
        // x^3 + x + 1: one real root near -0.6823.
        let roots = real_cubic_roots(2.0, 0.0, 2.0, 2.0);
        let r = roots[0].unwrap();
        assert!((r * r * r + r + 1.0).abs() < 1e-12);
        assert!(roots[1].is_none());
    }

    #[test]
    fn quadratic_roots_positive_only() {
        let mut r: Vec<f64> = positive_quadratic_roots(1.0, -3.0, 2.0)
            .iter()
            .flatten()
            .copied()
            .collect();
        r.sort_by(f64::total_cmp);
        assert_eq!(r, vec![1.0, 2.0]);
        assert_eq!(positive_quadratic_roots(1.0, 3.0, 2.0), [None, None]);
        assert_eq!(positive_quadratic_roots(1.0, 0.0, 1.0), [None, None]);
    }
}
