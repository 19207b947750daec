//! Parity with Open3D 0.20 on the fixture made by scripts/fixtures/make_open3d_fixture.py
//! (6000 points of the wavy height field): normals up to sign for k = 8 and 30, voxel counts
//! and barycentres of `voxel_down_sample` at 2.5 cm and 5 cm.

use std::path::PathBuf;

use glass_geometry::knn::KdTree3;
use glass_geometry::normals::{estimate_normals, NormalsConfig};
use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};
use glass_testkit::read_points_npy;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/open3d")
        .join(name)
}

fn mean_abs_cos(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| {
            let d: f32 = (0..3).map(|i| x[i] * y[i]).sum();
            f64::from(d.abs())
        })
        .sum();
    sum / a.len() as f64
}

fn check_normals(k: usize) {
    let points = read_points_npy(fixture("points.npy"));
    let theirs = read_points_npy(fixture(&format!("normals_k{k}.npy")));
    let ours = estimate_normals(&points, &NormalsConfig::knn(k)).unwrap();
    assert_eq!(ours.degenerate, 0);
    for n in &ours.normals {
        let len: f32 = n.iter().map(|c| c * c).sum::<f32>().sqrt();
        assert!((len - 1.0).abs() < 1e-5, "not unit: {n:?}");
    }
    let cos = mean_abs_cos(&ours.normals, &theirs);
    assert!(cos >= 0.999, "k = {k}: mean |cos| vs Open3D = {cos}");
    // Nearly every single normal agrees: a mismatch means a different neighbour set.
    let close = ours
        .normals
        .iter()
        .zip(&theirs)
        .filter(|(x, y)| (0..3).map(|i| x[i] * y[i]).sum::<f32>().abs() > 0.99)
        .count();
    assert!(
        close as f64 >= 0.995 * points.len() as f64,
        "k = {k}: only {close} of {} normals within 8 degrees of Open3D",
        points.len()
    );
}

#[test]
fn normals_k8_match_open3d_up_to_sign() {
    check_normals(8);
}

#[test]
fn normals_k30_match_open3d_up_to_sign() {
    check_normals(30);
}

fn check_voxel(name: &str, voxel_m: f32) {
    let points = read_points_npy(fixture("points.npy"));
    let theirs = read_points_npy(fixture(&format!("voxel_{name}.npy")));
    let ours = voxel_downsample(
        &points,
        voxel_m,
        GridAnchor::Open3d,
        CellOrder::FirstOccurrence,
    )
    .unwrap();
    assert_eq!(
        ours.len(),
        theirs.len(),
        "{name}: voxel count differs from Open3D"
    );
    // One-to-one match of barycentres within 1e-5 m.
    let tree = KdTree3::new(&ours).unwrap();
    let mut used = vec![false; ours.len()];
    for c in &theirs {
        let nn = tree.knn(*c, 1).unwrap()[0];
        assert!(
            nn.sq_dist_m2.sqrt() <= 1e-5,
            "{name}: Open3D barycentre {c:?} has no match (nearest {} m away)",
            nn.sq_dist_m2.sqrt()
        );
        assert!(
            !used[nn.index as usize],
            "{name}: two Open3D voxels match one of ours"
        );
        used[nn.index as usize] = true;
    }
}

#[test]
fn voxel_grid_2p5cm_matches_open3d() {
    check_voxel("0p025", 0.025);
}

#[test]
fn voxel_grid_5cm_matches_open3d() {
    check_voxel("0p05", 0.05);
}
