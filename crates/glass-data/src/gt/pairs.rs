//! Pixel-point pairs by mutual nearest neighbours (vision3d
//! `get_2d3d_correspondences_mutual`, reference-2d3dmatr.md §2.1).
//!
//! 1. Every valid pixel (0 < z <= 6 m) is back-projected into the camera frame, in f64 like the
//!    reference's numpy code: `z` is the f32 depth, `x = (u - cx) z / fx`, `y = (v - cy) z / fy`
//!    with `v` per [`RowConvention`](super::RowConvention).
//! 2. The fragment is mapped into the camera frame (`cloud_to_camera`).
//! 3. Pixel `i` and point `j` pair up when each is the other's nearest neighbour in 3D (the
//!    point's nearest pixel is searched in its pixel window, which holds every pixel within
//!    the 3D radius; the pixel's nearest point in the cloud's k-d tree),
//! 4. their distance is < `radius_3d_m` and the pixel is < `radius_2d_px` from the point's
//!    projection truncated towards zero to integer pixels (numpy `astype(int)`).
//!
//! Pairs come sorted by flat pixel index `v * width + u`, as the reference's.

use glass_geometry::{DepthMap, Intrinsics, Se3};
use rayon::prelude::*;

use super::{pixel_window, valid_depth, CameraCloud, GtConfig, RowConvention};
use crate::error::Result;

/// The f32 k-d tree of the cloud gives this many candidates, which are then ranked by exact
/// f64 distance (the reference ranks in f64); more than enough for rounding-level near ties.
const REFINE_CANDIDATES: usize = 4;

/// Pixel-point ground-truth pairs, `C` of them, sorted by flat pixel index.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PixelPointPairs {
    /// `(C,)` pixel of each pair as `[u, v]` = `[column, row]`.
    pub pixels_uv: Vec<[u32; 2]>,
    /// `(C,)` index of each pair's point in the fine points (stage 0).
    pub point_indices: Vec<u32>,
}

impl PixelPointPairs {
    /// Number of pairs `C`.
    pub fn len(&self) -> usize {
        self.point_indices.len()
    }

    pub fn is_empty(&self) -> bool {
        self.point_indices.is_empty()
    }

    /// `(C,)` flat pixel indices `v * width + u`.
    pub fn flat_pixel_indices(&self, width: usize) -> Vec<u32> {
        self.pixels_uv
            .iter()
            .map(|&[u, v]| v * width as u32 + u)
            .collect()
    }

    /// `(C,)` pixels in the reference's `(h, w)` = `[row, column]` order.
    pub fn pixels_hw(&self) -> Vec<[u32; 2]> {
        self.pixels_uv.iter().map(|&[u, v]| [v, u]).collect()
    }
}

/// The pixel-point pairs of one image and fragment (`points_cloud` `(N, 3)`, fragment frame, m).
///
/// Errors: an empty or non-finite cloud, a non-finite transform, an invalid config. An image
/// without valid depth gives no pairs.
pub fn pixel_point_pairs(
    depth: &DepthMap,
    intrinsics: &Intrinsics,
    points_cloud: &[[f32; 3]],
    cloud_to_camera: &Se3,
    config: &GtConfig,
) -> Result<PixelPointPairs> {
    config.validate()?;
    let camera = CameraCloud::new(points_cloud, cloud_to_camera)?;
    pairs_with_cloud(depth, intrinsics, &camera, config)
}

/// The back-projection of every pixel (f64, `z = 0` where invalid), row-major.
fn back_project_all(depth: &DepthMap, k: &Intrinsics, config: &GtConfig) -> Vec<[f64; 3]> {
    let width = depth.width;
    let mut points = vec![[0.0f64; 3]; width * depth.height];
    points
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(v, row)| {
            for (u, p) in row.iter_mut().enumerate() {
                let i = v * width + u;
                let Some(z) = valid_depth(depth, i, config.max_depth_m) else {
                    continue;
                };
                let z = f64::from(z);
                let v_px = match config.row_convention {
                    RowConvention::Integer => v as f64,
                    RowConvention::ReferenceTrueDivision => i as f64 / width as f64,
                };
                *p = [(u as f64 - k.cx) * z / k.fx, (v_px - k.cy) * z / k.fy, z];
            }
        });
    points
}

