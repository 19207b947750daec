//! The evaluation metrics on hand-computed cases, and the per-scene / macro report.

use glass_geometry::metrics::{
    back_project_pixels, euler_xzy_extrinsic_deg, inlier_ratio, is_feature_match,
    patch_inlier_ratio_gt_membership, patch_inlier_ratio_min_overlap, registration_rmse_m,
    relative_rotation_error_deg, relative_rotation_error_euler_sum_deg,
    relative_translation_error_m, EvaluationReport, FixedPoseBaseline, PairMetrics,
    PatchInlierRatios, PatchPairOverlap, RegistrationErrors, INLIER_DISTANCE_M, PATCH_MIN_OVERLAP,
};
use glass_geometry::{DepthMap, Intrinsics, Pixel, Se3};
use nalgebra::{Rotation3, Vector3};

fn gt(
    image_patch: usize,
    cloud_patch: usize,
    image_overlap: f64,
    cloud_overlap: f64,
) -> PatchPairOverlap {
    PatchPairOverlap {
        image_patch,
        cloud_patch,
        image_overlap,
        cloud_overlap,
    }
}

#[test]
fn patch_inlier_ratio_both_definitions() {
    let ground_truth = [
        gt(0, 0, 0.5, 0.4),
        gt(1, 2, 0.2, 0.9),
        gt(3, 3, 0.0, 0.5),
        gt(4, 4, 0.8, 0.8),
    ];
    // (0,0) twice: in the list, min 0.4; (1,2): in the list, min 0.2; (3,3): an overlap is 0,
    // so not a ground-truth pair; (5,5): absent.
    let predicted = [(0, 0), (1, 2), (3, 3), (0, 0), (5, 5)];
    assert_eq!(
        patch_inlier_ratio_gt_membership(&predicted, &ground_truth),
        3.0 / 5.0
    );
    assert_eq!(
        patch_inlier_ratio_min_overlap(&predicted, &ground_truth, PATCH_MIN_OVERLAP),
        2.0 / 5.0
    );
    // The threshold is strict: min overlap exactly 0.4 is not > 0.4.
    assert_eq!(
        patch_inlier_ratio_min_overlap(&predicted, &ground_truth, 0.4),
        0.0
    );
    assert_eq!(patch_inlier_ratio_gt_membership(&[], &ground_truth), 0.0);
    let both = PatchInlierRatios::compute(&predicted, &ground_truth);
    assert_eq!((both.gt_membership, both.min_overlap_0p3), (0.6, 0.4));
}

#[test]
fn inlier_ratio_counts_within_five_centimetres() {
    let cloud_to_camera =
        Se3::from_axis_angle(Vector3::new(0.0, 0.3, 0.0), Vector3::new(0.1, 0.0, 2.0));
    let points_cloud = [
        [0.0, 0.0, 0.0],
        [0.5, 0.1, 0.2],
        [-0.3, 0.2, 0.4],
        [0.1, 0.1, 0.1],
    ];
    let offsets = [[0.0, 0.0, 0.0], [0.0, 0.049, 0.0], [0.051, 0.0, 0.0]];
    let mut points_camera: Vec<[f64; 3]> = points_cloud[..3]
        .iter()
        .zip(offsets)
        .map(|(p, d)| {
            let q = cloud_to_camera.apply(*p);
            [q[0] + d[0], q[1] + d[1], q[2] + d[2]]
        })
        .collect();
    points_camera.push([0.0, 0.0, 0.0]); // invalid depth: eval.py's q = 0
    let ir = inlier_ratio(
        &points_cloud,
        &points_camera,
        &cloud_to_camera,
        INLIER_DISTANCE_M,
    );
    assert_eq!(ir, 0.5);
    assert_eq!(
        inlier_ratio::<[f64; 3]>(&[], &[], &cloud_to_camera, 0.05),
        0.0
    );
    assert!(is_feature_match(0.1) && !is_feature_match(0.0999));
}

#[test]
fn back_projection_marks_invalid_depth_as_origin() {
    let k = Intrinsics::KINECT_V1;
    let depth = DepthMap::from_metres(3, 2, vec![1.0, 0.0, 2.0, 1.5, 1.5, 1.5]).unwrap();
    let pixels = [
        Pixel { u: 2.0, v: 0.0 },
        Pixel { u: 1.0, v: 0.0 },
        Pixel { u: 5.0, v: 1.0 },
        Pixel { u: -1.0, v: 0.0 },
    ];
    let q = back_project_pixels(&pixels, &depth, &k);
    assert_eq!(q[0], k.back_project(pixels[0], 2.0));
    assert_eq!(&q[1..], &[[0.0; 3]; 3]);
}

