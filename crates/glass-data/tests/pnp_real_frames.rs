//! PnP-RANSAC on real 7-Scenes Red Kitchen data (shared/data/real): ground-truth pixel-point
//! pairs between frame 50 and a fragment fused from frames 0-24, drowned in 70 % random
//! outliers, must register with RMSE < 0.1 m over the fragment and RRE < 1 deg.

use glass_data::frames::FrameFolder;
use glass_geometry::metrics::{
    back_project_pixels, inlier_ratio, registration_rmse_m, relative_rotation_error_deg,
    INLIER_DISTANCE_M,
};
use glass_geometry::pnp::{solve_pnp_ransac, PnpRansacOptions};
use glass_geometry::{DepthMap, Intrinsics, Pixel, Se3};

/// Pairs whose projected depth agrees with frame 50's depth within this are ground truth
/// (2D3D-MATR's 3.75 cm).
const DEPTH_AGREEMENT_M: f64 = 0.0375;
const TRUE_PAIRS: usize = 2000;
const OUTLIER_SHARE: f64 = 0.7;

/// SplitMix64: a tiny seeded generator (glass-data has no rand dependency).
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0; the modulo bias is negligible for n << 2^64).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Every fragment point that projects into frame 50 onto a pixel whose depth agrees with the
/// point's depth: (cloud point, its rounded pixel).
fn ground_truth_pairs(
    fragment_world: &[[f32; 3]],
    world_to_camera: &Se3,
    depth: &DepthMap,
    k: &Intrinsics,
) -> Vec<([f32; 3], Pixel)> {
    fragment_world
        .iter()
        .filter_map(|p| {
            let q = world_to_camera.apply([p[0] as f64, p[1] as f64, p[2] as f64]);
            let px = k.project(q, 0.1)?;
            let (u, v) = (px.u.round(), px.v.round());
            if u < 0.0 || v < 0.0 {
                return None;
            }
            let d = depth.get(u as usize, v as usize)? as f64;
            ((d - q[2]).abs() < DEPTH_AGREEMENT_M).then_some((*p, Pixel { u, v }))
        })
        .collect()
}

#[test]
fn registers_frame_50_against_fragment_0_24_with_70_percent_outliers() {
    let folder = FrameFolder::open(glass_testkit::real_redkitchen_dir(), None).unwrap();
    let fragment_frames: Vec<u32> = (0..25).collect();
    let fragment_world = folder.fuse_world(&fragment_frames, 8).unwrap();
    let depth = folder.read_depth(50).unwrap();
    let world_to_camera = folder.read_pose(50).unwrap().inverse();
    let k = folder.intrinsics;

    let candidates = ground_truth_pairs(&fragment_world, &world_to_camera, &depth, &k);
    assert!(
        candidates.len() > 3 * TRUE_PAIRS,
        "{} candidates",
        candidates.len()
    );
    let mut rng = SplitMix64(50);
    let mut points = Vec::new();
    let mut pixels = Vec::new();
    for _ in 0..TRUE_PAIRS {
        let (p, px) = candidates[rng.below(candidates.len())];
        points.push(p);
        pixels.push(px);
    }
    let outliers = (TRUE_PAIRS as f64 * OUTLIER_SHARE / (1.0 - OUTLIER_SHARE)).round() as usize;
    for _ in 0..outliers {
        points.push(fragment_world[rng.below(fragment_world.len())]);
        pixels.push(Pixel {
            u: rng.below(depth.width) as f64,
            v: rng.below(depth.height) as f64,
        });
    }

    // The metrics see the planted inlier ratio (the true pairs agree in depth within 3.75 cm,
    // so they are within 5 cm; a few random pairs land close by chance).
    let points_camera = back_project_pixels(&pixels, &depth, &k);
    let ir = inlier_ratio(&points, &points_camera, &world_to_camera, INLIER_DISTANCE_M);
    assert!((0.29..0.32).contains(&ir), "IR {ir}");

    for options in [
        PnpRansacOptions::default(),
        PnpRansacOptions::opencv_compatible(),
    ] {
        let out = solve_pnp_ransac(&points, &pixels, &k, &options).unwrap();
        let rmse = registration_rmse_m(&fragment_world, &world_to_camera, &out.cloud_to_camera);
        let rre = relative_rotation_error_deg(&world_to_camera, &out.cloud_to_camera);
        assert!(rmse < 0.1, "{:?}: RMSE {rmse} m", options.mode);
        assert!(rre < 1.0, "{:?}: RRE {rre} deg", options.mode);
        assert!(
            out.inlier_count >= TRUE_PAIRS * 9 / 10,
            "{:?}: {} inliers",
            options.mode,
            out.inlier_count
        );
        eprintln!(
            "{:?}: RMSE {:.4} m, RRE {:.4} deg, {} inliers, {} iterations",
            options.mode, rmse, rre, out.inlier_count, out.iterations
        );
    }
}