#[inline]
fn sq_dist_f64(a: [f64; 3], b: [f32; 3]) -> f64 {
    let d = |i: usize| a[i] - f64::from(b[i]);
    d(0) * d(0) + d(1) * d(1) + d(2) * d(2)
}

/// The nearest valid pixel of camera-frame point `q`, if one is (up to rounding) within
/// `radius_m` (flat index, squared distance in m²; ties: lower flat index). Only the pixel window that can hold such
/// pixels is scanned ([`pixel_window`]), which gives the same answer as a search over all
/// pixels whenever the nearest pixel is within the radius, the only case that can pair up.
fn nearest_pixel_within(
    q: [f32; 3],
    image: &[[f64; 3]],
    depth: &DepthMap,
    k: &Intrinsics,
    radius_m: f64,
) -> Option<(usize, f64)> {
    let qd = [f64::from(q[0]), f64::from(q[1]), f64::from(q[2])];
    // 1.5 px margin: rounding, and the reference row quirk moves points by < 1 row.
    let [u_lo, u_hi, v_lo, v_hi] = pixel_window(qd, k, radius_m, depth.width, depth.height, 1.5)?;
    // Keep a hair more than the radius: the caller's test is `sqrt(d2) < radius_m`.
    let r2 = radius_m * radius_m * (1.0 + 1e-9);
    // Prefilter on the f32 depth map (compact), a hair wider than the radius; the exact test
    // is in f64 on the back-projected point.
    let (z_lo, z_hi) = (
        (qd[2] - radius_m) as f32 - 1e-5,
        (qd[2] + radius_m) as f32 + 1e-5,
    );
    let mut best: Option<(usize, f64)> = None;
    for v in v_lo..=v_hi {
        let row = v * depth.width;
        let zs = &depth.depth_m[row + u_lo..=row + u_hi];
        for (offset, &z) in zs.iter().enumerate() {
            if !(z > z_lo && z < z_hi) {
                continue;
            }
            let i = row + u_lo + offset;
            let p = image[i];
            if p[2] == 0.0 {
                continue;
            }
            let d2 = sq_dist_f64(p, q);
            if d2 < r2 && best.is_none_or(|(_, b)| d2 < b) {
                best = Some((i, d2));
            }
        }
    }
    best
}

