//! Point normals by PCA over the k nearest neighbours (GLASS "Point Normal Estimation Unit").
//!
//! For each point the k nearest neighbours are found (the point itself included, as Open3D
//! `estimate_normals(KDTreeSearchParamKNN(k))`), their covariance
//! `C = 1/k Σ (p_b - p̄)(p_b - p̄)ᵀ` is formed in f64, and the normal is the unit eigenvector
//! of the smallest eigenvalue of `C` ([`sym_eigen3`], a closed-form solver). With a viewpoint
//! (e.g. the camera centre) the sign is flipped so that the normal points towards it.
//!
//! The neighbourhood size is fixed or the paper's density-adaptive rule
//! ([`NeighbourhoodSize::Adaptive`]).
//!
//! Degenerate neighbourhoods never give NaN:
//! - all neighbours coincide (zero covariance) or the covariance is not finite: the normal
//!   falls back to the unit direction towards the viewpoint, or `[0, 0, 1]` without one (or
//!   when the point is at the viewpoint); [`PointNormals::degenerate`] counts these points;
//! - collinear neighbours: some unit vector perpendicular to the line (deterministic);
//! - planar or generic neighbourhoods: the plane normal.

use std::num::NonZeroUsize;

use rayon::prelude::*;

use crate::error::{check_cloud, GeometryError, Result};
use crate::knn::{KdTree3, KnnScratch};

/// How many neighbours each point's normal uses (the point itself included).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NeighbourhoodSize {
    /// The same `k` for every point (Open3D `KDTreeSearchParamKNN(k)`).
    Fixed(usize),
    /// GLASS density-adaptive k: `rho_i` = mean distance from point i to its `k0` nearest
    /// other points; points with `rho_i > mean(rho)` (sparse) use `k_sparse` neighbours, the
    /// others `k0` (both counts include the point itself).
    Adaptive { k0: usize, k_sparse: usize },
}

impl NeighbourhoodSize {
    /// The paper's setting: k0 = 8, k = 12 in sparse regions.
    pub const GLASS_ADAPTIVE: NeighbourhoodSize = NeighbourhoodSize::Adaptive {
        k0: 8,
        k_sparse: 12,
    };
}

/// Settings of [`estimate_normals`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalsConfig {
    /// Neighbours per point.
    pub neighbours: NeighbourhoodSize,
    /// Orient every normal towards this point (m, in the cloud's frame), e.g. the camera
    /// centre; `None` keeps the solver's sign, which is arbitrary (as Open3D's).
    pub viewpoint_m: Option<[f32; 3]>,
}

impl NormalsConfig {
    /// Fixed `k`, unoriented (the Open3D parity setting).
    pub fn knn(k: usize) -> Self {
        Self {
            neighbours: NeighbourhoodSize::Fixed(k),
            viewpoint_m: None,
        }
    }

    /// The GLASS setting: adaptive k (8 / 12), oriented towards `viewpoint_m`.
    pub fn glass(viewpoint_m: [f32; 3]) -> Self {
        Self {
            neighbours: NeighbourhoodSize::GLASS_ADAPTIVE,
            viewpoint_m: Some(viewpoint_m),
        }
    }
}

/// Normals of a cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct PointNormals {
    /// `(n,)` unit normals, in the caller's point order.
    pub normals: Vec<[f32; 3]>,
    /// How many points had a degenerate (zero or non-finite covariance) neighbourhood and got
    /// the fallback normal.
    pub degenerate: usize,
    /// How many points used the larger `k_sparse` (adaptive mode; 0 for a fixed k).
    pub sparse: usize,
}

