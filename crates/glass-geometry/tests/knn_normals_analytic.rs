//! k-NN and radius search against brute force (3D and 2D), normals on analytic surfaces
//! (plane, sphere, cylinder), the adaptive k, degenerate clouds, and the typed errors on bad
//! input.

use glass_geometry::knn::{knn_brute_force, KdTree2, KdTree3, Neighbour};
use glass_geometry::normals::{estimate_normals, sym_eigen3, NeighbourhoodSize, NormalsConfig};
use glass_geometry::voxel::{voxel_downsample, voxel_grid, CellOrder, GridAnchor};
use glass_geometry::GeometryError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| [0, 1, 2].map(|_| rng.random_range(-1.0f32..1.0)))
        .collect()
}

fn brute_within<const D: usize>(points: &[[f32; D]], q: [f32; D], r: f32) -> Vec<Neighbour> {
    let mut all = knn_brute_force(points, q, points.len());
    all.retain(|n| n.sq_dist_m2 <= r * r);
    all
}

fn assert_same(got: &[Neighbour], want: &[Neighbour]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g.index, w.index, "got {got:?}\nwant {want:?}");
        assert!((g.sq_dist_m2 - w.sq_dist_m2).abs() <= 1e-6 * w.sq_dist_m2.max(1e-6));
    }
}

#[test]
fn knn_3d_matches_brute_force() {
    let points = random_cloud(5000, 1);
    let tree = KdTree3::new(&points).unwrap();
    assert_eq!(tree.len(), 5000);
    let queries = random_cloud(100, 2);
    for k in [1, 8, 30] {
        for q in &queries {
            assert_same(&tree.knn(*q, k).unwrap(), &knn_brute_force(&points, *q, k));
        }
    }
    // The whole cloud as k.
    let all = tree.knn([0.0; 3], 5000).unwrap();
    assert_same(&all, &knn_brute_force(&points, [0.0; 3], 5000));
}

#[test]
fn knn_batch_and_self_match_single_queries() {
    // 5000 queries: above the size where batches are Morton-sorted.
    let points = random_cloud(5000, 3);
    let tree = KdTree3::new(&points).unwrap();
    let queries = random_cloud(5000, 4);
    let table = tree.knn_batch(&queries, 8).unwrap();
    assert_eq!(table.n_queries(), 5000);
    assert_eq!(table.k, 8);
    for (q, query) in queries.iter().enumerate().step_by(37) {
        let single = tree.knn(*query, 8).unwrap();
        let idx: Vec<u32> = single.iter().map(|n| n.index).collect();
        assert_eq!(table.indices_row(q), idx.as_slice());
        let d: Vec<f32> = single.iter().map(|n| n.sq_dist_m2).collect();
        assert_eq!(table.sq_dist_row(q), d.as_slice());
    }
    let selfs = tree.knn_self(8).unwrap();
    let batch = tree.knn_batch(&points, 8).unwrap();
    assert_eq!(selfs, batch);
    for i in 0..points.len() {
        assert_eq!(selfs.indices_row(i)[0], i as u32);
        assert_eq!(selfs.sq_dist_row(i)[0], 0.0);
    }
    // A small batch (unsorted path).
    let small = tree.knn_batch(&queries[..10], 3).unwrap();
    for (q, query) in queries[..10].iter().enumerate() {
        let idx: Vec<u32> = tree
            .knn(*query, 3)
            .unwrap()
            .iter()
            .map(|n| n.index)
            .collect();
        assert_eq!(small.indices_row(q), idx.as_slice());
    }
    assert_eq!(tree.knn_batch(&[], 3).unwrap().n_queries(), 0);
}

#[test]
fn knn_2d_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let pixels: Vec<[f32; 2]> = (0..3000)
        .map(|_| [rng.random_range(0.0..640.0), rng.random_range(0.0..480.0)])
        .collect();
    let tree = KdTree2::new(&pixels).unwrap();
    let queries: Vec<[f32; 2]> = (0..5000)
        .map(|_| {
            [
                rng.random_range(-10.0..650.0),
                rng.random_range(-10.0..490.0),
            ]
        })
        .collect();
    for q in queries.iter().take(200) {
        assert_same(&tree.knn(*q, 8).unwrap(), &knn_brute_force(&pixels, *q, 8));
        assert_same(
            &tree.within_sorted(*q, 20.0, None),
            &brute_within(&pixels, *q, 20.0),
        );
    }
    let table = tree.knn_batch(&queries, 4).unwrap();
    for q in (0..5000).step_by(101) {
        let idx: Vec<u32> = knn_brute_force(&pixels, queries[q], 4)
            .iter()
            .map(|n| n.index)
            .collect();
        assert_eq!(table.indices_row(q), idx.as_slice());
    }
    let self2 = tree.knn_self(8).unwrap();
    assert_eq!(self2, tree.knn_batch(&pixels, 8).unwrap());
}

