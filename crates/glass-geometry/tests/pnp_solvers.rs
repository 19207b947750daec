//! The PnP building blocks on exact data: Lambda Twist P3P and EPnP recover the pose to
//! rounding, and Levenberg-Marquardt lowers the reprojection error of a perturbed pose.

use glass_geometry::pnp::synthetic::{synthetic_correspondences, SyntheticSpec};
use glass_geometry::pnp::{epnp, lambda_twist, refine_pose_lm, LmOptions};
use glass_geometry::{Intrinsics, Pixel, Se3};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const K: Intrinsics = Intrinsics::KINECT_V1;

/// Noise-free, outlier-free correspondences of the default synthetic setup.
fn exact(count: usize, seed: u64) -> (Vec<[f64; 3]>, Vec<Pixel>, Se3) {
    let spec = SyntheticSpec {
        count,
        outlier_ratio: 0.0,
        noise_px: 0.0,
        ..SyntheticSpec::default()
    };
    let s = synthetic_correspondences(&spec, seed);
    (s.points_cloud, s.pixels, s.cloud_to_camera)
}

/// Largest entry of |T_a - T_b| (4x4): an exactness measure that, unlike the arccos angle,
/// resolves rounding-level differences.
fn max_abs_diff(a: &Se3, b: &Se3) -> f64 {
    (a.matrix() - b.matrix()).abs().max()
}

fn bearing(p: &Pixel) -> [f64; 3] {
    let b = Vector3::new((p.u - K.cx) / K.fx, (p.v - K.cy) / K.fy, 1.0).normalize();
    [b.x, b.y, b.z]
}

#[test]
fn lambda_twist_is_exact_on_noise_free_triples() {
    let mut worst: f64 = 0.0;
    for seed in 0..500 {
        let (points, pixels, truth) = exact(3, seed);
        let bearings = [
            bearing(&pixels[0]),
            bearing(&pixels[1]),
            bearing(&pixels[2]),
        ];
        let solutions = lambda_twist(&bearings, &[points[0], points[1], points[2]]);
        assert!(!solutions.is_empty() && solutions.len() <= 4, "seed {seed}");
        // Every root reprojects the three points exactly and keeps them in front.
        for pose in solutions.as_slice() {
            for (p, px) in points.iter().zip(&pixels) {
                let q = K.project(pose.apply(*p), 0.0).expect("in front");
                assert!((q.u - px.u).hypot(q.v - px.v) < 1e-6, "seed {seed}");
            }
        }
        let best = solutions
            .as_slice()
            .iter()
            .min_by(|a, b| max_abs_diff(a, &truth).total_cmp(&max_abs_diff(b, &truth)))
            .unwrap();
        worst = worst.max(max_abs_diff(best, &truth));
    }
    assert!(worst < 1e-8, "worst |T - T_true| entry {worst}");
}

#[test]
fn lambda_twist_rejects_collinear_points() {
    let points = [[0.0, 0.0, 2.0], [0.1, 0.0, 2.0], [0.2, 0.0, 2.0]];
    let bearings = points.map(|p| {
        let v = Vector3::from(p).normalize();
        [v.x, v.y, v.z]
    });
    assert!(lambda_twist(&bearings, &points).is_empty());
    let same = [[0.0, 0.0, 2.0]; 3];
    assert!(lambda_twist(&bearings, &same).is_empty());
}

#[test]
fn epnp_is_exact_on_noise_free_data() {
    for (count, seed) in [(6, 1), (10, 2), (50, 3), (500, 4), (2000, 5)] {
        let (points, pixels, truth) = exact(count, seed);
        let pose = epnp(&points, &pixels, &K).expect("EPnP solves non-planar data");
        let diff = max_abs_diff(&pose, &truth);
        assert!(diff < 1e-8, "n = {count}: |T - T_true| = {diff}");
    }
    // f32 input works too (to f32 rounding).
    let (points, pixels, truth) = exact(200, 9);
    let points32: Vec<[f32; 3]> = points
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    let pose = epnp(&points32, &pixels, &K).unwrap();
    assert!(pose.rotation_error_deg(&truth) < 1e-3);
}

#[test]
fn epnp_declines_planar_and_tiny_inputs() {
    let (points, pixels, _) = exact(3, 1);
    assert!(epnp(&points, &pixels, &K).is_none());
    let planar: Vec<[f64; 3]> = (0..20)
        .map(|i| [(i % 5) as f64 * 0.1, (i / 5) as f64 * 0.1, 2.0])
        .collect();
    let pixels: Vec<Pixel> = planar.iter().map(|p| K.project(*p, 0.0).unwrap()).collect();
    assert!(epnp(&planar, &pixels, &K).is_none());
}

#[test]
fn lm_reduces_reprojection_error() {
    let spec = SyntheticSpec {
        count: 300,
        outlier_ratio: 0.0,
        noise_px: 1.0,
        ..SyntheticSpec::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for seed in 0..10 {
        let s = synthetic_correspondences(&spec, seed);
        let kick = Se3::from_axis_angle(
            Vector3::new(
                rng.random_range(-0.03..0.03),
                rng.random_range(-0.03..0.03),
                rng.random_range(-0.03..0.03),
            ),
            Vector3::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
            ),
        );
        let start = kick * s.cloud_to_camera;
        let out = refine_pose_lm(
            &s.points_cloud,
            &s.pixels,
            &K,
            &start,
            &LmOptions::default(),
        );
        assert!(
            out.initial_rms_px > 5.0,
            "the kick is visible: {}",
            out.initial_rms_px
        );
        assert!(out.final_rms_px < out.initial_rms_px);
        // Converged to the noise floor: 1 px noise per axis = sqrt(2) px RMS, minus 6 dof.
        assert!(out.final_rms_px < 1.6, "seed {seed}: {}", out.final_rms_px);
        let truth_rms = refine_pose_lm(
            &s.points_cloud,
            &s.pixels,
            &K,
            &s.cloud_to_camera,
            &LmOptions {
                max_iterations: 0,
                ..LmOptions::default()
            },
        )
        .initial_rms_px;
        assert!(
            out.final_rms_px <= truth_rms + 1e-9,
            "least squares beats the truth"
        );
        assert!(out.cloud_to_camera.rotation_error_deg(&s.cloud_to_camera) < 0.1);
        assert!(out.cloud_to_camera.translation_error_m(&s.cloud_to_camera) < 0.005);
    }
}

#[test]
fn lm_keeps_an_optimal_pose() {
    let (points, pixels, truth) = exact(100, 3);
    let out = refine_pose_lm(&points, &pixels, &K, &truth, &LmOptions::default());
    assert!(out.final_rms_px <= out.initial_rms_px);
    assert!(max_abs_diff(&out.cloud_to_camera, &truth) < 1e-9);
}
