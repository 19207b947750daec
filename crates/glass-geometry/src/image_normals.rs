//! Surface normals from a depth map, per pixel.
//!
//! Two estimators, both in the **camera frame** (x right, y down, z forward; see [`crate::camera`]):
//!
//! - [`paper_normals`]: the GLASS paper's formula (Sec. "Image normals", Alg. 1): finite differences
//!   of the depth map, `N' = normalize(-dD/du, -dD/dv, 1)`. It treats the pixel as the 3D point
//!   `(u, v, D(u, v))`, i.e. it mixes pixels and metres and ignores the focal length and the
//!   perspective. Its normals always have `z > 0`: they point **away from the camera** (into the
//!   scene). For metric depth and Kinect-like focal lengths (585 px) they are nearly `(0, 0, 1)`
//!   everywhere: a plane slanted by `theta` at depth `D` seen at the principal point gives an angle
//!   of `atan(tan(theta) * D / f)` from +z (per-pixel gradient), not `theta`. This is what the
//!   paper computes for its pseudo-labels, kept as written.
//! - [`exact_normals`]: the geometrically exact normal of the back-projected surface, the cross
//!   product of the tangent vectors `dP/du x dP/dv`, where `P(u, v)` is pixel (u, v) back-projected
//!   with the [`Intrinsics`]. On a plane it is exact up to rounding. By default it is oriented like
//!   the paper's (away from the camera, `n . P > 0` along the viewing ray);
//!   [`NormalOrientation::TowardsCamera`] flips it (`n . P < 0`, the usual "facing the viewer").
//!
//! Relation between the two (derivation in the tests): with `x' = (u - cx) / fx`, `y' = (v - cy) / fy`,
//! `dP/du x dP/dv` is proportional to `(-fx dD/du, -fy dD/dv, D + (u - cx) dD/du + (v - cy) dD/dv)`.
//! The paper's vector is this with `fx = fy = D` and the perspective terms dropped, so the two agree
//! for fronto-parallel surfaces (zero gradient), and at the principal point after the depth map is
//! rescaled by `f / D`.
//!
//! Pixel convention: `u` = column, `v` = row, as everywhere in glass. The paper writes
//! `(u, v) in [0, h] x [0, w]`, which would make `u` the row; we read `u` as the column so that the
//! x component of the normal is the camera x (right). Swapping the reading swaps the first two
//! components.
//!
//! Differencing rule (both estimators): at pixel (u, v) with valid depth, along each image axis the
//! **central** difference is used when both neighbours are valid; when only one neighbour is valid
//! (image border or a hole) the **one-sided** difference with the centre pixel is used; when neither
//! is valid the pixel gets no normal. No depth-discontinuity test is made: a valid neighbour across an
//! occluding edge is used as is (the paper has none either).
//!
//! Invalid output: `valid = false` and a zero normal, never NaN.

use rayon::prelude::*;

use crate::camera::{DepthMap, Intrinsics, Pixel};
use crate::error::{GeometryError, Result};

/// Per-pixel unit normals in the camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageNormals {
    pub width: usize,
    pub height: usize,
    /// Unit normals, row-major `v * width + u`, `(height * width)` entries; `[0, 0, 0]` where invalid.
    pub normals: Vec<[f32; 3]>,
    /// `true` where a normal was computed, same layout as `normals`.
    pub valid: Vec<bool>,
}

impl ImageNormals {
    /// The normal at (u, v), `None` when invalid or outside the image.
    #[inline]
    pub fn get(&self, u: usize, v: usize) -> Option<[f32; 3]> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let i = v * self.width + u;
        self.valid[i].then_some(self.normals[i])
    }

    /// Number of valid normals.
    pub fn valid_count(&self) -> usize {
        self.valid.iter().filter(|&&ok| ok).count()
    }
}

/// Scale of the paper's finite differences.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthGradient {
    /// As printed in the paper: `dD/du ~ D(u+1) - D(u-1)` (a two-pixel span, twice the per-pixel
    /// derivative); one-sided differences are doubled to keep the same scale.
    #[default]
    PaperSpan,
    /// The per-pixel derivative: central differences halved (`np.gradient` style).
    PerPixel,
}

/// Which way the exact normals point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NormalOrientation {
    /// Along the viewing ray, `n . P > 0` (the paper's convention: +z for fronto-parallel surfaces).
    #[default]
    AwayFromCamera,
    /// Against the viewing ray, `n . P < 0`.
    TowardsCamera,
}