#[test]
fn radius_search_matches_brute_force_with_limits() {
    let points = random_cloud(4000, 6);
    let tree = KdTree3::new(&points).unwrap();
    let queries = random_cloud(5000, 7);
    for q in queries.iter().take(100) {
        let want = brute_within(&points, *q, 0.15);
        assert_same(&tree.within_sorted(*q, 0.15, None), &want);
        let limited = tree.within_sorted(*q, 0.15, Some(5));
        assert_same(&limited, &want[..want.len().min(5)]);
        assert!(tree.within_sorted(*q, 0.15, Some(0)).is_empty());
    }
    // Batch (Morton-sorted path) equals single queries.
    let batch = tree.within_batch(&queries, 0.1, Some(20));
    assert_eq!(batch.len(), queries.len());
    for q in (0..queries.len()).step_by(53) {
        assert_same(&batch[q], &tree.within_sorted(queries[q], 0.1, Some(20)));
    }
    // Grouped and flat forms agree with single queries, for several radii (a tiny radius
    // sends most groups down the query-by-query path), with NaN queries mixed in.
    let mut mixed = queries.clone();
    mixed[17] = [f32::NAN, 0.0, 0.0];
    for (r, limit) in [(0.02, None), (0.1, Some(20)), (0.3, Some(7)), (1e-4, None)] {
        let lists = tree.within_batch(&mixed, r, limit);
        let flat = tree.within_batch_flat(&mixed, r, limit);
        assert_eq!(flat.n_queries(), mixed.len());
        for q in (0..mixed.len()).step_by(7) {
            let single = tree.within_sorted(mixed[q], r, limit);
            assert_same(&lists[q], &single);
            assert_same(flat.row(q), &single);
        }
        assert!(lists[17].is_empty() && flat.row(17).is_empty());
    }
    let small_flat = tree.within_batch_flat(&queries[..9], 0.1, Some(3));
    for (q, query) in queries[..9].iter().enumerate() {
        assert_same(small_flat.row(q), &tree.within_sorted(*query, 0.1, Some(3)));
    }
    let small = tree.within_batch(&queries[..7], 0.1, None);
    for (list, query) in small.iter().zip(&queries[..7]) {
        assert_same(list, &tree.within_sorted(*query, 0.1, None));
    }
    // Padded tables (grouped and small batches) hold the same rows, truncated and padded.
    for (qs, r, limit) in [
        (&mixed[..], 0.1, 20),
        (&mixed[..], 0.3, 7),
        (&queries[..9], 0.1, 3),
    ] {
        let pad = points.len() as i64;
        let full = tree.within_batch_padded(qs, r, limit, pad, false);
        let fit = tree.within_batch_padded(qs, r, limit, pad, true);
        assert_eq!(full.width, limit);
        let widest = qs
            .iter()
            .map(|q| tree.within_sorted(*q, r, Some(limit)).len())
            .max()
            .unwrap();
        assert_eq!(fit.width, widest);
        for (q, query) in qs.iter().enumerate() {
            let single: Vec<i64> = tree
                .within_sorted(*query, r, Some(limit))
                .iter()
                .map(|n| i64::from(n.index))
                .collect();
            for table in [&full, &fit] {
                let row = &table.indices[q * table.width..(q + 1) * table.width];
                assert_eq!(&row[..single.len()], &single[..], "query {q}");
                assert!(row[single.len()..].iter().all(|&i| i == pad));
            }
        }
    }
    // Unchecked radius: negative / NaN matches nothing.
    assert!(tree.within_sorted([0.0; 3], -1.0, None).is_empty());
    assert!(tree.within_sorted([0.0; 3], f32::NAN, None).is_empty());
    assert!(tree
        .within_sorted([f32::NAN, 0.0, 0.0], 1.0, None)
        .is_empty());
}

