//! `glass bench geometry`: k-NN, point normals, voxel grid and the graph pyramid, each next to
//! Open3D measured in the same run (scripts/anchors/open3d_geometry.py).
//!
//! Data: the wavy height field of geometry-anchors.md section 2 (4 m x 4 m,
//! z = 0.15 sin 2x cos 3y + 0.05 sin 7x, N(0, 2 mm) noise, random order, seeded) at 100k and 1M
//! points (`--quick`: 100k only). Our times include everything the user pays for (Morton sort,
//! tree build, queries, eigen-solves); Open3D's exclude only the numpy -> Open3D conversion.
//! The 1M workloads run at most 3 timed repetitions on both sides (they take seconds each).

use std::path::Path;

use anyhow::{Context, Result};
use glass_geometry::knn::KdTree3;
use glass_geometry::normals::{estimate_normals, NormalsConfig};
use glass_geometry::pyramid::{GraphPyramid, PyramidConfig, BENCH_NEIGHBOUR_LIMITS};
use glass_geometry::voxel::{voxel_downsample, CellOrder, GridAnchor};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

use super::{python_for_anchors, python_has, run_python_anchor, time_median, BenchOptions};
use super::{Measurement, Reporter};

/// The Open3D anchor script.
const ANCHOR_SCRIPT: &str = include_str!("../../../../scripts/anchors/open3d_geometry.py");
/// Seed of the bench clouds (the 1M cloud uses SEED + 1).
const SEED: u64 = 20_260;
/// Voxel of the voxel-grid workload and of the pyramid fragment, m.
const VOXEL_M: f32 = 0.025;
/// Points of the pyramid fragment.
const PYRAMID_POINTS: usize = 30_000;
/// The neighbour counts measured.
const KS: [usize; 2] = [8, 30];
/// Most timed repetitions of a 1M-point workload.
const RUNS_1M: usize = 3;

/// Height of the wavy surface at (x, y), m.
fn height(x: f64, y: f64) -> f64 {
    0.15 * (2.0 * x).sin() * (3.0 * y).cos() + 0.05 * (7.0 * x).sin()
}

/// Unit analytic normal of the wavy surface at (x, y).
fn analytic_normal(x: f64, y: f64) -> [f64; 3] {
    let fx = 0.3 * (2.0 * x).cos() * (3.0 * y).cos() + 0.35 * (7.0 * x).cos();
    let fy = -0.45 * (2.0 * x).sin() * (3.0 * y).sin();
    let n = (fx * fx + fy * fy + 1.0).sqrt();
    [-fx / n, -fy / n, 1.0 / n]
}

/// `n` points of the wavy height field on [-2, 2]^2 m with N(0, 2 mm) noise on z, in random
/// order (independent uniform samples).
pub fn wavy_surface(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let x: f64 = rng.random_range(-2.0..2.0);
            let y: f64 = rng.random_range(-2.0..2.0);
            // Box-Muller.
            let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
            let u2: f64 = rng.random_range(0.0..1.0);
            let noise = 0.002 * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            [x as f32, y as f32, (height(x, y) + noise) as f32]
        })
        .collect()
}

/// Mean angle (deg, sign ignored) between estimated and analytic normals.
fn mean_error_deg(points: &[[f32; 3]], normals: &[[f32; 3]]) -> f64 {
    let sum: f64 = points
        .iter()
        .zip(normals)
        .map(|(p, n)| {
            let t = analytic_normal(f64::from(p[0]), f64::from(p[1]));
            let c = (0..3).map(|a| f64::from(n[a]) * t[a]).sum::<f64>().abs();
            c.min(1.0).acos().to_degrees()
        })
        .sum();
    sum / points.len().max(1) as f64
}

/// "100k", "1M", "30k".
fn size_label(n: usize) -> String {
    if n >= 1_000_000 && n.is_multiple_of(1_000_000) {
        format!("{}M", n / 1_000_000)
    } else {
        format!("{}k", n / 1000)
    }
}