/// Eigen-decomposition of a symmetric 3x3 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymEigen3 {
    /// Eigenvalues, ascending.
    pub values: [f64; 3],
    /// `vectors[i]` is the unit eigenvector of `values[i]`; the three form a right-handed
    /// orthonormal basis.
    pub vectors: [[f64; 3]; 3],
}

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// A unit vector orthogonal to the unit vector `w`, and a second one completing the basis.
#[inline]
fn orthogonal_complement(w: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let u = if w[0].abs() > w[1].abs() {
        let inv = 1.0 / (w[0] * w[0] + w[2] * w[2]).sqrt();
        [-w[2] * inv, 0.0, w[0] * inv]
    } else {
        let inv = 1.0 / (w[1] * w[1] + w[2] * w[2]).sqrt();
        [0.0, w[2] * inv, -w[1] * inv]
    };
    (u, cross(w, u))
}

/// Unit eigenvector of a simple (multiplicity 1) eigenvalue `lambda` of `a`: the largest cross
/// product of two rows of `a - lambda I`. Falls back to an axis when all products vanish.
#[inline]
fn eigenvector_simple(a: &[[f64; 3]; 3], lambda: f64) -> [f64; 3] {
    let r0 = [a[0][0] - lambda, a[0][1], a[0][2]];
    let r1 = [a[0][1], a[1][1] - lambda, a[1][2]];
    let r2 = [a[0][2], a[1][2], a[2][2] - lambda];
    let c01 = cross(r0, r1);
    let c02 = cross(r0, r2);
    let c12 = cross(r1, r2);
    let d01 = dot(c01, c01);
    let d02 = dot(c02, c02);
    let d12 = dot(c12, c12);
    let (best, d) = if d01 >= d02 && d01 >= d12 {
        (c01, d01)
    } else if d02 >= d12 {
        (c02, d02)
    } else {
        (c12, d12)
    };
    if d > 0.0 && d.is_finite() {
        scale(best, 1.0 / d.sqrt())
    } else {
        [1.0, 0.0, 0.0]
    }
}

/// Unit eigenvector of `lambda` orthogonal to the eigenvector `w` (Eberly's
/// ComputeEigenvector1: solve the 2x2 problem in the plane orthogonal to `w`).
#[inline]
fn eigenvector_in_plane(a: &[[f64; 3]; 3], w: [f64; 3], lambda: f64) -> [f64; 3] {
    let (u, v) = orthogonal_complement(w);
    let mul = |x: [f64; 3]| {
        [
            a[0][0] * x[0] + a[0][1] * x[1] + a[0][2] * x[2],
            a[0][1] * x[0] + a[1][1] * x[1] + a[1][2] * x[2],
            a[0][2] * x[0] + a[1][2] * x[1] + a[2][2] * x[2],
        ]
    };
    let au = mul(u);
    let av = mul(v);
    let mut m00 = dot(u, au) - lambda;
    let mut m01 = dot(u, av);
    let mut m11 = dot(v, av) - lambda;
    let (a00, a01, a11) = (m00.abs(), m01.abs(), m11.abs());
    let comb = |su: f64, sv: f64| {
        [
            su * u[0] - sv * v[0],
            su * u[1] - sv * v[1],
            su * u[2] - sv * v[2],
        ]
    };
    if a00 >= a11 {
        if a00.max(a01) > 0.0 {
            if a00 >= a01 {
                m01 /= m00;
                m00 = 1.0 / (1.0 + m01 * m01).sqrt();
                m01 *= m00;
            } else {
                m00 /= m01;
                m01 = 1.0 / (1.0 + m00 * m00).sqrt();
                m00 *= m01;
            }
            comb(m01, m00)
        } else {
            u
        }
    } else if a11.max(a01) > 0.0 {
        if a11 >= a01 {
            m01 /= m11;
            m11 = 1.0 / (1.0 + m01 * m01).sqrt();
            m01 *= m11;
        } else {
            m11 /= m01;
            m01 = 1.0 / (1.0 + m11 * m11).sqrt();
            m11 *= m01;
        }
        comb(m11, m01)
    } else {
        u
    }
}