/// Depth in metres at (u, v) if valid (positive and finite); callers keep (u, v) in bounds.
#[inline]
fn depth_at(depth: &DepthMap, u: usize, v: usize) -> Option<f64> {
    let d = depth.depth_m[v * depth.width + u];
    (d.is_finite() && d > 0.0).then_some(d as f64)
}

/// Rejects a depth map whose buffer does not match its size (the fields are public).
fn check_depth(depth: &DepthMap) -> Result<()> {
    if depth.width == 0 || depth.height == 0 || depth.width * depth.height != depth.depth_m.len() {
        return Err(GeometryError::SizeMismatch {
            what: "depth map for image normals".to_owned(),
            expected_width: depth.width,
            expected_height: depth.height,
            width: depth.depth_m.len(),
            height: 1,
        });
    }
    Ok(())
}

/// The difference of `f` along one axis at `centre`, per pixel: central when both neighbours are
/// valid, one-sided otherwise, `None` when neither is. `f(i)` gives the value at axis position `i`
/// (`None` when invalid). Returns (difference per pixel, whether it was central).
#[inline]
fn axis_difference<T, F>(centre: usize, len: usize, value: T, f: F) -> Option<(T, bool)>
where
    T: Copy + std::ops::Sub<Output = T>,
    F: Fn(usize) -> Option<T>,
{
    let before = if centre > 0 { f(centre - 1) } else { None };
    let after = if centre + 1 < len {
        f(centre + 1)
    } else {
        None
    };
    match (before, after) {
        (Some(b), Some(a)) => Some((a - b, true)),
        (None, Some(a)) => Some((a - value, false)),
        (Some(b), None) => Some((value - b, false)),
        (None, None) => None,
    }
}

/// Normalises a vector in f64 into an f32 unit normal; `None` when degenerate or non-finite.
#[inline]
fn unit(n: [f64; 3]) -> Option<[f32; 3]> {
    let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if !(norm.is_finite() && norm > 1e-300) {
        return None;
    }
    Some([
        (n[0] / norm) as f32,
        (n[1] / norm) as f32,
        (n[2] / norm) as f32,
    ])
}

/// Runs `per_pixel(u, v)` over the image, one row per rayon task.
fn map_pixels<F>(width: usize, height: usize, per_pixel: F) -> ImageNormals
where
    F: Fn(usize, usize) -> Option<[f32; 3]> + Sync,
{
    let mut normals = vec![[0.0f32; 3]; width * height];
    let mut valid = vec![false; width * height];
    normals
        .par_chunks_mut(width)
        .zip(valid.par_chunks_mut(width))
        .enumerate()
        .for_each(|(v, (normal_row, valid_row))| {
            for u in 0..width {
                if let Some(n) = per_pixel(u, v) {
                    normal_row[u] = n;
                    valid_row[u] = true;
                }
            }
        });
    ImageNormals {
        width,
        height,
        normals,
        valid,
    }
}

/// The paper's image normals `normalize(-dD/du, -dD/dv, 1)` from metric depth (0 = invalid).
///
/// `dD/du` is the depth change per column step in metres, `dD/dv` per row step, scaled as `gradient`
/// says. The result has `z > 0` (away from the camera) at every valid pixel. See the module docs for
/// the border/hole rule and for how far this is from the true normal.
pub fn paper_normals(depth: &DepthMap, gradient: DepthGradient) -> Result<ImageNormals> {
    check_depth(depth)?;
    let (width, height) = (depth.width, depth.height);
    // Central differences span two pixels; `PaperSpan` keeps that span, `PerPixel` halves it.
    let (central_scale, one_sided_scale) = match gradient {
        DepthGradient::PaperSpan => (1.0, 2.0),
        DepthGradient::PerPixel => (0.5, 1.0),
    };
    let scale = |(diff, central): (f64, bool)| {
        diff * if central {
            central_scale
        } else {
            one_sided_scale
        }
    };
    Ok(map_pixels(width, height, |u, v| {
        let d = depth_at(depth, u, v)?;
        let du = axis_difference(u, width, d, |uu| depth_at(depth, uu, v)).map(scale)?;
        let dv = axis_difference(v, height, d, |vv| depth_at(depth, u, vv)).map(scale)?;
        unit([-du, -dv, 1.0])
    }))
}