fn angle_deg(a: [f32; 3], b: [f64; 3]) -> f64 {
    let n = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    let d = (f64::from(a[0]) * b[0] + f64::from(a[1]) * b[1] + f64::from(a[2]) * b[2]) / n;
    d.clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn plane_normals_are_exact_and_face_the_viewpoint() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    // Plane through (1, 2, 3) with normal (1, -2, 2)/3.
    let n = [1.0 / 3.0, -2.0 / 3.0, 2.0 / 3.0f64];
    let u = [2.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0f64];
    let v = [
        n[1] * u[2] - n[2] * u[1],
        n[2] * u[0] - n[0] * u[2],
        n[0] * u[1] - n[1] * u[0],
    ];
    let points: Vec<[f32; 3]> = (0..5000)
        .map(|_| {
            let (s, t) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            [0, 1, 2].map(|a| ([1.0, 2.0, 3.0][a] + s * u[a] + t * v[a]) as f32)
        })
        .collect();
    // Viewpoint on the -n side.
    let viewpoint = [1.0 - 3.0 * n[0], 2.0 - 3.0 * n[1], 3.0 - 3.0 * n[2]].map(|c| c as f32);
    for k in [8, 30] {
        let cfg = NormalsConfig {
            neighbours: NeighbourhoodSize::Fixed(k),
            viewpoint_m: Some(viewpoint),
        };
        let out = estimate_normals(&points, &cfg).unwrap();
        let minus_n = n.map(|c| -c);
        let worst = out
            .normals
            .iter()
            .map(|p| angle_deg(*p, minus_n))
            .fold(0.0f64, f64::max);
        assert!(
            worst < 0.05,
            "k = {k}: worst plane normal error {worst} deg"
        );
    }
}

#[test]
fn sphere_and_cylinder_normals_are_radial() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    // Unit sphere at c, 20k points, viewpoint at the centre: normals point inwards.
    let c = [0.5f64, -0.3, 2.0];
    let sphere: Vec<[f32; 3]> = (0..20_000)
        .map(|_| loop {
            let d = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0f64));
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if r > 0.1 && r <= 1.0 {
                break [0, 1, 2].map(|a| (c[a] + d[a] / r) as f32);
            }
        })
        .collect();
    let cfg = NormalsConfig {
        neighbours: NeighbourhoodSize::Fixed(12),
        viewpoint_m: Some(c.map(|v| v as f32)),
    };
    let out = estimate_normals(&sphere, &cfg).unwrap();
    let mut sum = 0.0;
    for (p, nrm) in sphere.iter().zip(&out.normals) {
        let inward = [0, 1, 2].map(|a| c[a] - f64::from(p[a]));
        let e = angle_deg(*nrm, inward);
        assert!(
            e < 5.0,
            "sphere normal off by {e} deg (sign or neighbourhood)"
        );
        sum += e;
    }
    let mean = sum / sphere.len() as f64;
    assert!(mean < 1.0, "sphere mean error {mean} deg");

    // Cylinder of radius 0.3 along z, viewpoint far outside on +x: compare up to sign, and
    // check the orientation rule separately.
    let cyl: Vec<[f32; 3]> = (0..20_000)
        .map(|_| {
            let th = rng.random_range(0.0..std::f64::consts::TAU);
            let z = rng.random_range(-1.0..1.0);
            [(0.3 * th.cos()) as f32, (0.3 * th.sin()) as f32, z as f32]
        })
        .collect();
    let vp = [10.0f32, 0.0, 0.0];
    let cfg = NormalsConfig {
        neighbours: NeighbourhoodSize::Fixed(8),
        viewpoint_m: Some(vp),
    };
    let out = estimate_normals(&cyl, &cfg).unwrap();
    let mut sum = 0.0;
    for (p, nrm) in cyl.iter().zip(&out.normals) {
        let radial = [f64::from(p[0]), f64::from(p[1]), 0.0];
        let e = angle_deg(*nrm, radial);
        sum += e.min(180.0 - e);
        let to_vp: f32 = (0..3).map(|a| nrm[a] * (vp[a] - p[a])).sum();
        assert!(
            to_vp >= 0.0,
            "normal {nrm:?} at {p:?} faces away from the viewpoint"
        );
    }
    let mean = sum / cyl.len() as f64;
    assert!(mean < 1.0, "cylinder mean error {mean} deg");
}

