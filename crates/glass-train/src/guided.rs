//! Pose-guided re-matching (`matching.guided`, not in 2D3D-MATR or GLASS): with a first
//! `cloud_to_camera`, every fragment point is paired with the most similar pixel near its
//! projection, across the patch borders that fine matching cannot cross; PnP-RANSAC then runs
//! on those pairs. See [`glass_model::config::GuidedMatchingConfig`] for why.

use std::collections::HashMap;

use glass_geometry::{Intrinsics, Pixel, Se3};
use glass_model::config::GuidedMatchingConfig;
use glass_model::matching::PixelRows;
use tch::{Kind, Tensor};

use crate::pipeline::{to_cpu_vec, Correspondences};
use crate::Result;

/// Fragment points nearer the camera than this (m) are not projected.
const MIN_DEPTH_M: f64 = 1e-3;

/// The candidate pixels of every point that projects into the image: `(points, flat pixel
/// indices (P * K), valid (P * K))`, `K = (2 r + 1)^2` pixels of the window around the
/// rounded projection in row-major order; pixels outside the image are index 0, not valid.
fn candidate_windows(
    points_m: &[[f32; 3]],
    (height, width): (i64, i64),
    k: &Intrinsics,
    cloud_to_camera: &Se3,
    radius_px: i64,
) -> (Vec<usize>, Vec<i64>, Vec<bool>) {
    let (mut kept, mut pixels, mut valid) = (Vec::new(), Vec::new(), Vec::new());
    for (j, p) in points_m.iter().enumerate() {
        let [x, y, z] = cloud_to_camera.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
        if z <= MIN_DEPTH_M {
            continue;
        }
        let u = (k.fx * x / z + k.cx).round();
        let v = (k.fy * y / z + k.cy).round();
        if !(u >= 0.0 && v >= 0.0 && u < width as f64 && v < height as f64) {
            continue;
        }
        let (u, v) = (u as i64, v as i64);
        kept.push(j);
        for dv in -radius_px..=radius_px {
            for du in -radius_px..=radius_px {
                let (r, c) = (v + dv, u + du);
                let inside = (0..height).contains(&r) && (0..width).contains(&c);
                pixels.push(if inside { r * width + c } else { 0 });
                valid.push(inside);
            }
        }
    }
    (kept, pixels, valid)
}

