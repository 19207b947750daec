//! `glass pseudo-depth` through the built binary: a tiny `glass synth` tree (1 scene, 3 frames)
//! and the tiny Depth Anything fixture of glass-model (random weights, so only shapes,
//! finiteness, the manifest, resuming and the errors are checked).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use glass_data::gt::normal_labels::{read_pseudo_depth, PseudoDepthKind, PseudoDepthManifest};

fn glass(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_glass"))
        .args(args)
        .output()
        .expect("the glass binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../glass-model/tests/fixtures/transformers")
        .join(name)
}

/// Every `*.pseudo_depth.npy` under `dir`, sorted.
fn outputs(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.to_string_lossy().ends_with(".pseudo_depth.npy") {
                found.push(path);
            }
        }
    }
    found.sort();
    found
}

#[test]
fn pseudo_depth_on_a_tiny_synthetic_tree() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("raw");
    let out = dir.path().join("pseudo");
    let (data_s, out_s) = (data.to_str().unwrap(), out.to_str().unwrap());
    let synth = glass(&[
        "synth",
        "--out",
        data_s,
        "--scenes",
        "1",
        "--frames",
        "3",
        "--sequences",
        "1",
        "--seed",
        "5",
        "--clean",
    ]);
    assert!(synth.status.success(), "{}", text(&synth.stderr));

    let weights = fixture("depth_anything_tiny.safetensors");
    let config = fixture("depth_anything_tiny_config.json");
    let (weights_s, config_s) = (weights.to_str().unwrap(), config.to_str().unwrap());
    let base = [
        "pseudo-depth",
        "--weights",
        weights_s,
        "--hf-config",
        config_s,
        "--data",
        data_s,
        "--out",
        out_s,
    ];
    let first = glass(&base);
    let stdout = text(&first.stdout);
    assert!(first.status.success(), "{stdout}\n{}", text(&first.stderr));
    eprintln!("{stdout}");
    assert!(stdout.contains("wrote 3 pseudo-depth maps"), "{stdout}");

    let files = outputs(&out);
    assert_eq!(files.len(), 3, "{files:?}");
    for file in &files {
        let rel = file.strip_prefix(&out).unwrap();
        let name = rel.file_name().unwrap().to_string_lossy().into_owned();
        // Same relative folder as its colour image.
        let colour = data
            .join(rel.parent().unwrap())
            .join(name.replace(".pseudo_depth.npy", ".color.png"));
        assert!(colour.is_file(), "{}", colour.display());
        let array = glass_testkit::read_npy::<f32>(file);
        assert_eq!(array.shape(), &[480, 640], "{}", file.display());
        assert!(array.iter().all(|x| x.is_finite()), "{}", file.display());
        // The glass-data reader turns it into a depth map of the image's size.
        let colour_rel = colour.strip_prefix(&data).unwrap();
        let depth = read_pseudo_depth(&out, colour_rel).unwrap();
        assert_eq!((depth.width, depth.height), (640, 480));
        assert!(depth.depth_m.iter().all(|d| d.is_finite() && *d >= 0.0));
    }
    let manifest = PseudoDepthManifest::read(&out).unwrap();
    assert_eq!(
        manifest,
        PseudoDepthManifest {
            model_kind: PseudoDepthKind::Relative,
            weights: "depth_anything_tiny.safetensors".into(),
            image_count: 3,
        }
    );

    // A second run skips every image and leaves the files alone.
    let modified: Vec<_> = files
        .iter()
        .map(|f| std::fs::metadata(f).unwrap().modified().unwrap())
        .collect();
    let again = glass(&base);
    let stdout = text(&again.stdout);
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert!(
        stdout.contains("wrote 0 pseudo-depth maps") && stdout.contains("3 already there"),
        "{stdout}"
    );
    for (f, m) in files.iter().zip(&modified) {
        assert_eq!(std::fs::metadata(f).unwrap().modified().unwrap(), *m);
    }
    // --force recomputes them.
    let mut forced = base.to_vec();
    forced.push("--force");
    let redo = glass(&forced);
    assert!(text(&redo.stdout).contains("wrote 3 pseudo-depth maps"));

    // Bad input: exit code 2 and one line naming the problem.
    let check_bad = |args: &[&str], needle: &str| {
        let o = glass(args);
        let stderr = text(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(needle), "{stderr}");
        eprintln!("{}", stderr.trim());
    };
    let missing = dir.path().join("missing.safetensors");
    let mut args = base.to_vec();
    args[2] = missing.to_str().unwrap();
    check_bad(&args, "missing.safetensors: no such file");
    // Missing --data folder.
    let mut args = base.to_vec();
    let nowhere = dir.path().join("nowhere");
    args[6] = nowhere.to_str().unwrap();
    check_bad(&args, "nowhere: no such folder");
    // A config that is not this model's.
    let wrong = fixture("dinov2_tiny_config.json");
    let mut args = base.to_vec();
    args[4] = wrong.to_str().unwrap();
    check_bad(&args, "dinov2_tiny_config.json");
    // The default config (config.json next to the weights) is absent.
    let args: Vec<&str> = base
        .iter()
        .copied()
        .filter(|a| *a != "--hf-config" && *a != config_s)
        .collect();
    check_bad(&args, "config.json: no such file");
    // Writing into --data itself.
    let inside = data.join("pseudo");
    let mut args = base.to_vec();
    args[8] = inside.to_str().unwrap();
    check_bad(&args, "inside --data");
    assert!(!inside.exists());
    // Weights that are not the config's model (another fixture).
    let other = fixture("dinov2_tiny.safetensors");
    let mut args = base.to_vec();
    args[2] = other.to_str().unwrap();
    check_bad(&args, "dinov2_tiny.safetensors");
}