/// Closed-form eigen-decomposition of the symmetric matrix `a` (only the upper triangle is
/// read), after D. Eberly, "A Robust Eigensolver for 3x3 Symmetric Matrices" (2014): the
/// eigenvalues from the trigonometric solution of the characteristic cubic on the scaled
/// matrix, the eigenvector of the best-separated eigenvalue from row cross products, the
/// second in the orthogonal plane, the third by a cross product.
///
/// Never NaN for finite input: a zero matrix or a multiple of the identity gives the identity
/// basis. A non-finite input gives zero eigenvalues and the identity basis.
pub fn sym_eigen3(a: [[f64; 3]; 3]) -> SymEigen3 {
    const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let upper = [a[0][0], a[0][1], a[0][2], a[1][1], a[1][2], a[2][2]];
    if upper.iter().any(|v| !v.is_finite()) {
        return SymEigen3 {
            values: [0.0; 3],
            vectors: IDENTITY,
        };
    }
    let max_abs = upper.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if max_abs == 0.0 {
        return SymEigen3 {
            values: [0.0; 3],
            vectors: IDENTITY,
        };
    }
    let s = 1.0 / max_abs;
    let m = [
        [a[0][0] * s, a[0][1] * s, a[0][2] * s],
        [a[0][1] * s, a[1][1] * s, a[1][2] * s],
        [a[0][2] * s, a[1][2] * s, a[2][2] * s],
    ];
    let q = (m[0][0] + m[1][1] + m[2][2]) / 3.0;
    let b00 = m[0][0] - q;
    let b11 = m[1][1] - q;
    let b22 = m[2][2] - q;
    let off = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    let p = ((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off) / 6.0).sqrt();
    if p == 0.0 || !p.is_finite() {
        return SymEigen3 {
            values: [q * max_abs; 3],
            vectors: IDENTITY,
        };
    }
    let c00 = b11 * b22 - m[1][2] * m[1][2];
    let c01 = m[0][1] * b22 - m[1][2] * m[0][2];
    let c02 = m[0][1] * m[1][2] - b11 * m[0][2];
    let det = (b00 * c00 - m[0][1] * c01 + m[0][2] * c02) / (p * p * p);
    let half_det = (0.5 * det).clamp(-1.0, 1.0);
    let angle = half_det.acos() / 3.0;
    const TWO_THIRDS_PI: f64 = 2.094_395_102_393_195_5;
    let beta2 = 2.0 * angle.cos();
    let beta0 = 2.0 * (angle + TWO_THIRDS_PI).cos();
    let beta1 = -(beta0 + beta2);
    let values_scaled = [q + p * beta0, q + p * beta1, q + p * beta2];
    let (v0, v1, v2) = if half_det >= 0.0 {
        // The largest eigenvalue is the best separated.
        let v2 = eigenvector_simple(&m, values_scaled[2]);
        let v1 = eigenvector_in_plane(&m, v2, values_scaled[1]);
        (cross(v1, v2), v1, v2)
    } else {
        let v0 = eigenvector_simple(&m, values_scaled[0]);
        let v1 = eigenvector_in_plane(&m, v0, values_scaled[1]);
        (v0, v1, cross(v0, v1))
    };
    SymEigen3 {
        values: values_scaled.map(|v| v * max_abs),
        vectors: [v0, v1, v2],
    }
}

/// Covariance (upper triangle as a full matrix, f64) of `pts`, centred on their mean; the
/// offsets are taken from `origin` in f64 first, so far-from-origin clouds keep precision.
#[inline]
fn covariance<I: Iterator<Item = [f32; 3]>>(origin: [f32; 3], pts: I) -> [[f64; 3]; 3] {
    let o = origin.map(f64::from);
    let mut n = 0.0f64;
    let mut s1 = [0.0f64; 3];
    let mut s2 = [0.0f64; 6];
    for p in pts {
        let d = [
            f64::from(p[0]) - o[0],
            f64::from(p[1]) - o[1],
            f64::from(p[2]) - o[2],
        ];
        n += 1.0;
        s1[0] += d[0];
        s1[1] += d[1];
        s1[2] += d[2];
        s2[0] += d[0] * d[0];
        s2[1] += d[0] * d[1];
        s2[2] += d[0] * d[2];
        s2[3] += d[1] * d[1];
        s2[4] += d[1] * d[2];
        s2[5] += d[2] * d[2];
    }
    let inv = 1.0 / n;
    let m = scale(s1, inv);
    let c00 = s2[0] * inv - m[0] * m[0];
    let c01 = s2[1] * inv - m[0] * m[1];
    let c02 = s2[2] * inv - m[0] * m[2];
    let c11 = s2[3] * inv - m[1] * m[1];
    let c12 = s2[4] * inv - m[1] * m[2];
    let c22 = s2[5] * inv - m[2] * m[2];
    [[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]]
}

