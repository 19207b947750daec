//! Helpers shared by the binary's integration tests (each test file uses a part of them).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the built `glass` binary with `args`.
pub fn glass(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_glass"))
        .args(args)
        .output()
        .expect("the glass binary runs")
}

/// Standard error as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Standard output, after asserting that the command succeeded.
pub fn ok(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{stdout}\n{}", stderr(out));
    stdout
}

/// A clean synthetic room (`glass synth --scenes 1 --clean`) of `frames` frames in `sequences`
/// walks, prepared with `glass prepare 7scenes --pixel-stride 4` into `dir/prepared`; returns
/// that folder (the raw render is in `dir/raw`).
pub fn tiny_benchmark(dir: &Path, frames: u32, sequences: u32, seed: u64) -> PathBuf {
    let raw = dir.join("raw");
    let prepared = dir.join("prepared");
    let (raw_s, out_s) = (raw.to_str().unwrap(), prepared.to_str().unwrap());
    let (frames, sequences, seed) = (frames.to_string(), sequences.to_string(), seed.to_string());
    ok(&glass(&[
        "synth",
        "--out",
        raw_s,
        "--scenes",
        "1",
        "--frames",
        &frames,
        "--sequences",
        &sequences,
        "--seed",
        &seed,
        "--clean",
    ]));
    ok(&glass(&[
        "prepare",
        "7scenes",
        "--raw",
        raw_s,
        "--out",
        out_s,
        "--pixel-stride",
        "4",
    ]));
    prepared
}

/// Random weights of the model preset `preset` (seeded), saved as a glass checkpoint at `path`.
pub fn random_weights(path: &Path, preset: &str, seed: u64) -> String {
    let config = glass_model::MatrConfig::preset(preset).unwrap();
    let model = glass_model::Matr::new(&config, tch::Device::Cpu, seed).unwrap();
    glass_model::checkpoint::save(&model, path).unwrap();
    path.to_str().unwrap().to_string()
}

/// Asserts the exit code, that standard error is one `error: ` line holding every needle
/// (case-insensitive; clap's "For more information, try '--help'." may follow a usage
/// error), and that nothing panicked; returns standard error.
pub fn assert_fails(args: &[&str], code: i32, needles: &[&str]) -> String {
    let out = glass(args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
    assert!(
        !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
        "{args:?}: {err}"
    );
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| {
            !l.trim().is_empty() && !l.starts_with('[') && !l.starts_with("For more information")
        })
        .collect();
    assert_eq!(lines.len(), 1, "{args:?}: one error line: {err}");
    assert!(lines[0].starts_with("error: "), "{args:?}: {err}");
    // The matrix, for `--nocapture`: the command, the exit code and the message.
    eprintln!(
        "MATRIX {} | {code} | {}",
        args[..2.min(args.len())].join(" "),
        lines[0]
    );
    let lower = lines[0].to_lowercase();
    for needle in needles {
        assert!(
            lower.contains(&needle.to_lowercase()),
            "{args:?}: no '{needle}' in: {err}"
        );
    }
    err
}

/// Every file under `dir`, relative to it, sorted.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(root, &path, out);
            } else {
                out.push(path.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// A folder that a failed command must leave absent or empty (of files).
pub fn assert_no_output(dir: &Path) {
    let files = files_under(dir);
    assert!(
        files.is_empty(),
        "{} holds {files:?} after a failure",
        dir.display()
    );
}
