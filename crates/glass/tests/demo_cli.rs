//! `glass demo` through the binary: it runs on the real frames, writes its picture and prints
//! one JSON line with --json; bad arguments exit with code 2 and a line naming the problem.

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
        .args(["demo", "--json", "--out"])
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
        vec!["demo", "--fragment", "5", "1"],
        vec!["demo", "--query", "5000"],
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
