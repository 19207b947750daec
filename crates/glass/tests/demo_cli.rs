//! `glass demo` through the binary: the geometry demo runs on the real frames, writes its
//! picture and prints one JSON line with --json; the learned demo renders, prepares and
//! registers a synthetic room or the real Red Kitchen frames 600-699 with given weights; bad
//! arguments exit with code 2 and a line
//! naming the problem.

mod common;

use std::process::Command;

fn glass() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_glass"));
    cmd.env("GLASS_SHARED_DIR", glass_testkit::shared_dir());
    cmd
}

#[test]
fn demo_json_reports_agreement_and_writes_the_picture() {
    let out = tempfile::tempdir().unwrap();
    let output = glass()
        .args(["demo", "--geometry", "--json", "--out"])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let line = String::from_utf8(output.stdout).unwrap();
    let report: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    let median_dz_m = report["median_abs_dz_m"].as_f64().unwrap();
    assert!(median_dz_m < 0.03, "median |dz| = {median_dz_m} m");
    assert!(report["mean_abs_cos_normals"].as_f64().unwrap() > 0.6);
    assert!(out.path().join("overlay.png").is_file());
}

#[test]
fn bad_demo_arguments_exit_2() {
    let out = tempfile::tempdir().unwrap();
    for args in [
        vec!["demo", "--geometry", "--fragment", "5", "1"],
        vec!["demo", "--geometry", "--query", "5000"],
        vec!["demo", "--weights", "/nonexistent.safetensors"],
        vec!["demo", "--scene", "moon"],
        // The bundled synthetic model's training rooms are rooms 0-3.
        vec!["demo", "--scene", "synthetic", "--room", "4"],
    ] {
        let output = glass()
            .args(&args)
            .arg("--out")
            .arg(out.path())
            .output()
            .unwrap();
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains("error:"), "{stderr}");
    }
}

#[test]
fn learned_demo_reports_errors_against_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("tiny-glass.safetensors");
    common::random_weights(&weights, "tiny-glass", 11);
    for (scene, named) in [
        ("synthetic", "synthetic room"),
        ("redkitchen", "Red Kitchen"),
    ] {
        let out = dir.path().join(scene);
        let output = glass()
            .args(["demo", "--json", "--scene", scene, "--weights"])
            .arg(&weights)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        // Random weights: a pose (with large errors) or a clear "no pose" failure.
        match output.status.code() {
            Some(0) => {
                let line = String::from_utf8(output.stdout).unwrap();
                let r: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
                for key in ["rre_deg", "rte_m", "inliers", "seconds"] {
                    assert!(r[key].is_number(), "{key} in {line}");
                }
                let what = r["scene"].as_str().unwrap();
                assert!(what.contains(named), "{scene}: {what}");
                assert!(out.join("matches.png").is_file() && out.join("projection.png").is_file());
            }
            Some(1) => assert!(stderr.contains("no pose"), "{scene}: {stderr}"),
            other => panic!("{scene}: exit {other:?}: {stderr}"),
        }
    }
}

/// Runs `glass demo --json ARGS` with the bundled weights and returns its JSON line, checking
/// what every learned demo must show: its best pair gets a pose closer to the truth than the
/// identity pose (the fragment's own camera, the bar a matcher has to clear) and under 5 degrees,
/// and of all the held-out pairs more register with the model than with the identity pose.
fn bundled_demo(args: &[&str], asset: &str) -> serde_json::Value {
    let bundled = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets")
        .join(asset);
    assert!(bundled.is_file(), "{} is bundled", bundled.display());
    let out = tempfile::tempdir().unwrap();
    let output = glass()
        .args(["demo", "--json"])
        .args(args)
        .arg("--out")
        .arg(out.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let line = String::from_utf8(output.stdout).unwrap();
    let r: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    eprintln!("{line}");
    let num = |key: &str| r[key].as_f64().unwrap();
    let count = |key: &str| r[key].as_u64().unwrap();
    assert_eq!(r["weights"].as_str(), bundled.to_str(), "{line}");
    assert!(num("rmse_m") < num("identity_rmse_m"), "{line}");
    assert!(num("rre_deg") < 5.0, "{line}");
    assert!(count("inliers") >= 4, "{line}");
    assert!(count("held_out_pairs") >= 10, "{line}");
    assert!(
        count("held_out_registered") > count("held_out_identity_registered"),
        "{line}"
    );
    for key in ["rre_deg", "rte_m", "seconds"] {
        assert!(r[key].is_number(), "{key} in {line}");
    }
    // The pictures at the 640x480 query's own resolution, two panels side by side over the
    // caption band (`pictures::CAPTION_PX`, 64 px): matches beside the cloud's rendering,
    // the estimate's projection beside the truth's.
    for picture in ["matches.png", "projection.png"] {
        let size = image::image_dimensions(out.path().join(picture)).unwrap();
        assert_eq!(size, (2 * 640, 480 + 64), "{picture}");
    }
    r
}

/// The default demo: the bundled synthetic model on walk 3 of its first training room (a walk
/// it was never trained on) registers its best pair (RMSE under 0.1 m, the paper's RR) within
/// the 5 degrees and 10 cm (the bundled model: 1.0 degrees, 6.5 cm) and at least half
/// of the walk's pairs (the bundled model: 113 of 122).
#[test]
fn default_demo_registers_a_held_out_synthetic_walk() {
    let r = bundled_demo(&[], "demo-tiny-glass.safetensors");
    assert!(
        r["scene"].as_str().unwrap().contains("synthetic room 0"),
        "{r}"
    );
    assert!(r["registered"].as_bool().unwrap(), "{r}");
    assert!(r["rmse_m"].as_f64().unwrap() < 0.1, "{r}");
    assert!(r["rte_m"].as_f64().unwrap() < 0.1, "{r}");
    let count = |key: &str| r[key].as_u64().unwrap();
    assert!(
        2 * count("held_out_registered") >= count("held_out_pairs"),
        "{r}"
    );
}

/// The bundled Red Kitchen model on the real frames 600-699 (never trained on): of all the
/// held-out pairs at least half register (the bar for the Red Kitchen model).
#[test]
fn red_kitchen_demo_registers_the_held_out_frames() {
    let r = bundled_demo(
        &["--scene", "redkitchen"],
        "redkitchen-tiny-glass.safetensors",
    );
    assert!(r["scene"].as_str().unwrap().contains("Red Kitchen"), "{r}");
    let count = |key: &str| r[key].as_u64().unwrap();
    assert!(
        2 * count("held_out_registered") >= count("held_out_pairs"),
        "{r}"
    );
}
