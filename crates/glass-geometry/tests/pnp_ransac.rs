//! PnP-RANSAC on synthetic correspondences with a known pose (geometry-anchors.md §3 setup:
//! K = 585/585/320/240, 640 x 480, depth 0.8-4 m, 2000 correspondences, 1 px noise), the
//! typed failures, and determinism.

use glass_geometry::pnp::synthetic::{synthetic_correspondences, SyntheticSpec};
use glass_geometry::pnp::{solve_pnp_ransac, PnpFailure, PnpMode, PnpRansacOptions};
use glass_geometry::{GeometryError, Intrinsics, Pixel, Se3};

const K: Intrinsics = Intrinsics::KINECT_V1;

fn spec(outlier_ratio: f64) -> SyntheticSpec {
    SyntheticSpec {
        outlier_ratio,
        ..SyntheticSpec::default()
    }
}

/// Solves `seeds` scenes at `outlier_ratio` and checks accuracy and the inlier set.
fn check_accuracy(outlier_ratio: f64, seeds: std::ops::Range<u64>, options: PnpRansacOptions) {
    for seed in seeds {
        let s = synthetic_correspondences(&spec(outlier_ratio), seed);
        let out = solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &options.with_seed(seed))
            .unwrap_or_else(|e| panic!("{outlier_ratio} outliers, seed {seed}: {e}"));
        let rot = out.cloud_to_camera.rotation_error_deg(&s.cloud_to_camera);
        let trans = out.cloud_to_camera.translation_error_m(&s.cloud_to_camera);
        assert!(
            rot < 0.1,
            "{outlier_ratio}, seed {seed}: rotation error {rot} deg"
        );
        assert!(
            trans < 0.005,
            "{outlier_ratio}, seed {seed}: translation error {trans} m"
        );
        let true_inliers = s.is_inlier.iter().filter(|&&x| x).count();
        let found_true = out
            .inlier_mask
            .iter()
            .zip(&s.is_inlier)
            .filter(|(m, t)| **m && **t)
            .count();
        // 1 px noise against 8 px: every true inlier is found; a few outliers fall inside.
        assert!(
            found_true as f64 >= 0.99 * true_inliers as f64,
            "seed {seed}"
        );
        assert!(out.inlier_count >= found_true && out.inlier_count <= true_inliers + 40);
        assert_eq!(
            out.inlier_count,
            out.inlier_mask.iter().filter(|&&m| m).count()
        );
        assert!((out.inlier_ratio - out.inlier_count as f64 / 2000.0).abs() < 1e-12);
        // Reported with the final inlier ratio, which may differ by a few points from the one
        // the loop stopped on (and OpenCV rounds its iteration count to nearest).
        assert!(
            out.confidence >= options.confidence - 0.002,
            "seed {seed}: {}",
            out.confidence
        );
        assert!(out.rms_reprojection_error_px < 2.0);
    }
}

#[test]
fn no_outliers() {
    check_accuracy(0.0, 0..3, PnpRansacOptions::default());
}

#[test]
fn half_outliers() {
    check_accuracy(0.5, 0..5, PnpRansacOptions::default());
}

#[test]
fn eighty_percent_outliers() {
    check_accuracy(0.8, 0..5, PnpRansacOptions::default());
}

#[test]
fn ninety_percent_outliers() {
    check_accuracy(0.9, 0..3, PnpRansacOptions::default());
}

#[test]
fn without_sprt_and_lo_still_accurate() {
    let options = PnpRansacOptions {
        sprt: false,
        local_optimisation: false,
        ..PnpRansacOptions::default()
    };
    // Without LO/LM the pose is a minimal-sample pose: accuracy is looser, check coarsely.
    for seed in 0..3 {
        let s = synthetic_correspondences(&spec(0.5), seed);
        let out =
            solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &options.with_seed(seed)).unwrap();
        assert!(out.cloud_to_camera.rotation_error_deg(&s.cloud_to_camera) < 2.0);
        assert!(out.inlier_count >= 900);
    }
}

#[test]
fn opencv_mode_is_accurate() {
    let options = PnpRansacOptions::opencv_compatible();
    assert_eq!(options.mode, PnpMode::OpenCvP3p);
    check_accuracy(0.5, 0..3, options);
    check_accuracy(0.8, 0..2, options);
}