pub(crate) fn pairs_with_cloud(
    depth: &DepthMap,
    k: &Intrinsics,
    camera: &CameraCloud,
    config: &GtConfig,
) -> Result<PixelPointPairs> {
    let image = back_project_all(depth, k, config);
    let k_pts = REFINE_CANDIDATES.min(camera.points.len());
    let r3 = config.radius_3d_m;
    let r2_sq = config.radius_2d_px * config.radius_2d_px;
    let width = depth.width;
    // A mutual pair is (nearest pixel i of point j, j) where j is also i's nearest point, so
    // only the pixels that are some point's nearest need their own query. Pairs need
    // |p_i - q_j| < r3, so point j only needs its nearest pixel among those within r3.
    let mut found: Vec<(u32, u32)> = (0..camera.points.len())
        .into_par_iter()
        .with_min_len(128)
        .map(|j| -> Result<Option<(u32, u32)>> {
            let q = camera.points[j];
            let Some((i, d2)) = nearest_pixel_within(q, &image, depth, k, r3) else {
                return Ok(None);
            };
            if d2.sqrt() >= r3 {
                return Ok(None);
            }
            let p = image[i];
            let back = camera
                .tree
                .knn([p[0] as f32, p[1] as f32, p[2] as f32], k_pts)?;
            let mut j_back = (back[0].index, f64::INFINITY);
            for n in &back {
                let d = sq_dist_f64(p, camera.points[n.index as usize]);
                if d < j_back.1 || (d == j_back.1 && n.index < j_back.0) {
                    j_back = (n.index, d);
                }
            }
            if j_back.0 as usize != j {
                return Ok(None);
            }
            // numpy render: (fx x / z + cx).astype(int), truncation towards zero.
            let (x, y, z) = (f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
            let w = (k.fx * x / z + k.cx).trunc();
            let h = (k.fy * y / z + k.cy).trunc();
            let (u, v) = ((i % width) as f64, (i / width) as f64);
            let (dh, dw) = (v - h, u - w);
            Ok((dh * dh + dw * dw < r2_sq).then_some((i as u32, j as u32)))
        })
        .filter_map(|r| r.transpose())
        .collect::<Result<_>>()?;
    found.sort_unstable();
    Ok(PixelPointPairs {
        pixels_uv: found
            .iter()
            .map(|&(i, _)| [i % width as u32, i / width as u32])
            .collect(),
        point_indices: found.iter().map(|&(_, j)| j).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const W: usize = 64;
    const H: usize = 48;

    fn plane_depth(z_m: f32) -> DepthMap {
        DepthMap::from_metres(W, H, vec![z_m; W * H]).unwrap()
    }

    fn k() -> Intrinsics {
        Intrinsics::new(60.0, 60.0, 32.0, 24.0).unwrap()
    }

    /// Points on the plane z = 2 m exactly at the back-projections of the pixels (u, v) with
    /// u, v multiples of 4 (plus 0.25 px), expressed in a cloud frame shifted by `t`.
    fn plane_points(k: &Intrinsics, t: Vector3<f64>) -> (Vec<[f32; 3]>, Vec<[u32; 2]>) {
        let mut pts = Vec::new();
        let mut pixels = Vec::new();
        for v in (0..H).step_by(4) {
            for u in (0..W).step_by(4) {
                let pc = [
                    (u as f64 + 0.25 - k.cx) * 2.0 / k.fx,
                    (v as f64 + 0.25 - k.cy) * 2.0 / k.fy,
                    2.0,
                ];
                pts.push([
                    (pc[0] - t.x) as f32,
                    (pc[1] - t.y) as f32,
                    (pc[2] - t.z) as f32,
                ]);
                pixels.push([u as u32, v as u32]);
            }
        }
        (pts, pixels)
    }

    #[test]
    fn fronto_parallel_plane_pairs_each_point_with_its_pixel() {
        let k = k();
        let t = Vector3::new(0.1, -0.2, 0.5);
        // cloud_to_camera = translation by t: the cloud points are camera points minus t.
        let cloud_to_camera = Se3::new(nalgebra::Rotation3::identity(), t);
        let (pts, pixels) = plane_points(&k, t);
        let pairs = pixel_point_pairs(
            &plane_depth(2.0),
            &k,
            &pts,
            &cloud_to_camera,
            &GtConfig::default(),
        )
        .unwrap();
        // Every point is 0.25 px (8.3 mm) from the back-projection of its own pixel and farther
        // from every other pixel, so each point pairs with exactly that pixel.
        assert_eq!(pairs.len(), pts.len());
        let mut want: Vec<(u32, u32)> = pixels
            .iter()
            .enumerate()
            .map(|(j, &[u, v])| (v * W as u32 + u, j as u32))
            .collect();
        want.sort_unstable();
        let got: Vec<(u32, u32)> = pairs
            .flat_pixel_indices(W)
            .into_iter()
            .zip(pairs.point_indices.iter().copied())
            .collect();
        assert_eq!(got, want);
        assert_eq!(
            pairs.pixels_hw()[0],
            [pairs.pixels_uv[0][1], pairs.pixels_uv[0][0]]
        );
    }

    #[test]
    fn distance_limits_reject_far_points() {
        let k = k();
        let (pts, _) = plane_points(&k, Vector3::zeros());
        // Shifted 5 cm off the plane (beyond 3.75 cm): mutual neighbours but no pairs.
        let off = Se3::new(
            nalgebra::Rotation3::identity(),
            Vector3::new(0.0, 0.0, 0.05),
        );
        let pairs =
            pixel_point_pairs(&plane_depth(2.0), &k, &pts, &off, &GtConfig::default()).unwrap();
        assert!(pairs.is_empty());
        // 3 cm off: within 3.75 cm, and the projection moves < 8 px, so all pair up.
        let near = Se3::new(
            nalgebra::Rotation3::identity(),
            Vector3::new(0.0, 0.0, 0.03),
        );
        let pairs =
            pixel_point_pairs(&plane_depth(2.0), &k, &pts, &near, &GtConfig::default()).unwrap();
        assert_eq!(pairs.len(), pts.len());
        // Moving the plane away shrinks the projections towards the centre by 1.5 %, i.e. by
        // < 1 px per axis here: a 1.5 px radius keeps every pair, 0.5 px only the central ones.
        let radius = |r: f64| GtConfig {
            radius_2d_px: r,
            ..GtConfig::default()
        };
        let pairs = pixel_point_pairs(&plane_depth(2.0), &k, &pts, &near, &radius(1.5)).unwrap();
        assert_eq!(pairs.len(), pts.len());
        let pairs = pixel_point_pairs(&plane_depth(2.0), &k, &pts, &near, &radius(0.5)).unwrap();
        assert!(
            !pairs.is_empty() && pairs.len() < pts.len(),
            "{}",
            pairs.len()
        );
    }

    #[test]
    fn invalid_depth_gives_no_pairs() {
        let k = k();
        let (pts, _) = plane_points(&k, Vector3::zeros());
        let id = Se3::identity();
        // Beyond the 6 m limit: invalid.
        let pairs =
            pixel_point_pairs(&plane_depth(7.0), &k, &pts, &id, &GtConfig::default()).unwrap();
        assert!(pairs.is_empty());
        let pairs =
            pixel_point_pairs(&plane_depth(0.0), &k, &pts, &id, &GtConfig::default()).unwrap();
        assert!(pairs.is_empty());
        assert!(pixel_point_pairs(&plane_depth(2.0), &k, &[], &id, &GtConfig::default()).is_err());
    }

    #[test]
    fn true_division_rows_shift_points_down() {
        // With the reference's row quirk, pixel (u, v) back-projects at row v + u / width: a
        // point at the back-projection of (u, v + u / W) pairs with (u, v) under the quirk.
        let k = k();
        let mut pts = Vec::new();
        for v in (2..H - 2).step_by(6) {
            for u in (2..W - 2).step_by(6) {
                let row = v as f64 + u as f64 / W as f64;
                pts.push([
                    ((u as f64 - k.cx) * 2.0 / k.fx) as f32,
                    ((row - k.cy) * 2.0 / k.fy) as f32,
                    2.0,
                ]);
            }
        }
        let quirk = GtConfig {
            row_convention: RowConvention::ReferenceTrueDivision,
            ..GtConfig::default()
        };
        let id = Se3::identity();
        let pairs = pixel_point_pairs(&plane_depth(2.0), &k, &pts, &id, &quirk).unwrap();
        assert_eq!(pairs.len(), pts.len());
        for (&[u, v], &j) in pairs.pixels_uv.iter().zip(&pairs.point_indices) {
            let p = pts[j as usize];
            let col = (f64::from(p[0]) * k.fx / 2.0 + k.cx).round() as u32;
            assert_eq!(u, col);
            let row = f64::from(p[1]) * k.fy / 2.0 + k.cy - f64::from(u) / W as f64;
            assert_eq!(v, row.round() as u32);
        }
    }
}