#[test]
fn adaptive_k_uses_twelve_in_sparse_regions() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    // A dense patch (2 mm spacing) next to a sparse one (2 cm), on the plane z = 0.
    let mut points: Vec<[f32; 3]> = (0..4000)
        .map(|_| [rng.random_range(0.0..0.1), rng.random_range(0.0..0.1), 0.0])
        .collect();
    points.extend((0..400).map(|_| [rng.random_range(0.5..1.5), rng.random_range(0.0..1.0), 0.0]));
    let out = estimate_normals(&points, &NormalsConfig::glass([0.0, 0.0, 1.0])).unwrap();
    // Brute-force rho: mean distance to the 8 nearest other points.
    let rho: Vec<f64> = points
        .iter()
        .map(|p| {
            knn_brute_force(&points, *p, 9)
                .iter()
                .map(|n| f64::from(n.sq_dist_m2).sqrt())
                .sum::<f64>()
                / 8.0
        })
        .collect();
    let mean = rho.iter().sum::<f64>() / rho.len() as f64;
    let expected = rho.iter().filter(|&&r| r > mean).count();
    assert_eq!(out.sparse, expected);
    assert!(
        expected >= 390,
        "the sparse patch should be sparse: {expected}"
    );
    for nrm in &out.normals {
        assert!((nrm[2] - 1.0).abs() < 1e-5, "{nrm:?}");
    }
    // Fixed k reports no sparse points.
    assert_eq!(
        estimate_normals(&points, &NormalsConfig::knn(8))
            .unwrap()
            .sparse,
        0
    );
}

#[test]
fn degenerate_clouds_give_documented_fallbacks() {
    // All points identical: fallback towards the viewpoint, or +z without one.
    let same = vec![[1.0f32, 1.0, 1.0]; 50];
    let cfg = NormalsConfig {
        neighbours: NeighbourhoodSize::Fixed(8),
        viewpoint_m: Some([1.0, 4.0, 5.0]),
    };
    let out = estimate_normals(&same, &cfg).unwrap();
    assert_eq!(out.degenerate, 50);
    for n in &out.normals {
        assert!(
            (n[0] - 0.0).abs() < 1e-6 && (n[1] - 0.6).abs() < 1e-6 && (n[2] - 0.8).abs() < 1e-6
        );
    }
    let out = estimate_normals(&same, &NormalsConfig::knn(8)).unwrap();
    assert!(out.normals.iter().all(|n| *n == [0.0, 0.0, 1.0]));
    // Collinear: a unit normal perpendicular to the line, never NaN.
    let line: Vec<[f32; 3]> = (0..100)
        .map(|i| [i as f32 * 0.01, i as f32 * 0.02, 1.0])
        .collect();
    let out = estimate_normals(&line, &NormalsConfig::knn(8)).unwrap();
    for n in &out.normals {
        let len: f32 = n.iter().map(|c| c * c).sum::<f32>().sqrt();
        assert!((len - 1.0).abs() < 1e-5, "{n:?}");
        let along = (n[0] * 1.0 + n[1] * 2.0) / 5f32.sqrt();
        assert!(along.abs() < 1e-4, "{n:?} not perpendicular to the line");
    }
    // Two points with k = 2, a cloud far from the origin.
    let far: Vec<[f32; 3]> = random_cloud(500, 12)
        .iter()
        .map(|p| [p[0] * 0.01 + 1000.0, p[1] * 0.01 - 2000.0, 3000.0])
        .collect();
    let out = estimate_normals(&far, &NormalsConfig::knn(10)).unwrap();
    assert!(
        out.normals.iter().all(|n| n[2].abs() > 0.999),
        "far plane normals lose precision"
    );
    let two =
        estimate_normals(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], &NormalsConfig::knn(2)).unwrap();
    assert!(two
        .normals
        .iter()
        .all(|n| n.iter().all(|c| c.is_finite()) && n[0].abs() < 1e-6));
    // The solver is total.
    let e = sym_eigen3([[f64::INFINITY, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]);
    assert!(e.values.iter().all(|v| v.is_finite()));
}

fn message(e: GeometryError) -> String {
    e.to_string()
}