#[test]
fn rmse_is_the_true_root_mean_square() {
    let identity = Se3::identity();
    let shifted = Se3::new(Rotation3::identity(), Vector3::new(0.03, 0.04, 0.0));
    let points = [[0.0f32, 0.0, 0.0], [1.0, 2.0, 3.0], [-5.0, 0.5, 1.0]];
    assert!((registration_rmse_m(&points, &identity, &shifted) - 0.05).abs() < 1e-15);
    // A rotation by theta about z moves (1,0,0) by 2 sin(theta/2) and the origin not at all:
    // RMS = d / sqrt(2), not the mean of norms d / 2.
    let theta = 0.2f64;
    let rotated = Se3::from_axis_angle(Vector3::new(0.0, 0.0, theta), Vector3::zeros());
    let d = 2.0 * (theta / 2.0).sin();
    let rmse = registration_rmse_m(&[[1.0f64, 0.0, 0.0], [0.0, 0.0, 0.0]], &identity, &rotated);
    assert!((rmse - d / 2f64.sqrt()).abs() < 1e-14, "{rmse}");
    assert!(registration_rmse_m::<[f64; 3]>(&[], &identity, &rotated).is_nan());
}

#[test]
fn rotation_and_translation_errors() {
    let a = Se3::from_axis_angle(Vector3::new(0.1, 0.2, -0.3), Vector3::new(1.0, 2.0, 3.0));
    let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
    let b = Se3::from_axis_angle(axis * 10f64.to_radians(), Vector3::zeros()) * a;
    let b = Se3::new(b.rotation, a.translation + Vector3::new(0.0, 0.3, 0.4));
    assert!((relative_rotation_error_deg(&a, &b) - 10.0).abs() < 1e-9);
    assert!((relative_translation_error_m(&a, &b) - 0.5).abs() < 1e-12);
    // Single-axis differences: the Euler sum equals the angle.
    let about_x = Se3::new(
        a.rotation * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.1),
        a.translation,
    );
    assert!(
        (relative_rotation_error_euler_sum_deg(&a, &about_x) - 0.1f64.to_degrees()).abs() < 1e-9
    );
}

#[test]
fn euler_xzy_matches_scipy() {
    // scipy 1.17: Rotation.from_rotvec(v).as_euler('xzy', degrees=True)
    let cases = [
        (
            [0.2, -0.5, 0.3],
            [15.520700780292174, 13.46911414006356, -30.802201330568433],
        ),
        (
            [1.0, 2.0, -0.5],
            [46.80216240270767, 27.924039185436094, 112.8853962231566],
        ),
        ([0.0, std::f64::consts::FRAC_PI_2, 0.0], [0.0, 0.0, 90.0]),
        // Gimbal lock (scipy warns and sets the third angle to 0): [0, 90, 0].
        ([0.0, 0.0, std::f64::consts::FRAC_PI_2], [0.0, 90.0, 0.0]),
    ];
    for (rotvec, expected) in cases {
        let r = Rotation3::new(Vector3::from(rotvec));
        let got = euler_xzy_extrinsic_deg(r.matrix());
        for (g, e) in got.iter().zip(expected) {
            assert!((g - e).abs() < 1e-9, "{rotvec:?}: {got:?} vs {expected:?}");
        }
    }
    // The paper's RRE of R_gt^-1 R_est for R_est = R_gt * R(rotvec) is the sum of |angles|.
    let gt_pose = Se3::from_axis_angle(Vector3::new(0.4, 0.0, -1.0), Vector3::zeros());
    let est = Se3::new(
        gt_pose.rotation * Rotation3::new(Vector3::new(0.2, -0.5, 0.3)),
        Vector3::zeros(),
    );
    assert!(
        (relative_rotation_error_euler_sum_deg(&gt_pose, &est) - 59.79201625092416).abs() < 1e-9
    );
}

