//! `glass bench pnp`: PnP-RANSAC on 2000 synthetic correspondences at 50 % and 80 % outliers
//! (geometry-anchors.md §3: K = 585/585/320/240, 640 x 480, depth 0.8-4 m, 1 px noise, 8 px
//! threshold), ours next to OpenCV measured in the same run (scripts/anchors/opencv_pnp.py,
//! 2 threads):
//!
//! - `pnp_50pct` / `pnp_80pct`: our default RANSAC (Lambda Twist, SPRT, LO, LM, confidence
//!   0.999), once against `opencv_p3p` (the paper's `SOLVEPNP_P3P` call, confidence 0.99) and
//!   once against `opencv_magsac` (USAC MAGSAC, LO sigma, confidence 0.999);
//! - `pnp_50pct_cvcompat` / `pnp_80pct_cvcompat`: our OpenCV-compatible mode against
//!   `opencv_p3p`.
//!
//! One scene per seed (`--runs` seeds, at least 3); each solver's time on a scene is the median
//! of 3 calls after a warm-up, and the reported time is the median over the scenes. Errors
//! (extras, against the true pose): median and max over the scenes of the geodesic rotation
//! error (`rre_deg`) and of the translation error (`rte_mm`), ours and the anchor's.

use std::io::Write as _;

use anyhow::{Context, Result};
use glass_geometry::pnp::synthetic::{
    synthetic_correspondences, SyntheticCorrespondences, SyntheticSpec,
};
use glass_geometry::pnp::{solve_pnp_ransac, PnpRansacOptions};
use glass_geometry::Se3;
use serde_json::{json, Value};

use super::{median, python_for_anchors, python_has, run_python_anchor, time_median, BenchOptions};
use super::{Measurement, Reporter};

/// The OpenCV anchor script.
const ANCHOR_SCRIPT: &str = include_str!("../../../../scripts/anchors/opencv_pnp.py");
/// (measurement name, outlier ratio).
const CASES: [(&str, f64); 2] = [("pnp_50pct", 0.5), ("pnp_80pct", 0.8)];
/// The anchors, as the script names them.
const ANCHORS: [&str; 2] = ["opencv_p3p", "opencv_magsac"];
/// Timed calls per scene and solver (the median is kept).
const CALLS_PER_SCENE: usize = 3;
/// OpenCV threads: the machine's 2 cores.
const ANCHOR_THREADS: usize = 2;

/// One solver's figures over the scenes of a case.
#[derive(Debug, Default)]
struct Figures {
    ms: Vec<f64>,
    rre_deg: Vec<f64>,
    rte_mm: Vec<f64>,
    inliers: Vec<f64>,
    iterations: Vec<f64>,
    failures: usize,
}

impl Figures {
    fn add_error(&mut self, truth: &Se3, estimate: Option<&Se3>) {
        match estimate {
            Some(pose) => {
                self.rre_deg.push(pose.rotation_error_deg(truth));
                self.rte_mm.push(pose.translation_error_m(truth) * 1e3);
            }
            None => self.failures += 1,
        }
    }

    fn median_ms(&self) -> f64 {
        median(&mut self.ms.clone())
    }

    /// Extras under `prefix` ("" for ours, "anchor_" for the anchor).
    fn extras(&self, prefix: &str, mut m: Measurement) -> Measurement {
        let stat = |v: &[f64], max: bool| -> Value {
            if v.is_empty() {
                return Value::Null;
            }
            let x = if max {
                v.iter().copied().fold(f64::MIN, f64::max)
            } else {
                median(&mut v.to_vec())
            };
            json!(round_sig(x))
        };
        m = m
            .with_extra(&format!("{prefix}rre_deg"), stat(&self.rre_deg, false))
            .with_extra(&format!("{prefix}rre_max_deg"), stat(&self.rre_deg, true))
            .with_extra(&format!("{prefix}rte_mm"), stat(&self.rte_mm, false))
            .with_extra(&format!("{prefix}rte_max_mm"), stat(&self.rte_mm, true))
            .with_extra(&format!("{prefix}inliers"), stat(&self.inliers, false));
        if !self.iterations.is_empty() {
            m = m.with_extra(
                &format!("{prefix}iterations"),
                stat(&self.iterations, false),
            );
        }
        if self.failures > 0 {
            m = m.with_extra(&format!("{prefix}failures"), self.failures);
        }
        m
    }
}

