//! The OpenCV-compatible mode against `cv2.solvePnPRansac(..., SOLVEPNP_P3P)`, the paper's
//! call, on the committed fixture of scripts/fixtures/make_opencv_pnp_fixture.py.

use std::path::{Path, PathBuf};

use glass_geometry::pnp::{solve_pnp_ransac, PnpRansacOptions};
use glass_geometry::{Intrinsics, Pixel, Se3};
use nalgebra::Matrix4;

struct Case {
    points: Vec<[f64; 3]>,
    pixels: Vec<Pixel>,
    truth: Se3,
    cv2: Se3,
    cv2_inliers: Vec<usize>,
    intrinsics: Intrinsics,
}

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/opencv_pnp")
}

fn matrix(value: &serde_json::Value) -> Se3 {
    let rows: Vec<Vec<f64>> = serde_json::from_value(value.clone()).expect("4x4 matrix");
    let flat: Vec<f64> = rows.into_iter().flatten().collect();
    Se3::from_matrix_orthonormalised(&Matrix4::from_row_slice(&flat)).expect("rigid")
}

fn load(name: &str) -> Case {
    let dir = fixture_dir();
    let points = glass_testkit::read_npy::<f64>(dir.join(format!("{name}_points.npy")));
    let pixels = glass_testkit::read_npy::<f64>(dir.join(format!("{name}_pixels.npy")));
    assert_eq!(points.shape()[1], 3);
    assert_eq!(pixels.shape()[1], 2);
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(format!("{name}.json"))).expect("fixture json"),
    )
    .expect("valid json");
    assert_eq!(meta["cv2"]["ok"], true);
    let k = &meta["intrinsics"];
    let f = |key: &str| k[key].as_f64().expect("number");
    Case {
        points: points
            .rows()
            .into_iter()
            .map(|r| [r[0], r[1], r[2]])
            .collect(),
        pixels: pixels
            .rows()
            .into_iter()
            .map(|r| Pixel { u: r[0], v: r[1] })
            .collect(),
        truth: matrix(&meta["cloud_to_camera_true"]),
        cv2: matrix(&meta["cv2"]["cloud_to_camera"]),
        cv2_inliers: serde_json::from_value(meta["cv2"]["inliers"].clone()).expect("indices"),
        intrinsics: Intrinsics::new(f("fx"), f("fy"), f("cx"), f("cy")).unwrap(),
    }
}

/// Our OpenCV mode lands on cv2's pose (within 0.1 deg / 5 mm) for several seeds (the two use
/// different random streams, so only the statistics of the result can agree), with nearly the
/// same consensus set.
fn check(name: &str) {
    let case = load(name);
    for seed in 0..5 {
        let options = PnpRansacOptions::opencv_compatible().with_seed(seed);
        let out = solve_pnp_ransac(&case.points, &case.pixels, &case.intrinsics, &options).unwrap();
        let rot = out.cloud_to_camera.rotation_error_deg(&case.cv2);
        let trans = out.cloud_to_camera.translation_error_m(&case.cv2);
        assert!(rot < 0.1, "{name} seed {seed}: {rot} deg from cv2");
        assert!(trans < 0.005, "{name} seed {seed}: {trans} m from cv2");
        let shared = case
            .cv2_inliers
            .iter()
            .filter(|&&i| out.inlier_mask[i])
            .count();
        let n_cv = case.cv2_inliers.len();
        assert!(
            shared as f64 >= 0.97 * n_cv as f64 && out.inlier_count <= n_cv + n_cv / 20 + 3,
            "{name} seed {seed}: ours {} inliers, cv2 {n_cv}, shared {shared}",
            out.inlier_count
        );
        // Both are at the noise floor of the truth.
        assert!(out.cloud_to_camera.rotation_error_deg(&case.truth) < 0.2);
    }
    // The fast mode agrees too.
    let fast = solve_pnp_ransac(
        &case.points,
        &case.pixels,
        &case.intrinsics,
        &PnpRansacOptions::default(),
    )
    .unwrap();
    assert!(fast.cloud_to_camera.rotation_error_deg(&case.cv2) < 0.1);
    assert!(fast.cloud_to_camera.translation_error_m(&case.cv2) < 0.005);
}

#[test]
fn agrees_with_cv2_at_50_percent_outliers() {
    check("p50");
}

#[test]
fn agrees_with_cv2_at_80_percent_outliers() {
    check("p80");
}