fn write_points_npy(points: &[[f32; 3]], path: &Path) -> Result<()> {
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    let array = Array2::from_shape_vec((points.len(), 3), flat)?;
    ndarray_npy::write_npy(path, &array)
        .with_context(|| format!("writing the anchor input {}", path.display()))
}

/// Runs the anchor on `points`; `None` (with a note on stderr) when it cannot run.
fn run_anchor(python: &Path, points: &[[f32; 3]], runs: usize) -> Option<Value> {
    let result = (|| -> Result<Value> {
        let dir = tempfile::Builder::new()
            .prefix("glass-bench-geometry-")
            .tempdir()
            .context("creating a temporary folder for the anchor input")?;
        let path = dir.path().join("points.npy");
        write_points_npy(points, &path)?;
        let ks = KS.map(|k| k.to_string()).join(",");
        let args = vec![
            "--points".to_owned(),
            path.display().to_string(),
            "--runs".to_owned(),
            runs.to_string(),
            "--voxel".to_owned(),
            // The f64 value of the f32 voxel, so Open3D's cells are ours.
            format!("{:?}", f64::from(VOXEL_M)),
            "--ks".to_owned(),
            ks,
        ];
        run_python_anchor(python, ANCHOR_SCRIPT, &args)
    })();
    match result {
        Ok(v) => Some(v),
        Err(e) => {
            eprintln!("glass bench geometry: the Open3D anchor did not run: {e:#}");
            None
        }
    }
}

fn anchor_f64(anchor: &Option<Value>, key: &str) -> Option<f64> {
    anchor
        .as_ref()
        .and_then(|v| v.get(key))
        .and_then(Value::as_f64)
}

/// The measurements of one cloud size.
fn bench_size(
    points: &[[f32; 3]],
    runs: usize,
    anchor: &Option<Value>,
    reporter: &mut Reporter,
) -> Result<()> {
    let label = size_label(points.len());
    let n = points.len();
    let knn_anchor = anchor
        .as_ref()
        .and_then(|v| v.get("knn_anchor"))
        .and_then(Value::as_str)
        .unwrap_or("open3d-nns")
        .to_owned();
    for k in KS {
        let (ms, table) = time_median(runs, || -> Result<_> {
            let tree = KdTree3::new(points)?;
            Ok(tree.knn_self(k)?)
        });
        let table = table?;
        let m = Measurement::new(format!("knn_k{k}_{label}"), ms)
            .with_anchor(&knn_anchor, anchor_f64(anchor, &format!("knn_k{k}")))
            .with_extra("points", n)
            .with_extra("mean_kth_dist_mm", mean_kth_dist_mm(&table.sq_dist_m2, k));
        reporter.report(&m)?;
    }
    for k in KS {
        let config = NormalsConfig::knn(k);
        let (ms, normals) = time_median(runs, || estimate_normals(points, &config));
        let normals = normals?;
        let mut m = Measurement::new(format!("normals_k{k}_{label}"), ms)
            .with_anchor("open3d", anchor_f64(anchor, &format!("normals_k{k}")))
            .with_extra("points", n)
            .with_extra("err_deg", round3(mean_error_deg(points, &normals.normals)));
        if let Some(e) = anchor_f64(anchor, &format!("normals_k{k}_err_deg")) {
            m = m.with_extra("anchor_err_deg", round3(e));
        }
        reporter.report(&m)?;
    }
    let (ms, voxels) = time_median(runs, || {
        voxel_downsample(
            points,
            VOXEL_M,
            GridAnchor::Open3d,
            CellOrder::FirstOccurrence,
        )
    });
    let voxels = voxels?;
    let mut m = Measurement::new(format!("voxel_{label}"), ms)
        .with_anchor("open3d", anchor_f64(anchor, "voxel"))
        .with_extra("points", n)
        .with_extra("voxels", voxels.len());
    if let Some(c) = anchor_f64(anchor, "voxel_count") {
        m = m.with_extra("anchor_voxels", c as u64);
    }
    reporter.report(&m)?;
    Ok(())
}