/// The normal of one neighbourhood: smallest eigenvector, oriented; `None` when degenerate.
#[inline]
fn normal_of(cov: &[[f64; 3]; 3]) -> Option<[f64; 3]> {
    let diag_max = cov[0][0].max(cov[1][1]).max(cov[2][2]);
    if !(diag_max > 0.0 && diag_max.is_finite()) {
        return None;
    }
    let e = sym_eigen3(*cov);
    let v = e.vectors[0];
    let norm2 = dot(v, v);
    (norm2 > 0.0 && norm2.is_finite()).then(|| scale(v, 1.0 / norm2.sqrt()))
}

/// Fallback normal of a degenerate neighbourhood at `p`.
fn fallback_normal(p: [f32; 3], viewpoint: Option<[f32; 3]>) -> [f64; 3] {
    if let Some(vp) = viewpoint {
        let d = [0, 1, 2].map(|a| f64::from(vp[a]) - f64::from(p[a]));
        let n2 = dot(d, d);
        if n2 > 0.0 && n2.is_finite() {
            return scale(d, 1.0 / n2.sqrt());
        }
    }
    [0.0, 0.0, 1.0]
}

#[inline]
fn orient(n: [f64; 3], p: [f32; 3], viewpoint: Option<[f32; 3]>) -> [f64; 3] {
    match viewpoint {
        Some(vp) => {
            let d = [0, 1, 2].map(|a| f64::from(vp[a]) - f64::from(p[a]));
            if dot(n, d) < 0.0 {
                scale(n, -1.0)
            } else {
                n
            }
        }
        None => n,
    }
}

fn check_k(k: usize, name: &'static str, available: usize) -> Result<NonZeroUsize> {
    let nz = NonZeroUsize::new(k).ok_or_else(|| GeometryError::InvalidParameter {
        name,
        value: "0".to_owned(),
        reason: "a normal needs at least one neighbour (3 for a meaningful plane)".to_owned(),
    })?;
    if k > available {
        return Err(GeometryError::KTooLarge {
            what: "point normals",
            k,
            available,
        });
    }
    Ok(nz)
}

/// Normals of `points` (m) with the settings in `config`; builds its own k-d tree.
///
/// Errors: empty cloud, non-finite point, k = 0, k (or adaptive k0 + 1 / k_sparse) larger than
/// the cloud, a non-finite viewpoint.
pub fn estimate_normals(points: &[[f32; 3]], config: &NormalsConfig) -> Result<PointNormals> {
    check_cloud(points, "point normals")?;
    let tree = KdTree3::new(points)?;
    estimate_normals_with_tree(&tree, config)
}