/// Four significant digits (keeps the table readable, the JSON exact enough).
fn round_sig(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(3 - x.abs().log10().floor() as i32);
    (x * scale).round() / scale
}

pub fn run(opts: &BenchOptions) -> Result<()> {
    let seeds: Vec<u64> = (0..opts.runs.max(3) as u64).collect();
    let scenes: Vec<Vec<SyntheticCorrespondences>> = CASES
        .iter()
        .map(|&(_, ratio)| {
            let spec = SyntheticSpec {
                outlier_ratio: ratio,
                ..SyntheticSpec::default()
            };
            seeds
                .iter()
                .map(|&s| synthetic_correspondences(&spec, s))
                .collect()
        })
        .collect();
    let anchor = if opts.no_anchor {
        None
    } else {
        anchor_results(opts, &scenes, &seeds)
    };
    let mut reporter = Reporter::new(opts.json);
    for ((name, _), scenes) in CASES.iter().zip(&scenes) {
        let ours = measure_ours(scenes, &seeds, PnpRansacOptions::default())?;
        let compat = measure_ours(scenes, &seeds, PnpRansacOptions::opencv_compatible())?;
        let anchors: Vec<Option<Figures>> = ANCHORS
            .iter()
            .map(|a| {
                anchor
                    .as_ref()
                    .map(|v| anchor_figures(v, name, a, scenes, &seeds))
            })
            .collect();
        for (anchor_name, figures) in ANCHORS.iter().zip(&anchors) {
            let m = Measurement::new(*name, ours.median_ms());
            let m = ours.extras("", m);
            let m = match figures {
                Some(f) => f.extras("anchor_", m.with_anchor(anchor_name, Some(f.median_ms()))),
                None => m,
            };
            reporter.report(&m)?;
            if figures.is_none() {
                break; // without anchors one line per case is enough
            }
        }
        let m = compat.extras(
            "",
            Measurement::new(format!("{name}_cvcompat"), compat.median_ms()),
        );
        let m = match &anchors[0] {
            Some(f) => f.extras("anchor_", m.with_anchor(ANCHORS[0], Some(f.median_ms()))),
            None => m,
        };
        reporter.report(&m)?;
    }
    Ok(())
}

/// Times and scores one of our modes on every scene (the RANSAC seed is the scene's seed).
fn measure_ours(
    scenes: &[SyntheticCorrespondences],
    seeds: &[u64],
    options: PnpRansacOptions,
) -> Result<Figures> {
    let mut figures = Figures::default();
    for (scene, &seed) in scenes.iter().zip(seeds) {
        let k = SyntheticSpec::default().intrinsics;
        let options = options.with_seed(seed);
        let (ms, result) = time_median(CALLS_PER_SCENE, || {
            solve_pnp_ransac(&scene.points_cloud, &scene.pixels, &k, &options)
        });
        figures.ms.push(ms);
        match result {
            Ok(solution) => {
                figures.add_error(&scene.cloud_to_camera, Some(&solution.cloud_to_camera));
                figures.inliers.push(solution.inlier_count as f64);
                figures.iterations.push(solution.iterations as f64);
            }
            Err(e) => {
                eprintln!("note: our PnP failed on seed {seed}: {e}");
                figures.add_error(&scene.cloud_to_camera, None);
            }
        }
    }
    Ok(figures)
}