#[test]
fn same_seed_gives_bit_identical_pose() {
    let s = synthetic_correspondences(&spec(0.8), 11);
    for options in [
        PnpRansacOptions::default(),
        PnpRansacOptions::opencv_compatible(),
    ] {
        let options = options.with_seed(1234);
        let a = solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &options).unwrap();
        let b = solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &options).unwrap();
        let bits = |p: &Se3| -> Vec<u64> { p.matrix().iter().map(|x| x.to_bits()).collect() };
        assert_eq!(bits(&a.cloud_to_camera), bits(&b.cloud_to_camera));
        assert_eq!(a.inlier_mask, b.inlier_mask);
        assert_eq!(a.iterations, b.iterations);
        // Another seed takes another path (different sample count) yet lands on the same pose.
        let c = solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &options.with_seed(99)).unwrap();
        assert!(c.cloud_to_camera.rotation_error_deg(&a.cloud_to_camera) < 0.1);
    }
}

#[test]
fn f32_points_are_accepted() {
    let s = synthetic_correspondences(&spec(0.5), 3);
    let points32: Vec<[f32; 3]> = s
        .points_cloud
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    let out = solve_pnp_ransac(&points32, &s.pixels, &K, &PnpRansacOptions::default()).unwrap();
    assert!(out.cloud_to_camera.rotation_error_deg(&s.cloud_to_camera) < 0.1);
}

fn failure(points: &[[f64; 3]], pixels: &[Pixel]) -> PnpFailure {
    match solve_pnp_ransac(points, pixels, &K, &PnpRansacOptions::default()) {
        Err(GeometryError::PnpFailed(f)) => f,
        other => panic!("expected a PnP failure, got {other:?}"),
    }
}

#[test]
fn typed_failures() {
    let s = synthetic_correspondences(&spec(0.0), 5);
    let (pts, px) = (&s.points_cloud, &s.pixels);
    assert_eq!(
        failure(&pts[..3], &px[..3]),
        PnpFailure::TooFewCorrespondences {
            count: 3,
            required: 4
        }
    );
    assert_eq!(
        failure(&[], &[]),
        PnpFailure::TooFewCorrespondences {
            count: 0,
            required: 4
        }
    );
    assert_eq!(
        failure(&pts[..10], &px[..9]),
        PnpFailure::LengthMismatch {
            points: 10,
            pixels: 9
        }
    );
    let mut bad = pts[..10].to_vec();
    bad[4][1] = f64::NAN;
    assert_eq!(
        failure(&bad, &px[..10]),
        PnpFailure::NonFinite {
            what: "point".into(),
            index: 4
        }
    );
    let mut bad_px = px[..10].to_vec();
    bad_px[7].u = f64::INFINITY;
    assert_eq!(
        failure(&pts[..10], &bad_px),
        PnpFailure::NonFinite {
            what: "pixel".into(),
            index: 7
        }
    );
    let identical = vec![[0.3, -0.2, 2.0]; 10];
    assert!(
        matches!(failure(&identical, &px[..10]), PnpFailure::Degenerate { reason } if reason.contains("identical"))
    );
    let collinear: Vec<[f64; 3]> = (0..10)
        .map(|i| [0.1 * i as f64, 0.05 * i as f64, 2.0 + 0.2 * i as f64])
        .collect();
    assert!(
        matches!(failure(&collinear, &px[..10]), PnpFailure::Degenerate { reason } if reason.contains("line"))
    );
    let same_pixel = vec![Pixel { u: 100.0, v: 50.0 }; 10];
    assert!(
        matches!(failure(&pts[..10], &same_pixel), PnpFailure::Degenerate { reason } if reason.contains("pixels"))
    );
}