fn pair(scene: &str, ir: f64, errors: Option<(f64, f64, f64)>) -> PairMetrics {
    PairMetrics {
        scene: scene.into(),
        pir: Some(PatchInlierRatios {
            gt_membership: ir,
            min_overlap_0p3: ir / 2.0,
        }),
        inlier_ratio: ir,
        registration: errors.map(|(rmse_m, rre_deg, rte_m)| RegistrationErrors {
            rmse_m,
            rre_deg,
            rre_euler_sum_deg: 2.0 * rre_deg,
            rte_m,
        }),
    }
}

#[test]
fn report_aggregates_per_scene_then_over_scenes() {
    let pairs = vec![
        pair("scene_b", 0.5, Some((0.02, 3.0, 0.06))),
        pair("scene_a", 0.4, Some((0.05, 1.0, 0.02))),
        pair("scene_a", 0.05, None),                  // PnP failed
        pair("scene_a", 0.3, Some((0.5, 20.0, 0.9))), // estimated, not registered
    ];
    let report = EvaluationReport::from_pairs(&pairs);
    let names: Vec<&str> = report.scenes.iter().map(|s| s.scene.as_str()).collect();
    assert_eq!(names, ["scene_a", "scene_b"]);
    let a = &report.scenes[0];
    assert_eq!((a.pairs, a.registered_pairs), (3, 1));
    assert!((a.inlier_ratio - 0.25).abs() < 1e-15);
    assert!((a.feature_matching_recall - 2.0 / 3.0).abs() < 1e-15);
    assert!((a.registration_recall - 1.0 / 3.0).abs() < 1e-15);
    // RRE / RTE only over registered pairs.
    assert_eq!(
        (a.rre_mean_deg, a.rre_median_deg, a.rte_mean_m),
        (Some(1.0), Some(1.0), Some(0.02))
    );
    assert_eq!(a.rre_euler_sum_mean_deg, Some(2.0));
    let mean = &report.mean;
    assert_eq!(mean.scene, "Mean");
    assert_eq!((mean.pairs, mean.registered_pairs), (4, 2));
    // Macro average: (1/3 + 1) / 2, not the pooled 2/4.
    assert!((mean.registration_recall - 2.0 / 3.0).abs() < 1e-15);
    assert_eq!(mean.rre_mean_deg, Some(2.0));
    assert!((mean.pir_gt_membership.unwrap() - (0.25 + 0.5) / 2.0).abs() < 1e-15);

    let md = report.to_markdown();
    assert!(
        md.starts_with("| Metric | scene_a | scene_b | Mean |"),
        "{md}"
    );
    assert!(
        md.contains("| Registration Recall (%, RMSE < 0.1 m) | 33.3 | 100.0 | 66.7 |"),
        "{md}"
    );
    assert!(
        md.contains("| RRE mean (deg, geodesic) | 1.000 | 3.000 | 2.000 |"),
        "{md}"
    );
    let csv = report.to_csv();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 4);
    assert!(lines[0].starts_with("scene,registered_pairs,pairs,pir_gt_membership"));
    assert!(lines[3].starts_with("Mean,2,4,"));
    let back: EvaluationReport = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(back, report);
}

#[test]
fn report_without_registered_pairs_shows_dashes() {
    let report = EvaluationReport::from_pairs(&[pair("only", 0.01, None)]);
    assert_eq!(report.mean.rre_mean_deg, None);
    assert!(report.to_markdown().contains("| RTE mean (m) | - | - |"));
    assert!(report.to_csv().lines().nth(1).unwrap().ends_with(",,"));
    assert!(report.to_json().contains("\"rte_median_m\": null"));
}

#[test]
fn fixed_pose_baseline_takes_medians_over_every_pair() {
    // The identity scored on three pairs: one within the 0.1 m RMSE, two not.
    let e = |rmse_m, rre_deg, rte_m| RegistrationErrors {
        rmse_m,
        rre_deg,
        rre_euler_sum_deg: rre_deg,
        rte_m,
    };
    let b =
        FixedPoseBaseline::of(&[e(0.05, 2.0, 0.04), e(0.3, 10.0, 0.2), e(0.5, 30.0, 0.6)]).unwrap();
    assert_eq!(b.pairs, 3);
    assert!((b.registration_recall - 1.0 / 3.0).abs() < 1e-12);
    assert_eq!((b.rre_median_deg, b.rte_median_m), (10.0, 0.2));
    assert!(FixedPoseBaseline::of(&[]).is_none());
}