#[test]
fn empty_clouds_are_errors() {
    let empty: [[f32; 3]; 0] = [];
    let e = KdTree3::new(&empty).unwrap_err();
    assert!(matches!(e, GeometryError::EmptyCloud { .. }), "{e}");
    assert!(message(e).contains("empty"));
    assert!(matches!(
        KdTree2::new(&[]).unwrap_err(),
        GeometryError::EmptyCloud { .. }
    ));
    assert!(matches!(
        estimate_normals(&empty, &NormalsConfig::knn(8)).unwrap_err(),
        GeometryError::EmptyCloud { .. }
    ));
    assert!(matches!(
        voxel_downsample(
            &empty,
            0.025,
            GridAnchor::Open3d,
            CellOrder::FirstOccurrence
        )
        .unwrap_err(),
        GeometryError::EmptyCloud { .. }
    ));
}

#[test]
fn non_finite_points_are_errors() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut pts = random_cloud(20, 13);
        pts[7][1] = bad;
        let e = KdTree3::new(&pts).unwrap_err();
        assert!(
            matches!(e, GeometryError::NonFinitePoint { index: 7, .. }),
            "{e}"
        );
        assert!(message(e).contains("point 7 is not finite"));
        assert!(matches!(
            estimate_normals(&pts, &NormalsConfig::knn(8)).unwrap_err(),
            GeometryError::NonFinitePoint { index: 7, .. }
        ));
        assert!(matches!(
            voxel_grid(&pts, 0.1, GridAnchor::Zero, CellOrder::Lexicographic).unwrap_err(),
            GeometryError::NonFinitePoint { index: 7, .. }
        ));
        let mut px: Vec<[f32; 2]> = vec![[1.0, 2.0]; 5];
        px[3][0] = bad;
        assert!(matches!(
            KdTree2::new(&px).unwrap_err(),
            GeometryError::NonFinitePoint { index: 3, .. }
        ));
        // Queries too.
        let tree = KdTree3::new(&random_cloud(20, 14)).unwrap();
        assert!(matches!(
            tree.knn([bad, 0.0, 0.0], 3).unwrap_err(),
            GeometryError::NonFinitePoint { .. }
        ));
        assert!(matches!(
            tree.knn_batch(&pts, 3).unwrap_err(),
            GeometryError::NonFinitePoint { index: 7, .. }
        ));
        assert!(tree
            .within_sorted_checked([0.0, bad, 0.0], 0.1, None)
            .is_err());
    }
    // Huge but finite coordinates would overflow squared distances.
    assert!(matches!(
        KdTree3::new(&[[1e30, 0.0, 0.0]]).unwrap_err(),
        GeometryError::InvalidParameter { .. }
    ));
}

#[test]
fn k_too_large_or_zero_are_errors() {
    let pts = random_cloud(10, 15);
    let tree = KdTree3::new(&pts).unwrap();
    let e = tree.knn([0.0; 3], 11).unwrap_err();
    assert!(
        matches!(
            e,
            GeometryError::KTooLarge {
                k: 11,
                available: 10,
                ..
            }
        ),
        "{e}"
    );
    assert!(message(e).contains("k = 11"));
    assert!(matches!(
        tree.knn_batch(&pts, 11).unwrap_err(),
        GeometryError::KTooLarge { .. }
    ));
    assert!(matches!(
        tree.knn_self(11).unwrap_err(),
        GeometryError::KTooLarge { .. }
    ));
    let e = tree.knn([0.0; 3], 0).unwrap_err();
    assert!(
        matches!(e, GeometryError::InvalidParameter { name: "k", .. }),
        "{e}"
    );
    assert!(matches!(
        estimate_normals(&pts, &NormalsConfig::knn(30)).unwrap_err(),
        GeometryError::KTooLarge { k: 30, .. }
    ));
    assert!(matches!(
        estimate_normals(&pts, &NormalsConfig::knn(0)).unwrap_err(),
        GeometryError::InvalidParameter { .. }
    ));
    // Adaptive needs k_sparse = 12 points.
    assert!(matches!(
        estimate_normals(&pts, &NormalsConfig::glass([0.0; 3])).unwrap_err(),
        GeometryError::KTooLarge { k: 12, .. }
    ));
    let px = [[0.0f32, 0.0], [1.0, 1.0]];
    assert!(matches!(
        KdTree2::new(&px).unwrap().knn([0.0, 0.0], 3).unwrap_err(),
        GeometryError::KTooLarge { .. }
    ));
    // A non-finite viewpoint.
    let cfg = NormalsConfig {
        neighbours: NeighbourhoodSize::Fixed(3),
        viewpoint_m: Some([f32::NAN, 0.0, 0.0]),
    };
    assert!(matches!(
        estimate_normals(&pts, &cfg).unwrap_err(),
        GeometryError::InvalidParameter {
            name: "viewpoint_m",
            ..
        }
    ));
}