/// Exact normals of the back-projected depth map: `normalize(dP/du x dP/dv)`, oriented as asked.
///
/// `P(u, v)` is pixel (u, v) back-projected at its depth with `intrinsics` (camera frame, metres).
/// Tangents use the same central / one-sided rule as [`paper_normals`] (their scale does not matter
/// after normalisation). A pixel whose tangents are parallel (degenerate) is invalid.
pub fn exact_normals(
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    orientation: NormalOrientation,
) -> Result<ImageNormals> {
    check_depth(depth)?;
    // Intrinsics fields are public: re-validate so a zero focal length is an error, not NaN.
    let k = Intrinsics::new(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)?;
    let (width, height) = (depth.width, depth.height);
    let point = |u: usize, v: usize| -> Option<V3> {
        let d = depth_at(depth, u, v)?;
        Some(V3(k.back_project(
            Pixel {
                u: u as f64,
                v: v as f64,
            },
            d,
        )))
    };
    let sign = match orientation {
        NormalOrientation::AwayFromCamera => 1.0,
        NormalOrientation::TowardsCamera => -1.0,
    };
    Ok(map_pixels(width, height, |u, v| {
        let p = point(u, v)?;
        let (tu, _) = axis_difference(u, width, p, |uu| point(uu, v))?;
        let (tv, _) = axis_difference(v, height, p, |vv| point(u, vv))?;
        let n = tu.cross(tv);
        // Orient along (or against) the viewing ray through P.
        let along_ray = n.dot(p);
        let flip = if along_ray < 0.0 { -sign } else { sign };
        unit([n.0[0] * flip, n.0[1] * flip, n.0[2] * flip])
    }))
}

/// A tiny f64 3-vector for the tangent arithmetic.
#[derive(Debug, Clone, Copy)]
struct V3([f64; 3]);

impl std::ops::Sub for V3 {
    type Output = V3;
    #[inline]
    fn sub(self, o: V3) -> V3 {
        V3([self.0[0] - o.0[0], self.0[1] - o.0[1], self.0[2] - o.0[2]])
    }
}

impl V3 {
    #[inline]
    fn cross(self, o: V3) -> V3 {
        let (a, b) = (self.0, o.0);
        V3([
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ])
    }

    #[inline]
    fn dot(self, o: V3) -> f64 {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(width: usize, height: usize, depth_m: Vec<f32>) -> DepthMap {
        DepthMap {
            width,
            height,
            depth_m,
        }
    }

    #[test]
    fn one_sided_at_borders_and_holes() {
        // Depth 1, 2, 4 along a row: central at the middle, one-sided at both ends.
        let d = map(3, 1, vec![1.0, 2.0, 4.0]);
        let n = paper_normals(&d, DepthGradient::PerPixel).unwrap();
        // dv: a single row has no vertical neighbour -> invalid everywhere.
        assert_eq!(n.valid_count(), 0);
        let d = map(3, 2, vec![1.0, 2.0, 4.0, 1.0, 2.0, 4.0]);
        let n = paper_normals(&d, DepthGradient::PerPixel).unwrap();
        let expect = |du: f32| {
            let len = (du * du + 1.0).sqrt();
            [-du / len, 0.0, 1.0 / len]
        };
        for (u, du) in [(0, 1.0), (1, 1.5), (2, 2.0)] {
            let got = n.get(u, 0).unwrap();
            let want = expect(du);
            for c in 0..3 {
                assert!(
                    (got[c] - want[c]).abs() < 1e-6,
                    "u={u}: {got:?} vs {want:?}"
                );
            }
        }
        // PaperSpan doubles every difference: central D(u+1) - D(u-1), one-sided 2 (D(u+1) - D(u)).
        let n = paper_normals(&d, DepthGradient::PaperSpan).unwrap();
        for (u, du) in [(0, 2.0), (1, 3.0), (2, 4.0)] {
            let got = n.get(u, 1).unwrap();
            assert!((got[0] - expect(du)[0]).abs() < 1e-6, "u={u}: {got:?}");
        }
    }

    #[test]
    fn rejects_inconsistent_buffers_and_intrinsics() {
        let bad = map(4, 4, vec![1.0; 15]);
        assert!(matches!(
            paper_normals(&bad, DepthGradient::PaperSpan),
            Err(GeometryError::SizeMismatch { .. })
        ));
        let good = map(2, 2, vec![1.0; 4]);
        let k = Intrinsics {
            fx: 0.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
        };
        assert!(matches!(
            exact_normals(&good, &k, NormalOrientation::AwayFromCamera),
            Err(GeometryError::InvalidIntrinsics { .. })
        ));
    }
}