#[test]
fn pseudo_depth_of_a_prepared_benchmark_feeds_train_label_depth() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw");
    let prepared = dir.path().join("prepared");
    let pseudo = dir.path().join("pseudo");
    let run = |args: &[&str]| {
        let out = glass(args);
        assert!(out.status.success(), "{args:?}: {}", text(&out.stderr));
        text(&out.stdout)
    };
    run(&[
        "synth",
        "--out",
        raw.to_str().unwrap(),
        "--scenes",
        "1",
        "--frames",
        "60",
        "--sequences",
        "1",
        "--seed",
        "9",
        "--clean",
    ]);
    run(&[
        "prepare",
        "7scenes",
        "--raw",
        raw.to_str().unwrap(),
        "--out",
        prepared.to_str().unwrap(),
        "--pixel-stride",
        "4",
    ]);
    let weights = fixture("depth_anything_tiny.safetensors");
    let config = fixture("depth_anything_tiny_config.json");
    let stdout = run(&[
        "pseudo-depth",
        "--weights",
        weights.to_str().unwrap(),
        "--hf-config",
        config.to_str().unwrap(),
        "--data",
        prepared.to_str().unwrap(),
        "--out",
        pseudo.to_str().unwrap(),
    ]);
    let bench = glass_data::matr::MatrBenchmark::open(&prepared).unwrap();
    let pairs = bench.read_split("train").unwrap();
    assert!(!pairs.is_empty());
    // Every pair's image has its prediction where `train --label-depth` looks.
    for pair in &pairs {
        let depth = read_pseudo_depth(&pseudo, &pair.image_file).unwrap();
        assert_eq!((depth.width, depth.height), (640, 480), "{stdout}");
    }
    let out = dir.path().join("run");
    let stdout = run(&[
        "train",
        "--config",
        "tiny-glass",
        "--data",
        prepared.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--epochs",
        "1",
        "--max-pairs",
        "1",
        "--threads",
        "1",
        "--label-depth",
        pseudo.to_str().unwrap(),
    ]);
    assert!(out.join("last.safetensors").is_file(), "{stdout}");
}