/// Runs the OpenCV anchor on every scene; `None` (with a note on stderr) when it cannot run.
fn anchor_results(
    opts: &BenchOptions,
    scenes: &[Vec<SyntheticCorrespondences>],
    seeds: &[u64],
) -> Option<Value> {
    let python = python_for_anchors(opts);
    if !python_has(&python, &["cv2", "numpy"]) {
        eprintln!(
            "note: {} cannot import cv2 and numpy; running without the OpenCV anchor",
            python.display()
        );
        return None;
    }
    let result = (|| -> Result<Value> {
        let mut file = tempfile::Builder::new()
            .prefix("glass-bench-pnp-")
            .suffix(".json")
            .tempfile()
            .context("creating the anchor input file")?;
        file.write_all(anchor_input(scenes, seeds).to_string().as_bytes())
            .context("writing the anchor input file")?;
        let args = [
            "--input".to_owned(),
            file.path().display().to_string(),
            "--repeats".to_owned(),
            CALLS_PER_SCENE.to_string(),
            "--threads".to_owned(),
            ANCHOR_THREADS.to_string(),
        ];
        run_python_anchor(&python, ANCHOR_SCRIPT, &args)
    })();
    result
        .map_err(|e| eprintln!("note: the OpenCV anchor failed ({e:#}); running without it"))
        .ok()
}

/// The anchor's input: intrinsics and every scene's points and (u, v) pixels.
fn anchor_input(scenes: &[Vec<SyntheticCorrespondences>], seeds: &[u64]) -> Value {
    let k = SyntheticSpec::default().intrinsics;
    let cases: Vec<Value> = CASES
        .iter()
        .zip(scenes)
        .flat_map(|((name, _), scenes)| {
            scenes.iter().zip(seeds).map(move |(scene, seed)| {
                let pixels: Vec<[f64; 2]> = scene.pixels.iter().map(|p| [p.u, p.v]).collect();
                json!({"name": name, "seed": seed, "points": scene.points_cloud, "pixels": pixels})
            })
        })
        .collect();
    json!({"intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}, "cases": cases})
}

/// One anchor method's figures on the scenes of case `name`.
fn anchor_figures(
    output: &Value,
    name: &str,
    method: &str,
    scenes: &[SyntheticCorrespondences],
    seeds: &[u64],
) -> Figures {
    let mut figures = Figures::default();
    let results = output["results"]
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or_default();
    for (scene, &seed) in scenes.iter().zip(seeds) {
        let Some(r) = results
            .iter()
            .find(|r| r["name"] == name && r["method"] == method && r["seed"] == seed)
        else {
            figures.failures += 1;
            continue;
        };
        if let Some(ms) = r["ms"].as_f64() {
            figures.ms.push(ms);
        }
        figures.inliers.push(r["inliers"].as_f64().unwrap_or(0.0));
        let pose = pose_from_json(&r["cloud_to_camera"]);
        figures.add_error(&scene.cloud_to_camera, pose.as_ref());
    }
    figures
}

/// A 4x4 row-major JSON matrix as a pose (via the 16-number text parser, which checks
/// rigidity and re-orthonormalises).
fn pose_from_json(value: &Value) -> Option<Se3> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(value.clone()).ok()?;
    let text: Vec<String> = rows.iter().flatten().map(|x| format!("{x:e}")).collect();
    Se3::parse_matrix_text(&text.join(" ")).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_to_four_significant_digits() {
        assert_eq!(round_sig(0.0123456), 0.01235);
        assert_eq!(round_sig(137.89), 137.9);
        assert_eq!(round_sig(0.0), 0.0);
    }

    #[test]
    fn anchor_input_has_every_scene() {
        let spec = SyntheticSpec {
            count: 10,
            ..SyntheticSpec::default()
        };
        let scenes = vec![vec![synthetic_correspondences(&spec, 0)]; 2];
        let input = anchor_input(&scenes, &[0]);
        assert_eq!(input["cases"].as_array().unwrap().len(), 2);
        assert_eq!(input["cases"][1]["name"], "pnp_80pct");
        assert_eq!(input["cases"][0]["pixels"].as_array().unwrap().len(), 10);
    }

    #[test]
    fn parses_anchor_poses() {
        let m = json!([
            [1.0, 0.0, 0.0, 0.5],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 2.0],
            [0.0, 0.0, 0.0, 1.0]
        ]);
        let pose = pose_from_json(&m).unwrap();
        assert_eq!(pose.translation.x, 0.5);
        assert!(pose_from_json(&Value::Null).is_none());
    }
}