/// The guided pairs under `cloud_to_camera`: each projected point with its most similar
/// window pixel; a pixel chosen by several points keeps the most similar one; scores
/// `(1 + cos) / 2` above `config.score_threshold`. Ordered by pixel index.
///
/// `points_m (N0, 3)` fragment frame, `pcd_feats (N0, C)` and `img_feats` rows `(H*W, C)`
/// L2-normalised; `intrinsics` of the `height x width` network image.
pub fn guided_correspondences(
    points_m: &[[f32; 3]],
    pcd_feats: &Tensor,
    img_feats: &dyn PixelRows,
    (height, width): (i64, i64),
    intrinsics: &Intrinsics,
    cloud_to_camera: &Se3,
    config: &GuidedMatchingConfig,
) -> Result<Correspondences> {
    let (kept, pixels, valid) = candidate_windows(
        points_m,
        (height, width),
        intrinsics,
        cloud_to_camera,
        config.radius_px,
    );
    let mut out = Correspondences::default();
    if kept.is_empty() {
        return Ok(out);
    }
    let device = pcd_feats.device();
    let window = (2 * config.radius_px + 1) * (2 * config.radius_px + 1);
    let rows = kept.len() as i64;
    let kept_t =
        Tensor::from_slice(&kept.iter().map(|&j| j as i64).collect::<Vec<_>>()).to_device(device);
    let cand = Tensor::from_slice(&pixels)
        .view([rows, window])
        .to_device(device);
    let valid_t = Tensor::from_slice(&valid)
        .view([rows, window])
        .to_device(device);
    let point_f = pcd_feats.index_select(0, &kept_t).unsqueeze(1); // (P, 1, C)
    let cosine = (img_feats.rows(&cand) * point_f).sum_dim_intlist(-1, false, None); // (P, K)
    let score = ((cosine + 1.0) * 0.5).masked_fill(&valid_t.logical_not(), -1.0);
    let (best, arg) = score.max_dim(1, false);
    let best: Vec<f32> = to_cpu_vec(&best, Kind::Float)?;
    let arg: Vec<i64> = to_cpu_vec(&arg, Kind::Int64)?;
    // pixel -> (score, point)
    let mut holder: HashMap<i64, (f32, usize)> = HashMap::new();
    for (i, (&s, &a)) in best.iter().zip(&arg).enumerate() {
        if f64::from(s) <= config.score_threshold {
            continue;
        }
        let pixel = pixels[i * window as usize + a as usize];
        let entry = holder.entry(pixel).or_insert((s, kept[i]));
        if s > entry.0 {
            *entry = (s, kept[i]);
        }
    }
    let mut pairs: Vec<(i64, f32, usize)> =
        holder.into_iter().map(|(p, (s, j))| (p, s, j)).collect();
    pairs.sort_unstable_by_key(|&(p, _, _)| p);
    for (p, s, j) in pairs {
        out.pixels.push(Pixel {
            u: (p % width) as f64,
            v: (p / width) as f64,
        });
        out.points_m.push(points_m[j]);
        out.scores.push(s);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// A 6x8 image whose pixel features are one-hot by pixel index (mod C) and points whose
    /// features equal one pixel's: each point finds that pixel when it is in its window.
    #[test]
    fn each_point_takes_its_most_similar_window_pixel() {
        let (h, w) = (6i64, 8i64);
        let c = h * w;
        let img = Tensor::eye(c, (Kind::Float, Device::Cpu)); // (H*W, C): pixel i = e_i
        let k = Intrinsics {
            fx: 4.0,
            fy: 4.0,
            cx: 3.5,
            cy: 2.5,
        };
        // Points at depth 1 projecting to (u, v) = (fx x + cx, fy y + cy).
        let at = |u: f64, v: f64| [((u - 3.5) / 4.0) as f32, ((v - 2.5) / 4.0) as f32, 1.0f32];
        let points = vec![
            at(2.0, 2.0),  // its feature: pixel (row 2, col 3), inside the radius-1 window
            at(5.0, 1.0),  // its feature: pixel (row 4, col 7), outside its window: dropped
            at(2.0, 3.0),  // also prefers pixel (2, 3), less similar: the pixel keeps point 0
            at(-3.0, 1.0), // projects outside the image
        ];
        let target = |r: i64, col: i64| img.get(r * w + col);
        let pcd = Tensor::stack(
            &[
                target(2, 3),
                target(4, 7),
                target(2, 3) * 0.9 + target(3, 2) * 0.1,
                target(0, 0),
            ],
            0,
        );
        let pcd = &pcd / pcd.norm_scalaropt_dim(2, [1], true);
        let config = GuidedMatchingConfig {
            rounds: 1,
            radius_px: 1,
            score_threshold: 0.6,
        };
        let got =
            guided_correspondences(&points, &pcd, &img, (h, w), &k, &Se3::identity(), &config)
                .unwrap();
        assert_eq!(got.pixels.len(), 1, "{got:?}");
        assert_eq!((got.pixels[0].u, got.pixels[0].v), (3.0, 2.0));
        assert_eq!(got.points_m[0], points[0]);
        assert!((got.scores[0] - 1.0).abs() < 1e-6);

        // A lower threshold keeps point 1's best window pixel (cosine 0: score 0.5) too.
        let loose = GuidedMatchingConfig {
            score_threshold: 0.4,
            ..config
        };
        let got = guided_correspondences(&points, &pcd, &img, (h, w), &k, &Se3::identity(), &loose)
            .unwrap();
        assert_eq!(got.pixels.len(), 2, "{got:?}");
    }
}
