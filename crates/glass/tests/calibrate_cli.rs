//! The reliability calibration through the binary: `glass eval --pairs-csv` writes the signals,
//! `glass calibrate` fits and stores a calibration, `glass eval` then prints the reliability
//! table, and `glass register` gives the success probability, the verdict and, with
//! `--fail-unreliable`, exit code 3 for a pose that is not reliable (the bundled synthetic model
//! on a room it never saw, under a calibration that asks for 1,000 inliers: its poses there have
//! far fewer, and must be flagged).

use std::path::Path;

mod common;

use common::{assert_fails, glass, ok, stderr, tiny_benchmark};

/// A pairs CSV in eval's layout whose pairs register exactly when they have 1,000 inliers or
/// more (one in seven of them the other way round, so that the fit is not separable).
fn synthetic_pairs_csv(path: &Path, header: &str) {
    let columns: Vec<&str> = header.split(',').collect();
    let mut text = format!("{header}\n");
    for i in 0..140usize {
        let inliers = 20 * i + 5;
        let registered = (inliers >= 1000) != (i % 7 == 3);
        let cells: Vec<String> = columns
            .iter()
            .map(|c| match *c {
                "scene" => "s".to_string(),
                "image_file" => format!("img_{i}.png"),
                "cloud_file" => format!("cloud_{i}.npy"),
                "registered" => u8::from(registered).to_string(),
                "signal_inliers" => inliers.to_string(),
                "signal_inlier_ratio" => format!("{}", inliers as f64 / 3000.0),
                "signal_mean_inlier_score" => "0.8".to_string(),
                "signal_rms_reprojection_px" => "2.5".to_string(),
                "signal_pose_spread_m" => format!("{}", 1.0 / (1.0 + inliers as f64)),
                "signal_inlier_pixel_spread" => "0.3".to_string(),
                "signal_bootstrap_spread_m" => format!("{}", 0.5 / (1.0 + inliers as f64)),
                "signal_tight_inlier_ratio" => format!("{}", inliers as f64 / 6000.0),
                _ => String::new(),
            })
            .collect();
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn calibrate_fits_stores_and_eval_and_register_report_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_benchmark(dir.path(), 150, 3, 21);
    let data = data.to_str().unwrap();
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demo-tiny-glass.safetensors");
    let weights = bundled.to_str().unwrap().to_string();
    let pairs = dir.path().join("pairs.csv");
    let p = pairs.to_str().unwrap();
    ok(&glass(&[
        "eval",
        "--weights",
        &weights,
        "--data",
        data,
        "--split",
        "test",
        "--max-pairs",
        "3",
        "--pairs-csv",
        p,
    ]));
    let text = std::fs::read_to_string(&pairs).unwrap();
    let header = text.lines().next().unwrap().to_string();
    for column in [
        "signal_inliers",
        "signal_pose_spread_m",
        "success_probability",
    ] {
        assert!(header.contains(column), "{header}");
    }
    let rows = text.lines().count() - 1;
    assert!((1..=3).contains(&rows), "{text}");

    let grid = dir.path().join("grid.csv");
    synthetic_pairs_csv(&grid, &header);
    let calibrated = dir.path().join("calibrated.safetensors");
    let c = calibrated.to_str().unwrap();
    let report = dir.path().join("calibration.json");
    let out = ok(&glass(&[
        "calibrate",
        "--weights",
        &weights,
        "--pairs-csv",
        grid.to_str().unwrap(),
        "--out",
        c,
        "--json",
        report.to_str().unwrap(),
    ]));
    assert!(out.contains("held-out pairs (not fitted on)"), "{out}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let threshold = json["calibration"]["threshold"].as_f64().unwrap();
    assert!((0.5..=0.99).contains(&threshold), "{threshold}");
    let check = &json["groups"]["grid"]["check"];
    assert!(check["pairs"].as_u64().unwrap() > 40, "{check}");

    // Nothing is overwritten without --force; bad CSVs name the file.
    assert_fails(
        &[
            "calibrate",
            "--weights",
            &weights,
            "--pairs-csv",
            grid.to_str().unwrap(),
            "--out",
            c,
        ],
        2,
        &["--out", "exists"],
    );
    let broken = dir.path().join("broken.csv");
    std::fs::write(&broken, "scene,registered\ns,1\n").unwrap();
    assert_fails(
        &[
            "calibrate",
            "--weights",
            &weights,
            "--pairs-csv",
            broken.to_str().unwrap(),
            "--out",
            dir.path().join("x.safetensors").to_str().unwrap(),
        ],
        2,
        &["broken.csv", "no column image_file"],
    );

    // Out-of-range settings and a threshold without a calibration are bad input.
    assert_fails(
        &[
            "calibrate",
            "--weights",
            &weights,
            "--pairs-csv",
            grid.to_str().unwrap(),
            "--out",
            dir.path().join("y.safetensors").to_str().unwrap(),
            "--holdout",
            "0.95",
        ],
        2,
        &["--holdout 0.95", "[0, 0.9]"],
    );
    let random = common::random_weights(&dir.path().join("random.safetensors"), "tiny-glass", 3);
    assert_fails(
        &[
            "eval",
            "--weights",
            &random,
            "--data",
            data,
            "--reliable-threshold",
            "0.9",
        ],
        2,
        &["--reliable-threshold", "no reliability calibration"],
    );
    assert_fails(
        &[
            "eval",
            "--weights",
            c,
            "--data",
            data,
            "--reliable-threshold",
            "1.5",
        ],
        2,
        &["--reliable-threshold 1.5", "[0, 1]"],
    );

    // Eval with the calibrated weights: the reliability table and its JSON.
    let eval_json = dir.path().join("eval.json");
    let out = ok(&glass(&[
        "eval",
        "--weights",
        c,
        "--data",
        data,
        "--split",
        "test",
        "--max-pairs",
        "3",
        "--json",
        eval_json.to_str().unwrap(),
        "--pairs-csv",
        p,
    ]));
    assert!(
        out.contains("Calibration of the success probability"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&eval_json).unwrap()).unwrap();
    assert_eq!(v["reliability"]["pairs"].as_u64().unwrap() as usize, rows);
    assert_eq!(v["reliability"]["bins"].as_array().unwrap().len(), 10);
    let rows = std::fs::read_to_string(&pairs).unwrap();
    let probability = rows.lines().nth(1).unwrap().rsplit(',').next().unwrap();
    let probability: f64 = probability.parse().unwrap();
    assert!((0.0..=1.0).contains(&probability), "{rows}");

    // Register: the verdict, and exit 3 with --fail-unreliable for a pose that is not
    // reliable: far fewer inliers than the 1,000 this calibration asks.
    let seq = Path::new(data).join("data/synth-000/seq-01");
    let k = dir.path().join("k.txt");
    std::fs::write(&k, "585 585 320 240\n").unwrap();
    let cloud = seq.join("cloud_000.npy");
    let reg_out = dir.path().join("reg");
    let mut registered_once = false;
    for frame in ["color_001.png", "color_021.png", "color_041.png"] {
        let image = seq.join(frame);
        if !image.is_file() {
            continue;
        }
        let args = [
            "register",
            "--image",
            image.to_str().unwrap(),
            "--cloud",
            cloud.to_str().unwrap(),
            "--intrinsics",
            k.to_str().unwrap(),
            "--weights",
            c,
            "--out",
            reg_out.to_str().unwrap(),
            "--json",
        ];
        let out = glass(&args);
        if out.status.code() != Some(0) {
            assert!(stderr(&out).contains("no pose"), "{}", stderr(&out));
            continue;
        }
        registered_once = true;
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let p = v["success_probability"].as_f64().unwrap();
        assert!(p < v["reliable_threshold"].as_f64().unwrap(), "{v}");
        assert_eq!(v["reliable"], false, "{v}");
        assert!(v["ransac_confidence"].as_f64().is_some(), "{v}");
        assert!(v["signals"]["pose_spread_m"].as_f64().is_some(), "{v}");
        assert!(
            v["verdict"].as_str().unwrap().starts_with("not reliable"),
            "{v}"
        );
        let mut strict = args.to_vec();
        strict.push("--fail-unreliable");
        let out = glass(&strict);
        assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
        assert!(stderr(&out).contains("not reliable"), "{}", stderr(&out));
        break;
    }
    assert!(registered_once, "no frame gave a pose to judge");
}