#[test]
fn points_behind_the_camera_give_no_consensus() {
    // A tetrahedron (plus its centre) behind the camera, with the pixels its points project
    // to through the pinhole (the division by a negative depth flips them). P3P always finds
    // a proper pose that puts a sample triangle in front (the flipped triangle is congruent),
    // but that pose sends the remaining points elsewhere: no hypothesis has 4 inliers in
    // front of the camera.
    let (a, h) = (0.5, 0.5 / 2f64.sqrt());
    let points = [
        [a, 0.0, -2.0 - h],
        [-a, 0.0, -2.0 - h],
        [0.0, a, -2.0 + h],
        [0.0, -a, -2.0 + h],
        [0.05, 0.02, -2.0],
    ];
    let pixels: Vec<Pixel> = points
        .iter()
        .map(|q| Pixel {
            u: K.fx * q[0] / q[2] + K.cx,
            v: K.fy * q[1] / q[2] + K.cy,
        })
        .collect();
    let cases = [
        (4, PnpRansacOptions::default()),
        (5, PnpRansacOptions::default()),
        (5, PnpRansacOptions::opencv_compatible()),
    ];
    for (n, options) in cases {
        let options = PnpRansacOptions {
            max_iterations: 2000,
            ..options
        };
        match solve_pnp_ransac(&points[..n], &pixels[..n], &K, &options) {
            Err(GeometryError::PnpFailed(PnpFailure::NoConsensus {
                best_inliers,
                hypotheses,
            })) => {
                assert_eq!(
                    (best_inliers, hypotheses),
                    (0, 2000),
                    "{n} points {:?}",
                    options.mode
                )
            }
            other => panic!(
                "{n} points, {:?}: expected NoConsensus, got {other:?}",
                options.mode
            ),
        }
    }
}

#[test]
fn bad_options_are_rejected() {
    let s = synthetic_correspondences(&spec(0.0), 5);
    for options in [
        PnpRansacOptions {
            reproj_threshold_px: 0.0,
            ..PnpRansacOptions::default()
        },
        PnpRansacOptions {
            confidence: 1.0,
            ..PnpRansacOptions::default()
        },
        PnpRansacOptions {
            max_iterations: 0,
            ..PnpRansacOptions::default()
        },
    ] {
        let err = solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &options).unwrap_err();
        assert!(
            matches!(err, GeometryError::InvalidParameter { .. }),
            "{err}"
        );
    }
}

#[test]
fn four_correspondences_opencv_mode_returns_their_pose() {
    let spec = SyntheticSpec {
        count: 4,
        outlier_ratio: 0.0,
        noise_px: 0.0,
        ..SyntheticSpec::default()
    };
    let s = synthetic_correspondences(&spec, 8);
    let out = solve_pnp_ransac(
        &s.points_cloud,
        &s.pixels,
        &K,
        &PnpRansacOptions::opencv_compatible(),
    )
    .unwrap();
    // (arccos-based angles bottom out near 1e-5 deg; compare the matrices instead.)
    let close = |p: &Se3| (p.matrix() - s.cloud_to_camera.matrix()).abs().max() < 1e-9;
    assert!(close(&out.cloud_to_camera));
    assert_eq!(out.inlier_count, 4);
    let fast =
        solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &PnpRansacOptions::default()).unwrap();
    assert!(close(&fast.cloud_to_camera));
}

#[test]
fn outliers_in_one_block_do_not_bias_the_sprt() {
    // Inliers first, then all outliers (as in score-sorted matcher output): the number of
    // samples must stay near the shuffled case's, not blow up because the sequential test
    // keeps starting inside the outlier block.
    let s = synthetic_correspondences(&spec(0.7), 21);
    let (mut points, mut pixels) = (Vec::new(), Vec::new());
    for wanted in [true, false] {
        for i in (0..s.is_inlier.len()).filter(|&i| s.is_inlier[i] == wanted) {
            points.push(s.points_cloud[i]);
            pixels.push(s.pixels[i]);
        }
    }
    let options = PnpRansacOptions::default();
    let shuffled = solve_pnp_ransac(&s.points_cloud, &s.pixels, &K, &options).unwrap();
    let blocked = solve_pnp_ransac(&points, &pixels, &K, &options).unwrap();
    assert!(
        blocked
            .cloud_to_camera
            .rotation_error_deg(&s.cloud_to_camera)
            < 0.1
    );
    assert!(
        blocked.iterations < 2 * shuffled.iterations,
        "blocked {} vs shuffled {} samples",
        blocked.iterations,
        shuffled.iterations
    );
    // The mask refers to the caller's order.
    assert!(blocked.inlier_mask[..600].iter().filter(|&&m| m).count() >= 594);
}
