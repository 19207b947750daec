//! Image normals from depth: the paper's finite-difference formula against the exact
//! back-projected normals, on analytically rendered surfaces.

use glass_geometry::image_normals::{
    exact_normals, paper_normals, DepthGradient, ImageNormals, NormalOrientation,
};
use glass_geometry::{DepthMap, Intrinsics, Pixel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const K: Intrinsics = Intrinsics::KINECT_V1;

fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
    let a = [a[0] as f64, a[1] as f64, a[2] as f64];
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    (dot / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

fn unit(n: [f64; 3]) -> [f64; 3] {
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    [n[0] / l, n[1] / l, n[2] / l]
}

/// Renders the plane `normal . X = offset_m` (camera frame) with intrinsics `k`: depth along the
/// optical axis of the ray through each pixel, 0 where the ray misses or is outside (0.1, 20) m.
fn render_plane(
    k: &Intrinsics,
    width: usize,
    height: usize,
    normal: [f64; 3],
    offset_m: f64,
) -> DepthMap {
    let mut depth = vec![0.0f32; width * height];
    for v in 0..height {
        for u in 0..width {
            let ray = [(u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0];
            let denom = normal[0] * ray[0] + normal[1] * ray[1] + normal[2] * ray[2];
            let z = offset_m / denom;
            if z.is_finite() && z > 0.1 && z < 20.0 {
                depth[v * width + u] = z as f32;
            }
        }
    }
    DepthMap::from_metres(width, height, depth).unwrap()
}

/// A plane through (0, 0, `depth_m`) whose normal is +z rotated by `tilt_y_deg` about y and then
/// `tilt_x_deg` about x. The normal points away from the camera (`n . P > 0`).
fn slanted_plane_normal(tilt_y_deg: f64, tilt_x_deg: f64) -> [f64; 3] {
    let (sy, cy) = tilt_y_deg.to_radians().sin_cos();
    let (sx, cx) = tilt_x_deg.to_radians().sin_cos();
    // R_x * R_y * e_z
    let n = [sy, 0.0, cy];
    [n[0], cx * n[1] - sx * n[2], sx * n[1] + cx * n[2]]
}

fn check_invalid_are_zero(normals: &ImageNormals) {
    for (n, &ok) in normals.normals.iter().zip(&normals.valid) {
        assert!(n.iter().all(|c| c.is_finite()), "NaN/inf normal {n:?}");
        if ok {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!((len - 1.0).abs() < 1e-5, "not unit: {n:?}");
        } else {
            assert_eq!(*n, [0.0; 3]);
        }
    }
}

#[test]
fn fronto_parallel_plane_gives_plus_z_for_both_variants() {
    let depth = DepthMap::from_metres(64, 48, vec![2.0; 64 * 48]).unwrap();
    let k = Intrinsics::new(58.5, 58.5, 32.0, 24.0).unwrap();
    for gradient in [DepthGradient::PaperSpan, DepthGradient::PerPixel] {
        let paper = paper_normals(&depth, gradient).unwrap();
        assert_eq!(
            paper.valid_count(),
            64 * 48,
            "borders use one-sided differences"
        );
        assert!(paper.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]));
    }
    let exact = exact_normals(&depth, &k, NormalOrientation::AwayFromCamera).unwrap();
    assert_eq!(exact.valid_count(), 64 * 48);
    for n in &exact.normals {
        assert!(angle_deg(*n, [0.0, 0.0, 1.0]) < 1e-4, "{n:?}");
    }
    let towards = exact_normals(&depth, &k, NormalOrientation::TowardsCamera).unwrap();
    for n in &towards.normals {
        assert!(angle_deg(*n, [0.0, 0.0, -1.0]) < 1e-4, "{n:?}");
    }
}

#[test]
fn slanted_plane_exact_variant_within_a_tenth_of_a_degree() {
    let truth = slanted_plane_normal(40.0, -25.0);
    let offset = truth[2] * 2.5; // through (0, 0, 2.5)
    let depth = render_plane(&K, 640, 480, truth, offset);
    assert!(depth.valid_count() > 200_000);
    let exact = exact_normals(&depth, &K, NormalOrientation::AwayFromCamera).unwrap();
    check_invalid_are_zero(&exact);
    assert_eq!(exact.valid_count(), depth.valid_count());
    let mut worst = 0.0f64;
    for (n, &ok) in exact.normals.iter().zip(&exact.valid) {
        if ok {
            worst = worst.max(angle_deg(*n, truth));
        }
    }
    assert!(worst < 0.1, "worst exact-normal error {worst} deg");

    let towards = exact_normals(&depth, &K, NormalOrientation::TowardsCamera).unwrap();
    let flipped = [-truth[0], -truth[1], -truth[2]];
    let i = 240 * 640 + 320;
    assert!(angle_deg(towards.normals[i], flipped) < 0.1);

    // The paper's formula on the same metric depth stays near +z (5.5 deg at the far, 8 m corner,
    // where the per-pixel depth change is largest): it is not the surface normal (46 deg from +z).
    let paper = paper_normals(&depth, DepthGradient::PaperSpan).unwrap();
    check_invalid_are_zero(&paper);
    let (mut worst_from_z, mut best_from_truth) = (0.0f64, f64::MAX);
    for (n, &ok) in paper.normals.iter().zip(&paper.valid) {
        if ok {
            assert!(n[2] > 0.0);
            worst_from_z = worst_from_z.max(angle_deg(*n, [0.0, 0.0, 1.0]));
            best_from_truth = best_from_truth.min(angle_deg(*n, truth));
        }
    }
    let truth_from_z = angle_deg([0.0, 0.0, 1.0], truth);
    assert!(
        worst_from_z < 10.0,
        "paper normals {worst_from_z} deg from +z"
    );
    assert!(
        best_from_truth > truth_from_z - 10.0,
        "{best_from_truth} vs {truth_from_z}"
    );
}

/// Where and by how much the two differ: a plane slanted by theta about the y axis, seen at the
/// principal point at depth D. The exact normal is theta from +z; the paper's is
/// atan(s tan(theta) D / f), with s = 1 per pixel and s = 2 for the paper's two-pixel span.
/// Rescaling the depth by f / (s D) makes the paper's formula exact there (the limit in which
/// the two agree); with theta = 0 they agree outright.
#[test]
fn paper_formula_ignores_focal_length_and_depth_scale() {
    let (u0, v0) = (K.cx as usize, K.cy as usize);
    let i0 = v0 * 640 + u0;
    for &(theta_deg, depth_m) in &[(0.0, 2.0), (10.0, 1.0), (30.0, 2.0), (60.0, 4.0)] {
        let truth = slanted_plane_normal(theta_deg, 0.0);
        let depth = render_plane(&K, 640, 480, truth, truth[2] * depth_m);
        let exact = exact_normals(&depth, &K, NormalOrientation::AwayFromCamera).unwrap();
        let exact_deg = angle_deg(exact.normals[i0], [0.0, 0.0, 1.0]);
        assert!(
            (exact_deg - theta_deg).abs() < 0.01,
            "{exact_deg} vs {theta_deg}"
        );

        let theta = f64::to_radians(theta_deg);
        for (gradient, span) in [
            (DepthGradient::PerPixel, 1.0),
            (DepthGradient::PaperSpan, 2.0),
        ] {
            let paper = paper_normals(&depth, gradient).unwrap();
            let paper_deg = angle_deg(paper.normals[i0], [0.0, 0.0, 1.0]);
            let predicted = (span * theta.tan() * depth_m / K.fx).atan().to_degrees();
            assert!(
                (paper_deg - predicted).abs() < 1e-3 + 1e-3 * predicted,
                "theta {theta_deg}: paper {paper_deg} deg, predicted {predicted}"
            );
            // The x component leans the same way as the true normal.
            assert!(paper.normals[i0][0] * truth[0] as f32 >= 0.0);
            // Gap to the truth: theta - atan(s tan(theta) D / f), 29.9 deg at 30 deg, 2 m.
            let gap = angle_deg(paper.normals[i0], truth);
            assert!((gap - (theta_deg - predicted)).abs() < 2e-3, "gap {gap}");

            // Limit: depth rescaled by f / (s D) -> the paper's formula gives theta.
            let scale = (K.fx / (span * depth_m)) as f32;
            let rescaled =
                DepthMap::from_metres(640, 480, depth.depth_m.iter().map(|d| d * scale).collect())
                    .unwrap();
            let limit = paper_normals(&rescaled, gradient).unwrap();
            let limit_deg = angle_deg(limit.normals[i0], truth);
            assert!(
                limit_deg < 0.05,
                "theta {theta_deg}: rescaled paper off by {limit_deg}"
            );
        }
    }
}

/// The documented identity: dP/du x dP/dv ~ (-fx Du, -fy Dv, D + (u - cx) Du + (v - cy) Dv),
/// checked on a sphere (curved, so every pixel has a different gradient).
#[test]
fn exact_normals_follow_the_documented_depth_gradient_identity() {
    let k = Intrinsics::new(500.0, 520.0, 80.0, 60.0).unwrap();
    let (width, height) = (160, 120);
    let (centre, radius) = ([0.05f64, -0.03, 1.5], 0.6f64);
    let mut depth = vec![0.0f32; width * height];
    for v in 0..height {
        for u in 0..width {
            let r = [(u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0];
            // |t r - c|^2 = R^2, nearest root
            let a = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
            let b = -2.0 * (r[0] * centre[0] + r[1] * centre[1] + r[2] * centre[2]);
            let c = centre.iter().map(|x| x * x).sum::<f64>() - radius * radius;
            let disc = b * b - 4.0 * a * c;
            if disc > 0.0 {
                depth[v * width + u] = ((-b - disc.sqrt()) / (2.0 * a)) as f32;
            }
        }
    }
    let depth = DepthMap::from_metres(width, height, depth).unwrap();
    let exact = exact_normals(&depth, &k, NormalOrientation::AwayFromCamera).unwrap();
    check_invalid_are_zero(&exact);
    let d = |u: usize, v: usize| depth.depth_m[v * width + u] as f64;
    let mut checked = 0;
    for v in (10..height - 10).step_by(7) {
        for u in (10..width - 10).step_by(7) {
            let Some(n) = exact.get(u, v) else { continue };
            if [d(u - 1, v), d(u + 1, v), d(u, v - 1), d(u, v + 1)].contains(&0.0) {
                continue;
            }
            let du = (d(u + 1, v) - d(u - 1, v)) / 2.0;
            let dv = (d(u, v + 1) - d(u, v - 1)) / 2.0;
            let predicted = [
                -k.fx * du,
                -k.fy * dv,
                d(u, v) + (u as f64 - k.cx) * du + (v as f64 - k.cy) * dv,
            ];
            assert!(angle_deg(n, predicted) < 0.05, "({u}, {v})");
            // And the exact normal is the sphere's outward normal flipped away from the camera.
            let p = k.back_project(
                Pixel {
                    u: u as f64,
                    v: v as f64,
                },
                d(u, v),
            );
            let inward = unit([centre[0] - p[0], centre[1] - p[1], centre[2] - p[2]]);
            assert!(angle_deg(n, inward) < 0.5, "({u}, {v})");
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked}");
}

#[test]
fn holes_give_an_invalid_mask_and_neighbours_stay_exact() {
    let truth = slanted_plane_normal(20.0, 10.0);
    let mut depth = render_plane(&K, 640, 480, truth, truth[2] * 2.0);
    let w = 640;
    // A 1-pixel hole, a 3x3 hole, and an isolated valid pixel inside a 5x1 gap in its row.
    depth.depth_m[100 * w + 100] = 0.0;
    for v in 200..203 {
        for u in 300..303 {
            depth.depth_m[v * w + u] = 0.0;
        }
    }
    for u in 400..405 {
        if u != 402 {
            depth.depth_m[50 * w + u] = 0.0;
        }
    }
    for normals in [
        exact_normals(&depth, &K, NormalOrientation::AwayFromCamera).unwrap(),
        paper_normals(&depth, DepthGradient::PaperSpan).unwrap(),
    ] {
        check_invalid_are_zero(&normals);
        assert!(normals.get(100, 100).is_none());
        assert!(normals.get(301, 201).is_none());
        // No valid neighbour along u: invalid even though its own depth is valid.
        assert!(normals.get(402, 50).is_none());
        assert_eq!(normals.valid_count(), 640 * 480 - 1 - 9 - 5);
        assert!(normals.get(640, 0).is_none());
    }
    let exact = exact_normals(&depth, &K, NormalOrientation::AwayFromCamera).unwrap();
    for (u, v) in [
        (99, 100),
        (101, 100),
        (100, 99),
        (100, 101),
        (299, 201),
        (303, 201),
    ] {
        let n = exact
            .get(u, v)
            .expect("one-sided neighbour of a hole is valid");
        assert!(angle_deg(n, truth) < 0.1, "({u}, {v})");
    }
    // Corners use one-sided differences on both axes.
    for (u, v) in [(0, 0), (639, 0), (0, 479), (639, 479)] {
        assert!(angle_deg(exact.get(u, v).unwrap(), truth) < 0.1);
    }
}

#[test]
fn random_depth_with_holes_never_gives_nan() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (width, height) = (97, 61);
    let mut depth_m: Vec<f32> = (0..width * height)
        .map(|_| {
            if rng.random::<f32>() < 0.3 {
                0.0
            } else {
                rng.random_range(0.2f32..6.0)
            }
        })
        .collect();
    // The fields are public: poison the buffer directly, bypassing from_metres' cleaning.
    depth_m[5] = f32::NAN;
    depth_m[17] = f32::INFINITY;
    depth_m[40] = -1.0;
    depth_m[width * 3 + 8] = 1e-30;
    let depth = DepthMap {
        width,
        height,
        depth_m,
    };
    let k = Intrinsics::new(80.0, 75.0, 48.0, 30.0).unwrap();
    for gradient in [DepthGradient::PaperSpan, DepthGradient::PerPixel] {
        let paper = paper_normals(&depth, gradient).unwrap();
        check_invalid_are_zero(&paper);
        assert!(paper.valid_count() > width * height / 2);
        assert!(paper
            .normals
            .iter()
            .zip(&paper.valid)
            .all(|(n, &ok)| !ok || n[2] > 0.0));
        for i in [5, 17, 40] {
            assert!(!paper.valid[i]);
        }
    }
    for orientation in [
        NormalOrientation::AwayFromCamera,
        NormalOrientation::TowardsCamera,
    ] {
        let exact = exact_normals(&depth, &k, orientation).unwrap();
        check_invalid_are_zero(&exact);
        for v in 0..height {
            for u in 0..width {
                let Some(n) = exact.get(u, v) else { continue };
                let d = depth.depth_m[v * width + u] as f64;
                let p = k.back_project(
                    Pixel {
                        u: u as f64,
                        v: v as f64,
                    },
                    d,
                );
                let along = n[0] as f64 * p[0] + n[1] as f64 * p[1] + n[2] as f64 * p[2];
                match orientation {
                    NormalOrientation::AwayFromCamera => assert!(along >= 0.0),
                    NormalOrientation::TowardsCamera => assert!(along <= 0.0),
                }
            }
        }
    }
}