/// [`estimate_normals`] on the points of an existing tree (normals in the order of the slice
/// the tree was built from).
pub fn estimate_normals_with_tree(tree: &KdTree3, config: &NormalsConfig) -> Result<PointNormals> {
    if let Some(vp) = config.viewpoint_m {
        if vp.iter().any(|c| !c.is_finite()) {
            return Err(GeometryError::InvalidParameter {
                name: "viewpoint_m",
                value: format!("{vp:?}"),
                reason: "the viewpoint must be finite".to_owned(),
            });
        }
    }
    let n = tree.len();
    let sorted = tree.sorted_points();
    let viewpoint = config.viewpoint_m;
    // (normal, degenerate) per internal position; neighbours given by internal position.
    let solve = |pos: usize, neighbours: &[u32]| -> ([f32; 3], bool) {
        let p = sorted[pos];
        let cov = covariance(p, neighbours.iter().map(|&nb| sorted[nb as usize]));
        match normal_of(&cov) {
            Some(nrm) => (orient(nrm, p, viewpoint).map(|c| c as f32), false),
            None => (fallback_normal(p, viewpoint).map(|c| c as f32), true),
        }
    };
    let mut per_sorted: Vec<([f32; 3], bool)> = vec![([0.0; 3], false); n];
    let mut sparse = 0usize;
    match config.neighbours {
        NeighbourhoodSize::Fixed(k) => {
            let nz = check_k(k, "k", n)?;
            per_sorted
                .par_iter_mut()
                .enumerate()
                .with_min_len(256)
                .for_each_init(
                    || (KnnScratch::default(), Vec::with_capacity(k)),
                    |(top, buf), (pos, out)| {
                        tree.knn_into(&sorted[pos], nz, top);
                        buf.clear();
                        buf.extend(top.result(false).iter().map(|c| c.pos));
                        *out = solve(pos, buf);
                    },
                );
        }
        NeighbourhoodSize::Adaptive { k0, k_sparse } => {
            check_k(k0, "k0", n)?;
            check_k(k_sparse, "k_sparse", n)?;
            let k_rho = k0 + 1;
            let k_max = k_rho.max(k_sparse);
            let nz_max = check_k(k_max, "k0 + 1", n)?;
            // Pass 1: the k_max nearest (internal positions) and rho of every point.
            let mut table = vec![0u32; n * k_max];
            let mut rho = vec![0f64; n];
            table
                .par_chunks_mut(k_max)
                .zip(rho.par_iter_mut())
                .enumerate()
                .with_min_len(256)
                .for_each_init(KnnScratch::default, |top, (pos, (row, r))| {
                    tree.knn_into(&sorted[pos], nz_max, top);
                    let found = top.result(true);
                    let sum: f64 = found[..k_rho]
                        .iter()
                        .map(|c| f64::from(c.sq_dist_m2()).sqrt())
                        .sum();
                    *r = sum / k0 as f64;
                    for (slot, c) in row.iter_mut().zip(found) {
                        *slot = c.pos;
                    }
                });
            let mean_rho = rho.iter().sum::<f64>() / n as f64;
            // Pass 2: covariances with k0 or k_sparse neighbours.
            sparse = per_sorted
                .par_iter_mut()
                .enumerate()
                .with_min_len(256)
                .map(|(pos, out)| {
                    let is_sparse = rho[pos] > mean_rho;
                    let k = if is_sparse { k_sparse } else { k0 };
                    *out = solve(pos, &table[pos * k_max..pos * k_max + k]);
                    usize::from(is_sparse)
                })
                .sum();
        }
    }
    let degenerate = per_sorted.iter().filter(|(_, d)| *d).count();
    let rank = tree.original_to_sorted();
    let normals = rank.par_iter().map(|&r| per_sorted[r as usize].0).collect();
    Ok(PointNormals {
        normals,
        degenerate,
        sparse,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, SymmetricEigen};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn check_decomposition(a: [[f64; 3]; 3], tol: f64) {
        let e = sym_eigen3(a);
        let scale_a = a
            .iter()
            .flatten()
            .fold(0.0f64, |m, v| m.max(v.abs()))
            .max(1e-300);
        for v in e.values.iter().chain(e.vectors.iter().flatten()) {
            assert!(v.is_finite(), "{a:?} -> {e:?}");
        }
        assert!(
            e.values[0] <= e.values[1] + tol * scale_a
                && e.values[1] <= e.values[2] + tol * scale_a
        );
        // Orthonormal and A v = lambda v.
        for i in 0..3 {
            let vi = e.vectors[i];
            assert!((dot(vi, vi) - 1.0).abs() < 1e-9, "{a:?} -> {e:?}");
            for j in 0..i {
                assert!(dot(vi, e.vectors[j]).abs() < 1e-6, "{a:?} -> {e:?}");
            }
            let av = [0, 1, 2].map(|r| a[r][0] * vi[0] + a[r][1] * vi[1] + a[r][2] * vi[2]);
            for r in 0..3 {
                assert!(
                    (av[r] - e.values[i] * vi[r]).abs() <= tol * scale_a,
                    "residual {a:?} -> {e:?}"
                );
            }
        }
        // Eigenvalues against nalgebra.
        let m = Matrix3::from_fn(|r, c| a[r][c]);
        let mut nv: Vec<f64> = SymmetricEigen::new(m).eigenvalues.iter().copied().collect();
        nv.sort_by(|x, y| x.total_cmp(y));
        for i in 0..3 {
            assert!(
                (nv[i] - e.values[i]).abs() <= tol * scale_a,
                "{a:?}: {nv:?} vs {:?}",
                e.values
            );
        }
    }

    fn cov_of(pts: &[[f64; 3]]) -> [[f64; 3]; 3] {
        let f: Vec<[f32; 3]> = pts.iter().map(|p| p.map(|c| c as f32)).collect();
        covariance(f[0], f.iter().copied())
    }

    #[test]
    fn eigen_solver_matches_nalgebra_on_random_covariances() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20_000 {
            let pts: Vec<[f64; 3]> = (0..rng.random_range(3..20))
                .map(|_| [0, 1, 2].map(|_| rng.random_range(-1.0..1.0)))
                .collect();
            check_decomposition(cov_of(&pts), 1e-9);
        }
    }

    #[test]
    fn eigen_solver_handles_degenerate_matrices() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut cases: Vec<[[f64; 3]; 3]> = vec![
            [[0.0; 3]; 3],
            [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]],
            [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
            [[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]],
            [[1e-300, 0.0, 0.0], [0.0, 1e-300, 0.0], [0.0, 0.0, 0.0]],
            [[1e300, 0.0, 0.0], [0.0, 1e300, 0.0], [0.0, 0.0, 1.0]],
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0 + 1e-15]],
        ];
        for _ in 0..5000 {
            let dir = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0f64));
            let origin = [0, 1, 2].map(|_| rng.random_range(-5.0..5.0f64));
            let u = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0f64));
            let n = rng.random_range(2..15);
            // Collinear.
            let line: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    let t = rng.random_range(-0.1..0.1);
                    [0, 1, 2].map(|a| origin[a] + t * dir[a])
                })
                .collect();
            cases.push(cov_of(&line));
            // Planar.
            let plane: Vec<[f64; 3]> = (0..n + 1)
                .map(|_| {
                    let (s, t) = (rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
                    [0, 1, 2].map(|a| origin[a] + s * dir[a] + t * u[a])
                })
                .collect();
            cases.push(cov_of(&plane));
            // Repeated points.
            cases.push(cov_of(&vec![origin; n]));
        }
        for a in cases {
            check_decomposition(a, 1e-7);
        }
        // Non-finite input.
        let e = sym_eigen3([[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert!(e
            .values
            .iter()
            .chain(e.vectors.iter().flatten())
            .all(|v| v.is_finite()));
    }

    #[test]
    fn plane_normal_from_solver() {
        let pts: Vec<[f64; 3]> = (0..25)
            .map(|i| [(i % 5) as f64 * 0.01, (i / 5) as f64 * 0.01, 2.0])
            .collect();
        let n = normal_of(&cov_of(&pts)).unwrap();
        assert!((n[2].abs() - 1.0).abs() < 1e-9, "{n:?}");
        assert!(normal_of(&cov_of(&[[1.0, 2.0, 3.0]; 5])).is_none());
    }
}
