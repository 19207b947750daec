//! GLASS's network through the binary: `glass info` on the GLASS presets (module lines and the
//! totals with and without the KPConv layers) and `glass bench model` on a tiny GLASS config
//! with DINOv2 weights from a Hugging Face safetensors file (`--dinov2`), next to its baseline.

use std::path::PathBuf;
use std::process::{Command, Output};

fn glass(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_glass"))
        .args(args)
        .output()
        .expect("the glass binary runs")
}

fn dinov2_fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../glass-model/tests/fixtures/transformers/dinov2_tiny.safetensors")
}

#[test]
fn info_counts_the_glass_modules() {
    let out = glass(&["info", "--config", "paper-7scenes-glass", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["modules"]["lge"], 896_131);
    assert_eq!(v["modules"]["gdc"], 164_864);
    assert_eq!(v["total"], 32_115_715);
    assert_eq!(v["total_without_kpconv"], 29_195_139);
    let text = glass(&["info", "--config", "tiny-m4"]);
    let text = String::from_utf8_lossy(&text.stdout).into_owned();
    assert!(text.contains("GDC (no GAT)"), "{text}");
    let bad = glass(&["info", "--config", "tiny-m9"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("m1 .. <base>-m8"));
}

#[test]
fn bench_model_times_glass_beside_its_baseline_with_dinov2_weights() {
    let dino = dinov2_fixture();
    let out = glass(&[
        "bench",
        "model",
        "--config",
        "tiny-glass-dino",
        "--dinov2",
        dino.to_str().unwrap(),
        "--runs",
        "1",
        "--points",
        "3000",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert!(
        names.contains(&"point_normals") && names.contains(&"forward_total"),
        "{names:?}"
    );
    let total = rows.iter().find(|r| r["name"] == "forward_total").unwrap();
    assert_eq!(total["anchor"], "matr_baseline");
    assert!(total["anchor_ms"].as_f64().unwrap() > 0.0);
    // A config without the branch refuses DINOv2 weights: bad input.
    let refused = glass(&[
        "bench",
        "model",
        "--config",
        "tiny",
        "--dinov2",
        dino.to_str().unwrap(),
        "--runs",
        "1",
    ]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("no DINOv2 branch"));
}

#[test]
fn bench_train_rejects_zero_rounds() {
    let out = glass(&["bench", "train", "--rounds", "0", "--no-anchor"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--rounds"), "{stderr}");
}