fn mean_kth_dist_mm(sq_dist_m2: &[f32], k: usize) -> f64 {
    let rows = sq_dist_m2.len() / k.max(1);
    let sum: f64 = sq_dist_m2
        .chunks_exact(k)
        .map(|r| f64::from(r[k - 1]).sqrt())
        .sum();
    round3(sum / rows.max(1) as f64 * 1e3)
}

fn round3(v: f64) -> f64 {
    (v * 1e3).round() / 1e3
}

/// A 30k-point fragment at the paper's density: the 100k cloud voxelised at 2.5 cm (about
/// 31k voxels), then the `PYRAMID_POINTS` voxels nearest the centre.
fn pyramid_fragment(cloud: &[[f32; 3]]) -> Result<Vec<[f32; 3]>> {
    let voxels = voxel_downsample(
        cloud,
        VOXEL_M,
        GridAnchor::Open3d,
        CellOrder::FirstOccurrence,
    )?;
    if voxels.len() <= PYRAMID_POINTS {
        return Ok(voxels);
    }
    let tree = KdTree3::new(&voxels)?;
    let nearest = tree.knn([0.0, 0.0, 0.0], PYRAMID_POINTS)?;
    Ok(nearest.iter().map(|nb| voxels[nb.index as usize]).collect())
}

/// `glass bench geometry`.
pub fn run(opts: &BenchOptions) -> Result<()> {
    let runs = opts.runs.max(1);
    let python = python_for_anchors(opts);
    let anchored = !opts.no_anchor && python_has(&python, &["numpy"]);
    if !opts.no_anchor && !anchored {
        eprintln!(
            "glass bench geometry: {} cannot import numpy; anchors skipped",
            python.display()
        );
    }
    let mut reporter = Reporter::new(opts.json);
    let mut sizes = vec![(100_000usize, SEED)];
    if !opts.quick {
        sizes.push((1_000_000, SEED + 1));
    }
    let mut first_cloud = None;
    for (n, seed) in sizes {
        let points = wavy_surface(n, seed);
        let size_runs = if n >= 1_000_000 {
            runs.min(RUNS_1M)
        } else {
            runs
        };
        let anchor = if anchored {
            run_anchor(&python, &points, size_runs)
        } else {
            None
        };
        bench_size(&points, size_runs, &anchor, &mut reporter)?;
        if first_cloud.is_none() {
            first_cloud = Some(points);
        }
    }
    if let Some(cloud) = first_cloud {
        let fragment = pyramid_fragment(&cloud)?;
        let config = PyramidConfig::matr(BENCH_NEIGHBOUR_LIMITS);
        let (ms, pyramid) = time_median(runs, || GraphPyramid::build(&fragment, &config));
        let pyramid = pyramid?;
        let stage_sizes: Vec<usize> = pyramid.points.iter().map(Vec::len).collect();
        let m = Measurement::new(format!("pyramid_{}", size_label(fragment.len())), ms)
            .with_extra("points", fragment.len())
            .with_extra("stage_points", stage_sizes)
            .with_extra("neighbour_limits", BENCH_NEIGHBOUR_LIMITS.to_vec());
        reporter.report(&m)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wavy_surface_is_seeded_and_on_the_surface() {
        let a = wavy_surface(1000, 3);
        assert_eq!(a, wavy_surface(1000, 3));
        assert_ne!(a, wavy_surface(1000, 4));
        let mean_dev = a
            .iter()
            .map(|p| (f64::from(p[2]) - height(f64::from(p[0]), f64::from(p[1]))).abs())
            .sum::<f64>()
            / 1000.0;
        // E|N(0, 2 mm)| = 1.6 mm.
        assert!(mean_dev > 0.001 && mean_dev < 0.0022, "{mean_dev}");
        let n = analytic_normal(0.3, -0.2);
        assert!(((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn labels() {
        assert_eq!(size_label(100_000), "100k");
        assert_eq!(size_label(1_000_000), "1M");
        assert_eq!(size_label(30_000), "30k");
    }
}