#[test]
fn bad_voxel_sizes_are_errors() {
    let pts = random_cloud(100, 16);
    for v in [0.0, -0.025, f32::NAN, f32::INFINITY] {
        for anchor in [GridAnchor::Open3d, GridAnchor::Zero, GridAnchor::FloorOfMin] {
            let e = voxel_downsample(&pts, v, anchor, CellOrder::FirstOccurrence).unwrap_err();
            assert!(
                matches!(
                    e,
                    GeometryError::InvalidParameter {
                        name: "voxel_m",
                        ..
                    }
                ),
                "{v}: {e}"
            );
            assert!(message(e).contains("voxel size"));
        }
    }
    // Too small for the extent.
    let e =
        voxel_downsample(&pts, 1e-20, GridAnchor::Open3d, CellOrder::FirstOccurrence).unwrap_err();
    assert!(message(e).contains("too small"));
}

#[test]
fn bad_radii_are_errors() {
    let pts = random_cloud(100, 17);
    let tree = KdTree3::new(&pts).unwrap();
    for r in [0.0, -0.1, f32::NAN, f32::INFINITY] {
        let e = tree.within_sorted_checked([0.0; 3], r, None).unwrap_err();
        assert!(
            matches!(
                e,
                GeometryError::InvalidParameter {
                    name: "radius_m",
                    ..
                }
            ),
            "{r}: {e}"
        );
        assert!(tree.within_batch_checked(&pts, r, Some(4)).is_err());
    }
    let ok = tree.within_batch_checked(&pts, 0.2, Some(4)).unwrap();
    assert_eq!(ok.len(), 100);
    assert!(ok
        .iter()
        .all(|l| !l.is_empty() && l.len() <= 4 && l[0].sq_dist_m2 == 0.0));
}

#[test]
fn voxel_anchors_and_orders_on_a_larger_cloud() {
    let pts = random_cloud(50_000, 18);
    for anchor in [GridAnchor::Open3d, GridAnchor::Zero, GridAnchor::FloorOfMin] {
        let first = voxel_grid(&pts, 0.1, anchor, CellOrder::FirstOccurrence).unwrap();
        let lex = voxel_grid(&pts, 0.1, anchor, CellOrder::Lexicographic).unwrap();
        assert_eq!(first.centroids.len(), lex.centroids.len());
        assert_eq!(first.counts.iter().sum::<u32>(), 50_000);
        // First occurrence: voxel ids appear in increasing order of first point.
        let mut next = 0u32;
        for &v in &first.point_to_voxel {
            assert!(v <= next);
            if v == next {
                next += 1;
            }
        }
        assert!(lex.cells.windows(2).all(|w| w[0] < w[1]));
        // Each barycentre is the mean of its points, and each point lies in its cell.
        let mut sums = vec![[0.0f64; 3]; first.centroids.len()];
        for (p, &v) in pts.iter().zip(&first.point_to_voxel) {
            for a in 0..3 {
                sums[v as usize][a] += f64::from(p[a]);
            }
        }
        for (i, c) in first.centroids.iter().enumerate() {
            for a in 0..3 {
                let mean = sums[i][a] / f64::from(first.counts[i]);
                assert!((mean - f64::from(c[a])).abs() < 1e-6);
            }
        }
        // 20 x 20 x 20 cells of 0.1 m over [-1, 1)^3 (21 with the Open3D half-cell shift), ~6
        // points per cell, so a few cells stay empty.
        assert!(first.centroids.len() >= 7900 && first.centroids.len() <= 21 * 21 * 21);
        let plain = voxel_downsample(&pts, 0.1, anchor, CellOrder::Lexicographic).unwrap();
        assert_eq!(plain, lex.centroids);
    }
}
